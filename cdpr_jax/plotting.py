"""Figures of dynamics runs in the spirit of the dynamics paper's Figs. 7-8, 10-11 and 13-18.

Matplotlib; called only from the I/O edge (`study`, CLI, notebooks). The CLI selects the non-interactive
Agg backend; importing this module leaves the backend alone (so notebooks keep inline figures).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np

STYLES = {"linear-frozen": "-.", "linear-current": ":", "log": "-", "log-damped": "--"}


def _style(law: str) -> str:
    return STYLES.get(law, "-")


def dynamics_figures(out: Path, robot: str, kind: str, runs) -> list[Path]:
    paths = []
    ts = np.asarray(runs[0].result.ts)
    m = runs[0].result.tension.shape[-1]

    fig, axes = plt.subplots(3, m, figsize=(3.2 * m, 7.5), sharex=True, squeeze=False)
    for run in runs:
        r = run.result
        for i in range(m):
            axes[0, i].plot(ts, np.asarray(r.tension)[:, i], _style(run.law), label=run.law)
            axes[1, i].plot(ts, 1e3 * np.asarray(r.elongation)[:, i], _style(run.law), label=run.law)
            axes[2, i].plot(ts, 100 * np.asarray(r.strain)[:, i], _style(run.law), label=run.law)
    for i in range(m):
        axes[0, i].set_title(f"cable {i + 1}")
        axes[2, i].set_xlabel("t (s)")
    axes[0, 0].set_ylabel("tension (N)")
    axes[1, 0].set_ylabel("elongation (mm)")
    axes[2, 0].set_ylabel("strain (%)")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(f"{robot}, {kind}: tension, elongation, strain")
    fig.tight_layout()
    paths.append(out / "cables.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6), sharex=True)
    for run in runs:
        e = 1e3 * np.asarray(run.result.error)
        for k, ax in enumerate(axes):
            ax.plot(ts, e[:, k], _style(run.law), label=run.law)
    for k, ax in enumerate(axes):
        ax.set_title(f"tracking error along {'xyz'[k]}")
        ax.set_xlabel("t (s)")
        ax.set_ylabel("mm")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    paths.append(out / "tracking_error.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 3.6))
    for run in runs:
        f = np.asarray(run.result.frequency_hz)
        for k in range(3):
            ax.plot(ts, f[:, k], _style(run.law), label=f"{run.law} f{k + 1}" if k == 0 else None)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("natural frequency (Hz)")
    ax.legend(fontsize=7)
    ax.set_title(f"{robot}: natural frequencies f1 < f2 < f3")
    fig.tight_layout()
    paths.append(out / "natural_frequencies.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig = plt.figure(figsize=(5.5, 5))
    ax = fig.add_subplot(projection="3d")
    r0 = runs[0].result
    pd = np.asarray(r0.p_d)
    ax.plot(pd[:, 0], pd[:, 1], pd[:, 2], "k-", lw=1, label="desired")
    ex = np.asarray(r0.p)
    ax.plot(ex[:, 0], ex[:, 1], ex[:, 2], "r--", lw=1, label=f"{runs[0].law}")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.legend(fontsize=7)
    fig.tight_layout()
    paths.append(out / "trajectory.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths


def _field_grid(res: dict, field: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
    """A per-pose field on the `(nx, ny, nz)` grid, NaN outside the accessible workspace."""
    f = np.where(res["accessible"], field, np.nan)
    return f.reshape(shape)


def map_figures(
    out: Path,
    robot: str,
    res: dict,
    shape: tuple[int, int, int],
    field: str = "dp_n_mm",
    label: str | None = None,
) -> list[Path]:
    """Workspace figures of a statics (or worst-case) map on a box or plane grid of `shape` (acc. Fig. 9).

    `workspace_<field>.png`: accessible poses coloured by the field (3-D); `slices_<field>.png`: the field on
    horizontal slices; `components_<field>.png`: the components of `Delta p_n` on the middle slice.
    """
    label = label or {"dp_n_mm": r"$\Delta p_n$ (mm)"}.get(field, field)
    paths = []
    P = res["p_ini"]
    acc = res["accessible"] & np.isfinite(res[field])
    vals = res[field]
    nx, ny, nz = shape
    if nz > 1:
        fig = plt.figure(figsize=(7, 6))
        ax = fig.add_subplot(projection="3d")
        sc = ax.scatter(P[acc, 0], P[acc, 1], P[acc, 2], c=vals[acc], cmap="viridis", s=8)
        i_min, i_max = np.nanargmin(np.where(acc, vals, np.nan)), np.nanargmax(np.where(acc, vals, np.nan))
        for i, tag in ((i_min, "min"), (i_max, "max")):
            ax.scatter(*P[i], c="red", s=60, marker="*")
            ax.text(*P[i], f" {tag} {vals[i]:.1f}")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("z (m)")
        fig.colorbar(sc, ax=ax, shrink=0.7, label=label)
        ax.set_title(f"{robot}: accessible static workspace")
        paths.append(out / f"workspace_{field}.png")
        fig.savefig(paths[-1], dpi=110, bbox_inches="tight")
        plt.close(fig)
    grid = _field_grid(res, vals, shape)
    X = P.reshape(nx, ny, nz, 3)
    ks = sorted({int(round(k)) for k in np.linspace(0, nz - 1, min(nz, 4))})
    fig, axes = plt.subplots(1, len(ks), figsize=(4 * len(ks), 3.6), squeeze=False)
    finite = grid[np.isfinite(grid)]
    vmin, vmax = (finite.min(), finite.max()) if finite.size else (0, 1)
    for ax, k in zip(axes[0], ks, strict=True):
        extent = [X[0, 0, k, 0], X[-1, 0, k, 0], X[0, 0, k, 1], X[0, -1, k, 1]]
        im = ax.imshow(grid[:, :, k].T, origin="lower", extent=extent, vmin=vmin, vmax=vmax, cmap="viridis")
        ax.set_title(f"z = {X[0, 0, k, 2]:.2f} m")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    fig.colorbar(im, ax=axes[0].tolist(), label=label)
    paths.append(out / f"slices_{field}.png")
    fig.savefig(paths[-1], dpi=110, bbox_inches="tight")
    plt.close(fig)
    if "dp_n" in res and field == "dp_n_mm":
        k = ks[len(ks) // 2]
        fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
        for c, ax in enumerate(axes):
            comp = _field_grid(res, 1e3 * res["dp_n"][:, c], shape)[:, :, k]
            extent = [X[0, 0, k, 0], X[-1, 0, k, 0], X[0, 0, k, 1], X[0, -1, k, 1]]
            im = ax.imshow(comp.T, origin="lower", extent=extent, cmap="coolwarm")
            fig.colorbar(im, ax=ax, label=rf"$\Delta p_{'xyz'[c]}$ (mm)")
            ax.set_title(f"{'xyz'[c]} component, z = {X[0, 0, k, 2]:.2f} m")
        paths.append(out / "components_dp_n.png")
        fig.savefig(paths[-1], dpi=110, bbox_inches="tight")
        plt.close(fig)
    return paths


def accuracy_figures(out: Path, parts: dict, omegas: dict, grid, plane) -> list[Path]:
    """Figures of the accuracy study (acc. Figs. 9-13): workspace `Delta p_max`, Omega at P1 / P2, the helix
    (`Delta p_max` and its components against height) and the `Delta p_z` min / max surfaces on planes."""
    paths = map_figures(
        out, "am15", parts["workspace"], tuple(grid), field="dp_max_mm", label=r"$\Delta p_{max}$ (mm)"
    )
    fig = plt.figure(figsize=(11, 5))
    for i, (tag, o) in enumerate(omegas.items()):
        ax = fig.add_subplot(1, len(omegas), i + 1, projection="3d")
        d = 1e3 * (o["points"] - o["p_n"])
        sc = ax.scatter(d[:, 0], d[:, 1], d[:, 2], c=np.linalg.norm(d, axis=1), cmap="viridis", s=6)
        ax.set_title(f"Omega at {tag}: {o['volume']:.3e} m$^3$")
        ax.set_xlabel("dx (mm)")
        ax.set_ylabel("dy (mm)")
        ax.set_zlabel("dz (mm)")
        fig.colorbar(sc, ax=ax, shrink=0.6, label=r"$\delta p$ (mm)")
    paths.append(out / "omega.png")
    fig.savefig(paths[-1], dpi=110, bbox_inches="tight")
    plt.close(fig)
    h = parts["helix"]
    ok = h["accessible"] & np.isfinite(h["dp_max_mm"])
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    z = h["p_ini"][:, 2]
    axes[0].plot(z[ok], h["dp_max_mm"][ok], "o-", label=r"$\Delta p_{max}$")
    axes[0].plot(z[ok], h["dp_n_mm"][ok], "s--", label=r"$\Delta p_n$")
    axes[0].set_xlabel("height z (m)")
    axes[0].set_ylabel("mm")
    axes[0].legend()
    axes[0].set_title("helical path (reconstructed)")
    v = 1e3 * h["dp_max_vec"][ok]
    for c, lab in enumerate("xyz"):
        axes[1].plot(z[ok], v[:, c], label=rf"$\Delta p_{lab}$")
    axes[1].plot(z[ok], np.hypot(v[:, 0], v[:, 1]), "k--", label=r"$\Delta p_{xy}$")
    axes[1].set_xlabel("height z (m)")
    axes[1].set_ylabel("mm")
    axes[1].legend()
    axes[1].set_title(r"components of $\Delta \mathbf{p}_{max}$")
    paths.append(out / "helix.png")
    fig.savefig(paths[-1], dpi=110, bbox_inches="tight")
    plt.close(fig)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.5), subplot_kw={"projection": "3d"})
    for ax, name in zip(axes, ("plane_0", "plane_7.5"), strict=True):
        d = parts[name]
        P = d["p_ini"].reshape(plane[0], plane[1], 3)
        for f, col in (("dp_z_min_mm", "tab:blue"), ("dp_z_max_mm", "tab:red")):
            Z = np.where(d["accessible"], d[f], np.nan).reshape(plane[0], plane[1])
            ax.plot_surface(P[..., 0], P[..., 1], Z, color=col, alpha=0.6)
        ax.set_title(rf"$\Delta p_z$ min / max, z = {name[6:]} m")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_zlabel("mm")
    paths.append(out / "planes_dp_z.png")
    fig.savefig(paths[-1], dpi=110, bbox_inches="tight")
    plt.close(fig)
    return paths
