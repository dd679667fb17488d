"""Desired motions and the winch inputs they imply (dynamics paper, Eq. 4, 6, 13-14 and Sec. 4.2).

A trajectory gives two things, both pure functions of time:

- `desired(robot, t)`: the desired platform position `p_d(t)`;
- `lengths(robot, t)`: the commanded (unstretched) cable lengths `l_ref(t) = l_0 - integral(V)`.

Cartesian trajectories (`Helix`, `Stationary`, `UserTrajectory`, `SampledPath`) define `p_d` and take
`l_ref = |p_d - b_i|` from the rigid inverse kinematics (Eq. 6); the winch velocities
`V_i = -d l_ref / dt` come by forward-mode autodiff. `Trapezoid` is the other way round (Sec. 4.2): the
inputs are cable velocities that accelerate at `a_i` up to `V_max`, and `p_d` is the rigid forward
kinematics of the commanded lengths; so is `SampledLengths` (cable lengths given at sample times).

`SampledPath` and `SampledLengths` interpolate samples (a CSV file of `cdpr-jax simulate
--trajectory-csv`) with a C2 cubic spline, so that the winch velocities (its first derivative) are
continuous and the accelerations they drive bounded; before the first and after the last sample the
path holds still.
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

    # jitted (`eqx.filter_jit`: a Python float of the trajectory is a constant of the program), so that a
    # concrete call compiles one program, not one per operation; not `lengths_and_rates`, which a
    # decelerating `Trapezoid` evaluates on concrete switching times
    @eqx.filter_jit
    def lengths(self, robot: Robot, t) -> Float[Array, " m"]:
        return cable_lengths(robot, self.desired(robot, t))

    def lengths_and_rates(self, robot: Robot, t) -> tuple[Float[Array, " m"], Float[Array, " m"]]:
        """`l_ref(t)` and `d l_ref / dt = -V(t)` (autodiff, forward mode)."""
        t = jnp.asarray(t, dtype=float)
        return jax.jvp(lambda s: self.lengths(robot, s), (t,), (jnp.ones_like(t),))

    @eqx.filter_jit
    def start(self, robot: Robot) -> Float[Array, "3"]:
        return self.desired(robot, 0.0)

    @eqx.filter_jit
    def input_residual(self, robot: Robot, t) -> Float[Array, ""]:
        """How well `p_d(t)` reproduces the commanded inputs (relative): for rigid inputs
        `max_i |l_i(p_d) - l_ref,i| / l_ref,i` (0 for Cartesian trajectories, the forward kinematics'
        residual for cable-space ones); inputs of another kind (`compensated_motion.Compensated`) say
        their own."""
        l_ref = self.lengths(robot, t)
        return jnp.max(jnp.abs(cable_lengths(robot, self.desired(robot, t)) - l_ref) / l_ref)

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


class ConstantOrientation(Trajectory):
    """A rigid-body platform's motion: the position of any point-mass trajectory `path` (e.g. `Helix`) at
    the constant orientation `rpy_deg` (roll, pitch, yaw in degrees, `cdpr_jax.model.pose`); `desired`
    is the pose `(x, y, z, roll, pitch, yaw)` (6,). (Any `p_d(t), R_d(t)`: a `UserTrajectory` whose
    function returns the 6 numbers; samples: `SampledPath.from_samples(t, poses (n, 6))`.)"""

    path: Trajectory
    rpy_deg: Float[Array, "3"] = eqx.field(converter=lambda x: jnp.asarray(x, dtype=float))

    def desired(self, robot: Robot, t) -> Float[Array, "6"]:
        t = jnp.asarray(t, dtype=float)
        return jnp.concatenate([self.path.desired(robot, t), self.rpy_deg + 0.0 * t])

    @property
    def duration(self) -> float:
        return self.path.duration

    @property
    def jump_times(self) -> tuple[float, ...]:
        return self.path.jump_times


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


REST_FRACTION = 1e-2
"""A sampled path starts (ends) at rest when the speed over its first (last) interval is at most this
fraction of its peak speed over an interval; its spline then has zero velocity there."""


def at_rest(t: np.ndarray, y: np.ndarray) -> tuple[bool, bool, float, float, float]:
    """`(starts at rest, ends at rest, first speed, last speed, peak speed)` of samples `y (n, d)`."""
    speed = np.max(np.abs(np.diff(y, axis=0)), axis=1) / np.diff(t)
    peak = float(np.max(speed))
    first, last = float(speed[0]), float(speed[-1])
    return first <= REST_FRACTION * peak, last <= REST_FRACTION * peak, first, last, peak


def spline_coefficients(t, y, *, rest_start: bool, rest_end: bool) -> np.ndarray:
    """C2 cubic spline through `(t_k, y_k)` (`y (n, d)`, `n >= 2`) as coefficients `(n - 1, 4, d)` of
    `(t - t_k)^3, ^2, ^1, ^0` on each interval; zero first derivative at an end at rest, else not-a-knot."""
    from scipy.interpolate import CubicSpline

    d = y.shape[1]
    bc = tuple((1, np.zeros(d)) if rest else "not-a-knot" for rest in (rest_start, rest_end))
    if len(t) < 4 and not (rest_start and rest_end):
        bc = tuple((1, np.zeros(d)) if rest else (2, np.zeros(d)) for rest in (rest_start, rest_end))
    return np.moveaxis(CubicSpline(t, y, axis=0, bc_type=bc).c, 0, 1).copy()


def _eval_spline(knots, coef, t):
    t = jnp.clip(jnp.asarray(t, dtype=float), knots[0], knots[-1])  # hold before and after the samples
    i = jnp.clip(jnp.searchsorted(knots, t, side="right") - 1, 0, knots.shape[0] - 2)
    h = t - knots[i]
    c = coef[i]
    return ((c[0] * h + c[1]) * h + c[2]) * h + c[3]


_asfloat = lambda x: jnp.asarray(x, dtype=float)  # noqa: E731


class _Sampled(Trajectory):
    """Shared part of the sampled trajectories: knots `t` (s, from 0), spline coefficients `coef`."""

    t: Float[Array, " n"] = eqx.field(converter=_asfloat)
    coef: Float[Array, "n1 4 d"] = eqx.field(converter=_asfloat)
    rest_start: bool = eqx.field(static=True, default=True)
    rest_end: bool = eqx.field(static=True, default=True)

    def _value(self, t):
        return _eval_spline(self.t, self.coef, t)

    @property
    def duration(self) -> float:
        return float(np.asarray(self.t)[-1])  # numpy: a concrete knot, also while a program is traced

    @property
    def jump_times(self) -> tuple[float, ...]:
        # the velocity jumps to zero after the last sample unless the path ends at rest
        return () if self.rest_end else (self.duration,)


class SampledPath(_Sampled):
    """Cartesian path through samples `p_k` at times `t_k` (C2 cubic spline; see `from_samples`)."""

    @classmethod
    def from_samples(cls, t, p) -> SampledPath:
        """`t (n,)` strictly increasing from 0 (s), `p (n, 3)` (m). Each end is at rest (zero velocity
        of the spline) when the speed over its interval is at most `REST_FRACTION` of the peak one."""
        t, p = np.asarray(t, dtype=float), np.asarray(p, dtype=float)
        r0, r1, *_ = at_rest(t, p)
        coef = spline_coefficients(t, p, rest_start=r0, rest_end=r1)
        return cls(t=t, coef=coef, rest_start=r0, rest_end=r1)

    def desired(self, robot: Robot, t) -> Float[Array, "3"]:
        return self._value(t)


class SampledLengths(_Sampled):
    """Commanded cable lengths `l_k (m)` at times `t_k` (C2 cubic spline); `p_d` is the rigid forward
    kinematics of the interpolated lengths, solved from `guess` (a pose below the exits, so that the
    three-cable trilateration picks the hanging solution)."""

    guess: Float[Array, "3"] = eqx.field(converter=_asfloat, default=(0.0, 0.0, 0.0))

    @classmethod
    def from_samples(cls, t, lengths, guess) -> SampledLengths:
        t, l = np.asarray(t, dtype=float), np.asarray(lengths, dtype=float)
        r0, r1, *_ = at_rest(t, l)
        coef = spline_coefficients(t, l, rest_start=r0, rest_end=r1)
        return cls(t=t, coef=coef, rest_start=r0, rest_end=r1, guess=guess)

    def lengths(self, robot: Robot, t) -> Float[Array, " m"]:
        return self._value(t)

    def desired(self, robot: Robot, t) -> Float[Array, "3"]:
        p, _ = forward_kinematics(robot, self.lengths(robot, t), self.guess)
        return p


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
