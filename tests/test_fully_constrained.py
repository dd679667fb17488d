"""A fully constrained rigid-body robot (issue 19, statics): IPAnema 1, eight cables, four of them pulling
from below. At the inverse model's geometric lengths its lower cables go slack once the upper ones
stretch, and `cdpr-jax statics` says so; `cdpr-jax compensate` gives the lengths that carry the distributed
tensions, and the full pose (position and orientation) is held.

The references are independent of the package's statics: the direct model of the numpy/scipy reference
(`benchmarks/scipy_statics.py`, `scipy.optimize.root`) at the compensated lengths, the structure matrix's
null space recomputed here, and the straight elastic cables' equilibrium by symmetry (the platform drops
along z only; one `brentq` on the four upper cables' vertical balance)."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq

import cdpr_jax as cj
from cdpr_jax.cli import main
from cdpr_jax.model.pose import angle_between, rotation_matrix

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_rigid_body import _numpy_reference  # noqa: E402


@pytest.fixture(scope="module")
def ipanema():
    return cj.load_robot("ipanema1").robot


def _run(args, capsys):
    code = main([*args, "--json"])
    return code, json.loads(capsys.readouterr().out)


def test_preset_is_fully_constrained(ipanema):
    """Four exits below the platform's workspace, four above; the structure matrix of rank 6 at the centre
    and the inverse model's tensions in the window, the lower cables at the floor `tension_min`."""
    z = np.asarray(ipanema.exits)[:, 2]
    assert ipanema.rigid_body and np.sum(z == 0.0) == 4 and np.sum(z == 2.0) == 4
    ig = cj.inverse_geometry(ipanema, np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0]))
    assert bool(ig.accessible)
    np.testing.assert_allclose(np.asarray(ig.tension)[z == 0.0], float(ipanema.tension_min[0]), rtol=1e-9)


def test_statics_says_the_geometric_lengths_leave_the_lower_cables_slack(ipanema, tmp_path, capsys):
    """The inverse model's lengths are the chords: the upper cables stretch under the weight, the platform
    drops and the lower cables hang in their own weight's catenaries (half a newton, below the window) or,
    massless, have no taut equilibrium at all. Both are reported as slack cables 5-8; the massless robot's
    straight elastic equilibrium (the platform's drop) against the symmetric reference."""
    at = "0,0,1,0,0,0"
    code, rep = _run(["statics", "--robot", "ipanema1", "--at", at], capsys)
    assert code == 0 and rep["slack_cables"] == [5, 6, 7, 8]
    assert rep["direct"]["status"] == "tension_window" and "are slack" in rep["failed_checks"][0]["message"]
    assert max(rep["direct"]["tension_platform_N"][4:]) < 1.0 < 100.0 < min(rep["direct"]["tension_N"][:4])

    massless = dataclasses.replace(ipanema, linear_mass=np.zeros(8))
    path = cj.write_robot(tmp_path / "ipanema_massless.toml", massless)
    code, rep = _run(["statics", "--robot", str(path), "--at", at], capsys)
    assert code == 1 and rep["slack_cables"] == [5, 6, 7, 8] and rep["failed_checks"][0]["status"] == "slack"
    st = rep["straight_elastic"]
    A, B = np.asarray(ipanema.exits)[:4], np.asarray(ipanema.attachments)[:4]
    L = np.linalg.norm(A - (np.array([0.0, 0.0, 1.0]) + B), axis=1)  # unstrained at the desired pose
    EA = float(ipanema.EA[0])
    W = float(ipanema.mass) * float(ipanema.g)

    def vertical(dz):  # the four upper cables' lift minus the weight, platform at z = 1 + dz
        d = A - (np.array([0.0, 0.0, 1.0 + dz]) + B)
        l = np.linalg.norm(d, axis=1)
        return np.sum(EA * (l - L) / L * d[:, 2] / l) - W

    dz = brentq(vertical, -0.1, 0.0, xtol=1e-15)
    np.testing.assert_allclose(st["p_m"], [0.0, 0.0, 1.0 + dz], atol=1e-11)
    assert st["tension_N"][4:] == [0.0] * 4 and st["dtheta_deg"] < 1e-9


def test_compensation_holds_a_tilted_pose_of_a_fully_constrained_robot(ipanema):
    """`compensate_batch` at a pose `(x, y, z, roll, pitch, yaw)`: the reference direct model at the
    compensated lengths puts the platform at the pose (position and orientation), every cable taut; the
    tensions keep the inverse model's distribution along the null space of its 6 x 8 structure matrix.
    (`cdpr-jax compensate` prints these lengths beside the worst case that remains: `worst-case`'s search.)"""
    from cdpr_jax.batch import compensate_batch
    from cdpr_jax.core.status import failed

    pose = np.array([0.3, -0.2, 1.1, 3.0, -2.0, 5.0])
    c = compensate_batch(ipanema, pose[None])
    assert not failed(c.status[0]) and float(c.residual[0]) < 1e-12
    ref = _numpy_reference()
    par = ref.params_from_robot(ipanema)
    ig = ref.inverse_geometry_np(par, pose)
    rf = ref.direct_geometry_np(par, np.asarray(c.lengths[0]), par["E"], ig)
    assert rf["success"]
    np.testing.assert_allclose(rf["p"], pose[:3], atol=1e-9)
    assert float(angle_between(rotation_matrix(pose[3:]), rf["R"])) < 1e-9
    T = np.asarray(c.tension[0])
    np.testing.assert_allclose(rf["tensions_P"], T, rtol=1e-7)
    assert np.all(T > 0.5 * float(ipanema.tension_min[0]))  # the lower cables carry their pretension
    # the tension level: N^T (T - tau) = 0, N the null space of W (unit pulls from b_i to the exits)
    R = rotation_matrix(pose[3:])
    b = pose[:3] + np.asarray(ipanema.attachments) @ np.asarray(R).T
    u = np.asarray(ipanema.exits) - b
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    W = np.vstack([u.T, np.cross(b - pose[:3], u).T])
    N = np.linalg.svd(W)[2][6:].T
    np.testing.assert_allclose(N.T @ (T - ig["tensions"]), 0.0, atol=1e-6 * np.abs(T).max())
