"""Dynamics studies: run tension laws on a robot and trajectory, summarise, and write the results.

This is the I/O edge of the dynamics part (the numerical core is `dynamics.py`): it resolves robot files,
moduli (quasi-static, or dynamic `E'(f)`, `c(f)` from the DMA of dyn. Table 1) and says where each came
from, reads trajectories from the robot file or a CSV file, checks the whole desired path (reachable,
inside the frame, static tensions in the window) before integrating, runs one compiled simulation per
law, writes `summary.json`, `timeseries.npz` and figures in the spirit of the dynamics paper's
Figs. 6-8, 10-11 and 13-18. What a user should know about a run (pushing cables of a bilateral law, a
swapped modulus, a path leaving the frame) goes into the `notes` of the run or of the summary.
"""

from __future__ import annotations

import csv
import dataclasses
import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp
import numpy as np

from ..cable import material
from ..cable.tension import LAWS, law_name, make_law
from ..dynamics.compensated_motion import Compensated
from ..dynamics.ode import PathCheck, SimulationResult, check_path, simulate
from ..model.robot import Robot, check_positive
from ..model.robot_file import RobotSpec, load_robot
from ..model.trajectory import REST_FRACTION, SampledLengths, SampledPath, Trajectory, at_rest, from_spec
from .report import intervals, json_text

if TYPE_CHECKING:
    from ..plotting.style import FigureOptions
    from .compensation import PathLengths

log = logging.getLogger(__name__)

ALL_LAWS = tuple(LAWS)
DEFAULT_DAMPING_HZ = 2.0  # dyn. Sec. 4.3: the illustrative robot oscillates between 1 and 2 Hz


@dataclass
class Run:
    """One law's simulation. `E_source`, `c_source`: where the modulus and the damping came from;
    `path`: the check of the desired path (`path_report`, the same for every run of a `run_laws` call)."""

    law: str
    E: np.ndarray
    c: np.ndarray
    result: SimulationResult
    wall_s: float
    notes: list[str] = field(default_factory=list)
    E_source: str = ""
    c_source: str = ""
    unilateral: bool = False
    path: dict | None = None
    inputs: str = "rigid"  # "rigid": l_ref = |p_d - b_i|; "compensated": compensated_motion.Compensated


def resolve_trajectory(spec: RobotSpec, kind: str | None) -> tuple[str, Trajectory]:
    if kind is None:
        if not spec.trajectories:
            raise ValueError(f"robot {spec.robot.name!r} has no default trajectory; give --trajectory")
        kind = "helix" if "helix" in spec.trajectories else next(iter(spec.trajectories))
    if kind not in spec.trajectories:
        raise ValueError(
            f"robot {spec.robot.name!r} defines no {kind!r} trajectory; it has {sorted(spec.trajectories)}"
        )
    return kind, from_spec(kind, spec.trajectories[kind])


def read_trajectory_csv(path, robot: Robot) -> tuple[Trajectory, list[str]]:
    """A trajectory from a CSV file with a header line: `t,x,y,z` (platform positions, s and m; the winch
    inputs are the rigid inverse model's length rates along the interpolated path) or `t,l1,...,lm`
    (commanded cable lengths, m, one column per cable; `p_d` is their rigid forward kinematics); for a
    rigid-body platform `t,x,y,z,roll,pitch,yaw` (poses, m and degrees; the inputs the rigid inverse
    kinematics' length rates to the attachment points). Lines
    starting with `#` and blank lines are skipped. Checks: the header, the column count of every row,
    finite numbers, strictly increasing `t`, positive lengths. Returns the trajectory (a C2 cubic spline
    through the samples, `trajectory.SampledPath` / `SampledLengths`) and notes on what is assumed: a
    time shift when `t` does not start at 0, whether the path starts and ends at rest."""
    path = Path(path)
    name = f"--trajectory-csv {path}"
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise ValueError(f"{name}: file not found") from None
    rows = [
        (k, r) for k, r in enumerate(csv.reader(text.splitlines()), start=1)
        if r and any(c.strip() for c in r) and not r[0].lstrip().startswith("#")
    ]
    if not rows:
        raise ValueError(f"{name}: empty file (expected a header t,x,y,z or t,l1,...,lm)")
    m = robot.n_cables
    header = [c.strip().lower() for c in rows[0][1]]
    xyz, lengths = ["t", "x", "y", "z"], ["t", *(f"l{i + 1}" for i in range(m))]
    if robot.rigid_body:
        xyz = ["t", "x", "y", "z", "roll", "pitch", "yaw"]
        if header != xyz:
            raise ValueError(f"{name}: header {','.join(header)!r} (line {rows[0][0]}): expected "
                             "'t,x,y,z,roll,pitch,yaw' (poses, m and degrees) for the rigid-body platform "
                             f"of robot {robot.name!r}")
    elif header not in (xyz, lengths):
        raise ValueError(
            f"{name}: header {','.join(header)!r} (line {rows[0][0]}): expected 't,x,y,z' (positions, m) or "
            f"'{','.join(lengths)}' (the lengths of the {m} cables of robot {robot.name!r}, m)"
        )
    data = []
    for k, r in rows[1:]:
        if len(r) != len(header):
            raise ValueError(f"{name}: line {k} has {len(r)} columns, the header {len(header)}")
        try:
            vals = [float(c) for c in r]
        except ValueError:
            raise ValueError(f"{name}: line {k}: expected numbers, got {','.join(r)!r}") from None
        if not all(np.isfinite(vals)):
            raise ValueError(f"{name}: line {k}: numbers must be finite, got {','.join(r)!r}")
        data.append(vals)
    if len(data) < 2:
        raise ValueError(f"{name}: need at least 2 rows of samples, got {len(data)}")
    a = np.asarray(data)
    t, y = a[:, 0], a[:, 1:]
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        raise ValueError(
            f"{name}: t must increase strictly; it goes from {t[bad[0]]:g} to {t[bad[0] + 1]:g} s at sample "
            f"{bad[0] + 2}"
        )
    if header == lengths and np.any(y <= 0):
        raise ValueError(f"{name}: cable lengths must be > 0 m")
    what = ("poses" if robot.rigid_body else "positions") if header == xyz else "cable lengths"
    notes = [
        f"trajectory from {path} ({len(t)} samples of {what} over {t[0]:g}..{t[-1]:g} s), interpolated by a "
        "C2 cubic spline; the winch inputs are its length rates"
    ]
    if t[0] != 0.0:
        notes.append(f"the CSV times start at {t[0]:g} s: shifted by {-t[0]:g} s, so the motion starts at 0")
        t = t - t[0]
    r0, r1, v0, v1, peak = at_rest(t, y)
    unit = "m/s"
    if r0:
        notes.append(
            f"the CSV path starts at rest ({v0:.3g} {unit} over its first interval, <= "
            f"{100 * REST_FRACTION:g} % of its peak {peak:.3g} {unit}): its spline starts with zero velocity"
        )
    else:
        notes.append(
            f"the CSV path does not start at rest ({v0:.3g} {unit} over its first interval, peak {peak:.3g} "
            f"{unit}): the simulation starts at rest at the static equilibrium at its first pose, so the "
            "platform lags behind at first"
        )
    if not r1:
        notes.append(
            f"the CSV path does not end at rest ({v1:.3g} {unit} over its last interval): after its last "
            "sample the commanded pose holds still (the winches stop dead)"
        )
    if header == xyz:
        return SampledPath.from_samples(t, y), notes
    guess = 0.5 * (np.asarray(robot.frame_min) + np.asarray(robot.frame_max))
    return SampledLengths.from_samples(t, y, guess), notes


def _vec(x) -> str:
    return "(" + ", ".join(f"{v:.4g}" for v in np.asarray(x)) + ")"


def path_report(robot: Robot, check: PathCheck, kind: str) -> dict:
    """What `dynamics.check_path` found, JSON-ready: one flag per check, the times where each fails
    (`problems`), `ok` and a one-line `status`, and `notes` (one sentence per problem)."""
    ts = np.asarray(check.ts)
    p = np.asarray(check.p_d)
    T = np.asarray(check.T_static)
    lo, hi = np.asarray(robot.frame_min), np.asarray(robot.frame_max)
    tmin, tmax = np.asarray(robot.tension_min), np.asarray(robot.tension_max)
    window = (f"{tmin[0]:g}..{tmax[0]:g} N" if np.all(tmin == tmin[0]) and np.all(tmax == tmax[0])
              else f"{tmin.tolist()}..{tmax.tolist()} N")
    flags = {
        "defined": np.asarray(check.defined),
        "reachable": np.asarray(check.reachable),
        "inside_frame": np.asarray(check.inside),
        "static_tensions_in_window": np.asarray(check.in_window),
    }
    what = {
        "defined": "the desired path is not defined (non-finite pose or lengths)",
        "reachable": "the commanded lengths are not reachable by any pose",
        "inside_frame": f"the desired path leaves the frame {_vec(lo)}..{_vec(hi)} m",
        "static_tensions_in_window": (
            f"the static tensions on the desired path leave the tension window {window}"
        ),
    }
    problems, notes = [], []
    for key, good in flags.items():
        if key != "defined" and not np.all(flags["defined"]):
            continue  # the other checks mean nothing where the pose is not defined
        for a, b in intervals(ts, ~good):
            problems.append({"check": key, "t_start_s": float(ts[a]), "t_end_s": float(ts[b])})
            at = f"first at t = {ts[a]:.4g} s, p_d = {_vec(p[a])} m"
            if key == "reachable":
                at += f", the lengths missed by {np.max(np.asarray(check.residual)[a:b + 1]):.3g} (relative)"
            if key == "static_tensions_in_window":
                at += (f", T = {_vec(T[a])} N" if robot.n_cables == 3
                       else ": no tensions in the window balance the weight")
            notes.append(f"{what[key]} during t = {ts[a]:.4g}..{ts[b]:.4g} s ({at})")
    failed = [key for key, good in flags.items() if not np.all(good)]
    ok = not failed
    status = "ok" if ok else "; ".join(what[k].removeprefix("the ") for k in failed)
    # with more than three cables the tensions of an infeasible pose are no solution: leave them out
    finite_T = (T[np.all(np.isfinite(T), axis=1)] if robot.n_cables == 3
                else T[flags["static_tensions_in_window"]])
    return {
        "trajectory": kind,
        "checked_poses": int(len(ts)),
        "t_start_s": float(ts[0]),
        "t_end_s": float(ts[-1]),
        **{key: bool(np.all(good)) for key, good in flags.items()},
        "ok": ok,
        "status": status,
        "frame_m": [lo.tolist(), hi.tolist()],
        "tension_window_N": [tmin.tolist(), tmax.tolist()],
        "static_tension_N": {
            "min": float(finite_T.min()) if finite_T.size else None,
            "max": float(finite_T.max()) if finite_T.size else None,
        },
        "problems": problems,
        "notes": [f"path check: {n}" for n in notes],
    }


def check_trajectory(robot: Robot, traj: Trajectory, ts, kind: str) -> dict:
    """`check_path` on every output time, before integrating; a clear error where the path is not
    defined, a warning where it is not ok."""
    check = check_path(robot, traj, ts)
    report = path_report(robot, check, kind)
    if not report["defined"]:
        bad = np.flatnonzero(~np.asarray(check.defined))
        k = int(bad[0])
        raise ValueError(
            f"trajectory {kind!r}: the desired path is not defined at t = {float(ts[k]):.4g} s (p_d = "
            f"{np.asarray(check.p_d)[k].tolist()}, lengths {np.asarray(check.lengths)[k].tolist()}); "
            f"{len(bad)} of {len(ts)} output times"
        )
    for n in report["notes"]:
        log.warning(n)
    return report


def _moduli_text(E: np.ndarray, unit: str) -> str:
    E = np.asarray(E)
    return f"{E[0]:.6g} {unit}" if np.all(E == E[0]) else f"[{', '.join(f'{x:.6g}' for x in E)}] {unit}"


def _tension_notes(res: SimulationResult, unilateral: bool) -> list[str]:
    """Pushing cables of a bilateral law (and how to avoid them); slack cables of a unilateral one."""
    ts = np.asarray(res.ts)
    T = np.asarray(res.tension)
    slack = np.asarray(res.slack)
    if not np.all(np.isfinite(T)) or not slack.any():
        return []
    cables = [i + 1 for i in range(T.shape[1]) if slack[:, i].any()]
    n = sum(len(intervals(ts, slack[:, i])) for i in range(T.shape[1]))
    if unilateral:
        return [f"cable(s) {cables} go slack (T = 0) in {n} interval(s) of the run (see slack_intervals)"]
    k, i = np.unravel_index(np.argmin(T), T.shape)
    return [
        f"bilateral law: the tensions go down to {T[k, i]:.1f} N (cable {i + 1} at t = {ts[k]:.4g} s): "
        f"cable(s) {cables} push in {n} interval(s) (see slack_intervals), which a cable cannot do; "
        "rerun with --unilateral (unilateral=True: T = max(T, 0), the cables go slack instead)"
    ]


def run_laws(
    spec: RobotSpec,
    laws: tuple[str, ...] = ALL_LAWS,
    *,
    trajectory: str | None = None,
    E: float | None = None,
    E_dma_hz: float | None = None,
    damping_hz: float = DEFAULT_DAMPING_HZ,
    unilateral: bool = False,
    n_out: int = 501,
    settle_s: float = 1.0,
    rtol: float = 1e-8,
    atol: float = 1e-10,
    trajectory_csv: str | Path | None = None,
    compensate: str | bool | None = None,
    compensate_E=None,
) -> tuple[str, Trajectory, list[Run]]:
    """Simulate each law on the robot; validation of every argument happens here, before jit.

    `trajectory` names a trajectory of the robot file; `trajectory_csv` reads one from a CSV file
    instead (`read_trajectory_csv`; the kind is then `"csv"`). The whole desired path is checked at the
    output times before integrating (`path_report`, in every run's `path`); a path that is not defined
    is an error. Each run says where its modulus and damping came from (`E_source`, `c_source`, notes).
    `compensate` (`"dynamic"` or True, `"static"`): each law also runs with compensated inputs
    (`compensated_motion.Compensated`: the same `p_d`, `l_ref` such that the law's static tensions at
    `p_d` give the desired acceleration, or with `"static"` balance the weight only), right after its
    rigid run (`Run.inputs == "compensated"`); see `compare_inputs`. `compensate_E`: the modulus the
    compensation assumes (default: the simulated robot's), to see what a modulus error leaves."""
    if compensate is True:
        compensate = "dynamic"
    if compensate not in (None, False, *COMPENSATIONS):
        raise ValueError(f"compensate: expected one of {COMPENSATIONS}, got {compensate!r}")
    if compensate_E is not None:
        check_positive("compensate_E", compensate_E)
    for name in laws:
        make_law(name)  # raises on an unknown name
    if len(set(laws)) != len(laws):
        raise ValueError(f"law: each tension law at most once, got {list(laws)}")
    if E is not None and E_dma_hz is not None:
        raise ValueError("give either E or E_dma_hz, not both")
    if E is not None and not (np.isfinite(E) and E > 0):
        raise ValueError(f"E: the modulus must be finite and > 0 Pa, got {E}")
    if not (np.isfinite(rtol) and rtol >= 0 and np.isfinite(atol) and atol > 0):
        raise ValueError(f"rtol/atol: need finite rtol >= 0 and atol > 0, got rtol={rtol}, atol={atol}")
    undamped = not np.any(np.asarray(spec.robot.damping))
    needs_table = E_dma_hz is not None or ("log-damped" in laws and undamped)
    if needs_table and spec.robot.area_kind != "metallic":
        raise ValueError(
            "E_dma_hz/log-damped: Table 1's E' and c are on the metallic area A_c; this robot's cable area "
            f"is {spec.robot.area_kind!r} (give its damping_pa_s and --E on that area instead)"
        )
    if n_out < 2:
        raise ValueError(f"n_out: need at least 2 output times, got {n_out}")
    if trajectory is not None and trajectory_csv is not None:
        raise ValueError("give either trajectory or trajectory_csv, not both")
    robot = spec.robot
    if trajectory_csv is not None:
        kind = "csv"
        traj, traj_notes = read_trajectory_csv(trajectory_csv, robot)
    else:
        kind, traj = resolve_trajectory(spec, trajectory)
        traj_notes = []
    t_end = traj.duration + (settle_s if kind == "trapezoid" else 0.0)
    ts = jnp.linspace(0.0, t_end, n_out)
    path = check_trajectory(robot, traj, ts, kind)
    path["notes"] = traj_notes + path["notes"]
    base_notes = []
    file_E = f"robot file {spec.robot.name!r}, [cable] E_pa"
    E_src, c_src = file_E, f"robot file {spec.robot.name!r}, [cable] damping_pa_s"
    if E is not None:
        robot = robot.with_modulus(E)
        E_src = "given (--E)"
    if E_dma_hz is not None:
        robot = robot.with_modulus(float(material.storage_modulus(E_dma_hz)))
        robot = robot.with_damping(float(material.damping_coefficient(E_dma_hz)))
        E_src = f"E'({E_dma_hz:g} Hz) of dyn. Table 1 (DMA, log-linear interpolation; --E-dma)"
        c_src = f"c({E_dma_hz:g} Hz) of dyn. Table 1 (DMA, log-linear interpolation; --E-dma)"
        base_notes.append(f"E' and c from dyn. Table 1 at {E_dma_hz} Hz (log-linear interpolation)")
    runs = []
    for name in laws:
        r, notes, e_src, d_src = robot, list(base_notes), E_src, c_src
        if name == "log-damped" and not np.any(np.asarray(r.damping) > 0):
            was = _moduli_text(np.asarray(r.E), "Pa")
            fc = float(damping_hz)
            c = float(material.damping_coefficient(fc))
            r = r.with_damping(c)
            d_src = f"c({fc:g} Hz) of dyn. Table 1 (DMA; the robot has no damping; --damping-hz)"
            if E is None:  # as dyn. Sec. 4.3: the dynamic modulus E' with its c
                r = r.with_modulus(float(material.storage_modulus(fc)))
                e_src = f"E'({fc:g} Hz) of dyn. Table 1 (DMA; with c at --damping-hz)"
                notes.append(
                    f"log-damped: the robot has no damping, so E and c come from dyn. Table 1 at {fc:g} Hz "
                    f"(as dyn. Sec. 4.3): E = E'({fc:g} Hz) = {_moduli_text(np.asarray(r.E), 'Pa')} replaces "
                    f"{was} ({E_src}), c = {c:.4g} Pa.s"
                )
            else:
                notes.append(
                    f"log-damped: the robot has no damping, so c = {c:.4g} Pa.s comes from dyn. Table 1 at "
                    f"{fc:g} Hz; E stays the given {was} (not E'({fc:g} Hz) = "
                    f"{float(material.storage_modulus(fc)):.6g} Pa)"
                )
        law = make_law(name, unilateral=unilateral)
        for inputs in ("rigid", "compensated") if compensate else ("rigid",):
            comp = None
            if inputs == "compensated":
                model = None if compensate_E is None else r.with_modulus(compensate_E)
                comp = Compensated(traj, law, inertia=compensate == "dynamic", model=model)
            res, wall = _simulate(r, traj, law, ts, rtol, atol, compensated=comp)
            run_notes = list(notes) + ([compensated_note(compensate, compensate_E)] if comp else [])
            run_notes += _tension_notes(res, unilateral)
            runs.append(Run(name, np.asarray(r.E), np.asarray(r.damping), res, wall, run_notes,
                            E_source=e_src, c_source=d_src, unilateral=unilateral, path=path, inputs=inputs))
    return kind, traj, runs


COMPENSATIONS = ("dynamic", "static")
"""`run_laws(compensate=...)`: the compensated inputs' target tensions: those of the desired acceleration
(inverse dynamics feedforward) or of the weight only (quasi-static)."""


def compensated_note(kind: str, E=None) -> str:
    what = {
        "dynamic": "the tension distribution that gives the platform the desired acceleration p_d''(t) at "
        "p_d(t) (inverse dynamics feedforward)",
        "static": "the static tension distribution at p_d(t) (quasi-static: the weight only)",
    }[kind]
    model = "" if E is None else f", computed for E = {np.ravel(E).tolist()} Pa, not the simulated modulus"
    return (f"compensated inputs ({kind}): l_ref(t) such that the law's static tension at |p_d(t) - b_i| is "
            f"{what} (compensated_motion.Compensated{model}); the same p_d and initial state as the rigid "
            "run")


def _simulate(robot: Robot, traj: Trajectory, law, ts, rtol, atol, *, compensated: Trajectory | None = None):
    """One compiled simulation and its wall time; `compensated`: the inputs to use instead of `traj`'s
    (`compensated_motion.Compensated`, whose `desired_residual` is the inversion's residual)."""
    inputs = traj if compensated is None else compensated
    log.info("simulating %s%s (tracing, and compiling unless the cache holds it) ...", law_name(law),
             " with compensated inputs" if compensated is not None else "")
    t0 = time.perf_counter()
    # the catalogue's program of this trajectory and law (declared once, loaded untraced by a later run)
    res = jax.block_until_ready(simulate(robot, inputs, law, ts, rtol=rtol, atol=atol))
    wall = time.perf_counter() - t0
    log.info("simulated %s in %.1f s", law_name(law), wall)
    return res, wall



def slack_intervals(ts: np.ndarray, slack: np.ndarray) -> list[dict]:
    """Maximal runs of saved times where a cable's bilateral tension is <= 0."""
    return [
        {"cable": i, "t_start_s": float(ts[a]), "t_end_s": float(ts[b])}
        for i in range(slack.shape[1])
        for a, b in intervals(ts, slack[:, i])
    ]


def tracking_error(result: SimulationResult) -> dict:
    """The tracking error `p - p_d` in mm: its largest magnitude (`max`) and its RMS over the output
    times (`rms`), per axis and of the norm."""
    err = np.asarray(result.error) * 1e3
    norm = np.linalg.norm(err, axis=1)
    stat = {"max": lambda x: float(np.max(np.abs(x))), "rms": lambda x: float(np.sqrt(np.mean(x**2)))}
    return {k: {"x": f(err[:, 0]), "y": f(err[:, 1]), "z": f(err[:, 2]), "norm": f(norm)}
            for k, f in stat.items()}


def summarise(spec: RobotSpec, kind: str, run: Run) -> dict:
    r = run.result
    ts = np.asarray(r.ts)
    err = np.asarray(r.error) * 1e3
    freq = np.asarray(r.frequency_hz)
    track = tracking_error(r)
    return {
        "robot": spec.robot.name,
        "distribution": spec.robot.distribution_name,
        "trajectory": kind,
        "law": run.law,
        "inputs": run.inputs,
        "unilateral": run.unilateral,
        "E_pa": run.E.tolist(),
        "E_source": run.E_source,
        "c_pa_s": run.c.tolist(),
        "c_source": run.c_source,
        "area_m2": np.asarray(spec.robot.area).tolist(),
        "area_kind": spec.robot.area_kind,
        "T0_N": np.asarray(r.T0).tolist(),
        "l0_m": np.asarray(r.l0).tolist(),
        "max_error_mm": track["max"],
        "rms_error_mm": track["rms"],
        "final_error_mm": err[-1].tolist(),
        "max_elongation_mm": (np.max(np.abs(np.asarray(r.elongation)), axis=0) * 1e3).tolist(),
        "max_strain": np.max(np.abs(np.asarray(r.strain)), axis=0).tolist(),
        "min_tension_N": float(np.min(np.asarray(r.tension))),
        "max_tension_N": float(np.max(np.asarray(r.tension))),
        "slack": bool(np.any(np.asarray(r.slack))),
        "slack_intervals": slack_intervals(ts, np.asarray(r.slack)),
        "natural_frequency_hz": {
            "t0": freq[0].tolist(),
            "min": float(freq.min()),
            "max": float(freq.max()),
        },
        "solver": {
            "steps": int(r.num_steps),
            "accepted": int(r.num_accepted),
            "rejected": int(r.num_rejected),
            "status": int(r.status),
            "ok": bool(r.ok),
            "equilibrium_feasible": bool(r.equilibrium_feasible),
            "inputs_reachable": bool(r.reachable),
        },
        "t_end_s": float(ts[-1]),
        "wall_s": run.wall_s,
        "notes": run.notes,
    }


def compare(a: Run, b: Run) -> dict:
    """Differences of run `a` relative to run `b`, measured the way the dynamics paper quotes them.

    Elongation: the largest `|r_a - r_b|` per cable and, at that instant, its share of `|r_b|` (the paper's
    "x % of the global instantaneous elongation"); tracking error: the largest `|e_a - e_b|` per axis and its
    share of the largest `|e_b|` on that axis.
    """
    ra, rb = np.asarray(a.result.elongation), np.asarray(b.result.elongation)
    ea, eb = np.asarray(a.result.error), np.asarray(b.result.error)
    ts = np.asarray(a.result.ts)
    d = np.abs(ra - rb)
    k = np.argmax(d, axis=0)
    cols = np.arange(d.shape[1])
    de = np.abs(ea - eb)
    return {
        "law": a.law,
        "reference": b.law,
        "elongation_diff_mm": (d[k, cols] * 1e3).tolist(),
        "elongation_diff_at_s": ts[k].tolist(),
        "elongation_diff_pct_of_instantaneous": (100 * d[k, cols] / np.abs(rb[k, cols])).tolist(),
        "elongation_diff_pct_of_max": (100 * d[k, cols] / np.abs(rb).max(axis=0)).tolist(),
        "error_diff_mm": (de.max(axis=0) * 1e3).tolist(),
        "error_diff_pct_of_max_error": (100 * de.max(axis=0) / np.abs(eb).max(axis=0)).tolist(),
    }


def compare_inputs(compensated: Run, rigid: Run) -> dict:
    """One law's tracking error with compensated inputs beside its rigid run's (`tracking_error`: max and
    RMS, per axis and of the norm, mm), the ratio of the largest error norms, and `compare`'s largest
    differences (`error_diff_mm` per axis: what the compensation changed, the quasi-static sag first)."""
    c, r = tracking_error(compensated.result), tracking_error(rigid.result)
    diff = compare(compensated, rigid)
    return {
        "law": rigid.law,
        "rigid_error_mm": r,
        "compensated_error_mm": c,
        "max_norm_ratio": c["max"]["norm"] / r["max"]["norm"] if r["max"]["norm"] > 0 else None,
        "error_diff_mm": diff["error_diff_mm"],
        "elongation_diff_mm": diff["elongation_diff_mm"],
    }


def write_outputs(
    out: Path,
    spec: RobotSpec,
    kind: str,
    runs: list[Run],
    *,
    figures: bool = True,
    options: FigureOptions | None = None,
    path_lengths: PathLengths | None = None,
) -> dict:
    """`summary.json` (`path`: the check of the desired path; `notes`: what it and the trajectory file
    say; `runs`: `summarise` of each run with rigid inputs, with its own `notes`; `comparisons`; with
    compensated runs, `compensated_runs` and `compensation`: `compare_inputs` per law), `timeseries.npz`
    (`<law>/<field>`, compensated runs `compensated/<law>/<field>`) and the figures in `options.format`
    at `options.dpi` (default `FigureOptions()`: png; `summary["figures"]`: their file names).
    `path_lengths` (`studies.compensation.along_trajectory`): the full catenary model's compensated
    lengths along the path, in `static_compensation` and `compensated_lengths.*`."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = runs[0].path
    summary = {"notes": [] if path is None else list(path["notes"])}
    if path is not None:
        summary["path"] = {k: v for k, v in path.items() if k != "notes"}
    rigid = [r for r in runs if r.inputs == "rigid"]
    comp = [r for r in runs if r.inputs == "compensated"]
    summary["runs"] = [summarise(spec, kind, run) for run in rigid]
    by = {r.law: r for r in rigid}
    ref = by.get("log")
    if ref is not None:
        summary["comparisons"] = [
            compare(r, ref) for r in rigid if r.law in ("linear-frozen", "linear-current")
        ]
    if comp:
        summary["compensated_runs"] = [summarise(spec, kind, run) for run in comp]
        summary["compensation"] = [compare_inputs(c, by[c.law]) for c in comp if c.law in by]
    arrays = {"ts": np.asarray(runs[0].result.ts)}
    for run in runs:
        prefix = run.law if run.inputs == "rigid" else f"{run.inputs}/{run.law}"
        for key in ("p", "p_d", "error", "tension", "elongation", "strain", "slack", "frequency_hz"):
            arrays[f"{prefix}/{key}"] = np.asarray(getattr(run.result, key))
    np.savez(out / "timeseries.npz", **arrays)
    if path_lengths is not None:
        from . import compensation

        title = f"{spec.robot.name}, {kind}: compensated (full catenary model) minus rigid lengths"
        summary["static_compensation"] = compensation.write(out, path_lengths, title=title, figures=figures,
                                                            options=options)
    if figures:
        from ..plotting import dynamics_figures
        from ..plotting.style import FigureOptions

        options = FigureOptions() if options is None else options
        drawn = dynamics_figures(out, spec.robot.name, kind, runs, options=options)
        summary["figures"] = [p.name for p in drawn]
        if path_lengths is not None:
            summary["figures"].append(summary["static_compensation"]["figure"])
    (out / "summary.json").write_text(json_text(summary))
    return summary


def default_study(out: Path, *, options: FigureOptions | None = None, distribution=None) -> dict:
    """The README's main job: the dynamics paper's illustrative helix with every tension law (figures
    in `options.format` at `options.dpi`); `distribution`: the tension distribution of the initial
    equilibria (`Robot.with_distribution`; illustrative3's three cables have one solution whatever it
    is)."""
    spec = load_robot("illustrative3")
    if distribution is not None:
        spec = dataclasses.replace(spec, robot=spec.robot.with_distribution(distribution))
    kind, _, runs = run_laws(spec, ALL_LAWS, trajectory="helix")
    return write_outputs(out, spec, kind, runs, options=options)


def report_lines(summary: dict) -> list[str]:
    """What the CLI prints besides the table of `cli.common.finish_dynamics`: the modulus and damping of
    each run and where they came from, the path check, and every note."""
    lines = []
    path = summary.get("path")
    if path is not None:
        lines.append(
            f"path check ({path['trajectory']}, {path['checked_poses']} poses over {path['t_start_s']:g}.."
            f"{path['t_end_s']:g} s: reachable, inside the frame, static tensions in the window): "
            + path["status"]
        )
    lines += [f"note: {n}" for n in summary.get("notes", [])]
    for run in summary["runs"]:
        lines.append(
            f"{run['law']}: E = {_moduli_text(run['E_pa'], 'Pa')} ({run['E_source']}); "
            f"c = {_moduli_text(run['c_pa_s'], 'Pa.s')} ({run['c_source']})"
        )
        lines += [f"note ({run['law']}): {n}" for n in run["notes"]]
    for run in summary.get("compensated_runs", []):
        lines += [f"note ({run['law']}, compensated inputs): {n}" for n in run["notes"]]
    lines += compensation_lines(summary)
    return lines


def compensation_lines(summary: dict) -> list[str]:
    """The tracking error with compensated inputs beside the rigid one (`compensation`), each compensated
    run's solver, and the full catenary model's compensated lengths along the path (`static_compensation`)."""

    def axes(e: dict) -> str:
        return f"{e['norm']:.4g} (x {e['x']:.3g}, y {e['y']:.3g}, z {e['z']:.3g})"

    lines = []
    ok = {r["law"]: r["solver"]["ok"] for r in summary.get("compensated_runs", [])}
    for c in summary.get("compensation", []):
        r, k = c["rigid_error_mm"], c["compensated_error_mm"]
        lines += [
            f"{c['law']}: tracking error max |e| {axes(r['max'])} mm rigid -> {axes(k['max'])} mm "
            f"compensated inputs (solver ok {ok.get(c['law'])})",
            f"{c['law']}: tracking error RMS {axes(r['rms'])} mm rigid -> {axes(k['rms'])} mm "
            "compensated inputs",
        ]
    st = summary.get("static_compensation")
    if st is not None:
        d = st["delta_mm"]
        what = "no pose converged"
        if d is not None:
            ranges = zip(d["min_per_cable"], d["max_per_cable"], strict=True)
            what = "L_T - L_rigid per cable " + ", ".join(f"{a:.2f}..{b:.2f}" for a, b in ranges) + " mm"
        flags = "; ".join(f"{f['status']} at {f['from']:.4g}..{f['to']:.4g}" for f in st["flagged"])
        lines.append(
            f"compensated lengths along the path ({st['model']}, {st['dead_length']} dead length, "
            f"{st['poses']} poses): {what}" + (f"; flagged: {flags} ({st['parameter']})" if flags else "")
        )
    return lines
