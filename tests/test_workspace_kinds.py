"""The workspace kinds (`accuracy.workspace`) and the full model's stiffness (`statics.stiffness`).

- The stiffness against central differences of the cables' wrench with the lengths held (every cable's
  equations re-solved by scipy `fsolve` at each displaced pose), and the lowest natural frequency against
  scipy's generalised eigenproblem of that finite-difference stiffness.
- A closed form: a point mass under 4 cables from the corners of a rectangle at one height, tensions in
  `[0, large]`: the static workspace is the rectangle's prism (below the anchors); its volume converges to
  it as the grid is refined; an upward external force below the weight keeps it, above the weight empties
  it.
- The sagging verdict contains every pose where the compensated equilibrium's own tensions are in the
  window; the robust workspace holds at random interior moduli of the box; the tolerance workspace grows
  with the tolerance.
- The CLI writes `map.npz`, `summary.json` and the figures.
"""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from stiffness_fd import fd_stiffness

import cdpr_jax as cj
from cdpr_jax import engine
from cdpr_jax.accuracy import maps
from cdpr_jax.accuracy import workspace as ws
from cdpr_jax.batch import direct_batch
from cdpr_jax.cli import main
from cdpr_jax.core.status import Status
from cdpr_jax.statics.equilibrium import direct_geometry, inverse_geometry
from cdpr_jax.statics.stiffness import stiffness
from cdpr_jax.uncertainty import box as unc

CHUNK = engine.SMALL

RECT = np.array([(10.0, -30.0, 50.0), (70.0, -30.0, 50.0), (70.0, 30.0, 50.0), (10.0, 30.0, 50.0)])
BOUNDS = np.array([[0.0, 80.0], [-40.0, 40.0], [5.0, 45.0]])
EXACT_FRACTION = (60.0 * 60.0) / (80.0 * 80.0)  # the rectangle's share of the grid box, every height


@pytest.mark.parametrize("name, pose", [("am15", [1.0, 0.5, 3.0]),
                                        ("cogiro", [1.0, 0.5, 2.5, 3.0, -2.0, 5.0])])
def test_stiffness_against_finite_differences(name, pose):
    import scipy.linalg as sl

    robot = cj.load_robot(name).robot
    inv = inverse_geometry(robot, jnp.asarray(pose))
    d = direct_geometry(robot, inv.lengths, robot.E, inv)
    assert int(d.status) == Status.CONVERGED
    S = stiffness(robot, d, inv.lengths)
    K_fd = fd_stiffness(robot, jax.tree_util.tree_map(np.asarray, d), np.asarray(inv.lengths))
    K = np.asarray(S.matrix)
    assert np.max(np.abs(K - K_fd)) <= 1e-6 * np.max(np.abs(K_fd))
    assert float(S.asymmetry) < 1e-5
    R = np.asarray(d.rotation) if robot.rigid_body else np.eye(3)
    w2 = sl.eigh(0.5 * (K_fd + K_fd.T), np.asarray(robot.mass_matrix(jnp.asarray(R))), eigvals_only=True)[0]
    assert float(S.frequency_hz) == pytest.approx(np.sqrt(w2) / (2 * np.pi), rel=1e-6)
    assert np.all(np.asarray(S.eigenvalues) > 0)  # a stable equilibrium


@pytest.fixture(scope="module")
def rect_robot(make_robot):
    return make_robot(RECT, tension_min=0.0, tension_max=1e7)


def _rect_map(robot, n, spec):
    pts = maps.box_grid(BOUNDS, (n, n, 3))
    return pts, ws.workspace_chunk(robot, pts, spec, chunk=CHUNK)


def test_static_workspace_closed_form_and_convergence(rect_robot):
    spec = ws.WorkspaceSpec(kind="static", sag=False)
    errors = []
    for n in (5, 9, 17):
        pts, res = _rect_map(rect_robot, n, spec)
        x, y = pts[:, 0], pts[:, 1]
        inside = (x > 10 + 1e-9) & (x < 70 - 1e-9) & (y > -30 + 1e-9) & (y < 30 - 1e-9)
        outside = (x < 10 - 1e-9) | (x > 70 + 1e-9) | (y < -30 - 1e-9) | (y > 30 + 1e-9)
        mask = res["workspace"]
        assert mask[inside].all() and not mask[outside].any()
        assert np.all(res["margin"][inside] > 0) and np.all(res["margin"][outside] < 0)
        s = ws.summarise_workspace(res, BOUNDS, spec)
        errors.append(abs(s["workspace"]["fraction"] - EXACT_FRACTION))
    assert errors[2] < errors[1] < errors[0]
    assert errors[2] < 0.12


@pytest.mark.parametrize("share, feasible", [(0.9, True), (1.1, False)])
def test_upward_force_against_the_weight(rect_robot, share, feasible):
    weight = float(rect_robot.mass * rect_robot.g)
    spec = ws.WorkspaceSpec(kind="wrench-feasible", sag=False,
                            wrenches=np.array([[0.0, 0.0, share * weight], [0.0, 0.0, -share * weight]]))
    pts, res = _rect_map(rect_robot, 5, spec)
    x, y = pts[:, 0], pts[:, 1]
    inside = (x > 10) & (x < 70) & (y > -30) & (y < 30)
    assert res["workspace"][inside].all() == feasible
    assert not res["workspace"][~inside].any()
    assert res["static_straight"][inside].all()  # the weight alone stays feasible


@pytest.fixture(scope="module")
def am15_grid(am15):
    return maps.box_grid(maps.frame_bounds(am15, 0.5), (4, 4, 3))


@pytest.fixture(scope="module")
def am15_static(am15, am15_grid):
    return ws.workspace_chunk(am15, am15_grid, ws.WorkspaceSpec(kind="static"), chunk=CHUNK)


def test_sagging_verdict_contains_the_compensated_equilibria(am15_static):
    res = am15_static
    own = (res["comp_status"] == Status.CONVERGED) & (res["dgm_status"] == Status.CONVERGED)
    assert own.any()
    assert res["static_sag"][own].all()
    k = res["stiffness_eigenvalues_sag"][res["static_sag"]]
    assert np.all(k > 0) and np.all(res["frequency_hz_sag"][res["static_sag"]] > 0)
    assert set(np.flatnonzero(res["workspace"])) == set(np.flatnonzero(res["static_sag"]))


def test_robust_workspace_holds_inside_the_box(am15, am15_grid, am15_static):
    box = unc.modulus_box(am15, 0.3)
    res = ws.workspace_chunk(am15, am15_grid, ws.WorkspaceSpec(kind="robust", box=box), chunk=CHUNK)
    rob = np.flatnonzero(res["robust"])
    assert len(rob) and res["static_sag"][rob].all()
    assert np.all(res["margin"][rob] >= 0)
    rng = np.random.default_rng(3)
    lo, hi = np.asarray(box.lo["E"]), np.asarray(box.hi["E"])
    idx = np.repeat(rob, 8)
    E = lo + rng.random((len(idx), am15.n_cables)) * (hi - lo)
    inv = cj.batch.inverse_batch(am15, am15_grid[idx], cap=CHUNK)
    out = direct_batch(am15, np.asarray(inv.lengths), E, inv, cap=CHUNK)
    assert np.all(np.asarray(out.status) == Status.CONVERGED)


def test_tolerance_workspace_grows_with_the_tolerance(am15, am15_grid, am15_static):
    box = unc.modulus_box(am15, 0.3)
    inside = np.flatnonzero(am15_static["static_sag"])
    pts = am15_grid[np.concatenate([inside[:4], np.flatnonzero(~am15_static["static_sag"])[:2]])]
    small = ws.workspace_chunk(am15, pts, ws.WorkspaceSpec(kind="tolerance", box=box, tolerance_mm=1.0),
                               chunk=CHUNK)
    dp = small["dp_max_mm"]
    big_tol = float(np.nanmax(dp)) + 1.0
    assert np.isfinite(dp[:4]).all() and not np.isfinite(dp[4:]).any()
    assert np.array_equal(small["tolerance"], np.isfinite(dp) & (dp <= 1.0))
    big = ws.workspace_chunk(am15, pts, ws.WorkspaceSpec(kind="tolerance", box=box, tolerance_mm=big_tol),
                             chunk=CHUNK)
    assert np.array_equal(big["tolerance"], np.isfinite(dp))
    assert big["tolerance"].sum() >= small["tolerance"].sum()


def test_spec_refuses_bad_input(am15):
    with pytest.raises(ValueError, match="kind"):
        ws.WorkspaceSpec(kind="bogus")
    with pytest.raises(ValueError, match="external wrenches"):
        ws.WorkspaceSpec(kind="wrench-feasible")
    with pytest.raises(ValueError, match="modulus box"):
        ws.WorkspaceSpec(kind="robust")
    with pytest.raises(ValueError, match="tolerance"):
        ws.WorkspaceSpec(kind="tolerance", box=unc.modulus_box(am15, 0.3))
    with pytest.raises(ValueError, match="point mass"):
        ws.WorkspaceSpec(kind="tolerance", box=unc.modulus_box(am15, 0.3), tolerance_deg=1.0).check(am15)


def test_cli_workspace_writes_outputs(tmp_path, capsys):
    out = tmp_path / "ws"
    code = main(["workspace", "--robot", "am15", "--kind", "wrench-feasible", "--wrench-box", "30,30,30",
                 "--grid", "4,4,3", "--chunk", str(CHUNK), "--no-progress", "--out", str(out)])
    assert code == 0, capsys.readouterr()
    summary = json.loads((out / "summary.json").read_text())
    data = np.load(out / "map.npz")
    assert summary["workspace"]["n"] == int(data["workspace"].sum()) > 0
    assert summary["straight"]["n"] == int(data["wrench-feasible_straight"].sum())
    assert summary["workspace"]["volume"] == pytest.approx(
        data["workspace"].mean() * ws.grid_volume(data["bounds"]))
    assert {"margins_wrench_feasible.png", "hull_wrench_feasible.png"} <= set(summary["figures"])
    assert all((out / f).is_file() for f in summary["figures"])
    assert main(["workspace", "--robot", "am15", "--kind", "wrench-feasible", "--grid", "4,4,3",
                 "--out", str(tmp_path / "x")]) == 2


def test_cli_kinds_are_the_models():
    from cdpr_jax.cli import workspace as cli_ws

    assert cli_ws.KINDS == ws.KINDS
