"""Figures of dynamics runs (`plotting.dynamics`, `studies.dynamics.write_outputs`): every file written in
the format and resolution asked, no blank panel, the constrained layout, units on every axis, every curve
named (the natural frequencies too), slack intervals shaded, readable legends. The runs are synthetic
`SimulationResult`s (no integration, nothing to compile), so the figures are checked in about a second."""

import dataclasses
import re

import matplotlib

matplotlib.use("Agg")

import matplotlib.image as mpimg  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
from matplotlib.layout_engine import ConstrainedLayoutEngine  # noqa: E402

import cdpr_jax  # noqa: E402, F401  (float64 on)
from cdpr_jax.dynamics.ode import SimulationResult  # noqa: E402
from cdpr_jax.model.robot_file import load_robot  # noqa: E402
from cdpr_jax.plotting import FigureOptions, dynamics_figures  # noqa: E402
from cdpr_jax.plotting.dynamics import dynamics_figure_objects, panel_counts  # noqa: E402
from cdpr_jax.studies.dynamics import Run, slack_intervals, write_outputs  # noqa: E402

STEMS = ("cables", "tracking_error", "natural_frequencies", "trajectory", "cable_velocities")
N, M = 61, 3


def _result(phase: float, blank: bool = False) -> SimulationResult:
    ts = np.linspace(0.0, 3.0, N)
    w = 2 * np.pi * 1.5
    T = 500.0 + 900.0 * np.sin(w * ts[:, None] + phase + np.arange(M))  # goes below 0: slack intervals
    p_d = np.stack([np.cos(ts), np.sin(ts), 0.1 * ts], 1)
    err = 1e-3 * np.stack([np.sin(w * ts + k + phase) for k in range(3)], 1)
    f = np.stack([3.0 + 0.2 * np.sin(ts), 5.0 + 0.1 * ts, 8.0 - 0.1 * ts], 1)
    if blank:
        T, err, f = (np.full_like(x, np.nan) for x in (T, err, f))
    r = 1e-4 * T / 500.0
    return SimulationResult(
        ts=ts, p=p_d + err, v=np.zeros((N, 3)), p_d=p_d, error=err, tension=T, elongation=r, strain=r / 4.0,
        length=np.full((N, M), 4.0), slack=T <= 0.0, frequency_hz=f, mode_shapes=None,
        desired_residual=np.zeros(N), T0=T[0], l0=np.full(M, 4.0), equilibrium_feasible=np.bool_(True),
        num_steps=np.int64(10), num_accepted=np.int64(10), num_rejected=np.int64(0), status=np.int64(0),
    )


@pytest.fixture(scope="module")
def runs():
    E = np.full(M, 102.2e9)
    return [
        Run("log", E, np.zeros(M), _result(0.0), 0.0),
        Run("log-damped", np.full(M, 1.348e11), np.full(M, 2.08e9), _result(0.7), 0.0),
    ]


def _expected_panels():
    return {"cables": 3 * M, "tracking_error": 3, "natural_frequencies": 1, "trajectory": 2,
            "cable_velocities": 2}


def test_png_files_have_data_in_every_panel(tmp_path, runs):
    written = dynamics_figures(tmp_path, "caroca3", "trapezoid", runs, options=FigureOptions("png", 60))
    assert sorted(p.name for p in written) == sorted(f"{s}.png" for s in STEMS)
    for path, counts in written.items():
        assert len(counts) == _expected_panels()[path.stem], counts
        assert all(n > 0 for n in counts.values()), (path.name, counts)  # no blank panel
        img = mpimg.imread(path)
        assert path.stat().st_size > 5_000 and img.ndim == 3 and float(img[..., :3].std()) > 0.02
    # the resolution asked: the tracking-error figure is 12 x 4.2 in
    assert mpimg.imread(tmp_path / "tracking_error.png").shape[:2] == (252, 720)
    cables = written[tmp_path / "cables.png"]
    assert cables["tension, cable 1"] == 2 * N  # two laws, every point finite


def test_the_panel_count_sees_a_blank_panel():
    blank = [Run("log", np.full(M, 1e11), np.zeros(M), _result(0.0, blank=True), 0.0)]
    figs = dynamics_figure_objects("x", "helix", blank)
    counts = {stem: panel_counts(fig) for stem, fig in figs.items()}
    for fig in figs.values():
        plt.close(fig)
    assert counts["cables"]["tension, cable 1"] == 0 and counts["cables"]["elongation, cable 1"] == 0
    assert counts["natural_frequencies"] == {"natural frequencies": 0}
    assert counts["trajectory"]["trajectory"] > 0  # the desired path is still there
    assert counts["trajectory"]["tracking error magnified"] == 0


def test_figures_follow_the_style(runs):
    figs = dynamics_figure_objects("caroca3", "trapezoid", runs)
    unit = re.compile(r"\(.+\)")
    try:
        for stem, fig in figs.items():
            assert isinstance(fig.get_layout_engine(), ConstrainedLayoutEngine), stem
            legends = list(fig.legends) + [ax.get_legend() for ax in fig.axes if ax.get_legend()]
            assert legends, stem
            shown = set()
            for leg in legends:
                for text in leg.get_texts():
                    assert text.get_fontsize() >= 8, (stem, text.get_text())
                    shown.add(text.get_text())
            if stem == "cable_velocities":  # the rigid inputs: the same for every law
                assert {f"cable {i + 1}" for i in range(M)} <= shown
                continue
            # every law's modulus is in the legend, with its damping where it has some
            assert any("log, E = 1.022e+11 Pa" in s for s in shown), shown
            assert any("log-damped, E = 1.348e+11 Pa, c = 2.08e+09 Pa.s" in s for s in shown), shown
            for ax in fig.axes:
                labels = [ax.get_xlabel(), ax.get_ylabel()] + ([ax.get_zlabel()] if hasattr(ax, "get_zlabel")
                                                               else [])
                assert all(unit.search(x) for x in labels), (stem, ax.get_label(), labels)
                for line in ax.lines:
                    if line.get_gid() == "data":  # every curve named, and shown in a legend (or its
                        # mode and its law, each in its own legend: the natural frequencies)
                        parts = [line.get_label()] if stem != "natural_frequencies" else \
                            line.get_label().split(": ", 1)
                        assert set(parts) <= shown, (stem, line.get_label())
        freq = figs["natural_frequencies"].axes[0]
        names = [line.get_label() for line in freq.lines]
        assert len(names) == 3 * len(runs) == len(set(names))
        assert {n.split(":")[0] for n in names} == {"f1", "f2", "f3"}
        # slack shading on the tension panels: one span per interval of each run
        for i in range(M):
            ax = next(a for a in figs["cables"].axes if a.get_label() == f"tension, cable {i + 1}")
            n = sum(sum(iv["cable"] == i for iv in slack_intervals(np.asarray(r.result.ts),
                                                                 np.asarray(r.result.slack))) for r in runs)
            assert n > 0 and len(ax.patches) == n
    finally:
        for fig in figs.values():
            plt.close(fig)


def test_write_outputs_honours_the_format(tmp_path, runs):
    spec = load_robot("caroca3")
    s = write_outputs(tmp_path, spec, "trapezoid", runs, options=FigureOptions("pdf", 72))
    assert sorted(s["figures"]) == sorted(f"{x}.pdf" for x in STEMS)
    for name in s["figures"]:
        path = tmp_path / name
        assert path.read_bytes()[:5] == b"%PDF-" and path.stat().st_size > 5_000
    assert s["runs"][1]["c_pa_s"] == [2.08e9] * M


def test_default_study_takes_the_figure_options():
    import inspect

    from cdpr_jax.studies.dynamics import default_study

    param = inspect.signature(default_study).parameters["options"]
    assert param.kind is inspect.Parameter.KEYWORD_ONLY and param.default is None  # None: FigureOptions()


def _ik_result(b: np.ndarray) -> SimulationResult:
    """`_result` whose commanded lengths `l - r` are the rigid inverse kinematics `|p_d - b_i|` of its
    desired path (the geometric length is that of the simulated path)."""
    r = _result(0.0)
    p_d, p = np.asarray(r.p_d), np.asarray(r.p)
    ik = np.linalg.norm(p_d[:, None, :] - b[None], axis=-1)
    length = np.linalg.norm(p[:, None, :] - b[None], axis=-1)
    return dataclasses.replace(r, length=length, elongation=length - ik)


def _panel(fig, name):
    return next(ax for ax in fig.axes if ax.get_label() == name)


def test_cable_velocities_are_the_rates_of_the_inverse_kinematics():
    """Dyn. Fig. 6: the plotted V_i are -d/dt |p_d - b_i| (the exact rate of the helix-like path, within
    the finite-difference error) and the plotted lengths are |p_d - b_i|."""
    b = np.array([[0.0, 3.0, 4.0], [2.6, -1.5, 4.0], [-2.6, -1.5, 4.0]])
    res = _ik_result(b)
    figs = dynamics_figure_objects("x", "helix", [Run("log", np.full(M, 1e11), np.zeros(M), res, 0.0)])
    fig = figs["cable_velocities"]
    try:
        ts = np.asarray(res.ts)
        p_d = np.asarray(res.p_d)
        v_d = np.stack([-np.sin(ts), np.cos(ts), np.full_like(ts, 0.1)], 1)  # d p_d / dt of `_result`
        d = p_d[:, None, :] - b[None]
        ik = np.linalg.norm(d, axis=-1)
        V = -np.einsum("nmk,nk->nm", d, v_d) / ik  # -d|p_d - b_i|/dt
        vel = [line for line in _panel(fig, "cable velocities").lines if line.get_gid() == "data"]
        lengths = [line for line in _panel(fig, "commanded lengths").lines if line.get_gid() == "data"]
        assert [line.get_label() for line in vel] == [f"cable {i + 1}" for i in range(M)]
        for i in range(M):
            np.testing.assert_allclose(vel[i].get_xdata(), ts)
            np.testing.assert_allclose(lengths[i].get_ydata(), ik[:, i], rtol=1e-12)
            assert np.max(np.abs(vel[i].get_ydata() - V[:, i])) < 2e-3 * np.max(np.abs(V))
        # and the finite difference of the plotted lengths, sign included (V > 0 reels in)
        for v, L in zip(vel, lengths, strict=True):
            fd = -np.gradient(L.get_ydata(), ts, edge_order=2)
            np.testing.assert_allclose(v.get_ydata(), fd, atol=1e-12)
    finally:
        for f in figs.values():
            plt.close(f)


def test_trajectory_has_a_magnified_error_view(runs):
    """Beside the 3-D paths (metres), |p_d - p| per law in mm, on a scale that fits the error."""
    figs = dynamics_figure_objects("x", "helix", runs)
    fig = figs["trajectory"]
    try:
        ax = _panel(fig, "tracking error magnified")
        assert "(mm)" in ax.get_ylabel()
        lines = [line for line in ax.lines if line.get_gid() == "data"]
        assert len(lines) == len(runs)
        top = 0.0
        for line, run in zip(lines, runs, strict=True):
            gap = 1e3 * np.linalg.norm(np.asarray(run.result.p_d) - np.asarray(run.result.p), axis=1)
            np.testing.assert_allclose(line.get_ydata(), gap, rtol=1e-12)
            top = max(top, gap.max())
        lo, hi = ax.get_ylim()
        assert lo == 0.0 and 0.5 < top < hi < 1.3 * top  # the millimetres fill the panel
    finally:
        for f in figs.values():
            plt.close(f)


def test_frequency_legends_are_split():
    """Four laws x three modes: one legend of the laws (their colours), one of the modes (their line
    styles), neither longer than six entries, and each curve's colour and style those of its entries."""
    laws = ("linear-frozen", "linear-current", "log", "log-damped")
    runs4 = [Run(law, np.full(M, 1e11), np.zeros(M), _result(0.3 * k), 0.0) for k, law in enumerate(laws)]
    figs = dynamics_figure_objects("x", "helix", runs4)
    fig = figs["natural_frequencies"]
    try:
        ax = fig.axes[0]
        legends = [ax.get_legend(), *fig.legends]
        assert all(leg is not None for leg in legends)
        sizes = sorted(len(leg.get_texts()) for leg in legends)
        assert sizes == [3, 4] and max(sizes) <= 6
        modes = {t.get_text(): h for t, h in zip(ax.get_legend().get_texts(), ax.get_legend().legend_handles,
                                                 strict=True)}
        (law_legend,) = fig.legends
        colours = {t.get_text(): h for t, h in zip(law_legend.get_texts(), law_legend.legend_handles,
                                                   strict=True)}
        assert set(modes) == {"f1", "f2", "f3"} and len(colours) == 4
        assert len(ax.lines) == 12
        for line in ax.lines:
            mode, law = line.get_label().split(": ", 1)
            assert line.get_linestyle() == modes[mode].get_linestyle()
            assert line.get_color() == colours[law].get_color()
    finally:
        for f in figs.values():
            plt.close(f)
