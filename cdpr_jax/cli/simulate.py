"""`cdpr-jax simulate`: tension laws on a robot along a trajectory (`studies.dynamics.run_laws`).

`finish_dynamics` prints the path check, the modulus and damping of each run with where they came from,
every note and the table of runs. Exit status (the one rule, docs/cli.md): 1 when a run failed; a desired
path that is not ok is a warning (`--strict`: 1).

`--compensate` (issue 11, sec. 1): each law runs again with compensated winch inputs
(`compensated_motion.Compensated`), and the summary puts both tracking errors side by side
(`compensation`, `compensated_runs`); the full catenary model's compensated lengths along the path
(`studies.compensation.along_trajectory`) go to `static_compensation` and `compensated_lengths.*`. A
compensated run that failed also gives exit status 1; a flagged pose of the catenary compensation is a
warning (the dynamics model has straight cables: that model's checks are the path check's).
"""

from __future__ import annotations

import sys

from .common import figure_options, finish_dynamics, out_dir, use_agg


def handle(args) -> int:
    from ..cable.tension import LAWS

    unknown = [x for x in args.law if x not in LAWS]
    if unknown:
        raise ValueError(f"--law: unknown tension law(s) {unknown}; expected {list(LAWS)}")
    options = figure_options(args)
    use_agg()
    from ..robot_file import load_robot
    from ..studies.dynamics import run_laws, write_outputs

    out = out_dir(args, "simulate")
    spec = load_robot(args.robot)
    compensate = getattr(args, "compensate", None)
    if args.compensate_E is not None and compensate is None:
        raise ValueError("--compensate-E: needs --compensate")
    kind, traj, runs = run_laws(
        spec,
        tuple(args.law),
        trajectory=args.trajectory,
        trajectory_csv=args.trajectory_csv,
        E=args.E,
        E_dma_hz=args.E_dma,
        damping_hz=args.damping_hz,
        unilateral=args.unilateral,
        n_out=args.n_out,
        rtol=args.rtol,
        atol=args.atol,
        compensate=compensate,
        compensate_E=args.compensate_E,
    )
    path_lengths = None
    if compensate:
        from ..studies.compensation import along_trajectory

        robot = spec.robot if args.E is None else spec.robot.with_modulus(args.E)
        path_lengths = along_trajectory(robot, traj, runs[0].result.ts)
    summary = write_outputs(out, spec, kind, runs, figures=not args.no_figures, options=options,
                            path_lengths=path_lengths)
    rc = finish_dynamics(summary, out, figures=not args.no_figures, strict=args.strict)
    failed = [r["law"] for r in summary.get("compensated_runs", []) if not r["solver"]["ok"]]
    if failed:
        print(f"cdpr-jax: {len(failed)} run(s) with compensated inputs failed ({', '.join(failed)}): see "
              "compensated_runs in summary.json", file=sys.stderr)
        rc = 1
    st = summary.get("static_compensation")
    if st is not None and not st["ok"]:
        print("cdpr-jax: warning: the catenary model's compensation is flagged along the path: "
              + "; ".join(f"{f['status']} at t = {f['from']:.4g}..{f['to']:.4g} s" for f in st["flagged"]),
              file=sys.stderr)
    return rc
