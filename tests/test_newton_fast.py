"""The fast Newton solve of the direct model (issue 12): the fixed-order block-arrow elimination with its
pivot check (`block_arrow.factor` / `solve_factored`) against LAPACK on the dense matrix, its transpose; the
fixed-step Newton (`solvers.FixedNewton`) against optimistix's `Newton`; the elastic start
(`statics.elastic_prediction` / `elastic_start`) against scipy on the same straight elastic cable model; the
engine's chain of retry stages (compaction) on a toy solve."""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import fsolve

import cdpr_jax
from cdpr_jax import engine
from cdpr_jax.batch import inverse_batch
from cdpr_jax.core import block_arrow as ba
from cdpr_jax.core.solvers import Dogleg, FixedNewton, Newton, Retry
from cdpr_jax.core.status import Status
from cdpr_jax.statics import equilibrium as st

ROOT = Path(__file__).resolve().parents[1]
AM15_POSES = np.array([[0.5, -1.0, 8.0], [-4.0, 2.0, 10.0], [1.0, 1.0, 12.0], [2.0, -1.0, 9.0]])
POINT_POSES = np.array([[0.5, -1.0, 8.0], [-3.0, 3.0, 7.0]])


@pytest.fixture(scope="module")
def point_robot():
    robot = cdpr_jax.load_robot(ROOT / "examples" / "am15_point_pulleys.toml").robot
    assert robot.pulley.kind == "point" and robot.dead_length == "none"
    return robot


@pytest.fixture(scope="module")
def am15_inv(am15):
    inv = inverse_batch(am15, AM15_POSES)
    assert np.all(inv.accessible)
    return inv


@pytest.fixture(scope="module")
def solve_am15(am15):
    """Single-pose jitted solves of am15 from a given start (unbatched programs compile fastest), one per
    solver: `solve_am15(solver, y0, lengths) -> (y, solved, steps)`."""
    fns = {}

    def call(solver, y0, lengths):
        if solver not in fns:
            fns[solver] = jax.jit(lambda y0, L: st.solve_unknowns(am15, L, y0, solver))
        return fns[solver](jnp.asarray(y0), jnp.asarray(lengths))

    return call


STEPS = FixedNewton(8), Newton(max_steps=8)


def _rows(inv, k):
    return jax.tree_util.tree_map(lambda x: jax.device_put(np.asarray(x)[k]), inv)


def _jacobians(robot, inv, n, root=None):
    """Block-arrow Jacobians and residuals at the rigid start of `n` poses (and at `root`, unknowns)."""
    jac = jax.jit(lambda y, L: st.block_jacobian(robot, y, L))
    out = []
    for k in range(n):
        g = _rows(inv, k)
        out.append(jac(st.initial_unknowns(robot, g), g.lengths))
    if root is not None:
        out.append(jac(jnp.asarray(root), jnp.asarray(inv.lengths[0])))
    return out


factor = jax.jit(ba.factor, static_argnums=1)
solve_factored = jax.jit(ba.solve_factored)


def _dense_solve(J, f_b, f_r):
    x = np.linalg.solve(np.asarray(J.dense()), np.concatenate([np.asarray(f_b), np.asarray(f_r).reshape(-1)]))
    return x[:3], x[3:].reshape(np.shape(f_r))


def test_fixed_order_elimination_matches_lapack(am15, am15_inv, point_robot, solve_am15):
    """`solve_factored(factor(J, pivots))` solves the dense system as LAPACK does (partial pivoting on the
    whole `(7 m + 3)^2` matrix), on am15's universal pulleys (`PIVOTS`) and on point pulleys without dead
    length (`PIVOTS_NO_DEAD`), at starts and at a root; no pivot is flagged there."""
    pinv = inverse_batch(point_robot, POINT_POSES)
    y, ok, _ = solve_am15(STEPS[0], st.initial_unknowns(am15, _rows(am15_inv, 0)), am15_inv.lengths[0])
    assert bool(ok)
    cases = [(am15, st.PIVOTS, J) for J in _jacobians(am15, am15_inv, 3, root=y)]
    cases += [(point_robot, st.PIVOTS_NO_DEAD, J) for J in _jacobians(point_robot, pinv, 2)]
    assert st.newton_pivots(am15) == st.PIVOTS and st.newton_pivots(point_robot) == st.PIVOTS_NO_DEAD
    rng = np.random.default_rng(0)
    for _, pivots, (r_b, r, J) in cases:
        F = factor(J, pivots)
        assert bool(F.ok)
        for f_b, f_r in [(r_b, r), (jnp.asarray(rng.normal(size=3)), jnp.asarray(rng.normal(size=r.shape)))]:
            d_b, d_r = solve_factored(F, f_b, f_r)
            e_b, e_r = _dense_solve(J, f_b, f_r)
            scale = max(np.max(np.abs(e_b)), np.max(np.abs(e_r)))
            np.testing.assert_allclose(np.asarray(d_b), e_b, rtol=0, atol=1e-11 * scale)
            np.testing.assert_allclose(np.asarray(d_r), e_r, rtol=0, atol=1e-11 * scale)
            # the residual of the block system itself (`matvec`) is at round-off
            g_b, g_r = J.matvec(d_b, d_r)
            np.testing.assert_allclose(np.asarray(g_r), np.asarray(f_r), atol=1e-12 * (1 + scale))
        # `solve` with pivots is the same; without, LAPACK's
        np.testing.assert_allclose(np.asarray(jax.jit(ba.solve, static_argnums=3)(J, r_b, r, pivots)[1]),
                                   np.asarray(solve_factored(F, r_b, r)[1]), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(np.asarray(ba.solve(J, r_b, r)[1]), _dense_solve(J, r_b, r)[1], atol=1e-10)


def test_tiny_or_nan_pivot_is_flagged(am15, am15_inv):
    """A pivot below `PIVOT_RTOL` times its row's scale, a NaN entry or a singular Schur complement set
    `ok` False (the Newton step is then not taken); the same Jacobian unchanged is not flagged."""
    r_b, r, J = _jacobians(am15, am15_inv, 1)[0]
    assert bool(factor(J, st.PIVOTS).ok)
    row, col = st.PIVOTS[0]  # the first pivot is an entry of A itself
    scale = float(jnp.max(jnp.abs(J.A[2, row])))
    tiny = J.A.at[2, row, col].set(1e-3 * ba.PIVOT_RTOL * scale)
    assert not bool(factor(ba.BlockArrow(tiny, J.C, J.B, J.D), st.PIVOTS).ok)
    # a cable block that is singular (two equal rows): some later pivot vanishes
    sing = J.A.at[1, 3].set(J.A[1, 0])
    assert np.linalg.cond(np.asarray(sing[1])) > 1e15
    assert not bool(factor(ba.BlockArrow(sing, J.C, J.B, J.D), st.PIVOTS).ok)
    nan = J.A.at[0, 6, 3].set(jnp.nan)
    assert not bool(factor(ba.BlockArrow(nan, J.C, J.B, J.D), st.PIVOTS).ok)
    # a platform block that makes the Schur complement singular: D = sum B A^-1 C
    F = factor(J, st.PIVOTS)
    U = np.stack([np.stack(row) for row in F.U], 0)  # (x, p, m)
    S0 = np.einsum("mij,jkm->ik", np.asarray(J.B), U)
    assert not bool(factor(ba.BlockArrow(J.A, J.C, J.B, jnp.asarray(S0)), st.PIVOTS).ok)
    with pytest.raises(ValueError, match="permutation"):
        factor(J, st.PIVOTS[:-1] + ((1, 1),))


def test_solve_factored_is_linear_and_transposes(am15, am15_inv):
    """`solve_factored` is linear in the right-hand side: JAX transposes it (the implicit adjoint's reverse
    mode) and the transpose solves the transposed dense system."""
    r_b, r, J = _jacobians(am15, am15_inv, 1)[0]
    F = factor(J, st.PIVOTS)
    rng = np.random.default_rng(1)
    c_b, c_r = jnp.asarray(rng.normal(size=3)), jnp.asarray(rng.normal(size=r.shape))
    (t_b, t_r) = jax.linear_transpose(lambda b, x: solve_factored(F, b, x), r_b, r)((c_b, c_r))
    # rows of the transposed solve in the layout of J.dense(): P, then cable by cable
    c = np.concatenate([np.asarray(c_b), np.asarray(c_r).reshape(-1)])
    t = np.linalg.solve(np.asarray(J.dense()).T, c)
    np.testing.assert_allclose(np.asarray(t_b), t[:3], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(np.asarray(t_r), t[3:].reshape(r.shape), rtol=1e-9, atol=1e-12)


def test_fixed_newton_matches_optimistix(am15, am15_inv, solve_am15):
    """`FixedNewton(k)`: the iterate, the convergence flag and the step count of optimistix's `Newton` with
    `max_steps = k` (same step, same Cauchy test), to 1e-12, at the root of the equations."""
    for k in range(len(AM15_POSES)):
        g = _rows(am15_inv, k)
        y0 = st.initial_unknowns(am15, g)
        (y, ok, n), (y_o, ok_o, n_o) = (solve_am15(s, y0, g.lengths) for s in STEPS)
        assert bool(ok) and bool(ok_o) and int(n) == int(n_o) <= 6
        np.testing.assert_allclose(np.asarray(y), np.asarray(y_o), rtol=0, atol=1e-12)
        assert float(jnp.max(jnp.abs(st.residual(am15, y, g.lengths)))) < 1e-10  # the equations hold
    # too few steps: not solved, all its steps counted
    g = _rows(am15_inv, 0)
    far = st.initial_unknowns(am15, g).at[:3].add(jnp.array([0.0, 0.0, 3.0]))  # 3 m off
    y, ok, n = solve_am15(STEPS[0], far, g.lengths)
    y_o, ok_o, n_o = solve_am15(STEPS[1], far, g.lengths)
    assert bool(ok) == bool(ok_o) and int(n) == int(n_o)
    if not bool(ok):
        assert int(n) == 8


def _reduced_model_scipy(robot, inv_row):
    """The straight elastic cable model of `statics.elastic_prediction`, solved by scipy's `fsolve` in numpy:
    unknowns `(p, T)`, balance `sum T_i u_i(p) + w - (sum w l / 2) e_z = 0`, compatibility
    `|D_i - p| - |D_i - p_0| = T_i L_T,i / EA_i`."""
    D, p0 = np.asarray(inv_row.exit), np.asarray(inv_row.p)
    EA = np.asarray(robot.E) * np.asarray(robot.area)
    wl = float(robot.linear_mass[0] * robot.g) * np.asarray(inv_row.useful_length)
    weight = np.array([0.0, 0.0, -float(robot.mass * robot.g) - 0.5 * wl.sum()])
    L_T = np.asarray(inv_row.lengths)
    l0 = np.linalg.norm(D - p0, axis=1)
    scale = float(robot.mass * robot.g)

    def eqs(x):
        p, T = x[:3], x[3:] * scale
        d = D - p
        l = np.linalg.norm(d, axis=1)
        bal = (d / l[:, None]).T @ T + weight
        return np.concatenate([bal / scale, l - l0 - T * L_T / EA])

    x = fsolve(eqs, np.concatenate([p0, np.asarray(inv_row.tension) / scale]), xtol=1e-14)
    assert np.max(np.abs(eqs(x))) < 1e-11
    return x[:3], x[3:] * scale


def test_elastic_prediction_and_start(am15, am15_inv, solve_am15):
    """`elastic_prediction`: the straight elastic cable model's `(p, T)` (scipy on the same equations; two
    sweeps are within 5e-5 relative, more converge to 1e-10); `elastic_start` starts the direct model at
    them and needs fewer Newton steps than `rigid_start`, to the same roots (1e-9 m)."""
    for k in range(len(AM15_POSES)):
        g = _rows(am15_inv, k)
        p_ref, T_ref = _reduced_model_scipy(am15, g)
        p, T = st.elastic_prediction(am15, g, sweeps=6)
        np.testing.assert_allclose(np.asarray(p), p_ref, rtol=0, atol=1e-10)
        np.testing.assert_allclose(np.asarray(T), T_ref, rtol=1e-10)
        p2, T2 = st.elastic_prediction(am15, g)
        np.testing.assert_allclose(np.asarray(T2), T_ref, rtol=5e-5)
        assert float(np.linalg.norm(np.asarray(p) - np.asarray(g.p))) > 1e-3  # the platform moves (stretch)
        w = st.elastic_start(am15, g)
        np.testing.assert_allclose(np.asarray(w.p), np.asarray(p2), atol=0)
        np.testing.assert_allclose(np.hypot(np.asarray(w.H_u), np.asarray(w.V_uD) + 0.5 * np.asarray(
            am15.linear_mass * am15.g * g.useful_length)), np.asarray(T2), rtol=1e-12)

    for k in range(len(AM15_POSES)):
        g = _rows(am15_inv, k)
        y_e, ok_e, n_e = solve_am15(STEPS[0], st.initial_unknowns(am15, st.elastic_start(am15, g)), g.lengths)
        y_r, ok_r, n_r = solve_am15(STEPS[0], st.initial_unknowns(am15, g), g.lengths)
        assert bool(ok_e) and bool(ok_r) and int(n_e) < int(n_r)
        np.testing.assert_allclose(np.asarray(y_e)[:3], np.asarray(y_r)[:3], rtol=0, atol=1e-9)


def test_elastic_start_falls_back_to_rigid(am15, am15_inv):
    """Where the prediction is not usable (here: a nearly slack cable, whose predicted tension falls below a
    tenth of the inverse model's) the start is `rigid_start`'s."""
    import equinox as eqx

    g = _rows(am15_inv, 0)
    # a far too long first cable in the prediction's compatibility: its tension collapses
    soft = eqx.tree_at(lambda r: r.E, am15, am15.E.at[0].set(am15.E[0] * 1e-4))
    _, T = st.elastic_prediction(soft, g)
    assert float(T[0]) < 0.1 * float(g.tension[0])
    w, base = st.elastic_start(soft, g), st.rigid_start(soft, g)
    for a, b in zip(jax.tree_util.tree_leaves(w), jax.tree_util.tree_leaves(base), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


# ------------------------------------------------------------------------ the engine's chain of stages


class _Out(NamedTuple):
    y: jax.Array
    id: jax.Array
    status: jax.Array
    failures: jax.Array


class _Chain:
    """`make_fn` of a toy: solver `s` "converges" the rows with `a <= limit[s]`; records the rows it saw."""

    def __init__(self, limits):
        self.limits, self.seen = limits, {}

    def __call__(self, solver):
        limit = self.limits[solver]

        def fn(shared, rows):
            self.seen.setdefault(solver, []).append(np.asarray(rows["id"]))
            ok = rows["a"] <= limit
            return _Out(jnp.where(ok, rows["a"] * shared, -1.0), rows["id"],
                        jnp.where(ok, Status.CONVERGED, Status.NOT_CONVERGED).astype(jnp.int32),
                        (~ok).astype(jnp.int32))

        return fn


def test_retry_chain_compacts_the_batch():
    """`Retry(fast, Retry(newton, dogleg))`: each stage sees only the rows the previous ones left failed;
    the Newton-type retry runs in calls of the normal (bucketed) cap (of `SMALL` rows where that holds
    them), the Dogleg one in `RETRY_ROWS` calls; rows no stage solves keep the first result."""
    n, cap = 600, 512
    fast, more, last = FixedNewton(4), Newton(max_steps=12), Dogleg()
    rng = np.random.default_rng(2)
    rows = {"a": rng.uniform(0, 1, n), "id": np.arange(n)}
    toy = _Chain({fast: 0.7, more: 0.95, last: 0.98})
    out = engine.solve_rows(toy, 2.0, rows, strategy=Retry(fast, Retry(more, last)), cap=cap, sharding=None)
    a = rows["a"]
    seen = {s: np.concatenate(v) for s, v in toy.seen.items()}
    assert set(seen[fast].tolist()) == set(range(n))
    assert set(seen[more].tolist()) == set(np.flatnonzero(a > 0.7).tolist())
    assert set(seen[last].tolist()) == set(np.flatnonzero(a > 0.95).tolist())
    n_more = int(np.sum(a > 0.7))
    assert [len(s) for s in toy.seen[more]] == [engine.bucket_size(n_more, cap)]  # one bucketed call
    assert all(len(s) == engine.RETRY_ROWS for s in toy.seen[last])
    solved = a <= 0.98
    np.testing.assert_allclose(out.y[solved], 2.0 * a[solved])
    np.testing.assert_array_equal(out.y[~solved], -1.0)
    np.testing.assert_array_equal(out.status[~solved], Status.NOT_CONVERGED)
    np.testing.assert_array_equal(out.id, rows["id"])
    assert Retry(fast, Retry(more, last)).stages == (fast, more, last)


def test_small_calls_take_lapack_large_ones_the_fixed_order(am15):
    """The call policy's choice of elimination (`solvers.COMPILE_ROWS`): a call of at most 256 rows runs the
    program with LAPACK's partial pivoting, a larger one the fixed-order elimination; both give the same
    equilibria (the step is the same linear solve), to round-off."""
    from cdpr_jax.batch import direct_batch
    from cdpr_jax.core.solvers import COMPILE_ROWS, MAPS
    from cdpr_jax.engine import programs

    rng = np.random.default_rng(3)
    n = COMPILE_ROWS + 44
    P = np.column_stack([rng.uniform(-3, 3, n), rng.uniform(-3, 3, n), rng.uniform(4, 12, n)])
    inv = inverse_batch(am15, P, cap=2 * COMPILE_ROWS)
    small = direct_batch(am15, inv.lengths, None, inv, cap=COMPILE_ROWS)  # calls of 256 rows
    large = direct_batch(am15, inv.lengths, None, inv, cap=2 * COMPILE_ROWS)  # one call of 512
    made = {s for name, s in programs.built() if name == "direct"}
    fast = MAPS.fast.program()[0]
    assert fast.for_rows(COMPILE_ROWS).lapack and not fast.for_rows(COMPILE_ROWS + 1).lapack
    assert {fast.for_rows(COMPILE_ROWS), fast.for_rows(2 * COMPILE_ROWS)} <= made
    np.testing.assert_array_equal(small.status, large.status)
    ok = small.status == Status.CONVERGED
    assert ok.sum() > n // 2  # the rest: poses outside the accessible workspace, the same in both
    np.testing.assert_allclose(small.p[ok], large.p[ok], rtol=0, atol=1e-10)
