"""Compensation: the elasto-geometrico-catenary inverse model (beyond the accuracy paper, its Sec. 5 claim).

The accuracy paper closes: if the geometrico-catenary model is used to determine the cable lengths, the
positioning error is greatly reduced and only the `delta p` uncertainty remains. `compensate(robot, p_d)`
computes those lengths: the total unstrained lengths `L_T` at which the direct model (sag and elasticity
of the useful and dead segments, pulleys; acc. Sec. 2.2) puts the platform at `p_d`.

The unknowns are the direct model's own per-cable unknowns (`statics.cable_equations`: lever angle,
useful and dead end forces and unstrained lengths) with the platform held at `p_d`: its force balance and
each cable's catenary, sheave and moment equations, `6 m + k` equations in `7 m` unknowns (`k = 3` for a
point mass; `k = 6` for a rigid-body pose `(x, y, z, roll, pitch, yaw)`, whose balance adds the moments).
For `m > k` cables the `m - k` missing equations choose the tension level: the platform-end tensions `T_P`
keep the components of the inverse model's tension distribution (`statics.inverse_geometry`, acc. Eq.
9-10: `min |tau|` in the window) along the null space of its structure matrix, `N^T (T_P - tau) = 0`.
On a fully constrained robot (cables pulling from below) this is what carries the pretension: the inverse
model's geometric lengths leave the lower cables slack once the upper ones stretch. The
lengths are then `L_T = L_u + L_d + wrap` (acc. Eq. 11). The solve starts from the rigid solution and
is differentiable (implicit function theorem, `optimistix.ImplicitAdjoint`); it is pure, jittable and
vmappable over poses.

Check (`tests/test_compensation.py`, `tests/test_rigid_body.py`): the direct model at the compensated
lengths returns `p_d` (and a rigid body's orientation).
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array, ArrayLike, Float, Int

from ..core.lapack import RowwiseLU
from ..core.solvers import Dogleg, Newton
from ..core.status import Status, first_failed
from ..model.robot import Robot
from .equilibrium import cable_equations, initial_unknowns, inverse_geometry
from .structure import straight_structure


class Compensation(eqx.Module):
    """Compensated lengths at `p` and the equilibrium they make there."""

    p: Float[Array, " k"]  # the desired pose: a position (3,), or a rigid body's (x, y, z, roll, pitch, yaw)
    lengths: Float[Array, " m"]  # compensated L_T
    rigid_lengths: Float[Array, " m"]  # the inverse (rigid) model's L_T at p
    tension: Float[Array, " m"]  # T_P: tensions at the platform
    tension_sheave: Float[Array, " m"]  # T_D: tensions where the useful segment leaves the sheave
    residual: Float[Array, ""]  # max |equation| at the solution (scaled)
    iterations: Int[Array, ""]
    status: Int[Array, ""]  # a `cdpr_jax.core.status.Status` code


def _null_space(robot: Robot, inv) -> Float[Array, "m r"]:
    """Orthonormal basis of the null space of the inverse model's structure matrix `W` at its pose
    (`structure.straight_structure`: the unit vectors from the attachment points `b_i` to the sheave
    exits `D_i`): `(m, m - k)`, `k` the platform's unknowns (3 for a point mass, 6 for a rigid body), empty
    for `m = k` cables."""
    m, k = robot.n_cables, robot.pose_size
    W = straight_structure(robot, inv).W
    _, _, vt = jnp.linalg.svd(W, full_matrices=True)  # (k, m): rows of vt past k span the null space
    return vt[k:].T.reshape(m, m - k)


COMPENSATE = Dogleg()
"""The default solver of `compensate` (its equations are square and small: `7 m` unknowns)."""


def compensate(
    robot: Robot, p_d: ArrayLike, E: ArrayLike | None = None, *, solver: Newton | Dogleg = COMPENSATE
) -> Compensation:
    """The total unstrained lengths that put the platform at `p_d` under the full direct model (see the
    module docstring: the tension level of `m > 3` cables is the inverse model's along the null space).

    Parameters:

    - `robot`: the `Robot` (its cables, pulleys, dead-length model, tension window).
    - `p_d`: the desired platform position (3,), m; for a rigid-body platform the pose
      `(x, y, z, roll, pitch, yaw)` (6,), m and degrees (`cdpr_jax.model.pose`): the lengths then hold the
      orientation as well (the balance has the moments, the tension level `m - 6` components).
    - `E`: the cables' Young moduli (Pa), a scalar or (m,); default `robot.E`.
    - `solver`: `Newton` or `Dogleg` (its tolerances and `max_steps`; default `Dogleg()`); anything else
      raises `TypeError`.

    Returns:

    - `Compensation`: the compensated lengths `lengths` (`L_T`, (m,), m) beside the rigid model's
      `rigid_lengths`, the tensions at the platform `tension` and at the sheave exits `tension_sheave`
      (N), the scaled `residual`, `iterations` and `status` (a `Status`: `NOT_CONVERGED` when the solve
      failed, then `lengths` and the tensions are NaN; `OUTSIDE_FRAME` when `p_d` is outside the frame,
      `SLACK` when a tension is not positive, `TENSION_WINDOW` when one leaves the window, else
      `CONVERGED`)."""
    if E is not None:
        robot = robot.with_modulus(E)
    p_d = jnp.asarray(p_d, dtype=float)
    m = robot.n_cables
    F = robot.mass * robot.g
    inv = inverse_geometry(robot, p_d)
    N = _null_space(robot, inv)
    z0 = initial_unknowns(robot, inv)[robot.pose_size:]

    def equations(z, _):
        balance, per_cable, q = cable_equations(robot, p_d, z.reshape(7, m))
        level = N.T @ (q["T_P"] - inv.tension) / F
        return jnp.concatenate([balance, per_cable.reshape(-1), level])

    if isinstance(solver, Newton):
        method = optx.Newton(rtol=solver.rtol, atol=solver.atol, linear_solver=RowwiseLU())
    elif isinstance(solver, Dogleg):
        method = optx.Dogleg(rtol=solver.rtol, atol=solver.atol, linear_solver=RowwiseLU())
    else:
        raise TypeError(f"solver: expected Newton or Dogleg, got {solver!r}")
    sol = optx.root_find(equations, method, z0, max_steps=solver.max_steps, throw=False)
    z = sol.value
    _, _, q = cable_equations(robot, p_d, z.reshape(7, m))
    r = jnp.max(jnp.abs(equations(z, None)))
    converged = (sol.result == optx.RESULTS.successful) & jnp.all(jnp.isfinite(z))
    T = q["T_P"]
    status = first_failed({
        Status.NOT_CONVERGED: ~converged,
        Status.OUTSIDE_FRAME: ~inv.inside_frame,
        Status.SLACK: jnp.any(T <= 0) | jnp.any(q["T_D"] <= 0),
        Status.TENSION_WINDOW: jnp.any(T < robot.tension_min) | jnp.any(T > robot.tension_max),
    })
    nan = jnp.where(converged, 0.0, jnp.nan)  # a failed solve reports no lengths, never its start
    return Compensation(
        p=p_d,
        lengths=q["L_T"] + nan,
        rigid_lengths=inv.lengths,
        tension=T + nan,
        tension_sheave=q["T_D"] + nan,
        residual=r,
        iterations=sol.stats["num_steps"],
        status=status,
    )
