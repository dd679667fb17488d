"""Workspace maps (`cdpr_jax.accuracy.maps`): pose grids, the statics map against per-pose calls, chunking and
resume, sharding over devices, summaries, the worst-case map against vertex enumeration, and the `statics`
/ `map` CLI.

Every map here runs in chunks of `CHUNK = engine.SMALL` rows, the package's one call size, so that the maps
share their compiled solves with the other test files (the grid has more poses than that: two chunks)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import cdpr_jax as cj
from cdpr_jax import engine
from cdpr_jax.accuracy import maps as ws
from cdpr_jax.cli import main
from cdpr_jax.core.solvers import NewtonThenDogleg
from cdpr_jax.core.status import Status
from cdpr_jax.statics.equilibrium import direct_geometry, inverse_geometry
from cdpr_jax.uncertainty import box as unc

ROOT = Path(__file__).resolve().parents[1]
CHUNK = engine.SMALL
NOT_CONVERGED = int(Status.NOT_CONVERGED)


class Interrupted(Exception):
    """Stands for a killed run (KeyboardInterrupt would stop pytest itself)."""


@pytest.fixture(scope="module")
def grid(am15):
    # 7 x 7 x 6 = 294 poses over the frame shrunk by 1 m (two chunks): some accessible poses, some not
    g = ws.box_grid(ws.frame_bounds(am15, 1.0), (7, 7, 6))
    assert CHUNK < len(g) < 2 * CHUNK
    return g


@pytest.fixture(scope="module")
def full(am15, grid):
    return ws.statics_map(am15, grid, chunk=CHUNK, progress=False)


def test_box_grid_order_and_plane():
    b = np.array([[0, 1], [0, 2], [0, 3.0]])
    g = ws.box_grid(b, (2, 3, 4))
    assert g.shape == (24, 3)
    assert np.allclose(g[1], [0, 0, 1]) and np.allclose(g[4], [0, 1, 0])  # z fastest
    assert np.allclose(g.min(0), [0, 0, 0]) and np.allclose(g.max(0), [1, 2, 3])
    pl = ws.plane_grid(b, (2, 2), 1.5)
    assert np.allclose(pl[:, 2], 1.5) and pl.shape == (4, 3)
    one = ws.box_grid(b, (1, 1, 2))  # an axis with one point sits at the middle of its bounds
    assert np.allclose(one, [[0.5, 1.0, 0.0], [0.5, 1.0, 3.0]])


def test_frame_bounds(am15):
    fb = ws.frame_bounds(am15, 0.5)
    np.testing.assert_allclose(fb[:, 0], np.asarray(am15.frame_min) + 0.5)
    np.testing.assert_allclose(fb[:, 1], np.asarray(am15.frame_max) - 0.5)


def test_map_matches_per_pose_calls(am15, grid, full):
    """The chunked, vmapped map equals inverse then direct model called pose by pose (Newton, then Dogleg
    inside the call where Newton fails), in both chunks, on a pose the map's fast pass failed on too."""
    acc = full["accessible"]
    assert 0 < acc.sum() < len(acc)
    retried = np.flatnonzero(acc & (full["iterations"] > 6))  # the map's 6 Newton steps did not do
    assert len(retried) > 0
    first, second = np.flatnonzero(acc[:CHUNK]), CHUNK + np.flatnonzero(acc[CHUNK:])
    assert len(first) and len(second)
    for i in [first[0], second[0], retried[0], int(np.flatnonzero(~acc)[0])]:
        inv = inverse_geometry(am15, grid[i])
        assert bool(inv.accessible) == bool(acc[i])
        np.testing.assert_allclose(full["lengths"][i], inv.lengths, rtol=0, atol=1e-12)
        if acc[i]:
            d = direct_geometry(am15, inv.lengths, None, inv, solver=NewtonThenDogleg())
            assert int(d.status) != NOT_CONVERGED
            np.testing.assert_allclose(full["p"][i], d.p, rtol=0, atol=1e-9)
            assert full["dgm_status"][i] == int(d.status)
            np.testing.assert_allclose(full["tension"][i], d.tension, rtol=1e-9)
            assert np.isclose(full["dp_n_mm"][i], 1e3 * np.linalg.norm(np.asarray(d.p) - grid[i]))
        else:
            assert full["dgm_status"][i] == Status.NOT_COMPUTED and np.isnan(full["dp_n_mm"][i])
            assert np.all(np.isnan(full["p"][i])) and full["iterations"][i] == 0


def test_summary_counts(full):
    s = ws.summarise_map(full)
    acc = full["accessible"]
    assert s["n_poses"] == len(acc) and s["n_accessible"] == acc.sum()
    assert s["accessible_fraction"] == pytest.approx(acc.mean())
    assert s["feasible_fraction"] == pytest.approx(np.mean(full["feasible"]))
    d = full["dp_n_mm"][acc & np.isfinite(full["dp_n_mm"])]
    assert s["dp_n_mm"]["max"] == pytest.approx(d.max()) and s["dp_n_mm"]["min"] == pytest.approx(d.min())
    assert s["dp_n_mm"]["median"] == pytest.approx(np.median(d))
    i = int(np.argmax(np.where(acc, full["dp_n_mm"], -np.inf)))
    assert s["dp_n_mm"]["argmax_m"] == pytest.approx(full["p_ini"][i].tolist())
    # the status counts are over the accessible poses, by label, without "not_computed"
    assert set(s["dgm_status_counts"]) == {m.label for m in Status if m != Status.NOT_COMPUTED}
    assert sum(s["dgm_status_counts"].values()) == acc.sum()
    for m in Status:
        if m != Status.NOT_COMPUTED:
            assert s["dgm_status_counts"][m.label] == int(np.sum(acc & (full["dgm_status"] == m)))
    assert s["solver_failures"] == s["dgm_status_counts"]["not_converged"] == 0


def test_resume_equals_uninterrupted(am15, grid, full, tmp_path):
    """Interrupt a map after its first chunk; the rerun loads that chunk and computes only the rest."""
    calls: list[int] = []
    interrupt_at = [1]  # raise on the second chunk of the first run

    def compute(pts):
        if len(calls) == interrupt_at[0]:
            raise Interrupted
        calls.append(len(pts))
        return ws.statics_chunk(am15, pts, chunk=CHUNK)

    kw = dict(out_dir=tmp_path, key={"t": 1}, chunk=CHUNK, progress=False)
    with pytest.raises(Interrupted):
        ws.run_chunked(compute, grid, **kw)
    assert len(list((tmp_path / "chunks").glob("chunk_*.npz"))) == 1
    calls.clear()
    interrupt_at[0] = -1
    res = ws.run_chunked(compute, grid, **kw)
    assert calls == [len(grid) - CHUNK]  # chunk 0 loaded, chunk 1 computed
    assert set(res) == set(full)
    for k in full:
        np.testing.assert_array_equal(res[k], full[k])
    calls.clear()
    ws.run_chunked(compute, grid, **kw)  # a third run computes nothing
    assert calls == []
    with pytest.raises(ValueError, match="other arguments"):
        ws.run_chunked(compute, grid, out_dir=tmp_path, key={"t": 2}, chunk=CHUNK, progress=False)


def test_statics_map_resumes_on_disk(am15, grid, full, tmp_path):
    """`statics_map` with a directory: the same map, written in chunks; a rerun loads it; a map of another
    robot (another modulus) in the same directory is refused."""
    res = ws.statics_map(am15, grid, out_dir=tmp_path, chunk=CHUNK, progress=False)
    assert len(list((tmp_path / "chunks").glob("chunk_*.npz"))) == 2
    for k in full:
        np.testing.assert_array_equal(res[k], full[k])
    again = ws.statics_map(am15, grid, out_dir=tmp_path, chunk=CHUNK, progress=False)
    np.testing.assert_array_equal(again["p"], full["p"])
    other = am15.with_modulus(0.9 * np.asarray(am15.E))
    with pytest.raises(ValueError, match="other arguments"):
        ws.statics_map(other, grid, out_dir=tmp_path, chunk=CHUNK, progress=False)


def test_reexports_the_engine():
    assert ws.run_chunked is engine.run_chunked
    from cdpr_jax import batch

    assert ws.direct_batch is batch.direct_batch
    with pytest.raises(ValueError, match="points"):  # the engine's checks (see test_engine)
        ws.run_chunked(lambda p: {}, np.zeros(3), progress=False)


# ------------------------------------------------------------------------------------ worst-case maps


@pytest.fixture(scope="module")
def wc_points(grid, full):
    """Two accessible poses and one outside the accessible workspace."""
    return np.array([(1.0, -1.0, 8.0), (2.0, 1.0, 11.0), grid[np.flatnonzero(~full["accessible"])[0]]])


@pytest.fixture(scope="module")
def wc_chunk(am15, ebox, wc_points):
    return ws.worst_case_chunk(am15, ebox, wc_points, z_range=True, chunk=CHUNK)


def test_worst_case_chunk_against_vertices(am15, ebox_vertices, E_nom, reference, wc_points, wc_chunk):
    """`Delta p_max`, `delta p`, the maximiser's vector and the `Delta p_z` range of the map at each
    accessible pose against the 16 vertices of the E box solved independently (the map E -> p is nearly
    linear over the box: its extremes are at vertices), and NaN / NOT_COMPUTED outside the workspace."""
    r = wc_chunk
    statics = ws.statics_chunk(am15, wc_points, chunk=CHUNK)
    for k in ("p", "dgm_status", "accessible", "dp_n_mm"):
        np.testing.assert_array_equal(r[k], statics[k], err_msg=k)
    assert r["accessible"].tolist() == [True, True, False]
    for j in (0, 1):
        p_ini = wc_points[j]
        d = reference(p_ini, ebox_vertices[1])
        assert np.all(d.status != NOT_CONVERGED)
        dist = np.linalg.norm(d.p - p_ini, axis=1)
        v = int(np.argmax(dist))
        assert r["wc_failed"][j] == 0 and r["wc_status"][j] != NOT_CONVERGED
        assert r["dp_max_mm"][j] >= 1e3 * dist[v] * (1 - 1e-6)
        assert r["dp_max_mm"][j] <= 1e3 * dist[v] * (1 + 1e-3)
        np.testing.assert_allclose(r["dp_max_vec"][j], d.p[v] - p_ini, rtol=0, atol=1e-9)
        p_n = reference(p_ini, E_nom).p[0]
        np.testing.assert_allclose(r["p"][j], p_n, rtol=0, atol=1e-9)
        np.testing.assert_allclose(r["delta_p_mm"][j], 1e3 * np.linalg.norm(d.p[v] - p_n), rtol=1e-6)
        dz = 1e3 * (d.p[:, 2] - p_ini[2])
        tol = 1e-6 * np.max(np.abs(dz))
        assert r["dp_z_max_mm"][j] >= dz.max() - tol and r["dp_z_min_mm"][j] <= dz.min() + tol
        np.testing.assert_allclose([r["dp_z_min_mm"][j], r["dp_z_max_mm"][j]], [dz.min(), dz.max()],
                                   rtol=1e-3)
        # the z range lies inside the norm's: |Delta p_z| <= |Delta p|
        assert max(abs(r["dp_z_min_mm"][j]), abs(r["dp_z_max_mm"][j])) <= r["dp_max_mm"][j] * (1 + 1e-9)
    for k in ("dp_max_mm", "delta_p_mm", "dp_z_min_mm", "dp_z_max_mm", "dp_n_mm"):
        assert np.isnan(r[k][2]), k
    assert np.all(np.isnan(r["dp_max_vec"][2]))
    assert r["wc_status"][2] == Status.NOT_COMPUTED and r["dgm_status"][2] == Status.NOT_COMPUTED
    assert r["wc_failed"][2] == 0


def test_map_bytes_per_pose_are_the_fields(am15, full, wc_chunk):
    """The memory estimate counts every field of the maps (`map_estimate`: a new field must be counted)."""
    assert ws.map_bytes_per_pose(am15.n_cables) * len(full["p_ini"]) == sum(a.nbytes for a in full.values())
    assert ws.map_bytes_per_pose(am15.n_cables, worst_case=True) * len(wc_chunk["p_ini"]) == sum(
        a.nbytes for a in wc_chunk.values()
    )


def test_worst_case_map_resumes_and_refuses_other_settings(am15, ebox, wc_points, wc_chunk, tmp_path):
    res = ws.worst_case_map(am15, ebox, wc_points, z_range=True, out_dir=tmp_path, chunk=CHUNK,
                            progress=False)
    assert set(res) == set(wc_chunk)
    for k in wc_chunk:
        np.testing.assert_array_equal(res[k], wc_chunk[k], err_msg=k)
    m = json.loads((tmp_path / "manifest.json").read_text())
    assert m["key"]["z_range"] is True and m["key"]["box"] == engine.digest(ebox)
    again = ws.worst_case_map(am15, ebox, wc_points, z_range=True, out_dir=tmp_path, chunk=CHUNK,
                              progress=False)
    np.testing.assert_array_equal(again["dp_max_mm"], res["dp_max_mm"])
    for kw in ({"box": unc.modulus_box(am15, 0.2)}, {"z_range": False}):
        args = {"box": ebox, "z_range": True, **kw}
        with pytest.raises(ValueError, match="other arguments"):
            ws.worst_case_map(am15, args["box"], wc_points, z_range=args["z_range"], out_dir=tmp_path,
                              chunk=CHUNK, progress=False)


def test_sharded_equals_unsharded(full, grid, tmp_path):
    """Four fake CPU devices: the sharded map equals the single-device one."""
    script = textwrap.dedent(
        """
        import os, sys
        os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4"
        import cdpr_jax as cj, jax, numpy as np
        from cdpr_jax import engine
        from cdpr_jax.accuracy import maps as ws
        assert jax.device_count() == 4 and engine.batch_sharding() is not None
        rob = cj.load_robot("am15").robot
        res = ws.statics_map(rob, np.load(sys.argv[1]), chunk=int(sys.argv[3]), progress=False)
        np.savez(sys.argv[2], **res)
        """
    )
    np.save(tmp_path / "grid.npy", grid)
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    subprocess.run(
        [sys.executable, "-c", script, str(tmp_path / "grid.npy"), str(tmp_path / "out.npz"), str(CHUNK)],
        check=True,
        env=env,
        timeout=300,  # ~20 s from an empty cache on 2 cores
    )
    with np.load(tmp_path / "out.npz") as z:
        for k in full:
            a, b = np.asarray(full[k], dtype=float), np.asarray(z[k], dtype=float)
            np.testing.assert_allclose(b, a, rtol=1e-9, atol=1e-9, equal_nan=True, err_msg=k)


def test_cli_statics_json(capsys):
    assert main(["statics", "--robot", "am15", "--at", "1,-2,4", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    p, p_ini = np.array(rep["direct"]["p_m"]), np.array(rep["p_ini_m"])
    assert rep["dp_n_mm"]["norm"] == pytest.approx(1e3 * np.linalg.norm(p - p_ini))
    # pulley loads: f_p balances f_c and the pulley weight (6.85 N)
    fc, fp = np.array(rep["inverse"]["f_c_N"]), np.array(rep["inverse"]["f_p_N"])
    np.testing.assert_allclose(fc + fp, np.tile([0, 0, 6.85], (4, 1)), atol=1e-9)
    inv = inverse_geometry(cj.load_robot("am15").robot, p_ini)
    np.testing.assert_allclose(rep["inverse"]["L_T_m"], inv.lengths, atol=1e-12)


def test_cli_statics_point_pulleys(capsys):
    path = str(ROOT / "examples" / "am15_point_pulleys.toml")
    assert main(["statics", "--robot", path, "--at", "0,0,2", "--E", "9e10"]) == 0
    out = capsys.readouterr().out
    assert "dp_n_mm" in out and "point pulleys" in out


@pytest.mark.parametrize(
    "argv, msg",
    [
        (["statics", "--robot", "am15", "--at", "0,0,16"], "outside the frame"),
        (["statics", "--robot", "am15", "--at", "0,0"], "expected 3 numbers"),
        (["statics", "--robot", "am15", "--at", "0,0,1", "--E", "-1"], "must be > 0"),
        (["statics", "--robot", "nope", "--at", "0,0,1"], "nope"),
        (["map", "--robot", "am15", "--grid", "0,2,2"], "--grid"),
        (["map", "--robot", "am15", "--grid", "2,2,2", "--bounds", "0,1,0,1,0,20"], "leaves the frame"),
        (["map", "--robot", "am15", "--grid", "2,2", "--plane", "-1"], "--plane"),
        (["worst-case", "--robot", "am15", "--at", "0,0,1", "--E-bounds", "2e11,1e11"], "EMIN > EMAX"),
        (["worst-case", "--robot", "am15", "--at", "0,0,1", "--E-bounds=-1,1e11"], "must be > 0"),
        (["worst-case", "--robot", "am15", "--at", "0,0,1", "--rel", "1.5"], "--rel"),
        (["worst-case", "--robot", "am15", "--at", "9,0,1"], "outside the frame"),
        (["map", "--robot", "am15", "--grid", "2,2,2", "--worst-case", "--rel", "-0.1"], "--rel"),
    ],
)
def test_cli_bad_input(argv, msg, capsys):
    assert main(argv) == 2
    assert msg in capsys.readouterr().err


def test_cli_map_writes_outputs(tmp_path, capsys):
    out = tmp_path / "m"
    argv = ["map", "--robot", "am15", "--grid", "3,3", "--plane", "1.0", "--out", str(out), "--no-progress",
            "--chunk", str(CHUNK)]
    assert main(argv) == 0
    s = json.loads((out / "summary.json").read_text())
    with np.load(out / "map.npz") as z:
        assert z["p_ini"].shape == (9, 3) and np.allclose(z["p_ini"][:, 2], 1.0)
        assert s["accessible_fraction"] == pytest.approx(z["accessible"].mean())
    assert {"slices_dp_n_mm.png", "components_dp_n.png"} <= set(s["figures"])
    assert main(argv) == 0  # resumed: same result
    assert json.loads((out / "summary.json").read_text())["dp_n_mm"] == s["dp_n_mm"]
