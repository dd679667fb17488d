"""Direct geometrico-catenary model benchmark: `cdpr_jax.statics.direct_geometry` (jit + vmap) against
scipy `root("hybr")` (fsolve) pose by pose on the same equations written in numpy.

Robot `am15` (accuracy paper: 4 cables, universal-joint pulleys, elastic dead lengths, E = E_nom). Poses are
drawn uniformly in `[-6.5, 6.5]^2 x [3, 14]` m and kept where the inverse model says they are accessible
(tension window, pulley limits), as in a workspace map. Both sides solve the same 7 m + 3 = 31 equations
from the same warm start (the inverse model at p_ini: straight-cable tensions, unstrained lengths
l / (1 + T / EA)):

- cdpr_jax: `cdpr_jax.batch.direct_batch` with the maps' strategy `cdpr_jax.solvers.MAPS`, i.e.
  `jax.jit(jax.vmap(direct_geometry))` over the whole batch of n poses in one call (`cap = n`; optimistix
  Newton, block-arrow step, at most 6 steps), then Dogleg (128 steps) on the poses that did not converge
  (a small batch), sharded by the batch engine over every device; `compile_s` is the first call minus
  the steady time, the steady time the best of 3 calls.
- scipy: `benchmarks/scipy_statics.py` (independent numpy implementation), `root(method="hybr")` per pose,
  on a subset of each batch (its rate is per pose). Its inverse model (the warm start) is not timed, and
  neither is cdpr_jax's.

`max_abs_diff_m`: the largest |p_cdpr_jax - p_scipy| over the compared poses where both converged (the
poses where only one converged are counted in the JSON). `peak_rss_mb`: the process's
peak resident memory after the case (monotonic over the run). Results go to benchmarks/results/.

Usage: python benchmarks/statics.py [--quick] [--json PATH] [--sizes 1000,10000,100000]
"""

from __future__ import annotations

import argparse
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import add_json_argument, load_average, machine_info, rss_mb, write_results  # noqa: E402
from scipy_statics import direct_geometry_np, inverse_geometry_np, params_from_robot  # noqa: E402

SEED = 0


def _accessible_poses(robot, n: int, rng, chunk: int = 32768) -> tuple[np.ndarray, object]:
    """`n` accessible poses drawn uniformly in `[-6.5, 6.5]^2 x [3, 14]` m (where most of the accessible
    workspace is), with their inverse models (host arrays; `batch.inverse_batch`, one compile)."""
    import jax

    from cdpr_jax.batch import inverse_batch

    keep, total = [], 0
    while total < n:
        P = rng.uniform([-6.5, -6.5, 3.0], [6.5, 6.5, 14.0], size=(chunk, 3))
        inv = inverse_batch(robot, P)
        acc = np.asarray(inv.accessible)
        keep.append(jax.tree_util.tree_map(lambda x, acc=acc: x[acc], inv))
        total += int(acc.sum())
    inv = jax.tree_util.tree_map(lambda *xs: np.concatenate(xs)[:n], *keep)
    return inv.p, inv


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="n = 1000 only, 20 scipy poses")
    ap.add_argument("--sizes", default=None, help="comma-separated batch sizes (default 1000,10000,100000)")
    ap.add_argument("--scipy-poses", type=int, default=200, help="scipy poses per case (default 200)")
    add_json_argument(ap, "statics")
    args = ap.parse_args(argv)
    load = load_average()

    import jax

    import cdpr_jax as cj
    from cdpr_jax import status as st
    from cdpr_jax.batch import direct_batch
    from cdpr_jax.solvers import MAPS

    sizes = [1000] if args.quick else [int(s) for s in (args.sizes or "1000,10000,100000").split(",")]
    n_scipy = 20 if args.quick else args.scipy_poses
    robot = cj.load_robot("am15").robot
    par = params_from_robot(robot)
    rng = np.random.default_rng(SEED)
    cases = []
    for n in sizes:
        P, inv = _accessible_poses(robot, n, rng)
        E = np.broadcast_to(np.asarray(robot.E), inv.lengths.shape).copy()

        def dgm(L, inv, E=E, n=n):
            return direct_batch(robot, L, E, inv, strategy=MAPS, cap=n)
        t0 = time.perf_counter()
        out = dgm(inv.lengths, inv)
        jax.block_until_ready(out)
        first = time.perf_counter() - t0
        best = np.inf
        for _ in range(3):
            t0 = time.perf_counter()
            out = dgm(inv.lengths, inv)
            jax.block_until_ready(out)
            best = min(best, time.perf_counter() - t0)
        status = np.asarray(out.status)
        p_jax = np.asarray(out.p)
        # scipy, pose by pose, on a subset
        idx = rng.choice(n, size=min(n_scipy, n), replace=False)
        guesses = [inverse_geometry_np(par, P[i]) for i in idx]
        t0 = time.perf_counter()
        sols = [direct_geometry_np(par, g["L_T"], par["E"], g) for g in guesses]
        t_scipy = time.perf_counter() - t0
        ok_sc = np.array([s["success"] for s in sols])
        both = [(s, i) for s, i in zip(sols, idx, strict=True) if s["success"] and not st.failed(status[i])]
        diff = max(float(np.max(np.abs(s["p"] - p_jax[i]))) for s, i in both)
        case = {
            "n": n,
            "cdpr_jax_per_s": n / best,
            "scipy_per_s": len(idx) / t_scipy,
            "ratio": (n / best) / (len(idx) / t_scipy),
            "max_abs_diff_m": diff,
            "compile_s": first - best,
            "steady_s": best,
            "us_per_pose": 1e6 * best / n,
            "peak_rss_mb": rss_mb(),
            "cdpr_jax_status_counts": st.counts(status),
            "cdpr_jax_newton_steps_max": int(np.max(np.asarray(out.iterations))),
            "cdpr_jax_newton_steps_mean": float(np.mean(np.asarray(out.iterations))),
            "scipy_poses": int(len(idx)),
            "scipy_converged": int(ok_sc.sum()),
            "compared_poses": len(both),
            "cdpr_jax_not_converged_in_subset": int(np.sum(st.failed(status[idx]))),
            "scipy_nfev_mean": float(np.mean([s["nfev"] for s in sols])),
        }
        cases.append(case)
        print(
            f"n={n:>7d}  cdpr_jax {case['cdpr_jax_per_s']:10.0f}/s ({case['us_per_pose']:.2f} us/pose, "
            f"compile {case['compile_s']:.1f} s)  scipy {case['scipy_per_s']:7.1f}/s  "
            f"ratio {case['ratio']:8.1f}  "
            f"max|dp| {diff:.1e} m  rss {case['peak_rss_mb']:.0f} MB",
            flush=True,
        )
    us = [c["us_per_pose"] for c in cases]
    out = {
        "benchmark": "statics",
        "robot": "am15",
        "dead_length": robot.dead_length,
        "timestamp": datetime.now(UTC).isoformat(),
        "machine": machine_info(load),
        "targets": {"cdpr_jax_per_s": 1e5, "ratio": 100, "flat_within": 0.2, "compile_s": 10},
        "quick": args.quick,
        "strategy": repr(MAPS),
        "time_per_pose_spread": (max(us) - min(us)) / min(us),
        "cases": cases,
    }
    path = write_results("statics", out, args.json, quick=args.quick)
    print(f"time per pose spread {100 * out['time_per_pose_spread']:.1f} %; wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
