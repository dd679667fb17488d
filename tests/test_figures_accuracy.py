"""The accuracy study's figures (`plotting.maps`, `plotting.accuracy`) on small synthetic data: no solve.

Each figure function writes its files and returns `{path: {panel: finite data points drawn}}`; the tests
open every file, check that no panel is blank, that every axis of every panel carries a unit, legends are
readable (>= 8 pt) and the layout is the constrained one, and that empty or all-NaN inputs give a warning
and no figure instead of an exception.
"""

from __future__ import annotations

import logging

import matplotlib

matplotlib.use("Agg")

import matplotlib.image as mpimg  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from cdpr_jax.plotting import FigureOptions, accuracy_figures, map_figures, style  # noqa: E402
from cdpr_jax.plotting.accuracy import helix_figure, omega_figure, planes_figure  # noqa: E402
from cdpr_jax.plotting.maps import isolated, level_norm, slice_levels  # noqa: E402


def box_grid(shape, bounds=((-2.0, 2.0), (-2.0, 2.0), (0.0, 6.0))):
    axes = [np.linspace(lo, hi, n) if n > 1 else np.array([0.5 * (lo + hi)])
            for (lo, hi), n in zip(bounds, shape, strict=True)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def fake_map(P, *, radius=1.5, top=5.0):
    """Map fields of an inverted cone of accessible poses (radius growing with height, nothing above
    `top`), errors growing with height."""
    r = np.hypot(P[:, 0], P[:, 1])
    acc = (r <= 0.5 + radius * P[:, 2] / max(top, 1e-9)) & (P[:, 2] <= top)
    z = P[:, 2]
    dp_n = np.stack([1e-3 * P[:, 0], -1e-3 * P[:, 1], -(0.03 + 0.01 * z**2)], axis=-1)
    nan = lambda v: np.where(acc, v, np.nan)  # noqa: E731
    return {
        "p_ini": P,
        "accessible": acc,
        "dp_n": np.where(acc[:, None], dp_n, np.nan),
        "dp_n_mm": nan(1e3 * np.linalg.norm(dp_n, axis=1)),
        "dp_max_mm": nan(1.4e3 * np.linalg.norm(dp_n, axis=1)),
        "delta_p_mm": nan(0.4e3 * np.linalg.norm(dp_n, axis=1)),
        "dp_max_vec": np.where(acc[:, None], 1.4 * dp_n, np.nan),
        "dp_z_min_mm": nan(-1.4e3 * (0.03 + 0.01 * z**2) - 0.1 * r),
        "dp_z_max_mm": nan(-0.7e3 * (0.03 + 0.01 * z**2) + 0.1 * r),
    }


def fake_omega(p_ini, scale, seed=0):
    rng = np.random.default_rng(seed)
    U = np.concatenate([np.array(np.meshgrid(*[[0.0, 1.0]] * 4, indexing="ij")).reshape(4, -1).T,
                        rng.uniform(size=(20, 4))])
    dirs = np.array([[1, 1, -1], [-1, 1, -1], [-1, -1, -1], [1, -1, -1]], dtype=float)
    p_n = np.asarray(p_ini) + [0, 0, -3 * scale]
    pts = p_n + scale * (U - 0.5) @ dirs
    return {"points": pts, "p_ini": np.asarray(p_ini, float), "p_n": p_n, "p_star": pts[0], "volume": 1e-6}


@pytest.fixture
def keep_figures(monkeypatch):
    """The figures `style.save_counted` writes, kept open for inspection (closed at teardown)."""
    kept = []
    close = plt.close

    def fake_close(fig=None):
        if fig is not None and not isinstance(fig, str):
            kept.append(fig)
        else:
            close(fig)

    monkeypatch.setattr(style.plt, "close", fake_close)
    yield kept
    for fig in kept:
        close(fig)


def check_written(written: dict, kept=None, fmt="png"):
    """Every file exists, is non-empty and opens; every panel drew finite data; every axis has a unit."""
    assert written
    for path, panels in written.items():
        assert path.suffix == f".{fmt}" and path.stat().st_size > 2000, path
        if fmt == "png":
            img = mpimg.imread(path)
            assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 200
            assert np.ptp(img[..., :3]) > 0.5  # not a blank image
        else:
            head = path.read_bytes()[:200]
            assert head.startswith(b"%PDF") if fmt == "pdf" else b"<svg" in path.read_bytes()[:2000]
        assert panels and all(n > 0 for n in panels.values()), (path.name, panels)
    if kept is not None:
        assert len(kept) == len(written)
    for fig in kept or []:
        assert fig.get_layout_engine().__class__.__name__ == "ConstrainedLayoutEngine"
        for ax in fig.axes:
            if hasattr(ax, "_colorbar"):
                assert "(" in ax.get_ylabel() + ax.get_xlabel(), "colour bar without a unit"
                continue
            labels = [ax.get_xlabel(), ax.get_ylabel()]
            labels += [ax.get_zlabel()] if hasattr(ax, "get_zlabel") else []
            assert all("(" in lab and ")" in lab for lab in labels), (ax.get_title(), labels)
            leg = ax.get_legend()
            if leg is not None:
                assert min(t.get_fontsize() for t in leg.get_texts()) >= 8
        for leg in fig.legends:
            assert min(t.get_fontsize() for t in leg.get_texts()) >= 8


def test_map_figures_box_grid(tmp_path, keep_figures):
    shape = (5, 5, 6)
    res = fake_map(box_grid(shape))
    written = map_figures(tmp_path, "toy", res, shape, options=FigureOptions(dpi=60))
    assert {p.name for p in written} == {"workspace_dp_n_mm.png", "slices_dp_n_mm.png", "components_dp_n.png"}
    check_written(written, keep_figures)
    # slices only where poses are accessible: the top level (z = 6 m > top) is never one
    slices = written[tmp_path / "slices_dp_n_mm.png"]
    assert len(slices) == 4 and not any(name.startswith("z = 6.00") for name in slices)


def test_map_figures_plane_and_format(tmp_path, keep_figures):
    shape = (6, 4, 1)
    res = fake_map(box_grid(shape, ((-1, 1), (-1, 1), (3, 3))))
    written = map_figures(tmp_path, "toy", res, shape, field="dp_max_mm", options=FigureOptions("svg", 60))
    assert [p.name for p in written] == ["slices_dp_max_mm.svg"]
    check_written(written, keep_figures, fmt="svg")


def test_slices_own_scales_and_lone_poses(tmp_path, keep_figures):
    """A coarse grid (2 m spacing) with one accessible pose on the top level and a field spanning three
    decades on the bottom one: the lone pose is a marker at the pose (no image cell as wide as the grid
    spacing), the bottom level is on a log scale and every panel has its own colour scale, that of its
    values."""
    shape = (3, 3, 3)
    P = box_grid(shape, ((-2.0, 2.0), (-2.0, 2.0), (0.0, 4.0)))
    z, r = P[:, 2], np.hypot(P[:, 0], P[:, 1])
    acc = (z < 1) | ((z < 3) & (r < 3)) | ((z > 3) & (P[:, 0] > 1) & (P[:, 1] > 1))
    field = np.where(z < 1, 10.0 ** (1 + r), 50.0 + 10 * z + r)
    res = {"p_ini": P, "accessible": acc, "dp_max_mm": np.where(acc, field, np.nan)}
    written = map_figures(tmp_path, "toy", res, shape, field="dp_max_mm", options=FigureOptions(dpi=60))
    check_written(written, keep_figures)
    (fig,) = [f for f in keep_figures if any(ax.get_label().startswith("z = 4.00") for ax in f.axes)]
    panels = {ax.get_label(): ax for ax in fig.axes if ax.get_label().startswith("z = ")}
    assert set(panels) == {"z = 0.00 m", "z = 2.00 m", "z = 4.00 m"}
    top = panels["z = 4.00 m"]
    assert style.drawn_counts(fig)["z = 4.00 m"] == 1
    assert not np.isfinite(np.ma.filled(top.images[0].get_array(), np.nan)).any()  # no cell drawn
    (lone,) = top.collections
    np.testing.assert_allclose(lone.get_offsets(), [[2.0, 2.0]])
    for name, ax in panels.items():
        k = int(round(float(name.split()[2]) / 2))
        vals = res["dp_max_mm"].reshape(shape)[:, :, k]
        vals = vals[np.isfinite(vals)]
        norm = (ax.images[0] if ax.images else ax.collections[0]).norm
        lo, hi = (vals.min(), vals.max()) if vals.max() > vals.min() else (vals.min() - 0.5, vals.max() + 0.5)
        assert (norm.vmin, norm.vmax) == pytest.approx((lo, hi)), name
        assert isinstance(norm, matplotlib.colors.LogNorm) == (name == "z = 0.00 m"), name
    # one colour bar per panel
    assert sum(hasattr(ax, "_colorbar") for ax in fig.axes) == 3


def test_isolated_and_level_norm():
    g = np.full((4, 4), np.nan)
    g[0, 0] = g[3, 3] = g[2, 2] = 1.0  # (2, 2) and (3, 3) are diagonal neighbours
    g[0, 3] = 2.0
    assert isolated(g).tolist() == (np.isin(np.arange(16), [0, 3]).reshape(4, 4)).tolist()
    assert isinstance(level_norm(np.array([1.0, 99.0])), matplotlib.colors.Normalize)
    assert not isinstance(level_norm(np.array([1.0, 99.0])), matplotlib.colors.LogNorm)
    assert isinstance(level_norm(np.array([1.0, 100.0, np.nan])), matplotlib.colors.LogNorm)
    assert not isinstance(level_norm(np.array([-1.0, 1000.0])), matplotlib.colors.LogNorm)
    n = level_norm(np.array([3.0, 3.0]))
    assert (n.vmin, n.vmax) == (2.5, 3.5)


def test_map_figures_all_nan_is_a_warning(tmp_path, caplog):
    shape = (3, 3, 2)
    res = fake_map(box_grid(shape))
    res["dp_max_mm"][:] = np.nan
    with caplog.at_level(logging.WARNING, logger="cdpr_jax"):
        assert map_figures(tmp_path, "toy", res, shape, field="dp_max_mm") == {}
    assert "no accessible pose" in caplog.text and not list(tmp_path.iterdir())
    res["accessible"][:] = False  # nothing accessible at all
    assert map_figures(tmp_path, "toy", res, shape) == {}


def test_slice_levels():
    g = np.full((2, 2, 8), np.nan)
    assert slice_levels(g) == []
    g[0, 0, [1, 2, 3, 4, 5]] = 1.0
    assert slice_levels(g) == [1, 2, 4, 5] and slice_levels(g, 2) == [1, 5]


def test_accuracy_figures(tmp_path, keep_figures, caplog):
    grid = (4, 4, 5)
    z = np.linspace(0.25, 5.5, 30)
    helix_p = np.stack([np.cos(4 * z), np.sin(4 * z), z], axis=-1)
    planes = {"plane_0": {"z_m": 0.0, "shape": [4, 3]}, "plane_3": {"z_m": 3.0, "shape": [3, 3]},
              "plane_9": {"z_m": 9.0, "shape": [2, 2]}}
    parts = {"workspace": fake_map(box_grid(grid)), "helix": fake_map(helix_p)}
    for name, pl in planes.items():
        nx, ny = pl["shape"]
        parts[name] = fake_map(box_grid((nx, ny, 1), ((-0.4, 0.4), (-0.4, 0.4), (pl["z_m"], pl["z_m"]))))
    omegas = {"P1": fake_omega((0, 0, 0), 0.01), "P2": fake_omega((0, 0, 5), 0.05, seed=1)}
    with caplog.at_level(logging.WARNING, logger="cdpr_jax"):
        written = accuracy_figures(tmp_path, parts, omegas, grid, planes, reading="dead length toy",
                                   path_xyz=helix_p, options=FigureOptions(dpi=60))
    names = {p.name for p in written}
    assert names == {"workspace_dp_max_mm.png", "slices_dp_max_mm.png", "omega.png", "helix.png",
                     "planes_dp_z.png"}
    check_written(written, keep_figures)
    # Omega: a 3-D hull and two projections per point; the plane at 9 m (nothing accessible) left out
    panels = {f"{t} {k}" for t in ("P1", "P2") for k in ("3-D", "x-y", "x-z")}
    assert set(written[tmp_path / "omega.png"]) == panels
    assert all("9 m" not in name for name in written[tmp_path / "planes_dp_z.png"])
    assert "plane z = 9 m: no accessible pose" in caplog.text
    # the helix panels: the 3-D path (coloured part + evaluated poses) and the two height plots
    helix = written[tmp_path / "helix.png"]
    assert set(helix) == {"helix 3-D", "helix norms", "helix components"}
    n_ok = int(parts["helix"]["accessible"].sum())
    assert helix["helix norms"] == 2 * n_ok and helix["helix components"] == 4 * n_ok


def test_figures_of_empty_inputs_warn(tmp_path, caplog):
    P = box_grid((3, 3, 1), ((-1, 1), (-1, 1), (9, 9)))
    dead = fake_map(P)
    assert not dead["accessible"].any()
    with caplog.at_level(logging.WARNING, logger="cdpr_jax"):
        assert helix_figure(tmp_path, dead) == {}
        assert planes_figure(tmp_path, {"plane_9": dead}, {"plane_9": {"z_m": 9.0, "shape": [3, 3]}}) == {}
        empty = fake_omega((0, 0, 0), 0.01)
        empty["points"] = empty["points"][:0]
        assert omega_figure(tmp_path, {"P1": empty}) == {}
    assert caplog.text.count("WARNING") >= 3 and not list(tmp_path.iterdir())


def test_omega_figure_degenerate_points(tmp_path):
    """Collinear positions (no 3-D hull): the points are still drawn, no exception."""
    o = fake_omega((0, 0, 0), 0.01)
    t = np.linspace(0, 1, 10)[:, None]
    o["points"] = o["p_n"] + t * np.array([1e-3, 0, -1e-3])
    written = omega_figure(tmp_path, {"P1": o}, options=FigureOptions(dpi=60))
    check_written(written)


def test_drawn_counts_blank_panel_is_zero():
    fig, (a, b) = plt.subplots(1, 2, layout="constrained")
    a.plot([0, 1, np.nan], [0, 1, 2])
    a.set_label("a")
    b.imshow(np.full((2, 2), np.nan))
    b.set_title("b")
    fig.colorbar(b.images[0], ax=b)
    fig.canvas.draw()
    assert style.drawn_counts(fig) == {"a": 2, "b": 0}
    plt.close(fig)
