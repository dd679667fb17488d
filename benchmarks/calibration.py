"""Calibration benchmark: `cdpr_jax.beyond.calibration.calibrate` (optimistix Levenberg-Marquardt through the
direct model, vmapped over the measurements, Jacobian by forward mode through the implicit adjoint)
against what a user would write: `scipy.optimize.least_squares` with 2-point finite differences over the
package's direct model called point by point (`jax.jit(direct_geometry)` on one pose with
`NewtonThenDogleg`, the robot an argument: one compile), on the same scaled parameters, bounds and warm
starts.

Robot `am15` (4 cables, universal-joint pulleys, elastic dead lengths). Synthetic measurements: the true
robot has moduli `E_nom * E_FACTOR` and (for the 16-parameter case) exits moved by up to a few cm; the
commanded lengths are the nominal inverse model's at poses drawn as in `benchmarks/statics.py`
(`_accessible_poses`), the measured positions the true robot's direct model (`batch.direct_batch`) plus
Gaussian noise (`--noise-mm`, default 0.5 mm per coordinate).

1. Timing, 50 measurements, 4 (E) and 16 (E + exits) parameters: `first_s` is the first call in this
   process (with `--cold`, the default, against an empty temporary compilation cache: the compile of the
   calibration program; the batched inverse / direct programs it also calls are compiled beforehand by the
   data synthesis), `warm_s` the best of 3 later calls (each builds the problem: inverse and direct models
   at the initial parameters, then the fit), `solve_s` the fit alone (the compiled `calibration.solve`
   on a built problem: what the scipy time covers). scipy: one fit (its single-pose program compiled and
   called once before timing). `ratio = scipy_s / warm_s`; `max_rel_diff_E` / `max_abs_diff_exits_m`: the two
   estimates against each other; `z_E`: `(E_hat - E_true) / std`.
2. Before / after (`calibration.accuracy_before_after`): E from 20 noisy measurements at the poses that
   `design_experiment` picks on a 5 x 5 x 5 candidate grid (and, for comparison, the std from 20 random
   accessible poses); the worst case `Delta p_max` and `delta p` at the Table 1 points P1, P2
   (`studies.accuracy.PAPER`) over the paper's box `E_nom +- 30 %` before and over `E_hat +- 2 std`
   (clipped to it) after, with the rigid inverse model's lengths and with each robot's compensated
   lengths; and the true robot's actual error at P1, P2 with the lengths of each.

The machine may be shared with other jobs (`load_average_1min_at_start`): timings are noisy. Results go to
benchmarks/results/calibration-*.json.

Usage: python benchmarks/calibration.py [--quick] [--json PATH] [--n 50] [--noise-mm 0.5] [--keep-cache]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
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

SEED = 0
E_FACTOR = np.array([1.15, 0.9, 1.2, 0.85])
EXIT_SIGMA_M = 0.02


def _synthetic(robot, true_robot, P, noise, rng):
    """Commanded lengths (the nominal inverse model at P) and the true robot's noisy positions."""
    from cdpr_jax.batch import direct_batch, inverse_batch
    from cdpr_jax.core.solvers import ROBUST

    inv = inverse_batch(robot, P)
    L = np.asarray(inv.lengths)
    d = direct_batch(true_robot, L, None, inv, strategy=ROBUST)
    assert np.all(np.isfinite(np.asarray(d.p))), "a true position did not converge"
    return L, np.asarray(d.p) + rng.normal(0.0, noise, P.shape)


def scipy_fit(robot, L, P, params, noise=None):
    """`least_squares` (trust-region reflective, 2-point differences, bounds) over the package's direct
    model called point by point, in the calibration's scaled parameters and from its warm starts."""
    import jax
    from scipy.optimize import least_squares

    from cdpr_jax.beyond import calibration as cb
    from cdpr_jax.core.solvers import NewtonThenDogleg
    from cdpr_jax.statics.equilibrium import direct_geometry

    pb = cb.problem(robot, L, P, params)
    n = len(L)
    par = pb.par
    warm = [jax.tree_util.tree_map(lambda a, i=i: np.asarray(a)[i], pb.guess) for i in range(n)]
    one = jax.jit(lambda rob, L, g: direct_geometry(rob, L, None, g, solver=NewtonThenDogleg()).p)

    def fun(x):
        rob = par.robot_at(np.asarray(x))
        r = np.concatenate([np.asarray(one(rob, L[i], warm[i])) - P[i] for i in range(n)])
        return np.where(np.isfinite(r), r, cb.PENALTY_M)  # a failed solve, as calibrate treats it

    x0, lo, hi = (np.asarray(a) for a in (pb.x0, pb.lo, pb.hi))
    fun(x0)  # compile outside the timing
    t0 = time.perf_counter()
    sol = least_squares(fun, x0, jac="2-point", bounds=(lo, hi), xtol=1e-12, ftol=1e-12, gtol=1e-12)
    t = time.perf_counter() - t0
    return {"x": sol.x * np.asarray(par.scale), "seconds": t, "nfev": int(sol.nfev), "njev": int(sol.njev),
            "cost": float(sol.cost), "status": int(sol.status)}


def timing_case(robot, params, n, noise, rng) -> dict:
    from statics import _accessible_poses

    from cdpr_jax.beyond import calibration as cb
    from cdpr_jax.core import status as st

    truth = {"E": np.asarray(robot.E) * E_FACTOR,
             "exits": np.asarray(robot.exits) + rng.normal(0.0, EXIT_SIGMA_M, (robot.n_cables, 3))}
    truth = {k: truth[k] for k in params}
    P, _ = _accessible_poses(robot, n, rng)
    L, Pm = _synthetic(robot, cb.set_params(robot, truth), np.asarray(P), noise, rng)
    first, warm, cal = first_and_best(lambda: cb.calibrate(robot, L, Pm, params))
    pb = cb.problem(robot, L, Pm, params)
    fit = cb.solve_compiled(cb.LEAST_SQUARES)
    _, solve, _ = first_and_best(lambda: fit(pb), repeat=2)
    sp = scipy_fit(robot, L, Pm, params)
    est = np.concatenate([np.asarray(cal.estimate[k]).ravel() for k in params])
    E_sp = sp["x"][: robot.n_cables]
    case = {
        "params": list(params), "k": int(est.size), "n": n, "noise_mm": 1e3 * noise,
        "first_s": first, "warm_s": warm, "solve_s": solve, "iterations": int(cal.iterations),
        "status": st.name(cal.status), "rms_residual_mm": 1e3 * float(cal.rms_residual),
        "sigma_mm": 1e3 * float(cal.sigma), "unidentifiable": cal.unidentifiable,
        "z_E": ((cal.estimate["E"] - truth["E"]) / cal.std["E"]).tolist(),
        "E_rel_std": (cal.std["E"] / cal.estimate["E"]).tolist(),
        "scipy_s": sp["seconds"], "scipy_nfev": sp["nfev"], "scipy_njev": sp["njev"],
        "scipy_status": sp["status"],
        "ratio": sp["seconds"] / warm,
        "max_rel_diff_E": float(np.max(np.abs(E_sp - cal.estimate["E"]) / cal.estimate["E"])),
        "peak_rss_mb": rss_mb(),
    }
    if "exits" in params:
        case["max_abs_diff_exits_m"] = float(np.max(np.abs(sp["x"][robot.n_cables:] - est[robot.n_cables:])))
        case["max_abs_err_exits_m"] = float(np.max(np.abs(cal.estimate["exits"] - truth["exits"])))
        case["max_exits_std_m"] = float(np.max(cal.std["exits"]))
    print(f"{'+'.join(params)} (k={case['k']}, n={n}): cdpr_jax first {first:.1f} s, warm {warm:.3f} s "
          f"({case['iterations']} iterations); scipy {sp['seconds']:.2f} s ({sp['nfev']} evaluations + "
          f"{sp['njev']} FD Jacobians), ratio {case['ratio']:.0f}x; |E diff| {case['max_rel_diff_E']:.1e} "
          "rel, "
          f"z_E {np.round(case['z_E'], 2).tolist()}")
    return case


def before_after(robot, n, noise, rng) -> dict:
    from statics import _accessible_poses

    from cdpr_jax.batch import compensate_batch, direct_batch, inverse_batch
    from cdpr_jax.beyond import calibration as cb
    from cdpr_jax.cli.calibrate import candidate_grid
    from cdpr_jax.core import status as st
    from cdpr_jax.core.solvers import ROBUST
    from cdpr_jax.studies.accuracy import PAPER
    from cdpr_jax.uncertainty.box import modulus_box

    true_robot = robot.with_modulus(np.asarray(robot.E) * E_FACTOR)
    design = cb.design_experiment(robot, candidate_grid(robot, (5, 5, 5)), n, ("E",))
    L, Pm = _synthetic(robot, true_robot, design.points, noise, rng)
    cal = cb.calibrate(robot, L, Pm, ("E",))
    Pr, _ = _accessible_poses(robot, n, rng)
    Lr, Pmr = _synthetic(robot, true_robot, np.asarray(Pr), noise, rng)
    cal_r = cb.calibrate(robot, Lr, Pmr, ("E",))
    points = {tag: PAPER[tag]["p"] for tag in ("P1", "P2")}
    box = modulus_box(robot, 0.3)
    out = {"n": n, "noise_mm": 1e3 * noise, "E_true_pa": (np.asarray(robot.E) * E_FACTOR).tolist(),
           "E_hat_pa": cal.estimate["E"].tolist(), "E_std_pa": cal.std["E"].tolist(),
           "E_std_random_poses_pa": cal_r.std["E"].tolist(), "design_log_det": float(design.log_det[-1]),
           "status": st.name(cal.status), "points": {}}
    P = np.asarray([points[t] for t in points], dtype=float)
    inv = inverse_batch(robot, P)
    cal_robot = cb.calibrated_robot(robot, cal)
    for compensated in (False, True):
        res = cb.accuracy_before_after(robot, cal, box, points, compensated=compensated)
        # the true robot's actual error with the lengths each side commands
        lengths = {"before": np.asarray(inv.lengths), "after": np.asarray(inv.lengths)}
        if compensated:
            lengths = {"before": np.asarray(compensate_batch(robot, P).lengths),
                       "after": np.asarray(compensate_batch(cal_robot, P).lengths)}
        actual = {}
        for w, Lw in lengths.items():
            p_true = np.asarray(direct_batch(true_robot, Lw, None, inv, strategy=ROBUST).p)
            actual[w] = np.linalg.norm(p_true - P, axis=1)
        key = "compensated" if compensated else "rigid"
        out["E_box_after_pa"] = [np.asarray(v).tolist() for v in res["box_after"]["E"]]
        for i, tag in enumerate(points):
            r = res[tag]
            row = {w: {"dp_max_mm": 1e3 * r[w]["dp_max"], "delta_p_mm": 1e3 * r[w]["delta_p"],
                       "dp_n_mm": 1e3 * r[w]["dp_n"], "actual_mm": 1e3 * float(actual[w][i]),
                       "status_star": st.name(r[w]["status_star"])} for w in ("before", "after")}
            out["points"].setdefault(tag, {})[key] = row
            b, a = row["before"], row["after"]
            print(f"{tag} {key:11s}: dp_max {b['dp_max_mm']:7.2f} -> {a['dp_max_mm']:7.2f} mm, delta_p "
                  f"{b['delta_p_mm']:6.2f} -> {a['delta_p_mm']:6.2f} mm, actual {b['actual_mm']:7.2f} -> "
                  f"{a['actual_mm']:7.2f} mm")
    print(f"E from {n} designed poses: rel std {np.round(cal.std['E'] / cal.estimate['E'], 5).tolist()} vs "
          f"{np.round(cal_r.std['E'] / cal_r.estimate['E'], 5).tolist()} from {n} random poses")
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="10 measurements, E only, no before/after study")
    ap.add_argument("--n", type=int, default=50, help="measurements of the timing cases (default 50)")
    ap.add_argument("--n-study", type=int, default=20, help="measurements of the before/after study "
                    "(default 20)")
    ap.add_argument("--noise-mm", type=float, default=0.5, help="measurement noise per coordinate "
                    "(default 0.5)")
    ap.add_argument("--keep-cache", action="store_true",
                    help="use the configured compilation cache (default: an empty temporary one, so that "
                    "first_s is a cold compile)")
    add_json_argument(ap, "calibration")
    args = ap.parse_args(argv)
    load = load_average()
    if not args.keep_cache:
        os.environ["CDPR_JAX_CACHE_DIR"] = tempfile.mkdtemp(prefix="cdpr-calibration-bench-")

    import cdpr_jax as cj

    robot = cj.load_robot("am15").robot
    rng = np.random.default_rng(SEED)
    noise = 1e-3 * args.noise_mm
    n = 10 if args.quick else args.n
    cases = [timing_case(robot, params, n, noise, rng) for params in ((("E",),) if args.quick else
                                                                       (("E",), ("E", "exits")))]
    out = {
        "benchmark": "calibration",
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "robot": "am15",
        "machine": machine_info(load),
        "cold_cache": not args.keep_cache,
        "cases": cases,
    }
    if not args.quick:
        out["before_after"] = before_after(robot, args.n_study, noise, rng)
    out["load_average_1min_at_end"] = load_average()
    path = write_results("calibration", out, args.json, quick=args.quick)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
