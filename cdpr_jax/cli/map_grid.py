"""`cdpr-jax map`: Delta p_n (and with `--worst-case` Delta p_max, delta p) and the accessible static
workspace over a grid, in resumable chunks (`workspace.statics_map`, `workspace.worst_case_map`). With
`--worst-case --compensate` also the worst case with the compensated commanded lengths
(`compensation.compensate`) beside the rigid inverse model's: the `_comp` fields, the statistics of both
(`workspace.summarise_compensation`, summary key `compensation`) and a figure of both on one colour scale
with their ratio (`plotting.maps.compensation_figure`).

Before anything is computed: `--grid` is NX,NY,NZ (with `--plane`: NX,NY), integers >= 1; `--bounds` a box
with X0 < X1, Y0 < Y1, Z0 < Z1 inside the frame; `--plane` a finite height in the frame's z range; and the
map must fit in memory (`workspace.map_estimate`, printed at INFO level with a rough time). The run holds
the output directory's lock (`engine.dir_lock`): a second run into the same directory fails at once. The
chunks on disk are checked on resume (`engine.run_chunked`); with `--scheduler` or `--dask-workers` the
others are the tasks of a dask cluster (`engine.executors.DaskExecutor`), written here as they arrive;
`map.npz` and `summary.json` are written atomically once the map is complete (`summary.json` last).

Exit status: 0; 1 when solves did not converge (the compensation's included), or when no pose of the grid
is accessible (the map and its summary are written, the figures skipped: a map of nothing is not what was
asked for); 2 for bad arguments (`--compensate` without `--worst-case`), a directory another run is
writing, or a map too large for the memory.
"""

from __future__ import annotations

import argparse
import logging
import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .common import (
    box_from_args,
    executor_from_args,
    figure_options,
    json_text,
    parse_floats,
    problem,
    report_failures,
    robot_with_moduli,
    use_agg,
)
from .options import DEFAULT_OUT, cluster_args, figure_args, modulus_box_args, orientation_arg, statics_args

if TYPE_CHECKING:
    from ..model.robot import Robot


HELP = "Delta p_n and the accessible static workspace over a grid"
"""The one-line help of `cdpr-jax map` (also its description)."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of `cdpr-jax map` (no JAX: `--help` does not import it)."""
    statics_args(p)
    p.add_argument("--grid", required=True, metavar="NX,NY[,NZ]", help="grid points per axis")
    p.add_argument(
        "--bounds",
        default=None,
        metavar="X0,X1,Y0,Y1,Z0,Z1",
        help="grid box (m) (default: the robot's frame)",
    )
    p.add_argument(
        "--plane",
        type=float,
        default=None,
        metavar="Z",
        help="a horizontal plane at this height (m) (default: off, a 3-D grid)",
    )
    orientation_arg(p, "the map adds its orientation error dtheta_n_deg (and with --worst-case "
                    "dtheta_max_deg)")
    p.add_argument(
        "--orientation-box",
        default=None,
        metavar="DROLL,DPITCH,DYAW",
        help="the orientation workspace instead: at each grid position, the fraction of the roll/pitch/yaw "
        "box +- these half-widths (degrees) whose poses are accessible, and the total-orientation "
        "workspace (all of them); a rigid-body platform (default: off)",
    )
    p.add_argument("--orientation-n", type=int, default=5, metavar="N",
                   help="with --orientation-box: orientations a side of the box (N^3 a position)")
    p.add_argument("--chunk", type=int, default=4096, help="poses per jitted call (and per saved chunk)")
    p.add_argument(
        "--worst-case",
        action="store_true",
        help="also Delta p_max and delta p over the modulus box (with --plane: Delta p_z min and max too)",
    )
    p.add_argument(
        "--compensate",
        action="store_true",
        help="with --worst-case: also the worst case with the compensated cable lengths (the lengths that "
        "put the platform at each pose under the nominal moduli, as `compensate`), beside the rigid inverse "
        "model's: fields *_comp_mm, the compensation's check comp_residual_mm, its statistics in the "
        "summary and figures of both side by side",
    )
    modulus_box_args(p)
    cluster_args(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-figures", action="store_true", help="write no figures")
    figure_args(p)
    p.add_argument(
        "--out",
        default=DEFAULT_OUT["map"],
        help="output directory (a map made there with the same arguments resumes)",
    )


log = logging.getLogger(__name__)


def grid_counts(text: str, plane: bool) -> tuple[int, int, int]:
    """`--grid` as `(nx, ny, nz)`: 3 integers >= 1, or 2 with `--plane` (`nz = 1`); nothing truncated."""
    want = 2 if plane else 3
    parts = text.split(",")
    form = "NX,NY (with --plane)" if plane else "NX,NY,NZ (NX,NY with --plane)"
    if len(parts) != want:
        raise ValueError(f"--grid: expected {form}, {want} integers, got {len(parts)} values in {text!r}")
    try:
        counts = [int(v) for v in parts]
    except ValueError:
        raise ValueError(f"--grid: grid counts are integers >= 1, got {text!r}") from None
    if any(n < 1 for n in counts):
        raise ValueError(f"--grid: grid counts are integers >= 1, got {text!r}")
    return (counts[0], counts[1], 1) if plane else (counts[0], counts[1], counts[2])


def grid_box(robot: Robot, args) -> np.ndarray:
    """The grid box `[[x0, x1], [y0, y1], [z0, z1]]` from `--bounds` (default the frame) and `--plane`."""
    from ..accuracy.maps import frame_bounds

    lo, hi = np.asarray(robot.frame_min), np.asarray(robot.frame_max)
    z = args.plane
    if z is not None and not (math.isfinite(z) and lo[2] - 1e-9 <= z <= hi[2] + 1e-9):
        raise ValueError(
            f"--plane: expected a finite height in the frame's z range {lo[2]:g}..{hi[2]:g} m, got {z}"
        )
    if args.bounds is None:
        bounds = frame_bounds(robot)
    else:
        bounds = np.asarray(parse_floats(args.bounds, "--bounds", 6)).reshape(3, 2)
        if np.any(bounds[:, 0] >= bounds[:, 1]):
            raise ValueError(f"--bounds: need X0 < X1, Y0 < Y1, Z0 < Z1, got {args.bounds!r}")
    if args.plane is not None:
        bounds = bounds.copy()
        bounds[2] = (args.plane, args.plane)
    if np.any(bounds[:, 0] < lo - 1e-9) or np.any(bounds[:, 1] > hi + 1e-9):
        raise ValueError(
            f"--bounds/--plane: the grid {bounds.tolist()} leaves the frame {lo.tolist()}..{hi.tolist()}"
        )
    return bounds


def map_points(robot: Robot, args) -> tuple[np.ndarray, tuple[int, int, int], np.ndarray]:
    """The grid's poses, its shape and box, checked; refused (before the grid is built) where the map
    would not fit in memory."""
    from ..accuracy.maps import box_grid, map_estimate

    shape = grid_counts(args.grid, args.plane is not None)
    bounds = grid_box(robot, args)
    if args.chunk < 1:
        raise ValueError(f"--chunk: must be >= 1, got {args.chunk}")
    if args.compensate and not args.worst_case:
        raise ValueError("--compensate: needs --worst-case (it adds the compensated worst case beside the "
                         "rigid one)")
    objectives = (3 if args.plane is not None else 1) if args.worst_case else 0
    estimate = map_estimate(robot, math.prod(shape), chunk=args.chunk, objectives=objectives,
                            commanded=commanded(args))
    if not estimate.fits:
        raise ValueError(
            f"--grid {args.grid}: the map of {estimate.rows} poses needs about {estimate.memory / 1e9:.3g} "
            f"GB of memory, more than the {estimate.available / 1e9:.3g} GB available: refused before "
            "starting (a coarser --grid, a smaller --bounds box or a --plane; or several maps)"
        )
    if getattr(args, "orientation_box", None) is not None:
        if args.worst_case or args.orientation is not None:
            raise ValueError("--orientation-box: the orientation workspace takes no --worst-case or "
                             "--orientation (it samples the orientations itself)")
        return box_grid(bounds, shape), shape, bounds
    return with_orientation(robot, box_grid(bounds, shape), args.orientation), shape, bounds


def with_orientation(robot: Robot, pts: np.ndarray, text: str | None) -> np.ndarray:
    """The grid's positions as the robot's poses: a point mass's as they are, a rigid body's at the constant
    orientation `--orientation` (default 0,0,0)."""
    if not robot.rigid_body:
        if text is not None:
            raise ValueError("--orientation: only for a rigid-body platform (platform.attachments_m); "
                             f"robot {robot.name!r} is a point mass")
        return pts
    rpy = np.asarray(parse_floats(text, "--orientation", 3)) if text is not None else np.zeros(3)
    return np.concatenate([pts, np.broadcast_to(rpy, (len(pts), 3))], axis=1)


def commanded(args) -> tuple[str, ...]:
    """The commanded lengths of the worst-case map (`workspace.COMMANDED`): the rigid inverse model's,
    and with `--compensate` the compensated ones too."""
    return ("rigid", "compensated") if args.compensate else ("rigid",)


WORST_CASE_FIELDS = ("dp_max_mm", "delta_p_mm", "dp_z_min_mm", "dp_z_max_mm", "dtheta_max_deg")
COMPENSATED_FIELDS = ("dp_max_comp_mm", "delta_p_comp_mm", "dp_z_min_comp_mm", "dp_z_max_comp_mm",
                      "comp_residual_mm")
"""The per-pose fields the summary gives statistics of (`summarise_fields`), with `--worst-case` and
with `--compensate`."""


def summarise_fields(res: dict, fields) -> dict:
    """min / median / max (and where) of per-pose fields over the accessible poses where they are finite."""
    out = {}
    for f in fields:
        v = res.get(f)
        if v is None:
            continue
        ok = res["accessible"] & np.isfinite(v)
        if ok.any():
            d, pts = v[ok], res["p_ini"][ok]
            out[f] = {
                "min": float(d.min()),
                "median": float(np.median(d)),
                "max": float(d.max()),
                "argmin_m": pts[np.argmin(d)].tolist(),
                "argmax_m": pts[np.argmax(d)].tolist(),
            }
    return out


def _figures(out: Path, robot: Robot, res: dict, shape, worst_case: bool, options=None,
             note: str = "") -> list[Path]:
    """The map figures of every field with an accessible pose where it is finite; a warning for the others;
    with the compensated fields (`note`: the reading and box), the rigid and compensated `Delta p_max` side
    by side (`plotting.maps.compensation_figure`)."""
    figs = []
    fields = [("dp_n_mm", None)] + ([("dp_max_mm", r"$\Delta p_{max}$ (mm)")] if worst_case else [])
    fields += [(f, label) for f, label in (("dtheta_n_deg", r"$\Delta\theta_n$ (deg)"),
                                            ("dtheta_max_deg", r"$\Delta\theta_{max}$ (deg)")) if f in res]
    for field, label in fields:
        if not np.any(res["accessible"] & np.isfinite(res[field])):
            log.warning("no accessible pose with a finite %s: no %s figures", field, field)
            continue
        from ..plotting import map_figures

        kw = {"field": field, "label": label} if label else {}
        # its paths (a list, or a dict of them)
        figs.extend(map_figures(out, robot.name, res, shape, options=options, **kw))
    if "dp_max_comp_mm" in res:
        from ..plotting.maps import compensation_figure

        figs.extend(compensation_figure(out, robot.name, res, shape, note=note, options=options))
    return figs


def handle(args) -> int:
    from ..accuracy.maps import statics_map, summarise_map
    from ..engine import dir_lock, write_atomic

    use_agg()
    options = figure_options(args)
    robot = robot_with_moduli(args)
    pts, shape, bounds = map_points(robot, args)
    out = Path(args.out)
    key = {"grid": list(shape), "bounds": bounds.tolist(), "command": "map"}
    if args.orientation_box is not None:
        return _orientation_workspace(args, robot, pts, shape, bounds, out, key, options)
    # the lock held until summary.json is written: one run writes the directory at a time
    with dir_lock(out), executor_from_args(args) as executor:
        if args.worst_case:
            from ..accuracy.maps import worst_case_map

            box = box_from_args(robot, args, args.bounds_E)
            res = worst_case_map(
                robot,
                box,
                pts,
                z_range=args.plane is not None,
                out_dir=out,
                key={**key, "worst_case": True},
                chunk=args.chunk,
                progress=not args.no_progress and args.verbosity >= 0,
                commanded=commanded(args),
                executor=executor,
            )
        else:
            res = statics_map(
                robot,
                pts,
                out_dir=out,
                key=key,
                chunk=args.chunk,
                progress=not args.no_progress and args.verbosity >= 0,
                executor=executor,
            )
        summary = {
            "robot": robot.name,
            "dead_length": robot.dead_length,
            "distribution": robot.distribution_name,
            "grid": list(shape),
            "bounds_m": bounds.tolist(),
            **summarise_map(res),
            **summarise_fields(res, ("dtheta_n_deg",)),
        }
        if args.worst_case:
            summary.update(summarise_fields(res, WORST_CASE_FIELDS))
        note = ""
        if args.compensate:
            from ..accuracy.maps import summarise_compensation

            summary.update(summarise_fields(res, COMPENSATED_FIELDS))
            summary["compensation"] = summarise_compensation(res)
            lo, hi = np.min(box.lo["E"]), np.max(box.hi["E"])
            note = f"dead length {robot.dead_length}, E in {lo / 1e9:.1f}..{hi / 1e9:.1f} GPa"
        text = json_text(summary)  # before any file is written
        write_atomic(out / "map.npz", lambda f: np.savez(f, shape=np.asarray(shape), bounds=bounds, **res))
        if not args.no_figures:
            figs = _figures(out, robot, res, shape, args.worst_case, options, note)
            summary["figures"] = [p.name for p in figs]
            text = json_text(summary)
        write_atomic(out / "summary.json", text.encode())
    d = summary.get("dp_n_mm")
    print(
        f"{robot.name}: {summary['n_poses']} poses, accessible {summary['n_accessible']} "
        f"({100 * summary['accessible_fraction']:.1f} %), solver failures {summary['solver_failures']}"
        + (f", dp_n min {d['min']:.2f} / median {d['median']:.2f} / max {d['max']:.2f} mm" if d else "")
    )
    c = summary.get("compensation")
    if c is not None and "dp_max_mm" in c:
        u, k = c["dp_max_mm"]["uncompensated"], c["dp_max_mm"]["compensated"]
        print(
            f"dp_max over {c['n']} poses: rigid lengths mean {u['mean']:.2f} / p95 {u['p95']:.2f} / max "
            f"{u['max']:.2f} mm; compensated mean {k['mean']:.2f} / p95 {k['p95']:.2f} / max {k['max']:.2f} "
            f"mm (ratio of the maxima {c['dp_max_ratio']['max']:.3f}, of the means "
            f"{c['dp_max_ratio']['mean']:.3f}); compensation residual max "
            f"{c['comp_residual_mm_max']:.1e} mm, failures {c['compensation_failures']}"
        )
    figures = summary.get("figures")
    print(f"wrote {out}/map.npz, summary.json" + (f" and {len(figures)} figures" if figures else ""))
    failures = summary["solver_failures"] + (c["compensation_failures"] if c is not None else 0)
    checks = []
    if summary["n_accessible"] == 0:
        checks.append(problem("map", f"no pose of the grid is accessible (tension window, pulley limits): "
                                     f"nothing mapped in {out}"))
    elif failures >= summary["n_accessible"] * (2 if c is not None else 1):
        checks.append(problem("map", f"no solve converged ({failures} failures): no answer in {out}"))
    elif failures:
        checks.append(problem("map", f"{failures} solve(s) did not converge: those poses are NaN in map.npz, "
                                     "flagged in dgm_status (see solver_failures in summary.json)",
                              severity="warning"))
    return report_failures(checks, args.strict)


def _orientation_workspace(args, robot: Robot, pts, shape, bounds, out: Path, key, options) -> int:
    """`--orientation-box`: `workspace.orientation_workspace` over the grid, `map.npz`, `summary.json`
    (`summarise_orientation`, the volume per position the grid's cell) and a figure of the fraction."""
    from ..accuracy.maps import orientation_workspace, summarise_orientation
    from ..engine import dir_lock, write_atomic

    half = parse_floats(args.orientation_box, "--orientation-box", 3)
    if any(h < 0 for h in half) or args.orientation_n < 1:
        raise ValueError(f"--orientation-box/--orientation-n: half-widths >= 0 and N >= 1, got "
                         f"{args.orientation_box!r}, {args.orientation_n}")
    steps = [(b[1] - b[0]) / (n - 1) if n > 1 else 1.0 for b, n in zip(bounds, shape, strict=True)]
    cell = math.prod(steps) if args.plane is None else steps[0] * steps[1]
    with dir_lock(out), executor_from_args(args) as executor:
        res = orientation_workspace(robot, pts, half, n=args.orientation_n, out_dir=out,
                                    key={**key, "orientation_box": half}, chunk=args.chunk,
                                    progress=not args.no_progress and args.verbosity >= 0,
                                    executor=executor)
        summary = {"robot": robot.name, "distribution": robot.distribution_name, "grid": list(shape),
                   "bounds_m": bounds.tolist(),
                   "orientation_box_deg": half, **summarise_orientation(res, cell),
                   "volume_unit": "m^2" if args.plane is not None else "m^3"}
        write_atomic(out / "map.npz", lambda f: np.savez(f, shape=np.asarray(shape), bounds=bounds, **res))
        if not args.no_figures and res["accessible"].any():
            from ..plotting import map_figures

            figs = map_figures(out, robot.name, res, shape, options=options, field="orientation_fraction",
                               label="accessible fraction of the orientation box")
            summary["figures"] = [p.name for p in figs]
        write_atomic(out / "summary.json", json_text(summary).encode())
    print(f"{robot.name}: {summary['n_positions']} positions x {summary['n_orientations']} orientations "
          f"(+-{half} deg): mean accessible fraction {summary['mean_fraction']:.3f}; some orientation at "
          f"{summary['positions_some_orientation']}, every one at {summary['positions_total_orientation']} "
          f"positions (total-orientation {'area' if args.plane is not None else 'volume'} "
          f"{summary['volume_total_orientation_m3']:.4g} {summary['volume_unit']})")
    print(f"wrote {out}/map.npz, summary.json")
    checks = [] if summary["positions_some_orientation"] else [
        problem("map", f"no position of the grid has an accessible orientation: nothing mapped in {out}")]
    return report_failures(checks, args.strict)
