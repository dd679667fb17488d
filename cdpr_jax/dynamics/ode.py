"""Point-mass end-effector dynamics driven by winch inputs (dynamics paper, Eq. 4-6).

`m p'' = sum_i T_i u_i + m g` with `u_i` the unit vector from the platform to exit `b_i`, the tension
`T_i` given by a tension law (`cable.tension`) of the geometric length `l_i = |p - b_i|` and of the
commanded length `l_ref,i(t)` of the trajectory. The simulation starts at the static equilibrium at
`p_d(0)`: the tensions `T_i0` come from the tension distribution (exact inverse for three cables, minimum
norm in the tension window for more) and `l_i0 = |p_d(0) - b_i|`, so that `r_i(0) = 0`.

A rigid-body platform (`robot.rigid_body`) runs the Newton-Euler model of `rigid_body` instead, through
the same entry points.

`simulate` is a pure function of the robot pytree: `jax.vmap` it over a batch of robots (moduli, masses,
anything) and the whole batch is one compiled call (`simulate_batch`).

Solvers are objects: `DOPRI5` (diffrax's Dopri5, `simulate`'s default, differentiable in reverse mode),
`TSIT5`, and `FAST` (Tsit5 in the fused loop of `explicit_rk`, forward mode only; `simulate_batch`'s
default). For throughput (issue 12) `simulate_batch` lays the batch on the last axis (`PointMass`: a
`(3, b)` state and `(m, b)` cable arrays, which XLA vectorises; a rigid body's `rigid_body.RigidBody`:
`(7, b)` and `(6, b)`), its fused loop evaluates the Hencky strain by a series while every cable is in the
series' range (`cable.tension.log_ratio`), and it integrates one group of samples per device
(`shard_map`) where there are several. Both platforms share its control flow (`_Body`: the start, the
batch-last vector field, the series' range, the outputs).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optimistix as optx
from jaxtyping import Array, Bool, Float, Int

from ..cable.tension import CableState, TensionLaw, log_series_valid
from ..core.explicit_rk import FusedRK, fused_rk
from ..core.status import Status
from ..engine.io import digest
from ..engine.programs import program
from ..engine.rows import batch_mesh, pad_rows
from ..model.kinematics import cable_lengths, cable_vectors, wrench_matrix
from ..model.robot import Robot, check_positive, concrete, inertia_problem, traced
from ..model.trajectory import Trajectory
from ..statics.tension_distribution import distribute_tensions, robot_distribution
from .modal import axial_stiffness, natural_modes


class Equilibrium(eqx.Module):
    """Static equilibrium of the rigid robot at a pose: tensions `T0`, lengths `l0`."""

    p: Float[Array, "3"]
    T0: Float[Array, " m"]
    l0: Float[Array, " m"]
    feasible: Bool[Array, ""]


def balancing_tensions(
    robot: Robot, p: Float[Array, "3"], a: Float[Array, "3"] | None = None
) -> tuple[Float[Array, " m"], Bool[Array, ""]]:
    """Tensions of straight rigid cables at `p` that give the platform the acceleration `a` (default 0,
    statics): `W T = m (a - g)` (dyn. Eq. 5 solved for the tensions), and whether they lie in the window.

    Three cables: the unique solution (the physics, whatever the window says); more cables: the
    robot's distribution in the window (`Robot.distribution`, default the minimum norm), `feasible=False`
    where there are none."""
    W = wrench_matrix(robot, p)
    f = robot.mass * ((jnp.zeros(3) if a is None else a) - robot.gravity)
    if robot.n_cables == 3:
        T = jnp.linalg.solve(W, f)
        return T, jnp.all((T >= robot.tension_min) & (T <= robot.tension_max))
    td = distribute_tensions(W, f, robot.tension_min, robot.tension_max, robot_distribution(robot))
    return td.tau, td.feasible


def static_equilibrium(robot: Robot, p: Float[Array, "3"]) -> Equilibrium:
    """Tensions balancing the weight at `p` with straight rigid cables (`W T = -m g`,
    `balancing_tensions` with no acceleration): the state a simulation starts from.

    Parameters:

    - `robot`: the `Robot` (point mass, cable exits `b_i`, tension window).
    - `p`: the platform position (3,), m.

    Returns:

    - `Equilibrium`: `p`; the tensions `T0` (m,), N (three cables: the unique solution; more: the
      minimum-norm distribution in the window); the lengths `l0 = |p - b_i|` (m,), m; `feasible` (the
      tensions lie in the window; for more than three cables False where there are none, then `T0` is
      no solution)."""
    T0, ok = balancing_tensions(robot, p)
    return Equilibrium(p=p, T0=T0, l0=cable_lengths(robot, p), feasible=ok)


class PathCheck(eqx.Module):
    """The desired trajectory checked pose by pose before integrating (`check_path`; leading axis: time).

    `defined`: `p_d` and the commanded lengths are finite and positive; `residual`: how well `p_d`
    reproduces the commanded lengths (relative, as `SimulationResult.desired_residual`); `inside`: `p_d`
    in the frame box (1e-9 m tolerance); `T_static`, `in_window`: the rigid static tensions at `p_d`
    (`static_equilibrium`) and whether they lie in the tension window."""

    ts: Float[Array, " n"]
    p_d: Float[Array, "n 3"]
    lengths: Float[Array, "n m"]
    defined: Bool[Array, " n"]
    residual: Float[Array, " n"]
    inside: Bool[Array, " n"]
    T_static: Float[Array, "n m"]
    in_window: Bool[Array, " n"]

    @property
    def reachable(self) -> Bool[Array, " n"]:
        return self.defined & (self.residual <= 1e-9)


def check_path(robot: Robot, traj: Trajectory, ts: Float[Array, " n"]) -> PathCheck:
    """Every pose `p_d(t)` of the trajectory at the times `ts`: reachable by the rigid inverse model,
    inside the frame, with static tensions in the tension window (a pure, jittable function; on concrete
    inputs one compiled program of the catalogue, `check_path`, keyed by the trajectory's values)."""
    if traced((robot, traj, ts)):
        return _check_path(robot, traj, ts)
    run = catalogue_program("check_path", lambda rob, ts: _check_path(rob, traj, ts), traj)
    return run(robot.for_programs(), jnp.asarray(ts, dtype=float))


def _check_path(robot: Robot, traj: Trajectory, ts: Float[Array, " n"]) -> PathCheck:
    """`check_path`'s model."""

    def at(t):
        p = traj.desired(robot, t)
        l_ref = traj.lengths(robot, t)
        defined = jnp.all(jnp.isfinite(p)) & jnp.all(jnp.isfinite(l_ref)) & jnp.all(l_ref > 0)
        residual = traj.input_residual(robot, t)
        inside = robot.contains(p)
        eq = static_equilibrium(robot, p)
        return p, l_ref, defined, residual, inside, eq.T0, eq.feasible

    out = jax.vmap(at)(jnp.asarray(ts, dtype=float))
    return PathCheck(jnp.asarray(ts, dtype=float), *out)


class PointMass(eqx.Module):
    """What the right-hand side of dyn. Eq. 5 needs of a robot and of its initial equilibrium.

    Every array may carry trailing batch axes `B` (shape `(..., *B)`, size 1 where a field is shared by
    the batch): `simulate_batch` lays its samples on the LAST axis, so that the cable arrays of its
    right-hand side are `(m, n)` and the state `(3, n)`, contiguous along the batch, which XLA vectorises
    (a vmapped right-hand side on an `(n, 3)` state works on rows of three)."""

    exits: Float[Array, "m 3 ..."]
    EA: Float[Array, "m ..."]
    cA: Float[Array, "m ..."]
    mass: Float[Array, " ..."]
    g: Float[Array, " ..."]
    T0: Float[Array, "m ..."]
    l0: Float[Array, "m ..."]


def point_mass(robot: Robot, eq: Equilibrium) -> PointMass:
    """The `PointMass` of one robot (or of a robot whose fields carry trailing batch axes)."""
    return PointMass(exits=robot.exits, EA=robot.EA, cA=robot.damping * robot.area, mass=robot.mass,
                     g=robot.g, T0=eq.T0, l0=eq.l0)


def _components(pm: PointMass, p):
    """`b_i - p` by axis, each `(m, *B)` (`kinematics.cable_components` with trailing batch axes)."""
    return tuple(pm.exits[:, k] - p[k] for k in range(3))


def point_cable_state(pm: PointMass, l_ref, l_ref_dot, p, v, *, log_mode: str = "auto") -> CableState:
    """The `CableState` at the platform position `p` and velocity `v` (`(3, *B)`) under the commanded
    lengths `l_ref` and their rates (`(m, *B)`)."""
    dx, dy, dz = _components(pm, p)
    l = jnp.sqrt(dx * dx + dy * dy + dz * dz)
    l_dot = -(dx * v[0] + dy * v[1] + dz * v[2]) / l
    return CableState(l=l, l_dot=l_dot, l_ref=l_ref, l_ref_dot=l_ref_dot, l0=pm.l0, T0=pm.T0, EA=pm.EA,
                      cA=pm.cA, log_mode=log_mode)


def point_acceleration(pm: PointMass, law: TensionLaw, l_ref, l_ref_dot, p, v, *,
                       log_mode: str = "auto") -> Float[Array, "3 ..."]:
    """Right-hand side of dyn. Eq. 5 divided by `m`, `sum_i T_i u_i / m + g` (gravity along -z), for
    arrays with trailing batch axes (`PointMass`); the tension law must be elementwise (every law of
    `cable.tension` is). `log_mode`: how a logarithmic law's strain is computed (`tension.log_ratio`)."""
    s = point_cable_state(pm, l_ref, l_ref_dot, p, v, log_mode=log_mode)
    f = law(s) / s.l
    ax, ay, az = (jnp.sum(f * d, axis=0) / pm.mass for d in _components(pm, p))
    return jnp.stack([ax + 0.0, ay + 0.0, az - pm.g])


def series_holds(pm: PointMass, l_ref, p) -> Bool[Array, ""]:
    """Whether `point_acceleration(..., log_mode="series")` is exact at `p`: every cable's strain within
    the Hencky series' range (`cable.tension.log_series_valid`)."""
    dx, dy, dz = _components(pm, p)
    return log_series_valid(jnp.sqrt(dx * dx + dy * dy + dz * dz), l_ref)


def cable_state(robot: Robot, traj: Trajectory, eq: Equilibrium, t, p, v) -> CableState:
    l_ref, l_ref_dot = traj.lengths_and_rates(robot, t)
    return point_cable_state(point_mass(robot, eq), l_ref, l_ref_dot, p, v)


def acceleration(robot: Robot, traj: Trajectory, law: TensionLaw, eq: Equilibrium, t, p, v):
    """Right-hand side of dyn. Eq. 5 divided by `m`: `sum_i T_i u_i / m + g` (`point_acceleration`)."""
    l_ref, l_ref_dot = traj.lengths_and_rates(robot, t)
    return point_acceleration(point_mass(robot, eq), law, l_ref, l_ref_dot, p, v)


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
    frequency_hz: Float[Array, "n 3"] | None  # natural frequencies along the motion (modal.py), ascending
    mode_shapes: Float[Array, "n 3 3"] | None  # columns: mass-normalised mode shapes; None if modal=False
    desired_residual: Float[Array, " n"]  # max_i |l_i(p_d) - l_ref,i| / l_ref,i: p_d reaches the inputs?
    T0: Float[Array, " m"]
    l0: Float[Array, " m"]
    equilibrium_feasible: Bool[Array, ""]
    num_steps: Int[Array, ""]
    num_accepted: Int[Array, ""]
    num_rejected: Int[Array, ""]
    status: Int[Array, ""]  # Status.CONVERGED: diffrax succeeded; Status.NOT_CONVERGED: it failed

    @property
    def reachable(self) -> Bool[Array, ""]:
        """The desired pose reproduces the commanded lengths at every output time (to 1e-9 relative)."""
        return _reachable(self.desired_residual)

    @property
    def ok(self) -> Bool[Array, ""]:
        """Solver succeeded, the initial equilibrium is in the tension window, the inputs are reachable,
        and every output is finite."""
        return _ok(self.status, self.equilibrium_feasible, self.desired_residual, self.p)


@jax.jit  # one program per shape for a concrete result, not one per operation
def _reachable(desired_residual):
    return jnp.all(desired_residual <= 1e-9, axis=-1)


@jax.jit
def _ok(status, feasible, desired_residual, p):
    finite = jnp.all(jnp.isfinite(p), axis=(-2, -1))
    return (status == Status.CONVERGED) & feasible & _reachable(desired_residual) & finite


DOPRI5 = diffrax.Dopri5()
"""Dormand-Prince 5(4) in diffrax, MATLAB ode45's method and the paper's (`simulate`'s default)."""
TSIT5 = diffrax.Tsit5()
"""Tsitouras 5(4) in diffrax: the same order and stage count as Dopri5, smaller error constants."""
FAST = FusedRK(TSIT5)
"""Tsit5 stepped by the fused loop of `explicit_rk` (`simulate_batch`'s default; forward mode only)."""
DEFAULT_SOLVER = DOPRI5

Solver = diffrax.AbstractAdaptiveSolver | FusedRK


def integrate_motion(make_rhs, y0, traj: Trajectory, ts, rtol, atol, max_steps, t1, norm, solver: Solver,
                     holds=None):
    """Integrate `(p, v)' = rhs(t, (p, v))`, `rhs = make_rhs(log_mode)`; returns the states at `ts` and
    `(num_steps, num_accepted, num_rejected, status)`. `holds(t, (p, v))`: where `make_rhs("series")` is
    exact (a logarithmic law), used by `FusedRK` as its cheaper right-hand side; None for other laws."""
    if isinstance(solver, FusedRK):
        d = y0[0].shape[0]

        def flat(log_mode):
            rhs = make_rhs(log_mode)
            return lambda t, y: jnp.concatenate(rhs(t, (y[:d], y[d:]), None))

        fast = None if holds is None else (flat("series"), lambda t, y: holds(t, (y[:d], y[d:])))
        f = flat("auto" if holds is None else "mixed")
        sol = fused_rk(f, jnp.concatenate(y0), ts, t1, solver=solver, rtol=rtol, atol=atol,
                       max_steps=max_steps, norm=norm, jump_ts=traj.jump_times, fast=fast)
        status = jnp.where(sol.success, Status.CONVERGED, Status.NOT_CONVERGED).astype(int)
        return (sol.ys[:, :d], sol.ys[:, d:]), (sol.num_steps, sol.num_accepted, sol.num_rejected, status)
    if not isinstance(solver, diffrax.AbstractAdaptiveSolver):
        raise ValueError(f"solver: expected a diffrax adaptive solver or a FusedRK, got {solver!r}")
    controller = diffrax.PIDController(rtol=rtol, atol=atol, norm=norm)
    jumps = traj.jump_times
    if jumps:
        controller = diffrax.ClipStepSizeController(controller, jump_ts=jnp.asarray(jumps, dtype=float))
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(make_rhs("auto")),
        solver,
        0.0,
        t1,
        None,
        y0,
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=controller,
        max_steps=max_steps,
        throw=False,
    )
    status = jnp.where(diffrax.is_successful(sol.result), Status.CONVERGED, Status.NOT_CONVERGED).astype(int)
    st = sol.stats
    return sol.ys, (st["num_steps"], st["num_accepted_steps"], st["num_rejected_steps"], status)


def _initial_state(robot, traj, dp0, v0):
    p_start = traj.start(robot)
    eq = static_equilibrium(robot, p_start)
    p0 = p_start + (jnp.zeros(3) if dp0 is None else jnp.asarray(dp0, dtype=float))
    return eq, (p0, jnp.zeros(3) if v0 is None else jnp.asarray(v0, dtype=float))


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
    modal: bool = True,
    solver: Solver = DEFAULT_SOLVER,
) -> SimulationResult:
    """Integrate the point-mass dynamics from the static equilibrium at `p_d(0)` with `solver` (an
    explicit adaptive diffrax solver, default `DOPRI5`, ode45's method; or `FAST`, the fused Tsit5 loop,
    which has no reverse-mode gradients), adaptive steps with the given tolerances. The integrator
    steps exactly onto the trajectory's non-smooth times (`traj.jump_times`). On concrete inputs it runs
    as one compiled program of the catalogue (`simulate`, keyed by the trajectory's, law's and settings'
    values: not one compile per operation, and a later process loads it untraced); traced (under `jit`,
    `grad`, `vmap`) it is traced into the caller's program. A rigid-body platform (`robot.rigid_body`)
    runs the Newton-Euler model of `dynamics.rigid_body` on the same integrator, its trajectory giving
    poses `(x, y, z, roll, pitch, yaw)` (`ConstantOrientation`, a `UserTrajectory` of 6 numbers, a
    6-column `SampledPath`).

    Parameters:

    - `robot`: the `Robot` (point mass or rigid body, cable exits, `EA`, damping).
    - `traj`: the `Trajectory` (desired path `p_d(t)` and commanded lengths `l_ref(t)`, e.g. `Helix`,
      `Trapezoid`, `Compensated`).
    - `law`: the `TensionLaw` (`make_law`).
    - `ts`: the output times (n,), s.
    - `rtol`, `atol`: the step-size controller's tolerances (default 1e-8, 1e-10).
    - `max_steps`: the most integration steps (default 200 000; past it, `NOT_CONVERGED`).
    - `dp0`, `v0`: perturbations of the initial position (3,), m, and velocity (3,), m/s (free
      oscillations); default None, none. A rigid body: `(dp, dphi)` (6,), a small rotation (rad, base
      frame) after the displacement, and `(v, omega)` (6,).
    - `t1`: the end of the integration (s); default `ts[-1]`.
    - `modal`: compute the natural frequencies and mode shapes at the output times (default True;
      False skips a 3x3 eigenproblem per output time, about a third of a batched call).
    - `solver`: `DOPRI5` (default), another explicit adaptive diffrax solver, or `FAST`.

    Returns:

    - `SimulationResult`: at the times `ts` (leading axis `n`): the position `p`, velocity `v`, desired
      position `p_d` and tracking `error` (n, 3; m, m/s); per cable (n, m) the `tension` (N), `elongation`
      `r = l - l_ref` (m), `strain`, geometric `length` (m) and `slack`; `frequency_hz` (n, 3) and
      `mode_shapes` (n, 3, 3), None with `modal=False`; `desired_residual`; the initial equilibrium's
      `T0`, `l0`, `equilibrium_feasible`; the step counts; `status` (`Status.CONVERGED`: diffrax
      succeeded, `Status.NOT_CONVERGED`: it failed, e.g. `max_steps` exhausted). `ok` combines the
      status, the equilibrium's feasibility, `reachable` and finite outputs. A rigid body:
      `rigid_body.RigidSimulation` (its `rotation`, `omega`, `orientation_error` besides, 6 frequencies).
    """
    settings = dict(rtol=rtol, atol=atol, max_steps=max_steps, dp0=dp0, v0=v0, t1=t1, modal=modal,
                    solver=solver)
    if traced((robot, traj, law, ts, dp0, v0, t1)):
        return _simulate(robot, traj, law, ts, **settings)
    run = catalogue_program("simulate", lambda rob, ts: _simulate(rob, traj, law, ts, **settings), traj, law,
                            settings)
    return run(robot.for_programs(rigid_body=True), jnp.asarray(ts, dtype=float))


def _simulate(robot, traj, law, ts, *, rtol, atol, max_steps, dp0, v0, t1, modal, solver) -> SimulationResult:
    """`simulate`'s model (its arguments, traced or not)."""
    if robot.rigid_body:
        from .rigid_body import simulate_rigid_body

        return simulate_rigid_body(robot, traj, law, ts, rtol=rtol, atol=atol, max_steps=max_steps, dp0=dp0,
                                   v0=v0, t1=t1, modal=modal, solver=solver, integrate=integrate_motion)
    ts = jnp.asarray(ts, dtype=float)
    eq, y0 = _initial_state(robot, traj, dp0, v0)

    pm = point_mass(robot, eq)

    def make_rhs(log_mode):
        def rhs(t, y, args):
            p, v = y
            l_ref, l_ref_dot = traj.lengths_and_rates(robot, t)
            return v, point_acceleration(pm, law, l_ref, l_ref_dot, p, v, log_mode=log_mode)

        return rhs

    def holds(t, y):
        return series_holds(pm, traj.lengths(robot, t), y[0])

    t1 = ts[-1] if t1 is None else t1
    (p, v), stats = integrate_motion(make_rhs, y0, traj, ts, rtol, atol, max_steps, t1, optx.rms_norm,
                                     solver, holds if law.uses_log else None)
    return _outputs(robot, traj, law, eq, ts, p, v, stats, modal)


def _outputs(robot, traj, law, eq, ts, p, v, stats, modal=True) -> SimulationResult:
    def at(t, p_t, v_t):
        s = cable_state(robot, traj, eq, t, p_t, v_t)
        T = law(s)
        u = cable_vectors(robot, p_t) / s.l[:, None]
        slack = law.bilateral(s) <= 0.0
        modes = None
        if modal:  # a slack cable of a unilateral law has no axial stiffness
            k = jnp.where(slack & law.unilateral, 0.0, axial_stiffness(law, s))
            modes = natural_modes(robot.mass, u, T, s.l, k)
        p_d = traj.desired(robot, t)
        # how well p_d reproduces the commanded inputs (0 for Cartesian trajectories; the forward
        # kinematics residual for cable-space inputs such as the trapezoid; compensated inputs say theirs)
        reach = traj.input_residual(robot, t)
        return p_d, T, s.elongation, s.elongation / s.l, s.l, slack, modes, reach

    p_d, T, r, eps, l, slack, modes, reach = jax.vmap(at)(ts, p, v)
    return SimulationResult(
        ts=ts,
        p=p,
        v=v,
        p_d=p_d,
        error=p - p_d,
        tension=T,
        elongation=r,
        strain=eps,
        length=l,
        slack=slack,
        desired_residual=reach,
        frequency_hz=None if modes is None else modes.frequency_hz,
        mode_shapes=None if modes is None else modes.shapes,
        T0=eq.T0,
        l0=eq.l0,
        equilibrium_feasible=eq.feasible,
        num_steps=stats[0],
        num_accepted=stats[1],
        num_rejected=stats[2],
        status=stats[3],
    )


def with_params(robot: Robot, **values) -> Robot:
    """The robot with the named array fields replaced (each broadcast to the field's shape)."""
    for name, val in values.items():
        old = getattr(robot, name)
        val = jnp.broadcast_to(jnp.asarray(val, dtype=float), jnp.shape(old))
        robot = eqx.tree_at(lambda r, name=name: getattr(r, name), robot, val)
    return robot


def simulate_batch(
    robot: Robot,
    traj: Trajectory,
    law: TensionLaw,
    ts,
    params: dict[str, Array],
    *,
    rtol: float = 1e-8,
    atol: float = 1e-10,
    max_steps: int = 200_000,
    t1: float | None = None,
    modal: bool = True,
    solver: Solver = FAST,
    devices: int | None = None,
) -> SimulationResult:
    """`simulate` over a batch of robot parameters in one compiled call, for the point mass or a rigid-body
    platform.

    `params` maps field names of `Robot` to arrays with a leading batch axis, e.g. `{"E": E}` with `E`
    of shape `(b,)` (one modulus per sample) or `(b, m)` (one per cable), or `{"mass": masses}`.
    Every output gains the leading batch axis.

    The batch is integrated as one ODE on a state with the batch on the last axis: `(3, b)` positions and
    velocities (`PointMass`), or for a rigid body `(7, b)` origins and quaternions and `(6, b)` velocities
    and angular velocities (`rigid_body.RigidBody`: the Newton-Euler equations by component), with a step
    size shared by the batch and the error measured in the max norm over it, so every
    sample meets the tolerances (its steps are a refinement of the ones it would take alone), by default
    with `FAST` (Tsit5 in the fused loop of `explicit_rk`, forward mode only; `solver=DOPRI5` is
    diffrax's Dopri5, `simulate`'s default). This is several times faster on a CPU than vmapping
    `simulate` (which runs a masked, per-sample adaptive loop). The solver statistics are then those of
    the shared integration, and so is a failure: one sample that exhausts `max_steps` (e.g. an absurdly
    stiff modulus) fails its whole group (`Status.NOT_CONVERGED` for every sample of it); every sample
    pays for the stiffest one's steps. Use `jax.vmap(simulate)` for very heterogeneous batches.

    With several devices (`devices`, default every one of `jax.devices()`) the batch is padded to a
    multiple of their count and split into one group per device (`shard_map`), each integrated with its
    own shared step; the static equilibria and the outputs (with the modal `eigh`) stay outside the
    sharded region.

    A rigid body (`robot.rigid_body`) needs a trajectory of poses (`ConstantOrientation`, a 6-column
    path) and the platform's inertia; its samples start at the rigid equilibrium of the start pose, and
    its outputs are `simulate`'s (`rigid_body.RigidSimulation`: rotations, angular velocities, orientation
    errors, six natural frequencies of the 6 x 6 mass matrix).

    Parameters:

    - `robot`: the `Robot` the samples start from (point mass or rigid body).
    - `traj`: the `Trajectory`, common to every sample.
    - `law`: the `TensionLaw`.
    - `ts`: the output times (n,), s.
    - `params`: field names of `Robot` mapped to arrays with one common, non-empty leading batch axis `b`,
      e.g. `{"E": E}` with `E` of shape `(b,)` (one modulus per sample) or `(b, m)` (one per cable), or
      `{"mass": masses}`, `{"inertia": J}` (b, 3, 3) for a rigid body; `E`, `area`, `mass`, `g` must be
      positive, an inertia symmetric positive definite (else `ValueError`).
    - `rtol`, `atol`: the shared step's tolerances, in the max norm over the batch (default 1e-8, 1e-10).
    - `max_steps`: the most steps of a group (default 200 000).
    - `t1`: the end of the integration (s); default `ts[-1]`.
    - `modal`: compute natural frequencies and mode shapes (default True).
    - `solver`: `FAST` (default) or a diffrax solver such as `DOPRI5`.
    - `devices`: how many of `jax.devices()` to split the batch over (default all; outside 1..count,
      `ValueError`).

    Returns:

    - `SimulationResult` (a rigid body: `rigid_body.RigidSimulation`): as `simulate`'s, every field with
      the leading batch axis `b`; the step counts and `status` are those of the sample's group.
    """
    for name in ("E", "area", "mass", "g"):
        if name in params:
            check_positive(f"params[{name!r}]", params[name])
    J = concrete(params["inertia"]) if "inertia" in params else None
    if J is not None and J.shape[1:] != (3, 3):
        raise ValueError(f"params['inertia']: expected shape (b, 3, 3), got {J.shape}")
    for k, problem in enumerate([] if J is None else map(inertia_problem, J)):
        if problem:
            raise ValueError(f"params['inertia'][{k}]: {problem}")
    ts = jnp.asarray(ts, dtype=float)
    params = {k: jnp.asarray(v, dtype=float) for k, v in params.items()}
    _batch_size(params)
    try:
        mesh = batch_mesh(devices)
    except ValueError as e:
        raise ValueError(f"simulate_batch: {e}") from None
    settings = dict(rtol=rtol, atol=atol, max_steps=max_steps, t1=t1, modal=modal, solver=solver)
    if traced((robot, traj, law, ts, params, t1)) or mesh.devices.size > 1:
        return _simulate_batch(robot, traj, law, ts, params, mesh, **settings)
    # concrete inputs on one device: one compiled program (the catalogue's `simulate_batch`)
    run = catalogue_program("simulate_batch", lambda rob, ts, params: _simulate_batch(
        rob, traj, law, ts, params, mesh, **settings), traj, law, settings)
    return run(robot.for_programs(rigid_body=True), ts, params)


class _Body(NamedTuple):
    """How `simulate_batch` integrates one kind of platform with the batch on the last axis."""

    start: Callable  # (robot, traj) -> (equilibrium, (x0, w0)): one sample's start
    field: Callable  # (robot, equilibrium), fields with the batch on the last axis -> the vector field
    rates: Callable  # (field, law, l_ref, l_ref_dot, x, w, log_mode) -> (x', w')
    holds: Callable  # (field, l_ref, x) -> whether the Hencky series is exact at x
    outputs: Callable  # (robot, traj, law, eq, ts, x, w, stats, modal) -> one sample's result


def _point_rates(pm, law, l_ref, l_ref_dot, p, v, log_mode):
    return v, point_acceleration(pm, law, l_ref, l_ref_dot, p, v, log_mode=log_mode)


def _body(robot: Robot) -> _Body:
    """The point mass (`PointMass`, state `(3, b)` twice) or the rigid body (`rigid_body.RigidBody`, state
    `(7, b)` and `(6, b)`)."""
    if not robot.rigid_body:
        return _Body(lambda r, traj: _initial_state(r, traj, None, None), point_mass, _point_rates,
                     series_holds, _outputs)
    from . import rigid_body as rb

    def rates(f, law, l_ref, l_ref_dot, x, w, log_mode):
        return rb.rigid_rates(f, law, l_ref, l_ref_dot, x, w, log_mode=log_mode)

    return _Body(rb.rigid_start, rb.rigid_body, rates,
                 lambda f, l_ref, x: log_series_valid(rb.rigid_chords(f, x), l_ref), rb.rigid_outputs)


def _simulate_batch(robot, traj, law, ts, params, mesh, *, rtol, atol, max_steps, t1, modal, solver):
    """`simulate_batch`'s model (validated arguments, traced or not) on the devices of `mesh`."""
    body = _body(robot)
    n = _batch_size(params)
    n_dev = mesh.devices.size
    n_pad = -(-n // n_dev) * n_dev
    # the engine's padding, repeating the last sample: it changes no group's step (its twin is in the group)
    params = pad_rows(params, n_pad, repeat=-1)
    batch_axes = _batch_axes(robot, params)
    robots = jax.vmap(lambda vals: with_params(robot, **vals), out_axes=batch_axes)(params)
    eqs, (x0, w0) = jax.vmap(lambda r: body.start(r, traj), (batch_axes,))(robots)
    field = body.field(_batch_last(robots, batch_axes), jax.tree_util.tree_map(jnp.transpose, eqs))
    t1 = ts[-1] if t1 is None else t1

    def integrate(params, field, y0):
        robots = jax.vmap(lambda vals: with_params(robot, **vals), out_axes=batch_axes)(params)
        lengths = jax.vmap(traj.lengths_and_rates, (batch_axes, None), out_axes=-1)

        def make_rhs(log_mode):
            def rhs(t, y, args):
                x, w = y
                l_ref, l_ref_dot = lengths(robots, t)
                return body.rates(field, law, l_ref, l_ref_dot, x, w, log_mode)

            return rhs

        def holds(t, y):
            return body.holds(field, lengths(robots, t)[0], y[0])

        ys, stats = integrate_motion(make_rhs, y0, traj, ts, rtol, atol, max_steps, t1, optx.max_norm,
                                     solver, holds if law.uses_log else None)
        return ys, tuple(jnp.broadcast_to(x, y0[0].shape[-1:]) for x in stats)

    y0 = (x0.T, w0.T)
    if n_dev > 1:
        last = lambda x: jax.sharding.PartitionSpec(*([None] * (x.ndim - 1)), "batch")  # noqa: E731
        split = lambda x: last(x) if x.shape[-1] == n_pad else jax.sharding.PartitionSpec()  # noqa: E731
        specs = (
            {k: jax.sharding.PartitionSpec("batch") for k in params},
            jax.tree_util.tree_map(split, field),
            jax.tree_util.tree_map(last, y0),
        )
        ys_spec = jax.sharding.PartitionSpec(None, None, "batch")  # (ts, d, b)
        out_specs = ((ys_spec, ys_spec), (jax.sharding.PartitionSpec("batch"),) * 4)
        integrate = jax.shard_map(integrate, mesh=mesh, in_specs=specs, out_specs=out_specs, check_vma=False)
    (x, w), stats = integrate(params, field, y0)
    x, w = (jnp.moveaxis(y, -1, 0) for y in (x, w))  # (ts, d, b) -> (b, ts, d)
    out = jax.vmap(
        lambda r, eq, x_, w_, st: body.outputs(r, traj, law, eq, ts, x_, w_, st, modal),
        (batch_axes, 0, 0, 0, 0),
    )
    res = out(robots, eqs, x, w, stats)
    return jax.tree_util.tree_map(lambda x: x[:n], res) if n_pad > n else res


def _batch_size(params: dict) -> int:
    sizes = {int(jnp.shape(v)[0]) if jnp.ndim(v) else -1 for v in params.values()}
    if len(sizes) != 1 or -1 in sizes or 0 in sizes:
        raise ValueError(f"simulate_batch: params need one common, non-empty leading batch axis, got "
                         f"{ {k: jnp.shape(v) for k, v in params.items()} }")
    return sizes.pop()


def _batch_last(robots: Robot, batch_axes: Robot) -> Robot:
    """The batched robot with the batch moved to the last axis of its batched fields and a trailing axis
    of size 1 on the others (so that elementwise formulas such as `E * area` broadcast)."""

    def move(ax, x):
        if not isinstance(x, jax.Array | np.ndarray):
            return x
        return jnp.moveaxis(x, 0, -1) if ax == 0 else jnp.asarray(x)[..., None]

    return jax.tree_util.tree_map(move, batch_axes, robots, is_leaf=lambda x: x is None)


def _batch_axes(robot: Robot, params: dict) -> Robot:
    """vmap axes: 0 for the batched fields of `params`, None for the rest of the robot."""
    axes = jax.tree_util.tree_map(lambda _: None, robot)
    for name in params:
        axes = eqx.tree_at(lambda r, name=name: getattr(r, name), axes, 0, is_leaf=lambda x: x is None)
    return axes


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


# ----------------------------------------------------------------------------------------------------------
# the catalogue's dynamics programs (`engine.programs`): one per trajectory and law, by value


def catalogue_program(name: str, fn, *constants):
    """The catalogue's program `name` of `fn(robot, ts)` closing over `constants` (a trajectory, a law,
    tolerances): they are constants of the program (a trapezoid's switching times are Python floats), so
    the program is keyed by their values (`engine.io.digest`), and a later process loads it untraced. The
    result comes back as host numpy, as the batch engine's do (indexing it compiles nothing), unless the
    call is itself being traced (concrete arguments closed over by a caller's `jit`)."""
    run = program(name, lambda: jax.jit(fn), static=digest(constants))
    host = lambda x: x if isinstance(x, jax.core.Tracer) else np.asarray(x)  # noqa: E731
    return lambda *args: jax.tree_util.tree_map(host, run(*args))
