"""Inverse geometric model and direct geometrico-catenary model (accuracy paper, Sec. 2.1-2.2, Eq. 1-20).

This file owns the two static models of a CDPR with universal-joint (or point) pulleys, for a point-mass
platform and, beyond the paper, a rigid body whose cables pull at `b_i = p + R B_i` (the same code path:
the point mass is the case of 3 platform unknowns; `docs/statics-model.md`, "Rigid-body platforms"):

- `inverse_geometry(robot, p)`: rigid, weightless, straight cables; tensions from the tension distribution
  (Eq. 7-10), pulley angles from the moment balance (Eq. 6), total unstrained lengths
  `L_T = l_u + l_d + r_p (gamma - theta)` (Eq. 11-13). A fixed point in the lever elevations `beta`
  (`optimistix.fixed_point`).
- `direct_geometry(robot, lengths, E)`: the platform position for given `L_T` and moduli, every segment an
  Irvine elastic catenary (Eq. 14-19), solved as the square root-finding problem of the unknowns of Eq. 20
  with Newton's method on the closed-form block-arrow Jacobian (`solvers.FixedNewton`, optimistix `Newton`
  or `Dogleg`, or a `solvers.Retry` chain of them), warm-started from the inverse model's elastic
  prediction; derivatives with respect to `lengths`, `E` and any robot leaf come from the implicit function
  theorem through the same block-arrow Jacobian (`cdpr_jax.core.implicit.implicit_root`).

The equations, unknowns and sign conventions are in `docs/statics-model.md`. Both functions take one pose
and are `jit`/`vmap`-able over poses, lengths and moduli; batch drivers live in `cdpr_jax.accuracy.maps`.
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from ..cable.catenary import span
from ..core import block_arrow
from ..core.block_arrow import BlockArrow
from ..core.implicit import implicit_root
from ..core.lapack import RowwiseLU
from ..core.solvers import ONE, Dogleg, FixedNewton, Newton, Retry
from ..core.status import Status, first_failed, retry_wins
from ..model import pulley as pl
from ..model.kinematics import forward_kinematics
from ..model.pose import attachment_points, exp_rotation, left_jacobian, log_rotation, skew, split_pose
from ..model.robot import Robot, concrete, traced
from . import jacobian as statics_jacobian
from .tension_distribution import distribute_tensions, robot_distribution

_EZ = jnp.array([0.0, 0.0, 1.0])

WINDOW_TOL = 1e-2
"""The direct model's default tolerance on the tension window: a tension may lie this fraction outside
`[tension_min, tension_max]` before the pose's status is `TENSION_WINDOW` (a window is a design rule, not
a physical bound; the default keeps the round-off of a tension at a bound from flagging the pose)."""


class InverseGeometry(eqx.Module):
    """Result of `inverse_geometry` (per-cable arrays have a leading axis `m`; base-frame vectors `m 3`)."""

    p: Float[Array, "3"]  # the platform frame's origin (the point mass itself)
    rotation: Float[Array, "3 3"]  # R, platform to base frame (the identity for the point mass)
    attachment: Float[Array, "m 3"]  # b_i = p + R B_i, where cable i pulls (p for the point mass)
    lengths: Float[Array, " m"]  # L_T (Eq. 11)
    tension: Float[Array, " m"]  # tau_u (Eq. 10)
    useful_length: Float[Array, " m"]  # l_u = |D_i P|
    dead_length: Float[Array, " m"]  # l_d = |C_i K_i|
    wrap_length: Float[Array, " m"]  # r_p (gamma - theta)
    alpha: Float[Array, " m"]
    beta: Float[Array, " m"]
    gamma: Float[Array, " m"]
    theta: Float[Array, " m"]
    sheave_centre: Float[Array, "m 3"]  # H_i
    entry: Float[Array, "m 3"]  # K_i
    exit: Float[Array, "m 3"]  # D_i
    f_c: Float[Array, "m 3"]  # resultant cable force on each sheave (Eq. 4)
    f_p: Float[Array, "m 3"]  # force on each lever arm at A_i (Eq. 5)
    t_useful: Float[Array, "m 2"]  # in-plane unit tangent D -> P
    t_dead: Float[Array, "m 2"]  # in-plane unit tangent C -> K
    feasible: Bool[Array, ""]  # tensions inside the window exist (Eq. 9)
    pulley_ok: Bool[Array, ""]  # |alpha_i| <= alpha_max
    inside_frame: Bool[Array, ""]
    converged: Bool[Array, ""]
    iterations: Int[Array, ""]
    status: Int[Array, ""]  # a `cdpr_jax.core.status.Status` code

    @property
    def accessible(self) -> Bool[Array, ""]:
        """In the accessible static workspace: inside the frame, tensions in the window, pulleys in range."""
        return self.feasible & self.pulley_ok & self.inside_frame & self.converged


class DirectGeometry(eqx.Module):
    """Result of `direct_geometry` (forces as in `cdpr_jax.cable.catenary`: useful D -> P, dead C -> K)."""

    p: Float[Array, "3"]  # NaN (as every float field but `residual`) where the solve did not converge
    rotation: Float[Array, "3 3"] | None  # R, platform to base frame (None for the point mass)
    attachment: Float[Array, "m 3"]  # b_i = p + R B_i (p for the point mass)
    tension: Float[Array, " m"]  # at the sheave exit D (= at K, frictionless)
    tension_platform: Float[Array, " m"]  # at P
    H_u: Float[Array, " m"]
    V_uD: Float[Array, " m"]
    V_uP: Float[Array, " m"]
    H_d: Float[Array, " m"]
    V_dC: Float[Array, " m"]
    V_dK: Float[Array, " m"]
    useful_length: Float[Array, " m"]  # unstrained L_u
    dead_length: Float[Array, " m"]  # unstrained L_d
    wrap_length: Float[Array, " m"]
    alpha: Float[Array, " m"]
    beta: Float[Array, " m"]
    gamma: Float[Array, " m"]
    theta: Float[Array, " m"]
    f_c: Float[Array, "m 3"]
    f_p: Float[Array, "m 3"]
    slack: Bool[Array, " m"]
    window_ok: Bool[Array, ""]
    pulley_ok: Bool[Array, ""]
    residual: Float[Array, ""]  # max-norm of the scaled residual at the returned point
    iterations: Int[Array, ""]
    converged: Bool[Array, ""]
    status: Int[Array, ""]  # a `cdpr_jax.core.status.Status` code

    @property
    def ok(self) -> Bool[Array, ""]:
        return self.status == Status.CONVERGED

    @property
    def failures(self) -> Int[Array, ""]:
        """1 where the solve did not converge (the batch engine's retry criterion), else 0."""
        return (self.status == Status.NOT_CONVERGED).astype(jnp.int32)


def _status(converged, inside, slack, window_ok, pulley_ok):
    """The first failed check in `status.CHECK_ORDER` (not converged, outside the frame, slack, window,
    pulley)."""
    return first_failed({
        Status.NOT_CONVERGED: ~converged,
        Status.OUTSIDE_FRAME: ~inside,
        Status.SLACK: slack,
        Status.TENSION_WINDOW: ~window_ok,
        Status.PULLEY_LIMIT: ~pulley_ok,
    })


def _dead_terms(robot: Robot):
    """`(EA_d, w_d, counted)` of the dead segments for the robot's `dead_length` model."""
    w = robot.linear_mass * robot.g
    model = robot.dead_length
    if model == "elastic":  # `dead_rigid` (a leaf): the rigid reading compiled as the elastic one
        EA_d = jnp.where(jnp.asarray(robot.dead_rigid) > 0, jnp.inf, robot.EA)
    else:
        EA_d = jnp.full_like(robot.EA, jnp.inf)
    w_d = jnp.zeros_like(w) if model == "none" else w
    return EA_d, w_d, (0.0 if model == "none" else 1.0)


def _point_dead_chord(robot: Robot) -> tuple[Float[Array, " m"], Float[Array, " m"]]:
    """Fixed dead span `(X, Z)` from `C_i` to `A_i` of point pulleys (in the dead segment's own plane)."""
    d = robot.exits - robot.winch_exits
    return jnp.hypot(d[:, 0], d[:, 1]), d[:, 2]


def _alphas(robot: Robot, e_rho: Float[Array, "m 3"]) -> Float[Array, " m"]:
    return jax.vmap(pl.azimuth)(pl.zero_directions(robot), e_rho)


def _pose_message(robot: Robot, shape) -> str:
    what = ("(x, y, z, roll, pitch, yaw): a rigid-body platform" if robot.rigid_body else
            "(x, y, z): a point-mass platform")
    return f"pose: expected {robot.pose_size} numbers {what}, got shape {tuple(shape)}"


# ----------------------------------------------------------------------------------------------------------
# Inverse geometric model (Sec. 2.1)


def _straight_cables(robot: Robot, b, beta):
    """Rigid straight segments to the attachment points `b` (m, 3) for lever elevations `beta`: per-cable
    in-plane geometry."""
    pul = robot.pulley
    Cz = robot.winch_exits[:, 2] - robot.exits[:, 2]

    def one(A, cz, b_i, beta_i):
        P, e_rho = pl.cable_plane(A, b_i)
        H, _, _ = pl.lever(beta_i, pul.lever_arm)
        D, l_u = pl.tangent_from(H, pul.radius, P, True)
        C = jnp.stack([0.0 * cz, cz])
        K, l_d = pl.tangent_from(H, pul.radius, C, False)
        t_D = (P - D) / l_u
        t_K = (K - C) / jnp.where(l_d > 0, l_d, 1.0)
        return dict(P=P, e_rho=e_rho, H=H, D=D, K=K, l_u=l_u, l_d=l_d, t_D=t_D, t_K=t_K)

    g = jax.vmap(one)(robot.exits, Cz, b, beta)
    if pul.kind == "point":
        l_d = jnp.linalg.norm(robot.exits - robot.winch_exits, axis=-1)
        g["l_d"] = l_d if robot.dead_length != "none" else jnp.zeros_like(l_d)
    return g


def structure_matrix(
    robot: Robot, u: Float[Array, "m 3"], p: Float[Array, "3"], b: Float[Array, "m 3"], R: Float[Array, "3 3"]
) -> tuple[Float[Array, "n m"], Float[Array, " n"]]:
    """`(W, f)`: the structure matrix of the unit pulls `u` at the attachment points `b` and the wrench the
    tensions must balance, `W tau = f`. The point mass: `W = [u_i]` (3 x m), `f = -m g` (acc. Eq. 7-8).
    A rigid body: `W = [u_i; (b_i - p) x u_i]` (6 x m, moments about the platform origin `p`) and
    `f = -[m g; (R c) x m g]`, gravity acting at the centre of mass `p + R c`."""
    if not robot.rigid_body:
        return u.T, -robot.weight
    W = jnp.concatenate([u.T, jnp.cross(b - p, u).T])
    w = robot.weight
    return W, -jnp.concatenate([w, jnp.cross(R @ robot.centre_of_mass, w)])


def _distribution(robot: Robot, g, p, b, R):
    u = -jax.vmap(pl.to_base)(g["t_D"], g["e_rho"])  # unit pull on b_i per unit tension
    W, f = structure_matrix(robot, u, p, b, R)
    return distribute_tensions(W, f, robot.tension_min, robot.tension_max, robot_distribution(robot))


def _sheave_load_plane(g, tau, robot: Robot):
    """Resultant cable force on each sheave in its cable plane (frictionless: equal tensions)."""
    has_dead = 0.0 if (robot.pulley.kind == "point" and robot.dead_length == "none") else 1.0
    return tau[:, None] * (g["t_D"] - has_dead * g["t_K"])


# one compiled program for a concrete call (`jax.jit`), not one per operation
@functools.partial(jax.jit, static_argnames=("rtol", "atol", "max_steps"))
def inverse_geometry(
    robot: Robot, p: ArrayLike, *, rtol: float = 1e-12, atol: float = 1e-12, max_steps: int = 16
) -> InverseGeometry:
    """Inverse geometric model at the platform pose `p` (acc. Sec. 2.1): straight cables, the tensions of
    the robot's tension distribution (`Robot.distribution`; the default: the minimum 2-norm, acc. Eq. 10),
    the pulley elevations `beta` by fixed-point iteration.

    The fixed point in `beta` contracts by ~`|h| / l` per sweep: 6-8 sweeps reach `rtol`; `max_steps` is
    small so that a degenerate pose (cables horizontal) does not hold a vmapped batch for long. Point
    pulleys have no fixed point (`beta = 0`, `iterations = 0`).

    Parameters:

    - `robot`: the `Robot` (its exits, pulleys, dead-length model, tension window and distribution).
    - `p`: the platform position (3,), m, in the base frame; for a rigid-body platform
      (`robot.rigid_body`) the pose `(x, y, z, roll, pitch, yaw)` (6,): the platform frame's origin (m)
      and its orientation (degrees, `cdpr_jax.model.pose`).
    - `rtol`, `atol`: the tolerances of the fixed point in `beta` (rad; default 1e-12 both).
    - `max_steps`: the most sweeps of the fixed point (default 16).

    Returns:

    - `InverseGeometry`: the unstrained total lengths `lengths` (`L_T`, Eq. 11, (m,), m), the tensions
      `tension` (N), the lengths of the segments and the pulley angles (rad) and points (m x 3, m), the
      forces on the sheaves and lever arms (N), the checks `feasible`, `pulley_ok`, `inside_frame`,
      `converged` and `status` (a `Status`: `NOT_CONVERGED` where the fixed point did not converge,
      `OUTSIDE_FRAME`, `TENSION_WINDOW` where no tensions in the window exist, `PULLEY_LIMIT`, the first
      in `CHECK_ORDER`; `accessible` is all of them passed). Never raises on a bad pose.
    """
    pose = jnp.asarray(p, dtype=float)
    if pose.shape != (robot.pose_size,):
        raise ValueError(_pose_message(robot, pose.shape))
    pul = robot.pulley
    m = robot.n_cables
    p, R = split_pose(pose)
    b = robot.cable_ends(p, R)

    def step(beta, robot):
        g = _straight_cables(robot, b, beta)
        td = _distribution(robot, g, p, b, R)
        f = _sheave_load_plane(g, td.tau, robot)
        return jax.vmap(pl.lever_elevation, in_axes=(0, None, None, None))(
            f, pul.lever_arm, pul.weight, pul.cog
        )

    beta0 = jnp.full((m,), -0.25 * jnp.pi)
    if pul.kind == "point":
        beta, converged, iterations = jnp.zeros(m), jnp.asarray(True), jnp.asarray(0)
    else:
        sol = optx.fixed_point(
            step,
            optx.FixedPointIteration(rtol=rtol, atol=atol),
            beta0,
            args=robot,
            max_steps=max_steps,
            throw=False,
        )
        beta, converged = sol.value, sol.result == optx.RESULTS.successful
        iterations = sol.stats["num_steps"]

    g = _straight_cables(robot, b, beta)
    td = _distribution(robot, g, p, b, R)
    tau = td.tau
    _, _, counted = _dead_terms(robot)
    if pul.kind == "universal":
        gamma, theta = jax.vmap(pl.tangency_angles)(g["H"], g["K"], g["D"])
        wrap = pul.radius * (gamma - theta)
    else:
        gamma = theta = wrap = jnp.zeros(m)
    lengths = g["l_u"] + counted * g["l_d"] + wrap

    to_base = jax.vmap(pl.to_base)
    A = robot.exits
    f_plane = _sheave_load_plane(g, tau, robot)
    if pul.kind == "point":
        e_P = (b - A) / jnp.linalg.norm(b - A, axis=-1, keepdims=True)
        dC = robot.winch_exits - A
        nC = jnp.linalg.norm(dC, axis=-1, keepdims=True)
        e_C = jnp.where(nC > 0, dC / jnp.where(nC > 0, nC, 1.0), 0.0)
        f_c = tau[:, None] * (e_P + (0.0 if robot.dead_length == "none" else 1.0) * e_C)
    else:
        f_c = to_base(f_plane, g["e_rho"])
    w_pul = pul.weight * jnp.array([0.0, 0.0, -1.0])
    alpha = _alphas(robot, g["e_rho"])
    pulley_ok = jnp.all(jnp.abs(alpha) <= pul.alpha_max + 1e-12)
    inside = robot.contains(p)
    status = _status(converged, inside, jnp.asarray(False), td.feasible, pulley_ok)
    return InverseGeometry(
        p=p,
        rotation=R,
        attachment=b,
        lengths=lengths,
        tension=tau,
        useful_length=g["l_u"],
        dead_length=g["l_d"],
        wrap_length=wrap,
        alpha=alpha,
        beta=beta,
        gamma=gamma,
        theta=theta,
        sheave_centre=A + to_base(g["H"], g["e_rho"]),
        entry=A + to_base(g["K"], g["e_rho"]),
        exit=A + to_base(g["D"], g["e_rho"]),
        f_c=f_c,
        f_p=-(f_c + w_pul),
        t_useful=g["t_D"],
        t_dead=g["t_K"],
        feasible=td.feasible,
        pulley_ok=pulley_ok,
        inside_frame=inside,
        converged=converged,
        iterations=iterations,
        status=status,
    )


# ----------------------------------------------------------------------------------------------------------
# Direct geometrico-catenary model (Sec. 2.2)


def _span_signed(H, V_A, L, EA, w):
    """Irvine span for a horizontal force of either sign: `(sign(H) X(|H|), Z(|H|))`, smooth through 0."""
    pos = H >= 0
    X, Z = span(jnp.where(pos, H, -H), V_A, L, EA, w)
    return jnp.where(pos, X, -X), Z


def _force_scale(robot: Robot):
    return robot.mass * robot.g


def _unpack(robot: Robot, y):
    """`(q, rest)`: the platform unknowns (`p`, or `(p, phi)` of a rigid body: `robot.pose_size`) and the
    per-cable ones (7, m)."""
    k = robot.pose_size
    return y[:k], y[k:].reshape(7, robot.n_cables)


def _platform(robot: Robot, q):
    """`(p, R, b)` of the platform unknowns `q`: the point mass `p` (R the identity, every `b_i = p`), or a
    rigid body's `(p, phi)` with `R = exp([phi]x)` (a rotation vector) and `b_i = p + R B_i`."""
    p, R = (q[:3], exp_rotation(q[3:])) if robot.rigid_body else (q, jnp.eye(3))
    return p, R, robot.cable_ends(p, R)


def _balance(robot: Robot, p, R, b, pull):
    """The platform's balance over `m g`: the forces (acc. Eq. 15), and for a rigid body the moments about
    `p`, gravity acting at `p + R c`."""
    F = _force_scale(robot)
    force = (jnp.sum(pull, axis=0) + robot.weight) / F
    if not robot.rigid_body:
        return force
    moment = jnp.sum(jnp.cross(b - p, pull), axis=0) + jnp.cross(R @ robot.centre_of_mass, robot.weight)
    return jnp.concatenate([force, moment / F])


def _cable_state(robot: Robot, b, rest, lengths):
    """Per-cable residuals and quantities for the unknowns `(beta, h_u, v_u, L_u, h_d, v_d, L_d)`, cable `i`
    ending at `b[i]` (the platform point of a point mass, its attachment point on a rigid body)."""
    pul = robot.pulley
    F = _force_scale(robot)
    w = robot.linear_mass * robot.g
    EA = robot.EA
    EA_d, w_d, counted = _dead_terms(robot)
    Cz = robot.winch_exits[:, 2] - robot.exits[:, 2]
    Xp, Zp = _point_dead_chord(robot)
    point = pul.kind == "point"
    no_dead = robot.dead_length == "none"

    def one(A, b_i, cz, xp, zp, EA_i, w_i, EAd_i, wd_i, LT, beta, hu, vu, Lu, hd, vd, Ld):
        Pp, e_rho = pl.cable_plane(A, b_i)
        H, _, _ = pl.lever(beta, pul.lever_arm)
        Hu, VuD, Hd, VdC = hu * F, vu * F, hd * F, vd * F
        TuD = jnp.hypot(Hu, VuD)
        t_D = jnp.stack([Hu, VuD]) / TuD
        D = pl.contact_point(H, t_D, pul.radius)
        Xu, Zu = span(Hu, VuD, Lu, EA_i, w_i)
        VdK = VdC + wd_i * Ld
        if point:
            K, t_K, wrap_len = H, jnp.zeros(2), jnp.zeros(())
            if no_dead:
                r_dead = jnp.stack([hd, vd, Ld])
            else:
                TdK = jnp.hypot(Hd, VdK)
                Xd, Zd = _span_signed(Hd, VdC, Ld, EAd_i, wd_i)
                r_dead = jnp.stack([Xd - xp, Zd - zp, (TdK - TuD) / F])
        else:
            TdK = jnp.hypot(Hd, VdK)
            t_K = jnp.stack([Hd, VdK]) / TdK
            K = pl.contact_point(H, t_K, pul.radius)
            Xd, Zd = _span_signed(Hd, VdC, Ld, EAd_i, wd_i)
            wrap_len = pul.radius * pl.wrap_angle(t_K, t_D)
            r_dead = jnp.stack([Xd - K[0], Zd - (K[1] - cz), (TdK - TuD) / F])
        r_useful = jnp.stack([Xu - (Pp[0] - D[0]), Zu - (Pp[1] - D[1])])
        if point:
            r_moment = beta
        else:
            M = pl.sheave_moment(
                D, jnp.stack([Hu, VuD]), K, -jnp.stack([Hd, VdK]), beta, pul.lever_arm, pul.weight, pul.cog
            )
            r_moment = M / (F * pul.lever_arm)
        r_len = Lu + counted * Ld + wrap_len - LT
        VuP = VuD + w_i * Lu
        pull = -Hu * e_rho - VuP * _EZ  # force of the cable on P
        res = jnp.concatenate([r_useful, r_dead, r_moment[None], r_len[None]])
        out = dict(
            e_rho=e_rho,
            H=H,
            D=D,
            K=K,
            TuD=TuD,
            TuP=jnp.hypot(Hu, VuP),
            Hu=Hu,
            VuD=VuD,
            VuP=VuP,
            rise=Pp[1] - D[1],
            Hd=Hd,
            VdC=VdC,
            VdK=VdK,
            wrap_len=wrap_len,
            t_D=t_D,
            t_K=t_K,
        )
        return res, pull, out

    return jax.vmap(one)(robot.exits, b, Cz, Xp, Zp, EA, w, EA_d, w_d, lengths, *rest)


def cable_equations(robot: Robot, pose: Float[Array, " k"], rest: Float[Array, "7 m"]) -> tuple:
    """The direct model's equations at the platform pose `pose` (the point mass's position (3,), a rigid
    body's `(x, y, z, roll, pitch, yaw)` (6,), `cdpr_jax.model.pose`) and the scaled per-cable unknowns
    `rest` (rows `beta, h_u, v_u, L_u, h_d, v_d, L_d`, forces over the weight `m g`), without the length
    equations: `(balance (k,), per_cable (m, 6), quantities)`. `balance` is the platform's force balance
    (Eq. 15) over `m g`, and a rigid body's moment balance about its origin; `per_cable` the useful and dead
    catenary spans (Eq. 16-17), the tension continuity over the sheave and its moment balance;
    `quantities` has, per cable, `L_T` (the total unstrained length the unknowns make: `L_u + L_d + wrap`,
    Eq. 11) and the tensions `T_P` at the platform and `T_D` at the sheave. The inverse elasto-catenary
    model (`compensation.compensate`) solves these for `rest` at a given pose; the direct model solves
    them with the lengths for the pose and `rest`."""
    m = robot.n_cables
    _, _, counted = _dead_terms(robot)
    p, R = split_pose(pose)
    b = robot.cable_ends(p, R)
    res, pull, out = _cable_state(robot, b, rest, jnp.zeros(m))
    L_T = rest[3] + counted * rest[6] + out["wrap_len"]
    return _balance(robot, p, R, b, pull), res[:, :6], {"L_T": L_T, "T_P": out["TuP"], "T_D": out["TuD"]}


def _residual(y, args):
    robot, lengths = args
    q, rest = _unpack(robot, y)
    p, R, b = _platform(robot, q)
    res, pull, _ = _cable_state(robot, b, rest, lengths)
    return jnp.concatenate([_balance(robot, p, R, b, pull), res.reshape(-1)])


# ----------------------------------------------------------------------------------------------------------
# Newton step for the block-arrow Jacobian

_NX = 7  # per-cable unknowns (beta, h_u, v_u, L_u, h_d, v_d, L_d)


def block_jacobian_forward(
    robot: Robot, y, lengths
) -> tuple[Float[Array, " k"], Float[Array, "m 7"], BlockArrow]:
    """`(r_b, r, J)`: residual (platform balance `r_b`, per-cable `r`) and block-arrow Jacobian
    (`cdpr_jax.core.block_arrow.BlockArrow`) of the direct model's equations at `y` (one pose), by forward
    mode in k + 7 directions (k = 3 platform unknowns of a point mass, 6 of a rigid body).

    Cable i's 7 equations and its pull depend only on the platform unknowns and its own 7 unknowns, so the
    directions e_q0..k-1 and "unknown j of every cable at once" give all blocks: A (m,7,7) = dr_i/dx_i,
    C (m,7,k) = dr_i/dq, B (m,k,7) = dr_b/dx_i (the pull's and, on a rigid body, its moment's, per cable),
    D (k,k) = dr_b/dq.
    """
    m = robot.n_cables
    k = robot.pose_size
    F = _force_scale(robot)
    q, rest = _unpack(robot, y)

    def f(q, rest):
        p, R, b = _platform(robot, q)
        res, pull, _ = _cable_state(robot, b, rest, lengths)
        return res, pull, _balance(robot, p, R, b, pull)

    (res, pull, r_b), lin = jax.linearize(f, q, rest)
    tq = jnp.concatenate([jnp.eye(k), jnp.zeros((_NX, k))])
    tR = jnp.concatenate([jnp.zeros((k, _NX, m)), jnp.broadcast_to(jnp.eye(_NX)[:, :, None], (_NX, _NX, m))])
    dres, dpull, dbal = jax.vmap(lin)(tq, tR)  # (k+7, m, 7), (k+7, m, 3), (k+7, k)
    B = jnp.transpose(dpull[k:], (1, 2, 0)) / F  # (m, 3, 7): the pull of cable i in its own unknowns
    if robot.rigid_body:
        p, _, b = _platform(robot, q)
        B = jnp.concatenate([B, jnp.cross((b - p)[:, :, None], B, axis=1)], axis=1)
    J = BlockArrow(
        A=jnp.transpose(dres[k:], (1, 2, 0)),
        C=jnp.transpose(dres[:k], (1, 2, 0)),
        B=B,
        D=dbal[:k].T,
    )
    return r_b, res, J


def block_jacobian(robot: Robot, y, lengths) -> tuple[Float[Array, " k"], Float[Array, "m 7"], BlockArrow]:
    """`(r_b, r, J)` of `block_jacobian_forward` (same scaling and layouts) in closed form
    (`cdpr_jax.statics.jacobian`: hand-derived derivatives, elementwise over the cables), equal to it to
    round-off and several times faster. A rigid body's platform blocks follow from each cable's by the
    chain rule through `b_i = p + exp([phi]x) B_i` (`_rigid_blocks`)."""
    q, rest = _unpack(robot, y)
    EA_d, w_d, counted = _dead_terms(robot)
    args = (lengths, _force_scale(robot), EA_d, w_d, counted, _point_dead_chord(robot))
    if not robot.rigid_body:
        return statics_jacobian.block_jacobian(robot, q, rest, *args)
    p, R, b = _platform(robot, q)
    res, A, C, B, pull, dpull = statics_jacobian.block_jacobian(robot, b, rest, *args, parts=True)
    return _rigid_blocks(robot, q, p, R, b, res, A, C, B, pull, dpull)


def _rigid_blocks(robot: Robot, q, p, R, b, res, A, C, B, pull, dpull):
    """The block arrow of a rigid body from each cable's blocks in its end point `b_i`: with
    `G_i = db_i/dq = [I, -[R B_i]x J_l(phi)]`, `C_i G_i`; the pull's rows `B_i` and its moment's
    `[b_i - p]x B_i`; `D` the force and moment balances' derivatives in `q`
    (`d(r x f) = [r]x df - [f]x dr`, gravity's moment `(R c) x w`). All over `F = m g`, as `_balance`."""
    F = _force_scale(robot)
    r = b - p  # R B_i
    Jl = left_jacobian(q[3:])
    rot = -jnp.einsum("mij,jk->mik", jax.vmap(skew)(r), Jl)  # d r_i / d phi (m, 3, 3)
    G = jnp.concatenate([jnp.broadcast_to(jnp.eye(3), rot.shape), rot], axis=2)  # (m, 3, 6)
    Sr, Sf = jax.vmap(skew)(r), jax.vmap(skew)(pull)
    dforce = jnp.einsum("mij,mjk->ik", dpull, G)
    dmoment = (jnp.einsum("mij,mjk,mkl->il", Sr, dpull, G)
               - jnp.einsum("mij,mjk->ik", Sf, jnp.concatenate([jnp.zeros_like(rot), rot], axis=2)))
    c = R @ robot.centre_of_mass
    dc = jnp.concatenate([jnp.zeros((3, 3)), -skew(c) @ Jl], axis=1)
    dmoment = dmoment - skew(robot.weight / F) @ dc
    r_b = _balance(robot, p, R, b, pull * F)
    J = BlockArrow(
        A=A,
        C=jnp.einsum("mij,mjk->mik", C, G),
        B=jnp.concatenate([B, jnp.einsum("mij,mjk->mik", Sr, B)], axis=1),
        D=jnp.concatenate([dforce, dmoment], axis=0),
    )
    return r_b, res, J


def residual(robot: Robot, y, lengths) -> Float[Array, " n"]:
    """The direct model's scaled residual at the unknowns `y` (`3 + 7 m`: platform balance over `m g`, then
    cable by cable the rows of `block_jacobian`), the function whose root `solve_unknowns` finds."""
    return _residual(y, (robot, lengths))


PIVOTS = ((5, 0), (2, 4), (4, 5), (0, 1), (6, 3), (3, 6), (1, 2))
"""The fixed pivot order of each cable's 7 x 7 block (`block_arrow.factor`), `(equation, unknown)` in the
order eliminated (equations `useful X, Z; dead X, Z, T_dK - T_uD; moment; length`, unknowns `beta, h_u, v_u,
L_u, h_d, v_d, L_d`): the moment on `beta` first (it couples the two segments through the small lever arm),
the dead span on `h_d` and `L_d`, the tension continuity on `v_d`, the useful span on `h_u` and `v_u` last
(its 2 x 2 flexibility is positive definite), the length on `L_u`. Chosen from the structure and checked on
~5e4 Jacobians of am15 (starts and roots, accessible and not, near slack): relative pivots above 2e-5,
growth below 80, backward error as LAPACK's."""

PIVOTS_NO_DEAD = ((5, 0), (2, 4), (3, 5), (4, 6), (0, 1), (6, 3), (1, 2))
"""Point pulleys without dead length: the dead rows are the identity on the pinned dead unknowns."""


def newton_pivots(robot: Robot):
    """The fixed pivot order of the Newton step for `robot`'s structure (the cables' blocks are the same
    for a point mass and a rigid body, whose 6 x 6 Schur complement `block_arrow.inverse_6x6` solves), or
    None (LAPACK's partial pivoting: point pulleys with a dead segment, whose chord `C_i -> A_i` may lie at
    any angle)."""
    if robot.pulley.kind == "universal":
        return PIVOTS
    return PIVOTS_NO_DEAD if robot.dead_length == "none" else None


def newton_direction(
    robot: Robot, y, lengths, lapack: bool = False
) -> tuple[Float[Array, " n"], Float[Array, " n"], Bool[Array, ""]]:
    """`(d, f, ok)`: the Newton step `J d = f` and the residual `f` at `y`, both in the layout of `y`, by the
    closed-form Jacobian (`block_jacobian`) and the fixed-order elimination (`block_arrow.factor`,
    `newton_pivots`), or LAPACK's partial pivoting (`lapack`, or a structure without a fixed order:
    `solvers.COMPILE_ROWS`); `ok` False where a pivot was tiny or the step is not finite (then `d` is no
    step)."""
    r_b, r, J = block_jacobian(robot, y, lengths)
    pivots = None if lapack else newton_pivots(robot)
    if pivots is None:
        (dP, dx), ok = block_arrow.solve_dense(J, r_b, r), jnp.asarray(True)
    else:
        F = block_arrow.factor(J, pivots)
        (dP, dx), ok = block_arrow.solve_factored(F, r_b, r), F.ok
    d = jnp.concatenate([dP, dx.T.reshape(-1)])
    return d, jnp.concatenate([r_b, r.T.reshape(-1)]), ok & jnp.all(jnp.isfinite(d))


class _BlockArrowNewton(optx.Newton):
    """`optimistix.Newton` whose step solves the block-arrow system of `_residual` (args `(robot, lengths)`)
    by a Schur complement instead of materialising the dense `(7m+3)^2` Jacobian (measured ~3x faster on
    CPU under vmap); termination, results and the implicit adjoint are optimistix's. `lapack`: the step by
    LAPACK's elimination (`solvers.Newton.lapack`)."""

    lapack: bool = eqx.field(static=True, default=False)

    def step(self, fn, y, args, options, state, tags):
        del options, tags
        robot, lengths = args
        diff, fx, finite = newton_direction(robot, y, lengths, self.lapack)
        _, aux = fn(y, args)  # aux only; the unused residual is eliminated by XLA
        # a non-finite step (a diverging iterate) or one from a tiny pivot is not taken: the iterate stays
        # finite, so the implicit adjoint's linear solve never sees NaN (lineax raises on it), and
        # `diffsize = inf` keeps the solve from terminating as converged: it runs out of steps and is
        # reported not converged (the batch engine's retry solves it with Dogleg)
        diff = jnp.where(finite, diff, 0.0)
        new_y = y - diff
        diffsize = jnp.where(finite, self.norm(diff / (self.atol + self.rtol * jnp.abs(new_y))), jnp.inf)
        new_state = type(state)(
            f=fx if self.cauchy_termination else None,
            linear_state=state.linear_state,
            diff=diff,
            diffsize=jnp.asarray(diffsize, dtype=state.diffsize.dtype),
            diffsize_prev=state.diffsize,
            result=state.result,
            step=state.step + 1,
        )
        return new_y, new_state, aux


class WarmStart(eqx.Module):
    """The unknowns of an equilibrium in physical units (a light continuation start; see `warm_start`)."""

    p: Float[Array, "3"]
    beta: Float[Array, " m"]
    H_u: Float[Array, " m"]
    V_uD: Float[Array, " m"]
    useful_length: Float[Array, " m"]
    H_d: Float[Array, " m"]
    V_dC: Float[Array, " m"]
    dead_length: Float[Array, " m"]
    rotation: Float[Array, "3 3"] | None = None  # a rigid body's orientation R (None: the point mass)


def warm_start(d: DirectGeometry) -> WarmStart:
    """The unknowns of `d` alone, to start the solve of a nearby problem (other moduli, mass, ...)."""
    return WarmStart(d.p, d.beta, d.H_u, d.V_uD, d.useful_length, d.H_d, d.V_dC, d.dead_length, d.rotation)


def rigid_start(robot: Robot, inv: InverseGeometry) -> WarmStart:
    """The unknowns of the rigid solution `inv` (straight cables at the inverse model's tensions, unstrained
    lengths `l / (1 + T / EA)` with this robot's moduli): the default start of the direct model."""
    EA_d, w_d, _ = _dead_terms(robot)
    T = inv.tension
    Lu = inv.useful_length / (1.0 + T / robot.EA)
    Ld = inv.dead_length / (1.0 + T / EA_d)
    if robot.pulley.kind == "point":
        d = robot.exits - robot.winch_exits
        nd = jnp.linalg.norm(d, axis=-1)
        nd = jnp.where(nd > 0, nd, 1.0)
        t_K = jnp.stack([jnp.hypot(d[:, 0], d[:, 1]) / nd, d[:, 2] / nd], axis=-1)
    else:
        t_K = inv.t_dead
    Hd = T * t_K[:, 0]
    VdC = T * t_K[:, 1] - w_d * Ld
    if robot.pulley.kind == "point" and robot.dead_length == "none":
        Hd, VdC, Ld = jnp.zeros_like(Hd), jnp.zeros_like(VdC), jnp.zeros_like(Ld)
    return WarmStart(inv.p, inv.beta, T * inv.t_useful[:, 0], T * inv.t_useful[:, 1], Lu, Hd, VdC, Ld,
                     inv.rotation if robot.rigid_body else None)


def elastic_prediction(
    robot: Robot, inv: InverseGeometry, *, sweeps: int = 2
) -> tuple[Float[Array, "3"], Float[Array, " m"]]:
    """`(p, T)`: the platform position and cable tensions of the straight elastic cable model for the
    inverse model's lengths (`sweeps` Newton sweeps from `(inv.p, inv.tension)`): the platform balance
    `sum_i T_i u_i(p) + w' = 0` (`u_i` towards the sheave exit `D_i`, `w'` the weight plus half of each
    useful segment's weight) and the compatibility `|D_i - p| - |D_i - p_0| = T_i L_T,i / EA_i` (the whole
    cable stretches under `T_i`), linearised with the geometric stiffness `-(T_i / l_i) (I - u_i u_i^T)` and
    solved by eliminating `T` (a 3 x 3 solve). On a redundant robot the tensions are set by the cables'
    stiffness, not by the inverse model's minimum norm: on 4e3 am15 poses this start is within 3e-4
    (median; 3e-3 at the 99th percentile) of the root's tensions, the inverse model within 3e-2 (5e-1)."""
    D, p0 = inv.exit, inv.p
    wl = robot.linear_mass * robot.g * inv.useful_length
    w = robot.weight - 0.5 * jnp.sum(wl) * _EZ
    flex = jnp.maximum(inv.lengths / robot.EA, 1e-12 * inv.lengths)  # rigid cables: very stiff, finite
    l0 = jnp.linalg.norm(D - p0, axis=-1)
    p, T = p0, inv.tension
    for _ in range(sweeps):
        d = D - p
        l = jnp.linalg.norm(d, axis=-1)
        u = d / l[:, None]
        f_b = u.T @ T + w  # balance residual
        f_c = l - l0 - flex * T  # compatibility residual
        # [G  U^T; -U  -diag(flex)] (dp, dT) = (f_b, f_c), T eliminated: dT = -(f_c + U dp) / flex
        G = -jnp.einsum("i,ijk->jk", T / l, jnp.eye(3)[None] - u[:, :, None] * u[:, None, :])
        K = G - jnp.einsum("ij,i,ik->jk", u, 1.0 / flex, u)
        S_inv, _ = block_arrow.inverse_3x3([[K[a, b] for b in range(3)] for a in range(3)])
        dp = S_inv @ (f_b + u.T @ (f_c / flex))
        dT = -(f_c + u @ dp) / flex
        p, T = p - dp, T - dT
    return p, T


def elastic_start(robot: Robot, inv: InverseGeometry) -> WarmStart:
    """`rigid_start` with the tensions and platform position of `elastic_prediction`: the useful end forces
    along the chord from the sheave exit to the predicted position, half of the segment's weight taken at
    each end; the dead segment and unstrained lengths as `rigid_start`'s at those tensions. Where the
    prediction is not usable (not finite, a tension below a tenth of the inverse model's, a platform
    moved by more than a tenth of the shortest chord) it is `rigid_start(robot, inv)`. The direct model
    from it takes 3.4 Newton steps on average (at most 4) on 4e3 am15 poses, against 4.7 (at most 8, two
    failures) from `rigid_start`.

    Parameters:

    - `robot`: the `Robot` whose direct model is to be solved (its moduli are the prediction's).
    - `inv`: the `InverseGeometry` at the desired position (`inverse_geometry(robot, p)`).

    Returns:

    - `WarmStart`: the start of the direct model's unknowns (position, end forces, unstrained segment
      lengths), for `direct_geometry(..., guess=)` or `initial_unknowns`. A rigid body's prediction is
      `rigid_elastic_prediction` (its pose too), checked the same way (the attachment points moved by
      less than a tenth of the shortest chord)."""
    if robot.rigid_body:
        p, R, T = rigid_elastic_prediction(robot, inv)
    else:
        (p, T), R = elastic_prediction(robot, inv), jnp.eye(3)
    b = robot.cable_ends(p, R)
    base = rigid_start(robot, inv)
    d = b - inv.exit
    l = jnp.linalg.norm(d, axis=-1)
    wl = robot.linear_mass * robot.g * inv.useful_length
    moved = jnp.max(jnp.linalg.norm(b - inv.attachment, axis=-1))
    usable = (jnp.all(jnp.isfinite(T)) & jnp.all(jnp.isfinite(b)) & jnp.all(T > 0.1 * inv.tension)
              & (moved < 0.1 * jnp.min(inv.useful_length)))
    pred = rigid_start(robot, eqx.tree_at(lambda i: i.tension, inv, jnp.where(usable, T, inv.tension)))
    pred = eqx.tree_at(lambda s: (s.p, s.H_u, s.V_uD), pred,
                       (p, T * jnp.hypot(d[:, 0], d[:, 1]) / l, T * d[:, 2] / l - 0.5 * wl))
    if robot.rigid_body:
        pred = eqx.tree_at(lambda s: s.rotation, pred, R)
    return jax.tree_util.tree_map(lambda a, b: jnp.where(usable, a, b), pred, base)


def rigid_elastic_prediction(
    robot: Robot, inv: InverseGeometry, *, sweeps: int = 2
) -> tuple[Float[Array, "3"], Float[Array, "3 3"], Float[Array, " m"]]:
    """`(p, R, T)`: `elastic_prediction` for a rigid body. The platform's force and moment balance with
    straight cables from the sheave exits `D_i` to `b_i = p + R B_i` (each useful segment's half weight at
    `b_i`, gravity at `p + R c`) and each cable's compatibility `|D_i - b_i| - |D_i - b_i,0| = T_i L_T,i /
    EA_i`, `6 + m` equations in `(dp, dphi, T)` (`dphi` a rotation about the base axes), `sweeps` Newton
    sweeps from the inverse model's pose and tensions with the dense Jacobian (forward mode: 14 x 14 for 8
    cables, against the direct model's 62 unknowns), solved through its 6 x 6 Schur complement on the
    pose (the compatibility rows are diagonal in the tensions)."""
    D, B = inv.exit, robot.attachments
    wl = robot.linear_mass * robot.g * inv.useful_length
    flex = jnp.maximum(inv.lengths / robot.EA, 1e-12 * inv.lengths)
    l0 = jnp.linalg.norm(D - inv.attachment, axis=-1)
    F = _force_scale(robot)

    def residual(z, p, R):
        T, R1 = z[6:], exp_rotation(z[3:6]) @ R
        p1 = p + z[:3]
        b = attachment_points(p1, R1, B)
        d = D - b
        l = jnp.linalg.norm(d, axis=-1)
        pull = T[:, None] * d / l[:, None] - 0.5 * wl[:, None] * _EZ
        return jnp.concatenate([_balance(robot, p1, R1, b, pull), (l - l0 - flex * T) / flex / F])

    def sweep(_, state):
        p, R, T = state
        z = jnp.concatenate([jnp.zeros(6), T])
        f, J = residual(z, p, R), jax.jacfwd(residual)(z, p, R)
        # the compatibility rows are diagonal in T (each cable's own tension): eliminated, then the 6 x 6
        # Schur complement on the pose by partial pivoting (no LAPACK call: `block_arrow.pivoted_solve`)
        A, Bt, C, d = J[:6, :6], J[:6, 6:], J[6:, :6], jnp.diagonal(J[6:, 6:])
        S = A - Bt @ (C / d[:, None])
        dq = block_arrow.pivoted_solve(S, (f[:6] - Bt @ (f[6:] / d))[:, None])[:, 0]
        dT = (f[6:] - C @ dq) / d
        return p - dq[:3], exp_rotation(-dq[3:6]) @ R, T - dT

    # a loop, not the sweeps written out: one compiled sweep
    return jax.lax.fori_loop(0, sweeps, sweep, (inv.p, inv.rotation, inv.tension))


def as_warm_start(robot: Robot, guess: InverseGeometry | DirectGeometry | WarmStart) -> WarmStart:
    """The unknowns a solve of `robot` starts from with `guess`: the rigid solution of an
    `InverseGeometry` (`rigid_start`), the unknowns of a `DirectGeometry` (`warm_start`), or `guess`."""
    if isinstance(guess, InverseGeometry):
        return rigid_start(robot, guess)
    if isinstance(guess, DirectGeometry):
        return warm_start(guess)
    return guess


def initial_unknowns(robot: Robot, guess: InverseGeometry | DirectGeometry | WarmStart) -> Float[Array, " n"]:
    """Unknown vector from the rigid solution (`InverseGeometry`: `rigid_start`) or from an equilibrium
    (`DirectGeometry` / `WarmStart`: its own unknowns, a continuation start), scaled by this robot's
    weight."""
    guess = as_warm_start(robot, guess)
    F = _force_scale(robot)
    rest = [guess.beta, guess.H_u / F, guess.V_uD / F, guess.useful_length, guess.H_d / F, guess.V_dC / F]
    q = guess.p
    if robot.rigid_body:
        if guess.rotation is None:
            raise ValueError("guess: a rigid-body platform starts from an orientation (an InverseGeometry, a "
                             "DirectGeometry or a WarmStart with its rotation)")
        q = jnp.concatenate([q, log_rotation(guess.rotation)])
    return jnp.concatenate([q, jnp.stack([*rest, guess.dead_length]).reshape(-1)])


def rigid_guess(robot: Robot, lengths: ArrayLike, *, sweeps: int = 4) -> InverseGeometry:
    """The inverse model at the pose whose rigid lengths `L_T` match `lengths` (the default warm start).

    Point-to-point forward kinematics (`|p - A_i|`) on `L_T` minus the part of `L_T` that is not the chord
    `|p - A_i|` (dead length, wrap, tangency offset), that part re-evaluated with the inverse model at the
    new pose, `sweeps` times (it varies by millimetres over metres, so each sweep gains ~2 digits).
    """
    lengths = jnp.asarray(lengths, dtype=float)
    _, _, counted = _dead_terms(robot)
    chord = jnp.linalg.norm(robot.exits - robot.winch_exits, axis=-1)
    offset = counted * chord + 0.5 * jnp.pi * robot.pulley.radius
    p = 0.5 * (robot.frame_min + robot.frame_max)
    for _ in range(sweeps):
        p, _ = forward_kinematics(robot, lengths - offset, p)
        offset = inverse_geometry(robot, p).lengths - jnp.linalg.norm(p - robot.exits, axis=-1)
    return inverse_geometry(robot, p)


Solver = Newton | Dogleg | FixedNewton | Retry


def fixed_newton(
    robot: Robot, lengths: Float[Array, " m"], y0: Float[Array, " n"], solver: FixedNewton, budget=None
) -> tuple[Float[Array, " n"], Bool[Array, ""], Int[Array, ""]]:
    """`(y, solved, steps)` of at most `solver.steps` Newton steps from `y0` (`newton_direction`; written
    out, or a `while_loop` that stops once the solve (under `vmap`: every row) is solved: no per-step test
    across the batch beyond that one flag, unlike optimistix's state).
    `solved` as optimistix's `Newton` decides it (Cauchy test: the scaled step below 1 and the residual
    before it below `atol`); the iterate is frozen from the step that met it, so `y` and `steps` are
    optimistix's, to round-off. A step from a tiny pivot or a non-finite one is not taken, and the solve
    is not solved (its iterate would not move again: the engine's next stage takes the row).
    `budget` (the loop only): the step budget as a traced value, in place of `solver.steps`, so that one
    compiled program serves every budget (`FixedNewton.program()`)."""

    def body(i, carry):
        y, done, bad, steps = carry
        d, f, ok = newton_direction(robot, y, lengths, solver.lapack)
        d = jnp.where(ok, d, 0.0)
        y_new = y - d
        small = (jnp.max(jnp.abs(d) / (solver.atol + solver.rtol * jnp.abs(y_new))) < 1.0) & (
            jnp.max(jnp.abs(f)) < solver.atol)
        bad = bad | ~ok
        y = jnp.where(done, y, y_new)
        steps = jnp.where(done, steps, i + 1)
        return y, done | (small & ~bad), bad, steps

    carry = (y0, jnp.asarray(False), jnp.asarray(False), jnp.asarray(0))
    if solver.unroll:  # the steps written out (twice the loop's compile, no faster: docs/performance.md)
        if budget is not None:
            raise ValueError("fixed_newton: a traced budget needs the loop (FixedNewton(unroll=False))")
        for i in range(solver.steps):
            carry = body(i, carry)
    else:
        limit = solver.steps if budget is None else budget

        def cond(state):
            i, (_, done, bad, _) = state
            return (i < limit) & ~(done | bad)

        _, carry = jax.lax.while_loop(cond, lambda state: (state[0] + 1, body(*state)), (0, carry))
    y, done, _, steps = carry
    return y, done, steps


def solve_unknowns(
    robot: Robot, lengths: Float[Array, " m"], y0: Float[Array, " n"], solver: Solver, budget=None
) -> tuple[Float[Array, " n"], Bool[Array, ""], Int[Array, ""]]:
    """`(y, solved, steps)`: the root of the `7 m + 3` scaled equations (`docs/statics-model.md`) from `y0`
    with `solver` (implicit adjoint: gradients through `y` by the implicit function theorem); `budget`: a
    traced step budget for a looped `FixedNewton` (`fixed_newton`)."""
    args = (robot, lengths)

    def run(method, max_steps):
        sol = optx.root_find(_residual, method, y0, args=args, max_steps=max_steps, throw=False)
        return sol.value, sol.result == optx.RESULTS.successful, sol.stats["num_steps"]

    if isinstance(solver, Newton):
        return run(_BlockArrowNewton(rtol=solver.rtol, atol=solver.atol, lapack=solver.lapack),
                   solver.max_steps)
    if isinstance(solver, FixedNewton):
        return fixed_newton(robot, lengths, y0, solver, budget)
    if isinstance(solver, Dogleg):
        return run(optx.Dogleg(rtol=solver.rtol, atol=solver.atol, linear_solver=RowwiseLU()),
                   solver.max_steps)
    if isinstance(solver, Retry):
        first = solve_unknowns(robot, lengths, y0, solver.fast)
        if solver.robust is None:
            return first
        y, solved, steps = first
        failures = (~(solved & jnp.all(jnp.isfinite(y)))).astype(jnp.int32)
        return jax.lax.cond(
            failures > 0,
            lambda: _retry(robot, lengths, y0, solver.robust, first),
            lambda: first,
        )
    raise TypeError(f"solver: expected Newton, FixedNewton, Dogleg or Retry, got {solver!r}")


def _retry(robot, lengths, y0, robust, first):
    """The robust stage from the same start (the engine's retry pass, in one jitted solve); kept under
    `status.retry_wins` (its step count is its own, as in the engine's retry pass)."""
    y, solved, steps = solve_unknowns(robot, lengths, y0, robust)
    ok = solved & jnp.all(jnp.isfinite(y))
    st = jnp.where(ok, Status.CONVERGED, Status.NOT_CONVERGED)
    wins = retry_wins(jnp.int32(1), (~ok).astype(jnp.int32), st)
    return jax.tree_util.tree_map(lambda a, b: jnp.where(wins, a, b), (y, solved, steps), first)


def equilibrium(
    robot: Robot,
    lengths: Float[Array, " m"],
    y: Float[Array, " n"],
    solved: Bool[Array, ""],
    steps: Int[Array, ""],
    *,
    window_tol: float = WINDOW_TOL,
) -> DirectGeometry:
    """The `DirectGeometry` (forces, angles, pulley loads, checks and status) at the unknowns `y`."""
    m = robot.n_cables
    q, rest = _unpack(robot, y)
    P, R, b = _platform(robot, q)
    _, _, out = _cable_state(robot, b, rest, lengths)
    residual = jax.lax.stop_gradient(jnp.max(jnp.abs(_residual(y, (robot, lengths)))))
    # a solve that stalls on round-off (very stiff cables make the step criterion unreachable) with the
    # equations met to 1e-12 (m, m g) counts as converged
    solved = solved | (residual <= 1e-12)
    converged = solved & (residual <= 1e-8) & jnp.all(jnp.isfinite(y))
    beta, Lu, Ld = rest[0], rest[3], rest[6]
    if robot.pulley.kind == "universal":
        gamma, theta = jax.vmap(pl.tangency_angles)(out["H"], out["K"], out["D"])
    else:
        gamma = theta = jnp.zeros(m)
    to_base = jax.vmap(pl.to_base)
    pul = robot.pulley
    f_c = to_base(
        jnp.stack([out["Hu"], out["VuD"]], -1) - jnp.stack([out["Hd"], out["VdK"]], -1), out["e_rho"]
    )
    if pul.kind == "point":
        # the dead segment lies in its own plane; its pull on the (fixed) point pulley at A_i
        d = robot.winch_exits - robot.exits
        e_h = d[:, :2] / jnp.maximum(jnp.hypot(d[:, 0], d[:, 1]), 1e-300)[:, None]
        dead_pull = jnp.concatenate([out["Hd"][:, None] * e_h, -out["VdK"][:, None]], -1)
        f_c = to_base(jnp.stack([out["Hu"], out["VuD"]], -1), out["e_rho"]) + dead_pull
    w_pul = pul.weight * jnp.array([0.0, 0.0, -1.0])
    alpha = _alphas(robot, out["e_rho"])
    pulley_ok = jnp.all(jnp.abs(alpha) <= pul.alpha_max + 1e-12)
    # slack: no horizontal tension, or (an exit above its attachment point) a useful segment that leaves
    # the platform downwards; a cable from an exit below (a fully constrained robot's) pulls down anyway
    slack = (out["Hu"] <= 0) | ((out["VuP"] > 0) & (out["rise"] < 0))
    lo = robot.tension_min * (1 - window_tol)
    hi = robot.tension_max * (1 + window_tol)
    T_ends = jnp.stack([out["TuD"], out["TuP"]])
    window_ok = jnp.all((T_ends >= lo) & (T_ends <= hi))
    inside = robot.contains(P)
    d = DirectGeometry(
        p=P,
        rotation=R if robot.rigid_body else None,
        attachment=b,
        tension=out["TuD"],
        tension_platform=out["TuP"],
        H_u=out["Hu"],
        V_uD=out["VuD"],
        V_uP=out["VuP"],
        H_d=out["Hd"],
        V_dC=out["VdC"],
        V_dK=out["VdK"],
        useful_length=Lu,
        dead_length=Ld,
        wrap_length=out["wrap_len"],
        alpha=alpha,
        beta=beta,
        gamma=gamma,
        theta=theta,
        f_c=f_c,
        f_p=-(f_c + w_pul),
        slack=slack,
        window_ok=window_ok,
        pulley_ok=pulley_ok,
        residual=residual,
        iterations=steps,
        converged=converged,
        status=_status(converged, inside, jnp.any(slack), window_ok, pulley_ok),
    )
    return _nan_unless_converged(d)


def _nan_unless_converged(d: DirectGeometry) -> DirectGeometry:
    """`d` with every float field but `residual` NaN where it did not converge: the unknowns of a failed
    solve (often its start, the inverse model's pose) are no equilibrium, and must not read as one."""
    keep = d.residual

    def mask(x):
        return jnp.where(d.converged, x, jnp.nan) if jnp.issubdtype(x.dtype, jnp.floating) else x

    return eqx.tree_at(lambda g: g.residual, jax.tree_util.tree_map(mask, d), keep)


def check_lengths(robot: Robot, lengths, *, batch: bool = False):
    """`lengths` unchanged, after checking its shape (`(m,)`, or `(n, m)` rows with `batch`) and, where it
    is concrete (not a tracer), that no length is <= 0 or infinite; raises `ValueError`. NaN passes (the
    lengths of an inverse model that failed): the solve reports `NOT_CONVERGED`."""
    m = robot.n_cables
    want = (None, m) if batch else (m,)
    shape = jnp.shape(lengths)
    if len(shape) != len(want) or shape[-1] != m:
        text = f"(rows, {m})" if batch else f"({m},)"
        raise ValueError(f"lengths: expected shape {text}, one unstrained length per cable, got {shape}")
    a = concrete(lengths)
    if a is not None and np.any((a <= 0) | np.isinf(a)):
        raise ValueError(f"lengths: must be > 0 and finite, got {a[(a <= 0) | np.isinf(a)].tolist()}")
    return lengths


def direct_geometry(
    robot: Robot,
    lengths: ArrayLike,
    E: ArrayLike | None = None,
    guess: InverseGeometry | DirectGeometry | WarmStart | None = None,
    *,
    solver: Solver = ONE,
    window_tol: float = WINDOW_TOL,
    budget=None,
) -> DirectGeometry:
    """Direct geometrico-catenary model (acc. Sec. 2.2): the equilibrium of the platform hanging on cables
    of given unstrained total lengths.

    Three steps, each usable alone: `initial_unknowns` (the start), `solve_unknowns` (the root of Eq. 20
    with `solver`) and `equilibrium` (forces, checks, status). The default solver, `solvers.ONE` (Newton,
    then Dogleg from the same start where it failed), gives a single pose the batch's retry: on concrete
    inputs stage by stage, each stage its own jitted solve (`_staged`), traced under `lax.cond`. An
    `InverseGeometry` guess starts from its elastic prediction (`elastic_start`: fewer Newton steps), as
    the batch does. Gradients by the implicit function theorem whatever the solver.

    Parameters:

    - `robot`: the `Robot` (its cables, pulleys, dead-length model, tension window).
    - `lengths`: the unstrained total lengths `L_T` (m,), m; checked by `check_lengths` (`ValueError` on
      a wrong shape, a length <= 0 or infinite; NaN passes and gives `NOT_CONVERGED`).
    - `E`: the cables' Young moduli (Pa), a scalar or (m,); default `robot.E`.
    - `guess`: the warm start: normally `inverse_geometry(robot, p_ini)`, or the `DirectGeometry` of a
      nearby problem (continuation: e.g. the nominal moduli's equilibrium for a perturbed modulus), or a
      `WarmStart`; default `rigid_guess(robot, lengths)`.
    - `solver`: a `cdpr_jax.core.solvers` object: `Newton`, `FixedNewton`, `Dogleg` or any `Retry` chain
      such as `solvers.MAPS` (default `solvers.ONE`).
    - `window_tol`: how far (relative) a tension may lie outside `[tension_min, tension_max]` before the
      status says `TENSION_WINDOW` (default 1e-2).
    - `budget`: the step budget of a looped `FixedNewton` as a traced value (one compiled program for
      every budget: `FixedNewton.program()`); default None, the solver's own.

    Returns:

    - `DirectGeometry`: the platform position `p` (3,), m (a rigid body's origin, with its `rotation`
      (3, 3; None for the point mass) and attachment points `attachment` (m, 3), m; a rigid body needs a
      `guess`); the tensions at the sheave exits `tension` and
      at the platform `tension_platform` (m,), N; the end forces of the useful and dead catenaries (N),
      the unstrained segment lengths (m), the pulley angles (rad), `slack`, `window_ok`, `pulley_ok`, the
      scaled `residual`, `iterations`, `converged` and `status` (a `cdpr_jax.core.status.Status`, the
      first that applies in `status.CHECK_ORDER`: `NOT_CONVERGED`, then every float field but
      `residual` is NaN and `p` is no position; `OUTSIDE_FRAME` (the robot's frame box), `SLACK` (a
      useful segment), `TENSION_WINDOW`, `PULLEY_LIMIT` (beyond `alpha_max`)). Check `status` (or
      `ok`) before using `p`.
    """
    lengths = check_lengths(robot, lengths)
    if guess is None and robot.rigid_body:
        raise ValueError("guess: the direct model of a rigid-body platform needs a start, e.g. "
                         "inverse_geometry(robot, pose) at the expected pose")
    if not isinstance(solver, Solver):
        raise TypeError(f"solver: expected Newton, FixedNewton, Dogleg or Retry, got {solver!r}")
    if budget is None and not traced((robot, lengths, E, guess)):  # concrete: compiled stages
        if isinstance(solver, Retry):
            return _staged(robot, lengths, E, guess, solver, window_tol)
        return _stage_fn(solver.for_rows(1), window_tol)(robot, lengths, E, guess)
    lengths = jnp.asarray(lengths, dtype=float)
    if E is not None:
        robot = robot.with_modulus(E)
    if guess is None:
        guess = rigid_guess(robot, lengths)
    if isinstance(guess, InverseGeometry):
        guess = elastic_start(robot, jax.lax.stop_gradient(guess))
    y0 = initial_unknowns(robot, jax.lax.stop_gradient(guess))
    # derivatives: the implicit function theorem with the block-arrow Jacobian (`cdpr_jax.core.implicit`)
    def solve(r, L, y):
        return solve_unknowns(r, L, y, solver, budget)

    y, solved, steps = implicit_root(solve, block_jacobian, y0, robot, lengths, residual=residual)
    return equilibrium(robot, lengths, y, solved, steps, window_tol=window_tol)


_STAGE_CACHE: dict = {}


def _stage_fn(solver, window_tol: float):
    """`direct_geometry` with one solver stage, jitted once per (stage, tolerance) in this process."""
    key = (solver, window_tol)
    if key not in _STAGE_CACHE:
        _STAGE_CACHE[key] = jax.jit(
            lambda robot, lengths, E, guess: direct_geometry(robot, lengths, E, guess, solver=solver,
                                                             window_tol=window_tol))
    return _STAGE_CACHE[key]


def _staged(robot, lengths, E, guess, solver: Retry, window_tol: float) -> DirectGeometry:
    """A `Retry` chain on concrete inputs, stage by stage as the batch engine runs it: each stage is its own
    jitted solve, the next compiled and run only where the previous one did not converge, a retried result
    kept under `status.retry_wins`. The same result as the chain under `lax.cond` (traced inputs), without
    compiling the stages a pose never needs (Dogleg, most of the time)."""
    if guess is None:
        robot_e = robot if E is None else robot.with_modulus(E)
        guess = rigid_guess(robot_e, jnp.asarray(lengths, dtype=float))
    stages = solver.for_rows(1).stages  # one pose: the compile-cheap elimination (`solvers.COMPILE_ROWS`)
    out = _stage_fn(stages[0], window_tol)(robot, lengths, E, guess)
    for stage in stages[1:]:
        if int(out.status) != Status.NOT_CONVERGED:
            break
        again = _stage_fn(stage, window_tol)(robot, lengths, E, guess)
        failed_again = int(again.status == Status.NOT_CONVERGED)
        if bool(retry_wins(1, failed_again, int(again.status))):
            out = again
    return out
