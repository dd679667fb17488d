"""Point-mass end-effector dynamics driven by winch inputs (dynamics paper, Eq. 4-6).

`m p'' = sum_i T_i u_i + m g` with `u_i` the unit vector from the platform to exit `b_i`, the tension
`T_i` given by a tension law (`cable.tension`) of the geometric length `l_i = |p - b_i|` and of the
commanded length `l_ref,i(t)` of the trajectory. The simulation starts at the static equilibrium at
`p_d(0)`: the tensions `T_i0` come from the tension distribution (exact inverse for three cables, minimum
norm in the tension window for more) and `l_i0 = |p_d(0) - b_i|`, so that `r_i(0) = 0`.

`simulate` is a pure function of the robot pytree: `jax.vmap` it over a batch of robots (moduli, masses,
anything) and the whole batch is one compiled call (`simulate_batch`).
"""

from __future__ import annotations

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from .cable.tension import CableState, TensionLaw
from .modal import axial_stiffness, natural_modes
from .kinematics import cable_lengths, cable_vectors, wrench_matrix
from .robot import Robot
from .tension_distribution import distribute_tensions
from .trajectory import Trajectory


class Equilibrium(eqx.Module):
    """Static equilibrium of the rigid robot at a pose: tensions `T0`, lengths `l0`."""

    p: Float[Array, "3"]
    T0: Float[Array, " m"]
    l0: Float[Array, " m"]
    feasible: Bool[Array, ""]


def static_equilibrium(robot: Robot, p: Float[Array, "3"]) -> Equilibrium:
    """Tensions balancing the weight at `p` with straight rigid cables (`W T = -m g`)."""
    td = distribute_tensions(wrench_matrix(robot, p), -robot.weight, robot.tension_min, robot.tension_max)
    return Equilibrium(p=p, T0=td.tau, l0=cable_lengths(robot, p), feasible=td.feasible)


def cable_state(robot: Robot, traj: Trajectory, eq: Equilibrium, t, p, v) -> CableState:
    d = cable_vectors(robot, p)
    l = jnp.linalg.norm(d, axis=-1)
    l_dot = -(d @ v) / l
    l_ref, l_ref_dot = traj.lengths_and_rates(robot, t)
    return CableState(
        l=l, l_dot=l_dot, l_ref=l_ref, l_ref_dot=l_ref_dot, l0=eq.l0, T0=eq.T0, EA=robot.EA,
        cA=robot.damping * robot.area,
    )


def acceleration(robot: Robot, traj: Trajectory, law: TensionLaw, eq: Equilibrium, t, p, v):
    """Right-hand side of dyn. Eq. 5 divided by `m`."""
    s = cable_state(robot, traj, eq, t, p, v)
    u = cable_vectors(robot, p) / s.l[:, None]
    T = law(s)
    return (T @ u) / robot.mass + robot.gravity


class SimulationResult(eqx.Module):
    """Outputs at the requested times `ts` (leading axis: time)."""

    ts: Float[Array, " n"]
    p: Float[Array, "n 3"]
    v: Float[Array, "n 3"]
    p_d: Float[Array, "n 3"]
    error: Float[Array, "n 3"]  # tracking error p - p_d
    tension: Float[Array, "n m"]
    elongation: Float[Array, "n m"]  # r = l - l_ref
    strain: Float[Array, "n m"]  # r / l, as the paper defines it
    length: Float[Array, "n m"]
    slack: Bool[Array, "n m"]  # bilateral tension <= 0: the cable would push
    frequency_hz: Float[Array, "n 3"]  # natural frequencies along the motion (modal.py)
    T0: Float[Array, " m"]
    l0: Float[Array, " m"]
    equilibrium_feasible: Bool[Array, ""]
    num_steps: Int[Array, ""]
    num_accepted: Int[Array, ""]
    num_rejected: Int[Array, ""]
    status: Int[Array, ""]  # 0: success (diffrax RESULTS), otherwise the solver failed

    @property
    def ok(self) -> Bool[Array, ""]:
        return (self.status == 0) & self.equilibrium_feasible


def simulate(
    robot: Robot,
    traj: Trajectory,
    law: TensionLaw,
    ts: Float[Array, " n"],
    *,
    rtol: float = 1e-8,
    atol: float = 1e-10,
    max_steps: int = 200_000,
    dp0: Float[Array, "3"] | None = None,
    v0: Float[Array, "3"] | None = None,
    t1: float | None = None,
) -> SimulationResult:
    """Integrate the point-mass dynamics from the static equilibrium at `p_d(0)` with Dopri5.

    `dp0`, `v0` perturb the initial state (free oscillations); `ts` are the output times, `t1` the end
    of the integration (default `ts[-1]`). The integrator steps exactly onto the trajectory's
    non-smooth times (`traj.jump_times`).
    """
    ts = jnp.asarray(ts, dtype=float)
    t0 = 0.0
    t1 = ts[-1] if t1 is None else t1
    p_start = traj.start(robot)
    eq = static_equilibrium(robot, p_start)
    y0 = (
        p_start + (jnp.zeros(3) if dp0 is None else jnp.asarray(dp0, dtype=float)),
        jnp.zeros(3) if v0 is None else jnp.asarray(v0, dtype=float),
    )

    def rhs(t, y, args):
        p, v = y
        return v, acceleration(robot, traj, law, eq, t, p, v)

    controller = diffrax.PIDController(rtol=rtol, atol=atol)
    jumps = traj.jump_times
    if jumps:
        controller = diffrax.ClipStepSizeController(controller, jump_ts=jnp.asarray(jumps, dtype=float))
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(rhs), diffrax.Dopri5(), t0, t1, None, y0, saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=controller, max_steps=max_steps, throw=False,
    )
    p, v = sol.ys
    return _outputs(robot, traj, law, eq, ts, p, v, sol)


def _outputs(robot, traj, law, eq, ts, p, v, sol) -> SimulationResult:
    def at(t, p_t, v_t):
        s = cable_state(robot, traj, eq, t, p_t, v_t)
        T = law(s)
        u = cable_vectors(robot, p_t) / s.l[:, None]
        f = natural_modes(robot.mass, u, T, s.l, axial_stiffness(law, s)).frequency_hz
        return traj.desired(robot, t), T, s.elongation, s.elongation / s.l, s.l, law.bilateral(s) <= 0.0, f

    p_d, T, r, eps, l, slack, freq = jax.vmap(at)(ts, p, v)
    stats = sol.stats
    return SimulationResult(
        ts=ts, p=p, v=v, p_d=p_d, error=p - p_d, tension=T, elongation=r, strain=eps, length=l, slack=slack,
        frequency_hz=freq,
        T0=eq.T0, l0=eq.l0, equilibrium_feasible=eq.feasible, num_steps=stats["num_steps"],
        num_accepted=stats["num_accepted_steps"], num_rejected=stats["num_rejected_steps"],
        status=jnp.asarray(sol.result._value, dtype=int),
    )


def simulate_batch(robots: Robot, traj: Trajectory, law: TensionLaw, ts, **kw) -> SimulationResult:
    """`simulate` vmapped over the leading axis of the batched leaves of `robots` (one compiled call)."""
    axes = jax.tree_util.tree_map(lambda x: 0 if eqx.is_array(x) and x.ndim > 0 else None, robots)
    return jax.vmap(lambda r: simulate(r, traj, law, ts, **kw), in_axes=(axes,))(robots)


def modulus_batch(robot: Robot, E: Float[Array, " b"] | Float[Array, "b m"]) -> Robot:
    """A robot pytree whose modulus leaf has a leading batch axis (scalar per sample or one per cable)."""
    E = jnp.asarray(E, dtype=float)
    E = jnp.broadcast_to(E[:, None], (E.shape[0], robot.n_cables)) if E.ndim == 1 else E
    return eqx.tree_at(lambda r: r.E, robot, E)


def mechanical_energy(robot: Robot, law: TensionLaw, eq: Equilibrium, p, v) -> Float[Array, ""]:
    """Kinetic + gravity + cable strain energy for a stationary trajectory (l_ref = l0).

    The strain energy `U_i = integral_{l0}^{l} T_i(s) ds` is integrated with Gauss-Legendre quadrature of
    the law itself, so it holds for any elastic law.
    """
    l = cable_lengths(robot, p)
    x, w = _leggauss16()
    s = 0.5 * (l[None, :] - eq.l0[None, :]) * x[:, None] + 0.5 * (l + eq.l0)[None, :]

    def T_at(si):
        zero = jnp.zeros_like(si)
        return law(CableState(si, zero, eq.l0, zero, eq.l0, eq.T0, robot.EA, zero))

    U = 0.5 * (l - eq.l0) * (w @ jax.vmap(T_at)(s))
    return 0.5 * robot.mass * v @ v - robot.mass * robot.gravity @ p + jnp.sum(U)


def _leggauss16():
    x, w = np.polynomial.legendre.leggauss(16)
    return jnp.asarray(x), jnp.asarray(w)
