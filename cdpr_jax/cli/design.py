"""`cdpr-jax design`: optimise design parameters for the worst-case error over a region of poses
(`design.optimise`), and check the result with the worst-case search on a denser grid (`design.verify`).

The region is a box gridded by `--grid`; the objective is the worst case over the modulus box's vertices
at each pose, after compensation (or with the rigid lengths, `--uncompensated`), aggregated by its
maximum or a p-norm, every pose kept accessible by a penalty. JSON: `objective_before_mm`,
`objective_after_mm`, `parameters_before`, `parameters_after` (physical units, `units`), `status`,
`constraint_violation` (the largest relative violation after), `history_mm`, and `verification`: the
worst case by `search.worst_case_batch` (the whole box, not only its vertices) at every pose of
`--verify-grid`, before and after; `solves` (`rows`, `retried`, `unconverged`: the direct solves of the
whole optimisation, those the robust solver solved again, those left unconverged) and `history_solves`
(the same per evaluation). The command ends with one line of those totals (on stderr with `--json`).
A design whose region is not accessible, a solve that failed or a verification pose that is not
accessible after is printed on stderr and the exit status is 1.

A rigid-body platform keeps the constant orientation `--orientation` over the region, its objective is
the combined error `sqrt(|dp|^2 + (rho dtheta)^2)` (`error_scale_m`: `rho`, the farthest attachment
point), `--vary attachments` moves the platform's attachment points, and the verification adds the
orientation search's `Delta theta_max` (`before_orientation_deg`, `after_orientation_deg`) and the upper
bound of the combined error it implies (`before_bound_mm`, `after_bound_mm`).
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from ..core import status
from .common import box_from_args, check, json_text, parse_floats, problem, report_failures, robot_from_args
from .options import modulus_box_args, orientation_arg, statics_args

HELP = ("optimise design parameters (exits, winch exit heights, cable area, mass, pretension, a rigid "
        "platform's attachment points) for the "
        "worst-case error over a region of poses, by gradients through the direct model")
"""The one-line help of `cdpr-jax design` (also its description)."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of `cdpr-jax design` (no JAX: `--help` does not import it)."""
    statics_args(p)
    p.add_argument("--vary", required=True, metavar="NAME[,NAME..]", help="design parameters to vary")
    p.add_argument(
        "--region", required=True, metavar="X0,X1,Y0,Y1,Z0,Z1", help="box of poses (m) the objective covers"
    )
    modulus_box_args(p)
    orientation_arg(p, "the objective adds the orientation error, weighted by the platform's size")
    p.add_argument("--grid", default="3,3,3", metavar="NX,NY,NZ", help="poses of the region per axis")
    p.add_argument(
        "--verify-grid",
        default=None,
        metavar="NX,NY,NZ",
        help="the denser grid of the region on which the worst-case search checks the design before and "
        "after (default: 2 n - 1 per axis of --grid)",
    )
    p.add_argument(
        "--objective",
        choices=["max", "pnorm"],
        default="max",
        help="over the poses: the largest worst case, or the smooth p-norm (mean w^p)^(1/p)",
    )
    p.add_argument("--p", type=float, default=8.0, help="the p-norm's exponent (with --objective pnorm)")
    p.add_argument(
        "--uncompensated",
        action="store_true",
        help="command the rigid inverse model's lengths (the objective is Delta p_max) instead of the "
        "compensated ones (the error left after compensation)",
    )
    p.add_argument("--steps", type=int, default=30, help="projected Adam steps")
    p.add_argument(
        "--learning-rate", type=float, default=0.1, help="Adam's step, a fraction of each parameter's range"
    )
    p.add_argument(
        "--range",
        action="append",
        default=None,
        metavar="NAME=LO,HI",
        help="the allowed range of a varied parameter (repeat for several; default: the registry's)",
    )
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--write-robot", default=None, metavar="OUT.toml", help="write the optimised robot file")


def _counts(text: str, option: str) -> tuple[int, int, int]:
    vals = parse_floats(text, option, 3)
    if not all(v == int(v) and v >= 1 for v in vals):
        raise ValueError(f"{option}: expected 3 integer counts >= 1, got {text!r}")
    return tuple(int(v) for v in vals)


def _region(robot, text: str) -> np.ndarray:
    x0, x1, y0, y1, z0, z1 = parse_floats(text, "--region", 6)
    bounds = np.array([[x0, x1], [y0, y1], [z0, z1]])
    if np.any(bounds[:, 0] > bounds[:, 1]):
        raise ValueError(f"--region: expected X0 <= X1, Y0 <= Y1, Z0 <= Z1, got {text!r}")
    lo, hi = np.asarray(robot.frame_min), np.asarray(robot.frame_max)
    if np.any(bounds[:, 0] < lo - 1e-9) or np.any(bounds[:, 1] > hi + 1e-9):
        raise ValueError(f"--region: {text} leaves the frame {lo.tolist()}..{hi.tolist()} of robot "
                         f"{robot.name!r}")
    return bounds


def _ranges(items) -> dict:
    out = {}
    for item in items or ():
        name, sep, rest = item.partition("=")
        if not sep:
            raise ValueError(f"--range: expected NAME=LO,HI, got {item!r}")
        out[name.strip()] = tuple(parse_floats(rest, f"--range {name}", 2))
    return out


def _plain(params: dict) -> dict:
    return {k: np.asarray(v).tolist() for k, v in params.items()}


def handle(args) -> int:
    from ..accuracy.maps import box_grid
    from ..beyond import design
    from .map_grid import with_orientation

    spec, robot, E = robot_from_args(args)
    if E is not None:
        robot = robot.with_modulus(E)
    box = box_from_args(robot, args)
    bounds = _region(robot, args.region)
    grid = _counts(args.grid, "--grid")
    dense = _counts(args.verify_grid, "--verify-grid") if args.verify_grid else tuple(2 * n - 1 for n in grid)
    if args.steps < 0:
        raise ValueError(f"--steps: must be >= 0, got {args.steps}")
    if not (math.isfinite(args.learning_rate) and args.learning_rate > 0):
        raise ValueError(f"--learning-rate: must be > 0, got {args.learning_rate}")
    if not (math.isfinite(args.p) and args.p >= 1):
        raise ValueError(f"--p: must be >= 1, got {args.p}")
    names = [n.strip() for n in args.vary.split(",") if n.strip()]
    space = design.make_space(robot, names, _ranges(args.range))
    settings = design.Settings(kind=args.objective, p=args.p, compensated=not args.uncompensated)
    points = with_orientation(robot, box_grid(bounds, grid), args.orientation)
    res = design.optimise(robot, space, points, box, steps=args.steps, learning_rate=args.learning_rate,
                          settings=settings)
    vpoints = with_orientation(robot, box_grid(bounds, dense), args.orientation)
    before = design.verify(robot, box, vpoints, compensated=settings.compensated)
    after = design.verify(res.robot, box, vpoints, compensated=settings.compensated)
    mm = lambda x: 1e3 * float(x)  # noqa: E731
    rep = {
        "robot": robot.name,
        "dead_length": robot.dead_length,
        "distribution": robot.distribution_name,
        "vary": list(space.names),
        "units": {k: design.PARAMETERS[k].unit for k in space.names},
        "objective": args.objective if args.objective == "max" else f"pnorm (p = {args.p:g})",
        "compensated": settings.compensated,
        "region_m": bounds.tolist(),
        "grid": list(grid),
        "E_min_pa": np.asarray(box.lo["E"]).tolist(),
        "E_max_pa": np.asarray(box.hi["E"]).tolist(),
        "objective_before_mm": mm(res.before.error),
        "objective_after_mm": mm(res.after.error),
        "parameters_before": _plain(res.parameters_before),
        "parameters_after": _plain(res.parameters_after),
        "ranges": {k: [np.asarray(space.ranges.lo[k]).tolist(), np.asarray(space.ranges.hi[k]).tolist()]
                   for k in space.names},
        "constraint_violation": res.after.violation,
        "constraint_violation_before": res.before.violation,
        "best_step": res.best_step,
        "steps": args.steps,
        "history_mm": (1e3 * res.history["error"]).tolist(),
        "history_violation": res.history["violation"].tolist(),
        "failed_solves": res.after.n_failed,
        "solves": res.solves_total._asdict(),
        "history_solves": np.asarray(res.history["solves"]).tolist(),
        "status": status.name(res.status),
        "verification": {
            "method": "search.worst_case_batch over the modulus box at every pose of the denser grid",
            "grid": list(dense),
            "poses_m": vpoints.tolist(),
            "before_mm": mm(before.max),
            "after_mm": mm(after.max),
            "inaccessible_before": int(np.sum(~before.accessible)),
            "inaccessible_after": int(np.sum(~after.accessible)),
            "failed_solves_after": after.n_failed,
        },
    }
    if robot.rigid_body:
        rep["orientation_deg"] = vpoints[0, 3:].tolist()
        rep["error_scale_m"] = float(design.error_scale(robot))
        rep["verification"] |= {
            "before_orientation_deg": math.degrees(before.max_orientation),
            "after_orientation_deg": math.degrees(after.max_orientation),
            "before_bound_mm": mm(before.max_bound),
            "after_bound_mm": mm(after.max_bound),
        }
    checks = []
    if res.status != status.Status.CONVERGED:
        c = check("the design", res.status)
        c["message"] += f" (largest relative violation {res.after.violation:.2e})"
        checks.append(c)
    if np.any(~after.accessible):
        checks.append(problem("verification", f"{int(np.sum(~after.accessible))} pose(s) of the denser grid "
                              "are not accessible with the design after", severity="warning"))
    if after.n_failed:
        checks.append(problem("verification", f"{after.n_failed} solve(s) of the search did not converge",
                              severity="warning"))
    rep["failed_checks"] = checks
    if args.write_robot:
        from ..model.robot_file import write_robot

        how = (f"cdpr-jax design --vary {','.join(space.names)} --region {args.region} --objective "
               f"{rep['objective']}{' --uncompensated' if args.uncompensated else ''}: worst case "
               f"{rep['objective_before_mm']:.3f} -> {rep['objective_after_mm']:.3f} mm")
        rep["wrote"] = str(write_robot(args.write_robot, res.robot, like=spec, provenance={"design": how}))
    total = res.solves_total
    summary = (f"design: {args.steps} steps; {total.retried} of {total.rows} rows were solved again by the "
               f"robust solver; {total.unconverged} left unconverged")
    if args.json:
        print(json_text(rep))
        print(summary, file=sys.stderr)
    else:
        f = lambda d: ", ".join(f"{k} {np.round(np.asarray(v), 4).tolist()} {rep['units'][k]}"  # noqa: E731
                                for k, v in d.items())
        lengths = "compensated" if rep["compensated"] else "rigid"
        print(f"robot {rep['robot']} (dead length {rep['dead_length']}), region {rep['region_m']} m, grid "
              f"{rep['grid']}, objective {rep['objective']}, {lengths} lengths")
        print(f"before: {f(rep['parameters_before'])}: {rep['objective_before_mm']:.3f} mm")
        print(f"after:  {f(rep['parameters_after'])}: {rep['objective_after_mm']:.3f} mm (step "
              f"{rep['best_step']} of {rep['steps']}, violation {rep['constraint_violation']:.1e}, status "
              f"{rep['status']})")
        v = rep["verification"]
        print(f"verified by the worst-case search on {v['grid']} poses: {v['before_mm']:.3f} -> "
              f"{v['after_mm']:.3f} mm")
        if "wrote" in rep:
            print(f"wrote {rep['wrote']}")
        print(summary)
    return report_failures(checks, args.strict)
