"""`cdpr-jax run`: the built-in default study (the accuracy study on am15, or `--study dynamics`)."""

from __future__ import annotations

from .common import figure_options, finish_dynamics, out_dir, use_agg


def handle(args) -> int:
    use_agg()
    options = figure_options(args)
    if args.study == "accuracy":
        out = out_dir(args, "run")
        from ..studies.accuracy import default_study

        s = default_study(out, dead_length=args.dead_length, options=options)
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
    return finish_dynamics(default_study(out, options=options), out, strict=args.strict)
