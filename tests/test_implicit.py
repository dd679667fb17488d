"""The implicit adjoint of the direct model through the block-arrow Jacobian (`cdpr_jax.core.implicit`, wired
into `statics.direct_geometry`).

References, independent of the rule under test: the implicit function theorem with dense matrices (what
optimistix's `ImplicitAdjoint`, the path before, computes: `jax.jacfwd` of `statics.residual` and a dense
solve; `benchmarks/adjoint.py` compares with optimistix itself over thousands of rows), dense
`numpy.linalg.solve` of `BlockArrow.dense()` and of its transpose, and fourth-order central differences of
the primal solves (`batch.evaluate_batch`: the search's program, which the other test files compile).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cdpr_jax import batch
from cdpr_jax.core import implicit
from cdpr_jax.core.block_arrow import BlockArrow
from cdpr_jax.core.solvers import ONE
from cdpr_jax.core.status import Status
from cdpr_jax.statics import equilibrium as statics
from cdpr_jax.uncertainty import box as unc

POSE = (1.0, -1.0, 8.0)
POSES = [POSE, (2.0, 1.0, 11.0), (-3.0, 2.0, 5.0)]
E_SCALE = np.array([1.1, 0.9, 1.2, 0.8])  # moduli off the nominal ones
REL = 0.3  # the conftest's `ebox`: E_nom (1 +- REL)
U0 = (E_SCALE - (1 - REL)) / (2 * REL)  # the moduli E_nom * E_SCALE in the box's normalised coordinates


def test_linear_solve_and_its_transpose_match_dense():
    """`implicit.linear_solve` (custom_linear_solve over `block_arrow.solve`) and its transpose (reverse
    mode: `transposed(J)`) against numpy's dense solves of `J` and `J^T`."""
    rng = np.random.default_rng(3)
    m, nx, npl = 4, 7, 3
    J = BlockArrow(A=rng.normal(size=(m, nx, nx)) + 4 * np.eye(nx), C=rng.normal(size=(m, nx, npl)),
                   B=rng.normal(size=(m, npl, nx)), D=rng.normal(size=(npl, npl)) + 4 * np.eye(npl))
    J = jax.tree_util.tree_map(jax.device_put, J)
    Jd = np.asarray(J.dense())
    f_b, f_r = rng.normal(size=npl), rng.normal(size=(m, nx))
    flat = lambda b, r: np.concatenate([b, np.asarray(r).reshape(-1)])  # noqa: E731  (cable-major rows)
    d_b, d_r = implicit.linear_solve(J, jnp.asarray(f_b), jnp.asarray(f_r))
    np.testing.assert_allclose(flat(d_b, d_r), np.linalg.solve(Jd, flat(f_b, f_r)), rtol=1e-12, atol=1e-12)
    t_b, t_r = jax.linear_transpose(lambda b, r: implicit.linear_solve(J, b, r), f_b, f_r)(
        (jnp.asarray(f_b), jnp.asarray(f_r)))
    np.testing.assert_allclose(flat(t_b, t_r), np.linalg.solve(Jd.T, flat(f_b, f_r)), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(np.asarray(implicit.transposed(J).dense()), Jd.T, rtol=0, atol=0)




@pytest.fixture(scope="module")
def pose_case(am15):
    """At POSE of am15 with moduli off the nominal ones: `p` and its Jacobians in `(E, L, mass, exits)` by
    the new rule in forward mode (`fwd`: `jacfwd`) and reverse mode (`rev`: `jacrev`), both under `vmap`
    over three rows: POSE, its lengths 0.1 % longer, and a row that does not converge (one NaN length); and
    the reference `ref` at POSE: the implicit function theorem with dense matrices, what optimistix's
    `ImplicitAdjoint` computes (lineax's dense Jacobian of the residual in the unknowns and its LU, here
    `jax.jacfwd` of `statics.residual` and `jnp.linalg.solve`) at the root the solve returned."""
    inv = batch.inverse_batch(am15, np.asarray([POSE]))  # the other files' program (not traced eagerly)
    inv = jax.tree_util.tree_map(lambda x: jax.device_put(np.asarray(x)[0]), inv)
    E = jnp.asarray(np.asarray(am15.E) * E_SCALE)
    leaves = dict(E=E, L=inv.lengths, mass=jnp.asarray(am15.mass), exits=jnp.asarray(am15.exits))
    L0 = np.asarray(inv.lengths)
    rows = {k: jnp.stack([v] * 3) for k, v in leaves.items()}
    rows["L"] = jnp.asarray(np.stack([L0, 1.001 * L0, L0 * np.array([1.0, 1.0, 1.0, np.nan])]))

    def robot_at(E, mass, exits):
        return eqx.tree_at(lambda r: (r.mass, r.exits), am15, (mass, exits)).with_modulus(E)

    def p_new(E, L, mass, exits):
        d = statics.direct_geometry(robot_at(E, mass, exits), L, None, inv, solver=ONE.fast)
        return d.p, jax.lax.stop_gradient(d)

    @jax.jit
    def jacobians(rows):
        def one(*a):
            # one linearisation, as `grad` makes it: forward mode is its JVP, reverse mode its transpose
            p, f_jvp, d = jax.linearize(p_new, *a, has_aux=True)
            rev = jax.vmap(jax.linear_transpose(f_jvp, *a))(jnp.eye(3))
            fwd = []
            for i, x in enumerate(a):
                basis = jnp.eye(x.size).reshape(x.size, *x.shape)
                t = lambda b, i=i: f_jvp(*[b if j == i else jnp.zeros_like(z) for j, z in enumerate(a)])  # noqa: E731
                fwd.append(jnp.moveaxis(jax.vmap(t)(basis), 0, -1).reshape(3, *x.shape))
            return p, fwd, rev, statics.initial_unknowns(robot_at(a[0], a[2], a[3]), d)

        return jax.vmap(one)(*rows)

    @jax.jit
    def dense_ift(y, args):
        res = lambda y, *a: statics.residual(robot_at(a[0], a[2], a[3]), y, a[1])  # noqa: E731
        J_y = jax.jacfwd(res)(y, *args)
        J_t = jax.jacfwd(res, argnums=(1, 2, 3, 4))(y, *args)
        return [-jnp.linalg.solve(J_y, j.reshape(len(y), -1))[:3].reshape((3, *a.shape))
                for j, a in zip(J_t, args, strict=True)]

    p_rows, fwd, rev, y = jacobians(tuple(rows.values()))
    ref = dense_ift(y[0], tuple(leaves.values()))
    names = tuple(leaves)
    return dict(inv=inv, leaves=leaves, p=np.asarray(p_rows[0]), p_rows=np.asarray(p_rows),
                fwd=dict(zip(names, fwd, strict=True)), ref=dict(zip(names, ref, strict=True)),
                rev=dict(zip(names, rev, strict=True)))


@pytest.mark.parametrize("leaf", ["E", "L", "mass", "exits"])
def test_jacobians_equal_dense_implicit_function_theorem(leaf, pose_case):
    ref = np.asarray(pose_case["ref"][leaf])
    assert np.all(np.isfinite(ref)) and np.max(np.abs(ref)) > 0
    scale = np.max(np.abs(ref))
    for mode in ("fwd", "rev"):
        got = np.asarray(pose_case[mode][leaf][0])
        assert got.shape == ref.shape
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9 * scale, err_msg=f"{leaf} {mode}")


@pytest.mark.parametrize("mode", ["fwd", "rev"])
def test_failed_row_has_zero_derivatives_under_vmap(mode, pose_case):
    """Under vmap, the row that did not converge has NaN `p` and zero derivatives (optimistix's adjoint
    differentiates wherever its solve stopped: NaN here), so a gradient summed over rows in a shared leaf
    stays finite; its neighbours' Jacobians are finite, nonzero and, at POSE, the reference (above)."""
    p = pose_case["p_rows"]
    assert np.all(np.isfinite(p[:2])) and np.all(np.isnan(p[2]))
    for leaf, J in pose_case[mode].items():
        J = np.asarray(J)
        assert np.all(np.isfinite(J)), leaf
        np.testing.assert_array_equal(J[2], 0.0, err_msg=leaf)
        assert np.max(np.abs(J[1])) > 0 and not np.array_equal(J[1], J[0]), leaf


STEPS = (-2, -1, 1, 2)


def stencil(u0, h):
    """`u0` and its fourth-order stencil in every coordinate: `(1 + 4 k, k)`, rows `[u0, u0 + s h e_j]`."""
    k = len(u0)
    return np.array([u0] + [u0 + s * h * np.eye(k)[j] for j in range(k) for s in STEPS])


def central_from(values, h):
    """Central differences from `values` in `stencil` order (`values[0]` at `u0`): `(..., k)` last."""
    v = np.asarray(values)[1:].reshape(-1, len(STEPS), *np.shape(values)[1:])  # (k, 4, ...)
    d = (v[:, 0] - 8 * v[:, 1] + 8 * v[:, 2] - v[:, 3]) / (12 * np.reshape(h, (-1,) + (1,) * (v.ndim - 2)))
    return np.moveaxis(d, 0, -1)


@pytest.fixture(scope="module")
def batch_case(am15, ebox):
    """`batch.evaluate_batch` (the search's program: vmapped value_and_grad of the objective in the box's
    normalised moduli) from the inverse model's start over: at three poses, `u` and its stencil; at POSE,
    the stencils of its lengths (1 mm) at `U0`; two rows that do not converge (NaN lengths; lengths 20 %
    short of POSE's, from POSE's start); and, with the mass changed (the robot an argument: the same
    program), POSE at `U0` on the mass stencil."""
    inv = batch.inverse_batch(am15, np.asarray(POSES))
    n, k, m = len(POSES), ebox.size, am15.n_cables
    h, hL, hm = 1e-3, 1e-3, 0.5
    U = stencil(np.array([0.3, 0.7, 0.45, 0.6]), h)
    n_pose = 1 + 4 * m + 2 + 4 * k  # POSE's rows: L stencil, two failing rows, u stencil at U0
    pose = np.concatenate([np.repeat(np.arange(n), len(U)), np.zeros(n_pose, int)])
    L0 = np.asarray(inv.lengths)
    lengths = np.concatenate([L0[pose[: n * len(U)]], L0[0] + stencil(np.zeros(m), hL),
                              np.stack([np.full(m, np.nan), 0.8 * L0[0]]), np.tile(L0[0], (4 * k, 1))])
    u = np.concatenate([np.tile(U, (n, 1)), np.tile(U0, (1 + 4 * m + 2, 1)), stencil(U0, h)[1:]])
    rows = {"lengths": lengths, "warm": batch.rigid_start_batch(am15, jax.tree_util.tree_map(
        lambda x: np.asarray(x)[pose], inv)), "p_ref": np.asarray(inv.p)[pose], "u": u,
        "w": np.tile(np.asarray(unc.objective_weights()), (len(u), 1))}
    ev = batch.evaluate_batch(am15, ebox, rows)
    one = jax.tree_util.tree_map(lambda x: np.repeat(np.asarray(x)[n * len(U) : n * len(U) + 1], 4, 0), rows)
    p_mass = [batch.evaluate_batch(eqx.tree_at(lambda r: r.mass, am15, np.asarray(float(am15.mass) + s * hm)),
                                   ebox, one).p[0] for s in STEPS]
    sl = np.cumsum([0, n * len(U), 1 + 4 * m, 2, 4 * k])
    parts = [jax.tree_util.tree_map(lambda x, a=a, b=b: np.asarray(x)[a:b], ev)
             for a, b in zip(sl[:-1], sl[1:], strict=True)]
    p_E = np.concatenate([parts[1].p[:1], parts[3].p])  # stencil(U0, h) order
    return dict(u=parts[0], L=parts[1], bad=parts[2], E=p_E, mass=np.array([parts[1].p[0], *p_mass]), n=n,
                k=k, h=h, hL=hL, hm=hm, width=np.asarray(ebox.widths()), n_stencil=len(U))


def test_vmapped_gradients_with_failed_rows(batch_case):
    """Under vmap, the rows that did not converge (NaN p, zero gradient) leave their neighbours' gradients
    finite and equal to central differences of the objective."""
    c = batch_case
    bad, ev = c["bad"], c["u"]
    np.testing.assert_array_equal(bad.status, Status.NOT_CONVERGED)
    assert np.all(np.isnan(bad.p)) and np.all(bad.grad == 0.0)
    assert np.all(ev.status != Status.NOT_CONVERGED)
    v = ev.value.reshape(c["n"], c["n_stencil"])
    g = ev.grad.reshape(c["n"], c["n_stencil"], c["k"])[:, 0]
    fd = np.stack([central_from(v[i], np.full(c["k"], c["h"])) for i in range(c["n"])])
    assert np.all(np.isfinite(g)) and np.all(np.max(np.abs(fd), axis=1) > 0)
    np.testing.assert_allclose(g, fd, rtol=0, atol=1e-6 * np.max(np.abs(fd)))


def test_jacobians_equal_central_differences(batch_case, pose_case):
    """dp/dE, dp/dL and dp/dm at POSE against fourth-order central differences of the primal solves (the
    search's program, its rows at `U0`: the pose case's moduli)."""
    c = batch_case
    assert np.all(c["L"].status != Status.NOT_CONVERGED)
    np.testing.assert_allclose(c["L"].p[0], pose_case["p"], rtol=0, atol=1e-12)
    E_nom = np.asarray(pose_case["leaves"]["E"]) / E_SCALE
    fd = {"L": central_from(c["L"].p, np.full(len(E_nom), c["hL"])),
          "mass": central_from(c["mass"], np.array([c["hm"]]))[..., 0],
          "E": central_from(c["E"], np.full(len(E_nom), c["h"])) / c["width"]}  # u -> E: the box's widths
    for leaf, ref in fd.items():
        got = np.asarray(pose_case["fwd"][leaf][0])
        assert np.all(np.isfinite(ref)) and np.max(np.abs(ref)) > 0
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-6 * np.max(np.abs(ref)), err_msg=leaf)
