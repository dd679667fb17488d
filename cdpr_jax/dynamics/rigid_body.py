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

`ode.simulate` integrates one sample (`simulate_rigid_body`: its right-hand side solves the 6 x 6 mass
matrix); `ode.simulate_batch` integrates a batch as one ODE with the batch on the last axis
(`RigidBody`, `rigid_rates`: the same equations by component, solved about the centre of mass), from the
same start (`rigid_start`) to the same outputs (`rigid_outputs`).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array, Bool, Float, Int

from ..cable.tension import CableState, TensionLaw
from ..model.pose import angle_between, attachment_points, exp_rotation, log_rotation, split_pose
from ..model.robot import Robot
from ..model.trajectory import Trajectory
from ..statics.equilibrium import structure_matrix
from ..statics.tension_distribution import distribute_tensions, robot_distribution
from .modal import Modes, generalized_modes


class RigidEquilibrium(eqx.Module):
    """The rigid robot's static equilibrium at a pose: tensions `T0`, chord lengths `l0`."""

    pose: Float[Array, "6"]
    T0: Float[Array, " m"]
    l0: Float[Array, " m"]
    feasible: Bool[Array, ""]


def rigid_equilibrium(robot: Robot, pose: Float[Array, "6"]) -> RigidEquilibrium:
    """Tensions of straight rigid cables that hold the platform still at `pose` (`W T = f`, the robot's
    distribution in the window, `Robot.distribution`, `tension_distribution`) and the chords `l0`."""
    p, R = split_pose(pose)
    b = attachment_points(p, R, robot.attachments)
    d = robot.exits - b
    l = jnp.linalg.norm(d, axis=-1)
    W, f = structure_matrix(robot, d / l[:, None], p, b, R)
    td = distribute_tensions(W, f, robot.tension_min, robot.tension_max, robot_distribution(robot))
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
    """The 6 x 6 mass matrix about the platform origin in `(dp, dphi)` (`Robot.mass_matrix`)."""
    return robot.mass_matrix(R)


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

        finite = jnp.all(jnp.isfinite(self.p), axis=(-2, -1))  # per sample of a batch
        return (self.status == Status.CONVERGED) & self.equilibrium_feasible & finite


def rigid_start(robot: Robot, traj: Trajectory, dp0=None, v0=None) -> tuple[RigidEquilibrium, tuple]:
    """The static equilibrium at the trajectory's start pose and the initial state `((p, q), (v, omega))`
    ((7,), (6,)): `dp0` `(dp, dphi)` (6,), a displacement and a small rotation (base frame) of the start
    pose; `v0`: `(v, omega)` (6,); default None, none. `ValueError` for a start that is no pose or a
    platform without an inertia (shapes only: at trace time)."""
    if robot.inertia is None:
        raise ValueError("Robot.inertia: the dynamics of a rigid-body platform need its inertia "
                         "(platform.inertia_kgm2)")
    start = jnp.asarray(traj.start(robot), dtype=float)
    if start.shape != (6,):
        raise ValueError(f"trajectory: a rigid-body platform needs poses (x, y, z, roll, pitch, yaw), got a "
                         f"start of shape {start.shape} (ConstantOrientation, or a 6-column path)")
    eq = rigid_equilibrium(robot, start)
    p_s, R_s = split_pose(start)
    d0 = jnp.zeros(6) if dp0 is None else jnp.asarray(dp0, dtype=float)
    w0 = jnp.zeros(6) if v0 is None else jnp.asarray(v0, dtype=float)
    x0 = jnp.concatenate([p_s + d0[:3], rotation_quaternion(exp_rotation(d0[3:]) @ R_s)])
    return eq, (x0, w0)


def simulate_rigid_body(robot: Robot, traj: Trajectory, law: TensionLaw, ts, *, rtol, atol, max_steps, dp0,
                        v0, t1, modal, solver, integrate) -> RigidSimulation:
    """`ode.simulate`'s model for a rigid-body platform (its arguments; `integrate` is
    `ode.integrate_motion`). `dp0`: `(dp, dphi)` (6,), a displacement and a small rotation (base frame)
    of the start pose; `v0`: `(v, omega)` (6,). (Its right-hand side is one sample's, with the 6 x 6 mass
    matrix; `simulate_batch`'s is `RigidBody`'s, the batch on the last axis: two independent writings.)"""
    ts = jnp.asarray(ts, dtype=float)
    eq, y0 = rigid_start(robot, traj, dp0, v0)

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
    (x, w), stats = integrate(make_rhs, y0, traj, ts, rtol, atol, max_steps, t1, optx.rms_norm, solver)
    return rigid_outputs(robot, traj, law, eq, ts, x, w, stats, modal)


def rigid_outputs(robot: Robot, traj: Trajectory, law: TensionLaw, eq: RigidEquilibrium, ts, x, w, stats,
                  modal: bool = True) -> RigidSimulation:
    """The `RigidSimulation` of one sample from its states `x = (p, q)` (n, 7) and `w = (v, omega)`
    (n, 6) at the times `ts` and the solver's `(num_steps, num_accepted, num_rejected, status)`."""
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


# ------------------------------------------------------------------------- the batch on the last axis


class RigidBody(eqx.Module):
    """What the Newton-Euler right-hand side needs of a rigid-body robot and of its initial equilibrium,
    for `ode.simulate_batch`: as `ode.PointMass`, every array carries trailing batch axes `B` (size 1
    where a field is shared by the batch), so that the state is `(7, b)` and `(6, b)` and the cable
    arrays `(m, b)`, contiguous along the batch; the formulas are written by component (no per-sample
    3 x 3 or 6 x 6 algebra), which XLA vectorises along the batch."""

    exits: Float[Array, "m 3 ..."]
    attachments: Float[Array, "m 3 ..."]
    EA: Float[Array, "m ..."]
    cA: Float[Array, "m ..."]
    mass: Float[Array, " ..."]
    g: Float[Array, " ..."]
    cog: Float[Array, "3 ..."]
    inertia_inv: Float[Array, "3 3 ..."]  # about the centre of mass, platform axes
    inertia: Float[Array, "3 3 ..."]
    T0: Float[Array, "m ..."]
    l0: Float[Array, "m ..."]


def rigid_body(robot: Robot, eq: RigidEquilibrium) -> RigidBody:
    """The `RigidBody` of one robot (or of a robot whose fields carry trailing batch axes, `eq`'s too)."""
    if robot.inertia is None:
        raise ValueError("Robot.inertia: the dynamics of a rigid-body platform need its inertia "
                         "(platform.inertia_kgm2)")
    nb = jnp.ndim(robot.mass)  # the trailing batch axes
    c = jnp.asarray(robot.centre_of_mass)
    c = c.reshape(c.shape + (1,) * (1 + nb - c.ndim))
    J = jnp.asarray(robot.inertia)
    J_inv = jnp.moveaxis(jnp.linalg.inv(jnp.moveaxis(J, (0, 1), (-2, -1))), (-2, -1), (0, 1))
    return RigidBody(exits=robot.exits, attachments=robot.attachments, EA=robot.EA,
                     cA=robot.damping * robot.area, mass=robot.mass, g=robot.g, cog=c, inertia_inv=J_inv,
                     inertia=J, T0=eq.T0, l0=eq.l0)


def _cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _rotate(R, v):
    """`R v` by component (`R` nested rows of arrays, `v` three arrays)."""
    return tuple(R[j][0] * v[0] + R[j][1] * v[1] + R[j][2] * v[2] for j in range(3))


def _rotate_back(R, v):
    """`R^T v` by component."""
    return tuple(R[0][k] * v[0] + R[1][k] * v[1] + R[2][k] * v[2] for k in range(3))


def _rows(q):
    """The rotation of the unit quaternion `q` (4, *B) as nested rows of `(*B)` arrays."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    return ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
            (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
            (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))


def _unit(q):
    return q / jnp.sqrt(jnp.sum(q * q, axis=0))


def _levers(rb: RigidBody, p, qn):
    """The rotation's rows and, by component, `R B_i` and `A_i - b_i` (each `(m, *B)`) at `(p, qn)`, `qn`
    a unit quaternion."""
    R = _rows(qn)
    rB = _rotate(R, tuple(rb.attachments[:, k] for k in range(3)))
    return R, rB, tuple(rb.exits[:, j] - p[j] - rB[j] for j in range(3))


def rigid_chords(rb: RigidBody, x) -> Float[Array, "m ..."]:
    """The chord lengths `|A_i - b_i|` (m, *B) at the state `x = (p, q)` (7, *B)."""
    _, _, d = _levers(rb, x[:3], _unit(x[3:]))
    return jnp.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])


def rigid_rates(rb: RigidBody, law: TensionLaw, l_ref, l_ref_dot, x, w, *, log_mode: str = "auto"):
    """`(x', w')` of the state `x = (p, q)` (7, *B), `w = (v, omega)` (6, *B) under the commanded lengths
    `l_ref` and their rates (m, *B): the Newton-Euler equations of the module docstring, solved about the
    centre of mass (`a_c = F / m`, `I_w alpha = M_c - omega x I_w omega`, `I_w^-1 = R I^-1 R^T`) and
    carried to the platform origin, `a = a_c - alpha x c_w - omega x (omega x c_w)`: the same motion as
    the 6 x 6 mass matrix's solve of `simulate`. The tension law must be elementwise (every law of
    `cable.tension` is); `log_mode` as `ode.point_acceleration`'s."""
    p, qn, v, om = x[:3], _unit(x[3:]), w[:3], w[3:]
    R, rB, d = _levers(rb, p, qn)
    l = jnp.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    vb = tuple(v[j] + c for j, c in enumerate(_cross(om, rB)))  # the attachment points' velocities
    l_dot = -(d[0] * vb[0] + d[1] * vb[1] + d[2] * vb[2]) / l
    s = CableState(l=l, l_dot=l_dot, l_ref=l_ref, l_ref_dot=l_ref_dot, l0=rb.l0, T0=rb.T0, EA=rb.EA, cA=rb.cA,
                   log_mode=log_mode)
    f = law(s) / l
    pull = tuple(f * dj for dj in d)  # T_i u_i by component
    mg = rb.mass * rb.g
    cw = _rotate(R, tuple(rb.cog[k] for k in range(3)))
    F = tuple(jnp.sum(fj, axis=0) for fj in pull)
    F = (F[0], F[1], F[2] - mg)  # gravity at the centre of mass p + c_w
    M = tuple(jnp.sum(mj, axis=0) for mj in _cross(rB, pull))  # the cables' moment about p
    M = (M[0] - mg * cw[1], M[1] + mg * cw[0], M[2])
    Lb = _rotate(tuple(tuple(rb.inertia[j, k] for k in range(3)) for j in range(3)), _rotate_back(R, om))
    gyro = _cross(om, _rotate(R, Lb))  # omega x I_w omega
    tau = tuple(m_ - c - g_ for m_, c, g_ in zip(M, _cross(cw, F), gyro, strict=True))
    J_inv = tuple(tuple(rb.inertia_inv[j, k] for k in range(3)) for j in range(3))
    alpha = _rotate(R, _rotate(J_inv, _rotate_back(R, tau)))
    spin = _cross(om, _cross(om, cw))
    a = tuple(Fj / rb.mass - c - s_ for Fj, c, s_ in zip(F, _cross(alpha, cw), spin, strict=True))
    qv = (qn[1], qn[2], qn[3])
    q_dot = [-0.5 * (om[0] * qv[0] + om[1] * qv[1] + om[2] * qv[2])]
    q_dot += [0.5 * (qn[0] * om[j] + c) for j, c in enumerate(_cross(om, qv))]
    return jnp.stack([v[0], v[1], v[2], *q_dot]), jnp.stack([*a, *alpha])
