"""Parameter uncertainty (`cdpr_jax.uncertainty`, acc. Sec. 2.2.3-2.3, Eq. 21-25).

References, all independent of the code under test: the direct model evaluated directly (`direct_geometry`
on robots whose `E` / `mass` are set here, in numpy, never through `Box.from_unit`) at every vertex of the
box (exhaustive enumeration), at fresh random points of the box and at finite-difference stencils; the
linearisation of the map `E -> p` by central finite differences, whose image of a small box is a zonotope
with a closed-form volume; scipy's `ConvexHull` / `Delaunay` for the uncertainty region Omega.

Cost: every `worst_case` / `omega_points` / `pose_accuracy` call compiles the implicit-adjoint direct model
(tens of seconds on 2 CPU cores), so each compiled function is built once in a module fixture and reused:
one `pose_accuracy` (norm search, E box), one component search over the E x mass box (sign traced; it
serves the component, in-box and mass tests), one gradient, one tiny-box Omega and one vmapped reference
direct model (a single batch shape).
"""

from __future__ import annotations

import itertools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial import ConvexHull, Delaunay

import cdpr_jax
from cdpr_jax import statics as st
from cdpr_jax import uncertainty as unc

REL = 0.3  # acc. Eq. 23
POSE_A = (1.0, -1.0, 8.0)  # the pose of the full `pose_accuracy` run
FIXED_POSES = [POSE_A, (2.0, 1.0, 11.0)]
SEARCH_TOL = 1e-6  # relative: search value >= vertex max * (1 - SEARCH_TOL)
REF_BATCH = 32  # rows of every reference direct-model call (= the 2^5 vertices of the E x mass box)
MASS = (180.0, 220.0)  # kg, around the nominal 200 kg

igm = jax.jit(st.inverse_geometry)


# ---------------------------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def am15():
    return cdpr_jax.load_robot("am15").robot


@pytest.fixture(scope="module")
def E_nom(am15):
    return np.asarray(am15.E, dtype=float)


@pytest.fixture(scope="module")
def ebox(am15):
    return unc.modulus_box(am15, REL)


@pytest.fixture(scope="module")
def poses(am15):
    """Two fixed accessible poses and one drawn at random (seeded) in the frame, accessible."""
    rng = np.random.default_rng(7)
    lo, hi = np.asarray(am15.frame_min) + 1.0, np.asarray(am15.frame_max) - 1.0
    drawn = None
    for _ in range(200):
        p = rng.uniform(lo, hi)
        if bool(igm(am15, jnp.asarray(p)).accessible):
            drawn = tuple(float(x) for x in p)
            break
    assert drawn is not None
    out = FIXED_POSES + [drawn]
    for p in out:
        assert bool(igm(am15, jnp.asarray(p)).accessible), p
    return out


@pytest.fixture(scope="module")
def ref(am15):
    """Reference direct model, vmapped over `(E (n, m), mass (n,))`: `(p (n, 3), status (n,))`.

    The parameters are written into the robot here (numpy values, `eqx.tree_at`), independently of
    `Box.from_unit` / `uncertainty.apply`."""

    def one(E, mass, lengths, guess):
        r = eqx.tree_at(lambda q: (q.E, q.mass), am15, (E, mass))
        d = st.direct_geometry(r, lengths, None, guess)
        return d.p, d.status

    f = jax.jit(jax.vmap(one, in_axes=(0, 0, None, None)))

    def call(E, inv, mass=None):
        E = np.atleast_2d(np.asarray(E, dtype=float))
        n = len(E)
        mass = np.full(n, float(am15.mass)) if mass is None else np.asarray(mass, dtype=float)
        assert n <= REF_BATCH
        # one batch shape, one compilation: pad with copies of the first row
        E = np.concatenate([E, np.repeat(E[:1], REF_BATCH - n, axis=0)])
        mass = np.concatenate([mass, np.repeat(mass[:1], REF_BATCH - n)])
        p, s = f(jnp.asarray(E), jnp.asarray(mass), inv.lengths, inv)
        return np.asarray(p)[:n], np.asarray(s)[:n]

    return call


def unit_vertices(k):
    return np.array(list(itertools.product((0.0, 1.0), repeat=k)))


def E_at(E_nom, u, rel=REL):
    """Moduli at normalised coordinates `u` of the box `E_nom (1 +- rel)` (numpy, independent)."""
    lo, hi = (1 - rel) * E_nom, (1 + rel) * E_nom
    return lo + np.asarray(u) * (hi - lo)


def mass_at(u):
    return MASS[0] + np.asarray(u) * (MASS[1] - MASS[0])


@pytest.fixture(scope="module")
def embox(am15, E_nom):
    """Moduli +- 30 % and the platform mass in `MASS`: 5 parameters, 32 vertices."""
    return unc.make_box(am15, {"E": ((1 - REL) * E_nom, (1 + REL) * E_nom), "mass": MASS})


@pytest.fixture(scope="module")
def accuracy(am15, ebox):
    """The full `pose_accuracy` at `POSE_A` (norm search, Omega); certificate off (enumerated here)."""
    return unc.pose_accuracy(am15, ebox, POSE_A, n_interior=24, certificate=False)


@pytest.fixture(scope="module")
def component_search(am15, embox):
    """`worst_case` of `sign * Delta p_z` over the E x mass box, one compilation for both signs (`sign`
    is traced). The box also holds the mass so that one compiled search serves tests 1, 2 and 7 (each
    search compiles for ~30 s on 2 cores)."""
    f = jax.jit(
        lambda inv, p_ini, sign: unc.worst_case(am15, embox, inv.lengths, inv, p_ini, component=2, sign=sign)
    )
    return lambda p, sign: f(igm(am15, jnp.asarray(p)), jnp.asarray(p), jnp.asarray(sign))


@pytest.fixture(scope="module")
def component_results(poses, component_search):
    return {(p, s): component_search(p, s) for p in poses for s in (1.0, -1.0)}


# ------------------------------------------------------------------------ 1. search vs vertex enumeration


def test_norm_search_reaches_vertex_maximum(am15, E_nom, ref, accuracy):
    p_ini = np.asarray(POSE_A)
    inv = igm(am15, jnp.asarray(p_ini))
    P, S = ref(E_at(E_nom, unit_vertices(4)), inv)
    ok = S != 1
    assert ok.sum() >= 8
    vmax = np.max(np.linalg.norm(P[ok] - p_ini, axis=1))
    assert accuracy["dp_max"] >= vmax * (1 - SEARCH_TOL)
    # the reported value is the objective at the reported maximiser (re-solved here)
    p_star, _ = ref(accuracy["theta_star"]["E"], inv)
    np.testing.assert_allclose(np.linalg.norm(p_star[0] - p_ini), accuracy["dp_max"], rtol=1e-9)
    # the map is nearly linear over the box: no interior point beats the vertices by much
    assert accuracy["dp_max"] <= vmax * (1 + 1e-3)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_component_search_reaches_vertex_extremum(am15, E_nom, ref, poses, component_results, sign):
    for p in poses:
        p_ini = np.asarray(p)
        inv = igm(am15, jnp.asarray(p_ini))
        V = unit_vertices(5)
        P, S = ref(E_at(E_nom, V[:, :4]), inv, mass=mass_at(V[:, 4]))
        vals = sign * (P[S != 1, 2] - p_ini[2])
        wc = component_results[(p, sign)]
        vmax = float(np.max(vals))
        assert float(wc.value) >= vmax - SEARCH_TOL * abs(vmax), (p, sign, float(wc.value), vmax)
        u = np.asarray(wc.u_star)
        p_star, _ = ref(E_at(E_nom, u[:4]), inv, mass=mass_at(u[4:]))
        np.testing.assert_allclose(sign * (p_star[0, 2] - p_ini[2]), float(wc.value), rtol=1e-9)
        np.testing.assert_allclose(p_star[0], np.asarray(wc.p_star), rtol=0, atol=1e-9)


# Low poses near the lower tension bound (DGM status tension_window), where the objective is not monotone in
# every modulus: projected ascent from the centre and the linearised vertex ends at E_min on every cable, a
# local maximum 0.5-0.8 % below the vertex maximum (one cable stiffer is worse). Measured with `polish=0`
# when these poses were chosen; the vertex polish (one-coordinate flips of the snapped maximiser) finds it.
LOW_POSES = [(1.9, -2.25, 3.8), (-2.1, -2.1, 3.7), (-2.0, -1.6, 3.3)]


@pytest.fixture(scope="module")
def norm_search(am15, ebox):
    """`worst_case_batch` of `|p - p_ref|` over 3 rows of (inverse model, p_ref): one compilation of each
    pass, three tests."""

    def run(inv, p_ref):
        inv = jax.tree_util.tree_map(np.asarray, inv)
        assert len(p_ref) == 3
        return unc.worst_case_batch(am15, ebox, inv, np.asarray(p_ref))

    return run


# Poses at the top edge of the workspace where the Newton solve from the inverse model does not converge
# (measured when these poses were chosen: the Newton-only search reports n_failed > 0 there); the batch
# driver's Dogleg pass reaches the vertex maximum.
EDGE_POSES = [(6.13, -4.15, 13.98), (-3.55, -6.11, 13.89), (-3.64, -6.33, 13.89)]


def test_batch_search_reruns_failed_solves_with_dogleg(am15, ebox, norm_search):
    from cdpr_jax import workspace as ws

    P = jnp.asarray(EDGE_POSES)
    inv = jax.tree_util.tree_map(np.asarray, jax.vmap(st.inverse_geometry, in_axes=(None, 0))(am15, P))
    assert np.all(inv.accessible)
    w = norm_search(inv, inv.p)
    assert np.all(np.asarray(w.n_failed) == 0)
    # reference: the 16 vertices by `direct_batch` (Newton, then Dogleg where it did not converge)
    V = unit_vertices(4)
    E = E_at(np.asarray(am15.E), V)
    for j, p in enumerate(EDGE_POSES):
        one = jax.tree_util.tree_map(lambda x, j=j: np.repeat(x[j : j + 1], len(V), 0), inv)
        out = ws.direct_batch(am15, one.lengths, E, one)
        ok = out.status != 1
        assert ok.all()
        vmax = float(np.max(np.linalg.norm(out.p[ok] - np.asarray(p), axis=1)))
        assert float(w.value[j]) >= vmax * (1 - SEARCH_TOL), (p, float(w.value[j]), vmax)
        assert int(w.status[j]) != 1


def test_search_leaves_local_maximum_for_vertex_maximum(am15, E_nom, ref, norm_search):
    P = jnp.asarray(LOW_POSES)
    inv = jax.vmap(st.inverse_geometry, in_axes=(None, 0))(am15, P)
    assert bool(jnp.all(inv.accessible))
    w = norm_search(inv, P)
    for j, p in enumerate(LOW_POSES):
        one = jax.tree_util.tree_map(lambda x, j=j: x[j], inv)
        Pv, Sv = ref(E_at(E_nom, unit_vertices(4)), one)
        ok = Sv != 1
        vals = np.linalg.norm(Pv[ok] - np.asarray(p), axis=1)
        vmax = float(np.max(vals))
        assert float(w.value[j]) >= vmax * (1 - SEARCH_TOL), (p, float(w.value[j]), vmax)
        # the maximiser is a vertex other than "every cable at E_min" (the ascent's local maximum)
        u = np.asarray(w.u_star[j])
        assert np.all((u == 0) | (u == 1)) and u.sum() >= 1, (p, u)


def test_delta_p_search_about_the_nominal_position(am15, E_nom, ref, norm_search):
    """max over the box of `|delta p| = |p(E) - p(E_nom)|` (acc. Sec. 4.3): the search with `p_ref = p_n`,
    where the objective is 0 at the centre (its gradient must be finite there), against the vertices."""
    poses = [POSE_A, (2.0, 1.0, 11.0), (0.0, 0.0, 2.0)]
    inv = jax.vmap(st.inverse_geometry, in_axes=(None, 0))(am15, jnp.asarray(poses))
    p_n = []
    for j in range(len(poses)):
        one = jax.tree_util.tree_map(lambda x, j=j: x[j], inv)
        pn, sn = ref(E_nom, one)
        assert sn[0] != 1
        p_n.append(pn[0])
    w = norm_search(inv, jnp.asarray(np.stack(p_n)))
    assert np.all(np.isfinite(np.asarray(w.history)))
    for j in range(len(poses)):
        one = jax.tree_util.tree_map(lambda x, j=j: x[j], inv)
        Pv, Sv = ref(E_at(E_nom, unit_vertices(4)), one)
        vmax = float(np.max(np.linalg.norm(Pv[Sv != 1] - p_n[j], axis=1)))
        assert vmax > 0
        assert float(w.value[j]) >= vmax * (1 - SEARCH_TOL), (poses[j], float(w.value[j]), vmax)


# ------------------------------------------------------------------------------------ 2. iterates in box


def test_iterates_and_maximiser_stay_in_box(ebox, embox, component_results, accuracy):
    lo, hi = np.asarray(ebox.lo["E"]), np.asarray(ebox.hi["E"])
    for wc in component_results.values():
        assert float(wc.u_path_min) >= 0.0
        assert float(wc.u_path_max) <= 1.0
        assert float(wc.u_path_max) > float(wc.u_path_min)  # the iterates moved
        u = np.asarray(wc.u_star)
        assert u.shape == (5,) and np.all((u >= 0) & (u <= 1))
        theta = embox.from_unit(wc.u_star)
        E, mass = np.asarray(theta["E"]), float(theta["mass"])
        assert np.all(E >= lo) and np.all(E <= hi)
        assert MASS[0] <= mass <= MASS[1]
        assert np.all(np.isfinite(np.asarray(wc.history)))
    E, u = accuracy["theta_star"]["E"], accuracy["u_star"]
    assert np.all((u >= 0) & (u <= 1))
    assert np.all(E >= lo) and np.all(E <= hi)
    np.testing.assert_allclose(E, E_at(np.asarray(ebox.nominal()["E"]), u), rtol=1e-14)


# ------------------------------------------------------------------------------------- 3. Omega contains


def _hull_excess(hull: ConvexHull, x):
    """Largest signed distance of the points `x` outside the hull (<= 0 inside)."""
    A, b = hull.equations[:, :3], hull.equations[:, 3]
    return float(np.max(x @ A.T + b))


def test_omega_contains_vertices_and_samples(am15, E_nom, ref, accuracy):
    p_ini = np.asarray(POSE_A)
    inv = igm(am15, jnp.asarray(p_ini))
    pts = accuracy["omega_points"][accuracy["omega_status"] != 1]
    Pv, Sv = ref(E_at(E_nom, unit_vertices(4)), inv)
    Pv = Pv[Sv != 1]
    # every vertex image is one of the Omega points (to solver precision)
    d = np.linalg.norm(pts[None, :, :] - Pv[:, None, :], axis=-1)
    assert np.all(d.min(axis=1) < 1e-9)
    interior = pts[d.min(axis=0) >= 1e-9]
    assert len(interior) >= 20
    # fresh samples of the box (drawn here) lie inside Omega's hull
    rng = np.random.default_rng(3)
    Pr, Sr = ref(E_at(E_nom, rng.uniform(size=(24, 4))), inv)
    Pr = Pr[Sr != 1]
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


# ------------------------------------------------------------------------ 4. tiny box: zonotope volume


def test_tiny_box_volume_matches_linearisation(am15, E_nom, ref):
    rel = 1e-4
    p_ini = np.asarray(POSE_A)
    inv = igm(am15, jnp.asarray(p_ini))
    box = unc.modulus_box(am15, rel)
    pts, status, _ = unc.omega_points(am15, box, inv.lengths, inv, n_interior=8)
    assert np.all(status != 1)
    vol = unc.omega_volume(pts)
    # J = dp/dE by central finite differences of the direct model, step = half the box width
    h = rel * E_nom
    stencil = np.concatenate([E_nom + np.diag(h), E_nom - np.diag(h)])
    P, S = ref(stencil, inv)
    assert np.all(S != 1)
    J = (P[:4] - P[4:]).T / (2 * h)  # (3, 4)
    G = J * (2 * h)  # generators: columns scaled by the widths 2 rel E_nom
    zono = sum(abs(np.linalg.det(G[:, list(s)])) for s in itertools.combinations(range(4), 3))
    assert zono > 0
    # nonlinearity over the box ~ rel, finite-difference error ~ rel^2: 1e-3 is a wide margin
    np.testing.assert_allclose(vol, zono, rtol=1e-3)


# ---------------------------------------------------------------------------- 5. Delta p decomposition


def test_decomposition(am15, E_nom, ref, accuracy):
    a = accuracy
    p_ini = np.asarray(POSE_A)
    np.testing.assert_allclose(a["dp_max_vector"], a["dp_n"] + a["delta_p"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(a["dp_max_vector"]), a["dp_max"], rtol=1e-12)
    assert a["dp_max"] >= np.linalg.norm(a["dp_n"])
    # Delta p_n is the direct model at the nominal moduli minus p_ini (re-solved here)
    inv = igm(am15, jnp.asarray(p_ini))
    p_n, s_n = ref(E_nom, inv)
    assert s_n[0] != 1
    np.testing.assert_allclose(a["dp_n"], p_n[0] - p_ini, rtol=0, atol=1e-9)
    # delta p_max: the largest |p - p_n| over Omega, at least that of every vertex image
    Pv, Sv = ref(E_at(E_nom, unit_vertices(4)), inv)
    dv = np.max(np.linalg.norm(Pv[Sv != 1] - p_n[0], axis=1))
    assert a["delta_p_max"] >= dv - 1e-9
    assert a["delta_p_max"] >= np.linalg.norm(a["delta_p"]) - 1e-9


# --------------------------------------------------------------------------------------- 6. bad bounds


@pytest.mark.parametrize(
    "bounds, match",
    [
        ({"E": (1.3e11, 0.7e11)}, r"min > max"),
        ({"E": ([0.7e11, 0.7e11, 1.4e11, 0.7e11], 1.3e11)}, r"min > max at \[\[2\]\]"),
        ({"E": (-1.0e11, 1.3e11)}, r"'E'.*must be > 0"),
        ({"E": (0.0, 1.3e11)}, r"'E'.*must be > 0"),
        ({"area": (0.0, 1e-6)}, r"'area'.*must be > 0"),
        ({"mass": (0.0, 200.0)}, r"'mass'.*must be > 0"),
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


def test_modulus_box_non_positive_nominal(am15):
    with pytest.raises(ValueError, match=r"'E'"):
        unc.modulus_box(am15, 0.3, E_nom=-1e11)
    with pytest.raises(ValueError, match=r"'E'.*must be > 0"):
        unc.modulus_box(am15, 0.3, E_nom=0.0)


def test_modulus_box_negative_nominal_message(am15):
    with pytest.raises(ValueError, match=r"must be > 0"):
        unc.modulus_box(am15, 0.3, E_nom=-1e11)


def test_box_round_trip(am15, E_nom, ebox):
    assert ebox.size == 4 and ebox.names == ("E",)
    np.testing.assert_allclose(np.asarray(ebox.nominal()["E"]), E_nom, rtol=1e-15)
    u = np.array([0.0, 0.25, 0.5, 1.0])
    E = np.asarray(ebox.from_unit(jnp.asarray(u))["E"])
    np.testing.assert_allclose(E, E_at(E_nom, u), rtol=1e-15)
    np.testing.assert_allclose(np.asarray(ebox.to_unit({"E": E})), u, atol=1e-14)
    box = unc.make_box(am15, {"E": (0.7e11, 1.3e11), "mass": (180.0, 220.0)})
    assert box.size == 5
    np.testing.assert_allclose(np.asarray(box.widths()), [0.6e11] * 4 + [40.0])
    mbox = unc.make_box(am15, {"mass": MASS})
    assert mbox.size == 1
    r = unc.apply(am15, mbox.from_unit(jnp.array([0.25])))
    assert float(r.mass) == 190.0 and np.array_equal(np.asarray(r.E), E_nom)


# --------------------------------------------------------------------------- 7. another parameter: mass


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_mass_worst_case_at_a_bound(am15, ref, poses, component_results, sign):
    """The mass coordinate of the searched maximiser is a bound, the one the direct model (re-solved at
    both bounds and inside, moduli at the maximiser's) says is worse; heavier sags lower (sign -1)."""
    masses = np.linspace(*MASS, 5)
    for p in poses:
        p_ini = np.asarray(p)
        inv = igm(am15, jnp.asarray(p_ini))
        wc = component_results[(p, sign)]
        u = np.asarray(wc.u_star)
        E = np.broadcast_to(E_at(np.asarray(am15.E), u[:4]), (5, 4))
        P, S = ref(E, inv, mass=masses)
        assert np.all(S != 1)
        val = sign * (P[:, 2] - p_ini[2])
        assert np.all(np.diff(val) > 0) or np.all(np.diff(val) < 0)  # monotone: the max is at a bound
        i = int(np.argmax(val[[0, -1]]))
        assert i == (1 if sign < 0 else 0)
        assert u[4] == float(i)
        np.testing.assert_allclose(float(wc.value), val[[0, -1]][i], rtol=1e-9)


# ------------------------------------------------------------------- 8. gradient of the search objective


def test_objective_gradient_vs_finite_differences(am15, E_nom, ref, ebox):
    grad = jax.jit(
        lambda u, inv, p_ini: jax.grad(
            lambda v: unc._objective(am15, ebox, inv.lengths, inv, p_ini, None, 1.0)(v)[0]
        )(u)
    )
    h = 1e-4
    for p, u in [(POSE_A, [0.2, 0.7, 0.4, 0.9]), ((2.0, 1.0, 11.0), [0.6, 0.1, 0.8, 0.3])]:
        p_ini = np.asarray(p)
        u = np.asarray(u)
        inv = igm(am15, jnp.asarray(p_ini))
        g = np.asarray(grad(jnp.asarray(u), inv, jnp.asarray(p_ini)))
        U = np.concatenate([u + h * np.eye(4), u - h * np.eye(4)])
        P, S = ref(E_at(E_nom, U), inv)
        assert np.all(S != 1)
        f = np.linalg.norm(P - p_ini, axis=1)
        fd = (f[:4] - f[4:]) / (2 * h)
        np.testing.assert_allclose(g, fd, rtol=1e-6, atol=1e-8 * np.max(np.abs(fd)))
    # at d = p - p_ref = 0 (p_ref the nominal position, u the centre) the norm's gradient is finite: 0
    inv = igm(am15, jnp.asarray(POSE_A))
    p_n, _ = ref(E_nom, inv)
    g0 = np.asarray(grad(jnp.full(4, 0.5), inv, jnp.asarray(p_n[0])))
    assert np.all(np.isfinite(g0))
