"""Young's-modulus (and other parameter) uncertainty at one pose (accuracy paper, Sec. 2.2.3 and 2.3,
Eq. 21-25): the parameter box and the worst-case objective.

This file owns the single-pose, pure pieces:

- `Box`: bounds on any robot leaves (`{"E": (lo, hi), "exits": (lo, hi), ...}`), with `modulus_box`
  (`E_nom +- 30 %`, Eq. 23); searches work in normalised coordinates `u in [0, 1]^k`;
- `evaluate`: at parameters `u`, the direct model's position, status and the objective
  `w_0 |p - p_ref| + (w_1, w_2, w_3) . (p - p_ref)` (Eq. 25's `|Delta p|`, or one signed component) with
  its gradient in `u` (implicit adjoint of `statics.direct_geometry`). Jittable and vmappable: every
  stage of the worst-case search (`cdpr_jax.accuracy.search`) is a batch of these;
- `vertices`, `omega_volume`: the box's corners and the convex-hull volume of the uncertainty region.

`Delta p = Delta p_n + delta p` (Eq. 24): `Delta p_n = p(theta_nom) - p_ini` (the statics' map),
`delta p = p(theta) - p(theta_nom)`.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, Int

from ..core.solvers import Dogleg, Newton
from ..core.status import Status
from ..model.pose import orientation_error
from ..model.robot import Robot
from ..statics.equilibrium import (
    DirectGeometry,
    InverseGeometry,
    WarmStart,
    as_warm_start,
    direct_geometry,
    warm_start,
)

BOUNDABLE = ("E", "linear_mass", "mass", "exits", "winch_exits", "area", "g")
SCREEN_MAX_PARAMS = 12  # up to 2^12 vertices are ranked on the linearised objective, and certified


class Box(eqx.Module):
    """Bounds `lo <= theta <= hi` on robot leaves; `names` are `Robot` field names (static)."""

    lo: dict
    hi: dict
    names: tuple[str, ...] = eqx.field(static=True)

    @property
    def size(self) -> int:
        return int(sum(np.size(self.lo[k]) for k in self.names))

    def nominal(self) -> dict:
        return {k: 0.5 * (self.lo[k] + self.hi[k]) for k in self.names}

    @eqx.filter_jit  # one program for a concrete call (the search's host side), not one per operation
    def from_unit(self, u: Float[Array, " k"]) -> dict:
        """Parameters at normalised coordinates `u in [0, 1]^k` (flattened in `names` order)."""
        out, i = {}, 0
        for k in self.names:
            lo, hi = jnp.asarray(self.lo[k]), jnp.asarray(self.hi[k])
            n = lo.size
            out[k] = lo + u[i : i + n].reshape(lo.shape) * (hi - lo)
            i += n
        return out

    @eqx.filter_jit  # one program for a concrete call (the search's host side), not one per operation
    def to_unit(self, theta: Mapping) -> Float[Array, " k"]:
        parts = []
        for k in self.names:
            lo, hi = jnp.asarray(self.lo[k]), jnp.asarray(self.hi[k])
            span = jnp.where(hi > lo, hi - lo, 1.0)
            parts.append(((jnp.asarray(theta[k]) - lo) / span).reshape(-1))
        return jnp.concatenate(parts)

    def widths(self) -> Float[Array, " k"]:
        return jnp.concatenate(
            [(jnp.asarray(self.hi[k]) - jnp.asarray(self.lo[k])).reshape(-1) for k in self.names]
        )


def make_box(robot: Robot, bounds: Mapping[str, tuple]) -> Box:
    """A validated `Box` of bounds on robot leaves.

    Parameters:

    - `robot`: the `Robot` whose field shapes the bounds are broadcast to.
    - `bounds`: `{name: (lo, hi)}`, non-empty, each name in `BOUNDABLE` (`E`, `linear_mass`, `mass`,
      `exits`, `winch_exits`, `area`, `g`), each bound a scalar or an array broadcastable to the field's
      shape, in the field's units (Pa, kg/m, kg, m, m^2, m/s^2).

    Returns:

    - `Box`: `lo`, `hi` (dicts of arrays of the fields' shapes) and `names` (in `bounds`' order). Raises
      `ValueError` on an unknown name, a bound that is not a pair, not broadcastable or not finite,
      `lo > hi`, a non-positive `E`, `area`, `mass`, `g` or a negative `linear_mass`."""
    if not bounds:
        raise ValueError("bounds: give at least one parameter")
    lo, hi = {}, {}
    for k, v in bounds.items():
        if k not in BOUNDABLE:
            raise ValueError(f"bounds: unknown parameter {k!r}; expected one of {BOUNDABLE}")
        try:
            a, b = v
        except (TypeError, ValueError):
            raise ValueError(f"bounds[{k!r}]: expected a pair (lo, hi)") from None
        shape = np.shape(getattr(robot, k))
        try:
            a = np.broadcast_to(np.asarray(a, dtype=float), shape).copy()
            b = np.broadcast_to(np.asarray(b, dtype=float), shape).copy()
        except ValueError:
            raise ValueError(f"bounds[{k!r}]: cannot broadcast to the robot's shape {shape}") from None
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            raise ValueError(f"bounds[{k!r}]: bounds must be finite")
        if np.any(a > b):
            raise ValueError(f"bounds[{k!r}]: min > max at {np.argwhere(a > b).tolist()}")
        if k in ("E", "area", "mass", "g") and np.any(a <= 0):
            raise ValueError(f"bounds[{k!r}]: must be > 0, got min {a.min():g}")
        if k == "linear_mass" and np.any(a < 0):
            raise ValueError(f"bounds[{k!r}]: must be >= 0, got min {a.min():g}")
        lo[k], hi[k] = jax.device_put(a), jax.device_put(b)  # not `jnp.asarray`: no program per shape
    return Box(lo=lo, hi=hi, names=tuple(bounds))


def modulus_box(robot: Robot, rel: float = 0.3, E_nom=None) -> Box:
    """The modulus box `E_i in [(1 - rel) E_nom, (1 + rel) E_nom]` (acc. Eq. 23: `rel = 0.3`).

    Parameters:

    - `robot`: the `Robot`.
    - `rel`: the relative half-width, in [0, 1) (default 0.3; else `ValueError`).
    - `E_nom`: the nominal moduli (Pa), a scalar or (m,), > 0 and finite (else `ValueError`); default
      `robot.E`.

    Returns:

    - `Box`: `make_box(robot, {"E": ((1 - rel) E_nom, (1 + rel) E_nom)})`, bounds of shape `robot.E`'s."""
    if not (0 <= rel < 1):
        raise ValueError(f"rel: must be in [0, 1), got {rel}")
    E = np.asarray(robot.E if E_nom is None else E_nom, dtype=float)
    if np.any(E <= 0) or not np.all(np.isfinite(E)):
        raise ValueError(f"bounds['E']: E_nom must be > 0 Pa and finite, got {E.tolist()}")
    return make_box(robot, {"E": ((1 - rel) * E, (1 + rel) * E)})


def apply(robot: Robot, theta: Mapping) -> Robot:
    """The robot with the leaves in `theta` replaced."""
    names = tuple(theta)
    return eqx.tree_at(lambda r: tuple(getattr(r, k) for k in names), robot, tuple(theta[k] for k in names))


def objective_weights(component: int | None = None, sign: float = 1.0) -> Float[Array, "4"]:
    """`w` of the objective `w_0 |d| + (w_1, w_2, w_3) . d`, `d = p - p_ref`: norm or `sign * d_component`."""
    if component is None:
        return jnp.array([1.0, 0.0, 0.0, 0.0])
    return jnp.zeros(4).at[1 + component].set(sign)


def safe_norm(d, axis=-1):
    """`|d|` with a finite gradient (0) at `d = 0` (e.g. at the box centre when `p_ref` is the nominal p)."""
    ss = jnp.sum(d * d, axis=axis)
    return jnp.where(ss > 0, jnp.sqrt(jnp.where(ss > 0, ss, 1.0)), 0.0)


def objective_value(w, d):
    """`w_0 |d| + (w_1, w_2, w_3) . d` over the last axis of `d` (jax or numpy)."""
    return w[..., 0] * safe_norm(d) + jnp.sum(d * w[..., 1:], axis=-1)


class Evaluation(eqx.Module):
    """`evaluate` at one row: objective, its gradient in `u`, the position and the direct model's status."""

    value: Float[Array, ""]
    grad: Float[Array, " k"]
    p: Float[Array, "3"]
    status: Int[Array, ""]
    warm: WarmStart  # the equilibrium's unknowns (a continuation start for nearby parameters)

    @property
    def failures(self) -> Int[Array, ""]:
        return (self.status == Status.NOT_CONVERGED).astype(jnp.int32)


NEWTON = Newton()
QUANTITIES = ("position", "orientation")
"""What a worst case is of (`evaluate`): the platform's position, or a rigid body's orientation."""


def evaluate(
    robot: Robot,
    box: Box,
    lengths: Float[Array, " m"],
    warm: InverseGeometry | DirectGeometry | WarmStart,
    p_ref: Float[Array, "3"],
    u: Float[Array, " k"],
    w: Float[Array, "4"],
    *,
    solver: Newton | Dogleg = NEWTON,
    grad: bool = True,
    quantity: str = "position",
) -> Evaluation:
    """The worst-case objective at normalised parameters `u` (the robot's leaves in `box` set to
    `box.from_unit(u)`, cables at unstrained lengths `lengths`, solve started from `warm`), with its
    gradient by the implicit adjoint (`grad=False`: no adjoint, the gradient is 0). A solve that did not
    converge has status `NOT_CONVERGED`, NaN `p` and value, a zero gradient, and its own start as `warm`
    (a continuation from it starts where it started).

    `quantity`: what `d` is. `"position"`: `d = p - p_ref` (m). `"orientation"` (a rigid-body platform):
    `d = log(R_ref^T R)`, the orientation error as a rotation vector (rad; `|d|` is the angle of
    `R_ref^T R`), with `R_ref = exp([p_ref]x)` (`p_ref` a rotation vector); the returned `p` is then
    `p_ref + d`, so that a search reads `p - p_ref` the same way for both."""
    if quantity not in QUANTITIES:
        raise ValueError(f"quantity: expected one of {QUANTITIES}, got {quantity!r}")
    u = jnp.asarray(u, dtype=float)

    def error(d):
        if quantity == "position":
            return d.p - p_ref
        return orientation_error(p_ref, d.rotation)

    def f(u):
        d = direct_geometry(apply(robot, box.from_unit(u)), lengths, None, warm, solver=solver)
        e = error(d)
        q = d.p if quantity == "position" else p_ref + e
        return objective_value(w, e), (q, d.status, d.converged, warm_start(d))

    if grad:
        (v, (p, st, ok, ws)), g = jax.value_and_grad(f, has_aux=True)(u)
    else:
        (v, (p, st, ok, ws)), g = f(u), jnp.zeros_like(u)
    start = as_warm_start(apply(robot, box.from_unit(u)), warm)
    ws = jax.tree_util.tree_map(lambda a, b: jnp.where(ok, a, b), ws, start)
    return Evaluation(v, jnp.where(jnp.isfinite(g), g, 0.0), p, st, jax.lax.stop_gradient(ws))


def vertices(k: int) -> np.ndarray:
    """All `2^k` vertices of the unit box, `(2^k, k)`."""
    return np.array(list(itertools.product((0.0, 1.0), repeat=k)))


def omega_volume(points: np.ndarray) -> float:
    """Convex-hull volume (m^3) of the uncertainty region's points (scipy.spatial)."""
    from scipy.spatial import ConvexHull

    return float(ConvexHull(np.asarray(points), qhull_options="QJ").volume)
