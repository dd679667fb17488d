"""`cdpr_jax.studies.accuracy` without the worst-case search: the planes' accessible extent (the inverse
model only), the plane sets, and the summary / report / note of one or both dead-length readings on
synthetic results. The full study runs in `tests/test_cli.py::test_run_accuracy_study_is_the_default`."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from cdpr_jax.studies import accuracy as acc


def test_accessible_extent(am15):
    """The accessible region is the square |x|, |y| <= ~1.3 m at 0 m and <= ~3.7 m at 7.5 m
    (docs/reproduction.md); each pass refines the box's sides; nothing is accessible at the top."""
    ext = acc.accessible_extent(am15, 0.0)
    assert ext.shape == (2, 2)
    np.testing.assert_allclose(ext[:, 0], -ext[:, 1], atol=1e-12)  # symmetric about the axis
    assert np.all((ext[:, 1] > 1.28) & (ext[:, 1] < 1.36)), ext
    coarse = acc.accessible_extent(am15, 0.0, passes=1)
    assert np.all(coarse[:, 1] < ext[:, 1])  # a finer pass only finds more of the region
    assert np.all(np.abs(acc.accessible_extent(am15, 7.5) - 3.7 * np.array([-1, 1])) < 0.05)
    assert acc.accessible_extent(am15, 15.0) is None


def test_plane_sets_warn_on_an_empty_plane(am15, caplog):
    with caplog.at_level(logging.WARNING, logger="cdpr_jax"):
        sets, planes = acc.plane_sets(am15, (3, 4), {"plane_0": 0.0, "plane_15": 15.0})
    assert "plane z = 15 m: no accessible pose" in caplog.text
    assert sets["plane_0"].shape == (12, 3) and np.all(sets["plane_0"][:, 2] == 0.0)
    assert planes["plane_0"]["accessible_extent_found"] and not planes["plane_15"]["accessible_extent_found"]
    assert np.max(np.abs(sets["plane_0"][:, :2])) < 1.35  # gridded over the accessible extent
    np.testing.assert_allclose(planes["plane_15"]["bounds_m"], [[-7.5, 7.5], [-7.5, 7.5]])


def _fields(P, scale):
    n = len(P)
    ok = np.abs(P[:, 0]) <= 1.0
    v = lambda x: np.where(ok, x, np.nan)  # noqa: E731
    return {"p_ini": P, "accessible": ok, "dp_n_mm": v(np.full(n, 30.0 * scale)),
            "dp_max_mm": v(40.0 * scale + P[:, 2]), "delta_p_mm": v(np.full(n, 10.0 * scale)),
            "dp_z_min_mm": v(np.full(n, -50.0 * scale)), "dp_z_max_mm": v(np.full(n, -20.0 * scale))}


def _fake_run(reading: str, scale: float) -> dict:
    """An `accuracy_study` summary from synthetic results (the errors `scale` x the paper's)."""
    points = {
        tag: {"dp_max": 1e-3 * scale * p["dp_max_mm"], "dp_n": np.array([0, 0, -1e-3 * scale * p["dp_n_mm"]]),
              "delta_p": np.array([0, 0, -1e-3 * scale * p["delta_p_mm"]]),
              "omega_volume": scale * p["omega_m3"], "accessible": True, "status_star": 0,
              "vertex_max": 1e-3 * scale * p["dp_max_mm"]}
        for tag, p in acc.PAPER.items()
    }
    z = np.linspace(0, 12, 5)
    P = np.stack(np.meshgrid([-2.0, 0.0, 1.0], [0.0], z, indexing="ij"), axis=-1).reshape(-1, 3)
    parts = {"workspace": _fields(P, scale), "helix": _fields(acc.helix_points(7), scale)}
    planes = {}
    for name, h in acc.PLANES.items():
        parts[name] = _fields(np.column_stack([np.linspace(-1, 1, 4), np.zeros(4), np.full(4, h)]), scale)
        planes[name] = {"z_m": h, "shape": [4, 1], "bounds_m": [[-1, 1], [0, 0]],
                        "accessible_extent_found": True}

    class Box:
        lo, hi, size = {"E": np.full(4, 71.54e9)}, {"E": np.full(4, 132.86e9)}, 4

    robot = acc.study_robot(reading)
    s = acc._summary(robot, Box, points, parts)
    return s | {"setup": acc._setup(robot, Box, 0.3, (3, 1, 5), 7, 128, planes), "time_s": 1.0,
                "figures": ["omega.png"]}


def test_report_puts_both_readings_beside_the_paper():
    runs = {"elastic": _fake_run("elastic", 2.0), "rigid": _fake_run("rigid", 1.0)}
    text = acc.report(runs, figure_dir={"elastic": "elastic", "rigid": "rigid"})
    assert text.startswith("# Accuracy study: am15, dead length elastic and rigid")
    assert "| point | quantity | paper | ours, elastic | ratio | ours, rigid | ratio |" in text
    assert "| P1 | dp_max_mm | 29.3 | 58.6 | 2.000 | 29.3 | 1.000 |" in text
    assert "3 x 1 x 5 grid of the frame (15 poses)" in text and "helix (7 poses" in text
    assert "z = 7.5 m (4 x 1 over x, y in [-1.00, 1.00]" in text
    assert "`elastic/omega.png`" in text and "`rigid/omega.png`" in text
    note = acc.note(runs)
    assert acc.WHY in note and "elastic: 2.00-2.00x for Delta p_max and Delta p_n" in note
    assert "rigid: 1.00-1.00x" in note and "leaves out" not in note
    # the maps: largest |Delta p_z| of each plane, the lower half's delta p, accessible counts
    assert runs["rigid"]["planes"]["plane_0"]["largest_abs_dp_z_mm"] == pytest.approx(50.0)
    assert runs["elastic"]["delta_p_lower_half_mm"]["max"] == pytest.approx(20.0)
    assert runs["rigid"]["workspace"]["n_accessible"] == 10 and "10 of 15" in text


def test_maps_table_ratios_and_flags():
    """The maps beside the paper on a hand-made summary: each ratio is ours / paper, flagged exactly when
    it leaves 0.8-1.2 (edges inside), '-' where a map has no accessible pose; the report prints them."""
    st = lambda lo, hi: {"min": lo, "max": hi, "argmin_m": [0, 0, 0], "argmax_m": [0, 0, 13], "n": 5}  # noqa: E731
    s = {"workspace": {"dp_max_mm": st(29.3 * 0.8, 302.6 * 1.25), "n_accessible": 5, "n_poses": 9},
         "helix": {"dp_max_mm": st(50.0 * 1.2, 270.0 * 0.79), "n_accessible": 5, "n_poses": 7},
         "planes": {"plane_0": {"largest_abs_dp_z_mm": 61.0, "n_accessible": 3, "n_poses": 4},
                    "plane_7.5": {"largest_abs_dp_z_mm": None, "n_accessible": 0, "n_poses": 4}},
         "delta_p_lower_half_mm": st(1.0, 14.0)}
    rows = {r["quantity"]: r for r in acc.map_comparison(s)}
    expect = {"workspace `Delta p_max`, min (mm)": (29.3, 0.8, "ok"),
              "workspace `Delta p_max`, max (mm)": (302.6, 1.25, "outside +-20 %"),
              "helix `Delta p_max`, min (mm)": (50, 1.2, "ok"),
              "helix `Delta p_max`, max (mm)": (270, 0.79, "outside +-20 %"),
              "plane 0 m: largest \\|`Delta p_z`\\| (mm)": (61, 1.0, "ok"),
              "`delta p` in the lower half (z <= 7.5 m), max (mm)": (28, 0.5, "outside +-20 %")}
    for q, (paper, ratio, flag) in expect.items():
        assert rows[q]["paper"] == paper and rows[q]["ratio"] == pytest.approx(ratio, rel=1e-12), q
        assert rows[q]["flag"] == flag and rows[q]["ours"] == pytest.approx(ratio * paper), q
    empty = rows["plane 7.5 m: largest \\|`Delta p_z`\\| (mm)"]
    assert empty["paper"] == 40 and np.isnan(empty["ratio"]) and empty["flag"] == "-"
    setup = {"planes": {n: {"z_m": z} for n, z in acc.PLANES.items()}}
    text = "\n".join(acc.maps_lines({"rigid": s}, setup))
    assert "| quantity | paper | ours, rigid | ratio | flag |" in text
    assert "| workspace `Delta p_max`, max (mm) | 302.6 | 378.2 | 1.250 | outside +-20 % |" in text
    assert "| plane 7.5 m: largest \\|`Delta p_z`\\| (mm) | 40 | - | - | - |" in text
    assert "| plane 0 m accessible poses | 3 of 4 |" in text


def test_note_of_one_reading_points_to_the_other():
    note = acc.note({"elastic": _fake_run("elastic", 2.0)})
    assert "leaves out rigid" in note and "docs/reproduction.md" in note


def test_default_study_refuses_an_unknown_reading(tmp_path):
    with pytest.raises(ValueError, match="dead length"):
        acc.default_study(tmp_path, dead_length="stiff")
    assert not list(tmp_path.iterdir())
