"""End-to-end: the CLI on every dynamics preset, its outputs, and its errors on bad input."""

import json

import numpy as np
import pytest

from cdpr_jax.cli import main
from cdpr_jax.robot_file import load_robot

KEYS = {"robot", "law", "E_pa", "T0_N", "max_error_mm", "max_elongation_mm", "min_tension_N", "slack",
        "natural_frequency_hz", "solver"}


def _statics_numpy(robot, p):
    b = np.asarray(robot.exits)
    u = (b - p) / np.linalg.norm(b - p, axis=1, keepdims=True)
    w = np.array([0.0, 0.0, -float(robot.mass) * float(robot.g)])
    return np.linalg.lstsq(u.T, -w, rcond=None)[0]


def test_run_accuracy_study_is_the_default(tmp_path, capsys):
    """`cdpr-jax run` (the README's main job) runs the accuracy study on am15."""
    assert main(["run", "--out", str(tmp_path)]) == 0
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["robot"] == "am15" and [r["point"] for r in s["table1"]] == ["P1", "P2"]
    for row in s["table1"]:
        assert row["accessible"] and row["status"] == "converged"
        # Delta p_max bounds Delta p_n and, with every modulus at a bound, reaches the vertex maximum
        assert row["dp_max_mm"]["ours"] >= row["dp_n_mm"]["ours"]
        assert row["dp_max_mm"]["ours"] == pytest.approx(row["vertex_max_mm"], rel=1e-9)
        d = row["dp_max_mm"]
        assert d["ratio"] == pytest.approx(d["ours"] / d["paper"])
    for name in s["figures"]:
        assert (tmp_path / name).stat().st_size > 10_000
    assert "Accuracy study" in (tmp_path / "report.md").read_text() and "P2" in capsys.readouterr().out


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
        err = data[f"{run['law']}/error"]
        assert run["max_error_mm"]["norm"] == pytest.approx(1e3 * np.linalg.norm(err, axis=1).max())
    for name in summary["figures"]:
        assert (tmp_path / name).stat().st_size > 10_000
    assert "linear-frozen vs log" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args",
    [
        ["--robot", "caroca3", "--trajectory", "trapezoid", "--law", "log", "--E-dma", "10", "--unilateral"],
        ["--robot", "caroca3", "--law", "linear-frozen", "log"],
        ["--robot", "fast6", "--law", "linear-frozen", "log"],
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
        (["--robot", "/nonexistent/robot.toml"], "file"),
        (["--robot", "am15"], "no default trajectory"),
        (["--robot", "illustrative3", "--E-dma", "500"], "f"),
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
    assert capsys.readouterr().err.startswith("cdpr-jax: error:")


def test_unreachable_trapezoid_is_flagged_not_ok(tmp_path):
    """Cable-space inputs that no pose can realise (cables reeled in past what the geometry allows) must
    come back flagged: the desired pose's lengths are compared with the commanded ones."""
    import tomllib
    from importlib import resources

    d = tomllib.loads(resources.files("cdpr_jax").joinpath("presets/illustrative3.toml").read_text())
    d["trajectory"]["trapezoid"]["t_move_s"] = 40.0
    import cdpr_jax as cj
    from cdpr_jax.robot_file import load_robot_dict
    from cdpr_jax.trajectory import from_spec

    spec = load_robot_dict(d)
    traj = from_spec("trapezoid", spec.trajectories["trapezoid"])
    import jax.numpy as jnp

    res = cj.simulate(spec.robot, traj, cj.make_law("log", unilateral=True), jnp.linspace(0.0, 40.0, 41))
    assert not bool(res.reachable) and not bool(res.ok)
