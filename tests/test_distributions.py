"""The tension distributions of `statics.tension_distribution` against scipy and numpy on random poses.

Three robots, 340 random poses each (1020): a point mass with 4 and with 8 cables, and a suspended rigid
body with 8 cables (`W = [u_i; (b_i - p) x u_i]`, as `statics.equilibrium.structure_matrix` builds it),
each pose with its own random window, so that about half of the poses are infeasible. Every method runs
once per robot, vmapped over all its poses (one compile per method and shape), and is checked against an
independent reference (`benchmarks/scipy_distributions.py`):

- the LPs (`min-1-norm`, `min-inf-norm`, `far-from-bounds`) against `scipy.optimize.linprog` (HiGHS), its
  vertex solved again exactly from the constraints its multipliers mark active: the feasible / infeasible
  flags agree on every pose, and the tensions agree to 1e-8 of the window's scale wherever those active
  constraints pin the optimum (unique); the far-from-bounds ties against the minimum 2-norm on the optimal
  face (SLSQP);
- the weighted 2-norm against SLSQP polished on its active set (exact equality-constrained QP, KKT signs
  checked);
- the closed forms against numpy (`pinv`, Pott's improved loop written out);
- the barycentre against scipy's polygon (`HalfspaceIntersection`, `ConvexHull`, the shoelace centroid)
  in `scipy.linalg.null_space` coordinates;
- forward-mode derivatives against central differences (two methods, to keep the test cheap: an LP's
  polished vertex with its variable `t`, and the barycentre's polygon).
"""

from __future__ import annotations

import dataclasses
import functools
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

import cdpr_jax  # noqa: F401  (float64 on)
from cdpr_jax.statics import tension_distribution as td

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from scipy_distributions import (  # noqa: E402
    LP_KINDS,
    barycentre,
    closed_form,
    improved_closed_form,
    lp_reference,
    qp_reference,
)

MG = 3000.0
POSES = 340
TOL = 1e-8  # of the window's scale max(tau_max)


# --------------------------------------------------------------------------------------------------------
# random robots and windows


def _point_mass(rng, m, k):
    Ws, fs = [], []
    for _ in range(k):
        angles = np.sort(rng.uniform(0, 2 * np.pi / m, m) + 2 * np.pi * np.arange(m) / m)
        radius = rng.uniform(40.0, 60.0, m)
        exits = np.stack([radius * np.cos(angles), radius * np.sin(angles), rng.uniform(40.0, 50.0, m)], 1)
        p = np.array([*rng.uniform(-20.0, 20.0, 2), rng.uniform(0.0, 30.0)])
        d = exits - p
        Ws.append((d / np.linalg.norm(d, axis=1, keepdims=True)).T)
        fs.append(np.array([0.0, 0.0, MG]) + rng.normal(0, 0.05 * MG, 3))
    return np.array(Ws), np.array(fs)


def _rotation(a):
    c, s = np.cos, np.sin
    Rz = np.array([[c(a[2]), -s(a[2]), 0], [s(a[2]), c(a[2]), 0], [0, 0, 1]])
    Ry = np.array([[c(a[1]), 0, s(a[1])], [0, 1, 0], [-s(a[1]), 0, c(a[1])]])
    Rx = np.array([[1, 0, 0], [0, c(a[0]), -s(a[0])], [0, s(a[0]), c(a[0])]])
    return Rz @ Ry @ Rx


def _rigid_body(rng, m, k):
    """A suspended platform (exits around a 12 x 10 m frame at 6 m, crossed attachments on a box)."""
    Ws, fs = [], []
    ang = 2 * np.pi * (np.arange(m) + 0.5) / m
    angb = ang + np.pi / m * (-1) ** np.arange(m)
    for _ in range(k):
        exits = np.stack([6 * np.cos(ang), 5 * np.sin(ang), np.full(m, 6.0)], 1) + rng.normal(0, 0.3, (m, 3))
        B = np.stack([0.6 * np.cos(angb), 0.5 * np.sin(angb), 0.3 * (-1) ** np.arange(m)], 1)
        B += rng.normal(0, 0.05, (m, 3))
        p = np.array([*rng.uniform(-2, 2, 2), rng.uniform(1, 3)])
        R = _rotation(rng.normal(0, 0.1, 3))
        b = p + B @ R.T
        u = (exits - b) / np.linalg.norm(exits - b, axis=1, keepdims=True)
        w = np.array([0.0, 0.0, -MG])
        Ws.append(np.concatenate([u.T, np.cross(b - p, u).T]))
        fs.append(-np.concatenate([w, np.cross(R @ rng.normal(0, 0.05, 3), w)]))
    return np.array(Ws), np.array(fs)


ROBOTS = {  # (W and f, lowest tau_min, range of the window widths), N
    "pm4": (lambda rng: _point_mass(rng, 4, POSES), 800.0, (800.0, 4000.0)),
    "pm8": (lambda rng: _point_mass(rng, 8, POSES), 600.0, (300.0, 2000.0)),
    "rb8": (lambda rng: _rigid_body(rng, 8, POSES), 300.0, (500.0, 3000.0)),
}


@functools.cache
def poses(name):
    """`(W, f, lo, hi)`: the robot's random poses and windows."""
    make, lo_max, width = ROBOTS[name]
    rng = np.random.default_rng(sorted(ROBOTS).index(name) + 1)
    W, f = make(rng)
    m = W.shape[2]
    lo = rng.uniform(0, lo_max, (POSES, m))
    return W, f, lo, lo + rng.uniform(*width, (POSES, m))


@functools.cache
def lp_references(name, kind):
    """`lp_reference` of every pose of the robot."""
    return [lp_reference(kind, *(x[i] for x in poses(name))) for i in range(POSES)]


@functools.cache
def cases(name):
    """`(W, f, lo, hi, box)`: the poses, and whether each window holds any tensions (linprog)."""
    return (*poses(name), np.array([r[0] for r in lp_references(name, "one")]))


def solved(name, method):
    """The method (an object or a name) on every pose of the robot: one vmapped, jitted call."""
    return _solved(name, td.get_distribution(method))


@functools.cache
def _program(method):
    return jax.jit(jax.vmap(functools.partial(td.distribute_tensions, method=method)))


@functools.cache
def _solved(name, method):
    return jax.tree.map(np.asarray, _program(method)(*cases(name)[:4]))


def _scale(hi):
    return np.max(hi, axis=-1)


# --------------------------------------------------------------------------------------------------------
# tests


@pytest.mark.parametrize("method", list(LP_KINDS))
@pytest.mark.parametrize("robot", list(ROBOTS))
def test_lp_distributions_match_linprog(robot, method):
    W, f, lo, hi, box = cases(robot)
    out = solved(robot, td.DISTRIBUTIONS[method])
    kind = LP_KINDS[method]
    errors, ties = [], []
    for i, (feasible, ref, unique, t) in enumerate(lp_references(robot, kind)):
        assert feasible == box[i]
        assert bool(out.feasible[i]) == feasible, f"pose {i}: linprog's feasible is {feasible}"
        if not feasible:
            continue
        tau = out.tau[i]
        assert np.all(tau >= lo[i]) and np.all(tau <= hi[i])
        assert out.residual[i] <= 1e-8 * np.linalg.norm(f[i])
        if unique:
            errors.append(np.max(np.abs(tau - ref)) / _scale(hi[i]))
        elif kind == "far":  # a tie: the minimum 2-norm on the optimal face
            t = t - 1e-9 * _scale(hi[i])
            m = W.shape[2]
            face = qp_reference(W[i], f[i], lo[i] + t, hi[i] - t, np.ones(m), np.zeros(m))
            ties.append(np.max(np.abs(tau - face)) / _scale(hi[i]))
    errors = np.array(errors)
    print(f"\n{robot} {method}: {box.sum()} feasible of {POSES}, {errors.size} unique optima, max error "
          f"{errors.max():.1e} of the scale; {len(ties)} ties, max {max(ties, default=0.0):.1e}")
    assert errors.size >= 0.6 * box.sum() and box.sum() >= 0.25 * POSES and (~box).sum() >= 0.2 * POSES
    assert errors.max() <= TOL
    assert max(ties, default=0.0) <= 1e-7  # the face is the reference's, 1e-9 of the scale inside
    # infeasible poses: flagged, the tensions in the window (not a solution)
    bad = ~box
    assert np.all(out.tau[bad] >= lo[bad]) and np.all(out.tau[bad] <= hi[bad])
    assert np.all(out.residual[bad] > 1e-8 * np.linalg.norm(f[bad], axis=1))


@pytest.mark.parametrize("robot", list(ROBOTS))
def test_weighted_min_norm_matches_slsqp(robot):
    W, f, lo, hi, box = cases(robot)
    out = solved(robot, td.DISTRIBUTIONS["weighted-2-norm"])
    np.testing.assert_array_equal(out.feasible, box)
    errors = []
    for i in np.nonzero(box)[0]:
        ref = qp_reference(W[i], f[i], lo[i], hi[i], 1.0 / (hi[i] - lo[i]) ** 2, 0.5 * (lo[i] + hi[i]))
        errors.append(np.max(np.abs(out.tau[i] - ref)) / _scale(hi[i]))
    print(f"\n{robot} weighted-2-norm: max error {max(errors):.1e} of the scale")
    assert max(errors) <= TOL


def test_weights_and_reference_given_per_cable():
    W, f, lo, hi, box = cases("pm4")
    d, r = (0.5, 1.0, 2.0, 4.0), (900.0, 1100.0, 1000.0, 1300.0)
    out = solved("pm4", td.MinNorm(weights=d, reference=r))
    np.testing.assert_array_equal(out.feasible, box)
    for i in np.nonzero(box)[0][:50]:
        ref = qp_reference(W[i], f[i], lo[i], hi[i], np.array(d), np.array(r))
        np.testing.assert_allclose(out.tau[i], ref, rtol=0, atol=TOL * _scale(hi[i]))


@pytest.mark.parametrize("robot", list(ROBOTS))
def test_closed_forms_match_numpy(robot):
    W, f, lo, hi, box = cases(robot)
    cf, icf = solved(robot, td.ClosedForm()), solved(robot, td.ImprovedClosedForm())
    n_cf = n_icf = 0
    for i in range(POSES):
        s = _scale(hi[i])
        ref = closed_form(W[i], f[i], lo[i], hi[i])
        inside = np.all(ref >= lo[i] - 1e-9 * s) and np.all(ref <= hi[i] + 1e-9 * s)
        assert bool(cf.feasible[i]) == inside
        if inside:
            n_cf += 1
            np.testing.assert_allclose(cf.tau[i], ref, rtol=0, atol=1e-10 * s)
        ok, ref = improved_closed_form(W[i], f[i], lo[i], hi[i])
        assert bool(icf.feasible[i]) == ok
        if ok:
            n_icf += 1
            np.testing.assert_allclose(icf.tau[i], ref, rtol=0, atol=1e-10 * s)
    print(f"\n{robot}: closed form feasible on {n_cf}, improved on {n_icf}, the window on {box.sum()}")
    # a feasible closed form is a valid distribution; the improved one finds more of them
    assert np.all(box[cf.feasible]) and np.all(box[icf.feasible])
    assert n_cf < n_icf <= box.sum()


@pytest.mark.parametrize("robot", ["pm4", "rb8"])
def test_barycentre_matches_scipy_polygon(robot):
    W, f, lo, hi, box = cases(robot)
    out = solved(robot, td.Barycentre())
    errors = []
    for i in range(POSES):
        ref = barycentre(W[i], f[i], lo[i], hi[i])
        if ref is None:  # no tensions (or a polygon of no area: none among these poses)
            continue
        errors.append(np.max(np.abs(out.tau[i] - ref)) / _scale(hi[i]))
    np.testing.assert_array_equal(out.feasible, box)
    print(f"\n{robot} barycentre: {len(errors)} polygons, max error {max(errors):.1e} of the scale")
    assert max(errors) <= TOL
    if robot == "rb8":
        assert int(np.max(out.iterations)) >= 5  # vertices of the largest polygon


def test_barycentre_of_other_redundancies_is_an_error():
    W, f, lo, hi, _ = cases("pm8")
    with pytest.raises(ValueError, match="redundancy m - n = 8 - 3 = 5"):
        td.distribute_tensions(W[0], f[0], lo[0], hi[0], method="barycentre")


def test_default_is_min_norm_bit_for_bit():
    """`distribute_tensions` without a method is `MinNorm()` and `"min-2-norm"`, the same program."""
    W, f, lo, hi, box = cases("rb8")
    default = jax.tree.map(np.asarray, jax.jit(jax.vmap(td.distribute_tensions))(W, f, lo, hi))
    named = solved("rb8", "min-2-norm")
    for a, b in zip(jax.tree.leaves(default), jax.tree.leaves(named), strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(default.feasible, box)
    assert solved("rb8", td.MinNorm()) is named  # equal and hashable: one cache entry


def test_registry_and_options():
    assert list(td.DISTRIBUTIONS) == [
        "min-2-norm", "weighted-2-norm", "min-1-norm", "min-inf-norm", "closed-form", "improved-closed-form",
        "barycentre", "far-from-bounds"]
    for name, method in td.DISTRIBUTIONS.items():
        assert td.get_distribution(name) is method and td.get_distribution(method) is method
        again = type(method)(**{x.name: getattr(method, x.name) for x in dataclasses.fields(method)})
        assert again == method and hash(again) == hash(method)
        assert method.differentiable
    assert td.MinNorm(weights=[1, 2, 3]) == td.MinNorm(weights=(1.0, 2.0, 3.0))  # lists become tuples
    with pytest.raises(ValueError, match="unknown tension distribution 'min-3-norm'"):
        td.get_distribution("min-3-norm")
    for bad in ({"weights": "cable"}, {"weights": (1.0, -1.0)}, {"reference": "centre"}):
        with pytest.raises(ValueError):
            td.MinNorm(**bad)
    W, f, lo, hi, box = cases("pm4")
    i = int(np.nonzero(box & (solved("pm4", "min-2-norm").iterations > 0))[0][0])
    args = (W[i], f[i], lo[i], hi[i])
    with pytest.raises(ValueError, match="3 values for 4 cables"):
        td.distribute_tensions(*args, method=td.MinNorm(weights=(1.0, 2.0, 3.0)))
    with pytest.raises(ValueError, match="ClosedForm has no max_iter"):
        td.distribute_tensions(*args, method="closed-form", max_iter=3)
    # `max_iter` / `tol` reach the method: without iterations the minimum norm stays at its start, the
    # unconstrained minimum norm, outside the window here
    full = td.distribute_tensions(*args)
    none = td.distribute_tensions(*args, max_iter=0)
    assert bool(full.feasible) and int(full.iterations) > 0
    assert not bool(none.feasible) and int(none.iterations) == 0


@pytest.mark.parametrize("method", ["min-inf-norm", "barycentre"])
def test_gradients_match_finite_differences(method):
    """Forward-mode derivatives in a random direction of `(W, f, tau_min, tau_max)` against central
    differences (the vmapped programs above, on all the rigid body's poses), on feasible poses whose
    tensions are the same smooth function of the data at both ends (no change of active set between them)."""
    W, f, lo, hi, box = cases("rb8")
    mth = td.get_distribution(method)
    rng = np.random.default_rng(0)
    data = (W, f, lo, hi)
    dirs = [s * rng.normal(size=x.shape) for s, x in zip((0.01, 10.0, 5.0, 5.0), data, strict=True)]
    eps = 1e-5
    plus = _program(mth)(*[x + eps * d for x, d in zip(data, dirs, strict=True)])
    minus = _program(mth)(*[x - eps * d for x, d in zip(data, dirs, strict=True)])
    fd = (np.asarray(plus.tau) - np.asarray(minus.tau)) / (2 * eps)
    idx = np.nonzero(box)[0][:16]

    @jax.jit
    def jvp(*args):
        def tau(*a):
            return td.distribute_tensions(*a, method=mth).tau
        return jax.vmap(lambda *a: jax.jvp(tau, a[:4], a[4:])[1])(*args)

    jv = np.asarray(jvp(*[x[idx] for x in data], *[d[idx] for d in dirs]))
    err = np.max(np.abs(jv - fd[idx]), axis=1) / np.max(np.abs(fd[idx]), axis=1)
    print(f"\n{method}: relative error of the derivatives on {idx.size} poses: max {err.max():.1e}")
    assert np.all(err <= 1e-6)


def test_no_lapack_call_under_vmap():
    """No method calls a LAPACK kernel under `vmap` (`core.elimination`, and the default's partial pivoting
    `block_arrow.pivoted_solve`; a batched LAPACK kernel is what the XLA-CPU deadlock with several host
    devices involves)."""
    for name, method in td.DISTRIBUTIONS.items():
        text = _program(method).lower(*poses("rb8")).as_text()  # the programs the other tests run
        assert "custom_call" not in text, name
