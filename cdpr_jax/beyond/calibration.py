"""Calibration (issue 11, sec. 2): identify robot parameters from measured (commanded lengths, platform
position) pairs by least squares through the direct geometrico-catenary model (acc. Sec. 2.2), the
experiment design that says where to measure, and the smaller modulus box that the estimate makes.

- Parameters by name (`PARAMS`): `E` (m moduli), `exits` and `winch_exits` (m x 3, m), `mass` (kg),
  `pulley_cog` (3, m, the moving parts' centre of gravity in the pulley frame); a rigid-body platform's
  `attachments` (m x 3, m) and `cog` (3, m), in the platform frame. Internally each is scaled
  (`x`): `E` and `mass` relative to their initial value, positions in metres. The singular values, the
  directions and the identifiability test are in these scaled units.
- Bounds by a transform, not by clipping: the least squares runs in `z` with
  `x = c + w tanh((z - c) / w)` (`c`, `w` the centre and half-width of the bounds), so every iterate is
  inside the bounds and the map is the identity at the centre; the covariance is computed from the
  Jacobian in `x` itself. An estimate within `1e-6` (relative to the width) of a bound is flagged
  `at_bound` (its standard deviation is then the unconstrained one's, a lower bound on the truth).
  Default bounds (`default_bounds`): `E` and `mass` in [0.2, 5] x initial, positions initial +- 0.5 m,
  `pulley_cog` initial +- 0.1 m.
- Residual `r_k(x) = p(x; L_k) - p_k` for each measurement (a rigid body's measured pose `(x, y, z, roll,
  pitch, yaw)` adds `rho log(R_k^T R(x; L_k))`, `rho` the initial robot's `orientation_scale`: the
  farthest attachment point from the origin, so that both parts are in metres; `sensitivities` and the
  experiment design weigh the orientation the same way), the direct model (`statics.direct_geometry`,
  Newton from the initial robot's equilibrium at `L_k`, Dogleg where Newton fails), vmapped over
  measurements; minimised with optimistix (`LevenbergMarquardt`, or `GaussNewton`; `LeastSquares`)
  whose Jacobian (forward mode) goes through the direct model's implicit adjoint. A direct solve that
  fails at a trial point makes its residual 1 m (the step is rejected); `calibrate` restarts from its
  estimate with fresh warm starts until the cost stops falling.
- At the optimum: `sigma = sqrt(|r|^2 / (3 N - k))` (or the known noise level), `J = dr/dx` and its SVD
  `J = U S V^T`; a direction whose singular value is below `RANK_RTOL` times the largest is not
  determined by the data, and a parameter whose unit vector has a component larger than `NULL_TOL` in
  the span of those directions is *unidentifiable*: its standard deviation is `inf` (its covariance row
  NaN), never a number. Covariance `sigma^2 V S^-2 V^T` over the determined directions (the
  pseudo-inverse of `J^T J`), in physical units.
- `design_experiment`: greedy D-optimal choice of `n` poses among candidates on the Fisher information
  `sum_k J_k^T J_k` (`J_k = dp/dx` at pose `k`, lengths of the inverse model), regularised.
- `calibrated_box` / `accuracy_before_after`: the new box `estimate +- k_sigma std`, clipped to the old
  one, and the worst case / `delta p` at given poses (`search.pose_accuracy`) before and after.

`solve` is pure and jittable; `calibrate` validates, builds the problem and calls it compiled. Nothing
here reads or writes files (the CSV edge is `cdpr_jax.cli.calibrate`).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping, Sequence
from typing import NamedTuple

import equinox as eqx
import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np
import optimistix as optx
from jaxtyping import Array, Bool, Float, Int

from ..accuracy.search import pose_accuracy
from ..batch import compensate_batch, direct_batch, inverse_batch
from ..core.solvers import ROBUST, Dogleg, Newton, Retry
from ..core.status import Status
from ..engine import RETRY_SMALL, SMALL, bucket_size, map_rows, n_rows, take_rows
from ..engine.programs import program
from ..model.pose import log_rotation, orientation_scale, rotation_matrix
from ..model.robot import Robot, concrete
from ..statics.equilibrium import WarmStart, check_lengths, direct_geometry, warm_start
from ..uncertainty.box import Box

PARAMS = ("E", "exits", "winch_exits", "mass", "pulley_cog", "attachments", "cog")
"""The parameters `calibrate` can identify (robot leaves; `pulley_cog` is `robot.pulley.cog`; a rigid-body
platform's `attachments` (m x 3) and centre of mass `cog` (3), in the platform frame)."""

RIGID_ONLY = ("attachments", "cog")
"""Parameters of a rigid-body platform only."""

UNITS = {"E": "Pa", "exits": "m", "winch_exits": "m", "mass": "kg", "pulley_cog": "m", "attachments": "m",
         "cog": "m"}
RELATIVE = ("E", "mass")
"""Parameters scaled by their initial value (the others are positions, in metres)."""

RANK_RTOL = 1e-6
"""A singular value of the scaled Jacobian below this times the largest: a direction the data do not
determine (the direct model's positions are accurate to ~1e-12 m, far below this floor)."""

NULL_TOL = 1e-2
"""A parameter whose scaled unit vector has a component larger than this in the undetermined directions
is reported unidentifiable (std = inf)."""

PENALTY_M = 1.0
"""The residual (m) of a measurement whose direct solve fails at a trial point (the step is rejected)."""

AT_BOUND_RTOL = 1e-6

RESIDUAL_SCALE = 1e3
"""The least squares sees the residuals in mm (see `LeastSquares`); everything reported is in m."""

_LEAVES = {
    "E": lambda r: r.E,
    "exits": lambda r: r.exits,
    "winch_exits": lambda r: r.winch_exits,
    "mass": lambda r: r.mass,
    "pulley_cog": lambda r: r.pulley.cog,
    "attachments": lambda r: r.attachments,
    "cog": lambda r: r.cog,
}


def pose_residual(robot: Robot, p, R, measured, scale):
    """`(n, k)` residuals of direct-model poses against measured ones: `p - p_k` for a point mass; for a
    rigid body also `scale * log(R_k^T R)` (`measured` rows `(x, y, z, roll, pitch, yaw)`; `scale` the
    initial robot's `orientation_scale`, fixed during a fit), so that one least squares weighs both in
    metres."""
    if not robot.rigid_body:
        return p - measured
    err = jax.vmap(lambda a, r: log_rotation(rotation_matrix(a).T @ r))(measured[:, 3:], R)
    return jnp.concatenate([p - measured[:, :3], scale * err], axis=1)


class LeastSquares(eqx.Module):
    """The calibration's solver: optimistix `LevenbergMarquardt` (or `GaussNewton`), its tolerances, its
    step budget, the direct model's solver inside it (`direct`: Newton from each measurement's warm
    start) and the most `rounds` of `calibrate`'s continuation: Newton from the initial equilibria can
    fail where geometric parameters (exits) change the load sharing of a redundant robot, and a trial
    point where a solve fails is rejected (its residual is the penalty), which can stop the fit short;
    each round restarts the least squares from the last estimate with the warm starts solved there
    (Newton, then Dogleg, on the host), until a round no longer lowers the cost.

    The least squares runs on the residuals in mm (`RESIDUAL_SCALE`: `J^T J` is then large against the
    Levenberg-Marquardt start `lambda = 1`, which does not hold back the first steps) and stops at an
    accepted step that changed every residual by less than `atol + rtol |r|` (mm) and every scaled
    parameter by less than `atol + rtol |z|`. The default `atol = 1e-4` (0.1 um) sits above the round-off
    of the cost (~1e-11 mm^2 with 0.5 mm residuals: below it every step would be rejected) and far below
    any measurement noise; the steps converge quadratically, so the estimate is much closer than that."""

    method: str = eqx.field(static=True, default="levenberg-marquardt")
    rtol: float = eqx.field(static=True, default=1e-8)
    atol: float = eqx.field(static=True, default=1e-4)
    max_steps: int = eqx.field(static=True, default=128)
    direct: Newton = eqx.field(static=True, default=Newton())
    robust: Dogleg | None = eqx.field(static=True, default=Dogleg())
    rounds: int = eqx.field(static=True, default=8)

    def __check_init__(self):
        if self.method not in ("levenberg-marquardt", "gauss-newton"):
            raise ValueError(f"method: expected 'levenberg-marquardt' or 'gauss-newton', got {self.method!r}")
        if self.max_steps < 1:
            raise ValueError(f"max_steps: must be >= 1, got {self.max_steps}")

    def optimistix(self):
        """The optimistix solver; its linear solves by SVD (rank-deficient steps are well defined, and
        LAPACK's SVD, unlike the QR solve, is a call `jax.export` can store: `exported.Exported`)."""
        if self.method == "gauss-newton":
            return optx.GaussNewton(rtol=self.rtol, atol=self.atol, linear_solver=lx.SVD())
        return optx.LevenbergMarquardt(rtol=self.rtol, atol=self.atol, linear_solver=lx.SVD())


LEAST_SQUARES = LeastSquares()
NEWTON = Newton()


# ----------------------------------------------------------------------------------------------------------
# parameters by name


def get_param(robot: Robot, name: str):
    """The robot's current value of parameter `name` (one of `PARAMS`)."""
    return _LEAVES[name](robot)


def set_params(robot: Robot, theta: Mapping) -> Robot:
    """The robot with the parameters in `theta` (`{name: value}`, names in `PARAMS`) replaced."""
    names = tuple(theta)
    return eqx.tree_at(
        lambda r: tuple(_LEAVES[k](r) for k in names), robot,
        tuple(jnp.asarray(theta[k], dtype=float) for k in names),
    )


def check_params(params: Sequence[str]) -> tuple[str, ...]:
    """`params` as a tuple after checking the names (known, no repeats); raises ValueError."""
    params = tuple(params)
    if not params:
        raise ValueError(f"params: give at least one of {', '.join(PARAMS)}")
    for k in params:
        if k not in PARAMS:
            raise ValueError(f"params: unknown parameter {k!r}; expected one of {', '.join(PARAMS)}")
    if len(set(params)) != len(params):
        raise ValueError(f"params: each parameter once, got {', '.join(params)}")
    return params


def labels(robot: Robot, params: Sequence[str]) -> tuple[str, ...]:
    """One label per scaled parameter, in the flattened order: `E[0]`, `exits[1].z`, `mass`, ..."""
    out = []
    for k in params:
        shape = np.shape(get_param(robot, k))
        if shape == ():
            out.append(k)
        elif len(shape) == 1 and k not in ("pulley_cog", "cog"):
            out += [f"{k}[{i}]" for i in range(shape[0])]
        elif k in ("pulley_cog", "cog"):
            out += [f"{k}.{c}" for c in "xyz"]
        else:
            out += [f"{k}[{i}].{c}" for i in range(shape[0]) for c in "xyz"]
    return tuple(out)


def _scales(robot: Robot, params) -> np.ndarray:
    parts = []
    for k in params:
        v = np.asarray(get_param(robot, k), dtype=float)
        parts.append((v if k in RELATIVE else np.ones_like(v)).reshape(-1))
    return np.concatenate(parts)


def _unflatten(robot: Robot, params, flat) -> dict:
    out, i = {}, 0
    for k in params:
        shape = np.shape(get_param(robot, k))
        n = int(np.prod(shape, dtype=int))
        out[k] = flat[i : i + n].reshape(shape)
        i += n
    return out


def _flatten(params, theta: Mapping) -> np.ndarray:
    return np.concatenate([np.asarray(theta[k], dtype=float).reshape(-1) for k in params])


def default_bounds(robot: Robot, name: str) -> tuple[np.ndarray, np.ndarray]:
    """The bounds `calibrate` uses for `name` when none are given (physical units; see the module)."""
    v = np.asarray(get_param(robot, name), dtype=float)
    if name in RELATIVE:
        return 0.2 * v, 5.0 * v
    half = 0.1 if name in ("pulley_cog", "attachments", "cog") else 0.5
    return v - half, v + half


def _bounds(robot: Robot, params, bounds: Mapping | None, x0: np.ndarray, scale: np.ndarray):
    """Scaled `(lo, hi)`, checked: finite, `lo < hi`, the initial values strictly inside."""
    bounds = dict(bounds or {})
    for k in bounds:
        if k not in params:
            raise ValueError(f"bounds: {k!r} is not among the parameters {', '.join(params)}")
    lo, hi = [], []
    for k in params:
        shape = np.shape(get_param(robot, k))
        if k in bounds:
            try:
                a, b = bounds[k]
                a = np.broadcast_to(np.asarray(a, dtype=float), shape)
                b = np.broadcast_to(np.asarray(b, dtype=float), shape)
            except (TypeError, ValueError):
                raise ValueError(f"bounds[{k!r}]: expected a pair (lo, hi) broadcasting to {shape}") from None
        else:
            a, b = default_bounds(robot, k)
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b)) and np.all(a < b)):
            raise ValueError(f"bounds[{k!r}]: need finite lo < hi, got {np.asarray(a).tolist()} .. "
                             f"{np.asarray(b).tolist()}")
        if k in RELATIVE and np.any(a <= 0):
            raise ValueError(f"bounds[{k!r}]: must be > 0, got lo {np.asarray(a).tolist()}")
        lo.append(np.asarray(a).reshape(-1))
        hi.append(np.asarray(b).reshape(-1))
    lo, hi = np.concatenate(lo) / scale, np.concatenate(hi) / scale
    if not np.all((x0 > lo) & (x0 < hi)):
        bad = [labels(robot, params)[i] for i in np.flatnonzero(~((x0 > lo) & (x0 < hi)))]
        raise ValueError(f"bounds: the initial values of {', '.join(bad)} are not strictly inside the bounds")
    return lo, hi


# ----------------------------------------------------------------------------------------------------------
# the problem and its solution (pure)


class Parametrisation(eqx.Module):
    """Which robot leaves the scaled vector `x` sets, and how (`physical = x * scale`)."""

    robot: Robot  # the initial robot: parameters not identified keep its values
    scale: Float[Array, " k"]
    names: tuple[str, ...] = eqx.field(static=True)

    def theta(self, x) -> dict:
        """Physical parameters `{name: value}` at scaled `x`."""
        return _unflatten(self.robot, self.names, x * self.scale)

    def robot_at(self, x) -> Robot:
        return set_params(self.robot, self.theta(x))


def parametrisation(robot: Robot, params: Sequence[str]) -> tuple[Parametrisation, np.ndarray]:
    """`(Parametrisation, x0)`: the scaled parameters `params` of `robot` and their current values."""
    params = check_params(params)
    if not robot.rigid_body and any(k in RIGID_ONLY for k in params):
        raise ValueError(f"params: {', '.join(k for k in params if k in RIGID_ONLY)} belong to a rigid-body "
                         "platform (platform.attachments_m); this robot is a point mass")
    scale = _scales(robot, params)
    x0 = _flatten(params, {k: get_param(robot, k) for k in params}) / scale
    return Parametrisation(robot=robot.for_programs(rigid_body=True), scale=jnp.asarray(scale),
                           names=params), x0


class Problem(eqx.Module):
    """One calibration problem (rows padded to a bucket; padding rows have `weight = 0`)."""

    par: Parametrisation
    lengths: Float[Array, "n m"]
    positions: Float[Array, "n k"]  # measured: positions, or a rigid body's (x, y, z, roll, pitch, yaw)
    weight: Float[Array, " n"]  # 1 for a measurement, 0 for padding
    guess: WarmStart  # the initial robot's equilibria at the commanded lengths (every solve's start)
    x0: Float[Array, " k"]  # scaled initial values
    lo: Float[Array, " k"]
    hi: Float[Array, " k"]
    noise: Float[Array, ""]  # known measurement std (m) per coordinate, or NaN: estimated
    rho: Float[Array, ""]  # a rigid body's `orientation_scale` (m per rad) of the initial robot; else 1


class Calibration(eqx.Module):
    """The result of `calibrate` (per-parameter dicts in physical units, flat arrays in `labels` order).

    `std` is `inf` for unidentifiable parameters (`identifiable == False`), whose covariance rows and
    columns are NaN (diagonal inf). `singular_values` and `directions` (columns: right singular vectors)
    are those of the scaled Jacobian `dr/dx` at the estimate, largest first."""

    estimate: dict
    std: dict
    x: Float[Array, " k"]  # scaled estimate
    x_std: Float[Array, " k"]
    covariance: Float[Array, "k k"]  # physical units
    sigma: Float[Array, ""]  # noise per coordinate (m): estimated from the residuals, or the given one
    singular_values: Float[Array, " k"]
    directions: Float[Array, "k k"]
    determined: Bool[Array, " k"]  # per singular value: above RANK_RTOL * the largest
    identifiable: Bool[Array, " k"]  # per parameter
    at_bound: Bool[Array, " k"]
    residuals: Float[Array, "n d"]  # p(estimate; L_k) - p_k (m); a rigid body's orientation part too
    rms_residual: Float[Array, ""]  # sqrt(mean_k |r_k|^2) (m)
    n_failed: Int[Array, ""]  # direct solves that failed at the estimate
    iterations: Int[Array, ""]  # of the last round's least squares
    status: Int[Array, ""]  # CONVERGED, or NOT_CONVERGED (least squares or a direct solve at the estimate)
    rounds: Int[Array, ""]  # least-squares rounds of `calibrate`'s continuation (see `LeastSquares`)
    names: tuple[str, ...] = eqx.field(static=True)
    labels: tuple[str, ...] = eqx.field(static=True)

    @property
    def unidentifiable(self) -> list[str]:
        """Labels of the parameters the data cannot determine."""
        ok = np.asarray(self.identifiable)
        return [lab for lab, good in zip(self.labels, ok, strict=True) if not good]


def _equilibria_at(problem: Problem, x, settings: LeastSquares):
    """The direct model `(n,)` rows at scaled parameters `x` (the solvers: see `LeastSquares`)."""

    def solve_rows(robot, solver, guess):
        one = lambda L, g: direct_geometry(robot, L, None, g, solver=solver)  # noqa: E731
        return jax.vmap(one)(problem.lengths, guess)

    guess = problem.guess
    if settings.robust is not None:
        # the equilibria themselves (no derivatives: the implicit adjoint of the final solve gives them)
        fixed = problem.par.robot_at(jax.lax.stop_gradient(x))
        d = solve_rows(fixed, settings.direct, guess)
        need = jnp.any(~d.converged & (problem.weight > 0))

        def retry():
            d2 = solve_rows(fixed, settings.robust, guess)
            return _where_rows(d.converged, warm_start(d), _where_rows(d2.converged, warm_start(d2), guess))

        guess = jax.lax.stop_gradient(
            jax.lax.cond(need, retry, lambda: _where_rows(d.converged, warm_start(d), guess)))
    return solve_rows(problem.par.robot_at(x), settings.direct, guess)


def _where_rows(ok, a, b):
    """Row-wise `where(ok, a, b)` over two pytrees with a leading row axis."""
    return jax.tree_util.tree_map(lambda u, v: jnp.where(ok.reshape((-1,) + (1,) * (u.ndim - 1)), u, v), a, b)


def _residuals_x(problem: Problem, x, settings: LeastSquares):
    d = _equilibria_at(problem, x, settings)
    r = pose_residual(problem.par.robot, d.p, d.rotation, problem.positions, problem.rho)
    r = jnp.where(d.converged[:, None], r, PENALTY_M)
    return r * problem.weight[:, None], d.converged


def _to_x(problem: Problem, z):
    c, w = 0.5 * (problem.lo + problem.hi), 0.5 * (problem.hi - problem.lo)
    return c + w * jnp.tanh((z - c) / w)


def _to_z(problem: Problem, x):
    c, w = 0.5 * (problem.lo + problem.hi), 0.5 * (problem.hi - problem.lo)
    return c + w * jnp.arctanh((x - c) / w)


def solve(problem: Problem, settings: LeastSquares = LEAST_SQUARES) -> Calibration:
    """The least-squares estimate and what it is worth (pure, jittable). Several problems: call it in a
    loop (one compile) rather than under `vmap`, where a direct solve failing at one problem's trial
    point would turn every problem's derivatives at that step into NaN (equinox's runtime checks of the
    implicit adjoint's linear solve reduce over the batch)."""

    def fn(z, problem):
        r, ok = _residuals_x(problem, _to_x(problem, z), settings)
        return RESIDUAL_SCALE * r, ok

    sol = optx.least_squares(fn, settings.optimistix(), _to_z(problem, problem.x0), args=problem,
                             has_aux=True, max_steps=settings.max_steps, throw=False)
    # the residual, its Jacobian (a linearisation: no new trace of the direct model) and the solves' flags
    # at the last accepted point, which is `sol.value`
    info = sol.state.f_info
    r, ok = info.residual / RESIDUAL_SCALE, sol.state.aux
    x = _to_x(problem, sol.value)
    c, w = 0.5 * (problem.lo + problem.hi), 0.5 * (problem.hi - problem.lo)
    dxdz = 1.0 - jnp.tanh((sol.value - c) / w) ** 2
    k = x.shape[0]
    J_z = info.jac.as_matrix() / RESIDUAL_SCALE
    J = jnp.where(dxdz > 0, J_z / jnp.where(dxdz > 0, dxdz, 1.0), 0.0)  # dr/dx
    _, s, Vt = jnp.linalg.svd(J, full_matrices=False)
    V = Vt.T
    s = jnp.concatenate([s, jnp.zeros(k - s.shape[0])]) if s.shape[0] < k else s
    determined = s > RANK_RTOL * s[0]
    null_part = jnp.sqrt(jnp.sum(jnp.where(determined[None, :], 0.0, V**2), axis=1))
    identifiable = (null_part <= NULL_TOL) & (s[0] > 0)

    n = jnp.sum(problem.weight)
    dof = r.shape[1] * n - k
    rr = jnp.sum(r**2)
    sigma = jnp.where(jnp.isfinite(problem.noise), problem.noise,
                      jnp.where(dof > 0, jnp.sqrt(rr / jnp.where(dof > 0, dof, 1.0)), jnp.nan))
    inv_s2 = jnp.where(determined, 1.0 / jnp.where(determined, s, 1.0) ** 2, 0.0)
    cov_x = sigma**2 * (V * inv_s2) @ V.T
    both = identifiable[:, None] & identifiable[None, :]
    eye = jnp.eye(k, dtype=bool)
    cov_x = jnp.where(both, cov_x, jnp.where(eye, jnp.inf, jnp.nan))
    x_std = jnp.sqrt(jnp.diag(cov_x))
    scale = problem.par.scale
    cov = cov_x * scale[:, None] * scale[None, :]

    width = problem.hi - problem.lo
    at_bound = (jnp.minimum(x - problem.lo, problem.hi - x) <= AT_BOUND_RTOL * width)
    real = problem.weight > 0
    n_failed = jnp.sum(real & ~ok).astype(jnp.int32)
    solved = (sol.result == optx.RESULTS.successful) & (n_failed == 0)
    return Calibration(
        estimate=problem.par.theta(x),
        std=problem.par.theta(x_std),
        x=x,
        x_std=x_std,
        covariance=cov,
        sigma=sigma,
        singular_values=s,
        directions=V,
        determined=determined,
        identifiable=identifiable,
        at_bound=at_bound,
        residuals=r,
        rms_residual=jnp.sqrt(rr / n),
        n_failed=n_failed,
        iterations=sol.stats["num_steps"],
        status=jnp.where(solved, Status.CONVERGED, Status.NOT_CONVERGED).astype(jnp.int32),
        rounds=jnp.asarray(1, dtype=jnp.int32),
        names=problem.par.names,
        labels=labels(problem.par.robot, problem.par.names),
    )


# ----------------------------------------------------------------------------------------------------------
# host edges: validation, problems, the compiled solve


def bucket(n: int) -> int:
    """Padded row count for `n` measurements: the engine's ladder (`engine.bucket_size`) from
    `engine.RETRY_SMALL` (32) rows, so that every calibration of up to 32 measurements (the README's 17,
    a plan's 8 or 12, the same minus a rejected outlier) runs one compiled program per robot structure."""
    return bucket_size(max(n, 1), 1 << 40, floor=RETRY_SMALL)


def _check_measurements(robot: Robot, lengths, positions, k: int):
    lengths = np.asarray(check_lengths(robot, np.asarray(lengths, dtype=float), batch=True), dtype=float)
    positions = np.asarray(positions, dtype=float)
    n, d = lengths.shape[0], robot.pose_size
    if positions.shape != (n, d):
        what = "position" if d == 3 else "pose (x, y, z, roll, pitch, yaw)"
        raise ValueError(f"positions: expected shape ({n}, {d}), one measured {what} per row of lengths, "
                         f"got {positions.shape}")
    if not (np.all(np.isfinite(lengths)) and np.all(np.isfinite(positions))):
        raise ValueError("measurements: lengths and positions must be finite")
    if d * n < k:
        raise ValueError(f"measurements: {n} rows give {d * n} equations for {k} parameters; need at least "
                         f"{-(-k // d)} rows")
    return lengths, positions


def _equilibria(robot: Robot, lengths, positions) -> tuple[WarmStart, np.ndarray]:
    """The direct model of `robot` at each row of `lengths` (started from the inverse model at the
    measured positions; Newton, then Dogleg where it failed): `(WarmStart rows, converged (n,))`."""
    inv = inverse_batch(robot, positions)
    d = direct_batch(robot, lengths, None, inv, strategy=ROBUST)
    return warm_start(d), np.asarray(d.converged) & np.all(np.isfinite(np.asarray(d.p)), axis=1)


def problem(
    robot: Robot,
    lengths,
    positions,
    params: Sequence[str] = ("E",),
    *,
    bounds: Mapping | None = None,
    noise: float | None = None,
    rows: int | None = None,
) -> Problem:
    """The validated `Problem` (raises ValueError): `lengths (N, m)` commanded, `positions (N, 3)`
    measured (m), the robot's current values as the initial guess, `bounds` `{name: (lo, hi)}` in
    physical units (default `default_bounds`), `noise` the known measurement std per coordinate (m) or
    None (estimated from the residuals). Rows are padded to `rows` (default `bucket(N)`)."""
    if concrete(robot.exits) is None or np.ndim(robot.exits) != 2:
        raise ValueError("robot: expected one robot (not a batch, not traced)")
    par, x0 = parametrisation(robot, params)
    params, scale = par.names, np.asarray(par.scale)
    lengths, positions = _check_measurements(robot, lengths, positions, x0.size)
    lo, hi = _bounds(robot, params, bounds, x0, scale)
    if noise is not None and not (np.isfinite(noise) and noise > 0):
        raise ValueError(f"noise: must be > 0 and finite (m), got {noise}")
    n = lengths.shape[0]
    size = bucket(n) if rows is None else rows
    if size < n:
        raise ValueError(f"rows: {size} < {n} measurements")
    take = np.concatenate([np.arange(n), np.zeros(size - n, dtype=int)])
    guess, ok = _equilibria(robot, lengths, positions)
    if not ok.all():
        raise ValueError(f"measurements: the direct model does not converge at the initial parameters for "
                         f"row(s) {(np.flatnonzero(~ok) + 1).tolist()} (lengths that do not fit the robot?)")
    guess = jax.tree_util.tree_map(lambda a: jnp.asarray(np.asarray(a)[take]), guess)
    return Problem(
        par=par,
        lengths=jnp.asarray(lengths[take]),
        positions=jnp.asarray(positions[take]),
        weight=jnp.asarray((np.arange(size) < n).astype(float)),
        guess=guess,
        x0=jnp.asarray(x0), lo=jnp.asarray(lo), hi=jnp.asarray(hi),
        noise=jnp.asarray(np.nan if noise is None else float(noise)),
        rho=jnp.asarray(orientation_scale(robot.attachments) if robot.rigid_body else 1.0),
    )


def solve_compiled(settings: LeastSquares = LEAST_SQUARES):
    """`solve` jitted for `settings` (the catalogue's "calibrate" program: a later process loads it
    without tracing)."""
    def run(pb):  # the direct solves' elimination for the problem's rows (`solvers.COMPILE_ROWS`)
        rows = dataclasses.replace(settings, direct=settings.direct.for_rows(pb.lengths.shape[0]))
        return solve(pb, rows)

    return program("calibrate", lambda: jax.jit(run), static=settings)


def trim(cal: Calibration, n: int) -> Calibration:
    """`cal` with the residuals of the first `n` rows only (the measurements, not the padding)."""
    return eqx.tree_at(lambda c: c.residuals, cal, cal.residuals[:n])


def calibrate(
    robot: Robot,
    lengths,
    positions,
    params: Sequence[str] = ("E",),
    *,
    bounds: Mapping | None = None,
    noise: float | None = None,
    settings: LeastSquares = LEAST_SQUARES,
) -> Calibration:
    """Identify robot parameters from commanded lengths and measured positions by least squares through
    the direct model, starting from the robot's own values (see the module docstring; `problem` checks
    the arguments), in rounds (`LeastSquares`): each restarts from the last estimate with warm starts
    solved there, until one no longer lowers the cost (the second round usually confirms the first in a
    step or two).

    Parameters:

    - `robot`: the `Robot` whose current values are the initial guess (one robot, not a batch).
    - `lengths`: the commanded unstrained lengths (N, m), m.
    - `positions`: the measured platform positions (N, 3), m.
    - `params`: the names to identify, from `PARAMS` (`E`, `exits`, `winch_exits`, `mass`,
      `pulley_cog`); default `("E",)`.
    - `bounds`: `{name: (lo, hi)}` in physical units; default None, `default_bounds`.
    - `noise`: the known measurement standard deviation per coordinate (m), > 0; default None,
      estimated from the residuals.
    - `settings`: the `LeastSquares` solver settings (default `LeastSquares()`).

    Returns:

    - `Calibration` (host numpy): the `estimate` and `std` per parameter (physical units; `std` inf
      where unidentifiable), the scaled `x`, the `covariance`, `sigma` (m), the singular values and
      directions, `identifiable`, `at_bound`, the `residuals` (N, 3) and `rms_residual` (m), `n_failed`,
      `iterations`, `rounds` and `status` (`CONVERGED`, or `NOT_CONVERGED` where the least squares or a
      direct solve at the estimate failed). Check `status` and `unidentifiable`. Invalid measurements,
      bounds or noise, or a direct model that does not converge at the initial parameters raise
      `ValueError`."""
    pb = problem(robot, lengths, positions, params, bounds=bounds, noise=noise)
    n = int(np.sum(np.asarray(pb.weight)))
    fit = solve_compiled(settings)

    def run(pb):
        cal = trim(jax.tree_util.tree_map(np.asarray, fit(pb)), n)
        return cal, float(np.sum(cal.residuals**2))

    cal, cost = run(pb)
    rounds = 1
    while rounds < settings.rounds and status_ok(cal):
        pb = restart(pb, cal.x)
        new, new_cost = run(pb)
        rounds += 1
        if not status_ok(new):
            break
        better = new_cost < cost * (1 - 1e-9)
        cal, cost = new, new_cost
        if not better:
            break
    return eqx.tree_at(lambda c: c.rounds, cal, np.asarray(rounds))


OUTLIER_K = 5.0
"""`outliers`: a measurement whose residual exceeds this many robust standard deviations is an outlier."""


def outliers(cal: Calibration, k: float = OUTLIER_K, *, floor: float = 1e-6) -> np.ndarray:
    """`(N,)` bool: the measurements whose residual `|r_k|` (m) is more than `k` robust standard deviations
    of the residuals (`1.4826 * MAD` per coordinate, the median absolute deviation's normal scale; never
    below `floor` m, so that a noise-free fit flags nothing) times `sqrt(3)` (the norm of 3 coordinates).
    The robust scale ignores the outliers themselves, unlike `cal.sigma` (the audit: one measurement
    0.5 m off moved E by up to 2.2x, with a 428 mm residual and no warning)."""
    r = np.asarray(cal.residuals, dtype=float)
    dims = r.shape[1]
    finite = np.all(np.isfinite(r), axis=1)
    if finite.sum() < 4:
        return np.zeros(len(r), dtype=bool)
    mad = np.median(np.abs(r[finite] - np.median(r[finite], axis=0)))
    scale = max(1.4826 * mad, floor)
    norm = np.where(finite, np.linalg.norm(np.where(finite[:, None], r, 0.0), axis=1), np.inf)
    return norm > k * np.sqrt(dims) * scale


def calibrate_robust(robot: Robot, lengths, positions, params: Sequence[str] = ("E",), *,
                     k: float = OUTLIER_K, max_rounds: int = 3, **kw) -> tuple[Calibration, np.ndarray]:
    """`calibrate`, then again without the measurements `outliers` flags, until none is flagged among
    the kept ones (at most `max_rounds` refits; it stops too when fewer than 2 measurements would be
    kept). A trimmed least squares: the kept measurements' fit is an ordinary one, so its covariance
    holds.

    Parameters:

    - `robot`: the `Robot` (initial guess), as `calibrate`'s.
    - `lengths`: the commanded lengths (N, m), m.
    - `positions`: the measured positions (N, 3), m.
    - `params`: the names to identify (default `("E",)`).
    - `k`: the outlier threshold in robust standard deviations (default `OUTLIER_K` = 5).
    - `max_rounds`: the most refits after the first fit (default 3).
    - `**kw`: `calibrate`'s keywords (`bounds`, `noise`, `settings`).

    Returns:

    - `(Calibration, rejected)`: the calibration on the kept measurements (its `residuals` are the kept
      rows') and the (N,) bool mask of the measurements rejected as outliers."""
    lengths, positions = np.asarray(lengths, dtype=float), np.asarray(positions, dtype=float)
    keep = np.ones(len(lengths), dtype=bool)
    cal = calibrate(robot, lengths, positions, params, **kw)
    for _ in range(max_rounds):
        bad = outliers(cal, k)
        if not bad.any() or keep.sum() - bad.sum() < 2:
            break
        idx = np.flatnonzero(keep)
        keep[idx[bad]] = False
        cal = calibrate(robot, lengths[keep], positions[keep], params, **kw)
    return cal, ~keep


def status_ok(cal: Calibration) -> bool:
    return int(np.asarray(cal.status)) == Status.CONVERGED


def restart(pb: Problem, x) -> Problem:
    """`pb` started from scaled parameters `x` (kept strictly inside the bounds), every measurement's warm
    start the equilibrium there (Newton, then Dogleg; a row where that fails keeps its warm start)."""
    lo, hi = np.asarray(pb.lo), np.asarray(pb.hi)
    x = np.clip(np.asarray(x, dtype=float), lo + 1e-9 * (hi - lo), hi - 1e-9 * (hi - lo))
    n = int(np.sum(np.asarray(pb.weight)))
    robot = pb.par.robot_at(x)
    Pm, L = np.asarray(pb.positions)[:n], np.asarray(pb.lengths)[:n]
    guess, ok = _equilibria(robot, L, Pm)
    take = np.concatenate([np.arange(n), np.zeros(len(pb.weight) - n, dtype=int)])
    keep = ok[take]

    def pick(a, b):
        a = np.asarray(a)[take]
        return jnp.asarray(np.where(keep.reshape((-1,) + (1,) * (a.ndim - 1)), a, np.asarray(b)))

    guess = jax.tree_util.tree_map(pick, guess, pb.guess)
    return eqx.tree_at(lambda p: (p.guess, p.x0), pb, (guess, jnp.asarray(x)))


def calibrated_robot(robot: Robot, cal: Calibration) -> Robot:
    """`robot` with the estimated parameters (checked as any robot: raises ValueError if invalid)."""
    out = set_params(robot, {k: np.asarray(v, dtype=float) for k, v in cal.estimate.items()})
    Robot.__check_init__(out)
    return out


# ----------------------------------------------------------------------------------------------------------
# experiment design (D-optimal)


class Design(eqx.Module):
    """`design_experiment`'s choice: candidate `indices` (in picking order), their `points` and the
    inverse model's `lengths` there (what to command), the direct model's `predicted` positions at them
    (the nominal robot's), `log_det` of the regularised Fisher information
    `eps I + sum J_k^T J_k` after each pick (scaled units), `valid` the candidates that could be used,
    `jacobians (M, 3, k)` `dp/dx` at every candidate (NaN where not valid) and `eps`."""

    indices: np.ndarray
    points: np.ndarray
    lengths: np.ndarray
    predicted: np.ndarray
    log_det: np.ndarray
    valid: np.ndarray
    jacobians: np.ndarray
    eps: float


def _sensitivity_fn(solver: Newton):
    def one(solver, shared, row):
        par, x0, rho = shared

        def pos(x):
            d = direct_geometry(par.robot_at(x), row["lengths"], None, row["warm"], solver=solver)
            if d.rotation is None:
                return d.p, d.converged
            # a rigid body: the orientation's change too, as `pose_residual` weighs it
            turn = log_rotation(jax.lax.stop_gradient(d.rotation).T @ d.rotation)
            return jnp.concatenate([d.p, rho * turn]), d.converged

        J, ok = jax.jacfwd(pos, has_aux=True)(x0)
        return {"J": J, "ok": ok}

    def rows(shared, rows):  # the elimination for the call's rows (`solvers.COMPILE_ROWS`)
        made = functools.partial(one, solver.for_rows(n_rows(rows)))
        return jax.vmap(made, in_axes=(None, 0))(shared, rows)

    return program("sensitivities", lambda: jax.jit(rows), static=solver)


class Sensitivities(NamedTuple):
    """`sensitivities` at M points (host numpy)."""

    J: np.ndarray  # (M, d, k) dp/dx (d = 3; a rigid body's 6: its orientation part too), NaN where not valid
    valid: np.ndarray  # (M,) accessible, direct model converged with every check passed
    lengths: np.ndarray  # (M, m) the inverse model's lengths (what to command)
    p: np.ndarray  # (M, 3) the direct model's position at those lengths (NaN where not accessible)


CANDIDATES = Retry(Newton(), None)
"""The candidates' direct solves: Newton (32 steps) from the inverse model, no retry (a candidate where it
fails is not used)."""


def sensitivities(robot: Robot, points, params: Sequence[str] = ("E",), *, solver: Newton = NEWTON
                  ) -> Sensitivities:
    """`dp/dx` (scaled parameters) of the direct model at the inverse model's lengths of each point, and
    whether the point is valid: accessible (inverse model), its direct solve converged with every check
    passed (inside the frame, ...; Newton, no retry: `CANDIDATES`). Two passes: the batched direct model
    at the accessible points, then the derivatives at the valid points only, from their equilibria
    (under `vmap`, one failed implicit-adjoint solve would turn every row's derivative into NaN:
    equinox's runtime checks reduce over the batch). One compile per robot structure and parameters."""
    par, x0 = parametrisation(robot, params)
    points = np.asarray(points, dtype=float)
    k = robot.pose_size
    if points.ndim != 2 or points.shape[1] != k or len(points) == 0 or not np.all(np.isfinite(points)):
        raise ValueError(f"candidates: expected finite points of shape (M, {k}), one pose a row, got "
                         f"{points.shape}")
    M = len(points)
    inv = inverse_batch(robot, points)
    lengths = np.asarray(inv.lengths)
    J, p, valid = np.full((M, k, x0.size), np.nan), np.full((M, 3), np.nan), np.zeros(M, dtype=bool)
    acc = np.flatnonzero(np.asarray(inv.accessible))
    if acc.size:
        d = direct_batch(robot, lengths[acc], None, take_rows(inv, acc), strategy=CANDIDATES)
        p[acc] = np.asarray(d.p)
        ok = np.asarray(d.status) == Status.CONVERGED
        if ok.any():
            rows = {"lengths": lengths[acc[ok]], "warm": take_rows(warm_start(d), np.flatnonzero(ok))}
            rho = jnp.asarray(orientation_scale(robot.attachments) if robot.rigid_body else 1.0)
            out = map_rows(_sensitivity_fn(solver), (par, jnp.asarray(x0), rho), rows, cap=SMALL)
            good = np.asarray(out["ok"]) & np.all(np.isfinite(np.asarray(out["J"])), axis=(1, 2))
            J[acc[ok][good]] = np.asarray(out["J"])[good]
            valid[acc[ok][good]] = True
    return Sensitivities(J, valid, lengths, p)


def information_log_det(J: np.ndarray, eps: float = 0.0) -> float:
    """`log det(eps I + sum_k J_k^T J_k)` of a set of sensitivities `J (n, 3, k)` (-inf if singular)."""
    J = np.asarray(J, dtype=float)
    F = np.einsum("nik,nil->kl", J, J) + eps * np.eye(J.shape[-1])
    sign, logdet = np.linalg.slogdet(F)
    return float(logdet) if sign > 0 else -np.inf


def design_experiment(
    robot: Robot, candidates, n: int, params: Sequence[str] = ("E",), *, regulariser: float = 1e-8
) -> Design:
    """Greedy D-optimal choice of `n` distinct poses among `candidates (M, 3)`: each pick maximises
    `log det(F + J_k^T J_k)`, `F = eps I + sum of the picked J_j^T J_j` (`eps = regulariser * mean
    trace(J_k^T J_k) / k` over the valid candidates: a start that makes the first picks well defined).
    Invalid candidates (not accessible, direct solve failing or outside the frame) are never picked.

    Parameters:

    - `robot`: the nominal `Robot`.
    - `candidates`: the candidate poses (M, 3), m, finite.
    - `n`: how many distinct poses to pick, an integer >= 1 and at most the number of valid candidates.
    - `params`: the names of the parameters to identify (as `calibrate`'s; default `("E",)`).
    - `regulariser`: the relative weight of `eps I`, > 0 (default 1e-8).

    Returns:

    - `Design`: the picked `indices` (n,) in picking order, their `points` (n, 3) and the inverse
      model's `lengths` (n, m) there (m, what to command), the direct model's `predicted` positions
      (n, 3), `log_det` after each pick, the `valid` mask (M,), the `jacobians` (M, 3, k; NaN where not
      valid) and `eps`. Raises `ValueError` on a bad `n`, `regulariser` or candidate array, fewer valid
      candidates than `n`, or parameters that move the platform nowhere."""
    if not (isinstance(n, int | np.integer) and n >= 1):
        raise ValueError(f"n: expected an integer >= 1, got {n!r}")
    if not (np.isfinite(regulariser) and regulariser > 0):
        raise ValueError(f"regulariser: must be > 0, got {regulariser}")
    candidates = np.asarray(candidates, dtype=float)
    sens = sensitivities(robot, candidates, params)
    J, valid = sens.J, sens.valid
    if valid.sum() < n:
        raise ValueError(f"n: {n} poses asked, but only {int(valid.sum())} of the {len(candidates)} "
                         "candidates are accessible with a converged direct model")
    k = J.shape[-1]
    Jv = J[valid]
    eps = float(regulariser * np.mean(np.einsum("nik,nik->n", Jv, Jv)) / k)
    if not eps > 0:
        raise ValueError("design: the parameters do not move the platform at any candidate")
    F = eps * np.eye(k)
    free = valid.copy()
    picks, logdets = [], []
    for _ in range(n):
        Finv = np.linalg.inv(F)
        M = np.eye(J.shape[1]) + np.einsum("nik,kl,njl->nij", np.nan_to_num(J), Finv, np.nan_to_num(J))
        sign, gain = np.linalg.slogdet(M)
        gain = np.where(free & (sign > 0), gain, -np.inf)
        i = int(np.argmax(gain))
        picks.append(i)
        free[i] = False
        F = F + J[i].T @ J[i]
        logdets.append(np.linalg.slogdet(F)[1])
    idx = np.asarray(picks)
    return Design(indices=idx, points=candidates[idx], lengths=sens.lengths[idx], predicted=sens.p[idx],
                  log_det=np.asarray(logdets), valid=valid, jacobians=J, eps=eps)


# ----------------------------------------------------------------------------------------------------------
# the new box and the accuracy before / after


def calibrated_box(cal: Calibration, box, *, k_sigma: float = 2.0):
    """The box `estimate +- k_sigma std` intersected with `box` (an `uncertainty.Box`) for every parameter
    of both; the others (and unidentifiable entries, std inf) keep `box`'s bounds. Raises ValueError when
    an interval is empty (the estimate contradicts the old box)."""
    if not (np.isfinite(k_sigma) and k_sigma > 0):
        raise ValueError(f"k_sigma: must be > 0, got {k_sigma}")
    lo, hi = dict(box.lo), dict(box.hi)
    for k in box.names:
        if k not in cal.names:
            continue
        est, std = np.asarray(cal.estimate[k]), np.asarray(cal.std[k])
        std = np.where(np.isfinite(std), std, np.inf)
        a = np.maximum(np.asarray(box.lo[k]), est - k_sigma * std)
        b = np.minimum(np.asarray(box.hi[k]), est + k_sigma * std)
        if np.any(a > b):
            raise ValueError(f"calibrated box: the estimate of {k} +- {k_sigma} std lies outside the old box")
        lo[k], hi[k] = jnp.asarray(a), jnp.asarray(b)
    return Box(lo=lo, hi=hi, names=box.names)


def accuracy_before_after(
    robot: Robot, cal: Calibration, box, points: Mapping[str, Sequence[float]], *, k_sigma: float = 2.0,
    n_interior: int = 0, compensated: bool = False,
) -> dict:
    """At each named pose (e.g. `studies.accuracy.PAPER`'s Table 1 points), `search.pose_accuracy`
    before (the initial robot over `box`) and after calibration (the calibrated robot over
    `calibrated_box`): `{tag: {"before": .., "after": ..}}` with `dp_max`, `delta_p` (|.|), `dp_n` (|.|)
    in m and the statuses, plus the two boxes. The commanded lengths are the rigid inverse model's, or
    with `compensated` each robot's compensated lengths (`batch.compensate_batch`: its own moduli, so
    that only the uncertainty over its box is left, acc. Sec. 5)."""
    new_box = calibrated_box(cal, box, k_sigma=k_sigma)
    after_robot = calibrated_robot(robot, cal)
    P = np.asarray([np.asarray(p, dtype=float).reshape(robot.pose_size) for p in points.values()])

    def run(rob, b):
        lengths = np.asarray(compensate_batch(rob, P).lengths) if compensated else [None] * len(P)
        return [pose_accuracy(rob, b, p, n_interior=n_interior, certificate=False, lengths=L)
                for p, L in zip(P, lengths, strict=True)]

    def summary(r):
        return {"dp_max": float(r["dp_max"]), "delta_p": float(np.linalg.norm(r["delta_p"])),
                "dp_n": float(np.linalg.norm(r["dp_n"])), "status_star": int(r["status_star"]),
                "dgm_status_nominal": int(r["dgm_status_nominal"])}

    out = {"box_before": {k: (np.asarray(box.lo[k]), np.asarray(box.hi[k])) for k in box.names},
           "box_after": {k: (np.asarray(new_box.lo[k]), np.asarray(new_box.hi[k])) for k in new_box.names},
           "compensated": compensated}
    before, after = run(robot, box), run(after_robot, new_box)
    for tag, p, b, a in zip(points, P, before, after, strict=True):
        out[tag] = {"p": p, "before": summary(b), "after": summary(a)}
    return out
