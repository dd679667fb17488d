"""`cdpr-jax worst-case`: the worst-case error Delta p_max over a modulus box at one pose
(`search.pose_accuracy`).

As `cdpr-jax statics`: a failed check (the pose not accessible, the nominal direct model or the solve at
the maximiser failing a check) is printed on stderr with its `Status` message; exit status 1 except for the
direct models' tension window and pulley limit at an accessible pose, which are warnings
(`cli.common.check`); JSON has `null` for every number that is not finite.
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from ..core import status
from .common import check, json_text, pose_robot_box, problem, report_failures
from .options import modulus_box_args, statics_args

HELP = "worst-case error Delta p_max over a modulus box at one pose"
"""The one-line help of `cdpr-jax worst-case` (also its description)."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of `cdpr-jax worst-case` (no JAX: `--help` does not import it)."""
    statics_args(p)
    p.add_argument("--at", required=True, metavar="X,Y,Z[,ROLL,PITCH,YAW]",
                   help="desired platform pose p_ini: x,y,z (m) for a point mass, x,y,z,roll,pitch,yaw (m, "
                        "degrees, R = Rz Ry Rx) for a rigid-body platform")
    modulus_box_args(p)
    p.add_argument("--json", action="store_true", help="print the result as JSON")


def _finite(x: float) -> float:
    """`x`, or NaN where it is not finite (a search whose every solve failed has value -inf)."""
    x = float(x)
    return x if math.isfinite(x) else math.nan


def handle(args) -> int:
    from ..accuracy.search import pose_accuracy

    robot, p_ini, box = pose_robot_box(args)
    r = pose_accuracy(robot, box, p_ini)
    mm = lambda v: (1e3 * np.asarray(v)).tolist()  # noqa: E731
    rep = {
        "robot": robot.name,
        "dead_length": robot.dead_length,
        "distribution": robot.distribution_name,
        "p_ini_m": list(map(float, p_ini)),
        "E_min_pa": np.asarray(box.lo["E"]).tolist(),
        "E_max_pa": np.asarray(box.hi["E"]).tolist(),
        "accessible": r["accessible"],
        "dp_max_mm": _finite(1e3 * r["dp_max"]),
        "dp_max_vector_mm": mm(r["dp_max_vector"]),
        "dp_n_mm": float(1e3 * np.linalg.norm(r["dp_n"])),
        "dp_n_vector_mm": mm(r["dp_n"]),
        "delta_p_mm": float(1e3 * np.linalg.norm(r["delta_p"])),
        "delta_p_vector_mm": mm(r["delta_p"]),
        "delta_p_max_mm": 1e3 * r["delta_p_max"],
        "E_star_pa": np.asarray(r["theta_star"]["E"]).tolist(),
        "omega_volume_m3": r["omega_volume"],
        "vertex_max_mm": 1e3 * r["vertex_max"] if "vertex_max" in r else None,
        "gap_mm": 1e3 * r["gap"] if "gap" in r else None,
        "iterations": r["iterations"],
        "failed_solves": r["n_failed"],
        "status": status.name(r["status"]),
        "status_star": status.name(r["status_star"]),
        "search_problems": r["search_problems"],
        "status_nominal": status.name(r["dgm_status_nominal"]),
    }
    checks = [
        check("inverse model at p_ini (not accessible)", r["igm_status"], warn=False),
        check("nominal direct model", r["dgm_status_nominal"]),
        check("direct model at the worst-case moduli", r["status_star"]),
    ]
    if robot.rigid_body:
        deg = np.degrees
        rep |= {
            "dtheta_n_deg": float(deg(r["dtheta_n"])),
            "dtheta_max_deg": _finite(deg(r["dtheta_max"])),
            "vertex_max_orientation_deg": (float(deg(r["vertex_max_orientation"]))
                                           if "vertex_max_orientation" in r else None),
            "E_star_orientation_pa": np.asarray(r["theta_star_orientation"]["E"]).tolist(),
            "failed_solves_orientation": r["n_failed_orientation"],
            "search_problems_orientation": r["search_problems_orientation"],
        }
        checks.append(check("direct model at the orientation's worst-case moduli",
                            r["status_star_orientation"]))
    checks += [problem("worst-case search", text)
               for text in r["search_problems"] + r.get("search_problems_orientation", [])]
    if r["n_failed"] and not r["search_problems"]:
        checks.append(problem("worst-case search", f"{r['n_failed']} of its solves did not converge (never "
                              "taken as the maximum; the vertex check agrees)", severity="warning"))
    rep["failed_checks"] = [c for c in checks if c is not None]
    if args.json:
        print(json_text(rep))
    else:
        print(
            f"robot {rep['robot']} (dead length {rep['dead_length']}), p_ini {rep['p_ini_m']} m, "
            f"accessible {rep['accessible']}"
        )
        print(f"E box       {np.min(rep['E_min_pa']):.4g} .. {np.max(rep['E_max_pa']):.4g} Pa")
        print(
            f"dp_max_mm   {rep['dp_max_mm']:.3f}"
            + (
                f"  (vertex max {rep['vertex_max_mm']:.3f}, gap {rep['gap_mm']:.2e})"
                if rep["vertex_max_mm"] is not None
                else ""
            )
        )
        print(
            f"dp_n_mm     {rep['dp_n_mm']:.3f}   delta_p_mm {rep['delta_p_mm']:.3f}   "
            f"max |delta p| over Omega {rep['delta_p_max_mm']:.3f}"
        )
        print(f"E_star_pa   {', '.join(f'{e:.4g}' for e in rep['E_star_pa'])}")
        if "dtheta_max_deg" in rep:
            vm = rep["vertex_max_orientation_deg"]
            print(f"dtheta_max  {rep['dtheta_max_deg']:.4f} deg" + (f"  (vertex max {vm:.4f})" if vm else "")
                  + f"   dtheta_n {rep['dtheta_n_deg']:.4f} deg")
        print(
            f"omega_volume_m3 {rep['omega_volume_m3']:.4e}   iterations {rep['iterations']}   "
            f"failed solves {rep['failed_solves']}   status {rep['status']}"
        )
    return report_failures(rep["failed_checks"], args.strict)
