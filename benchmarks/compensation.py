"""Compensation benchmark: `cdpr_jax.batch.compensate_batch` (the elasto-geometrico-catenary inverse model,
`cdpr_jax.statics.compensation.compensate`, jit + vmap over poses) against scipy `root("hybr")` (fsolve) pose
by
pose on the same equations written in numpy.

Robot `am15` (4 cables, universal-joint pulleys, elastic dead lengths, E = E_nom). Poses are drawn
uniformly in `[-6.5, 6.5]^2 x [3, 14]` m and kept where the inverse model says they are accessible. Both
sides solve the square system of the compensation: the direct model's `7 m + 3` equations with the
platform held at `p_d` (`benchmarks/scipy_statics.py: dgm_residual`, an independent numpy implementation)
in the `7 m` cable unknowns and the `m` total lengths `L_T`, plus `m - 3` tension-level equations
`N^T (T_P - tau_IGM) = 0` (N: null space of the inverse model's structure matrix), from the inverse
model's rigid start (not timed on either side).

- cdpr_jax: `compensate_batch(robot, points, cap=n)`: one call over the n poses (optimistix Dogleg);
  `compile_s` is the first call minus the steady time, the steady time the best of 3 calls.
- scipy: `root(method="hybr")` per pose on a subset of each batch (its rate is per pose).

`max_abs_diff_m`: the largest |L_T cdpr_jax - L_T scipy| over the compared poses where both converged.
Results go to benchmarks/results/compensation-*.json.

Usage: python benchmarks/compensation.py [--quick] [--json PATH] [--sizes 1000,10000]
"""

from __future__ import annotations

import argparse
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
from scipy.optimize import root

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import (  # noqa: E402
    add_json_argument,
    first_and_best,
    load_average,
    machine_info,
    rss_mb,
    write_results,
)
from scipy_statics import (  # noqa: E402
    NV,
    _to_base,
    dgm_guess,
    dgm_residual,
    inverse_geometry_np,
    params_from_robot,
)
from statics import _accessible_poses  # noqa: E402

SEED = 0


def compensate_np(par, p_d, tol=1e-10) -> dict:
    """The compensated lengths at `p_d` with scipy `root("hybr")`: unknowns the cable unknowns of the direct
    model (P held at `p_d`) and `L_T`; equations the direct model's and the tension level's."""
    m, F0 = par["A"].shape[0], par["mg"]
    EA = par["E"] * par["S"]
    ig = inverse_geometry_np(par, p_d)
    u = -_to_base(ig["t_D"], ig["e_rho"])  # unit vectors from P towards the sheave exits
    N = np.linalg.svd(u.T)[2][3:].T  # (m, m - 3)
    tau = ig["tensions"]

    def residual(z):
        x, L_T = np.concatenate([p_d, z[: NV * m]]), z[NV * m :]
        y = z[: NV * m].reshape(m, NV)
        T_P = np.hypot(y[:, 1] * F0, y[:, 2] * F0 + par["w"] * y[:, 3])
        return np.concatenate([dgm_residual(x, par, L_T, EA), N.T @ (T_P - tau) / F0])

    z0 = np.concatenate([dgm_guess(par, ig, EA)[3:], ig["L_T"]])
    sol = root(residual, z0, method="hybr", options=dict(xtol=1e-13, maxfev=200 * (NV + 1) * m))
    r = float(np.max(np.abs(residual(sol.x))))
    return {"L_T": sol.x[NV * m :], "residual": r, "success": r <= tol, "nfev": int(sol.nfev)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="n = 256 only, 10 scipy poses")
    ap.add_argument("--sizes", default=None, help="comma-separated batch sizes (default 1000,10000)")
    ap.add_argument("--scipy-poses", type=int, default=50, help="scipy poses per case (default 50)")
    add_json_argument(ap, "compensation")
    args = ap.parse_args(argv)
    load = load_average()


    import cdpr_jax as cj
    from cdpr_jax.batch import compensate_batch
    from cdpr_jax.core import status as st

    sizes = [256] if args.quick else [int(s) for s in (args.sizes or "1000,10000").split(",")]
    n_scipy = 10 if args.quick else args.scipy_poses
    robot = cj.load_robot("am15").robot
    par = params_from_robot(robot)
    rng = np.random.default_rng(SEED)
    cases = []
    for n in sizes:
        P, _ = _accessible_poses(robot, n, rng)
        P = np.asarray(P)
        first, best, out = first_and_best(lambda P=P, n=n: compensate_batch(robot, P, cap=n))
        status, L = np.asarray(out.status), np.asarray(out.lengths)
        idx = rng.choice(n, size=min(n_scipy, n), replace=False)
        t0 = time.perf_counter()
        sols = [compensate_np(par, P[i]) for i in idx]
        t_scipy = time.perf_counter() - t0
        both = [(s, i) for s, i in zip(sols, idx, strict=True) if s["success"] and not st.failed(status[i])]
        diff = max((float(np.max(np.abs(s["L_T"] - L[i]))) for s, i in both), default=float("nan"))
        case = {
            "n": n,
            "cdpr_jax_per_s": n / best,
            "scipy_per_s": len(idx) / t_scipy,
            "ratio": (n / best) / (len(idx) / t_scipy),
            "max_abs_diff_m": diff,
            "compared": len(both),
            "scipy_failed": int(sum(not s["success"] for s in sols)),
            "compile_s": first - best,
            "steady_s": best,
            "us_per_pose": 1e6 * best / n,
            "peak_rss_mb": rss_mb(),
            "cdpr_jax_status_counts": st.counts(status),
            "scipy_nfev_mean": float(np.mean([s["nfev"] for s in sols])),
        }
        cases.append(case)
        print(
            f"n={n}: cdpr_jax {case['cdpr_jax_per_s']:.0f} poses/s (compile {case['compile_s']:.1f} s), "
            f"scipy {case['scipy_per_s']:.1f} poses/s, ratio {case['ratio']:.0f}x, "
            f"max |dL_T| {diff:.2e} m over {len(both)} poses"
        )
    out = {
        "benchmark": "compensation",
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "robot": "am15",
        "machine": machine_info(load),
        "cases": cases,
        "load_average_1min_at_end": load_average(),
    }
    path = write_results("compensation", out, args.json, quick=args.quick)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
