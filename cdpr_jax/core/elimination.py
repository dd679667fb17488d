"""Small dense linear solves written out: Gaussian elimination with partial pivoting, no LAPACK call.

For the few-unknown systems of the tension distributions (`n <= 7`: the 3 or 6 rows of a structure matrix,
one more for an interior-point step) under `jax.vmap`. A vmapped `jnp.linalg.solve` is a batched LAPACK
kernel, and jaxlib 0.10's batched LAPACK kernels (`ParallelBatchMap`) were seen to deadlock the XLA CPU
runtime on 2 cores when several run at once; here the elimination is a loop over the pivots, the row
swaps and the picks of a row written as arithmetic with one-hot vectors (no gather or scatter of a
batched index under `vmap`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Float


def gauss_solve(A: Float[Array, "n n"], B: Float[Array, "n ..."]) -> Float[Array, "n ..."]:
    """`A^-1 B` by Gaussian elimination with partial pivoting (two `lax.fori_loop`s: a small program
    whatever `n`).

    Parameters:

    - `A`: the matrix (n, n); a singular one gives non-finite entries (regularise it first).
    - `B`: the right-hand side, (n,) or (n, k).

    Returns:

    - `Array`: `A^-1 B`, the shape of `B`."""
    n = A.shape[0]
    vector = B.ndim == 1
    M = jnp.concatenate([A, B[:, None] if vector else B], axis=1)
    rows = jnp.arange(n)

    def eliminate(k, M):
        e_k = (rows == k).astype(M.dtype)
        col = M[:, :n] @ e_k
        p = (rows == jnp.argmax(jnp.where(rows >= k, jnp.abs(col), -1.0))).astype(M.dtype)  # pivot row
        rk, rp = e_k @ M, p @ M
        M = M + (e_k - p)[:, None] * (rp - rk)[None, :]  # swap rows k and the pivot's
        col = col + (e_k - p) * (p @ col - e_k @ col)
        factor = jnp.where(rows > k, col / (e_k @ col), 0.0)
        return M - factor[:, None] * rp[None, :]

    M = jax.lax.fori_loop(0, n, eliminate, M)
    U, Y = M[:, :n], M[:, n:]

    def substitute(i, X):
        k = n - 1 - i
        e_k = (rows == k).astype(M.dtype)
        x_k = (e_k @ Y - (e_k @ U) @ X) / (e_k @ U @ e_k)
        return X + e_k[:, None] * x_k[None, :]

    X = jax.lax.fori_loop(0, n, substitute, jnp.zeros_like(Y))
    return X[:, 0] if vector else X


def refined_solve(G: Float[Array, "n n"], rhs: Float[Array, "n ..."], ridge, steps: int = 2
                  ) -> Float[Array, "n ..."]:
    """`G x = rhs` through `(G + ridge I)` and `steps` steps of iterative refinement: `G`'s own solution to
    round-off where `G` is regular, a consistent one where it is singular (the zero directions take
    nothing).

    Parameters:

    - `G`: the matrix (n, n), symmetric positive semi-definite in the uses here.
    - `rhs`: the right-hand side, (n,) or (n, k).
    - `ridge`: the regularisation (a scalar far below `G`'s non-zero eigenvalues).
    - `steps`: the refinement steps (static).

    Returns:

    - `Array`: `x`, the shape of `rhs`."""
    eye = jnp.eye(G.shape[0], dtype=G.dtype)
    inv = gauss_solve(G + ridge * eye, eye)  # one elimination for the solve and its refinement steps
    x = inv @ rhs
    for _ in range(steps):
        x = x + inv @ (rhs - G @ x)
    return x
