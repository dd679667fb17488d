"""Wrench feasibility, wrench closure and the wrench metrics of a cable robot at one pose.

Every function takes the structure matrix `W` (n x m: n = 3 for a point mass, 6 for a rigid body, as
`statics.equilibrium.structure_matrix` builds it: forces first, then moments about the platform origin `p`)
and a `scale` (n,) that makes forces and moments commensurable: the wrench space is measured in `S w`,
`S = diag(scale)`, typically 1 for the forces and `1 / rho` for the moments, `rho` a length of the
caller's (`wrench_scale`). Scaling is an invertible linear map of the wrench space, so it changes no
yes / no verdict (feasible, closed), only the margins.

- The available wrench set (Bouchard, Gosselin & Moore 2010; Gouttefarde & Krut 2010) `Z = {W tau :
  lo <= tau <= hi}` is a zonotope, the Minkowski sum of the segments `[lo_i, hi_i] w_i`. Its facets
  lie on hyperplanes spanned by `n - 1` columns: the *hyperplane-shifting method* takes the normal `c`
  of every `(n - 1)`-subset of columns (the generalised cross product of the subset, here the null vector
  of a Householder QR written out, or the cross product for n = 3; subsets of rank below `n - 1` masked
  out) and shifts the hyperplane to the support function `h(c) = sum_i max(c.w_i lo_i, c.w_i hi_i)`, so
  that `Z = {x : c.x <= h(c) for every normal +-c}` (`available_wrench_facets`).
- The capacity margin (Guay, Cardou & Gouttefarde 2014) of a set of required wrenches: the external
  wrench `w_ext` (force, and moment about `p`, in the base frame) acts ON the platform, so the cables
  must hold `W tau + w_ext + (weight wrench) = 0`, i.e. `W tau = f - w_ext` with `f` =
  -(weight wrench), the `f` of `structure_matrix`. The margin is `min_v min_c (h(c) - c.S(f - w_v))`
  over the wrench vertices `w_v` and the unit facet normals `c` (`capacity_margin`): for a required
  wrench inside `Z` its exact Euclidean distance to the boundary of `Z` (scaled units), for one outside
  minus its largest distance beyond a facet hyperplane (at most its distance to `Z`). The margin is
  `>= 0` iff every vertex is feasible, hence (convexity) the whole box or polytope they span
  (`wrench_box_vertices`).
- Wrench closure (fully constrained robots): the columns positively span R^n, i.e. rank n and some
  `tau > 0` with `W tau = 0` (`wrench_closure`, its margin from the same facet normals).
- `tension_factor` (Pham et al. 2009) `min tau / max tau`, and `structure_condition`, the 2-norm
  condition number of `S W` from the eigenvalues of its n x n Gram matrix.

A `W` of rank below n (a zonotope that is not full-dimensional) is never wrench-feasible here: its
`capacity_margin` is `-inf` with `full_rank=False` (a wrench set of zero width in the missing directions,
gravity alone for instance, may still be balanced: that is the tension distribution's question,
`statics.tension_distribution`). Everything is jittable and vmappable over poses and calls no batched
LAPACK kernel under `vmap` (`structure_condition`'s eigenvalues go through `core.lapack.rowwise`).
"""

from __future__ import annotations

import functools
import itertools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Bool, Float, Int

from ..core.lapack import rowwise

DEGENERATE = 1e-9
"""An `(n - 1)`-subset of columns counts as rank-deficient (no facet normal) where the volume it spans is
below this fraction of the product of its column norms (Hadamard's bound), and `W` as rank-deficient where
no column leaves a valid hyperplane by more than this fraction of its norm."""

RTOL = 1e-9
"""`capacity_margin`'s verdict tolerance, a fraction of the zonotope's size `sum_i max(|lo_i|, |hi_i|)
|S w_i|`, and `wrench_closure`'s least margin (a sine)."""


class WrenchFacets(eqx.Module):
    """The facet normals of the available wrench set (`available_wrench_facets`), in the scaled wrench
    space, one per `(n - 1)`-subset of columns (`itertools.combinations(range(m), n - 1)` order)."""

    normal: Float[Array, "k n"]  # unit normals c (each facet pair is +-c)
    valid: Bool[Array, " k"]  # the subset has rank n - 1 (else `normal` is not a facet's)
    full_rank: Bool[Array, ""]  # W has rank n: the zonotope is full-dimensional


class CapacityMargin(eqx.Module):
    """Result of `capacity_margin`."""

    margin: Float[Array, ""]  # scaled units; -inf where not `full_rank`
    feasible: Bool[Array, ""]  # margin >= -rtol * size: every required wrench is in the available set
    full_rank: Bool[Array, ""]  # W has rank n
    worst: Int[Array, ""]  # the index of the wrench vertex of least margin
    vertex_margin: Float[Array, " v"]  # each vertex's margin


class WrenchClosure(eqx.Module):
    """Result of `wrench_closure`."""

    margin: Float[Array, ""]  # in [0, 1], 0 where not closed (see `wrench_closure`)
    closed: Bool[Array, ""]  # rank n and the columns positively span R^n
    full_rank: Bool[Array, ""]


def _subsets(m: int, n: int) -> np.ndarray:
    """The `(n - 1)`-subsets of `m` columns (k, n - 1), a static index array."""
    return np.array(list(itertools.combinations(range(m), n - 1)), dtype=np.int32).reshape(-1, n - 1)


def _householder_normal(M: Float[Array, "k n r"]) -> tuple[Float[Array, "k n"], Float[Array, " k"]]:
    """The unit normal of the `r = n - 1` columns of each `M` (the last column of `Q` in `M = Q R`, by
    Householder reflections written out) and the volume they span, `prod |R_jj|`."""
    k, n, r = M.shape
    rows = jnp.arange(n)
    vs, volume = [], jnp.ones(k, M.dtype)
    for j in range(r):
        x = jnp.where(rows >= j, M[:, :, j], 0.0)
        x_j = x[:, j]
        alpha = -jnp.where(x_j >= 0, 1.0, -1.0) * jnp.linalg.norm(x, axis=1)
        v = x - alpha[:, None] * (rows == j)
        nv = jnp.linalg.norm(v, axis=1, keepdims=True)
        v = jnp.where(nv > 0, v / jnp.where(nv > 0, nv, 1.0), 0.0)
        M = M - 2.0 * v[:, :, None] * jnp.einsum("ki,kic->kc", v, M)[:, None, :]
        vs.append(v)
        volume = volume * jnp.abs(alpha)
    q = jnp.broadcast_to((rows == n - 1).astype(M.dtype), (k, n))
    for v in reversed(vs):
        q = q - 2.0 * v * jnp.sum(v * q, axis=1, keepdims=True)
    return q, volume


def _scaled(W, scale) -> Float[Array, "n m"]:
    W = jnp.asarray(W, dtype=float)
    if W.ndim != 2 or W.shape[0] < 2 or W.shape[1] < W.shape[0]:
        raise ValueError(f"W: expected a structure matrix (n, m) with 2 <= n <= m, got shape {W.shape}")
    n = W.shape[0]
    if scale is None:
        return W
    scale = jnp.asarray(scale, dtype=float)
    if scale.shape != (n,):
        raise ValueError(f"scale: expected shape ({n},), got {scale.shape}")
    return scale[:, None] * W


def _facets(Ws: Float[Array, "n m"]) -> WrenchFacets:
    n, m = Ws.shape
    idx = _subsets(m, n)
    cols = Ws.T[idx]  # (k, n - 1, n)
    bound = jnp.prod(jnp.linalg.norm(cols, axis=2), axis=1)  # Hadamard: volume <= prod |w_j|
    if n == 3:
        c = jnp.cross(cols[:, 0], cols[:, 1])
        volume = jnp.linalg.norm(c, axis=1)
        c = c / jnp.where(volume > 0, volume, 1.0)[:, None]
    else:
        c, volume = _householder_normal(jnp.swapaxes(cols, 1, 2))
    valid = volume > DEGENERATE * bound
    norms = jnp.linalg.norm(Ws, axis=0)
    off = jnp.abs(c @ Ws) > DEGENERATE * norms  # a column leaves the hyperplane
    full = jnp.any(valid[:, None] & off)
    return WrenchFacets(normal=c, valid=valid, full_rank=full)


def available_wrench_facets(W: Float[Array, "n m"], scale: Float[Array, " n"] | None = None) -> WrenchFacets:
    """The facet normals of the available wrench set `{S W tau : lo <= tau <= hi}` (the hyperplane-shifting
    method; module docstring): one unit normal per `(n - 1)`-subset of the columns of `S W` (28 for
    m = 8, n = 3; 56 for m = 8, n = 6; 6 for m = 4, n = 3), the rank-deficient subsets masked out
    (`valid`), and whether `W` has rank n (`full_rank`). They do not depend on the tension bounds.

    Parameters:

    - `W`: the structure matrix (n, m), `m >= n`.
    - `scale`: the wrench scale (n,) (default all ones; `wrench_scale`).

    Returns:

    - `WrenchFacets`: `normal` (k, n), `valid` (k,), `full_rank`."""
    return _facets(_scaled(W, scale))


def _support(facets: WrenchFacets, Ws, lo, hi):
    """`(h(c), h(-c))` for every facet normal `c`: `h(c) = sum_i max(c.w_i lo_i, c.w_i hi_i)`."""
    a = facets.normal @ Ws  # (k, m)
    return jnp.sum(jnp.maximum(a * lo, a * hi), axis=1), -jnp.sum(jnp.minimum(a * lo, a * hi), axis=1)


def _window(lo, hi, m: int):
    lo = jnp.broadcast_to(jnp.asarray(lo, dtype=float), (m,))
    hi = jnp.broadcast_to(jnp.asarray(hi, dtype=float), (m,))
    return lo, hi


@functools.partial(jax.jit, static_argnames=("rtol",))
def capacity_margin(
    W: Float[Array, "n m"],
    f: Float[Array, " n"],
    lo: Float[Array, " m"],
    hi: Float[Array, " m"],
    wrenches: Float[Array, "v n"] | None = None,
    scale: Float[Array, " n"] | None = None,
    *,
    rtol: float = RTOL,
) -> CapacityMargin:
    """The capacity margin of the external wrenches `wrenches` at one pose: can the cables, tensions in
    `[lo, hi]`, hold the platform under each of them (module docstring)?

    The platform must hold `W tau = f - w_v` for every vertex `w_v` (the external wrench acts ON the
    platform: `W tau + w_v + (weight wrench) = 0`). The margin is `min_v min_c (h(c) - c.S(f - w_v))`
    over the unit facet normals `+-c` of `available_wrench_facets`: a required wrench's Euclidean
    distance (scaled units) to the boundary of the available set where it lies inside, minus its largest
    distance beyond a facet hyperplane where it lies outside. Where `W` has rank below n the margin is
    `-inf` and nothing is feasible (module docstring).

    Parameters:

    - `W`: the structure matrix (n, m); `f`: the wrench the tensions balance at rest, -(weight wrench)
      (n,) (both `statics.equilibrium.structure_matrix`).
    - `lo`, `hi`: the tension bounds (m,) (or scalars), N.
    - `wrenches`: the external wrenches (v, n): a box's vertices (`wrench_box_vertices`) or any list
      (`wrench_list`: the margin holds for their convex hull); default None, no external wrench.
    - `scale`: the wrench scale (n,) (default all ones; `wrench_scale`).
    - `rtol`: the verdict's tolerance, a fraction of the available set's size `sum_i max(|lo_i|, |hi_i|)
      |S w_i|` (static).

    Returns:

    - `CapacityMargin`: `margin` (scaled units), `feasible` (`margin >= -rtol * size`), `full_rank`,
      `worst` (the vertex of least margin) and `vertex_margin` (v,)."""
    Ws = _scaled(W, scale)
    n, m = Ws.shape
    S = jnp.ones(n) if scale is None else jnp.asarray(scale, dtype=float)
    f = jnp.asarray(f, dtype=float)
    if f.shape != (n,):
        raise ValueError(f"f: expected shape ({n},), got {f.shape}")
    wrenches = jnp.zeros((1, n)) if wrenches is None else jnp.asarray(wrenches, dtype=float)
    if wrenches.ndim != 2 or wrenches.shape[1] != n or wrenches.shape[0] < 1:
        raise ValueError(f"wrenches: expected shape (v, {n}) with v >= 1, got {wrenches.shape}")
    lo, hi = _window(lo, hi, m)
    facets = _facets(Ws)
    h_plus, h_minus = _support(facets, Ws, lo, hi)
    d = facets.normal @ (S[:, None] * (f[:, None] - wrenches.T))  # (k, v)
    gap = jnp.minimum(h_plus[:, None] - d, h_minus[:, None] + d)
    per_vertex = jnp.min(jnp.where(facets.valid[:, None], gap, jnp.inf), axis=0)
    per_vertex = jnp.where(facets.full_rank, per_vertex, -jnp.inf)
    margin = jnp.min(per_vertex)
    size = jnp.sum(jnp.maximum(jnp.abs(lo), jnp.abs(hi)) * jnp.linalg.norm(Ws, axis=0))
    return CapacityMargin(margin=margin, feasible=facets.full_rank & (margin >= -rtol * size),
                          full_rank=facets.full_rank, worst=jnp.argmin(per_vertex),
                          vertex_margin=per_vertex)


@functools.partial(jax.jit, static_argnames=("tol",))
def wrench_closure(W: Float[Array, "n m"], scale: Float[Array, " n"] | None = None, *,
                   tol: float = RTOL) -> WrenchClosure:
    """Wrench closure (force closure) of a fully constrained robot: `W` has rank n and its columns
    positively span R^n (some `tau > 0` with `W tau = 0`: any wrench is balanced by large enough
    tensions).

    The margin, from the facet normals of `available_wrench_facets` on the unit scaled columns `u_i = S w_i
    / |S w_i|`: `min_c min(max_i c.u_i, max_i (-c.u_i))` over the unit normals `c` of the hyperplanes
    spanned by `n - 1` columns, i.e. over those hyperplanes, the sine of the largest angle a unit column
    makes with the hyperplane on its less-covered side. It is positive iff the columns positively span
    R^n (where they do not, their cone has a facet on such a hyperplane with every column on one side: 0),
    a sine in `[0, 1]`; 0 where `W` has rank below n.

    Parameters:

    - `W`: the structure matrix (n, m).
    - `scale`: the wrench scale (n,) (default all ones; `wrench_scale`): the verdict does not depend on it.
    - `tol`: the least margin of a closed pose (static).

    Returns:

    - `WrenchClosure`: `margin`, `closed` (`full_rank` and `margin > tol`), `full_rank`."""
    Ws = _scaled(W, scale)
    U = Ws / jnp.linalg.norm(Ws, axis=0)
    facets = _facets(U)
    a = facets.normal @ U
    side = jnp.minimum(jnp.max(a, axis=1), -jnp.min(a, axis=1))
    margin = jnp.min(jnp.where(facets.valid, side, jnp.inf))
    margin = jnp.where(facets.full_rank, margin, 0.0)
    return WrenchClosure(margin=margin, closed=facets.full_rank & (margin > tol), full_rank=facets.full_rank)


def tension_factor(tau: Float[Array, " m"]) -> Float[Array, ""]:
    """The tension factor (Pham et al. 2009) `min_i tau_i / max_i tau_i` of positive tensions: 1 where every
    cable carries the same tension, near 0 where one cable is nearly slack."""
    tau = jnp.asarray(tau, dtype=float)
    return jnp.min(tau, axis=-1) / jnp.max(tau, axis=-1)


_eigvalsh = rowwise(lambda G: jnp.linalg.eigvalsh(G))  # only array arguments (`rowwise`)


@jax.jit
def structure_condition(W: Float[Array, "n m"], scale: Float[Array, " n"] | None = None) -> Float[Array, ""]:
    """The 2-norm condition number of `S W`, `sigma_max / sigma_min`, its singular values the square roots
    of the eigenvalues of the n x n Gram matrix `S W W^T S` (LAPACK one pose at a time under `vmap`:
    `core.lapack.rowwise`; no derivative). The Gram matrix squares the condition number: accurate to about
    `1e-16 cond^2` relative, `inf` where `W` is numerically rank-deficient.

    Parameters:

    - `W`: the structure matrix (n, m).
    - `scale`: the wrench scale (n,) (default all ones; `wrench_scale`).

    Returns:

    - `Array`: the condition number (scalar)."""
    Ws = _scaled(W, scale)
    eig = _eigvalsh(Ws @ Ws.T)
    lmin, lmax = eig[0], eig[-1]
    return jnp.where(lmin > 0, jnp.sqrt(lmax / jnp.where(lmin > 0, lmin, 1.0)), jnp.inf)


# --------------------------------------------------------------------------------------------------------
# host-side edges: the wrench sets and the scale, checked before anything is traced


def wrench_box_vertices(half_widths: ArrayLike) -> np.ndarray:
    """The vertices of the box `-half_widths <= w <= half_widths` (n,): `2^n'` rows (n' the non-zero
    widths; the zero ones give 0 in every row, so no vertex twice; a single zero row where every width is
    0), for `capacity_margin(wrenches=...)`.

    Parameters:

    - `half_widths`: the box's half widths (n,), finite and non-negative (forces in N, moments in N m).

    Returns:

    - `np.ndarray`: the vertices (2^n', n)."""
    h = np.asarray(half_widths, dtype=float)
    if h.ndim != 1 or h.size < 1:
        raise ValueError(f"half_widths: expected a vector (n,), got shape {h.shape}")
    if not np.all(np.isfinite(h)) or np.any(h < 0):
        raise ValueError(f"half_widths: expected finite non-negative values, got {h.tolist()}")
    wide = np.nonzero(h > 0)[0]
    signs = np.array(list(itertools.product((-1.0, 1.0), repeat=wide.size))).reshape(2**wide.size, wide.size)
    out = np.zeros((signs.shape[0], h.size))
    out[:, wide] = signs * h[wide]
    return out


def wrench_list(wrenches: ArrayLike, n: int) -> np.ndarray:
    """A user's external wrenches (v, n) checked for `capacity_margin(wrenches=...)`: a 2-D array of finite
    numbers with `n` columns (3 for a point mass, 6 forces then moments for a rigid body) and at least one
    row (else `ValueError`)."""
    w = np.asarray(wrenches, dtype=float)
    if w.ndim == 1 and w.size == n:
        w = w[None, :]
    if w.ndim != 2 or w.shape[1] != n or w.shape[0] < 1:
        raise ValueError(f"wrenches: expected shape (v, {n}) with v >= 1, got {w.shape}")
    if not np.all(np.isfinite(w)):
        raise ValueError("wrenches: non-finite entries")
    return w


def wrench_scale(n: int, rho: float | None = None) -> np.ndarray:
    """The wrench scale (n,): ones for a point mass (`n = 3`) or where `rho` is None; for a rigid body
    (`n = 6`) 1 for the forces and `1 / rho` for the moments, `rho` (m, positive) a characteristic length
    (the platform's size, say): a moment `M` then counts as the force `M / rho`."""
    if n not in (3, 6):
        raise ValueError(f"n: expected 3 (point mass) or 6 (rigid body), got {n}")
    s = np.ones(n)
    if rho is not None:
        if n == 3:
            raise ValueError("rho: a point mass has no moments to scale")
        if not (np.isfinite(rho) and rho > 0):
            raise ValueError(f"rho: expected a positive length, got {rho}")
        s[3:] = 1.0 / rho
    return s
