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

Two ways to solve:

- `solve_dense(J, f_b, f_r)`: Gaussian elimination with partial pivoting on every block (`pivoted_solve`:
  LAPACK's algorithm written in JAX, no LAPACK call, see there); any sizes.
- `factor(J, pivots)` then `solve_factored(F, f_b, f_r)` (`solve(J, f_b, f_r, pivots)` does both): Gaussian
  elimination of each `A_i` in a FIXED pivot order (`pivots`: the `(equation, unknown)` pairs in the order
  they are eliminated, static), written out entry by entry (unrolled; no LAPACK call, no pivot search, so XLA
  fuses the elimination with the code that made the blocks), and the `3 x 3` Schur complement solved by its
  adjugate (closed form; a rigid body's `6 x 6` by its 3 x 3 blocks, `inverse_6x6`). A fixed order is only as
  good as its pivots, so `factor` checks every one: `Factors.ok` is False where a pivot is smaller than
  `PIVOT_RTOL` times the largest entry of its row in `A_i` (for the Schur step: `|det S|` against the product
  of the row norms of `D` and `sum_i B_i A_i^-1 C_i`, the scale before their cancellation), or not finite; the
  caller treats such a pose as failed (the Newton solvers of `cdpr_jax.statics.equilibrium` do: the batch
  engine's retry solves it again with a pivoting solver). Measured on ~5e4 Jacobians of am15 (starts and
  roots, accessible and not, near slack): with the order of `cdpr_jax.statics.equilibrium` the relative pivots
  stay above 2e-5, the growth below 80, the backward error of the 7 x 7 solves below 1e-15 (as LAPACK's).

`solve_factored` is linear in the right-hand side `(f_b, f_r)` for fixed factors, so JAX transposes it (the
implicit adjoint's reverse mode) without a second factorisation.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

PIVOT_RTOL = 1e-10
"""`factor` flags a pose whose pivot is below this fraction of its row's scale (a nearly singular block:
the fixed order would lose more than ~10 digits there)."""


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


def _eliminate(R: list, n: int, rcond: float | None):
    """Gaussian elimination with partial pivoting of the rows `R` (entry lists, each `(..., w)`, `w >= n`: the
    entries past `n`, right-hand sides, are carried along), LAPACK's `getrf` algorithm: the first row of
    largest `|a_ik|` as pivot (`idamax`), multipliers by the pivot's reciprocal, a rank-1 update (`ger`).
    With `rcond`, a pivot at most `rcond` times the largest entry of the matrix is taken as zero: its
    column eliminates nothing. Returns `(pivots, multipliers, rows, kept)`, per step the pivot's offset
    below the diagonal and the multipliers of the rows under it, the rows after elimination (`U` and the
    right-hand sides) and, with `rcond`, which pivots were kept."""
    R = list(R)
    scale = None
    if rcond is not None:
        scale = jnp.max(jnp.stack([jnp.max(jnp.abs(r[..., :n]), -1) for r in R], -1), -1)[..., None]
    pivots, lower, kept = [], [], []
    for k in range(n):
        if k < n - 1:
            piv = jnp.argmax(jnp.stack([jnp.abs(R[i][..., k]) for i in range(k, n)], -1), axis=-1)
            row_p = R[k]
            for i in range(k + 1, n):
                row_p = jnp.where((piv == i - k)[..., None], R[i], row_p)
            for i in range(k + 1, n):
                R[i] = jnp.where((piv == i - k)[..., None], R[k], R[i])
            R[k] = row_p
            pivots.append(piv)
        p = R[k][..., k:k + 1]
        if rcond is not None:  # NaN is kept: a non-finite matrix gives a non-finite solution
            kept.append(~(jnp.abs(p) <= rcond * scale))
        if k == n - 1:
            break
        inv_p = 1.0 / p if rcond is None else jnp.where(kept[-1], 1.0 / jnp.where(kept[-1], p, 1.0), 0.0)
        lk = []
        for i in range(k + 1, n):
            lk.append(R[i][..., k:k + 1] * inv_p)
            R[i] = jnp.concatenate([R[i][..., :k + 1], R[i][..., k + 1:] - lk[-1] * R[k][..., k + 1:]], -1)
        lower.append(lk)
    return pivots, lower, R, kept


def _back_substitute(U: list, b: list, n: int, kept: list) -> Float[Array, "... n k"]:
    """`U^-1 b` (LAPACK's `trsm`), `U` the rows of `_eliminate`, `b` the right-hand side's rows; an unknown
    whose pivot was not kept takes zero."""
    X = [None] * n
    for k in range(n - 1, -1, -1):
        acc = b[k]
        for j in range(n - 1, k, -1):
            acc = acc - U[k][..., j:j + 1] * X[j]
        p = U[k][..., k:k + 1]
        X[k] = acc / p if not kept else jnp.where(kept[k], acc / jnp.where(kept[k], p, 1.0), 0.0)
    return jnp.stack(X, -2)


def pivoted_solve(A: Float[Array, "... n n"], B: Float[Array, "... n k"], rcond: float | None = None
                  ) -> Float[Array, "... n k"]:
    """`A^-1 B` over the last two axes (batched over the leading ones) by Gaussian elimination with partial
    pivoting, as LAPACK's `jnp.linalg.solve` without its call: written out entry by entry (XLA fuses it),
    for small systems (the cables' 7 x 7 blocks, a Schur complement, the tension distribution's 3 x 3 or
    6 x 6; the large dense ones take `core.lapack`). A zero pivot gives a non-finite result (as LAPACK's).
    With `rcond`: a pivot at most `rcond` times the largest entry of `A` is taken as zero, its unknown
    gets zero and its equation is left out; where `A` splits into a regular block and directions that move
    nothing (zero rows and columns), this is the minimum-norm least-squares solution, as
    `jnp.linalg.lstsq(A, B, rcond)` (an SVD).

    Why not LAPACK: jaxlib 0.10's batched LAPACK kernels split a batch of more than `2e5 / n^3` matrices
    (584 of 7 x 7) over the XLA CPU intra-op thread pool (`ParallelBatchMap`) and block their thread until
    the parts are done. The thunk runtime runs a while loop's body on that pool's workers; where every
    worker sits in such a kernel at once (two host devices on two cores, each in its own solve), nothing is
    left to run the parts and the process hangs for good."""
    n = A.shape[-1]
    M = jnp.concatenate([A, B], -1)
    _, _, R, kept = _eliminate([M[..., i, :] for i in range(n)], n, rcond)
    return _back_substitute(R, [r[..., n:] for r in R], n, kept)


def pivoted_lu(A: Float[Array, "... n n"]) -> tuple:
    """The factors of `A` by `pivoted_solve`'s elimination, for several right-hand sides in turn
    (`pivoted_lu_solve`)."""
    n = A.shape[-1]
    pivots, lower, U, _ = _eliminate([A[..., i, :] for i in range(n)], n, None)
    return pivots, lower, U


def pivoted_lu_solve(F: tuple, B: Float[Array, "... n k"]) -> Float[Array, "... n k"]:
    """`A^-1 B` from `F = pivoted_lu(A)`: `pivoted_solve(A, B)`'s swaps and updates on `B`, then its back
    substitution."""
    pivots, lower, U = F
    n = len(U)
    b = [B[..., i, :] for i in range(n)]
    for k in range(n - 1):
        b_p = b[k]
        for i in range(k + 1, n):
            b_p = jnp.where((pivots[k] == i - k)[..., None], b[i], b_p)
        for i in range(k + 1, n):
            b[i] = jnp.where((pivots[k] == i - k)[..., None], b[k], b[i])
        b[k] = b_p
        for i in range(k + 1, n):
            b[i] = b[i] - lower[k][i - k - 1] * b_p
    return _back_substitute(U, b, n, [])


def solve_dense(J: BlockArrow, f_b: Float[Array, " p"], f_r: Float[Array, "m x"]) -> tuple[
        Float[Array, " p"], Float[Array, "m x"]]:
    """`(d_b, d_r)` with `J (d_b, d_r) = (f_b, f_r)`: solves with `A_i` by partial pivoting
    (`pivoted_solve`), Schur complement on the platform unknowns (3: `pivoted_solve`; 6, a rigid body:
    `pivoted_solve` with `rcond`, exact where the Schur complement is regular, and the minimum-norm
    least-squares step where a rotation moves nothing, as in the point-mass limit `B_i = 0`). No LAPACK
    call (see `pivoted_solve`: its batched kernels hang the CPU runtime with several host devices)."""
    X = pivoted_solve(J.A, jnp.concatenate([f_r[..., None], J.C], -1))  # (m, x, 1 + p)
    u, U = X[..., 0], X[..., 1:]
    S = J.D - jnp.einsum("mij,mjk->ik", J.B, U)
    g = f_b - jnp.einsum("mij,mj->i", J.B, u)
    if S.shape[0] == 3:
        d_b = pivoted_solve(S, g[:, None])[:, 0]
    else:  # a rigid body: least squares, so that directions that move nothing (every B_i = 0) take no step
        d_b = pivoted_solve(S, g[:, None], rcond=1e-13)[:, 0]
    d_r = u - jnp.einsum("mij,j->mi", U, d_b)
    return d_b, d_r


Pivots = tuple[tuple[int, int], ...]
"""`((equation, unknown), ...)`: the pivots of the elimination of each `A_i`, in the order they are used
(a permutation of the rows and one of the columns, static)."""


class Factors(eqx.Module):
    """`factor`'s result, entry by entry (tuples of `(m,)` arrays: the elimination is unrolled): the
    multipliers and the upper triangle of each permuted `A_i`, `U_i = A_i^-1 C_i`, `B_i`, the inverse of the
    Schur complement and the pivot check."""

    lower: tuple  # lower[k][j - k - 1] (j > k): multiplier of pivot k in permuted row j
    upper: tuple  # upper[k][j - k] (j >= k): permuted row k after elimination
    U: tuple  # U[x][p]: (A_i^-1 C_i)[x, p]
    B: tuple  # B[p][x]
    S_inv: Float[Array, "p p"]
    ok: Bool[Array, ""]
    pivots: Pivots = eqx.field(static=True)


def inverse_3x3(S) -> tuple[Float[Array, "3 3"], Float[Array, ""]]:
    """`(S^-1, det S)` of a 3 x 3 matrix (nested lists of scalars) by its adjugate (closed form)."""
    (a, b, c), (d, e, f), (g, h, i) = S
    co = [[e * i - f * h, c * h - b * i, b * f - c * e],
          [f * g - d * i, a * i - c * g, c * d - a * f],
          [d * h - e * g, b * g - a * h, a * e - b * d]]
    det = a * co[0][0] + b * co[1][0] + c * co[2][0]
    return jnp.stack([jnp.stack(row) for row in co]) / det, det


def _row_norms(M) -> list:
    return [jnp.sqrt(sum(x * x for x in row)) for row in M]


def _matmul(X, Y) -> list:
    """The product of two matrices given as nested lists of scalars (unrolled)."""
    return [[sum(X[a][k] * Y[k][b] for k in range(len(Y))) for b in range(len(Y[0]))] for a in range(len(X))]


def inverse_6x6(D, BU, rtol: float = PIVOT_RTOL) -> tuple[Float[Array, "6 6"], Bool[Array, ""]]:
    """`(S^-1, ok)` of `S = D - BU` (6 x 6, nested lists of scalars: a rigid body's Schur complement, the
    force rows first) in closed form by its 3 x 3 blocks `S = [[P, Q], [R, T]]`: `P^-1` and the inverse of
    `X = T - R P^-1 Q` by their adjugates (`inverse_3x3`), then the block inverse. `ok` is each 3 x 3 step's
    determinant check of `factor` (against the row norms before the cancellation: `D`'s and `BU`'s for
    `P`, `T`'s and `R P^-1 Q`'s for `X`); it is False where a rotation moves nothing (every `B_i = 0`:
    `X` singular), and the caller's pivoting solver takes that pose."""
    S = [[D[a][b] - BU[a][b] for b in range(6)] for a in range(6)]
    P = [row[:3] for row in S[:3]]
    Q = [row[3:] for row in S[:3]]
    R = [row[:3] for row in S[3:]]
    T = [row[3:] for row in S[3:]]
    P_inv, det_p = inverse_3x3(P)
    Pi = [[P_inv[a, b] for b in range(3)] for a in range(3)]
    PiQ, RPi = _matmul(Pi, Q), _matmul(R, Pi)
    RPiQ = _matmul(R, PiQ)
    X = [[T[a][b] - RPiQ[a][b] for b in range(3)] for a in range(3)]
    X_inv, det_x = inverse_3x3(X)
    Xi = [[X_inv[a, b] for b in range(3)] for a in range(3)]
    top_right = [[-v for v in row] for row in _matmul(PiQ, Xi)]
    bottom_left = [[-v for v in row] for row in _matmul(Xi, RPi)]
    corr = _matmul(top_right, RPi)  # -P^-1 Q X^-1 R P^-1
    top_left = [[Pi[a][b] - corr[a][b] for b in range(3)] for a in range(3)]
    S_inv = jnp.stack([jnp.stack(top_left[a] + top_right[a]) for a in range(3)]
                      + [jnp.stack(bottom_left[a] + Xi[a]) for a in range(3)])
    nD, nBU = _row_norms([row[:3] for row in D[:3]]), _row_norms([row[:3] for row in BU[:3]])
    sp = [nD[a] + nBU[a] for a in range(3)]
    nT, nR = _row_norms(T), _row_norms(RPiQ)
    sx = [nT[a] + nR[a] for a in range(3)]
    ok = ((jnp.abs(det_p) >= rtol * sp[0] * sp[1] * sp[2]) & (jnp.abs(det_x) >= rtol * sx[0] * sx[1] * sx[2])
          & jnp.all(jnp.isfinite(S_inv)))
    return S_inv, ok


def factor(J: BlockArrow, pivots: Pivots, *, rtol: float = PIVOT_RTOL) -> Factors:
    """Factor `J` for `solve_factored`: each `A_i` eliminated in the fixed order `pivots`, its solves of
    `C_i`, the Schur complement's inverse (3 platform unknowns: its adjugate; 6, a rigid body:
    `inverse_6x6`); `ok` False where a pivot is tiny (see the module docstring) or not finite. Every pose
    and cable is eliminated the same way, entry by entry (the blocks are only ever read entrywise, so XLA
    fuses this with the code that made them)."""
    m, nx, _ = J.A.shape
    n_p = J.D.shape[0]
    if n_p not in (3, 6):
        raise ValueError(f"factor: the closed-form Schur solve takes 3 or 6 platform unknowns, got {n_p}")
    rows = [p[0] for p in pivots]
    cols = [p[1] for p in pivots]
    if sorted(rows) != list(range(nx)) or sorted(cols) != list(range(nx)):
        raise ValueError(f"factor: pivots {pivots} are not a permutation of the {nx} rows and columns")
    A = [[J.A[:, r, c] for c in range(nx)] for r in range(nx)]
    M = [[A[r][c] for c in cols] for r in rows]  # permuted A_i, entry by entry, each (m,)
    ok = jnp.asarray(True)
    lower, upper = [], []
    for k in range(nx):
        scale = A[rows[k]][0]
        for c in range(1, nx):
            scale = jnp.maximum(scale, jnp.abs(A[rows[k]][c]))
        p = M[k][k]
        ok = ok & jnp.all(jnp.abs(p) >= rtol * jnp.abs(scale))  # False for NaN
        inv_p = 1.0 / p
        lk = []
        for j in range(k + 1, nx):
            lk.append(M[j][k] * inv_p)
            for c in range(k + 1, nx):
                M[j][c] = M[j][c] - lk[-1] * M[k][c]
        lower.append(tuple(lk))
        upper.append(tuple(M[k][k:]))
    B = tuple(tuple(J.B[:, a, x] for x in range(nx)) for a in range(n_p))
    F = Factors(tuple(lower), tuple(upper), (), B, jnp.eye(n_p), ok, tuple(pivots))
    U = [_solve_entries(F, [J.C[:, x, a] for x in range(nx)]) for a in range(n_p)]  # U[a][x]
    BU = [[jnp.sum(sum(B[a][x] * U[b][x] for x in range(nx))) for b in range(n_p)] for a in range(n_p)]
    D = [[J.D[a, b] for b in range(n_p)] for a in range(n_p)]
    if n_p == 6:
        S_inv, ok_s = inverse_6x6(D, BU, rtol)
        ok = ok & ok_s
    else:
        S_inv, det = inverse_3x3([[D[a][b] - BU[a][b] for b in range(3)] for a in range(3)])
        # row scales before the cancellation of D against sum B A^-1 C (Hadamard: |det| <= prod of row norms)
        nD, nBU = _row_norms(D), _row_norms(BU)
        scale = [nD[a] + nBU[a] for a in range(3)]
        ok = ok & (jnp.abs(det) >= rtol * scale[0] * scale[1] * scale[2]) & jnp.all(jnp.isfinite(S_inv))
    U = tuple(tuple(U[a][x] for a in range(n_p)) for x in range(nx))
    return Factors(F.lower, F.upper, U, B, S_inv, ok, F.pivots)


def _solve_entries(F: Factors, b: list) -> list:
    """`A_i^-1 b_i` for every cable, entry lists in and out (forward then back substitution, unrolled)."""
    nx = len(F.pivots)
    c = [b[r] for r, _ in F.pivots]
    for k in range(nx):
        for j in range(k + 1, nx):
            c[j] = c[j] - F.lower[k][j - k - 1] * c[k]
    z = [None] * nx
    for k in range(nx - 1, -1, -1):
        acc = c[k]
        for j in range(k + 1, nx):
            acc = acc - F.upper[k][j - k] * z[j]
        z[k] = acc / F.upper[k][0]
    x = [None] * nx
    for k, (_, col) in enumerate(F.pivots):
        x[col] = z[k]
    return x


def solve_factored(F: Factors, f_b: Float[Array, " p"], f_r: Float[Array, "m x"]) -> tuple[
        Float[Array, " p"], Float[Array, "m x"]]:
    """`(d_b, d_r)` with `J (d_b, d_r) = (f_b, f_r)` from `F = factor(J, ...)`: linear in `(f_b, f_r)`.
    Not meaningful where `F.ok` is False: check it."""
    nx, n_p = len(F.pivots), len(F.B)
    u = _solve_entries(F, [f_r[:, x] for x in range(nx)])
    g = jnp.stack([f_b[a] - jnp.sum(sum(F.B[a][x] * u[x] for x in range(nx))) for a in range(n_p)])
    d_b = F.S_inv @ g
    d_r = jnp.stack([u[x] - sum(F.U[x][a] * d_b[a] for a in range(n_p)) for x in range(nx)], -1)
    return d_b, d_r


def solve(J: BlockArrow, f_b: Float[Array, " p"], f_r: Float[Array, "m x"], pivots: Pivots | None = None
          ) -> tuple[Float[Array, " p"], Float[Array, "m x"]]:
    """`(d_b, d_r)` with `J (d_b, d_r) = (f_b, f_r)`: `solve_factored(factor(J, pivots), ...)` with a fixed
    pivot order, or `solve_dense` (partial pivoting) where `pivots` is None. Linear in `(f_b, f_r)`."""
    if pivots is None:
        return solve_dense(J, f_b, f_r)
    return solve_factored(factor(J, pivots), f_b, f_r)
