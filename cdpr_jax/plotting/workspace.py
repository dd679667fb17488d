"""Figures of the workspace kinds (`accuracy.workspace`): the straight- and sagging-cable verdicts side by
side.

- `margins_<kind>`: on up to `maps.MAX_SLICES` horizontal slices, the kind's margin of the sagging cables as
  a colour map (diverging about 0: inside positive), the border of the sagging verdict (solid) and of the
  straight one (dashed), and the poses where they disagree marked;
- `hull_<kind>`: the 3-D convex hulls of both verdicts' poses (box grids with 4 or more poses in a
  verdict; `scipy.spatial.ConvexHull`), the sagging one shaded, the straight one as a wireframe.

Returns `{path: {panel: finite data points drawn}}` as `maps.map_figures` does.
"""

from __future__ import annotations

import logging
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import TwoSlopeNorm
from matplotlib.lines import Line2D

from .maps import cell_extent, plan_axes, slice_levels, zoom_view
from .style import LEGEND_FONTSIZE, FigureOptions, save_counted

log = logging.getLogger(__name__)

MARGIN_LABELS = {
    "static": "capacity margin of the weight (N)",
    "wrench-feasible": "capacity margin over the wrench vertices (N)",
    "wrench-closure": "wrench-closure margin (-)",
    "interference": "interference margin (m)",
    "robust": "least tension margin over the modulus box (N)",
    "tolerance": r"tolerance $-\ \Delta p_{max}$ (mm)",
}


def _verdicts(res: dict, kind: str, sag: bool):
    """`(main, other, margin)`: the verdict drawn solid, the straight one (None where the kind has one model
    only) and the margin drawn."""
    if f"{kind}_straight" in res:
        straight = np.asarray(res[f"{kind}_straight"], dtype=bool)
        if sag:
            return np.asarray(res[f"{kind}_sag"], dtype=bool), straight, np.asarray(res["margin_sag"], float)
        return straight, None, np.asarray(res["margin_straight"], float)
    return np.asarray(res["workspace"], dtype=bool), None, np.asarray(res["margin"], float)


def workspace_figures(out: Path, robot: str, res: dict, shape, bounds, kind: str, *, sag: bool = True,
                      options: FigureOptions | None = None) -> dict[Path, dict[str, int]]:
    """The figures of a workspace map on a grid of `shape` (nx, ny, nz) (module docstring)."""
    out = Path(out)
    nx, ny, nz = shape
    P = np.asarray(res["p_ini"])[:, :3]
    main, other, margin = _verdicts(res, kind, sag)
    label = MARGIN_LABELS[kind]
    names = ("sagging cables", "straight cables") if other is not None else ("workspace", None)
    written = {}
    X = P.reshape(nx, ny, nz, 3)
    M = np.where(np.isfinite(margin), margin, np.nan).reshape(shape)
    ks = slice_levels(M)
    if ks:
        fig, axes = plt.subplots(1, len(ks), figsize=(4.4 * len(ks) + 0.8, 4.5), squeeze=False,
                                 layout="constrained")
        view = zoom_view(X, np.isfinite(M))
        finite = M[np.isfinite(M)]
        lim = float(np.max(np.abs(finite))) or 1.0
        norm = TwoSlopeNorm(0.0, -lim, lim)
        for ax, k in zip(axes[0], ks, strict=True):
            ax.imshow(M[:, :, k].T, origin="lower", extent=cell_extent(X[:, :, k]), norm=norm, cmap="RdBu",
                      interpolation="nearest")
            xs, ys = X[:, 0, k, 0], X[0, :, k, 1]
            handles = []
            for mask, style, name in ((main, "-", names[0]), (other, "--", names[1])):
                if mask is None:
                    continue
                m = mask.reshape(shape)[:, :, k].astype(float)
                if len(xs) > 1 and len(ys) > 1 and 0 < m.sum() < m.size:
                    ax.contour(xs, ys, m.T, levels=[0.5], colors="k", linestyles=style, linewidths=1.2)
                    handles.append(Line2D([], [], color="k", linestyle=style, label=name))
            if other is not None:
                diff = (main != other).reshape(shape)[:, :, k]
                if diff.any():
                    Xd = X[:, :, k][diff]
                    handles.append(ax.scatter(Xd[:, 0], Xd[:, 1], s=14, marker="x", color="k",
                                              label=f"sag changes the verdict ({int(diff.sum())})"))
            n_in = int(main.reshape(shape)[:, :, k].sum())
            ax.set_title(f"z = {X[0, 0, k, 2]:.2f} m ({n_in} in)")
            ax.set_label(f"z = {X[0, 0, k, 2]:.2f} m")
            plan_axes(ax, view)
            if handles:
                ax.legend(handles=handles, loc="upper right", fontsize=LEGEND_FONTSIZE)
        fig.colorbar(plt.cm.ScalarMappable(norm, "RdBu"), ax=list(axes[0]), label=label, shrink=0.9)
        fig.suptitle(f"{robot}: {kind} workspace, margin on horizontal slices")
        path, counts = save_counted(fig, out, f"margins_{kind.replace('-', '_')}", options)
        written[path] = counts
    if nz > 1 and main.sum() >= 4:
        written.update(_hull_figure(out, robot, P, main, other, names, kind, options))
    return written


def _hull(ax, pts, **kw):
    """Draw the convex hull of `pts` (k, 3) on `ax`; the number of its faces (0 when degenerate)."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        h = ConvexHull(pts)
    except (QhullError, ValueError):
        ax.scatter(*pts.T, s=4, **{k: v for k, v in kw.items() if k == "color"})
        return 0
    ax.plot_trisurf(pts[:, 0], pts[:, 1], pts[:, 2], triangles=h.simplices, **kw)
    return len(h.simplices)


def _hull_figure(out, robot, P, main, other, names, kind, options):
    fig = plt.figure(figsize=(7.5, 6.2), layout="constrained")
    ax = fig.add_subplot(projection="3d", label="hull")
    faces = _hull(ax, P[main], color="tab:blue", alpha=0.35, edgecolor="none")
    handles = [Line2D([], [], color="tab:blue", lw=6, alpha=0.35,
                      label=f"{names[0]} ({int(main.sum())} poses, {faces} faces)")]
    if other is not None and other.sum() >= 4:
        _hull(ax, P[other], color=(0, 0, 0, 0), edgecolor="k", linewidth=0.3)
        handles.append(Line2D([], [], color="k", lw=0.6, label=f"{names[1]} ({int(other.sum())} poses)"))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.legend(handles=handles, loc="upper left", fontsize=LEGEND_FONTSIZE)
    ax.set_title(f"{robot}: {kind} workspace, convex hulls")
    path, counts = save_counted(fig, out, f"hull_{kind.replace('-', '_')}", options)
    return {path: counts}
