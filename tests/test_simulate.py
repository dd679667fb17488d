"""`cdpr-jax simulate` as a user runs it: what it says about a bilateral law's pushing cables and about the
modulus it used, the check of the whole desired path before integrating, and trajectories from CSV files
(checked against the same trajectory given in the robot file). Few, short runs: caroca3, `--n-out 101`,
the laws and shapes of tests/test_cli.py where possible, so that compiled programs are shared."""

import json
import tomllib
from importlib import resources

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cdpr_jax  # noqa: F401  (float64 on)
from cdpr_jax.cable import material
from cdpr_jax.cli import main
from cdpr_jax.dynamics.ode import check_path
from cdpr_jax.model.robot_file import load_robot
from cdpr_jax.model.trajectory import UserTrajectory, from_spec
from cdpr_jax.studies import dynamics as study


def _summary(out):
    return json.loads((out / "summary.json").read_text())


def _helix_samples(spec, t):
    """The robot file's helix at times `t`: positions and (rigid inverse model, numpy) cable lengths."""
    helix = from_spec("helix", spec.trajectories["helix"])
    p = np.asarray(jax.jit(jax.vmap(lambda s: helix.desired(spec.robot, s)))(jnp.asarray(t)))
    b = np.asarray(spec.robot.exits)
    return p, np.linalg.norm(p[:, None, :] - b[None], axis=-1)


def _write_csv(path, header, t, y):
    np.savetxt(path, np.column_stack([t, y]), delimiter=",", header=header, comments="")
    return path


def test_bilateral_pushing_and_the_modulus_used_are_said(tmp_path, capsys):
    """caroca3's trapezoid stops the winches dead: a bilateral law pushes (thousands of N below 0), which
    the run must say (stdout and notes) with the way out (--unilateral); log-damped on a robot without
    damping runs with E'(2 Hz) of dyn. Table 1, which it must say too. Figures in the format asked."""
    out = tmp_path / "s"
    argv = ["simulate", "--robot", "caroca3", "--trajectory", "trapezoid", "--law", "log-damped",
            "--n-out", "101", "--format", "svg", "--dpi", "60", "--out", str(out)]
    assert main(argv) == 0
    stdout = capsys.readouterr().out
    s = _summary(out)
    (run,) = s["runs"]
    assert run["solver"]["ok"] and run["min_tension_N"] < -1000.0 and not run["unilateral"]
    push = [n for n in run["notes"] if n.startswith("bilateral law")]
    assert len(push) == 1 and "--unilateral" in push[0] and f"{run['min_tension_N']:.1f} N" in push[0]
    assert push[0] in stdout
    # the modulus: E'(2 Hz) and c(2 Hz) of Table 1 instead of the file's 102.2 GPa, said everywhere
    E2, c2 = float(material.storage_modulus(2.0)), float(material.damping_coefficient(2.0))
    np.testing.assert_allclose(run["E_pa"], E2, rtol=1e-12)
    np.testing.assert_allclose(run["c_pa_s"], c2, rtol=1e-12)
    assert "E'(2 Hz)" in run["E_source"] and "c(2 Hz)" in run["c_source"]
    assert f"log-damped: E = {E2:.6g} Pa (E'(2 Hz)" in stdout
    assert any("replaces 1.022e+11 Pa" in n for n in run["notes"])
    # the path check ran and found nothing
    assert s["path"]["ok"] and s["path"]["checked_poses"] == 101 and "path check (trapezoid" in stdout
    assert sorted(s["figures"]) == sorted(f"{k}.svg" for k in
                                          ("cables", "tracking_error", "natural_frequencies", "trajectory",
                                           "cable_velocities"))
    for name in s["figures"]:
        text = (out / name).read_text()
        assert text.lstrip().startswith("<?xml") and "<svg" in text and len(text) > 10_000


def test_csv_trajectory_matches_the_robot_files_helix(tmp_path):
    """caroca3's helix sampled every 25 ms into a CSV of positions: the simulation through the cubic
    spline matches the one of the analytic helix to interpolation accuracy (output times between the
    samples); a CSV of the cable lengths gives the same desired path."""
    spec = load_robot("caroca3")
    t = np.linspace(0.0, 4.0, 161)
    p, l = _helix_samples(spec, t)
    xyz = _write_csv(tmp_path / "helix.csv", "t,x,y,z", t, p)
    _, _, (ref,) = study.run_laws(spec, ("log",), trajectory="helix", n_out=101)
    kind, traj, (got,) = study.run_laws(spec, ("log",), trajectory_csv=xyz, n_out=101)
    assert kind == "csv" and traj.rest_start and got.result.ok and got.path["ok"]
    assert any("starts at rest" in n for n in got.path["notes"])
    a, b = ref.result, got.result
    np.testing.assert_allclose(np.asarray(b.p_d), np.asarray(a.p_d), rtol=0, atol=1e-7)  # m
    np.testing.assert_allclose(np.asarray(b.p), np.asarray(a.p), rtol=0, atol=1e-7)
    err = float(jnp.max(jnp.abs(a.error)))  # ~3 mm: the comparison is not between two zeros
    assert float(jnp.max(jnp.abs(b.error - a.error))) < 1e-4 * err
    np.testing.assert_allclose(np.asarray(b.tension), np.asarray(a.tension), rtol=1e-4)
    # the cable lengths instead of the positions: p_d is their forward kinematics
    lengths = _write_csv(tmp_path / "lengths.csv", "t,l1,l2,l3", t, l)
    traj_l, notes = study.read_trajectory_csv(lengths, spec.robot)
    check = jax.jit(lambda r: check_path(r, traj_l, a.ts))(spec.robot)
    report = study.path_report(spec.robot, check, "csv")
    assert report["ok"] and report["reachable"] and "cable lengths" in notes[0]
    np.testing.assert_allclose(np.asarray(check.p_d), np.asarray(a.p_d), rtol=0, atol=1e-7)


def test_path_outside_the_tension_window_is_a_warning(tmp_path, capsys):
    """caroca3 with its tension window cut to 0..700 N: the start pose is fine (its static tensions are
    below 590 N), the helix is not (up to 775 N). The whole path is checked and flagged; the simulation is
    an answer, so exit 0 with the warning (the one rule), 1 with `--strict`."""
    d = tomllib.loads(resources.files("cdpr_jax").joinpath("presets/caroca3.toml").read_text())
    text = resources.files("cdpr_jax").joinpath("presets/caroca3.toml").read_text()
    assert d["cable"]["tension_max_n"] == 10290.0
    robot_file = tmp_path / "caroca3_700.toml"
    robot_file.write_text(text.replace("tension_max_n = 10290.0", "tension_max_n = 700.0"))
    out = tmp_path / "s"
    args = ["simulate", "--robot", str(robot_file), "--law", "log", "--n-out", "101", "--no-figures",
            "--out", str(out)]
    assert main(args) == 0
    io = capsys.readouterr()
    s = _summary(out)
    path = s["path"]
    assert not path["ok"] and not path["static_tensions_in_window"]
    assert path["inside_frame"] and path["reachable"] and path["defined"]
    assert path["static_tension_N"]["max"] > 700.0 and s["runs"][0]["solver"]["ok"]
    (problem,) = path["problems"]
    assert problem["check"] == "static_tensions_in_window" and 0.0 < problem["t_start_s"] < 4.0
    assert any("leave the tension window 0..700 N" in n for n in s["notes"])
    assert "warning: desired path: not ok" in io.err and "tension window" in io.out
    assert main([*args, "--strict"]) == 1


def test_path_outside_the_frame_and_undefined_path(caplog):
    spec = load_robot("caroca3")
    start = jnp.array([1.0, 0.0, 0.1])
    out = UserTrajectory(fn=lambda t: start + jnp.array([1.5, 0.0, 0.0]) * t, t_end=2.0)  # x: 1 -> 4 m
    ts = jnp.linspace(0.0, 2.0, 21)
    report = study.check_trajectory(spec.robot, out, ts, "user")
    assert not report["ok"] and not report["inside_frame"] and report["defined"]
    frame = [p for p in report["problems"] if p["check"] == "inside_frame"]
    assert frame == [{"check": "inside_frame", "t_start_s": pytest.approx(1.7), "t_end_s": 2.0}]  # x > 3.5 m
    assert any("leaves the frame" in n for n in report["notes"]) and "leaves the frame" in caplog.text
    nan = UserTrajectory(fn=lambda t: jnp.where(t > 1.0, jnp.nan, 1.0) * start, t_end=2.0)
    with pytest.raises(ValueError, match=r"not defined at t = 1.1 s"):
        study.check_trajectory(spec.robot, nan, ts, "user")


@pytest.mark.parametrize(
    "text, needle",
    [
        ("t,x,y\n0,1,0\n1,1,0\n", "expected 't,x,y,z'"),
        ("t,l1,l2\n0,4,4\n1,4,4\n", "'t,l1,l2,l3' (the lengths of the 3 cables"),
        ("t,x,y,z\n0,1,0,0.1\n1,1,0\n", "line 3 has 3 columns, the header 4"),
        ("t,x,y,z\n0,1,0,0.1\n1,1,0,nan\n", "line 3: numbers must be finite"),
        ("t,x,y,z\n0,1,0,0.1\n1,1,0,a\n", "line 3: expected numbers"),
        ("t,x,y,z\n0,1,0,0.1\n1,1,0,0.2\n1,1,0,0.3\n", "t must increase strictly"),
        ("t,x,y,z\n0,1,0,0.1\n", "at least 2 rows"),
        ("t,l1,l2,l3\n0,4,4,4\n1,4,-1,4\n", "lengths must be > 0"),
        ("", "empty file"),
    ],
)
def test_bad_csv_is_one_clear_error(tmp_path, capsys, text, needle):
    f = tmp_path / "traj.csv"
    f.write_text(text)
    assert main(["simulate", "--robot", "caroca3", "--trajectory-csv", str(f), "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("cdpr-jax: error: --trajectory-csv") and needle in err


def test_csv_says_what_it_assumes(tmp_path, capsys):
    """Times not starting at 0 are shifted; a path that starts and ends moving is said to."""
    robot = load_robot("caroca3").robot
    f = tmp_path / "moving.csv"
    t = np.linspace(2.0, 3.0, 11)
    f.write_text("# a comment\nt,x,y,z\n" + "\n".join(f"{s},{0.5 * s},0,1" for s in t) + "\n")
    traj, notes = study.read_trajectory_csv(f, robot)
    assert traj.duration == pytest.approx(1.0) and not traj.rest_start and not traj.rest_end
    text = " ".join(notes)
    assert "shifted by -2 s" in text and "does not start at rest" in text and "does not end at rest" in text
    assert main(["simulate", "--robot", "caroca3", "--trajectory-csv", str(tmp_path / "none.csv"),
                 "--out", str(tmp_path)]) == 2
    assert "file not found" in capsys.readouterr().err
