"""`cdpr-jax compensate`: the compensated cable lengths at one pose (`compensation.compensate`) and the
worst-case error that remains with them over the modulus box (`search.pose_accuracy(lengths=...)`),
beside the uncompensated (rigid inverse model) lengths' error. `--robust` adds the robust compensation
(`robust.robust_compensate`: the lengths that minimise the worst case over the box's vertices), its worst
case checked by the same independent search, and what it gains over the nominal compensation.

`residual_mm` is the independent check: the direct model, solved from the rigid start at the compensated
lengths with the nominal moduli, lands that far from `p_d`. As `statics`: a failed check (the pose not
accessible, the compensation not converged or out of the window, the direct model failing) is printed on
stderr and the exit status is 1; JSON has `null` for every number that is not finite.
"""

from __future__ import annotations

import argparse

import numpy as np

from ..core import status
from .common import check, json_text, pose_robot_box, report_failures
from .options import modulus_box_args, statics_args

HELP = ("compensated cable lengths at one pose (the elasto-geometrico-catenary inverse model) and the "
        "worst-case error that remains over a modulus box")
"""The one-line help of `cdpr-jax compensate` (also its description)."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of `cdpr-jax compensate` (no JAX: `--help` does not import it)."""
    statics_args(p)
    p.add_argument("--at", required=True, metavar="X,Y,Z[,ROLL,PITCH,YAW]",
                   help="desired platform pose p_d: x,y,z (m) for a point mass, x,y,z,roll,pitch,yaw (m, "
                        "degrees, R = Rz Ry Rx) for a rigid-body platform")
    modulus_box_args(p)
    p.add_argument(
        "--robust",
        action="store_true",
        help="also the robust compensation: the lengths that minimise the worst case over the modulus box "
        "(not only the nominal moduli's), and what it gains over the nominal compensation",
    )
    p.add_argument("--json", action="store_true", help="print the result as JSON")


def handle(args) -> int:
    import jax

    from ..accuracy.search import pose_accuracy
    from ..batch import compensate_batch, direct_batch, inverse_batch, robust_compensate_batch

    robot, p_d, box = pose_robot_box(args)
    c = jax.tree_util.tree_map(lambda x: np.asarray(x)[0], compensate_batch(robot, p_d[None]))
    inv = inverse_batch(robot, p_d[None])
    d = direct_batch(robot, c.lengths[None], None, inv)
    residual = 1e3 * float(np.linalg.norm(np.asarray(d.p)[0] - p_d[:3]))
    after = pose_accuracy(robot, box, p_d, lengths=c.lengths, n_interior=0)
    before = pose_accuracy(robot, box, p_d, n_interior=0)
    mm = lambda v: (1e3 * np.asarray(v)).tolist()  # noqa: E731
    rep = {
        "robot": robot.name,
        "dead_length": robot.dead_length,
        "distribution": robot.distribution_name,
        "p_d_m": p_d.tolist(),
        "E_min_pa": np.asarray(box.lo["E"]).tolist(),
        "E_max_pa": np.asarray(box.hi["E"]).tolist(),
        "lengths_m": c.lengths.tolist(),
        "rigid_lengths_m": c.rigid_lengths.tolist(),
        "tension_N": c.tension.tolist(),
        "residual_mm": residual,
        "dp_max_mm": 1e3 * after["dp_max"],
        "dp_max_vector_mm": mm(after["dp_max_vector"]),
        "delta_p_mm": float(1e3 * np.linalg.norm(after["delta_p"])),
        "dp_n_mm": float(1e3 * np.linalg.norm(after["dp_n"])),
        "uncompensated": {
            "dp_max_mm": 1e3 * before["dp_max"],
            "dp_n_mm": float(1e3 * np.linalg.norm(before["dp_n"])),
            "delta_p_mm": float(1e3 * np.linalg.norm(before["delta_p"])),
        },
        "status": status.name(c.status),
    }
    if robot.rigid_body:
        from ..model.pose import angle_from

        deg = np.degrees
        rep |= {
            "residual_deg": float(deg(angle_from(p_d[3:], np.asarray(d.rotation)[0]))),
            "dtheta_max_deg": float(deg(after["dtheta_max"])),
            "dtheta_n_deg": float(deg(after["dtheta_n"])),
        }
        rep["uncompensated"] |= {"dtheta_max_deg": float(deg(before["dtheta_max"])),
                                 "dtheta_n_deg": float(deg(before["dtheta_n"]))}
    if not np.isfinite(before["dp_n"]).all():
        # no nominal equilibrium at the rigid lengths (a fully constrained robot's lower cables slack): its
        # worst case would be an equilibrium of another branch (a turned-over platform), not an error
        rep["uncompensated"] = dict.fromkeys(rep["uncompensated"])
    checks = [
        check("inverse model at p_d (not accessible)", after["igm_status"], warn=False),
        check("compensation", c.status),
        check("direct model at the compensated lengths", np.asarray(d.status)[0]),
        check("direct model at the worst-case moduli", after["status_star"]),
    ]
    if args.robust:
        one = lambda tree: jax.tree_util.tree_map(lambda x: np.asarray(x)[0], tree)  # noqa: E731
        r = one(robust_compensate_batch(robot, box, p_d[None], c.lengths[None]))
        ok = bool(np.all(np.isfinite(r.lengths)))
        acc = pose_accuracy(robot, box, p_d, lengths=r.lengths, n_interior=0) if ok else None
        dp = 1e3 * acc["dp_max"] if ok else float("nan")
        rep["robust"] = {
            "lengths_m": r.lengths.tolist(),
            "dp_max_mm": dp,
            "vertex_max_mm": 1e3 * float(r.value),
            "gain_mm": rep["dp_max_mm"] - dp,
            "gain_ratio": rep["dp_max_mm"] / dp if dp > 0 else float("nan"),
            "p_nominal_m": r.p_nominal.tolist(),
            "dp_n_mm": 1e3 * float(np.linalg.norm(r.p_nominal - p_d[:3])),
            "tension_N": r.tension.tolist(),
            "window_active": bool(r.window_active),
            "iterations": int(r.iterations),
            "status": status.name(r.status),
        }
        if robot.rigid_body:  # the objective weighs the orientation (robust.pose_vector)
            from ..model.pose import orientation_scale

            rep["robust"] |= {"dtheta_n_deg": float(np.degrees(r.theta_nominal)),
                              "dtheta_max_deg": float(np.degrees(acc["dtheta_max"])) if ok else float("nan"),
                              "objective": "max over the vertices of sqrt(|dp|^2 + (rho dtheta)^2)",
                              "rho_m": float(orientation_scale(robot.attachments)),
                              "vertex_max_nominal_mm": 1e3 * float(r.value_nominal)}
        checks.append(check("robust compensation (the direct model at its lengths, nominal moduli)",
                            r.status))
        if ok:
            checks.append(check("direct model at the robust lengths' worst-case moduli", acc["status_star"]))
    rep["failed_checks"] = [x for x in checks if x is not None]
    if args.json:
        print(json_text(rep))
    else:
        f = lambda xs, k=4: "[" + ", ".join(f"{x:.{k}f}" for x in xs) + "]"  # noqa: E731
        print(f"robot {rep['robot']} (dead length {rep['dead_length']}), p_d {rep['p_d_m']} m")
        print(f"lengths_m        {f(rep['lengths_m'], 6)} (compensated)")
        print(f"rigid_lengths_m  {f(rep['rigid_lengths_m'], 6)} (inverse model)")
        print(f"residual_mm      {residual:.2e}   status {rep['status']}")
        u = {k: float("nan") if v is None else v for k, v in rep["uncompensated"].items()}
        if robot.rigid_body:
            print(f"orientation      residual {rep['residual_deg']:.2e} deg; dtheta_max_deg "
                  f"{rep['dtheta_max_deg']:.4f} compensated vs {u['dtheta_max_deg']:.4f} rigid")
        print(
            f"over E in {np.min(rep['E_min_pa']):.4g} .. {np.max(rep['E_max_pa']):.4g} Pa: dp_max_mm "
            f"{rep['dp_max_mm']:.3f} compensated vs {u['dp_max_mm']:.3f} rigid; dp_n_mm {rep['dp_n_mm']:.3f} "
            f"vs {u['dp_n_mm']:.3f}; delta_p_mm {rep['delta_p_mm']:.3f} vs {u['delta_p_mm']:.3f}"
        )
        if args.robust:
            r = rep["robust"]
            print(f"robust lengths_m {f(r['lengths_m'], 6)}   status {r['status']}")
            if robot.rigid_body:
                print(f"robust: its objective, {r['objective']} (rho {r['rho_m']:.3g} m): "
                      f"{r['vertex_max_mm']:.3f} mm against {r['vertex_max_nominal_mm']:.3f} mm with the "
                      f"nominal compensation; dtheta_max_deg {r['dtheta_max_deg']:.4f}")
            print(
                f"robust: dp_max_mm {r['dp_max_mm']:.3f} (gain {r['gain_mm']:.3f} mm, {r['gain_ratio']:.3f}x "
                f"over the nominal compensation); the nominal moduli put the platform {r['dp_n_mm']:.3f} mm "
                f"off p_d{' (tension window active)' if r['window_active'] else ''}"
            )
    return report_failures(rep["failed_checks"], args.strict)
