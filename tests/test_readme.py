"""Every `cdpr-jax` command of README.md parses, and runs to a clean exit on a grid cut to a few points.

The commands are read from the README's `sh` code blocks (comments dropped, `a && b` split), so an example
that the parser rejects (the old `--bounds -5,5,...` "expected one argument") or that fails when run is a
test failure here. Each runs in-process through `cdpr_jax.cli.main` in a temporary directory holding what
the README assumes the user has: `my_robot.toml` (a copy of a preset) and `examples/`. `--grid` values are
cut to at most 3 per axis and `simulate` saves 101 output times (`--n-out 101`, as `tests/test_cli.py`
does, so that the compiled programs are shared); nothing else is changed. `cdpr-jax run` (the accuracy
study, the README's main job) is run by `tests/test_cli.py::test_run_accuracy_study_is_the_default` with
the same arguments, and the robust compensation command by
`tests/test_robust.py::test_cli_compensate_robust_json` (with `-q`, and checks against an independent
recomputation); here they are parsed only (`RUN_ELSEWHERE`; a README command that changes runs here again).
"""

from __future__ import annotations

import json
import re
import shlex
import shutil
from pathlib import Path

import pytest

from cdpr_jax.cli import DEFAULT_OUT, build_parser, main

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
RUN_ELSEWHERE = {("run",): "tests/test_cli.py::test_run_accuracy_study_is_the_default",
                 ("compensate", "--robot", "am15", "--at", "0,0,13.25", "--robust", "--json"):
                 "tests/test_robust.py::test_cli_compensate_robust_json"}
"""README commands that another test runs with the same arguments (a subcommand alone: all of its
commands), and that test."""


def run_elsewhere(argv: list[str]) -> bool:
    return (argv[0],) in RUN_ELSEWHERE or tuple(argv) in RUN_ELSEWHERE


def readme_commands(text: str) -> list[list[str]]:
    """The `cdpr-jax ...` commands of the `sh` code blocks of `text`, as argument lists (after the program
    name)."""
    commands = []
    for block in re.findall(r"```sh\n(.*?)```", text, flags=re.S):
        for line in block.splitlines():
            line = line.split("#", 1)[0].strip()
            for part in line.split("&&"):
                words = shlex.split(part)
                if words[:1] == ["cdpr-jax"]:
                    commands.append(words[1:])
    return commands


COMMANDS = readme_commands(README.read_text())


def _small(argv: list[str]) -> list[str]:
    """`argv` with every `--grid` count cut to at most 3, `simulate` at 101 output times."""
    out = list(argv) + (["--n-out", "101"] if argv[0] == "simulate" else [])
    for i, a in enumerate(out[:-1]):
        if a == "--grid":
            out[i + 1] = ",".join(str(min(int(v), 3)) for v in out[i + 1].split(","))
    return out


def test_the_readme_has_commands_for_every_subcommand():
    from cdpr_jax.cli import HANDLERS

    assert {c[0] for c in COMMANDS} == set(HANDLERS)


@pytest.mark.parametrize("argv", COMMANDS, ids=" ".join)
def test_readme_command_parses(argv):
    build_parser().parse_args(argv)


def test_commands_run_elsewhere_are_in_the_readme():
    """Each command left to another test is still a README command."""
    for argv in RUN_ELSEWHERE:
        assert any(tuple(c[: len(argv)]) == argv for c in COMMANDS), argv


@pytest.mark.parametrize("argv", [c for c in COMMANDS if not run_elsewhere(c)], ids=" ".join)
def test_readme_command_runs(argv, tmp_path, monkeypatch, capsys):
    shutil.copy(ROOT / "cdpr_jax" / "presets" / "illustrative3.toml", tmp_path / "my_robot.toml")
    shutil.copytree(ROOT / "examples", tmp_path / "examples")
    monkeypatch.chdir(tmp_path)
    status = main(_small(argv))
    captured = capsys.readouterr()
    assert status == 0, captured.err
    assert "Traceback" not in captured.err
    if argv[0] == "simulate":
        args = build_parser().parse_args(argv)
        summary = json.loads((tmp_path / (args.out or DEFAULT_OUT["simulate"]) / "summary.json").read_text())
        assert [r["law"] for r in summary["runs"]] == args.law and summary["path"]["ok"]
        for run in summary["runs"]:
            assert run["solver"]["ok"] and run["unilateral"] == args.unilateral
            if args.unilateral:
                assert run["min_tension_N"] >= 0.0
    _check_outputs(argv, tmp_path, captured)


def _check_outputs(argv: list[str], tmp_path: Path, captured) -> None:
    """What each command wrote, checked against what it must mean (issue 18: not only its exit code)."""
    import numpy as np

    from cdpr_jax import load_robot

    args = build_parser().parse_args(argv)
    cmd = argv[0]
    if cmd == "robots":
        names = {ln.split()[0] for ln in captured.out.splitlines() if ln.strip()}
        assert {"am15", "illustrative3", "caroca3", "fast6"} <= names
    elif cmd == "cache":
        assert "exported programs" in captured.out
    elif cmd == "statics" and args.json:
        rep = json.loads(captured.out)
        p, p_ini = np.asarray(rep["direct"]["p_m"]), np.asarray(rep["p_ini_m"])
        assert np.isclose(rep["dp_n_mm"]["norm"], 1e3 * np.linalg.norm(p - p_ini), rtol=1e-9)
        assert rep["dead_length"] == "rigid" and rep["E_pa"] == [9e10, 1e11, 1.1e11, 1.2e11]
    elif cmd == "statics":
        assert "dp_n_mm" in captured.out and "status converged" in captured.out
    elif cmd == "worst-case" and args.json:
        rep = json.loads(captured.out)  # E_nom lies in the box: the worst case is at least Delta p_n
        assert rep["dp_max_mm"] >= rep["dp_n_mm"] * (1 - 1e-3)
        assert rep["dp_max_mm"] >= rep["vertex_max_mm"] * (1 - 1e-3) and rep["status"] != "not_converged"
        E_star = rep["E_star_pa"]
        assert min(E_star) >= 71.5e9 * (1 - 1e-12) and max(E_star) <= 132.8e9 * (1 + 1e-12)
    elif cmd == "map":
        out = tmp_path / (args.out or DEFAULT_OUT["map"])
        summary = json.loads((out / "summary.json").read_text())
        fields = np.load(out / "map.npz")
        n = int(np.prod([int(v) for v in _small(argv)[_small(argv).index("--grid") + 1].split(",")]))
        if args.orientation_box is not None:  # the orientation workspace: fractions of the sampled box
            frac, acc = fields["orientation_fraction"], fields["orientation_accessible"]
            assert summary["n_positions"] == n == len(frac) and acc.shape == (n, args.orientation_n ** 3)
            np.testing.assert_allclose(frac, acc.mean(axis=1))
            assert summary["positions_total_orientation"] == int(acc.all(axis=1).sum())
            return
        assert summary["n_poses"] == n == len(fields["accessible"])
        assert summary["n_accessible"] == int(fields["accessible"].sum())
        acc = fields["accessible"]
        np.testing.assert_allclose(fields["dp_n_mm"][acc],
                                   1e3 * np.linalg.norm(fields["p"][acc] - fields["p_ini"][acc], axis=1),
                                   rtol=1e-9, atol=1e-9)
        if args.worst_case:  # the worst case over the box is at least the nominal error at each pose
            ok = acc & np.isfinite(fields["dp_max_mm"])
            assert ok.any() and np.all(fields["dp_max_mm"][ok] >= fields["dp_n_mm"][ok] * (1 - 1e-3))
    elif cmd in ("calibrate", "design"):
        written = load_robot(tmp_path / args.write_robot).robot
        base = load_robot(args.robot).robot
        assert written.n_cables == base.n_cables
        if cmd == "calibrate":  # the moduli moved, and stayed physical
            assert np.all(np.asarray(written.E) > 0) and not np.allclose(written.E, base.E)
