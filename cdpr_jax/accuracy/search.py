"""The worst-case search (accuracy paper, Eq. 25: `Delta p_max = max over the box |p(theta) - p_ini|`, or
the max / min of one component), the vertex certificate and the uncertainty region Omega (Sec. 2.3),
over batches of poses.

The search runs in stages, each one batch of `uncertainty.evaluate` rows (objective and gradient through
the implicit adjoint) through the batch engine, so that every stage of every pose shares one compiled
solve (`batch.evaluate_batch`; a second, value-only one for the rows whose gradient is not used: the
centre, the screened vertices, the last ascent iterate, the polish) instead of tracing the direct model
once per stage, in calls of two sizes (`in_stage_calls`):

0. the box centre's equilibrium from the inverse model (`batch.direct_batch`: Newton, then Dogleg on the
   poses where it failed); every later solve starts from it (continuation);
1. the linearisation `J = dp/du` at the centre (three rows per pose, one per component of `p`);
2. screening: the vertices where the linearised objective is largest (all `2^k` ranked when
   `k <= SCREEN_MAX_PARAMS`, else the gradient's vertex and the two signs of `J`'s leading right singular
   vector), solved exactly (value only);
3. projected Adam ascent (optax) from the centre, the linearised vertex and `n_random` random starts;
4. a vertex polish: `polish` rounds of the best one-coordinate flip, from the ascent's maximiser snapped
   to a vertex and from the best screened vertex (the maximum of a near-linear map is at a vertex); a
   vertex already solved for a pose is not solved again (`_Vertices`).

Solves that do not converge never count as the maximum; `n_failed` says how many there were.
"""

from __future__ import annotations

import functools
import logging
from functools import lru_cache

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from ..batch import direct_batch, evaluate_batch, inverse_batch, rigid_start_batch
from ..core.solvers import ROBUST, Dogleg, Newton, Retry
from ..core.status import Status, failed
from ..engine import concat_rows, n_rows, put_rows, take_rows
from ..model.robot import Robot
from ..statics.equilibrium import DirectGeometry, InverseGeometry, WarmStart, warm_start
from ..uncertainty import box as unc

log = logging.getLogger(__name__)


class SearchSettings(eqx.Module):
    """Settings of the worst-case search (static: hashable, one compile per value)."""

    n_random: int = eqx.field(static=True, default=1)
    steps: int = eqx.field(static=True, default=5)
    learning_rate: float = eqx.field(static=True, default=0.15)
    polish: int = eqx.field(static=True, default=2)
    n_screen: int = eqx.field(static=True, default=4)
    seed: int = eqx.field(static=True, default=0)
    centre: Retry = eqx.field(static=True, default=ROBUST)  # the centre's solve (from the inverse model)
    solver: Newton | Dogleg = eqx.field(static=True, default=Newton())  # the continuation solves
    rows: int = eqx.field(static=True, default=256)  # rows per call of the compiled solve (`stage_cap`)
    rows_large: int = eqx.field(static=True, default=1024)  # rows per call where a stage has this many

    def __check_init__(self):
        if (self.steps < 1 or self.polish < 0 or self.n_random < 0 or self.n_screen < 1 or self.rows < 1
                or self.rows_large < self.rows):
            raise ValueError(f"search settings: need steps >= 1, polish >= 0, n_random >= 0, n_screen >= 1, "
                             f"rows >= 1, rows_large >= rows; "
                             f"got {self}")
        if not self.learning_rate > 0:
            raise ValueError(f"search settings: learning_rate must be > 0, got {self.learning_rate}")


DEFAULT = SearchSettings()


class WorstCase(eqx.Module):
    """Result of the search, per pose (leading axis `n` in `worst_case_batch`)."""

    value: np.ndarray  # max of the objective (m): |Delta p| or +-Delta p_c
    u_star: np.ndarray  # maximiser in normalised coordinates
    p_star: np.ndarray  # position at the maximiser
    status: np.ndarray  # direct-model status at the maximiser
    iterations: np.ndarray
    history: np.ndarray  # objective per start and ascent step
    u_path_min: np.ndarray  # min and max of every ascent iterate (stays in [0, 1])
    u_path_max: np.ndarray
    n_failed: np.ndarray  # solves of the search that did not converge (> 0: part of the box unseen)
    centre: WarmStart  # the box centre's equilibrium (the continuation start)


@lru_cache(maxsize=8)
@functools.partial(jax.jit, static_argnums=1)
def _uniform(seed: int, shape: tuple[int, ...]):
    """`jax.random.uniform(PRNGKey(seed), shape)` as one program (eagerly it is several)."""
    return jax.random.uniform(jax.random.PRNGKey(seed), shape)


def _adam(learning_rate: float):
    opt = optax.adam(learning_rate)

    @jax.jit
    def step(u, g, state):
        upd, state = opt.update(-g, state, u)  # ascent: optax minimises
        return jnp.clip(optax.apply_updates(u, upd), 0.0, 1.0), state

    return opt, step


class _Context(eqx.Module):
    """What every stage's rows carry from their pose."""

    robot: Robot
    box: unc.Box
    lengths: np.ndarray
    warm: object
    p_ref: np.ndarray
    W: np.ndarray
    settings: SearchSettings = eqx.field(static=True)
    sharding: object = eqx.field(static=True)
    quantity: str = eqx.field(static=True, default="position")

    def evaluate(self, pose: np.ndarray, U: np.ndarray, W: np.ndarray | None = None, *,
                 grad: bool = True) -> unc.Evaluation:
        """`uncertainty.evaluate` at rows `(pose[r], U[r], W[r])` (W default: each pose's objective);
        `grad=False`: the value-only program (no adjoint), for the rows whose gradient is not used."""
        rows = {
            "lengths": self.lengths[pose],
            "warm": take_rows(self.warm, pose),
            "p_ref": self.p_ref[pose],
            "u": np.asarray(U, dtype=float),
            "w": self.W[pose] if W is None else np.asarray(W, dtype=float),
        }
        strategy = Retry(self.settings.solver, None)
        return in_stage_calls(
            lambda part, cap: evaluate_batch(self.robot, self.box, part, strategy=strategy, cap=cap,
                                             sharding=self.sharding, grad=grad, quantity=self.quantity),
            rows, self.settings)


class _Vertices:
    """Value-only evaluations at vertices of the box, each (pose, vertex) solved once per search: the
    polish's two starts often coincide (the snapped maximiser is the best screened vertex), and its
    neighbours include screened vertices and the vertex it came from. Only `value`, `p` and `status`
    are kept (what screening and polish read); the rows come back in the order asked."""

    MAX_PARAMS = 40  # a (pose, vertex) key is `pose << k | bits(vertex)` in an int64

    def __init__(self, ctx: _Context, k: int):
        self.ctx, self.k = ctx, k
        self.keys = np.zeros(0, np.int64)
        self.value, self.p, self.status = np.zeros(0), np.zeros((0, 3)), np.zeros(0, np.int32)

    def evaluate(self, pose: np.ndarray, U: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if self.k > self.MAX_PARAMS:
            ev = self.ctx.evaluate(pose, U, grad=False)
            return ev.value, ev.p, ev.status
        bits = np.int64(1) << np.arange(self.k, dtype=np.int64)
        key = (np.asarray(pose, np.int64) << self.k) | (np.asarray(U) > 0.5).astype(np.int64) @ bits
        new = np.setdiff1d(key, self.keys)  # sorted, unique
        if len(new):
            U_new = ((new[:, None] & bits) > 0).astype(float)
            ev = self.ctx.evaluate(new >> self.k, U_new, grad=False)
            keys = np.concatenate([self.keys, new])
            order = np.argsort(keys, kind="stable")
            self.keys = keys[order]
            self.value = np.concatenate([self.value, ev.value])[order]
            self.p = np.concatenate([self.p, ev.p])[order]
            self.status = np.concatenate([self.status, ev.status])[order]
        i = np.searchsorted(self.keys, key)
        return self.value[i], self.p[i], self.status[i]


def solve_at(
    robot: Robot,
    box: unc.Box,
    inv: InverseGeometry,
    u: np.ndarray,
    *,
    strategy: Retry = ROBUST,
    cap: int | None = None,
    settings: SearchSettings = DEFAULT,
    sharding="auto",
    grad: bool = True,
    p_ref=None,
    quantity: str = "position",
) -> unc.Evaluation:
    """The direct model at normalised parameters `u` (`(k,)`, the same for every pose of `inv`, host
    arrays) from the inverse model's rigid start, by `strategy` (Newton, then Dogleg where it failed),
    through the search's compiled solve (calls of `cap` rows, default `settings`' two sizes,
    `in_stage_calls`): the box centre's equilibrium, or the nominal one."""
    u = np.asarray(u, dtype=float)
    n = len(np.asarray(inv.lengths))
    robot_u = unc.apply(robot, box.from_unit(jnp.asarray(u)))
    rows = {
        "lengths": np.asarray(inv.lengths),
        "warm": rigid_start_batch(robot_u, inv, sharding=sharding),
        "p_ref": np.asarray(inv.p) if p_ref is None else np.asarray(p_ref, dtype=float).reshape(n, 3),
        "u": np.tile(u, (n, 1)),
        "w": np.tile(np.asarray(unc.objective_weights()), (n, 1)),
    }
    def run(part, c):
        return evaluate_batch(robot, box, part, strategy=strategy, cap=c, sharding=sharding, grad=grad,
                              quantity=quantity)

    return run(rows, cap) if cap else in_stage_calls(run, rows, settings)


def nominal_solve(robot: Robot, box: unc.Box, inv: InverseGeometry, **kw) -> unc.Evaluation:
    """The direct model of `robot` itself (its own parameters, inside the box or not) at every pose of
    `inv`, through the search's compiled solve where the box can express them (else `batch.direct_batch`)."""
    theta = {k: getattr(robot, k) for k in box.names}
    u = np.asarray(box.to_unit(theta))
    if np.allclose(np.concatenate([np.ravel(v) for v in box.from_unit(jnp.asarray(u)).values()]),
                   np.concatenate([np.ravel(np.asarray(v)) for v in theta.values()]), rtol=1e-15, atol=0):
        return solve_at(robot, box, inv, u, **kw)
    d = direct_batch(robot, np.asarray(inv.lengths), None, inv, strategy=ROBUST)
    n = len(np.asarray(inv.lengths))
    q = np.asarray(d.p)
    if kw.get("quantity") == "orientation":  # as `uncertainty.evaluate` reports it: p_ref + log(R_ref^T R)
        from ..model.pose import orientation_error

        ref = np.asarray(kw["p_ref"], dtype=float).reshape(n, 3)
        q = ref + np.asarray(jax.vmap(orientation_error)(ref, np.asarray(d.rotation)))
    return unc.Evaluation(np.zeros(n), np.zeros((n, box.size)), q, d.status, warm_start(d))


def stage_cap(settings: SearchSettings = DEFAULT) -> int:
    """Rows per call of the compiled solve: the same for every stage, every search size, `positions` and
    `solve_at`, so one compile (and one exported program) serves the CLI's single pose, the maps and
    Omega; a small call also keeps a few slow rows from holding many in lockstep."""
    return settings.rows


def in_stage_calls(evaluate, rows, settings: SearchSettings = DEFAULT):
    """`evaluate(part, cap)` over `rows` (a host pytree of rows) in whole calls of `settings.rows_large` rows,
    the rest in calls of `settings.rows`: two compiled sizes. A stage of 1e3 poses or more runs in the large
    calls (the per-call and per-Newton-step overhead of a 256-row call is about half its time on a CPU: 1e3
    am15 poses, 4-modulus box, 460-680 poses/s in 256-row calls, 920-990 in 1024-row calls, 2 cores), a
    single pose in the small one (as `stage_cap`)."""
    n, large = n_rows(rows), settings.rows_large
    head = n - n % large
    parts = [(slice(0, head), large), (slice(head, n), settings.rows)]
    outs = [evaluate(take_rows(rows, s), cap) for s, cap in parts if s.stop > s.start]
    return outs[0] if len(outs) == 1 else concat_rows(outs)


def _masked(v, st):
    return np.where(failed(st), -np.inf, v)


def worst_case_batch(
    robot: Robot,
    box: unc.Box,
    inv: InverseGeometry,
    p_ref: np.ndarray,
    weights: np.ndarray | None = None,
    *,
    settings: SearchSettings = DEFAULT,
    sharding="auto",
    quantity: str = "position",
) -> WorstCase:
    """The worst-case search over the box at every pose of `inv`, maximising `w . (|d|, d)` with
    `d = p - p_ref` (`quantity="orientation"`, a rigid body: `d = log(R_ref^T R)`, `p_ref` the reference
    rotation vectors; `p_star` is then `p_ref + d` at the maximiser, `uncertainty.evaluate`).

    Parameters:

    - `robot`: the nominal `Robot`.
    - `box`: the uncertainty `Box`.
    - `inv`: the host `InverseGeometry` of the nominal robot (n rows, `inverse_batch`): the commanded
      lengths and the warm start.
    - `p_ref`: the reference positions (n, 3), m, normally `inv.p`.
    - `weights`: the objective weights (n, 4), `uncertainty.objective_weights` per pose (else
      `ValueError`); default None, the norm `|d|`.
    - `settings`: the `SearchSettings` (starts, ascent steps, learning rate, solvers, call sizes).
    - `sharding`: `"auto"` (default, every device), None or a `NamedSharding`.
    - `quantity`: `"position"` (default) or `"orientation"` (a rigid body's orientation error; `p_ref`
      the reference rotation vectors, `value` in rad).

    Returns:

    - `WorstCase`: host arrays with leading axis `n`: the maximum `value` (m), the maximiser `u_star`
      (n, k) in [0, 1] and `p_star` (n, 3), m, `status` (the direct model's there), `iterations`,
      `history`, the ascent's range `u_path_min`/`u_path_max`, `n_failed` (solves of the search that did
      not converge: > 0, part of the box unseen) and the box centre's equilibrium `centre`."""
    S = settings
    p_ref = np.asarray(p_ref, dtype=float).reshape(-1, 3)
    n, k = len(p_ref), box.size
    norm_w = np.asarray(unc.objective_weights())
    W = np.tile(norm_w, (n, 1)) if weights is None else np.asarray(weights, dtype=float)
    if W.shape != (n, 4):
        raise ValueError(f"weights: expected shape ({n}, 4), got {W.shape}")
    poses = np.arange(n)
    n_starts = 2 + S.n_random
    if k <= unc.SCREEN_MAX_PARAMS:
        V = unc.vertices(k)
        n_cand = min(S.n_screen, len(V))
    else:
        n_cand = 3
    log.info("worst-case search: %d pose(s), %d parameters; every stage in calls of %d or %d rows", n, k,
             S.rows_large, S.rows)

    # 0. the centre's equilibrium: the continuation start of every later solve
    centre = np.full(k, 0.5)
    d_c = solve_at(robot, box, inv, centre, strategy=S.centre, settings=S, sharding=sharding, grad=False)
    n_failed = failed(d_c.status).astype(np.int64)
    ctx = _Context(robot, box, np.asarray(inv.lengths), d_c.warm, p_ref, W, S, sharding, quantity)

    # 1. linearisation at the centre: row c of J = gradient of (p - p_ref)_c
    lin = ctx.evaluate(np.repeat(poses, 3), np.tile(centre, (3 * n, 1)),
                       np.tile(np.eye(4)[1:], (n, 1)))
    J = np.nan_to_num(lin.grad.reshape(n, 3, k))
    d0 = lin.p.reshape(n, 3, 3)[:, 0] - p_ref
    nd0 = np.maximum(np.linalg.norm(d0, axis=-1, keepdims=True), 1e-300)
    g0 = np.einsum("nck,nc->nk", J, W[:, :1] * d0 / nd0 + W[:, 1:])
    lin_vertex = (g0 >= 0).astype(float)

    # 2. screening (and the ascent's first step, in the same call)
    if k <= unc.SCREEN_MAX_PARAMS:
        dl = d0[:, None, :] + np.einsum("vk,nck->nvc", V - 0.5, J)
        lv = W[:, None, 0] * np.linalg.norm(dl, axis=-1) + np.einsum("nvc,nc->nv", dl, W[:, 1:])
        top = np.argsort(-lv, axis=1, kind="stable")[:, :n_cand]
        cand = V[top]
    else:
        v1 = np.linalg.svd(J, full_matrices=False)[2][:, 0]
        cand = np.stack([lin_vertex, (v1 >= 0).astype(float), (v1 < 0).astype(float)], axis=1)
    rand = np.asarray(_uniform(S.seed, (S.n_random, k)))
    starts = np.concatenate(
        [np.tile(centre, (n, 1, 1)), (0.5 + 0.45 * (2 * lin_vertex - 1))[:, None], np.tile(rand, (n, 1, 1))],
        axis=1,
    )
    memo = _Vertices(ctx, k)
    v_c, p_c, st_c = memo.evaluate(np.repeat(poses, n_cand), cand.reshape(-1, k))
    first = ctx.evaluate(np.repeat(poses, n_starts), starts.reshape(-1, k))
    v_c = _masked(v_c, st_c).reshape(n, n_cand)
    p_c, st_c = p_c.reshape(n, n_cand, 3), st_c.reshape(n, n_cand)
    n_failed += failed(st_c).sum(1)
    j_c = np.argmax(v_c, axis=1)

    # 3. projected Adam ascent from every start (rows: pose-major, start-minor)
    opt, adam_step = _adam(S.learning_rate)
    U = jax.device_put(starts.reshape(-1, k))  # not `jnp.asarray`: no program of its own
    state = opt.init(U)
    pose_s = np.repeat(poses, n_starts)
    best_v = np.full(n * n_starts, -np.inf)
    best_u, best_p = np.asarray(U).copy(), np.full((n * n_starts, 3), np.nan)
    best_st = np.full(n * n_starts, int(Status.NOT_CONVERGED))
    hist = np.zeros((n * n_starts, S.steps))
    lo, hi = np.full(n * n_starts, np.inf), np.full(n * n_starts, -np.inf)
    ev, U_prev = first, np.asarray(U)
    for t in range(S.steps + 1):
        if t > 0:  # the last iterate's gradient is not used
            U_host = np.asarray(U)
            moved = np.flatnonzero(np.any(U_host != U_prev, axis=1))
            # a row whose iterate did not move (projected onto a vertex it is pushed against) has the
            # same value and gradient: only the others are solved again
            if len(moved):
                ev = put_rows(ev, moved, ctx.evaluate(pose_s[moved], U_host[moved], grad=t < S.steps))
            U_prev = U_host
        bad = failed(ev.status)
        n_failed += bad.reshape(n, n_starts).sum(1)
        better = (ev.value > best_v) & ~bad
        best_v = np.where(better, ev.value, best_v)
        best_u = np.where(better[:, None], np.asarray(U), best_u)
        best_p = np.where(better[:, None], ev.p, best_p)
        best_st = np.where(better, ev.status, best_st)
        if t == S.steps:
            break
        hist[:, t] = ev.value
        U, state = adam_step(U, jax.device_put(ev.grad), state)
        U_host = np.asarray(U)  # numpy's reductions of a JAX array would compile one program each
        lo, hi = np.minimum(lo, U_host.min(axis=1)), np.maximum(hi, U_host.max(axis=1))
    i = np.argmax(best_v.reshape(n, n_starts), axis=1)
    pick = lambda a: a.reshape(n, n_starts, *a.shape[1:])[poses, i]  # noqa: E731
    u_star, v_best, p_best, st_best = pick(best_u), pick(best_v), pick(best_p), pick(best_st)

    # 4. vertex polish from the snapped maximiser and the best screened vertex (2 starts per pose)
    snap = np.round(u_star)
    Ucur = np.stack([snap, cand[poses, j_c]], axis=1)  # (n, 2, k)
    Vcur = np.stack([np.full(n, -np.inf), v_c[poses, j_c]], axis=1)
    Pcur = np.stack([np.full((n, 3), np.nan), p_c[poses, j_c]], axis=1)
    Scur = np.stack([np.full(n, int(Status.NOT_CONVERGED)), st_c[poses, j_c]], axis=1)
    v_snap0 = st_snap0 = None
    for r in range(max(S.polish, 1)):
        nbrs = np.abs(Ucur[:, :, None, :] - np.eye(k))  # (n, 2, k, k)
        U_r = nbrs.reshape(-1, k)
        pose_r = np.repeat(poses, 2 * k)
        if r == 0:  # the snapped vertex itself, in the same call
            U_r, pose_r = np.concatenate([snap, U_r]), np.concatenate([poses, pose_r])
        value, p_r, st_r = memo.evaluate(pose_r, U_r)
        if r == 0:
            v_snap0, st_snap0, p_snap0 = value[:n], st_r[:n], p_r[:n]
            n_failed += failed(st_snap0)
            Vcur[:, 0], Pcur[:, 0], Scur[:, 0] = _masked(v_snap0, st_snap0), p_snap0, st_snap0
            value, p_r, st_r = value[n:], p_r[n:], st_r[n:]
            if S.polish == 0:
                break
        vn = _masked(value, st_r).reshape(n, 2, k)
        n_failed += failed(st_r).reshape(n, 2 * k).sum(1)
        j = np.argmax(vn, axis=2)
        a0, a1 = np.meshgrid(poses, np.arange(2), indexing="ij")
        up = vn[a0, a1, j] > Vcur
        Ucur = np.where(up[..., None], nbrs[a0, a1, j], Ucur)
        Vcur = np.where(up, vn[a0, a1, j], Vcur)
        Pcur = np.where(up[..., None], p_r.reshape(n, 2, k, 3)[a0, a1, j], Pcur)
        Scur = np.where(up, st_r.reshape(n, 2, k)[a0, a1, j], Scur)
    j1 = np.argmax(Vcur, axis=1)
    v_snap, u_snap, p_snap, st_snap = Vcur[poses, j1], Ucur[poses, j1], Pcur[poses, j1], Scur[poses, j1]
    use = (v_snap >= v_best) & ~failed(st_snap)
    return WorstCase(
        value=np.where(use, v_snap, v_best),
        u_star=np.where(use[:, None], u_snap, u_star),
        p_star=np.where(use[:, None], p_snap, p_best),
        status=np.where(use, st_snap, st_best).astype(np.int32),
        iterations=np.full(n, S.steps * n_starts),
        history=hist.reshape(n, n_starts, S.steps),
        u_path_min=lo.reshape(n, n_starts).min(1),
        u_path_max=hi.reshape(n, n_starts).max(1),
        n_failed=n_failed.astype(np.int32),
        centre=d_c.warm,
    )


def worst_case(
    robot: Robot,
    box: unc.Box,
    p_ini,
    *,
    component: int | None = None,
    sign: float = 1.0,
    p_ref=None,
    settings: SearchSettings = DEFAULT,
) -> WorstCase:
    """The search at one pose `p_ini` (lengths from the nominal robot's inverse model there), maximising
    `|p - p_ref|` (default `p_ref = p_ini`) or `sign * (p - p_ref)_component`. Scalars out."""
    p_ini = np.asarray(p_ini, dtype=float).reshape(1, 3)
    inv = inverse_batch(robot, p_ini)
    ref = p_ini if p_ref is None else np.asarray(p_ref, dtype=float).reshape(1, 3)
    w = np.asarray(unc.objective_weights(component, sign))[None]
    out = worst_case_batch(robot, box, inv, ref, w, settings=settings)
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[0], out)


def positions(
    robot: Robot,
    box: unc.Box,
    U,
    lengths,
    warm,
    p_ref=None,
    *,
    strategy: Retry = ROBUST,
    cap: int | None = None,
    quantity: str = "position",
) -> tuple[np.ndarray, np.ndarray]:
    """`(p, status)` of the direct model at every row of normalised parameters `U` for one pose (its
    `lengths`, a warm start `warm`: e.g. `WorstCase.centre` or the inverse model), through the search's
    compiled solve (calls of `cap` rows, default `stage_cap`); rows that fail with
    Newton are solved again with Dogleg."""
    U = np.atleast_2d(np.asarray(U, dtype=float))
    r = len(U)
    if isinstance(warm, DirectGeometry):
        warm = warm_start(warm)  # the search's own warm-start type: the same compiled solve
    p_ref = np.zeros(3) if p_ref is None else np.asarray(p_ref, dtype=float)
    rows = {
        "lengths": np.tile(np.asarray(lengths, dtype=float), (r, 1)),
        "warm": jax.tree_util.tree_map(lambda x: np.broadcast_to(np.asarray(x), (r, *np.shape(x))), warm),
        "p_ref": np.tile(p_ref, (r, 1)),
        "u": U,
        "w": np.tile(np.asarray(unc.objective_weights()), (r, 1)),
    }
    ev = evaluate_batch(robot, box, rows, strategy=strategy, cap=cap or stage_cap(), quantity=quantity)
    return ev.p, ev.status


def vertex_values(robot: Robot, box: unc.Box, lengths, warm, p_ref, *, component=None, sign=1.0,
                  quantity: str = "position"):
    """Objective at every vertex of the box (exhaustive): `(values, positions, status)` (`quantity`:
    `"orientation"` for a rigid body's orientation error, `p_ref` its reference rotation vector)."""
    w = np.asarray(unc.objective_weights(component, sign))
    p, st = positions(robot, box, unc.vertices(box.size), lengths, warm,
                      p_ref if quantity == "orientation" else None, quantity=quantity)
    d = p - np.asarray(p_ref, dtype=float)
    return w[0] * np.linalg.norm(d, axis=-1) + d @ w[1:], p, st


def omega_points(robot: Robot, box: unc.Box, lengths, warm, *, n_interior: int = 256, key=None):
    """Platform positions over the box's vertices (if at most `2^SCREEN_MAX_PARAMS`) and `n_interior`
    uniform samples: `(points, status, U)`."""
    key = jax.random.PRNGKey(1) if key is None else key
    k = box.size
    U = [np.asarray(jax.random.uniform(key, (n_interior, k)))]
    if k <= unc.SCREEN_MAX_PARAMS:
        U.insert(0, unc.vertices(k))
    U = np.concatenate(U)
    p, st = positions(robot, box, U, lengths, warm)
    return p, st, U


def pose_accuracy(
    robot: Robot,
    box: unc.Box,
    p_ini,
    *,
    n_interior: int = 256,
    certificate: bool = True,
    settings: SearchSettings = DEFAULT,
    lengths=None,
) -> dict:
    """Everything the accuracy paper reports at one pose (Table 1, Fig. 10), as host numpy values.

    Parameters:

    - `robot`: the nominal `Robot` (its parameters are those the lengths are computed with; the box need
      not be centred on them).
    - `box`: the uncertainty `Box` (`modulus_box`, `make_box`).
    - `p_ini`: the desired position (3,), m.
    - `n_interior`: the interior samples of the Omega set beside the vertices (default 256).
    - `certificate`: compute the vertex maximum and `gap` (default True; only for a box of at most
      `SCREEN_MAX_PARAMS` parameters).
    - `settings`: the `SearchSettings` of the worst-case search.
    - `lengths`: the commanded lengths (m,), m (e.g. the compensated ones of
      `compensation.compensate`: the errors are then those of the platform commanded with them, still
      measured from `p_ini`); default None, the inverse model's at `p_ini`. Another count raises
      `ValueError`.

    Returns:

    - `dict`: `p_ini`, `accessible`, `igm_status`, `lengths`; `p_n` and `dp_n` (Eq. 24: the direct model
      of `robot` itself, m), `dgm_status_nominal`; `dp_max` (Eq. 25, m) and `dp_max_vector`; `delta_p`
      (`Delta p - Delta p_n` at the maximiser) and `delta_p_max` (the largest `|delta p|` over the Omega
      points); the maximiser `theta_star` (physical units) and `u_star`, `status_star`, `iterations`,
      `n_failed`; `omega_points`, `omega_status`, `omega_volume` (their convex hull, m^3); with the
      certificate `vertex_max` and `gap = vertex_max - dp_max` (the vertices are among the Omega
      points); `search_problems` (why this is no worst case, `search_problems`) and `status`
      (`NOT_CONVERGED` where there are search problems, else `status_star`).
    """
    pose = np.asarray(p_ini, dtype=float).reshape(-1)
    if pose.shape != (robot.pose_size,):
        raise ValueError(f"p_ini: expected {robot.pose_size} numbers (a "
                         f"{'rigid-body pose x, y, z, roll, pitch, yaw' if robot.rigid_body else 'position'}"
                         f"), got {pose.shape[0]}")
    p_ini = pose[:3]
    log.info("pose %s: inverse model and nominal direct model", pose.tolist())
    inv = inverse_batch(robot, pose[None])
    if lengths is not None:
        lengths = np.asarray(lengths, dtype=float).reshape(1, -1)
        if lengths.shape != np.shape(inv.lengths):
            raise ValueError(
                f"lengths: expected {np.shape(inv.lengths)[1]} cable lengths, got {lengths.shape[1]}"
            )
        inv = eqx.tree_at(lambda i: i.lengths, inv, lengths)
    d_n = nominal_solve(robot, box, inv)
    wc = worst_case_batch(robot, box, inv, p_ini[None], settings=settings)
    one = lambda tree: jax.tree_util.tree_map(lambda x: np.asarray(x)[0], tree)  # noqa: E731
    inv1, d_n, wc = one(inv), one(d_n), one(wc)
    log.info("pose %s: Omega and the vertex certificate", p_ini.tolist())
    pts, st, U = omega_points(robot, box, inv1.lengths, wc.centre, n_interior=n_interior)
    ok = ~failed(st)
    p_n = np.asarray(d_n.p)
    out = {
        "p_ini": p_ini,
        "accessible": bool(inv1.accessible),
        "igm_status": int(inv1.status),
        "lengths": np.asarray(inv1.lengths),
        "p_n": p_n,
        "dp_n": p_n - p_ini,
        "dgm_status_nominal": int(d_n.status),
        "dp_max": float(wc.value),
        "dp_max_vector": np.asarray(wc.p_star) - p_ini,
        "delta_p": np.asarray(wc.p_star) - p_n,
        "delta_p_max": float(np.max(np.linalg.norm(pts[ok] - p_n, axis=1))) if ok.any() else float("nan"),
        "theta_star": {k: np.asarray(v) for k, v in box.from_unit(wc.u_star).items()},
        "u_star": np.asarray(wc.u_star),
        "status_star": int(wc.status),
        "iterations": int(wc.iterations),
        "n_failed": int(wc.n_failed),
        "omega_points": pts,
        "omega_status": st,
        "omega_volume": unc.omega_volume(pts[ok]) if ok.sum() > 3 else float("nan"),
    }
    if certificate and box.size <= unc.SCREEN_MAX_PARAMS:
        nv = 2**box.size
        vals = np.linalg.norm(pts[:nv] - p_ini, axis=-1)
        vok = ok[:nv]
        out["vertex_max"] = float(np.max(vals[vok])) if vok.any() else float("nan")
        out["gap"] = out["vertex_max"] - out["dp_max"]
    out["search_problems"] = search_problems(robot, box, out)
    if robot.rigid_body:
        out |= _orientation_accuracy(robot, box, pose, inv, wc, settings, certificate)
    problems = out["search_problems"] + out.get("search_problems_orientation", [])
    out["status"] = int(Status.NOT_CONVERGED) if problems else out["status_star"]
    return out


def _orientation_accuracy(robot: Robot, box: unc.Box, pose, inv, wc, settings, certificate) -> dict:
    """A rigid body's orientation errors at `pose`: `dtheta_n` (the nominal robot's, rad), `dtheta_max`
    (the worst case over the box of the angle of `R_d^T R`, the same search as `dp_max` on the
    orientation error vector), its maximiser `theta_star_orientation`, and with the certificate
    `vertex_max_orientation` and `gap_orientation`; `search_problems_orientation` as `search_problems`."""
    from ..model.pose import log_rotation, rotation_matrix

    ref = np.asarray(log_rotation(rotation_matrix(pose[3:])))[None]
    one = lambda tree: jax.tree_util.tree_map(lambda x: np.asarray(x)[0], tree)  # noqa: E731
    d_n = one(nominal_solve(robot, box, inv, p_ref=ref, quantity="orientation"))
    wo = one(worst_case_batch(robot, box, inv, ref, settings=settings, quantity="orientation"))
    out = {
        "dtheta_n": float(np.linalg.norm(np.asarray(d_n.p) - ref[0])),
        "dtheta_max": float(wo.value),
        "theta_star_orientation": {k: np.asarray(v) for k, v in box.from_unit(wo.u_star).items()},
        "status_star_orientation": int(wo.status),
        "n_failed_orientation": int(wo.n_failed),
    }
    problems = []
    if not np.isfinite(out["dtheta_max"]):
        problems.append("no solve of the orientation search converged "
                        f"({out['n_failed_orientation']} failed)")
    if certificate and box.size <= unc.SCREEN_MAX_PARAMS:
        vals, _, st = vertex_values(robot, box, np.asarray(inv.lengths)[0], wc.centre, ref[0],
                                    quantity="orientation")
        ok = ~failed(st)
        vmax = float(np.max(vals[ok])) if ok.any() else float("nan")
        out["vertex_max_orientation"] = vmax
        out["gap_orientation"] = vmax - out["dtheta_max"]
        if np.isfinite(vmax) and out["dtheta_max"] < vmax - (SEARCH_RTOL * vmax + 1e-9):
            problems.append(f"the orientation search's maximum {np.degrees(out['dtheta_max']):.4g} deg is "
                            f"below its own vertex check {np.degrees(vmax):.4g} deg")
    out["search_problems_orientation"] = problems
    return out


SEARCH_RTOL = 1e-3
"""`search_problems`: a search maximum below a lower bound it has itself computed by more than this
fraction of the bound (and 1 um) is no maximum."""


def search_problems(robot: Robot, box: unc.Box, acc: dict) -> list[str]:
    """Why the result of `pose_accuracy` is no worst case (empty: it is one): the search's maximum is below
    its own vertex check, or below `Delta p_n` while the nominal parameters lie inside the box (both are
    values of the objective over the box), or no solve of the search converged."""
    problems = []
    value = acc["dp_max"]
    if not np.isfinite(value):
        return [f"no solve of the search converged ({acc['n_failed']} failed)"]
    tol = lambda bound: SEARCH_RTOL * bound + 1e-6  # noqa: E731
    vmax = acc.get("vertex_max", np.nan)
    if np.isfinite(vmax) and value < vmax - tol(vmax):
        problems.append(f"the search's maximum {1e3 * value:.4g} mm is below its own vertex check "
                        f"{1e3 * vmax:.4g} mm ({acc['n_failed']} solves of the search failed)")
    theta = {k: np.asarray(getattr(robot, k), dtype=float) for k in box.names}
    u_nom = np.asarray(box.to_unit(theta))
    dp_n = float(np.linalg.norm(acc["dp_n"]))
    if np.all((u_nom >= -1e-12) & (u_nom <= 1 + 1e-12)) and np.isfinite(dp_n) and value < dp_n - tol(dp_n):
        problems.append(f"the search's maximum {1e3 * value:.4g} mm is below Delta p_n {1e3 * dp_n:.4g} "
                        f"mm, the error at the nominal parameters inside the box ({acc['n_failed']} solves "
                        "of the search failed)")
    return problems
