"""The workspace kinds (`accuracy.workspace`) on rigid-body platforms, against independent references.

- cogiro (8 cables, suspended), `wrench-feasible` for a box of forces and moments, sag on: both verdicts
  against one scipy `linprog` per pose and model over every vertex of the box, the structure matrices
  rebuilt in numpy from the raw model outputs (straight: the inverse model's attachment -> exit unit
  vectors; sagging: the catenary pulls `-H_u e_rho - V_uP e_z` of `batch.direct_batch` at the map's
  compensated lengths, which must hold the platform at the pose, the tension window at the platform
  shifted by the cable's weight `T_D - T_P`, itself checked against `mu g dz / (1 + T / EA)`); the sign
  of an external wrench (ON the platform) by a physical identity: a load `Delta m g` hung at a point of
  the platform is a heavier platform with its centre of mass moved.
- ipanema1 (fully constrained): `wrench-closure` against `linprog` (some `tau >= 1` with `W tau = 0`, rank
  6), and the full model's stiffness eigenvalues, least-stiff direction and lowest frequency against
  central differences (`stiffness_fd`).
- `interference` on cogiro: the margins equal a direct call of `statics.interference.interference` on the
  same geometries; sag changes the cable-cable margin.
- `workspace_map` killed before its last chunk was written, resumed, equals the uninterrupted map bit
  for bit.
- `cdpr-jax workspace` on cogiro: the outputs, and the volume is the fraction times the frame's volume.
- The tolerance kind's verdict and margin (one unit) from a stand-in worst-case search.

Every call uses `engine.SMALL` rows and the same 64-vertex wrench list (one program per model), so that
the file compiles the inverse, compensation, direct and terms programs once.
"""

from __future__ import annotations

import json

import equinox as eqx
import jax
import numpy as np
import pytest
import scipy.linalg as sl
import scipy.sparse as sp
from scipy.optimize import linprog
from stiffness_fd import fd_stiffness

import cdpr_jax as cj
from cdpr_jax import engine
from cdpr_jax.accuracy import workspace as ws
from cdpr_jax.batch import direct_batch
from cdpr_jax.cli import main
from cdpr_jax.engine import take_rows
from cdpr_jax.statics import wrench as wr
from cdpr_jax.statics.interference import InterferenceSettings, interference

CHUNK = engine.SMALL
HALF = np.array([40.0, 40.0, 40.0, 10.0, 10.0, 10.0])  # N, N m
BOX = wr.wrench_box_vertices(HALF)  # (64, 6): every spec below takes this list (one terms program)
WF = ws.WorkspaceSpec(kind="wrench-feasible", wrenches=BOX)
EZ = np.array([0.0, 0.0, 1.0])


# -------------------------------------------------------------------------------- numpy references


def _weight_wrench(robot, R):
    """The weight's wrench about the platform origin (n = 6), gravity along -z at the centre of mass R c."""
    w = -float(robot.mass) * float(robot.g) * EZ
    return np.concatenate([w, np.cross(R @ np.asarray(robot.centre_of_mass), w)])


def _structure(u, b, p):
    """`[u_i; (b_i - p) x u_i]` (6, m) of unit pulls `u` (m, 3) at the attachments `b`."""
    return np.vstack([u.T, np.cross(b - p, u).T])


def straight_reference(robot, inv, i):
    """`(W, f, lo, hi)` of the straight cables of row `i` of an `InverseGeometry` (host arrays)."""
    b, p = np.asarray(inv.attachment[i]), np.asarray(inv.p[i])
    u = np.asarray(inv.exit[i]) - b
    u = u / np.linalg.norm(u, axis=1, keepdims=True)
    W = _structure(u, b, p)
    f = -_weight_wrench(robot, np.asarray(inv.rotation[i]))
    return W, f, np.asarray(robot.tension_min, float), np.asarray(robot.tension_max, float)


def sagging_reference(robot, d, i):
    """`(W, f, lo, hi)` of the sagging cables of row `i` of a `DirectGeometry`: the catenary's pull on the
    platform `-H_u e_rho - V_uP e_z` (e_rho horizontal, from the exit A_i to the attachment b_i), over its
    magnitude `T_P`; `T_D = T_P + dT` with `dT` held, both ends in the window."""
    b, p = np.asarray(d.attachment[i]), np.asarray(d.p[i])
    h = b - np.asarray(robot.exits)
    h[:, 2] = 0.0
    e_rho = h / np.linalg.norm(h, axis=1, keepdims=True)
    pull = -np.asarray(d.H_u[i])[:, None] * e_rho - np.asarray(d.V_uP[i])[:, None] * EZ
    T_P = np.linalg.norm(pull, axis=1)
    W = _structure(pull / T_P[:, None], b, p)
    f = -_weight_wrench(robot, np.asarray(d.rotation[i]))
    dT = np.asarray(d.tension[i]) - np.asarray(d.tension_platform[i])
    tmin, tmax = np.asarray(robot.tension_min, float), np.asarray(robot.tension_max, float)
    # T_P >= tmin, T_P + dT >= tmin, T_P <= tmax, T_P + dT <= tmax
    return W, f, np.maximum(tmin, tmin - dT), np.minimum(tmax, tmax - dT)


def lp_slack(W, f, lo, hi, wrenches):
    """`max t` such that for every external wrench `w_v` (ON the platform) some tensions `tau_v` hold it,
    `W tau_v + w_v - f = 0` (`f` minus the weight's wrench), with `lo + t <= tau_v <= hi - t`: one linprog,
    block-diagonal over the vertices; `>= 0` iff every vertex is feasible (`-inf`: no tensions at all)."""
    v, (n, m) = len(wrenches), W.shape
    N = v * m
    A_eq = sp.hstack([sp.kron(sp.eye(v), sp.csr_matrix(W)), sp.csr_matrix((v * n, 1))])
    b_eq = (f[None, :] - wrenches).ravel()
    one = sp.csr_matrix(np.ones((N, 1)))
    A_ub = sp.vstack([sp.hstack([sp.eye(N), one]), sp.hstack([-sp.eye(N), one])])
    b_ub = np.concatenate([np.tile(hi, v), -np.tile(lo, v)])
    c = np.zeros(N + 1)
    c[-1] = -1.0
    r = linprog(c, A_ub=A_ub.tocsr(), b_ub=b_ub, A_eq=A_eq.tocsr(), b_eq=b_eq, bounds=(None, None),
                method="highs")
    return -r.fun if r.status == 0 else -np.inf


def lp_closure(W):
    """`max t` with `W tau = 0`, `t <= tau <= 1`: `> 0` iff some `tau >= 1` (scaled) has `W tau = 0`."""
    n, m = W.shape
    A_eq = np.hstack([W, np.zeros((n, 1))])
    A_ub = np.hstack([-np.eye(m), np.ones((m, 1))])  # t - tau_i <= 0
    c = np.zeros(m + 1)
    c[-1] = -1.0
    r = linprog(c, A_ub=A_ub, b_ub=np.zeros(m), A_eq=A_eq, b_eq=np.zeros(n),
                bounds=[(None, 1.0)] * m + [(None, None)], method="highs")
    assert r.status == 0
    return -r.fun


def _inside(robot, p):
    return bool(np.all(p >= np.asarray(robot.frame_min)) and np.all(p <= np.asarray(robot.frame_max)))


def references(robot, res):
    """The raw models at the poses of the workspace map `res`: the inverse model, and the direct model
    (`batch.direct_batch`) at the map's compensated lengths `comp_lengths`, on the rows where they are
    numbers: `(inv, rows, d)`. The direct model puts the platform at the poses (else the compensated
    lengths would not be those of the pose)."""
    pts = res["p_ini"]
    inv = cj.batch.inverse_batch(robot, pts, cap=CHUNK)
    rows = np.flatnonzero(np.isfinite(res["comp_lengths"]).all(axis=1))
    d = direct_batch(robot, res["comp_lengths"][rows], None, take_rows(inv, rows), cap=CHUNK)
    conv = np.asarray(d.converged)
    assert conv.mean() > 0.9
    np.testing.assert_allclose(np.asarray(d.p)[conv], pts[rows[conv], :3], atol=1e-6)
    return inv, rows, d


# ------------------------------------------------------------------------------------ cogiro fixtures


def random_poses(seed, n, corner):
    """`n` poses uniform in `-corner..corner` (x, y m; roll, pitch, yaw deg), z in the pair `corner[2]`."""
    c = np.asarray(corner[:2] + corner[3:], dtype=float)
    u = np.random.default_rng(seed).uniform(-c, c, (n, 5))
    return np.c_[u[:, :2], np.random.default_rng(seed + 1).uniform(*corner[2], n), u[:, 2:]]


@pytest.fixture(scope="module")
def cogiro():
    return cj.load_robot("cogiro").robot


@pytest.fixture(scope="module")
def cogiro_poses():
    """300 poses over the frame (two chunks of `SMALL`), tilted up to 8 degrees: both verdicts occur."""
    assert CHUNK < 300 < 2 * CHUNK
    return random_poses(20, 300, [6.8, 5.0, (0.8, 4.8), 8.0, 8.0, 8.0])


@pytest.fixture(scope="module")
def map_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("cogiro_map")


@pytest.fixture(scope="module")
def cogiro_map(cogiro, cogiro_poses, map_dir):
    """The uninterrupted map, written to `map_dir` as it goes (two chunks)."""
    return ws.workspace_map(cogiro, cogiro_poses, WF, out_dir=map_dir, chunk=CHUNK, progress=False)


@pytest.fixture(scope="module")
def boundary(cogiro_map):
    """48 poses nearest the boundary of either verdict."""
    near = np.fmin(np.abs(cogiro_map["margin_straight"]), np.abs(cogiro_map["margin_sag"]))
    return np.sort(np.argsort(np.where(np.isfinite(near), near, np.inf))[:48])


@pytest.fixture(scope="module")
def boundary_refs(cogiro, cogiro_map, boundary):
    return references(cogiro, {k: v[boundary] for k, v in cogiro_map.items()})


# ------------------------------------------------------------------------------------------- tests


def test_wrench_feasible_verdicts_against_linprog(cogiro, cogiro_poses, cogiro_map, boundary, boundary_refs):
    res = {k: v[boundary] for k, v in cogiro_map.items()}
    pts = cogiro_poses[boundary]
    inv, rows, d = boundary_refs
    size = 1e-6 * float(np.sum(cogiro.tension_max))  # the "relative" 1e-6 of the margins' scale
    ref = {"straight": np.zeros(len(pts), bool), "sag": np.zeros(len(pts), bool)}
    for i in range(len(pts)):
        ok = bool(inv.converged[i]) and _inside(cogiro, pts[i, :3]) and bool(inv.pulley_ok[i])
        ref["straight"][i] = ok and lp_slack(*straight_reference(cogiro, inv, i), BOX) >= 0
    mu_g = np.asarray(cogiro.linear_mass) * float(cogiro.g)
    for j, i in enumerate(rows):
        if not bool(d.converged[j]):
            continue
        W, f, lo, hi = sagging_reference(cogiro, d, j)
        # the sagging pulls hold the platform with the tensions at P (the rebuilt matrix is the model's)
        np.testing.assert_allclose(W @ np.asarray(d.tension_platform[j]), f, atol=1e-6 * np.abs(f).max())
        # the cable's weight between its ends: dT / dz = mu g / (1 + T / EA) along an elastic catenary
        dz = np.asarray(cogiro.exits)[:, 2] - np.asarray(d.attachment[j])[:, 2]
        T_mean = 0.5 * np.asarray(d.tension[j] + d.tension_platform[j])
        np.testing.assert_allclose(np.asarray(d.tension[j] - d.tension_platform[j]),
                                   mu_g * dz / (1 + T_mean / np.asarray(cogiro.EA)), rtol=1e-4)
        ok = bool(d.pulley_ok[j]) and _inside(cogiro, pts[i, :3])
        ref["sag"][i] = ok and lp_slack(W, f, lo, hi, BOX) >= 0
    for model in ("straight", "sag"):
        got = res[f"wrench-feasible_{model}"]
        assert got.any() and not got.all(), model  # both verdicts among the poses
        margin = res[f"margin_{model}"]
        clear = ~(np.abs(margin) <= size)  # NaN (no solution) counts as clear
        bad = np.flatnonzero(clear & (got != ref[model]))
        assert len(bad) == 0, (model, bad, margin[bad])
        assert np.array_equal(res["workspace"], res["wrench-feasible_sag"])
    # no sagging solution: never in the sagging verdict
    assert not np.any(res["wrench-feasible_sag"] & ~np.isin(np.arange(len(pts)), rows))


def test_external_wrench_acts_on_the_platform(cogiro, cogiro_poses):
    """A load `dm g` hung at the platform point `q` (platform level) is the external wrench `(F; q x F)`,
    `F = -dm g e_z`, ON the platform; the same platform `dm` heavier, its centre of mass moved to
    `(m c + dm q) / (m + dm)`, has the same gravity capacity margin. The moment with the other sign does
    not."""
    pts = cogiro_poses[:40].copy()
    pts[:, 3:] = 0.0  # R = I: the load's moment arm is q in the base frame too
    m, dm = float(cogiro.mass), 60.0
    q = np.array([0.5, -0.3, 0.0])
    F = -dm * float(cogiro.g) * EZ
    load = np.concatenate([F, np.cross(q, F)])
    flipped = np.concatenate([F, -np.cross(q, F)])
    heavy = eqx.tree_at(lambda r: (r.mass, r.centre_of_mass), cogiro,
                        (np.asarray(m + dm), (m * np.asarray(cogiro.centre_of_mass) + dm * q) / (m + dm)))
    spec = lambda w: ws.WorkspaceSpec(kind="wrench-feasible", wrenches=np.tile(w, (len(BOX), 1)),  # noqa: E731
                                      sag=False)
    got = ws.workspace_chunk(cogiro, pts, spec(load), chunk=CHUNK)["wrench_margin_straight"]
    other = ws.workspace_chunk(cogiro, pts, spec(flipped), chunk=CHUNK)["wrench_margin_straight"]
    want = ws.workspace_chunk(heavy, pts, ws.WorkspaceSpec(kind="static", wrenches=BOX, sag=False),
                              chunk=CHUNK)["gravity_margin_straight"]
    ok = np.isfinite(want)
    assert ok.sum() > 20
    np.testing.assert_allclose(got[ok], want[ok], rtol=1e-9, atol=1e-9)
    assert np.max(np.abs(other[ok] - want[ok])) > 1.0  # N: the sign of the moment matters


@pytest.fixture(scope="module")
def ipanema1():
    return cj.load_robot("ipanema1").robot


@pytest.fixture(scope="module")
def ipanema_poses():
    pts = random_poses(7, 40, [1.8, 1.3, (0.2, 1.8), 8.0, 8.0, 8.0])
    pts[0] = [0.1, -0.1, 1.0, 3.0, -2.0, 4.0]  # the stiffness test's pose, well inside
    return pts


@pytest.fixture(scope="module")
def ipanema_closure(ipanema1, ipanema_poses):
    spec = ws.WorkspaceSpec(kind="wrench-closure", wrenches=BOX)
    return ws.workspace_chunk(ipanema1, ipanema_poses, spec, chunk=CHUNK)


@pytest.fixture(scope="module")
def ipanema_refs(ipanema1, ipanema_closure):
    return references(ipanema1, ipanema_closure)


def test_wrench_closure_against_linprog(ipanema1, ipanema_poses, ipanema_closure, ipanema_refs):
    res, pts = ipanema_closure, ipanema_poses
    inv, rows, d = ipanema_refs

    def closed(W):
        return np.linalg.matrix_rank(W, tol=1e-9 * np.abs(W).max()) == 6 and lp_closure(W)

    checked = {"straight": 0, "sag": 0}
    for i in range(len(pts)):
        base = bool(inv.converged[i]) and _inside(ipanema1, pts[i, :3]) and bool(inv.pulley_ok[i])
        t = closed(straight_reference(ipanema1, inv, i)[0]) if base else 0.0
        margin = res["closure_margin_straight"][i]
        if not (0 < t < 1e-6 or 1e-12 < margin < 1e-6):
            assert bool(res["wrench-closure_straight"][i]) == (t > 0), (i, t, margin)
            checked["straight"] += 1
    for j, i in enumerate(rows):
        if not bool(d.converged[j]):
            continue
        t = closed(sagging_reference(ipanema1, d, j)[0]) if bool(d.pulley_ok[j]) else 0.0
        margin = res["closure_margin_sag"][i]
        if not (0 < t < 1e-6 or 1e-12 < margin < 1e-6):
            assert bool(res["wrench-closure_sag"][i]) == (t > 0), (i, t, margin)
            checked["sag"] += 1
    assert not np.any(res["wrench-closure_sag"] & ~np.isin(np.arange(len(pts)), rows))
    s = res["wrench-closure_straight"]
    assert s.any() and not s.all() and res["wrench-closure_sag"].any()
    assert checked["straight"] >= 35 and checked["sag"] >= 3


def test_stiffness_against_central_differences(ipanema1, ipanema_closure, ipanema_refs):
    """ipanema1 at a closed pose: the sagging model's stiffness eigenvalues (rotations and moments measured
    with `rho`), least stiff direction and lowest natural frequency against those of the finite-difference
    stiffness at the same equilibrium and commanded lengths."""
    _, rows, d = ipanema_refs
    assert rows[0] == 0 and bool(d.converged[0])
    one = jax.tree_util.tree_map(lambda x: np.asarray(x)[0], d)
    lengths = ipanema_closure["comp_lengths"][0]
    K = fd_stiffness(ipanema1, one, lengths, h=1e-6)  # O(h^2): 4e-5 at h = 1e-5
    rho = ws.moment_length(ipanema1, ws.WorkspaceSpec(kind="wrench-closure"))
    s = np.r_[np.ones(3), np.full(3, 1.0 / rho)]
    Ks = K * s[:, None] * s[None, :]
    assert np.max(np.abs(Ks - Ks.T)) < 1e-5 * np.max(np.abs(Ks))  # conservative: symmetric
    w, v = np.linalg.eigh(0.5 * (Ks + Ks.T))
    got = ipanema_closure["stiffness_eigenvalues_sag"][0]
    np.testing.assert_allclose(got, w, rtol=1e-5, atol=1e-6 * w.max())
    assert w[1] - w[0] > 1e-3 * w[0]  # a distinct least stiff direction
    assert abs(ipanema_closure["least_stiff_sag"][0] @ v[:, 0]) == pytest.approx(1.0, abs=1e-5)
    M = np.asarray(ipanema1.mass_matrix(np.asarray(one.rotation)))
    w2 = sl.eigh(0.5 * (K + K.T), M, eigvals_only=True)[0]
    assert ipanema_closure["frequency_hz_sag"][0] == pytest.approx(np.sqrt(w2) / (2 * np.pi), rel=1e-6)


def test_interference_margins_equal_the_direct_call(cogiro, cogiro_map, boundary, boundary_refs):
    """The interference kind at the boundary poses: the margins of both models are those of
    `statics.interference.interference` called on the inverse model's chords and the direct model's
    catenaries at the compensated lengths; the verdicts are the static ones and free; sag moves the
    closest approach of two cables (catenaries are not chords)."""
    settings = InterferenceSettings()
    pts = cogiro_map["p_ini"][boundary]
    res = ws.workspace_chunk(cogiro, pts, ws.WorkspaceSpec(kind="interference", wrenches=BOX,
                                                           interference=settings), chunk=CHUNK)
    inv, rows, d = boundary_refs
    call = jax.jit(jax.vmap(lambda g: interference(cogiro, g, settings)))
    st, sg = call(inv), call(d)
    for name in ("cable_margin", "platform_margin"):
        np.testing.assert_allclose(res[f"{name}_straight"], np.asarray(getattr(st, name)), rtol=1e-9)
        want = np.full(len(pts), np.nan)
        want[rows] = np.asarray(getattr(sg, name))
        np.testing.assert_allclose(res[f"{name}_sag"], want, rtol=1e-9)
    free = np.zeros(len(pts), bool)
    free[rows] = np.asarray(sg.free)
    assert np.array_equal(res["interference_sag"], res["static_sag"] & free)
    assert np.array_equal(res["interference_straight"], res["static_straight"] & np.asarray(st.free))
    assert np.array_equal(res["static_sag"], cogiro_map["static_sag"][boundary])
    assert np.array_equal(res["workspace"], res["interference_sag"])
    dm = np.abs(res["cable_margin_sag"] - res["cable_margin_straight"])
    assert np.nanmax(dm) > 1e-3  # m


def test_map_resumes_bit_for_bit(cogiro, cogiro_poses, cogiro_map, map_dir, monkeypatch):
    """The map of the fixture went to disk in two chunks; a run killed before its last chunk was written
    (that file removed) resumes: the rerun loads chunk 0, computes chunk 1 only, and equals the
    uninterrupted map bit for bit. Other settings in the same directory are refused."""
    chunks = sorted((map_dir / "chunks").glob("chunk_*.npz"))
    assert [c.name for c in chunks] == ["chunk_00000.npz", "chunk_00001.npz"]
    chunks[1].unlink()
    calls = []
    chunk_fn = ws.workspace_chunk

    def counted(robot, pts, spec, chunk=None):
        calls.append(len(pts))
        return chunk_fn(robot, pts, spec, chunk=chunk)

    monkeypatch.setattr(ws, "workspace_chunk", counted)
    res = ws.workspace_map(cogiro, cogiro_poses, WF, out_dir=map_dir, chunk=CHUNK, progress=False)
    assert calls == [len(cogiro_poses) - CHUNK]  # chunk 0 loaded, chunk 1 computed
    assert set(res) == set(cogiro_map)
    for k in cogiro_map:
        assert res[k].dtype == cogiro_map[k].dtype, k
        np.testing.assert_array_equal(res[k], cogiro_map[k], err_msg=k)
    other = ws.WorkspaceSpec(kind="wrench-feasible", wrenches=BOX, sag=False)
    with pytest.raises(ValueError, match="other arguments"):
        ws.workspace_map(cogiro, cogiro_poses, other, out_dir=map_dir, chunk=CHUNK, progress=False)
    assert calls == [len(cogiro_poses) - CHUNK]


def test_cli_rigid_body(cogiro, tmp_path, capsys):
    out = tmp_path / "ws"
    code = main(["workspace", "--robot", "cogiro", "--kind", "static", "--grid", "3,3,2", "--orientation",
                 "0,0,5", "--wrench-box", ",".join(map(str, HALF)),  # the file's wrench list: its programs
                 "--chunk", str(CHUNK), "--no-progress", "--out", str(out)])
    assert code in (0, 1), capsys.readouterr()
    summary = json.loads((out / "summary.json").read_text())
    data = np.load(out / "map.npz")
    assert len(data["p_ini"]) == 18 and np.all(data["p_ini"][:, 3:] == [0.0, 0.0, 5.0])
    box = float(np.prod(np.asarray(cogiro.frame_max) - np.asarray(cogiro.frame_min)))
    for verdict, field in (("workspace", "workspace"), ("straight", "static_straight"),
                           ("sag", "static_sag")):
        mask = data[field]
        assert summary[verdict]["n"] == int(mask.sum())
        assert summary[verdict]["fraction"] == pytest.approx(mask.mean())
        assert summary[verdict]["volume"] == pytest.approx(mask.mean() * box, rel=1e-12)
    assert summary["grid_box_volume"] == pytest.approx(box)
    assert (code == 0) == (summary["workspace"]["n"] > 0)
    assert all((out / f).is_file() for f in summary.get("figures", []))


def test_tolerance_kind_margin_and_orientation_bound(cogiro, cogiro_poses, monkeypatch):
    """The tolerance kind's verdict and margin from the worst-case search's fields (a stand-in for
    `maps.worst_case_chunk`, tested in test_workspace: here `Delta p_max = |x|` mm, `Delta theta_max =
    |y| / 10` degrees): within where both bounds hold; the margin is `tolerance_mm - Delta p_max` (mm),
    never a minimum of millimetres and degrees; a chunk whose search returned no orientation field (no
    pose to start from) is out, not an error."""
    from cdpr_jax.uncertainty import box as unc

    pts = cogiro_poses[:40]
    fields = {"dtheta": True}

    def search(robot, box, p, *, settings, chunk, commanded):
        k = len(p)
        out = {"accessible": np.ones(k, bool), "wc_status": np.zeros(k, np.int32),
               "dp_max_mm": np.abs(p[:, 0])}
        if fields["dtheta"]:
            out["dtheta_max_deg"] = np.abs(p[:, 1]) / 10
        return out

    monkeypatch.setattr(ws.maps, "worst_case_chunk", search)
    spec = ws.WorkspaceSpec(kind="tolerance", wrenches=BOX, sag=False, box=unc.modulus_box(cogiro, 0.3),
                            tolerance_mm=3.0, tolerance_deg=0.3)
    res = ws.workspace_chunk(cogiro, pts, spec, chunk=CHUNK)
    static = res["static_straight"]
    assert static.sum() >= 5
    dp, dth = np.abs(pts[:, 0]), np.abs(pts[:, 1]) / 10
    want = static & (dp <= 3.0) & (dth <= 0.3)
    assert want.any() and (static & ~want).any()
    assert np.array_equal(res["tolerance"], want) and np.array_equal(res["workspace"], want)
    np.testing.assert_array_equal(res["margin"][static], 3.0 - dp[static])
    assert np.all(np.isnan(res["margin"][~static]))
    np.testing.assert_array_equal(res["dtheta_max_deg"][static], dth[static])
    fields["dtheta"] = False
    res = ws.workspace_chunk(cogiro, pts, spec, chunk=CHUNK)
    assert not res["tolerance"].any()
    np.testing.assert_array_equal(res["margin"][static], 3.0 - dp[static])
