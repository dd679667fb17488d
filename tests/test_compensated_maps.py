"""The worst-case map with compensated commanded lengths (`workspace.worst_case_chunk(commanded=...)`,
issue 11 sec. 1): the compensated fields against an independent recomputation (the compensated lengths,
then the direct model at the 16 vertices of the modulus box, whose extremes the near-linear map E -> p
reaches), below the uncompensated ones, the compensation's check, the rigid fields unchanged, failures
flagged and never numbers, the manifest key, the figure and `cdpr-jax map --worst-case --compensate`.

Every solve runs in calls of `engine.SMALL` rows, the package's one call size (the programs other test
files compile)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from cdpr_jax import engine
from cdpr_jax.accuracy import maps as ws
from cdpr_jax.batch import compensate_batch, direct_batch, inverse_batch
from cdpr_jax.cli import main
from cdpr_jax.core.status import Status

CHUNK = engine.SMALL
PLANE = dict(z=8.0, bounds=np.array([[-2.0, 2.0], [-2.0, 2.0], [8.0, 8.0]]), shape=(2, 2))
OUTSIDE = (7.4, 7.4, 1.0)  # in the frame, not in the accessible workspace
COMP = ("dp_max_comp_mm", "delta_p_comp_mm", "dp_z_min_comp_mm", "dp_z_max_comp_mm", "comp_residual_mm")


@pytest.fixture(scope="module")
def points():
    plane = ws.plane_grid(PLANE["bounds"], PLANE["shape"], PLANE["z"])
    return np.vstack([plane, OUTSIDE])


@pytest.fixture(scope="module")
def both(am15, ebox, points):
    return ws.worst_case_chunk(am15, ebox, points, z_range=True, chunk=CHUNK,
                               commanded=("compensated", "rigid"))


@pytest.fixture(scope="module")
def vertices(am15, ebox_vertices, points):
    """Independently: the compensated lengths at the 4 plane poses, the direct model there with the nominal
    moduli and at the 16 vertices of the box (moduli written in numpy), `(lengths, p_n, p_vertices)`."""
    P = points[:4]
    c = compensate_batch(am15, P)
    assert np.all(np.asarray(c.status) == Status.CONVERGED)
    L = np.asarray(c.lengths)
    E_v = ebox_vertices[1]
    nv = len(E_v)
    inv = inverse_batch(am15, np.repeat(P, nv + 1, axis=0))
    E = np.concatenate([np.vstack([np.asarray(am15.E)[None], E_v]) for _ in P])
    d = direct_batch(am15, np.repeat(L, nv + 1, axis=0), E, inv)
    assert np.all(np.asarray(d.status) != Status.NOT_CONVERGED)
    p = np.asarray(d.p).reshape(len(P), nv + 1, 3)
    return L, p[:, 0], p[:, 1:]


def test_compensated_fields_against_the_box_vertices(both, vertices, points):
    L, p_n, p_v = vertices
    r = both
    assert r["accessible"].tolist() == [True] * 4 + [False]
    np.testing.assert_allclose(r["comp_lengths"][:4], L, rtol=0, atol=1e-9)
    assert np.all(r["comp_status"][:4] == Status.CONVERGED)
    # the check: the direct model at the compensated lengths lands on the pose
    np.testing.assert_allclose(r["comp_residual_mm"][:4], 1e3 * np.linalg.norm(p_n - points[:4], axis=1),
                               rtol=0, atol=1e-9)
    assert np.all(r["comp_residual_mm"][:4] < 1e-3)
    for j in range(4):
        d = p_v[j] - points[j]
        dist = np.linalg.norm(d, axis=1)
        v = int(np.argmax(dist))
        assert r["wc_failed_comp"][j] == 0 and r["wc_status_comp"][j] != Status.NOT_CONVERGED
        assert 1e3 * dist[v] * (1 - 1e-6) <= r["dp_max_comp_mm"][j] <= 1e3 * dist[v] * (1 + 1e-3)
        np.testing.assert_allclose(r["dp_max_vec_comp"][j], d[v], rtol=0, atol=1e-9)
        np.testing.assert_allclose(r["delta_p_comp_mm"][j], 1e3 * np.linalg.norm(p_v[j, v] - p_n[j]),
                                   rtol=1e-6)
        dz = 1e3 * d[:, 2]
        np.testing.assert_allclose([r["dp_z_min_comp_mm"][j], r["dp_z_max_comp_mm"][j]], [dz.min(), dz.max()],
                                   rtol=1e-3)
    # compensation removes Delta p_n: the worst case left is well below the rigid lengths'
    assert np.all(r["dp_max_comp_mm"][:4] < 0.5 * r["dp_max_mm"][:4])
    # outside the accessible workspace: no numbers
    for k in (*COMP, "dp_max_mm"):
        assert np.isnan(r[k][4]), k
    assert np.all(np.isnan(r["comp_lengths"][4])) and r["comp_status"][4] == Status.NOT_COMPUTED
    assert r["wc_status_comp"][4] == Status.NOT_COMPUTED


def test_rigid_fields_unchanged_and_fields_counted(am15, ebox, points, both):
    rigid = ws.worst_case_chunk(am15, ebox, points, z_range=True, chunk=CHUNK)
    assert not any("comp" in k for k in rigid)
    for k, v in rigid.items():
        np.testing.assert_allclose(both[k], v, rtol=1e-9, atol=1e-12, equal_nan=True, err_msg=k)
    per_pose = ws.map_bytes_per_pose(am15.n_cables, worst_case=True, commanded=("rigid", "compensated"))
    assert per_pose * len(points) == sum(a.nbytes for a in both.values())
    with pytest.raises(ValueError, match="commanded"):
        ws.commanded_readings(("rigid", "nominal"))


def test_summary_statistics(both):
    s = ws.summarise_compensation(both)
    u, c = both["dp_max_mm"][:4], both["dp_max_comp_mm"][:4]
    assert s["n"] == 4 and s["compensation_failures"] == 0 and s["comp_status_counts"]["converged"] == 4
    assert s["dp_max_mm"]["uncompensated"]["mean"] == pytest.approx(np.mean(u))
    assert s["dp_max_mm"]["compensated"]["p95"] == pytest.approx(np.percentile(c, 95))
    assert s["dp_max_ratio"]["max"] == pytest.approx(c.max() / u.max())


def test_failed_compensation_is_flagged_not_a_number(am15, ebox, points, monkeypatch):
    """A pose whose compensation does not converge: its compensated fields are NaN, its status says so,
    and the other poses are computed (the compensated reading alone, without the rigid one)."""
    real = ws.compensate_batch

    def failing(robot, pts, **kw):
        c = real(robot, pts, **kw)
        status, lengths = np.array(c.status), np.array(c.lengths)
        status[1], lengths[1] = Status.NOT_CONVERGED, np.nan
        return dataclasses.replace(c, status=status, lengths=lengths)

    monkeypatch.setattr(ws, "compensate_batch", failing)
    r = ws.worst_case_chunk(am15, ebox, points[:3], chunk=CHUNK, commanded="compensated")
    assert "dp_max_mm" not in r and r["comp_status"].tolist()[1] == Status.NOT_CONVERGED
    for k in ("dp_max_comp_mm", "delta_p_comp_mm", "comp_residual_mm"):
        assert np.isnan(r[k][1]) and np.all(np.isfinite(r[k][[0, 2]])), k
    assert r["wc_status_comp"][1] == Status.NOT_COMPUTED
    s = ws.summarise_compensation(r)
    assert s["compensation_failures"] == 1 and s["n"] == 2 and "uncompensated" not in s["dp_max_mm"]
    assert s["dp_max_mm"]["compensated"]["max"] == pytest.approx(np.nanmax(r["dp_max_comp_mm"]))


def test_commanded_lengths_are_part_of_the_manifest_key(am15, ebox, points, both, tmp_path):
    res = ws.worst_case_map(am15, ebox, points, z_range=True, out_dir=tmp_path, chunk=CHUNK, progress=False,
                            commanded=("rigid", "compensated"))
    for k in both:
        np.testing.assert_array_equal(res[k], both[k], err_msg=k)
    key = json.loads((tmp_path / "manifest.json").read_text())["key"]
    assert key["commanded"] == ["rigid", "compensated"]
    with pytest.raises(ValueError, match="other arguments"):  # never resumed into a rigid-only map
        ws.worst_case_map(am15, ebox, points, z_range=True, out_dir=tmp_path, chunk=CHUNK, progress=False)


def test_compensation_figure(tmp_path, both, caplog):
    from cdpr_jax.plotting.maps import compensation_figure

    res = {k: v[:4] for k, v in both.items()}
    written = compensation_figure(tmp_path, "am15", res, (2, 2, 1), note="test")
    (path, panels), = written.items()
    assert path.name == "compensation_dp_max_mm.png" and path.stat().st_size > 0
    assert len(panels) == 3 and all(n == 4 for n in panels.values()), panels
    res["dp_max_comp_mm"] = np.full(4, np.nan)
    assert compensation_figure(tmp_path, "am15", res, (2, 2, 1)) == {}
    assert "no compensation figure" in caplog.text


def test_cli_map_worst_case_compensate(tmp_path, capsys):
    out = tmp_path / "m"
    b = PLANE["bounds"]
    argv = ["-q", "map", "--robot", "am15", "--grid", "2,2", "--plane", str(PLANE["z"]), "--bounds",
            f"{b[0, 0]},{b[0, 1]},{b[1, 0]},{b[1, 1]},0,15", "--worst-case", "--compensate", "--out",
            str(out), "--chunk", str(CHUNK), "--dpi", "50"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "compensated mean" in text
    s = json.loads((out / "summary.json").read_text())
    with np.load(out / "map.npz") as z:
        u, c = z["dp_max_mm"], z["dp_max_comp_mm"]
        assert s["dp_max_comp_mm"]["max"] == pytest.approx(np.nanmax(c))
        assert s["compensation"]["dp_max_mm"]["compensated"]["mean"] == pytest.approx(np.nanmean(c))
        assert s["compensation"]["dp_max_mm"]["uncompensated"]["max"] == pytest.approx(np.nanmax(u))
        assert s["comp_residual_mm"]["max"] < 1e-3
    assert {"slices_dp_max_mm.png", "compensation_dp_max_mm.png"} <= set(s["figures"])
    assert main([a for a in argv if a != "--worst-case"]) == 2  # --compensate without --worst-case
    assert "--compensate: needs --worst-case" in capsys.readouterr().err


def test_accuracy_study_compensated_points(am15, ebox, ebox_vertices):
    """`cdpr-jax run`'s compensated worst case at the Table 1 point P2 against the box's vertices at the
    compensated lengths (P1 lies on the floor: its maximiser is outside the frame)."""
    from cdpr_jax.studies import accuracy as acc

    r = acc.compensated_points(am15, ebox)
    assert set(r) == {"P1", "P2"} and r["P1"]["status"] == r["P2"]["status"] == "converged"
    p = np.array(acc.PAPER["P2"]["p"])
    L = np.asarray(compensate_batch(am15, p[None]).lengths)
    E_v = ebox_vertices[1]
    inv = inverse_batch(am15, np.repeat(p[None], len(E_v), axis=0))
    d = direct_batch(am15, np.repeat(L, len(E_v), axis=0), E_v, inv)
    vertex_max = 1e3 * np.max(np.linalg.norm(np.asarray(d.p) - p, axis=1))
    assert vertex_max * (1 - 1e-6) <= r["P2"]["dp_max_mm"] <= vertex_max * (1 + 1e-3)
    assert r["P2"]["residual_mm"] < 1e-3 and r["P1"]["residual_mm"] < 1e-3
