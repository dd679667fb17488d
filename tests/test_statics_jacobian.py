"""The closed-form residual and block-arrow Jacobian of the direct model (`statics.block_jacobian`,
`cdpr_jax.statics.jacobian`, `catenary.span_jacobian`) against forward mode: `statics.block_jacobian_forward`
and the dense `jax.jacfwd` of `statics.residual`, at perturbed rigid starts of every segment kind (universal
and point pulleys; elastic, rigid (`dead_rigid` and `"rigid"`) and no dead length; taut and slack spans)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cdpr_jax import batch
from cdpr_jax.cable.catenary import span, span_jacobian
from cdpr_jax.statics import equilibrium as st

TOL = 1e-10  # per row, relative to the row's largest entry


def _dense_in_block_order(J, m):
    """Columns of the dense Jacobian in `y`'s layout (P, then unknown-major) to `BlockArrow.dense`'s (P, then
    cable by cable)."""
    return J[:, [0, 1, 2] + [3 + j * m + i for i in range(m) for j in range(7)]]


@jax.jit
def _closed_and_dense(robot, y, lengths):
    """The closed form (blocks assembled densely) and the dense forward-mode Jacobian of the residual."""
    r_b, r, J = st.block_jacobian(robot, y, lengths)
    dense = jax.jacfwd(lambda y: st.residual(robot, y, lengths))(y)
    return (r_b, r, J.dense()), (st.residual(robot, y, lengths), dense)


def _assert_rows_close(a, ref, tol=TOL):
    a, ref = np.asarray(a), np.asarray(ref)
    scale = np.max(np.abs(ref), axis=-1, keepdims=True)
    assert np.all(np.isfinite(a))
    err = np.abs(a - ref) / np.where(scale > 0, scale, 1.0)
    assert err.max() <= tol, (err.max(), np.unravel_index(err.argmax(), err.shape))


def _check(robot, y, lengths):
    """Closed form against the dense `jax.jacfwd` of `statics.residual` (one program per robot structure;
    `block_jacobian_forward` is compared in `test_batch`)."""
    m = robot.n_cables
    (r_b, r, J), (res, dense) = _closed_and_dense(robot, y, lengths)
    np.testing.assert_allclose(np.concatenate([r_b, np.asarray(r).reshape(-1)]), res, rtol=1e-12, atol=1e-13)
    _assert_rows_close(J, _dense_in_block_order(np.asarray(dense), m))
    return J


def _start(robot, inv, seed, scale=1e-3):
    """The rigid start of `robot` from the inverse model `inv`, perturbed relatively by ~`scale`."""
    y0 = np.asarray(st.initial_unknowns(robot, inv))
    rng = np.random.default_rng(seed)
    return jnp.asarray(y0 * (1 + scale * rng.standard_normal(y0.shape)) + 1e-2 * scale * rng.standard_normal(
        y0.shape))


@pytest.fixture(scope="module")
def am15_poses(am15):
    """The inverse model of am15 at 4 poses (host rows; the batched program other tests compile)."""
    p = np.array([[1.0, -2.0, 5.0], [-3.0, 2.5, 9.0], [4.0, 4.0, 2.0], [0.0, 0.0, 12.0]])
    return batch.inverse_batch(am15, p)


def _row(rows, k):
    return jax.tree_util.tree_map(lambda x: x[k], rows)


def test_span_jacobian_matches_forward_mode():
    # taut (same sign, both signs of V), slack (straddling), near vertical, w = 0, EA = inf, V_A = V_B = 0
    cases = np.array([
        (2000.0, -1500.0, 12.0, 7e5, 0.3), (200.0, -30.0, 12.0, 7e5, 0.3), (5.0, -2.0, 12.0, 7e5, 0.3),
        (0.5, -3.0, 15.0, 7e5, 0.3), (0.5, -2.25, 15.0, 7e5, 0.3), (1e-3, 1500.0, 12.0, 7e5, 0.3),
        (2000.0, 1500.0, 12.0, np.inf, 0.3),
        (2000.0, 1500.0, 12.0, 7e5, 0.0), (3.0, 1500.0, 12.0, np.inf, 0.0), (2000.0, 0.0, 12.0, 7e5, 0.0),
    ])

    def both(c):
        H, V, L, EA, w = c
        X, Z, dX, dZ = span_jacobian(H, V, L, EA, w)
        ref = jax.jacfwd(lambda a: jnp.stack(span(a[0], a[1], a[2], EA, w)))(c[:3])
        J = jnp.stack([jnp.stack(dX), jnp.stack(dZ)])
        return jnp.stack([X, Z]), J, jnp.stack(span(H, V, L, EA, w)), ref

    XZ, J, XZ_ref, J_ref = jax.jit(jax.vmap(both))(jnp.asarray(cases))
    np.testing.assert_allclose(XZ, XZ_ref, rtol=1e-15, atol=1e-300)
    scale = np.max(np.abs(np.asarray(J_ref)), axis=(1, 2), keepdims=True)
    assert np.max(np.abs(np.asarray(J) - np.asarray(J_ref)) / scale) <= 1e-14


@pytest.mark.parametrize("variant", ["elastic", "dead_rigid", "rigid", "none"])
def test_am15_dead_lengths(am15, am15_poses, variant):
    """Universal pulleys: the elastic dead segment, its rigid readings and no dead length."""
    robot = {
        "elastic": am15,
        "dead_rigid": dataclasses.replace(am15, dead_rigid=np.asarray(1.0)),
        "rigid": dataclasses.replace(am15, dead_length="rigid"),
        "none": dataclasses.replace(am15, dead_length="none"),
    }[variant]
    inv = _row(am15_poses, 0)
    lengths = inv.lengths - (inv.dead_length if variant == "none" else 0.0)
    _check(robot, _start(robot, inv, seed=1), lengths)


def test_slack_spans(am15, am15_poses):
    """A useful segment with its lowest point inside it (V_uD < 0 < V_uP) and a dead one (V_dC < 0 < V_dK)."""
    inv = _row(am15_poses, 1)
    y = np.array(_start(am15, inv, seed=2))
    m, F = am15.n_cables, float(am15.mass * am15.g)
    wL = float(am15.linear_mass[0] * am15.g) * 15.0
    # cable 0: H_u = 2 N, V_uD = -0.3 w L; cable 1: V_dC = -0.3 w L_d
    y[3 + 1 * m], y[3 + 2 * m], y[3 + 3 * m] = 2.0 / F, -0.3 * wL / F, 15.0
    y[3 + 5 * m + 1] = -0.3 * float(am15.linear_mass[1] * am15.g) * y[3 + 6 * m + 1] / F
    VuP = y[3 + 2 * m] * F + wL
    VdK = y[3 + 5 * m + 1] * F + float(am15.linear_mass[1] * am15.g) * y[3 + 6 * m + 1]
    assert y[3 + 2 * m] < 0 < VuP and y[3 + 5 * m + 1] < 0 < VdK
    _check(am15, jnp.asarray(y), inv.lengths)


def test_point_pulleys(robot):
    """Point pulleys: no dead length (the illustrative robot; its dead unknowns pinned to 0) and an elastic
    dead segment from winch exits away from the exits."""
    assert robot.pulley.kind == "point" and robot.dead_length == "none"
    inv = _row(batch.inverse_batch(robot, np.array([[28.86, 0.0, 5.0]])), 0)
    _check(robot, _start(robot, inv, seed=3), inv.lengths)
    winch = np.asarray(robot.exits) + np.array([3.0, 2.0, -40.0])
    elastic = dataclasses.replace(robot, dead_length="elastic", winch_exits=winch,
                                  linear_mass=np.full(3, 0.03))
    lengths = inv.lengths + np.linalg.norm(winch - np.asarray(robot.exits), axis=-1)
    J = _check(elastic, _start(elastic, inv, seed=4), lengths)
    assert np.all(np.abs(np.asarray(J)[3:, 3:]).sum(0) > 0)  # every unknown enters


def test_batch(am15, am15_poses):
    """Jitted and vmapped over poses: equal to the vmapped forward-mode blocks."""
    ys = jnp.stack([_start(am15, _row(am15_poses, k), seed=10 + k, scale=1e-2) for k in range(4)])
    lengths = jnp.asarray(am15_poses.lengths)

    def both(y, L):
        return st.block_jacobian(am15, y, L), st.block_jacobian_forward(am15, y, L)

    (r_b, r, J), (f_b, f, Jf) = jax.jit(jax.vmap(both))(ys, lengths)
    np.testing.assert_allclose(r_b, f_b, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(r, f, rtol=1e-12, atol=1e-13)
    for name in ("A", "B", "C"):
        a, ref = getattr(J, name), getattr(Jf, name)
        _assert_rows_close(a, ref)
    _assert_rows_close(J.D, Jf.D)
