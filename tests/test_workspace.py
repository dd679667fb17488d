"""Workspace maps: chunking, resume, sharding over devices, summaries, and the `statics` / `map` CLI."""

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
from cdpr_jax import workspace as ws
from cdpr_jax.cli import main
from cdpr_jax.statics import direct_geometry, inverse_geometry

ROOT = Path(__file__).resolve().parents[1]


class Interrupted(Exception):
    """Stands for a killed run (KeyboardInterrupt would stop pytest itself)."""


@pytest.fixture(scope="module")
def am15():
    return cj.load_robot("am15").robot


@pytest.fixture(scope="module")
def grid(am15):
    # 4 x 4 x 3 over the frame shrunk by 1 m: some accessible poses, some not
    return ws.box_grid(ws.frame_bounds(am15, 1.0), (4, 4, 3))


@pytest.fixture(scope="module")
def full(am15, grid):
    return ws.statics_map(am15, grid, chunk=16, progress=False)


def test_box_grid_order_and_plane():
    b = np.array([[0, 1], [0, 2], [0, 3.0]])
    g = ws.box_grid(b, (2, 3, 4))
    assert g.shape == (24, 3)
    assert np.allclose(g[1], [0, 0, 1]) and np.allclose(g[4], [0, 1, 0])  # z fastest
    pl = ws.plane_grid(b, (2, 2), 1.5)
    assert np.allclose(pl[:, 2], 1.5) and pl.shape == (4, 3)


def test_map_matches_per_pose_calls(am15, grid, full):
    """The chunked, vmapped map equals inverse then direct model called pose by pose."""
    acc = full["accessible"]
    assert 0 < acc.sum() < len(acc)
    for i in np.flatnonzero(acc)[:3].tolist() + np.flatnonzero(~acc)[:1].tolist():
        inv = inverse_geometry(am15, grid[i])
        assert bool(inv.accessible) == bool(acc[i])
        np.testing.assert_allclose(full["lengths"][i], inv.lengths, rtol=0, atol=1e-12)
        if acc[i]:
            d = direct_geometry(am15, inv.lengths, None, inv)
            np.testing.assert_allclose(full["p"][i], d.p, rtol=0, atol=1e-11)
            assert full["dgm_status"][i] == int(d.status)
            assert np.isclose(full["dp_n_mm"][i], 1e3 * np.linalg.norm(np.asarray(d.p) - grid[i]))
        else:
            assert full["dgm_status"][i] == ws.NOT_COMPUTED and np.isnan(full["dp_n_mm"][i])


def test_summary_counts(full):
    s = ws.summarise_map(full)
    acc = full["accessible"]
    assert s["accessible_fraction"] == pytest.approx(acc.mean())
    d = full["dp_n_mm"][acc & np.isfinite(full["dp_n_mm"])]
    assert s["dp_n_mm"]["max"] == pytest.approx(d.max()) and s["dp_n_mm"]["min"] == pytest.approx(d.min())
    assert sum(s["dgm_status_counts"].values()) == acc.sum()


def test_resume_equals_uninterrupted(am15, grid, full, tmp_path):
    """Interrupt a map after its first chunk; the rerun loads that chunk and computes only the rest."""
    calls: list[int] = []
    interrupt_at = [1]  # raise on the second chunk of the first run

    def compute(pts):
        if len(calls) == interrupt_at[0]:
            raise Interrupted
        calls.append(len(pts))
        return ws.statics_chunk(am15, pts, chunk=16)

    kw = dict(out_dir=tmp_path, key={"t": 1}, chunk=16, progress=False)
    with pytest.raises(Interrupted):
        ws.run_chunked(compute, grid, **kw)
    assert len(list((tmp_path / "chunks").glob("chunk_*.npz"))) == 1
    calls.clear()
    interrupt_at[0] = -1
    res = ws.run_chunked(compute, grid, **kw)
    assert calls == [16, 16]  # 48 poses: chunk 0 loaded, chunks 1 and 2 computed
    for k in full:
        np.testing.assert_array_equal(res[k], full[k])
    calls.clear()
    ws.run_chunked(compute, grid, **kw)  # a third run computes nothing
    assert calls == []
    with pytest.raises(ValueError, match="other arguments"):
        ws.run_chunked(compute, grid, out_dir=tmp_path, key={"t": 2}, chunk=16, progress=False)


def test_bad_points():
    with pytest.raises(ValueError, match="points"):
        ws.run_chunked(lambda p: {}, np.zeros((3, 2)), progress=False)
    with pytest.raises(ValueError, match="chunk"):
        ws.run_chunked(lambda p: {}, np.zeros((3, 3)), chunk=0, progress=False)


def test_sharded_equals_unsharded(full, grid, tmp_path):
    """Four fake CPU devices: the sharded map equals the single-device one."""
    script = textwrap.dedent(
        """
        import os, sys
        os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4"
        import jax, numpy as np, cdpr_jax as cj
        from cdpr_jax import workspace as ws
        assert jax.device_count() == 4 and ws.batch_sharding() is not None
        rob = cj.load_robot("am15").robot
        res = ws.statics_map(rob, np.load(sys.argv[1]), chunk=16, progress=False)
        np.savez(sys.argv[2], **res)
        """
    )
    np.save(tmp_path / "grid.npy", grid)
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    subprocess.run(
        [sys.executable, "-c", script, str(tmp_path / "grid.npy"), str(tmp_path / "out.npz")],
        check=True,
        env=env,
        timeout=600,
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
        (["map", "--robot", "am15", "--grid", "2,2", "--plane", "-1"], "leaves the frame"),
        (["worst-case", "--robot", "am15", "--at", "0,0,1", "--bounds", "2e11,1e11"], "EMIN > EMAX"),
        (["worst-case", "--robot", "am15", "--at", "0,0,1", "--bounds=-1,1e11"], "must be > 0"),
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
    argv = ["map", "--robot", "am15", "--grid", "3,3", "--plane", "1.0", "--out", str(out), "--no-progress"]
    assert main(argv) == 0
    s = json.loads((out / "summary.json").read_text())
    with np.load(out / "map.npz") as z:
        assert z["p_ini"].shape == (9, 3) and np.allclose(z["p_ini"][:, 2], 1.0)
        assert s["accessible_fraction"] == pytest.approx(z["accessible"].mean())
    assert {"slices_dp_n_mm.png", "components_dp_n.png"} <= set(s["figures"])
    assert main(argv) == 0  # resumed: same result
    assert json.loads((out / "summary.json").read_text())["dp_n_mm"] == s["dp_n_mm"]
