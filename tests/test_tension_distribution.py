"""Tension distribution `min |tau|` s.t. `W tau = f`, `lo <= tau <= hi` against scipy and KKT certificates."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import linprog, minimize

import cdpr_jax  # noqa: F401  (float64 on)
from cdpr_jax.statics.tension_distribution import distribute_tensions

MG = 3000.0  # N, weight of the platform: f = -w = (0, 0, m g)
F = np.array([0.0, 0.0, MG])
solve = jax.jit(distribute_tensions)


def wrench(exits, p):
    d = exits - p
    return (d / np.linalg.norm(d, axis=1, keepdims=True)).T


def random_robot(rng, m):
    angles = np.sort(rng.uniform(0, 2 * np.pi / m, m) + 2 * np.pi * np.arange(m) / m)
    radius = rng.uniform(40.0, 60.0, m)
    exits = np.stack([radius * np.cos(angles), radius * np.sin(angles), rng.uniform(40.0, 50.0, m)], axis=1)
    p = np.array([*rng.uniform(-10.0, 10.0, 2), rng.uniform(0.0, 20.0)])
    return exits, p


def box_feasible(W, f, lo, hi):
    """Is there any tau in the box with W tau = f? (LP, scipy HiGHS)"""
    r = linprog(np.zeros(W.shape[1]), A_eq=W, b_eq=f, bounds=list(zip(lo, hi, strict=True)), method="highs")
    return r.status == 0


def scipy_reference(W, f, lo, hi):
    """SLSQP, then polished on its active set (exact equality-constrained QP on the free cables)."""
    m = W.shape[1]
    x0 = np.clip(np.linalg.pinv(W) @ f, lo, hi)
    r = minimize(lambda t: 0.5 * t @ t, x0, jac=lambda t: t, method="SLSQP",
                 bounds=list(zip(lo, hi, strict=True)),
                 constraints=[{"type": "eq", "fun": lambda t: W @ t - f, "jac": lambda t: W}],
                 options={"ftol": 1e-16, "maxiter": 1000})
    tau = r.x
    tol = 1e-6 * np.max(hi)
    at_lo, at_hi = tau <= lo + tol, tau >= hi - tol
    free = ~(at_lo | at_hi)
    fixed = np.where(at_lo, lo, np.where(at_hi, hi, 0.0))
    if free.sum() >= 3:
        Wf = W[:, free]
        tau = fixed.copy()
        tau[free] = Wf.T @ np.linalg.solve(Wf @ Wf.T, f - W[:, ~free] @ fixed[~free])
    assert m == tau.size
    return tau


def kkt_certificate(W, f, lo, hi, tau, tol=1e-7):
    """Convex QP: tau is optimal iff it is feasible and some lam gives tau_free = (W^T lam)_free,
    (W^T lam)_i <= lo_i where tau_i = lo_i and (W^T lam)_i >= hi_i where tau_i = hi_i (an LP in lam)."""
    scale = np.max(hi)
    assert np.all(tau >= lo - tol * scale) and np.all(tau <= hi + tol * scale)
    assert np.linalg.norm(W @ tau - f) <= 1e-8 * np.linalg.norm(f)
    eps = 1e-9 * scale
    at_lo, at_hi = tau <= lo + eps, tau >= hi - eps
    free = ~(at_lo | at_hi)
    A_ub = np.concatenate([W[:, at_lo].T, -W[:, at_hi].T])
    b_ub = np.concatenate([lo[at_lo], -hi[at_hi]]) + tol * scale
    r = linprog(np.zeros(3), A_ub=A_ub if A_ub.size else None, b_ub=b_ub if A_ub.size else None,
                A_eq=W[:, free].T if free.any() else None, b_eq=tau[free] if free.any() else None,
                bounds=[(None, None)] * 3, method="highs")
    # equality rows are met to HiGHS's primal tolerance; check them ourselves
    assert r.status == 0, "no multipliers certify optimality"
    np.testing.assert_allclose(W[:, free].T @ r.x, tau[free], rtol=0, atol=1e-6 * scale)
    return int(at_lo.sum()), int(at_hi.sum())


def random_feasible_cases(seed, m, n):
    rng = np.random.default_rng(seed)
    cases = []
    while len(cases) < n:
        exits, p = random_robot(rng, m)
        W = wrench(exits, p)
        t_mn = np.linalg.pinv(W) @ F
        if np.max(t_mn) <= 0:
            continue
        # a window that cuts into the minimum-norm solution from below (and sometimes from above)
        med = np.median(t_mn)
        lo = np.full(m, max(0.0, rng.uniform(t_mn.min(), med)))
        hi = np.full(m, rng.uniform(0.5 * (med + t_mn.max()), 1.1 * t_mn.max()))
        if box_feasible(W, F, lo, hi):
            cases.append((W, lo, hi))
    return cases


@pytest.mark.parametrize("m,seed", [(4, 1), (6, 2), (8, 3)])
def test_against_scipy_on_random_feasible_cases(m, seed):
    n_active = n_both = 0
    for W, lo, hi in random_feasible_cases(seed, m, 7):
        td = solve(jnp.asarray(W), jnp.asarray(F), jnp.asarray(lo), jnp.asarray(hi))
        tau = np.asarray(td.tau)
        assert bool(td.feasible)
        ref = scipy_reference(W, F, lo, hi)
        np.testing.assert_allclose(tau, ref, rtol=1e-8, atol=1e-8 * np.max(np.abs(ref)))
        n_lo, n_hi = kkt_certificate(W, F, lo, hi, tau)
        n_active += (n_lo + n_hi) > 0
        n_both += (n_lo > 0) and (n_hi > 0)
    assert n_active >= 5  # the window does bite in most cases ...
    assert n_both >= (1 if m >= 6 else 0)  # ... at both ends in some (rare with 4 cables)


def test_unconstrained_optimum_inside_window_is_min_norm():
    rng = np.random.default_rng(7)
    for m in (4, 6, 8):
        exits, p = random_robot(rng, m)
        W = wrench(exits, p)
        t_mn = np.linalg.pinv(W) @ F
        if np.min(t_mn) <= 0:
            continue
        td = solve(jnp.asarray(W), jnp.asarray(F), jnp.zeros(m), jnp.full(m, 1e6))
        np.testing.assert_allclose(np.asarray(td.tau), t_mn, rtol=1e-10)
        assert bool(td.feasible) and int(td.iterations) == 0


def test_three_cables_is_exact_inverse():
    rng = np.random.default_rng(11)
    done = 0
    while done < 5:
        exits, p = random_robot(rng, 3)
        W = wrench(exits, p)
        t = np.linalg.solve(W, F)
        if np.min(t) <= 0:
            continue
        td = solve(jnp.asarray(W), jnp.asarray(F), jnp.zeros(3), jnp.full(3, 1e5))
        np.testing.assert_allclose(np.asarray(td.tau), t, rtol=1e-12)
        assert bool(td.feasible)
        # a window excluding the unique solution makes it infeasible
        td = solve(jnp.asarray(W), jnp.asarray(F), jnp.zeros(3), jnp.full(3, 0.99 * np.max(t)))
        assert not bool(td.feasible)
        done += 1


@pytest.mark.parametrize("m", [4, 6, 8])
def test_infeasible_cases_are_flagged(m):
    rng = np.random.default_rng(100 + m)
    exits, p = random_robot(rng, m)
    W = wrench(exits, p)
    hi_big = np.full(m, 1e5)
    # 1. window too narrow to hold the weight
    assert not box_feasible(W, F, np.zeros(m), np.full(m, 10.0))
    td = solve(jnp.asarray(W), jnp.asarray(F), jnp.zeros(m), jnp.full(m, 10.0))
    assert not bool(td.feasible) and float(td.residual) > 1.0
    # 2. a window that is a single point, far from balancing the weight
    td = solve(jnp.asarray(W), jnp.asarray(F), jnp.full(m, 1000.0), jnp.full(m, 1000.0))
    assert not box_feasible(W, F, np.full(m, 1000.0), np.full(m, 1000.0))
    assert not bool(td.feasible)
    # 3. weight outside the cone of the cables: platform above every exit, every cable pulls down
    W_up = wrench(exits, np.array([0.0, 0.0, 60.0]))
    assert np.all(W_up[2] < 0)
    td = solve(jnp.asarray(W_up), jnp.asarray(F), jnp.zeros(m), jnp.asarray(hi_big))
    assert not bool(td.feasible)
    # 4. a nearly horizontal force: every cable has u_z > 0.25, so the cone excludes it
    assert np.all(W[2] > 0.25 * np.linalg.norm(W[:2], axis=0))
    f_side = np.array([10 * MG, 0.0, 0.01 * MG])
    assert not box_feasible(W, f_side, np.zeros(m), np.full(m, 1e7))
    td = solve(jnp.asarray(W), jnp.asarray(f_side), jnp.zeros(m), jnp.full(m, 1e7))
    assert not bool(td.feasible)


@pytest.mark.parametrize("m", [4, 8])
def test_infeasible_cases_stop_on_a_farkas_certificate(m):
    """The dual Newton stops early where its multipliers prove infeasibility (`y.f > max_box y.W tau`),
    instead of running to `max_iter` (50); the infeasibility is linprog's."""
    rng = np.random.default_rng(200 + m)
    exits, p = random_robot(rng, m)
    W = wrench(exits, p)
    W_up = wrench(exits, np.array([0.0, 0.0, 60.0]))
    for Wc, f, lo, hi in ((W, F, np.zeros(m), np.full(m, 10.0)), (W_up, F, np.zeros(m), np.full(m, 1e5))):
        assert not box_feasible(Wc, f, lo, hi)
        td = solve(jnp.asarray(Wc), jnp.asarray(f), jnp.asarray(lo), jnp.asarray(hi))
        assert not bool(td.feasible) and int(td.iterations) < 50
