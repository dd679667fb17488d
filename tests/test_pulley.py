"""Universal-joint pulley geometry (`cdpr_jax.model.pulley`) against independent constructions.

References (numpy only): tangent points as the intersection of the sheave with the Thales circle on `HQ`,
polar angles of the contact points taken modulo 2 pi, the moment about `A_i` summed force by force, its
derivative by central differences, explicit signed angles between horizontal directions.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cdpr_jax
from cdpr_jax.model import pulley as pl

tangent_exit = jax.jit(jax.vmap(lambda H, r, Q: pl.tangent_from(H, r, Q, True)))
tangent_entry = jax.jit(jax.vmap(lambda H, r, Q: pl.tangent_from(H, r, Q, False)))
wrap_v = jax.jit(jax.vmap(pl.wrap_angle))
angles_v = jax.jit(jax.vmap(pl.tangency_angles))
contact_v = jax.jit(jax.vmap(pl.contact_point))
elevation_v = jax.jit(jax.vmap(pl.lever_elevation))
moment_v = jax.jit(jax.vmap(pl.sheave_moment))
azimuth_v = jax.jit(jax.vmap(pl.azimuth))
plane_v = jax.jit(jax.vmap(pl.cable_plane, in_axes=(None, 0)))


def cross(a, b):
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def unit(angle):
    return np.stack([np.cos(angle), np.sin(angle)], -1)


def thales_tangent_points(H, r, Q):
    """Both tangent points from `Q`: the sheave `|X - H| = r` meets the circle `|X - Q| = sqrt(d^2 - r^2)`."""
    d = np.linalg.norm(Q - H, axis=-1)
    ell = np.sqrt(d * d - r * r)
    u = (Q - H) / d[:, None]
    n = np.stack([-u[:, 1], u[:, 0]], -1)
    a = (r * r - ell * ell + d * d) / (2 * d)  # along u from H
    h = np.sqrt(r * r - a * a)
    return H + a[:, None] * u + h[:, None] * n, H + a[:, None] * u - h[:, None] * n, ell


def random_sheaves(n, seed):
    rng = np.random.default_rng(seed)
    H = rng.uniform(-0.2, 0.2, (n, 2))
    r = rng.uniform(0.01, 0.1, n)
    ang = rng.uniform(-np.pi, np.pi, n)
    Q = H + (r * 10 ** rng.uniform(0.05, 2.5, n))[:, None] * unit(ang)
    return H, r, Q


# ------------------------------------------------------------------------------------------- tangency


@pytest.mark.parametrize("exit_side", [True, False])
def test_tangent_from_matches_thales_construction(exit_side):
    H, r, Q = random_sheaves(200, seed=1 if exit_side else 2)
    T1, T2, ell = thales_tangent_points(H, r, Q)

    # the cable runs C -> K -> (clockwise) -> D -> P: the sheave centre is on the right of the travel
    # direction t, cross(t, H - X) < 0, with t = (P - D) at the exit and t = (K - C) at the entry
    def right_of_travel(X):
        t = Q - X if exit_side else X - Q
        return cross(t, H - X) < 0

    want = np.where(right_of_travel(T1)[:, None], T1, T2)
    assert np.all(right_of_travel(T1) != right_of_travel(T2))
    X, length = (tangent_exit if exit_side else tangent_entry)(H, r, Q)
    X, length = np.asarray(X), np.asarray(length)
    np.testing.assert_allclose(X, want, rtol=0, atol=1e-12)
    np.testing.assert_allclose(length, ell, rtol=1e-12)
    np.testing.assert_allclose(length, np.linalg.norm(Q - X, axis=-1), rtol=1e-11)
    np.testing.assert_allclose(np.linalg.norm(X - H, axis=-1), r, rtol=1e-13)
    np.testing.assert_allclose(np.einsum("ij,ij->i", X - H, Q - X) / (r * ell), 0.0, atol=1e-11)


def test_tangent_from_a_hand_case():
    """Sheave of radius 1 at the origin, P at (0, -2): the exit tangent point is (sqrt(3)/2, -1/2)."""
    X, length = pl.tangent_from(jnp.zeros(2), 1.0, jnp.array([0.0, -2.0]), True)
    np.testing.assert_allclose(X, [math.sqrt(3) / 2, -0.5], atol=1e-15)
    np.testing.assert_allclose(length, math.sqrt(3), rtol=1e-15)
    X, _ = pl.tangent_from(jnp.zeros(2), 1.0, jnp.array([0.0, -2.0]), False)  # entry from C = (0, -2)
    np.testing.assert_allclose(X, [-math.sqrt(3) / 2, -0.5], atol=1e-15)


def test_contact_point_tangency():
    rng = np.random.default_rng(3)
    n = 100
    H = rng.uniform(-0.2, 0.2, (n, 2))
    r = rng.uniform(0.01, 0.1, n)
    t = unit(rng.uniform(-np.pi, np.pi, n))
    X = np.asarray(contact_v(H, t, r))
    np.testing.assert_allclose(np.linalg.norm(X - H, axis=-1), r, rtol=1e-14)
    np.testing.assert_allclose(np.einsum("ij,ij->i", X - H, t), 0.0, atol=1e-15)
    np.testing.assert_allclose(cross(t, H - X), -r, rtol=1e-13)  # the centre is on the right of t
    # the straight cable leaving X along t is the tangent from any of its points (Thales construction)
    Q = X + rng.uniform(0.5, 20.0, n)[:, None] * t
    np.testing.assert_allclose(np.asarray(tangent_exit(H, r, Q)[0]), X, atol=1e-12)
    Q = X - rng.uniform(0.5, 20.0, n)[:, None] * t
    np.testing.assert_allclose(np.asarray(tangent_entry(H, r, Q)[0]), X, atol=1e-12)


# ------------------------------------------------------------------------------------------ wrap angle


def test_wrap_angle_against_polar_angles():
    """`gamma - theta` is the clockwise angle from K to D about H, taken in (0, 2 pi)."""
    rng = np.random.default_rng(4)
    n = 300
    a_K = 0.5 * np.pi + rng.uniform(-1.2, 1.2, n)  # the dead cable comes up from the winch
    a_D = rng.uniform(-1.55, 0.3, n)  # the useful cable leaves towards the platform
    t_K, t_D = unit(a_K), unit(a_D)
    H = rng.uniform(-0.2, 0.2, (n, 2))
    r = rng.uniform(0.01, 0.1, n)
    K = H + r[:, None] * np.stack([-t_K[:, 1], t_K[:, 0]], -1)
    D = H + r[:, None] * np.stack([-t_D[:, 1], t_D[:, 0]], -1)
    a_KH = np.arctan2(K[:, 1] - H[:, 1], K[:, 0] - H[:, 0])
    a_DH = np.arctan2(D[:, 1] - H[:, 1], D[:, 0] - H[:, 0])
    want = np.mod(a_KH - a_DH, 2 * np.pi)
    np.testing.assert_allclose(np.mod(a_K - a_D, 2 * np.pi), want, atol=1e-12)  # turning of the tangent
    np.testing.assert_allclose(wrap_v(t_K, t_D), want, atol=1e-12)
    gamma, theta = (np.asarray(x) for x in angles_v(H, K, D))
    np.testing.assert_allclose(gamma - theta, want, atol=1e-12)
    np.testing.assert_allclose(theta, a_DH, atol=1e-15)
    # gamma is the polar angle of K - H up to 2 pi
    np.testing.assert_allclose(np.cos(gamma), np.cos(a_KH), atol=1e-14)
    np.testing.assert_allclose(np.sin(gamma), np.sin(a_KH), atol=1e-14)


@pytest.mark.parametrize(
    ("t_K", "t_D", "phi"),
    [
        ((0.0, 1.0), (1.0, 0.0), 0.5 * math.pi),
        ((0.0, 1.0), (0.0, -1.0), math.pi),
        ((0.0, 1.0), (math.sqrt(0.5), -math.sqrt(0.5)), 0.75 * math.pi),
        ((-1.0, 0.0), (0.0, -1.0), 1.5 * math.pi),
        ((0.0, 1.0), (0.0, 1.0), 0.0),
    ],
)
def test_wrap_angle_hand_cases(t_K, t_D, phi):
    assert float(pl.wrap_angle(jnp.array(t_K), jnp.array(t_D))) == pytest.approx(phi, abs=1e-15)


# ---------------------------------------------------------------------------------- moment balance, Eq. 6


def moment_np(beta, h, r, wp, cog, T, t_D, t_K):
    """Moment about A of the useful pull at D, the dead pull at K and the pulley weight at G (Eq. 6)."""
    x = unit(beta)
    z = np.stack([-x[..., 1], x[..., 0]], -1)
    H = h[..., None] * x
    D = H + r[..., None] * np.stack([-t_D[..., 1], t_D[..., 0]], -1)
    K = H + r[..., None] * np.stack([-t_K[..., 1], t_K[..., 0]], -1)
    G = H + cog[..., :1] * x + cog[..., 2:] * z
    W = np.stack([np.zeros_like(wp), -wp], -1)
    return cross(D, T[..., None] * t_D) + cross(K, -T[..., None] * t_K) + cross(G, W)


def random_loads(n, seed):
    rng = np.random.default_rng(seed)
    h = rng.uniform(0.05, 0.2, n)
    r = rng.uniform(0.02, 0.08, n)
    wp = rng.uniform(0.0, 20.0, n)
    cog = np.stack([rng.uniform(-0.05, 0.05, n), np.zeros(n), rng.uniform(-0.05, 0.05, n)], -1)
    T = 10 ** rng.uniform(0.0, 4.0, n)
    t_K = unit(0.5 * np.pi + rng.uniform(-0.5, 0.5, n))
    t_D = unit(rng.uniform(-1.5, 0.5, n))
    return h, r, wp, cog, T, t_D, t_K


def test_lever_elevation_solves_the_moment_balance():
    h, r, wp, cog, T, t_D, t_K = random_loads(300, seed=5)
    f_c = T[:, None] * (t_D - t_K)  # useful pull along +t_D, dead pull along -t_K
    beta = np.asarray(elevation_v(f_c, h, wp, cog))
    scale = T * h + wp * (h + np.abs(cog).sum(-1))
    M = moment_np(beta, h, r, wp, cog, T, t_D, t_K)
    np.testing.assert_allclose(M / scale, 0.0, atol=1e-13)
    # the stable root: the moment restores a perturbed arm (dM/dbeta < 0, central differences)
    eps = 1e-6
    dM = moment_np(beta + eps, h, r, wp, cog, T, t_D, t_K) - moment_np(beta - eps, h, r, wp, cog, T, t_D, t_K)
    assert np.all(dM / (2 * eps) < 0)
    # the library's moment agrees with the force-by-force sum
    x = unit(beta)
    Hc = h[:, None] * x
    D = Hc + r[:, None] * np.stack([-t_D[:, 1], t_D[:, 0]], -1)
    K = Hc + r[:, None] * np.stack([-t_K[:, 1], t_K[:, 0]], -1)
    for b in (beta, beta + 0.3):
        Mb = moment_np(b, h, r, wp, cog, T, t_D, t_K)
        Hb = h[:, None] * unit(b)
        Db, Kb = D - Hc + Hb, K - Hc + Hb
        got = np.asarray(moment_v(Db, T[:, None] * t_D, Kb, -T[:, None] * t_K, b, h, wp, cog))
        np.testing.assert_allclose(got / scale, Mb / scale, atol=1e-13)


def test_lever_elevation_limits():
    """Weightless pulley: the arm points along the resultant; no cable load: the arm hangs below its cog."""
    f = jnp.array([3.0, -4.0])
    assert float(pl.lever_elevation(f, 0.1, 0.0, jnp.array([0.02, 0.0, 0.01]))) == pytest.approx(
        math.atan2(-4.0, 3.0), abs=1e-15
    )
    cog = np.array([-0.03, 0.0, 0.02])
    beta = float(pl.lever_elevation(jnp.zeros(2), 0.1, 5.0, jnp.asarray(cog)))
    G = np.asarray(pl.centre_of_gravity(beta, 0.1, jnp.asarray(cog)))
    assert G[0] == pytest.approx(0.0, abs=1e-15) and G[1] < 0  # G straight below A


def test_lever_and_centre_of_gravity():
    beta, h, cog = 0.7, 0.104, np.array([-0.0334, 0.0, 0.012])
    H, x, z = (np.asarray(v) for v in pl.lever(beta, h))
    np.testing.assert_allclose(H, h * np.array([math.cos(beta), math.sin(beta)]), rtol=1e-15)
    assert np.linalg.norm(x) == pytest.approx(1.0) and cross(x, z) == pytest.approx(1.0)
    assert x @ z == pytest.approx(0.0, abs=1e-16)
    G = np.asarray(pl.centre_of_gravity(beta, h, jnp.asarray(cog)))
    # rotate the pulley-frame offset (c_x, c_z) by beta
    off = np.array(
        [cog[0] * math.cos(beta) - cog[2] * math.sin(beta), cog[0] * math.sin(beta) + cog[2] * math.cos(beta)]
    )
    np.testing.assert_allclose(G, H + off, rtol=1e-14)


# ------------------------------------------------------------------------------- cable plane and azimuth


def test_cable_plane_and_to_base():
    rng = np.random.default_rng(6)
    A = np.array([7.5, -7.5, 15.0])
    p = rng.uniform([-7, -7, 0], [7, 7, 14], (50, 3))
    P2, e = (np.asarray(v) for v in plane_v(A, p))
    np.testing.assert_allclose(P2[:, 0], np.hypot(p[:, 0] - A[0], p[:, 1] - A[1]), rtol=1e-14)
    np.testing.assert_allclose(P2[:, 1], p[:, 2] - A[2], rtol=1e-14)
    back = np.asarray(jax.vmap(pl.to_base)(P2, e))
    np.testing.assert_allclose(A + back, p, atol=1e-13)


def test_zero_directions_and_azimuth():
    robot = cdpr_jax.load_robot("am15").robot
    zero = np.asarray(pl.zero_directions(robot))
    np.testing.assert_allclose(zero, -np.asarray(robot.exits)[:, :2] / (7.5 * math.sqrt(2)), rtol=1e-15)
    rng = np.random.default_rng(7)
    z = unit(rng.uniform(-np.pi, np.pi, 100))
    a = rng.uniform(-3.1, 3.1, 100)
    e = np.concatenate([unit(np.arctan2(z[:, 1], z[:, 0]) + a), np.zeros((100, 1))], -1)
    np.testing.assert_allclose(azimuth_v(z, e), a, atol=1e-13)
    # explicit signed angle from complex division
    want = np.angle((e[:, 0] + 1j * e[:, 1]) / (z[:, 0] + 1j * z[:, 1]))
    np.testing.assert_allclose(azimuth_v(z, e), want, atol=1e-13)
