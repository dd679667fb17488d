"""What the subcommand handlers share: argument parsing helpers, the robot and modulus box from the
arguments, the frame check, the summary of dynamics runs, and error handling.

Imported only when a subcommand runs (never by the parser); JAX-backed modules are imported inside the
functions that need them.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..engine.executors import ClusterError
from ..studies.report import json_text  # noqa: F401 (the handlers print JSON through it)

if TYPE_CHECKING:
    from ..model.robot import Robot
    from ..model.robot_file import RobotSpec

ERRORS = (ValueError, OSError, ClusterError)
"""What a handler raises for bad input (`RobotFileError` is a `ValueError`; a cluster's worker that cannot
compute the chunks, `ClusterError`): one line, exit status 2."""


def error(e: BaseException) -> int:
    """Print `e` as the one-line CLI error; returns the exit status 2."""
    print(f"cdpr-jax: error: {e}", file=sys.stderr)
    return 2


def use_agg() -> None:
    """Figures go to files only, whatever the environment."""
    import matplotlib

    matplotlib.use("Agg")


def parse_floats(text: str, name: str, n: int | tuple[int, ...] | None = None) -> list[float]:
    """`"1,2,3"` -> floats, all finite; `n` the allowed count(s)."""
    try:
        vals = [float(x) for x in text.split(",")]
    except ValueError:
        raise ValueError(f"{name}: expected comma-separated numbers, got {text!r}") from None
    counts = (n,) if isinstance(n, int) else n
    if counts is not None and len(vals) not in counts:
        raise ValueError(
            f"{name}: expected {' or '.join(map(str, counts))} numbers, got {len(vals)} in {text!r}"
        )
    if not all(math.isfinite(v) for v in vals):
        raise ValueError(f"{name}: numbers must be finite, got {text!r}")
    return vals


def parse_pose(robot: Robot, text: str, name: str = "--at") -> list[float]:
    """`--at`: `x,y,z` for a point-mass robot, `x,y,z,roll,pitch,yaw` (m, degrees) for a rigid body; any
    other count is an error naming the robot's kind; the position inside the frame."""
    want = robot.pose_size
    vals = parse_floats(text, name)
    if len(vals) != want:
        kind = ("x,y,z,roll,pitch,yaw (m, degrees): a rigid-body platform" if robot.rigid_body else
                "x,y,z (m): a point-mass platform")
        raise ValueError(f"{name}: expected {want} numbers {kind} for robot {robot.name!r}, got "
                         f"{len(vals)} in {text!r}")
    check_inside(robot, vals[:3], name)
    return vals


def robot_from_args(args) -> tuple[RobotSpec, Robot, np.ndarray | None]:
    """The robot with the `--dead-length` and `--distribution` overrides and the `--E` moduli (validated)."""
    from ..model.robot_file import load_robot

    spec = load_robot(args.robot)
    robot = spec.robot
    if args.dead_length is not None and args.dead_length != robot.dead_length:
        if robot.pulley.kind == "point" and args.dead_length != "none":
            if np.allclose(np.asarray(robot.winch_exits), np.asarray(robot.exits)):
                raise ValueError(
                    f"--dead-length {args.dead_length}: robot {robot.name!r} has no winch exits "
                    "(winch.exits_m) to make a dead segment from"
                )
        robot = dataclasses.replace(robot, dead_length=args.dead_length)
    robot = with_distribution_arg(robot, args)
    E = None
    if args.E is not None:
        vals = parse_floats(args.E, "--E", (1, robot.n_cables))
        if any(v <= 0 for v in vals):
            raise ValueError(f"--E: moduli must be > 0 Pa, got {args.E}")
        E = np.broadcast_to(np.asarray(vals, dtype=float), (robot.n_cables,)).copy()
    return spec, robot, E


def with_distribution_arg(robot: Robot, args) -> Robot:
    """`robot` with `--distribution` where it is given (else the robot file's distribution)."""
    name = getattr(args, "distribution", None)
    return robot if name is None else robot.with_distribution(name)


def inside(robot: Robot, p) -> bool:
    """Whether the point `p` lies in the robot's frame box (1e-9 m tolerance)."""
    lo, hi = np.asarray(robot.frame_min), np.asarray(robot.frame_max)
    return bool(np.all(np.asarray(p) >= lo - 1e-9) and np.all(np.asarray(p) <= hi + 1e-9))


def check_inside(robot: Robot, p, option: str = "--at") -> None:
    """Raise the CLI's `ValueError` when `p` is outside the frame."""
    if not inside(robot, p):
        raise ValueError(
            f"{option}: {list(p)} is outside the frame {np.asarray(robot.frame_min).tolist()}.."
            f"{np.asarray(robot.frame_max).tolist()} of robot {robot.name!r}"
        )


def robot_with_moduli(args) -> Robot:
    """The robot of `robot_from_args` with its `--E` moduli applied."""
    _, robot, E = robot_from_args(args)
    return robot if E is None else robot.with_modulus(E)


def pose_robot_box(args):
    """What `worst-case` and `compensate` start from: the robot with `--E` applied, the pose `--at`
    (inside the frame) and the modulus box (`--E-bounds` / `--rel`)."""
    robot = robot_with_moduli(args)
    p = np.asarray(parse_pose(robot, args.at))
    return robot, p, box_from_args(robot, args)


def box_from_args(robot: Robot, args, text: str | None = None):
    """The modulus box: `text` (or `args.bounds_E`, `--E-bounds`) as `EMIN,EMAX` in Pa, else
    `E_nom +- args.rel`."""
    from ..uncertainty.box import make_box, modulus_box

    text = text if text is not None else getattr(args, "bounds_E", None)
    if text is not None:
        lo, hi = parse_floats(text, "--E-bounds", 2)
        if lo <= 0 or hi <= 0:
            raise ValueError(f"--E-bounds: moduli must be > 0 Pa, got {text}")
        if lo > hi:
            raise ValueError(f"--E-bounds: EMIN > EMAX ({lo:g} > {hi:g})")
        return make_box(robot, {"E": (lo, hi)})
    if not (0 <= args.rel < 1):
        raise ValueError(f"--rel: must be in [0, 1), got {args.rel}")
    return modulus_box(robot, args.rel)


NO_ANSWER = ("not_converged", "not_computed")
"""The statuses that leave no answer: the solver did not converge, or the model was not computed (the
inverse model found no tensions in the window). Every other failed check (the platform outside the frame,
a slack cable, a tension outside the window, a pulley beyond its range) is a warning about an answer."""


def check(model: str, code, *, warn: bool = True) -> dict | None:
    """`{"model", "status", "message", "severity"}` of a failed check (`code` not `CONVERGED`), else None.

    The package's one exit-code rule (`docs/cli.md`): `severity` is "error" where there is no answer
    (`NO_ANSWER`, or any failed check with `warn=False`: the inverse model at a pose it finds inaccessible
    has no tensions), else "warning" (the answer exists and its status says what is wrong with it)."""
    from ..core import status

    if status.is_ok(int(code)):
        return None
    name = status.name(code)
    severity = "warning" if warn and name not in NO_ANSWER else "error"
    return {"model": model, "status": name, "message": status.message(code), "severity": severity}


def problem(model: str, text: str, *, severity: str = "error") -> dict:
    """A failed check that is not one solve's status (e.g. "3 poses of the map did not converge")."""
    return {"model": model, "status": None, "message": text, "severity": severity}


def report_failures(failures: list[dict | None], strict: bool = False) -> int:
    """Print each failed check on stderr; the exit status of the one rule: 1 when any is an error (no
    answer), or with `strict` (`--strict`) when any is a warning; else 0."""
    failures = [f for f in failures if f is not None]
    for f in failures:
        tag = "warning: " if f.get("severity") == "warning" else ""
        what = f"{f['status']}: " if f.get("status") else ""
        print(f"cdpr-jax: {tag}{f['model']}: {what}{f['message']}", file=sys.stderr)
    errors = any(f.get("severity", "error") == "error" for f in failures)
    return 1 if errors or (strict and failures) else 0


@contextlib.contextmanager
def executor_from_args(args):
    """The executor of `--scheduler` / `--dask-workers` (`engine.executors.DaskExecutor`, closed at the
    end), or None (this process): a context manager. Enter it holding the output directory's lock, so
    that a second run into it is refused before a cluster starts."""
    if args.scheduler is None and args.dask_workers is None:
        yield None
        return
    from ..engine.executors import DaskExecutor

    with DaskExecutor(args.scheduler, n_workers=args.dask_workers, show=args.verbosity >= 0) as ex:
        yield ex


def figure_options(args):
    """`--format` / `--dpi` as the plotting package's `FigureOptions` (validated)."""
    from ..plotting.style import FigureOptions

    return FigureOptions(format=args.format, dpi=args.dpi)


def out_dir(args, command: str) -> Path:
    """`--out`, else the command's default output directory (`cli.DEFAULT_OUT`), checked before anything
    runs: a path that exists and is not a directory is bad input (exit 2), not an error after the work."""
    from .options import DEFAULT_OUT

    path = Path(args.out if args.out is not None else DEFAULT_OUT[command])
    if path.exists() and not path.is_dir():
        raise ValueError(f"--out: {path} exists and is not a directory")
    return path


def _run_verdict(run: dict) -> str:
    """What succeeded and what did not, in words: the integration, then the cables (a run can integrate
    well and still have slack cables: the bilateral law then pushes)."""
    solver = "integration ok" if run["solver"]["ok"] else f"FAILED ({run['solver']['status']})"
    if not run["slack"]:
        return f"{solver}, no cable slack"
    cables = sorted({i["cable"] for i in run.get("slack_intervals", [])})
    law = ("clipped to 0 (unilateral)" if run.get("unilateral")
           else "pushing (bilateral law: see --unilateral)")
    return f"{solver}, but cable(s) {', '.join(map(str, cables))} went slack, {law}"


def finish_dynamics(summary: dict, out: Path, *, figures: bool = True, strict: bool = False) -> int:
    """Print the summary of dynamics runs: the path check, the modulus and damping of each run with where
    they came from, every note (`studies.dynamics.report_lines`) and a table of the runs. The one exit
    rule: 1 when a run failed (no answer: the solver, the initial equilibrium or the inputs); a desired
    path that is not ok (outside the frame, static tensions outside the window) is a warning (`strict`:
    1)."""
    from ..studies.dynamics import report_lines

    for line in report_lines(summary):
        print(line)
    for run in summary["runs"]:
        e = run["max_error_mm"]
        print(
            f"{run['robot']:>13s} {run['trajectory']:9s} {run['law']:14s} max|err| {e['norm']:8.2f} mm "
            f"(x {e['x']:.2f}, y {e['y']:.2f}, z {e['z']:.2f})  max elong "
            f"{max(run['max_elongation_mm']):7.2f} mm  Tmin {run['min_tension_N']:9.1f} N  "
            f"f {run['natural_frequency_hz']['min']:.2f}-{run['natural_frequency_hz']['max']:.2f} Hz  "
            f"{_run_verdict(run)}"
        )
    for c in summary.get("comparisons", []):
        print(
            f"{c['law']} vs {c['reference']}: "
            + json.dumps({k: [round(x, 3) for x in v] for k, v in c.items() if isinstance(v, list)})
        )
    print(f"wrote {out}/summary.json, timeseries.npz" + (" and figures" if figures else ""))
    checks = []
    failed = [r["law"] for r in summary["runs"] if not r["solver"]["ok"]]
    if failed:
        checks.append(problem("simulation", f"{len(failed)} run(s) failed ({', '.join(failed)}): see solver "
                              "in summary.json"))
    path = summary.get("path")
    if path is not None and not path["ok"]:
        checks.append(problem("desired path", f"not ok: {path['status']} (see path in summary.json)",
                              severity="warning"))
    return report_failures(checks, strict)
