"""Young's-modulus (and other parameter) uncertainty: worst-case errors and uncertainty regions
(accuracy paper, Sec. 2.2.3 and 2.3, Eq. 21-25).

This file owns:

- `Box`: bounds on any robot leaves (`{"E": (lo, hi), "exits": (lo, hi), ...}`), with `modulus_box`
  (`E_nom +- 30 %`, Eq. 23); the search works in normalised coordinates `u in [0, 1]^k`;
- `worst_case`: `Delta p_max = max over the box of |p(theta) - p_ini|` (Eq. 25), or the max / min of one
  component, by projected gradient ascent with optax from several starts at once (vmapped), gradients
  from the implicit adjoint of `statics.direct_geometry`; with a vertex-enumeration certificate where
  the box has at most `2^12` vertices;
- `omega_points` / `omega_volume`: the uncertainty region Omega (positions over the vertices plus interior
  samples, convex-hull volume).

`Delta p = Delta p_n + delta p` (Eq. 24): `Delta p_n = p(theta_nom) - p_ini` (the statics' map),
`delta p = p(theta) - p(theta_nom)`.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Mapping

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax
from jaxtyping import Array, Float

from .robot import Robot
from .statics import InverseGeometry, direct_geometry

BOUNDABLE = ("E", "linear_mass", "mass", "exits", "winch_exits", "area", "g")
SCREEN_MAX_PARAMS = 12  # up to 2^12 vertices are ranked on the linearised objective inside the search


class Box(eqx.Module):
    """Bounds `lo <= theta <= hi` on robot leaves; `names` are `Robot` field names (static)."""

    lo: dict
    hi: dict
    names: tuple[str, ...] = eqx.field(static=True)

    @property
    def size(self) -> int:
        return int(sum(np.size(self.lo[k]) for k in self.names))

    def nominal(self) -> dict:
        return {k: 0.5 * (self.lo[k] + self.hi[k]) for k in self.names}

    def from_unit(self, u: Float[Array, " k"]) -> dict:
        """Parameters at normalised coordinates `u in [0, 1]^k` (flattened in `names` order)."""
        out, i = {}, 0
        for k in self.names:
            lo, hi = jnp.asarray(self.lo[k]), jnp.asarray(self.hi[k])
            n = lo.size
            out[k] = lo + u[i : i + n].reshape(lo.shape) * (hi - lo)
            i += n
        return out

    def to_unit(self, theta: Mapping) -> Float[Array, " k"]:
        parts = []
        for k in self.names:
            lo, hi = jnp.asarray(self.lo[k]), jnp.asarray(self.hi[k])
            span = jnp.where(hi > lo, hi - lo, 1.0)
            parts.append(((jnp.asarray(theta[k]) - lo) / span).reshape(-1))
        return jnp.concatenate(parts)

    def widths(self) -> Float[Array, " k"]:
        return jnp.concatenate(
            [(jnp.asarray(self.hi[k]) - jnp.asarray(self.lo[k])).reshape(-1) for k in self.names]
        )


def make_box(robot: Robot, bounds: Mapping[str, tuple]) -> Box:
    """Validated `Box` from `{name: (lo, hi)}` (each broadcast to the field's shape). Raises ValueError."""
    if not bounds:
        raise ValueError("bounds: give at least one parameter")
    lo, hi = {}, {}
    for k, v in bounds.items():
        if k not in BOUNDABLE:
            raise ValueError(f"bounds: unknown parameter {k!r}; expected one of {BOUNDABLE}")
        try:
            a, b = v
        except (TypeError, ValueError):
            raise ValueError(f"bounds[{k!r}]: expected a pair (lo, hi)") from None
        shape = np.shape(getattr(robot, k))
        try:
            a = np.broadcast_to(np.asarray(a, dtype=float), shape).copy()
            b = np.broadcast_to(np.asarray(b, dtype=float), shape).copy()
        except ValueError:
            raise ValueError(f"bounds[{k!r}]: cannot broadcast to the robot's shape {shape}") from None
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            raise ValueError(f"bounds[{k!r}]: bounds must be finite")
        if np.any(a > b):
            raise ValueError(f"bounds[{k!r}]: min > max at {np.argwhere(a > b).tolist()}")
        if k in ("E", "area", "mass", "g") and np.any(a <= 0):
            raise ValueError(f"bounds[{k!r}]: must be > 0, got min {a.min():g}")
        if k == "linear_mass" and np.any(a < 0):
            raise ValueError(f"bounds[{k!r}]: must be >= 0, got min {a.min():g}")
        lo[k], hi[k] = jnp.asarray(a), jnp.asarray(b)
    return Box(lo=lo, hi=hi, names=tuple(bounds))


def modulus_box(robot: Robot, rel: float = 0.3, E_nom=None) -> Box:
    """`E_i in [(1 - rel) E_nom, (1 + rel) E_nom]` (acc. Eq. 23: `rel = 0.3`), `E_nom` default `robot.E`."""
    if not (0 <= rel < 1):
        raise ValueError(f"rel: must be in [0, 1), got {rel}")
    E = np.asarray(robot.E if E_nom is None else E_nom, dtype=float)
    if np.any(E <= 0) or not np.all(np.isfinite(E)):
        raise ValueError(f"bounds['E']: E_nom must be > 0 Pa and finite, got {E.tolist()}")
    return make_box(robot, {"E": ((1 - rel) * E, (1 + rel) * E)})


def apply(robot: Robot, theta: Mapping) -> Robot:
    """The robot with the leaves in `theta` replaced."""
    names = tuple(theta)
    return eqx.tree_at(lambda r: tuple(getattr(r, k) for k in names), robot, tuple(theta[k] for k in names))


def position(robot: Robot, box: Box, u, lengths, guess: InverseGeometry, solver: str = "newton"):
    """`(p, status)` of the direct model at normalised parameters `u` (`solver`: see `direct_geometry`)."""
    d = direct_geometry(apply(robot, box.from_unit(u)), lengths, None, guess, solver=solver)
    return d.p, d.status


def objective_weights(component: int | None = None, sign: float = 1.0) -> Float[Array, "4"]:
    """`w` of the objective `w_0 |d| + (w_1, w_2, w_3) . d`, `d = p - p_ini`: norm or `sign * d_component`."""
    if component is None:
        return jnp.array([1.0, 0.0, 0.0, 0.0])
    return jnp.zeros(4).at[1 + component].set(sign)


def _safe_norm(d, axis=-1):
    """`|d|` with a finite gradient (0) at `d = 0` (e.g. at the box centre when `p_ini` is the nominal p)."""
    ss = jnp.sum(d * d, axis=axis)
    return jnp.where(ss > 0, jnp.sqrt(jnp.where(ss > 0, ss, 1.0)), 0.0)


def _value(w, d):
    """`w_0 |d| + (w_1, w_2, w_3) . d` over the last axis of `d`."""
    return w[0] * _safe_norm(d) + d @ w[1:]


def _objective(
    robot, box, lengths, guess, p_ini, component: int | None, sign: float, weights=None, solver="newton"
):
    """The search objective at normalised parameters `u`; `weights` (traced, see `objective_weights`) lets one
    compiled function serve every objective."""
    w = objective_weights(component, sign) if weights is None else jnp.asarray(weights)

    def f(u):
        p, status = position(robot, box, u, lengths, guess, solver)
        return _value(w, p - p_ini), (p, status)

    return f


def vertices(k: int) -> np.ndarray:
    """All `2^k` vertices of the unit box, `(2^k, k)`."""
    return np.array(list(itertools.product((0.0, 1.0), repeat=k)))


class WorstCase(eqx.Module):
    value: Float[Array, ""]  # max of the objective (m): |Delta p| or +-Delta p_c
    u_star: Float[Array, " k"]  # maximiser in normalised coordinates
    p_star: Float[Array, "3"]
    status: Array  # direct-model status at the maximiser
    iterations: Array
    history: Float[Array, "s n"]  # objective per start and iteration
    u_path_min: Float[Array, ""]  # min and max of every iterate (stays in [0, 1])
    u_path_max: Float[Array, ""]
    n_failed: Array  # direct-model solves of the search that did not converge (> 0: part of the box unseen)


def worst_case(
    robot: Robot,
    box: Box,
    lengths,
    guess: InverseGeometry,
    p_ini,
    *,
    component: int | None = None,
    sign: float = 1.0,
    n_random: int = 1,
    steps: int = 5,
    learning_rate: float = 0.15,
    polish: int = 2,
    n_screen: int = 4,
    solver: str = "newton",
    centre_solver: str | None = None,
    key=None,
    weights=None,
) -> WorstCase:
    """Projected gradient ascent (optax Adam, clipped to the box) of `|p - p_ini|` (or `sign * (p - p_ini)_c`)
    over the box, from the centre, the vertex the linearisation at the centre points to, and `n_random`
    random starts, all at once under vmap; `n_screen` vertices picked on the linearisation at the centre
    (see `SCREEN_MAX_PARAMS`) are solved exactly beside them; then `polish` rounds of a vertex polish (the
    best one-coordinate flip, `k` solves a round) from both the snapped ascent maximiser and the best
    screened vertex. `lengths`, `guess`: the inverse model at `p_ini` (nominal robot).

    The first solve, at the box centre, starts from `guess` with `centre_solver` (default `solver`); every
    other solve starts from its equilibrium (continuation) with `solver`. Solves that do not converge never
    count; `n_failed` says how many there were (the maximum is then over the part of the box the solver
    reached). Newton from the inverse model can fail at the top edge of the workspace; `worst_case_batch`
    reruns such poses with `centre_solver="dogleg"`.
    """
    k = box.size
    key = jax.random.PRNGKey(0) if key is None else key
    lengths, p_ini = jnp.asarray(lengths), jnp.asarray(p_ini)
    w = objective_weights(component, sign) if weights is None else jnp.asarray(weights)
    centre = jnp.full((k,), 0.5)
    # the equilibrium at the centre of the box, from `guess`; every other solve of the search starts from it
    # (continuation: the box moves the platform by `delta p`, much less than the `Delta p_n` between the
    # inverse model's pose and this equilibrium, so Newton needs fewer steps and fails less)
    d_c = direct_geometry(
        apply(robot, box.from_unit(centre)), lengths, None, guess, solver=centre_solver or solver
    )
    warm = jax.lax.stop_gradient(d_c)
    f = _objective(robot, box, lengths, warm, p_ini, component, sign, w, solver)
    grad = jax.value_and_grad(f, has_aux=True)
    # linearisation at the centre, p(u) ~ p0 + J (u - 1/2) (forward mode through the implicit solve)
    p0, jvp = jax.linearize(lambda u: position(robot, box, u, lengths, warm, solver)[0], centre)
    J = jax.vmap(jvp, out_axes=1)(jnp.eye(k))  # (3, k)
    d0 = p0 - p_ini
    g0 = J.T @ (w[0] * d0 / jnp.maximum(_safe_norm(d0), 1e-300) + w[1:])
    lin_vertex = jnp.where(g0 >= 0, 1.0, 0.0)
    # screening: the vertices where the linearised objective is largest (all 2^k of them when k <= 12; else
    # the gradient's vertex and the two signs of J's leading right singular vector, for objectives like
    # |p - p_n| whose gradient vanishes at the centre), each solved exactly
    if k <= SCREEN_MAX_PARAMS:
        V = jnp.asarray(vertices(k))
        _, top = jax.lax.top_k(_value(w, d0 + (V - 0.5) @ J.T), min(n_screen, 2**k))
        cand = V[top]
    else:
        v1 = jnp.linalg.svd(J, full_matrices=False)[2][0]
        cand = jnp.stack([lin_vertex, jnp.where(v1 >= 0, 1.0, 0.0), jnp.where(v1 >= 0, 0.0, 1.0)])
    v_c, (p_c, st_c) = jax.vmap(f)(cand)
    v_c = jnp.where(st_c != 1, v_c, -jnp.inf)
    j_c = jnp.argmax(v_c)
    starts = jnp.concatenate(
        [centre[None], 0.5 + 0.45 * (2 * lin_vertex[None] - 1), jax.random.uniform(key, (n_random, k))]
    )
    opt = optax.adam(learning_rate)

    def run(u0):
        def body(carry, _):
            u, st, best_v, best_u = carry
            (v, (_, st_u)), g = grad(u)
            better = (v > best_v) & (st_u != 1)  # an unconverged solve never counts as the maximum
            best_v, best_u = jnp.where(better, v, best_v), jnp.where(better, u, best_u)
            upd, st = opt.update(jax.tree_util.tree_map(jnp.negative, g), st, u)
            u = jnp.clip(optax.apply_updates(u, upd), 0.0, 1.0)
            return (u, st, best_v, best_u), (v, jnp.min(u), jnp.max(u), st_u == 1)

        init = (u0, opt.init(u0), -jnp.inf, u0)
        (u, _, best_v, best_u), (hist, lo, hi, fail) = jax.lax.scan(body, init, None, length=steps)
        v, (_, st_u) = f(u)
        better = (v > best_v) & (st_u != 1)
        n_fail = jnp.sum(fail) + (st_u == 1)
        v_u = jnp.where(better, v, best_v), jnp.where(better, u, best_u)
        return *v_u, hist, jnp.min(lo), jnp.max(hi), n_fail

    vals, us, hist, lo, hi, fails = jax.vmap(run)(starts)
    i = jnp.argmax(vals)
    u_star = us[i]
    v_best, (p_best, st_best) = f(u_star)
    # vertex polish, from two vertices at once (vmapped): the ascent's maximiser snapped to the nearest vertex
    # and the best screened vertex; `polish` rounds of moving to the best one-coordinate flip (k solves a
    # round); the best end point is kept when at least as good as the ascent's point (the maximum of a
    # near-linear map is at a vertex; the flips leave a local maximum of the ascent for a better vertex)
    snap = jnp.round(u_star)
    v_snap, (p_snap, st_snap) = f(snap)
    st_snap_0 = st_snap
    flips = jnp.eye(k)

    def flip_round(carry, _):
        u, v, p, st = carry
        nbrs = jnp.abs(u[None, :] - flips)
        vn, (pn, stn) = jax.vmap(f)(nbrs)
        vn = jnp.where(stn != 1, vn, -jnp.inf)
        j = jnp.argmax(vn)
        up = vn[j] > v
        return (
            jnp.where(up, nbrs[j], u),
            jnp.where(up, vn[j], v),
            jnp.where(up, pn[j], p),
            jnp.where(up, stn[j], st),
        ), jnp.sum(stn == 1)

    def polish_from(u, v, p, st):
        v = jnp.where(st != 1, v, -jnp.inf)
        end, fail = jax.lax.scan(flip_round, (u, v, p, st), None, length=polish)
        return (*end, jnp.sum(fail))

    U0 = jnp.stack([snap, cand[j_c]])
    V0, P0, S0 = jnp.stack([v_snap, v_c[j_c]]), jnp.stack([p_snap, p_c[j_c]]), jnp.stack([st_snap, st_c[j_c]])
    U1, V1, P1, S1, fail_polish = jax.vmap(polish_from)(U0, V0, P0, S0)
    j1 = jnp.argmax(V1)
    snap, v_snap, p_snap, st_snap = U1[j1], V1[j1], P1[j1], S1[j1]
    use_snap = (v_snap >= v_best) & (st_snap != 1)
    return WorstCase(
        value=jnp.where(use_snap, v_snap, v_best),
        u_star=jnp.where(use_snap, snap, u_star),
        p_star=jnp.where(use_snap, p_snap, p_best),
        status=jnp.where(use_snap, st_snap, st_best),
        iterations=jnp.asarray(steps * starts.shape[0]),
        history=hist,
        u_path_min=jnp.min(lo),
        u_path_max=jnp.max(hi),
        n_failed=(d_c.status == 1)
        + jnp.sum(fails)
        + jnp.sum(st_c == 1)
        + (st_snap_0 == 1)
        + jnp.sum(fail_polish),
    )


@functools.lru_cache(maxsize=4)
def _batched_position(solver: str = "newton"):
    return jax.jit(
        jax.vmap(lambda r, b, u, L, g: position(r, b, u, L, g, solver), in_axes=(None, None, 0, None, None))
    )


def positions(robot: Robot, box: Box, U, lengths, guess, *, chunk: int = 256):
    """`(p, status)` of the direct model at every row of normalised parameters `U` (host arrays), in padded
    chunks of `chunk` rows: one compiled function for any number of rows, robot, box and pose. Rows whose
    Newton solve did not converge are solved again with Dogleg (as `workspace.direct_batch`)."""
    U = np.asarray(U, dtype=float)

    def run(U, solver):
        fn = _batched_position(solver)
        ps, sts = [], []
        for s in range(0, len(U), chunk):
            part = U[s : s + chunk]
            padded = np.concatenate([part, np.repeat(part[:1], chunk - len(part), axis=0)])
            p, st = fn(robot, box, jnp.asarray(padded), jnp.asarray(lengths), guess)
            ps.append(np.asarray(p)[: len(part)])
            sts.append(np.asarray(st)[: len(part)])
        return np.concatenate(ps), np.concatenate(sts)

    p, st = run(U, "newton")
    again = np.flatnonzero(st == 1)
    if len(again):
        p2, st2 = run(U[again], "dogleg")
        p[again], st[again] = p2, st2
    return p, st


def vertex_values(robot: Robot, box: Box, lengths, guess, p_ini, *, component=None, sign=1.0, chunk=256):
    """Objective at every vertex of the box (exhaustive, vmapped in padded chunks of `chunk` rows, the
    same compiled function as `omega_points`): `(values, positions, status)`."""
    w = np.asarray(objective_weights(component, sign))
    p, st = positions(robot, box, vertices(box.size), lengths, guess, chunk=chunk)
    d = p - np.asarray(p_ini, dtype=float)
    return w[0] * np.linalg.norm(d, axis=-1) + d @ w[1:], p, st


def omega_points(robot: Robot, box: Box, lengths, guess, *, n_interior: int = 256, key=None):
    """Platform positions over the box's vertices (if at most 2^12) and `n_interior` uniform samples."""
    key = jax.random.PRNGKey(1) if key is None else key
    k = box.size
    U = [np.asarray(jax.random.uniform(key, (n_interior, k)))]
    if k <= 12:
        U.insert(0, vertices(k))
    U = np.concatenate(U)
    p, st = positions(robot, box, U, lengths, guess)
    return p, st, U


def omega_volume(points: np.ndarray) -> float:
    """Convex-hull volume (m^3) of the uncertainty region's points (scipy.spatial)."""
    from scipy.spatial import ConvexHull

    return float(ConvexHull(np.asarray(points), qhull_options="QJ").volume)


def pose_accuracy(
    robot: Robot, box: Box, p_ini, *, n_interior: int = 256, certificate: bool = True, **search
) -> dict:
    """Everything the accuracy paper reports at one pose (Table 1, Fig. 10), as host numpy values:

    `dp_n` (vector, Eq. 24: the direct model of `robot` itself, whose parameters are the nominal ones the
    lengths are computed with; the box need not be centred on them), `dp_max` (Eq. 25, value and vector),
    `delta_p` (= `Delta p - Delta p_n` at the maximiser) and `delta_p_max` (the largest `|delta p|` over
    the Omega points), the maximiser `theta_star`, the vertex maximum and `gap = vertex - search` (when the
    box has at most 2^12 vertices), the Omega points and their convex-hull volume, statuses.
    """
    p_ini = jnp.asarray(p_ini, dtype=float)
    igm, dgm, search_newton, search_dogleg = _pose_functions(tuple(sorted(search.items())))
    inv = igm(robot, p_ini)
    d_n = dgm(robot, inv.lengths, inv, "newton")
    if int(d_n.status) == 1:  # compiled only when needed
        d_n = dgm(robot, inv.lengths, inv, "dogleg")
    wc = search_newton(robot, box, inv, p_ini)
    if int(wc.n_failed) > 0:  # as `worst_case_batch`: the centre by the trust-region solver
        wc_d = search_dogleg(robot, box, inv, p_ini)
        if int(wc_d.status) != 1 and int(wc_d.n_failed) <= int(wc.n_failed):
            wc = wc_d
    pts, st, _ = omega_points(robot, box, inv.lengths, inv, n_interior=n_interior)
    p_n = np.asarray(d_n.p)
    out = {
        "p_ini": np.asarray(p_ini),
        "accessible": bool(inv.accessible),
        "igm_status": int(inv.status),
        "lengths": np.asarray(inv.lengths),
        "p_n": p_n,
        "dp_n": p_n - np.asarray(p_ini),
        "dgm_status_nominal": int(d_n.status),
        "dp_max": float(wc.value),
        "dp_max_vector": np.asarray(wc.p_star) - np.asarray(p_ini),
        "delta_p": np.asarray(wc.p_star) - p_n,
        "delta_p_max": float(np.max(np.linalg.norm(pts[st != 1] - p_n, axis=1))),
        "theta_star": {k: np.asarray(v) for k, v in box.from_unit(wc.u_star).items()},
        "u_star": np.asarray(wc.u_star),
        "status_star": int(wc.status),
        "iterations": int(wc.iterations),
        "n_failed": int(wc.n_failed),
        "omega_points": pts,
        "omega_status": st,
        "omega_volume": omega_volume(pts[st != 1]),
    }
    if certificate and box.size <= 12:
        vals, _, vst = vertex_values(robot, box, inv.lengths, inv, p_ini)
        out["vertex_max"] = float(np.max(vals[vst != 1]))
        out["gap"] = out["vertex_max"] - out["dp_max"]
    return out


@functools.lru_cache(maxsize=8)
def _pose_functions(search: tuple):
    """Compiled once per search settings (and, by jit, per robot / box structure): the inverse model, the
    nominal direct model (Newton; Dogleg where it fails) and the search with either solver, with robot, box
    and pose as arguments."""
    from .statics import inverse_geometry

    kw = dict(search)
    first = kw.pop("centre_solver", None)

    def search_with(centre_solver):
        def one(robot, box, inv, p):
            return worst_case(robot, box, inv.lengths, inv, p, centre_solver=centre_solver, **kw)

        return jax.jit(one)

    return (
        jax.jit(inverse_geometry),
        jax.jit(
            lambda robot, lengths, inv, solver: direct_geometry(robot, lengths, None, inv, solver=solver),
            static_argnums=3,
        ),
        search_with(first),
        search_with("dogleg"),
    )


def _search_defaults() -> dict:
    """`worst_case`'s default search settings (from its signature)."""
    import inspect

    sig = inspect.signature(worst_case).parameters
    return {k: sig[k].default for k in ("n_random", "steps", "learning_rate", "polish", "n_screen")}


@functools.lru_cache(maxsize=16)
def _batched_search(steps, n_random, polish, centre_solver="newton"):
    def one(robot, box, inv, p, w):
        return worst_case(
            robot, box, inv.lengths, inv, p, weights=w, steps=steps, n_random=n_random, polish=polish,
            centre_solver=centre_solver,
        )

    return jax.jit(jax.vmap(one, in_axes=(None, None, 0, 0, 0)))


def worst_case_batch(
    robot: Robot,
    box: Box,
    inv: InverseGeometry,
    p_ref: np.ndarray,
    weights: np.ndarray | None = None,
    *,
    steps: int = 5,
    n_random: int = 1,
    polish: int = 2,
    bucket: int = 0,
    sharding=None,
) -> WorstCase:
    """`worst_case` over a batch (host arrays; `inv`: the inverse models, `p_ref (n, 3)`: the reference
    positions, normally `inv.p`; `weights (n, 4)`: `objective_weights` per row, default the norm), in two
    passes like `workspace.direct_batch`: every row with the Newton solver, then the rows whose search met a
    solve that did not converge (`n_failed > 0`, typically at the top edge of the workspace, where Newton
    from the inverse model does not reach the centre's equilibrium) again with the centre solved by Dogleg
    (the continuation solves stay Newton; powers of 2 rows: few compiles). The second result replaces the
    first where it converged and failed no more often. Returns host arrays."""
    from .workspace import _put, device_map

    n = len(p_ref)
    p_ref = np.asarray(p_ref, dtype=float)
    W = np.tile(np.asarray(objective_weights()), (n, 1)) if weights is None else np.asarray(weights, float)
    flat, tree = jax.tree_util.tree_flatten(inv)
    n_dev = 1 if sharding is None else sharding.mesh.devices.size

    def run(idx, size, centre_solver):
        size = -(-size // n_dev) * n_dev
        take = np.concatenate([idx, np.repeat(idx[:1], max(size - len(idx), 0))])
        fn = _batched_search(steps, n_random, polish, centre_solver)
        out = device_map(
            lambda p, w, *lv: fn(robot, box, jax.tree_util.tree_unflatten(tree, lv), p, w),
            p_ref[take],
            W[take],
            *[np.asarray(x)[take] for x in flat],
            sharding=sharding,
        )
        return jax.tree_util.tree_map(lambda x: np.asarray(x)[: len(idx)], out)

    out = run(np.arange(n), max(bucket, n), "newton")
    again = np.flatnonzero(np.asarray(out.n_failed) > 0)
    if len(again):
        retry = run(again, max(8, 1 << (len(again) - 1).bit_length()), "dogleg")
        take = (np.asarray(retry.status) != 1) & (retry.n_failed <= out.n_failed[again])
        rows = again[take]
        out = jax.tree_util.tree_map(lambda a, b: _put(a, rows, np.asarray(b)[take]), out, retry)
    return out


def worst_case_chunk(
    robot: Robot,
    box: Box,
    pts: np.ndarray,
    *,
    z_range: bool = False,
    steps: int = 5,
    n_random: int = 1,
    polish: int = 2,
    chunk: int | None = None,
) -> dict:
    """The statics map fields of `workspace.statics_chunk` plus, on the accessible poses, `dp_max_mm`
    (Eq. 25), `delta_p_mm` (`|Delta p - Delta p_n|` at the maximiser), `wc_status`, and with `z_range`
    the min and max of `Delta p_z` over the box (`dp_z_min_mm`, `dp_z_max_mm`, acc. Fig. 13)."""
    from .workspace import _buckets, batch_sharding, statics_chunk_with_inverse

    # the statics fields (IGM of the nominal robot: the commanded lengths; Delta p_n) and the inverse
    # models that warm-start the search
    res, inv_all = statics_chunk_with_inverse(robot, pts, chunk=chunk)
    n = len(pts)
    for k in ("dp_max_mm", "delta_p_mm", "dp_z_min_mm", "dp_z_max_mm"):
        res[k] = np.full(n, np.nan)
    res["wc_status"] = np.full(n, -1, dtype=np.int32)
    res["wc_failed"] = np.zeros(n, dtype=np.int32)  # solves of the norm search that did not converge
    res["dp_max_vec"] = np.full((n, 3), np.nan)
    idx = np.flatnonzero(res["accessible"])
    if len(idx) == 0:
        return res
    # every objective (the norm; with z_range also +-Delta p_z) in ONE vmapped call of one compiled search
    W = [objective_weights()] + ([objective_weights(2, 1.0), objective_weights(2, -1.0)] if z_range else [])
    k = len(idx)
    rows = np.tile(idx, len(W))
    w_rows = np.repeat(np.stack([np.asarray(w) for w in W]), k, axis=0)
    sharding = batch_sharding()
    n_dev = 1 if sharding is None else sharding.mesh.devices.size
    size = _buckets(len(rows), max((chunk or n) * len(W), len(rows)), n_dev)
    inv = jax.tree_util.tree_map(lambda x: np.asarray(x)[rows], inv_all)
    out = worst_case_batch(
        robot, box, inv, pts[rows], w_rows, steps=steps, n_random=n_random, polish=polish, bucket=size,
        sharding=sharding,
    )
    value = np.asarray(out.value)
    res["dp_max_mm"][idx] = 1e3 * value[:k]
    p_star = np.asarray(out.p_star)[:k]
    res["delta_p_mm"][idx] = 1e3 * np.linalg.norm(p_star - res["p"][idx], axis=-1)
    res["wc_status"][idx] = np.asarray(out.status)[:k]
    res["wc_failed"][idx] = np.asarray(out.n_failed)[:k]
    res["dp_max_vec"][idx] = p_star - pts[idx]
    if z_range:
        res["dp_z_max_mm"][idx] = 1e3 * value[k : 2 * k]
        res["dp_z_min_mm"][idx] = -1e3 * value[2 * k : 3 * k]
    return res
