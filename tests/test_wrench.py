"""Wrench feasibility, wrench closure and the wrench metrics of `statics.wrench` against independent
references.

Three presets, `engine.SMALL` (256) random poses each, inside the frame and beyond it (so that both verdicts
occur): am15 (point mass, 4 cables, universal pulleys), cogiro (suspended rigid body, 8 cables) and ipanema1
(fully constrained rigid body, 8 cables). The geometry is the inverse model's (`batch.inverse_batch`): the
straight cables' unit pulls `u_i = (D_i - b_i) / |D_i - b_i|` from the sheave exits `D_i` to the attachments
`b_i`, and `(W, f) = statics.equilibrium.structure_matrix`. A box of external wrenches (forces, and moments
for a rigid body) is checked at once over all poses (one vmapped call per shape) against:

- the verdict: `scipy.optimize.linprog` (HiGHS) per pose, every vertex's tensions in one block-diagonal
  feasibility LP (`W tau_v = f - w_v`, `lo <= tau_v <= hi`): no disagreement where the margin exceeds
  1e-6 of the available set's size;
- the margin: `scipy.spatial.ConvexHull` of the available set's `2^m` vertex images (Qhull's facets, in
  3-D and in 6-D), the least signed distance of a required wrench to its facet hyperplanes;
- wrench closure on ipanema1 against linprog (some `tau >= 1` with `W tau = 0`), its margin against numpy
  (the hyperplanes' normals from `numpy.linalg.svd`);
- a closed form: a point mass under 4 cables from the corners of a rectangle at one height, window
  `[0, large]`, gravity only: feasible iff it lies below the anchors and its horizontal projection inside
  the rectangle;
- the condition number against `numpy.linalg.cond`, the tension factor against numpy, and the verdicts'
  independence of the moment scale.
"""

from __future__ import annotations

import functools
import itertools

import jax
import numpy as np
import pytest
import scipy.sparse as sp
from scipy.optimize import linprog
from scipy.spatial import ConvexHull

import cdpr_jax as cj
from cdpr_jax.batch import inverse_batch
from cdpr_jax.engine import SMALL
from cdpr_jax.statics import wrench as wr
from cdpr_jax.statics.equilibrium import structure_matrix

SEED = 20
SURE = 1e-6  # verdicts compared where |margin| exceeds this fraction of the available set's size
BOXES = {  # pose boxes beyond the frames: (x, y, z) m, and (roll, pitch, yaw) degrees for a rigid body
    "am15": ([-9.0, -9.0, 1.0], [9.0, 9.0, 16.0]),
    "cogiro": ([-8.5, -6.5, 0.3, -20.0, -20.0, -20.0], [8.5, 6.5, 6.0, 20.0, 20.0, 20.0]),
    "ipanema1": ([-2.2, -1.7, -0.1, -5.0, -5.0, -5.0], [2.2, 1.7, 2.1, 5.0, 5.0, 5.0]),
}
LOADS = {  # half widths of the external wrench box (N, N m); rho (m) of the moment scale
    "am15": ([150.0, 150.0, 150.0], None),
    "cogiro": ([50.0, 50.0, 50.0, 20.0, 20.0, 20.0], 0.5),
    "ipanema1": ([30.0, 30.0, 30.0, 2.0, 2.0, 2.0], 0.1),
}

_margins = jax.jit(jax.vmap(wr.capacity_margin, in_axes=(0, 0, 0, 0, None, None)))
_box_margins = jax.jit(jax.vmap(
    lambda W, f, lo, hi, e, s: wr.capacity_margin(W, f, lo, hi, None, s, half_widths=e),
    in_axes=(0, 0, 0, 0, None, None)))
_closures = jax.jit(jax.vmap(wr.wrench_closure, in_axes=(0, None)))
_conditions = jax.jit(jax.vmap(wr.structure_condition, in_axes=(0, None)))


@functools.cache
def _case(name: str):
    """`(W, f, lo, hi, vertices, scale)` at `SMALL` random poses of the preset `name` (host arrays)."""
    robot = cj.load_robot(name).robot
    rng = np.random.default_rng(SEED)
    P = rng.uniform(*BOXES[name], size=(SMALL, len(BOXES[name][0])))
    inv = inverse_batch(robot, P)
    b, D = np.asarray(inv.attachment), np.asarray(inv.exit)
    u = (D - b) / np.linalg.norm(D - b, axis=2, keepdims=True)
    build = jax.vmap(functools.partial(structure_matrix, robot))
    W, f = build(u, np.asarray(inv.p), b, np.asarray(inv.rotation))
    W, f = np.asarray(W), np.asarray(f)
    assert np.all(np.isfinite(W)), name
    m = robot.n_cables
    lo = np.broadcast_to(np.asarray(robot.tension_min, dtype=float), (SMALL, m)).copy()
    hi = np.broadcast_to(np.asarray(robot.tension_max, dtype=float), (SMALL, m)).copy()
    half, rho = LOADS[name]
    return W, f, lo, hi, wr.wrench_box_vertices(half), wr.wrench_scale(W.shape[1], rho)


def _size(W, lo, hi, scale):
    """The available set's size `sum_i max(|lo_i|, |hi_i|) |S w_i|` (n,) per pose."""
    return np.sum(np.maximum(np.abs(lo), np.abs(hi)) * np.linalg.norm(scale[:, None] * W, axis=1), axis=1)


def _lp_feasible(W, f, lo, hi, vertices) -> bool:
    """Every vertex's `W tau_v = f - w_v` with `lo <= tau_v <= hi`, one block-diagonal LP (HiGHS)."""
    v, m = len(vertices), W.shape[1]
    A = sp.block_diag([W] * v, format="csr")
    b = (f[None, :] - vertices).ravel()
    bounds = list(zip(np.tile(lo, v), np.tile(hi, v), strict=True))
    res = linprog(np.zeros(v * m), A_eq=A, b_eq=b, bounds=bounds, method="highs")
    assert res.status in (0, 2), res.message
    return res.status == 0


def _hull_margin(W, f, lo, hi, vertices, scale) -> float:
    """The least signed distance of the scaled required wrenches to the facets of the convex hull of the
    available set's `2^m` vertex images (Qhull)."""
    m = W.shape[1]
    corners = np.array(list(itertools.product((0.0, 1.0), repeat=m)))
    hull = ConvexHull((lo + corners * (hi - lo)) @ (scale[:, None] * W).T)
    x = scale * (f[None, :] - vertices)  # (v, n)
    return float(np.min(-(x @ hull.equations[:, :-1].T + hull.equations[:, -1])))


@pytest.mark.parametrize("name", list(BOXES))
def test_capacity_margin_against_linprog_and_qhull(name):
    W, f, lo, hi, V, scale = _case(name)
    out = _margins(W, f, lo, hi, V, scale)
    margin, feasible = np.asarray(out.margin), np.asarray(out.feasible)
    assert np.all(np.asarray(out.full_rank))
    rel = margin / _size(W, lo, hi, scale)
    sure = np.abs(rel) > SURE
    assert 0.1 < np.mean(feasible) < 0.9, (name, np.mean(feasible))  # both verdicts occur
    assert np.array_equal(feasible, margin >= 0) or np.all(np.abs(rel[feasible != (margin >= 0)]) < SURE)
    # the box by its half widths: the same margins, the worst wrench one of its vertices
    half = np.asarray(LOADS[name][0])
    box = _box_margins(W, f, lo, hi, half, scale)
    atol = 1e-12 * np.max(_size(W, lo, hi, scale))
    np.testing.assert_allclose(np.asarray(box.margin), margin, rtol=0, atol=atol)
    assert np.array_equal(np.asarray(box.feasible), feasible)
    assert np.allclose(np.abs(np.asarray(box.worst)), half)
    assert np.allclose(np.abs(np.asarray(out.worst)), half)
    ref = np.array([_lp_feasible(W[i], f[i], lo[i], hi[i], V) for i in range(SMALL)])
    bad = np.nonzero(sure & (ref != feasible))[0]
    assert bad.size == 0, (name, bad, rel[bad])
    # margins against Qhull (a hull of 256 points in 6-D takes ~0.2 s: a sample of poses)
    pick = range(SMALL) if W.shape[1] == 3 else np.random.default_rng(1).choice(SMALL, 12, replace=False)
    for i in pick:
        want = _hull_margin(W[i], f[i], lo[i], hi[i], V, scale)
        tol = 1e-9 * _size(W[i:i + 1], lo[i], hi[i], scale)[0]
        assert abs(margin[i] - want) <= tol, (name, i, margin[i], want)


def test_moment_scale_changes_no_verdict():
    W, f, lo, hi, V, scale = _case("cogiro")
    a = _margins(W, f, lo, hi, V, scale)
    b = _margins(W, f, lo, hi, V, np.ones(6))
    sure = (np.abs(np.asarray(a.margin)) > SURE * _size(W, lo, hi, scale)) & (
        np.abs(np.asarray(b.margin)) > SURE * _size(W, lo, hi, np.ones(6)))
    assert np.array_equal(np.asarray(a.feasible)[sure], np.asarray(b.feasible)[sure])
    assert not np.allclose(np.asarray(a.margin), np.asarray(b.margin))  # the margins do change


def _numpy_closure_margin(W, scale):
    U = scale[:, None] * W
    U = U / np.linalg.norm(U, axis=0)
    n, m = U.shape
    best = np.inf
    for sub in itertools.combinations(range(m), n - 1):
        _, s, vt = np.linalg.svd(U[:, sub].T)  # (n - 1, n): its null vector is the hyperplane's normal
        if s[-1] < 1e-9:
            continue
        a = vt[-1] @ U
        best = min(best, min(a.max(), -a.min()))
    return best


def test_wrench_closure_against_linprog():
    W, _, _, _, _, scale = _case("ipanema1")
    out = _closures(W, scale)
    closed, margin = np.asarray(out.closed), np.asarray(out.margin)
    assert np.all(np.asarray(out.full_rank)) and 0.1 < np.mean(closed) < 0.95, np.mean(closed)
    m = W.shape[2]
    for i in range(SMALL):
        res = linprog(np.zeros(m), A_eq=W[i], b_eq=np.zeros(6), bounds=[(1.0, None)] * m, method="highs")
        assert res.status in (0, 2)
        if margin[i] > 1e-6 or not closed[i]:
            assert closed[i] == (res.status == 0), (i, margin[i])
    for i in np.random.default_rng(2).choice(SMALL, 16, replace=False):
        want = max(_numpy_closure_margin(W[i], scale), 0.0)
        assert abs(margin[i] - want) < 1e-12, (i, margin[i], want)
    same = _closures(W, np.ones(6))  # the verdict does not depend on the scale
    assert np.array_equal(np.asarray(same.closed), closed)


def test_point_mass_under_a_rectangle_closed_form():
    """Anchors at the corners of a 6 x 4 m rectangle at 10 m, window [0, 1e6] N, weight 1000 N: gravity
    alone is balanced iff the point is below the anchors and above the rectangle's inside; with an external
    force of 2000 N up on the platform, iff it is above the anchors, over the rectangle's inside."""
    a, b, H = 3.0, 2.0, 10.0
    anchors = np.array([[a, b, H], [-a, b, H], [-a, -b, H], [a, -b, H]])
    rng = np.random.default_rng(5)
    p = rng.uniform([-1.5 * a, -1.5 * b, 0.0], [1.5 * a, 1.5 * b, 1.5 * H], size=(SMALL, 3))
    d = anchors[None] - p[:, None]
    W = np.swapaxes(d / np.linalg.norm(d, axis=2, keepdims=True), 1, 2)
    f = np.broadcast_to([0.0, 0.0, 1000.0], (SMALL, 3))
    lo, hi = np.zeros((SMALL, 4)), np.full((SMALL, 4), 1e6)
    zero = np.zeros((8, 3))  # no external wrench (the shape of am15's box: the same program)
    out = _margins(W, f, lo, hi, zero, np.ones(3))
    want = (np.abs(p[:, 0]) < a) & (np.abs(p[:, 1]) < b) & (p[:, 2] < H)
    clear = np.all(np.abs(np.abs(p) - [a, b, H]) > 1e-2, axis=1)
    assert 0.2 < np.mean(want[clear]) < 0.8
    assert np.array_equal(np.asarray(out.feasible)[clear], want[clear])
    # the sign convention: an external force ON the platform, W tau + w_ext - weight = 0
    down = _margins(W, f, lo, hi, wr.wrench_list(np.tile([0.0, 0.0, -500.0], (8, 1)), 3), np.ones(3))
    assert np.array_equal(np.asarray(down.feasible)[clear], want[clear])
    up = _margins(W, f, lo, hi, wr.wrench_list(np.tile([0.0, 0.0, 2000.0], (8, 1)), 3), np.ones(3))
    above = (np.abs(p[:, 0]) < a) & (np.abs(p[:, 1]) < b) & (p[:, 2] > H)  # the net load pulls up
    assert np.array_equal(np.asarray(up.feasible)[clear], above[clear]) and np.any(above[clear])


def test_rank_deficient_is_never_feasible():
    """Four cables in one vertical plane (rank 2): not full-dimensional, margin -inf, no closure."""
    W = np.array([[1.0, -1.0, 0.5, -0.5], [0.0, 0.0, 0.0, 0.0], [1.0, 1.0, 1.0, 1.0]])
    W = W / np.linalg.norm(W, axis=0)
    out = wr.capacity_margin(W, np.array([0.0, 0.0, 100.0]), np.zeros(4), np.full(4, 1e3))
    assert not bool(out.full_rank) and not bool(out.feasible) and float(out.margin) == -np.inf
    closure = wr.wrench_closure(W)
    assert not bool(closure.full_rank) and not bool(closure.closed) and float(closure.margin) == 0.0
    assert float(wr.structure_condition(W)) > 1e7


def test_condition_number_and_tension_factor():
    W, _, _, _, _, scale = _case("cogiro")
    got = np.asarray(_conditions(W, scale))
    want = np.linalg.cond(scale[None, :, None] * W)
    np.testing.assert_allclose(got, want, rtol=1e-9)
    tau = np.random.default_rng(4).uniform(10.0, 500.0, size=(5, 8))
    got = np.asarray(jax.vmap(wr.tension_factor)(tau))
    np.testing.assert_allclose(got, tau.min(1) / tau.max(1), rtol=1e-15)


def test_wrench_sets_and_bad_input():
    V = wr.wrench_box_vertices([1.0, 0.0, 2.0])
    assert V.shape == (4, 3) and len({tuple(r) for r in V}) == 4 and np.all(V[:, 1] == 0)
    assert np.array_equal(np.sort(np.abs(V), axis=0), np.broadcast_to([1.0, 0.0, 2.0], (4, 3)))
    assert wr.wrench_box_vertices(np.zeros(6)).shape == (1, 6)
    assert wr.wrench_list([1.0, 2.0, 3.0], 3).shape == (1, 3)
    for bad in ([[1.0, 2.0]], [[np.nan, 0.0, 0.0]], np.zeros((0, 3))):
        with pytest.raises(ValueError, match="wrenches"):
            wr.wrench_list(bad, 3)
    for bad in ([1.0, -1.0], [np.inf], [[1.0]]):
        with pytest.raises(ValueError, match="half_widths"):
            wr.wrench_box_vertices(bad)
    with pytest.raises(ValueError, match="rho"):
        wr.wrench_scale(6, -1.0)
    with pytest.raises(ValueError, match="rho"):
        wr.wrench_scale(3, 1.0)
    W = np.eye(3, 4)
    with pytest.raises(ValueError, match="wrenches"):
        wr.capacity_margin(W, np.zeros(3), 0.0, 1.0, np.zeros((2, 6)))
    with pytest.raises(ValueError, match="f:"):
        wr.capacity_margin(W, np.zeros(6), 0.0, 1.0)
    with pytest.raises(ValueError, match="structure matrix"):
        wr.wrench_closure(np.eye(4, 3))
    with pytest.raises(ValueError, match="scale"):
        wr.structure_condition(W, np.ones(6))
