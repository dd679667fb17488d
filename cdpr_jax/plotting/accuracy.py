"""Figures of the accuracy study (acc. Figs. 9-13).

`workspace_dp_max_mm` / `slices_dp_max_mm` (Fig. 9, `maps.map_figures`), `omega` (Fig. 10: the uncertainty
region Omega as a 3-D convex hull with its x-y and x-z projections), `helix` (Figs. 11-12: the print path
in 3-D coloured by `Delta p_max`, `Delta p_max` / `Delta p_n` and the components against height) and
`planes_dp_z` (Fig. 13: the `Delta p_z` min and max surfaces over each plane's accessible region, and the
map of the largest drop). Constrained layout, units on every axis; each function returns `{path: {panel:
finite data points drawn}}` (`style.drawn_counts`).
"""

from __future__ import annotations

import logging
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import Normalize
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from .maps import LABELS, cell_extent, map_figures
from .style import LEGEND_FONTSIZE, FigureOptions, save_counted

DELTA_CMAP = "plasma"
"""The colour map of `|delta p|` in the Omega figure (acc. Fig. 10 colours Omega's points by it)."""

log = logging.getLogger(__name__)

MIN_COLOUR, MAX_COLOUR = "tab:blue", "tab:red"


def _hull(points: np.ndarray):
    """`scipy.spatial.ConvexHull` of `points`, None where they are too few or degenerate."""
    from scipy.spatial import ConvexHull, QhullError

    if len(points) <= points.shape[1]:
        return None
    try:
        return ConvexHull(points)
    except (QhullError, ValueError):
        return None


def omega_figure(out: Path, omegas: dict, *, title: str = "", options: FigureOptions | None = None) -> dict:
    """Omega at each point (acc. Fig. 10): one row per point, the 3-D convex hull of the positions over
    the modulus box (vertex images and interior samples) drawn as a surface, and its projections on the
    x-y plane (Fig. 10 c/d) and the x-z plane with the 2-D hull outline; coordinates relative to the
    nominal position `p_n` (mm), every position coloured by `|delta p| = |p - p_n|` as in Fig. 10 (one
    colour bar per point), the maximiser `p*` of `Delta p_max` marked.

    `omegas[tag]`: `points (n, 3)` (m, converged solves only), `p_n`, `p_star`, `volume` (m^3),
    `p_ini`."""
    from mpl_toolkits.mplot3d.art3d import Poly3DCollection

    tags = [t for t, o in omegas.items() if len(o["points"])]
    for t in set(omegas) - set(tags):
        log.warning("Omega at %s: no converged position: left out of the figure", t)
    if not tags:
        return {}
    fig = plt.figure(figsize=(13.5, 4.4 * len(tags) + 0.6), layout="constrained")
    gs = fig.add_gridspec(len(tags), 3, width_ratios=[1.3, 1, 1])
    for r, tag in enumerate(tags):
        o = omegas[tag]
        d = 1e3 * (np.asarray(o["points"]) - np.asarray(o["p_n"]))
        star = 1e3 * (np.asarray(o["p_star"]) - np.asarray(o["p_n"]))
        ax = fig.add_subplot(gs[r, 0], projection="3d", label=f"{tag} 3-D")
        row = [ax]
        hull = _hull(d)
        if hull is not None:
            ax.add_collection3d(Poly3DCollection(d[hull.simplices], facecolor="tab:cyan", edgecolor="0.3",
                                                 linewidth=0.3, alpha=0.35))
        dp = np.linalg.norm(d, axis=1)  # |delta p| = |p - p_n| (mm), the colour of every point (Fig. 10)
        norm = Normalize(0.0, max(float(np.max(dp)), 1e-12))
        sc = ax.scatter(d[:, 0], d[:, 1], d[:, 2], s=6, c=dp, cmap=DELTA_CMAP, norm=norm, depthshade=False)
        ax.scatter(*star, color="red", marker="*", s=90, depthshade=False)
        ax.scatter(0, 0, 0, color="black", marker="+", s=80, depthshade=False)
        ax.set_xlabel(r"$x - x_n$ (mm)")
        ax.set_ylabel(r"$y - y_n$ (mm)")
        ax.set_zlabel(r"$z - z_n$ (mm)", labelpad=6)
        for axis, n in ((ax.xaxis, 4), (ax.yaxis, 4), (ax.zaxis, 5)):
            axis.set_major_locator(plt.MaxNLocator(n))
        ax.set_box_aspect(None, zoom=0.8)  # a cube: the projections beside it have equal scales
        p = np.asarray(o["p_ini"])
        ax.set_title(f"Omega at {tag} ({p[0]:g}, {p[1]:g}, {p[2]:g}) m: {o['volume']:.3g} m$^3$",
                     fontsize=10)
        for c, (i, j, plane) in enumerate(((0, 1, "x-y"), (0, 2, "x-z"))):
            ax2 = fig.add_subplot(gs[r, 1 + c], label=f"{tag} {plane}")
            h2 = _hull(d[:, [i, j]])
            if h2 is not None:
                v = d[h2.vertices][:, [i, j]]
                ax2.fill(v[:, 0], v[:, 1], color="tab:cyan", alpha=0.3, lw=0)
                v = np.vstack([v, v[:1]])
                ax2.plot(v[:, 0], v[:, 1], "-", color="tab:blue", lw=1.2)
            ax2.scatter(d[:, i], d[:, j], s=6, c=dp, cmap=DELTA_CMAP, norm=norm)
            ax2.plot(star[i], star[j], "*", color="red", ms=10)
            ax2.plot(0, 0, "+", color="black", ms=10, mew=1.5)
            ax2.set_xlabel(rf"${'xyz'[i]} - {'xyz'[i]}_n$ (mm)")
            ax2.set_ylabel(rf"${'xyz'[j]} - {'xyz'[j]}_n$ (mm)")
            ax2.set_aspect("equal", adjustable="datalim")
            ax2.set_title(f"{tag}: projection on the {plane} plane", fontsize=10)
            row.append(ax2)
        fig.colorbar(sc, ax=row, label=r"$|\delta p| = |p - p_n|$ (mm)", shrink=0.85)
    handles = [
        Patch(facecolor="tab:cyan", alpha=0.35, edgecolor="tab:blue", label="convex hull of Omega"),
        Line2D([], [], ls="", marker="o", ms=4, color=plt.get_cmap(DELTA_CMAP)(0.6),
               label=r"positions over the modulus box (colour: $|\delta p|$)"),
        Line2D([], [], ls="", marker="*", color="red", ms=10, label=r"maximiser of $\Delta p_{max}$"),
        Line2D([], [], ls="", marker="+", color="black", ms=10, label=r"nominal position $p_n$"),
    ]
    fig.legend(handles=handles, loc="outside lower center", ncols=4, fontsize=LEGEND_FONTSIZE)
    if title:
        fig.suptitle(title)
    path, counts = save_counted(fig, out, "omega", options)
    return {path: counts}


def helix_figure(out: Path, helix: dict, path_xyz: np.ndarray | None = None, *, title: str = "",
                 options: FigureOptions | None = None):
    """The helical print path (acc. Figs. 11-12): in 3-D coloured by `Delta p_max` (the full path thin and
    grey, `path_xyz` when given, else the evaluated poses), `Delta p_max` and `Delta p_n` against height,
    and the components of `Delta p_max` against height. `{}` with a warning when no pose is accessible."""
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    P = np.asarray(helix["p_ini"])
    ok = np.asarray(helix["accessible"], dtype=bool) & np.isfinite(helix["dp_max_mm"])
    if not ok.any():
        log.warning("helix: no accessible pose with a finite Delta p_max: no helix figure")
        return {}
    v = np.asarray(helix["dp_max_mm"])
    z = P[:, 2]
    fig = plt.figure(figsize=(15, 5.0), layout="constrained")
    ax = fig.add_subplot(1, 3, 1, projection="3d", label="helix 3-D")
    full = P if path_xyz is None else np.asarray(path_xyz)
    # colour the path between consecutive evaluated poses that are both accessible, interpolated in height
    i = np.clip(np.searchsorted(z, full[:, 2], side="right") - 1, 0, max(len(z) - 2, 0))
    lit = ok[i] & ok[np.minimum(i + 1, len(z) - 1)] & (full[:, 2] >= z[0]) & (full[:, 2] <= z[-1])
    colour = np.interp(full[:, 2], z[ok], v[ok])
    seg = lit[:-1] & lit[1:]
    ax.plot(full[:, 0], full[:, 1], full[:, 2], "-", color="0.75", lw=0.6, label="path, inaccessible part")
    norm = plt.Normalize(v[ok].min(), v[ok].max() if v[ok].max() > v[ok].min() else v[ok].min() + 1)
    lc = Line3DCollection(np.stack([full[:-1], full[1:]], axis=1)[seg], cmap="plasma", norm=norm, lw=2.0)
    lc.set_array(0.5 * (colour[:-1] + colour[1:])[seg])
    ax.add_collection3d(lc)
    sc = ax.scatter(P[ok, 0], P[ok, 1], P[ok, 2], c=v[ok], cmap="plasma", norm=norm, s=9, edgecolor="k",
                    linewidth=0.3, depthshade=False, label=f"evaluated poses ({int(ok.sum())} accessible)")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    for axis in (ax.xaxis, ax.yaxis):
        axis.set_major_locator(plt.MaxNLocator(3))
    ax.set_box_aspect((1, 1, 1.5), zoom=0.9)
    ax.set_title(r"path coloured by $\Delta p_{max}$ (interpolated between the poses)", fontsize=10)
    fig.colorbar(sc, ax=ax, shrink=0.7, pad=0.02, label=LABELS["dp_max_mm"])
    ax.legend(loc="upper left", fontsize=LEGEND_FONTSIZE)
    ax1 = fig.add_subplot(1, 3, 2, label="helix norms")
    ax1.plot(z[ok], v[ok], "o-", ms=3, label=r"$\Delta p_{max}$")
    ax1.plot(z[ok], np.asarray(helix["dp_n_mm"])[ok], "s--", ms=3, label=r"$\Delta p_n$")
    ax1.set_xlabel("height z (m)")
    ax1.set_ylabel("error norm (mm)")
    ax1.legend(fontsize=LEGEND_FONTSIZE)
    ax1.set_title(r"$\Delta p_{max}$ and $\Delta p_n$ along the path", fontsize=10)
    ax2 = fig.add_subplot(1, 3, 3, label="helix components")
    w = 1e3 * np.asarray(helix["dp_max_vec"])[ok]
    for c, lab in enumerate("xyz"):
        ax2.plot(z[ok], w[:, c], label=rf"$\Delta p_{lab}$")
    ax2.plot(z[ok], np.hypot(w[:, 0], w[:, 1]), "k--", label=r"$\Delta p_{xy}$")
    ax2.set_xlabel("height z (m)")
    ax2.set_ylabel("component (mm)")
    ax2.legend(fontsize=LEGEND_FONTSIZE)
    ax2.set_title(r"components of $\Delta \mathbf{p}_{max}$", fontsize=10)
    if title:
        fig.suptitle(title)
    path, counts = save_counted(fig, out, "helix", options)
    return {path: counts}


def planes_figure(out: Path, parts: dict, planes: dict, *, title: str = "",
                  options: FigureOptions | None = None):
    """`Delta p_z` over the box on horizontal planes (acc. Fig. 13), one column per plane with accessible
    poses: the min and max surfaces (legend) over the plane's grid, and a map of `Delta p_z` min (the
    largest drop) with its extreme marked. `planes[name]`: `z_m`, `shape (nx, ny)`. A plane without an
    accessible pose is left out with a warning; `{}` when none has one."""
    names = []
    for name, pl in planes.items():
        d = parts[name]
        if np.any(d["accessible"] & np.isfinite(d["dp_z_min_mm"]) & np.isfinite(d["dp_z_max_mm"])):
            names.append(name)
        else:
            log.warning("plane z = %g m: no accessible pose: left out of the plane figure", pl["z_m"])
    if not names:
        return {}
    fig = plt.figure(figsize=(6.2 * len(names), 9.2), layout="constrained")
    for c, name in enumerate(names):
        d, pl = parts[name], planes[name]
        nx, ny = pl["shape"]
        P = np.asarray(d["p_ini"]).reshape(nx, ny, 3)
        acc = np.asarray(d["accessible"], dtype=bool)
        Z = {f: np.where(acc & np.isfinite(d[f]), d[f], np.nan).reshape(nx, ny)
             for f in ("dp_z_min_mm", "dp_z_max_mm")}
        n_acc = int(np.isfinite(Z["dp_z_min_mm"]).sum())
        ax = fig.add_subplot(2, len(names), c + 1, projection="3d", label=f"z = {pl['z_m']:g} m surfaces")
        for f, col in (("dp_z_max_mm", MAX_COLOUR), ("dp_z_min_mm", MIN_COLOUR)):
            ax.plot_surface(P[..., 0], P[..., 1], Z[f], color=col, alpha=0.65, edgecolor="0.2", lw=0.2)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel(r"$\Delta p_z$ (mm)", labelpad=10)
        ax.zaxis.set_major_locator(plt.MaxNLocator(5))
        ax.set_box_aspect(None, zoom=0.85)
        ax.set_title(f"z = {pl['z_m']:g} m: {n_acc} accessible poses on a {nx} x {ny} grid", fontsize=10)
        handles = [Patch(color=col, alpha=0.65, label=rf"$\Delta p_z$ {tag} over the box ({where} surface)")
                   for col, tag, where in ((MAX_COLOUR, "max", "upper"), (MIN_COLOUR, "min", "lower"))]
        ax.legend(handles=handles, loc="upper left", fontsize=LEGEND_FONTSIZE)
        ax2 = fig.add_subplot(2, len(names), len(names) + c + 1, label=f"z = {pl['z_m']:g} m min map")
        zmin = Z["dp_z_min_mm"]
        im = ax2.imshow(zmin.T, origin="lower", extent=cell_extent(P), cmap="viridis",
                        interpolation="nearest")
        i = np.nanargmin(zmin)
        ax2.plot(*P.reshape(-1, 3)[i, :2], "r*", ms=11,
                 label=f"largest drop {zmin.flat[i]:.1f} mm at ({P.reshape(-1, 3)[i, 0]:.2f}, "
                 f"{P.reshape(-1, 3)[i, 1]:.2f}) m")
        ax2.set_xlabel("x (m)")
        ax2.set_ylabel("y (m)")
        ax2.set_aspect("equal")
        ax2.legend(loc="lower center", bbox_to_anchor=(0.5, 1.0), fontsize=LEGEND_FONTSIZE, frameon=False)
        fig.colorbar(im, ax=ax2, label=LABELS["dp_z_min_mm"], shrink=0.9)
    if title:
        fig.suptitle(title)
    path, counts = save_counted(fig, out, "planes_dp_z", options)
    return {path: counts}


def accuracy_figures(
    out: Path,
    parts: dict,
    omegas: dict,
    grid,
    planes: dict,
    *,
    robot: str = "am15",
    reading: str = "",
    path_xyz: np.ndarray | None = None,
    options: FigureOptions | None = None,
) -> dict[Path, dict[str, int]]:
    """Figures of the accuracy study (acc. Figs. 9-13) into `out`: workspace `Delta p_max` (3-D and
    slices, `parts["workspace"]` on the `grid` shape), Omega at the Table 1 points (`omega_figure`), the
    helix (`helix_figure`, `parts["helix"]`) and the planes (`planes_figure`, `parts[name]` for each name
    of `planes`). `reading` (e.g. "dead length rigid") goes into the titles. Returns `{path: {panel: finite
    data points drawn}}` (iterate it for the paths)."""
    tag = f"{robot}, {reading}" if reading else robot
    written = map_figures(out, tag, parts["workspace"], tuple(grid), field="dp_max_mm",
                          label=LABELS["dp_max_mm"], options=options)
    written |= omega_figure(out, omegas, title=f"{tag}: uncertainty regions Omega", options=options)
    written |= helix_figure(out, parts["helix"], path_xyz, title=f"{tag}: helical print path (reconstructed)",
                            options=options)
    written |= planes_figure(out, parts, planes, title=rf"{tag}: $\Delta p_z$ over the modulus box on planes",
                             options=options)
    return written


__all__ = ["accuracy_figures", "helix_figure", "omega_figure", "planes_figure"]
