"""Irvine's elastic catenary (`cdpr_jax.cable.catenary`) against independent computations.

References: scipy quadrature of the elastic cable equations `dx/ds = H/T (1 + T/EA)`,
`dz/ds = V(s)/T (1 + T/EA)`, `V(s) = V_A + w s`, closed forms for the straight elastic cable and the
inextensible catenary, central finite differences, and for the inverse problem (`forces`) Irvine's span
equations solved in mpmath at 30 digits.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import mpmath
import numpy as np
import pytest
from scipy.integrate import quad

import cdpr_jax  # float64
from cdpr_jax.cable.catenary import CatenarySolution, forces, profile, span, stiffness

span_v = jax.jit(jax.vmap(span))
forces_v = jax.jit(jax.vmap(forces))
span_j = jax.jit(span)
forces_j = jax.jit(forces)


def quad_span(H, V_A, L, EA, w, s_end=None):
    """Numerical quadrature of the elastic cable equations (numpy / scipy only)."""
    s_end = L if s_end is None else s_end

    def T(s):
        return math.hypot(H, V_A + w * s)

    pts = []
    if w > 0 and 0.0 < -V_A / w < s_end:
        s0 = -V_A / w  # lowest point: H/T peaks with width H/w there
        pts = [s0 - k * H / w for k in (1e3, 30.0, 1.0)] + [s0] + [s0 + k * H / w for k in (1.0, 30.0, 1e3)]
        pts = sorted(p for p in pts if 0.0 < p < s_end)
    edges = [0.0, *pts, s_end]
    X = Z = 0.0
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        X += quad(lambda s: H / T(s) + H / EA, a, b, epsabs=1e-16 * L, epsrel=2e-14, limit=200)[0]
        Z += quad(lambda s: (V_A + w * s) / T(s) + (V_A + w * s) / EA, a, b, epsabs=1e-16 * L, epsrel=2e-14,
                  limit=200)[0]
    return X, Z


def random_cases(n_per_regime: int = 20, seed: int = 0) -> dict[str, np.ndarray]:
    """Rows `(H, V_A, L, EA, w)` in six regimes."""
    rng = np.random.default_rng(seed)
    out = {}
    n = n_per_regime

    def base():
        L = rng.uniform(0.5, 50.0, n)
        EA = 10 ** rng.uniform(4.0, 8.0, n)
        w = 10 ** rng.uniform(-1.0, 1.5, n)
        return L, EA, w

    L, EA, w = base()  # general: sagging to moderately taut, both signs of V_A
    out["general"] = np.stack([w * L * 10 ** rng.uniform(-1.5, 1.5, n), w * L * rng.uniform(-2.0, 1.0, n),
                               L, EA, w], 1)
    L, EA, w = base()  # near vertical, lowest point inside, above or below the segment
    H = w * L * 10 ** rng.uniform(-6.0, -2.0, n)
    out["near_vertical"] = np.stack([H, w * L * rng.uniform(-2.0, 1.0, n), L, EA, w], 1)
    L, EA, w = base()  # near taut: tensions >> w L, any direction
    T = w * L * 10 ** rng.uniform(2.0, 4.0, n)
    th = rng.uniform(-1.5, 1.5, n)
    out["near_taut"] = np.stack([T * np.cos(th), T * np.sin(th) - 0.5 * w * L, L, EA, w], 1)
    L, EA, _ = base()  # tiny weight: w L / T ~ 1e-10
    T = 10 ** rng.uniform(0.0, 4.0, n)
    th = rng.uniform(-1.5, 1.5, n)
    w = 1e-10 * T / L
    out["tiny_w"] = np.stack([T * np.cos(th), T * np.sin(th), L, EA, w], 1)
    L, EA, w = base()  # slack: V_A < 0 < V_B
    out["slack"] = np.stack([w * L * 10 ** rng.uniform(-3.0, 0.5, n), -w * L * rng.uniform(0.01, 0.99, n),
                             L, EA, w], 1)
    # accuracy-paper dead length: ~15 m, steel cable (EA = 102.2 GPa x 7.1675e-6 m^2, 0.03 kg/m), taut and
    # within 1e-6 .. 1e-2 rad of vertical
    T = rng.uniform(510.0, 5150.0, n)
    th = 0.5 * np.pi - 10 ** rng.uniform(-6.0, -2.0, n)
    L, w = rng.uniform(14.0, 16.0, n), np.full(n, 0.03 * 9.81)
    EA = np.full(n, 102.2e9 * 7.1675e-6)
    out["paper_dead_length"] = np.stack([T * np.cos(th), T * np.sin(th) - w * L, L, EA, w], 1)
    return out


CASES = random_cases()


@pytest.fixture(scope="module")
def quad_reference():
    return {k: np.array([quad_span(*row) for row in c]) for k, c in CASES.items()}


@pytest.mark.parametrize("regime", list(CASES))
def test_span_matches_quadrature(regime, quad_reference):
    c = CASES[regime]
    X, Z = span_v(*c.T)
    ref = quad_reference[regime]
    L = c[:, 2]
    for got, want in ((np.asarray(X), ref[:, 0]), (np.asarray(Z), ref[:, 1])):
        err = np.abs(got - want)
        worst = np.max(err / (np.abs(want) + 1e-4 * L))
        assert np.all(err <= 1e-9 * np.abs(want) + 1e-13 * L), (regime, worst)


def test_span_relative_accuracy_near_vertical(quad_reference):
    """X ~ H log(1/H) -> 0: its relative error stays small even for H / (w L) = 1e-6."""
    c = CASES["near_vertical"]
    X, _ = span_v(*c.T)
    ref = quad_reference["near_vertical"][:, 0]
    assert np.all(np.abs(np.asarray(X) - ref) <= 1e-10 * ref)


def test_straight_elastic_limit_w_zero():
    rng = np.random.default_rng(1)
    for _ in range(20):
        H, V = rng.uniform(0.0, 100.0), rng.uniform(-100, 100)
        L, EA = rng.uniform(1, 20), 10 ** rng.uniform(3, 7)
        T = math.hypot(H, V)
        X, Z = span_j(H, V, L, EA, 0.0)
        np.testing.assert_allclose([X, Z], [H * L * (1 / EA + 1 / T), V * L * (1 / EA + 1 / T)], rtol=1e-14,
                                   atol=1e-14 * L)
        # smooth in w: a tiny weight changes the span by O(w L / T)
        X2, Z2 = span_j(H, V, L, EA, 1e-9 * T / L)
        assert abs(X2 - X) <= 1e-8 * L and abs(Z2 - Z) <= 1e-8 * L
    # horizontal weightless cable, and vertical ones: no NaN
    np.testing.assert_allclose(span(5.0, 0.0, 2.0, 1e3, 0.0), [2.0 * (1 + 5e-3), 0.0], rtol=1e-15)
    np.testing.assert_allclose(span(0.0, 5.0, 2.0, 1e3, 0.0), [0.0, 2.0 * (1 + 5e-3)], rtol=1e-15)


def test_inextensible_limit():
    rng = np.random.default_rng(2)
    for _ in range(20):
        H, V_A, L, w = rng.uniform(0.5, 50), rng.uniform(-30, 10), rng.uniform(1, 20), rng.uniform(0.5, 3)
        V_B = V_A + w * L
        Xc = H / w * (math.asinh(V_B / H) - math.asinh(V_A / H))
        Zc = (math.hypot(H, V_B) - math.hypot(H, V_A)) / w
        np.testing.assert_allclose(span_j(H, V_A, L, jnp.inf, w), [Xc, Zc], rtol=1e-12, atol=1e-12 * L)
        X, Z = span_j(H, V_A, L, 1e12, w)
        np.testing.assert_allclose([X, Z], [Xc, Zc], rtol=1e-9, atol=1e-9 * L)


def test_vertical_hanging_cable():
    """H = 0: X = 0 and Z is the stretched length of a hanging cable (elastic term L (V_A + V_B) / (2 EA))."""
    L, EA, w = 10.0, 1e4, 2.0
    for V_A in (0.0, 3.0, -5.0):
        V_B = V_A + w * L
        X, Z = span(0.0, V_A, L, EA, w)
        T_A, T_B = abs(V_A), abs(V_B)
        assert X == 0.0
        np.testing.assert_allclose(Z, L * (V_A + V_B) / (2 * EA) + (T_B - T_A) / w, rtol=1e-14)
    X, Z = span(1e-9, 3.0, L, EA, w)  # continuous at H -> 0
    np.testing.assert_allclose(Z, L + L * (2 * 3.0 + w * L) / (2 * EA), rtol=1e-14)
    assert 0 < X < 1e-8 * L


def test_profile_matches_quadrature():
    H, V_A, L, EA, w = 3.0, -7.0, 12.0, 5e3, 1.5
    x, z = profile(H, V_A, L, EA, w, 7)
    s = np.linspace(0, L, 7)
    ref = np.array([quad_span(H, V_A, L, EA, w, s_end=si) for si in s])
    np.testing.assert_allclose(np.stack([x, z], 1), ref, rtol=1e-10, atol=1e-12 * L)
    np.testing.assert_allclose([x[-1], z[-1]], span(H, V_A, L, EA, w), rtol=1e-15)


@pytest.fixture(scope="module")
def all_cases():
    c = np.concatenate(list(CASES.values()))
    # forces needs X > 0 (H > 0); keep H / (w L) >= 1e-5 for the round trip
    return c[c[:, 0] >= 1e-5 * c[:, 2] * c[:, 4]]


def test_span_then_forces_recovers_forces(all_cases):
    c = all_cases
    X, Z = span_v(*c.T)
    sol = forces_v(X, Z, c[:, 2], c[:, 3], c[:, 4])
    assert np.all(sol.converged)
    assert np.all(np.asarray(sol.residual) <= 1e-9 * c[:, 2])
    K = jax.vmap(stiffness)(*c.T)
    # the forces are determined to (stiffness) x (round-off in the span)
    tol = 1e-8 * (np.linalg.norm(np.asarray(K), axis=(1, 2)) * c[:, 2] * 1e-6 + np.hypot(c[:, 0], c[:, 1]))
    np.testing.assert_array_less(np.abs(np.asarray(sol.H) - c[:, 0]), tol)
    np.testing.assert_array_less(np.abs(np.asarray(sol.V_A) - c[:, 1]), tol)
    dV = np.asarray(sol.V_B) - np.asarray(sol.V_A)
    assert np.all(np.abs(dV - c[:, 2] * c[:, 4]) <= 1e-14 * c[:, 2] * c[:, 4] + 1e-15 * np.abs(sol.V_A))


def test_forces_then_span_round_trip():
    rng = np.random.default_rng(3)
    n = 60
    L = rng.uniform(1.0, 30.0, n)
    EA = 10 ** rng.uniform(4.0, 7.0, n)
    w = 10 ** rng.uniform(-1.0, 1.0, n)
    ang = rng.uniform(-1.5695, 1.5695, n)  # up to 0.1 deg from vertical
    chord = L * np.concatenate([10 ** rng.uniform(-2.0, 0.0, n // 2), rng.uniform(1.0, 1.01, n - n // 2)])
    X, Z = chord * np.cos(ang), chord * np.sin(ang)
    sol = forces_v(X, Z, L, EA, w)
    assert np.all(sol.converged), np.asarray(sol.iterations)[~np.asarray(sol.converged)]
    Xs, Zs = span_v(sol.H, sol.V_A, L, EA, w)
    assert np.all(np.abs(np.asarray(Xs) - X) <= 1e-9 * L)
    assert np.all(np.abs(np.asarray(Zs) - Z) <= 1e-9 * L)
    assert np.all(np.asarray(sol.H) > 0)


def test_taut_cases_take_few_iterations():
    rng = np.random.default_rng(4)
    n = 40
    L = rng.uniform(1.0, 30.0, n)
    EA = 10 ** rng.uniform(5.0, 7.0, n)
    w = rng.uniform(0.1, 1.0, n)
    ang = rng.uniform(-1.4, 1.4, n)
    chord = L * (1 + 10 ** rng.uniform(-3.0, -1.5, n))  # strain 1e-3 .. 3e-2: T >> w L
    sol = forces_v(chord * np.cos(ang), chord * np.sin(ang), L, EA, w)
    assert np.all(sol.converged)
    assert int(np.max(sol.iterations)) <= 8, np.asarray(sol.iterations)


def test_jit_vmap_equals_loop():
    c = CASES["general"][:8]
    X, Z = span_v(*c.T)
    for i, row in enumerate(c):
        np.testing.assert_allclose(span_j(*row), [X[i], Z[i]], rtol=1e-14, atol=1e-15 * row[2])
    sol = forces_v(X, Z, c[:, 2], c[:, 3], c[:, 4])
    for i in range(len(c)):
        si = forces_j(X[i], Z[i], *c[i, 2:])
        assert isinstance(si, CatenarySolution)
        np.testing.assert_allclose([si.H, si.V_A, si.V_B], [sol.H[i], sol.V_A[i], sol.V_B[i]], rtol=1e-12,
                                   atol=1e-12 * abs(float(sol.V_B[i])))
        assert bool(si.converged) == bool(sol.converged[i])


def _HVB(X, Z, L, EA, w):
    s = forces(X, Z, L, EA, w)
    return jnp.stack([s.H, s.V_B])


def _HVA(X, Z, L, EA, w):
    s = forces(X, Z, L, EA, w)
    return jnp.stack([s.H, s.V_A])


_forces_j = jax.jit(_HVB)
_HVA_j = jax.jit(_HVA)
_jac_XZ = jax.jit(jax.jacfwd(_HVB, argnums=(0, 1)))
_jac_L_EA = jax.jit(jax.jacrev(_HVA, argnums=(2, 3)))


def richardson_fd(f, x, h):
    """Central difference with one Richardson step (error O(h^4))."""
    d1 = (f(x + h) - f(x - h)) / (2 * h)
    d2 = (f(x + h / 2) - f(x - h / 2)) / h
    return (4 * d2 - d1) / 3


STIFF_CASES = [
    (30.0, -10.0, 10.0, 1e5, 2.0),  # slack
    (500.0, 200.0, 5.0, 1e5, 1.0),  # taut
    (0.5, 3.0, 8.0, 1e4, 1.0),  # near vertical
    (2.0, -1.0, 4.0, 1e3, 0.5),
    (1e-3, -6.0, 8.0, 1e5, 1.0),  # near vertical, lowest point inside
]


@pytest.mark.parametrize("case", STIFF_CASES)
def test_stiffness_matches_fd_of_forces(case):
    H, V_A, L, EA, w = case
    X, Z = (float(v) for v in span(*case))
    K = np.asarray(stiffness(*case))
    h = 1e-5 * math.hypot(X, Z)
    fd = np.stack([richardson_fd(lambda x: np.asarray(_forces_j(x, Z, L, EA, w)), X, h),
                   richardson_fd(lambda z: np.asarray(_forces_j(X, z, L, EA, w)), Z, h)], 1)
    np.testing.assert_allclose(K, fd, rtol=1e-6, atol=1e-8 * np.abs(K).max())
    np.testing.assert_allclose(K, K.T, rtol=1e-9, atol=1e-12 * np.abs(K).max())
    # autodiff of forces (implicit adjoint) agrees with the inverse jacobian of span
    J = np.stack(_jac_XZ(X, Z, L, EA, w), 1)
    np.testing.assert_allclose(J, K, rtol=1e-8, atol=1e-10 * np.abs(K).max())


@pytest.mark.parametrize("case", STIFF_CASES)
def test_forces_gradient_wrt_L_and_EA(case):
    _, _, L, EA, w = case
    X, Z = (float(v) for v in span(*case))
    gL, gEA = (np.asarray(g) for g in _jac_L_EA(X, Z, L, EA, w))
    fdL = richardson_fd(lambda v: np.asarray(_HVA_j(X, Z, v, EA, w)), L, 1e-6 * L)
    fdEA = richardson_fd(lambda v: np.asarray(_HVA_j(X, Z, L, v, w)), EA, 1e-2 * EA)  # nearly linear in 1/EA
    np.testing.assert_allclose(gL, fdL, rtol=1e-6, atol=1e-8 * np.abs(fdL).max())
    np.testing.assert_allclose(gEA, fdEA, rtol=1e-6, atol=1e-8 * np.abs(fdEA).max())


def test_finite_gradients_at_w_zero_and_small_H():
    gw = jax.grad(lambda w: span(3.0, 2.0, 10.0, 1e4, w)[0])(0.0)
    assert np.isfinite(gw)
    Xp, Xm = span(3.0, 2.0, 10.0, 1e4, 1e-6)[0], span(3.0, 2.0, 10.0, 1e4, -1e-6)[0]
    np.testing.assert_allclose(gw, (Xp - Xm) / 2e-6, rtol=1e-6)
    gH = jax.grad(lambda H: span(H, 3.0, 10.0, 1e4, 1.0)[0])(0.0)
    assert np.isfinite(gH)
    for args in ((1e-7, -3.0, 10.0, 1e4, 1.0), (2.0, 0.0, 10.0, 1e4, 0.0), (2.0, -5.0, 10.0, 1e4, 1.0)):
        g = jax.grad(lambda *a: sum(span(*a)), argnums=(0, 1, 2, 3, 4))(*args)
        assert all(np.isfinite(v) for v in g)


# --- the inverse problem against mpmath (Irvine's equations at 30 digits): near-taut elastic cables ---


def _irvine_mp(H, V_A, L, EA, w):
    """Irvine's span `(X, Z)`, its jacobian in `(H, V_A)` and `Phi = int_0^L T + T^2 / (2 EA) ds` in mpmath.

    The module docstring's direct forms (`asinh(V_B / H) - asinh(V_A / H)`, `T_B - T_A`), none of its
    cancellation-free rewrites: the working precision absorbs the cancellation. `Phi` (the complementary
    energy) is convex in `(H > 0, V_A)` with gradient `(X, Z)`, so the span `(X, Z)` is reached at the unique
    minimum of `Phi - H X - V_A Z`.
    """
    V_B = V_A + w * L
    T_A, T_B = mpmath.hypot(H, V_A), mpmath.hypot(H, V_B)
    dasinh = mpmath.asinh(V_B / H) - mpmath.asinh(V_A / H)
    X = H * L / EA + H / w * dasinh
    Z = (V_B**2 - V_A**2) / (2 * w * EA) + (T_B - T_A) / w
    c = H / w * (1 / T_B - 1 / T_A)
    J = [[L / EA + dasinh / w - (V_B / T_B - V_A / T_A) / w, c], [c, L / EA + (V_B / T_B - V_A / T_A) / w]]
    phi = ((V_B * T_B - V_A * T_A + H * H * dasinh) / (2 * w)
           + (H * H * L + (V_B**3 - V_A**3) / (3 * w)) / (2 * EA))
    return X, Z, J, phi


def mp_forces(X, Z, L, EA, w, dps=30):
    """`(H, V_A)` for the span, to `dps` digits: `mpmath.findroot` on Irvine's span equations.

    Its start comes from Newton on the convex `Phi - H X - V_A Z` with Armijo backtracking (globally
    convergent, from the straight cable along the chord at tension `max(w L, EA (chord / L - 1))`), at
    `dps + 20` digits so that the energy's differences are resolved.
    """
    with mpmath.workdps(dps + 20):
        X, Z, L, EA, w = (mpmath.mpf(float(v)) for v in (X, Z, L, EA, w))
        chord = mpmath.hypot(X, Z)
        T = max(w * L, EA * (chord / L - 1))
        H, V = T * X / chord, T * Z / chord - w * L / 2
        Xc, Zc, J, phi = _irvine_mp(H, V, L, EA, w)
        psi = phi - H * X - V * Z
        for _ in range(300):
            gx, gz = Xc - X, Zc - Z
            if max(abs(gx), abs(gz)) < mpmath.mpf(10) ** -12 * L:
                break
            a, b, d = J[0][0], J[0][1], J[1][1]
            det = a * d - b * b
            dH, dV = -(d * gx - b * gz) / det, -(a * gz - b * gx) / det
            slope = gx * dH + gz * dV
            t = mpmath.mpf(1)
            while True:
                Hn, Vn = H + t * dH, V + t * dV
                if Hn > 0:
                    Xn, Zn, Jn, phin = _irvine_mp(Hn, Vn, L, EA, w)
                    psin = phin - Hn * X - Vn * Z
                    if psin <= psi + mpmath.mpf(10) ** -4 * t * slope:
                        break
                t /= 2
                assert t > 1e-30
            H, V, Xc, Zc, J, psi = Hn, Vn, Xn, Zn, Jn, psin
        else:
            raise AssertionError("reference Newton did not converge")
    with mpmath.workdps(dps):
        X, Z, L, EA, w = (mpmath.mpf(float(v)) for v in (X, Z, L, EA, w))

        def residual(h, v):
            xc, zc, _, _ = _irvine_mp(h, v, L, EA, w)
            return [xc - X, zc - Z]

        H, V = mpmath.findroot(residual, (mpmath.mpf(H), mpmath.mpf(V)),
                               J=lambda h, v: _irvine_mp(h, v, L, EA, w)[2], tol=mpmath.mpf(10) ** -44 * L**2)
        assert max(abs(r) for r in residual(H, V)) <= mpmath.mpf(10) ** -20 * L
        return float(H), float(V)


def mpmath_sweep(n: int = 50, seed: int = 7) -> tuple[np.ndarray, np.ndarray]:
    """Spans `(X, Z, L, EA, w)` in 3 x 2 regimes of `n`, and their tags.

    chord / L: slack (0.3 .. 0.999), near taut (1 - 1e-7 .. 1 - 1e-3), slightly stretched (1 + 1e-7 ..
    1 + 3e-3); direction: inclined (up to 80 deg either way) or near vertical (1e-6 .. 1e-2 rad from it,
    up or down); L 0.3 .. 50 m, EA 1e5 .. 1e9 N, w 0.03 .. 30 N/m (light to heavy).
    """
    rng = np.random.default_rng(seed)
    rows, tags = [], []
    ratios = {"slack": lambda: rng.uniform(0.3, 0.999, n),
              "near_taut": lambda: 1 - 10 ** rng.uniform(-7, -3, n),
              "stretched": lambda: 1 + 10 ** rng.uniform(-7, -2.5, n)}
    for regime, ratio in ratios.items():
        for direction in ("inclined", "vertical"):
            L = 10 ** rng.uniform(-0.5, 1.7, n)
            EA = 10 ** rng.uniform(5.0, 9.0, n)
            w = 10 ** rng.uniform(-1.5, 1.5, n)
            chord = ratio() * L
            if direction == "inclined":
                th = rng.uniform(-1.4, 1.4, n)
            else:
                th = rng.choice([-1.0, 1.0], n) * (0.5 * np.pi - 10 ** rng.uniform(-6.0, -2.0, n))
            rows.append(np.stack([chord * np.cos(th), chord * np.sin(th), L, EA, w], 1))
            tags += [f"{regime}/{direction}"] * n
    return np.concatenate(rows), np.array(tags)


def assert_matches_mpmath(c, sol, ref, tags=None, rtol=1e-8):
    """Every solve converged, `H` to `rtol` relative, `V_A` to `rtol` of the largest end tension."""
    H, V_A = np.asarray(sol.H), np.asarray(sol.V_A)
    H_ref, V_ref = ref[:, 0], ref[:, 1]
    T_ref = np.maximum(np.hypot(H_ref, V_ref), np.hypot(H_ref, V_ref + c[:, 2] * c[:, 4]))
    err_H = np.abs(H - H_ref) / H_ref
    err_V = np.abs(V_A - V_ref) / T_ref
    conv = np.asarray(sol.converged)
    bad = ~conv | ~(err_H <= rtol) | ~(err_V <= rtol)
    where = [] if tags is None else sorted(set(tags[bad]))
    assert not np.any(bad), (f"{np.sum(~conv)} not converged, {np.sum(bad)} bad of {len(c)}", where,
                             c[bad][:5], np.nanmax(err_H), np.nanmax(err_V))
    return err_H, err_V


def test_forces_matches_mpmath_sweep():
    """Slack, near-taut, slightly stretched; inclined and near vertical; light to heavy; EA 1e5 .. 1e9 N."""
    c, tags = mpmath_sweep()
    ref = np.array([mp_forces(*row) for row in c])
    sol = forces_v(*c.T)
    assert_matches_mpmath(c, sol, ref, tags)
    # a vmapped batch costs its slowest solve: no solve runs on (to max_steps, stalled on round-off)
    assert int(np.max(sol.iterations)) <= 20, np.asarray(sol.iterations)


def test_forces_issue_example():
    """A 3-4-5 span at the unstrained length of an am15 cable: tension set by the sag, not the stretch."""
    sol = forces_j(3.0, 4.0, 5.0, 732518.5, 0.2943)
    H_ref, V_ref = mp_forces(3.0, 4.0, 5.0, 732518.5, 0.2943)
    assert bool(sol.converged)
    np.testing.assert_allclose([sol.H, sol.V_A], [17.2557528, 22.276939], rtol=2e-8)
    np.testing.assert_allclose([sol.H, sol.V_A], [H_ref, V_ref], rtol=1e-10)
    np.testing.assert_allclose(sol.V_B, V_ref + 0.2943 * 5.0, rtol=1e-10)


def test_forces_am15_cables():
    """The am15 preset's cable (E, area, linear mass, g) over spans like its cables': from an exit corner
    (15 m up) to a platform point inside the frame, both ways round, at chord / L - 1 from -1e-3 to the
    strain at its maximum tension (about 7e-3), the near-taut band 1e-7 .. 1e-4 included."""
    robot = cdpr_jax.load_robot("am15").robot
    EA = float(robot.E[0] * robot.area[0])
    w = float(robot.linear_mass[0] * robot.g)
    rng = np.random.default_rng(15)
    n = 64
    exit_ = np.asarray(robot.exits)[rng.integers(0, 4, n)]
    point = np.stack([rng.uniform(-6.0, 6.0, n), rng.uniform(-6.0, 6.0, n), rng.uniform(1.0, 13.0, n)], 1)
    X = np.hypot(*(point - exit_)[:, :2].T)
    Z = (point - exit_)[:, 2] * rng.choice([-1.0, 1.0], n)  # exit at A (Z < 0) or at B
    strain = np.concatenate([-10 ** rng.uniform(-7.0, -3.0, n // 2),
                             10 ** rng.uniform(-7.0, np.log10(float(robot.tension_max[0]) / EA), n // 2)])
    L = np.hypot(X, Z) / (1.0 + strain)
    c = np.stack([X, Z, L, np.full(n, EA), np.full(n, w)], 1)
    ref = np.array([mp_forces(*row) for row in c])
    sol = forces_v(*c.T)
    assert_matches_mpmath(c, sol, ref)
    assert int(np.max(sol.iterations)) <= 12, np.asarray(sol.iterations)


@pytest.mark.parametrize("bad", [dict(EA=-1e5), dict(w=-0.29), dict(L=0.0), dict(X=-3.0), dict(EA=np.nan)])
def test_forces_refuses_non_physical_inputs(bad):
    """A negative stiffness or weight, a zero length or a negative span has no catenary: a clear error
    when the inputs have values (the audit's `forces(3, 4, 5.1, -1e5, 0.29)` returned converged=True)."""
    args = dict(X=3.0, Z=4.0, L=5.1, EA=1e5, w=0.29) | bad
    with pytest.raises(ValueError, match=next(iter(bad))):
        forces(**args)


def test_forces_flags_non_physical_traced_inputs():
    """Under `jit` the inputs have no value: the solution is then flagged, never converged."""
    sol = jax.jit(forces)(3.0, 4.0, 5.1, -1e5, 0.29)
    assert not bool(sol.converged)
    assert bool(jax.jit(forces)(3.0, 4.0, 5.1, 1e5, 0.29).converged)
