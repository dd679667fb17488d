"""Cable interference (`cdpr_jax.statics.interference`), each piece against an independent computation:

- segment-segment distances against `scipy.optimize.minimize` over `[0, 1]^2` (random, parallel, collinear,
  crossing, degenerate segments); polyline distances and signed segment-box distances against brute force
  on dense points (`scipy.spatial.distance.cdist`, a numpy point-box distance);
- catenary shapes: the first point is the attachment, the last the exit `D_i = A_i` of cogiro's point
  pulleys at the converged direct equilibrium; a stiff, light cable's shape is its chord; the nominal
  cable's largest departure from the chord is the parabola's `w l^2 cos(alpha) / (8 T)`;
- a constructed crossing (two coplanar cables that cross: margin = minus the sum of the radii) and a clearly
  free cogiro pose (margins equal to a brute-force computation on dense points);
- shared ends: two straight cables from one point at the angle `theta_min +- 0.2 degree` (free, not free),
  ipanema1's shared attachments and the point mass am15 against dense points with the same arc excluded;
- sag against chords on 256 cogiro poses: the margins differ (by up to ~cm here) within the Lipschitz bound
  of the cables' departures from their chords.

Programs: one `shape_interference` for 8 cables (cogiro, ipanema1 and the custom robot share it: the robot
is an argument), one for am15, the catenary shapes, and the batch engine's inverse / direct programs.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.spatial.distance import cdist

import cdpr_jax as cj
from cdpr_jax.batch import direct_batch, inverse_batch
from cdpr_jax.statics import interference as itf

SETTINGS = itf.DEFAULT


# ----------------------------------------------------------------------------------------------------------
# Distances against scipy and brute force


def _segment_cases(n=60):
    rng = np.random.default_rng(1)
    p0, p1, q0, q1 = (rng.normal(size=(n, 3)) for _ in range(4))
    cases = [p0, p1, q0, q1]
    # parallel, offset and overlapping; collinear; crossing (q through a point of p); degenerate
    d = rng.normal(size=(10, 3))
    a = rng.normal(size=(10, 3))
    off = rng.normal(size=(10, 3)) * 0.3
    par = [a, a + d, a + off + 0.4 * d, a + off + 1.7 * d]
    col = [a, a + d, a + 0.5 * d, a + 2.0 * d]
    x = a + rng.random((10, 1)) * d
    e = rng.normal(size=(10, 3))
    cr = [a, a + d, x - 0.3 * e, x + 0.6 * e]
    deg = [a, a, a + off, a + off + d]
    return [np.concatenate(z) for z in zip(cases, par, col, cr, deg, strict=True)], 10


def _scipy_segment(p0, p1, q0, q1):
    def f(st):
        r = p0 + st[0] * (p1 - p0) - q0 - st[1] * (q1 - q0)
        return r @ r

    # a convex quadratic over the square: one start finds its minimum
    best = minimize(f, np.array([0.5, 0.5]), bounds=[(0, 1), (0, 1)], method="L-BFGS-B",
                    options={"ftol": 1e-15, "gtol": 1e-12}).fun
    return math.sqrt(max(best, 0.0))


def test_segment_distance_matches_scipy_minimize():
    (p0, p1, q0, q1), k = _segment_cases()
    ours = np.asarray(jax.jit(itf.segment_distance)(p0, p1, q0, q1))
    ref = np.array([_scipy_segment(*z) for z in zip(p0, p1, q0, q1, strict=True)])
    assert np.max(np.abs(ours - ref)) < 1e-6
    assert np.all(ours <= ref + 1e-9)  # exact: never above a numerical minimum
    crossing = slice(len(ours) - 2 * k, len(ours) - k)
    assert np.max(ours[crossing]) < 1e-12  # intersecting segments: 0


def _dense(X, n=400):
    t = np.linspace(0.0, 1.0, n)[None, :, None]
    return (X[:-1, None] + t * (X[1:] - X[:-1])[:, None]).reshape(-1, 3)


def test_polyline_distance_matches_dense_points():
    rng = np.random.default_rng(2)
    X = np.cumsum(rng.normal(size=(20, 6, 3)), axis=1)
    Y = np.cumsum(rng.normal(size=(20, 6, 3)), axis=1) + rng.normal(size=(20, 1, 3))
    ours = np.asarray(jax.jit(jax.vmap(itf.polyline_distance))(X, Y))
    for x, y, d in zip(X, Y, ours, strict=True):
        brute = cdist(_dense(x), _dense(y)).min()
        h = max(np.max(np.linalg.norm(np.diff(x, axis=0), axis=1)),
                np.max(np.linalg.norm(np.diff(y, axis=0), axis=1))) / 399
        assert d <= brute + 1e-12 and brute - d <= h


def _sdf_box(x, c, h):
    q = np.abs(x - c) - h
    return np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(axis=-1), 0)


def test_segment_box_distance_matches_dense_points():
    rng = np.random.default_rng(3)
    c, h = np.array([0.1, -0.2, 0.3]), np.array([0.5, 0.3, 0.05])
    a = c + rng.normal(size=(40, 3)) * [1.0, 0.8, 0.4]
    b = c + rng.normal(size=(40, 3)) * [1.0, 0.8, 0.4]
    # over a face, parallel to it and longer than the box; through the box; inside; touching an edge
    a[0], b[0] = c + [-2, 0.1, 0.2], c + [2, 0.1, 0.2]
    a[1], b[1] = c + [-2, -1, 0], c + [2, 1, 0.01]
    a[2], b[2] = c + [-0.1, 0, 0.01], c + [0.2, 0.1, -0.02]
    a[3], b[3] = c + [0.5, -1, 0.05], c + [0.5, 1, 0.05]
    ours = np.asarray(jax.jit(jax.vmap(itf.segment_box_distance, in_axes=(0, 0, None, None)))(a, b, c, h))
    n = 20001
    t = np.linspace(0, 1, n)[:, None]
    for ai, bi, d in zip(a, b, ours, strict=True):
        brute = _sdf_box(ai + t * (bi - ai), c, h).min()
        assert d <= brute + 1e-12 and brute - d <= np.linalg.norm(bi - ai) / (n - 1)
    assert ours[2] < 0 and ours[1] < 0 and abs(ours[3]) < 1e-15 and abs(ours[0] - 0.15) < 1e-15


# ----------------------------------------------------------------------------------------------------------
# Shapes: cogiro's direct equilibria


POSES = 256  # engine.SMALL rows: one bucket


@pytest.fixture(scope="module")
def cogiro():
    return cj.load_robot("cogiro").robot


@pytest.fixture(scope="module")
def cogiro_poses():
    rng = np.random.default_rng(0)
    lo = np.array([-5.0, -3.5, 1.0, -15.0, -15.0, -30.0])
    hi = np.array([5.0, 3.5, 4.0, 15.0, 15.0, 30.0])
    return lo + (hi - lo) * rng.random((POSES, 6))


@pytest.fixture(scope="module")
def cogiro_geometry(cogiro, cogiro_poses):
    inv = inverse_batch(cogiro, cogiro_poses)
    return inv, direct_batch(cogiro, inv.lengths, None, inv)


_catenaries = jax.jit(jax.vmap(lambda robot, d: itf.catenary_shapes(robot, d, SETTINGS.samples),
                               in_axes=(None, 0)))
_shape_check = jax.jit(jax.vmap(lambda robot, s, p, R: itf.shape_interference(robot, s, p, R, SETTINGS),
                                in_axes=(None, 0, 0, 0)))


def _check(robot, shapes, p, R):
    return _shape_check(robot.for_programs(rigid_body=True), shapes, p, R)


def test_catenary_ends_are_the_attachment_and_the_exit(cogiro, cogiro_geometry):
    _, d = cogiro_geometry
    ok = np.asarray(d.converged)
    assert ok.mean() > 0.9
    sh = np.asarray(_catenaries(cogiro, d))[ok]
    np.testing.assert_array_equal(sh[:, :, 0], np.asarray(d.attachment)[ok])
    # point pulleys: the sheave exit is the frame point A_i itself
    assert np.max(np.abs(sh[:, :, -1] - np.asarray(cogiro.exits))) < 1e-9


def _chord_departure(sh):
    """Largest distance of each polyline's points from its chord (numpy)."""
    a, b = sh[..., :1, :], sh[..., -1:, :]
    u = (b - a) / np.linalg.norm(b - a, axis=-1, keepdims=True)
    r = sh - a
    return np.max(np.linalg.norm(r - np.sum(r * u, -1, keepdims=True) * u, axis=-1), axis=-1)


def test_stiff_light_cable_is_its_chord_and_sag_is_the_parabolas(cogiro, cogiro_geometry):
    inv, d = cogiro_geometry
    light = eqx.tree_at(lambda r: (r.linear_mass, r.E), cogiro, (cogiro.linear_mass * 1e-9, cogiro.E * 1e3))
    rows = slice(0, 32)
    inv32 = jax.tree_util.tree_map(lambda x: np.concatenate([x[rows]] * 8), inv)
    dl = direct_batch(light, inv32.lengths, None, inv32)
    ok = np.asarray(dl.converged)
    assert ok.all()
    sh_light = np.asarray(_catenaries(light, dl))
    assert np.max(_chord_departure(sh_light)) < 1e-9
    # nominal cable: the largest sag off the chord is the parabola's w l^2 cos(alpha) / (8 T) (a few %)
    ok = np.asarray(d.converged)
    sh = np.asarray(_catenaries(cogiro, d))[ok]
    chord = sh[:, :, -1] - sh[:, :, 0]
    ell = np.linalg.norm(chord, axis=-1)
    cos_a = np.hypot(chord[..., 0], chord[..., 1]) / ell
    T = 0.5 * (np.asarray(d.tension) + np.asarray(d.tension_platform))[ok]
    w = float(cogiro.linear_mass[0] * cogiro.g)
    parabola = w * ell**2 * cos_a / (8 * T)
    dep = _chord_departure(sh)
    assert np.max(dep) > 5e-3  # centimetres on a 15 m frame
    big = parabola > 1e-3
    assert np.max(np.abs(dep[big] / parabola[big] - 1)) < 0.05


# ----------------------------------------------------------------------------------------------------------
# Verdicts


def _pose_rows(n, p, R):
    return np.broadcast_to(p, (n, 3)).copy(), np.broadcast_to(R, (n, 3, 3)).copy()


def test_constructed_crossing_and_clearly_free_pose(cogiro):
    """Cables 0 and 1 of a custom robot (cogiro's structure) lie in the plane y = 0 and cross above the
    platform: the margin is minus the sum of the radii. cogiro at the centre: free, by the margin of a
    brute-force computation on dense points."""
    exits = np.asarray(cogiro.exits).copy()
    B = np.asarray(cogiro.attachments).copy()
    exits[0], exits[1] = (-7.0, 0.0, 5.0), (7.0, 0.0, 5.0)
    B[0], B[1] = (0.5, 0.0, 1.0), (-0.5, 0.0, 1.0)
    custom = eqx.tree_at(lambda r: (r.exits, r.attachments), cogiro, (exits, B))
    pose = np.array([[0.0, 0.0, 1.5, 0.0, 0.0, 0.0], [0.3, -0.2, 2.0, 0.0, 0.0, 0.0]])
    rows = np.concatenate([pose] * 128)
    robots = (custom, cogiro)
    invs = [inverse_batch(r, rows) for r in robots]
    outs = [_check(r, itf.straight_shapes(g.exit, g.attachment, SETTINGS.samples), g.p, g.rotation)
            for r, g in zip(robots, invs, strict=True)]
    diam = np.asarray(itf.cable_diameters(cogiro))
    crossing, free = outs
    assert np.allclose(np.asarray(crossing.cable_margin[:2]), -diam[0], atol=1e-12)
    assert np.asarray(crossing.closest_pair[:2]).tolist() == [[0, 1], [0, 1]]
    assert not np.any(np.asarray(crossing.free))
    # brute force at the free poses: dense chords, every pair; the platform box with the own-end arc cut
    g = invs[1]
    Bp = np.asarray(cogiro.attachments)
    c, h = 0.5 * (Bp.min(0) + Bp.max(0)), np.maximum(0.5 * (Bp.max(0) - Bp.min(0)), 0.005)
    rho = diam / 2 / math.sin(SETTINGS.shared_angle)
    for k in range(2):
        assert bool(free.free[k]) and float(free.cable_margin[k]) > 0.1
        a, b = g.attachment[k], g.exit[k]
        best = min(_brute_segment(a[i], b[i], a[j], b[j]) - diam[i] / 2 - diam[j] / 2
                   for i in range(8) for j in range(i))
        assert abs(best - float(free.cable_margin[k])) < 1e-6
        u = (b - a) / np.linalg.norm(b - a, axis=-1, keepdims=True)
        t = np.linspace(0.0, 1.0, 200001)[None, :, None]
        X = (a + rho[:, None] * u)[:, None] + t * (b - a - rho[:, None] * u)[:, None]  # arc >= rho
        sdf = _sdf_box((X - g.p[k]) @ g.rotation[k], c, h).min(axis=1) - diam / 2
        assert 0 <= sdf.min() - float(free.platform_margin[k]) < 1e-4


def test_shared_end_is_free_above_the_smallest_angle(cogiro):
    """Cables 0 and 4 leave one point at the angle theta: their distance beyond the excluded arc is
    `2 rho sin(theta / 2)`, free exactly when theta >= theta_min; the other cables are far away."""
    theta_min = SETTINGS.shared_angle
    thetas = theta_min + np.radians([-0.2, 0.2, 30.0, 120.0])
    n = len(thetas)
    rows = np.zeros((POSES, 8, SETTINGS.samples, 3))
    s = np.linspace(0.0, 3.0, SETTINGS.samples)
    for i in range(8):
        rows[:, i] = np.array([10.0 * i, 0.0, 0.0]) + s[:, None] * np.array([0.0, 0.0, 1.0])
    for k, th in enumerate(thetas):
        rows[k, 4] = s[:, None] * np.array([np.sin(th), 0.0, np.cos(th)])
    p, R = _pose_rows(POSES, np.array([0.0, 0.0, -100.0]), np.eye(3))
    out = _check(cogiro, rows, p, R)
    diam = float(itf.cable_diameters(cogiro)[0])
    rho = diam / (2 * math.sin(theta_min / 2))
    k04 = out.pairs.index((0, 4))
    dist = np.asarray(out.pair_distance[:n, k04])
    np.testing.assert_allclose(dist, 2 * rho * np.sin(thetas / 2), rtol=1e-12)
    assert np.asarray(out.free[:n]).tolist() == [False, True, True, True]
    assert np.asarray(out.closest_pair[0]).tolist() == [0, 4]


class InverseGeometry_like(eqx.Module):
    exit: np.ndarray
    attachment: np.ndarray


def _brute_segment(a0, a1, b0, b1, n=1001):
    """Least distance of two segments on a grid of `n` x `n` points, refined on a second grid around the
    best pair (error ~ 1e-5 of the lengths)."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    D = cdist(a0 + t * (a1 - a0), b0 + t * (b1 - b0))
    i, j = np.unravel_index(np.argmin(D), D.shape)
    w = np.linspace(-2.0 / n, 2.0 / n, n)[:, None]
    ta, tb = np.clip(t[i] + w, 0, 1), np.clip(t[j] + w, 0, 1)
    return cdist(a0 + ta * (a1 - a0), b0 + tb * (b1 - b0)).min()


def _brute_pairs(a, b, diam, rho, tol=1e-6):
    """Pair margins of the chords `a_i b_i` (attachment first), each cut to the arcs at least `rho[i, j]`
    from an end it shares with the other cable of the pair (brute force)."""
    m = len(a)
    ell = np.linalg.norm(b - a, axis=-1)
    u = (b - a) / ell[:, None]
    out = {}
    for i in range(m):
        for j in range(i + 1, m):
            cut0 = rho[i, j] if np.linalg.norm(a[i] - a[j]) <= tol else 0.0
            cut1 = rho[i, j] if np.linalg.norm(b[i] - b[j]) <= tol else 0.0
            ends = [(a[k] + cut0 * u[k], b[k] - cut1 * u[k]) for k in (i, j)]
            out[i, j] = _brute_segment(*ends[0], *ends[1]) - (diam[i] + diam[j]) / 2
    return out


@pytest.mark.parametrize("name", ["ipanema1", "am15"])
def test_shared_ends_against_dense_points(name):
    """ipanema1 (cables i and i + 4 share a platform point) and the point mass am15 (every cable at P):
    per-pair margins against dense chords with the same arc cut at the common point."""
    robot = cj.load_robot(name).robot
    rng = np.random.default_rng(4)
    if robot.rigid_body:
        lo, hi = np.array([-0.8, -0.6, 0.8, -8, -8, -8.0]), np.array([0.8, 0.6, 1.2, 8, 8, 8.0])
    else:
        lo, hi = np.array([-5.0, -5.0, 4.0]), np.array([5.0, 5.0, 12.0])
    poses = lo + (hi - lo) * rng.random((POSES, len(lo)))
    if robot.rigid_body:
        g = inverse_batch(robot, poses)
    else:  # the chords from the pulley axes A_i to P (the sheave left out: no inverse solve to compile)
        g = InverseGeometry_like(exit=np.broadcast_to(np.asarray(robot.exits), (POSES, 4, 3)),
                                 attachment=np.repeat(poses[:, None], 4, axis=1))
    shapes = itf.straight_shapes(g.exit, g.attachment, SETTINGS.samples)
    if robot.rigid_body:
        out = _check(robot, np.asarray(shapes), g.p, g.rotation)
    else:
        out = jax.jit(jax.vmap(lambda r, s: itf.shape_interference(r, s, settings=SETTINGS),
                               in_axes=(None, 0)))(robot.for_programs(), shapes)
        assert np.all(np.isinf(np.asarray(out.platform_margin)))
    diam = np.asarray(itf.cable_diameters(robot))
    rho = (diam[:, None] + diam[None, :]) / 2 / (2 * math.sin(SETTINGS.shared_angle / 2))
    for k in range(3):
        ref = _brute_pairs(g.attachment[k], g.exit[k], diam, rho)
        ours = dict(zip(out.pairs, np.asarray(out.pair_margin[k]), strict=True))
        for key, val in ref.items():
            assert abs(ours[key] - val) < 1e-6, (k, key, ours[key], val)
        assert abs(float(out.cable_margin[k]) - min(ref.values())) < 1e-6


def test_sag_changes_the_margins_within_the_cables_departures(cogiro, cogiro_geometry):
    """At cogiro's direct equilibria, the sagging cables against their chords between the same ends: the
    per-pair distances change by at most the two cables' departures from their chords (Lipschitz), and
    the sag moves the margins by centimetres (and flips some verdicts, printed)."""
    _, d = cogiro_geometry
    ok = np.asarray(d.converged)
    sh = np.asarray(_catenaries(cogiro, d))
    chords = np.asarray(itf.straight_shapes(sh[:, :, -1], sh[:, :, 0], SETTINGS.samples))
    sag = _check(cogiro, sh, d.p, d.rotation)
    straight = _check(cogiro, chords, d.p, d.rotation)
    dep = _chord_departure(sh[ok])
    I, J = itf.cable_pairs(8).T
    delta = np.abs(np.asarray(sag.pair_distance)[ok] - np.asarray(straight.pair_distance)[ok])
    assert np.all(delta <= dep[:, I] + dep[:, J] + 1e-12)
    dm = np.asarray(sag.cable_margin - straight.cable_margin)[ok]
    dp = np.asarray(sag.platform_margin - straight.platform_margin)[ok]
    flips = int(np.sum(np.asarray(sag.free != straight.free)[ok]))
    print(f"cogiro, {ok.sum()} poses: cable margin sag - chord in [{dm.min():.4f}, {dm.max():.4f}] m, "
          f"platform margin in [{dp.min():.4f}, {dp.max():.4f}] m, verdict changed at {flips}")
    assert np.max(np.abs(dm)) > 5e-3


def test_interference_of_the_models_geometry(cogiro, cogiro_geometry):
    """`interference` on one pose's `InverseGeometry` (chords) and `DirectGeometry` (catenaries): the
    results of `shape_interference` on `straight_shapes` and `catenary_shapes`, traced once."""
    inv, d = cogiro_geometry
    k = int(np.argmax(np.asarray(d.converged)))
    row = lambda g: jax.tree_util.tree_map(lambda x: x[k], g)  # noqa: E731
    both = jax.jit(lambda r, gi, gd: (itf.interference(r, gi), itf.interference(r, gd)))
    out_i, out_d = both(cogiro.for_programs(rigid_body=True), row(inv), row(d))
    chords = itf.straight_shapes(inv.exit, inv.attachment, SETTINGS.samples)
    ref_i = _check(cogiro, chords, inv.p, inv.rotation)
    ref_d = _check(cogiro, _catenaries(cogiro, d), d.p, d.rotation)
    for out, ref in ((out_i, ref_i), (out_d, ref_d)):
        np.testing.assert_allclose(np.asarray(out.pair_distance), np.asarray(ref.pair_distance[k]),
                                   rtol=1e-12)
        np.testing.assert_allclose(np.asarray(out.platform_distance), np.asarray(ref.platform_distance[k]),
                                   rtol=1e-12)
        assert bool(out.free) == bool(ref.free[k])


def test_nan_geometry_is_not_free_and_bad_input_raises(cogiro):
    rows = np.full((POSES, 8, SETTINGS.samples, 3), np.nan)
    p, R = _pose_rows(POSES, np.zeros(3), np.eye(3))
    out = _check(cogiro, rows, p, R)
    assert not np.any(np.asarray(out.free)) and not np.any(np.asarray(out.valid))
    assert np.all(np.isnan(np.asarray(out.cable_margin)))
    assert np.all(np.isnan(np.asarray(out.platform_margin)))
    with pytest.raises(ValueError, match="samples"):
        itf.InterferenceSettings(samples=1)
    with pytest.raises(ValueError, match="both"):
        itf.InterferenceSettings(box_centre=(0, 0, 0))
    with pytest.raises(ValueError, match="shared_angle"):
        itf.InterferenceSettings(shared_angle=0.0)
    with pytest.raises(ValueError, match="shapes"):
        itf.shape_interference(cogiro, np.zeros((7, 4, 3)), np.zeros(3), np.eye(3))
    with pytest.raises(ValueError, match="pose"):
        itf.shape_interference(cogiro, np.zeros((8, 4, 3)))
    with pytest.raises(TypeError, match="geometry"):
        itf.interference(cogiro, object())
