"""Command line: `cdpr-jax run | simulate | statics | worst-case | compensate | calibrate | design | map |
workspace |
show | robots | cache`.

Each subcommand is one module (`HANDLERS`: `cli/run.py`, `cli/simulate.py`, ...) that owns its options
(`HELP`, `add_arguments`) and its handler (`handle(args) -> int`); the options they share are in
`cli/options.py`. Building the parser, `--help` (of the program and of every subcommand) and an argument
error (exit status 2) import no JAX, scipy or matplotlib (numpy only): the handlers import the models
when they run. Argument validation happens in the handlers (`cli/common.py`) and in `studies`/`robot_file`,
before anything is jitted; errors are printed as one line and exit with status 2.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from .. import __version__
from .options import (  # noqa: F401 (re-exported: the parser's constants)
    DEFAULT_OUT,
    DESCRIPTION,
    DISTRIBUTION_NAMES,
    EPILOG,
    FIGURE_FORMATS,
    LAW_NAMES,
    HelpFormatter,
    Parser,
    global_options,
    strict_option,
)

HANDLERS = {
    "run": "run",
    "simulate": "simulate",
    "statics": "statics",
    "worst-case": "worst_case",
    "compensate": "compensate",
    "calibrate": "calibrate",
    "design": "design",
    "map": "map_grid",  # not `map`: a submodule of that name would shadow the builtin in this package
    "workspace": "workspace",
    "show": "show",
    "robots": "robots",
    "cache": "cache",
}
"""Subcommand -> handler module of this package (each defines `handle(args) -> int`)."""

LOGGER = "cdpr_jax"
LOG_FORMAT = "cdpr-jax: %(message)s"



def build_parser() -> argparse.ArgumentParser:
    """The `cdpr-jax` parser: the program's options, then each subcommand's from its module (`HANDLERS`;
    `NAME`, `HELP`, `add_arguments`), with the global options and `--strict` on every one. Imports no
    JAX."""
    p = Parser(prog="cdpr-jax", description=DESCRIPTION, epilog=EPILOG, formatter_class=HelpFormatter)
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    global_options(p, top=True)
    sub = p.add_subparsers(dest="cmd", required=True, metavar="COMMAND")
    for name, module in HANDLERS.items():
        mod = importlib.import_module(f".{module}", __name__)
        c = sub.add_parser(name, help=mod.HELP, description=mod.HELP, formatter_class=HelpFormatter)
        global_options(c, top=False)
        strict_option(c)
        mod.add_arguments(c)
    return p


def _apply_cache(args: argparse.Namespace) -> None:
    if args.no_cache or args.cache_dir is not None:
        from ..engine import cache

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
