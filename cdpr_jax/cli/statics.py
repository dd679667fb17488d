"""`cdpr-jax statics`: the inverse and direct geometrico-catenary models at one pose.

Arguments are checked (`cli.common`) before the jitted core in `cdpr_jax.statics` runs. A failed check is
printed on stderr with its `Status` message (`cli.common.check`): the pose not accessible by the inverse
model, or the direct solve not converged, its position outside the frame or a slack cable, give exit
status 1; a tension outside the window or a pulley beyond its limit in the direct model at an accessible
pose is a warning (exit 0: the accessible workspace is the inverse model's, acc. Sec. 3). JSON output has
`null` for every number that is not finite (the position and errors of a solve that did not converge).
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

import numpy as np

from ..core import status
from .common import check, json_text, parse_pose, problem, report_failures, robot_from_args
from .options import statics_args

if TYPE_CHECKING:
    from ..model.robot import Robot


HELP = "inverse and direct geometrico-catenary models at one pose"
"""The one-line help of `cdpr-jax statics` (also its description)."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of `cdpr-jax statics` (no JAX: `--help` does not import it)."""
    statics_args(p)
    p.add_argument("--at", required=True, metavar="X,Y,Z[,ROLL,PITCH,YAW]",
                   help="desired platform pose p_ini: x,y,z (m) for a point mass, x,y,z,roll,pitch,yaw (m, "
                        "degrees, R = Rz Ry Rx) for a rigid-body platform")
    p.add_argument("--json", action="store_true", help="print the result as JSON")


_UNITS = {"tension": "N", "tension_platform": "N"}


def _geometry(g, *fields) -> dict:
    """The per-cable fields of an inverse or direct model (`<field>_N` / `_m`), then its pulley angles
    (deg) and loads (N), as JSON lists."""
    out = {f"{f}_{_UNITS.get(f, 'm')}": np.asarray(getattr(g, f)).tolist() for f in fields}
    angles = ("alpha", "beta", "gamma", "theta")
    out.update({f"{a}_deg": np.degrees(np.asarray(getattr(g, a))).tolist() for a in angles})
    out.update({f"{f}_N": np.asarray(getattr(g, f)).tolist() for f in ("f_c", "f_p")})
    return out


def statics_report(robot: Robot, p_ini, E=None) -> dict:
    """Inverse model at `p_ini`, then the direct model on its lengths: a JSON-able dict."""
    import jax

    from ..batch import direct_batch, inverse_batch

    # through the batch engine and the maps' programs (one call of `engine.SMALL` rows, `solvers.MAPS`):
    # the later stages of the chain compile only where the first leaves the pose unconverged
    first = lambda tree: jax.tree_util.tree_map(lambda x: np.asarray(x)[0], tree)  # noqa: E731
    inv_b = inverse_batch(robot, np.asarray(p_ini, dtype=float)[None])
    E_b = None if E is None else np.asarray(E, dtype=float)[None]
    dg_b = direct_batch(robot, inv_b.lengths, E_b, inv_b)
    inv, dg = first(inv_b), first(dg_b)
    pose = np.asarray(p_ini, dtype=float)
    dp = 1e3 * (np.asarray(dg.p) - pose[:3])  # NaN where the solve failed
    checks = [
        check("inverse model at p_ini (not accessible)", inv.status, warn=False),
        check("direct model", dg.status),
    ]
    straight, slack = None, []
    name = status.name(dg.status)
    if bool(inv.accessible) and name in ("slack", "not_converged"):
        straight = _slack_diagnosis(robot, inv, pose, E)
        if straight is not None:
            slack = straight["slack_cables"]
            checks[-1] = problem("direct model", (
                f"cables {slack} (numbered from 1) go slack at the inverse model's lengths, so the catenary "
                "model (every segment taut) has no equilibrium there; the straight elastic cables' "
                "equilibrium (`straight_elastic`) shows it"))
            checks[-1]["status"] = "slack"
    elif bool(inv.accessible) and name in ("slack", "tension_window"):
        # a converged solve: slack segments, and cables hanging below the window's floor (a cable from below
        # held only by its own weight's catenary, a fraction of a newton)
        low = np.asarray(dg.slack) | (np.asarray(dg.tension_platform) < np.asarray(robot.tension_min))
        slack = (np.flatnonzero(low) + 1).tolist()
        if slack:
            checks[-1]["message"] += (f"; cables {slack} (numbered from 1) are slack: below the lower bound "
                                      "tension_min or pushing")
    if slack:
        checks[-1]["message"] += (
            ". The inverse model's lengths L_T are the geometric ones, stretched by the distributed "
            "tensions; cables that pull against others (from below, fully constrained) carry no "
            "pretension at those lengths and go slack. `cdpr-jax compensate --at ...` gives the lengths "
            "that carry the distributed tensions (as `simulate` starts from them)")
    return {
        "robot": robot.name,
        "dead_length": robot.dead_length,
        "distribution": robot.distribution_name,
        "pulley": robot.pulley.kind,
        "E_pa": np.asarray(robot.E if E is None else E).tolist(),
        "p_ini_m": list(map(float, p_ini)),
        "inverse": {
            "L_T_m": np.asarray(inv.lengths).tolist(),
            **_geometry(inv, "tension", "useful_length", "dead_length", "wrap_length"),
            "accessible": bool(inv.accessible),
            "status": status.name(inv.status),
        },
        "direct": {
            "p_m": np.asarray(dg.p).tolist(),
            **_geometry(dg, "tension", "tension_platform", "useful_length", "dead_length"),
            "residual": float(dg.residual),
            "iterations": int(dg.iterations),
            "status": status.name(dg.status),
        },
        "dp_n_mm": {"vector": dp.tolist(), "norm": float(np.linalg.norm(dp))},
        **(_orientation(pose, dg) if robot.rigid_body else {}),
        "slack_cables": slack,
        **({} if straight is None else {"straight_elastic": straight}),
        "failed_checks": [c for c in checks if c is not None],
    }


def _slack_diagnosis(robot: Robot, inv, pose, E) -> dict | None:
    """Where the catenary model has no equilibrium with every cable taut: the straight elastic cables'
    equilibrium (`statics.straight`) at the inverse model's lengths, each cable unstrained at its chord to
    the desired pose with the stiffness `E A / L_T`; its position, tensions and slack cables, or None when
    no cable goes slack there either."""
    from ..statics.straight import straight_equilibrium

    r = robot if E is None else robot.with_modulus(E)
    chord = np.linalg.norm(np.asarray(robot.exits) - np.asarray(inv.attachment), axis=-1)
    st = straight_equilibrium(r, chord, pose, l0=np.asarray(inv.lengths))
    slack = np.flatnonzero(np.asarray(st.slack))
    if status.name(st.status) == "not_converged" or slack.size == 0:
        return None
    out = {"p_m": np.asarray(st.p).tolist(), "tension_N": np.asarray(st.tension).tolist(),
           "slack_cables": (slack + 1).tolist(), "status": status.name(st.status)}
    if robot.rigid_body:
        from ..model.pose import angle_from

        R = np.asarray(st.rotation)
        out["dtheta_deg"] = float(np.degrees(angle_from(pose[3:], R)))
    return out


def _orientation(pose, dg) -> dict:
    """A rigid body's orientation at the direct model's pose and its error `dtheta_n`, the angle of
    `R_d^T R` (degrees)."""
    from ..model.pose import angle_from, roll_pitch_yaw

    R = np.asarray(dg.rotation)
    return {"rpy_deg": np.asarray(roll_pitch_yaw(R)).tolist(),
            "dtheta_n_deg": float(np.degrees(angle_from(pose[3:], R)))}


def handle(args) -> int:
    _, robot, E = robot_from_args(args)
    p_ini = parse_pose(robot, args.at)
    rep = statics_report(robot, p_ini, E)
    if args.json:
        print(json_text(rep))
    else:
        inv, dg = rep["inverse"], rep["direct"]
        f = lambda xs, k=2: "[" + ", ".join(f"{x:.{k}f}" for x in xs) + "]"  # noqa: E731
        head = (f"robot {rep['robot']} ({rep['pulley']} pulleys, dead length {rep['dead_length']}, tension "
                f"distribution {rep['distribution']})")
        print(head)
        print(
            f"p_ini       {f(rep['p_ini_m'], 4)} m   accessible {inv['accessible']}  "
            f"IGM status {inv['status']}"
        )
        print(f"L_T         {f(inv['L_T_m'], 6)} m")
        print(
            f"tensions    {f(inv['tension_N'])} N (inverse)   {f(dg['tension_N'])} N (direct, at the sheave)"
        )
        print(f"alpha       {f(inv['alpha_deg'])} deg   beta {f(inv['beta_deg'])} deg")
        print(f"gamma       {f(inv['gamma_deg'])} deg   theta {f(inv['theta_deg'])} deg")
        for i, (fc, fp) in enumerate(zip(inv["f_c_N"], inv["f_p_N"], strict=True)):
            print(f"pulley {i}    f_c {f(fc)} N   f_p {f(fp)} N")
        print(f"p           {f(dg['p_m'], 6)} m   status {dg['status']} ({dg['iterations']} Newton steps)")
        d = rep["dp_n_mm"]
        print(f"dp_n_mm     {f(d['vector'])}   norm {d['norm']:.3f}")
        if "dtheta_n_deg" in rep:
            print(f"orientation {f(rep['rpy_deg'], 4)} deg (roll, pitch, yaw)   dtheta_n "
                  f"{rep['dtheta_n_deg']:.4f} deg")
    return report_failures(rep["failed_checks"], args.strict)
