"""The command-line reference page (`docs/cli.md`), rendered from the parsers themselves.

`python -m cdpr_jax.cli.reference > docs/cli.md` writes it; `tests/test_docs.py` checks that the page in
the repository is the one the parsers give, so that it cannot drift from the options.
"""

from __future__ import annotations

import argparse
import os

from . import build_parser

HEAD = """# Command line

Every subcommand of `cdpr-jax`, with its options as `cdpr-jax COMMAND --help` prints them (this page is
generated from the parsers: `python -m cdpr_jax.cli.reference > docs/cli.md`).

## Exit status: one rule for every command

- **0**: the command has an answer. Warnings go to stderr and into the JSON (`failed_checks`, each with
  `severity` "warning", and the model's `status`): the platform settles outside the frame (the accuracy
  paper's own Table 1 point P1 = (0, 0, 0) ends 18 mm below the floor), a useful cable segment is slack, a
  tension is outside the window, a pulley angle beyond its range, some solves of a sweep or of the
  worst-case search did not converge (they are never taken as an answer; the map marks them).
- **1**: there is no answer: the direct model did not converge, the inverse model found no tensions in the
  window (the pose is not accessible), a worst-case search that is below its own vertex check or below
  `Delta p_n` inside the box, a map where no pose could be solved. With `--strict`, warnings exit 1 too.
- **2**: bad input (an unknown preset, an invalid robot file, a non-positive modulus, a wrong number of
  coordinates): one line on stderr, before anything is compiled.

"""


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:  # argparse keeps its subparsers only here
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def markdown() -> str:
    """The page: the program's help, then each subcommand's, at a fixed width."""
    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "100"
    try:
        parser = build_parser()
        parts = [HEAD, "## `cdpr-jax`\n\n```text\n" + parser.format_help().rstrip() + "\n```\n"]
        for name, sub in _subparsers(parser).items():
            parts.append(f"## `cdpr-jax {name}`\n\n```text\n" + sub.format_help().rstrip() + "\n```\n")
    finally:
        if old is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old
    return "\n".join(parts)


if __name__ == "__main__":
    print(markdown(), end="")
