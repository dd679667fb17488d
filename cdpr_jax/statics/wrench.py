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
  of every `(n - 1)`-subset of columns (the generalised cross product of the subset, its cofactors: the
  `(n - 1)`-minors by Laplace expansion, written out; subsets of rank below `n - 1` masked out) and
  shifts the hyperplane to the support function `h(c) = sum_i max(c.w_i lo_i, c.w_i hi_i)`, so that
  `Z = {x : c.x <= h(c) for every normal +-c}` (`available_wrench_facets`).
- The capacity margin (Guay, Cardou & Gouttefarde 2014) of a set of required wrenches: the external
  wrench `w_ext` (force, and moment about `p`, in the base frame) acts ON the platform, so the cables
  must hold `W tau + w_ext + (weight wrench) = 0`, i.e. `W tau = f - w_ext` with `f` =
  -(weight wrench), the `f` of `structure_matrix`. The margin is `min_v min_c (h(c) - c.S(f - w_v))`
  over the wrench vertices `w_v` and the unit facet normals `c` (`capacity_margin`): for a required
  wrench inside `Z` its exact Euclidean distance to the boundary of `Z` (scaled units), for one outside
  minus its largest distance beyond a facet hyperplane (at most its distance to `Z`). The margin is
  `>= 0` iff every vertex is feasible, hence (convexity) the whole box or polytope they span
  (`wrench_box_vertices`, `wrench_list`; a box centred on 0 also by its half widths, each facet's
  farthest vertex in closed form).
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
from jaxtyping import Array, ArrayLike, Bool, Float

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
    worst: Float[Array, " n"]  # the external wrench of least margin (a vertex of the box or of the list)


class WrenchClosure(eqx.Module):
    """Result of `wrench_closure`."""

    margin: Float[Array, ""]  # in [0, 1], 0 where not closed (see `wrench_closure`)
    closed: Bool[Array, ""]  # rank n and the columns positively span R^n
    full_rank: Bool[Array, ""]


def _subsets(m: int, n: int) -> np.ndarray:
    """The `(n - 1)`-subsets of `m` columns (k, n - 1), a static index array."""
    return np.array(list(itertools.combinations(range(m), n - 1)), dtype=np.int32).reshape(-1, n - 1)


def _cofactors(cols: Float[Array, "k r n"]) -> Float[Array, "k n"]:
    """The generalised cross product of the `r = n - 1` vectors `cols[:, j]` of each subset: `c_i = (-1)^i
    det(A_i)`, `A_i` the r x r matrix of the vectors without their coordinate `i` (orthogonal to every
    vector, `|c|` the volume they span). The determinants by Laplace expansion along the last vector, every
    minor of the first `j` vectors on `j` coordinates computed once (for n = 6: 15 + 20 + 15 + 6 minors,
    180 products; n = 3: the cross product), written out entry by entry over the subsets so that XLA
    fuses them (no LAPACK)."""
    r, n = cols.shape[1], cols.shape[2]
    v = [[cols[:, j, i] for i in range(n)] for j in range(r)]
    minors = {(i,): v[0][i] for i in range(n)}
    for j in range(1, r):
        minors = {S: sum(((-1) ** (j + t)) * v[j][S[t]] * minors[S[:t] + S[t + 1:]] for t in range(j + 1))
                  for S in itertools.combinations(range(n), j + 1)}
    return jnp.stack([((-1) ** i) * minors[tuple(x for x in range(n) if x != i)] for i in range(n)], axis=1)


def _vector(x, n: int, what: str):
    x = jnp.asarray(x, dtype=float)
    if x.shape != (n,):
        raise ValueError(f"{what}: expected shape ({n},), got {x.shape}")
    return x


def _scaled(W, scale) -> Float[Array, "n m"]:
    W = jnp.asarray(W, dtype=float)
    if W.ndim != 2 or W.shape[0] < 2 or W.shape[1] < W.shape[0]:
        raise ValueError(f"W: expected a structure matrix (n, m) with 2 <= n <= m, got shape {W.shape}")
    n = W.shape[0]
    if scale is None:
        return W
    return _vector(scale, n, "scale")[:, None] * W


def _facets(Ws: Float[Array, "n m"]) -> tuple[WrenchFacets, Float[Array, "k m"]]:
    """The facets of `Ws`'s zonotope and the projections `c.w_i` (k, m) of its columns on their normals."""
    n, m = Ws.shape
    idx = _subsets(m, n)
    cols = Ws.T[idx]  # (k, n - 1, n)
    bound = jnp.prod(jnp.linalg.norm(cols, axis=2), axis=1)  # Hadamard: volume <= prod |w_j|
    c = _cofactors(cols)
    volume = jnp.linalg.norm(c, axis=1)
    c = c / jnp.where(volume > 0, volume, 1.0)[:, None]
    valid = volume > DEGENERATE * bound
    a = c @ Ws  # (k, m): c.w_i
    off = jnp.abs(a) > DEGENERATE * jnp.linalg.norm(Ws, axis=0)  # a column leaves the hyperplane
    full = jnp.any(valid[:, None] & off)
    return WrenchFacets(normal=c, valid=valid, full_rank=full), a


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
    return _facets(_scaled(W, scale))[0]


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
    half_widths: Float[Array, " n"] | None = None,
    rtol: float = RTOL,
) -> CapacityMargin:
    """The capacity margin of a set of external wrenches at one pose: can the cables, tensions in
    `[lo, hi]`, hold the platform under each of them (module docstring)?

    The platform must hold `W tau = f - w` for every external wrench `w` of the set (it acts ON the
    platform: `W tau + w + (weight wrench) = 0`). The margin is `min_w min_c (h(c) - c.S(f - w))` over the
    set's vertices and the unit facet normals `+-c` of `available_wrench_facets`: a required wrench's
    Euclidean distance (scaled units) to the boundary of the available set where it lies inside, minus its
    largest distance beyond a facet hyperplane where it lies outside. The set: the rows of `wrenches` (and
    their convex hull), or the box `|w_j| <= half_widths_j`, whose least vertex per facet is in closed
    form (`min_w c.S w = -sum_j |c_j| S_j half_widths_j`: the same margin as its `2^n` vertices,
    `wrench_box_vertices`, without the vertices); neither: no external wrench. Where `W` has rank below
    n the margin is `-inf` and nothing is feasible (module docstring).

    Parameters:

    - `W`: the structure matrix (n, m); `f`: the wrench the tensions balance at rest, -(weight wrench)
      (n,) (both `statics.equilibrium.structure_matrix`).
    - `lo`, `hi`: the tension bounds (m,) (or scalars), N.
    - `wrenches`: external wrenches (v, n), forces then moments about the platform origin, base frame:
      a box's vertices (`wrench_box_vertices`) or any list (`wrench_list`); default None.
    - `scale`: the wrench scale (n,) (default all ones; `wrench_scale`).
    - `half_widths`: instead of `wrenches`, the half widths (n,) of a box of external wrenches centred on
      0 (their absolute values; N, N m).
    - `rtol`: the verdict's tolerance, a fraction of the available set's size `sum_i max(|lo_i|, |hi_i|)
      |S w_i|` (static).

    Returns:

    - `CapacityMargin`: `margin` (scaled units), `feasible` (`margin >= -rtol * size`), `full_rank`, and
      `worst`, the external wrench (n,) of least margin."""
    Ws = _scaled(W, scale)
    n, m = Ws.shape
    S = jnp.ones(n) if scale is None else jnp.asarray(scale, dtype=float)
    f = _vector(f, n, "f")
    if wrenches is not None and half_widths is not None:
        raise ValueError("capacity_margin: give wrenches or half_widths, not both")
    if wrenches is not None:
        wrenches = jnp.asarray(wrenches, dtype=float)
        if wrenches.ndim != 2 or wrenches.shape[1] != n or wrenches.shape[0] < 1:
            raise ValueError(f"wrenches: expected shape (v, {n}) with v >= 1, got {wrenches.shape}")
    e = jnp.zeros(n) if half_widths is None else jnp.abs(_vector(half_widths, n, "half_widths"))
    lo, hi = _window(lo, hi, m)
    facets, a = _facets(Ws)
    h_plus = jnp.sum(jnp.maximum(a * lo, a * hi), axis=1)  # h(c)
    h_minus = -jnp.sum(jnp.minimum(a * lo, a * hi), axis=1)  # h(-c)
    c = facets.normal
    if wrenches is None:  # the box: per facet, its vertex farthest out
        d = c @ (S * f)
        box = jnp.abs(c) @ (S * e)
        gap = jnp.stack([h_plus - d, h_minus + d]) - box
        gap = jnp.where(facets.valid, gap, jnp.inf)
        side, k = jnp.unravel_index(jnp.argmin(gap), gap.shape)
        worst = jnp.where(side == 0, -1.0, 1.0) * jnp.sign(c[k]) * e
    else:
        d = c @ (S[:, None] * (f[:, None] - wrenches.T))  # (k, v)
        gap = jnp.minimum(h_plus[:, None] - d, h_minus[:, None] + d)
        gap = jnp.where(facets.valid[:, None], gap, jnp.inf)
        worst = wrenches[jnp.argmin(jnp.min(gap, axis=0))]
    margin = jnp.where(facets.full_rank, jnp.min(gap), -jnp.inf)
    size = jnp.sum(jnp.maximum(jnp.abs(lo), jnp.abs(hi)) * jnp.linalg.norm(Ws, axis=0))
    return CapacityMargin(margin=margin, feasible=facets.full_rank & (margin >= -rtol * size),
                          full_rank=facets.full_rank, worst=worst)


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
    facets, a = _facets(U)
    side = jnp.minimum(jnp.max(a, axis=1), -jnp.min(a, axis=1))
    margin = jnp.min(jnp.where(facets.valid, side, jnp.inf))
    margin = jnp.where(facets.full_rank, jnp.maximum(margin, 0.0), 0.0)  # not closed: 0, not -1e-17
    return WrenchClosure(margin=margin, closed=facets.full_rank & (margin > tol), full_rank=facets.full_rank)


def tension_factor(tau: Float[Array, " m"]) -> Float[Array, ""]:
    """The tension factor (Pham et al. 2009) `min_i tau_i / max_i tau_i` of positive tensions: 1 where every
    cable carries the same tension, near 0 where one cable is nearly slack.

    Parameters:

    - `tau`: the tensions (m,) (or `(..., m)`: one factor per row), N.

    Returns:

    - `Array`: the factor (scalar, or `(...)`)."""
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
    """A user's external wrenches checked for `capacity_margin(wrenches=...)` (else `ValueError`).

    Parameters:

    - `wrenches`: finite numbers (v, n), at least one row (a single wrench (n,) is one row): forces, then
      for a rigid body moments about the platform origin, base frame (N, N m).
    - `n`: the wrench size, 3 for a point mass, 6 for a rigid body.

    Returns:

    - `np.ndarray`: the wrenches (v, n)."""
    w = np.asarray(wrenches, dtype=float)
    if w.ndim == 1 and w.size == n:
        w = w[None, :]
    if w.ndim != 2 or w.shape[1] != n or w.shape[0] < 1:
        raise ValueError(f"wrenches: expected shape (v, {n}) with v >= 1, got {w.shape}")
    if not np.all(np.isfinite(w)):
        raise ValueError("wrenches: non-finite entries")
    return w


def wrench_scale(n: int, rho: float | None = None) -> np.ndarray:
    """The wrench scale `scale` of the functions of this module: a moment `M` counts as the force `M / rho`.

    Parameters:

    - `n`: 3 (point mass) or 6 (rigid body).
    - `rho`: a characteristic length (m, positive: the platform's size, say), for a rigid body only;
      None: no scaling.

    Returns:

    - `np.ndarray`: the scale (n,): 1 for the forces, `1 / rho` for the moments."""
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
