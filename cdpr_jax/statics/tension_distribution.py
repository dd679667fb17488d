"""Tension distribution: `min ||tau||_2` subject to `W tau = f` and `tau_min <= tau <= tau_max`.

(Accuracy paper Eq. 10 with the tension window of Eq. 12; dynamics paper: initial tensions `T_i0` at the
static equilibrium.) The problem is a strictly convex QP. Its dual is a smooth concave function of the
three multipliers `lam` with `tau(lam) = clip(W^T lam, tau_min, tau_max)`; we solve the dual optimality
condition `W clip(W^T lam) = f` by a semismooth Newton method with a backtracking line search on the dual
objective, which is exact for any number of cables `m >= 3` (it terminates on the active set). The
start is the unconstrained minimum-norm solution, so a pose whose minimum-norm tensions already lie in
the window takes no iteration. Gradients come from one differentiable re-solve of the KKT system on the
converged active set (the iterations are not differentiated). A pose with no feasible tensions is
flagged (`feasible=False`); the returned `tau` is then not a solution and must not be used as one.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from ..core.block_arrow import pivoted_lu, pivoted_lu_solve, pivoted_solve


class TensionDistribution(eqx.Module):
    tau: Float[Array, " m"]
    feasible: Bool[Array, ""]
    residual: Float[Array, ""]
    iterations: Array


# one compiled program for a concrete call (`jax.jit`), not one per operation
@functools.partial(jax.jit, static_argnames=("max_iter", "tol"))
def distribute_tensions(
    W: Float[Array, "n m"],
    f: Float[Array, " n"],
    tau_min: Float[Array, " m"],
    tau_max: Float[Array, " m"],
    *,
    max_iter: int = 50,
    tol: float = 1e-10,
) -> TensionDistribution:
    """Minimum-norm tensions with `W tau = f` inside the window (see module docstring).

    Parameters:

    - `W`: the structure (wrench) matrix (n, m): column `i` the wrench of a unit tension in cable `i`
      (n = 3 for a point-mass platform), any m >= n.
    - `f`: the wrench the cables must balance (n,), N.
    - `tau_min`, `tau_max`: the tension window (m,), N.
    - `max_iter`: the most semismooth Newton iterations (default 50).
    - `tol`: the stopping test `|W tau - f| <= tol * max(|f|, 1)` of the iterations (default 1e-10).

    Returns:

    - `TensionDistribution`: the tensions `tau` (m,), N; `feasible` (the residual below `1e-8 max(|f|,
      1)`: tensions in the window balance `f`; where False, `tau` is not a solution and must not be used
      as one), the `residual` `|W tau - f|` (N) and the `iterations` taken."""
    W0, f0, lo0, hi0 = (jax.lax.stop_gradient(x) for x in (W, f, tau_min, tau_max))
    lam, k = _dual_newton(W0, f0, lo0, hi0, max_iter, tol)
    # Differentiable re-solve on the converged active set (implicit function theorem of the KKT system):
    # the loop itself is not differentiated.
    s = W0.T @ lam
    free = jax.lax.stop_gradient((s > lo0) & (s < hi0))
    fixed = jnp.where(s <= lo0, tau_min, tau_max)
    scale = jnp.maximum(jnp.linalg.norm(f0), 1.0)
    # the free cables' tensions `W_f^T lam_f` with `(W_f W_f^T) lam_f = f - W tau_fixed`, consistent once the
    # loop has converged; `W_f W_f^T` is singular where fewer than n cables are free or W has less than full
    # rank (a rigid body with every B_i = 0: the moment rows vanish), so it is solved with a tiny
    # regularisation and two refinement steps (exact to round-off on the consistent system: the tensions
    # are unique even where the multipliers are not)
    Wf = W * free
    lam_f = _refined_solve(Wf @ W.T, f - W @ jnp.where(free, 0.0, fixed), _ridge(W0), steps=2)
    tau = jnp.where(free, W.T @ lam_f, fixed)
    converged = jnp.linalg.norm(W0 @ jnp.clip(W0.T @ lam, lo0, hi0) - f0) <= tol * scale
    tau = jnp.where(converged & jnp.all(jnp.isfinite(tau)), tau, jnp.clip(W.T @ lam, tau_min, tau_max))
    r = jnp.linalg.norm(W @ tau - f)
    return TensionDistribution(tau=tau, feasible=r <= 1e-8 * scale, residual=r, iterations=k)


def _refined_solve(G, rhs, ridge, steps: int):
    """`G x = rhs` by `(G + ridge I)` and `steps` refinement steps: `G`'s own solution to round-off where it
    is regular, and a consistent one where it is singular (the zero directions take nothing). One
    factorisation by partial pivoting, without LAPACK's call (`core.block_arrow.pivoted_lu`: its batched
    kernels hang the CPU runtime with several host devices)."""
    F = pivoted_lu(G + ridge * jnp.eye(G.shape[0], dtype=G.dtype))
    x = pivoted_lu_solve(F, rhs[:, None])[:, 0]
    for _ in range(steps):
        x = x + pivoted_lu_solve(F, (rhs - G @ x)[:, None])[:, 0]
    return x


def _ridge(W):
    """A regularisation far below `W W^T`'s eigenvalues (1e-12 of their mean): it only lifts the zero ones."""
    n = W.shape[0]
    return 1e-12 * jnp.trace(W @ W.T) / n + 1e-300


def _dual_newton(W, f, tau_min, tau_max, max_iter, tol):
    """Semismooth Newton on `W clip(W^T lam) = f` with a backtracking line search on the dual."""
    n = W.shape[0]
    scale = jnp.maximum(jnp.linalg.norm(f), 1.0)
    eye = jnp.eye(n)
    reg = 1e-6 * jnp.trace(W @ W.T) / n

    def tau_of(lam):
        return jnp.clip(W.T @ lam, tau_min, tau_max)

    def dual(lam):  # minus the concave dual: -(min over the box of 1/2|tau|^2 - lam.(W tau - f))
        t = tau_of(lam)
        return -(0.5 * t @ t - lam @ (W @ t - f))

    def res(lam):
        return W @ tau_of(lam) - f

    def body(carry):
        lam, k = carry
        s = W.T @ lam
        free = ((s > tau_min) & (s < tau_max)).astype(W.dtype)
        # Levenberg-style regularisation when fewer than n cables are free (J is then singular)
        J = (W * free) @ W.T + jnp.where(jnp.sum(free) < n, reg, 1e-14 * reg) * eye
        step = pivoted_solve(J, -res(lam)[:, None])[:, 0]  # partial pivoting, no LAPACK call
        q0 = dual(lam)

        def ls_cond(c):
            a, _ = c
            return (dual(lam + a * step) > q0 + 1e-14 * jnp.abs(q0)) & (a > 1e-8)

        a, _ = jax.lax.while_loop(ls_cond, lambda c: (0.5 * c[0], c[1]), (1.0, 0))
        return lam + a * step, k + 1

    def cond(carry):
        lam, k = carry
        return (jnp.linalg.norm(res(lam)) > tol * scale) & (k < max_iter)

    lam0 = _refined_solve(W @ W.T, f, _ridge(W), steps=1)
    return jax.lax.while_loop(cond, body, (lam0, 0))
