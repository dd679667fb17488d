"""Straight elastic cables: the platform's static equilibrium under a tension law of the dynamics paper.

The dynamics paper's cables (dyn. Eq. 1-3, `cable.tension`) are straight and massless, from the exits `A_i`
to the points `b_i` where they pull (the point mass `p`, a rigid body's `p + R B_i`), with the tension
`T_i = law(l_i, l_ref,i)` of the chord length `l_i = |A_i - b_i|`. `straight_equilibrium` finds the pose
where those tensions balance the weight (forces and, for a rigid body, moments about `p`, gravity at
`p + R c`: `equilibrium.structure_matrix`), the rotation an absolute rotation vector as in the direct
model. With a unilateral law a cable shorter than `l_ref` carries nothing: the solve then says which
cables are slack, which the catenary model, whose every segment is taut, cannot.

Two uses: where a damped simulation with constant winch inputs settles (the dynamics' static limit), and
the slack diagnosis of `cdpr-jax statics`: at the inverse model's geometric lengths a fully constrained
robot's upper cables stretch under the weight and its lower cables go slack.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from ..cable.tension import CableState, LinearFrozen, TensionLaw
from ..core.lapack import RowwiseLU
from ..core.solvers import Dogleg
from ..core.status import Status, first_failed
from ..model.pose import exp_rotation, log_rotation, split_pose
from ..model.robot import Robot
from .equilibrium import structure_matrix


class StraightEquilibrium(eqx.Module):
    """Result of `straight_equilibrium` (per-cable arrays `(m,)`)."""

    p: Float[Array, "3"]  # NaN (as every float field but `residual`) where the solve did not converge
    rotation: Float[Array, "3 3"]  # R (the identity for the point mass)
    attachment: Float[Array, "m 3"]  # b_i
    tension: Float[Array, " m"]  # T_i = law(l_i, l_ref,i), N
    length: Float[Array, " m"]  # l_i = |A_i - b_i|
    slack: Bool[Array, " m"]  # the law's bilateral tension is not positive (the cable carries nothing)
    residual: Float[Array, ""]  # max |balance| / (m g)
    iterations: Int[Array, ""]
    status: Int[Array, ""]  # a `Status`: NOT_CONVERGED, OUTSIDE_FRAME, SLACK, TENSION_WINDOW or CONVERGED


UNILATERAL = LinearFrozen(unilateral=True)
"""The default law of `straight_equilibrium`: `T = max(T0 + E A (l - l_ref) / l0, 0)`."""

STRAIGHT = Dogleg(rtol=1e-12, atol=1e-12, max_steps=256)
"""The default solver of `straight_equilibrium` (a trust region: the unilateral law has a kink where a
cable goes slack, and a platform held by fewer cables swings far from its start)."""


def straight_equilibrium(
    robot: Robot,
    l_ref: ArrayLike,
    guess: ArrayLike,
    *,
    law: TensionLaw = UNILATERAL,
    T0: ArrayLike | None = None,
    l0: ArrayLike | None = None,
    solver: Dogleg = STRAIGHT,
) -> StraightEquilibrium:
    """The pose where straight elastic cables of unstrained lengths `l_ref` hold the platform.

    Parameters:

    - `robot`: the `Robot` (exits, `E A`, damping unused, mass, centre of mass, tension window).
    - `l_ref`: the cables' reference (unstrained) lengths (m,), m: the tension law's `l_ref`.
    - `guess`: the starting pose: a position (3,), or a rigid body's `(x, y, z, roll, pitch, yaw)` (6,).
    - `law`: the tension law (default the linear law with frozen stiffness, unilateral: `T = max(T0 + E A
      (l - l_ref) / l0, 0)`); a damped law sees no rates (statics).
    - `T0`, `l0`: the law's initial tensions and lengths (default 0 and `l_ref`: a cable at its unstrained
      length carries nothing).
    - `solver`: a `Dogleg` (tolerances, `max_steps`).

    Returns:

    - `StraightEquilibrium`: the pose (`p`, `rotation`, `attachment`), the tensions and chord lengths, the
      slack cables, the scaled `residual`, `iterations` and `status` (`NOT_CONVERGED` where the solve
      failed, then every float field but `residual` is NaN; `OUTSIDE_FRAME`; `SLACK` where a cable carries
      nothing; `TENSION_WINDOW`; else `CONVERGED`)."""
    if not isinstance(solver, Dogleg):
        raise TypeError(f"solver: expected Dogleg, got {solver!r}")
    m = robot.n_cables
    l_ref = jnp.broadcast_to(jnp.asarray(l_ref, dtype=float), (m,))
    T0 = jnp.zeros(m) if T0 is None else jnp.broadcast_to(jnp.asarray(T0, dtype=float), (m,))
    l0 = l_ref if l0 is None else jnp.broadcast_to(jnp.asarray(l0, dtype=float), (m,))
    p0, R0 = split_pose(jnp.asarray(guess, dtype=float))
    q0 = jnp.concatenate([p0, log_rotation(R0)]) if robot.rigid_body else p0
    F = robot.mass * robot.g

    def state(q):
        p, R = (q[:3], exp_rotation(q[3:])) if robot.rigid_body else (q, jnp.eye(3))
        b = robot.cable_ends(p, R)
        d = robot.exits - b
        l = jnp.linalg.norm(d, axis=-1)
        s = CableState(l=l, l_dot=jnp.zeros(m), l_ref=l_ref, l_ref_dot=jnp.zeros(m), l0=l0, T0=T0,
                       EA=robot.EA, cA=jnp.zeros(m))
        return p, R, b, d / l[:, None], l, law(s), law.bilateral(s)

    def balance(q, _):
        p, R, b, u, _, T, _ = state(q)
        W, f = structure_matrix(robot, u, p, b, R)
        return (W @ T - f) / F

    method = optx.Dogleg(rtol=solver.rtol, atol=solver.atol, linear_solver=RowwiseLU())
    sol = optx.root_find(balance, method, q0, max_steps=solver.max_steps, throw=False)
    q = sol.value
    p, R, b, _, l, T, T_bi = state(q)
    residual = jnp.max(jnp.abs(balance(q, None)))
    converged = (sol.result == optx.RESULTS.successful) & (residual <= 1e-8) & jnp.all(jnp.isfinite(q))
    slack = T_bi <= 0
    inside = robot.contains(p)
    status = first_failed({
        Status.NOT_CONVERGED: ~converged,
        Status.OUTSIDE_FRAME: ~inside,
        Status.SLACK: jnp.any(slack),
        Status.TENSION_WINDOW: jnp.any(T < robot.tension_min) | jnp.any(T > robot.tension_max),
    })
    nan = jnp.where(converged, 0.0, jnp.nan)
    return StraightEquilibrium(
        p=p + nan, rotation=R + nan, attachment=b + nan, tension=T + nan, length=l + nan, slack=slack,
        residual=residual, iterations=sol.stats["num_steps"], status=status)


straight_equilibrium = jax.jit(straight_equilibrium, static_argnames=("law", "solver"))
