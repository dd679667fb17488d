"""Parameter uncertainty (`cdpr_jax.uncertainty.box`, `cdpr_jax.accuracy.search`; acc. Sec. 2.2.3-2.3, Eq.
21-25).

References, all independent of the code under test: the direct model solved by `batch.direct_batch` (the
conftest's `reference`) on robots whose `E` / `mass` are written here in numpy (never through
`Box.from_unit`), from the inverse model's start, at every vertex of the box (exhaustive enumeration), at
fresh random points of the box and at finite-difference stencils; the platform's force balance written
here from the returned cable forces; the linearisation of the map `E -> p` by central finite differences,
whose image of a small box is a zonotope with a closed-form volume; scipy's `ConvexHull` / `Delaunay` for
the uncertainty region Omega.

Cost: the search compiles the implicit-adjoint direct model once per box structure and row bucket (tens of
seconds on 2 cores; then the persistent cache), so the searches are made once in module fixtures and the
call size is the package's one (`engine.SMALL` rows) everywhere: one `pose_accuracy` (E box), 3-pose norm
searches (E box), single-pose component searches over the E x mass box, and the reference solves.
"""

from __future__ import annotations

import itertools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial import ConvexHull, Delaunay

from cdpr_jax import batch
from cdpr_jax.accuracy import search
from cdpr_jax.core.solvers import MAPS, Newton, Retry
from cdpr_jax.core.status import Status
from cdpr_jax.engine import SMALL, retry_call
from cdpr_jax.statics import equilibrium as statics
from cdpr_jax.uncertainty import box as unc

REL = 0.3  # acc. Eq. 23 (the conftest's `ebox`)
POSE_A = (1.0, -1.0, 8.0)  # the pose of the full `pose_accuracy` run
FIXED_POSES = [POSE_A, (2.0, 1.0, 11.0)]
SEARCH_TOL = 1e-6  # relative: search value >= vertex max * (1 - SEARCH_TOL)
MASS = (180.0, 220.0)  # kg, around the nominal 200 kg
NOT_CONVERGED = int(Status.NOT_CONVERGED)

# Low poses near the lower tension bound (DGM status tension_window), where the objective is not monotone in
# every modulus: projected ascent from the centre and the linearised vertex ends at E_min on every cable, a
# local maximum 0.5-0.8 % below the vertex maximum (one cable stiffer is worse); the screening of the
# vertices and the vertex polish find it.
LOW_POSES = [(1.9, -2.25, 3.8), (-2.1, -2.1, 3.7), (-2.0, -1.6, 3.3)]

# Poses at the top edge of the workspace where Newton from the inverse model diverges at most vertices of
# the E box (measured: 12 of 16 at the first pose with 6 steps) and Dogleg converges.
EDGE_POSES = [(6.13, -4.15, 13.98), (-3.55, -6.11, 13.89), (-3.64, -6.33, 13.89)]


def E_at(E_nom, u, rel=REL):
    """Moduli at normalised coordinates `u` of the box `E_nom (1 +- rel)` (numpy, independent)."""
    lo, hi = (1 - rel) * E_nom, (1 + rel) * E_nom
    return lo + np.asarray(u) * (hi - lo)


def mass_at(u):
    return MASS[0] + np.asarray(u) * (MASS[1] - MASS[0])


def with_mass(robot, mass):
    return eqx.tree_at(lambda r: r.mass, robot, np.asarray(mass, dtype=float))


def vertex_max(reference, verts, p_ini, about=None):
    """`max |p - about|` over the converged vertex images (reference solve) and the images."""
    d = reference(p_ini, verts)
    ok = d.status != NOT_CONVERGED
    assert ok.sum() >= 8, (p_ini, d.status)
    about = np.asarray(p_ini) if about is None else about
    return float(np.max(np.linalg.norm(d.p[ok] - about, axis=1))), d


def _row(tree, i):
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[i], tree)


def inverse_rows(am15, poses):
    return batch.inverse_batch(am15, np.asarray(poses, dtype=float))


# ---------------------------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def poses(am15):
    """Two fixed accessible poses and one drawn at random (seeded) in the frame, accessible."""
    rng = np.random.default_rng(7)
    lo, hi = np.asarray(am15.frame_min) + 1.0, np.asarray(am15.frame_max) - 1.0
    cand = rng.uniform(lo, hi, size=(16, 3))
    acc = np.asarray(batch.inverse_batch(am15, cand).accessible)
    assert acc.any()
    out = FIXED_POSES + [tuple(float(x) for x in cand[np.argmax(acc)])]
    assert np.all(np.asarray(inverse_rows(am15, out).accessible)), out
    return out


@pytest.fixture(scope="module")
def embox(am15, E_nom):
    """Moduli +- 30 % and the platform mass in `MASS`: 5 parameters, 32 vertices."""
    return unc.make_box(am15, {"E": ((1 - REL) * E_nom, (1 + REL) * E_nom), "mass": MASS})


@pytest.fixture(scope="module")
def accuracy(am15, ebox):
    """The full `pose_accuracy` at `POSE_A` (norm search, Omega with 24 interior samples, certificate)."""
    return search.pose_accuracy(am15, ebox, POSE_A, n_interior=24)


@pytest.fixture(scope="module")
def vertices_a(reference, ebox_vertices):
    """The reference solve at the 16 vertices of the E box at `POSE_A`."""
    return reference(POSE_A, ebox_vertices[1])


@pytest.fixture(scope="module")
def nominal_a(reference, E_nom):
    d = reference(POSE_A, E_nom)
    assert d.status[0] != NOT_CONVERGED
    return d.p[0]


@pytest.fixture(scope="module")
def component_results(am15, embox, poses):
    """`search.worst_case` of `sign * Delta p_z` over the E x mass box at every pose, both signs."""
    return {(p, s): search.worst_case(am15, embox, p, component=2, sign=s)
            for p in poses for s in (1.0, -1.0)}


# ------------------------------------------------------------------------ 1. search vs vertex enumeration


def test_norm_search_reaches_vertex_maximum(accuracy, vertices_a):
    p_ini = np.asarray(POSE_A)
    ok = vertices_a.status != NOT_CONVERGED
    assert ok.all()
    vmax = float(np.max(np.linalg.norm(vertices_a.p - p_ini, axis=1)))
    assert accuracy["dp_max"] >= vmax * (1 - SEARCH_TOL)
    # the map is nearly linear over the box: no interior point beats the vertices by much
    assert accuracy["dp_max"] <= vmax * (1 + 1e-3)
    assert accuracy["n_failed"] == 0 and accuracy["status_star"] != NOT_CONVERGED
    # the certificate (the vertices among the Omega points) is the vertex maximum solved here
    np.testing.assert_allclose(accuracy["vertex_max"], vmax, rtol=1e-9)
    np.testing.assert_allclose(accuracy["gap"], vmax - accuracy["dp_max"], rtol=0, atol=1e-9 * vmax)


def test_maximiser_reproduces_its_value(reference, E_nom, ebox, accuracy):
    """The reported maximiser, mapped by `box.from_unit` and re-solved independently, gives the reported
    value and position; `from_unit` agrees with the box written in numpy."""
    p_ini = np.asarray(POSE_A)
    E_star = np.asarray(ebox.from_unit(jnp.asarray(accuracy["u_star"]))["E"])
    np.testing.assert_allclose(E_star, E_at(E_nom, accuracy["u_star"]), rtol=1e-14)
    np.testing.assert_allclose(accuracy["theta_star"]["E"], E_star, rtol=1e-14)
    d = reference(POSE_A, E_star)
    assert d.status[0] != NOT_CONVERGED
    np.testing.assert_allclose(np.linalg.norm(d.p[0] - p_ini), accuracy["dp_max"], rtol=1e-9)
    np.testing.assert_allclose(d.p[0] - p_ini, accuracy["dp_max_vector"], rtol=0, atol=1e-9)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_component_search_reaches_vertex_extremum(am15, reference, ebox_vertices, poses, component_results,
                                                  sign):
    U, E = ebox_vertices
    for p in poses:
        p_ini = np.asarray(p)
        wc = component_results[(p, sign)]
        assert np.shape(wc.value) == () and np.shape(wc.u_star) == (5,) and np.shape(wc.p_star) == (3,)
        assert int(wc.n_failed) == 0 and int(wc.status) != NOT_CONVERGED
        vals = []
        for m in MASS:  # the 32 vertices of the E x mass box: 16 moduli at each mass bound
            d = reference(p, E, robot=with_mass(am15, m))
            vals.append(sign * (d.p[d.status != NOT_CONVERGED, 2] - p_ini[2]))
        vmax = float(np.max(np.concatenate(vals)))
        assert float(wc.value) >= vmax - SEARCH_TOL * abs(vmax), (p, sign, float(wc.value), vmax)
        # the maximiser, re-solved at moduli and mass written here, gives the value and the position
        u = np.asarray(wc.u_star)
        d = reference(p, E_at(np.asarray(am15.E), u[:4]), robot=with_mass(am15, mass_at(u[4])))
        np.testing.assert_allclose(sign * (d.p[0, 2] - p_ini[2]), float(wc.value), rtol=1e-9)
        np.testing.assert_allclose(d.p[0], np.asarray(wc.p_star), rtol=0, atol=1e-9)
        # the reported maximum is at least every iterate of the ascent (none failed here)
        assert float(wc.value) >= float(np.max(wc.history)) - 1e-12
        assert float(wc.u_path_max) > float(wc.u_path_min)  # the iterates moved


@pytest.fixture(scope="module")
def edge_search(am15, ebox):
    inv = inverse_rows(am15, EDGE_POSES)
    assert np.all(np.asarray(inv.accessible))
    return search.worst_case_batch(am15, ebox, inv, np.asarray(EDGE_POSES))


def _platform_imbalance(robot, d):
    """`|sum of the cable forces on P + weight| / (m g)` per row, written here: each useful segment pulls P
    horizontally towards its exit by `H_u` and vertically by `-V_uP` (`docs/statics-model.md`)."""
    A = np.asarray(robot.exits)
    h = d.p[:, None, :2] - A[None, :, :2]
    e = h / np.linalg.norm(h, axis=-1, keepdims=True)
    F = np.concatenate([-(d.H_u[..., None] * e).sum(1), -d.V_uP.sum(1, keepdims=True)], axis=-1)
    return np.abs(F + np.asarray(robot.weight)).max(1) / (float(robot.mass) * float(robot.g))


def test_direct_batch_reruns_failed_rows_with_dogleg(am15, reference, ebox_vertices):
    """At a top-edge pose, the maps' first pass (`MAPS.fast`) from the inverse model fails on most vertices
    of the E box; the maps' strategy reruns exactly those rows with its retry (Dogleg last), which
    converges, and keeps the others."""
    _, E = ebox_vertices
    p = EDGE_POSES[0]
    first = reference(p, E, strategy=Retry(MAPS.fast, None))  # the first pass alone: its compiled solve
    bad = first.status == NOT_CONVERGED
    assert bad.sum() >= 8, first.status  # the fast pass failed on the chosen rows (3 fixed steps: all 16)
    assert np.all(np.isnan(first.p[bad]))  # ... and report no position there (not their start)
    maps = reference(p, E, strategy=MAPS)
    assert np.all(maps.status != NOT_CONVERGED), maps.status
    # rows the first pass solved are kept as they were; the failed ones are the retry's (solved here on
    # every row, in calls of the retry's size: the same compiled solves)
    np.testing.assert_array_equal(maps.p[~bad], first.p[~bad])
    rest = MAPS.robust if isinstance(MAPS.robust, Retry) else Retry(MAPS.robust, None)
    again = reference(p, E, strategy=rest, cap=retry_call(rest.fast, SMALL)[0])
    np.testing.assert_allclose(maps.p[bad], again.p[bad], rtol=0, atol=1e-12)
    np.testing.assert_array_equal(maps.status[bad], again.status[bad])
    # independent check: every row is an equilibrium of the platform and closes the commanded lengths
    assert np.all(_platform_imbalance(am15, maps) < 1e-9)
    inv = batch.inverse_batch(am15, np.asarray([p]))
    np.testing.assert_allclose(maps.useful_length + maps.dead_length + maps.wrap_length,
                               np.repeat(inv.lengths, len(E), 0), rtol=0, atol=1e-9)


def test_batch_search_at_edge_poses(reference, ebox_vertices, edge_search):
    """The search's centre solve retries with Dogleg and its continuation solves start from it: no failed
    solve at the edge poses, and the vertex maximum (reference: Newton then Dogleg) is reached."""
    w = edge_search
    np.testing.assert_array_equal(np.asarray(w.n_failed), 0)
    for j, p in enumerate(EDGE_POSES):
        vmax, d = vertex_max(reference, ebox_vertices[1], p)
        assert np.all(d.status != NOT_CONVERGED)
        assert float(w.value[j]) >= vmax * (1 - SEARCH_TOL), (p, float(w.value[j]), vmax)
        assert int(w.status[j]) != NOT_CONVERGED


def test_search_leaves_local_maximum_for_vertex_maximum(am15, ebox, reference, ebox_vertices):
    inv = inverse_rows(am15, LOW_POSES)
    assert np.all(np.asarray(inv.accessible))
    w = search.worst_case_batch(am15, ebox, inv, np.asarray(LOW_POSES))
    for j, p in enumerate(LOW_POSES):
        vmax, _ = vertex_max(reference, ebox_vertices[1], p)
        assert float(w.value[j]) >= vmax * (1 - SEARCH_TOL), (p, float(w.value[j]), vmax)
        # the ascent alone stops at a local maximum below it
        assert float(np.max(w.history[j])) < float(w.value[j]) * (1 - 1e-3)
        # the maximiser is a vertex other than "every cable at E_min" (the ascent's local maximum)
        u = np.asarray(w.u_star[j])
        assert np.all((u == 0) | (u == 1)) and u.sum() >= 1, (p, u)


def test_delta_p_search_about_the_nominal_position(am15, ebox, E_nom, reference, ebox_vertices):
    """max over the box of `|delta p| = |p(E) - p(E_nom)|` (acc. Sec. 4.3): the search with `p_ref = p_n`,
    where the objective is 0 at the centre (its gradient must be finite there), against the vertices."""
    pts = [POSE_A, (2.0, 1.0, 11.0), (0.0, 0.0, 2.0)]
    p_n = []
    for p in pts:
        d = reference(p, E_nom)
        assert d.status[0] != NOT_CONVERGED
        p_n.append(d.p[0])
    p_n = np.stack(p_n)
    w = search.worst_case_batch(am15, ebox, inverse_rows(am15, pts), p_n)
    assert np.all(np.isfinite(np.asarray(w.history)))
    np.testing.assert_array_equal(np.asarray(w.n_failed), 0)
    for j, p in enumerate(pts):
        vmax, _ = vertex_max(reference, ebox_vertices[1], p, about=p_n[j])
        assert vmax > 0
        assert float(w.value[j]) >= vmax * (1 - SEARCH_TOL), (p, float(w.value[j]), vmax)


def test_search_settings_solver_is_used(am15, ebox):
    """With one Newton step per continuation solve (never converged), the search must report failures."""
    inv = inverse_rows(am15, [POSE_A])
    w = search.worst_case_batch(am15, ebox, inv, np.asarray([POSE_A]),
                                settings=search.SearchSettings(solver=Newton(max_steps=1)))
    assert int(w.n_failed[0]) > 0


def test_search_settings_validation():
    with pytest.raises(ValueError, match="steps >= 1"):
        search.SearchSettings(steps=0)
    with pytest.raises(ValueError, match="learning_rate"):
        search.SearchSettings(learning_rate=0.0)


# ------------------------------------------------------------------------------------- 2. Omega contains


def _hull_excess(hull: ConvexHull, x):
    """Largest signed distance of the points `x` outside the hull (<= 0 inside)."""
    A, b = hull.equations[:, :3], hull.equations[:, 3]
    return float(np.max(x @ A.T + b))


def test_omega_contains_vertices_and_samples(E_nom, reference, accuracy, vertices_a):
    pts = accuracy["omega_points"][accuracy["omega_status"] != NOT_CONVERGED]
    assert len(pts) == 16 + 24
    Pv = vertices_a.p[vertices_a.status != NOT_CONVERGED]
    # every vertex image is one of the Omega points (to solver precision)
    d = np.linalg.norm(pts[None, :, :] - Pv[:, None, :], axis=-1)
    assert np.all(d.min(axis=1) < 1e-9)
    interior = pts[d.min(axis=0) >= 1e-9]
    assert len(interior) >= 20
    # fresh samples of the box (drawn here) lie inside Omega's hull
    rng = np.random.default_rng(3)
    r = reference(POSE_A, E_at(E_nom, rng.uniform(size=(16, 4))))
    Pr = r.p[r.status != NOT_CONVERGED]
    assert len(Pr) == 16
    diam = np.max(np.linalg.norm(pts[:, None] - pts[None], axis=-1))
    # the map E -> p is nearly linear over the box, so the vertex images bound everything; allowed
    # excess beyond a hull face: 1e-4 of Omega's diameter (~4 um here; measured: all points inside)
    tol = 1e-4 * diam
    assert _hull_excess(ConvexHull(pts), Pr) <= tol
    assert np.all(Delaunay(pts).find_simplex(Pr) >= 0)
    # the vertex images bound the interior samples (the code's and this test's)
    hull_v = ConvexHull(Pv)
    assert _hull_excess(hull_v, interior) <= tol
    assert _hull_excess(hull_v, Pr) <= tol
    # so Omega's volume is the vertex hull's, up to qhull's joggle (QJ)
    np.testing.assert_allclose(accuracy["omega_volume"], hull_v.volume, rtol=1e-6)


# ------------------------------------------------------------------------ 3. tiny box: zonotope volume


def test_tiny_box_volume_matches_linearisation(am15, E_nom, reference):
    rel = 1e-4
    box = unc.modulus_box(am15, rel)  # the E box's structure: the Omega solve compiled for it serves
    inv = batch.inverse_batch(am15, np.asarray([POSE_A]))
    lengths = np.asarray(inv.lengths[0])
    warm = statics.rigid_start(am15, _row(inv, 0))
    pts, status, U = search.omega_points(am15, box, lengths, warm, n_interior=8)
    assert pts.shape == (16 + 8, 3) and U.shape == (16 + 8, 4)
    assert np.all(status != NOT_CONVERGED)
    vol = unc.omega_volume(pts)
    # J = dp/dE by central finite differences of the direct model, step = half the box width
    h = rel * E_nom
    d = reference(POSE_A, np.concatenate([E_nom + np.diag(h), E_nom - np.diag(h)]))
    assert np.all(d.status != NOT_CONVERGED)
    J = (d.p[:4] - d.p[4:]).T / (2 * h)  # (3, 4)
    G = J * (2 * h)  # generators: columns scaled by the widths 2 rel E_nom
    zono = sum(abs(np.linalg.det(G[:, list(s)])) for s in itertools.combinations(range(4), 3))
    assert zono > 0
    # nonlinearity over the box ~ rel, finite-difference error ~ rel^2: 1e-3 is a wide margin
    np.testing.assert_allclose(vol, zono, rtol=1e-3)


# ---------------------------------------------------------------------------- 4. Delta p decomposition


def test_decomposition(am15, reference, accuracy, vertices_a, nominal_a):
    """`Delta p = Delta p_n + delta p` (Eq. 24), each term against the independent solves."""
    a = accuracy
    p_ini = np.asarray(POSE_A)
    inv = batch.inverse_batch(am15, p_ini[None])
    assert a["accessible"] and a["igm_status"] == int(Status.CONVERGED)
    np.testing.assert_allclose(a["lengths"], inv.lengths[0], rtol=0, atol=1e-12)
    # Delta p_n: the direct model at the nominal moduli (solved here) minus p_ini
    assert a["dgm_status_nominal"] != NOT_CONVERGED
    np.testing.assert_allclose(a["p_n"], nominal_a, rtol=0, atol=1e-9)
    np.testing.assert_allclose(a["dp_n"], nominal_a - p_ini, rtol=0, atol=1e-9)
    # Delta p_max: the vertex maximum here (the map is near-linear: its maximum is at a vertex)
    dv = np.linalg.norm(vertices_a.p - p_ini, axis=1)
    j = int(np.argmax(dv))
    np.testing.assert_allclose(a["dp_max"], dv[j], rtol=1e-9)
    np.testing.assert_allclose(a["dp_max_vector"], vertices_a.p[j] - p_ini, rtol=0, atol=1e-9)
    assert a["dp_max"] > np.linalg.norm(a["dp_n"])  # the nominal moduli are inside the box
    # delta p at the maximiser: the maximising vertex's position minus the nominal one (both solved here)
    np.testing.assert_allclose(a["delta_p"], vertices_a.p[j] - nominal_a, rtol=0, atol=1e-9)
    # delta p_max: the largest |p - p_n| over Omega, a convex function, so at a vertex image
    dvn = np.max(np.linalg.norm(vertices_a.p - nominal_a, axis=1))
    np.testing.assert_allclose(a["delta_p_max"], dvn, rtol=1e-6)


# --------------------------------------------------------------------------------------- 5. bad bounds


@pytest.mark.parametrize(
    "bounds, match",
    [
        ({"E": (1.3e11, 0.7e11)}, r"min > max"),
        ({"E": ([0.7e11, 0.7e11, 1.4e11, 0.7e11], 1.3e11)}, r"min > max at \[\[2\]\]"),
        ({"E": (-1.0e11, 1.3e11)}, r"'E'.*must be > 0"),
        ({"E": (0.0, 1.3e11)}, r"'E'.*must be > 0"),
        ({"area": (0.0, 1e-6)}, r"'area'.*must be > 0"),
        ({"mass": (0.0, 200.0)}, r"'mass'.*must be > 0"),
        ({"g": (-9.8, 9.8)}, r"'g'.*must be > 0"),
        ({"linear_mass": (-1e-3, 1e-3)}, r"'linear_mass'.*must be >= 0"),
        ({"stiffness": (1.0, 2.0)}, r"unknown parameter 'stiffness'"),
        ({"E": (1.0, 2.0, 3.0)}, r"expected a pair"),
        ({"E": 1e11}, r"expected a pair"),
        ({"E": (np.ones(3), np.ones(3))}, r"cannot broadcast .*\(4,\)"),
        ({"exits": (np.zeros((4, 2)), np.ones((4, 2)))}, r"cannot broadcast .*\(4, 3\)"),
        ({"E": (np.nan, 1e11)}, r"finite"),
        ({"E": (0.7e11, np.inf)}, r"finite"),
        ({}, r"at least one"),
    ],
)
def test_bad_bounds_raise(am15, bounds, match):
    with pytest.raises(ValueError, match=match):
        unc.make_box(am15, bounds)


@pytest.mark.parametrize("rel", [-0.1, 1.0, 1.5, float("nan")])
def test_modulus_box_rel_out_of_range(am15, rel):
    with pytest.raises(ValueError, match=r"rel: must be in \[0, 1\)"):
        unc.modulus_box(am15, rel)


@pytest.mark.parametrize("E_nom", [-1e11, 0.0, float("inf")])
def test_modulus_box_bad_nominal(am15, E_nom):
    with pytest.raises(ValueError, match=r"'E'.*must be > 0"):
        unc.modulus_box(am15, 0.3, E_nom=E_nom)


def test_box_round_trip(am15, E_nom, ebox):
    assert ebox.size == 4 and ebox.names == ("E",)
    np.testing.assert_allclose(np.asarray(ebox.nominal()["E"]), E_nom, rtol=1e-15)
    u = np.array([0.0, 0.25, 0.5, 1.0])
    E = np.asarray(ebox.from_unit(jnp.asarray(u))["E"])
    np.testing.assert_allclose(E, E_at(E_nom, u), rtol=1e-15)
    np.testing.assert_allclose(np.asarray(ebox.to_unit({"E": E})), u, atol=1e-14)
    np.testing.assert_allclose(np.asarray(ebox.widths()), 2 * REL * E_nom, rtol=1e-15)
    box = unc.make_box(am15, {"E": (0.7e11, 1.3e11), "mass": MASS})
    assert box.size == 5 and box.names == ("E", "mass")
    np.testing.assert_allclose(np.asarray(box.widths()), [0.6e11] * 4 + [40.0])
    theta = box.from_unit(jnp.array([0.0, 0.5, 1.0, 0.25, 0.75]))
    np.testing.assert_allclose(np.asarray(theta["E"]), [0.7e11, 1.0e11, 1.3e11, 0.85e11])
    assert float(theta["mass"]) == pytest.approx(210.0)
    mbox = unc.make_box(am15, {"mass": MASS})
    assert mbox.size == 1
    r = unc.apply(am15, mbox.from_unit(jnp.array([0.25])))
    assert float(r.mass) == 190.0 and np.array_equal(np.asarray(r.E), E_nom)
    # a degenerate bound (lo == hi) maps back to 0, not NaN
    fixed = unc.make_box(am15, {"mass": (200.0, 200.0)})
    assert float(fixed.to_unit({"mass": 200.0})[0]) == 0.0


def test_vertices_and_weights():
    V = unc.vertices(3)
    assert V.shape == (8, 3) and len({tuple(v) for v in V}) == 8 and set(np.unique(V)) == {0.0, 1.0}
    np.testing.assert_array_equal(np.asarray(unc.objective_weights()), [1, 0, 0, 0])
    np.testing.assert_array_equal(np.asarray(unc.objective_weights(2, -1.0)), [0, 0, 0, -1])
    d = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(np.asarray(unc.objective_value(unc.objective_weights(), d)), [5, 0])
    np.testing.assert_allclose(np.asarray(unc.objective_value(unc.objective_weights(0, -1.0), d)), [-3, 0])


# --------------------------------------------------------------------------- 6. another parameter: mass


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_mass_worst_case_at_a_bound(am15, reference, poses, component_results, sign):
    """The mass coordinate of the searched maximiser is a bound, the one the direct model (re-solved at
    both bounds and inside, moduli at the maximiser's) says is worse; heavier sags lower (sign -1)."""
    masses = np.linspace(*MASS, 5)
    for p in poses:
        p_ini = np.asarray(p)
        wc = component_results[(p, sign)]
        u = np.asarray(wc.u_star)
        E = E_at(np.asarray(am15.E), u[:4])
        d = [reference(p, E, robot=with_mass(am15, m)) for m in masses]
        assert all(x.status[0] != NOT_CONVERGED for x in d)
        val = sign * (np.array([x.p[0, 2] for x in d]) - p_ini[2])
        assert np.all(np.diff(val) > 0) or np.all(np.diff(val) < 0)  # monotone: the max is at a bound
        i = int(np.argmax(val[[0, -1]]))
        assert i == (1 if sign < 0 else 0)
        assert u[4] == float(i)
        np.testing.assert_allclose(float(wc.value), val[[0, -1]][i], rtol=1e-9)


# ------------------------------------------------------------------- 7. gradient of the search objective


def test_objective_gradient_vs_finite_differences(am15, E_nom, ebox, reference, nominal_a):
    """`uncertainty.evaluate` (through `batch.evaluate_batch`, its vmapped form): value, position and the
    implicit-adjoint gradient of the norm and of a signed component against central differences of the
    reference direct model; at `d = 0` the norm's gradient is finite."""
    h = 1e-4
    cases = [(POSE_A, [0.2, 0.7, 0.4, 0.9]), ((2.0, 1.0, 11.0), [0.6, 0.1, 0.8, 0.3])]
    w_norm, w_z = np.asarray(unc.objective_weights()), np.asarray(unc.objective_weights(2, -1.0))
    rows = {k: [] for k in ("lengths", "warm", "p_ref", "u", "w")}
    for p, u in cases + [(POSE_A, [0.5] * 4)]:
        inv = _row(batch.inverse_batch(am15, np.asarray([p])), 0)
        for w in (w_norm, w_z):
            rows["lengths"].append(inv.lengths)
            rows["warm"].append(statics.rigid_start(am15, inv))
            rows["u"].append(np.asarray(u, dtype=float))
            rows["w"].append(w)
            rows["p_ref"].append(np.asarray(p, dtype=float))
    rows["p_ref"][-2] = nominal_a  # the centre with p_ref = p_n: d = 0
    rows = {k: (jax.tree_util.tree_map(lambda *x: np.stack([np.asarray(a) for a in x]), *v) if k == "warm"
                else np.stack(v)) for k, v in rows.items()}
    ev = batch.evaluate_batch(am15, ebox, rows)
    assert np.all(ev.status != NOT_CONVERGED) and np.all(np.asarray(ev.failures) == 0)
    for c, (p, u) in enumerate(cases):
        p_ini, u = np.asarray(p), np.asarray(u)
        U = np.concatenate([u[None], u + h * np.eye(4), u - h * np.eye(4)])
        d = reference(p, E_at(E_nom, U))
        assert np.all(d.status != NOT_CONVERGED)
        for r, f in ((2 * c, np.linalg.norm(d.p - p_ini, axis=1)), (2 * c + 1, -(d.p[:, 2] - p_ini[2]))):
            np.testing.assert_allclose(ev.p[r], d.p[0], rtol=0, atol=1e-9)
            np.testing.assert_allclose(ev.value[r], f[0], rtol=1e-9)
            fd = (f[1:5] - f[5:]) / (2 * h)
            np.testing.assert_allclose(ev.grad[r], fd, rtol=1e-6, atol=1e-8 * np.max(np.abs(fd)))
    g0 = np.asarray(ev.grad[-2])
    assert abs(float(ev.value[-2])) < 1e-9 and np.all(np.isfinite(g0))
