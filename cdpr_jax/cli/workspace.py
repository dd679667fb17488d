"""`cdpr-jax workspace`: the workspace kinds of CASPR and WireX (static, wrench-feasible, wrench-closure,
interference, and beyond them robust and tolerance) over a grid, on the sagging, elastic, pulley-equipped
model beside the straight cables (`accuracy.workspace`), in resumable chunks (with `--scheduler` or
`--dask-workers` the tasks of a dask cluster, `engine.executors.DaskExecutor`).

Before anything is computed: the grid as `cdpr-jax map`'s (`--grid`, `--bounds`, `--plane`,
`--orientation`); `--wrench-box FX,FY,FZ[,MX,MY,MZ]` half-widths >= 0 (N, N m; 3 numbers for a point
mass, 6 for a rigid body) or `--wrench-vertices FILE` (a CSV of wrenches, one a row); the kind's needs
(`wrench-feasible` a wrench set, `tolerance` `--tolerance-mm` and / or `--tolerance-deg`, `robust` and
`tolerance` the modulus box `--E-bounds` / `--rel`).

Writes `map.npz` (every per-pose field of `workspace_map`, with the grid's `shape` and `bounds`),
`summary.json` (`summarise_workspace`: the volume, the fraction, the bounding box, per verdict, and where
sag changes the answer) and the figures (slices with the margin's colour map and both verdicts' borders,
the 3-D hull of both; `plotting.workspace`). Exit status: 0; 1 when the workspace is empty or solves did
not converge; 2 for bad input or a directory another run is writing.
"""

from __future__ import annotations

import argparse
from pathlib import Path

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
from .options import cluster_args, figure_args, modulus_box_args, orientation_arg, statics_args

HELP = ("workspace kinds (static, wrench-feasible, wrench-closure, interference, robust, tolerance) over "
        "a grid")

KINDS = ("static", "wrench-feasible", "wrench-closure", "interference", "robust", "tolerance")
"""`accuracy.workspace.KINDS` (which imports JAX), for the parser; a test checks that they agree."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of `cdpr-jax workspace` (no JAX)."""
    statics_args(p)
    p.add_argument("--kind", choices=KINDS, default="static", help="the workspace kind")
    p.add_argument("--grid", required=True, metavar="NX,NY[,NZ]", help="grid points per axis")
    p.add_argument("--bounds", default=None, metavar="X0,X1,Y0,Y1,Z0,Z1",
                   help="grid box (m) (default: the robot's frame)")
    p.add_argument("--plane", type=float, default=None, metavar="Z",
                   help="a horizontal plane at this height (m) (default: off, a 3-D grid)")
    orientation_arg(p, "every pose of the grid has this orientation")
    w = p.add_mutually_exclusive_group()
    w.add_argument("--wrench-box", default=None, metavar="FX,FY,FZ[,MX,MY,MZ]",
                   help="external wrenches on the platform: the box +- these half-widths (N; N m), its "
                   "vertices checked (default: none, the weight alone)")
    w.add_argument("--wrench-vertices", default=None, metavar="FILE",
                   help="external wrenches on the platform: a CSV file, one wrench (3 or 6 numbers) a row")
    p.add_argument("--tolerance-mm", type=float, default=None, metavar="T",
                   help="the tolerance workspace's bound on Delta p_max (mm)")
    p.add_argument("--tolerance-deg", type=float, default=None, metavar="T",
                   help="the tolerance workspace's bound on Delta theta_max (degrees; a rigid body)")
    p.add_argument("--commanded", choices=("rigid", "compensated"), default="rigid",
                   help="robust and tolerance kinds: the commanded lengths held over the modulus box")
    p.add_argument("--clearance", type=float, default=0.0, metavar="C",
                   help="interference kind: the clearance beyond contact (m)")
    p.add_argument("--samples", type=int, default=16, metavar="K",
                   help="interference kind: points per cable shape")
    p.add_argument("--no-sag", action="store_true",
                   help="the straight cables only (CASPR's model; no sagging verdicts, no stiffness)")
    modulus_box_args(p)
    p.add_argument("--chunk", type=int, default=4096, help="poses per jitted call (and per saved chunk)")
    cluster_args(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--no-figures", action="store_true", help="write no figures")
    figure_args(p)
    p.add_argument("--out", default="cdpr-workspace",
                   help="output directory (a workspace made there with the same arguments resumes)")


def wrenches_from_args(robot, args) -> np.ndarray | None:
    """The external wrenches (v, k) of `--wrench-box` (its vertices) or `--wrench-vertices`, or None."""
    from ..statics.wrench import wrench_box_vertices, wrench_list

    k = robot.pose_size
    if args.wrench_box is not None:
        half = parse_floats(args.wrench_box, "--wrench-box", (3, 6) if k == 6 else 3)
        if any(h < 0 for h in half):
            raise ValueError(f"--wrench-box: half-widths must be >= 0, got {args.wrench_box!r}")
        half = list(half) + [0.0] * (k - len(half))
        return wrench_box_vertices(np.asarray(half))
    if args.wrench_vertices is not None:
        path = Path(args.wrench_vertices)
        if not path.is_file():
            raise ValueError(f"--wrench-vertices: no such file {str(path)!r}")
        try:
            rows = np.loadtxt(path, delimiter=",", ndmin=2)
        except ValueError as e:
            raise ValueError(f"--wrench-vertices: {path} is not a CSV of numbers ({e})") from None
        try:
            return wrench_list(rows, k)
        except ValueError as e:
            raise ValueError(f"--wrench-vertices: {e}") from None
    return None


def spec_from_args(robot, args):
    """The `WorkspaceSpec` of the arguments (validated)."""
    from ..accuracy.workspace import WorkspaceSpec
    from ..statics.interference import InterferenceSettings

    box = box_from_args(robot, args, args.bounds_E) if args.kind in ("robust", "tolerance") else None
    inter = (InterferenceSettings(samples=args.samples, clearance=args.clearance)
             if args.kind == "interference" else None)
    spec = WorkspaceSpec(kind=args.kind, wrenches=wrenches_from_args(robot, args), sag=not args.no_sag,
                         box=box,
                         tolerance_mm=args.tolerance_mm, tolerance_deg=args.tolerance_deg,
                         commanded=args.commanded, interference=inter)
    spec.check(robot)
    return spec


def handle(args) -> int:
    from ..accuracy.maps import box_grid
    from ..accuracy.workspace import summarise_workspace, workspace_map
    from ..engine import dir_lock, write_atomic
    from .map_grid import grid_box, grid_counts, with_orientation

    use_agg()
    options = figure_options(args)
    robot = robot_with_moduli(args)
    if args.chunk < 1:
        raise ValueError(f"--chunk: must be >= 1, got {args.chunk}")
    shape = grid_counts(args.grid, args.plane is not None)
    bounds = grid_box(robot, args)
    spec = spec_from_args(robot, args)
    pts = with_orientation(robot, box_grid(bounds, shape), args.orientation)
    out = Path(args.out)
    key = {"grid": list(shape), "bounds": bounds.tolist(), "command": "workspace"}
    plane = args.plane is not None
    with dir_lock(out), executor_from_args(args) as executor:
        res = workspace_map(robot, pts, spec, out_dir=out, key=key, chunk=args.chunk,
                            progress=not args.no_progress and args.verbosity >= 0, executor=executor)
        summary = {"robot": robot.name, "dead_length": robot.dead_length, "grid": list(shape),
                   "bounds_m": bounds.tolist(), "distribution": robot.distribution_name,
                   **summarise_workspace(res, bounds, spec, plane=plane)}
        if spec.wrenches is not None:
            summary["wrench_vertices"] = int(len(spec.wrenches))
        text = json_text(summary)
        write_atomic(out / "map.npz", lambda f: np.savez(f, shape=np.asarray(shape), bounds=bounds, **res))
        some = res["workspace"] | res.get(f"{spec.kind}_straight", res["workspace"])
        if not args.no_figures and np.any(some):
            from ..plotting.workspace import workspace_figures

            figs = workspace_figures(out, robot.name, res, shape, bounds, spec.kind, sag=spec.sag,
                                     options=options)
            summary["figures"] = [p.name for p in figs]
            text = json_text(summary)
        write_atomic(out / "summary.json", text.encode())
    w = summary["workspace"]
    unit = summary["volume_unit"]
    line = (f"{robot.name}: {args.kind} workspace, {summary['n_poses']} poses: {w['n']} in "
            f"({100 * w['fraction']:.1f} %), {'area' if plane else 'volume'} {w['volume']:.4g} {unit}")
    if "sag" in summary:
        s, c = summary["straight"], summary["sag_changes"]
        line += (f"; straight cables {s['n']} ({s['volume']:.4g} {unit}), sag changes {c['only_straight']} "
                 f"poses out and {c['only_sag']} in ({c['sag_unsolved']} not solved with sag)")
    print(line)
    print(f"wrote {out}/map.npz, summary.json" + (f" and {len(summary['figures'])} figures"
                                                    if summary.get("figures") else ""))
    checks = []
    if w["n"] == 0:
        checks.append(problem("workspace", f"no pose of the grid is in the {args.kind} workspace: {out}"))
    failures = summary.get("solver_failures", 0)
    if failures:
        checks.append(problem("workspace", f"{failures} solve(s) did not converge: those poses are out of "
                              "the sagging verdicts (dgm_status, comp_status in map.npz)",
                              severity="warning"))
    return report_failures(checks, args.strict)

