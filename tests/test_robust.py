"""Robust compensation (`cdpr_jax.uncertainty.robust`): the lengths that minimise the worst case over the
modulus box.

Every worst case here is recomputed independently: the batched direct model (`batch.direct_batch`, from
the rigid inverse model's start, Newton then Dogleg) at every vertex of the box, the vertices written in
numpy. Checks: the robust worst case is below the nominal compensation's and no small change of any
length lowers it (a local minimax); the envelope gradient against central differences of the vertex max;
a box of zero width gives back the nominal compensation; the tension window bounds the nominal tensions
(and is reported active); the CLI's `robust` object on the accuracy paper's P2.
"""

from __future__ import annotations

import dataclasses
import itertools

import jax
import numpy as np
import pytest

from cdpr_jax import Status
from cdpr_jax.batch import compensate_batch, direct_batch, inverse_batch, robust_compensate_batch
from cdpr_jax.statics.equilibrium import inverse_geometry
from cdpr_jax.uncertainty import box as unc
from cdpr_jax.uncertainty.robust import envelope_gradient, vertex_solves

P = np.array([28.86, 0.0, 5.0])  # the 3-cable robot's P1
REL = 0.3


def vertex_moduli(robot, rel=REL):
    """The box's vertices `E_nom (1 +- rel)` (numpy, first cable slowest), then the nominal moduli."""
    E = np.asarray(robot.E, dtype=float)
    V = np.array(list(itertools.product(*[((1 - rel) * e, (1 + rel) * e) for e in E])))
    return np.concatenate([V, E[None]])


def solve_rows(robot, p, lengths, rel=REL):
    """The direct model at every vertex (and, last, the nominal moduli) for each row of `lengths`
    (`(r, m)`), in one batched call: `(positions (r, v + 1, 3), platform tensions (r, v + 1, m))`."""
    E = vertex_moduli(robot, rel)
    L = np.asarray(lengths, dtype=float).reshape(-1, robot.n_cables)
    n = len(E)
    inv = inverse_batch(robot, np.repeat(p[None], len(L) * n, 0))
    d = direct_batch(robot, np.repeat(L, n, 0), np.tile(E, (len(L), 1)), inv)
    assert np.all(np.asarray(d.status) != Status.NOT_CONVERGED)
    return np.asarray(d.p).reshape(len(L), n, 3), np.asarray(d.tension_platform).reshape(len(L), n, -1)


def robust_one(robot, box, p):
    """`robust_compensate_batch` at one pose (the batch program, as the CLI runs it), its fields as host
    arrays."""
    out = robust_compensate_batch(robot, box, p[None])
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[0], out)


def worst(positions, p):
    return np.max(np.linalg.norm(positions[..., :-1, :] - p, axis=-1), axis=-1)


@pytest.fixture(scope="module")
def box(robot):
    return unc.modulus_box(robot, REL)


@pytest.fixture(scope="module")
def result(robot, box):
    return robust_one(robot, box, P)


def test_robust_lowers_the_worst_case_to_a_local_minimax(robot, result):
    r = result
    assert int(r.status) == Status.CONVERGED and r.iterations >= 1
    np.testing.assert_allclose(r.nominal_lengths, compensate_batch(robot, P[None]).lengths[0], atol=1e-9)
    m, h = robot.n_cables, 1e-3
    probes = [r.lengths, r.nominal_lengths]
    probes += [r.lengths + s * h * e for e in np.eye(m) for s in (1, -1)]
    pos, _ = solve_rows(robot, P, np.array(probes))
    f = worst(pos, P)
    assert f[1] == pytest.approx(float(r.value_nominal), rel=1e-6)
    assert f[0] == pytest.approx(float(r.value), rel=1e-6)
    assert f[0] < 0.9 * f[1]  # 110 -> 93 mm
    assert np.all(f[2:] > f[0])  # a millimetre on any cable, either way, makes it worse
    # the robust lengths move the nominal equilibrium off p_d on purpose (upwards: the soft vertex drops
    # more than the stiff one rises)
    np.testing.assert_allclose(pos[0, -1], r.p_nominal, atol=1e-9)
    assert r.p_nominal[2] - P[2] > 0.01
    # several vertices share the worst case at a minimax point
    act = np.linalg.norm(pos[0, :-1] - P, axis=-1) >= (1 - 1e-3) * f[0]
    np.testing.assert_array_equal(act, r.active)
    assert act.sum() >= 2


def test_envelope_gradient_matches_finite_differences(robot, box, result):
    """At the nominal compensation one vertex (all cables soft) is the worst: the envelope gradient of the
    vertex max is that vertex's, against central differences of the recomputed max."""
    L = result.nominal_lengths
    vs = jax.jit(vertex_solves)(robot, box, L, inverse_geometry(robot, P))
    value, grad, i = (np.asarray(x) for x in envelope_gradient(vs.p[:-1], vs.dp_dL[:-1], P))
    m, h = robot.n_cables, 1e-5
    pos, _ = solve_rows(robot, P, np.array([L] + [L + s * h * e for e in np.eye(m) for s in (1, -1)]))
    r = np.linalg.norm(pos[0, :-1] - P, axis=-1)
    assert np.sort(r)[-1] - np.sort(r)[-2] > 1e-3 and np.argmax(r) == i  # a unique active vertex
    assert value == pytest.approx(r.max(), rel=1e-9)
    f = worst(pos[1:], P).reshape(m, 2)
    np.testing.assert_allclose(grad, (f[:, 0] - f[:, 1]) / (2 * h), rtol=1e-5)


def test_zero_width_box_gives_the_nominal_compensation(robot):
    """No uncertainty: the worst case of the nominal compensation is nil, and nothing moves."""
    E = np.asarray(robot.E)
    flat = unc.make_box(robot, {"E": (E, E)})
    r = robust_one(robot, flat, P)
    assert int(r.status) == Status.CONVERGED
    assert r.value_nominal < 1e-9 and r.value <= r.value_nominal
    np.testing.assert_allclose(r.lengths, r.nominal_lengths, rtol=0, atol=1e-9)


def test_tension_window_bounds_the_nominal_tensions(robot, box, result):
    """The robust lengths raise the platform, which raises the tensions; with the window's top between
    the nominal compensation's tensions and the unconstrained robust ones, the robust solution stops at
    the window (reported active), still better than the nominal compensation."""
    _, T = solve_rows(robot, P, np.array([result.lengths, result.nominal_lengths]))
    T_rob, T_nom = T[0, -1], T[1, -1]
    assert np.all(T_rob > T_nom + 0.3)  # +0.56 N
    narrow = dataclasses.replace(robot, tension_max=T_nom + 0.75 * (T_rob - T_nom))
    r = robust_one(narrow, box, P)
    assert int(r.status) == Status.CONVERGED and bool(r.window_active)
    pos, T = solve_rows(narrow, P, r.lengths[None])
    assert np.all(T[0, -1] <= np.asarray(narrow.tension_max))
    f = worst(pos, P)[0]
    assert f == pytest.approx(float(r.value), rel=1e-6)
    assert float(result.value) < f < float(r.value_nominal)


def test_cli_compensate_robust_json(am15, ebox_vertices, capsys):
    """`cdpr-jax compensate --robust` on am15 at P2: the robust worst case (the independent search's)
    equals the largest error over the 16 vertices recomputed here, is below the nominal compensation's,
    and the gain is their difference; the keys of the plain command stay. (The README's command, with `-q`:
    `tests/test_readme.py` leaves it to this test.)"""
    import json

    from cdpr_jax.cli import main

    p = np.array([0.0, 0.0, 13.25])
    assert main(["-q", "compensate", "--robot", "am15", "--at", "0,0,13.25", "--robust", "--json"]) == 0
    rep = json.loads(capsys.readouterr().out)
    for key in ("lengths_m", "rigid_lengths_m", "tension_N", "residual_mm", "dp_max_mm", "dp_max_vector_mm",
                "delta_p_mm", "dp_n_mm", "uncompensated", "status", "failed_checks"):
        assert key in rep
    rob = rep["robust"]
    assert rob["status"] == "converged" and rep["failed_checks"] == []
    for key in ("lengths_m", "dp_max_mm", "gain_mm", "gain_ratio", "p_nominal_m", "tension_N", "status"):
        assert key in rob
    _, E = ebox_vertices
    E = np.concatenate([E, np.asarray(am15.E)[None]])
    inv = inverse_batch(am15, np.repeat(p[None], len(E), 0))
    d = direct_batch(am15, np.repeat(np.asarray(rob["lengths_m"])[None], len(E), 0), E, inv)
    pos = np.asarray(d.p)
    assert 1e3 * np.max(np.linalg.norm(pos[:-1] - p, axis=1)) == pytest.approx(rob["dp_max_mm"], rel=1e-6)
    np.testing.assert_allclose(pos[-1], rob["p_nominal_m"], atol=1e-9)
    np.testing.assert_allclose(np.asarray(d.tension_platform)[-1], rob["tension_N"], rtol=1e-9)
    assert rob["dp_max_mm"] < 0.9 * rep["dp_max_mm"]  # 184 -> 155 mm
    assert rob["gain_mm"] == pytest.approx(rep["dp_max_mm"] - rob["dp_max_mm"], rel=1e-12)
    assert rob["gain_ratio"] == pytest.approx(rep["dp_max_mm"] / rob["dp_max_mm"], rel=1e-12)
