"""Direct geometrico-catenary model benchmark: `cdpr_jax.statics.equilibrium.direct_geometry` (jit + vmap)
against
scipy `root("hybr")` (fsolve) pose by pose on the same equations written in numpy, from 1e3 to 1e6 poses
(and more) in chunks of a fixed size, so that time and memory per pose can be seen to stay flat.

Robot `am15` (accuracy paper: 4 cables, universal-joint pulleys, elastic dead lengths, E = E_nom). Poses are
drawn uniformly in `[-6.5, 6.5]^2 x [3, 14]` m and kept where the inverse model says they are accessible
(tension window, pulley limits), as in a workspace map. Both sides solve the same 7 m + 3 = 31 equations
from the same warm start (the inverse model at p_ini: straight-cable tensions, unstrained lengths
l / (1 + T / EA)):

- cdpr_jax: `cdpr_jax.batch.direct_batch` with the maps' strategy `cdpr_jax.core.solvers.MAPS` (the fast
solver
  on every row, then the robust one on the rows that did not converge), sharded by the batch engine over
  every device, called on chunks of `w = min(cap, n)` poses (`--cap`; default 1e4 on a CPU, 1e5 on an
  accelerator). A case of n poses is a sweep of `ceil(n / w)` chunks, each drawn (with its inverse models,
  `batch.inverse_batch`, not timed) just before it is solved and dropped after it: only one chunk's inputs
  and outputs live at a time, so the memory does not grow with n (`--distinct D`: only the first
  `ceil(D / w)` chunks are drawn, before the sweep, held, and solved again in turn: for machines where
  drawing 1e6 poses takes longer than solving them). Each chunk is solved `--repeat` times (default 3) and
  its best time counts; a chunk of a size not met before is solved once more first, and that call's
  excess over the best is `compile_s`. `steady_s` is the sum over the chunks.
- scipy: `benchmarks/scipy_statics.py` (independent numpy implementation), `root(method="hybr")` per pose,
  on `--scipy-poses` poses picked at random over the whole sweep (its rate is per pose). Its inverse model
  (the warm start) is not timed, and neither is cdpr_jax's.

`max_abs_diff_m`: the largest |p_cdpr_jax - p_scipy| over the compared poses where both converged (the
poses where only one converged are counted in the JSON). Memory per case: `rss_start_mb` (resident size
before the sweep's steady part), `rss_peak_mb` (the peak during it: the peak is reset after the first
chunk's compile, `/proc/self/clear_refs`) and `rss_growth_mb` (their difference); `peak_rss_mb` is the
process's peak so far (monotonic); `rss_peak_spread_mb` compares the cases solved in chunks of the
largest size (one compiled program: a smaller case ran before that program's compile grew the process).
`chunk_us_per_pose`: the spread of the chunks' times within a case.
`--resident`: on one more chunk, `direct_batch` (MAPS, and its fast solver alone) side by side with that
solver alone (`jax.jit(jax.vmap(direct_geometry))`) on inputs already on the device, its result left there:
the rate without the engine's host work (padding, transfer, gather), and that work's share. Results go
to benchmarks/results/.

Usage: python benchmarks/statics.py [--quick] [--scaling] [--sizes 1000,10000,100000] [--cap N]
       [--repeat 3] [--distinct D] [--resident] [--json PATH]
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections import Counter
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import (  # noqa: E402
    add_json_argument,
    first_and_best,
    load_average,
    machine_info,
    memory_mb,
    reset_peak_memory,
    rss_mb,
    write_results,
)
from scipy_statics import direct_geometry_np, inverse_geometry_np, params_from_robot  # noqa: E402

SEED = 0
SIZES = "1000,10000,100000"
SCALING = "1000,10000,100000,1000000"
CAP = {"cpu": 10_000}
"""Poses per `direct_batch` call by JAX backend; any other backend (an accelerator): `CAP_ACCELERATOR`."""
CAP_ACCELERATOR = 100_000


def accessible_poses(robot, n: int, rng, *, cap: int | None = None, draw: int | None = None):
    """`n` accessible poses drawn uniformly in `[-6.5, 6.5]^2 x [3, 14]` m (where most of the accessible
    workspace is): their inverse models (host arrays; `batch.inverse_batch` in calls of `cap` rows, default
    `engine.SMALL`), drawn `draw` candidates at a time, or (None) in batches sized by the fraction accepted
    so far (about half of the box is accessible for am15), rounded up to whole calls."""
    import jax

    from cdpr_jax.batch import inverse_batch
    from cdpr_jax.engine import SMALL

    cap = cap or SMALL
    keep, total, frac = [], 0, 0.5
    drawn = accepted = 0
    while total < n:
        k = draw or max(256, math.ceil(1.1 * (n - total) / frac))
        k = -(-k // cap) * cap if k > cap else k  # whole calls: no other bucket to compile
        P = rng.uniform([-6.5, -6.5, 3.0], [6.5, 6.5, 14.0], size=(k, 3))
        inv = inverse_batch(robot, P, cap=cap)
        acc = np.asarray(inv.accessible)
        keep.append(jax.tree_util.tree_map(lambda x, acc=acc: x[acc], inv))
        total += int(acc.sum())
        drawn, accepted = drawn + k, accepted + int(acc.sum())
        frac = max(accepted / drawn, 0.02)
    return jax.tree_util.tree_map(lambda *xs: np.concatenate(xs)[:n], *keep)


def _accessible_poses(robot, n: int, rng, chunk: int = 32768):
    """`(P, inv)`: `accessible_poses` drawn `chunk` candidates at a time, as the other benchmarks
    (compensation, calibration, worst case) have drawn their poses since before the chunked sweeps."""
    inv = accessible_poses(robot, n, rng, draw=chunk)
    return inv.p, inv


def sweep(robot, n: int, width: int, rng, *, repeat: int, inverse_cap: int, n_pick: int, seen: set,
          distinct: int = 0, cap: int | None = None) -> dict:
    """Solve `n` fresh accessible poses by `direct_batch` in chunks of `width` (see the module docstring),
    each chunk one `direct_batch` call in calls of `cap` rows (default `width`: one call per chunk; a
    smaller `cap`: the engine's retry passes pool the unconverged rows of the chunk's calls).
    `seen`: the padded call sizes (`engine.bucket_size`) solved before in this process (compiled).
    `distinct` (> 0, < n): only the first `ceil(distinct / width)` chunks are drawn (before the sweep, and
    held), the later ones solve them again in turn (the inverse models cost more than the solves). Returns
    the case's figures and, under `"pick"`, `n_pick` poses picked at random with cdpr_jax's answers there."""
    from cdpr_jax.batch import direct_batch
    from cdpr_jax.core import status as st
    from cdpr_jax.core.solvers import MAPS
    from cdpr_jax.engine import bucket_size, take_rows

    cap = min(cap or width, width)
    pick = np.sort(rng.choice(n, size=min(n_pick, n), replace=False))
    pool = []
    if 0 < distinct < n:
        pool = [accessible_poses(robot, width, rng, cap=inverse_cap) for _ in range(-(-distinct // width))]
    counts, chunk_us, picked = Counter(), [], []
    steady = compile_s = 0.0
    steps_sum, steps_max, mem0 = 0, 0, None
    for j, s in enumerate(range(0, n, width)):
        k = min(width, n - s)
        if pool:
            inv = take_rows(pool[j % len(pool)], slice(0, k))
        else:
            inv = accessible_poses(robot, k, rng, cap=inverse_cap)

        def solve(inv=inv):
            return direct_batch(robot, inv.lengths, None, inv, strategy=MAPS, cap=cap)

        warm = None
        size = (bucket_size(min(k, cap), cap), k if k > cap else 0)  # the calls' size, the retry's pool
        if size not in seen:  # compile (or load) and run once, untimed
            warm, _, _ = first_and_best(solve, 0)
            seen.add(size)
        if j == 0:  # the steady part of the sweep starts after the first chunk's compile
            reset = reset_peak_memory()
            mem0 = memory_mb()
        first, best, out = first_and_best(solve, repeat - 1)
        best = min(first, best)
        if warm is not None:
            compile_s += max(warm - best, 0.0)
        steady += best
        chunk_us.append(1e6 * best / k)
        status = np.asarray(out.status)
        counts.update(st.counts(status))
        steps = np.asarray(out.iterations)
        steps_sum, steps_max = steps_sum + int(steps.sum()), max(steps_max, int(steps.max()))
        local = pick[(pick >= s) & (pick < s + k)] - s
        picked.append((np.asarray(inv.p)[local], np.asarray(out.p)[local], status[local]))
        del out, inv
    mem1 = memory_mb()
    return {
        "n": n,
        "cap": cap,
        "call_poses": width,
        "chunks": len(chunk_us),
        "distinct_poses": len(pool) * width if pool else n,
        "repeat": repeat,
        "steady_s": steady,
        "compile_s": compile_s,
        "us_per_pose": 1e6 * steady / n,
        "cdpr_jax_per_s": n / steady,
        "chunk_us_per_pose": {"min": min(chunk_us), "median": float(np.median(chunk_us)),
                              "max": max(chunk_us)},
        "rss_start_mb": mem0["rss"],
        "rss_peak_mb": mem1["peak"],
        "rss_growth_mb": mem1["peak"] - mem0["rss"],
        "rss_peak_reset": reset,
        "peak_rss_mb": rss_mb(),
        "cdpr_jax_status_counts": dict(counts),
        "cdpr_jax_newton_steps_max": steps_max,
        "cdpr_jax_newton_steps_mean": steps_sum / n,
        "pick": tuple(np.concatenate(x) for x in zip(*picked, strict=True)),
    }


def compare_scipy(par, P, p_jax, status) -> dict:
    """scipy `root("hybr")` pose by pose at `P` (inverse model as the warm start, untimed) against
    cdpr_jax's `p_jax` (`status` its statuses)."""
    from cdpr_jax.core import status as st

    guesses = [inverse_geometry_np(par, p) for p in P]
    t0 = time.perf_counter()
    sols = [direct_geometry_np(par, g["L_T"], par["E"], g) for g in guesses]
    t_scipy = time.perf_counter() - t0
    ok = np.array([s["success"] for s in sols])
    both = [i for i, s in enumerate(sols) if s["success"] and not st.failed(status[i])]
    diff = max((float(np.max(np.abs(sols[i]["p"] - p_jax[i]))) for i in both), default=float("nan"))
    return {
        "scipy_per_s": len(P) / t_scipy,
        "max_abs_diff_m": diff,
        "scipy_poses": len(P),
        "scipy_converged": int(ok.sum()),
        "compared_poses": len(both),
        "cdpr_jax_not_converged_in_subset": int(np.sum(st.failed(status))),
        "scipy_nfev_mean": float(np.mean([s["nfev"] for s in sols])),
    }


def resident(robot, n: int, rng, *, repeat: int, inverse_cap: int) -> dict:
    """Where a chunk's time goes, on one chunk of `n` poses, the three calls alternated `repeat` times
    (best of each): `direct_batch` with `MAPS` (the benchmark's path), `direct_batch` with `MAPS`'s fast
    solver alone (no retry pass: the engine's host work, padding, transfer, gather, plus the solve), and
    that solver alone, `jax.jit(jax.vmap(direct_geometry))` from `statics.elastic_start` (as
    `direct_batch` starts from an inverse model), on inputs already on the device with the result left
    there (the kernel's rate)."""
    import jax

    from cdpr_jax.batch import direct_batch
    from cdpr_jax.core import status as st
    from cdpr_jax.core.solvers import MAPS, Retry
    from cdpr_jax.statics.equilibrium import direct_geometry, elastic_start

    inv = accessible_poses(robot, n, rng, cap=inverse_cap)

    def one(L, inv):  # as `direct_batch` solves a row started from an inverse model
        return direct_geometry(robot, L, robot.E, elastic_start(robot, inv), solver=MAPS.fast)

    fn = jax.jit(jax.vmap(one))
    args = jax.device_put((inv.lengths, inv))
    calls = {
        "maps": lambda: direct_batch(robot, inv.lengths, None, inv, strategy=MAPS, cap=n),
        "fast": lambda: direct_batch(robot, inv.lengths, None, inv, strategy=Retry(MAPS.fast, None), cap=n),
        "resident": lambda: fn(*args),
    }
    first = {name: first_and_best(call, 0)[0] for name, call in calls.items()}  # compile / load
    best = dict.fromkeys(calls, np.inf)
    for _ in range(repeat):
        for name, call in calls.items():
            t, _, out = first_and_best(call, 0)
            best[name] = min(best[name], t)
    status = np.asarray(out.status)
    return {
        "n": n,
        "per_s": n / best["resident"],
        "us_per_pose": 1e6 * best["resident"] / n,
        "direct_batch_fast_us_per_pose": 1e6 * best["fast"] / n,
        "direct_batch_maps_us_per_pose": 1e6 * best["maps"] / n,
        "engine_host_share": 1.0 - best["resident"] / best["fast"],
        "compile_s": max(first["resident"] - best["resident"], 0.0),
        "solver": repr(MAPS.fast),
        "failed": int(np.sum(st.failed(status))),
        "newton_steps_mean": float(np.mean(np.asarray(out.iterations))),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="n = 1000 only, 20 scipy poses")
    ap.add_argument("--sizes", default=None, help=f"comma-separated pose counts (default {SIZES})")
    ap.add_argument("--scaling", action="store_true", help=f"the scaling row: sizes {SCALING}")
    ap.add_argument("--cap", type=int, default=None,
                    help=f"poses per direct_batch call (default {CAP['cpu']} on a CPU, {CAP_ACCELERATOR} "
                    "on an accelerator)")
    ap.add_argument("--call", type=int, default=None,
                    help="poses per direct_batch call, in calls of --cap rows (default --cap: one call per "
                    "chunk); a larger call pools the retry passes of its chunks")
    ap.add_argument("--inverse-cap", type=int, default=None,
                    help="rows per inverse_batch call drawing the poses (default 256 on a CPU, --cap else)")
    ap.add_argument("--repeat", type=int, default=3, help="timed calls per chunk, best kept (default 3)")
    ap.add_argument("--distinct", type=int, default=0,
                    help="at most this many distinct poses per case, solved again in turn beyond (default: "
                    "all distinct; drawing them costs ~0.4 ms a pose on 2 loaded cores)")
    ap.add_argument("--scipy-poses", type=int, default=200, help="scipy poses per case (default 200)")
    ap.add_argument("--resident", action="store_true",
                    help="also time the fast solver alone on one chunk held on the device")
    add_json_argument(ap, "statics")
    args = ap.parse_args(argv)
    if args.quick and (args.sizes or args.scaling):
        ap.error("--quick runs n = 1000 only: not with --sizes or --scaling")
    if args.sizes and args.scaling:
        ap.error("--scaling is --sizes " + SCALING + ": give one of them")
    try:
        sizes = [1000] if args.quick else [int(s) for s in (SCALING if args.scaling else args.sizes or SIZES)
                                            .split(",")]
    except ValueError:
        ap.error(f"--sizes: expected comma-separated integers, got {args.sizes!r}")
    for name, value in (("sizes", min(sizes)), ("cap", args.cap), ("call", args.call),
                        ("inverse-cap", args.inverse_cap),
                        ("repeat", args.repeat), ("scipy-poses", args.scipy_poses)):
        if value is not None and value < 1:
            ap.error(f"--{name}: expected positive integers, got {value}")
    if args.distinct < 0:
        ap.error(f"--distinct: expected 0 (all distinct) or a positive integer, got {args.distinct}")
    load = load_average()

    import jax

    import cdpr_jax as cj
    from cdpr_jax.core.solvers import MAPS
    from cdpr_jax.engine import SMALL

    backend = jax.default_backend()
    cap = args.cap or CAP.get(backend, CAP_ACCELERATOR)
    inverse_cap = args.inverse_cap or (SMALL if backend == "cpu" else cap)
    n_scipy = 20 if args.quick else args.scipy_poses
    robot = cj.load_robot("am15").robot
    par = params_from_robot(robot)
    rng = np.random.default_rng(SEED)
    print(f"am15 direct model on {jax.devices()[0]} ({jax.device_count()} device(s), backend {backend}); "
          f"chunks of min(n, {cap}) poses, best of {args.repeat} calls each; load {load}", flush=True)
    cases, seen = [], set()
    for n in sizes:
        case = sweep(robot, n, min(args.call or cap, n), rng, repeat=args.repeat, inverse_cap=inverse_cap,
                     n_pick=n_scipy, seen=seen, distinct=args.distinct, cap=min(cap, n))
        case.update(compare_scipy(par, *case.pop("pick")))
        case["ratio"] = case["cdpr_jax_per_s"] / case["scipy_per_s"]
        cases.append(case)
        cu = case["chunk_us_per_pose"]
        print(
            f"n={n:>8d}  cdpr_jax {case['cdpr_jax_per_s']:10.0f}/s ({case['us_per_pose']:.2f} us/pose, "
            f"chunks {case['chunks']} of {case['call_poses']} in calls of {case['cap']}: "
            f"{cu['min']:.2f}-{cu['max']:.2f} us/pose, "
            f"compile {case['compile_s']:.1f} s)  scipy {case['scipy_per_s']:7.1f}/s  "
            f"ratio {case['ratio']:7.1f}  "
            f"max|dp| {case['max_abs_diff_m']:.1e} m  rss {case['rss_start_mb']:.0f} -> peak "
            f"{case['rss_peak_mb']:.0f} MB (+{case['rss_growth_mb']:.0f})",
            flush=True,
        )
    us = [c["us_per_pose"] for c in cases]
    peaks = [c["rss_peak_mb"] for c in cases if c["cap"] == max(c["cap"] for c in cases)]  # one program
    out = {
        "benchmark": "statics",
        "robot": "am15",
        "dead_length": robot.dead_length,
        "timestamp": datetime.now(UTC).isoformat(),
        "machine": machine_info(load),
        "load_average_1min_at_end": load_average(),
        "backend": backend,
        "targets": {"cdpr_jax_per_s": 1e5, "ratio": 100, "flat_within": 0.2, "compile_s": 10,
                    "accelerator_per_s": 1e7},
        "quick": args.quick,
        "strategy": repr(MAPS),
        "cap": cap,
        "call": args.call or cap,
        "inverse_cap": inverse_cap,
        "repeat": args.repeat,
        "time_per_pose_spread": (max(us) - min(us)) / min(us),
        "rss_peak_spread_mb": max(peaks) - min(peaks),
        "cases": cases,
    }
    if args.resident:
        out["resident"] = resident(robot, min(cap, max(sizes)), rng, repeat=args.repeat,
                                   inverse_cap=inverse_cap)
        r = out["resident"]
        print(f"resident: fast solver alone on {r['n']} poses on the device: {r['per_s']:.0f}/s "
              f"({r['us_per_pose']:.2f} us/pose; {r['failed']} not converged), "
              f"compile {r['compile_s']:.1f} s; direct_batch same chunk: fast solver "
              f"{r['direct_batch_fast_us_per_pose']:.2f}, MAPS {r['direct_batch_maps_us_per_pose']:.2f} "
              f"us/pose (host share {100 * r['engine_host_share']:.0f} %)")
    path = write_results("statics", out, args.json, quick=args.quick)
    print(f"time per pose spread {100 * out['time_per_pose_spread']:.1f} %, peak RSS spread "
          f"{out['rss_peak_spread_mb']:.0f} MB (cases in chunks of {max(c['cap'] for c in cases)}); "
          f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
