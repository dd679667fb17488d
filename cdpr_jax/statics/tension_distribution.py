"""Tension distributions: tensions `tau` with `W tau = f` inside the window `tau_min <= tau <= tau_max`.

(Accuracy paper Eq. 10 with the tension window of Eq. 12; dynamics paper: initial tensions `T_i0` at the
static equilibrium.) `W` is the structure (wrench) matrix, n x m (n = 3 for a point mass, 6 for a rigid
body), `m >= n` cables. With the redundancy `m - n > 0` the tensions that balance `f` inside the window form
a polytope, and a *distribution* picks one point of it. `distribute_tensions(W, f, tau_min, tau_max,
method)` takes the method as a small `equinox.Module` with static fields only (hashable: a `jax.jit`
static argument and a cache key, like the solver objects of `cdpr_jax.core.solvers`); `DISTRIBUTIONS`
names one instance of each. Every method is jittable and vmappable and returns a `TensionDistribution`;
a pose where the method finds no tensions is flagged `feasible=False` and its `tau` must not be used.

- `MinNorm()` (`"min-2-norm"`, the default: the accuracy paper's Eq. 10): `min |tau|_2`. A strictly convex
  QP. Its dual is a smooth concave function of the n multipliers `lam` with `tau(lam) = clip(W^T lam,
  tau_min, tau_max)`; we solve the dual optimality condition `W clip(W^T lam) = f` by a semismooth Newton
  method with a backtracking line search on the dual objective, which is exact for any number of cables
  `m >= 3` (it terminates on the active set). The start is the unconstrained minimum-norm solution, so a
  pose whose minimum-norm tensions already lie in the window takes no iteration; an infeasible pose stops
  as soon as the multipliers are a Farkas certificate (`lam.f > max_box lam.W tau`, `FARKAS_RTOL`), where
  the unbounded dual would otherwise run to `max_iter` (the inverse model over grids that reach beyond the
  workspace: 2.3-6x faster, results at the feasible poses bit for bit unchanged). Gradients come from one
  differentiable re-solve of the KKT system on the converged active set (the iterations are not
  differentiated). `MinNorm(weights, reference)` (`"weighted-2-norm"`: `weights="window"`,
  `reference="middle"`): `min sum_i d_i (tau_i - r_i)^2`, the same solver after the change of variables
  `s_i = sqrt(d_i) (tau_i - r_i)`.
- `MinOneNorm()` (`"min-1-norm"`): `min sum_i tau_i` (tensions are non-negative: the 1-norm), an LP.
- `MinInfNorm()` (`"min-inf-norm"`): `min max_i tau_i`, the LP `min t` s.t. `tau <= t`.
- `FarFromBounds()` (`"far-from-bounds"`): the optimally safe tensions, `max t` s.t. `tau_min + t <= tau <=
  tau_max - t` (an LP); where the optimal tensions are not unique, the minimum 2-norm ones among them.
- `ClosedForm()` (`"closed-form"`, Pott et al. 2009): `tau = tau_m + W^+ (f - W tau_m)`, `tau_m` the
  window's middle; feasible only where that lies in the window.
- `ImprovedClosedForm()` (`"improved-closed-form"`, Pott 2014): the closed form, then the cable that
  violates its limits most is fixed at the limit and the closed form recomputed on the others, until the
  tensions are in the window or the redundancy is used up (then infeasible).
- `Barycentre()` (`"barycentre"`, Mikelsons et al. 2008; Gouttefarde et al. 2015): the area centroid of the
  feasible polygon in null-space coordinates, for redundancy 2 (and the midpoint of the feasible segment
  for redundancy 1); other redundancies are a `ValueError`.

The LPs are solved by a dense primal-dual interior-point method (Mehrotra's predictor-corrector, at most
`max_iter` iterations, the problem scaled to unit tensions and unit rows of `W`; each step eliminates the
tensions, whose Hessian block is diagonal, and solves the quasi-definite `(n + 1) x (n + 1)` rest by
`core.elimination.solve_symmetric`; it stops on convergence, or on a Farkas certificate of
infeasibility, often within 3-6 iterations), then polished onto the optimal vertex: the active bounds
are read off the final slacks and multipliers and the vertex is solved exactly from them, which is also
the differentiable path (gradients where the optimal vertex is unique). The tensions count as feasible
where they are in the window, balance `f` and are optimal to `GAP_RTOL` against the interior point's
dual bound. No method calls a batched LAPACK kernel under `vmap`: `MinNorm()` keeps its partial pivoting
(`core.block_arrow.pivoted_solve`, LAPACK's algorithm written in JAX), the others `core.elimination`.
Each class's `differentiable` says where its gradients hold; the methods, their sources and their
accuracy against scipy are in `docs/statics-model.md`.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float

from ..core.block_arrow import pivoted_lu, pivoted_lu_solve, pivoted_solve
from ..core.elimination import refined_solve, solve_symmetric

WINDOW_RTOL = 1e-9
"""Tensions count as inside the window within this fraction of its scale `max |tau_min|, |tau_max|` (the
methods' round-off; they are then put exactly into the window)."""


class TensionDistribution(eqx.Module):
    """What every distribution returns: the tensions `tau` (m,), N; `feasible` (tensions in the window that
    balance the wrench, found by the method; where False, `tau` is not a solution and must not be used as
    one); the `residual` `|W tau - f|`; the `iterations` taken (the method's count: Newton or
    interior-point iterations, the cables fixed by the improved closed form, the barycentre's vertices)."""

    tau: Float[Array, " m"]
    feasible: Bool[Array, ""]
    residual: Float[Array, ""]
    iterations: Array


def _as_option(x):
    """A static option: None, a name, or per-cable values as a tuple of floats (hashable)."""
    if x is None or isinstance(x, str):
        return x
    return tuple(float(v) for v in np.asarray(x, dtype=float).ravel())


def _per_cable(values: tuple, m: int, what: str):
    if len(values) != m:
        raise ValueError(f"{what}: {len(values)} values for {m} cables")
    return jnp.asarray(values)


class Distribution(eqx.Module):
    """A tension distribution method: `solve(W, f, tau_min, tau_max)` returns a `TensionDistribution`
    (see the module docstring). Subclasses hold static fields only, so that an instance is hashable (a
    `jax.jit` static argument); `differentiable` says where its gradients hold."""

    differentiable: ClassVar[str] = ""

    def solve(self, W, f, tau_min, tau_max) -> TensionDistribution:
        raise NotImplementedError


class MinNorm(Distribution):
    """Minimum (weighted) 2-norm in the window: `min sum_i d_i (tau_i - r_i)^2` s.t. `W tau = f`,
    `tau_min <= tau <= tau_max` (dual semismooth Newton, exact active set; module docstring).

    `weights` (`d`): None (all 1), `"window"` (`1 / (tau_max - tau_min)^2`: each cable measured in its own
    window) or m positive numbers; `reference` (`r`): None (0: the minimum norm), `"middle"` (the window's
    middle, `(tau_min + tau_max) / 2`) or m numbers. `MinNorm()` is the default distribution, bit-for-bit
    the earlier `distribute_tensions`; any other option solves without LAPACK (`core.elimination`).
    `max_iter`: the most Newton iterations; `tol`: their stopping test `|W tau - f| <= tol max(|f|, 1)`."""

    weights: None | str | tuple[float, ...] = eqx.field(static=True, default=None, converter=_as_option)
    reference: None | str | tuple[float, ...] = eqx.field(static=True, default=None, converter=_as_option)
    max_iter: int = eqx.field(static=True, default=50)
    tol: float = eqx.field(static=True, default=1e-10)
    differentiable: ClassVar[str] = (
        "yes (implicit re-solve of the KKT system on the converged active set; piecewise across active-set "
        "changes)")

    def __check_init__(self):
        if isinstance(self.weights, str) and self.weights != "window":
            raise ValueError(f"MinNorm weights: None, 'window' or per-cable values, not {self.weights!r}")
        if isinstance(self.weights, tuple) and not (self.weights and min(self.weights) > 0):
            raise ValueError("MinNorm weights must be positive")
        if isinstance(self.reference, str) and self.reference != "middle":
            raise ValueError(f"MinNorm reference: None, 'middle' or per-cable values, not {self.reference!r}")

    def solve(self, W, f, tau_min, tau_max) -> TensionDistribution:
        if self.weights is None and self.reference is None:
            return _min_norm(W, f, tau_min, tau_max, self.max_iter, self.tol, lapack=True)
        m = W.shape[1]
        lo, hi = tau_min, tau_max
        if self.weights is None:
            d = jnp.ones(m, W.dtype)
        elif self.weights == "window":
            width = hi - lo
            d = 1.0 / jnp.maximum(width, 1e-12 * jnp.max(jnp.abs(width)) + 1e-300) ** 2
        else:
            d = _per_cable(self.weights, m, "MinNorm weights")
        if self.reference is None:
            r = jnp.zeros(m, W.dtype)
        elif self.reference == "middle":
            r = 0.5 * (lo + hi)
        else:
            r = _per_cable(self.reference, m, "MinNorm reference")
        q = jnp.sqrt(d)
        td = _min_norm(W / q, f - W @ r, (lo - r) * q, (hi - r) * q, self.max_iter, self.tol, lapack=False)
        return _finish(W, f, lo, hi, r + td.tau / q, td.feasible, td.iterations)


class MinOneNorm(Distribution):
    """Minimum 1-norm: `min sum_i c_i tau_i` s.t. `W tau = f`, `tau_min <= tau <= tau_max` (an LP; with
    non-negative tensions, `c = 1` is the 1-norm). `weights`: `c` (None: all 1). Interior point, then the
    optimal vertex solved exactly from its active bounds (module docstring); where the optimum is not unique,
    a point of the optimal face (near its analytic centre). `max_iter`, `tol`: the interior-point method's
    budget and its (scaled) stopping test."""

    weights: None | tuple[float, ...] = eqx.field(static=True, default=None, converter=_as_option)
    max_iter: int = eqx.field(static=True, default=40)
    tol: float = eqx.field(static=True, default=1e-10)
    differentiable: ClassVar[str] = "piecewise: where the optimal vertex is unique (its active bounds fixed)"

    def solve(self, W, f, tau_min, tau_max) -> TensionDistribution:
        m = W.shape[1]
        c = (jnp.ones(m, W.dtype) if self.weights is None
             else _per_cable(self.weights, m, "MinOneNorm weights"))
        c = c / jnp.max(jnp.abs(c))
        h = jnp.stack([-tau_min, tau_max])
        tau0 = 0.5 * (tau_min + tau_max)
        out = _solve_lp(W, f, tau_min, tau_max, c, 0.0, (-1.0, 1.0), (0.0, 0.0), h, tau0, None,
                        self.max_iter, self.tol)
        return out.td


class MinInfNorm(Distribution):
    """Minimum infinity-norm: `min t` s.t. `tau_i <= t`, `W tau = f`, `tau_min <= tau <= tau_max` (an LP
    in `(tau, t)`; tensions are non-negative, so `t = max_i tau_i = |tau|_inf`). Solved as `MinOneNorm`."""

    max_iter: int = eqx.field(static=True, default=40)
    tol: float = eqx.field(static=True, default=1e-10)
    differentiable: ClassVar[str] = "piecewise: where the optimal vertex is unique (its active bounds fixed)"

    def solve(self, W, f, tau_min, tau_max) -> TensionDistribution:
        m = W.shape[1]
        h = jnp.stack([-tau_min, tau_max, jnp.zeros_like(tau_max)])
        tau0 = 0.5 * (tau_min + tau_max)
        t0 = jnp.max(tau_max) + 0.5 * jnp.max(tau_max - tau_min)
        out = _solve_lp(W, f, tau_min, tau_max, jnp.zeros(m, W.dtype), 1.0, (-1.0, 1.0, 1.0),
                        (0.0, 0.0, -1.0), h, tau0, t0, self.max_iter, self.tol)
        return out.td


class FarFromBounds(Distribution):
    """Optimally safe tensions (Borgstrom et al. 2009): the largest margin `t` to both limits, `max t` s.t.
    `tau_min + t <= tau <= tau_max - t`, `W tau = f` (an LP in `(tau, t)`, always feasible for some `t`: the
    pose is feasible where `t >= 0`). Where the optimal tensions are not unique (an optimal face), the
    minimum 2-norm ones among them (`tie_break`: the minimum-norm distribution in the window shrunk by
    `t`)."""

    tie_break: bool = eqx.field(static=True, default=True)
    max_iter: int = eqx.field(static=True, default=40)
    tol: float = eqx.field(static=True, default=1e-10)
    differentiable: ClassVar[str] = (
        "piecewise: where the optimal vertex is unique, and through the tie-break's minimum-norm solve")

    def solve(self, W, f, tau_min, tau_max) -> TensionDistribution:
        m, n = W.shape[1], W.shape[0]
        h = jnp.stack([-tau_min, tau_max])
        tau0 = 0.5 * (tau_min + tau_max)
        out = _solve_lp(W, f, tau_min, tau_max, jnp.zeros(m, W.dtype), -1.0, (-1.0, 1.0), (1.0, 1.0), h, tau0,
                        jnp.zeros((), W.dtype), self.max_iter, self.tol)
        if not self.tie_break:
            return out.td
        # a face, not a vertex: more unknowns than equations in the polish (W of full rank n)
        tied = out.unknowns > n
        scale = jnp.maximum(jnp.max(jnp.abs(tau_min)), jnp.max(jnp.abs(tau_max)))
        t = out.t - 1e-12 * scale  # a hair inside the optimal face: the polish's t is exact to round-off
        qp = _min_norm(W, f, tau_min + t, tau_max - t, 50, 1e-10, lapack=False)
        margin = jnp.min(jnp.minimum(qp.tau - tau_min, tau_max - qp.tau))
        use = tied & out.td.feasible & qp.feasible & (margin >= out.t - WINDOW_RTOL * scale)
        tau = jnp.where(use, qp.tau, out.td.tau)
        return _finish(W, f, tau_min, tau_max, tau, out.td.feasible,
                       out.td.iterations + jnp.where(use, qp.iterations, 0))


class ClosedForm(Distribution):
    """Pott's closed form (Pott, Bruckmann, Mikelsons 2009): `tau = tau_m + W^+ (f - W tau_m)` with `tau_m =
    (tau_min + tau_max) / 2`, the minimum of `|tau - tau_m|_2` on `W tau = f` without the window; feasible
    only where it lies in the window (often not, near the workspace's border)."""

    differentiable: ClassVar[str] = "yes (smooth; meaningful where feasible)"

    def solve(self, W, f, tau_min, tau_max) -> TensionDistribution:
        tm = 0.5 * (tau_min + tau_max)
        tau = tm + _pinv_apply(W, f - W @ tm)
        return _finish(W, f, tau_min, tau_max, tau, jnp.asarray(True), jnp.asarray(0, jnp.int32))


class ImprovedClosedForm(Distribution):
    """Pott's improved closed form (Pott 2014): the closed form; while a tension is outside the window and
    redundancy is left, the cable that violates its limits most is fixed at that limit and the closed form
    recomputed for the others with the wrench less that cable's; infeasible where a tension is still out
    when `n` cables are left. At most `m - n + 1` closed forms; `iterations`: the cables fixed."""

    differentiable: ClassVar[str] = "piecewise: with the fixed cables held (smooth between changes of them)"

    def solve(self, W, f, tau_min, tau_max) -> TensionDistribution:
        n, m = W.shape
        W0, f0, lo0, hi0 = (jax.lax.stop_gradient(x) for x in (W, f, tau_min, tau_max))
        tm0 = 0.5 * (lo0 + hi0)
        tol = WINDOW_RTOL * jnp.maximum(jnp.max(jnp.abs(lo0)), jnp.max(jnp.abs(hi0)))

        def body(_, state):
            free, at_lo, done = state
            tau = _reduced_closed_form(W0, f0, lo0, hi0, tm0, free, at_lo)
            below, above = lo0 - tau, tau - hi0
            v = jnp.where(free, jnp.maximum(below, above), -jnp.inf)
            worst = jnp.argmax(v)
            ok = v[worst] <= tol
            fix = (jnp.arange(m) == worst) & ~ok & (jnp.sum(free) > n) & ~done
            done = done | ok | (jnp.sum(free) <= n)
            return free & ~fix, jnp.where(fix, below > above, at_lo), done

        start = (jnp.ones(m, bool), jnp.zeros(m, bool), jnp.asarray(False))
        free, at_lo, _ = jax.lax.fori_loop(0, m - n + 1, body, start)
        tm = 0.5 * (tau_min + tau_max)
        tau = _reduced_closed_form(W, f, tau_min, tau_max, tm, free, at_lo)
        return _finish(W, f, tau_min, tau_max, tau, jnp.asarray(True), jnp.sum(~free).astype(jnp.int32))


class Barycentre(Distribution):
    """The barycentre of the feasible tensions (Mikelsons et al. 2008; for redundancy 2, Gouttefarde et al.
    2015): with `tau = tau_p + N lam` (`tau_p` the closed form, `N` a basis of `W`'s null space, `W` of full
    rank n), the window is a polygon in `lam` (redundancy `m - n = 2`) whose vertices are the feasible
    intersections of two cables' limit lines; the result is its area centroid. Redundancy 1: the midpoint of
    the feasible segment; 0: the unique tensions. Other redundancies raise a `ValueError` (the vertices of a
    polytope of dimension 3 or more are not enumerated)."""

    differentiable: ClassVar[str] = "piecewise: with the polygon's vertex set held"

    def solve(self, W, f, tau_min, tau_max) -> TensionDistribution:
        n, m = W.shape
        r = m - n
        if r < 0 or r > 2:
            raise ValueError(
                f"Barycentre: redundancy m - n = {m} - {n} = {r}; the barycentre is implemented for "
                "redundancy 0, 1 and 2 (a polygon): choose another distribution")
        tm = 0.5 * (tau_min + tau_max)
        tp = tm + _pinv_apply(W, f - W @ tm)
        if r == 0:
            return _finish(W, f, tau_min, tau_max, tp, jnp.asarray(True), jnp.asarray(0, jnp.int32))
        N = _null_basis(W, r)
        lo, hi = tau_min - tp, tau_max - tp  # bounds on N lam
        scale = jnp.maximum(jnp.max(jnp.abs(tau_min)), jnp.max(jnp.abs(tau_max)))
        tol = WINDOW_RTOL * scale
        if r == 1:
            a = N[:, 0]
            pos, neg = a > 1e-12, a < -1e-12
            safe = jnp.where(pos | neg, a, 1.0)
            lower = jnp.where(pos, lo / safe, jnp.where(neg, hi / safe, -jnp.inf))
            upper = jnp.where(pos, hi / safe, jnp.where(neg, lo / safe, jnp.inf))
            flat_ok = jnp.all(jnp.where(pos | neg, True, (lo <= tol) & (hi >= -tol)))
            lam_lo, lam_hi = jnp.max(lower), jnp.min(upper)
            ok = flat_ok & (lam_lo <= lam_hi + tol)
            lam = jnp.where(ok, 0.5 * (lam_lo + lam_hi), 0.0)[None]
            return _finish(W, f, tau_min, tau_max, tp + N @ lam, ok, jnp.asarray(0, jnp.int32))
        lam, count = _polygon_centroid(N, lo, hi, tol)
        return _finish(W, f, tau_min, tau_max, tp + N @ lam, count > 0, count)


MIN_NORM = MinNorm()
"""The default distribution: the minimum 2-norm in the window (the accuracy paper's Eq. 10)."""

DISTRIBUTIONS: dict[str, Distribution] = {
    "min-2-norm": MIN_NORM,
    "weighted-2-norm": MinNorm(weights="window", reference="middle"),
    "min-1-norm": MinOneNorm(),
    "min-inf-norm": MinInfNorm(),
    "closed-form": ClosedForm(),
    "improved-closed-form": ImprovedClosedForm(),
    "barycentre": Barycentre(),
    "far-from-bounds": FarFromBounds(),
}
"""The distributions by name (the command line's `--distribution NAME`, a robot file's
`cable.tension_distribution`, `Robot.with_distribution(name)`): one instance each, with its
default settings. `"weighted-2-norm"` is `MinNorm(weights="window", reference="middle")`: `min sum_i ((tau_i
- tau_m,i) / (tau_max,i - tau_min,i))^2`, each cable's distance to its window's middle `tau_m` in units of
its window (with equal windows the closed form's objective, kept in the window)."""


def get_distribution(method: Distribution | str) -> Distribution:
    """The distribution `method` names (a key of `DISTRIBUTIONS`), or `method` itself.

    Parameters:

    - `method`: a `Distribution` or a name of `DISTRIBUTIONS`.

    Returns:

    - `Distribution`: the method object."""
    if isinstance(method, Distribution):
        return method
    try:
        return DISTRIBUTIONS[method]
    except (KeyError, TypeError):
        names = ", ".join(DISTRIBUTIONS)
        raise ValueError(f"unknown tension distribution {method!r}; one of {names}") from None


def robot_distribution(robot) -> Distribution:
    """The distribution a robot's models use: its `Robot.distribution` (a name of `DISTRIBUTIONS` or a
    `Distribution`, validated here: anything else is a `ValueError`), `MinNorm()` where it is None.

    Parameters:

    - `robot`: the `Robot` (`Robot.with_distribution` sets its distribution).

    Returns:

    - `Distribution`: the method object (the default `MIN_NORM` itself for None)."""
    d = robot.distribution
    return MIN_NORM if d is None else get_distribution(d)


# one compiled program for a concrete call (`jax.jit`), not one per operation
@functools.partial(jax.jit, static_argnames=("method", "max_iter", "tol"))
def distribute_tensions(
    W: Float[Array, "n m"],
    f: Float[Array, " n"],
    tau_min: Float[Array, " m"],
    tau_max: Float[Array, " m"],
    method: Distribution | str = MIN_NORM,
    *,
    max_iter: int | None = None,
    tol: float | None = None,
) -> TensionDistribution:
    """Tensions with `W tau = f` inside the window by the distribution `method` (see the module docstring).

    Parameters:

    - `W`: the structure (wrench) matrix (n, m): column `i` the wrench of a unit tension in cable `i`
      (n = 3 for a point-mass platform, 6 for a rigid body), any m >= n.
    - `f`: the wrench the cables must balance (n,), N (and N m).
    - `tau_min`, `tau_max`: the tension window (m,), N.
    - `method`: the distribution, a `Distribution` object or a name of `DISTRIBUTIONS` (static; default
      `MinNorm()`, the minimum 2-norm: the accuracy paper's Eq. 10).
    - `max_iter`, `tol`: if given, replace the method's own `max_iter` / `tol` (`MinNorm`: the most
      semismooth Newton iterations, default 50, and the stopping test `|W tau - f| <= tol * max(|f|, 1)`,
      default 1e-10); a `ValueError` for a method without them.

    Returns:

    - `TensionDistribution`: the tensions `tau` (m,), N; `feasible` (tensions in the window that balance
      `f`, to `1e-8 max(|f|, 1)`; where False, `tau` is not a solution and must not be used as one), the
      `residual` `|W tau - f|` (N) and the `iterations` taken."""
    method = get_distribution(method)
    for name, value in (("max_iter", max_iter), ("tol", tol)):
        if value is not None:
            if not hasattr(method, name):
                raise ValueError(f"{type(method).__name__} has no {name}")
            method = dataclasses.replace(method, **{name: value})
    return method.solve(W, f, tau_min, tau_max)


def _finish(W, f, tau_min, tau_max, tau, ok, iterations) -> TensionDistribution:
    """The common end: `tau` put exactly into the window where it is within `WINDOW_RTOL` of it, and
    `feasible` where `ok`, inside the window and `|W tau - f| <= 1e-8 max(|f|, 1)`; elsewhere `tau` is
    clipped into the window (finite, flagged)."""
    scale = jnp.maximum(jnp.max(jnp.abs(tau_min)), jnp.max(jnp.abs(tau_max)))
    tol = WINDOW_RTOL * scale
    finite = jnp.all(jnp.isfinite(tau))
    inside = jnp.all(tau >= tau_min - tol) & jnp.all(tau <= tau_max + tol)
    into = jnp.where(tau < tau_min, tau_min, jnp.where(tau > tau_max, tau_max, tau))
    r = jnp.linalg.norm(W @ into - f)
    feasible = ok & finite & inside & (r <= 1e-8 * jnp.maximum(jnp.linalg.norm(f), 1.0))
    tau = jnp.where(feasible, into, jnp.clip(jnp.nan_to_num(tau), tau_min, tau_max))
    return TensionDistribution(tau=tau, feasible=feasible, residual=jnp.linalg.norm(W @ tau - f),
                               iterations=jnp.asarray(iterations))


def _pinv_apply(W, r):
    """`W^+ r = W^T (W W^T)^-1 r` without LAPACK (a consistent solution where `W` has less than full rank)."""
    return W.T @ refined_solve(W @ W.T, r, _ridge(W), steps=2)


def _reduced_closed_form(W, f, lo, hi, tm, free, at_lo):
    """The closed form on the `free` cables, the others fixed at `lo` (`at_lo`) or `hi`."""
    fixed = jnp.where(at_lo, lo, hi)
    Wf = W * free
    r = f - W @ jnp.where(free, tm, fixed)
    tau = tm + Wf.T @ refined_solve(Wf @ W.T, r, _ridge(W), steps=2)
    return jnp.where(free, tau, fixed)


def _null_basis(W, r: int):
    """An orthonormal basis (m, r) of `W`'s null space: the columns of the projector `I - W^+ W`, the
    largest first, by Gram-Schmidt (the choice held constant for the gradients)."""
    m = W.shape[1]
    P = jnp.eye(m, dtype=W.dtype) - _pinv_apply(W, W)
    cols = []
    for _ in range(r):
        for q in cols:
            P = P - jnp.outer(q, q @ P)
        norms = jnp.sum(P * P, axis=0)
        pick = jax.lax.stop_gradient(jnp.arange(m) == jnp.argmax(norms)).astype(W.dtype)
        v = P @ pick
        cols.append(v / jnp.linalg.norm(v))
    return jnp.stack(cols, axis=1)


def _polygon_centroid(N, lo, hi, tol):
    """The area centroid of the polygon `lo <= N lam <= hi` (N: (m, 2)) and its vertex count (0: empty):
    every intersection of two cables' limit lines, those inside every limit (within `tol`) ordered by angle
    about their mean, the shoelace formula; a polygon of (nearly) no area gives the vertices' mean."""
    m = N.shape[0]
    A = jnp.concatenate([N, N])  # the 2 m limit lines A_j . lam = B_j
    B = jnp.concatenate([lo, hi])
    jj, kk = (np.array(x) for x in zip(*[(j, k) for j in range(2 * m) for k in range(j + 1, 2 * m)
                                          if j % m != k % m], strict=True))
    Aj, Ak, Bj, Bk = A[jj], A[kk], B[jj], B[kk]
    det = Aj[:, 0] * Ak[:, 1] - Aj[:, 1] * Ak[:, 0]
    regular = jnp.abs(det) > 1e-12 * jnp.linalg.norm(Aj, axis=1) * jnp.linalg.norm(Ak, axis=1)
    det = jnp.where(regular, det, 1.0)
    V = jnp.stack([Bj * Ak[:, 1] - Bk * Aj[:, 1], Aj[:, 0] * Bk - Ak[:, 0] * Bj], axis=1) / det[:, None]
    NV = V @ N.T
    inside = regular & jnp.all(NV >= lo - tol, axis=1) & jnp.all(NV <= hi + tol, axis=1)
    inside = jax.lax.stop_gradient(inside)
    V = jnp.where(inside[:, None], V, 0.0)
    count = jnp.sum(inside)
    mean = jnp.sum(V, axis=0) / jnp.maximum(count, 1)
    D = jnp.where(inside[:, None], V - mean, 0.0)
    angle = jnp.where(inside, jnp.arctan2(D[:, 1], D[:, 0]), 10.0)
    order = jax.lax.stop_gradient(jnp.argsort(angle))
    D = D[order]
    k = jnp.arange(D.shape[0])
    nxt = jnp.where(k + 1 < count, k + 1, 0)
    E = D[nxt]
    cross = jnp.where(k < count, D[:, 0] * E[:, 1] - D[:, 1] * E[:, 0], 0.0)
    area = 0.5 * jnp.sum(cross)
    spread = jnp.max(jnp.sum(D * D, axis=1))
    flat = jax.lax.stop_gradient(jnp.abs(area) <= 1e-12 * spread)
    centre = jnp.sum((D + E) * cross[:, None], axis=0) / (6.0 * jnp.where(flat, 1.0, area))
    return mean + jnp.where(flat, 0.0, centre), count


def _min_norm(W, f, tau_min, tau_max, max_iter, tol, lapack) -> TensionDistribution:
    """The minimum-norm distribution (module docstring); `lapack`: the linear solves by partial pivoting
    (`block_arrow.pivoted_solve`, the default distribution's) or `core.elimination`'s symmetric ones."""
    W0, f0, lo0, hi0 = (jax.lax.stop_gradient(x) for x in (W, f, tau_min, tau_max))
    lam, k = _dual_newton(W0, f0, lo0, hi0, max_iter, tol, lapack)
    # Differentiable re-solve on the converged active set (implicit function theorem of the KKT system):
    # the loop itself is not differentiated.
    s = W0.T @ lam
    free = jax.lax.stop_gradient((s > lo0) & (s < hi0))
    fixed = jnp.where(s <= lo0, tau_min, tau_max)
    scale = jnp.maximum(jnp.linalg.norm(f0), 1.0)
    # the free cables' tensions `W_f^T lam_f` with `(W_f W_f^T) lam_f = f - W tau_fixed`, consistent once the
    # loop has converged; `W_f W_f^T` is singular where fewer than n cables are free or W has less than full
    # rank (a rigid body with every B_i = 0: the moment rows vanish), so it is solved with a tiny
    # regularisation and two refinement steps (exact to round-off on the consistent system: the tensions
    # are unique even where the multipliers are not)
    Wf = W * free
    lam_f = _refined_solve(Wf @ W.T, f - W @ jnp.where(free, 0.0, fixed), _ridge(W0), steps=2, lapack=lapack)
    tau = jnp.where(free, W.T @ lam_f, fixed)
    converged = jnp.linalg.norm(W0 @ jnp.clip(W0.T @ lam, lo0, hi0) - f0) <= tol * scale
    tau = jnp.where(converged & jnp.all(jnp.isfinite(tau)), tau, jnp.clip(W.T @ lam, tau_min, tau_max))
    r = jnp.linalg.norm(W @ tau - f)
    return TensionDistribution(tau=tau, feasible=r <= 1e-8 * scale, residual=r, iterations=k)


def _solve(J, b, lapack: bool):
    """`J^-1 b`: partial pivoting (`lapack`: the minimum-norm default's historic path, LAPACK's algorithm
    written in JAX, `block_arrow.pivoted_solve`) or the no-pivot symmetric elimination."""
    return pivoted_solve(J, b[:, None])[:, 0] if lapack else solve_symmetric(J, b)


def _refined_solve(G, rhs, ridge, steps: int, lapack: bool = True):
    """`G x = rhs` by `(G + ridge I)` and `steps` refinement steps: `G`'s own solution to round-off where it
    is regular, and a consistent one where it is singular (the zero directions take nothing). `lapack`:
    one factorisation by partial pivoting, without LAPACK's call (`core.block_arrow.pivoted_lu`: its
    batched kernels hang the CPU runtime with several host devices); else `core.elimination`'s."""
    if not lapack:
        return refined_solve(G, rhs, ridge, steps)
    F = pivoted_lu(G + ridge * jnp.eye(G.shape[0], dtype=G.dtype))
    x = pivoted_lu_solve(F, rhs[:, None])[:, 0]
    for _ in range(steps):
        x = x + pivoted_lu_solve(F, (rhs - G @ x)[:, None])[:, 0]
    return x


def _ridge(W):
    """A regularisation far below `W W^T`'s eigenvalues (1e-12 of their mean): it only lifts the zero ones."""
    n = W.shape[0]
    return 1e-12 * jnp.trace(W @ W.T) / n + 1e-300


FARKAS_RTOL = 1e-9
"""The minimum-norm dual Newton stops where its multipliers certify infeasibility (Farkas) by more than
this fraction of `|lam|` times the problem's size `|f| + sum_i max(|tau_min|, |tau_max|) |w_i|`."""


def _dual_newton(W, f, tau_min, tau_max, max_iter, tol, lapack: bool = True):
    """Semismooth Newton on `W clip(W^T lam) = f` with a backtracking line search on the dual."""
    n = W.shape[0]
    scale = jnp.maximum(jnp.linalg.norm(f), 1.0)
    eye = jnp.eye(n)
    reg = 1e-6 * jnp.trace(W @ W.T) / n

    def tau_of(lam):
        return jnp.clip(W.T @ lam, tau_min, tau_max)

    def dual(lam):  # minus the concave dual: -(min over the box of 1/2|tau|^2 - lam.(W tau - f))
        t = tau_of(lam)
        return -(0.5 * t @ t - lam @ (W @ t - f))

    def res(lam):
        return W @ tau_of(lam) - f

    def body(carry):
        lam, k = carry
        s = W.T @ lam
        free = ((s > tau_min) & (s < tau_max)).astype(W.dtype)
        # Levenberg-style regularisation when fewer than n cables are free (J is then singular)
        J = (W * free) @ W.T + jnp.where(jnp.sum(free) < n, reg, 1e-14 * reg) * eye
        step = _solve(J, -res(lam), lapack)
        q0 = dual(lam)

        def ls_cond(c):
            a, _ = c
            return (dual(lam + a * step) > q0 + 1e-14 * jnp.abs(q0)) & (a > 1e-8)

        a, _ = jax.lax.while_loop(ls_cond, lambda c: (0.5 * c[0], c[1]), (1.0, 0))
        return lam + a * step, k + 1

    size = jnp.linalg.norm(f) + jnp.sum(jnp.maximum(jnp.abs(tau_min), jnp.abs(tau_max))
                                        * jnp.linalg.norm(W, axis=0))

    def certified_infeasible(lam):
        # Farkas: lam.f > max over the box of lam.W tau proves that no tensions in the window balance f
        # (for a feasible f = W tau*, lam.f = (W^T lam).tau* never exceeds that maximum), so the dual
        # ascent, unbounded there, can stop
        s = W.T @ lam
        gap = lam @ f - jnp.sum(jnp.maximum(s * tau_min, s * tau_max))
        return gap > FARKAS_RTOL * jnp.linalg.norm(lam) * size

    def cond(carry):
        lam, k = carry
        return (jnp.linalg.norm(res(lam)) > tol * scale) & (k < max_iter) & ~certified_infeasible(lam)

    lam0 = _refined_solve(W @ W.T, f, _ridge(W), steps=1, lapack=lapack)
    return jax.lax.while_loop(cond, body, (lam0, 0))


# ---------------------------------------------------------------------------------------------------------
# The LPs: `min c.tau + c_t t` s.t. `W tau = f` and rows `sig_r tau_i + gam_r t <= h_ri` (r = 1..R per cable)


GAP_RTOL = 1e-8
"""An LP's tensions count as optimal where their objective is within this (relative, on the problem scaled
to unit tensions) of the interior point's dual bound; the interior point itself stops at `tol`."""


class _LP(eqx.Module):
    td: TensionDistribution
    t: Float[Array, ""]
    unknowns: Array  # unknowns of the polish (free tensions, and t where it is not fixed)


def _solve_lp(W, f, tau_min, tau_max, c, c_t, sig, gam, h, tau0, t0, max_iter, tol) -> _LP:
    """The LP by the interior-point method (`_ipm`, on the problem scaled to unit tensions and unit rows of
    `W`), polished onto its optimal vertex (`_polish`); `t0` None: no variable `t`."""
    has_t = t0 is not None
    n, m = W.shape
    sg = jax.lax.stop_gradient
    W0, f0, h0, lo0, hi0 = (sg(x) for x in (W, f, h, tau_min, tau_max))
    rn = jnp.linalg.norm(W0, axis=1)
    rn = jnp.where(rn > 0, rn, 1.0)
    S = jnp.maximum(jnp.max(jnp.abs(h0)), 1e-300)
    Wn0, fn0 = W0 / rn[:, None], f0 / rn
    tau_i, t_i, y, z, s, k = _ipm(
        Wn0, fn0 / S, c, c_t, sig, gam, h0 / S, sg(tau0) / S, (sg(t0) / S) if has_t else None, max_iter, tol)
    tau_i, t_i = tau_i * S, t_i * S
    active = sg(s < z)
    tau_p, t_p, unknowns = _polish(W / rn[:, None], f / rn, sig, gam, h, tau_i, t_i, active, z, has_t)
    sig_a, gam_a = jnp.asarray(sig)[:, None], jnp.asarray(gam)[:, None]

    tol_t = WINDOW_RTOL * S
    scale_f = jnp.maximum(jnp.linalg.norm(fn0), 1e-300)
    # optimal within GAP_RTOL: the objective against the interior point's dual bound (weak duality, the
    # dual residual `r` paid for by any point of the scaled window, |tau_i| <= 1 and |t| <= 1)
    r = jnp.maximum(jnp.max(jnp.abs(c + Wn0.T @ y + jnp.sum(sig_a * z, axis=0))),
                    jnp.abs(c_t + jnp.sum(gam_a * z)) if has_t else 0.0)
    bound = -(fn0 / S) @ y - jnp.sum(h0 / S * z) - (m + 1) * r

    def optimal(tau, t):
        obj = (c @ tau + c_t * t) / S
        return obj - bound <= GAP_RTOL * (1.0 + jnp.abs(obj))

    tau_q, t_q = sg(tau_p), sg(t_p)
    use = (jnp.all(jnp.isfinite(tau_q)) & jnp.isfinite(t_q)
           & (jnp.max(sig_a * tau_q + gam_a * t_q - h0) <= tol_t)
           & (jnp.linalg.norm((W0 @ tau_q - f0) / rn) <= 1e-9 * scale_f) & optimal(tau_q, t_q))
    tau = jnp.where(use, tau_p, tau_i)
    t = jnp.where(use, t_p, t_i)
    certified = use | optimal(tau_i, t_i)  # else the interior point itself, where it is close enough
    td = _finish(W, f, tau_min, tau_max, tau, certified, k)
    return _LP(td=td, t=t, unknowns=jnp.where(use, unknowns, 0))


def _ipm(Wn, fn, c, c_t, sig, gam, h, tau0, t0, max_iter, tol):
    """Mehrotra's predictor-corrector for the scaled LP (module section above), from `tau0` (and `t0`), unit
    multipliers, and slacks of at least 1e-2. Each Newton system is reduced to `(n + 1) x (n + 1)` (`n`
    without `t`): the tensions' block `sum_r z_r / s_r` is diagonal. Stops where the residuals and the mean
    complementarity `mu = s.z / (R m)` are below `tol`, where `mu` is below `1e-4 tol` (the residuals
    stalled on round-off: an ill-conditioned `W`), on a Farkas certificate of infeasibility, or on a step
    that is not finite. Returns `(tau, t, y, z, s, iterations)`."""
    has_t = t0 is not None
    n, m = Wn.shape
    R = h.shape[0]
    sig_a, gam_a = jnp.asarray(sig, Wn.dtype)[:, None], jnp.asarray(gam, Wn.dtype)[:, None]
    cmax = jnp.maximum(jnp.max(jnp.abs(c)), abs(c_t))
    t0 = jnp.zeros((), Wn.dtype) if t0 is None else t0
    s0 = jnp.maximum(h - (sig_a * tau0 + gam_a * t0), 1e-2)
    z0 = jnp.ones_like(s0)
    y0 = jnp.zeros(n, Wn.dtype)

    def residuals(x):
        tau, t, y, z, s = x
        r_tau = c + Wn.T @ y + jnp.sum(sig_a * z, axis=0)
        r_t = c_t + jnp.sum(gam_a * z)
        r_p = Wn @ tau - fn
        r_g = sig_a * tau + gam_a * t + s - h
        return r_tau, r_t, r_p, r_g

    def system(x):  # the reduced Newton matrix and its inverse (one elimination for both directions)
        z, s = x[3], x[4]
        D = z / s
        d = jnp.sum(D, axis=0)
        Kyy = (Wn / d) @ Wn.T
        Kyy = Kyy + (1e-14 * jnp.trace(Kyy) / n + 1e-300) * jnp.eye(n, dtype=Wn.dtype)
        if has_t:
            e = jnp.sum(sig_a * gam_a * D, axis=0)
            w = Wn @ (e / d)
            # e.(e / d) - sum gam^2 D without cancellation: per cable, minus (Lagrange's identity)
            # sum over pairs of rows D_r D_r' (sig_r gam_r - sig_r' gam_r')^2 / d
            sg_ = [sig[r] * gam[r] for r in range(R)]
            pairs = [(a, b) for a in range(R) for b in range(a + 1, R) if sg_[a] != sg_[b]]
            kappa = -sum(jnp.sum(D[a] * D[b] / d) * (sg_[a] - sg_[b]) ** 2 for a, b in pairs)
            # the SPD block first, t last: no pivoting, and the last pivot kappa - w.Kyy^-1 w < 0 has no
            # cancellation
            K = jnp.concatenate([jnp.concatenate([Kyy, w[:, None]], axis=1),
                                 jnp.concatenate([w, kappa[None]])[None, :]])
        else:
            e, K = None, Kyy
        return D, d, e, K, solve_symmetric(K, jnp.eye(K.shape[0], dtype=K.dtype))

    def direction(x, sysm, res, r_c):
        z, s = x[3], x[4]
        D, d, e, K, Kinv = sysm
        r_tau, r_t, r_p, r_g = res
        q = (r_c + z * r_g) / s
        b_tau = -r_tau - jnp.sum(sig_a * q, axis=0)
        u = b_tau / d
        if has_t:
            b_t = -r_t - jnp.sum(gam_a * q)
            rhs = jnp.concatenate([Wn @ u + r_p, (e @ u - b_t)[None]])
        else:
            rhs = Wn @ u + r_p
        sol = Kinv @ rhs
        sol = sol + Kinv @ (rhs - K @ sol)  # a refinement step: the inverse of an ill-conditioned K
        if has_t:
            dy, dt = sol[:n], sol[n]
            dtau = u - (Wn.T @ dy) / d - (e / d) * dt
        else:
            dt, dy = jnp.zeros((), Wn.dtype), sol
            dtau = u - (Wn.T @ dy) / d
        ds = -r_g - (sig_a * dtau + gam_a * dt)
        dz = q + D * (sig_a * dtau + gam_a * dt)
        return dtau, dt, dy, dz, ds

    def longest(v, dv):
        neg = dv < 0
        return jnp.min(jnp.where(neg, -v / jnp.where(neg, dv, -1.0), jnp.inf))

    def status(x, res):
        """`(converged, infeasible)`; infeasible: a Farkas certificate, multipliers with `W^T y + G^T z` (the
        defect) nearly 0 and `f.y + h.z < 0` beyond what any point of the window (scaled tensions
        `|tau_i| <= 1`, `|t| <= 1`) could make up."""
        r_tau, r_t, r_p, r_g = res
        y, z, s = x[2], x[3], x[4]
        mu = jnp.sum(z * s) / (R * m)
        primal = jnp.maximum(jnp.max(jnp.abs(r_p)), jnp.max(jnp.abs(r_g)))
        dual = jnp.maximum(jnp.max(jnp.abs(r_tau)), jnp.abs(r_t) if has_t else 0.0)
        converged = ((primal <= tol) & (dual <= tol * (1.0 + cmax)) & (mu <= tol)) | (mu <= 1e-4 * tol)
        defect = jnp.maximum(jnp.max(jnp.abs(r_tau - c)), jnp.abs(r_t - c_t) if has_t else 0.0)
        cert = fn @ y + jnp.sum(h * z)
        return converged, cert < -(m + 1) * defect - 1e-9 * (jnp.sum(jnp.abs(y)) + jnp.sum(z))

    def body(carry):
        x, res, k, _ = carry
        tau, t, y, z, s = x
        sysm = system(x)
        mu = jnp.sum(s * z) / (R * m)
        _, _, _, dz_a, ds_a = direction(x, sysm, res, -s * z)
        ap, ad = jnp.minimum(1.0, longest(s, ds_a)), jnp.minimum(1.0, longest(z, dz_a))
        mu_a = jnp.sum((s + ap * ds_a) * (z + ad * dz_a)) / (R * m)
        sigma = jnp.clip(mu_a / mu, 0.0, 1.0) ** 3
        dtau, dt, dy, dz, ds = direction(x, sysm, res, sigma * mu - s * z - ds_a * dz_a)
        ap, ad = jnp.minimum(1.0, 0.99 * longest(s, ds)), jnp.minimum(1.0, 0.99 * longest(z, dz))
        new = (tau + ap * dtau, t + ap * dt if has_t else t, y + ad * dy, z + ad * dz, s + ap * ds)
        new_res = residuals(new)
        finite = jnp.all(jnp.array([jnp.all(jnp.isfinite(v)) for v in (*new, *new_res)]))
        # a step that is not finite (round-off far past the tolerance) stops the loop on the last iterate
        x, res = jax.tree.map(lambda a, b: jnp.where(finite, a, b), (new, new_res), (x, res))
        converged, infeasible = status(x, res)
        return x, res, k + 1, finite & ~converged & ~infeasible

    x0 = (tau0, t0, y0, z0, s0)
    res0 = residuals(x0)
    go0 = ~jnp.any(jnp.array(status(x0, res0)))
    x, res, k, _ = jax.lax.while_loop(lambda c: c[3] & (c[2] < max_iter), body, (x0, res0, 0, go0))
    return x[0], x[1], x[2], x[3], x[4], k


def _polish(W, f, sig, gam, h, tau_i, t_i, active, z, has_t):
    """The optimal vertex from the active rows (`active`: `s < z` at the interior point's end): each cable
    with an active row has `tau_i = alpha + beta t` (`alpha = sig h`, `beta = -sig gam`; two active rows of
    different `beta` fix `t`), and the free tensions (and `t`) are the interior point moved onto `W tau = f`
    (least change): the vertex itself where it is unique (as many unknowns as rows of `W`), a point of the
    optimal face where it is not. Differentiable in `W`, `f` and `h` with the active rows held. Returns
    `(tau, t, unknowns)`."""
    n, m = W.shape
    R = h.shape[0]
    sig_a, gam_a = jnp.asarray(sig, W.dtype)[:, None], jnp.asarray(gam, W.dtype)[:, None]
    alpha = sig_a * h
    beta = jnp.broadcast_to(-sig_a * gam_a, h.shape)
    rows = jnp.arange(R)[:, None]
    z = jax.lax.stop_gradient(z)
    bound = jnp.any(active, axis=0)

    def row_of(score):  # one-hot (R, m) of the active row with the largest score per cable
        return (rows == jnp.argmax(jnp.where(active, score, -jnp.inf), axis=0)).astype(W.dtype)

    one = row_of(z)
    a, b = jnp.sum(one * alpha, axis=0), jnp.sum(one * beta, axis=0)
    free = ~bound
    v0 = jnp.where(free, tau_i, 0.0)
    if has_t:
        bmax = jnp.max(jnp.where(active, beta, -jnp.inf), axis=0)
        bmin = jnp.min(jnp.where(active, beta, jnp.inf), axis=0)
        two = bound & (bmax - bmin > 0.5)
        hi_row = row_of(jnp.where(beta == bmax[None], z, -jnp.inf))
        lo_row = row_of(jnp.where(beta == bmin[None], z, -jnp.inf))
        t_two = (jnp.sum(hi_row * alpha, 0) - jnp.sum(lo_row * alpha, 0)) / jnp.where(two, bmin - bmax, 1.0)
        t_fixed = jnp.any(two)
        t_known = jnp.where(t_fixed, jnp.sum(jnp.where(two, t_two, 0.0)) / jnp.maximum(jnp.sum(two), 1), 0.0)
        Wb = W @ jnp.where(bound, b, 0.0)
        M = jnp.concatenate([W * free, (Wb * ~t_fixed)[:, None]], axis=1)
        rhs = f - W @ jnp.where(bound, a, 0.0) - Wb * t_known
        v0 = jnp.concatenate([v0, jnp.where(t_fixed, 0.0, t_i)[None]])
    else:
        M = W * free
        rhs = f - W @ jnp.where(bound, a, 0.0)
    v0 = jax.lax.stop_gradient(v0)
    G = M @ M.T
    v = v0 + M.T @ refined_solve(G, rhs - M @ v0, 1e-12 * jnp.trace(W @ W.T) / n + 1e-300, steps=2)
    unknowns = jnp.sum(free)
    if has_t:
        t = jnp.where(t_fixed, t_known, v[m])
        unknowns = unknowns + ~t_fixed
    else:
        t = jnp.zeros((), W.dtype)
    tau = jnp.where(bound, a + b * t, v[:m])
    return tau, t, unknowns
