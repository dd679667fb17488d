"""Interference of the cables with each other and with the platform, at one pose (the interference-free
workspace of CDPR workspace analysis: Merlet 2004 and Perreault et al. 2010 for straight cables; here also on
the sagging cables of the geometrico-catenary model).

Cable shapes (`cable_shapes`) are polylines of `K = InterferenceSettings.samples` points from the platform
attachment `b_i` (point 0) to the sheave exit `D_i` (point `K - 1`):

- straight (`InverseGeometry`, or a `DirectGeometry` with `sag=False`): the chord `D_i b_i`, points evenly
  spaced;
- sagging (`DirectGeometry`): the useful segment's Irvine elastic catenary (`cable.catenary.span`, acc.
  Eq. 16-17) in the cable's vertical plane through the pulley axis `A_i` and `b_i`, sampled at evenly spaced
  unstrained arc lengths `s` from `b_i`: the last `s` of the segment, which ends at `b_i` with the end force
  `(H_u, V_uP)`, is itself a catenary whose lower end force is `V_uP - w s`, so the point at `s` is
  `b_i - X e_rho - Z e_z` with `(X, Z) = span(H_u, V_uP - w s, s, E S, mu g)` (`e_rho` horizontal from `A_i`
  towards `b_i`, `docs/statics-model.md`). At `s = L_u` this is the exit `D_i` of the equilibrium.

Distances:

- segment to segment (`segment_distance`): the exact Euclidean distance, by the closest points clamped to
  the segments (Ericson 2005, Sec. 5.1.9: the minimum of the convex `|p(s) - q(t)|^2` over `[0, 1]^2`, the
  lines' closest parameter on one segment clamped, the other's for it clamped, then the first's again;
  parallel lines from `s = 0`), written branch-free. Every result is the distance of two actual points of
  the segments, so rounding can only overestimate, never report a collision that is not there; minima are
  taken over squared distances (one square root per pair).
- polyline to polyline: the minimum over all pairs of segments (vectorised, no loop).
- segment to box (`segment_box_distance`): the signed distance, exact. With `q_k(x) = |x_k - c_k| - h_k`
  the box's signed distance is `sdf = |max(q, 0)| + min(max_k q_k, 0) >= max_k q_k`, equal where `<= 0`.
  Along a segment `max_k q_k` is the maximum of six linear functions of `t`, convex and piecewise linear:
  its minimum over `[0, 1]` is at an end or where two of them cross (15 candidates). Where that minimum is
  `<= 0` the segment meets the box and it is the segment's minimum signed distance (minus the depth of its
  deepest point); else the distance of the disjoint convex sets is attained at a segment end (point to box)
  or between the segment and one of the 12 box edges (a segment parallel to a face and over it crosses an
  edge or has an end over the face at the same height).

Shared ends. Two cables that meet at a point (ipanema1's cables `i` and `i + 4` share a platform point; all
cables of a point mass meet at it) are necessarily within any distance of each other near it. That
neighbourhood is excluded by arc length along each polyline: within `rho_ij = (r_i + r_j + c) / (2 sin
(theta_min / 2))` of the common point (`r` the cable radii, `c` the clearance, `theta_min =
InterferenceSettings.shared_angle`). `rho_ij` is the arc at which two straight cables leaving the point at
the angle `theta_min` are `r_i + r_j + c` apart, so two straight cables from a common point are free exactly
when the angle between them is at least `theta_min`, and sagging ones are checked everywhere beyond that
length (the clipping is exact on the polyline: each segment is cut where its arc crosses `rho_ij`). The
platform check excludes a cable's own attachment in the same way, `rho_i = (r_i + c) / sin(theta_min)`
(a straight cable leaving a face at the angle `theta_min` is `r_i + c` from it there).

Approximations: the catenary is replaced by the polyline through `K` of its points (each chord lies within
`w l^2 / (8 T)` of the arc, `l = L_u / (K - 1)`: below 0.1 mm for cogiro at `K = 16`); cables are cylinders
of diameter `d_i = sqrt(4 area_i / pi)` about that polyline; the platform is a box in its own frame, by
default the axis-aligned bounding box of `robot.attachments` thickened to `min_thickness`; the sheave and the
dead segment are not checked.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from ..cable.catenary import span
from ..model import pulley as pl
from ..model.robot import Robot
from .equilibrium import DirectGeometry, InverseGeometry

_EZ = jnp.array([0.0, 0.0, 1.0])


def _tuple3(x):
    return None if x is None else tuple(float(v) for v in np.asarray(x, dtype=float).reshape(-1))


class InterferenceSettings(eqx.Module):
    """What `interference` checks, and how finely (static fields: one compiled program per setting).

    - `samples`: points per cable polyline, `K >= 2` (default 16; straight cables are exact at any `K`).
    - `clearance`: the margin required beyond contact, `c >= 0` (m; default 0).
    - `shared_angle`: `theta_min` (rad, in (0, pi); default 2 degrees), the smallest angle between two cables
      leaving a common point (and between a cable and the platform face it leaves) that counts as free;
      it sets the excluded neighbourhood of a shared end (module docstring).
    - `shared_tol`: ends closer than this are one shared point (m; default 1e-6).
    - `sag`: with a `DirectGeometry`, the sagging catenaries (True, default) or their chords `D_i b_i`.
    - `box_centre`, `box_half_extents`: the platform box in the platform frame (m, 3 numbers each, both or
      neither); default the bounding box of `robot.attachments`.
    - `min_thickness`: the default box's smallest side (m; default 0.01: a planar platform is a plate).
    """

    samples: int = eqx.field(static=True, default=16)
    clearance: float = eqx.field(static=True, default=0.0, converter=float)
    shared_angle: float = eqx.field(static=True, default=math.radians(2.0), converter=float)
    shared_tol: float = eqx.field(static=True, default=1e-6, converter=float)
    sag: bool = eqx.field(static=True, default=True)
    box_centre: tuple | None = eqx.field(static=True, default=None, converter=_tuple3)
    box_half_extents: tuple | None = eqx.field(static=True, default=None, converter=_tuple3)
    min_thickness: float = eqx.field(static=True, default=0.01, converter=float)

    def __check_init__(self):
        if not isinstance(self.samples, int) or isinstance(self.samples, bool) or self.samples < 2:
            raise ValueError(f"InterferenceSettings.samples: expected an integer >= 2, got {self.samples!r}")
        for name in ("clearance", "shared_tol", "min_thickness"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"InterferenceSettings.{name}: must be >= 0 and finite, got {v}")
        if not 0.0 < self.shared_angle < math.pi:
            raise ValueError(f"InterferenceSettings.shared_angle: must be in (0, pi) rad, got "
                             f"{self.shared_angle}")
        if (self.box_centre is None) != (self.box_half_extents is None):
            raise ValueError("InterferenceSettings: give both box_centre and box_half_extents, or neither")
        for name in ("box_centre", "box_half_extents"):
            v = getattr(self, name)
            if v is not None and (len(v) != 3 or not all(math.isfinite(x) for x in v)):
                raise ValueError(f"InterferenceSettings.{name}: expected 3 finite numbers, got {v}")
        if self.box_half_extents is not None and min(self.box_half_extents) <= 0:
            raise ValueError(f"InterferenceSettings.box_half_extents: must be > 0, got "
                             f"{self.box_half_extents}")


DEFAULT = InterferenceSettings()


class Interference(eqx.Module):
    """Result of `interference` at one pose (margins in m: distance minus the radii and the clearance)."""

    cable_margin: Float[Array, ""]  # min over pairs of pair_margin (inf with fewer than 2 cables)
    platform_margin: Float[Array, ""]  # min over cables of platform_distance - r_i - c (inf: point mass)
    closest_pair: Int[Array, "2"]  # the cables (i, j) of cable_margin
    closest_cable: Int[Array, ""]  # the cable of platform_margin
    free: Bool[Array, ""]  # valid and both margins >= 0
    valid: Bool[Array, ""]  # every shape point finite (False: geometry NaN, e.g. a failed direct solve)
    pair_distance: Float[Array, " n_pairs"]  # axis-to-axis distance per pair, shared ends excluded
    pair_margin: Float[Array, " n_pairs"]  # pair_distance - (d_i + d_j) / 2 - c
    platform_distance: Float[Array, " m"]  # signed axis-to-box distance per cable, own attachment excluded
    pairs: tuple = eqx.field(static=True)  # ((i, j), ...), i < j, the order of the per-pair fields


def cable_pairs(m: int) -> np.ndarray:
    """The `(n_pairs, 2)` cable pairs `(i, j)`, `i < j`, in `Interference`'s order (`np.triu_indices`)."""
    i, j = np.triu_indices(m, 1)
    return np.stack([i, j], axis=-1)


def cable_diameters(robot: Robot) -> Float[Array, " m"]:
    """`d_i = sqrt(4 area_i / pi)` (m), the diameter of a full circle of each cable's area."""
    return jnp.sqrt(4.0 * robot.area / jnp.pi)


# ----------------------------------------------------------------------------------------------------------
# Shapes


def straight_shapes(exit: Float[Array, "*b m 3"], attachment: Float[Array, "*b m 3"], samples: int
                    ) -> Float[Array, "*b m k 3"]:
    """The chords from `attachment` (point 0) to `exit` (point `samples - 1`), evenly spaced (any leading
    axes before the cable axis)."""
    s = jnp.linspace(0.0, 1.0, samples)[:, None]
    return attachment[..., None, :] + s * (exit - attachment)[..., None, :]


def exit_points(robot: Robot, d: DirectGeometry) -> Float[Array, "m 3"]:
    """The sheave exits `D_i` of a direct-model equilibrium, in the base frame: the tangency point
    `H + r (-t_z, t_rho)` of the useful segment's tangent `t_D = (H_u, V_uD) / T_uD` at the lever elevation
    `beta` (acc. Eq. 2; the exit point `A_i` itself for point pulleys)."""
    pul = robot.pulley

    def one(A, b, beta, Hu, VuD):
        _, e_rho = pl.cable_plane(A, b)
        H, _, _ = pl.lever(beta, pul.lever_arm)
        t = jnp.stack([Hu, VuD]) / jnp.hypot(Hu, VuD)
        return A + pl.to_base(pl.contact_point(H, t, pul.radius), e_rho)

    return jax.vmap(one)(robot.exits, d.attachment, d.beta, d.H_u, d.V_uD)


def catenary_shapes(robot: Robot, d: DirectGeometry, samples: int) -> Float[Array, "m k 3"]:
    """The useful segments' elastic catenaries, `samples` points at evenly spaced unstrained arc lengths
    from the attachment `b_i` (point 0) to the sheave exit (module docstring)."""
    w = robot.linear_mass * robot.g
    u = jnp.linspace(0.0, 1.0, samples)

    def one(A, b, Hu, VuP, Lu, EA_i, w_i):
        _, e_rho = pl.cable_plane(A, b)
        s = u * Lu
        X, Z = jax.vmap(lambda si: span(Hu, VuP - w_i * si, si, EA_i, w_i))(s)
        return b - X[:, None] * e_rho - Z[:, None] * _EZ

    return jax.vmap(one)(robot.exits, d.attachment, d.H_u, d.V_uP, d.useful_length, robot.EA, w)


def cable_shapes(robot: Robot, geometry: InverseGeometry | DirectGeometry,
                 settings: InterferenceSettings = DEFAULT) -> Float[Array, "m k 3"]:
    """The cables as polylines, attachment first.

    Parameters:

    - `robot`: the `Robot` (pulley axes `exits`, cable rigidity and weight for the catenaries).
    - `geometry`: one pose's `InverseGeometry` (chords from its sheave exits to its attachments) or
      `DirectGeometry` (the useful segments' elastic catenaries; their chords with `settings.sag = False`).
    - `settings`: an `InterferenceSettings` (its `samples` K and `sag`).

    Returns:

    - `(m, K, 3)` points (m), point 0 the attachment `b_i`, point `K - 1` the sheave exit `D_i`.
    """
    K = settings.samples
    if isinstance(geometry, InverseGeometry):
        return straight_shapes(geometry.exit, geometry.attachment, K)
    if isinstance(geometry, DirectGeometry):
        if settings.sag:
            return catenary_shapes(robot, geometry, K)
        return straight_shapes(exit_points(robot, geometry), geometry.attachment, K)
    raise TypeError(f"geometry: expected an InverseGeometry or a DirectGeometry, got "
                    f"{type(geometry).__name__}")


# ----------------------------------------------------------------------------------------------------------
# Distances


def _dot(a, b):
    return jnp.sum(a * b, axis=-1)


def _segment_distance2(p0, p1, q0, q1):
    """Squared distance of the segments `p0 p1`, `q0 q1` (elementwise; Ericson's clamped closest points)."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e, b = _dot(d1, d1), _dot(d2, d2), _dot(d1, d2)
    c, f = _dot(d1, r), _dot(d2, r)
    den = a * e - b * b
    a_s, e_s = jnp.where(a > 0, a, 1.0), jnp.where(e > 0, e, 1.0)
    # the lines' closest s (0 for parallel lines), t from s; t clamped and s recomputed for it
    lines = den > 1e-14 * a * e
    s = jnp.where(lines, jnp.clip((b * f - c * e) / jnp.where(lines, den, 1.0), 0.0, 1.0), 0.0)
    t = (b * s + f) / e_s
    s = jnp.where(t < 0, jnp.clip(-c / a_s, 0.0, 1.0), jnp.where(t > 1, jnp.clip((b - c) / a_s, 0.0, 1.0), s))
    t = jnp.clip(t, 0.0, 1.0)
    # a point segment q: t = 0, s the clamped projection of q0 on p (0 when p is a point too)
    s = jnp.where(e > 0, s, jnp.clip(-c / a_s, 0.0, 1.0))
    t = jnp.where(e > 0, t, 0.0)
    g = r + s[..., None] * d1 - t[..., None] * d2
    return _dot(g, g)


def segment_distance(p0: Float[Array, "... 3"], p1: Float[Array, "... 3"], q0: Float[Array, "... 3"],
                     q1: Float[Array, "... 3"]) -> Float[Array, "..."]:
    """Exact distance between the segments `p0 p1` and `q0 q1`, by the closest points clamped to the
    segments (Ericson, "Real-Time Collision Detection", 2005, Sec. 5.1.9): the lines' closest parameter `s`
    on the first, clamped to `[0, 1]`; `t` of the point of the second closest to it, clamped, and then `s`
    again for the clamped `t` (module docstring).

    Parameters:

    - `p0`, `p1`, `q0`, `q1`: the end points (..., 3), broadcast against each other; a segment may be a
      point.

    Returns:

    - the distances (...), the same units as the points.
    """
    return jnp.sqrt(_segment_distance2(p0, p1, q0, q1))


def polyline_distance(X: Float[Array, "k 3"], Y: Float[Array, "l 3"]) -> Float[Array, ""]:
    """The least distance between two polylines: `segment_distance` over all pairs of their segments."""
    return jnp.sqrt(jnp.min(_segment_distance2(X[:-1, None], X[1:, None], Y[None, :-1], Y[None, 1:])))


_SIGNS = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
_EDGES = np.array([(i, j) for i in range(8) for j in range(i + 1, 8)
                   if np.sum(_SIGNS[i] != _SIGNS[j]) == 1])  # 12 box edges, corner index pairs
_PIECES = np.triu_indices(6, 1)  # the 15 pairs of the six linear pieces of max_k q_k along a segment


def point_box_distance(x: Float[Array, "... 3"], centre: Float[Array, "3"], half: Float[Array, "3"]
                       ) -> Float[Array, "..."]:
    """Signed distance of `x` to the box `|x - centre| <= half` (negative inside)."""
    q = jnp.abs(x - centre) - half
    return jnp.linalg.norm(jnp.maximum(q, 0.0), axis=-1) + jnp.minimum(jnp.max(q, axis=-1), 0.0)


def segment_box_distance(a: Float[Array, "3"], b: Float[Array, "3"], centre: Float[Array, "3"],
                         half: Float[Array, "3"]) -> Float[Array, ""]:
    """Exact signed distance of the segment `ab` to the box `|x - centre| <= half`: its least point-box
    signed distance (negative: the depth of its deepest point inside; module docstring)."""
    a0, u = a - centre, b - a
    slope = jnp.concatenate([u, -u])  # the pieces +-(a_k + t u_k) - h_k
    icpt = jnp.concatenate([a0 - half, -a0 - half])
    i, j = _PIECES
    ds = slope[i] - slope[j]
    cross = jnp.where(ds != 0, (icpt[j] - icpt[i]) / jnp.where(ds != 0, ds, 1.0), 0.0)
    ts = jnp.clip(jnp.concatenate([cross, jnp.array([0.0, 1.0])]), 0.0, 1.0)
    inner = jnp.min(jnp.max(icpt[None, :] + ts[:, None] * slope[None, :], axis=1))
    corners = centre + jnp.asarray(_SIGNS) * half
    edges = jnp.sqrt(jnp.min(_segment_distance2(a, b, corners[_EDGES[:, 0]], corners[_EDGES[:, 1]])))
    outer = jnp.minimum(edges, jnp.minimum(point_box_distance(a, centre, half),
                                           point_box_distance(b, centre, half)))
    return jnp.where(inner <= 0, inner, outer)


def _clip_by_arc(X: Float[Array, "k 3"], rho_start, rho_end):
    """The segments of the polyline `X` cut to the arc lengths in `[rho_start, total - rho_end]`: their
    `(start, end, empty)` (each segment cut where its arc crosses a bound; `empty`: nothing left)."""
    a, b = X[:-1], X[1:]
    ell = jnp.linalg.norm(b - a, axis=-1)
    c0 = jnp.concatenate([jnp.zeros(1), jnp.cumsum(ell)[:-1]])
    total = jnp.sum(ell)
    pos = ell > 0
    ell_s = jnp.where(pos, ell, 1.0)
    lo = jnp.clip((rho_start - c0) / ell_s, 0.0, 1.0)
    hi = jnp.clip((total - rho_end - c0) / ell_s, 0.0, 1.0)
    lo = jnp.where(pos, lo, 0.0)
    hi = jnp.where(pos, hi, 1.0)
    empty = jnp.where(pos, lo > hi, (c0 < rho_start) | (c0 > total - rho_end))
    empty = empty | (rho_start + rho_end >= total)
    return a + lo[:, None] * (b - a), a + hi[:, None] * (b - a), empty


def _pair_distance(X, Y, rho_P, rho_D):
    """Distance of two polylines with the arcs `rho_P` from both first points and `rho_D` from both last
    points excluded (0: nothing excluded)."""
    a, b, ex = _clip_by_arc(X, rho_P, rho_D)
    c, d, ey = _clip_by_arc(Y, rho_P, rho_D)
    dist2 = _segment_distance2(a[:, None], b[:, None], c[None], d[None])
    return jnp.sqrt(jnp.min(jnp.where(ex[:, None] | ey[None], jnp.inf, dist2)))


def platform_box(robot: Robot, settings: InterferenceSettings = DEFAULT
                 ) -> tuple[Float[Array, "3"], Float[Array, "3"]]:
    """`(centre, half_extents)` of the platform box in the platform frame: the settings' box, else the
    bounding box of `robot.attachments` with every side at least `min_thickness`."""
    if settings.box_centre is not None:
        return jnp.asarray(settings.box_centre), jnp.asarray(settings.box_half_extents)
    B = robot.attachments
    lo, hi = jnp.min(B, axis=0), jnp.max(B, axis=0)
    return 0.5 * (lo + hi), jnp.maximum(0.5 * (hi - lo), 0.5 * settings.min_thickness)


def _check_shapes(robot: Robot, shapes) -> None:
    m = robot.n_cables
    shape = jnp.shape(shapes)
    if len(shape) != 3 or shape[0] != m or shape[2] != 3 or shape[1] < 2:
        raise ValueError(f"shapes: expected (m, K, 3) = ({m}, K >= 2, 3), one polyline per cable, got "
                         f"{shape}")


def shape_interference(
    robot: Robot,
    shapes: Float[Array, "m k 3"],
    p: Float[Array, "3"] | None = None,
    rotation: Float[Array, "3 3"] | None = None,
    settings: InterferenceSettings = DEFAULT,
) -> Interference:
    """Interference of given cable polylines with each other and with the platform box.

    Parameters:

    - `robot`: the `Robot` (cable areas give the diameters; its attachments the default box).
    - `shapes`: the polylines `(m, K, 3)`, m, attachment first (`cable_shapes`' order); `ValueError` on
      another shape.
    - `p`, `rotation`: the platform pose, origin (3,) and `R` (3, 3), platform to base frame; needed for a
      rigid-body platform (`ValueError` without), unused for a point mass.
    - `settings`: an `InterferenceSettings`.

    Returns:

    - `Interference` (see `interference`); the margins are NaN and `free` False where a shape point is not
      finite.
    """
    _check_shapes(robot, shapes)
    if not isinstance(settings, InterferenceSettings):
        raise TypeError(f"settings: expected InterferenceSettings, got {type(settings).__name__}")
    if robot.rigid_body and (p is None or rotation is None):
        raise ValueError("p, rotation: a rigid-body platform needs its pose for the platform check")
    shapes = jnp.asarray(shapes, dtype=float)
    m = robot.n_cables
    r = 0.5 * cable_diameters(robot)
    c = settings.clearance
    valid = jnp.all(jnp.isfinite(shapes))
    pairs = cable_pairs(m)
    if len(pairs):
        I, J = pairs[:, 0], pairs[:, 1]
        rho = (r[I] + r[J] + c) / (2.0 * math.sin(0.5 * settings.shared_angle))
        tol = settings.shared_tol
        share_P = jnp.linalg.norm(shapes[I, 0] - shapes[J, 0], axis=-1) <= tol
        share_D = jnp.linalg.norm(shapes[I, -1] - shapes[J, -1], axis=-1) <= tol
        dist = jax.vmap(_pair_distance)(shapes[I], shapes[J], jnp.where(share_P, rho, 0.0),
                                        jnp.where(share_D, rho, 0.0))
        dist = jnp.where(valid, dist, jnp.nan)
        margin = dist - r[I] - r[J] - c
        k = jnp.argmin(margin)
        cable_margin = jnp.where(valid, margin[k], jnp.nan)
        closest_pair = jnp.asarray(pairs)[k]
    else:
        dist = margin = jnp.zeros(0)
        cable_margin = jnp.asarray(jnp.inf)
        closest_pair = jnp.zeros(2, dtype=int)
    if robot.rigid_body:
        centre, half = platform_box(robot, settings)
        local = (shapes - p) @ rotation  # R^T (x - p), row-wise
        rho_i = (r + c) / math.sin(settings.shared_angle)

        def one(X, rho):
            a, b, empty = _clip_by_arc(X, rho, 0.0)
            d = jax.vmap(segment_box_distance, in_axes=(0, 0, None, None))(a, b, centre, half)
            return jnp.min(jnp.where(empty, jnp.inf, d))

        box_dist = jnp.where(valid, jax.vmap(one)(local, rho_i), jnp.nan)
        box_margin = box_dist - r - c
        closest_cable = jnp.argmin(box_margin)
        platform_margin = jnp.where(valid, box_margin[closest_cable], jnp.nan)
    else:
        box_dist = jnp.full(m, jnp.inf)
        platform_margin = jnp.asarray(jnp.inf)
        closest_cable = jnp.zeros((), dtype=int)
    free = valid & (cable_margin >= 0) & (platform_margin >= 0)
    return Interference(
        cable_margin=cable_margin, platform_margin=platform_margin, closest_pair=closest_pair,
        closest_cable=closest_cable, free=free, valid=valid, pair_distance=dist, pair_margin=margin,
        platform_distance=box_dist, pairs=tuple(map(tuple, pairs.tolist())),
    )


def interference(
    robot: Robot, geometry: InverseGeometry | DirectGeometry, settings: InterferenceSettings = DEFAULT
) -> Interference:
    """Cable-cable and cable-platform interference at one pose (module docstring).

    Parameters:

    - `robot`: the `Robot` (cable areas give the diameters; its attachments the default platform box).
    - `geometry`: an `InverseGeometry` (straight cables from the sheave exits to the attachments) or a
      `DirectGeometry` (sagging catenaries of the useful segments; chords with `settings.sag = False`),
      one pose; jittable and vmappable over poses (`jax.vmap(lambda g: interference(robot, g))`).
    - `settings`: an `InterferenceSettings` (samples, clearance, shared-end angle, platform box).

    Returns:

    - `Interference`: `cable_margin`, `platform_margin` (m; negative: interference), `closest_pair`,
      `closest_cable`, `free`, `valid` (False where the geometry is NaN, e.g. an unconverged direct solve:
      margins NaN, `free` False) and the per-pair and per-cable distances.
    """
    if not isinstance(settings, InterferenceSettings):
        raise TypeError(f"settings: expected InterferenceSettings, got {type(settings).__name__}")
    shapes = cable_shapes(robot, geometry, settings)
    R = geometry.rotation if robot.rigid_body else None
    return shape_interference(robot, shapes, geometry.p, R, settings)
