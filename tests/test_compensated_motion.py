"""Compensated motions (issue 11, sec. 1): `compensated_motion.Compensated`, `simulate --compensate`,
`studies.compensation`.

Independent checks: the compensated inputs evaluated through each law's formula written here in numpy
give the static tensions solved here in numpy (and equal the laws' closed-form inverses); their rates
are the finite differences of the lengths; along a slow (quasi-static) motion the rigid inputs' tracking
error is the static sag of the straight elastic model at the rigid lengths, solved here by Newton in
numpy, and the compensated inputs remove it; the catenary model's lengths along a path (batched) are the
single-pose compensation's.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cdpr_jax.cable.tension import LAWS, make_law
from cdpr_jax.core.status import Status
from cdpr_jax.dynamics.compensated_motion import Compensated
from cdpr_jax.dynamics.ode import simulate
from cdpr_jax.model.trajectory import Helix

# a slow vertical rise of 10 m in 60 s from the illustrative robot's P1 (a helix of radius 0, quintic
# timing): peak acceleration 0.016 m/s^2, far below the ~1 Hz natural frequencies: quasi-static
SLOW = Helix(R=0.0, pitch=1.0, beta0=28.86, beta1=0.0, beta2=5.0, t_sim=60.0,
             coeffs=(0.0, 0.0, 0.0, 100.0, -150.0, 60.0))


def _static_tensions(exits, p, weight):
    """`U T = weight e_z` (three cables), `U` the unit vectors from `p` to the exits (numpy)."""
    d = exits - p
    return np.linalg.solve((d / np.linalg.norm(d, axis=1)[:, None]).T, [0.0, 0.0, weight])


def _law_numpy(name, l, l_ref, T0, l0, EA):
    """Each law's static tension, written from dyn. Eq. 1, 3, 12 (rates zero)."""
    return {
        "linear-frozen": T0 + EA / l0 * (l - l_ref),
        "linear-current": T0 + EA / l * (l - l_ref),
        "log": T0 + EA * np.log(l / l_ref),
        "log-damped": T0 + EA * np.log(l / l_ref),
    }[name]


def _closed_form(name, l, T, T0, l0, EA):
    return {
        "linear-frozen": l - l0 * (T - T0) / EA,
        "linear-current": l * (1.0 - (T - T0) / EA),
        "log": l * np.exp(-(T - T0) / EA),
        "log-damped": l * np.exp(-(T - T0) / EA),
    }[name]


def test_inputs_reproduce_the_static_tensions_through_every_law(robot, helix):
    r = robot.with_damping(2.0e9)  # the damped law's static tension is its elastic part
    ts = np.array([0.0, 7.0, 19.0, 33.0, 50.0])
    laws = tuple(LAWS)

    @jax.jit
    def inputs(rob, ts):
        out = {}
        for name in laws:
            traj = Compensated(helix, make_law(name), inertia=False)
            out[name] = jax.vmap(lambda t, traj=traj: traj.lengths_and_rates(rob, t))(ts)
        return out, jax.vmap(lambda t: helix.desired(rob, t))(ts)

    got, p_d = inputs(r, jnp.asarray(ts))
    B, EA, W = np.asarray(r.exits), np.asarray(r.EA), float(r.mass * r.g)
    p0 = np.asarray(helix.start(r))
    l0, T0 = np.linalg.norm(B - p0, axis=1), _static_tensions(B, p0, W)
    for name in laws:
        l_ref = np.asarray(got[name][0])
        for k, p in enumerate(np.asarray(p_d)):
            l = np.linalg.norm(B - p, axis=1)
            T_s = _static_tensions(B, p, W)
            np.testing.assert_allclose(_law_numpy(name, l, l_ref[k], T0, l0, EA), T_s, rtol=1e-9)
            np.testing.assert_allclose(l_ref[k], _closed_form(name, l, T_s, T0, l0, EA), rtol=1e-13, atol=0)
        np.testing.assert_allclose(l_ref[0], l0, rtol=1e-14)  # t = 0: the rigid start
        # the compensated inputs differ from the rigid lengths by mm to cm
        l_rigid = np.linalg.norm(B[None] - np.asarray(p_d)[:, None], axis=2)
        assert 1e-3 < np.max(np.abs(l_ref - l_rigid)) < 0.2
    # the winch velocities come by forward-mode autodiff through the root: finite differences agree
    h = 1e-4
    up, down = (np.asarray(inputs(r, jnp.asarray(ts + s))[0]["log"][0]) for s in (h, -h))
    np.testing.assert_allclose(np.asarray(got["log"][1])[1:-1], ((up - down) / (2 * h))[1:-1], rtol=1e-6,
                               atol=1e-8)


def test_inputs_of_a_four_cable_robot_make_p_d_an_equilibrium(am15):
    """More cables than DOF: the target is the minimum-norm distribution in the window; the elastic
    tensions at `p_d` then balance the weight there (checked in numpy), inside the window."""
    from cdpr_jax.dynamics.ode import static_equilibrium

    helix = Helix(R=1.5, pitch=0.5, beta0=0.0, beta1=0.0, beta2=3.0, t_sim=10.0,
                  coeffs=(0.0, 0.0, 0.0, 40.0, -60.0, 24.0))
    traj = Compensated(helix, make_law("log"), inertia=False)
    ts = jnp.asarray([0.0, 2.5, 5.0, 10.0])
    at = jax.vmap(lambda t: (traj.lengths(am15, t), traj.desired(am15, t)))
    l_ref, p_d, T0 = jax.jit(lambda: (*at(ts), static_equilibrium(am15, helix.start(am15)).T0))()
    l_ref, p_d, T0 = (np.asarray(x) for x in (l_ref, p_d, T0))
    B, EA, W = np.asarray(am15.exits), np.asarray(am15.EA), float(am15.mass * am15.g)
    l0 = np.linalg.norm(B - p_d[0], axis=1)
    np.testing.assert_allclose(l_ref[0], l0, rtol=1e-14)  # t = 0: the rigid start
    for k in range(len(ts)):
        d = B - p_d[k]
        l = np.linalg.norm(d, axis=1)
        T = _law_numpy("log", l, l_ref[k], T0, l0, EA)
        force = (d / l[:, None]).T @ T - [0.0, 0.0, W]
        assert np.max(np.abs(force)) < 1e-8 * np.max(T)
        assert np.all(T >= np.asarray(am15.tension_min) - 1e-6) and np.all(T <= np.asarray(am15.tension_max))


def _static_sag(robot, traj, ts):
    """The equilibrium of the straight log-law model at the rigid lengths `|p_d(t) - b_i|` minus `p_d(t)`,
    by Newton with a finite-difference Jacobian (numpy)."""
    B, EA, W = np.asarray(robot.exits), np.asarray(robot.EA), float(robot.mass * robot.g)
    p0 = np.asarray(traj.start(robot))
    T0 = _static_tensions(B, p0, W)
    out = []
    for t in ts:
        p_d = np.asarray(traj.desired(robot, t))
        l_ref = np.linalg.norm(B - p_d, axis=1)

        def force(p, l_ref=l_ref):
            d = B - p
            l = np.linalg.norm(d, axis=1)
            return (d / l[:, None]).T @ (T0 + EA * np.log(l / l_ref)) - [0.0, 0.0, W]

        p = p_d.copy()
        for _ in range(20):
            J = np.stack([(force(p + e) - force(p - e)) / 2e-6 for e in 1e-6 * np.eye(3)], axis=1)
            step = np.linalg.solve(J, -force(p))
            p = p + step
            if np.max(np.abs(step)) < 1e-12:
                break
        out.append(p - p_d)
    return np.array(out)


@pytest.fixture(scope="module")
def slow_runs(robot):
    """The slow rise simulated with rigid and with compensated inputs (log law, 13 output times)."""
    law = make_law("log")
    ts = jnp.linspace(0.0, SLOW.duration, 13)
    run = jax.jit(lambda rob, traj: simulate(rob, traj, law, ts))
    return run(robot, SLOW), run(robot, Compensated(SLOW, law, inertia=False))


def test_slow_motion_compensated_inputs_remove_the_static_sag(robot, slow_runs):
    rigid, comp = slow_runs
    assert int(rigid.status) == Status.CONVERGED and int(comp.status) == Status.CONVERGED
    e_r, e_c = np.asarray(rigid.error), np.asarray(comp.error)
    sag = _static_sag(robot, SLOW, np.asarray(rigid.ts))
    top = np.max(np.linalg.norm(sag, axis=1))
    assert 0.03 < top < 0.1  # the platform sags 5 cm below p_d at the top of the rise
    # quasi-static: the rigid inputs' error is the static sag, up to the small dynamic part
    assert np.max(np.linalg.norm(e_r - sag, axis=1)) < 0.02 * top
    # and the compensated inputs remove that sag: what is left is the dynamic part (< 1 mm)
    assert np.max(np.linalg.norm(e_c, axis=1)) < 0.02 * np.max(np.linalg.norm(e_r, axis=1))
    # the dynamic part is the same with both inputs: rigid - compensated = the sag
    np.testing.assert_allclose(e_r - e_c, sag, rtol=0, atol=2e-3 * top)
    np.testing.assert_allclose(np.asarray(comp.p)[0], np.asarray(rigid.p)[0], rtol=0, atol=1e-12)


@pytest.fixture(scope="module")
def helix_path(robot, helix):
    from cdpr_jax.studies.compensation import along_trajectory

    return along_trajectory(robot, helix, np.linspace(0.0, helix.duration, 41))


def test_catenary_lengths_along_the_path_are_the_single_pose_ones(robot, helix, helix_path):
    from cdpr_jax import compensate
    from cdpr_jax.studies.compensation import summarise

    path = helix_path
    assert np.all(path.status == Status.CONVERGED) and not path.flagged.any()
    single = jax.jit(compensate)
    for k in (0, 17, 40):
        p = np.asarray(helix.desired(robot, path.s[k]))
        np.testing.assert_allclose(path.points[k], p, rtol=0, atol=1e-12)
        one = single(robot, p)  # the single-pose model, unbatched
        np.testing.assert_allclose(path.lengths[k], np.asarray(one.lengths), rtol=0, atol=1e-9)
        rigid = np.linalg.norm(np.asarray(robot.exits) - p, axis=1)  # point pulleys, no dead length
        np.testing.assert_allclose(path.rigid_lengths[k], rigid, rtol=1e-12)
    s = summarise(path)
    d = 1e3 * (path.lengths - path.rigid_lengths)
    assert s["delta_mm"]["max_abs"] == pytest.approx(np.max(np.abs(d)))
    assert s["ok"] and s["flagged"] == [] and s["status"]["converged"] == len(path.s)


def test_outputs_put_both_inputs_side_by_side(tmp_path, robot, slow_runs, helix_path):
    """`write_outputs` with compensated runs: the summary's tracking errors are those of the time series,
    the rigid runs stay in `runs`, and the two figures of compensated motions have data in every panel."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from cdpr_jax.model.robot_file import load_robot
    from cdpr_jax.plotting.style import FigureOptions, drawn_counts
    from cdpr_jax.studies.dynamics import Run, report_lines, write_outputs

    E, c = np.asarray(robot.E), np.zeros(3)
    runs = [Run("log", E, c, slow_runs[0], 0.0), Run("log", E, c, slow_runs[1], 0.0, inputs="compensated")]
    s = write_outputs(tmp_path, load_robot("illustrative3"), "slow", runs, path_lengths=helix_path,
                      options=FigureOptions("png", 50))
    assert [r["inputs"] for r in s["runs"]] == ["rigid"] and [r["inputs"] for r in s["compensated_runs"]] == [
        "compensated"]
    (cmp,) = s["compensation"]
    data = np.load(tmp_path / "timeseries.npz")
    for key, name in (("rigid_error_mm", "log/error"), ("compensated_error_mm", "compensated/log/error")):
        e = 1e3 * data[name]
        assert cmp[key]["max"]["norm"] == pytest.approx(np.max(np.linalg.norm(e, axis=1)))
        assert cmp[key]["rms"]["z"] == pytest.approx(np.sqrt(np.mean(e[:, 2] ** 2)))
    assert cmp["max_norm_ratio"] < 0.02
    np.testing.assert_array_equal(data["log/p_d"], data["compensated/log/p_d"])
    text = "\n".join(report_lines(s))
    assert "compensated inputs" in text and "compensated lengths along the path" in text
    assert s["static_compensation"]["ok"] and s["static_compensation"]["poses"] == 41
    for name in ("tracking_error_compensated.png", "compensated_lengths.png"):
        assert name in s["figures"] and (tmp_path / name).stat().st_size > 5_000
    from cdpr_jax.plotting.dynamics import dynamics_figure_objects, path_lengths_figure

    figs = [dynamics_figure_objects("x", "slow", runs)["tracking_error_compensated"],
            path_lengths_figure(helix_path)]
    for fig in figs:
        fig.canvas.draw()
        counts = drawn_counts(fig)
        assert len(counts) == len(fig.axes) and all(n > 0 for n in counts.values()), counts
        for ax in fig.axes:
            assert "(" in ax.get_ylabel() and "(" in ax.get_xlabel() or ax.get_xlabel() == ""
        plt.close(fig)


def test_simulate_compensate_option_parses():
    from cdpr_jax.cli import build_parser

    parse = build_parser().parse_args
    assert parse(["simulate", "--robot", "caroca3", "--compensate"]).compensate == "dynamic"
    assert parse(["simulate", "--robot", "caroca3", "--compensate", "static"]).compensate == "static"
    assert parse(["simulate", "--robot", "caroca3"]).compensate is None


def test_dynamic_compensation_gives_the_desired_acceleration_and_tracks_the_helix(robot, helix):
    """Inverse-dynamics feedforward: the law's tensions at `p_d(t)` with the compensated inputs satisfy
    `U T = m (p_d'' - g)` (numpy, `p_d''` by central differences of the path), and the simulated platform
    follows the fast helix to the integrator's tolerance, where the rigid inputs leave tens of mm; with
    inputs computed for a modulus 30 % low, a part of the rigid error comes back."""
    law = make_law("log")
    traj = Compensated(helix, law)
    ts = np.array([5.0, 12.5, 25.0, 40.0])
    l_ref = np.asarray(jax.jit(jax.vmap(lambda t: traj.lengths(robot, t)))(jnp.asarray(ts)))
    B, EA, m = np.asarray(robot.exits), np.asarray(robot.EA), float(robot.mass)
    g = np.array([0.0, 0.0, -float(robot.g)])
    p0 = np.asarray(helix.start(robot))
    l0, T0 = np.linalg.norm(B - p0, axis=1), _static_tensions(B, p0, m * float(robot.g))
    desired = jax.jit(jax.vmap(lambda t: helix.desired(robot, t)))
    h = 1e-3
    for k, t in enumerate(ts):
        p_m, p, p_p = np.asarray(desired(jnp.asarray([t - h, t, t + h])))
        a = (p_p - 2 * p + p_m) / h**2
        d = B - p
        l = np.linalg.norm(d, axis=1)
        T = _law_numpy("log", l, l_ref[k], T0, l0, EA)
        force = (d / l[:, None]).T @ T
        np.testing.assert_allclose(force, m * (a - g), rtol=0, atol=1e-5 * m * float(robot.g))
    out_ts = jnp.linspace(0.0, helix.duration, 51)
    run = jax.jit(lambda traj: simulate(robot, traj, law, out_ts, modal=False))
    rigid, comp = run(helix), run(traj)
    low = run(Compensated(helix, law, model=robot.with_modulus(0.7 * robot.E)))
    e = {k: np.max(np.linalg.norm(np.asarray(r.error), axis=1)) for k, r in
         (("rigid", rigid), ("comp", comp), ("low", low))}
    assert bool(comp.ok) and bool(low.ok) and e["rigid"] > 0.03
    assert e["comp"] < 1e-6 and 0.1 * e["rigid"] < e["low"] < e["rigid"], e
