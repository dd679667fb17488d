"""Command line: `cdpr-jax run | simulate | statics | worst-case | compensate | calibrate | design | map |
robots | cache`.

This module builds the parser with the standard library only: building it, `--help` (of the program and
of every subcommand) and an argument error (exit status 2) import neither JAX nor numpy, scipy or
matplotlib. The subcommand's handler module (`cli/run.py`, `cli/simulate.py`, ...) is imported only when
it runs. Argument validation happens in the handlers (`cli/common.py`) and in `studies`/`robot_file`,
before anything is jitted; errors are printed as one line and exit with status 2.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import re
import sys

from .. import __version__

LAW_NAMES = ("linear-frozen", "linear-current", "log", "log-damped")
"""Names of the tension laws (`cdpr_jax.cable.tension.LAWS`, which imports JAX), for the help text only;
`--law` is validated against `LAWS` itself when `simulate` runs (a test checks the two agree)."""

HANDLERS = {
    "run": "run",
    "simulate": "simulate",
    "statics": "statics",
    "worst-case": "worst_case",
    "compensate": "compensate",
    "calibrate": "calibrate",
    "design": "design",
    "map": "map_grid",  # not `map`: a submodule of that name would shadow the builtin in this package
    "robots": "robots",
    "cache": "cache",
}
"""Subcommand -> handler module of this package (each defines `handle(args) -> int`)."""

DESCRIPTION = ("cdpr-jax: cable-driven parallel robots with sagging, elastic cables on JAX (the dynamics "
               "and accuracy papers' models, worst cases over modulus boxes, maps, compensation, "
               "calibration and design).")
EPILOG = ("Exit status: 0 when the command has an answer (warnings on stderr and in the JSON status); 1 "
          "when it has none (a solve did not converge, the inverse model found no tensions), or on a "
          "warning with --strict; 2 for bad input. Run `cdpr-jax COMMAND --help` for a command's options.")

LOGGER = "cdpr_jax"
LOG_FORMAT = "cdpr-jax: %(message)s"


FIGURE_FORMATS = ("png", "pdf", "svg")
"""`--format` choices (`cdpr_jax.plotting.style.FORMATS`, which imports matplotlib; a test checks that
they agree)."""

DEFAULT_OUT = {
    "run": "cdpr-out",
    "run-dynamics": "cdpr-dynamics",
    "simulate": "cdpr-simulate",
    "map": "cdpr-map",
}
"""Default output directory of each command (and of `run --study dynamics`): one each, so that no command
overwrites or resumes another's results."""


class _Parser(argparse.ArgumentParser):
    """`argparse` that takes a value starting with `-` followed by a digit or a dot as a value, not as an
    option: `--at -1,0,7`, `--E -1e11` (refused later with a clear message), `--bounds -5,5,-5,5,0,12`.
    (argparse's own rule only accepts plain negative numbers such as `-1` or `-2.5`.) No option of the
    program looks like a negative number, so nothing is lost."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(r"^-\.?\d")


class _HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Every option's help ends with its default (or says it is required); an explicit `(default ...)` in
    the help text is kept as written, switches read `(default: off)`, lists are joined with spaces."""

    def _get_help_string(self, action):
        text = action.help or ""
        if "(default" in text or "%(default)" in text or action.default is argparse.SUPPRESS:
            return text
        if not action.option_strings:
            return text
        if action.required:
            return text + " (required)"
        if action.default is None or action.default is False:
            return text + " (default: off)" if action.nargs == 0 else text + " (default: none)"
        if isinstance(action.default, list | tuple):
            return text + " (default: " + " ".join(map(str, action.default)).replace("%", "%%") + ")"
        return text + " (default: %(default)s)"


def _global_options(p: argparse.ArgumentParser, *, top: bool) -> None:
    """--no-cache / --cache-dir, -q / -v: on the program (`top`) and again on every subcommand, where
    their defaults are suppressed so that a value given before the subcommand is not overwritten."""
    default = (lambda v: v) if top else (lambda v: argparse.SUPPRESS)
    g = p.add_argument_group("global options (before or after the subcommand)")
    cache = g.add_mutually_exclusive_group()
    cache.add_argument(
        "--no-cache",
        action="store_true",
        default=default(False),
        help="turn the persistent compilation cache off (sets CDPR_JAX_CACHE_DIR=off) (default: on)",
    )
    cache.add_argument(
        "--cache-dir",
        default=default(None),
        metavar="DIR",
        help="persistent compilation cache directory (sets CDPR_JAX_CACHE_DIR=DIR) (default: "
        "$CDPR_JAX_CACHE_DIR, else $JAX_COMPILATION_CACHE_DIR, else $XDG_CACHE_HOME/cdpr_jax/jax or "
        "~/.cache/cdpr_jax/jax)",
    )
    verbosity = g.add_mutually_exclusive_group()
    verbosity.add_argument(
        "-q",
        "--quiet",
        dest="verbosity",
        action="store_const",
        const=-1,
        default=default(0),
        help="print warnings and errors only, no progress stages (default: stage messages shown)",
    )
    verbosity.add_argument(
        "-v",
        "--verbose",
        dest="verbosity",
        action="store_const",
        const=1,
        default=default(0),
        help="also print debugging messages (default: stage messages only)",
    )


def build_parser() -> argparse.ArgumentParser:
    """The `cdpr-jax` parser (standard library only)."""
    p = _Parser(prog="cdpr-jax", description=DESCRIPTION, epilog=EPILOG, formatter_class=_HelpFormatter)
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    _global_options(p, top=True)
    sub = p.add_subparsers(dest="cmd", required=True, metavar="COMMAND")

    def command(name: str, help: str) -> argparse.ArgumentParser:
        c = sub.add_parser(name, help=help, description=help, formatter_class=_HelpFormatter)
        _global_options(c, top=False)
        c.add_argument(
            "--strict",
            action="store_true",
            help="exit 1 on warnings too (a converged answer whose platform leaves the frame, a slack cable, "
            "a tension outside the window, a pulley beyond its range, solves that failed in a sweep); "
            "without it the exit status is 1 only where there is no answer (see docs/cli.md)",
        )
        return c

    r = command("run", "the built-in default study (writes figures and summary.json)")
    r.add_argument(
        "--out",
        default=None,
        help=f"output directory (default: {DEFAULT_OUT['run']}, with --study dynamics "
        f"{DEFAULT_OUT['run-dynamics']})",
    )
    r.add_argument(
        "--study",
        choices=["dynamics", "accuracy"],
        default="accuracy",
        help="accuracy (default): the accuracy paper's study on am15 (Table 1 points, workspace, helix, "
        "planes, Omega; both dead-length readings: ~35 s on 2 CPU cores from an empty compilation cache, "
        "~16 s warm); dynamics: the illustrative helix with every tension law",
    )
    r.add_argument(
        "--dead-length",
        choices=["both", "elastic", "rigid"],
        default="both",
        help="accuracy study: the dead-length reading(s) to run: elastic (the paper's equations read "
        "literally: the ~15 m winch-to-pulley segment stretches; Table 1 comes out 1.5-3.4x the paper), "
        "rigid (it does not stretch: Delta p_n and Delta p_max within ~10 %% of Table 1) or both (each "
        "with its figures in OUT/elastic/ and OUT/rigid/, side by side in OUT/report.md and summary.json)",
    )
    _figure_args(r)

    rb = command("robots", "list the built-in robot presets")
    rb.add_argument("--json", action="store_true", help="print the presets as JSON")
    from . import cache as cache_cmd

    cache_cmd.add_parser(command)

    s = command("simulate", "simulate tension laws on a robot along a trajectory")
    s.add_argument("--robot", required=True, help="preset name or path to a robot TOML file")
    g = s.add_mutually_exclusive_group()
    g.add_argument(
        "--trajectory",
        choices=["helix", "trapezoid"],
        default=None,
        help="trajectory of the robot file (default: its helix, else its first trajectory)",
    )
    g.add_argument(
        "--trajectory-csv",
        default=None,
        metavar="PATH",
        help="a trajectory from a CSV file with a header: columns t,x,y,z (platform positions, s and m) "
        "or t,l1,...,lm (cable lengths, m) (default: off, the robot file's trajectory)",
    )
    s.add_argument(
        "--law", nargs="+", default=["log"], metavar="LAW", help=f"one or more of {', '.join(LAW_NAMES)}"
    )
    g = s.add_mutually_exclusive_group()
    g.add_argument(
        "--E",
        type=float,
        default=None,
        help="Young's modulus (Pa) on the robot's cable area (default: the robot file's modulus)",
    )
    g.add_argument(
        "--E-dma",
        type=float,
        default=None,
        metavar="HZ",
        help="use E'(f) and c(f) from the DMA Table 1 at this frequency (default: off)",
    )
    s.add_argument(
        "--damping-hz",
        type=float,
        default=2.0,
        help="DMA frequency for c when log-damped is asked and the robot has no damping",
    )
    s.add_argument("--unilateral", action="store_true", help="cables cannot push: T = max(T, 0)")
    s.add_argument(
        "--compensate",
        nargs="?",
        const="dynamic",
        default=None,
        choices=["dynamic", "static"],
        help="also run each law with compensated winch inputs and report both tracking errors: l_ref such "
        "that the law's static tensions at p_d give the desired acceleration (dynamic, the default when "
        "the option is given: inverse dynamics feedforward) or balance the weight only (static); also the "
        "full catenary model's compensated lengths L_T along the path (default: off)",
    )
    s.add_argument(
        "--compensate-E",
        type=float,
        default=None,
        metavar="PA",
        help="with --compensate: the modulus the compensation assumes (the simulation keeps the robot's or "
        "--E's), to see the tracking error a modulus error leaves (default: the simulated modulus)",
    )
    s.add_argument("--n-out", type=int, default=501, help="number of output times")
    s.add_argument("--rtol", type=float, default=1e-8, help="relative tolerance of the ODE solver")
    s.add_argument("--atol", type=float, default=1e-10, help="absolute tolerance of the ODE solver")
    s.add_argument("--no-figures", action="store_true", help="write no figures")
    _figure_args(s)
    s.add_argument("--out", default=DEFAULT_OUT["simulate"], help="output directory")

    st = command("statics", "inverse and direct geometrico-catenary models at one pose")
    _statics_args(st)
    st.add_argument("--at", required=True, metavar="X,Y,Z", help="desired platform position p_ini (m)")
    st.add_argument("--json", action="store_true", help="print the result as JSON")

    wc = command("worst-case", "worst-case error Delta p_max over a modulus box at one pose")
    _statics_args(wc)
    wc.add_argument("--at", required=True, metavar="X,Y,Z", help="desired platform position p_ini (m)")
    _modulus_box_args(wc)
    wc.add_argument("--json", action="store_true", help="print the result as JSON")

    cp = command(
        "compensate",
        "compensated cable lengths at one pose (the elasto-geometrico-catenary inverse model) and the "
        "worst-case error that remains over a modulus box",
    )
    _statics_args(cp)
    cp.add_argument("--at", required=True, metavar="X,Y,Z", help="desired platform position p_d (m)")
    _modulus_box_args(cp)
    cp.add_argument(
        "--robust",
        action="store_true",
        help="also the robust compensation: the lengths that minimise the worst case over the modulus box "
        "(not only the nominal moduli's), and what it gains over the nominal compensation",
    )
    cp.add_argument("--json", action="store_true", help="print the result as JSON")

    # --- calibrate (cli/calibrate.py) ---
    cb = command(
        "calibrate",
        "identify the moduli (and optionally exits, winch exits, mass, pulley centre of gravity) from "
        "measured (cable lengths, platform position) pairs by least squares through the direct model",
    )
    _statics_args(cb)
    cb.add_argument(
        "--data",
        default=None,
        metavar="F.csv",
        help="measurements: a CSV with a header row L1,...,Lm,x,y,z (m), one measurement a row (required "
        "unless --suggest)",
    )
    cb.add_argument(
        "--params",
        default="E",
        metavar="NAME[,NAME..]",
        help="parameters to identify: E, exits, winch_exits, mass, pulley_cog",
    )
    cb.add_argument(
        "--noise-mm",
        type=float,
        default=None,
        help="known measurement noise per coordinate (mm) for the covariance (default: estimated from the "
        "residuals)",
    )
    cb.add_argument(
        "--suggest",
        type=int,
        default=None,
        metavar="N",
        help="also choose the N poses that best determine the parameters (greedy D-optimal) among the "
        "--candidates grid (default: off)",
    )
    cb.add_argument(
        "--candidates",
        default="5,5,5",
        metavar="NX,NY,NZ",
        help="--suggest: candidate poses at the cell centres of this grid over the robot's frame",
    )
    cb.add_argument(
        "--plan-csv",
        default=None,
        metavar="OUT.csv",
        help="--suggest: write the suggested poses as a measurement CSV (commanded lengths; x,y,z the "
        "nominal model's prediction, to be replaced by the measured positions)",
    )
    cb.add_argument(
        "--accuracy-at",
        action="append",
        default=[],
        metavar="X,Y,Z",
        help="also the worst case and delta p at this pose (repeatable) before (the --rel/--E-bounds box) "
        "and after calibration (E +- --k-sigma std inside it) (default: none)",
    )
    _modulus_box_args(cb)
    cb.add_argument("--k-sigma", type=float, default=2.0, help="--accuracy-at: the calibrated box E +- k std")
    cb.add_argument(
        "--compensated",
        action="store_true",
        help="--accuracy-at: command each robot's compensated lengths (as compensate) instead of the rigid "
        "inverse model's, so that only the uncertainty over its box is left",
    )
    cb.add_argument(
        "--reject-outliers",
        action="store_true",
        help="fit again without the measurements whose residuals exceed 5 robust standard deviations "
        "(trimmed least squares, until none is left); without it they are only flagged (a warning)",
    )
    cb.add_argument("--json", action="store_true", help="print the result as JSON")
    cb.add_argument("--write-robot", default=None, metavar="OUT.toml", help="write the calibrated robot file")
    # --- end calibrate ---

    # --- design (cli/design.py) ---
    dg = command(
        "design",
        "optimise design parameters (exits, winch exit heights, cable area, mass, pretension) for the "
        "worst-case error over a region of poses, by gradients through the direct model",
    )
    _statics_args(dg)
    dg.add_argument("--vary", required=True, metavar="NAME[,NAME..]", help="design parameters to vary")
    dg.add_argument(
        "--region", required=True, metavar="X0,X1,Y0,Y1,Z0,Z1", help="box of poses (m) the objective covers"
    )
    _modulus_box_args(dg)
    dg.add_argument("--grid", default="3,3,3", metavar="NX,NY,NZ", help="poses of the region per axis")
    dg.add_argument(
        "--verify-grid",
        default=None,
        metavar="NX,NY,NZ",
        help="the denser grid of the region on which the worst-case search checks the design before and "
        "after (default: 2 n - 1 per axis of --grid)",
    )
    dg.add_argument(
        "--objective",
        choices=["max", "pnorm"],
        default="max",
        help="over the poses: the largest worst case, or the smooth p-norm (mean w^p)^(1/p)",
    )
    dg.add_argument("--p", type=float, default=8.0, help="the p-norm's exponent (with --objective pnorm)")
    dg.add_argument(
        "--uncompensated",
        action="store_true",
        help="command the rigid inverse model's lengths (the objective is Delta p_max) instead of the "
        "compensated ones (the error left after compensation)",
    )
    dg.add_argument("--steps", type=int, default=30, help="projected Adam steps")
    dg.add_argument(
        "--learning-rate", type=float, default=0.1, help="Adam's step, a fraction of each parameter's range"
    )
    dg.add_argument(
        "--range",
        action="append",
        default=None,
        metavar="NAME=LO,HI",
        help="the allowed range of a varied parameter (repeat for several; default: the registry's)",
    )
    dg.add_argument("--json", action="store_true", help="print the result as JSON")
    dg.add_argument("--write-robot", default=None, metavar="OUT.toml", help="write the optimised robot file")
    # --- end design ---

    mp = command("map", "Delta p_n and the accessible static workspace over a grid")
    _statics_args(mp)
    mp.add_argument("--grid", required=True, metavar="NX,NY[,NZ]", help="grid points per axis")
    mp.add_argument(
        "--bounds",
        default=None,
        metavar="X0,X1,Y0,Y1,Z0,Z1",
        help="grid box (m) (default: the robot's frame)",
    )
    mp.add_argument(
        "--plane",
        type=float,
        default=None,
        metavar="Z",
        help="a horizontal plane at this height (m) (default: off, a 3-D grid)",
    )
    mp.add_argument("--chunk", type=int, default=4096, help="poses per jitted call (and per saved chunk)")
    mp.add_argument(
        "--worst-case",
        action="store_true",
        help="also Delta p_max and delta p over the modulus box (with --plane: Delta p_z min and max too)",
    )
    mp.add_argument(
        "--compensate",
        action="store_true",
        help="with --worst-case: also the worst case with the compensated cable lengths (the lengths that "
        "put the platform at each pose under the nominal moduli, as `compensate`), beside the rigid inverse "
        "model's: fields *_comp_mm, the compensation's check comp_residual_mm, its statistics in the "
        "summary and figures of both side by side",
    )
    _modulus_box_args(mp)
    mp.add_argument("--no-progress", action="store_true", help="no progress bar")
    mp.add_argument("--no-figures", action="store_true", help="write no figures")
    _figure_args(mp)
    mp.add_argument(
        "--out",
        default=DEFAULT_OUT["map"],
        help="output directory (a map made there with the same arguments resumes)",
    )
    return p


def _modulus_box_args(p: argparse.ArgumentParser) -> None:
    """The modulus box of `worst-case` and `map --worst-case`: `--E-bounds` or `--rel` (one name, one
    meaning: `--bounds` is only ever the grid box of `map`)."""
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--E-bounds",
        dest="bounds_E",
        default=None,
        metavar="EMIN,EMAX",
        help="modulus box (Pa), the same bounds for every cable (default: from --rel)",
    )
    g.add_argument("--rel", type=float, default=0.3, help="modulus box E_nom +- rel (acc. Eq. 23)")


def _figure_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--format", choices=FIGURE_FORMATS, default="png", help="figure file format")
    p.add_argument("--dpi", type=int, default=150, help="figure resolution (dots per inch)")


def _statics_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", required=True, help="preset name or path to a robot TOML file")
    p.add_argument(
        "--E",
        default=None,
        metavar="E1[,E2,...]",
        help="Young's moduli (Pa): one, or one per cable (default: the robot file's)",
    )
    p.add_argument(
        "--dead-length",
        choices=["elastic", "rigid", "none"],
        default=None,
        help="override the robot file's dead-length model (default: the robot file's)",
    )


def _apply_cache(args: argparse.Namespace) -> None:
    if args.no_cache or args.cache_dir is not None:
        from .. import cache

        cache.set_cache(None if args.no_cache else args.cache_dir)


def _show_logging(verbosity: int):
    """Show the `cdpr_jax` logger's records on stderr; returns the function that undoes it."""
    logger = logging.getLogger(LOGGER)
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter(LOG_FORMAT))
    old_level = logger.level
    logger.setLevel({-1: logging.WARNING, 0: logging.INFO, 1: logging.DEBUG}[verbosity])
    logger.addHandler(handler)

    def undo() -> None:
        logger.removeHandler(handler)
        logger.setLevel(old_level)

    return undo


def main(argv: list[str] | None = None) -> int:
    """Run `cdpr-jax` with `argv` (default `sys.argv[1:]`); returns the exit status."""
    args = build_parser().parse_args(argv)
    _apply_cache(args)
    undo = _show_logging(args.verbosity)
    try:
        handler = importlib.import_module(f".{HANDLERS[args.cmd]}", __name__)
        from .common import ERRORS, error

        try:
            return handler.handle(args)
        except ERRORS as e:
            return error(e)
    finally:
        undo()
