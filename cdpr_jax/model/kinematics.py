"""Rigid inverse and forward kinematics of a point-mass CDPR (dynamics paper, Eq. 6).

`l_i = |p - b_i|` with `b_i` the exit points. The forward problem (lengths -> position) is solved as a
least-squares root with optimistix (Levenberg-Marquardt); with three cables it is the exact trilateration.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array, Float

from .pose import split_pose
from .robot import Robot


@jax.jit  # one compiled program for a concrete call, not one per operation
def cable_vectors(robot: Robot, p: Float[Array, "3"]) -> Float[Array, "m 3"]:
    """Vectors `b_i - p` from the platform to each exit point."""
    return robot.exits - p


@jax.jit  # one compiled program for a concrete call, not one per operation
def cable_components(robot: Robot, p: Float[Array, "3"]) -> tuple[Float[Array, " m"], ...]:
    """`b_i - p` split by axis into three `(m,)` arrays (a vmapped RHS is ~1.3x faster than with `(m, 3)`)."""
    return tuple(robot.exits[:, k] - p[k] for k in range(3))


@jax.jit  # one compiled program for a concrete call, not one per operation
def cable_lengths(robot: Robot, p: Float[Array, " k"]) -> Float[Array, " m"]:
    """Rigid inverse kinematics, dyn. Eq. 6: `|b_i - p|`, or for a rigid-body pose `(x, y, z, roll, pitch,
    yaw)` (6,) the chords `|b_i - (p + R B_i)|` to the attachment points. (One formula everywhere, so that
    the commanded and the geometric lengths of the same pose agree to the last bit and an equilibrium
    stays one.)"""
    if p.shape[-1] == 6:
        d = robot.exits - robot.cable_ends(*split_pose(p))
        dx, dy, dz = d[:, 0], d[:, 1], d[:, 2]
    else:
        dx, dy, dz = cable_components(robot, p)
    return jnp.sqrt(dx * dx + dy * dy + dz * dz)


@jax.jit  # one compiled program for a concrete call, not one per operation
def unit_vectors(robot: Robot, p: Float[Array, "3"]) -> Float[Array, "m 3"]:
    """Unit vectors `u_i` from the platform towards each exit point (direction of the cable pull)."""
    d = cable_vectors(robot, p)
    return d / jnp.linalg.norm(d, axis=-1, keepdims=True)


@jax.jit  # one compiled program for a concrete call, not one per operation
def wrench_matrix(robot: Robot, p: Float[Array, "3"]) -> Float[Array, "3 m"]:
    """`W` with columns `u_i`: the cable force on the platform is `W tau`."""
    return unit_vectors(robot, p).T


# one compiled program for a concrete call, not one per operation
@functools.partial(jax.jit, static_argnames=("rtol", "atol", "max_steps"))
def forward_kinematics(
    robot: Robot,
    lengths: Float[Array, " m"],
    guess: Float[Array, "3"],
    *,
    rtol: float = 1e-12,
    atol: float = 1e-12,
    max_steps: int = 64,
) -> tuple[Float[Array, "3"], Array]:
    """Position whose rigid cable lengths best match `lengths` (exact for 3 cables).

    Returns `(p, ok)`, `ok` False where the solver did not converge.
    """

    def residual(p, args):
        return cable_lengths(robot, p) - lengths

    sol = optx.least_squares(
        residual, optx.LevenbergMarquardt(rtol=rtol, atol=atol), guess, max_steps=max_steps, throw=False
    )
    return sol.value, sol.result == optx.RESULTS.successful
