"""`core.elimination`: the LAPACK-free small solves against numpy, vmapped, and free of LAPACK calls."""

import jax
import jax.numpy as jnp
import numpy as np

import cdpr_jax  # noqa: F401  (float64 on)
from cdpr_jax.core.elimination import gauss_solve, refined_solve, solve_symmetric


def _hlo(fn, *args):
    return jax.jit(jax.vmap(fn)).lower(*args).as_text().lower()


def test_solves_match_numpy_and_call_no_lapack():
    rng = np.random.default_rng(0)
    A = rng.normal(size=(64, 7, 7))
    A[:, 0, 0] = 0.0  # a zero leading entry: only pivoting gets past it
    B = rng.normal(size=(64, 7, 3))
    b = B[..., 0]
    np.testing.assert_allclose(jax.vmap(gauss_solve)(A, B), np.linalg.solve(A, B), rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(jax.vmap(gauss_solve)(A, b), np.linalg.solve(A, b[..., None])[..., 0],
                               rtol=1e-9, atol=1e-10)
    # symmetric positive definite, and quasi-definite [[P, Q^T], [Q, -R]] (the interior point's systems)
    G = A @ np.swapaxes(A, 1, 2) + np.eye(7)
    Q = np.concatenate([np.concatenate([G[:, :5, :5], A[:, :5, 5:]], 2),
                        np.concatenate([np.swapaxes(A[:, :5, 5:], 1, 2), -G[:, 5:, 5:]], 2)], 1)
    for S in (G, Q):
        x = jax.vmap(solve_symmetric)(S, B)
        np.testing.assert_allclose(x, np.linalg.solve(S, B), rtol=1e-9, atol=1e-10)
    # refined: a singular positive semi-definite G with a consistent right-hand side, solved exactly
    Wr = rng.normal(size=(64, 3, 8))
    Wr[:, 2] = 0.0  # rank 2 (a rigid body's vanishing moment rows)
    Gs = Wr @ np.swapaxes(Wr, 1, 2)
    rhs = np.einsum("bij,bj->bi", Gs, rng.normal(size=(64, 3)))
    x = jax.vmap(lambda G, r: refined_solve(G, r, 1e-12 * jnp.trace(G) / 3 + 1e-300))(Gs, rhs)
    np.testing.assert_allclose(np.einsum("bij,bj->bi", Gs, x), rhs, rtol=0, atol=1e-9 * np.abs(rhs).max())
    for fn, args in ((gauss_solve, (A, B)), (solve_symmetric, (G, B))):
        text = _hlo(fn, *args)
        assert "lapack" not in text and "getrf" not in text and "custom_call" not in text
