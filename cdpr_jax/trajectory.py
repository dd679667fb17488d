"""Desired motions and the winch inputs they imply (dynamics paper, Eq. 4, 6, 13-14 and Sec. 4.2).

A trajectory gives two things, both pure functions of time:

- `desired(robot, t)`: the desired platform position `p_d(t)`;
- `lengths(robot, t)`: the commanded (unstretched) cable lengths `l_ref(t) = l_0 - integral(V)`.

Cartesian trajectories (`Helix`, `Stationary`, `UserTrajectory`) define `p_d` and take
`l_ref = |p_d - b_i|` from the rigid inverse kinematics (Eq. 6); the winch velocities
`V_i = -d l_ref / dt` come by forward-mode autodiff. `Trapezoid` is the other way round (Sec. 4.2): the
inputs are cable velocities that accelerate at `a_i` up to `V_max`, and `p_d` is the rigid forward
kinematics of the commanded lengths.
"""

from __future__ import annotations

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from .kinematics import cable_lengths, forward_kinematics
from .robot import Robot


class Trajectory(eqx.Module):
    """Base class. `duration` is the end of the commanded motion (s)."""

    def desired(self, robot: Robot, t) -> Float[Array, "3"]:
        raise NotImplementedError

    def lengths(self, robot: Robot, t) -> Float[Array, " m"]:
        return cable_lengths(robot, self.desired(robot, t))

    def lengths_and_rates(self, robot: Robot, t) -> tuple[Float[Array, " m"], Float[Array, " m"]]:
        """`l_ref(t)` and `d l_ref / dt = -V(t)` (autodiff, forward mode)."""
        t = jnp.asarray(t, dtype=float)
        return jax.jvp(lambda s: self.lengths(robot, s), (t,), (jnp.ones_like(t),))

    def start(self, robot: Robot) -> Float[Array, "3"]:
        return self.desired(robot, 0.0)

    @property
    def duration(self) -> float:
        raise NotImplementedError

    @property
    def jump_times(self) -> tuple[float, ...]:
        """Times where the inputs are not smooth (the integrator steps exactly to them)."""
        return ()


class Helix(Trajectory):
    """Quintic-timed circular helix, dyn. Eq. 13:
    `x = R cos(t_a) + b0`, `y = R sin(t_a) + b1`, `z = p t_a + b2`,
    `t_a = sum_k a_k (t / t_sim)^k` (coefficients `a_0..a_5`)."""

    R: float
    pitch: float
    beta0: float
    beta1: float
    beta2: float
    t_sim: float
    coeffs: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def angle(self, t):
        s = jnp.asarray(t, dtype=float) / self.t_sim
        return sum(a * s**k for k, a in enumerate(self.coeffs))

    def desired(self, robot: Robot, t) -> Float[Array, "3"]:
        ta = self.angle(jnp.clip(t, 0.0, self.t_sim))
        return jnp.stack(
            [
                self.R * jnp.cos(ta) + self.beta0,
                self.R * jnp.sin(ta) + self.beta1,
                self.pitch * ta + self.beta2,
            ]
        )

    @property
    def duration(self) -> float:
        return float(self.t_sim)


class Stationary(Trajectory):
    """Constant desired position (no reeling): used for free oscillations and equilibrium checks."""

    p: Float[Array, "3"] = eqx.field(converter=lambda x: jnp.asarray(x, dtype=float))
    hold: float = 1.0

    def desired(self, robot: Robot, t) -> Float[Array, "3"]:
        return self.p + 0.0 * jnp.asarray(t, dtype=float)

    @property
    def duration(self) -> float:
        return float(self.hold)


class UserTrajectory(Trajectory):
    """Any differentiable Python function `p_d(t) -> (3,)` written with `jax.numpy`."""

    fn: Callable = eqx.field(static=True)
    t_end: float = 1.0

    def desired(self, robot: Robot, t) -> Float[Array, "3"]:
        return jnp.asarray(self.fn(jnp.asarray(t, dtype=float)), dtype=float)

    @property
    def duration(self) -> float:
        return float(self.t_end)


class Trapezoid(Trajectory):
    """Trapezoidal cable-velocity inputs (dyn. Sec. 4.2).

    Cable `i` reels in at `V_i(t)`, accelerating at `accel[i]` (its sign gives the direction: positive
    shortens the cable) until `|V_i| = v_max`, then cruising until `t_move`. How the motion ends is
    explicit: `stop="instant"` sets `V = 0` at `t_move` (the winches stop dead, which the paper's text
    implies and which lands on its end points), `stop="decelerate"` ramps each `|V_i|` down at
    `decel[i]` after `t_move`. `p_d(t)` is the rigid forward kinematics of `l_ref(t)`.
    """

    start_p: Float[Array, "3"] = eqx.field(converter=lambda x: jnp.asarray(x, dtype=float))
    accel: Float[Array, " m"] = eqx.field(converter=lambda x: jnp.asarray(x, dtype=float))
    v_max: float
    t_move: float
    stop: str = eqx.field(static=True, default="instant")
    decel: Float[Array, " m"] | None = eqx.field(
        default=None, converter=lambda x: None if x is None else jnp.asarray(x, dtype=float)
    )

    def _decel(self):
        """Deceleration of each cable for `stop="decelerate"` (default `|accel|`; concrete inputs)."""
        return np.abs(np.asarray(self.accel)) if self.decel is None else np.asarray(self.decel)

    def _t_stop(self):
        """End of the commanded motion of each cable."""
        a = np.abs(np.asarray(self.accel))
        dec = self._decel()
        v_end = np.minimum(self.v_max, a * self.t_move)
        return self.t_move + (v_end / dec if self.stop == "decelerate" else 0.0 * a)

    def reeled(self, t) -> Float[Array, " m"]:
        """`integral_0^t V_i` (m), piecewise quadratic in t."""
        a = jnp.abs(self.accel)
        sign = jnp.sign(self.accel)
        t = jnp.asarray(t, dtype=float)
        ta = self.v_max / a

        def moved(s):  # accelerate then cruise, no stop
            s = jnp.clip(s, 0.0, None)
            return 0.5 * a * jnp.minimum(s, ta) ** 2 + self.v_max * jnp.clip(s - ta, 0.0, None)

        tm = self.t_move
        d = moved(jnp.minimum(t, tm))
        if self.stop == "decelerate":
            v_end = jnp.minimum(self.v_max, a * tm)
            dec = self._decel()
            s = jnp.clip(t - tm, 0.0, v_end / dec)
            d = d + v_end * s - 0.5 * dec * s**2
        return sign * d

    def desired(self, robot: Robot, t) -> Float[Array, "3"]:
        p, _ = forward_kinematics(robot, self.lengths(robot, t), self.start_p)
        return p

    def lengths(self, robot: Robot, t) -> Float[Array, " m"]:
        return cable_lengths(robot, self.start_p) - self.reeled(t)

    def start(self, robot: Robot) -> Float[Array, "3"]:
        return self.start_p

    @property
    def duration(self) -> float:
        return float(np.max(self._t_stop()))

    @property
    def jump_times(self) -> tuple[float, ...]:
        ta = [float(x) for x in self.v_max / np.abs(np.asarray(self.accel))]
        ends = [float(x) for x in self._t_stop()]
        return tuple(sorted({t for t in ta + [self.t_move] + ends if 0.0 < t}))


def from_spec(kind: str, spec: dict) -> Trajectory:
    """Build a trajectory from a robot file's `[trajectory.<kind>]` table (see `robot_file`)."""
    if kind == "helix":
        return Helix(
            R=spec["R"],
            pitch=spec["pitch"],
            beta0=spec["beta0"],
            beta1=spec["beta1"],
            beta2=spec["beta2"],
            t_sim=spec["t_sim"],
            coeffs=tuple(spec["coeffs"]),
        )
    if kind == "trapezoid":
        return Trapezoid(
            start_p=spec["start"],
            accel=spec["accel"],
            v_max=spec["v_max"],
            t_move=spec["t_move"],
            stop=spec.get("stop", "instant"),
            decel=spec.get("decel"),
        )
    raise ValueError(f"unknown trajectory kind {kind!r}; expected 'helix' or 'trapezoid'")
