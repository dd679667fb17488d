"""End-to-end: the CLI on every dynamics preset, its outputs, and its errors on bad input; the parser
(standard library only: `--help` and argument errors import no JAX), its global options and help texts."""

import json
import logging
import re
import subprocess
import sys

import numpy as np
import pytest

import cdpr_jax
from cdpr_jax import cli
from cdpr_jax.cli import build_parser, main
from cdpr_jax.model.robot_file import load_robot

KEYS = {"robot", "law", "E_pa", "T0_N", "max_error_mm", "max_elongation_mm", "min_tension_N", "slack",
        "natural_frequency_hz", "solver"}


def _statics_numpy(robot, p):
    b = np.asarray(robot.exits)
    u = (b - p) / np.linalg.norm(b - p, axis=1, keepdims=True)
    w = np.array([0.0, 0.0, -float(robot.mass) * float(robot.g)])
    return np.linalg.lstsq(u.T, -w, rcond=None)[0]


def test_run_accuracy_study_is_the_default(tmp_path, capsys):
    """`cdpr-jax run` (the README's main job) runs the accuracy study on am15 in both dead-length readings,
    side by side beside the paper: the rigid one lands near Table 1, the elastic one well above it."""
    assert main(["run", "--out", str(tmp_path)]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["robot"] == "am15" and [r["point"] for r in s["table1"]] == ["P1", "P2"]
    assert s["dead_lengths"] == ["elastic", "rigid"] and "dead segment" in s["note"]
    for row in s["table1"]:
        for reading in s["dead_lengths"]:
            r = row[reading]
            # P1 lies on the floor: at the worst-case moduli the platform settles below it (outside_frame)
            assert r["accessible"] and r["status"] in ("converged", "outside_frame")
            # Delta p_max bounds Delta p_n and, with every modulus at a bound, reaches the vertex maximum
            assert r["dp_max_mm"]["ours"] >= r["dp_n_mm"]["ours"]
            assert r["dp_max_mm"]["ours"] == pytest.approx(r["vertex_max_mm"], rel=1e-9)
            d = r["dp_max_mm"]
            assert d["ratio"] == pytest.approx(d["ours"] / d["paper"])
            assert d["paper"] == row["paper"]["dp_max_mm"]
        for k in ("dp_max_mm", "dp_n_mm"):
            assert 0.85 < row["rigid"][k]["ratio"] < 1.1 and row["elastic"][k]["ratio"] > 1.5
    for name in s["figures"]:
        assert (tmp_path / name).stat().st_size > 10_000
    for reading, r in s["readings"].items():
        assert all(n > 0 for p in r["figure_panels"].values() for n in p.values()), reading
        for plane in ("plane_0", "plane_7.5"):
            assert r["planes"][plane]["n_accessible"] > 0.5 * r["planes"][plane]["n_poses"]
    text = (tmp_path / "report.md").read_text()
    assert "Accuracy study" in text and "ours, elastic | ratio | ours, rigid | ratio" in text
    assert "P2" in capsys.readouterr().out


def test_run_dynamics_study(tmp_path, capsys):
    assert main(["run", "--study", "dynamics", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    laws = [r["law"] for r in summary["runs"]]
    assert laws == ["linear-frozen", "linear-current", "log", "log-damped"]
    spec = load_robot("illustrative3")
    T0 = _statics_numpy(spec.robot, np.array([28.86, 0.0, 5.0]))
    data = np.load(tmp_path / "timeseries.npz")
    for run in summary["runs"]:
        assert KEYS <= set(run)
        assert run["solver"]["ok"] and not run["slack"]
        np.testing.assert_allclose(run["T0_N"], T0, rtol=1e-9)
        # the desired path in the file is the paper's helix (dyn. Eq. 13), recomputed here in numpy
        h = spec.trajectories["helix"]
        s_ = data["ts"] / h["t_sim"]
        ta = sum(a * s_**k for k, a in enumerate(h["coeffs"]))
        b = (h["beta0"], h["beta1"], h["beta2"])
        p_d = np.stack([h["R"] * np.cos(ta) + b[0], h["R"] * np.sin(ta) + b[1], h["pitch"] * ta + b[2]], 1)
        np.testing.assert_allclose(data[f"{run['law']}/p_d"], p_d, rtol=0, atol=1e-9)
        # the platform hangs below the rigid path and sags more where the cables are longer: a few mm
        err = data[f"{run['law']}/error"]
        assert 0.05 < run["max_error_mm"]["norm"] < 100 and np.all(np.isfinite(err))
    for name in summary["figures"]:
        assert (tmp_path / name).stat().st_size > 10_000
    assert "linear-frozen vs log" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args",
    [
        # (the README's caroca3 trapezoid and fast6 commands run in tests/test_readme.py, with these checks)
        ["--robot", "caroca3", "--law", "linear-frozen", "log"],
        ["--robot", "illustrative3", "--trajectory", "trapezoid", "--law", "log", "--unilateral"],
    ],
)
def test_simulate_presets(tmp_path, args):
    assert main(["simulate", *args, "--n-out", "101", "--no-figures", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    for run in summary["runs"]:
        assert KEYS <= set(run)
        assert run["solver"]["ok"]
        if "--unilateral" in args:
            assert run["min_tension_N"] >= 0.0


def test_robots_lists_presets(capsys):
    assert main(["robots"]) == 0
    out = capsys.readouterr().out
    for name in ("illustrative3", "caroca3", "fast6", "am15"):
        assert name in out


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--robot", "nosuchrobot"], "unknown preset"),
        (["--robot", "illustrative3", "--law", "cubic"], "unknown tension law"),
        (["--robot", "illustrative3", "--E", "-1"], "> 0 Pa"),
        (["--robot", "/nonexistent/robot.toml"], "robot file not found"),
        (["--robot", "am15"], "no default trajectory"),
        (["--robot", "illustrative3", "--E-dma", "500"], "500.0 Hz is outside the tested range [0.1, 20] Hz"),
    ],
)
def test_bad_input_is_one_clear_error(tmp_path, capsys, args, needle):
    assert main(["simulate", *args, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cdpr-jax: error:") and needle in err


@pytest.mark.parametrize(
    "args, needle",
    [
        (["--robot", "caroca3", "--rtol", "-1"], "rtol/atol"),
        (["--robot", "caroca3", "--atol", "0"], "rtol/atol"),
        (["--robot", "caroca3", "--E", "inf"], "finite"),
        (["--robot", "caroca3", "--law", "log", "log"], "at most once"),
    ],
)
def test_bad_numerics_are_refused_before_running(tmp_path, capsys, args, needle):
    assert main(["simulate", *args, "--out", str(tmp_path)]) == 2
    assert needle in capsys.readouterr().err


def test_out_path_that_is_a_file_is_a_clean_error(tmp_path, capsys):
    f = tmp_path / "afile"
    f.write_text("x")
    assert main(["simulate", "--robot", "caroca3", "--no-figures", "--out", str(f)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cdpr-jax: error: --out:") and "not a directory" in err
    assert "simulating" not in err  # refused before anything ran


def test_unreachable_trapezoid_is_flagged_not_ok(tmp_path):
    """Cable-space inputs that no pose can realise (cables reeled in past what the geometry allows) must
    come back flagged: the desired pose's lengths are compared with the commanded ones."""
    import tomllib
    from importlib import resources

    d = tomllib.loads(resources.files("cdpr_jax").joinpath("presets/illustrative3.toml").read_text())
    d["trajectory"]["trapezoid"]["t_move_s"] = 40.0
    import cdpr_jax as cj
    from cdpr_jax.model.robot_file import load_robot_dict
    from cdpr_jax.model.trajectory import from_spec

    spec = load_robot_dict(d)
    traj = from_spec("trapezoid", spec.trajectories["trapezoid"])
    import jax.numpy as jnp

    res = cj.simulate(spec.robot, traj, cj.make_law("log", unilateral=True), jnp.linspace(0.0, 40.0, 41))
    assert not bool(res.reachable) and not bool(res.ok)


COMMANDS = tuple(cli.HANDLERS)


def test_help_and_argument_errors_import_no_jax():
    """Building the parser, every `--help`, `--version` and an argument error (exit status 2) import no
    JAX, scipy or matplotlib (the subcommand modules own their options and import numpy only): `cdpr-jax
    --help` does not pay for importing JAX."""
    script = f"""
import sys
from cdpr_jax.cli import build_parser, main
cases = [(["--help"], 0), (["--version"], 0), (["statics"], 2), (["map", "--grid"], 2),
         (["simulate", "--robot", "x", "--n-out", "many"], 2)]
for argv, code in cases + [([c, "--help"], 0) for c in {COMMANDS!r}]:
    try:
        main(argv)
    except SystemExit as e:
        assert e.code == code, (argv, e.code)
    else:
        raise AssertionError(f"{{argv}} did not exit")
heavy = [m for m in ("jax", "jaxlib", "scipy", "matplotlib", "equinox") if m in sys.modules]
assert not heavy, heavy
print("ok")
"""
    r = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip().endswith("ok")
    assert "the following arguments are required: --robot, --at" in r.stderr


def _option_blocks(text: str) -> dict[str, str]:
    """`--help` text -> {option line: its help, continuation lines joined}."""
    blocks, cur = {}, None
    for line in text.splitlines():
        if re.match(r"  -", line):
            cur = line.strip()
            blocks[cur] = cur
        elif cur is not None and line.startswith("   "):
            blocks[cur] += " " + line.strip()
        else:
            cur = None
    return blocks


@pytest.mark.parametrize("cmd", [None, *COMMANDS])
def test_help_shows_every_default(cmd, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "200")
    with pytest.raises(SystemExit) as e:
        main(["--help"] if cmd is None else [cmd, "--help"])
    assert e.value.code == 0
    blocks = _option_blocks(capsys.readouterr().out)
    options = [k for k in blocks if not k.startswith(("-h, --help", "--version"))]
    assert "--no-cache" in " ".join(options) and "--cache-dir DIR" in " ".join(options)
    for opt in options:
        assert "(default" in blocks[opt] or "(required)" in blocks[opt], blocks[opt]
    expected = {
        "run": [
            "output directory (default: cdpr-out, with --study dynamics cdpr-dynamics)",
            "accuracy (default)",
            "(default: both)",
            "(default: png)",
            "(default: 150)",
        ],
        "simulate": ["(default: log)", "(default: 501)", "(default: 1e-08)", "(default: 2.0)"],
        "map": ["(default: 4096)", "(default: 0.3)", "(default: cdpr-map)", "(default: the robot's frame)"],
        "worst-case": ["(default: 0.3)", "(default: from --rel)"],
        "statics": ["(default: the robot file's)"],
    }.get(cmd, [])
    text = " ".join(re.sub(r"\s+", " ", b) for b in blocks.values())
    for needle in expected:
        assert needle in text, needle


@pytest.mark.parametrize(
    "argv, dest, value",
    [
        (["statics", "--robot", "am15", "--at", "-1,0,7"], "at", "-1,0,7"),
        (["statics", "--robot", "am15", "--at", "0,0,7", "--E", "-1e11"], "E", "-1e11"),
        (["worst-case", "--robot", "am15", "--at", "-.5,0,7"], "at", "-.5,0,7"),
        (["map", "--robot", "am15", "--grid", "3,3", "--bounds", "-5,5,-5,5,0,1"], "bounds", "-5,5,-5,5,0,1"),
        (["map", "--robot", "am15", "--grid", "3,3", "--plane", "-1"], "plane", -1.0),
    ],
)
def test_values_starting_with_a_minus_are_values(argv, dest, value):
    assert getattr(build_parser().parse_args(argv), dest) == value


@pytest.mark.parametrize(
    "argv, needle",
    [
        (["simulate", "--robot", "illustrative3", "--E", "-1e11"], "> 0 Pa"),
        (["statics", "--robot", "am15", "--at", "0,0,7", "--E", "-1e11"], "moduli must be > 0 Pa"),
        (["statics", "--robot", "am15", "--at", "-1,0,-7"], "outside the frame"),
        (["worst-case", "--robot", "am15", "--at", "0,0,7", "--E-bounds", "-5e10,1e11"], "> 0 Pa"),
        (["map", "--robot", "am15", "--grid", "3,3,3", "--bounds", "5,-5,-5,5,0,12"], "--bounds"),
    ],
)
def test_negative_values_reach_the_checks(argv, needle, capsys):
    """A value starting with `-` is parsed as a value and then refused by the command's own check (exit
    2, one line), not by argparse ("expected one argument")."""
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("cdpr-jax: error:") and needle in err and "expected one argument" not in err


def test_one_meaning_per_flag_name():
    """`--bounds` is the grid box of `map` only; the modulus box is `--E-bounds` in both commands that
    take one, so `map --worst-case --bounds X0,..,Z1 --E-bounds EMIN,EMAX` parses both."""
    p = build_parser()
    grid = ["map", "--robot", "am15", "--grid", "3,3,3", "--worst-case", "--bounds", "-5,5,-5,5,0,12"]
    a = p.parse_args([*grid, "--E-bounds", "7e10,1.3e11"])
    assert (a.bounds, a.bounds_E) == ("-5,5,-5,5,0,12", "7e10,1.3e11")
    w = p.parse_args(["worst-case", "--robot", "am15", "--at", "0,0,7", "--E-bounds", "7e10,1.3e11"])
    assert w.bounds_E == "7e10,1.3e11" and not hasattr(w, "bounds")


def test_commands_write_to_separate_default_directories():
    from cdpr_jax.cli import DEFAULT_OUT

    assert len(set(DEFAULT_OUT.values())) == len(DEFAULT_OUT)
    p = build_parser()
    assert p.parse_args(["simulate", "--robot", "fast6"]).out == DEFAULT_OUT["simulate"]
    assert p.parse_args(["map", "--robot", "am15", "--grid", "3,3"]).out == DEFAULT_OUT["map"]


def test_figure_formats_in_the_parser_are_the_plotting_formats():
    from cdpr_jax.cli import FIGURE_FORMATS
    from cdpr_jax.plotting.style import FORMATS

    assert FIGURE_FORMATS == FORMATS


def test_law_names_in_the_help_are_the_tension_laws():
    from cdpr_jax.cable.tension import LAWS

    assert cli.LAW_NAMES == tuple(LAWS)


def test_version(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"cdpr-jax {cdpr_jax.__version__}"


def test_cache_options_set_the_environment(tmp_path):
    """`--cache-dir DIR` / `--no-cache` (before or after the subcommand) set CDPR_JAX_CACHE_DIR through
    `cache.set_cache` before the handler runs, and reach JAX's config once JAX is imported. In a
    subprocess: the test session's own cache settings stay as they are."""
    script = """
import os, sys
from cdpr_jax.cli import build_parser, main
assert main(["--cache-dir", sys.argv[1], "robots"]) == 0
print("env", os.environ["CDPR_JAX_CACHE_DIR"])
import jax
print("jax", jax.config.jax_compilation_cache_dir)
assert main(["robots", "--no-cache"]) == 0
print("env", os.environ["CDPR_JAX_CACHE_DIR"])
print("jax", jax.config.jax_compilation_cache_dir)
"""
    d = tmp_path / "jaxcache"
    r = subprocess.run([sys.executable, "-c", script, str(d)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    lines = [x for x in r.stdout.splitlines() if x.startswith(("env ", "jax "))]
    assert lines == [f"env {d}", f"jax {d}", "env off", "jax None"]
    assert d.is_dir()


def test_global_options_parse_before_and_after_the_subcommand():
    p = cli.build_parser()
    a = p.parse_args(["--no-cache", "-q", "robots"])
    assert a.no_cache and a.cache_dir is None and a.verbosity == -1
    a = p.parse_args(["robots", "--cache-dir", "/x", "-v"])
    assert not a.no_cache and a.cache_dir == "/x" and a.verbosity == 1
    a = p.parse_args(["-v", "robots"])  # a value before the subcommand is not reset by it
    assert a.verbosity == 1 and a.cache_dir is None and not a.no_cache
    with pytest.raises(SystemExit):
        p.parse_args(["--no-cache", "--cache-dir", "/x", "robots"])


@pytest.mark.parametrize(
    "flags, shown",
    [([], ["stage"]), (["-q"], []), (["-v"], ["stage", "detail"]), (["robots", "--quiet"], [])],
)
def test_logging_levels(flags, shown, capsys, monkeypatch):
    """Library stage messages (logger `cdpr_jax.*`) go to stderr as `cdpr-jax: ...`: INFO by default,
    WARNING with -q, DEBUG with -v; the CLI leaves the logger as it found it."""
    from cdpr_jax.cli import robots

    def handle(args):
        log = logging.getLogger("cdpr_jax.test")
        log.info("stage")
        log.debug("detail")
        log.warning("warned")
        return 0

    monkeypatch.setattr(robots, "handle", handle)
    argv = flags if "robots" in flags else [*flags, "robots"]
    level = logging.getLogger("cdpr_jax").level
    assert main(argv) == 0
    err = capsys.readouterr().err
    got = [m for m in ("stage", "detail") if f"cdpr-jax: {m}" in err]
    assert got == shown and "cdpr-jax: warned" in err
    assert logging.getLogger("cdpr_jax").level == level
