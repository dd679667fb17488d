"""`cdpr-jax run`: the built-in default study (the accuracy study on am15, or `--study dynamics`)."""

from __future__ import annotations

import argparse

from .common import figure_options, finish_dynamics, out_dir, use_agg
from .options import DEFAULT_OUT, distribution_arg, figure_args

HELP = "the built-in default study (writes figures and summary.json)"
"""The one-line help of `cdpr-jax run` (also its description)."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of `cdpr-jax run` (no JAX: `--help` does not import it)."""
    p.add_argument(
        "--out",
        default=None,
        help=f"output directory (default: {DEFAULT_OUT['run']}, with --study dynamics "
        f"{DEFAULT_OUT['run-dynamics']})",
    )
    p.add_argument(
        "--study",
        choices=["dynamics", "accuracy"],
        default="accuracy",
        help="accuracy (default): the accuracy paper's study on am15 (Table 1 points, workspace, helix, "
        "planes, Omega; both dead-length readings: ~34 s on 2 CPU cores from an empty compilation cache, "
        "~10 s warm); dynamics: the illustrative helix with every tension law",
    )
    p.add_argument(
        "--dead-length",
        choices=["both", "elastic", "rigid"],
        default="both",
        help="accuracy study: the dead-length reading(s) to run: elastic (the paper's equations read "
        "literally: the ~15 m winch-to-pulley segment stretches; Table 1 comes out 1.5-3.4x the paper), "
        "rigid (it does not stretch: Delta p_n and Delta p_max within ~10 %% of Table 1) or both (each "
        "with its figures in OUT/elastic/ and OUT/rigid/, side by side in OUT/report.md and summary.json)",
    )
    distribution_arg(p)
    figure_args(p)


def handle(args) -> int:
    use_agg()
    options = figure_options(args)
    if args.study == "accuracy":
        out = out_dir(args, "run")
        from ..studies.accuracy import default_study

        s = default_study(out, dead_length=args.dead_length, options=options, distribution=args.distribution)
        print((out / "report.md").read_text())
        readings = s["dead_lengths"]
        print(
            f"wrote {out}/summary.json and report.md (dead length {' and '.join(readings)}"
            + (" side by side" if len(readings) > 1 else "")
            + "), and in "
            + ", ".join(f"{out}/{r}/" for r in readings)
            + f": accuracy.npz, summary.json, report.md and figures ({len(s['figures'])} in all, "
            f"{options.format}, {options.dpi} dpi)"
        )
        return 0
    from ..studies.dynamics import default_study

    out = out_dir(args, "run-dynamics")
    summary = default_study(out, options=options, distribution=args.distribution)
    return finish_dynamics(summary, out, strict=args.strict)
