"""Statics (`cdpr_jax.statics.equilibrium`): the inverse geometric model and the direct geometrico-catenary
model.

References, all independent of the code under test: the numpy/scipy re-implementation of the same model in
`benchmarks/scipy_statics.py` (`scipy.optimize.root`), geometric identities recomputed in numpy from the
returned points (tangency, polar angles, cable lengths), force and moment balances summed force by force,
scipy quadrature of the elastic cable equations for Irvine's spans, the rigid weightless limit, central
finite differences for the implicit derivatives, and `scipy.optimize.linprog` for the tension window.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.util
import math
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import quad
from scipy.optimize import linprog

import cdpr_jax
from cdpr_jax.core import status
from cdpr_jax.core.solvers import ONE, Dogleg, Newton, NewtonThenDogleg
from cdpr_jax.core.status import Status
from cdpr_jax.statics import equilibrium as st

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("scipy_statics", ROOT / "benchmarks" / "scipy_statics.py")
ref = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ref)

igm = jax.jit(st.inverse_geometry)
dgm = st.direct_geometry  # concrete inputs: each stage of the default `Retry` is its own jitted solve
igm_v = jax.jit(jax.vmap(st.inverse_geometry, in_axes=(None, 0)))
dgm_v = jax.jit(jax.vmap(functools.partial(st.direct_geometry, solver=ONE.fast), in_axes=(None, 0, 0, 0)))

EZ = np.array([0.0, 0.0, 1.0])
E_SPREAD = np.array([1.0, 0.9, 1.1, 0.95])  # per-cable moduli of the second pose of each variant


def f64(x):
    return jax.device_put(np.asarray(x, dtype=np.float64))


def ref_igm(par, p):
    """The reference IGM (its dead-segment direction is 0 / 0 for point pulleys without dead length)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return ref.inverse_geometry_np(par, p)


def np_tree(x):
    return jax.tree_util.tree_map(np.asarray, x)


# ---------------------------------------------------------------------------------------------- robots


@pytest.fixture(scope="module")
def robots():
    am15 = cdpr_jax.load_robot("am15").robot
    point = cdpr_jax.load_robot(ROOT / "examples" / "am15_point_pulleys.toml").robot
    assert am15.pulley.kind == "universal" and am15.dead_length == "elastic"
    assert point.pulley.kind == "point" and point.dead_length == "none"
    return {
        "elastic": am15,
        "rigid": dataclasses.replace(am15, dead_length="rigid"),
        "none": dataclasses.replace(am15, dead_length="none"),
        "point": point,
        # a pulley with an off-axis centre of gravity (c_z != 0) exercises the z_pul term of Eq. 6
        "cog_z": eqx.tree_at(lambda r: r.pulley.cog, am15, f64([-0.0334, 0.0, 0.021])),
    }


def feasible_poses(robot, n, seed):
    """The first `n` random poses whose rigid tensions fit the window, by the scipy reference's IGM."""
    par = ref.params_from_robot(robot)
    rng = np.random.default_rng(seed)
    out = []
    for p in rng.uniform([-5.0, -5.0, 2.0], [5.0, 5.0, 12.0], (200, 3)):
        if ref_igm(par, p)["feasible"]:
            out.append(p)
        if len(out) == n:
            return np.array(out)
    raise AssertionError("not enough feasible poses")


@pytest.fixture(scope="module")
def poses(robots):
    return {
        "universal": feasible_poses(robots["elastic"], 4, seed=0),
        "point": feasible_poses(robots["point"], 4, seed=1),
    }


def poses_of(name, poses):
    return poses["point" if name == "point" else "universal"]


def plane(A, p):
    """Horizontal unit vector `e_rho` of the cable plane through `A` and `p`."""
    e = np.array([p[0] - A[0], p[1] - A[1], 0.0])
    return e / np.linalg.norm(e)


def in_plane(A, e, X):
    """`(rho, z)` of the base-frame point `X` in the cable plane of `A` with horizontal unit `e`."""
    d = np.asarray(X) - A
    return np.array([d @ e, d[2]])


def polar(v):
    return math.atan2(v[1], v[0])


def cross2(a, b):
    return a[0] * b[1] - a[1] * b[0]


# ------------------------------------------------------------------------------------ inverse model


@pytest.fixture(scope="module")
def igm_cases(robots, poses):
    """Per variant: `(poses, [jax IGM], [reference IGM])`."""
    out = {}
    for name in ("elastic", "none", "point", "cog_z"):
        robot = robots[name]
        par = ref.params_from_robot(robot)
        ps = poses_of(name, poses)
        out[name] = (ps, [np_tree(igm(robot, f64(p))) for p in ps], [ref_igm(par, p) for p in ps])
    return out


@pytest.mark.parametrize("name", ["elastic", "none", "point", "cog_z"])
def test_igm_matches_scipy_reference(name, igm_cases):
    for _, ig, rf in zip(*igm_cases[name], strict=True):
        assert ig.status == Status.CONVERGED
        assert ig.feasible and ig.converged and ig.pulley_ok and ig.inside_frame
        np.testing.assert_allclose(ig.lengths, rf["L_T"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(ig.tension, rf["tensions"], rtol=1e-9)
        np.testing.assert_allclose(ig.beta, rf["beta"], rtol=0, atol=1e-9)
        np.testing.assert_allclose(ig.useful_length, rf["l_u"], rtol=0, atol=1e-9)
        if name != "point":  # (the reference's f_c is NaN for a zero-length dead segment)
            np.testing.assert_allclose(ig.f_c, rf["f_c"], rtol=0, atol=1e-9 * np.max(rf["tensions"]))
            np.testing.assert_allclose(ig.gamma - ig.theta, rf["phi"], rtol=0, atol=1e-9)


@pytest.mark.parametrize("name", ["elastic", "cog_z"])
def test_igm_tangency(name, robots, igm_cases):
    robot = robots[name]
    r, h = float(robot.pulley.radius), float(robot.pulley.lever_arm)
    A, C = np.asarray(robot.exits), np.asarray(robot.winch_exits)
    for p, ig, _ in zip(*igm_cases[name], strict=True):
        for i in range(robot.n_cables):
            H, K, D = ig.sheave_centre[i], ig.entry[i], ig.exit[i]
            e = plane(A[i], p)
            for X in (H, K, D):  # everything lies in the vertical plane through A_i and P
                assert abs(np.cross(e, EZ) @ (X - A[i])) < 1e-14
            np.testing.assert_allclose([np.linalg.norm(K - H), np.linalg.norm(D - H)], r, rtol=1e-12)
            np.testing.assert_allclose(np.linalg.norm(H - A[i]), h, rtol=1e-12)
            Hp = in_plane(A[i], e, H)
            assert polar(Hp) == pytest.approx(ig.beta[i], abs=1e-12)
            # the straight segments are tangent: radius _|_ cable direction at D and at K
            t_D, t_K = (p - D) / np.linalg.norm(p - D), (K - C[i]) / np.linalg.norm(K - C[i])
            assert abs((D - H) @ t_D) < 1e-12 * r and abs((K - H) @ t_K) < 1e-12 * r
            # and run clockwise over the sheave: its centre is on the right of the direction of travel
            for X, t in ((D, t_D), (K, t_K)):
                Xp, tp = in_plane(A[i], e, X), np.array([t @ e, t[2]])
                assert tp[0] * (Hp - Xp)[1] - tp[1] * (Hp - Xp)[0] == pytest.approx(-r, rel=1e-9)
            np.testing.assert_allclose(ig.t_useful[i], [t_D @ e, t_D[2]], atol=1e-12)
            np.testing.assert_allclose(ig.t_dead[i], [t_K @ e, t_K[2]], atol=1e-12)


@pytest.mark.parametrize("name", ["elastic", "cog_z"])
def test_igm_moment_balance_about_A(name, robots, igm_cases):
    """Eq. 6 with the pulley weight at G, summed force by force in the base frame (all three components)."""
    robot = robots[name]
    pul = robot.pulley
    cx, _, cz = np.asarray(pul.cog)
    wp, h = float(pul.weight), float(pul.lever_arm)
    A, C = np.asarray(robot.exits), np.asarray(robot.winch_exits)
    for p, ig, _ in zip(*igm_cases[name], strict=True):
        for i in range(robot.n_cables):
            H, K, D, T = ig.sheave_centre[i], ig.entry[i], ig.exit[i], ig.tension[i]
            e = plane(A[i], p)
            x = (H - A[i]) / np.linalg.norm(H - A[i])
            z = np.cross(np.cross(e, EZ), x)  # x rotated by +90 deg in the (rho, z) plane
            assert z @ EZ > 0
            G = H + cx * x + cz * z
            F_D = T * (p - D) / np.linalg.norm(p - D)  # the useful cable pulls D towards P
            F_K = T * (C[i] - K) / np.linalg.norm(C[i] - K)  # the dead cable pulls K towards C
            M = np.cross(D - A[i], F_D) + np.cross(K - A[i], F_K) + np.cross(G - A[i], [0.0, 0.0, -wp])
            assert np.max(np.abs(M)) < 1e-10 * (T * h), (i, M)
            # pulley loads: f_c is the sum of the two tension vectors, f_p balances the sheave
            np.testing.assert_allclose(ig.f_c[i], F_D + F_K, rtol=0, atol=1e-10 * T)
            np.testing.assert_allclose(ig.f_c[i] + ig.f_p[i] + [0.0, 0.0, -wp], 0.0, atol=1e-10 * T)


@pytest.mark.parametrize("name", ["elastic", "point"])
def test_igm_platform_balance_and_window(name, robots, igm_cases):
    """`W tau = -w`: the cables pull P towards their exit points D_i (A_i for point pulleys)."""
    robot = robots[name]
    mg = float(robot.mass * robot.g)
    for p, ig, _ in zip(*igm_cases[name], strict=True):
        u = ig.exit - p
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        np.testing.assert_allclose(u.T @ ig.tension + [0.0, 0.0, -mg], 0.0, atol=1e-9 * mg)
        assert np.all(ig.tension >= np.asarray(robot.tension_min) - 1e-9)
        assert np.all(ig.tension <= np.asarray(robot.tension_max) + 1e-9)


def test_igm_point_pulleys_closed_form(robots, igm_cases):
    """Point pulleys without dead length: D = K = A, L_T = |P - A|, f_c along P - A, beta = 0."""
    robot = robots["point"]
    A = np.asarray(robot.exits)
    for p, ig, _ in zip(*igm_cases["point"], strict=True):
        d = p - A
        n = np.linalg.norm(d, axis=1)
        np.testing.assert_allclose(ig.lengths, n, rtol=1e-14)
        np.testing.assert_allclose(ig.exit, A, atol=1e-14)
        np.testing.assert_allclose(ig.wrap_length, 0.0, atol=0)
        np.testing.assert_allclose(ig.beta, 0.0, atol=0)
        np.testing.assert_allclose(ig.f_c, ig.tension[:, None] * d / n[:, None], rtol=1e-13, atol=1e-10)
        np.testing.assert_allclose(ig.f_p, -ig.f_c, atol=1e-10)  # weightless point pulley


def test_igm_point_pulleys_with_dead_segment(robots, poses):
    """Point pulleys, winch exits at ground level (off the vertical): L_T = |P - A| + |A - C|, the sheave
    load is the sum of the pulls towards P and towards C."""
    point = robots["point"]
    A = np.asarray(point.exits)
    C = A * [0.8, 1.0, 0.0]
    robot = dataclasses.replace(point, dead_length="elastic", winch_exits=f64(C))
    par = ref.params_from_robot(robot)
    for p in poses["point"][:2]:
        ig = np_tree(igm(robot, f64(p)))
        e_P, e_C = p - A, C - A
        lP, lC = np.linalg.norm(e_P, axis=1), np.linalg.norm(e_C, axis=1)
        np.testing.assert_allclose(ig.lengths, lP + lC, rtol=1e-14)
        np.testing.assert_allclose(ig.dead_length, lC, rtol=1e-14)
        f_c = ig.tension[:, None] * (e_P / lP[:, None] + e_C / lC[:, None])
        np.testing.assert_allclose(ig.f_c, f_c, rtol=0, atol=1e-10 * np.max(ig.tension))
        np.testing.assert_allclose(ig.tension, ref_igm(par, p)["tensions"], rtol=1e-9)


@pytest.mark.parametrize("name", ["elastic", "none", "cog_z"])
def test_igm_total_length_recomputed(name, robots, igm_cases):
    """L_T = |P - D| + |K - C| + r (gamma - theta), the wrap from the polar angles of K and D (mod 2 pi)."""
    robot = robots[name]
    r = float(robot.pulley.radius)
    A, C = np.asarray(robot.exits), np.asarray(robot.winch_exits)
    counted = 0.0 if name == "none" else 1.0
    for p, ig, _ in zip(*igm_cases[name], strict=True):
        for i in range(robot.n_cables):
            H, K, D = ig.sheave_centre[i], ig.entry[i], ig.exit[i]
            e = plane(A[i], p)
            Hp, Kp, Dp = (in_plane(A[i], e, X) for X in (H, K, D))
            phi = (polar(Kp - Hp) - polar(Dp - Hp)) % (2 * math.pi)  # clockwise from K to D
            assert 0.5 * math.pi < phi < math.pi  # hanging cable, dead segment from below
            l_u, l_d = np.linalg.norm(p - D), np.linalg.norm(K - C[i])
            assert ig.lengths[i] == pytest.approx(l_u + counted * l_d + r * phi, abs=1e-11)
            assert ig.wrap_length[i] == pytest.approx(r * phi, abs=1e-13)
            assert ig.gamma[i] - ig.theta[i] == pytest.approx(phi, abs=1e-12)
            assert ig.useful_length[i] == pytest.approx(l_u, abs=1e-12)
            assert ig.dead_length[i] == pytest.approx(l_d, abs=1e-12)


def test_igm_alpha_explicit(robots, igm_cases):
    """alpha_i: signed angle from the direction towards the centroid of the A_j to the cable plane."""
    robot = robots["elastic"]
    A = np.asarray(robot.exits)
    c = A[:, :2].mean(0)
    for p, ig, _ in zip(*igm_cases["elastic"], strict=True):
        for i in range(robot.n_cables):
            z0, e = c - A[i, :2], p[:2] - A[i, :2]
            want = np.angle(complex(*e) / complex(*z0))
            assert ig.alpha[i] == pytest.approx(want, abs=1e-13)
            assert abs(ig.alpha[i]) <= math.pi / 4  # am15: inside the square frame, +-45 deg from a corner


# ------------------------------------------------------------------------------------- direct model


def check_platform_balance(robot, dg, tol=1e-9):
    """Force balance at P from the returned end forces, `e_rho` recomputed from the returned P."""
    dg = np_tree(dg)
    A = np.asarray(robot.exits)
    mg = float(robot.mass * robot.g)
    f = np.array([0.0, 0.0, -mg])
    for i in range(robot.n_cables):
        f += -dg.H_u[i] * plane(A[i], dg.p) - dg.V_uP[i] * EZ  # the cable pulls P back towards D
    assert np.max(np.abs(f)) < tol * mg, f
    w = np.asarray(robot.linear_mass * robot.g)
    np.testing.assert_allclose(dg.V_uP, dg.V_uD + w * dg.useful_length, rtol=1e-13, atol=1e-10)


def quad_span(H, V_A, L, EA, w):
    """Quadrature of the elastic cable equations `dx/ds = H/T (1 + T/EA)`, `dz/ds = V/T (1 + T/EA)`."""

    def T(s):
        return math.hypot(H, V_A + w * s)

    X = quad(lambda s: H / T(s) + H / EA, 0.0, L, epsabs=1e-13, epsrel=1e-13, limit=200)[0]
    Z = quad(
        lambda s: (V_A + w * s) / T(s) + (V_A + w * s) / EA, 0.0, L, epsabs=1e-13, epsrel=1e-13, limit=200
    )[0]
    return np.array([X, Z])


def dgm_points(robot, dg, i):
    """In-plane `(H, D, K)` of cable i of a direct solution, rebuilt from beta and the end forces (Eq. 2)."""
    r, h = float(robot.pulley.radius), float(robot.pulley.lever_arm)
    Hc = h * np.array([math.cos(dg.beta[i]), math.sin(dg.beta[i])])
    t_D = np.array([dg.H_u[i], dg.V_uD[i]]) / math.hypot(dg.H_u[i], dg.V_uD[i])
    t_K = np.array([dg.H_d[i], dg.V_dK[i]]) / math.hypot(dg.H_d[i], dg.V_dK[i])
    return Hc, Hc + r * np.array([-t_D[1], t_D[0]]), Hc + r * np.array([-t_K[1], t_K[0]]), t_D, t_K


@pytest.fixture(scope="module")
def dgm_cases(robots, poses):
    """Per variant, two poses (nominal E, then per-cable E): `(E, lengths, jax DGM, reference DGM)`."""
    out = {}
    for name in ("elastic", "rigid", "none", "point"):
        robot = robots[name]
        par = ref.params_from_robot(robot)
        rows = []
        for k, p in enumerate(poses_of(name, poses)[:2]):
            E = np.asarray(robot.E) * (E_SPREAD if k else 1.0)
            # the rigid model's IGM is the elastic one's (dead_length only matters in the DGM)
            ig = igm(robots["elastic"] if name == "rigid" else robot, f64(p))
            L = np.asarray(ig.lengths)
            dg = np_tree(dgm(robot, f64(L), f64(E), ig))
            rf = ref.direct_geometry_np(par, L, E, ref_igm(par, p))
            assert rf["success"], rf["residual"]
            rows.append((E, L, dg, rf))
        out[name] = rows
    return out


@pytest.mark.parametrize("name", ["elastic", "rigid", "none", "point"])
def test_dgm_matches_scipy_reference(name, dgm_cases):
    for _, _, dg, rf in dgm_cases[name]:
        assert dg.converged and dg.residual < 1e-9
        np.testing.assert_allclose(dg.p, rf["p"], rtol=0, atol=1e-8)
        np.testing.assert_allclose(dg.tension, rf["tensions"], rtol=1e-8)
        np.testing.assert_allclose(dg.tension_platform, rf["tensions_P"], rtol=1e-8)
        np.testing.assert_allclose(dg.useful_length, rf["L_u"], rtol=0, atol=1e-8)
        np.testing.assert_allclose(dg.beta, rf["beta"], rtol=0, atol=1e-8)
        if name in ("elastic", "rigid"):
            np.testing.assert_allclose(dg.dead_length, rf["L_d"], rtol=0, atol=1e-8)
        assert not np.any(dg.slack) and not rf["slack"]


@pytest.mark.parametrize("name", ["elastic", "rigid", "none", "point"])
def test_dgm_platform_balance(name, robots, dgm_cases):
    robot = robots[name]
    for E, _, dg, _ in dgm_cases[name]:
        check_platform_balance(robot.with_modulus(E), dg)


@pytest.mark.parametrize("name", ["elastic", "rigid", "none", "point"])
def test_dgm_segments_are_irvine_catenaries(name, robots, dgm_cases):
    """Each useful segment spans D -> P and each dead one C -> K (quadrature of the cable equations); the
    lengths close, the tension is continuous over the frictionless sheave and the sheave is in equilibrium."""
    robot = robots[name]
    A, C = np.asarray(robot.exits), np.asarray(robot.winch_exits)
    r, wp = float(robot.pulley.radius), float(robot.pulley.weight)
    cx, _, cz = np.asarray(robot.pulley.cog)
    S, w = np.asarray(robot.area), np.asarray(robot.linear_mass * robot.g)
    for E, L_T, dg, _ in dgm_cases[name]:
        for i in range(robot.n_cables):
            e = plane(A[i], dg.p)
            Pp = in_plane(A[i], e, dg.p)
            T = dg.tension[i]
            if name == "point":
                Dp = np.zeros(2)
                assert dg.beta[i] == 0 and dg.wrap_length[i] == 0 and dg.dead_length[i] == 0
                assert L_T[i] == pytest.approx(dg.useful_length[i], abs=1e-12)
                f_c = np.array([dg.H_u[i], dg.V_uD[i]])  # the useful pull on A_i only
            else:
                Hc, Dp, Kp, t_D, t_K = dgm_points(robot, dg, i)
                assert dg.theta[i] == pytest.approx(polar(Dp - Hc), abs=1e-12)
                assert dg.gamma[i] == pytest.approx(polar(Kp - Hc) % (2 * math.pi), abs=1e-12)
                phi = (polar(Kp - Hc) - polar(Dp - Hc)) % (2 * math.pi)
                assert dg.wrap_length[i] == pytest.approx(r * phi, abs=1e-13)
                assert math.hypot(dg.H_d[i], dg.V_dK[i]) == pytest.approx(T, rel=1e-10)  # frictionless
                # dead segment C -> K
                EA_d = E[i] * S[i] if name == "elastic" else math.inf
                w_d = 0.0 if name == "none" else w[i]
                assert dg.V_dK[i] == pytest.approx(dg.V_dC[i] + w_d * dg.dead_length[i], rel=1e-12)
                span_d = quad_span(dg.H_d[i], dg.V_dC[i], dg.dead_length[i], EA_d, w_d)
                np.testing.assert_allclose(span_d, Kp - in_plane(A[i], e, C[i]), rtol=0, atol=1e-9)
                counted = 0.0 if name == "none" else 1.0
                closure = dg.useful_length[i] + counted * dg.dead_length[i] + r * phi
                assert closure == pytest.approx(L_T[i], abs=1e-10)
                # moment about A_i of the end pulls at D and K and of the pulley weight at G (Eq. 6)
                xp, zp = Hc / np.linalg.norm(Hc), np.array([-Hc[1], Hc[0]]) / np.linalg.norm(Hc)
                G = Hc + cx * xp + cz * zp
                M = cross2(Dp, T * t_D) + cross2(Kp, -T * t_K) + cross2(G, [0.0, -wp])
                assert abs(M) < 1e-9 * T * float(robot.pulley.lever_arm)
                f_c = T * (t_D - t_K)  # useful pull at D along +t_D, dead pull at K along -t_K
            np.testing.assert_allclose(dg.f_c[i], f_c[0] * e + f_c[1] * EZ, rtol=0, atol=1e-9 * T)
            np.testing.assert_allclose(dg.f_c[i] + dg.f_p[i] + [0.0, 0.0, -wp], 0.0, atol=1e-9 * T)
            # useful segment D -> P
            span_u = quad_span(dg.H_u[i], dg.V_uD[i], dg.useful_length[i], E[i] * S[i], w[i])
            np.testing.assert_allclose(span_u, Pp - Dp, rtol=0, atol=1e-9)


def near_rigid(robot, E):
    """Stiff (modulus `E`) and nearly weightless (1e-12 kg/m) cables."""
    return eqx.tree_at(lambda r: r.linear_mass, robot.with_modulus(E), f64(np.full(robot.n_cables, 1e-12)))


def test_dgm_rigid_weightless_limit_returns_p_ini(robots, poses):
    """E = 1e20 Pa, mu = 1e-12 kg/m: the catenaries are the IGM's straight rigid cables, P = p_ini."""
    robot = near_rigid(robots["elastic"], 1e20)
    for p in poses["universal"][:3]:
        ig = igm(robot, f64(p))
        dg = dgm(robot, ig.lengths, robot.E, ig)
        assert float(dg.residual) < 1e-9 and np.all(np.isfinite(np.asarray(dg.p)))
        assert np.linalg.norm(np.asarray(dg.p) - p) < 1e-6
        # (the null-space part of the tensions of 4 near-rigid cables is fixed by strains T / EA ~ 1e-12,
        # i.e. only to ~1e-4 relative in float64; the equilibrium is checked exactly below)
        np.testing.assert_allclose(dg.tension, ig.tension, rtol=1e-4)
        np.testing.assert_allclose(dg.beta, ig.beta, atol=1e-6)
        np.testing.assert_allclose(dg.useful_length, ig.useful_length, atol=1e-6)
        check_platform_balance(robot, dg)


def test_dgm_stiff_limit_displacement_scales_as_one_over_E(robots, poses):
    """Weightless cables, E = 1e13 and 1e14 Pa, warm start 1 cm off: the equilibrium leaves p_ini by the
    elastic compliance only, |p - p_ini| ~ 1 / E (first order in T / EA ~ 1e-5 .. 1e-6)."""
    p = poses["universal"][0]
    d = {}
    for E in (1e13, 1e14):
        robot = near_rigid(robots["elastic"], E)
        ig = igm(robot, f64(p))
        dg = dgm(robot, ig.lengths, robot.E, igm(robot, f64(p + 0.01)))
        assert int(dg.status) == Status.CONVERGED
        check_platform_balance(robot, dg)
        d[E] = np.asarray(dg.p) - p
    assert 1e-5 < np.linalg.norm(d[1e14]) < 1e-3
    assert np.linalg.norm(d[1e13] - 10.0 * d[1e14]) < 2e-3 * np.linalg.norm(d[1e13])


def test_dgm_continuation_from_an_equilibrium(robots, poses):
    """A `DirectGeometry` as the warm start (continuation from the nominal moduli to a softer set) reaches the
    same equilibrium as the start from the inverse model, in fewer Newton steps; from its own solution the
    solve stops at once."""
    robot = robots["elastic"]
    p = poses["universal"][0]
    ig = igm(robot, f64(p))
    d0 = dgm(robot, ig.lengths, robot.E, ig)
    E = 0.75 * np.asarray(robot.E) * np.array([1.0, 0.9, 1.1, 1.0])
    cold = dgm(robot, ig.lengths, E, st.rigid_start(robot.with_modulus(E), ig))  # the rigid start itself
    warm = dgm(robot, ig.lengths, E, d0)
    assert not status.failed(cold.status) and not status.failed(warm.status)
    np.testing.assert_allclose(np.asarray(warm.p), np.asarray(cold.p), rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(warm.tension), np.asarray(cold.tension), rtol=1e-8)
    assert int(warm.iterations) < int(cold.iterations)
    again = dgm(robot, ig.lengths, robot.E, d0)
    assert int(again.iterations) <= 2
    np.testing.assert_allclose(np.asarray(again.p), np.asarray(d0.p), rtol=0, atol=1e-12)


# ------------------------------------------------------------------- the direct model's three steps


@pytest.mark.parametrize("name", ["elastic", "rigid", "none", "point"])
def test_rigid_start_inverse_tensions_and_unstrained_lengths(name, robots, poses):
    """`rigid_start`: end forces whose resultant is the inverse model's tension along its straight
    segments, unstrained lengths with `L (1 + T / EA) = l` (the dead segment by the robot's own
    dead-length model), with the moduli of the robot it is given."""
    robot = robots[name]
    for k, p in enumerate(poses_of(name, poses)[:2]):
        ig = np_tree(igm(robots["elastic"] if name == "rigid" else robot, f64(p)))
        r = robot.with_modulus(np.asarray(robot.E) * (E_SPREAD if k else 1.0))
        w0 = np_tree(st.rigid_start(r, ig))
        T, EA = ig.tension, np.asarray(r.EA)
        w = np.asarray(r.linear_mass * r.g)
        np.testing.assert_allclose(np.hypot(w0.H_u, w0.V_uD), T, rtol=1e-13)
        np.testing.assert_allclose(np.stack([w0.H_u, w0.V_uD], -1) / T[:, None], ig.t_useful, atol=1e-13)
        np.testing.assert_allclose(w0.useful_length * (1 + T / EA), ig.useful_length, rtol=1e-13)
        np.testing.assert_allclose(w0.p, p, atol=0)
        np.testing.assert_allclose(w0.beta, ig.beta, atol=0)
        if name == "point":  # no dead segment: its unknowns are zero
            for x in (w0.H_d, w0.V_dC, w0.dead_length):
                np.testing.assert_array_equal(x, 0.0)
            continue
        EA_d = EA if name == "elastic" else np.inf
        w_d = 0.0 if name == "none" else w
        np.testing.assert_allclose(w0.dead_length * (1 + T / EA_d), ig.dead_length, rtol=1e-13)
        # the dead segment's tension at K (top end) is T, along the inverse model's dead tangent
        V_dK = w0.V_dC + w_d * w0.dead_length
        np.testing.assert_allclose(np.hypot(w0.H_d, V_dK), T, rtol=1e-13)
        np.testing.assert_allclose(np.stack([w0.H_d, V_dK], -1) / T[:, None], ig.t_dead, atol=1e-13)


def test_initial_unknowns_from_every_kind_of_guess(robots, poses):
    """The unknown vector (p, then the 7 per-cable unknowns in units of m g) from an inverse model is its
    `rigid_start`'s; from a `DirectGeometry` or its `warm_start`, the equilibrium's own unknowns."""
    robot = robots["elastic"]
    ig = igm(robot, f64(poses["universal"][0]))
    y_inv = np.asarray(st.initial_unknowns(robot, ig))
    m, mg = robot.n_cables, float(robot.mass * robot.g)
    assert y_inv.shape == (7 * m + 3,)
    np.testing.assert_array_equal(y_inv, np.asarray(st.initial_unknowns(robot, st.rigid_start(robot, ig))))
    w0 = np_tree(st.rigid_start(robot, ig))
    rows = y_inv[3:].reshape(7, m)
    np.testing.assert_allclose(y_inv[:3], np.asarray(ig.p), atol=0)
    np.testing.assert_allclose(rows[1] * mg, w0.H_u, rtol=1e-14)
    np.testing.assert_allclose(rows[3], w0.useful_length, rtol=1e-14)
    dg = dgm(robot, ig.lengths, robot.E, ig)
    y_dg = np.asarray(st.initial_unknowns(robot, dg))
    np.testing.assert_array_equal(y_dg, np.asarray(st.initial_unknowns(robot, st.warm_start(dg))))
    np.testing.assert_allclose(y_dg[:3], np.asarray(dg.p), atol=0)
    np.testing.assert_allclose(y_dg[3:].reshape(7, m)[2] * mg, np.asarray(dg.V_uD), rtol=1e-14)


_solve = jax.jit(st.solve_unknowns, static_argnums=3)
_equilibrium = jax.jit(st.equilibrium)


@pytest.mark.parametrize("name", ["elastic", "point"])
def test_solve_unknowns_then_equilibrium(name, robots, poses, dgm_cases):
    """`solve_unknowns` from `initial_unknowns` finds a root whose `equilibrium` balances the platform
    (forces summed from the returned end forces), matches the scipy reference and is `direct_geometry`'s."""
    robot = robots[name]
    for (E, L, dg, rf), p in zip(dgm_cases[name], poses_of(name, poses), strict=False):
        r = robot.with_modulus(E)
        ig = igm(robot, f64(p))
        y0 = st.initial_unknowns(r, ig)
        y, solved, steps = _solve(r, f64(L), y0, Newton())
        assert bool(solved) and 0 < int(steps) <= Newton().max_steps
        eq = np_tree(_equilibrium(r, f64(L), y, solved, steps))
        assert eq.converged and eq.status == Status.CONVERGED and eq.residual < 1e-9
        assert int(eq.iterations) == int(steps)
        np.testing.assert_allclose(eq.p, np.asarray(y)[:3], atol=0)
        check_platform_balance(r, eq)
        np.testing.assert_allclose(eq.p, rf["p"], rtol=0, atol=1e-8)
        np.testing.assert_allclose(eq.tension, rf["tensions"], rtol=1e-8)
        np.testing.assert_allclose(eq.p, dg.p, rtol=0, atol=1e-12)


def test_equilibrium_of_a_non_solution_is_not_converged(robots, poses):
    """`equilibrium` judges the unknowns it is given, not the solver's flag: a root moved by 1 cm (or one
    tension by 1 %) is reported NOT_CONVERGED even when `solved` says True; the root itself is converged
    even when `solved` says False (met to round-off)."""
    robot = robots["elastic"]
    ig = igm(robot, f64(poses["universal"][0]))
    y, solved, steps = _solve(robot, ig.lengths, st.initial_unknowns(robot, ig), Newton())
    assert bool(solved)
    m = robot.n_cables
    good = _equilibrium(robot, ig.lengths, y, jnp.asarray(False), steps)
    assert float(good.residual) <= 1e-12 and int(good.status) == Status.CONVERGED
    for bad_y in (y.at[0].add(0.01), y.at[3 + m].multiply(1.01)):  # p_x, then h_u of cable 1
        bad = _equilibrium(robot, ig.lengths, bad_y, jnp.asarray(True), steps)
        assert float(bad.residual) > 1e-8
        assert not bool(bad.converged) and int(bad.status) == Status.NOT_CONVERGED
        assert status.failed(bad.status) and int(bad.failures) == 1
        # independent: the platform is indeed out of balance at the perturbed unknowns
        with pytest.raises(AssertionError):
            check_platform_balance(robot, bad, tol=1e-6)
    assert int(good.failures) == 0


HARD_POSE = np.array([-6.75, -4.5, 13.5])  # next to the wall x = -7.5 near the top: Newton diverges


@pytest.fixture(scope="module")
def hard_case(robots):
    robot = robots["elastic"]
    ig = igm(robot, f64(HARD_POSE))
    assert bool(ig.accessible)
    return robot, ig


def test_newton_then_dogleg_recovers_where_newton_fails(hard_case):
    robot, ig = hard_case
    L = ig.lengths
    ig = st.rigid_start(robot, ig)  # the rigid start (an `InverseGeometry` guess starts from the elastic one)
    # the full budget (32 steps) fails there too (concrete: the single pose's stage program)
    full = st.direct_geometry(robot, L, robot.E, ig, solver=Newton())
    assert not bool(full.converged) and int(full.iterations) == Newton().max_steps
    newton = Newton(max_steps=6)
    fast = jax.jit(functools.partial(st.direct_geometry, solver=newton))(robot, L, robot.E, ig)
    assert not bool(fast.converged) and status.failed(fast.status)
    assert int(fast.iterations) == newton.max_steps
    both = np_tree(
        jax.jit(functools.partial(st.direct_geometry, solver=NewtonThenDogleg(newton)))(robot, L, robot.E, ig)
    )
    assert both.converged and not status.failed(both.status) and both.residual < 1e-9
    check_platform_balance(robot, both)
    # the same root as Dogleg alone and as the scipy reference (hybr)
    dog = jax.jit(functools.partial(st.direct_geometry, solver=Dogleg()))(robot, L, robot.E, ig)
    np.testing.assert_allclose(both.p, np.asarray(dog.p), rtol=0, atol=1e-12)
    assert int(both.iterations) == int(dog.iterations)
    par = ref.params_from_robot(robot)
    rf = ref.direct_geometry_np(par, np.asarray(L), par["E"], ref_igm(par, HARD_POSE))
    assert rf["success"]
    np.testing.assert_allclose(both.p, rf["p"], rtol=0, atol=1e-8)
    np.testing.assert_allclose(both.tension, rf["tensions"], rtol=1e-8)


def test_newton_then_dogleg_keeps_newton_where_it_converges(robots, poses):
    """Where Newton converges, `NewtonThenDogleg` returns Newton's result (same steps, same root; to
    round-off: the single pose on concrete inputs solves the step by LAPACK's elimination, the jitted
    chain by the fixed order, `solvers.COMPILE_ROWS`)."""
    robot = robots["elastic"]
    ig = igm(robot, f64(poses["universal"][1]))
    newton = dgm(robot, ig.lengths, robot.E, ig)
    both = jax.jit(functools.partial(st.direct_geometry, solver=NewtonThenDogleg()))
    both = both(robot, ig.lengths, robot.E, ig)
    assert int(newton.status) == Status.CONVERGED and int(both.status) == Status.CONVERGED
    assert int(both.iterations) == int(newton.iterations) <= 8
    np.testing.assert_allclose(np.asarray(both.p), np.asarray(newton.p), rtol=0, atol=1e-13)


def test_solver_argument_must_be_a_solver_object(robots, poses):
    robot = robots["elastic"]
    ig = igm(robot, f64(poses["universal"][0]))
    with pytest.raises(TypeError, match="solver"):
        st.direct_geometry(robot, ig.lengths, None, ig, solver="dogleg")


# ------------------------------------------------------------------------------- implicit gradients


@pytest.fixture(scope="module")
def grad_case(robots, poses):
    """d p / d (E, L_T, platform mass, exit points A_i, pulley weight), forward and reverse mode."""
    robot = robots["elastic"]
    ig = igm(robot, f64(poses["universal"][1]))
    E = f64(np.asarray(robot.E) * E_SPREAD)
    leaves = dict(E=E, L=ig.lengths, mass=robot.mass, exits=robot.exits, wp=robot.pulley.weight)

    def p_of(E, L, mass, exits, wp):
        r = eqx.tree_at(lambda r: (r.mass, r.exits, r.pulley.weight), robot, (mass, exits, wp))
        return st.direct_geometry(r, L, E, ig, solver=ONE.fast).p  # the derivative is any solver's

    args = tuple(leaves.values())
    fwd = jax.jit(jax.jacfwd(p_of, argnums=(0, 1, 2, 3, 4)))(*args)
    rev = jax.jit(jax.jacrev(p_of, argnums=(0, 1, 2)))(*args)
    return p_of, leaves, dict(zip(leaves, fwd, strict=True)), dict(zip(("E", "L", "mass"), rev, strict=True))


def rel_err(J, J_fd):
    J, J_fd = np.asarray(J), np.asarray(J_fd)
    return np.max(np.abs(J - J_fd)) / np.max(np.abs(J_fd))


def central_fd(f, x, h):
    """Fourth-order central differences of `f` at `x` (step `h`, scalar or shaped like `x`)."""
    x = np.asarray(x, dtype=float)
    hs = np.broadcast_to(np.asarray(h, dtype=float), x.shape)
    cols = []
    for k in range(x.size):
        dx = np.zeros_like(x)
        dx.flat[k] = hs.flat[k]
        fk = [np.asarray(f(x + j * dx)) for j in (-2, -1, 1, 2)]
        cols.append((fk[0] - 8 * fk[1] + 8 * fk[2] - fk[3]) / (12 * hs.flat[k]))
    return np.stack(cols, -1).reshape(np.shape(f(x)) + x.shape)


# FD steps: E ~ 1e11 Pa (relative step 1e-3: dp ~ 1e-5 m), lengths and exits 1 mm, mass 0.5 kg, pulley
# weight 1 N (beta depends on it through w_p / T ~ 1e-2: fourth-order differences keep truncation < 1e-9)
FD_STEPS = dict(
    E=lambda x: 1e-3 * np.asarray(x),
    L=lambda x: 1e-3,
    mass=lambda x: 0.5,
    exits=lambda x: 1e-3,
    wp=lambda x: 1.0,
)


@pytest.mark.parametrize("leaf", list(FD_STEPS))
def test_dgm_implicit_gradients(leaf, grad_case):
    p_of, leaves, fwd, rev = grad_case

    def f(x):
        return p_of(**{**leaves, leaf: f64(x)})

    fd = central_fd(f, leaves[leaf], FD_STEPS[leaf](leaves[leaf]))
    assert np.all(np.isfinite(fd)) and np.max(np.abs(fd)) > 0
    if leaf == "E":
        assert np.max(np.abs(fd)) < 1e-11  # dp/dE ~ 1e-13 m/Pa: compared relatively to its norm
    assert rel_err(fwd[leaf], fd) < 1e-6, (fwd[leaf], fd)
    if leaf in rev:
        assert rel_err(rev[leaf], fd) < 1e-6, (rev[leaf], fd)


# ----------------------------------------------------------------------------------------------- vmap


def test_vmap_over_poses_equals_loop(robots, poses):
    robot = robots["elastic"]
    ps = f64(poses["universal"][:3])
    igs = igm_v(robot, ps)
    E = jnp.broadcast_to(robot.E, (3, robot.n_cables))
    dgs = dgm_v(robot, igs.lengths, E, igs)
    for k in range(3):
        ig = igm(robot, ps[k])
        dg = dgm(robot, ig.lengths, robot.E, ig)
        for name in ("lengths", "tension", "beta", "f_c", "exit"):
            np.testing.assert_allclose(getattr(igs, name)[k], getattr(ig, name), rtol=0, atol=1e-12)
        for name in ("p", "tension", "beta", "useful_length", "dead_length", "H_d"):
            np.testing.assert_allclose(getattr(dgs, name)[k], getattr(dg, name), rtol=1e-12, atol=1e-12)
        assert int(dgs.status[k]) == int(dg.status)
        check_platform_balance(robot, jax.tree_util.tree_map(lambda x, k=k: x[k], dgs))


def test_vmap_over_modulus_samples_equals_loop(robots, poses):
    robot = robots["elastic"]
    ig = igm(robot, f64(poses["universal"][0]))
    rng = np.random.default_rng(11)
    E = f64(np.asarray(robot.E) * rng.uniform(0.6, 1.4, (3, robot.n_cables)))
    guesses = jax.tree_util.tree_map(lambda x: jnp.stack([x] * 3), ig)
    dgs = dgm_v(robot, jnp.stack([ig.lengths] * 3), E, guesses)
    for k in range(3):
        dg = dgm(robot, ig.lengths, E[k], ig)
        np.testing.assert_allclose(dgs.p[k], dg.p, rtol=0, atol=1e-12)
        np.testing.assert_allclose(dgs.tension[k], dg.tension, rtol=1e-12)
    # softer cables sag more: the samples differ (the batch is not one solution repeated)
    assert np.ptp(np.asarray(dgs.p[:, 2])) > 1e-4


# ------------------------------------------------------------------------------------------ status


def test_status_tension_window_infeasible_pose(robots):
    """Near the ceiling the cables are nearly horizontal: no tensions in the window hold the weight."""
    robot = robots["elastic"]
    p = np.array([0.3, -0.2, 14.9])
    ig = igm(robot, f64(p))
    assert not bool(ig.feasible) and int(ig.status) == Status.TENSION_WINDOW and not bool(ig.accessible)
    assert bool(ig.converged) and bool(ig.pulley_ok) and bool(ig.inside_frame)
    # independent: the window LP {W tau = -w, tau_min <= tau <= tau_max} has no solution
    u = np.asarray(ig.exit) - p
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    bounds = list(zip(np.asarray(robot.tension_min), np.asarray(robot.tension_max), strict=True))
    lp = linprog(np.zeros(4), A_eq=u.T, b_eq=-np.asarray(robot.weight), bounds=bounds, method="highs")
    assert lp.status == 2  # infeasible
    assert not ref_igm(ref.params_from_robot(robot), p)["feasible"]


def test_status_dgm_tension_window(robots, poses):
    """A DGM solution whose tension leaves the window by more than 1 % is flagged (checked from H, V)."""
    robot = eqx.tree_at(lambda r: r.tension_min, robots["elastic"], f64(np.full(4, 900.0)))
    ig = igm(robot, f64(poses["universal"][0]))
    dg = np_tree(dgm(robot, ig.lengths, robot.E, ig))
    T_D, T_P = np.hypot(dg.H_u, dg.V_uD), np.hypot(dg.H_u, dg.V_uP)
    low = np.any(np.minimum(T_D, T_P) < 0.99 * 900.0)
    assert low  # the case is what it claims to be
    assert dg.converged and not dg.window_ok and dg.status == Status.TENSION_WINDOW


def test_status_slack_lengths(robots, poses):
    """A cable much too long: never reported as a good equilibrium."""
    robot = robots["elastic"]
    ig = igm(robot, f64(poses["universal"][0]))
    for extra in (0.3, 1.0):
        dg = dgm(robot, ig.lengths.at[0].add(extra), robot.E, ig)
        assert not status.is_ok(dg.status)
        assert int(dg.status) == Status.SLACK or not bool(dg.converged)


def test_status_slack_converged(robots):
    """A 1 kg platform: converged catenaries whose lowest point lies inside (V_uD < 0 < V_uP), status 2,
    the same equilibrium and the same slack cables as the reference."""
    robot = eqx.tree_at(lambda r: (r.mass, r.tension_min), robots["elastic"], (f64(1.0), f64(np.zeros(4))))
    par = ref.params_from_robot(robot)
    p = np.array([3.0, -4.0, 12.0])
    ig = igm(robot, f64(p))
    dg = np_tree(dgm(robot, ig.lengths, robot.E, ig))
    rf = ref.direct_geometry_np(par, np.asarray(ig.lengths), par["E"], ref_igm(par, p))
    assert rf["success"] and rf["slack"]
    np.testing.assert_allclose(dg.p, rf["p"], atol=1e-8)
    want = (rf["V_uP"] > 0) | (rf["H_u"] <= 0)
    assert np.any(want)
    np.testing.assert_array_equal(dg.slack, want)
    assert np.all(dg.V_uD[want] < 0)
    assert dg.converged and dg.status == Status.SLACK
    check_platform_balance(robot, dg)


def test_status_not_converged_unreachable_lengths(robots, poses):
    """L_1 + L_3 shorter than |A_1 - A_3|: no equilibrium within the cables' strength. Newton finds none and
    says so (NaN, never its start); the default solve's Dogleg stage finds the equations' root, the cables
    stretched ~170 % by MN tensions, and flags it (tension window), never as a plain equilibrium."""
    robot = robots["elastic"]
    A = np.asarray(robot.exits)
    L = np.full(4, 0.45 * np.linalg.norm(A[0] - A[2]))
    ig = igm(robot, f64(poses["universal"][0]))
    newton = jax.jit(functools.partial(st.direct_geometry, solver=Newton()))(robot, f64(L), robot.E, ig)
    assert not bool(newton.converged) and status.failed(newton.status)
    assert np.all(np.isnan(np.asarray(newton.p))) and np.all(np.isnan(np.asarray(newton.tension)))
    dg = dgm(robot, f64(L), robot.E, ig)
    assert int(dg.status) != Status.CONVERGED
    if bool(dg.converged):
        assert status.name(dg.status) == "tension_window"
        assert np.all(np.asarray(dg.tension) > np.asarray(robot.breaking_load))


P_TOP = np.array([0.0, 0.0, 13.25])  # the accuracy paper's Table 1 height


def test_not_converged_reports_nan_not_the_start(robots):
    """A solve that did not converge reports NaN for `p` and every other float but `residual`, never its
    start. Adversarial case: a sheave of 20 m (bypassing the robot checks with `tree_at`) makes the inverse
    model NaN, every Newton step is non-finite and the iterate stays at the start, `p = p_ini`: the CLI
    printed `dp_n_mm 0.000`. (The batched solve, `batch.direct_batch`, is the CLI's: tests/test_bad_input.)"""
    robot = robots["elastic"]
    big = eqx.tree_at(lambda r: r.pulley.radius, robot, f64(20.0))
    ig = igm(big, f64(P_TOP))
    y, solved, steps = _solve(big, ig.lengths, st.initial_unknowns(big, ig), Newton())
    np.testing.assert_array_equal(np.asarray(y)[:3], P_TOP)  # the raw iterate is the start
    dg = np_tree(_equilibrium(big, ig.lengths, y, solved, steps))
    assert not dg.converged and dg.status == Status.NOT_CONVERGED and np.all(np.isnan(dg.p))
    # a modulus of 1 kPa: Newton diverges from the inverse model (its residual is finite, reported)
    ig = igm(robot, f64(P_TOP))
    dg = np_tree(dgm(robot, ig.lengths, f64(np.full(4, 1e3)), ig))
    assert dg.status == Status.NOT_CONVERGED and np.isfinite(dg.residual) and int(dg.iterations) > 0
    for field in ("p", "tension", "H_u", "beta", "useful_length", "f_c", "alpha"):
        assert np.all(np.isnan(getattr(dg, field))), field
    assert int(dg.failures) == 1


def test_status_dgm_outside_frame(robots):
    """Lengths 1.5 times the inverse model's hold the platform 16 m below the floor: a converged
    equilibrium outside the frame box (it was reported `converged`), whatever the other checks say."""
    robot = robots["elastic"]
    p = np.array([0.0, 0.0, 2.0])
    ig = igm(robot, f64(p))
    far = np_tree(dgm(robot, 1.5 * ig.lengths, robot.E, ig))
    assert far.converged and far.p[2] < float(robot.frame_min[2]) - 15.0
    assert far.status == Status.OUTSIDE_FRAME
    assert not status.is_ok(far.status) and not status.failed(far.status)  # converged: kept by a retry
    check_platform_balance(robot, far)  # a true equilibrium, only not a usable one
    near = np_tree(dgm(robot, 1.02 * ig.lengths, robot.E, ig))
    assert near.status == Status.CONVERGED and 0.0 < near.p[2] < p[2]


def test_status_igm_fixed_point_not_converged(robots, poses):
    """Two fixed-point sweeps on beta are not enough (contraction ~ |h| / l ~ 1e-2 per sweep from -pi/4)."""
    robot = robots["elastic"]
    p = f64(poses["universal"][0])
    ig = jax.jit(functools.partial(st.inverse_geometry, max_steps=2))(robot, p)
    assert not bool(ig.converged) and status.failed(ig.status) and not bool(ig.accessible)
    assert bool(igm(robot, p).converged)


def test_status_outside_frame(robots):
    robot = robots["elastic"]
    lo, hi = np.asarray(robot.frame_min), np.asarray(robot.frame_max)
    for p in ([0.5, 0.2, -0.3], [7.6, 0.0, 5.0], [0.0, -7.6, 5.0], [0.5, 0.2, 15.2]):
        ig = igm(robot, f64(p))
        assert not (np.all(lo <= p) and np.all(np.asarray(p) <= hi))
        assert not bool(ig.inside_frame) and not bool(ig.accessible)
        assert int(ig.status) == Status.OUTSIDE_FRAME
    ig = igm(robot, f64([0.5, 0.2, 5.0]))
    assert bool(ig.inside_frame) and bool(ig.accessible) and int(ig.status) == Status.CONVERGED


def test_status_pulley_limit(robots, poses):
    """alpha_max = 0.01 rad: a pose off the diagonals breaks it (status 4), the centre line does not."""
    robot = eqx.tree_at(lambda r: r.pulley.alpha_max, robots["elastic"], f64(0.01))
    A = np.asarray(robot.exits)
    p = poses["universal"][0]
    alpha = [np.angle(complex(*(p[:2] - A[i, :2])) / complex(*(-A[i, :2]))) for i in range(4)]
    assert max(abs(a) for a in alpha) > 0.01
    ig = igm(robot, f64(p))
    assert int(ig.status) == Status.PULLEY_LIMIT and not bool(ig.pulley_ok) and bool(ig.feasible)
    dg = dgm(robot, ig.lengths, robot.E, ig)
    assert bool(dg.converged) and not bool(dg.pulley_ok)
    assert int(dg.status) in (Status.TENSION_WINDOW, Status.PULLEY_LIMIT)
    if bool(dg.window_ok):
        assert int(dg.status) == Status.PULLEY_LIMIT
    ig = igm(robot, f64([0.0, 0.0, 6.0]))  # alpha_i = 0 on the vertical axis of the square
    assert bool(ig.pulley_ok) and int(ig.status) == Status.CONVERGED


# ------------------------------------------------------------------------------ robot-file validation

AM15 = (ROOT / "cdpr_jax" / "presets" / "am15.toml").read_text()
POINT = (ROOT / "examples" / "am15_point_pulleys.toml").read_text()


def replaced(text, old, new):
    assert text.count(old) == 1, old
    return text.replace(old, new)


INVALID_FILES = {
    "winch_exit_not_below": (
        replaced(AM15, "[-7.5, 7.5, 0.0]", "[-7.4, 7.5, 0.0]"),
        "winch.exits_m[1]: must be straight below its universal joint",
    ),
    "winch_exit_above": (
        replaced(AM15, "[7.5, -7.5, 0.0]", "[7.5, -7.5, 15.0]"),
        "winch.exits_m[3]: must be straight below its universal joint",
    ),
    "cog_y_nonzero": (
        replaced(AM15, "cog_m = [-0.0334, 0.0, 0.0]", "cog_m = [-0.0334, 0.002, 0.0]"),
        "pulley.cog_m: the y component must be 0",
    ),
    "alpha_max_zero": (
        replaced(AM15, "alpha_max_deg = 45.0", "alpha_max_deg = 0.0"),
        "pulley.alpha_max_deg:",
    ),
    "alpha_max_negative": (
        replaced(AM15, "alpha_max_deg = 45.0", "alpha_max_deg = -10.0"),
        "pulley.alpha_max_deg:",
    ),
    "alpha_max_too_large": (
        replaced(AM15, "alpha_max_deg = 45.0", "alpha_max_deg = 181.0"),
        "pulley.alpha_max_deg: must be in (0, 180]",
    ),
    # a sheave larger than its lever arm, a pulley larger than the frame: all-NaN statics before
    "radius_above_lever_arm": (
        replaced(AM15, "radius_m = 0.05", "radius_m = 20.0"),
        "pulley.radius_m: must be <= pulley.lever_arm_m (0.104 m",
    ),
    "lever_arm_larger_than_frame": (
        replaced(AM15, "lever_arm_m = 0.104", "lever_arm_m = 15.0"),
        "pulley.lever_arm_m: lever_arm_m + radius_m (15.05 m) must be smaller than the frame's smallest side",
    ),
    "alpha_max_for_point_pulley": (
        POINT + '\n[pulley]\nkind = "point"\nalpha_max_deg = 45.0\n',
        "pulley.alpha_max_deg: must be absent or zero for kind = 'point'",
    ),
}


@pytest.mark.parametrize("case", sorted(INVALID_FILES))
def test_robot_file_pulley_rules(case, tmp_path):
    text, expected = INVALID_FILES[case]
    path = tmp_path / f"{case}.toml"
    path.write_text(text)
    with pytest.raises(cdpr_jax.RobotFileError) as info:
        cdpr_jax.load_robot(path)
    msg = str(info.value)
    assert msg.startswith(expected), msg
    assert str(path) in msg


def test_robot_file_alpha_max_valid(tmp_path):
    for deg in (45.0, 180.0, 12.5):
        path = tmp_path / "ok.toml"
        path.write_text(replaced(AM15, "alpha_max_deg = 45.0", f"alpha_max_deg = {deg}"))
        assert float(cdpr_jax.load_robot(path).robot.pulley.alpha_max) == pytest.approx(math.radians(deg))
    path.write_text(replaced(AM15, "alpha_max_deg = 45.0\n", ""))  # default: no limit
    assert float(cdpr_jax.load_robot(path).robot.pulley.alpha_max) == pytest.approx(math.pi)
    path.write_text(POINT)
    assert float(cdpr_jax.load_robot(path).robot.pulley.alpha_max) == pytest.approx(math.pi)


def test_dead_length_readings_share_programs_and_agree_with_the_static_model(am15):
    """`batch` passes the rigid reading as the elastic one with `dead_rigid = 1` (a leaf): the batched
    inverse and direct models of each reading equal the unbatched ones built with the static
    `dead_length`, and the second reading compiles nothing new."""
    from cdpr_jax import batch
    from cdpr_jax.batch import direct_batch, inverse_batch

    p = np.array([[0.0, 0.0, 13.25], [1.0, -2.0, 4.0]])
    sizes = []
    for reading in ("elastic", "rigid"):
        r = dataclasses.replace(am15, dead_length=reading)
        inv = inverse_batch(r, p)
        d = direct_batch(r, inv.lengths, None, inv)
        sizes.append(batch._inverse_fn().fn._cache_size())
        for k in range(len(p)):
            inv1 = st.inverse_geometry(r, p[k])
            d1 = st.direct_geometry(r, inv1.lengths, r.E, inv1)
            np.testing.assert_allclose(inv.lengths[k], inv1.lengths, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(d.p[k], d1.p, rtol=0, atol=1e-9)
            assert d.status[k] == d1.status
    assert sizes[1] == sizes[0]  # the rigid reading reused the elastic reading's compiled inverse model
