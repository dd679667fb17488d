"""`cdpr-jax map`: Delta p_n (and with `--worst-case` Delta p_max, delta p) and the accessible static
workspace over a grid, in resumable chunks (`workspace.statics_map`, `workspace.worst_case_map`)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .common import box_from_args, parse_floats, robot_from_args, use_agg

if TYPE_CHECKING:
    from ..robot import Robot


def map_points(robot: Robot, args) -> tuple[np.ndarray, tuple[int, int, int], np.ndarray]:
    from ..workspace import box_grid, frame_bounds

    if args.plane is not None:
        nx, ny = (int(v) for v in parse_floats(args.grid, "--grid", (2, 3))[:2])
        shape = (nx, ny, 1)
    else:
        vals = parse_floats(args.grid, "--grid", 3)
        shape = tuple(int(v) for v in vals)
        if any(v != int(v) for v in vals):
            raise ValueError(f"--grid: expected integers, got {args.grid!r}")
    if any(n < 1 for n in shape) or math.prod(shape) > 50_000_000:
        raise ValueError(f"--grid: counts must be >= 1 (and at most 5e7 poses), got {args.grid!r}")
    if args.bounds is None:
        bounds = frame_bounds(robot)
    else:
        bounds = np.asarray(parse_floats(args.bounds, "--bounds", 6)).reshape(3, 2)
        if np.any(bounds[:, 0] > bounds[:, 1]):
            raise ValueError(f"--bounds: need X0 <= X1, Y0 <= Y1, Z0 <= Z1, got {args.bounds!r}")
    if args.plane is not None:
        bounds = bounds.copy()
        bounds[2] = (args.plane, args.plane)
    lo, hi = np.asarray(robot.frame_min), np.asarray(robot.frame_max)
    if np.any(bounds[:, 0] < lo - 1e-9) or np.any(bounds[:, 1] > hi + 1e-9):
        raise ValueError(
            f"--bounds/--plane: the grid {bounds.tolist()} leaves the frame {lo.tolist()}..{hi.tolist()}"
        )
    if args.chunk < 1:
        raise ValueError(f"--chunk: must be >= 1, got {args.chunk}")
    return box_grid(bounds, shape), shape, bounds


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


def handle(args) -> int:
    from ..workspace import statics_map, summarise_map

    use_agg()
    _, robot, E = robot_from_args(args)
    pts, shape, bounds = map_points(robot, args)
    if E is not None:
        import equinox as eqx

        robot = eqx.tree_at(lambda r: r.E, robot, np.asarray(E))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    key = {"grid": list(shape), "bounds": bounds.tolist(), "command": "map"}
    if args.worst_case:
        from ..workspace import worst_case_map

        box = box_from_args(robot, args, args.bounds_E)
        res = worst_case_map(
            robot,
            box,
            pts,
            z_range=args.plane is not None,
            out_dir=out,
            key={**key, "worst_case": True},
            chunk=args.chunk,
            progress=not args.no_progress,
        )
    else:
        res = statics_map(robot, pts, out_dir=out, key=key, chunk=args.chunk, progress=not args.no_progress)
    np.savez(out / "map.npz", shape=np.asarray(shape), bounds=bounds, **res)
    summary = {
        "robot": robot.name,
        "dead_length": robot.dead_length,
        "grid": list(shape),
        "bounds_m": bounds.tolist(),
        **summarise_map(res),
    }
    if args.worst_case:
        summary.update(summarise_fields(res, ("dp_max_mm", "delta_p_mm", "dp_z_min_mm", "dp_z_max_mm")))
    if not args.no_figures:
        from ..plotting import map_figures

        figs = map_figures(out, robot.name, res, shape)
        if args.worst_case:
            figs += map_figures(
                out, robot.name, res, shape, field="dp_max_mm", label=r"$\Delta p_{max}$ (mm)"
            )
        summary["figures"] = [p.name for p in figs]
    (out / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False))
    d = summary.get("dp_n_mm")
    print(
        f"{robot.name}: {summary['n_poses']} poses, accessible {100 * summary['accessible_fraction']:.1f} %, "
        f"solver failures {summary['solver_failures']}"
        + (f", dp_n min {d['min']:.2f} / median {d['median']:.2f} / max {d['max']:.2f} mm" if d else "")
    )
    print(f"wrote {out}/map.npz, summary.json" + ("" if args.no_figures else " and figures"))
    return 0 if summary["solver_failures"] == 0 else 1
