"""Figures of dynamics runs in the spirit of the dynamics paper's Figs. 6-8, 10-11 and 13-18.

`cable_velocities` is dyn. Fig. 6 ("cable linear velocity profiles"): the velocities `V_i(t)` at the pulley
entrances that the rigid inverse kinematics of the desired path commands (Eq. 4), from the commanded lengths
of the runs by finite differences (no new simulation). `trajectory` puts beside the 3-D paths the tracking
error magnified to millimetres; `natural_frequencies` has one legend for the laws and one for the modes.

Matplotlib; called only from the I/O edge (`study`, CLI, notebooks). The CLI selects the non-interactive
Agg backend; importing this module leaves the backend alone (so notebooks keep inline figures).

Every figure uses the constrained layout, labels both axes of every panel with their units, names every
curve (each law's legend entry carries the modulus and damping it ran with) and shades, on the tension
panels, the intervals where a cable is slack (its bilateral tension <= 0). `dynamics_figure_objects`
builds the figures; `dynamics_figures` writes them (`style.save`, in `FigureOptions`' format and
resolution) and returns, per file, the number of finite data points drawn in each panel.

Compensated motions (issue 11, sec. 1): `tracking_error_compensated` puts each law's tracking error with
rigid and with compensated winch inputs side by side; `path_lengths_figure` draws the full catenary
model's compensated lengths along a path (`studies.compensation`).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
from matplotlib.lines import Line2D

from .style import FigureOptions, save

STYLES = {"linear-frozen": "-.", "linear-current": ":", "log": "-", "log-damped": "--"}
COLORS = {"linear-frozen": "C0", "linear-current": "C1", "log": "C2", "log-damped": "C3"}
MODE_STYLES = ("-", "--", ":")
LEGEND_FONTSIZE = 9
DATA = "data"  # gid of the lines that carry data (not reference lines): what `panel_counts` counts


def _style(law: str) -> str:
    return STYLES.get(law, "-")


def _color(law: str, k: int) -> str:
    return COLORS.get(law, f"C{4 + k}")


def _value(x, unit: str) -> str:
    x = np.asarray(x, dtype=float)
    if x.size and np.all(x == x.flat[0]):
        return f"{x.flat[0]:.4g} {unit}"
    return f"{x.min():.4g}..{x.max():.4g} {unit}"


def run_label(run) -> str:
    """A law and the modulus (and damping, where there is some) it ran with."""
    label = f"{run.law}, E = {_value(run.E, 'Pa')}"
    if np.any(np.asarray(run.c) > 0):
        label += f", c = {_value(run.c, 'Pa.s')}"
    return label


def _plot(ax, x, y, *args, **kwargs):
    (line,) = ax.plot(x, y, *args, gid=DATA, **kwargs)
    return line


def _shade_slack(ax, ts, slack, color, label):
    """`axvspan` over each run of saved times where `slack` is true (half a step either side)."""
    dt = float(ts[1] - ts[0]) if len(ts) > 1 else 0.0
    edges = np.flatnonzero(np.diff(np.concatenate([[0], slack.astype(int), [0]])))
    for j, (a, b) in enumerate(zip(edges[::2], edges[1::2], strict=True)):
        ax.axvspan(ts[a] - 0.5 * dt, ts[b - 1] + 0.5 * dt, color=color, alpha=0.15, lw=0,
                   label=label if j == 0 else None)


def _cables(robot: str, kind: str, runs):
    ts = np.asarray(runs[0].result.ts)
    m = runs[0].result.tension.shape[-1]
    fig, axes = plt.subplots(3, m, figsize=(3.3 * m, 8.5), squeeze=False, layout="constrained")
    rows = (("tension", "tension (N)", 1.0, "tension"), ("elongation", "elongation (mm)", 1e3, "elongation"),
            ("strain", "strain (%)", 100.0, "strain"))
    for k, run in enumerate(runs):
        r = run.result
        slack = np.asarray(r.slack)
        for row, (_, _, scale, key) in enumerate(rows):
            y = scale * np.asarray(getattr(r, key))
            for i in range(m):
                _plot(axes[row, i], ts, y[:, i], _style(run.law), color=_color(run.law, k),
                      label=run_label(run))
        for i in range(m):
            what = "slack (T = 0)" if getattr(run, "unilateral", False) else "T <= 0 (the cable pushes)"
            _shade_slack(axes[0, i], ts, slack[:, i], _color(run.law, k), f"{run.law}: {what}")
    for i in range(m):
        ax = axes[0, i]
        lim = ax.get_ylim()
        ax.axhline(0.0, color="0.4", lw=0.8, ls=":")  # where the cable would push (inside the view only)
        ax.set_ylim(lim)
        axes[0, i].set_title(f"cable {i + 1}")
        for row, (name, ylabel, _, _) in enumerate(rows):
            ax = axes[row, i]
            ax.set_label(f"{name}, cable {i + 1}")
            ax.set_xlabel("t (s)")
            ax.set_ylabel(ylabel)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    for i in range(1, m):  # slack shading of cables other than the first
        for h, lab in zip(*axes[0, i].get_legend_handles_labels(), strict=True):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="outside lower center", ncols=min(len(labels), 2),
               fontsize=LEGEND_FONTSIZE)
    fig.suptitle(f"{robot}, {kind}: cable tension, elongation (l - l_ref), strain (shaded: slack)")
    return fig


def _tracking(robot: str, kind: str, runs):
    ts = np.asarray(runs[0].result.ts)
    fig, axes = plt.subplots(1, 3, figsize=(12, 4.2), layout="constrained")
    for k, run in enumerate(runs):
        e = 1e3 * np.asarray(run.result.error)
        for j, ax in enumerate(axes):
            _plot(ax, ts, e[:, j], _style(run.law), color=_color(run.law, k), label=run_label(run))
    for j, ax in enumerate(axes):
        ax.set_title(f"along {'xyz'[j]}")
        ax.set_label(f"tracking error along {'xyz'[j]}")
        ax.set_xlabel("t (s)")
        ax.set_ylabel(f"tracking error {'xyz'[j]} - {'xyz'[j]}_d (mm)")
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncols=2,
               fontsize=LEGEND_FONTSIZE)
    fig.suptitle(f"{robot}, {kind}: tracking error p - p_d")
    return fig


def _frequencies(robot: str, kind: str, runs):
    """f1 < f2 < f3 per law: colour per law, line style per mode, and one legend for each (the laws below
    the panel, the modes in it: no legend lists every law-mode pair)."""
    ts = np.asarray(runs[0].result.ts)
    fig, ax = plt.subplots(figsize=(9, 5), layout="constrained")
    n_modes = 0
    for k, run in enumerate(runs):
        f = np.asarray(run.result.frequency_hz)
        n_modes = max(n_modes, f.shape[1])
        for j in range(f.shape[1]):
            _plot(ax, ts, f[:, j], MODE_STYLES[j % 3], color=_color(run.law, k),
                  label=f"f{j + 1}: {run_label(run)}")
    ax.set_label("natural frequencies")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("natural frequency (Hz)")
    laws = [Line2D([], [], color=_color(run.law, k), label=run_label(run)) for k, run in enumerate(runs)]
    modes = [Line2D([], [], color="0.3", ls=MODE_STYLES[j % 3], label=f"f{j + 1}") for j in range(n_modes)]
    ax.legend(handles=modes, title="mode", loc="upper right", fontsize=LEGEND_FONTSIZE,
              title_fontsize=LEGEND_FONTSIZE)
    fig.legend(handles=laws, title="tension law", loc="outside lower center", ncols=min(len(runs), 2),
               fontsize=LEGEND_FONTSIZE, title_fontsize=LEGEND_FONTSIZE)
    fig.suptitle(f"{robot}, {kind}: natural frequencies f1 < f2 < f3 along the motion")
    return fig


def _path(robot: str, kind: str, runs):
    """The desired and simulated paths in 3-D (metres: the millimetre error is invisible there) and, beside
    them, the tracking error |p_d - p| (mm) per law on its own scale: the magnified view of the gap."""
    fig = plt.figure(figsize=(11, 5.5), layout="constrained")
    ax = fig.add_subplot(1, 2, 1, projection="3d")
    pd = np.asarray(runs[0].result.p_d)
    ax.plot(pd[:, 0], pd[:, 1], pd[:, 2], "k-", lw=1.5, label="desired p_d", gid=DATA)
    err = fig.add_subplot(1, 2, 2)
    for k, run in enumerate(runs):
        p = np.asarray(run.result.p)
        ax.plot(p[:, 0], p[:, 1], p[:, 2], _style(run.law), color=_color(run.law, k), lw=1,
                label=f"p: {run_label(run)}", gid=DATA)
        gap = 1e3 * np.linalg.norm(np.asarray(run.result.p_d) - p, axis=1)
        _plot(err, np.asarray(run.result.ts), gap, _style(run.law), color=_color(run.law, k),
              label=f"p: {run_label(run)}")
    ax.set_label("trajectory")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title("desired and simulated paths")
    err.set_label("tracking error magnified")
    err.set_title("tracking error |p_d - p| (magnified: mm)")
    err.set_xlabel("t (s)")
    err.set_ylabel("|p_d - p| (mm)")
    err.set_ylim(bottom=0.0)  # a norm: from 0, up to the largest gap
    err.grid(alpha=0.3)
    fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", fontsize=LEGEND_FONTSIZE)
    fig.suptitle(f"{robot}, {kind}: desired and simulated paths, and the gap between them")
    return fig


def commanded_lengths(result) -> np.ndarray:
    """`l_ref (n, m)`: the winches' commanded lengths of a run, `l - r` (dyn. Eq. 4: the elongation `r` is
    the geometric length minus the commanded one); for rigid inputs the rigid inverse kinematics
    `|p_d - b_i|` of the desired path."""
    return np.asarray(result.length) - np.asarray(result.elongation)


def cable_velocities(result) -> np.ndarray:
    """`V (n, m)`: the cable velocities at the pulley entrances, `V_i = -d l_ref,i / dt` (dyn. Eq. 4: `l_i =
    l_i0 + r_i - integral(V_i)`, so `V_i > 0` reels the cable in), by finite differences (second order,
    `np.gradient`) of `commanded_lengths` on the output times."""
    ts = np.asarray(result.ts)
    if len(ts) < 3:
        return np.full(np.shape(result.length), np.nan)
    return -np.gradient(commanded_lengths(result), ts, axis=0, edge_order=2)


def _velocities(robot: str, kind: str, runs):
    """Dyn. Fig. 6: the cable velocities `V_i(t)` that make the rigid robot follow the desired path, and
    the commanded lengths they integrate to; the rigid inputs are the same for every law (the first run's
    are drawn)."""
    r = runs[0].result
    ts = np.asarray(r.ts)
    lengths, V = commanded_lengths(r), cable_velocities(r)
    fig, axes = plt.subplots(2, 1, figsize=(9, 7), sharex=True, layout="constrained")
    for i in range(lengths.shape[1]):
        _plot(axes[0], ts, V[:, i], "-", color=f"C{i}", label=f"cable {i + 1}")
        _plot(axes[1], ts, lengths[:, i], "-", color=f"C{i}", label=f"cable {i + 1}")
    axes[0].axhline(0.0, color="0.4", lw=0.8, ls=":")
    axes[0].set_label("cable velocities")
    axes[0].set_ylabel("V_i = -d l_ref,i / dt (m/s)")
    axes[1].set_label("commanded lengths")
    axes[1].set_ylabel("commanded length l_ref,i (m)")
    axes[1].set_xlabel("t (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center",
               ncols=min(lengths.shape[1], 6), fontsize=LEGEND_FONTSIZE)
    fig.suptitle(f"{robot}, {kind}: cable velocities at the pulley entrances (> 0: reeling in) and "
                 "commanded lengths\n(rigid inverse kinematics of the desired path: the inputs of every law)")
    return fig


def _inputs(run) -> str:
    return getattr(run, "inputs", "rigid")


def _compensated_tracking(robot: str, kind: str, runs):
    """Tracking error with rigid (solid) and compensated (dashed) inputs, one colour per law: x, y, z and
    the norm (log scale: the compensated error is often orders of magnitude below the rigid one)."""
    ts = np.asarray(runs[0].result.ts)
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5), layout="constrained")
    axes = axes.ravel()
    laws = list(dict.fromkeys(run.law for run in runs))
    for run in runs:
        e = 1e3 * np.asarray(run.result.error)
        color = _color(run.law, laws.index(run.law))
        ls = "-" if _inputs(run) == "rigid" else "--"
        label = f"{run_label(run)}: {_inputs(run)} inputs"
        for j in range(3):
            _plot(axes[j], ts, e[:, j], ls, color=color, label=label)
        _plot(axes[3], ts, np.linalg.norm(e, axis=1), ls, color=color, label=label)
    for j, ax in enumerate(axes[:3]):
        ax.set_label(f"tracking error along {'xyz'[j]}")
        ax.set_title(f"along {'xyz'[j]}")
        ax.set_ylabel(f"tracking error {'xyz'[j]} - {'xyz'[j]}_d (mm)")
    axes[3].set_label("tracking error norm")
    axes[3].set_title("norm (log scale)")
    axes[3].set_ylabel("|p - p_d| (mm)")
    axes[3].set_yscale("log")
    for ax in axes:
        ax.set_xlabel("t (s)")
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncols=2,
               fontsize=LEGEND_FONTSIZE)
    fig.suptitle(f"{robot}, {kind}: tracking error p - p_d, rigid (solid) and compensated (dashed) inputs")
    return fig


def dynamics_figure_objects(robot: str, kind: str, runs) -> dict:
    """`{file stem: matplotlib Figure}` for the runs (the caller shows, saves or closes them). The
    paper's figures draw the runs with rigid inputs; where some runs have compensated inputs
    (`studies.dynamics.Run.inputs`), `tracking_error_compensated` draws both kinds' tracking errors."""
    rigid = [run for run in runs if _inputs(run) == "rigid"] or list(runs)
    figs = {
        "cables": _cables(robot, kind, rigid),
        "tracking_error": _tracking(robot, kind, rigid),
        "natural_frequencies": _frequencies(robot, kind, rigid),
        "trajectory": _path(robot, kind, rigid),
        "cable_velocities": _velocities(robot, kind, rigid),
    }
    if any(_inputs(run) == "compensated" for run in runs):
        figs["tracking_error_compensated"] = _compensated_tracking(robot, kind, runs)
    return figs


def path_lengths_figure(path, *, title: str = ""):
    """Compensated lengths along a path (`studies.compensation.PathLengths`): `L_T - L_rigid` (mm) and
    the platform-end tensions of the compensated equilibrium (N) per cable against the path parameter;
    shaded: the poses whose compensation is flagged, one colour per status."""
    from ..core.status import name as status_name

    s = np.asarray(path.s)
    d = 1e3 * np.asarray(path.delta)
    T = np.asarray(path.tension)
    fig, axes = plt.subplots(2, 1, figsize=(9, 7), sharex=True, layout="constrained")
    for i in range(d.shape[1]):
        _plot(axes[0], s, d[:, i], "-", color=f"C{i}", label=f"cable {i + 1}")
        _plot(axes[1], s, T[:, i], "-", color=f"C{i}", label=f"cable {i + 1}")
    for k, code in enumerate(np.unique(path.status[path.flagged])):
        for ax in axes:
            _shade_slack(ax, s, path.status == code, f"C{7 + k}",
                         f"flagged: {status_name(code)}" if ax is axes[0] else None)
    axes[0].set_label("compensated minus rigid lengths")
    axes[0].set_ylabel("L_T - L_rigid (mm)")
    axes[1].set_label("tensions at the platform")
    axes[1].set_ylabel("tension at the platform (N)")
    axes[1].set_xlabel(path.s_label)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.legend(*axes[0].get_legend_handles_labels(), loc="outside lower center", ncols=min(d.shape[1] + 2, 6),
               fontsize=LEGEND_FONTSIZE)
    fig.suptitle(title or f"{path.robot}: compensated (full catenary model) minus rigid lengths")
    return fig


def panel_counts(fig) -> dict[str, int]:
    """`{panel name: number of finite data points}` for each panel of `fig` (its `Axes` label, else its
    title): the points of the data lines (not the reference lines or the shading)."""
    counts = {}
    for k, ax in enumerate(fig.axes):
        name = ax.get_label() or ax.get_title() or f"axes {k}"
        n = 0
        for line in ax.lines:
            if line.get_gid() != DATA:
                continue
            data = line.get_data_3d() if hasattr(line, "get_data_3d") else line.get_data()
            xyz = np.stack([np.asarray(c, dtype=float) for c in data])
            n += int(np.sum(np.all(np.isfinite(xyz), axis=0)))
        counts[name] = n
    return counts


def dynamics_figures(
    out: Path, robot: str, kind: str, runs, *, options: FigureOptions | None = None
) -> dict[Path, dict[str, int]]:
    """Write the figures of `dynamics_figure_objects` to `out` (`options`: format and dpi); returns
    `{path: panel_counts}` (iterate it for the paths)."""
    options = FigureOptions() if options is None else options
    written = {}
    for stem, fig in dynamics_figure_objects(robot, kind, runs).items():
        counts = panel_counts(fig)
        written[save(fig, Path(out), stem, options)] = counts
    return written
