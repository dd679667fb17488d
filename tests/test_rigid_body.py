"""A rigid-body platform (issue 19, first part): the robot file's `[platform]` keys `attachments_m`, `cog_m`,
`inertia_kgm2` and their one-line errors, and the inverse geometric model of a rigid body (the 6 x m
structure matrix, the minimum-norm tensions in the window, `L_T`).

The references are independent of the package's statics: the unit pulls are recomputed here from the
exits and the attachment points `p + R B_i` (scipy's rotation), force and moment balance are summed
directly, the tensions are checked against the QP's optimality conditions (and against the minimum-norm
solution where it lies inside the window), and a rigid body with every
`B_i = 0` and `c = 0` must be the point mass of the same robot (universal-joint pulleys, elastic dead
lengths: am15)."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import cdpr_jax as cj
from cdpr_jax import RobotFileError
from cdpr_jax.batch import inverse_batch
from cdpr_jax.core.status import Status
from cdpr_jax.model.robot_file import load_robot_dict


def _box8() -> dict:
    """An 8-cable suspended robot in the style of the presets (CoGiRo-like layout: two exits near each top
    corner of a 15 x 11 x 6 m frame, crossed to the top and bottom corners of a 1 x 1 x 0.5 m platform)."""
    exits, attach = [], []
    for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
        exits += [[7.3 * sx, 5.5 * sy, 5.5], [7.5 * sx, 5.3 * sy, 5.5]]
        attach += [[0.5 * sx, 0.5 * sy, 0.25], [0.5 * sx, 0.5 * sy, -0.25]]
    return {
        "name": "box8-test",
        "platform": {"mass_kg": 50.0, "attachments_m": attach, "cog_m": [0.0, 0.0, -0.1],
                     "inertia_kgm2": [[5.0, 0.0, 0.1], [0.0, 5.0, 0.0], [0.1, 0.0, 8.0]]},
        "frame": {"min_m": [-7.5, -5.5, 0.0], "max_m": [7.5, 5.5, 6.0]},
        "geometry": {"exits_m": exits},
        "cable": {"E_pa": 100e9, "area_m2": 3e-6, "area_kind": "metallic", "breaking_load_n": 5000.0,
                  "tension_min_n": 10.0,
                  "tension_max_n": 2500.0},
    }


@pytest.fixture(scope="module")
def box8():
    return load_robot_dict(_box8(), origin="box8").robot


POSES = np.array([[0.0, 0.0, 2.0, 0.0, 0.0, 0.0], [0.3, -0.2, 2.0, 2.0, -3.0, 5.0],
                  [-1.84, 2.63, 2.98, -2.93, 0.47, 2.42]])  # the last: two cables at the lower bound


def test_rigid_body_file_loads_and_round_trips(box8, tmp_path):
    assert box8.rigid_body and box8.pose_size == 6 and box8.n_cables == 8
    attach = np.array(_box8()["platform"]["attachments_m"])
    np.testing.assert_array_equal(np.asarray(box8.attachments), attach)
    back = cj.load_robot(cj.write_robot(tmp_path / "box8.toml", box8)).robot
    for name in ("attachments", "cog", "inertia", "exits", "mass"):
        np.testing.assert_array_equal(np.asarray(getattr(back, name)), np.asarray(getattr(box8, name)))
    point = cj.load_robot("am15").robot
    assert not point.rigid_body and point.pose_size == 3 and point.attachments is None


@pytest.mark.parametrize("change, key, words", [
    (lambda d: d["platform"].update(attachments_m=d["platform"]["attachments_m"][:7]), "attachments_m",
     "8 (one per cable)"),
    (lambda d: d["platform"].update(inertia_kgm2=[[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 1.0]]),
     "inertia_kgm2", "positive definite"),
    (lambda d: d["platform"].update(inertia_kgm2=[[1.0, 0.2, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]),
     "inertia_kgm2", "symmetric"),
    (lambda d: d["platform"].update(inertia_kgm2=[[1.0, 0.0], [0.0, 1.0]]), "inertia_kgm2", "3 rows"),
    (lambda d: d["platform"].update(cog_m=[0.0, float("nan"), 0.0]), "cog_m", "finite"),
    (lambda d: d["platform"].pop("attachments_m"), "cog_m", "needs attachments_m"),
    (lambda d: d["platform"].update(anchors_m=[]), "anchors_m", "unknown key"),
])
def test_rigid_body_file_errors_name_the_key(change, key, words):
    d = copy.deepcopy(_box8())
    change(d)
    with pytest.raises(RobotFileError) as e:
        load_robot_dict(d, origin="box8")
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(f"platform.{key}") and words in msg, msg


def test_pose_size_is_checked(box8):
    with pytest.raises(ValueError, match="expected 6 numbers"):
        cj.inverse_geometry(box8, np.zeros(3))
    with pytest.raises(ValueError, match=r"points: expected shape \(n, 6\)"):
        inverse_batch(box8, np.zeros((2, 3)))
    with pytest.raises(ValueError, match="rigid-body platform"):
        cj.direct_geometry(box8, np.full(8, 5.0))


def _reference(robot, pose):
    """Unit pulls, attachment points, the structure matrix and the unconstrained minimum-norm tensions."""
    A, B = np.asarray(robot.exits), np.asarray(robot.attachments)
    R = Rotation.from_euler("xyz", pose[3:], degrees=True).as_matrix()
    p = pose[:3]
    b = p + B @ R.T
    chord = A - b
    L = np.linalg.norm(chord, axis=1)
    u = chord / L[:, None]
    W = np.vstack([u.T, np.cross(b - p, u).T])
    w = np.array([0.0, 0.0, -float(robot.mass) * float(robot.g)])
    f = -np.concatenate([w, np.cross(R @ np.asarray(robot.cog), w)])
    tau = np.linalg.lstsq(W, f, rcond=None)[0]  # the minimum-norm solution (exact where inside the window)
    return dict(b=b, R=R, L=L, u=u, w=w, W=W, f=f, tau=tau)


@pytest.mark.parametrize("k", range(len(POSES)))
def test_inverse_model_balances_forces_and_moments(box8, k):
    pose = POSES[k]
    ig = cj.inverse_geometry(box8, pose)
    ref = _reference(box8, pose)
    assert int(ig.status) == Status.CONVERGED and bool(ig.accessible)
    np.testing.assert_allclose(np.asarray(ig.attachment), ref["b"], atol=1e-14)
    np.testing.assert_allclose(np.asarray(ig.rotation), ref["R"], atol=1e-15)
    tau = np.asarray(ig.tension)
    # straight, massless cables to point pulleys without dead length: L_T is the chord
    np.testing.assert_allclose(np.asarray(ig.lengths), ref["L"], rtol=1e-14)
    force = (tau[:, None] * ref["u"]).sum(0) + ref["w"]
    moment = np.cross(ref["b"] - pose[:3], tau[:, None] * ref["u"]).sum(0) + np.cross(
        ref["R"] @ np.asarray(box8.cog), ref["w"])
    scale = float(box8.mass) * float(box8.g)
    assert np.abs(force).max() < 1e-10 * scale and np.abs(moment).max() < 1e-10 * scale
    assert np.all(tau >= 10.0 - 1e-9) and np.all(tau <= 2500.0 + 1e-9)
    lo, hi = np.asarray(box8.tension_min), np.asarray(box8.tension_max)
    if np.all((ref["tau"] > lo) & (ref["tau"] < hi)):  # inside the window: the minimum-norm solution
        np.testing.assert_allclose(tau, ref["tau"], rtol=1e-10)
    # the QP's optimality (KKT): tau_free = W_f^T lam, and W^T lam below the lower bound where tau sits on it
    free = (tau > lo + 1e-9) & (tau < hi - 1e-9)
    lam = np.linalg.lstsq(ref["W"][:, free].T, tau[free], rcond=None)[0]
    s = ref["W"].T @ lam
    np.testing.assert_allclose(s[free], tau[free], rtol=1e-9)
    assert np.all(s[tau <= lo + 1e-9] <= lo[tau <= lo + 1e-9] + 1e-6)
    assert np.all(s[tau >= hi - 1e-9] >= hi[tau >= hi - 1e-9] - 1e-6)


def test_inverse_batch_is_the_single_pose_model(box8):
    inv = inverse_batch(box8, POSES)
    for k, pose in enumerate(POSES):
        one = cj.inverse_geometry(box8, pose)
        np.testing.assert_allclose(inv.tension[k], np.asarray(one.tension), rtol=1e-12)
        np.testing.assert_allclose(inv.lengths[k], np.asarray(one.lengths), rtol=1e-14)


def test_infeasible_pose_is_flagged(box8):
    ig = cj.inverse_geometry(box8, np.array([3.0, 2.0, 1.5, 0.0, 0.0, 10.0]))  # off-centre, twisted
    assert not bool(ig.feasible) and int(ig.status) == Status.TENSION_WINDOW


def test_point_mass_limit(am15):
    """Every `B_i = 0`, `c = 0`: the rigid body's inverse model is the point mass's (universal-joint
    pulleys, elastic dead lengths), whatever the orientation; its moment rows vanish (W of rank 3)."""
    rigid = dataclasses.replace(am15, attachments=np.zeros((4, 3)), cog=np.zeros(3))
    for p in ([0.0, 0.0, 13.25], [1.0, -2.0, 8.0], [-5.0, 4.0, 3.0]):
        a = cj.inverse_geometry(am15, np.array(p))
        for angles in ([0.0, 0.0, 0.0], [10.0, -5.0, 30.0]):
            b = cj.inverse_geometry(rigid, np.array(p + angles))
            assert int(b.status) == int(a.status)
            if not bool(a.feasible):  # no tensions in the window: none to compare
                continue
            np.testing.assert_allclose(np.asarray(b.lengths), np.asarray(a.lengths), rtol=1e-13)
            np.testing.assert_allclose(np.asarray(b.tension), np.asarray(a.tension), rtol=1e-10)
            np.testing.assert_allclose(np.asarray(b.beta), np.asarray(a.beta), atol=1e-12)


def test_inverse_model_with_universal_pulleys_matches_the_numpy_reference(box8, am15):
    """Universal-joint pulleys (am15's), elastic dead segments from winches 4 m below the exits and heavy
    cables: the inverse model against the independent numpy model (`benchmarks/scipy_statics.py`, each
    cable's plane through its own attachment point, the 6-row structure matrix, an exact active-set QP)."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "scipy_statics", Path(__file__).resolve().parents[1] / "benchmarks" / "scipy_statics.py")
    ref = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ref)
    robot = dataclasses.replace(
        box8, pulley=am15.pulley, dead_length="elastic", linear_mass=np.full(8, 0.03),
        winch_exits=np.asarray(box8.exits) - np.array([0.0, 0.0, 4.0]))
    par = ref.params_from_robot(robot)
    for pose in POSES:
        ig = cj.inverse_geometry(robot, pose)
        rf = ref.inverse_geometry_np(par, pose)
        assert bool(ig.feasible) == bool(rf["feasible"]) and bool(ig.converged)
        np.testing.assert_allclose(np.asarray(ig.attachment), rf["b"], atol=1e-14)
        np.testing.assert_allclose(np.asarray(ig.beta), rf["beta"], atol=1e-10)
        np.testing.assert_allclose(np.asarray(ig.lengths), rf["L_T"], rtol=1e-12)
        np.testing.assert_allclose(np.asarray(ig.tension), rf["tensions"], rtol=1e-8)


def _universal(box8, am15):
    return dataclasses.replace(
        box8, pulley=am15.pulley, dead_length="elastic", linear_mass=np.full(8, 0.03),
        winch_exits=np.asarray(box8.exits) - np.array([0.0, 0.0, 4.0]))


def _numpy_reference():
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location(
        "scipy_statics", Path(__file__).resolve().parents[1] / "benchmarks" / "scipy_statics.py")
    ref = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ref)
    return ref


def _platform_forces(robot, d):
    """Each cable's force on the platform at its attachment point, from the solution's end forces: the
    useful catenary's horizontal force along the cable plane (towards the exit) and its vertical force at
    the platform end (acc. Eq. 15)."""
    A, b = np.asarray(robot.exits), np.asarray(d.attachment)
    e = np.zeros_like(A)
    e[:, :2] = (b - A)[:, :2] / np.linalg.norm((b - A)[:, :2], axis=1, keepdims=True)
    return -np.asarray(d.H_u)[:, None] * e - np.asarray(d.V_uP)[:, None] * np.array([0.0, 0.0, 1.0])


@pytest.mark.parametrize("k", range(2))  # (the third pose's cables at the lower bound: see the inverse tests)
def test_direct_model_matches_the_numpy_reference_and_balances(box8, am15, k):
    """The direct geometrico-catenary model of a rigid body (6 + 7 m unknowns) at the inverse model's
    lengths: position, orientation and tensions against scipy's `root` on the independent equations (to
    round-off), force and moment balance summed here from the end forces."""
    robot = _universal(box8, am15)
    ref = _numpy_reference()
    par = ref.params_from_robot(robot)
    pose = POSES[k]
    ig = cj.inverse_geometry(robot, pose)
    d = cj.direct_geometry(robot, ig.lengths, None, ig)
    rf = ref.direct_geometry_np(par, np.asarray(ig.lengths), par["E"], ref.inverse_geometry_np(par, pose))
    assert rf["success"] and int(d.status) == Status.CONVERGED
    np.testing.assert_allclose(np.asarray(d.p), rf["p"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(d.rotation), rf["R"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.asarray(d.tension), rf["tensions"], rtol=1e-10)
    f = _platform_forces(robot, d)
    w = np.array([0.0, 0.0, -float(robot.mass) * float(robot.g)])
    R = np.asarray(d.rotation)
    c = R @ np.asarray(robot.cog)
    force = f.sum(0) + w
    moment = np.cross(np.asarray(d.attachment) - np.asarray(d.p), f).sum(0) + np.cross(c, w)
    assert np.abs(force).max() < 1e-9 * abs(w[2]) and np.abs(moment).max() < 1e-9 * abs(w[2])
    # the orientation error is the angle of R_d^T R (scipy)
    want = (Rotation.from_euler("xyz", pose[3:], degrees=True).inv() * Rotation.from_matrix(R)).magnitude()
    from cdpr_jax.model.pose import angle_between, rotation_matrix

    assert float(angle_between(rotation_matrix(pose[3:]), R)) == pytest.approx(want, abs=1e-12)


def test_closed_form_jacobian_of_a_rigid_body_is_forward_modes(box8, am15):
    import jax

    from cdpr_jax.statics import equilibrium as st

    closed, forward = jax.jit(st.block_jacobian), jax.jit(st.block_jacobian_forward)
    for robot in (box8, _universal(box8, am15)):
        ig = cj.inverse_geometry(robot, POSES[1])
        d = cj.direct_geometry(robot, ig.lengths, None, ig)
        for y in (st.initial_unknowns(robot, ig), st.initial_unknowns(robot, d)):
            a, b = closed(robot, y, ig.lengths), forward(robot, y, ig.lengths)
            for x, z in zip(jax_leaves(a), jax_leaves(b), strict=True):
                np.testing.assert_allclose(x, z, rtol=1e-9, atol=1e-9 * max(np.abs(z).max(), 1.0))


def jax_leaves(tree):
    import jax

    return [np.asarray(x) for x in jax.tree_util.tree_leaves(tree)]


def test_direct_model_point_mass_limit(am15):
    """Every `B_i = 0`, `c = 0`: the rotation moves nothing (its Schur block is singular and takes no step)
    and the rigid body's direct model is the point mass's, to round-off."""
    rigid = dataclasses.replace(am15, attachments=np.zeros((4, 3)), cog=np.zeros(3))
    for p in ([0.0, 0.0, 13.25], [1.0, -2.0, 8.0]):
        ig = cj.inverse_geometry(am15, np.array(p))
        a = cj.direct_geometry(am15, ig.lengths, None, ig)
        ig6 = cj.inverse_geometry(rigid, np.array(p + [5.0, -3.0, 10.0]))
        b = cj.direct_geometry(rigid, ig6.lengths, None, ig6)
        assert int(a.status) == int(b.status) == Status.CONVERGED
        np.testing.assert_allclose(np.asarray(b.p), np.asarray(a.p), rtol=0, atol=1e-11)
        np.testing.assert_allclose(np.asarray(b.tension), np.asarray(a.tension), rtol=1e-9)


def test_direct_model_gradients_match_finite_differences(box8, am15):
    """d(p, R)/dE of the rigid body by the implicit function theorem (the block-arrow Jacobian) against
    central differences of the solves."""
    import jax
    import jax.numpy as jnp

    robot = _universal(box8, am15)
    ig = cj.inverse_geometry(robot, POSES[1])
    L = ig.lengths

    from cdpr_jax.core.solvers import ONE

    def out(E):  # Newton alone (it converges here): no Dogleg stage in the differentiated program
        d = cj.direct_geometry(robot, L, E, ig, solver=ONE.fast)
        return jnp.concatenate([d.p, d.rotation.reshape(-1)])

    E0 = np.asarray(robot.E) * np.linspace(0.8, 1.2, 8)
    J = np.asarray(jax.jit(jax.jacfwd(out))(jnp.asarray(E0)))
    f = out  # concrete: the single pose's compiled stages
    for i in (0, 5):
        h = 1e-4 * E0[i]
        e = np.zeros(8)
        e[i] = h
        fd = (np.asarray(f(E0 + e)) - np.asarray(f(E0 - e))) / (2 * h)
        np.testing.assert_allclose(J[:, i], fd, rtol=1e-5, atol=1e-7 * np.abs(fd).max())
        assert np.abs(fd).max() > 0


@pytest.mark.parametrize("dead", ["elastic", "rigid"])
def test_cli_statics_of_a_rigid_body_matches_the_numpy_reference(box8, am15, dead, tmp_path, capsys):
    """`cdpr-jax statics --robot R.toml --at x,y,z,roll,pitch,yaw --dead-length D --json`: `dp_n_mm` and
    `dtheta_n_deg` against the independent numpy model (relative 1e-6), both dead-length readings; the
    wrong number of pose values is a one-line error."""
    import json

    from cdpr_jax.cli import main
    from cdpr_jax.model.pose import angle_between, rotation_matrix

    robot = _universal(box8, am15)
    path = cj.write_robot(tmp_path / "box8u.toml", robot)
    pose = POSES[1]
    assert main(["statics", "--robot", str(path), "--at", ",".join(map(str, pose)), "--dead-length", dead,
                 "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    ref = _numpy_reference()
    par = ref.params_from_robot(robot, dead_length=dead)
    ig = ref.inverse_geometry_np(par, pose)
    rf = ref.direct_geometry_np(par, ig["L_T"], par["E"], ig)
    assert rf["success"]
    dp = 1e3 * np.linalg.norm(rf["p"] - pose[:3])
    dth = np.degrees(float(angle_between(rotation_matrix(pose[3:]), rf["R"])))
    assert rep["dp_n_mm"]["norm"] == pytest.approx(dp, rel=1e-6)
    assert rep["dtheta_n_deg"] == pytest.approx(dth, rel=1e-6)
    assert main(["statics", "--robot", str(path), "--at", "0,0,2"]) == 2
    err = capsys.readouterr().err
    assert "--at: expected 6 numbers x,y,z,roll,pitch,yaw" in err


def test_cli_worst_case_of_a_rigid_body_matches_the_numpy_reference(box8, am15, tmp_path, capsys):
    """`cdpr-jax worst-case --robot R.toml --at x,y,z,roll,pitch,yaw --json` with the default box
    `E_nom x [0.7, 1.3]`: `dp_max_mm`, `dtheta_max_deg` and `delta_p_mm` against the independent numpy
    model at the box's 256 vertices (the worst cases lie at vertices here: the search's own certificate
    agrees), to a relative 1e-6; `dp_n_mm` and `dtheta_n_deg` at the nominal moduli."""
    import itertools
    import json

    from cdpr_jax.cli import main
    from cdpr_jax.model.pose import angle_between, rotation_matrix

    robot = _universal(box8, am15)
    path = cj.write_robot(tmp_path / "box8u.toml", robot)
    pose = POSES[1]
    assert main(["worst-case", "--robot", str(path), "--at", ",".join(map(str, pose)), "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    ref = _numpy_reference()
    par = ref.params_from_robot(robot)
    ig = ref.inverse_geometry_np(par, pose)
    R_d = rotation_matrix(pose[3:])

    def solve(E):
        rf = ref.direct_geometry_np(par, ig["L_T"], E, ig)
        assert rf["success"]
        return rf["p"], float(angle_between(R_d, rf["R"]))

    E0 = par["E"]
    p_n, th_n = solve(E0)
    V = [solve(E0 * np.array(s)) for s in itertools.product((0.7, 1.3), repeat=8)]
    dp = np.array([np.linalg.norm(p - pose[:3]) for p, _ in V])
    th = np.array([t for _, t in V])
    assert rep["dp_n_mm"] == pytest.approx(1e3 * np.linalg.norm(p_n - pose[:3]), rel=1e-6)
    assert rep["dtheta_n_deg"] == pytest.approx(np.degrees(th_n), rel=1e-6)
    assert rep["dp_max_mm"] == pytest.approx(1e3 * dp.max(), rel=1e-6)
    assert rep["dtheta_max_deg"] == pytest.approx(np.degrees(th.max()), rel=1e-6)
    assert rep["delta_p_mm"] == pytest.approx(1e3 * np.linalg.norm(V[int(np.argmax(dp))][0] - p_n), rel=1e-6)
    assert rep["status"] in ("converged", "outside_frame") and not rep["search_problems_orientation"]
    # the worst-case map at this pose's orientation (a constant-orientation map of two poses) is the same
    # search: its fields at the pose are the command's
    from cdpr_jax.accuracy.maps import worst_case_map
    from cdpr_jax.uncertainty.box import modulus_box

    pts = np.stack([pose, np.concatenate([[0.0, 0.0, 2.0], pose[3:]])])
    res = worst_case_map(robot, modulus_box(robot, rel=0.3), pts, progress=False)
    assert res["dp_max_mm"][0] == pytest.approx(rep["dp_max_mm"], rel=1e-6)
    assert res["dtheta_max_deg"][0] == pytest.approx(rep["dtheta_max_deg"], rel=1e-6)
    assert res["dtheta_n_deg"][0] == pytest.approx(rep["dtheta_n_deg"], rel=1e-6)
    assert res["delta_p_mm"][0] == pytest.approx(rep["delta_p_mm"], rel=1e-6)
    assert np.all(np.isfinite(res["dtheta_max_deg"])) and res["p_ini"].shape == (2, 6)


def test_orientation_workspace_matches_the_numpy_reference(box8, tmp_path, capsys):
    """`cdpr-jax map --orientation-box 10,10,10 --orientation-n 3`: at each position the fraction of the
    27 sampled orientations whose poses are accessible, against the independent numpy inverse model's
    feasibility (its exact QP) pose by pose; the total-orientation positions are those with all 27."""
    import itertools
    import json

    from cdpr_jax.cli import main

    path = cj.write_robot(tmp_path / "box8.toml", box8)
    out = tmp_path / "ows"
    assert main(["map", "--robot", str(path), "--grid", "3,2", "--plane", "2.5", "--bounds",
                 "-4,4,-3,3,0,6", "--orientation-box", "10,10,10", "--orientation-n", "3", "--out", str(out),
                 "--no-progress", "--no-figures"]) == 0
    capsys.readouterr()
    res = np.load(out / "map.npz")
    ref = _numpy_reference()
    par = ref.params_from_robot(box8)
    rpy = np.array(list(itertools.product((-10.0, 0.0, 10.0), repeat=3)))
    np.testing.assert_array_equal(res["rpy_deg"], rpy)
    want = np.array([[ref.inverse_geometry_np(par, np.concatenate([p, a]))["feasible"] for a in rpy]
                     for p in res["p_ini"]])
    np.testing.assert_array_equal(res["orientation_accessible"], want)
    np.testing.assert_allclose(res["orientation_fraction"], want.mean(axis=1))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["positions_total_orientation"] == int(want.all(axis=1).sum())
    assert 0 < summary["mean_fraction"] < 1  # the grid spans both verdicts


def test_show_draws_the_robot(box8, am15, tmp_path, capsys):
    """`cdpr-jax show`: a figure with the frame's 12 edges, one curve per cable (the direct model's
    catenaries), the sheaves of universal-joint pulleys and the platform's hull; a bad suffix is refused."""
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    from cdpr_jax.cli import main
    from cdpr_jax.plotting import robot as drawing

    robot = _universal(box8, am15)
    path = cj.write_robot(tmp_path / "box8u.toml", robot)
    seen = {}
    save = drawing.save

    def keep(fig, out, stem, options=None):  # count the curves before the figure is closed
        seen["lines"] = [line for line in fig.axes[0].get_children() if isinstance(line, Line2D)]
        return save(fig, out, stem, options)

    drawing.save = keep
    try:
        out = tmp_path / "show" / "box8u.png"
        assert main(["show", "--robot", str(path), "--at", ",".join(map(str, POSES[1])), "--sag-scale", "50",
                     "--out", str(out)]) == 0
    finally:
        drawing.save = save
    assert out.stat().st_size > 10_000 and "direct converged" in capsys.readouterr().out
    n_edges = len(drawing._hull_edges(np.asarray(robot.attachments)))
    assert n_edges == 12  # the box platform: its 12 edges, no facet diagonals
    assert len(seen["lines"]) == 12 + 8 + 8 + n_edges  # frame, sheaves, cables, platform
    plt.close("all")
    assert main(["show", "--robot", str(path), "--at", "0,0,2,0,0,0", "--out", str(tmp_path / "x.jpg")]) == 2


def _reduced_rigid(x, D, B, wl, flex, l0, w, c, F):
    """Straight elastic cables from `D_i` to `p + R B_i`: force and moment balance (each segment's half
    weight at `b_i`, gravity at `p + R c`), compatibility; `x = (p, rotation vector, T / F)`."""
    p, R, T = x[:3], Rotation.from_rotvec(x[3:6]).as_matrix(), x[6:] * F
    b = p + B @ R.T
    d = D - b
    l = np.linalg.norm(d, axis=1)
    f = T[:, None] * d / l[:, None] - 0.5 * wl[:, None] * np.array([0.0, 0.0, 1.0])
    force, moment = f.sum(0) + w, np.cross(b - p, f).sum(0) + np.cross(R @ c, w)
    return np.concatenate([force / F, moment / F, (l - l0 - flex * T) / flex / F])


def test_rigid_elastic_prediction_matches_scipy_and_saves_newton_steps(box8, am15):
    """`rigid_elastic_prediction`: straight elastic cables from the sheave exits to `p + R B_i`, force and
    moment balance and each cable's compatibility, against scipy's `fsolve` on the same equations written
    here (6 sweeps to 1e-9); `elastic_start` from it needs fewer Newton steps than `rigid_start` to the same
    equilibrium (universal-joint pulleys, elastic dead lengths, moduli off by up to 25 %)."""
    from scipy.optimize import fsolve

    from cdpr_jax.core.solvers import Newton
    from cdpr_jax.statics import equilibrium as st

    robot = _universal(box8, am15)
    E = np.asarray(robot.E) * np.linspace(0.75, 1.25, 8)
    soft = robot.with_modulus(E)
    F = float(robot.mass) * float(robot.g)
    for pose in POSES[:2]:
        g = cj.inverse_geometry(robot, pose)
        D, B = np.asarray(g.exit), np.asarray(robot.attachments)
        wl = 0.03 * float(robot.g) * np.asarray(g.useful_length)
        flex = np.asarray(g.lengths) / (E * np.asarray(robot.area))
        l0 = np.linalg.norm(D - np.asarray(g.attachment), axis=1)
        w = np.array([0.0, 0.0, -F])
        c = np.asarray(robot.cog)

        args = (D, B, wl, flex, l0, w, c, F)
        x0 = np.concatenate([pose[:3], Rotation.from_matrix(np.asarray(g.rotation)).as_rotvec(),
                             np.asarray(g.tension) / F])
        x = fsolve(_reduced_rigid, x0, args=args, xtol=1e-14)
        assert np.abs(_reduced_rigid(x, *args)).max() < 1e-10
        p, R, T = st.rigid_elastic_prediction(soft, g, sweeps=6)
        np.testing.assert_allclose(np.asarray(p), x[:3], rtol=0, atol=1e-9)
        np.testing.assert_allclose(np.asarray(R), Rotation.from_rotvec(x[3:6]).as_matrix(), atol=1e-9)
        np.testing.assert_allclose(np.asarray(T), x[6:] * F, rtol=1e-8)
        newton = Newton(max_steps=32)
        from_elastic = cj.direct_geometry(robot, g.lengths, E, st.elastic_start(soft, g), solver=newton)
        from_rigid = cj.direct_geometry(robot, g.lengths, E, st.rigid_start(soft, g), solver=newton)
        assert int(from_elastic.status) == int(from_rigid.status) == Status.CONVERGED
        assert int(from_elastic.iterations) < int(from_rigid.iterations)
        np.testing.assert_allclose(np.asarray(from_elastic.p), np.asarray(from_rigid.p), rtol=0, atol=1e-10)


def test_fixed_order_newton_step_of_a_rigid_body_is_lapacks(box8, am15):
    """The fixed-order elimination with the 6 x 6 Schur complement in closed form (`block_arrow.factor`,
    `inverse_6x6`) gives the partial-pivoting Newton step (`block_arrow.solve_dense`, LAPACK's algorithm)
    on rigid-body Jacobians (starts and roots, both pulley kinds), and flags the point-mass limit, where a
    rotation moves nothing (the pivoting solver takes it)."""
    import jax

    from cdpr_jax.core import block_arrow
    from cdpr_jax.statics import equilibrium as st

    # one Jacobian and residual for both solves: near a root the residual is round-off, which two programs
    # compiled apart (each fusing `block_jacobian` with its own solve) need not round alike
    jac = jax.jit(st.block_jacobian)

    def fixed_order(J, r_b, r, pivots):
        return block_arrow.solve_factored(block_arrow.factor(J, pivots), r_b, r)

    fixed = jax.jit(fixed_order, static_argnums=3)
    pivoting = jax.jit(block_arrow.solve_dense)
    for robot in (box8, _universal(box8, am15)):
        assert st.newton_pivots(robot) is not None
        for pose in POSES[:2]:
            ig = cj.inverse_geometry(robot, pose)
            starts = (st.elastic_start(robot, ig), ig)
            for y in (st.initial_unknowns(robot, s) for s in starts):
                r_b, r, J = jac(robot, y, ig.lengths)
                a = np.concatenate([np.ravel(x) for x in fixed(J, r_b, r, st.newton_pivots(robot))])
                b = np.concatenate([np.ravel(x) for x in pivoting(J, r_b, r)])
                np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-12 * max(np.abs(b).max(), 1e-300))
    point = dataclasses.replace(box8, attachments=np.zeros((8, 3)), cog=np.zeros(3))
    ig = cj.inverse_geometry(point, POSES[0])
    _, _, J = st.block_jacobian(point, st.initial_unknowns(point, ig), ig.lengths)
    assert not bool(block_arrow.factor(J, st.newton_pivots(point)).ok)


def test_cli_calibrates_a_rigid_body_from_measured_poses(box8, tmp_path, capsys):
    """`cdpr-jax calibrate --data F.csv` with columns `L1..L8,x,y,z,roll,pitch,yaw`: the moduli, the centre
    of mass and the 24 attachment coordinates (35 parameters) of a robot whose truth differs from the file,
    recovered from 12 poses that the independent numpy model (`benchmarks/scipy_statics.py`) puts the
    true robot at; `--suggest` plans poses with orientations (6 columns in its CSV)."""
    import json

    from cdpr_jax.batch import inverse_batch
    from cdpr_jax.cli import main
    from cdpr_jax.cli.calibrate import read_measurements, write_measurements

    rng = np.random.default_rng(1)
    truth = dataclasses.replace(
        box8.with_modulus(np.asarray(box8.E) * rng.uniform(0.85, 1.15, 8)),
        cog=np.asarray(box8.cog) + np.array([0.02, -0.015, 0.03]),
        attachments=np.asarray(box8.attachments) + rng.normal(0.0, 5e-4, (8, 3)))
    poses = np.column_stack([rng.uniform(-3, 3, 16), rng.uniform(-2, 2, 16), rng.uniform(1.5, 3.5, 16),
                             rng.uniform(-8, 8, (16, 3))])
    inv = inverse_batch(box8, poses)
    ref = _numpy_reference()
    par, par0 = ref.params_from_robot(truth), ref.params_from_robot(box8)
    L, meas = [], []
    for pose, lengths, ok in zip(poses, np.asarray(inv.lengths), np.asarray(inv.accessible), strict=True):
        if not ok or len(L) == 12:
            continue
        rf = ref.direct_geometry_np(par, lengths, par["E"], ref.inverse_geometry_np(par0, pose))
        if rf["success"]:
            L.append(lengths)
            meas.append(np.concatenate([rf["p"], rf["rpy"]]))
    assert len(L) == 12
    data = write_measurements(tmp_path / "poses.csv", np.array(L), np.array(meas))
    assert read_measurements(data, 8, rigid_body=True)[1].shape == (12, 6)
    robot = cj.write_robot(tmp_path / "box8.toml", box8)
    assert main(["calibrate", "--robot", str(robot), "--data", str(data), "--params", "E,cog,attachments",
                 "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    assert rep["status"] == "converged" and not rep["unidentifiable"]
    np.testing.assert_allclose(rep["E_pa"], np.asarray(truth.E), rtol=1e-6)
    np.testing.assert_allclose(rep["cog_m"], np.asarray(truth.cog), atol=1e-7)
    np.testing.assert_allclose(rep["attachments_m"], np.asarray(truth.attachments), atol=1e-8)
    plan = tmp_path / "plan.csv"
    assert main(["calibrate", "--robot", str(robot), "--suggest", "6", "--candidates", "3,3,2", "--params",
                 "E,cog", "--plan-csv", str(plan), "--json"]) == 0
    capsys.readouterr()
    L_plan, P_plan = read_measurements(plan, 8, rigid_body=True)
    assert L_plan.shape == (6, 8) and P_plan.shape == (6, 6)


def test_robust_compensation_of_a_rigid_body_lowers_its_combined_worst_case(box8, am15):
    """`robust_compensate_batch` at a pose `(x, y, z, roll, pitch, yaw)`: the lengths that minimise the
    worst case over the 256 vertices of `sqrt(|p - p_d|^2 + rho^2 theta^2)` (`robust.pose_vector`, `rho`
    the farthest attachment point). Its value is that combination's maximum over the direct model solved
    at every vertex (`direct_batch`, angles by `angle_between`: another code path) at its lengths, and it
    is below the nominal compensation's."""
    import jax

    from cdpr_jax.batch import compensate_batch, direct_batch, inverse_batch, robust_compensate_batch
    from cdpr_jax.model.pose import angle_between, orientation_scale, rotation_matrix
    from cdpr_jax.uncertainty.box import modulus_box, vertices

    robot = _universal(box8, am15)
    box = modulus_box(robot, rel=0.3)
    pose = POSES[1]
    c = compensate_batch(robot, pose[None])
    r = robust_compensate_batch(robot, box, pose[None], c.lengths)
    assert int(r.status[0]) in (Status.CONVERGED, Status.TENSION_WINDOW)
    rho = float(orientation_scale(robot.attachments))
    E_v = np.asarray(jax.vmap(box.from_unit)(np.asarray(vertices(8)))["E"])  # (256, 8)
    one = inverse_batch(robot, pose[None])
    inv = jax.tree_util.tree_map(lambda x: np.repeat(np.asarray(x), 256, axis=0), one)
    R_d = np.asarray(rotation_matrix(pose[3:]))

    def combined(lengths):  # the direct model at every vertex (the maps' program), combined here
        d = direct_batch(robot, np.repeat(lengths[None], 256, axis=0), E_v, inv)
        assert not np.any(np.asarray(d.status) == Status.NOT_CONVERGED)
        dp = np.linalg.norm(np.asarray(d.p) - pose[:3], axis=1)
        dth = np.asarray(jax.vmap(angle_between, in_axes=(None, 0))(R_d, np.asarray(d.rotation)))
        return float(np.max(np.hypot(dp, rho * dth)))

    assert float(r.value[0]) == pytest.approx(combined(r.lengths[0]), rel=1e-9)
    assert float(r.value_nominal[0]) == pytest.approx(combined(c.lengths[0]), rel=1e-9)
    assert float(r.value[0]) < float(r.value_nominal[0])
