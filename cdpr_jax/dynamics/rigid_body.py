"""Newton-Euler dynamics of a rigid-body platform on straight elastic cables (the dynamics paper's Eq. 4-6
for a rigid body, beyond the paper).

Cable `i` pulls at `b_i = p + R B_i` along `u_i = (A_i - b_i) / l_i` with the tension `T_i` of a tension law
(`cable.tension`) of its chord length `l_i = |A_i - b_i|` and rate, and of the commanded length
`l_ref,i(t)`: the rigid inverse kinematics of the desired pose (`kinematics.cable_lengths` of
`(x, y, z, roll, pitch, yaw)`). With `c_w = R c` the lever of the centre of mass, `I_w = R I R^T`:

    m a_c = sum_i T_i u_i + m g                      (a_c = a + alpha x c_w + omega x (omega x c_w))
    I_w alpha + omega x I_w omega = sum_i (b_i - p - c_w) x T_i u_i

The state is `(p, q; v, omega)`: the platform origin, a unit quaternion (normalised where it is read;
`q' = (0, omega) q / 2`, `omega` in the base frame), their rates. The simulation starts at the static
equilibrium of the rigid robot at the trajectory's start pose (tensions of the 6 x m tension distribution,
`statics.structure_matrix`), so that every `r_i(0) = 0`, as the point mass's (`ode.simulate`).

Natural frequencies: `K phi = w^2 M phi` with the 6 x 6 mass matrix about the platform origin in the
coordinates `(dp, dphi)` (`dphi` a small rotation in the base frame),
`M = [[m I, -m [c_w]x], [m [c_w]x, I_w - m [c_w]x^2]]`, and `K = -d(wrench)/d(dp, dphi)` of the cables and
gravity at fixed inputs (forward-mode autodiff through the tension law: axial and geometric stiffness;
its symmetric part, exact at an equilibrium).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array, Bool, Float, Int

from ..cable.tension import CableState, TensionLaw
from ..model.pose import attachment_points, exp_rotation, log_rotation, skew, split_pose
from ..model.robot import Robot
from ..model.trajectory import Trajectory
from ..statics.equilibrium import structure_matrix
from ..statics.tension_distribution import distribute_tensions
from .modal import Modes, generalized_modes


class RigidEquilibrium(eqx.Module):
    """The rigid robot's static equilibrium at a pose: tensions `T0`, chord lengths `l0`."""

    pose: Float[Array, "6"]
    T0: Float[Array, " m"]
    l0: Float[Array, " m"]
    feasible: Bool[Array, ""]


def rigid_equilibrium(robot: Robot, pose: Float[Array, "6"]) -> RigidEquilibrium:
    """Tensions of straight rigid cables that hold the platform still at `pose` (`W T = f`, the minimum-norm
    distribution in the window, `tension_distribution`) and the chords `l0`."""
    p, R = split_pose(pose)
    b = attachment_points(p, R, robot.attachments)
    d = robot.exits - b
    l = jnp.linalg.norm(d, axis=-1)
    W, f = structure_matrix(robot, d / l[:, None], p, b, R)
    td = distribute_tensions(W, f, robot.tension_min, robot.tension_max)
    return RigidEquilibrium(pose=pose, T0=td.tau, l0=l, feasible=td.feasible)


# ------------------------------------------------------------------------------------------- quaternions


def quaternion_matrix(q: Float[Array, "4"]) -> Float[Array, "3 3"]:
    """The rotation of the unit quaternion `q / |q|` (scalar first, Hamilton)."""
    w, x, y, z = q / jnp.linalg.norm(q)
    return jnp.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def rotation_quaternion(R: Float[Array, "3 3"]) -> Float[Array, "4"]:
    """A unit quaternion of `R` (through its rotation vector: smooth away from a half turn)."""
    phi = log_rotation(R)
    a = jnp.linalg.norm(phi)
    safe = jnp.where(a > 1e-8, a, 1.0)
    half = jnp.where(a > 1e-8, jnp.sin(0.5 * a) / safe, 0.5 - a * a / 48.0)  # sin(a/2) / a
    return jnp.concatenate([jnp.cos(0.5 * a)[None], half * phi])


def _quaternion_rate(q, omega):
    """`q' = (0, omega) q / 2` for `omega` in the base frame."""
    w, v = q[0], q[1:]
    return 0.5 * jnp.concatenate([(-omega @ v)[None], w * omega + jnp.cross(omega, v)])


# -------------------------------------------------------------------------------------------- the model


def _cables(robot: Robot, p, R, v, omega, l_ref, l_ref_dot, eq: RigidEquilibrium, law: TensionLaw):
    """`(b, u, l, state, T)` of the cables at the platform state."""
    rB = robot.attachments @ R.T
    b = p + rB
    d = robot.exits - b
    l = jnp.linalg.norm(d, axis=-1)
    u = d / l[:, None]
    l_dot = -jnp.sum(u * (v + jnp.cross(omega, rB)), axis=-1)
    s = CableState(l=l, l_dot=l_dot, l_ref=l_ref, l_ref_dot=l_ref_dot, l0=eq.l0, T0=eq.T0, EA=robot.EA,
                   cA=robot.damping * robot.area)
    return b, u, l, s, law(s)


def _wrench(robot: Robot, p, R, b, u, T):
    """The force and the moment about `p` of the cables and gravity (at `p + R c`)."""
    W, f = structure_matrix(robot, u, p, b, R)
    return W @ T - f


def mass_matrix(robot: Robot, R: Float[Array, "3 3"]) -> Float[Array, "6 6"]:
    """The 6 x 6 mass matrix about the platform origin in `(dp, dphi)` (see the module docstring)."""
    m = robot.mass
    S = skew(R @ robot.centre_of_mass)
    Iw = R @ robot.inertia @ R.T
    return jnp.block([[m * jnp.eye(3), -m * S], [m * S, Iw - m * S @ S]])


def accelerations(robot: Robot, p, R, v, omega, T, b, u):
    """`(a, alpha)`: the platform origin's acceleration and the angular acceleration (Newton-Euler)."""
    wrench = _wrench(robot, p, R, b, u, T)  # about p, gravity included
    cw = R @ robot.centre_of_mass
    Iw = R @ robot.inertia @ R.T
    # the wrench about p: M_p = M_c + c_w x F; M a_gen = wrench - gyroscopic and centripetal terms
    gyro = jnp.cross(omega, Iw @ omega)
    centripetal = robot.mass * jnp.cross(omega, jnp.cross(omega, cw))
    rhs = wrench - jnp.concatenate([centripetal, gyro + jnp.cross(cw, centripetal)])
    acc = jnp.linalg.solve(mass_matrix(robot, R), rhs)
    return acc[:3], acc[3:]


def stiffness(robot: Robot, pose_p, R, l_ref, eq: RigidEquilibrium, law: TensionLaw) -> Float[Array, "6 6"]:
    """`K = -d(wrench)/d(dp, dphi)` at fixed inputs, the platform at rest (no damping), symmetrised."""
    law_s = eqx.tree_at(lambda r: r.damping, robot, jnp.zeros_like(robot.damping))

    def wrench(x):
        p, Rx = pose_p + x[:3], exp_rotation(x[3:]) @ R
        zero = jnp.zeros(3)
        b, u, _, _, T = _cables(law_s, p, Rx, zero, zero, l_ref, jnp.zeros_like(l_ref), eq, law)
        return _wrench(robot, p, Rx, b, u, T)

    K = -jax.jacfwd(wrench)(jnp.zeros(6))
    return 0.5 * (K + K.T)


def rigid_modes(robot: Robot, p, R, l_ref, eq: RigidEquilibrium, law: TensionLaw) -> Modes:
    """Natural frequencies and mass-normalised mode shapes of the rigid body (`K phi = w^2 M phi`, 6 x 6).

    Parameters:

    - `robot`: the rigid-body `Robot` (mass, `cog`, `inertia`, exits, attachments, `E A`).
    - `p`, `R`: the platform origin (3,), m, and its rotation (3, 3).
    - `l_ref`: the commanded (unstrained) lengths (m,), m, held fixed.
    - `eq`: the `RigidEquilibrium` the tension law is referred to (its `T0`, `l0`).
    - `law`: the `TensionLaw` (its elastic part: damping is not a stiffness).

    Returns:

    - `Modes`: `frequency_hz` (6,), Hz, ascending (a negative eigenvalue clipped to 0); `shapes` (6, 6),
      columns `phi` in `(dp, dphi)` with `phi^T M phi = I`; `stiffness` `K` (6, 6), N/m, N, N m."""
    return generalized_modes(mass_matrix(robot, R), stiffness(robot, p, R, l_ref, eq, law))


class RigidSimulation(eqx.Module):
    """Outputs at the requested times `ts` (leading axis: time) of `ode.simulate` for a rigid body."""

    ts: Float[Array, " n"]
    p: Float[Array, "n 3"]  # platform origin
    rotation: Float[Array, "n 3 3"]
    v: Float[Array, "n 3"]
    omega: Float[Array, "n 3"]  # angular velocity, base frame
    p_d: Float[Array, "n 3"]
    rotation_d: Float[Array, "n 3 3"]
    error: Float[Array, "n 3"]  # p - p_d
    orientation_error: Float[Array, " n"]  # angle of R_d^T R, rad
    tension: Float[Array, "n m"]
    elongation: Float[Array, "n m"]
    strain: Float[Array, "n m"]
    length: Float[Array, "n m"]
    slack: Bool[Array, "n m"]
    frequency_hz: Float[Array, "n 6"] | None
    mode_shapes: Float[Array, "n 6 6"] | None
    T0: Float[Array, " m"]
    l0: Float[Array, " m"]
    equilibrium_feasible: Bool[Array, ""]
    num_steps: Int[Array, ""]
    num_accepted: Int[Array, ""]
    num_rejected: Int[Array, ""]
    status: Int[Array, ""]

    @property
    def ok(self):
        from ..core.status import Status

        finite = jnp.all(jnp.isfinite(self.p))
        return (self.status == Status.CONVERGED) & self.equilibrium_feasible & finite


def simulate_rigid_body(robot: Robot, traj: Trajectory, law: TensionLaw, ts, *, rtol, atol, max_steps, dp0,
                        v0, t1, modal, solver, integrate) -> RigidSimulation:
    """`ode.simulate`'s model for a rigid-body platform (its arguments; `integrate` is
    `ode.integrate_motion`). `dp0`: `(dp, dphi)` (6,), a displacement and a small rotation (base frame)
    of the start pose; `v0`: `(v, omega)` (6,)."""
    from ..model.pose import angle_between

    ts = jnp.asarray(ts, dtype=float)
    start = jnp.asarray(traj.start(robot), dtype=float)
    if start.shape != (6,):
        raise ValueError(f"trajectory: a rigid-body platform needs poses (x, y, z, roll, pitch, yaw), got a "
                         f"start of shape {start.shape} (ConstantOrientation, or a 6-column path)")
    eq = rigid_equilibrium(robot, start)
    p_s, R_s = split_pose(start)
    d0 = jnp.zeros(6) if dp0 is None else jnp.asarray(dp0, dtype=float)
    w0 = jnp.zeros(6) if v0 is None else jnp.asarray(v0, dtype=float)
    x0 = jnp.concatenate([p_s + d0[:3], rotation_quaternion(exp_rotation(d0[3:]) @ R_s)])

    def make_rhs(log_mode):
        def rhs(t, y, args):
            x, w = y
            p, q, v, om = x[:3], x[3:], w[:3], w[3:]
            R = quaternion_matrix(q)
            l_ref, l_ref_dot = traj.lengths_and_rates(robot, t)
            b, u, _, _, T = _cables(robot, p, R, v, om, l_ref, l_ref_dot, eq, law)
            a, alpha = accelerations(robot, p, R, v, om, T, b, u)
            q_dot = _quaternion_rate(q / jnp.linalg.norm(q), om)
            return jnp.concatenate([v, q_dot]), jnp.concatenate([a, alpha])

        return rhs

    t1 = ts[-1] if t1 is None else t1
    (x, w), stats = integrate(make_rhs, (x0, w0), traj, ts, rtol, atol, max_steps, t1, optx.rms_norm, solver)

    def at(t, x_t, w_t):
        p, R = x_t[:3], quaternion_matrix(x_t[3:])
        v, om = w_t[:3], w_t[3:]
        l_ref, l_ref_dot = traj.lengths_and_rates(robot, t)
        _, _, l, s, T = _cables(robot, p, R, v, om, l_ref, l_ref_dot, eq, law)
        p_d, R_d = split_pose(traj.desired(robot, t))
        modes = rigid_modes(robot, p, R, l_ref, eq, law) if modal else None
        return (p, R, p_d, R_d, angle_between(R_d, R), T, s.elongation, l, law.bilateral(s) <= 0.0, modes)

    p, R, p_d, R_d, dth, T, r, l, slack, modes = jax.vmap(at)(ts, x, w)
    return RigidSimulation(
        ts=ts, p=p, rotation=R, v=w[:, :3], omega=w[:, 3:], p_d=p_d, rotation_d=R_d, error=p - p_d,
        orientation_error=dth, tension=T, elongation=r, strain=r / l, length=l, slack=slack,
        frequency_hz=None if modes is None else modes.frequency_hz,
        mode_shapes=None if modes is None else modes.shapes, T0=eq.T0, l0=eq.l0,
        equilibrium_feasible=eq.feasible, num_steps=stats[0], num_accepted=stats[1], num_rejected=stats[2],
        status=stats[3])
