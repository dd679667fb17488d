"""The command line's shared options, with the standard library only: the parser class, the help
formatter, the global options, the option groups that several subcommands take (the robot and moduli, the
modulus box, the figures), the exit-status rule and the default output directories. Each subcommand's own
options are in its module (`cli/<command>.py`, `add_arguments`)."""

from __future__ import annotations

import argparse
import re

LAW_NAMES = ("linear-frozen", "linear-current", "log", "log-damped")
"""Names of the tension laws (`cdpr_jax.cable.tension.LAWS`, which imports JAX), for the help text only;
`--law` is validated against `LAWS` itself when `simulate` runs (a test checks the two agree)."""

DISTRIBUTION_NAMES = ("min-2-norm", "weighted-2-norm", "min-1-norm", "min-inf-norm", "closed-form",
                      "improved-closed-form", "barycentre", "far-from-bounds")
"""`--distribution` choices: the tension distributions (`cdpr_jax.statics.tension_distribution.DISTRIBUTIONS`,
which imports JAX; a test checks that they agree)."""

DESCRIPTION = ("cdpr-jax: cable-driven parallel robots with sagging, elastic cables on JAX (the dynamics "
               "and accuracy papers' models, worst cases over modulus boxes, maps, compensation, "
               "calibration and design).")
EPILOG = ("Exit status: 0 when the command has an answer (warnings on stderr and in the JSON status); 1 "
          "when it has none (a solve did not converge, the inverse model found no tensions), or on a "
          "warning with --strict; 2 for bad input. Run `cdpr-jax COMMAND --help` for a command's options.")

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


class Parser(argparse.ArgumentParser):
    """`argparse` that takes a value starting with `-` followed by a digit or a dot as a value, not as an
    option: `--at -1,0,7`, `--E -1e11` (refused later with a clear message), `--bounds -5,5,-5,5,0,12`.
    (argparse's own rule only accepts plain negative numbers such as `-1` or `-2.5`.) No option of the
    program looks like a negative number, so nothing is lost."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(r"^-\.?\d")


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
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


def global_options(p: argparse.ArgumentParser, *, top: bool) -> None:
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


def strict_option(p: argparse.ArgumentParser) -> None:
    """`--strict`, on every subcommand: warnings exit 1 too (the exit-status rule, `EPILOG`)."""
    p.add_argument(
        "--strict",
        action="store_true",
        help="exit 1 on warnings too (a converged answer whose platform leaves the frame, a slack cable, "
        "a tension outside the window, a pulley beyond its range, solves that failed in a sweep); "
        "without it the exit status is 1 only where there is no answer (see docs/cli.md)",
    )


def modulus_box_args(p: argparse.ArgumentParser) -> None:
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


def orientation_arg(p: argparse.ArgumentParser, effect: str) -> None:
    """`--orientation ROLL,PITCH,YAW`: a rigid-body platform's constant orientation over a grid of
    positions (`effect`: what the command does with it)."""
    p.add_argument(
        "--orientation",
        default=None,
        metavar="ROLL,PITCH,YAW",
        help=f"a rigid-body platform's constant orientation over the grid (degrees, R = Rz Ry Rx); {effect} "
        "(default: 0,0,0)",
    )


def figure_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--format", choices=FIGURE_FORMATS, default="png", help="figure file format")
    p.add_argument("--dpi", type=int, default=150, help="figure resolution (dots per inch)")


def distribution_arg(p: argparse.ArgumentParser) -> None:
    """`--distribution NAME`: the tension distribution of the inverse model (and of the dynamics' initial
    equilibria), on every command that uses it (`statics_args` and the commands without it)."""
    p.add_argument(
        "--distribution",
        choices=DISTRIBUTION_NAMES,
        default=None,
        metavar="NAME",
        help="tension distribution over redundant cables: " + ", ".join(DISTRIBUTION_NAMES) + " (see "
        "docs/statics-model.md) (default: the robot file's cable.tension_distribution, else min-2-norm)",
    )


def statics_args(p: argparse.ArgumentParser) -> None:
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
    distribution_arg(p)


def cluster_args(p: argparse.ArgumentParser) -> None:
    """`--scheduler` / `--dask-workers`: the chunks as the tasks of a `dask.distributed` cluster
    (`engine.executors.DaskExecutor`; dask is imported only when one is given)."""
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--scheduler",
        default=None,
        metavar="tcp://HOST:PORT",
        help="compute the chunks on an existing dask.distributed cluster, by its scheduler's address (the "
        "cdpr-jax[cluster] extra; the same cdpr-jax and persistent cache on every worker: see "
        "docs/cluster.md) (default: this process)",
    )
    g.add_argument(
        "--dask-workers",
        type=int,
        default=None,
        metavar="N",
        help="compute the chunks on a dask LocalCluster of N worker processes on this machine (listening "
        "on 127.0.0.1 only) (default: this process)",
    )
