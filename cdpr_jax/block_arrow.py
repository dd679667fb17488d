"""Block-arrow linear systems: the Jacobian structure of the direct geometrico-catenary model (accuracy paper,
Eq. 20) and its solves.

The unknowns of one pose are the platform's coordinates `P` (3 for a point mass; 6 for a platform with an
orientation) and, per cable i, `n_x` cable unknowns `x_i` (7 today: `beta, h_u, v_u, L_u, h_d, v_d, L_d`).
Cable i's equations depend on `P` and on its own `x_i` only, and the platform's balance on `P` and every
`x_i`, so the Jacobian is a block arrow:

    [ D    B_1  B_2 ... B_m ]   [dP ]   [f_b]
    [ C_1  A_1              ]   [dx_1]  [f_1]
    [ C_2       A_2         ] . [dx_2] = [f_2]
    [ ...            ...    ]   [ ...]  [...]
    [ C_m            A_m    ]   [dx_m]  [f_m]

with `A_i = dr_i / dx_i` (n_x, n_x), `C_i = dr_i / dP` (n_x, n_P), `B_i = dr_b / dx_i` (n_P, n_x) and
`D = dr_b / dP` (n_P, n_P). It is solved by eliminating every `x_i` (per-cable solves with `A_i`) and the
Schur complement `S = D - sum_i B_i A_i^-1 C_i` on `P`: `O(m n_x^3)` instead of `O((m n_x)^3)`.

`solve` is linear in the right-hand side `(f_b, f_r)` for fixed blocks, so JAX transposes it (the implicit
adjoint's reverse mode) without a second factorisation.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float


class BlockArrow(eqx.Module):
    """The blocks of a block-arrow matrix (see the module docstring); `m` cables, `x` unknowns per cable,
    `p` platform unknowns."""

    A: Float[Array, "m x x"]  # dr_i / dx_i
    C: Float[Array, "m x p"]  # dr_i / dP
    B: Float[Array, "m p x"]  # dr_b / dx_i
    D: Float[Array, "p p"]  # dr_b / dP

    def matvec(self, d_b: Float[Array, " p"], d_r: Float[Array, "m x"]) -> tuple[Float[Array, " p"],
                                                                                 Float[Array, "m x"]]:
        """`J (d_b, d_r)`: the product with a vector in the same layout."""
        f_b = self.D @ d_b + jnp.einsum("mij,mj->i", self.B, d_r)
        f_r = jnp.einsum("mij,mj->mi", self.A, d_r) + jnp.einsum("mij,j->mi", self.C, d_b)
        return f_b, f_r

    def dense(self) -> Float[Array, "n n"]:
        """The dense `(p + m x)^2` matrix, unknowns ordered `P, x_1, ..., x_m` (for tests)."""
        m, nx, _ = self.A.shape
        top = jnp.concatenate([self.D, jnp.transpose(self.B, (1, 0, 2)).reshape(self.D.shape[0], m * nx)], 1)
        rows = []
        for i in range(m):
            blocks = [self.C[i]] + [self.A[i] if j == i else jnp.zeros((nx, nx)) for j in range(m)]
            rows.append(jnp.concatenate(blocks, 1))
        return jnp.concatenate([top, *rows], 0)


def solve(J: BlockArrow, f_b: Float[Array, " p"], f_r: Float[Array, "m x"]) -> tuple[Float[Array, " p"],
                                                                                    Float[Array, "m x"]]:
    """`(d_b, d_r)` with `J (d_b, d_r) = (f_b, f_r)`: per-cable solves with `A_i`, Schur complement on `P`."""
    X = jnp.linalg.solve(J.A, jnp.concatenate([f_r[..., None], J.C], -1))  # (m, x, 1 + p)
    u, U = X[..., 0], X[..., 1:]
    S = J.D - jnp.einsum("mij,mjk->ik", J.B, U)
    d_b = jnp.linalg.solve(S, f_b - jnp.einsum("mij,mj->i", J.B, u))
    d_r = u - jnp.einsum("mij,j->mi", U, d_b)
    return d_b, d_r
