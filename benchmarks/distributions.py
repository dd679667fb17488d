"""Tension distributions: every method of `cdpr_jax.statics.tension_distribution.DISTRIBUTIONS`, vmapped over
`--n` poses (default 1e4), against its scipy / numpy reference pose by pose (`scipy_distributions.py`).

Robots (presets): `am15` (point mass, 4 cables: redundancy 1), `cogiro` (suspended rigid body, 8 cables:
redundancy 2) and `ipanema1` (fully constrained rigid body, 8 cables). Poses are drawn uniformly (seed
`SEED`) in each robot's `BOXES` entry, their straight-cable geometry by the inverse model
(`batch.inverse_batch`, untimed: attachments `b_i` and sheave exits `D_i`), `u_i = (D_i - b_i) / |D_i - b_i|`
and `(W, f) = statics.equilibrium.structure_matrix`; the window is the robot's `[tension_min,
tension_max]`. Poses whose inverse model failed are dropped; feasible and infeasible ones are kept (the
fraction is in the JSON).

- cdpr_jax: `jax.jit(jax.vmap(distribute_tensions(..., method=M)))` on all n poses in one call; the first
  call (trace and compile, or load from the persistent cache) gives `compile_s = first_s - steady_s`, the
  best of 3 more `steady_s`; `cdpr_jax_per_s = n / steady_s`.
- scipy: the method's reference (`scipy_distributions.reference`: linprog for the LPs, SLSQP polished on
  its active set for the 2-norms, numpy for the closed forms, HalfspaceIntersection for the barycentre) on
  `--scipy-poses` poses (default 200) picked at random; its rate is per pose. `ratio = cdpr_jax_per_s /
  scipy_per_s`.
- agreement on those poses: `flags_agree` (the fraction where both say feasible, or both not) and
  `max_rel_diff` (max |tau - tau_ref| / max(tau_max) where both are feasible and the reference's optimum is
  unique, `compared` such poses).

Usage: python benchmarks/distributions.py [--quick] [--n 10000] [--scipy-poses 200] [--robots ...]
[--methods ...] [--json PATH]. Results: `benchmarks/results/distributions-<UTC timestamp>.json` (and
`distributions-latest.json`; `--quick`: 1e3 poses, 30 scipy poses, `distributions-quick-<stamp>.json`).
"""

from __future__ import annotations

import argparse
import functools
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import add_json_argument, first_and_best, load_average, machine_info, write_results  # noqa: E402
from scipy_distributions import reference  # noqa: E402

SEED = 0
BOXES = {  # pose boxes: (x, y, z) m, and (roll, pitch, yaw) degrees for a rigid body
    "am15": ([-6.5, -6.5, 3.0], [6.5, 6.5, 14.0]),
    "cogiro": ([-7.0, -5.0, 0.5, -15.0, -15.0, -15.0], [7.0, 5.0, 4.5, 15.0, 15.0, 15.0]),
    "ipanema1": ([-1.0, -0.8, -0.5, -10.0, -10.0, -10.0], [1.0, 0.8, 0.5, 10.0, 10.0, 10.0]),
}


def structure_cases(name: str, n: int, rng):
    """`(W, f, lo, hi)` of `n` poses of the preset `name` whose inverse model did not fail (host arrays)."""
    import jax

    import cdpr_jax as cj
    from cdpr_jax.batch import inverse_batch
    from cdpr_jax.core import status as st
    from cdpr_jax.statics.equilibrium import structure_matrix

    robot = cj.load_robot(name).robot
    P = rng.uniform(*BOXES[name], size=(int(1.3 * n) + 64, len(BOXES[name][0])))
    inv = inverse_batch(robot, P, cap=min(len(P), 10000))
    ok = ~np.array([st.failed(s) for s in np.asarray(inv.status)])
    keep = np.nonzero(ok)[0][:n]
    if keep.size < n:
        raise RuntimeError(f"{name}: only {keep.size} of {len(P)} poses have an inverse model")
    b, D = np.asarray(inv.attachment)[keep], np.asarray(inv.exit)[keep]
    u = (D - b) / np.linalg.norm(D - b, axis=2, keepdims=True)
    W, f = jax.vmap(functools.partial(structure_matrix, robot))(
        u, np.asarray(inv.p)[keep], b, np.asarray(inv.rotation)[keep])
    m = robot.n_cables
    lo = np.broadcast_to(np.asarray(robot.tension_min, dtype=float), (n, m)).copy()
    hi = np.broadcast_to(np.asarray(robot.tension_max, dtype=float), (n, m)).copy()
    return np.asarray(W), np.asarray(f), lo, hi


def run_case(robot: str, method: str, data, n_scipy: int, rng) -> dict:
    import jax

    from cdpr_jax.statics.tension_distribution import DISTRIBUTIONS, distribute_tensions

    W, f, lo, hi = data
    n = W.shape[0]
    fn = jax.jit(jax.vmap(functools.partial(distribute_tensions, method=DISTRIBUTIONS[method])))
    first, best, out = first_and_best(lambda: fn(W, f, lo, hi))
    tau, feasible, iters = (np.asarray(x) for x in (out.tau, out.feasible, out.iterations))
    pick = rng.choice(n, size=min(n_scipy, n), replace=False)
    t0 = time.perf_counter()
    refs = [reference(method, W[i], f[i], lo[i], hi[i]) for i in pick]
    t_scipy = time.perf_counter() - t0
    agree = np.mean([ok == bool(feasible[i]) for (ok, _, _), i in zip(refs, pick, strict=True)])
    diffs = [float(np.max(np.abs(tau[i] - ref)) / np.max(hi[i]))
             for (ok, ref, comparable), i in zip(refs, pick, strict=True) if comparable and feasible[i]]
    case = {
        "robot": robot,
        "method": method,
        "n": n,
        "feasible_fraction": float(np.mean(feasible)),
        "cdpr_jax_per_s": n / best,
        "scipy_per_s": len(pick) / t_scipy,
        "ratio": (n / best) / (len(pick) / t_scipy),
        "compile_s": first - best,
        "steady_s": best,
        "us_per_pose": 1e6 * best / n,
        "iterations_mean": float(np.mean(iters)),
        "iterations_max": int(np.max(iters)),
        "scipy_poses": len(pick),
        "flags_agree": float(agree),
        "compared": len(diffs),
        "max_rel_diff": max(diffs, default=float("nan")),
    }
    print(f"{robot:9s} {method:21s} {case['cdpr_jax_per_s']:10.4g}/s  scipy {case['scipy_per_s']:8.4g}/s  "
          f"x{case['ratio']:7.1f}  compile {case['compile_s']:5.2f} s  "
          f"feasible {case['feasible_fraction']:.2f}  flags agree {agree:.3f}  "
          f"max diff {case['max_rel_diff']:.1e} ({len(diffs)})")
    return case


def main(argv=None) -> int:
    from cdpr_jax.statics.tension_distribution import DISTRIBUTIONS

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="1e3 poses, 30 scipy poses")
    ap.add_argument("--n", type=int, default=10000, help="poses per robot (default 1e4)")
    ap.add_argument("--scipy-poses", type=int, default=200, help="scipy poses per case (default 200)")
    ap.add_argument("--robots", default=",".join(BOXES),
                    help=f"comma-separated presets (default {','.join(BOXES)})")
    ap.add_argument("--methods", default=",".join(DISTRIBUTIONS),
                    help="comma-separated names of DISTRIBUTIONS (default all)")
    add_json_argument(ap, "distributions")
    args = ap.parse_args(argv)
    robots, methods = args.robots.split(","), args.methods.split(",")
    for r in robots:
        if r not in BOXES:
            ap.error(f"unknown robot {r!r}: one of {', '.join(BOXES)}")
    for mth in methods:
        if mth not in DISTRIBUTIONS:
            ap.error(f"unknown method {mth!r}: one of {', '.join(DISTRIBUTIONS)}")
    n, n_scipy = (1000, 30) if args.quick else (args.n, args.scipy_poses)
    load = load_average()
    rng = np.random.default_rng(SEED)
    cases = []
    for robot in robots:
        data = structure_cases(robot, n, rng)
        for method in methods:
            cases.append(run_case(robot, method, data, n_scipy, rng))
    out = {
        "benchmark": "distributions",
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "n": n,
        "machine": machine_info(load),
        "cases": cases,
        "load_average_1min_at_end": load_average(),
    }
    path = write_results("distributions", out, args.json, quick=args.quick)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
