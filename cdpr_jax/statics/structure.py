"""Structure matrices of the straight and of the sagging cables at one pose (acc. Eq. 7-8, and beyond the
papers with sag), the input of every wrench test (`statics.wrench`, the tension distributions).

A pose's cables pull on the platform with `sum_i tau_i u_i` (and moments `(b_i - p) x tau_i u_i` on a rigid
body), `u_i` the unit pull at the attachment point `b_i`; the platform is at rest where `W tau = f`, `W` the
structure matrix of the `u_i` (`equilibrium.structure_matrix`) and `f` minus the weight's wrench.

- `straight_structure(robot, inv)`: the rigid inverse model's straight, massless cables (`u_i` from `b_i`
  to the sheave exit `D_i`, or the anchor for point pulleys): the structure matrix of CASPR and WireX, with
  the pulleys' exit points. Tensions in the window `[tau_min, tau_max]`.
- `sagging_structure(robot, d)`: the direct geometrico-catenary model's equilibrium `d` (acc. Eq. 14-20):
  `u_i` the catenary's tangent at `b_i` (its pull `-H_u e_rho - V_uP e_z` over the tension at the
  platform `T_P`), and the tensions at the platform in the window both ends must respect: the tension at
  the sheave is `T_D = T_P + dT_i` (the cable's own weight, `dT_i` taken at `d`), and both must lie in
  `[tau_min, tau_max]` (`DirectGeometry.window_ok`), so `T_P` lies in `[max(tau_min, tau_min - dT),
  min(tau_max, tau_max - dT)]`. This is the first-order model of sag about the equilibrium: the cables'
  shapes (hence `u_i` and `dT_i`) are held at `d` while the tensions vary. Where a wrench changes the
  tensions much, the shapes move; the verdicts are exact at `d` itself (the static workspace).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ..model import pulley as pl
from ..model.robot import Robot
from .equilibrium import DirectGeometry, InverseGeometry, structure_matrix

_EZ = jnp.array([0.0, 0.0, 1.0])


class Structure(eqx.Module):
    """`W tau = f` with `lo <= tau <= hi`: the structure matrix `W` (n, m) (n = 3 for a point mass, 6 for a
    rigid body: forces, then moments about the platform origin), the wrench `f` (n,) the cables balance at
    rest (minus the weight's), the tension bounds `lo`, `hi` (m,), N, and the unit pulls `u` (m, 3)."""

    W: Float[Array, "n m"]
    f: Float[Array, " n"]
    lo: Float[Array, " m"]
    hi: Float[Array, " m"]
    u: Float[Array, "m 3"]


def _unit(v):
    n = jnp.linalg.norm(v, axis=-1, keepdims=True)
    return v / jnp.where(n > 0, n, 1.0)


def straight_structure(robot: Robot, inv: InverseGeometry) -> Structure:
    """The straight, massless cables of the inverse model `inv` (one pose): unit pulls from each attachment
    point towards its sheave exit point (see the module docstring)."""
    u = _unit(inv.exit - inv.attachment)
    W, f = structure_matrix(robot, u, inv.p, inv.attachment, inv.rotation)
    return Structure(W=W, f=f, lo=robot.tension_min, hi=robot.tension_max, u=u)


def sagging_structure(robot: Robot, d: DirectGeometry) -> Structure:
    """The sagging cables of the direct model's equilibrium `d` (one pose): the catenaries' unit tangents at
    the attachment points, and the tension window at the platform (see the module docstring)."""
    e_rho = jax.vmap(lambda A, b: pl.cable_plane(A, b)[1])(robot.exits, d.attachment)
    pull = -d.H_u[:, None] * e_rho - d.V_uP[:, None] * _EZ
    u = _unit(pull)
    R = jnp.eye(3) if d.rotation is None else d.rotation
    W, f = structure_matrix(robot, u, d.p, d.attachment, R)
    dT = d.tension - d.tension_platform
    lo = jnp.maximum(robot.tension_min, robot.tension_min - dT)
    hi = jnp.minimum(robot.tension_max, robot.tension_max - dT)
    return Structure(W=W, f=f, lo=lo, hi=hi, u=u)
