"""`cdpr_jax.beyond.design`: the worst case over a region of poses as a function of design parameters, its
gradient, and the projected-Adam optimisation, on `am15` and a region of three poses.

The references are independent of `design`: the robot of a design is built here in numpy (winch heights,
the cable family scaled by its area, the platform mass), and the objective is recomputed with the
package's batched models (`compensate_batch` or `inverse_batch` for the lengths, `direct_batch` at every
vertex of the modulus box, written here in numpy); the gradient is checked against central differences
of that recomputation, and against two physical facts: a shorter (stiffer) dead segment lowers the
error, and scaling the platform mass with the cable family leaves the geometry nearly unchanged (only the
pulleys' own weight does not scale)."""

from __future__ import annotations

import dataclasses
import itertools
import json

import numpy as np
import pytest

from cdpr_jax.batch import compensate_batch, direct_batch, inverse_batch
from cdpr_jax.beyond import design as dz
from cdpr_jax.core.status import Status

POSES = np.array([[0.0, 0.0, 5.0], [1.0, -1.0, 8.0], [-1.5, 1.5, 10.0]])
NAMES = ("winch_z_shared", "area", "mass")


def built(robot, winch_z=None, area=None, mass=None):
    """The robot with these design values, set in numpy (the independent reading of the registry)."""
    changes = {}
    if winch_z is not None:
        w = np.array(robot.winch_exits, dtype=float)
        w[:, 2] = winch_z
        changes["winch_exits"] = w
    if area is not None:
        s = area / np.mean(np.asarray(robot.area))
        for k in ("area", "linear_mass", "breaking_load", "tension_min", "tension_max"):
            changes[k] = np.asarray(getattr(robot, k)) * s
    if mass is not None:
        changes["mass"] = np.asarray(mass, dtype=float)
    return dataclasses.replace(robot, **changes)


def worst_over_vertices(robot, poses, rel=0.3, compensated=True):
    """Per pose, max over the 16 moduli vertices of |p - p_d| (m), from the batched models."""
    E0 = np.asarray(robot.E, dtype=float)
    V = np.array(list(itertools.product(*[((1 - rel) * e, (1 + rel) * e) for e in E0])))
    inv = inverse_batch(robot, poses)
    L = np.asarray(compensate_batch(robot, poses).lengths) if compensated else np.asarray(inv.lengths)
    pose = np.repeat(np.arange(len(poses)), len(V))
    rows = inverse_batch(robot, poses[pose])
    d = direct_batch(robot, L[pose], np.tile(V, (len(poses), 1)), rows)
    assert np.all(np.asarray(d.status) != Status.NOT_CONVERGED)
    return np.linalg.norm(np.asarray(d.p) - poses[pose], axis=1).reshape(len(poses), -1).max(axis=1)


@pytest.fixture(scope="module")
def space(am15):
    return dz.make_space(am15, NAMES)


@pytest.fixture(scope="module")
def box(am15):
    from cdpr_jax.uncertainty.box import modulus_box

    return modulus_box(am15, 0.3)


@pytest.fixture(scope="module")
def nominal(am15, space, box):
    return dz.objective(am15, space, POSES, box)


def test_objective_is_the_vertex_worst_case(am15, nominal):
    ref = worst_over_vertices(am15, POSES)
    np.testing.assert_allclose(nominal.worst, ref, rtol=1e-9)
    assert nominal.error == pytest.approx(ref.max(), rel=1e-9)
    assert nominal.status == Status.CONVERGED and nominal.violation <= dz.VIOLATION_TOL
    assert nominal.value == pytest.approx(nominal.error) and nominal.n_failed == 0


def test_gradient_matches_central_differences(am15, space, nominal):
    """d objective / d (winch height, area, mass) against central differences of the recomputation."""
    lo, hi = (np.array([np.ravel(np.asarray(b[k]))[0] for k in space.names])
              for b in (space.ranges.lo, space.ranges.hi))
    base = {"winch_z": 0.0, "area": float(np.mean(am15.area)), "mass": float(am15.mass)}
    steps = {"winch_z": 1e-3, "area": 1e-4 * base["area"], "mass": 1e-3}
    for i, name in enumerate(("winch_z", "area", "mass")):
        h = steps[name]
        f = [worst_over_vertices(built(am15, **{name: base[name] + s * h}), POSES).max() for s in (1, -1)]
        fd = (f[0] - f[1]) / (2 * h)
        assert nominal.grad[i] / (hi[i] - lo[i]) == pytest.approx(fd, rel=1e-4), name
    # physics: a shorter dead segment (winch raised) is stiffer: less error
    assert nominal.grad[0] < 0
    # the platform mass scaled with the cable family leaves the equilibria unchanged, but for the pulleys'
    # own weight: d/dlog(area) + d/dlog(mass) ~ 0, and the mass alone makes the error grow
    g_log = nominal.grad[1:] / (hi[1:] - lo[1:]) * np.array([base["area"], base["mass"]])
    assert g_log[1] > 0 and abs(g_log.sum()) < 0.02 * abs(g_log[1])


def test_rigid_lengths_gradient(am15, box):
    """Uncompensated (rigid inverse model) lengths: Delta p_max's worst case, far larger, and its
    derivative in the winch height against central differences."""
    sp = dz.make_space(am15, ["winch_z_shared"])
    rigid = dz.Settings(compensated=False)
    ev = dz.objective(am15, sp, POSES, box, settings=rigid)
    ref = worst_over_vertices(am15, POSES, compensated=False)
    assert ev.error == pytest.approx(ref.max(), rel=1e-9)
    h = 1e-3
    f = [worst_over_vertices(built(am15, winch_z=s * h), POSES, compensated=False).max() for s in (1, -1)]
    width = float(sp.ranges.hi["winch_z_shared"] - sp.ranges.lo["winch_z_shared"])
    assert ev.grad[0] / width == pytest.approx((f[0] - f[1]) / (2 * h), rel=1e-4)
    comp = dz.objective(am15, sp, POSES, box)
    assert ev.error > 2 * comp.error  # compensation removes Delta p_n


def test_pnorm_between_mean_and_max(am15, space, box, nominal):
    ev = dz.objective(am15, space, POSES, box, settings=dz.Settings(kind="pnorm", p=4.0))
    w = nominal.worst
    assert np.mean(w) < ev.error < np.max(w)
    assert ev.error == pytest.approx(np.mean(w**4) ** 0.25, rel=1e-12)


def test_optimisation_lowers_the_error_and_keeps_the_region_accessible(am15, box):
    res = dz.optimise(am15, ["winch_z_shared"], POSES, box, steps=3, learning_rate=0.3)
    z = float(res.parameters_after["winch_z_shared"])
    assert res.after.error < res.before.error and z > 0
    assert res.status == Status.CONVERGED and len(res.history["value"]) == 4
    solves = np.asarray(res.history["solves"])  # per evaluation: rows, retried, unconverged
    assert solves.shape == (4, 3) and np.all(solves[:, 0] == len(POSES) * (1 + 16))
    assert tuple(res.solves_total) == tuple(solves.sum(axis=0)) and res.after.solves.unconverged == 0
    assert list(res.after.solves) == solves[res.best_step].tolist()
    # independent recomputation at the optimum: the robot file's fields, the inverse model's accessibility,
    # the compensated equilibrium in the window, the worst case over the vertices
    r = built(am15, winch_z=z)
    np.testing.assert_allclose(np.asarray(res.robot.winch_exits), np.asarray(r.winch_exits), atol=1e-12)
    inv = inverse_batch(r, POSES)
    assert np.all(inv.accessible)
    c = compensate_batch(r, POSES)
    d = direct_batch(r, np.asarray(c.lengths), None, inv)
    assert np.all(np.asarray(d.status) == Status.CONVERGED)
    np.testing.assert_allclose(d.p, POSES, atol=1e-6)
    assert worst_over_vertices(r, POSES).max() == pytest.approx(res.after.error, rel=1e-9)


def test_projection_keeps_the_design_in_its_ranges(am15, box):
    """A learning rate of twice the range: every iterate is projected back into [0, 1]."""
    res = dz.optimise(am15, ["winch_z_shared"], POSES, box, steps=2, learning_rate=2.0)
    u = res.history["u"]
    assert np.all((u >= 0) & (u <= 1)) and np.any(u == 1.0)
    z = float(res.parameters_after["winch_z_shared"])
    assert 0.0 <= z <= 15.0 - dz.CLEARANCE_M


def test_space_validation(am15):
    with pytest.raises(ValueError, match="unknown parameter"):
        dz.make_space(am15, ["winch_height"])
    with pytest.raises(ValueError, match="same robot fields"):
        dz.make_space(am15, ["winch_z", "winch_z_shared"])
    with pytest.raises(ValueError, match="outside"):
        dz.make_space(am15, ["mass"], {"mass": (300.0, 400.0)})
    with pytest.raises(ValueError, match="within 1 m"):
        dz.make_space(am15, ["winch_z", "exits_z"])
    sp = dz.make_space(am15, ["cable_diameter", "pretension_shared"])
    v = sp.values(am15)
    assert float(v["cable_diameter"]) == pytest.approx(1e3 * np.sqrt(4 * 7.1675e-6 / np.pi))
    assert float(v["pretension_shared"]) == pytest.approx(510.0 / 10290.0)
    with pytest.raises(ValueError, match="moduli E only"):
        from cdpr_jax.uncertainty.box import make_box

        dz.objective(am15, sp, POSES, make_box(am15, {"mass": (190.0, 210.0)}))


def test_cli_design_json(am15, tmp_path, capsys):
    """`cdpr-jax design`: before/after, the verification by the worst-case search on a denser grid (its
    value is at least the vertex maximum of the same poses, recomputed here), and the optimised robot file
    loads back with the new winch height. The command ends with one line of the direct solves' totals
    over the optimisation (on stderr with `--json`), which are the JSON history's sums: per evaluation
    the compensated equilibrium and the 16 vertices at each of the 2 poses."""
    import re

    from cdpr_jax import load_robot
    from cdpr_jax.cli import main

    out = tmp_path / "opt.toml"
    args = ["-q", "design", "--robot", "am15", "--vary", "winch_z_shared", "--region", "-1,1,-1,1,5,9",
            "--grid", "1,1,2", "--verify-grid", "2,1,2", "--steps", "2", "--learning-rate", "0.3",
            "--json", "--write-robot", str(out)]
    assert main(args) == 0
    captured = capsys.readouterr()
    rep = json.loads(captured.out)
    lines = [ln for ln in (captured.out + captured.err).splitlines() if ln.startswith("design:")]
    assert len(lines) == 1 and captured.err.rstrip().splitlines()[-1] == lines[0]
    m = re.fullmatch(r"design: (\d+) steps; (\d+) of (\d+) rows were solved again by the robust solver; "
                     r"(\d+) left unconverged", lines[0])
    assert m, lines[0]
    steps, retried, rows, unconverged = map(int, m.groups())
    hist = np.array(rep["history_solves"])
    assert steps == 2 and hist.shape == (3, 3)
    assert np.all(hist[:, 0] == 2 * (1 + 16))
    assert [rows, retried, unconverged] == hist.sum(axis=0).tolist()
    assert rep["solves"] == {"rows": rows, "retried": retried, "unconverged": unconverged}
    assert 0 <= unconverged <= retried <= rows
    for key in ("objective_before_mm", "objective_after_mm", "parameters_before", "parameters_after",
                "status", "constraint_violation", "verification"):
        assert key in rep
    assert rep["status"] == "converged" and rep["objective_after_mm"] < rep["objective_before_mm"]
    z = rep["parameters_after"]["winch_z_shared"]
    assert z > 0
    r = load_robot(out).robot
    np.testing.assert_allclose(np.asarray(r.winch_exits)[:, 2], z, rtol=0, atol=1e-12)
    ver = rep["verification"]
    pts = np.array(ver["poses_m"])
    assert len(pts) == 4
    ref = 1e3 * worst_over_vertices(built(am15, winch_z=z), pts).max()
    assert ver["after_mm"] >= ref * (1 - 1e-6)
    assert ver["after_mm"] == pytest.approx(ref, rel=1e-3)  # the maximum is at a vertex
