"""A robot at a pose, drawn so that a user can check a robot file by eye (`cdpr-jax show`).

The frame's box, each cable's exit (and its universal-joint sheave, a circle in the cable's vertical
plane), the cables as the direct model's sagging elastic catenaries (`cable.catenary.profile`, from the
platform end back to the sheave; the straight chords of the inverse model where the direct model did not
converge), the platform (the convex hull of its attachment points, or the point mass) with its centre of
mass, and the cable numbers.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

from .style import FigureOptions, save

_BOX_EDGES = [(0, 1), (0, 2), (0, 4), (1, 3), (1, 5), (2, 3), (2, 6), (3, 7), (4, 5), (4, 6), (5, 7), (6, 7)]


def _catenary_points(robot, d, i: int, n: int = 40, sag_scale: float = 1.0) -> np.ndarray:
    """Cable `i`'s useful segment (n, 3) in the base frame, from its sheave exit to the platform; its
    deviation from the straight chord between those ends times `sag_scale`."""
    from ..cable.catenary import profile

    EA = float(np.asarray(robot.EA)[i])
    w = float(np.asarray(robot.linear_mass)[i] * robot.g)
    H, V, L = float(d.H_u[i]), float(d.V_uD[i]), float(d.useful_length[i])
    x, z = (np.asarray(a) for a in profile(H, V, L, EA, w, n))
    b, A = np.asarray(d.attachment)[i], np.asarray(robot.exits)[i]
    e = (b - A)[:2]
    e = e / max(np.linalg.norm(e), 1e-300)
    # the profile starts at the exit D: shift it so that its far end is the attachment point
    pts = np.stack([b[0] + (x - x[-1]) * e[0], b[1] + (x - x[-1]) * e[1], b[2] + (z - z[-1])], axis=1)
    u = np.linspace(0.0, 1.0, n)[:, None]
    chord = pts[0] + u * (pts[-1] - pts[0])
    return chord + sag_scale * (pts - chord)


def _hull_edges(P: np.ndarray) -> list[tuple[int, int]]:
    """Edges of the convex hull of the points `P` (k, 3): of its 3-D hull, or of the 2-D hull in their
    plane where they are coplanar (a flat platform); every pair for 2 or 3 points."""
    from scipy.spatial import ConvexHull, QhullError

    if len(P) <= 3:
        return [(a, b) for a in range(len(P)) for b in range(a + 1, len(P))]
    try:
        hull = ConvexHull(P)
        # an edge between two facets that are not coplanar (the triangulation's diagonals dropped)
        facets: dict[tuple[int, int], list[int]] = {}
        for f, simplex in enumerate(hull.simplices):
            for a, b in ((0, 1), (1, 2), (0, 2)):
                facets.setdefault(tuple(sorted((int(simplex[a]), int(simplex[b])))), []).append(f)
        n = hull.equations[:, :3]
        return sorted(e for e, fs in facets.items() if len(fs) != 2 or abs(n[fs[0]] @ n[fs[1]]) < 1 - 1e-9)
    except QhullError:
        c = P - P.mean(axis=0)
        _, _, vt = np.linalg.svd(c)
        hull = ConvexHull(c @ vt[:2].T)
        v = list(hull.vertices)
        return [(v[k], v[(k + 1) % len(v)]) for k in range(len(v))]


def robot_figure(robot, inv, direct, out: Path | str, *, title: str = "", sag_scale: float = 1.0,
                 options: FigureOptions | None = None) -> Path:
    """Draw `robot` at the pose of its inverse model `inv` with the direct model `direct` (single-pose host
    arrays: `InverseGeometry`, `DirectGeometry`) and save it to `out` (its suffix the format); each cable's
    sag (its deviation from the chord) drawn `sag_scale` times (1: as it is). Returns the path written."""
    fig = plt.figure(figsize=(8.0, 6.5), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    lo, hi = np.asarray(robot.frame_min), np.asarray(robot.frame_max)
    corners = np.array([[lo[0] if i & 4 == 0 else hi[0], lo[1] if i & 2 == 0 else hi[1],
                         lo[2] if i & 1 == 0 else hi[2]] for i in range(8)])
    for a, b in _BOX_EDGES:
        ax.plot(*corners[[a, b]].T, color="0.45", lw=0.9, ls="--")
    A = np.asarray(robot.exits)
    ax.scatter(*A.T, color="k", s=12, label="exits")
    if robot.pulley.kind == "universal":
        t = np.linspace(0.0, 2 * np.pi, 48)
        r = float(robot.pulley.radius)
        for i, Hc in enumerate(np.asarray(inv.sheave_centre)):
            e = np.asarray(inv.attachment)[i, :2] - A[i, :2]
            e = np.r_[e / max(np.linalg.norm(e), 1e-300), 0.0]
            ring = Hc + r * (np.cos(t)[:, None] * e + np.sin(t)[:, None] * np.array([0.0, 0.0, 1.0]))
            ax.plot(*ring.T, color="tab:gray", lw=0.8)
    sag = bool(np.all(np.isfinite(np.asarray(direct.p))))
    b = np.asarray(direct.attachment if sag else inv.attachment)
    for i in range(robot.n_cables):
        if sag:
            pts = _catenary_points(robot, direct, i, sag_scale=sag_scale)
        else:
            pts = np.stack([np.asarray(inv.exit)[i], b[i]])
        label = f"cables (sagging, sag x {sag_scale:g})" if sag else "cables (straight: no direct solution)"
        ax.plot(*pts.T, color="tab:blue", lw=1.2, label=label if i == 0 else None)
        mid = pts[len(pts) // 2]
        ax.text(*mid, str(i + 1), fontsize=8, color="tab:blue")
    p = np.asarray(direct.p if sag else inv.p)
    if robot.rigid_body:
        for a, c in _hull_edges(b):
            ax.plot(*b[[a, c]].T, color="tab:red", lw=1.5)
        R = np.asarray(direct.rotation if sag else inv.rotation)
        cog = p + R @ np.asarray(robot.cog)
        ax.scatter(*cog, color="tab:red", marker="x", s=40, label="centre of mass")
    else:
        ax.scatter(*p, color="tab:red", s=40, label="platform")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_box_aspect(np.maximum(hi - lo, 1e-9))
    ax.set_title(title or robot.name, fontsize=10)
    ax.legend(loc="upper left", fontsize=8)
    path = Path(out)
    opts = options or FigureOptions(format=path.suffix.lstrip(".") or "png")
    return save(fig, path.parent, path.stem, opts)
