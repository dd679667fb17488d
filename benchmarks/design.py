"""Design benchmark: one design iteration (the objective and its gradient, `cdpr_jax.beyond.design`) over a
region of 1e3 poses, against finite differences with the same model.

Robot `am15`, modulus box `E_nom +- 30 %` (16 vertices), compensated lengths, objective the largest worst
case over the region; the region is the grid `--grid` (default 10 x 10 x 10) of `[-2, 2]^2 x [3, 11]` m.
Design parameters: `winch_z_shared,cable_diameter` (k = 2) and `winch_z,cable_diameter` (k = 5, one
winch height per pillar).

- `iteration_s`: `design.objective` (value and gradient): the solves without derivatives
  (`design.solve_roots`: inverse model, compensation, compensated equilibrium, the 16 vertices at every
  pose: 18 solves a pose) plus the derivative program (`design.terms_from_roots`: forward mode, one
  tangent per parameter, one Newton step from each root); both timed apart too (`roots_s`, `terms_s`);
- finite differences with the same model evaluate only the value (`solve_roots`): forward differences
  `(k + 1) roots_s`, central `2 k roots_s`; `ratio_forward`, `ratio_central` are those over
  `iteration_s`. The central differences are run once (step `1e-5` of each normalised range) on the
  smooth p-norm of the same worst cases (`p = 8`; the max has kinks where symmetric poses tie) and
  compared with its gradient (`max_rel_diff`).

`--robot cogiro`: the rigid-body platform (issue 19), 256 vertices, the region `[-3, 3] x [-2, 2] x
[1.5, 3]` m at the constant orientation (roll, pitch, yaw) = (2, 0, 5) deg, the objective the combined
error `sqrt(|dp|^2 + (rho dtheta)^2)`; designs `mass` (k = 1) and `attachments` (k = 24, the platform's
geometry).

Steady times are the best of `--repeat` calls after a first (compiling) one. The machine may be shared
with other jobs (`load_average_1min_at_start`): timings are noisy. Results go to
benchmarks/results/design-*.json.

Usage: python benchmarks/design.py [--quick] [--json PATH] [--grid 10,10,10] [--repeat 3] [--robot cogiro]
"""

from __future__ import annotations

import argparse
import sys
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

CASES = {  # robot: (region, designs, constant orientation of a rigid body)
    "am15": (np.array([[-2.0, 2.0], [-2.0, 2.0], [3.0, 11.0]]),
             (("winch_z_shared", "cable_diameter"), ("winch_z", "cable_diameter")), None),
    "cogiro": (np.array([[-3.0, 3.0], [-2.0, 2.0], [1.5, 3.0]]), (("mass",), ("attachments",)),
               np.array([2.0, 0.0, 5.0])),
}
FD_STEP = 1e-5
PNORM = 8.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="a 4 x 4 x 4 region, one repeat")
    ap.add_argument("--grid", default="10,10,10", help="region grid NX,NY,NZ (default 10,10,10: 1e3 poses)")
    ap.add_argument("--repeat", type=int, default=3, help="steady calls after the first (default 3)")
    ap.add_argument("--robot", choices=sorted(CASES), default="am15", help="the robot (default am15)")
    add_json_argument(ap, "design")
    args = ap.parse_args(argv)
    load = load_average()

    import cdpr_jax as cj
    from cdpr_jax.accuracy.maps import box_grid
    from cdpr_jax.beyond import design
    from cdpr_jax.core import status
    from cdpr_jax.uncertainty.box import modulus_box

    grid = (4, 4, 4) if args.quick else tuple(int(v) for v in args.grid.split(","))
    repeat = 1 if args.quick else args.repeat
    robot = cj.load_robot(args.robot).robot
    box = modulus_box(robot, 0.3)
    region, designs, rpy = CASES[args.robot]
    points = box_grid(region, grid)
    if rpy is not None:
        points = np.concatenate([points, np.broadcast_to(rpy, (len(points), 3))], axis=1)
    settings = design.DEFAULT
    cases = []
    for names in designs:
        space = design.make_space(robot, names)
        u = np.asarray(space.unit(robot))
        k = space.size
        first, it_s, ev = first_and_best(lambda: design.objective(robot, space, points, box, u), repeat)  # noqa: B023
        _, roots_s, (rows, worst, _) = first_and_best(
            lambda: design.solve_roots(robot, space, box, u, points, settings), repeat  # noqa: B023
        )
        _, terms_s, terms = first_and_best(lambda: design.terms_from_roots(robot, space, u, rows), repeat)  # noqa: B023
        # the check on the smooth p-norm (the max has kinks where symmetric poses tie: there central
        # differences average the one-sided derivatives, the gradient is one of them)
        smooth = design.Settings(kind="pnorm", p=PNORM)
        g = design.aggregate(terms, smooth).grad
        pnorm = lambda w: np.mean(w[np.isfinite(w)] ** PNORM) ** (1 / PNORM)  # noqa: E731
        t0 = time.perf_counter()
        fd = np.zeros(k)
        for i in range(k):
            e = np.eye(k)[i] * FD_STEP
            vals = [pnorm(design.solve_roots(robot, space, box, u + s * e, points, settings)[1])
                    for s in (1, -1)]
            fd[i] = (vals[0] - vals[1]) / (2 * FD_STEP)
        central_s = time.perf_counter() - t0
        rel = np.abs(g - fd) / np.maximum(np.abs(fd), 1e-12)
        case = {
            "names": list(names),
            "k": k,
            "n_poses": len(points),
            "solves_per_pose": 2 + 2**robot.n_cables,
            "iteration_s": it_s,
            "roots_s": roots_s,
            "terms_s": terms_s,
            "compile_s": first - it_s,
            "forward_fd_s": (k + 1) * roots_s,
            "central_fd_s": 2 * k * roots_s,
            "central_fd_measured_s": central_s,
            "ratio_forward": (k + 1) * roots_s / it_s,
            "ratio_central": 2 * k * roots_s / it_s,
            "objective_mm": 1e3 * ev.error,
            "grad": ev.grad.tolist(),
            "grad_pnorm": g.tolist(),
            "grad_pnorm_central_fd": fd.tolist(),
            "max_rel_diff": float(np.max(rel)),
            "status": status.name(ev.status),
            "n_failed": ev.n_failed,
            "peak_rss_mb": rss_mb(),
        }
        cases.append(case)
        print(f"{','.join(names)} (k = {k}), {len(points)} poses: one iteration {it_s:.2f} s (solves "
              f"{roots_s:.2f} s + gradient {terms_s:.2f} s; compile {case['compile_s']:.1f} s); finite "
              f"differences {case['forward_fd_s']:.2f} s forward, {case['central_fd_s']:.2f} s central: "
              f"{case['ratio_forward']:.2f}x, {case['ratio_central']:.2f}x; p-norm gradient vs central FD "
              f"{case['max_rel_diff']:.1e}")
    out = {
        "benchmark": "design",
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "robot": args.robot,
        "region_m": region.tolist(),
        "orientation_deg": None if rpy is None else rpy.tolist(),
        "grid": list(grid),
        "quick": args.quick,
        "machine": machine_info(load),
        "note": "shared machine: timings are noisy (see machine.load_average_1min_at_start)",
        "cases": cases,
        "load_average_1min_at_end": load_average(),
    }
    name = "design" if args.robot == "am15" else f"design_{args.robot}"
    path = write_results(name, out, args.json, quick=args.quick)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
