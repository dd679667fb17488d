"""The static stiffness of the full model at an equilibrium (beyond the papers: the direct geometrico-catenary
model's Jacobian, acc. Eq. 14-20, with every cable sagging, elastic and wrapped on its pulley).

At fixed unstrained lengths `L_T` the direct model's equations are `r(q, x) = 0`, `q` the platform unknowns
(the point mass's `p`; a rigid body's `p` and rotation vector `phi`) and `x_i` each cable's seven unknowns.
The platform rows are the balance `r_b = (sum_i pull_i + weight) / (m g)` (and the moments), the cable rows
say that cable i's catenaries, sheave and length fit the pose. Moving the platform by `dq` while every cable
stays in its own equilibrium (`dx_i = -A_i^-1 C_i dq`) changes the balance by the Schur complement of the
block-arrow Jacobian (`core.block_arrow`):

    S = D - sum_i B_i A_i^-1 C_i = d r_b / d q,    K = -m g S,

so `K dq` is the restoring wrench, `-d(sum pull)`: the Cartesian stiffness (N/m; on a rigid body also N/rad,
N m/m, N m/rad). It includes the axial elasticity, the sag (the catenary's flexibility) and the geometric
stiffness of the tensions. A rigid body's rotation is the small rotation `dtheta` in the base frame
(`exp([dtheta]x) R`, as `dynamics.rigid_body.mass_matrix`): `dtheta = J_l(phi) dphi`, so the rotation
columns are those in `phi` times `J_l^-1`. The frictionless model is conservative, so `K` is symmetric up to
the solve's round-off (`asymmetry`); the eigenvalues are those of its symmetric part, rotations and
moments measured with a length `rho` (`scale`) so that all are in N/m. The least stiff direction is the
eigenvector of the smallest: where the platform gives most under a load.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from ..core import block_arrow
from ..core.lapack import rowwise
from ..model.pose import left_jacobian, log_rotation
from ..model.robot import Robot
from .equilibrium import DirectGeometry, block_jacobian


class Stiffness(eqx.Module):
    """`matrix` K (k, k) (k = 3 or 6: N/m; a rigid body's rotation columns per rad, moment rows in N m);
    `eigenvalues` (k,), ascending, of the symmetric part with rotations times `rho` and moments over `rho`
    (N/m); `least_stiff` (k,), the unit eigenvector of the smallest, in those scaled coordinates;
    `asymmetry` `|K - K^T| / |K|` (max norms, scaled); `frequency_hz` the lowest natural frequency of the
    platform on its cables, `sqrt(w2) / 2 pi` for the smallest `w2` of `K phi = w2 M phi` (`M`:
    `Robot.mass_matrix`; NaN for a rigid body without an inertia; 0 where `K` is not positive definite:
    the pose is statically unstable); `ok` False where the equilibrium is not a converged
    one or the elimination failed (then nothing here is a number to use)."""

    matrix: Float[Array, "k k"]
    eigenvalues: Float[Array, " k"]
    least_stiff: Float[Array, " k"]
    asymmetry: Float[Array, ""]
    frequency_hz: Float[Array, ""]
    ok: Bool[Array, ""]


def unknowns(robot: Robot, d: DirectGeometry) -> Float[Array, " n"]:
    """The direct model's unknowns `y` (its layout: platform, then the seven rows per cable, forces over
    `m g`) at the equilibrium `d`."""
    F = robot.mass * robot.g  # the model's force scale, m g
    q = jnp.concatenate([d.p, log_rotation(d.rotation)]) if robot.rigid_body else d.p
    rest = jnp.stack([d.beta, d.H_u / F, d.V_uD / F, d.useful_length, d.H_d / F, d.V_dC / F, d.dead_length])
    return jnp.concatenate([q, rest.reshape(-1)])


_eigh = rowwise(lambda a: jnp.linalg.eigh(a))  # one small matrix at a time under vmap (`core.lapack`)


@rowwise
def _lowest_mode(M, K):
    """The smallest `w2` of `K phi = w2 M phi` (`M` SPD), by `M = L L^T`: the eigenvalues of `L^-1 K L^-T`."""
    L = jnp.linalg.cholesky(M)
    Li = jax.scipy.linalg.solve_triangular(L, jnp.eye(M.shape[0]), lower=True)
    return jnp.linalg.eigvalsh(Li @ K @ Li.T)[0]


def stiffness(robot: Robot, d: DirectGeometry, lengths: Float[Array, " m"], rho=1.0) -> Stiffness:
    """The Cartesian stiffness of the full model at the direct model's equilibrium `d` for the commanded
    `lengths` (one pose; see the module docstring). `rho` (m): the length that puts rotations and moments
    in N/m for the eigenvalues (e.g. the platform's size; 1 by default, unused for a point mass)."""
    k = robot.pose_size
    y = unknowns(robot, d)
    _, _, J = block_jacobian(robot, y, lengths)
    X = block_arrow.pivoted_solve(J.A, J.C)  # (m, 7, k): A_i^-1 C_i
    S = J.D - jnp.einsum("mpx,mxk->pk", J.B, X)
    K = -(robot.mass * robot.g) * S
    scale = jnp.ones(k)
    if robot.rigid_body:
        Jl = left_jacobian(y[3:6])
        K = K.at[:, 3:].set(block_arrow.pivoted_solve(Jl.T, K[:, 3:].T).T)  # K_phi J_l^-1
        scale = jnp.concatenate([jnp.ones(3), jnp.full(3, 1.0 / rho)])
    Ks = K * scale[:, None] * scale[None, :]  # rows: moments / rho; columns: rotations as rho dtheta
    sym = 0.5 * (Ks + Ks.T)
    w, v = _eigh(sym)
    big = jnp.max(jnp.abs(Ks))
    asym = jnp.max(jnp.abs(Ks - Ks.T)) / jnp.where(big > 0, big, 1.0)
    ok = d.converged & jnp.all(jnp.isfinite(K))
    if robot.rigid_body and robot.inertia is None:
        freq = jnp.asarray(jnp.nan)
    else:
        R = jnp.eye(3) if d.rotation is None else d.rotation
        w2 = _lowest_mode(robot.mass_matrix(R), 0.5 * (K + K.T))
        freq = jnp.sqrt(jnp.clip(w2, 0.0, None)) / (2 * jnp.pi)
    return Stiffness(matrix=K, eigenvalues=w, least_stiff=v[:, 0], asymmetry=asym, frequency_hz=freq, ok=ok)
