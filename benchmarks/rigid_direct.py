"""Direct geometrico-catenary model of a rigid-body platform: `cdpr_jax.batch.direct_batch` on the CoGiRo
preset (8 cables, 6-DOF platform: 7 m + 6 = 62 unknowns per pose) against scipy `root("hybr")` pose by pose
on the same equations written in numpy (`benchmarks/scipy_statics.py`).

Robot `cogiro` (`cj.load_robot("cogiro").robot`: point pulleys, no dead length, a 91 kg platform). Poses
`(x, y, z, roll, pitch, yaw)` (m, degrees) are drawn uniformly (seed `SEED`) in `BOX`: x in [-4, 4],
y in [-3, 3], z in [1, 3.5] m, each angle in [-10, 10] deg (inside the frame, away from the exits), and kept
where the inverse model (`batch.inverse_batch`, untimed) says they are accessible (tension window). The
direct model then runs at the inverse model's unstrained lengths with each pose's moduli perturbed,
`E = E_nom * uniform(0.7, 1.3)` per cable and pose (the `E` argument of `direct_batch`, shape (n, 8)), so
that every pose is a real solve away from its warm start (the inverse model's elastic prediction).

- cdpr_jax: `direct_batch(robot, inv.lengths, E, inv, strategy=..., cap=min(n, cap))` (default strategy
  `solvers.MAPS`, what every batch driver uses; `--strategy` picks another chain) on all n poses in one
  call; default cap 1e4 on a CPU and 1e5 on an accelerator, as `statics.py`. The first call's time is
  `first_s` (trace, compile or load from the persistent cache, and run: `--no-cache` turns the cache off
  so that it is a real compile), then `--repeat` more calls (default 2), the best is `steady_s`;
  `compile_s = first_s - steady_s`; `cpu_per_wall`: the process's CPU time over the wall time of those
  calls (how many cores the solve kept busy). The time includes the engine's host work (padding,
  transfer, gather): what a user's call costs. `retried`: the rows the strategy's first stage left
  unconverged (solved again by the later stages, `batch.direct_batch_counted`); `newton_steps`: the
  histogram of the steps taken. `--host-devices N`: N XLA host devices
  (`--xla_force_host_platform_device_count`, set before JAX loads), over which the engine shards the rows
  (2026-12-24, 2 cores: with 2 host devices the first `direct_batch` call on this robot never returns,
  the process idle in a futex wait, every strategy; `inverse_batch` and am15's `statics.py` run).
- scipy: `direct_geometry_np` (`root(method="hybr")`, finite-difference Jacobian) on `--scipy-poses`
  poses (default 50) picked at random among the case's, with the same lengths and moduli, warm-started
  from its own inverse model (`inverse_geometry_np`, untimed, as cdpr_jax's; its lengths against
  cdpr_jax's: `inverse_lengths_max_abs_diff_m`). Its rate is per pose.
- agreement on the poses where both converged: `max_abs_diff_m` (max |p_cdpr_jax - p_scipy|, m),
  `max_rotation_diff_rad` (the largest angle of `R_cdpr_jax^T R_scipy`, scipy's `Rotation`) and
  `max_tension_rel_diff`; both must be below `AGREE` (1e-9 m and 1e-9 rad).

Targets (`TARGETS`): `cdpr_jax_per_s >= 2e4` equilibria/s on the machine's CPU cores (2 here), and the
per-pose speed ratio `cdpr_jax_per_s / scipy_per_s >= 100`; judged on the largest case (the steady one)
and printed per case. `CDPR_JAX_XLA_FUSION=1` in the environment keeps XLA's default CPU fusion emitters
(the package otherwise selects the legacy ones on the jaxlib it was measured on: half the compile, up to
~9 % slower runs; `docs/performance.md`); the JSON records it (`xla_fusion_env`, `machine.xla_flags`).
Results: `benchmarks/results/rigid_direct-<UTC timestamp>.json` (and `rigid_direct-latest.json`;
`--quick`: `rigid_direct-quick-<stamp>.json`), as the other benchmarks (`_common.write_results`).

Usage: python benchmarks/rigid_direct.py [--quick] [--sizes 1000,10000] [--cap N] [--repeat 2]
       [--scipy-poses 50] [--strategy maps|fixed6|newton] [--host-devices N] [--no-cache] [--json PATH]
"""

from __future__ import annotations

import argparse
import math
import os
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
    rss_mb,
    write_results,
)
from scipy_statics import direct_geometry_np, inverse_geometry_np, params_from_robot  # noqa: E402
from statics import CAP, CAP_ACCELERATOR  # noqa: E402

SEED = 0
ROBOT = "cogiro"
SIZES = "1000,10000"
BOX = (np.array([-4.0, -3.0, 1.0, -10.0, -10.0, -10.0]), np.array([4.0, 3.0, 3.5, 10.0, 10.0, 10.0]))
"""Pose box `(lo, hi)` of `(x, y, z, roll, pitch, yaw)`, m and degrees."""
E_SPREAD = (0.7, 1.3)
"""Each cable's modulus per pose: `E_nom * uniform(*E_SPREAD)`."""
TARGETS = {"cdpr_jax_per_s": 2e4, "ratio": 100}
AGREE = {"max_abs_diff_m": 1e-9, "max_rotation_diff_rad": 1e-9}


def strategies() -> dict:
    """The `--strategy` choices: `direct_batch`'s default chain and two for comparison."""
    from cdpr_jax.core.solvers import MAPS, MORE, Dogleg, FixedNewton, Newton, Retry

    return {
        "maps": MAPS,  # 3 Newton steps on every row, 8 on those left, Dogleg on the rest
        "fixed6": Retry(FixedNewton(steps=6), Retry(MORE, Dogleg())),  # a first pass of 6 steps
        "newton": Retry(Newton(), Dogleg()),  # Newton's loop until converged (32 steps at most), Dogleg
    }


def accessible_poses(robot, n: int, rng, *, cap: int | None = None):
    """`n` accessible poses drawn uniformly in `BOX`: their inverse models (host arrays; `inverse_batch`
    in calls of `cap` rows, default `engine.SMALL`), drawn in batches sized by the fraction accepted so
    far, rounded up to whole calls; their poses (n, 6); the number of candidates drawn and of those
    accessible (the first `n` are kept)."""
    import jax

    from cdpr_jax.batch import inverse_batch
    from cdpr_jax.engine import SMALL

    cap = cap or SMALL
    keep, poses, total, drawn, frac = [], [], 0, 0, 1.0
    while total < n:
        k = max(256, math.ceil(1.1 * (n - total) / frac))
        k = -(-k // cap) * cap if k > cap else k
        P = rng.uniform(*BOX, size=(k, 6))
        inv = inverse_batch(robot, P, cap=cap)
        acc = np.asarray(inv.accessible)
        keep.append(jax.tree_util.tree_map(lambda x, acc=acc: x[acc], inv))
        poses.append(P[acc])
        total, drawn = total + int(acc.sum()), drawn + k
        frac = max(total / drawn, 0.02)
    inv = jax.tree_util.tree_map(lambda *xs: np.concatenate(xs)[:n], *keep)
    return inv, np.concatenate(poses)[:n], drawn, total


def case(robot, n: int, rng, *, strategy, cap: int, repeat: int, inverse_cap: int) -> dict:
    """Draw `n` accessible poses and their moduli, solve them by `direct_batch` (first call, then the best
    of `repeat`); the case's figures, and under `"pick"` what `compare_scipy` needs."""
    import jax

    from cdpr_jax.batch import direct_batch_counted
    from cdpr_jax.core import status as st

    t0 = time.perf_counter()
    inv, poses, drawn, accepted = accessible_poses(robot, n, rng, cap=inverse_cap)
    t_inverse = time.perf_counter() - t0
    E = np.asarray(robot.E, dtype=float) * rng.uniform(*E_SPREAD, size=(n, robot.n_cables))
    call = min(cap, n)

    def solve():
        return direct_batch_counted(robot, inv.lengths, E, inv, strategy=strategy, cap=call)

    first, _, _ = first_and_best(solve, 0)  # trace, compile (or load) and run
    best, c0, w0 = float("inf"), time.process_time(), time.perf_counter()
    for _ in range(repeat):
        t0 = time.perf_counter()
        out, retried = jax.block_until_ready(solve())
        best = min(best, time.perf_counter() - t0)
    cpu_per_wall = (time.process_time() - c0) / (time.perf_counter() - w0)
    status = np.asarray(out.status)
    ok = ~np.asarray(st.failed(status))
    steps = np.asarray(out.iterations)
    return {
        "n": n,
        "cap": call,
        "drawn": drawn,
        "accessible_fraction": accepted / drawn,
        "inverse_s": t_inverse,
        "repeat": repeat,
        "first_s": first,
        "steady_s": best,
        "compile_s": max(first - best, 0.0),
        "us_per_pose": 1e6 * best / n,
        "cpu_per_wall": cpu_per_wall,
        "cdpr_jax_per_s": n / best,
        "converged_fraction": float(ok.mean()),
        "cdpr_jax_status_counts": st.counts(status),
        "retried": int(retried),
        "newton_steps_mean": float(steps.mean()),
        "newton_steps_max": int(steps.max()),
        "newton_steps": {int(k): int(v) for k, v in sorted(Counter(steps.tolist()).items())},
        "peak_rss_mb": rss_mb(),
        "pick": (poses, inv, E, out, ok),
    }


def rotation_angle(Ra, Rb) -> float:
    """The angle (rad) of `Ra^T Rb` (scipy)."""
    from scipy.spatial.transform import Rotation

    return float(Rotation.from_matrix(np.asarray(Ra).T @ np.asarray(Rb)).magnitude())


def compare_scipy(par, poses, inv, E, out, ok, n_pick: int, rng) -> dict:
    """scipy `root("hybr")` pose by pose on `n_pick` of the case's `poses` (its own inverse model as the
    warm start, untimed; `inv.lengths` and `E` as cdpr_jax's) against cdpr_jax's `out` there (`ok`:
    cdpr_jax converged)."""
    n = len(ok)
    pick = np.sort(rng.choice(n, size=min(n_pick, n), replace=False))
    with np.errstate(divide="ignore", invalid="ignore"):  # no dead length: l_d = 0 (unused directions)
        guesses = [inverse_geometry_np(par, poses[i]) for i in pick]
        t0 = time.perf_counter()
        sols = [direct_geometry_np(par, np.asarray(inv.lengths[i]), E[i], g)
                for i, g in zip(pick, guesses, strict=True)]
        t_scipy = time.perf_counter() - t0
    length_in = max(float(np.max(np.abs(g["L_T"] - inv.lengths[i])))
                    for i, g in zip(pick, guesses, strict=True))
    both = [(i, s) for i, s in zip(pick, sols, strict=True) if s["success"] and ok[i]]
    p_jax, R_jax, T_jax = np.asarray(out.p), np.asarray(out.rotation), np.asarray(out.tension)
    nan = float("nan")
    dp = max((float(np.max(np.abs(s["p"] - p_jax[i]))) for i, s in both), default=nan)
    dth = max((rotation_angle(R_jax[i], s["R"]) for i, s in both), default=nan)
    dT = max((float(np.max(np.abs(s["tensions"] - T_jax[i]) / np.abs(s["tensions"]))) for i, s in both),
             default=nan)
    return {
        "scipy_per_s": len(pick) / t_scipy,
        "scipy_ms_per_pose": 1e3 * t_scipy / len(pick),
        "scipy_poses": len(pick),
        "scipy_converged": int(sum(s["success"] for s in sols)),
        "scipy_nfev_mean": float(np.mean([s["nfev"] for s in sols])),
        "compared_poses": len(both),
        "cdpr_jax_not_converged_in_subset": int(np.sum(~ok[pick])),
        "max_abs_diff_m": dp,
        "max_rotation_diff_rad": dth,
        "max_tension_rel_diff": dT,
        "inverse_lengths_max_abs_diff_m": length_in,
        "agree": bool(dp <= AGREE["max_abs_diff_m"] and dth <= AGREE["max_rotation_diff_rad"]),
    }


def _verdict(value: float, target: float) -> str:
    if value >= target:
        return f"PASS ({value / target:.3f}x the target)"
    return f"FAIL (missed by {target / value:.3f}x: {100 * (1 - value / target):.1f} % short)"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="n = 1000 only, 10 scipy poses")
    ap.add_argument("--sizes", default=None, help=f"comma-separated pose counts (default {SIZES})")
    ap.add_argument("--cap", type=int, default=None,
                    help=f"rows per direct_batch call (default {CAP['cpu']} on a CPU, {CAP_ACCELERATOR} on "
                    "an accelerator; min(n, cap))")
    ap.add_argument("--inverse-cap", type=int, default=None,
                    help="rows per inverse_batch call drawing the poses (default 256 on a CPU, --cap else)")
    ap.add_argument("--repeat", type=int, default=2,
                    help="timed calls after the first, best kept (default 2)")
    ap.add_argument("--scipy-poses", type=int, default=50, help="scipy poses per case (default 50)")
    ap.add_argument("--strategy", default="maps", choices=("maps", "fixed6", "newton"),
                    help="direct_batch's solver chain (default maps: solvers.MAPS, direct_batch's default)")
    ap.add_argument("--host-devices", type=int, default=None, metavar="N",
                    help="XLA host devices to shard the batch over (--xla_force_host_platform_device_count, "
                    "set before JAX loads; default: JAX's, 1 on a CPU)")
    ap.add_argument("--no-cache", action="store_true",
                    help="no persistent compilation cache (CDPR_JAX_CACHE_DIR=off): compile_s is a compile")
    add_json_argument(ap, "rigid_direct")
    args = ap.parse_args(argv)
    if args.quick and args.sizes:
        ap.error("--quick runs n = 1000 only: not with --sizes")
    try:
        sizes = [1000] if args.quick else [int(s) for s in (args.sizes or SIZES).split(",")]
    except ValueError:
        ap.error(f"--sizes: expected comma-separated integers, got {args.sizes!r}")
    for name, value in (("sizes", min(sizes)), ("cap", args.cap), ("inverse-cap", args.inverse_cap),
                        ("repeat", args.repeat), ("scipy-poses", args.scipy_poses)):
        if value is not None and value < 1:
            ap.error(f"--{name}: expected positive integers, got {value}")
    if args.no_cache:
        os.environ["CDPR_JAX_CACHE_DIR"] = "off"
    if args.host_devices is not None:
        if args.host_devices < 1:
            ap.error(f"--host-devices: expected a positive integer, got {args.host_devices}")
        if "jax" in sys.modules:
            raise RuntimeError("--host-devices must be set before JAX is imported")
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                                   + f" --xla_force_host_platform_device_count={args.host_devices}").strip()
    load = load_average()

    import jax

    import cdpr_jax as cj
    from cdpr_jax.engine import SMALL
    from cdpr_jax.engine.cache import FUSION_ENV, cache_dir

    backend = jax.default_backend()
    cap = args.cap or CAP.get(backend, CAP_ACCELERATOR)
    inverse_cap = args.inverse_cap or (SMALL if backend == "cpu" else cap)
    n_scipy = 10 if args.quick else args.scipy_poses
    strategy = strategies()[args.strategy]
    robot = cj.load_robot(ROBOT).robot
    par = params_from_robot(robot)
    rng = np.random.default_rng(SEED)
    fusion = os.environ.get(FUSION_ENV, "")
    print(f"{ROBOT} rigid-body direct model ({robot.n_cables} cables, {7 * robot.n_cables + 6} unknowns) on "
          f"{jax.devices()[0]} ({jax.device_count()} device(s), {os.cpu_count()} CPUs, backend {backend}); "
          f"strategy {args.strategy}, calls of min(n, {cap}), best of {args.repeat} after the first; "
          f"{FUSION_ENV}={fusion or '(unset)'}; cache {cache_dir() or 'off'}; load {load}", flush=True)
    cases = []
    for n in sizes:
        c = case(robot, n, rng, strategy=strategy, cap=cap, repeat=args.repeat, inverse_cap=inverse_cap)
        c.update(compare_scipy(par, *c.pop("pick"), n_scipy, rng))
        c["ratio"] = c["cdpr_jax_per_s"] / c["scipy_per_s"]
        cases.append(c)
        print(f"  n={n}: drawn {c['drawn']} ({100 * c['accessible_fraction']:.0f} % accessible, inverse "
              f"{c['inverse_s']:.1f} s untimed); cpu/wall {c['cpu_per_wall']:.2f}; first stage left "
              f"{c['retried']} rows unconverged; Newton "
              f"steps {c['newton_steps']}; statuses "
              f"{ {k: v for k, v in c['cdpr_jax_status_counts'].items() if v} }", flush=True)

    head = (f"{'n':>7} {'first s':>8} {'compile s':>9} {'steady s':>8} {'us/pose':>8} {'eq/s':>9} "
            f"{'conv %':>7} {'scipy ms/pose':>13} {'ratio':>7} {'max|dp| m':>9} {'max dth rad':>11}")
    print(head)
    print("-" * len(head))
    for c in cases:
        print(f"{c['n']:>7d} {c['first_s']:>8.2f} {c['compile_s']:>9.2f} {c['steady_s']:>8.3f} "
              f"{c['us_per_pose']:>8.1f} {c['cdpr_jax_per_s']:>9.0f} {100 * c['converged_fraction']:>7.2f} "
              f"{c['scipy_ms_per_pose']:>13.2f} {c['ratio']:>7.1f} {c['max_abs_diff_m']:>9.1e} "
              f"{c['max_rotation_diff_rad']:>11.1e}")
    top = max(cases, key=lambda c: c["n"])
    verdicts = {
        "cdpr_jax_per_s": top["cdpr_jax_per_s"] >= TARGETS["cdpr_jax_per_s"],
        "ratio": top["ratio"] >= TARGETS["ratio"],
        "agree": all(c["agree"] for c in cases),
    }
    print(f"targets at n={top['n']}:")
    print(f"  equilibria/s {top['cdpr_jax_per_s']:.3g} vs >= {TARGETS['cdpr_jax_per_s']:.0e}: "
          f"{_verdict(top['cdpr_jax_per_s'], TARGETS['cdpr_jax_per_s'])}")
    print(f"  ratio vs scipy {top['ratio']:.1f}x vs >= {TARGETS['ratio']}x: "
          f"{_verdict(top['ratio'], TARGETS['ratio'])}")
    print(f"  agreement with scipy (every case, {sum(c['compared_poses'] for c in cases)} poses): max|dp| "
          f"{max(c['max_abs_diff_m'] for c in cases):.1e} m, max rotation "
          f"{max(c['max_rotation_diff_rad'] for c in cases):.1e} rad, tensions "
          f"{max(c['max_tension_rel_diff'] for c in cases):.1e} rel (<= 1e-9): "
          f"{'PASS' if verdicts['agree'] else 'FAIL'}")
    out = {
        "benchmark": "rigid_direct",
        "robot": ROBOT,
        "n_cables": robot.n_cables,
        "dead_length": robot.dead_length,
        "pulley": str(robot.pulley.kind),
        "timestamp": datetime.now(UTC).isoformat(),
        "machine": machine_info(load),
        "load_average_1min_at_end": load_average(),
        "backend": backend,
        "xla_fusion_env": fusion,
        "cache_dir": None if cache_dir() is None else str(cache_dir()),
        "targets": TARGETS,
        "agree_tolerance": AGREE,
        "verdicts": verdicts,
        "quick": args.quick,
        "seed": SEED,
        "pose_box": {"lo": BOX[0].tolist(), "hi": BOX[1].tolist()},
        "E_spread": list(E_SPREAD),
        "strategy_name": args.strategy,
        "strategy": repr(strategy),
        "cap": cap,
        "inverse_cap": inverse_cap,
        "host_devices": args.host_devices,
        "repeat": args.repeat,
        "cases": cases,
    }
    path = write_results("rigid_direct", out, args.json, quick=args.quick)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
