"""Wrench feasibility over a grid of poses: `statics.wrench.capacity_margin` (straight cables, a box of
external wrenches) vmapped over the grid, against scipy's `linprog` per pose over the box's vertices.

Robots (presets): `cogiro` (suspended rigid body, 8 cables) and `ipanema1` (fully constrained rigid body, 8
cables), both with point pulleys, and `am15` (point mass, 4 cables, universal pulleys). Poses: a regular
`--grid`^3 grid of positions in each robot's `BOXES` entry (beyond the frame, so that both verdicts occur),
a rigid body at orientation `ORIENTATION`. External wrenches: the box `LOADS` (+-50 N forces, +-20 N for
ipanema1; moments for a rigid body), moments scaled by `1 / rho` (`statics.wrench.wrench_scale`). The
tension window is the robot's `[tension_min, tension_max]`.

- cdpr_jax, `structure_margin` (point pulleys): the pose -> straight cables `u_i = (A_i - b_i) / |A_i -
  b_i|` from the exits to `b_i = robot.cable_ends(p, R)` -> `statics.equilibrium.structure_matrix` ->
  `capacity_margin(half_widths=...)`, one `jax.jit` program over the whole grid (`lax.map` over vmapped
  chunks of `--chunk` poses); `compile_s = first_s - steady_s`, the best of 3 more calls `steady_s`,
  `per_s = poses / steady_s`. With `--host-devices N` the grid is split over N XLA host devices
  (`jax.shard_map`).
- cdpr_jax, `margin`: `capacity_margin` alone on the structure matrices of the inverse model
  (`batch.inverse_batch`'s exits and attachments, untimed), the same program shape.
- cdpr_jax, `inverse` (am15 only: universal pulleys have no lean path): `batch.inverse_batch` over the grid
  (the pulley fixed point; its second call, the engine's default calls of 256 rows: larger ones
  were slower, every row waiting for the slowest's sweeps), the stage that then bounds am15's rate
  (`structure_margin_per_s = 1 / (1 / inverse_per_s + 1 / margin_per_s)`).
- scipy: per pose, `linprog` (HiGHS) feasibility of `W tau = f - w_v`, `lo <= tau <= hi` at each vertex
  `w_v` of the box in turn, stopping at the first infeasible one (the verdict only, no margin), on
  `--scipy-poses` poses (default 100) picked at random; `W` built in numpy, untimed. `ratio = per_s /
  scipy_per_s` (`structure_margin` for the point pulleys, `margin` and the whole am15 chain for am15).
- agreement on those poses: `verdicts_agree` where `|margin|` exceeds 1e-6 of the available set's size
  (`compared` poses), `feasible_fraction` over the grid.

- the same map with sagging cables (`accuracy.workspace.workspace_chunk`, kind `wrench-feasible`, the box's
  vertices): on `--sag-poses` poses of the grid (default 1024, drawn at random), the whole map
  (inverse model, compensated lengths, direct model, straight and sagging structure matrices and margins,
  the full model's stiffness and lowest frequency) against the same map with the straight cables only
  (`sag=False`): `sag_ms_per_pose`, `straight_map_ms_per_pose` (second calls, compiled), and where sag
  changes the verdict (`sag_only_straight`, `sag_only_sag`).

Usage: python benchmarks/wrench_feasibility.py [--quick] [--grid 40] [--chunk 256] [--scipy-poses 100]
[--sag-poses 1024] [--robots ...] [--host-devices N] [--json PATH]. Results:
`benchmarks/results/wrench_feasibility-<UTC timestamp>.json` (and `wrench_feasibility-latest.json`;
`--quick`: a 16^3 grid, 20 scipy poses, 256 sagging poses).
"""

from __future__ import annotations

import argparse
import functools
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import add_json_argument, finish, first_and_best, load_average, set_host_devices  # noqa: E402

SEED = 0
BOXES = {  # position boxes (x, y, z), m, beyond the frames
    "cogiro": ([-8.5, -6.5, 0.3], [8.5, 6.5, 6.0]),
    "ipanema1": ([-2.2, -1.7, -0.1], [2.2, 1.7, 2.1]),
    "am15": ([-9.0, -9.0, 1.0], [9.0, 9.0, 16.0]),
}
ORIENTATION = (2.0, -3.0, 5.0)  # roll, pitch, yaw (degrees) of a rigid body
LOADS = {  # half widths of the external wrench box (N, N m) and rho (m) of the moment scale
    "cogiro": ([50.0, 50.0, 50.0, 20.0, 20.0, 20.0], 0.5),
    "ipanema1": ([20.0, 20.0, 20.0, 1.0, 1.0, 1.0], 0.1),  # a 25 kg platform 0.12 m wide
    "am15": ([50.0, 50.0, 50.0], None),
}
SURE = 1e-6


def grid_poses(name: str, k: int) -> np.ndarray:
    lo, hi = BOXES[name]
    axes = [np.linspace(a, b, k) for a, b in zip(lo, hi, strict=True)]
    P = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    if name == "am15":
        return P
    return np.hstack([P, np.broadcast_to(ORIENTATION, (len(P), 3))])


def straight_structure(robot, pose):
    """`(W, f)` of straight cables from the exits `A_i` (point pulleys) at one pose."""
    import jax.numpy as jnp

    from cdpr_jax.model.pose import split_pose
    from cdpr_jax.statics.equilibrium import structure_matrix

    p, R = split_pose(pose)
    b = robot.cable_ends(p, R)
    d = robot.exits - b
    return structure_matrix(robot, d / jnp.linalg.norm(d, axis=1, keepdims=True), p, b, R)


def over_grid(fn, chunk: int, n_dev: int):
    """`jax.jit` of `fn` (one pose's arrays -> outputs) over the leading axis: `lax.map` over vmapped chunks,
    split over `n_dev` host devices (`shard_map`) where `n_dev > 1`."""
    import jax
    from jax.sharding import Mesh, PartitionSpec

    def local(*rows):
        return jax.lax.map(lambda r: fn(*r), rows, batch_size=chunk)

    if n_dev == 1:
        return jax.jit(local)
    mesh = Mesh(np.array(jax.devices()[:n_dev]), ("rows",))
    return jax.jit(jax.shard_map(local, mesh=mesh, in_specs=PartitionSpec("rows"),
                                 out_specs=PartitionSpec("rows")))


def scipy_verdict(W, f, lo, hi, vertices) -> bool:
    from scipy.optimize import linprog

    bounds = list(zip(lo, hi, strict=True))
    for w in vertices:
        r = linprog(np.zeros(W.shape[1]), A_eq=W, b_eq=f - w, bounds=bounds, method="highs")
        if r.status != 0:
            return False
    return True


def size_of(W, lo, hi, scale):
    return np.sum(np.maximum(np.abs(lo), np.abs(hi)) * np.linalg.norm(scale[:, None] * W, axis=-2), axis=-1)


def sag_map(robot, P, half, rho, n: int) -> dict:
    """The wrench-feasible map with sagging cables on `n` poses of `P`, against the straight-only map."""
    from cdpr_jax.accuracy import workspace as ws
    from cdpr_jax.statics import wrench as wr

    pts = P[np.sort(np.random.default_rng(SEED).choice(len(P), size=min(n, len(P)), replace=False))]
    V = wr.wrench_box_vertices(half)
    timing = {}
    for label, sag in (("sag", True), ("straight_map", False)):
        spec = ws.WorkspaceSpec(kind="wrench-feasible", wrenches=V, sag=sag, rho=rho)
        first, best, res = first_and_best(lambda spec=spec: ws.workspace_chunk(robot, pts, spec), repeat=1)
        timing[f"{label}_ms_per_pose"] = 1e3 * best / len(pts)
        timing[f"{label}_first_s"] = first
        if sag:
            s_, g_ = res["wrench-feasible_straight"], res["wrench-feasible_sag"]
            timing.update(sag_poses=len(pts), sag_only_straight=int((s_ & ~g_).sum()),
                          sag_only_sag=int((g_ & ~s_).sum()), sag_feasible=int(g_.sum()))
    return timing


def run_robot(name: str, k: int, chunk: int, n_dev: int, n_scipy: int, rng, n_sag: int = 0) -> dict:
    import jax

    import cdpr_jax as cj
    from cdpr_jax.batch import inverse_batch
    from cdpr_jax.core import status as st
    from cdpr_jax.statics import wrench as wr
    from cdpr_jax.statics.equilibrium import structure_matrix

    robot = cj.load_robot(name).robot
    n = 6 if robot.rigid_body else 3
    P = grid_poses(name, k)
    N = len(P) - len(P) % (chunk * n_dev)  # whole chunks on every device
    P = P[:N]
    half, rho = LOADS[name]
    half, scale = np.asarray(half), wr.wrench_scale(n, rho)
    lo = np.asarray(robot.tension_min, dtype=float)
    hi = np.asarray(robot.tension_max, dtype=float)

    def margin_only(W, f):
        out = wr.capacity_margin(W, f, lo, hi, None, scale, half_widths=half)
        return out.margin, out.feasible

    case = {"robot": name, "poses": N, "grid": k, "chunk": chunk, "host_devices": n_dev,
            "wrench_half_widths": half.tolist(), "rho": rho}
    # the inverse model's straight cables (untimed for the margin stage; timed for am15)
    t_inv = time.perf_counter()
    inv = inverse_batch(robot, P)
    t_inv = time.perf_counter() - t_inv
    b, D = np.asarray(inv.attachment), np.asarray(inv.exit)
    u = (D - b) / np.linalg.norm(D - b, axis=2, keepdims=True)
    W, f = (np.asarray(x) for x in jax.jit(jax.vmap(functools.partial(structure_matrix, robot)))(
        u, np.asarray(inv.p), b, np.asarray(inv.rotation)))
    ok = ~np.asarray(st.failed(np.asarray(inv.status)))
    fn = over_grid(margin_only, chunk, n_dev)
    first, best, (margin, feasible) = first_and_best(lambda: fn(W, f))
    margin, feasible = np.asarray(margin), np.asarray(feasible)
    case.update(margin_per_s=N / best, margin_compile_s=first - best, margin_steady_s=best,
                feasible_fraction=float(np.mean(feasible[ok])), inverse_failed=int(np.sum(~ok)))
    if robot.pulley.kind == "point":
        chain = over_grid(lambda pose: margin_only(*straight_structure(robot, pose)), chunk, n_dev)
        first, best, (m2, f2) = first_and_best(lambda: chain(P))
        m2 = np.asarray(m2)
        case.update(structure_margin_per_s=N / best, structure_margin_compile_s=first - best,
                    structure_margin_steady_s=best,
                    lean_vs_inverse_max_diff=float(np.max(np.abs(m2 - margin)[ok]
                                                          / size_of(W[ok], lo, hi, scale))))
        ours = case["structure_margin_per_s"]
    else:
        t0 = time.perf_counter()
        inverse_batch(robot, P)
        steady_inv = time.perf_counter() - t0
        case.update(inverse_per_s=N / steady_inv, inverse_first_s=t_inv,
                    structure_margin_per_s=1.0 / (steady_inv / N + best / N))
        ours = case["structure_margin_per_s"]
    # scipy, per pose over the box's vertices
    V = wr.wrench_box_vertices(half)
    pick = rng.choice(np.nonzero(ok)[0], size=min(n_scipy, int(ok.sum())), replace=False)
    t0 = time.perf_counter()
    ref = np.array([scipy_verdict(W[i], f[i], lo, hi, V) for i in pick])
    t_scipy = time.perf_counter() - t0
    sure = np.abs(margin[pick]) > SURE * size_of(W[pick], lo, hi, scale)
    case.update(scipy_per_s=len(pick) / t_scipy, scipy_poses=len(pick), vertices=len(V),
                ratio=ours / (len(pick) / t_scipy), margin_ratio=case["margin_per_s"] / (len(pick) / t_scipy),
                compared=int(sure.sum()), verdicts_agree=float(np.mean(ref[sure] == feasible[pick][sure])))
    if n_sag:
        case.update(sag_map(robot, P, half, rho, n_sag))
    inverse = [] if robot.pulley.kind == "point" else [f"inverse {case['inverse_per_s']:8.3g}/s"]
    print("  ".join([f"{name:9s} {N:7d} poses", f"structure+margin {ours:9.3g}/s",
                     f"margin {case['margin_per_s']:9.3g}/s", *inverse, f"scipy {case['scipy_per_s']:7.3g}/s",
                     f"x{case['ratio']:8.0f}", f"feasible {case['feasible_fraction']:.2f}",
                     f"agree {case['verdicts_agree']:.3f} ({case['compared']})"]))
    if n_sag:
        print(f"{'':9s} sagging map {case['sag_ms_per_pose']:.3g} ms/pose (straight-only map "
              f"{case['straight_map_ms_per_pose']:.3g} ms/pose) on {case['sag_poses']} poses: sag changes "
              f"{case['sag_only_straight']} verdicts to infeasible, {case['sag_only_sag']} to feasible")
    return case


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="a 16^3 grid, 20 scipy poses")
    ap.add_argument("--grid", type=int, default=40, help="grid points per axis (default 40: 64000 poses)")
    ap.add_argument("--chunk", type=int, default=256, help="poses per vmapped chunk (default 256)")
    ap.add_argument("--scipy-poses", type=int, default=100, help="scipy poses per robot (default 100)")
    ap.add_argument("--robots", default=",".join(BOXES),
                    help=f"comma-separated presets (default {','.join(BOXES)})")
    ap.add_argument("--host-devices", type=int, default=None, metavar="N",
                    help="XLA host devices to split the grid over (--xla_force_host_platform_device_count, "
                    "set before JAX loads; default 1)")
    ap.add_argument("--sag-poses", type=int, default=1024,
                    help="poses of the sagging-cable map per robot (0: none; --quick: 256)")
    add_json_argument(ap, "wrench_feasibility")
    args = ap.parse_args(argv)
    robots = args.robots.split(",")
    for r in robots:
        if r not in BOXES:
            ap.error(f"unknown robot {r!r}: one of {', '.join(BOXES)}")
    n_dev = set_host_devices(ap, args.host_devices)
    k, n_scipy = (16, 20) if args.quick else (args.grid, args.scipy_poses)
    n_sag = min(args.sag_poses, 256) if args.quick else args.sag_poses
    load = load_average()
    rng = np.random.default_rng(SEED)
    cases = [run_robot(r, k, args.chunk, n_dev, n_scipy, rng, n_sag) for r in robots]
    return finish("wrench_feasibility", args, load, cases)

if __name__ == "__main__":
    raise SystemExit(main())
