"""Small dense linear solves without LAPACK: Gaussian elimination with partial pivoting (`gauss_solve`), and
without pivoting for symmetric definite and quasi-definite systems (`solve_symmetric`, `refined_solve`).

For the few-unknown systems of the tension distributions (`n <= 7`: the 3 or 6 rows of a structure matrix,
one more for an interior-point step) under `jax.vmap`. A vmapped `jnp.linalg.solve` is a batched LAPACK
kernel, and jaxlib 0.10's batched LAPACK kernels (`ParallelBatchMap`) deadlock the XLA CPU runtime when
every worker of its pool sits in one (`core.block_arrow.pivoted_solve`). `gauss_solve` is also the design
terms' rolled solve of their `(7 m + k)`-square systems (`beyond.design`). `gauss_solve` loops over
the pivots, its row swaps and picks of a row written as arithmetic with one-hot vectors (no gather or
scatter of a batched index under `vmap`); `solve_symmetric` is written out entry by entry (fused by XLA,
the faster).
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


def solve_symmetric(A: Float[Array, "n n"], B: Float[Array, "n ..."]) -> Float[Array, "n ..."]:
    """`A^-1 B` for a symmetric positive definite or quasi-definite `A` (`[[-P, Q^T], [Q, R]]`, `P` and `R`
    positive definite: the systems of the minimum norm's Newton steps and of an interior point's reduced
    steps), whose elimination needs no pivoting: written out row by row over the (static) size, so that
    XLA fuses it (keep `n` small, the program grows as `n^2`); on 1e3 vmapped 7 x 7 systems ~6x faster
    than `gauss_solve` and ~2x than a batched LAPACK solve.

    Parameters:

    - `A`: the matrix (n, n), symmetric positive definite or quasi-definite.
    - `B`: the right-hand side, (n,) or (n, k).

    Returns:

    - `Array`: `A^-1 B`, the shape of `B`."""
    n = A.shape[0]
    vector = B.ndim == 1
    M = jnp.concatenate([A, B[:, None] if vector else B], axis=1)
    rows = [M[i] for i in range(n)]
    for k in range(n):
        for i in range(k + 1, n):
            rows[i] = rows[i] - (rows[i][k] / rows[k][k]) * rows[k]
    X = [None] * n
    for k in range(n - 1, -1, -1):
        acc = rows[k][n:]
        for j in range(k + 1, n):
            acc = acc - rows[k][j] * X[j]
        X[k] = acc / rows[k][k]
    out = jnp.stack(X)
    return out[:, 0] if vector else out


def refined_solve(G: Float[Array, "n n"], rhs: Float[Array, "n ..."], ridge, steps: int = 2
                  ) -> Float[Array, "n ..."]:
    """`G x = rhs` through `(G + ridge I)` and `steps` steps of iterative refinement: `G`'s own solution to
    round-off where `G` is regular, a consistent one where it is singular (the zero directions take
    nothing).

    Parameters:

    - `G`: the matrix (n, n), symmetric positive semi-definite (`solve_symmetric`).
    - `rhs`: the right-hand side, (n,) or (n, k).
    - `ridge`: the regularisation (a scalar far below `G`'s non-zero eigenvalues).
    - `steps`: the refinement steps (static).

    Returns:

    - `Array`: `x`, the shape of `rhs`."""
    eye = jnp.eye(G.shape[0], dtype=G.dtype)
    inv = solve_symmetric(G + ridge * eye, eye)  # one elimination for the solve and its refinement steps
    x = inv @ rhs
    for _ in range(steps):
        x = x + inv @ (rhs - G @ x)
    return x
