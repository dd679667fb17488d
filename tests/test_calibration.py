"""Calibration (`cdpr_jax.beyond.calibration`, `cdpr-jax calibrate`): synthetic measurements from the batched
direct model (`batch.direct_batch`) of a robot whose moduli and exits are known and differ from the
nominal ones. Without noise the fit recovers them to round-off; with noise the reported standard
deviations cover the truth at the stated rate over many seeds (and match the spread of the estimates);
measurements at one pose leave the parameters unidentifiable, and say so; the sensitivities match
finite differences of the direct model; the D-optimal design beats random picks; the CSV and the CLI
(JSON keys, `--write-robot`) round trip.

One robot structure (the illustrative 3-cable preset) and one parameter set (E and exits: 12 parameters)
with 12 measurements throughout, so that the whole file shares one compiled calibration program."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cdpr_jax import Status, load_robot
from cdpr_jax.batch import direct_batch, inverse_batch
from cdpr_jax.beyond import calibration
from cdpr_jax.cli import main
from cdpr_jax.cli.calibrate import candidate_grid, read_measurements, write_measurements
from cdpr_jax.core.solvers import ROBUST
from cdpr_jax.uncertainty.box import Box

PARAMS = ("E", "exits")
N = 12
POSES = np.array([
    [28.86, 0.0, 5.0], [20.0, 10.0, 10.0], [35.0, -12.0, 8.0], [15.0, -20.0, 20.0], [45.0, 5.0, 25.0],
    [25.0, 25.0, 30.0], [30.0, -5.0, 35.0], [10.0, 5.0, 40.0], [50.0, -10.0, 15.0], [22.0, -30.0, 12.0],
    [40.0, 15.0, 38.0], [18.0, 0.0, 28.0],
])
E_FACTOR = np.array([1.12, 0.9, 1.05])
EXIT_SHIFT = np.array([[0.03, -0.02, -0.04], [-0.05, 0.01, -0.02], [0.02, 0.04, -0.01]])  # m, z down


@pytest.fixture(scope="module")
def r3():
    return load_robot("illustrative3").robot


@pytest.fixture(scope="module")
def truth(r3):
    return {"E": np.asarray(r3.E) * E_FACTOR, "exits": np.asarray(r3.exits) + EXIT_SHIFT}


@pytest.fixture(scope="module")
def data(r3, truth):
    """Commanded lengths (the nominal robot's inverse model at POSES) and the true robot's positions."""
    inv = inverse_batch(r3, POSES)
    assert np.all(np.asarray(inv.accessible))
    lengths = np.asarray(inv.lengths)
    true_robot = calibration.set_params(r3, truth)
    d = direct_batch(true_robot, lengths, None, inv, strategy=ROBUST)
    assert np.all(np.asarray(d.status) == Status.CONVERGED)
    p = np.asarray(d.p)
    assert np.max(np.linalg.norm(p - POSES, axis=1)) > 0.05  # the truth is far from the nominal model
    return lengths, p


def test_noise_free_measurements_recover_E_and_exits(r3, truth, data):
    cal = calibration.calibrate(r3, *data, PARAMS)
    assert int(cal.status) == Status.CONVERGED and int(cal.n_failed) == 0
    np.testing.assert_allclose(cal.estimate["E"], truth["E"], rtol=1e-8)
    np.testing.assert_allclose(cal.estimate["exits"], truth["exits"], rtol=0, atol=1e-8)
    assert float(cal.rms_residual) < 1e-9 and cal.residuals.shape == (N, 3)
    assert cal.unidentifiable == [] and not np.any(cal.at_bound)
    assert cal.labels[:4] == ("E[0]", "E[1]", "E[2]", "exits[0].x") and len(cal.labels) == 12
    # the calibrated robot's direct model reproduces the measurements
    inv = inverse_batch(r3, POSES)
    d = direct_batch(calibration.calibrated_robot(r3, cal), data[0], None, inv, strategy=ROBUST)
    np.testing.assert_allclose(d.p, data[1], rtol=0, atol=1e-8)


def test_reported_std_covers_the_truth_over_seeds(r3, truth, data):
    """50 noisy data sets (1 mm per coordinate): |E_hat - E_true| < 2 std for ~95 % of the moduli, the
    estimated sigma is the noise level, the std is the spread of the estimates (not just large)."""
    noise = 1e-3
    rng = np.random.default_rng(7)
    err, std, sigma = [], [], []
    for _ in range(50):
        cal = calibration.calibrate(r3, data[0], data[1] + rng.normal(0, noise, data[1].shape), PARAMS)
        assert int(cal.status) == Status.CONVERGED
        err.append(np.concatenate([cal.estimate["E"] - truth["E"], (cal.estimate["exits"] - truth["exits"]
                                                                    ).ravel()]))
        std.append(np.concatenate([cal.std["E"], cal.std["exits"].ravel()]))
        sigma.append(float(cal.sigma))
    err, std = np.asarray(err), np.asarray(std)
    inside = np.abs(err) < 2 * std
    assert inside[:, :3].mean() >= 0.85, inside[:, :3].mean()  # the moduli
    assert inside.mean() >= 0.85, inside.mean()  # every parameter
    assert 0.8 < np.mean(sigma) / noise < 1.2
    ratio = err.std(axis=0) / std.mean(axis=0)
    assert np.all((ratio > 0.6) & (ratio < 1.5)), ratio


def test_one_pose_cannot_identify_the_parameters(r3, data):
    """12 measurements at the same pose: 3 equations for 12 parameters, rank 3, every parameter flagged
    with an infinite std (never a finite number)."""
    L = np.repeat(data[0][:1], N, axis=0)
    p = np.repeat(data[1][:1], N, axis=0)
    cal = calibration.calibrate(r3, L, p, PARAMS)
    assert int(np.sum(cal.determined)) == 3
    s = np.asarray(cal.singular_values)
    assert s[3] < calibration.RANK_RTOL * s[0]
    assert set(cal.unidentifiable) == set(cal.labels)
    assert np.all(np.isinf(cal.std["E"])) and np.all(np.isinf(cal.std["exits"]))


def test_sensitivities_are_finite_differences_of_the_direct_model(r3):
    pts = POSES[:3]
    sens = calibration.sensitivities(r3, pts, PARAMS)
    assert sens.valid.all()
    inv = inverse_batch(r3, pts)
    np.testing.assert_allclose(sens.lengths, inv.lengths, rtol=0, atol=0)
    _, x0 = calibration.parametrisation(r3, PARAMS)
    scale = np.concatenate([np.asarray(r3.E), np.ones(9)])
    for j in (0, 2, 3, 11):  # E[0], E[2], exits[0].x, exits[2].z
        ps = []
        for sgn in (1, -1):
            theta = x0 * scale
            theta[j] += sgn * 1e-4 * scale[j]
            rob = calibration.set_params(r3, {"E": theta[:3], "exits": theta[3:].reshape(3, 3)})
            ps.append(np.asarray(direct_batch(rob, sens.lengths, None, inv, strategy=ROBUST).p))
        # step 1e-4: truncation ~1e-8 relative, round-off of the positions (a few ulp of ~10 m) / 2e-4 below
        # 1e-10 (a step of 1e-6 put that noise at ~1e-8, the size of the weakest sensitivities)
        fd = (ps[0] - ps[1]) / 2e-4
        np.testing.assert_allclose(sens.J[:, :, j], fd, rtol=1e-5, atol=1e-7 * np.abs(sens.J).max())


def test_design_beats_random_picks(r3):
    cands = candidate_grid(r3, (5, 5, 5))
    d = calibration.design_experiment(r3, cands, N, PARAMS)
    assert len(set(d.indices.tolist())) == N and np.all(d.valid[d.indices])
    J = d.jacobians
    # log det recomputed here from the sensitivities
    F = np.einsum("nik,nil->kl", J[d.indices], J[d.indices]) + d.eps * np.eye(12)
    np.testing.assert_allclose(d.log_det[-1], np.linalg.slogdet(F)[1], rtol=1e-10)
    rng = np.random.default_rng(0)
    valid = np.flatnonzero(d.valid)
    rand = [calibration.information_log_det(J[rng.choice(valid, N, replace=False)], d.eps) for _ in range(50)]
    assert d.log_det[-1] > max(rand), (d.log_det[-1], max(rand))


def test_measurement_csv_round_trip_and_errors(tmp_path, data):
    f = write_measurements(tmp_path / "m.csv", *data)
    L, p = read_measurements(f, 3)
    np.testing.assert_array_equal(L, data[0])
    np.testing.assert_array_equal(p, data[1])
    bad = {
        "L1,L2,x,y,z\n1,2,3,4,5\n": "header",
        "L1,L2,L3,x,y,z\n1,2,3,4,5\n": "columns",
        "L1,L2,L3,x,y,z\n1,2,a,4,5,6\n": "expected numbers",
        "L1,L2,L3,x,y,z\n1,2,nan,4,5,6\n": "finite",
        "L1,L2,L3,x,y,z\n1,-2,3,4,5,6\n": "> 0",
        "# nothing\n": "empty",
    }
    for text, needle in bad.items():
        (tmp_path / "b.csv").write_text(text)
        with pytest.raises(ValueError, match=needle):
            read_measurements(tmp_path / "b.csv", 3)
    (tmp_path / "b.csv").write_text("l1, L2 ,L3,X,y,z\n# a comment\n1,2,3,4,5,6\n")
    assert read_measurements(tmp_path / "b.csv", 3)[0].tolist() == [[1.0, 2.0, 3.0]]
    with pytest.raises(ValueError, match="at least 4"):
        read_measurements(tmp_path / "b.csv", 3, min_rows=4)
    with pytest.raises(ValueError, match="file not found"):
        read_measurements(tmp_path / "none.csv", 3)


def test_cli_json_and_write_robot_round_trip(tmp_path, capsys, truth, data):
    f = write_measurements(tmp_path / "m.csv", *data)
    out = tmp_path / "cal.toml"
    argv = ["calibrate", "--robot", "illustrative3", "--data", str(f), "--params", "E,exits", "--json",
            "--write-robot", str(out)]
    assert main(argv) == 0
    rep = json.loads(capsys.readouterr().out)
    for key in ("E_pa", "E_std_pa", "rms_residual_mm", "singular_values", "status", "unidentifiable",
                "exits_m", "exits_std_m", "sigma_mm"):
        assert key in rep, key
    assert rep["status"] == "converged" and rep["unidentifiable"] == []
    np.testing.assert_allclose(rep["E_pa"], truth["E"], rtol=1e-8)
    back = load_robot(out)
    np.testing.assert_array_equal(np.asarray(back.robot.E), rep["E_pa"])
    np.testing.assert_array_equal(np.asarray(back.robot.exits), rep["exits_m"])
    assert "calibration" in back.provenance
    # the same pose twelve times: unidentifiable, a warning (exit 0), null std in JSON
    g = write_measurements(tmp_path / "same.csv", np.repeat(data[0][:1], N, 0), np.repeat(data[1][:1], N, 0))
    assert main(["calibrate", "--robot", "illustrative3", "--data", str(g), "--params", "E,exits",
                 "--json"]) == 0
    cap = capsys.readouterr()
    rep = json.loads(cap.out)
    assert len(rep["unidentifiable"]) == 12 and rep["E_std_pa"] == [None] * 3
    assert "warning: calibration" in cap.err
    # ... and no robot file made of values the data do not determine (exit 1)
    assert main(["calibrate", "--robot", "illustrative3", "--data", str(g), "--params", "E,exits",
                 "--write-robot", str(tmp_path / "no.toml")]) == 1
    assert "not written" in capsys.readouterr().err and not (tmp_path / "no.toml").exists()
    # too few rows for the parameters, an unknown parameter: one-line errors
    h = write_measurements(tmp_path / "few.csv", data[0][:3], data[1][:3])
    assert main(["calibrate", "--robot", "illustrative3", "--data", str(h), "--params", "E,exits"]) == 2
    assert "at least 4" in capsys.readouterr().err
    assert main(["calibrate", "--robot", "illustrative3", "--data", str(h), "--params", "E,bogus"]) == 2
    assert "unknown parameter" in capsys.readouterr().err


def test_cli_suggest_writes_a_plan_that_calibrates_back(tmp_path, capsys, r3):
    """`--suggest` writes the chosen poses' lengths with the nominal model's predicted positions: a
    calibration from that plan recovers the nominal parameters."""
    plan = tmp_path / "plan.csv"
    assert main(["calibrate", "--robot", "illustrative3", "--suggest", str(N), "--params", "E,exits",
                 "--plan-csv", str(plan), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert len(rep["suggest"]["points_m"]) == N and np.isfinite(rep["suggest"]["log_det"])
    L, p = read_measurements(plan, 3)
    cal = calibration.calibrate(r3, L, p, PARAMS)
    np.testing.assert_allclose(cal.estimate["E"], r3.E, rtol=1e-8)
    np.testing.assert_allclose(cal.estimate["exits"], r3.exits, rtol=0, atol=1e-8)


def test_bad_arguments_are_clear_errors(r3, data):
    with pytest.raises(ValueError, match="unknown parameter"):
        calibration.calibrate(r3, *data, ("E", "radius"))
    with pytest.raises(ValueError, match="at least 4"):
        calibration.calibrate(r3, data[0][:3], data[1][:3], PARAMS)
    with pytest.raises(ValueError, match="positions"):
        calibration.calibrate(r3, data[0], data[1][:5], PARAMS)
    with pytest.raises(ValueError, match="strictly inside"):
        calibration.calibrate(r3, *data, ("E",), bounds={"E": (1.2 * r3.E, 2 * r3.E)})
    box = Box(lo={"E": 0.7 * np.asarray(r3.E)}, hi={"E": 1.3 * np.asarray(r3.E)}, names=("E",))
    cal = calibration.calibrate(r3, *data, PARAMS)
    new = calibration.calibrated_box(cal, box, k_sigma=2.0)
    est, sd = np.asarray(cal.estimate["E"]), np.asarray(cal.std["E"])
    np.testing.assert_allclose(new.lo["E"], np.maximum(est - 2 * sd, box.lo["E"]))
    np.testing.assert_allclose(new.hi["E"], np.minimum(est + 2 * sd, box.hi["E"]))
