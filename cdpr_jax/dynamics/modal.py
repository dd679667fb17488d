"""Natural frequencies and mode shapes of the point-mass CDPR (dynamics paper, Sec. 4.2).

Generalised eigenproblem `K phi = w^2 M phi` with `M = m I` and the Cartesian stiffness
`K = sum_i k_i u_i u_i^T + (T_i / l_i) (I - u_i u_i^T)` (axial plus geometric stiffness). The axial
stiffness `k_i = dT_i / dl_i` is the derivative of the tension law in use (by autodiff), so it is
`E S / l0` for the frozen linear law and `E S / l` for the logarithmic one.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ..cable.tension import CableState, TensionLaw


class Modes(eqx.Module):
    frequency_hz: Float[Array, "... k"]  # ascending (k = 3 for the point mass, 6 for a rigid body)
    shapes: Float[Array, "... k k"]  # columns are mass-normalised mode shapes
    stiffness: Float[Array, "... k k"]


def cartesian_stiffness(
    u: Float[Array, "m 3"], T: Float[Array, " m"], l: Float[Array, " m"], k: Float[Array, " m"]
) -> Float[Array, "3 3"]:
    uu = u[:, :, None] * u[:, None, :]
    return jnp.sum(k[:, None, None] * uu + (T / l)[:, None, None] * (jnp.eye(3) - uu), axis=0)


def axial_stiffness(law: TensionLaw, s: CableState) -> Float[Array, " m"]:
    """`dT_i / dl_i` of the elastic part of the bilateral law (elementwise, forward-mode autodiff).

    The damping term is switched off first: it is not a stiffness (its derivative in `l` at fixed `l_dot`
    would add a spurious `-c S l'/l^2`)."""
    s = eqx.tree_at(lambda c: c.cA, s, jnp.zeros_like(s.cA))
    f = lambda l: law.bilateral(eqx.tree_at(lambda c: c.l, s, l))  # noqa: E731
    return jax.jvp(f, (s.l,), (jnp.ones_like(s.l),))[1]


@jax.jit  # one compiled program for a concrete call (`jax.jit`), not one per operation
def natural_modes(
    mass, u: Float[Array, "m 3"], T: Float[Array, " m"], l: Float[Array, " m"], k: Float[Array, " m"]
) -> Modes:
    """Natural frequencies and mass-normalised mode shapes of the point mass on its cables (dyn. Sec. 4.2).

    Parameters:

    - `mass`: the platform's mass (kg).
    - `u`: the unit vectors from the platform to the exits (m, 3).
    - `T`: the tensions (m,), N.
    - `l`: the cable lengths (m,), m.
    - `k`: the axial stiffnesses `dT/dl` (m,), N/m (`axial_stiffness`).

    Returns:

    - `Modes`: `frequency_hz` (3,), Hz, ascending (a negative eigenvalue, an unstable pose, is clipped
      to 0 Hz); `shapes` (3, 3), columns `phi` with `phi^T M phi = I`, each signed so that its largest
      component is positive (an eigenvector's sign is otherwise arbitrary: it would change with the
      compiler or the device); `stiffness`, the Cartesian stiffness `K` (3, 3), N/m."""
    K = cartesian_stiffness(u, T, l, k)
    w2, phi = jnp.linalg.eigh(K / mass)
    phi = _signed(phi)
    return Modes(
        frequency_hz=jnp.sqrt(jnp.clip(w2, 0.0, None)) / (2 * jnp.pi),
        shapes=phi / jnp.sqrt(mass),
        stiffness=K,
    )


def _signed(phi):
    """Each column signed so that its largest component is positive (an eigenvector's sign is otherwise
    arbitrary: it would change with the compiler or the device)."""
    lead = jnp.take_along_axis(phi, jnp.argmax(jnp.abs(phi), axis=0)[None], axis=0)
    return phi * jnp.where(lead < 0, -1.0, 1.0)


def generalized_modes(M: Float[Array, "n n"], K: Float[Array, "n n"]) -> Modes:
    """`K phi = w^2 M phi` for a symmetric positive-definite mass matrix `M` (a rigid body's 6 x 6,
    `rigid_body.mass_matrix`) and a symmetric stiffness `K`: `frequency_hz` ascending (a negative
    eigenvalue clipped to 0 Hz), `shapes` with `phi^T M phi = I` (signed as `natural_modes`'), `stiffness`
    `K`. By the Cholesky factor `M = L L^T`: the eigenproblem of `L^-1 K L^-T`."""
    L = jnp.linalg.cholesky(M)
    Li = jax.scipy.linalg.solve_triangular(L, jnp.eye(M.shape[0]), lower=True)
    w2, v = jnp.linalg.eigh(Li @ K @ Li.T)
    phi = _signed(Li.T @ v)
    return Modes(frequency_hz=jnp.sqrt(jnp.clip(w2, 0.0, None)) / (2 * jnp.pi), shapes=phi, stiffness=K)
