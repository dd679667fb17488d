"""`cdpr-jax simulate`: tension laws on a robot along a trajectory (`studies.dynamics.run_laws`)."""

from __future__ import annotations

from pathlib import Path

from .common import finish_dynamics, use_agg


def handle(args) -> int:
    from ..cable.tension import LAWS

    unknown = [x for x in args.law if x not in LAWS]
    if unknown:
        raise ValueError(f"--law: unknown tension law(s) {unknown}; expected {list(LAWS)}")
    use_agg()
    from ..robot_file import load_robot
    from ..studies.dynamics import run_laws, write_outputs

    out = Path(args.out)
    spec = load_robot(args.robot)
    kind, _, runs = run_laws(
        spec,
        tuple(args.law),
        trajectory=args.trajectory,
        E=args.E,
        E_dma_hz=args.E_dma,
        damping_hz=args.damping_hz,
        unilateral=args.unilateral,
        n_out=args.n_out,
        rtol=args.rtol,
        atol=args.atol,
    )
    summary = write_outputs(out, spec, kind, runs, figures=not args.no_figures)
    return finish_dynamics(summary, out)
