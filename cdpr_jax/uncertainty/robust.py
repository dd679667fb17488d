"""Robust compensation (beyond the accuracy paper; issue 11, sec. 1): the cable lengths that minimise the
worst-case positioning error over a parameter box, not only the error at the nominal parameters. For a
rigid-body platform the error is the pose's, `sqrt(|p - p_d|^2 + rho^2 theta^2)` (`pose_vector`: `theta`
the angle of `R_d^T R`, `rho` the farthest attachment point from the origin, so that both are metres).

`compensation.compensate` puts the platform at `p_d` with the nominal moduli; over the box (acc. Eq. 23,
`E_nom +- 30 %`) the platform then spreads over a cloud of positions, and the farthest from `p_d` is the
worst case that remains. `robust_compensate` chooses all `m` total lengths `L` (for `m > 3` cables this
includes the free tension level) to minimise

    f(L) = max_v |p(L, theta_v) - p_d|

over the box's `2^k` vertices `theta_v` (the worst case of the near-linear map `theta -> p` is reached at
a vertex; `search.pose_accuracy(lengths=...)` checks it independently, interior included). This is a
Chebyshev-centre problem: the robust lengths move the nominal equilibrium off `p_d` on purpose, so that
the cloud is centred on `p_d`. The platform stays accessible: the direct model's end tensions with the
robot's own (nominal) parameters stay in the tension window (optionally also at every vertex, where the
window is relaxed to what the nominal compensation already has there).

Method: sequential linearised minimax with a proximal step control (Levenberg-Marquardt style):

1. at the iterate `L`, the direct model (`statics.direct_geometry`) at every vertex and at the nominal
   parameters, vmapped, warm-started from the previous iterate's equilibria (the first from the rigid
   start at `p_d`), with `dp_v/dL` and `dT_v/dL` by the implicit adjoint (`jax.jacfwd`);
2. the subproblem `min_d smoothmax_v |p_v + J_v d - p_d|^2 + mu |d|^2 + penalty(linearised window)`
   (log-sum-exp with shrinking temperatures, each stage `optimistix.BFGS` from the previous one: a small
   smooth convex problem in `m` unknowns);
3. the exact vertex maximum at `L + d`: the step is taken when it decreases and keeps the nominal
   tensions in the window (`mu` shrinks), else refused (`mu` grows); the loop ends when the linearised
   problem promises less than `rtol` relative.

Why this method: each exact evaluation costs `2^k + 1` direct solves with their Jacobians, and over the
millimetre steps involved the map `L -> p_v` is nearly affine, so the linearised minimax is almost the
true problem: 1-6 steps after the start (am15, `E_nom +- 30 %`: 1-2 at the Table 1 points, the optimum of
Nelder-Mead on the exact vertex maximum to 1 micrometre), where Adam on the smoothed exact objective needs
17-63 evaluations to come within 0.1 mm (docs/reproduction.md, "Robust compensation"). The max is not
differentiable where several vertices are active (at the optimum, up to `m + 1`); `envelope_gradient` is
the gradient of the active vertex where it is unique.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from ..core.solvers import Dogleg, Newton
from ..core.status import Status, failed
from ..model.pose import log_rotation, orientation_scale, split_pose
from ..model.robot import Robot
from ..statics.compensation import compensate
from ..statics.equilibrium import WarmStart, direct_geometry, inverse_geometry, rigid_start, warm_start
from . import box as unc


class RobustSettings(eqx.Module):
    """Settings of `robust_compensate` (static: hashable, one compile per value)."""

    iterations: int = eqx.field(static=True, default=16)  # exact evaluations (outer steps) at most
    rtol: float = eqx.field(static=True, default=1e-5)  # stop when the model promises less (relative)
    mu: float = eqx.field(static=True, default=1e-2)  # initial proximal weight (on |d / f|^2)
    temperatures: tuple[float, ...] = eqx.field(static=True, default=(1e-1, 1e-2, 1e-3, 1e-4))
    inner_steps: int = eqx.field(static=True, default=64)  # BFGS steps per temperature
    window_weight: float = eqx.field(static=True, default=1e2)  # penalty on (violation / margin)^2
    window_margin: float = eqx.field(static=True, default=1e-4)  # relative tightening of the window
    vertex_window: bool = eqx.field(static=True, default=False)  # at the vertices too (`_window`)
    active_rtol: float = eqx.field(static=True, default=1e-3)  # vertices within this of the max: active
    solver: Newton | Dogleg = eqx.field(static=True, default=Newton())  # the direct solves

    def __check_init__(self):
        if self.iterations < 1 or self.inner_steps < 1 or not self.temperatures:
            raise ValueError(f"robust settings: need iterations >= 1, inner_steps >= 1 and a temperature; "
                             f"got {self}")
        if not (self.rtol > 0 and self.mu > 0 and self.window_weight > 0 and self.active_rtol > 0
                and self.window_margin > 0 and all(t > 0 for t in self.temperatures)):
            raise ValueError(f"robust settings: tolerances, weights, margin and temperatures must be > 0; "
                             f"got {self}")


DEFAULT = RobustSettings()
NEWTON = Newton()


class VertexSolves(eqx.Module):
    """The direct model at the box's `2^k` vertices and, last, at the robot's own parameters (`n` rows)."""

    p: Float[Array, "n d"]  # the pose vector (`pose_vector`): the position, a rigid body's orientation too
    dp_dL: Float[Array, "n d m"]
    tension: Float[Array, "n e"]  # both ends of every useful segment: T_D (m) then T_P (m)
    dT_dL: Float[Array, "n e m"]
    warm: WarmStart  # each row's equilibrium (the next solve's start)
    status: Int[Array, " n"]

    @property
    def ok(self) -> Bool[Array, ""]:
        return ~jnp.any(failed(self.status))


class RobustCompensation(eqx.Module):
    """Result of `robust_compensate` at one pose (leading axis `n` in `batch.robust_compensate_batch`)."""

    p: Float[Array, " k"]  # p_d (a rigid body's pose)
    lengths: Float[Array, " m"]  # the robust L_T
    nominal_lengths: Float[Array, " m"]  # the nominal compensation's L_T (the start)
    value: Float[Array, ""]  # max over the vertices of |p - p_d| with the robust lengths (m; a rigid
    # body's combined sqrt(|p - p_d|^2 + rho^2 theta^2), `pose_vector`)
    value_nominal: Float[Array, ""]  # the same with the nominal compensation's lengths
    active: Bool[Array, " v"]  # vertices within `active_rtol` of the max at the robust lengths
    u_star: Float[Array, " k"]  # the maximising vertex (normalised coordinates)
    p_star: Float[Array, "3"]  # the platform there
    p_nominal: Float[Array, "3"]  # where the robust lengths put the platform with the robot's parameters
    theta_nominal: Float[Array, ""]  # its orientation error there, rad (0 for a point mass)
    tension: Float[Array, " m"]  # T_P there
    window_active: Bool[Array, ""]  # a nominal tension within 0.5 % of a window bound at the end
    vertex_window_ok: Bool[Array, ""]  # every vertex's end tensions inside the window (within 1 %)
    iterations: Int[Array, ""]  # exact evaluations after the start
    status: Int[Array, ""]  # a `cdpr_jax.core.status.Status` code (the nominal equilibrium's checks)

    @property
    def failures(self) -> Int[Array, ""]:
        """1 where a solve failed (the batch engine's retry criterion), else 0."""
        return failed(self.status).astype(jnp.int32)


def check_box(box: unc.Box) -> None:
    """Raise `ValueError` when the box has too many vertices for the exhaustive vertex maximum."""
    if box.size > unc.SCREEN_MAX_PARAMS:
        raise ValueError(f"robust compensation: the box has {box.size} parameters; the vertex maximum is "
                         f"exhaustive and takes at most {unc.SCREEN_MAX_PARAMS} (2^k direct solves)")


def vertex_parameters(robot: Robot, box: unc.Box) -> dict:
    """The box's leaves at its `2^k` vertices (`uncertainty.vertices` order) and, last, the robot's own."""
    V = jnp.asarray(unc.vertices(box.size))
    theta = jax.vmap(box.from_unit)(V)
    return {k: jnp.concatenate([theta[k], jnp.asarray(getattr(robot, k))[None]]) for k in box.names}


def pose_vector(robot: Robot, d, R_d, rho):
    """The direct model's pose as one vector in metres: the position `p`, and for a rigid body also
    `rho log(R_d^T R)` (`model.pose.orientation_scale`), so that its distance from `(p_d, 0)` is the
    combined error `sqrt(|p - p_d|^2 + rho^2 theta^2)` the robust compensation minimises."""
    return pose_coordinates(robot, d.p, d.rotation, R_d, rho)


def pose_coordinates(robot: Robot, p, R, R_d, rho):
    """`pose_vector` of the position `p` and orientation `R`: `p`, and for a rigid body also
    `rho log(R_d^T R)`."""
    if not robot.rigid_body:
        return p
    return jnp.concatenate([p, rho * log_rotation(R_d.T @ R)])


def vertex_solves(
    robot: Robot, box: unc.Box, lengths: Float[Array, " m"], warm, *, solver: Newton | Dogleg = NEWTON,
    R_d=None, rho=1.0,
) -> VertexSolves:
    """The direct model with `lengths` at every row of `vertex_parameters`, started from `warm` (one
    `InverseGeometry` / `WarmStart` for every row, or a `WarmStart` with a leading row axis), with the
    Jacobians of the pose vector (`pose_vector`, a rigid body's orientation about `R_d` weighted by
    `rho`) and end tensions in the lengths (implicit adjoint, forward mode)."""
    theta = vertex_parameters(robot, box)
    lengths = jnp.asarray(lengths, dtype=float)
    batched = isinstance(warm, WarmStart) and jnp.ndim(warm.p) == 2

    def one(th, w):
        rv = unc.apply(robot, th)

        def f(L):
            d = direct_geometry(rv, L, None, w, solver=solver)
            return (pose_vector(robot, d, R_d, rho), jnp.concatenate([d.tension, d.tension_platform])), d

        (J, G), d = jax.jacfwd(f, has_aux=True)(lengths)
        q = pose_vector(robot, d, R_d, rho)
        return q, J, jnp.concatenate([d.tension, d.tension_platform]), G, warm_start(d), d.status

    p, J, T, G, ws, st = jax.vmap(one, in_axes=(0, 0 if batched else None))(theta, warm)
    ok = ~failed(st)
    J = jnp.where(ok[:, None, None], J, 0.0)
    G = jnp.where(ok[:, None, None], G, 0.0)
    return VertexSolves(p, J, T, G, jax.lax.stop_gradient(ws), st)


@jax.jit  # one compiled program for a concrete call, not one per operation
def envelope_gradient(
    p: Float[Array, "v 3"], dp_dL: Float[Array, "v 3 m"], p_d: Float[Array, "3"]
) -> tuple[Float[Array, ""], Float[Array, " m"], Int[Array, ""]]:
    """`(max_v |p_v - p_d|, its gradient in the lengths, argmax)`: the envelope (Danskin) gradient, the
    active vertex's `(p_v - p_d)^T J_v / |p_v - p_d|`, exact where the active vertex is unique."""
    r = jnp.linalg.norm(p - p_d, axis=-1)
    i = jnp.argmax(jnp.where(jnp.isfinite(r), r, -jnp.inf))
    e = (p[i] - p_d) / jnp.where(r[i] > 0, r[i], 1.0)
    return r[i], e @ dp_dL[i], i


def _worst(vs: VertexSolves, p_d, nv: int):
    r = jnp.linalg.norm(vs.p[:nv] - p_d, axis=-1)
    return jnp.where(vs.ok, jnp.max(r), jnp.inf)


def _window(robot: Robot, vs: VertexSolves, nv: int, settings: RobustSettings):
    """Per-row bounds `(lo, hi)` of the end tensions (`(n, 2m)`): the window on the nominal row; on the
    vertices (with `vertex_window`) the window relaxed to their tensions at the start, else none."""
    lo = jnp.tile(robot.tension_min, 2)
    hi = jnp.tile(robot.tension_max, 2)
    if settings.vertex_window:
        lo_v, hi_v = jnp.minimum(lo, vs.tension[:nv]), jnp.maximum(hi, vs.tension[:nv])
    else:
        lo_v, hi_v = jnp.full((nv, lo.size), -jnp.inf), jnp.full((nv, lo.size), jnp.inf)
    return jnp.concatenate([lo_v, lo[None]]), jnp.concatenate([hi_v, hi[None]])


def _subproblem(vs: VertexSolves, p_d, f, mu, lo, hi, F, nv: int, settings: RobustSettings):
    """The step `d` of the linearised minimax (scaled by the current worst case `f`) and the linearised
    worst case it promises (m). The window is a quadratic penalty on the linearised end tensions, the
    window tightened by `window_margin` and the violation measured in that margin."""
    a = (vs.p[:nv] - p_d) / f
    J = vs.dp_dL[:nv]
    m_lo, m_hi = (settings.window_margin * jnp.where(jnp.isfinite(b) & (b != 0), jnp.abs(b), F)
                  for b in (lo, hi))  # F where a bound is 0 or none

    def spread(x):
        r = a + J @ x
        return jnp.sum(r * r, axis=-1)

    def model(x, t):
        s = spread(x)
        smax = t * jax.nn.logsumexp(s / t)
        T = vs.tension + vs.dT_dL @ (f * x)
        viol = jnp.maximum(lo + m_lo - T, 0.0) / m_lo + jnp.maximum(T - hi + m_hi, 0.0) / m_hi
        return smax + 0.5 * mu * jnp.sum(x * x) + 0.5 * settings.window_weight * jnp.sum(viol * viol)

    def stage(x, t):
        sol = optx.minimise(model, optx.BFGS(rtol=1e-10, atol=1e-12), x, args=t,
                            max_steps=settings.inner_steps, throw=False)
        return jnp.where(jnp.all(jnp.isfinite(sol.value)), sol.value, x), None

    x, _ = jax.lax.scan(stage, jnp.zeros(J.shape[-1]), jnp.asarray(settings.temperatures))
    return f * x, f * jnp.sqrt(jnp.max(spread(x)))


def _window_ok(vs: VertexSolves, lo, hi):
    """The end tensions of every row inside its bounds (the exact check of a step)."""
    return jnp.all((vs.tension >= lo) & (vs.tension <= hi))


class _State(eqx.Module):
    L: Array  # the accepted lengths
    vs: VertexSolves  # the direct model there
    f: Array  # its worst case
    trial: Array  # the lengths the next pass evaluates
    mu: Array
    f0: Array  # the start's worst case
    lo: Array  # the window of every row (`_window`, fixed by the start)
    hi: Array
    it: Array
    done: Array


def robust_compensate(
    robot: Robot,
    box: unc.Box,
    p_d: ArrayLike,
    lengths: ArrayLike | None = None,
    *,
    settings: RobustSettings = DEFAULT,
) -> RobustCompensation:
    """The total unstrained lengths that minimise the worst case over the box's vertices of the distance
    from `p_d` (see the module docstring). Pure and jittable; one pose.

    Parameters:

    - `robot`: the `Robot` (its own parameters are the nominal ones).
    - `box`: the uncertainty `Box` (`make_box`, `modulus_box`); at most `SCREEN_MAX_PARAMS` (12)
      parameters, else `ValueError` (the vertex maximum is exhaustive: `2^k` direct solves).
    - `p_d`: the desired platform position (3,), m; a rigid body's pose `(x, y, z, roll, pitch, yaw)`
      (6,), m and degrees: the objective is then the combined error of `pose_vector`.
    - `lengths`: the starting lengths `L_T` (m,), m; default None, the nominal compensation
      (`compensation.compensate`); a start that is not finite falls back to the rigid lengths.
    - `settings`: `RobustSettings` (iterations, tolerances, temperatures, the window's penalty, the
      direct solver; default `RobustSettings()`).

    Returns:

    - `RobustCompensation`: the robust `lengths` and the start's `nominal_lengths` (m,), m; the worst
      distances `value` and `value_nominal` (m); the `active` vertices, the maximiser `u_star`, `p_star`;
      `p_nominal`, `tension` (N) with the robot's parameters; `window_active`, `vertex_window_ok`,
      `iterations` and `status`: `NOT_CONVERGED` when the start is not finite or a direct solve failed
      there (every float NaN), else the direct model's status at the robust lengths with the robot's own
      parameters (`OUTSIDE_FRAME`, `SLACK`, `TENSION_WINDOW`, `PULLEY_LIMIT` as there; `CONVERGED`:
      accessible)."""
    check_box(box)
    S = settings
    pose = jnp.asarray(p_d, dtype=float)
    R_d = split_pose(pose)[1]
    rho = orientation_scale(robot.attachments) if robot.rigid_body else jnp.asarray(1.0)
    p_d = jnp.concatenate([pose[:3], jnp.zeros(3)]) if robot.rigid_body else pose  # the pose vector's aim
    nv = 2**box.size
    F = robot.mass * robot.g
    inv = inverse_geometry(robot, pose)
    L0 = compensate(robot, pose).lengths if lengths is None else jnp.asarray(lengths, dtype=float)
    start_finite = jnp.all(jnp.isfinite(L0))
    L0 = jnp.where(start_finite, L0, inv.lengths)
    theta = vertex_parameters(robot, box)
    warm0 = jax.vmap(lambda th: rigid_start(unc.apply(robot, th), inv))(theta)
    n, m2 = nv + 1, 2 * robot.n_cables
    m = robot.n_cables
    k = p_d.shape[0]
    vs0 = VertexSolves(jnp.zeros((n, k)), jnp.zeros((n, k, m)), jnp.zeros((n, m2)), jnp.zeros((n, m2, m)),
                       warm0, jnp.full((n,), Status.NOT_COMPUTED, dtype=jnp.int32))

    def body(s: _State) -> _State:
        first = s.it == 0
        vt = vertex_solves(robot, box, s.trial, s.vs.warm, solver=S.solver, R_d=R_d, rho=rho)
        ft = _worst(vt, p_d, nv)
        lo, hi = jax.tree_util.tree_map(lambda a, b: jnp.where(first, a, b), _window(robot, vt, nv, S),
                                        (s.lo, s.hi))
        window = _window_ok(vt, lo, hi) | ~_window_ok(s.vs, lo, hi) | first
        take = vt.ok & (ft < s.f) & window
        keep = lambda a, b: jax.tree_util.tree_map(lambda x, y: jnp.where(take, x, y), a, b)  # noqa: E731
        L, vs, f = keep(s.trial, s.L), keep(vt, s.vs), jnp.where(take, ft, s.f)
        f0 = jnp.where(first, ft, s.f0)
        mu = jnp.where(first, s.mu, jnp.where(take, s.mu / 3.0, s.mu * 4.0))
        scale = jnp.where(jnp.isfinite(f0) & (f0 > 0), f0, 1.0)
        d, pred = _subproblem(vs, p_d, jnp.where(jnp.isfinite(f) & (f > 0), f, 1.0), mu, lo, hi, F, nv, S)
        stalled = (f - pred <= S.rtol * scale) | (take & ~first & (s.f - ft <= S.rtol * scale))
        return _State(L, vs, f, L + d, mu, f0, lo, hi, s.it + 1,
                      stalled | (mu > 1e8) | (first & ~take) | ~jnp.all(jnp.isfinite(d)))

    inf = jnp.asarray(jnp.inf)
    s0 = _State(L0, vs0, inf, L0, jnp.asarray(S.mu), inf, jnp.zeros((n, m2)), jnp.zeros((n, m2)),
                jnp.asarray(0), ~start_finite)
    s = jax.lax.while_loop(lambda s: ~s.done & (s.it < S.iterations + 1), body, s0)

    vs = s.vs
    ok = start_finite & jnp.isfinite(s.f)
    r = jnp.linalg.norm(vs.p[:nv] - p_d, axis=-1)
    i = jnp.argmax(jnp.where(jnp.isfinite(r), r, -jnp.inf))
    T_nom = vs.tension[nv]
    lo_w, hi_w = jnp.tile(robot.tension_min, 2), jnp.tile(robot.tension_max, 2)
    near = (T_nom - lo_w <= 5e-3 * lo_w) | (jnp.isfinite(hi_w) & (hi_w - T_nom <= 5e-3 * hi_w))
    Tv = vs.tension[:nv]
    nan = jnp.where(ok, 0.0, jnp.nan)
    return RobustCompensation(
        p=pose,
        lengths=s.L + nan,
        nominal_lengths=L0 + nan,
        value=s.f + nan,
        value_nominal=s.f0 + nan,
        active=ok & (r >= (1.0 - S.active_rtol) * r[i]),
        u_star=jnp.asarray(unc.vertices(box.size))[i],
        p_star=vs.p[i][:3] + nan,
        p_nominal=vs.p[nv][:3] + nan,
        theta_nominal=jnp.linalg.norm(vs.p[nv][3:]) / rho + nan,
        tension=T_nom[m:] + nan,
        window_active=ok & jnp.any(near),
        vertex_window_ok=ok & jnp.all((Tv >= 0.99 * lo_w) & (Tv <= 1.01 * hi_w)),
        iterations=jnp.maximum(s.it - 1, 0),
        status=jnp.where(ok, vs.status[nv], Status.NOT_CONVERGED).astype(jnp.int32),
    )
