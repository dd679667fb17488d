"""`cdpr_jax.beyond.design` for a rigid-body platform (issue 19): the objective is the worst case over the
modulus box's vertices of the combined error `sqrt(|p - p_d|^2 + (rho theta)^2)` at tilted poses of
CoGiRo, its gradient in the platform mass and the attachment points, the optimisation and the command line.

The references are independent of `design`: the robot of a design is built here in numpy (the mass, the
attachment points), the objective is recomputed with the package's batched models (`compensate_batch`
for the lengths, `direct_batch` at each of the 256 vertices written here in numpy) and the orientation
error with scipy's rotations; the gradient is checked against central differences of that
recomputation, and the verification's independent worst-case searches (position and orientation apart)
must bracket the combined error.

Also here, on the same robot (whose programs this file compiles anyway): the direct model sharded over two
host devices equals the single-device one, the regression test of jaxlib 0.10's batched-LAPACK deadlock
(`core.block_arrow.pivoted_solve`), which hung every robot with six or more cables there."""

from __future__ import annotations

import dataclasses
import itertools
import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import cdpr_jax as cj
from cdpr_jax.batch import compensate_batch, direct_batch, inverse_batch
from cdpr_jax.beyond import design as dz
from cdpr_jax.core.status import Status
from cdpr_jax.uncertainty.box import modulus_box

POSES = np.array([[0.0, 0.0, 2.0, 2.0, 0.0, 5.0], [1.0, -1.0, 2.5, 3.0, -2.0, -4.0]])


@pytest.fixture(scope="module")
def cogiro():
    return cj.load_robot("cogiro").robot


@pytest.fixture(scope="module")
def box(cogiro):
    return modulus_box(cogiro, 0.3)


@pytest.fixture(scope="module")
def space(cogiro):
    return dz.make_space(cogiro, ["mass", "attachments"])


@pytest.fixture(scope="module")
def nominal(cogiro, space, box):
    return dz.objective(cogiro, space, POSES, box)


def rho_of(robot) -> float:
    return float(np.max(np.linalg.norm(np.asarray(robot.attachments), axis=1)))


def worst_combined(robot, rho, rel=0.3):
    """Per pose, max over the 2^8 moduli vertices of sqrt(|p - p_d|^2 + (rho theta)^2) (m), theta the angle
    of R_d^T R by scipy, from the batched models at the compensated lengths."""
    E0 = np.asarray(robot.E, dtype=float)
    V = np.array(list(itertools.product(*[((1 - rel) * e, (1 + rel) * e) for e in E0])))
    L = np.asarray(compensate_batch(robot, POSES).lengths)
    pose = np.repeat(np.arange(len(POSES)), len(V))
    d = direct_batch(robot, L[pose], np.tile(V, (len(POSES), 1)), inverse_batch(robot, POSES[pose]))
    assert np.all(np.asarray(d.status) != Status.NOT_CONVERGED)
    R_d = Rotation.from_euler("xyz", POSES[pose, 3:], degrees=True)
    theta = (R_d.inv() * Rotation.from_matrix(np.asarray(d.rotation))).magnitude()
    err = np.hypot(np.linalg.norm(np.asarray(d.p) - POSES[pose, :3], axis=1), rho * theta)
    return err.reshape(len(POSES), -1).max(axis=1)


def test_objective_is_the_combined_vertex_worst_case(cogiro, nominal):
    rho = rho_of(cogiro)
    assert float(dz.error_scale(cogiro)) == pytest.approx(rho, rel=1e-14)
    ref = worst_combined(cogiro, rho)
    np.testing.assert_allclose(nominal.worst, ref, rtol=1e-9)
    assert nominal.status == Status.CONVERGED and nominal.violation <= dz.VIOLATION_TOL
    assert nominal.n_failed == 0 and nominal.value == pytest.approx(nominal.error)


def test_gradient_matches_central_differences(cogiro, space, nominal):
    """d objective / d (mass, two attachment coordinates) against central differences of the numpy-built
    robot's recomputation (rho held at the base robot's, as the objective holds it)."""
    rho = rho_of(cogiro)
    width = {k: np.asarray(space.ranges.hi[k]) - np.asarray(space.ranges.lo[k]) for k in space.names}
    B0 = np.asarray(cogiro.attachments, dtype=float)
    # the gradient's layout: the space's leaves in the registry's order, `mass` (1) then `attachments`
    # (8 x 3, row-major)
    assert space.names == ("mass", "attachments")
    offset = {"mass": 0, "attachments": 1}
    cases = [("mass", None, 0.05), ("attachments", (0, 0), 1e-4), ("attachments", (5, 2), 1e-4)]
    for name, ij, h in cases:
        f = []
        for s in (1, -1):
            if name == "mass":
                r = dataclasses.replace(cogiro, mass=np.asarray(float(cogiro.mass) + s * h))
            else:
                B = B0.copy()
                B[ij] += s * h
                r = dataclasses.replace(cogiro, attachments=B)
            f.append(worst_combined(r, rho).max())
        fd = (f[0] - f[1]) / (2 * h)
        if name == "mass":
            g = nominal.grad[offset["mass"]] / float(width["mass"])
        else:
            g = nominal.grad[offset["attachments"] + 3 * ij[0] + ij[1]] / float(width["attachments"][ij])
        assert g == pytest.approx(fd, rel=1e-5), (name, ij)
    # a heavier platform stretches the cables more: more error
    assert nominal.grad[offset["mass"]] > 0


def test_attachments_need_a_rigid_body(am15, cogiro, box):
    with pytest.raises(ValueError, match="rigid-body platform's parameter"):
        dz.make_space(am15, ["attachments"])
    with pytest.raises(ValueError, match=r"\(n, 6\)"):
        dz.objective(cogiro, dz.make_space(cogiro, ["mass"]), POSES[:, :3], box)


def test_cli_design_rigid_json(cogiro, tmp_path, capsys):
    """`cdpr-jax design --vary attachments --orientation`: the error falls, the design stays accessible,
    the robot file written back has the new attachment points, and the verification's position and
    orientation searches bracket the combined error: `max(dp_max, rho dtheta_max) <= combined <=
    sqrt(dp_max^2 + (rho dtheta_max)^2)` at the same poses (recomputed here)."""
    from cdpr_jax.cli import main

    out = tmp_path / "opt.toml"
    args = ["-q", "design", "--robot", "cogiro", "--vary", "attachments", "--region", "-1,1,-1,1,2,2.5",
            "--grid", "1,1,2", "--verify-grid", "1,1,2", "--orientation", "2,0,5", "--steps", "2",
            "--learning-rate", "0.3", "--json", "--write-robot", str(out)]
    assert main(args) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["status"] == "converged" and rep["objective_after_mm"] < rep["objective_before_mm"]
    assert rep["orientation_deg"] == [2.0, 0.0, 5.0] and rep["error_scale_m"] == pytest.approx(rho_of(cogiro))
    B = np.array(rep["parameters_after"]["attachments"])
    r = cj.load_robot(out).robot
    np.testing.assert_allclose(np.asarray(r.attachments), B, rtol=0, atol=1e-12)
    ver = rep["verification"]
    assert ver["inaccessible_after"] == 0 and ver["failed_solves_after"] == 0
    rho = rep["error_scale_m"]
    lower = max(ver["after_mm"], rho * np.radians(ver["after_orientation_deg"]) * 1e3)
    assert lower * (1 - 1e-3) <= rep["objective_after_mm"] <= ver["after_bound_mm"] * (1 + 1e-3)


def test_two_host_devices_equal_one(cogiro, tmp_path):
    """256 CoGiRo poses at moduli drawn from the box, solved in a subprocess with two XLA host devices
    (each device's 128 rows x 8 cables of 7 x 7 blocks: above the size at which jaxlib 0.10's LAPACK
    kernels split a batch over the thread pool, which hung before), against this process's one device."""
    rng = np.random.default_rng(1)
    n = 256
    pts = np.column_stack([rng.uniform(-3, 3, n), rng.uniform(-2, 2, n), rng.uniform(1.5, 3.0, n),
                           rng.uniform(-5, 5, (n, 3))])
    E = np.asarray(cogiro.E) * rng.uniform(0.7, 1.3, (n, 8))
    np.savez(tmp_path / "rows.npz", pts=pts, E=E)
    script = textwrap.dedent(
        """
        import os, sys
        os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=2"
        import cdpr_jax as cj, jax, numpy as np
        from cdpr_jax import engine
        from cdpr_jax.batch import direct_batch, inverse_batch
        assert jax.device_count() == 2 and engine.batch_sharding() is not None
        rob = cj.load_robot("cogiro").robot
        z = np.load(sys.argv[1])
        inv = inverse_batch(rob, z["pts"])
        d = direct_batch(rob, inv.lengths, z["E"], inv)
        np.savez(sys.argv[2], p=d.p, rotation=d.rotation, status=d.status)
        """
    )
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    subprocess.run([sys.executable, "-c", script, str(tmp_path / "rows.npz"), str(tmp_path / "out.npz")],
                   check=True, env=env, timeout=300)  # ~10 s from an empty cache; it hung before
    inv = inverse_batch(cogiro, pts)
    d = direct_batch(cogiro, inv.lengths, E, inv)
    with np.load(tmp_path / "out.npz") as z:
        np.testing.assert_array_equal(z["status"], np.asarray(d.status))
        np.testing.assert_allclose(z["p"], np.asarray(d.p), rtol=0, atol=1e-11, equal_nan=True)
        np.testing.assert_allclose(z["rotation"], np.asarray(d.rotation), rtol=0, atol=1e-11, equal_nan=True)
