"""Implicit differentiation of a root of block-arrow equations (the implicit function theorem on the direct
model's Eq. 20, accuracy paper Sec. 2.2), with the block-arrow Jacobian instead of a dense one.

For equations `r(y; theta) = 0` solved for `y*(theta)` (`theta`: the robot's float leaves and the
lengths), `dy* = -J^-1 (dr/dtheta . dtheta)` with `J = dr/dy` at `y*`. `implicit_root` wraps a solve with
that derivative rule (`equinox.filter_custom_jvp`):

- the primal is the solve alone: its derivatives are never traced (the rule calls it on primal values,
  so optimistix's own `ImplicitAdjoint` never builds its dense `(7m+3)^2` Jacobian and LU);
- the tangent is ONE `jax.jvp` of the residual in `(robot, lengths)` at fixed `y*`, then one
  `block_arrow.solve` with the block-arrow Jacobian at `y*` (per-cable 7x7 solves and a 3x3 Schur
  complement). Both are linear in the tangents for fixed `y*`, so JAX transposes them for reverse mode
  (`grad`, `value_and_grad`: the same blocks, transposed) and batches them for `jacfwd` and `vmap`;
- integer outputs (`solved`, `steps`) and the start `y0` get no tangent (a root does not depend on where
  its solve started);
- a root that was not found (not `solved`, its residual above `root_tol`, or non-finite) gets a ZERO
  tangent, with the residual linearised at the start and an identity Jacobian instead, so that no NaN or
  inf of a failed row reaches any derivative: under `vmap` a failed row never poisons its neighbours,
  nor a gradient summed over rows (optimistix's adjoint, by contrast, differentiates whatever point the
  solve stopped at). Callers mask the failed rows' values themselves (`statics.equilibrium`: NaN).

Layouts are the block arrow's: the residual is `(r_b (p,), r (m, x))` as `block_arrow.BlockArrow` orders
its rows (flat: `r_b` then `r` row by row), and `y` is flat, `y = (y_b, x_1 ... x_m unknown-major)`:
`concatenate([y_b, y_r.T.ravel()])` (`block_unknowns`), the layout of `statics`' unknowns.
"""

from __future__ import annotations

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
from jaxtyping import Array, Bool, Float, Int

from . import block_arrow
from .block_arrow import BlockArrow

ROOT_TOL = 1e-12
"""Residual (max-norm) below which an unsolved root still counts as a root (a solve that stalled on
round-off: the rule of `statics.equilibrium`)."""


def block_unknowns(d_b: Float[Array, " p"], d_r: Float[Array, "m x"]) -> Float[Array, " n"]:
    """A block-arrow vector `(d_b, d_r)` in the flat unknown layout: `d_b`, then unknown-major over cables."""
    return jnp.concatenate([d_b, d_r.T.reshape(-1)])


def _identity_like(J: BlockArrow) -> BlockArrow:
    m, nx, _ = J.A.shape
    return BlockArrow(
        A=jnp.broadcast_to(jnp.eye(nx, dtype=J.A.dtype), J.A.shape),
        C=jnp.zeros_like(J.C),
        B=jnp.zeros_like(J.B),
        D=jnp.eye(J.D.shape[0], dtype=J.D.dtype),
    )


def transposed(J: BlockArrow) -> BlockArrow:
    """`J^T`, itself a block arrow: `A_i^T`, `C_i' = B_i^T`, `B_i' = C_i^T`, `D^T`."""
    return BlockArrow(A=jnp.swapaxes(J.A, -1, -2), C=jnp.swapaxes(J.B, -1, -2), B=jnp.swapaxes(J.C, -1, -2),
                      D=J.D.T)


def linear_solve(J: BlockArrow, f_b: Float[Array, " p"], f_r: Float[Array, "m x"]):
    """`block_arrow.solve(J, f_b, f_r)` declared linear in `(f_b, f_r)` (`jax.lax.custom_linear_solve`):
    reverse mode solves with `transposed(J)`, never differentiates the elimination itself."""
    Jt = transposed(J)
    return jax.lax.custom_linear_solve(
        lambda v: J.matvec(*v),
        (f_b, f_r),
        solve=lambda _, b: block_arrow.solve(J, *b),
        transpose_solve=lambda _, b: block_arrow.solve(Jt, *b),
    )


def _is_none(x) -> bool:
    return x is None


@eqx.filter_custom_jvp
def _root(robot, lengths, y0, *, solve, jacobian, residual, root_tol):
    del jacobian, residual, root_tol
    return solve(robot, lengths, y0)


@_root.def_jvp
def _root_jvp(primals, tangents, *, solve, jacobian, residual, root_tol):
    robot, lengths, y0 = primals
    t_robot, t_lengths, _ = tangents  # the start's tangent is dropped
    y, solved, steps = solve(robot, lengths, y0)
    t_args = (t_robot, t_lengths)
    if not jtu.tree_leaves(t_args):  # nothing differentiated (symbolic zeros)
        return (y, solved, steps), (None, None, None)
    r_b, r, J = jacobian(robot, y, lengths)
    res = jnp.maximum(jnp.max(jnp.abs(r_b)), jnp.max(jnp.abs(r)))
    ok = (solved | (res <= root_tol)) & jnp.all(jnp.isfinite(y)) & jnp.isfinite(res)
    # a failed row: identity blocks and the start as the linearisation point (finite partials), tangent 0
    J = jtu.tree_map(lambda a, b: jnp.where(ok, a, b), J, _identity_like(J))
    y_lin = jnp.where(ok, y, y0)

    mask = jtu.tree_map(lambda t: t is not None, t_args, is_leaf=_is_none)
    diff, rest = eqx.partition((robot, lengths), mask)

    def f(d):
        rob, L = eqx.combine(d, rest)
        return residual(rob, y_lin, L)

    _, df = jax.jvp(f, (diff,), (t_args,))
    n_b = r_b.shape[0]
    dr_b, dr = df[:n_b], df[n_b:].reshape(r.shape)
    dr_b, dr = jnp.where(ok, dr_b, 0.0), jnp.where(ok, dr, 0.0)
    d_b, d_r = linear_solve(J, -dr_b, -dr)
    dy = jnp.where(ok, block_unknowns(d_b, d_r), 0.0)
    return (y, solved, steps), (dy, None, None)


def _residual_of(jacobian):
    def residual(robot, y, lengths):
        r_b, r, _ = jacobian(robot, y, lengths)
        return jnp.concatenate([r_b, r.reshape(-1)])

    return residual


def implicit_root(
    solve: Callable,
    jacobian: Callable,
    y0: Float[Array, " n"],
    robot,
    lengths: Float[Array, " m"],
    *,
    residual: Callable | None = None,
    root_tol: float = ROOT_TOL,
) -> tuple[Float[Array, " n"], Bool[Array, ""], Int[Array, ""]]:
    """`solve(robot, lengths, y0) -> (y, solved, steps)`, differentiable in `robot` and `lengths` by the
    implicit function theorem with the block-arrow Jacobian (module docstring).

    `jacobian(robot, y, lengths) -> (r_b, r, BlockArrow)`: the residual and its block-arrow Jacobian in `y`
    (e.g. `statics.block_jacobian`); `residual(robot, y, lengths) -> (p + m x,)`: the same residual alone,
    its rows flattened (`r_b`, then cable by cable: `statics.residual`), for the one `jax.jvp` in
    `(robot, lengths)` (default: `jacobian`'s first two outputs; its unused blocks are dead code under
    `jit`). The derivative
    of a root that was not found is 0 (`root_tol`: see `ROOT_TOL`).
    """
    residual = _residual_of(jacobian) if residual is None else residual
    return _root(robot, lengths, y0, solve=solve, jacobian=jacobian, residual=residual, root_tol=root_tol)
