"""Compensated winch inputs along a motion (issue 11, sec. 1; the tension laws of dyn. Eq. 1, 3, 12 inverted).

With rigid inputs `l_ref,i(t) = |p_d(t) - b_i|` (dyn. Eq. 6) the cables would hold, at `p_d(t)`, the
tensions `T_i0` of the initial equilibrium (`r = 0`), which balance the weight only at `p_d(0)`: the
platform sags away from `p_d` along the path (the quasi-static part of the tracking error) and lags
behind it (the inertial part). Compensated inputs remove both: at each `t`, `l_ref,i(t)` is such that the
law's static tension (its value with the rates `l'`, `l_ref'` zero) at the geometric length
`l_i = |p_d(t) - b_i|` is `T_d,i(t)`, the tensions that give the platform the desired acceleration there,
`W(p_d) T_d = m (p_d'' - g)` (`dynamics.balancing_tensions`: exact for 3 cables, the minimum-norm
distribution in the window for more; dyn. Eq. 5 solved for the tensions, an inverse-dynamics
feedforward). `inertia=False` keeps the weight only (`T_d = T_s`, the static distribution: the
quasi-static compensation). `p_d(t)` is then a solution of the elastic model's equation of motion
(up to the damping term's rates); where the path starts at rest (`p_d''(0) = 0`, the quintic-timed helix,
a sampled path at rest) `T_d(0) = T_0` and `l_ref(0) = l_0`, so the simulation starts from the same state
as the rigid one.

The inversion is one mechanism for every law (`invert_static_tension`): per cable, the static tension is a
monotone function of `l_ref` (it decreases as the commanded length grows), and its root is found by
Newton's method (optimistix) from the rigid length, scaled by `E S` (a strain). optimistix differentiates
the root by the implicit function theorem, so `Trajectory.lengths_and_rates` (`jax.jvp`) gives the
compensated winch velocities. The damped law's static tension is its Hencky part. Closed forms, which the
tests check the root against: `LinearFrozen` `l_ref = l - l_0 (T - T_0) / (E S)`, `LinearCurrent`
`l_ref = l (1 - (T - T_0) / (E S))`, `Hencky` `l_ref = l exp(-(T - T_0) / (E S))`.

`Compensated(base, law)` is the trajectory with those inputs: the same `p_d` (the tracking error is
measured against the same target), start, duration and non-smooth times as `base`.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array, Bool, Float

from ..cable.tension import CableState, TensionLaw
from ..core.solvers import Newton
from ..model.kinematics import cable_lengths
from ..model.robot import Robot
from ..model.trajectory import Trajectory
from .ode import Equilibrium, balancing_tensions, static_equilibrium

INVERT = Newton(rtol=1e-13, atol=1e-14, max_steps=16)
"""The root of the static tension in `l_ref`: Newton on the strain `(T(l_ref) - T_s) / (E S)` (one step for
the linear laws, 3-4 for the logarithmic ones from the rigid length)."""


def static_tension(
    robot: Robot, law: TensionLaw, eq: Equilibrium, l: Float[Array, " m"], l_ref: Float[Array, " m"]
) -> Float[Array, " m"]:
    """The law's bilateral tension at rest (`l' = l_ref' = 0`) for geometric lengths `l` and commanded
    lengths `l_ref`, with the initial equilibrium `eq` (`T_0`, `l_0`) the laws are written about."""
    zero = jnp.zeros_like(l)
    return law.bilateral(CableState(l=l, l_dot=zero, l_ref=l_ref, l_ref_dot=zero, l0=eq.l0, T0=eq.T0,
                                    EA=robot.EA, cA=robot.damping * robot.area))


class Inversion(eqx.Module):
    """Commanded lengths `l_ref` whose static tension at `l` is the target; `ok`: Newton converged to
    finite, positive lengths (else `l_ref` is NaN); `residual`: `max |T(l_ref) - T| / (E S)`."""

    l_ref: Float[Array, " m"]
    ok: Bool[Array, ""]
    residual: Float[Array, ""]


def invert_static_tension(
    robot: Robot,
    law: TensionLaw,
    eq: Equilibrium,
    l: Float[Array, " m"],
    T: Float[Array, " m"],
    *,
    solver: Newton = INVERT,
) -> Inversion:
    """`l_ref` with `static_tension(robot, law, eq, l, l_ref) = T` (see the module docstring: Newton per
    cable from the rigid length `l`, on the strain).

    Parameters:

    - `robot`: the `Robot` (its `EA`, damping and area the law reads).
    - `law`: the `TensionLaw` (the damped law's static tension is its Hencky part).
    - `eq`: the initial `Equilibrium` (`T0`, `l0`) the law is written about.
    - `l`: the geometric cable lengths (m,), m.
    - `T`: the target static tensions (m,), N.
    - `solver`: a `Newton` (its `rtol`, `atol`, `max_steps`; default rtol 1e-13, atol 1e-14, 16 steps).

    Returns:

    - `Inversion`: the commanded lengths `l_ref` (m,), m; `ok` (Newton converged to finite, positive
      lengths; where False `l_ref` is NaN) and `residual` (`max |T(l_ref) - T| / (E S)`)."""

    def strain(l_ref, _):
        return (static_tension(robot, law, eq, l, l_ref) - T) / robot.EA

    sol = optx.root_find(strain, optx.Newton(rtol=solver.rtol, atol=solver.atol), l,
                         max_steps=solver.max_steps, throw=False)
    l_ref = sol.value
    residual = jnp.max(jnp.abs(strain(l_ref, None)))
    ok = (sol.result == optx.RESULTS.successful) & jnp.all(jnp.isfinite(l_ref)) & jnp.all(l_ref > 0)
    return Inversion(l_ref=jnp.where(ok, l_ref, jnp.nan), ok=ok, residual=residual)


def compensated_inputs(
    robot: Robot,
    law: TensionLaw,
    p_d: Float[Array, "3"],
    eq0: Equilibrium,
    a_d: Float[Array, "3"] | None = None,
    *,
    solver: Newton = INVERT,
) -> Inversion:
    """The compensated commanded lengths at a desired pose: the law's static tension at `|p_d - b_i|` is
    `balancing_tensions(robot, p_d, a_d)` (`invert_static_tension`).

    Parameters:

    - `robot`: the `Robot`.
    - `law`: the `TensionLaw` of the simulation.
    - `p_d`: the desired platform position (3,), m.
    - `eq0`: the `Equilibrium` the motion started at (`static_equilibrium(robot, p_0)`).
    - `a_d`: the desired acceleration (3,), m/s^2; default None, 0 (the static distribution).
    - `solver`: the `Newton` of the inversion (default rtol 1e-13, atol 1e-14, 16 steps).

    Returns:

    - `Inversion`: `l_ref` (m,), m, NaN where not `ok`; `ok`; `residual` (a strain). A pose whose
      balancing tensions leave the window is not flagged here (`balancing_tensions`' feasibility is
      dropped)."""
    target, _ = balancing_tensions(robot, p_d, a_d)
    return invert_static_tension(robot, law, eq0, cable_lengths(robot, p_d), target, solver=solver)


class Compensated(Trajectory):
    """`base`'s desired motion with compensated winch inputs for `law` (see the module docstring);
    `inertia`: also the tensions of the desired acceleration (default), else the weight only; `model`:
    the robot the inputs are computed for (default: the simulated one; e.g. its nominal moduli while the
    simulated robot has the true ones, to see what a modulus error leaves)."""

    base: Trajectory
    law: TensionLaw
    inertia: bool = eqx.field(static=True, default=True)
    model: Robot | None = None
    solver: Newton = eqx.field(static=True, default=INVERT)

    def desired(self, robot: Robot, t) -> Float[Array, "3"]:
        return self.base.desired(robot, t)

    def start(self, robot: Robot) -> Float[Array, "3"]:
        return self.base.start(robot)

    def acceleration(self, robot: Robot, t) -> Float[Array, "3"]:
        """`p_d''(t)` (forward-mode autodiff of `desired`, twice)."""
        t = jnp.asarray(t, dtype=float)
        velocity = lambda s: jax.jvp(lambda u: self.desired(robot, u), (s,), (jnp.ones_like(s),))[1]  # noqa: E731
        return jax.jvp(velocity, (t,), (jnp.ones_like(t),))[1]

    def inputs(self, robot: Robot, t) -> Inversion:
        robot = robot if self.model is None else self.model
        eq0 = static_equilibrium(robot, self.start(robot))
        a = self.acceleration(robot, t) if self.inertia else None
        return compensated_inputs(robot, self.law, self.desired(robot, t), eq0, a, solver=self.solver)

    def lengths(self, robot: Robot, t) -> Float[Array, " m"]:
        return self.inputs(robot, t).l_ref

    def input_residual(self, robot: Robot, t) -> Float[Array, ""]:
        """The base's (does `p_d` follow its rigid inputs?) and the inversion's residual: `p_d` is the
        solution of the compensated inputs (for `model`)."""
        return jnp.maximum(self.base.input_residual(robot, t), self.inputs(robot, t).residual)

    @property
    def duration(self) -> float:
        return self.base.duration

    @property
    def jump_times(self) -> tuple[float, ...]:
        return self.base.jump_times
