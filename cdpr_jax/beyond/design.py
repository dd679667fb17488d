"""Design optimisation through the equilibrium (issue 11, sec. 3; beyond both papers).

The accuracy paper's worst-case error (acc. Eq. 25: `Delta p_max = max over the modulus box of
|p(L_T, E) - p_d|`) over a region of poses, as a function of design parameters, and its gradient, so that
the design can be optimised:

- a small registry of named design parameters (`PARAMETERS`, one mechanism: a getter, a setter and a
  default range each; `NAME_shared` is one value for every cable of a per-cable parameter):
  `exits` (`m x 3`), `exits_z` (the heights of the universal-joint centres `A_i`), `winch_z` (the winch
  exits' heights on the pillars, `winch_exits[:, 2]`: the dead length), `area` / `cable_diameter` (one
  cable family: the area, linear mass, breaking load and tension window of every cable scale together as
  `d^2`, the modulus stays), `mass` (the platform) and `pretension` (the lower end of the tension window
  as a fraction of the breaking load);
- `attachments` (a rigid body's attachment points `B_i`, the platform's geometry);
- `objective`: per pose `p_d` of the region, the worst case over the vertices of the modulus box (the
  maximum of a near-linear map is at a vertex: `2^m` solves) of `|p(L, E_v) - p_d|` (a rigid body's pose
  `(x, y, z, roll, pitch, yaw)`: the combined error `sqrt(|p - p_d|^2 + (rho theta)^2)` of
  `robust.pose_vector`, `theta` the angle of `R_d^T R`, `rho` the base robot's `error_scale`), with `L` the
  compensated lengths (`compensation.compensate`: the error left after compensation, about `delta p`)
  or the rigid inverse model's (`Delta p_max`); over the poses the largest, or the smooth p-norm
  `(mean w_i^p)^(1/p)`. Accessibility of every pose (the inverse model's tension distribution in the
  window, the compensated equilibrium's tensions in the window, the pulley azimuths within
  `alpha_max`) enters as an exact penalty on the most violating pose's relative violations (with a
  weight above the constraints' multipliers the penalised minimum is the constrained one); the largest
  violation is reported;
- gradients: the envelope theorem for the maxima (the active vertex, the active pose); the inverse
  model's implicit adjoint; for the compensated lengths and the active vertex's equilibrium, one Newton
  step from the converged root of their equations (`statics.cable_equations`), whose first derivatives
  are the implicit function theorem's (`_from_root`), in forward mode (one tangent per design
  coordinate). The roots come from the package's batched solves (`batch.compensate_batch`,
  `direct_batch`), without derivatives;
- `optimise`: projected Adam (optax, `optax.projections.projection_box`) in the normalised
  coordinates `u in [0, 1]^k` of the ranges, the history per step, the best iterate and a `Status`.

The per-pose terms are one batched program (`engine.map_rows`) exported like the package's others
(`exported.Exported`); the aggregation over the poses is on the host.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import Array, Float, Int

from ..accuracy.search import DEFAULT as SEARCH
from ..accuracy.search import SearchSettings, worst_case_batch
from ..batch import compensate_batch, direct_batch_counted, inverse_batch
from ..core.elimination import gauss_solve
from ..core.solvers import MAPS, Retry
from ..core.status import Status, failed, first_failed
from ..engine import SMALL, map_rows, put_rows, take_rows
from ..engine.programs import program
from ..model.pose import angles_from, exp_rotation, orientation_scale, rotation_vectors, split_pose
from ..model.robot import Robot
from ..statics.equilibrium import (
    WarmStart,
    cable_equations,
    initial_unknowns,
    inverse_geometry,
    residual,
    warm_start,
)
from ..statics.structure import straight_structure
from ..uncertainty import box as unc
from ..uncertainty.robust import pose_coordinates

log = logging.getLogger(__name__)

CLEARANCE_M = 1.0
"""The smallest height of a universal-joint centre `A_i` above its winch exit `C_i` that a design range
allows (the dead segment must leave the sheave: lever arm plus radius are ~0.15 m on am15)."""

EXITS_STEP_M = 0.5
"""Default range of `exits`: each coordinate within this of the robot's, inside the frame."""

ATTACHMENTS_STEP = 0.2
"""Default range of a rigid body's `attachments`: each coordinate within this fraction of the platform's
size (`model.pose.orientation_scale`, the farthest attachment point) of the robot's."""

WINDOW_TOL = 1e-2
"""Relative tolerance of the compensated tensions' window (the direct model's `window_tol`)."""

BALANCE_TOL = 1e-9
"""The inverse model's force balance residual (over `m g`) below which its tensions balance the weight."""

VIOLATION_TOL = 1e-4
"""A design whose largest relative violation is at most this keeps every pose accessible (`Status`)."""

SHARED = "_shared"


# ----------------------------------------------------------------------------------------------------------
# the registry of design parameters


class Parameter(NamedTuple):
    """One named design parameter: its value in a robot, the robot with another value, its default range.

    `put(robot, value)` is applied to the base robot in `PARAMETERS` order (so `pretension`, a fraction of
    the breaking load, sees the cable family's scaled breaking load); `group` names what it changes (two
    parameters of one group cannot be varied together)."""

    name: str
    unit: str
    group: str
    get: Callable[[Robot], Array]
    put: Callable[[Robot, Array], Robot]
    default_range: Callable[[Robot], tuple[np.ndarray, np.ndarray]]
    doc: str
    per_cable: bool = False
    rigid_body: bool = False  # a parameter of a rigid-body platform only


def _set(robot: Robot, **fields) -> Robot:
    names = tuple(fields)
    return eqx.tree_at(lambda r: tuple(getattr(r, k) for k in names), robot, tuple(fields[k] for k in names))


def _put_exits(robot: Robot, value) -> Robot:
    value = jnp.asarray(value, dtype=float).reshape(robot.exits.shape)
    winch = robot.winch_exits
    if robot.pulley.kind == "universal":  # the winch exits stay straight below A_i (acc. a_i along z_b)
        winch = winch.at[:, :2].set(value[:, :2])
    return _set(robot, exits=value, winch_exits=winch)


def _exits_range(robot: Robot):
    x = np.asarray(robot.exits, dtype=float)
    lo = np.maximum(x - EXITS_STEP_M, np.asarray(robot.frame_min))
    hi = np.minimum(x + EXITS_STEP_M, np.asarray(robot.frame_max))
    lo[:, 2] = np.maximum(lo[:, 2], np.asarray(robot.winch_exits)[:, 2] + CLEARANCE_M)
    return lo, hi


def _attachments_range(robot: Robot):
    B = np.asarray(robot.attachments, dtype=float)
    step = ATTACHMENTS_STEP * float(orientation_scale(B))
    return B - step, B + step


def _exits_z_range(robot: Robot):
    lo, hi = _exits_range(robot)
    z = np.asarray(robot.exits)[:, 2]
    return np.maximum(z - 3.0, lo[:, 2]), hi[:, 2]


def _winch_z_range(robot: Robot):
    z_min = float(np.asarray(robot.frame_min)[2])
    return np.full(robot.n_cables, z_min), np.asarray(robot.exits)[:, 2] - CLEARANCE_M


def _family_scale(robot: Robot, s) -> Robot:
    """Every cable of the family `s` times thicker in area (`d^2`): area, linear mass, breaking load and
    the tension window scale, the modulus does not."""
    return _set(robot, **{k: getattr(robot, k) * s for k in
                          ("area", "linear_mass", "breaking_load", "tension_min", "tension_max")})


def _mean_area(robot: Robot):
    return jnp.mean(robot.area)


def _diameter_mm(area):
    return 1e3 * jnp.sqrt(4.0 * area / jnp.pi)


def _ratio_range(lo: float, hi: float, get):
    return lambda robot: (lo * np.asarray(get(robot)), hi * np.asarray(get(robot)))


def _pretension_range(robot: Robot):
    f = np.asarray(robot.tension_min) / np.asarray(robot.breaking_load)
    cap = 0.9 * np.asarray(robot.tension_max) / np.asarray(robot.breaking_load)
    return np.minimum(0.5 * f, cap), np.minimum(2.0 * f, cap)


_BASE = (
    Parameter(
        "exits", "m", "exits", lambda r: r.exits, _put_exits, _exits_range,
        "universal-joint centres A_i (m x 3); universal pulleys keep their winch exits straight below",
    ),
    Parameter(
        "exits_z", "m", "exits", lambda r: r.exits[:, 2],
        lambda r, v: _set(r, exits=r.exits.at[:, 2].set(v)), _exits_z_range,
        "heights of the universal-joint centres A_i on the pillars", per_cable=True,
    ),
    Parameter(
        "winch_z", "m", "winch", lambda r: r.winch_exits[:, 2],
        lambda r, v: _set(r, winch_exits=r.winch_exits.at[:, 2].set(v)), _winch_z_range,
        "heights of the winch exits C_i on the pillars (the dead length is the height below A_i)",
        per_cable=True,
    ),
    Parameter(
        "area", "m^2", "cable", _mean_area, lambda r, v: _family_scale(r, v / _mean_area(r)),
        _ratio_range(0.5, 2.0, _mean_area),
        "cable area (one family: area, linear mass, breaking load and tension window scale with it)",
    ),
    Parameter(
        "cable_diameter", "mm", "cable", lambda r: _diameter_mm(_mean_area(r)),
        lambda r, v: _family_scale(r, (v / _diameter_mm(_mean_area(r))) ** 2),
        _ratio_range(0.5**0.5, 2.0**0.5, lambda r: _diameter_mm(_mean_area(r))),
        "diameter of the circle of the cable's area, d = sqrt(4 S / pi) (the metallic-equivalent "
        "diameter for a metallic area); one family, everything scales with d^2",
    ),
    Parameter(
        "mass", "kg", "mass", lambda r: r.mass, lambda r, v: _set(r, mass=jnp.asarray(v, dtype=float)),
        _ratio_range(0.5, 2.0, lambda r: r.mass), "platform mass",
    ),
    Parameter(
        "attachments", "m", "platform", lambda r: r.attachments,
        lambda r, v: _set(r, attachments=jnp.asarray(v, dtype=float).reshape(r.attachments.shape)),
        _attachments_range,
        "a rigid body's attachment points B_i (m x 3, platform frame): the platform's geometry",
        rigid_body=True,
    ),
    Parameter(
        "pretension", "1", "pretension", lambda r: r.tension_min / r.breaking_load,
        lambda r, v: _set(r, tension_min=v * r.breaking_load), _pretension_range,
        "lower end of the tension window as a fraction of the breaking load (am15: 5 %)", per_cable=True,
    ),
)


def _shared(p: Parameter) -> Parameter:
    """One value for every cable of the per-cable parameter `p`."""

    def put(robot, v):
        return p.put(robot, jnp.broadcast_to(jnp.asarray(v, dtype=float), (robot.n_cables,)))

    def default_range(robot):
        lo, hi = p.default_range(robot)
        return np.asarray(np.max(lo)), np.asarray(np.min(hi))

    return Parameter(p.name + SHARED, p.unit, p.group, lambda r: jnp.mean(p.get(r)), put, default_range,
                     p.doc + " (one value for every cable)")


PARAMETERS: dict[str, Parameter] = {}
for _p in _BASE:
    PARAMETERS[_p.name] = _p
    if _p.per_cable:
        PARAMETERS[_p.name + SHARED] = _shared(_p)
del _p


class DesignSpace(eqx.Module):
    """The varied parameters (`names`, in `PARAMETERS` order) and their ranges (an `uncertainty.Box` over
    design names: physical `lo`/`hi`, normalised coordinates `u in [0, 1]^k`)."""

    ranges: unc.Box
    names: tuple[str, ...] = eqx.field(static=True)

    @property
    def size(self) -> int:
        return self.ranges.size

    def values(self, robot: Robot) -> dict:
        """The design parameters of `robot` (physical units)."""
        return {k: PARAMETERS[k].get(robot) for k in self.names}

    def unit(self, robot: Robot) -> Float[Array, " k"]:
        """`robot`'s design in normalised coordinates."""
        return self.ranges.to_unit(self.values(robot))

    def apply(self, robot: Robot, u: Float[Array, " k"]) -> Robot:
        """`robot` with the design at normalised coordinates `u` (jittable)."""
        theta = self.ranges.from_unit(jnp.asarray(u, dtype=float))
        for k in self.names:
            robot = PARAMETERS[k].put(robot, theta[k])
        return robot


def make_space(robot: Robot, names: Sequence[str], ranges: Mapping[str, tuple] | None = None) -> DesignSpace:
    """The `DesignSpace` of `names` (each a key of `PARAMETERS`) with their default ranges, or `ranges`
    (`{name: (lo, hi)}`, broadcast to the parameter's shape). Validated before anything is jitted: unknown
    or conflicting names (two of one group), empty or inverted ranges, the robot's own value outside its
    range, winch exits allowed within `CLEARANCE_M` of the exits. Raises `ValueError`."""
    names = list(dict.fromkeys(names))
    if not names:
        raise ValueError("design: give at least one parameter to vary")
    for k in names:
        if k not in PARAMETERS:
            raise ValueError(f"design: unknown parameter {k!r}; expected one of {', '.join(PARAMETERS)}")
        if PARAMETERS[k].rigid_body and not robot.rigid_body:
            raise ValueError(f"design: {k!r} is a rigid-body platform's parameter; robot {robot.name!r} is a "
                             "point mass (no platform.attachments_m)")
    groups: dict[str, str] = {}
    for k in names:
        g = PARAMETERS[k].group
        if g in groups:
            raise ValueError(f"design: {groups[g]!r} and {k!r} set the same robot fields; vary one of them")
        groups[g] = k
    ranges = dict(ranges or {})
    for k in ranges:
        if k not in names:
            raise ValueError(f"design: a range for {k!r}, which is not varied")
    names = [k for k in PARAMETERS if k in names]  # the registry's order: setters compose
    lo, hi = {}, {}
    for k in names:
        p = PARAMETERS[k]
        value = np.asarray(p.get(robot), dtype=float)
        a, b = ranges[k] if k in ranges else p.default_range(robot)
        try:
            a = np.broadcast_to(np.asarray(a, dtype=float), value.shape).copy()
            b = np.broadcast_to(np.asarray(b, dtype=float), value.shape).copy()
        except ValueError:
            raise ValueError(f"design range of {k!r}: cannot broadcast to its shape {value.shape}") from None
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))) or np.any(a > b):
            raise ValueError(f"design range of {k!r}: need finite lo <= hi, got {a.tolist()} .. {b.tolist()}")
        if np.any(value < a - 1e-12 * np.abs(a)) or np.any(value > b + 1e-12 * np.abs(b)):
            raise ValueError(f"design range of {k!r}: the robot's value {value.tolist()} {p.unit} is outside "
                             f"{a.tolist()} .. {b.tolist()}")
        if k.startswith(("area", "cable_diameter", "mass")) and np.any(a <= 0):
            raise ValueError(f"design range of {k!r}: must be > 0, got {a.tolist()}")
        lo[k], hi[k] = a, b
    _check_clearance(robot, names, lo, hi)
    as_jax = lambda d: {k: jnp.asarray(v) for k, v in d.items()}  # noqa: E731
    box = unc.Box(lo=as_jax(lo), hi=as_jax(hi), names=tuple(names))
    return DesignSpace(ranges=box, names=tuple(names))


def _check_clearance(robot: Robot, names, lo, hi) -> None:
    """Every design of the ranges keeps each winch exit `CLEARANCE_M` below its universal joint (where the
    design moves either: a robot whose winch exits are its exits, e.g. point pulleys without a dead
    length, is not checked when neither is varied)."""
    if not any(PARAMETERS[k].group in ("exits", "winch") for k in names):
        return
    exits_lo = np.asarray(robot.exits)[:, 2]
    winch_hi = np.asarray(robot.winch_exits)[:, 2]
    for k in names:
        base = k.removesuffix(SHARED)
        if base == "exits":
            exits_lo = np.broadcast_to(lo[k][:, 2], exits_lo.shape)
        elif base == "exits_z":
            exits_lo = np.broadcast_to(lo[k], exits_lo.shape)
        elif base == "winch_z":
            winch_hi = np.broadcast_to(hi[k], winch_hi.shape)
    if np.any(winch_hi > exits_lo - CLEARANCE_M + 1e-12):
        raise ValueError(
            f"design ranges: a winch exit could come within {CLEARANCE_M:g} m of its universal joint "
            f"(winch z up to {winch_hi.tolist()}, exits z down to {exits_lo.tolist()}); narrow the ranges"
        )


# ----------------------------------------------------------------------------------------------------------
# the objective at one pose


class Settings(eqx.Module):
    """What the objective computes: the aggregation over poses, the lengths, the penalty weight, the solver
    of the solves without derivatives (hashable; the compiled terms do not depend on it)."""

    kind: str = eqx.field(static=True, default="max")  # "max" | "pnorm" over the poses
    p: float = eqx.field(static=True, default=8.0)  # the p-norm's exponent
    compensated: bool = eqx.field(static=True, default=True)  # lengths: compensated, else rigid IGM
    penalty: float = eqx.field(static=True, default=0.5)  # m per unit of the largest relative violation
    strategy: Retry = eqx.field(static=True, default=MAPS)  # the solves without derivatives

    def __check_init__(self):
        if self.kind not in ("max", "pnorm"):
            raise ValueError(f"objective: kind must be 'max' or 'pnorm', got {self.kind!r}")
        if not self.p >= 1:
            raise ValueError(f"objective: the p-norm's exponent must be >= 1, got {self.p}")
        if not self.penalty >= 0:
            raise ValueError(f"objective: the penalty weight must be >= 0, got {self.penalty}")


DEFAULT = Settings()


class PoseTerms(eqx.Module):
    """Per pose: the worst case over the box's vertices, the accessibility penalty, their gradients in the
    normalised design coordinates, the violations, and which vertex is active."""

    worst: Float[Array, ""]  # max over the converged vertices of |p - p_d| (m); NaN where it failed
    d_worst: Float[Array, " k"]
    penalty: Float[Array, ""]  # sum of the relative violations
    d_penalty: Float[Array, " k"]
    window: Float[Array, ""]  # largest relative violation of the tension window (inverse model, compensation)
    pulley: Float[Array, ""]  # largest relative excess of |alpha_i| over alpha_max
    vertex: Int[Array, ""]  # the active vertex (row of `uncertainty.vertices`)
    n_failed: Int[Array, ""]  # solves that did not converge (the vertices', the compensation's)
    lengths: Float[Array, " m"]  # the commanded lengths (compensated or rigid)


def _relu(x):
    return jnp.maximum(x, 0.0)


def _structure(robot: Robot, inv):
    """`(W, f)` of the inverse model's solution `inv` (`structure.straight_structure`: the unit vectors from
    the attachment points to the sheave exits `D_i`; `k x m`, `k` 3 or 6), differentiable."""
    s = straight_structure(robot, inv)
    return s.W, s.f


def _violations(robot: Robot, inv, tensions, counted=True):
    """Relative violations (>= 0 where violated) of the pose's accessibility: the inverse model's tension
    distribution (its wrench balance residual `|W tau - f|` over `m g`, a rigid body's moments over
    `m g rho`: nonzero when no tensions in the window balance the weight), the compensated tensions at
    both ends of the useful segments (with `WINDOW_TOL`, over `tension_max`; `counted` 0 leaves them out),
    the pulley azimuths (over `alpha_max`)."""
    W, f = _structure(robot, inv)
    scale = robot.mass * robot.g
    if robot.rigid_body:
        rho = orientation_scale(robot.attachments)
        scale = scale * jnp.concatenate([jnp.ones(3), jnp.full(3, rho)])
    balance = unc.safe_norm((W @ inv.tension - f) / scale)
    window = [_relu(balance - BALANCE_TOL)[None]]
    lo, hi = robot.tension_min * (1 - WINDOW_TOL), robot.tension_max * (1 + WINDOW_TOL)
    for T in tensions:
        window += [jnp.where(counted, _relu(lo - T), 0.0) / robot.tension_max,
                   jnp.where(counted, _relu(T - hi), 0.0) / robot.tension_max]
    pulley = _relu(jnp.abs(inv.alpha) - robot.pulley.alpha_max) / robot.pulley.alpha_max
    return jnp.concatenate(window), pulley


def _level_basis(robot: Robot, inv):
    """A basis of the null space of the inverse model's structure matrix `W` (`_structure`, `k x m`),
    differentiable: the projection `(I - W^T (W W^T)^-1 W) R` of a fixed generic `(m, m - k)` matrix `R`,
    columns normalised. The tension-level condition `N^T (T_P - tau) = 0` of
    `compensation.compensate` depends on the subspace only, so its derivatives are the subspace's. (A full
    SVD, as `compensate` uses, has no derivative in JAX; and the XLA CPU runtime of jax 0.10 was seen to
    hang on a batched SVD or QR inside this program.)"""
    W, _ = _structure(robot, inv)
    k, m = W.shape
    R = jnp.asarray(np.random.default_rng(0).standard_normal((m, m - k)))
    N = R - W.T @ gauss_solve(W @ W.T, W @ R)
    return N / jnp.linalg.norm(N, axis=0, keepdims=True)


def _from_root(equations, robot: Robot, y0):
    """`y0 - J^-1 equations(robot, y0)`, `J = d equations / dy` at the root `y0` held fixed: one Newton
    step from a root, whose value is `y0` (to the solve's tolerance) and whose first derivatives in the
    robot's leaves are the implicit function theorem's, `-J^-1 d equations / d robot`."""
    y0 = jax.lax.stop_gradient(y0)
    J = jax.jacfwd(lambda y: equations(jax.lax.stop_gradient(robot), y))(y0)
    return y0 - gauss_solve(jax.lax.stop_gradient(J), equations(robot, y0))


def _direct_equations(lengths):
    """The direct model's `7 m + k` equations (acc. Eq. 20) in its unknowns `y` (`equilibrium.residual`:
    the platform's `p`, a rigid body's rotation vector too, then the cables') at `lengths`."""
    return lambda robot, y: residual(robot, y, lengths)


def _pose_error(robot: Robot, y, p_d, rho):
    """The error vector of the direct model's unknowns `y` from the pose `p_d`: `p - p_d`, and for a rigid
    body `rho log(R_d^T R)` too (`robust.pose_coordinates`; its length is the combined error)."""
    p, R_d = split_pose(p_d)
    R = exp_rotation(y[3:6]) if robot.rigid_body else None
    return pose_coordinates(robot, y[:3], R, R_d, rho) - jnp.concatenate([p, jnp.zeros(robot.pose_size - 3)])


def _compensation_equations(p_d, inv, N):
    """The compensation's `7 m` equations (`compensation.compensate`) in the per-cable unknowns `z`."""

    def equations(robot, z):
        m = robot.n_cables
        balance, per_cable, q = cable_equations(robot, p_d, z.reshape(7, m))
        level = N.T @ (q["T_P"] - inv.tension) / (robot.mass * robot.g)
        return jnp.concatenate([balance, per_cable.reshape(-1), level])

    return equations


def pose_terms(robot: Robot, space: DesignSpace, u: Float[Array, " k"], row: dict) -> PoseTerms:
    """The objective's terms at one pose for the design `u` of `space` on `robot`, from the solves made
    without derivatives (`row`: the pose `p_d`; `compensated` (bool); the compensated equilibrium
    `nominal` (a `WarmStart`; with rigid lengths any finite one, unused); the active vertex's moduli `E`
    and equilibrium `vertex` (a `WarmStart`); `ok`, `vertex_index`, `n_failed`). Derivatives in `u`
    (forward mode, one tangent per coordinate): the inverse model's (implicit), the compensated lengths'
    (`_from_root` on the compensation's equations at the compensated equilibrium), the active vertex's
    (`_from_root` on the direct model's equations at its equilibrium, with those lengths): the envelope
    theorem, the gradient of a max is the active vertex's. Jittable, vmappable over rows; one program
    for both kinds of lengths."""
    p_d, compensated = row["p_d"], row["compensated"]
    rho = error_scale(robot)

    def terms(u):
        r = space.apply(robot, u)
        inv = inverse_geometry(r, p_d)
        z0 = initial_unknowns(r, row["nominal"])[r.pose_size:]
        z = _from_root(_compensation_equations(p_d, inv, _level_basis(r, inv)), r, z0)
        q = cable_equations(r, p_d, z.reshape(7, r.n_cables))[2]
        L = jnp.where(compensated, q["L_T"], inv.lengths)
        window, pulley = _violations(r, inv, (q["T_P"], q["T_D"]), compensated)
        pen = jnp.sum(window) + jnp.sum(pulley)
        r_v = r.with_modulus(row["E"])
        y = _from_root(_direct_equations(L), r_v, initial_unknowns(r_v, row["vertex"]))
        worst = unc.safe_norm(_pose_error(r, y, p_d, rho))
        return jnp.stack([worst, pen]), (worst, pen, jnp.max(window), jnp.max(pulley), L)

    jac, (worst, pen, window, pulley, L) = jax.jacfwd(terms, has_aux=True)(u)
    ok = row["ok"] & jnp.all(jnp.isfinite(jac))
    return PoseTerms(jnp.where(ok, worst, jnp.nan), jnp.where(ok, jac[0], 0.0), pen,
                     jnp.where(jnp.isfinite(jac[1]), jac[1], 0.0), window, pulley, row["vertex_index"],
                     row["n_failed"], jax.lax.stop_gradient(L))


def _terms_fn():
    def one(shared, row):
        robot, space, u = shared
        return pose_terms(robot, space, u, row)

    return program("design_terms", lambda: jax.jit(jax.vmap(one, in_axes=(None, 0))))


def error_scale(robot: Robot):
    """The length (m per rad) that weighs a rigid body's orientation error in the objective: the base
    robot's `orientation_scale` (its farthest attachment point; fixed while the design varies, so that the
    objective keeps its units), 1 for the point mass (no orientation)."""
    return orientation_scale(robot.attachments) if robot.rigid_body else jnp.ones(())


def check_box(box: unc.Box) -> unc.Box:
    """The uncertainty box of the objective: a modulus box (`uncertainty.modulus_box` or `make_box` with
    `E` only), whose vertices are rows of moduli; else `ValueError`."""
    if tuple(box.names) != ("E",):
        raise ValueError(f"design: the uncertainty box must bound the moduli E only, got {list(box.names)}")
    return box


class Solves(NamedTuple):
    """The direct solves of one evaluation of the objective (`solve_roots`: the compensated equilibria and
    every vertex at every pose), by `Settings.strategy`."""

    rows: int = 0  # direct solves (rows of `batch.direct_batch`)
    retried: int = 0  # rows the strategy's first solver left unconverged, solved again by the later ones
    unconverged: int = 0  # rows still unconverged after every stage (`Status.NOT_CONVERGED`)


def solve_roots(robot: Robot, space: DesignSpace, box: unc.Box, u, points, settings: Settings = DEFAULT
                ) -> tuple[dict, np.ndarray, Solves]:
    """The solves without derivatives at the design `u`, through the package's batched programs
    (`batch.inverse_batch`, `compensate_batch`, `direct_batch`: the compensated equilibrium, then every
    vertex of the box at every pose from the inverse model's rigid start): `(rows, worst, solves)`, the
    rows of `pose_terms`, the per-pose worst case over the converged vertices (m; NaN where none
    converged or the lengths failed: the objective's value alone, what finite differences would
    evaluate) and the counts of the direct solves (`Solves`)."""
    points = np.asarray(points, dtype=float)
    n, m = len(points), robot.n_cables
    r = space.apply(robot, jnp.asarray(u, dtype=float))
    inv = inverse_batch(r, points)
    if settings.compensated:
        c = compensate_batch(r, points)
        L, solved = np.asarray(c.lengths), ~failed(c.status)
        nominal, retried = direct_batch_counted(r, L, None, inv, strategy=settings.strategy)  # NaN: failed
        solved &= ~failed(nominal.status)
        solves = Solves(n, retried, int(np.sum(failed(nominal.status))))
    else:
        L, solved = np.asarray(inv.lengths), np.asarray(inv.converged)
        nominal = None
        solves = Solves()
    lo, hi = np.asarray(box.lo["E"], dtype=float), np.asarray(box.hi["E"], dtype=float)
    E = lo + unc.vertices(box.size) * (hi - lo)  # (2^m, m): the box's vertices
    nv = len(E)
    err = np.full((n, nv), -np.inf)  # |p - p_d| (a rigid body's combined error) at each converged vertex
    n_failed = np.ones(n, dtype=np.int32)
    rotation = np.tile(np.eye(3), (n, 1, 1)) if robot.rigid_body else None
    warm = WarmStart(np.full((n, 3), np.nan), *[np.full((n, m), np.nan) for _ in range(7)], rotation)
    idx = np.flatnonzero(solved)  # the poses whose lengths exist: every vertex of the box at each
    if len(idx):
        pose = np.repeat(idx, nv)
        d, retried = direct_batch_counted(r, L[pose], np.tile(E, (len(idx), 1)), take_rows(inv, pose),
                                          strategy=settings.strategy)
        ok = ~failed(d.status)
        solves = Solves(solves.rows + len(pose), solves.retried + retried,
                        solves.unconverged + int(np.sum(~ok)))
        dist = pose_errors(robot, d, points[pose])
        err[idx] = np.where(ok, dist, -np.inf).reshape(-1, nv)
        n_failed[idx] = (~ok).reshape(-1, nv).sum(axis=1)
        j = np.argmax(err[idx], axis=1)
        warm = put_rows(warm, idx, take_rows(warm_start(d), j + nv * np.arange(len(idx))))
    j = np.argmax(err, axis=1)
    good = solved & np.isfinite(err).any(axis=1)
    rows = {
        "p_d": points,
        "compensated": np.full(n, settings.compensated),
        "nominal": warm_start(nominal) if nominal is not None else warm,
        "E": E[j],
        "vertex": warm,
        "ok": good,
        "vertex_index": j.astype(np.int32),
        "n_failed": n_failed,
    }
    rows = jax.tree_util.tree_map(lambda x: np.nan_to_num(np.asarray(x)), rows)  # failed rows: finite inputs
    return rows, np.where(good, err.max(axis=1), np.nan), solves


def pose_errors(robot: Robot, d, points) -> np.ndarray:
    """The objective's error of each row of the direct solves `d` from its pose (host arrays, m): `|p -
    p_d|`, and for a rigid body `sqrt(|p - p_d|^2 + (rho theta)^2)`, `theta` the angle of `R_d^T R` and
    `rho` the `error_scale` (what `pose_terms` differentiates)."""
    dp = np.linalg.norm(np.asarray(d.p) - points[:, :3], axis=-1)
    if not robot.rigid_body:
        return dp
    theta = angles_from(points[:, 3:], d.rotation)
    return np.hypot(dp, float(error_scale(robot)) * theta)


def terms_from_roots(robot: Robot, space: DesignSpace, u, rows: dict, *, sharding="auto") -> PoseTerms:
    """`pose_terms` at every row of `rows` (`solve_roots`), through one batched program (`engine.map_rows`,
    calls of `engine.SMALL` rows; host arrays out)."""
    shared = (robot.for_programs(rigid_body=True), space, jnp.asarray(u, dtype=float))
    return map_rows(_terms_fn(), shared, rows, cap=SMALL, sharding=sharding)


def terms_batch(robot: Robot, space: DesignSpace, box: unc.Box, u, points, settings: Settings = DEFAULT,
                *, sharding="auto") -> PoseTerms:
    """`pose_terms` at every pose of `points` (host arrays out): `solve_roots`, then `terms_from_roots`."""
    rows, _, _ = solve_roots(robot, space, box, u, points, settings)
    return terms_from_roots(robot, space, u, rows, sharding=sharding)


def _evaluate(robot: Robot, space: DesignSpace, box: unc.Box, u, points, settings: Settings,
              tol: float = VIOLATION_TOL) -> ObjectiveValue:
    """`aggregate(terms_batch(...))` with the counts of its direct solves (`ObjectiveValue.solves`)."""
    rows, _, solves = solve_roots(robot, space, box, u, points, settings)
    t = terms_from_roots(robot, space, u, rows)
    return aggregate(t, settings, tol=tol)._replace(solves=solves)


# ----------------------------------------------------------------------------------------------------------
# the objective over a region


class ObjectiveValue(NamedTuple):
    """The objective at one design (host values; lengths in m)."""

    value: float  # error + penalty: what is minimised
    grad: np.ndarray  # d value / d u (normalised coordinates)
    error: float  # the largest (or p-norm of the) per-pose worst case, m
    penalty: float
    violation: float  # the largest relative violation of accessibility over the poses
    window: float  # ... of the tension window
    pulley: float  # ... of the pulley limits
    n_failed: int  # solves that did not converge (their poses are left out of the error)
    worst: np.ndarray  # per pose (m)
    status: int  # a `Status`: NOT_CONVERGED, TENSION_WINDOW, PULLEY_LIMIT (a violation > tol) or CONVERGED
    solves: Solves = Solves()  # the direct solves of the evaluation (`objective`, `optimise`; else zeros)


def aggregate(t: PoseTerms, settings: Settings, *, tol: float = VIOLATION_TOL) -> ObjectiveValue:
    """The objective over the poses from their terms: the largest worst case (its gradient: the active
    pose's) or `(mean w_i^p)^(1/p)` (gradient `mean((w_i / J)^(p-1) dw_i)`), plus `penalty` times the largest
    of the poses' penalties (an exact L-infinity penalty: its gradient is the most violating pose's, of the
    size of the error's, so that Adam's moments are not swamped when a step leaves the accessible set).
    Poses whose worst case failed are left out (`n_failed`)."""
    w = np.asarray(t.worst, dtype=float)
    dw = np.asarray(t.d_worst, dtype=float)
    ok = np.isfinite(w)
    if not ok.any():
        error, g = float("nan"), np.zeros(dw.shape[1])
    elif settings.kind == "max":
        i = int(np.argmax(np.where(ok, w, -np.inf)))
        error, g = float(w[i]), dw[i]
    else:
        wk, dk = w[ok], dw[ok]
        error = float(np.mean(wk**settings.p) ** (1.0 / settings.p))
        g = np.mean((wk / error)[:, None] ** (settings.p - 1) * dk, axis=0) if error > 0 else 0.0 * dk[0]
    v = np.asarray(t.penalty, dtype=float)
    i = int(np.argmax(v))
    pen, g_pen = float(settings.penalty * v[i]), settings.penalty * np.asarray(t.d_penalty)[i]
    window, pulley = float(np.max(t.window)), float(np.max(t.pulley))
    n_failed = int(np.sum(t.n_failed))
    status = int(first_failed({Status.NOT_CONVERGED: n_failed > 0, Status.TENSION_WINDOW: window > tol,
                               Status.PULLEY_LIMIT: pulley > tol}))
    return ObjectiveValue(error + pen, g + g_pen, error, pen, max(window, pulley), window, pulley, n_failed,
                          w, status)


def check_points(robot: Robot, points) -> np.ndarray:
    """`points` as `(n, k)` finite poses inside the frame, or `ValueError`: positions (`k = 3`), or a rigid
    body's `(x, y, z, roll, pitch, yaw)` (`k = 6`, m and degrees)."""
    points = np.asarray(points, dtype=float)
    k = robot.pose_size
    if points.ndim != 2 or points.shape[1] != k or len(points) == 0:
        what = "(x, y, z)" if k == 3 else "(x, y, z, roll, pitch, yaw)"
        raise ValueError(f"region: expected poses {what} of shape (n, {k}), n >= 1, got {points.shape}")
    lo, hi = np.asarray(robot.frame_min), np.asarray(robot.frame_max)
    x = points[:, :3]
    bad = ~np.all(np.isfinite(points), axis=1) | ~np.all((x >= lo - 1e-9) & (x <= hi + 1e-9), axis=1)
    if bad.any():
        raise ValueError(f"region: {int(bad.sum())} pose(s) outside the frame {lo.tolist()}..{hi.tolist()}, "
                         f"e.g. {points[bad][0].tolist()}")
    return points


def objective(robot: Robot, space: DesignSpace, points, box: unc.Box, u=None,
              settings: Settings = DEFAULT) -> ObjectiveValue:
    """The objective over a region at one design, its gradient in the design, the accessibility
    violation and a status (see `aggregate`).

    Parameters:

    - `robot`: the `Robot` the design is applied to.
    - `space`: the `DesignSpace` (`make_space`).
    - `points`: the region's poses (n, 3), m, finite and inside the frame (else `ValueError`).
    - `box`: the uncertainty box, moduli only (`modulus_box`; else `ValueError`).
    - `u`: the design in normalised coordinates (k,), in [0, 1]; default None, `robot`'s own.
    - `settings`: the objective's `Settings` (aggregation, compensated or rigid lengths, penalty, the
      solves' strategy).

    Returns:

    - `ObjectiveValue`: `value` (error + penalty, m) and its `grad` in `u` (k,); `error` (m), `penalty`,
      `violation`, `window`, `pulley`; `n_failed` (solves that did not converge: their poses are left
      out of the error); `worst` per pose (n,), m; `status` (`NOT_CONVERGED` where a solve failed,
      `TENSION_WINDOW` or `PULLEY_LIMIT` where a violation exceeds `VIOLATION_TOL`, else `CONVERGED`);
      `solves`, the counts of its direct solves (`Solves`)."""
    points = check_points(robot, points)
    check_box(box)
    u = space.unit(robot) if u is None else jnp.asarray(u, dtype=float)
    return _evaluate(robot, space, box, u, points, settings)


# ----------------------------------------------------------------------------------------------------------
# the optimisation


class DesignResult(NamedTuple):
    """`optimise`'s result: the designs before and after (normalised and physical), the robot after, the
    objective at both, the history per step and a status (`Status`: the final objective's)."""

    names: tuple[str, ...]
    u_before: np.ndarray
    u_after: np.ndarray
    parameters_before: dict
    parameters_after: dict
    robot: Robot  # the robot with the design after
    before: ObjectiveValue
    after: ObjectiveValue
    history: dict  # per step: "value", "error", "violation" (m, m, 1), "u" (steps, k), "solves" (steps, 3)
    best_step: int
    status: int

    @property
    def solves_total(self) -> Solves:
        """The direct solves of the whole optimisation (every evaluation's `Solves`, summed)."""
        return Solves(*(int(v) for v in np.sum(np.asarray(self.history["solves"], dtype=int).reshape(-1, 3),
                                                axis=0)))


def _physical(space: DesignSpace, u) -> dict:
    return {k: np.asarray(v) for k, v in space.ranges.from_unit(jnp.asarray(u)).items()}


def optimise(robot: Robot, names: Sequence[str] | DesignSpace, points, box: unc.Box, *, steps: int = 20,
             learning_rate: float = 0.1, b1: float = 0.5, settings: Settings = DEFAULT,
             ranges: Mapping | None = None, tol: float = VIOLATION_TOL) -> DesignResult:
    """Minimise the objective over `points` in the design `names` (or a `DesignSpace`) by projected Adam
    in normalised coordinates, `steps` gradient steps (`learning_rate`: a fraction of each range per step,
    cosine-decayed to a tenth). The result is the best iterate: the lowest objective among those whose
    solves converged and whose violation is at most `tol`, else the lowest.

    Parameters:

    - `robot`: the `Robot` whose design is the start.
    - `names`: the design parameters to vary (keys of `PARAMETERS`), or a `DesignSpace`.
    - `points`: the region's poses (n, 3), m, inside the frame.
    - `box`: the modulus box (`modulus_box`).
    - `steps`: the gradient steps, >= 0 (default 20; `steps + 1` evaluations).
    - `learning_rate`: the first step, a fraction of each range, > 0 (default 0.1).
    - `b1`: Adam's first-moment decay in [0, 1) (default 0.5: a short memory, so that the penalty's push
      back from a step that left the accessible set does not last for many steps).
    - `settings`: the objective's `Settings`.
    - `ranges`: `{name: (lo, hi)}` for `make_space` (default None, the registry's; ignored with a
      `DesignSpace`).
    - `tol`: the largest violation of an acceptable iterate (default `VIOLATION_TOL`, 1e-4).

    Returns:

    - `DesignResult`: the `names`, the designs before and after (`u_before`, `u_after`,
      `parameters_before`, `parameters_after` in physical units), the `robot` with the design after, the
      `ObjectiveValue` `before` and `after`, the `history` per evaluation (`value`, `error`, `violation`,
      `u`, and `solves` (steps + 1, 3): each evaluation's `Solves`, the direct solves' `rows`,
      `retried`, `unconverged`; `solves_total` sums them), the `best_step` and `status` (the best
      iterate's objective status). Bad `steps`, `learning_rate` or `b1`, names, ranges, points or box
      raise `ValueError`."""
    if steps < 0 or not learning_rate > 0 or not 0 <= b1 < 1:
        raise ValueError(f"optimise: need steps >= 0, learning_rate > 0 and 0 <= b1 < 1, got {steps}, "
                         f"{learning_rate}, {b1}")
    space = names if isinstance(names, DesignSpace) else make_space(robot, names, ranges)
    points = check_points(robot, points)
    check_box(box)
    opt = optax.adam(optax.cosine_decay_schedule(learning_rate, max(steps, 1), alpha=0.1), b1=b1)
    u = jnp.clip(space.unit(robot), 0.0, 1.0)
    state = opt.init(u)
    hist = {"value": [], "error": [], "violation": [], "u": [], "solves": []}
    evals = []
    for t in range(steps + 1):
        ev = _evaluate(robot, space, box, u, points, settings, tol)
        evals.append(ev)
        values = (ev.value, ev.error, ev.violation, np.asarray(u), list(ev.solves))
        for k, v in zip(hist, values, strict=True):
            hist[k].append(v)
        log.info("design step %d: objective %.4f mm (error %.4f mm, violation %.2e)", t, 1e3 * ev.value,
                 1e3 * ev.error, ev.violation)
        if t == steps:
            break
        upd, state = opt.update(jax.device_put(ev.grad), state, u)
        u = optax.projections.projection_box(optax.apply_updates(u, upd), 0.0, 1.0)
    ok = np.array([e.status == Status.CONVERGED and np.isfinite(e.value) for e in evals])
    vals = np.array([e.value if np.isfinite(e.value) else np.inf for e in evals])
    best = int(np.argmin(np.where(ok, vals, np.inf))) if ok.any() else int(np.argmin(vals))
    u_best = hist["u"][best]
    return DesignResult(
        names=space.names,
        u_before=hist["u"][0],
        u_after=u_best,
        parameters_before=_physical(space, hist["u"][0]),
        parameters_after=_physical(space, u_best),
        robot=space.apply(robot, jnp.asarray(u_best)),
        before=evals[0],
        after=evals[best],
        history={k: np.asarray(v) for k, v in hist.items()},
        best_step=best,
        status=evals[best].status,
    )


# ----------------------------------------------------------------------------------------------------------
# verification


class Verification(NamedTuple):
    """The worst case at every pose of a region, by the independent worst-case search (host arrays, m).

    For a rigid body the search maximises the position error and the orientation error separately
    (`worst`, `worst_orientation`), and the objective's combined error at the worst vertex lies between
    `max(worst, rho worst_orientation)` and `bound = sqrt(worst^2 + (rho worst_orientation)^2)`."""

    worst: np.ndarray  # per pose; NaN where the pose is not accessible or the search failed there
    accessible: np.ndarray  # the inverse model's accessibility (and the lengths exist)
    n_failed: int  # the search's solves that did not converge, over every pose
    worst_orientation: np.ndarray | None = None  # a rigid body's Delta theta_max per pose (rad)
    rho: float = 1.0  # the objective's `error_scale` (m per rad)

    @property
    def max(self) -> float:
        return _nanmax(self.worst)

    @property
    def max_orientation(self) -> float:
        """The largest `Delta theta_max` (rad; NaN for the point mass)."""
        return float("nan") if self.worst_orientation is None else _nanmax(self.worst_orientation)

    @property
    def bound(self) -> np.ndarray:
        """Per pose, the upper bound of the combined error, m (`worst` for the point mass)."""
        if self.worst_orientation is None:
            return self.worst
        return np.hypot(self.worst, self.rho * self.worst_orientation)

    @property
    def max_bound(self) -> float:
        """The largest `bound` over the poses, m."""
        return _nanmax(self.bound)


def _nanmax(x) -> float:
    return float(np.nanmax(x)) if np.isfinite(x).any() else float("nan")


def verify(robot: Robot, box: unc.Box, points, *, compensated: bool = True,
           settings: SearchSettings = SEARCH) -> Verification:
    """The worst case over `box` at every pose of `points` for `robot` (e.g. an optimised design), by
    `search.worst_case_batch` (the staged search over the whole box, not only its vertices), the platform
    commanded with the compensated lengths (`compensated`) or the rigid inverse model's, errors from the
    pose: what `objective` computes, by another method, on any grid (a denser one, a full map). For a
    rigid body (poses `(x, y, z, roll, pitch, yaw)`) also the orientation error's worst case (see
    `Verification`)."""
    points = check_points(robot, points)
    inv = inverse_batch(robot, points)
    L = np.asarray(compensate_batch(robot, points).lengths) if compensated else np.asarray(inv.lengths)
    ok = np.asarray(inv.accessible) & np.all(np.isfinite(L), axis=1)
    idx = np.flatnonzero(ok)
    rows = eqx.tree_at(lambda i: i.lengths, take_rows(inv, idx), L[idx])
    quantities = {"position": points[idx, :3]}
    if robot.rigid_body:
        quantities["orientation"] = rotation_vectors(points[idx, 3:])
    worst, n_failed = {}, 0
    for quantity, ref in quantities.items():
        worst[quantity] = np.full(len(points), np.nan)
        if len(idx):
            wc = worst_case_batch(robot, box, rows, ref, settings=settings, quantity=quantity)
            worst[quantity][idx] = np.where(failed(wc.status), np.nan, wc.value)
            n_failed += int(np.sum(wc.n_failed))
    return Verification(worst["position"], ok, n_failed, worst.get("orientation"), float(error_scale(robot)))
