"""`compensation.compensate`, the elasto-geometrico-catenary inverse model: the direct model at the
compensated lengths returns the desired pose (an independent solve: the direct model's own Newton from
the rigid start, batched), the tension-level equation holds, the weightless stiff limit is the rigid
inverse model, and its derivatives match finite differences."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
import pytest

from cdpr_jax import Status, compensate
from cdpr_jax.batch import compensate_batch, direct_batch, inverse_batch

POSES = np.array([[0.0, 0.0, 13.25], [1.0, -2.0, 4.0], [0.0, 0.0, 7.0], [-3.0, 2.5, 10.0]])


@pytest.fixture(scope="module")
def compensated(am15):
    return compensate_batch(am15, POSES)


def test_direct_model_at_compensated_lengths_lands_on_the_pose(am15, compensated):
    c = compensated
    assert np.all(np.asarray(c.status) == Status.CONVERGED), c.status
    inv = inverse_batch(am15, POSES)
    d = direct_batch(am15, np.asarray(c.lengths), None, inv)
    assert np.all(np.asarray(d.status) == Status.CONVERGED)
    np.testing.assert_allclose(d.p, POSES, rtol=0, atol=1e-6)
    # the uncompensated (rigid) lengths leave the platform tens to hundreds of mm below
    d0 = direct_batch(am15, np.asarray(inv.lengths), None, inv)
    assert np.all(np.linalg.norm(np.asarray(d0.p) - POSES, axis=1) > 0.01)
    # compensation shortens every cable (it takes up the stretch and the sag)
    assert np.all(np.asarray(c.lengths) < np.asarray(c.rigid_lengths))
    # the platform tensions of that equilibrium are the compensated ones
    np.testing.assert_allclose(d.tension_platform, c.tension, rtol=1e-6)


def test_tension_level_follows_the_inverse_models_distribution(am15, compensated):
    """With 4 cables the free tension level keeps the inverse model's distribution along the null space
    of the structure matrix: `N^T (T_P - tau) = 0`, N from the straight directions to the sheave exits."""
    inv = inverse_batch(am15, POSES)
    for k, p in enumerate(POSES):
        u = np.asarray(inv.exit[k]) - p
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        n = np.linalg.svd(u.T)[2][3:].T  # null space of the 3 x 4 structure matrix
        gap = n.T @ (np.asarray(compensated.tension[k]) - np.asarray(inv.tension[k]))
        assert np.all(np.abs(gap) < 1e-6 * np.max(np.asarray(inv.tension[k])))


def test_stiff_weightless_cables_need_the_rigid_lengths(robot):
    """The limit with no elasticity and no sag: the compensated lengths are the rigid inverse model's."""
    stiff = dataclasses.replace(robot, E=robot.E * 1e9, linear_mass=robot.linear_mass * 0 + 1e-12)
    p = np.array([28.86, 0.0, 5.0])
    c = jax.jit(compensate)(stiff, p)
    assert int(c.status) == Status.CONVERGED
    np.testing.assert_allclose(c.lengths, c.rigid_lengths, rtol=0, atol=1e-7)


def test_lengths_derivative_wrt_modulus_matches_finite_differences(robot):
    """`d L_T / d E` through the implicit adjoint against central differences (3-cable robot)."""
    p = np.array([28.86, 0.0, 5.0])
    f = jax.jit(lambda E: compensate(robot, p, E).lengths)
    E0 = np.asarray(robot.E)
    J = np.asarray(jax.jacfwd(f)(E0))
    h = 1e-4 * E0
    fd = np.stack([(np.asarray(f(E0 + h * e)) - np.asarray(f(E0 - h * e))) / (2 * h[i])
                   for i, e in enumerate(np.eye(len(E0)))], axis=1)
    np.testing.assert_allclose(J, fd, rtol=1e-5, atol=1e-18)
    # stiffer cables stretch less: each cable's compensated length grows with its own modulus
    assert np.all(np.diag(J) > 0)


def test_cli_compensate_json(am15, capsys):
    """`cdpr-jax compensate`: the compensated lengths land on p_d (residual), and the worst case over the
    modulus box that remains with them equals the largest error over the box's vertices, recomputed here
    with the batched direct model; it is well below the uncompensated one."""
    import itertools
    import json

    from cdpr_jax.cli import main

    p = POSES[0]
    assert main(["-q", "compensate", "--robot", "am15", "--at", ",".join(map(str, p)), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["status"] == "converged" and rep["failed_checks"] == [] and rep["residual_mm"] < 1e-6
    assert len(rep["lengths_m"]) == len(rep["rigid_lengths_m"]) == 4
    E = np.asarray(am15.E)
    V = np.array(list(itertools.product(*[(0.7 * e, 1.3 * e) for e in E])))
    inv = inverse_batch(am15, np.repeat(p[None], len(V), 0))
    d = direct_batch(am15, np.repeat(np.asarray(rep["lengths_m"])[None], len(V), 0), V, inv)
    vertex_max_mm = 1e3 * np.max(np.linalg.norm(np.asarray(d.p) - p, axis=1))
    assert rep["dp_max_mm"] == pytest.approx(vertex_max_mm, rel=1e-6)
    assert rep["dp_max_mm"] < 0.5 * rep["uncompensated"]["dp_max_mm"] and rep["dp_n_mm"] < 1e-6


def test_matches_an_independent_scipy_compensation(am15, compensated):
    """The compensated lengths equal those of `benchmarks/compensation.py: compensate_np`, the same
    equations written independently in numpy (`benchmarks/scipy_statics.py`) and solved by scipy
    `root("hybr")` pose by pose."""
    import importlib.util
    import sys
    from pathlib import Path

    bench = Path(__file__).resolve().parents[1] / "benchmarks"
    sys.path.insert(0, str(bench))
    try:
        spec = importlib.util.spec_from_file_location("bench_compensation", bench / "compensation.py")
        ref = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(ref)
    finally:
        sys.path.remove(str(bench))
    par = ref.params_from_robot(am15)
    for k, p in enumerate(POSES):
        s = ref.compensate_np(par, p)
        assert s["success"], s
        np.testing.assert_allclose(np.asarray(compensated.lengths[k]), s["L_T"], rtol=0, atol=1e-9)
