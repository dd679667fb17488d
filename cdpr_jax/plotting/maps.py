"""Workspace maps of `Delta p_n` / `Delta p_max` on box and plane grids (acc. Fig. 9), and the worst case
with compensated commanded lengths beside the rigid ones (`compensation_figure`: one colour scale for both,
and their ratio).

The slices (`map_figures`) draw only the levels that hold finite values (`slice_levels`), each on its own
colour scale (`level_norm`: a log scale where the level's values span `LOG_DECADES` decades or more), and a
pose with no finite neighbour on its level as a marker at the pose (`isolated`), not as a grid cell: a
lone pose of a coarse grid would otherwise fill a cell as wide as the grid spacing (metres).

Every figure uses the constrained layout, labels every axis with its unit and returns, per written file,
the number of finite data points each panel drew (`style.drawn_counts`). A field with no accessible
finite pose gives no figure and a warning, never an exception.
"""

from __future__ import annotations

import logging
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.colors import LogNorm, Normalize

from .style import LEGEND_FONTSIZE, FigureOptions, save_counted

log = logging.getLogger(__name__)

LABELS = {
    "dp_n_mm": r"$\Delta p_n$ (mm)",
    "dp_max_mm": r"$\Delta p_{max}$ (mm)",
    "delta_p_mm": r"$\delta p$ (mm)",
    "dp_z_min_mm": r"$\Delta p_{z,min}$ (mm)",
    "dp_z_max_mm": r"$\Delta p_{z,max}$ (mm)",
    "dp_max_comp_mm": r"$\Delta p_{max}$, compensated lengths (mm)",
    "delta_p_comp_mm": r"$\delta p$, compensated lengths (mm)",
    "dp_z_min_comp_mm": r"$\Delta p_{z,min}$, compensated lengths (mm)",
    "dp_z_max_comp_mm": r"$\Delta p_{z,max}$, compensated lengths (mm)",
    "comp_residual_mm": r"compensation residual $|p(L_{comp}, E_{nom}) - p|$ (mm)",
}
"""Axis / colour-bar labels (with units) of the map fields."""

MAX_SLICES = 4
LOG_DECADES = 2.0
"""A slice whose positive values span at least this many decades gets a log colour scale."""


def _field_grid(res: dict, field: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
    """A per-pose field on the `(nx, ny, nz)` grid, NaN outside the accessible workspace."""
    f = np.where(res["accessible"], field, np.nan)
    return f.reshape(shape)


def slice_levels(grid: np.ndarray, n: int = MAX_SLICES) -> list[int]:
    """Up to `n` indices of the last axis of `grid (nx, ny, nz)` where it has finite values, spread evenly
    over those levels (the lowest and the highest included); `[]` when it has none."""
    levels = np.flatnonzero(np.isfinite(grid).any(axis=(0, 1)))
    if len(levels) == 0:
        return []
    picks = np.linspace(0, len(levels) - 1, min(n, len(levels)))
    return sorted({int(levels[int(round(i))]) for i in picks})


def cell_extent(X: np.ndarray) -> list[float]:
    """`imshow` extent of one level `(nx, ny, 3)` of a grid: cells centred on the grid poses."""
    x, y = X[:, 0, 0], X[0, :, 1]
    dx = (x[-1] - x[0]) / (len(x) - 1) if len(x) > 1 else 1.0
    dy = (y[-1] - y[0]) / (len(y) - 1) if len(y) > 1 else 1.0
    return [x[0] - dx / 2, x[-1] + dx / 2, y[0] - dy / 2, y[-1] + dy / 2]


def level_norm(values: np.ndarray) -> Normalize:
    """The colour scale of one slice: its finite values' range (widened by 0.5 either side when they are
    all equal); `LogNorm` when they are all positive and span `LOG_DECADES` decades or more."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    lo, hi = (float(v.min()), float(v.max())) if v.size else (0.0, 1.0)
    if lo > 0 and np.log10(hi / lo) >= LOG_DECADES:
        return LogNorm(lo, hi)
    if hi <= lo:
        lo, hi = lo - 0.5, hi + 0.5
    return Normalize(lo, hi)


def isolated(level: np.ndarray) -> np.ndarray:
    """`(nx, ny)` mask of the finite cells of `level` none of whose 8 neighbours is finite."""
    ok = np.isfinite(level)
    padded = np.pad(ok, 1)
    nx, ny = ok.shape
    neighbours = sum(padded[1 + i:1 + i + nx, 1 + j:1 + j + ny]
                     for i in (-1, 0, 1) for j in (-1, 0, 1) if (i, j) != (0, 0))
    return ok & (neighbours == 0)


def draw_level(ax, X: np.ndarray, level: np.ndarray, norm: Normalize, cmap: str) -> None:
    """One level `(nx, ny)` of a field on the poses `X (nx, ny, 3)`: an image of grid cells centred on the
    poses, and the `isolated` poses as markers of the same colour scale instead of cells."""
    lone = isolated(level)
    ax.imshow(np.where(lone, np.nan, level).T, origin="lower", extent=cell_extent(X), norm=norm, cmap=cmap,
              interpolation="nearest")
    if lone.any():
        ax.scatter(X[lone][:, 0], X[lone][:, 1], c=level[lone], norm=norm, cmap=cmap, s=60, marker="o",
                   edgecolors="k", linewidths=0.8, zorder=3)


def zoom_view(X: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """`[[x0, x1], [y0, y1]]`: the cells of the grid `X (nx, ny, nz, 3)` where `ok (nx, ny, nz)` on any
    level, grown by one cell (within the grid's own cells): the slices' view of the accessible poses."""
    ext = np.array(cell_extent(X[:, :, 0])).reshape(2, 2)
    xy = X[ok][:, :2]
    cell = np.array([ext[0, 1] - ext[0, 0], ext[1, 1] - ext[1, 0]]) / np.array(X.shape[:2])
    lo, hi = xy.min(axis=0) - 1.5 * cell, xy.max(axis=0) + 1.5 * cell
    return np.stack([np.maximum(lo, ext[:, 0]), np.minimum(hi, ext[:, 1])], axis=-1)


def plan_axes(ax, view: np.ndarray) -> None:
    """An x-y plan view: labels with units, the zoom `view` (`zoom_view`), equal scales."""
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_xlim(view[0])
    ax.set_ylim(view[1])
    ax.set_aspect("equal")


def map_figures(
    out: Path,
    robot: str,
    res: dict,
    shape: tuple[int, int, int],
    field: str = "dp_n_mm",
    label: str | None = None,
    *,
    options: FigureOptions | None = None,
) -> dict[Path, dict[str, int]]:
    """Workspace figures of a statics (or worst-case) map on a box or plane grid of `shape` (acc. Fig. 9).

    `workspace_<field>`: accessible poses coloured by the field (3-D, box grids only); `slices_<field>`:
    the field on up to `MAX_SLICES` horizontal slices chosen among the levels that hold accessible poses,
    each with its own colour bar (`level_norm`), lone poses as markers (`draw_level`); `components_dp_n`:
    the components of `Delta p_n` on the middle of those slices. Returns `{path: {panel: finite data points
    drawn}}` (iterate it for the paths); `{}` with a warning when no accessible pose has
    a finite `field`.
    """
    label = label or LABELS.get(field, field)
    out = Path(out)
    nx, ny, nz = shape
    P = np.asarray(res["p_ini"])[:, :3]  # positions (a rigid body's orientation is constant)
    unit = "deg" if field.endswith("_deg") else "mm"
    vals = np.asarray(res[field], dtype=float)
    acc = np.asarray(res["accessible"], dtype=bool) & np.isfinite(vals)
    if not acc.any():
        log.warning("%s: no accessible pose with a finite %s: no map figures", robot, field)
        return {}
    written = {}
    if nz > 1:
        fig = plt.figure(figsize=(7.5, 6.2), layout="constrained")
        ax = fig.add_subplot(projection="3d", label="workspace")
        sc = ax.scatter(P[acc, 0], P[acc, 1], P[acc, 2], c=vals[acc], cmap="viridis", s=10, depthshade=False)
        masked = np.where(acc, vals, np.nan)
        for i, tag, mark in ((np.nanargmin(masked), "min", "v"), (np.nanargmax(masked), "max", "^")):
            ax.scatter(*P[i], color="red", s=70, marker=mark, label=f"{tag} {vals[i]:.1f} {unit} at "
                       f"({P[i, 0]:.2f}, {P[i, 1]:.2f}, {P[i, 2]:.2f}) m")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        ax.set_box_aspect(None, zoom=0.85)
        fig.colorbar(sc, ax=ax, shrink=0.65, pad=0.08, label=label)
        ax.legend(loc="upper left", fontsize=LEGEND_FONTSIZE)
        ax.set_title(f"{robot}: accessible static workspace ({int(acc.sum())} of {len(P)} poses)")
        path, counts = save_counted(fig, out, f"workspace_{field}", options)
        written[path] = counts
    grid = _field_grid(res, np.where(acc, vals, np.nan), shape)
    X = P.reshape(nx, ny, nz, 3)
    ks = slice_levels(grid)
    fig, axes = plt.subplots(1, len(ks), figsize=(4.2 * len(ks) + 0.6, 4.3), squeeze=False,
                             layout="constrained")
    view = zoom_view(X, np.isfinite(grid))
    for ax, k in zip(axes[0], ks, strict=True):
        norm = level_norm(grid[:, :, k])
        draw_level(ax, X[:, :, k], grid[:, :, k], norm, "viridis")
        n_ok = int(np.isfinite(grid[:, :, k]).sum())
        ax.set_title(f"z = {X[0, 0, k, 2]:.2f} m ({n_ok} pose{'s' * (n_ok != 1)})")
        ax.set_label(f"z = {X[0, 0, k, 2]:.2f} m")
        plan_axes(ax, view)
        fig.colorbar(plt.cm.ScalarMappable(norm, "viridis"), ax=ax, label=label, shrink=0.9)
    fig.suptitle(f"{robot}: {label} on horizontal slices (accessible poses)")
    path, counts = save_counted(fig, out, f"slices_{field}", options)
    written[path] = counts
    if "dp_n" in res and field == "dp_n_mm":
        k = ks[len(ks) // 2]
        fig, axes = plt.subplots(1, 3, figsize=(12.5, 3.9), layout="constrained")
        for c, ax in enumerate(axes):
            comp = _field_grid(res, np.where(acc, 1e3 * np.asarray(res["dp_n"])[:, c], np.nan), shape)
            comp = comp[:, :, k]
            lim = float(np.nanmax(np.abs(comp))) or 1.0
            norm = Normalize(-lim, lim)
            draw_level(ax, X[:, :, k], comp, norm, "coolwarm")
            fig.colorbar(plt.cm.ScalarMappable(norm, "coolwarm"), ax=ax,
                         label=rf"$\Delta p_{{n,{'xyz'[c]}}}$ (mm)", shrink=0.9)
            ax.set_title(f"{'xyz'[c]} component, z = {X[0, 0, k, 2]:.2f} m")
            plan_axes(ax, view)
        fig.suptitle(rf"{robot}: components of $\Delta p_n$")
        path, counts = save_counted(fig, out, "components_dp_n", options)
        written[path] = counts
    return written


def compensation_figure(
    out: Path,
    robot: str,
    res: dict,
    shape: tuple[int, int, int],
    field: str = "dp_max_mm",
    compensated: str = "dp_max_comp_mm",
    *,
    note: str = "",
    options: FigureOptions | None = None,
) -> dict[Path, dict[str, int]]:
    """`compensation_<field>`: the worst-case map `field` with the rigid inverse model's commanded lengths
    beside `compensated` (the same quantity with the compensated lengths) on ONE colour scale from 0, and
    their ratio compensated / rigid, one row per horizontal slice (up to `MAX_SLICES` of the levels where
    both are finite; one row for a plane). `note` (the dead-length reading, the modulus box) goes into the
    title. Returns `{path: {panel: finite data points drawn}}`; `{}` with a warning when no accessible
    pose has both finite."""
    out = Path(out)
    nx, ny, nz = shape
    P = np.asarray(res["p_ini"])[:, :3]  # positions (a rigid body's orientation is constant)
    a, b = (np.asarray(res[f], dtype=float) for f in (field, compensated))
    ok = np.asarray(res["accessible"], dtype=bool) & np.isfinite(a) & np.isfinite(b)
    if not ok.any():
        log.warning("%s: no accessible pose with both %s and %s finite: no compensation figure", robot,
                    field, compensated)
        return {}
    A, B = (_field_grid(res, np.where(ok, v, np.nan), shape) for v in (a, b))
    ratio = B / A
    X = P.reshape(nx, ny, nz, 3)
    ks = slice_levels(A)
    view = zoom_view(X, np.isfinite(A))
    vmax = float(max(np.nanmax(A), np.nanmax(B))) or 1.0
    r_lo, r_hi = float(np.nanmin(ratio)), float(np.nanmax(ratio))
    if r_hi <= r_lo:
        r_lo, r_hi = r_lo - 0.01, r_hi + 0.01
    label = LABELS.get(field, field)
    fig, axes = plt.subplots(len(ks), 3, figsize=(12.8, 3.9 * len(ks) + 0.5), squeeze=False,
                             layout="constrained")
    for row, k in zip(axes, ks, strict=True):
        z = X[0, 0, k, 2]
        ext = cell_extent(X[:, :, k])
        for ax, grid, what in ((row[0], A, "rigid lengths (inverse model)"),
                               (row[1], B, "compensated lengths")):
            im = ax.imshow(grid[:, :, k].T, origin="lower", extent=ext, vmin=0.0, vmax=vmax, cmap="viridis",
                           interpolation="nearest")
            ax.set_title(f"{what}, z = {z:.2f} m")
            ax.set_label(f"{what}, z = {z:.2f} m")
            plan_axes(ax, view)
        fig.colorbar(im, ax=row[:2].tolist(), label=label, shrink=0.9)
        im = row[2].imshow(ratio[:, :, k].T, origin="lower", extent=ext, vmin=r_lo, vmax=r_hi, cmap="magma",
                           interpolation="nearest")
        row[2].set_title(f"ratio compensated / rigid, z = {z:.2f} m")
        row[2].set_label(f"ratio, z = {z:.2f} m")
        plan_axes(row[2], view)
        fig.colorbar(im, ax=row[2], label="ratio compensated / rigid (-)", shrink=0.9)
    n = int(ok.sum())
    name = label.removesuffix(" (mm)")
    fig.suptitle(f"{robot}: {name} with the rigid and with the compensated cable lengths\n"
                 + (f"{note}; " if note else "") + f"{n} accessible pose{'s' * (n != 1)}, max "
                 f"{np.nanmax(A):.1f} -> {np.nanmax(B):.1f} mm")
    path, counts = save_counted(fig, out, f"compensation_{field}", options)
    return {path: counts}
