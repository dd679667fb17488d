"""Point-mass dynamics (dyn. Eq. 4-6, 12) against closed forms, conservation laws, modal predictions,
finite differences and unbatched runs. Simulations are short: the suite must stay fast."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import curve_fit

import cdpr_jax  # noqa: F401  (float64 on)
from cdpr_jax.cable.tension import make_law
from cdpr_jax.dynamics.ode import (
    check_path,
    mechanical_energy,
    simulate,
    simulate_batch,
    static_equilibrium,
    with_params,
)
from cdpr_jax.model.kinematics import cable_lengths, forward_kinematics
from cdpr_jax.model.trajectory import SampledPath, Stationary, Trapezoid, UserTrajectory

S3 = 50.0 * np.sqrt(3.0)
EQUILATERAL_EXITS = np.array([(0.0, 50.0, 50.0), (0.0, -50.0, 50.0), (S3, 0.0, 50.0)])
C_2HZ = 2.08e9  # Pa.s, Table 1 at 2 Hz


def np_geometry(exits, p):
    d = np.asarray(exits, dtype=float) - np.asarray(p, dtype=float)
    l = np.linalg.norm(d, axis=1)
    return d / l[:, None], l


def np_static_tensions(exits, p, mass, g):
    u, _ = np_geometry(exits, p)
    return np.linalg.solve(u.T, np.array([0.0, 0.0, mass * g]))  # W T = -m g (gravity along -z)


# ------------------------------------------------------------------------------------------- equilibrium


def test_no_motion_when_desired_pose_is_constant(robot, helix):
    p = np.asarray(helix.start(robot))
    ts = jnp.linspace(0.0, 3.0, 7)
    res = simulate(robot, Stationary(p=p, hold=3.0), make_law("log"), ts)
    assert bool(res.ok)
    np.testing.assert_allclose(np.asarray(res.p_d), np.broadcast_to(p, (7, 3)), atol=0)
    # the integrator's local error control (atol + rtol |p| ~ 3e-7 m) bounds what drift it may let through
    assert float(jnp.max(jnp.linalg.norm(res.p - res.p_d, axis=-1))) < 1e-8
    # the residual acceleration at p_d is ~1e-15 m/s^2; what motion there is comes from the integrator
    # (default rtol 1e-8 on |p| ~ 30 m lets Dopri5 take 0.3 s steps near its stability limit at 1 Hz), and
    # it vanishes with the tolerances:
    assert float(jnp.max(jnp.abs(res.v))) < 1e-7
    tight = simulate(robot, Stationary(p=p, hold=3.0), make_law("log"), ts, rtol=1e-12, atol=1e-14)
    assert float(jnp.max(jnp.linalg.norm(tight.p - tight.p_d, axis=-1))) < 1e-12
    T0 = np_static_tensions(robot.exits, p, float(robot.mass), float(robot.g))
    np.testing.assert_allclose(np.asarray(res.T0), T0, rtol=1e-12)
    # |dT| <= (E S / l) |dp| ~ 1e4 N/m x 1e-9 m
    np.testing.assert_allclose(np.asarray(res.tension), np.broadcast_to(T0, (7, 3)), rtol=1e-8)
    np.testing.assert_allclose(np.asarray(tight.tension), np.broadcast_to(T0, (7, 3)), rtol=1e-11)
    np.testing.assert_allclose(np.asarray(res.l0), np_geometry(robot.exits, p)[1], rtol=1e-14)
    assert float(jnp.max(jnp.abs(tight.elongation))) < 1e-12 and not bool(jnp.any(res.slack))


# ------------------------------------------------------------------------------------------------ energy


@pytest.mark.parametrize("name", ["log", "linear-frozen"])
def test_energy_conserved_in_free_oscillation(robot, name):
    p = jnp.array([28.86, 0.0, 5.0])
    law = make_law(name)
    ts = jnp.linspace(0.0, 4.0, 41)  # about 3.6 periods
    res = simulate(robot, Stationary(p=p, hold=4.0), law, ts, dp0=jnp.array([0.03, -0.02, 0.01]),
                   v0=jnp.array([0.01, 0.0, 0.005]), rtol=1e-12, atol=1e-14)
    assert bool(res.ok)
    assert float(jnp.max(jnp.linalg.norm(res.p - p, axis=-1))) > 0.02  # it does oscillate
    eq = static_equilibrium(robot, p)
    E = np.asarray(jax.vmap(lambda q, v: mechanical_energy(robot, law, eq, q, v))(res.p, res.v))
    E_rest = float(mechanical_energy(robot, law, eq, p, jnp.zeros(3)))
    e_osc = E[0] - E_rest  # energy of the oscillation, a few J (the total is ~1.5e4 J of gravity)
    assert e_osc > 1.0
    assert np.max(np.abs(E - E[0])) / e_osc < 1e-8
    assert np.max(np.abs(E - E[0])) / abs(E[0]) < 1e-12


@pytest.mark.parametrize("name", ["log", "linear-frozen"])
def test_mechanical_energy_closed_form(robot, name):
    p_eq = np.array([28.86, 0.0, 5.0])
    eq = static_equilibrium(robot, jnp.asarray(p_eq))
    T0 = np_static_tensions(robot.exits, p_eq, float(robot.mass), float(robot.g))
    _, l0 = np_geometry(robot.exits, p_eq)
    EA, m, g = np.asarray(robot.EA), float(robot.mass), float(robot.g)
    rng = np.random.default_rng(0)
    for _ in range(5):
        p = p_eq + rng.normal(scale=0.5, size=3)
        v = rng.normal(size=3)
        _, l = np_geometry(robot.exits, p)
        if name == "log":  # int_{l0}^{l} T0 + E S ln(s / l0) ds = T0 (l - l0) + E S (l ln(l/l0) - l + l0)
            x = (l - l0) / l0  # l ln(l/l0) - l + l0 = l0 ((1 + x) ln(1 + x) - x), without cancellation
            U = T0 * (l - l0) + EA * l0 * ((1 + x) * np.log1p(x) - x)
        else:  # int_{l0}^{l} T0 + (E S / l0)(s - l0) ds
            U = T0 * (l - l0) + 0.5 * EA / l0 * (l - l0) ** 2
        expected = 0.5 * m * v @ v + m * g * p[2] + U.sum()
        got = float(mechanical_energy(robot, make_law(name), eq, jnp.asarray(p), jnp.asarray(v)))
        assert got == pytest.approx(expected, rel=1e-13, abs=1e-9)


# ------------------------------------------------------------------------------------------------ damping


def test_damped_free_oscillation_decays_at_modal_rate(make_robot):
    """Exactly equilateral exits, platform straight below the centroid: by symmetry the vertical is a
    mode, and a small vertical offset gives m z'' + c_z z' + k_z z = 0 with
    c_z = e_z^T C e_z, C = sum_i (c S / l_i) u_i u_i^T, and k_z = e_z^T K e_z (the K of
    docs/model-readings.md)."""
    robot = make_robot(EQUILATERAL_EXITS, damping=C_2HZ)
    p = np.array([S3 / 3.0, 0.0, 5.0])
    ts = np.linspace(0.0, 6.0, 601)  # about 6 periods, amplitude down by e^-2.3
    res = simulate(robot, Stationary(p=p, hold=6.0), make_law("log-damped"), jnp.asarray(ts),
                   dp0=jnp.array([0.0, 0.0, 1e-3]), rtol=1e-10, atol=1e-13)
    assert bool(res.ok)
    assert float(jnp.max(jnp.abs(res.p[:, :2] - p[:2]))) < 1e-10  # stays on the vertical

    # prediction, in numpy
    u, l = np_geometry(EQUILATERAL_EXITS, p)
    m, cS, EA = float(robot.mass), C_2HZ * float(robot.area[0]), float(robot.EA[0])
    T0 = np_static_tensions(EQUILATERAL_EXITS, p, m, float(robot.g))
    C = sum(cS / l[i] * np.outer(u[i], u[i]) for i in range(3))
    K = sum(EA / l[i] * np.outer(u[i], u[i]) + T0[i] / l[i] * (np.eye(3) - np.outer(u[i], u[i]))
            for i in range(3))
    ez = np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(K @ ez, (ez @ K @ ez) * ez, atol=1e-9 * K.max())  # e_z is a mode of K
    np.testing.assert_allclose(C @ ez, (ez @ C @ ez) * ez, atol=1e-9 * C.max())  # ... and of C
    sigma = (ez @ C @ ez) / (2 * m)
    omega_d = np.sqrt((ez @ K @ ez) / m - sigma**2)

    z = np.asarray(res.p[:, 2]) - p[2]
    model = lambda t, A, s, w, ph: A * np.exp(-s * t) * np.cos(w * t + ph)  # noqa: E731
    popt, _ = curve_fit(model, ts, z, p0=[1e-3, 0.5 * sigma, omega_d * 1.02, 0.0])
    s_fit, w_fit = popt[1], popt[2]
    assert np.max(np.abs(z - model(ts, *popt))) < 1e-3 * 1e-3  # residual below 0.1 % of the amplitude
    assert s_fit == pytest.approx(sigma, rel=1e-3)
    assert w_fit == pytest.approx(omega_d, rel=1e-3)

    # the envelope from successive peaks gives the same rate
    peaks = [i for i in range(1, len(z) - 1) if z[i] > z[i - 1] and z[i] >= z[i + 1]]
    assert len(peaks) >= 5
    slope = np.polyfit(ts[peaks], np.log(z[peaks]), 1)[0]
    assert -slope == pytest.approx(sigma, rel=1e-2)  # peaks sampled at dt = 10 ms


# ------------------------------------------------------------------------------------------------ gradient


def _max_error(res):
    # the error is exactly 0 at t = 0, where |.| has no derivative (0/0 in reverse mode): skip ts[0]
    return jnp.max(jnp.linalg.norm(res.error[1:], axis=-1))


def test_gradient_wrt_modulus_matches_finite_differences(robot, short_helix):
    """loss(E) = max over saved times t > 0 of |p - p_d|; jax.grad through `simulate` (diffrax's
    default RecursiveCheckpointAdjoint) against central differences with relative step 1e-4."""
    ts = jnp.linspace(0.0, 5.0, 51)
    law = make_law("log")

    def run(E):
        return simulate(robot.with_modulus(E), short_helix, law, ts, rtol=1e-12, atol=1e-14)

    loss = jax.jit(lambda E: _max_error(run(E)))
    E = 102.2e9
    g = float(jax.jit(jax.grad(loss))(E))
    h = 1e-4 * E
    fd = float((loss(E + h) - loss(E - h)) / (2 * h))
    # the argmax time is the same at E - h, E, E + h (loss is smooth there) and isolated
    argmax = [int(jnp.argmax(jnp.linalg.norm(jax.jit(run)(e).error[1:], axis=-1))) for e in (E - h, E, E + h)]
    assert len(set(argmax)) == 1
    assert abs(fd) * E > 1e-3 * float(loss(E))  # a meaningful derivative
    assert g == pytest.approx(fd, rel=1e-4)


def test_gradient_wrt_mass_matches_finite_differences(robot, short_helix):
    ts = jnp.linspace(0.0, 5.0, 26)
    law = make_law("log")
    loss = jax.jit(lambda mass: _max_error(simulate(with_params(robot, mass=mass), short_helix, law, ts,
                                                    rtol=1e-12, atol=1e-14)))
    g = float(jax.grad(loss)(300.0))
    fd = float((loss(300.03) - loss(299.97)) / 0.06)
    # The central differences agree to 7 digits for steps 0.003-0.3 kg; the reverse-mode gradient through
    # the adaptive Dopri5 differs from them by 5e-5 (XLA's fusion emitters) to 3e-4 (its former ones,
    # `engine.cache`) relative: it moves with the compiler, so it is not the model's (most likely the
    # gradient through the adaptive steps; the modulus gradient above agrees to 1e-4 under both). A wrong
    # derivative of the tension law or the statics is O(1).
    assert g == pytest.approx(fd, rel=5e-4)


# ------------------------------------------------------------------------------------------------ batching


def test_batch_over_modulus_equals_unbatched(robot, short_helix):
    ts = jnp.linspace(0.0, 5.0, 11)
    law = make_law("log")
    Es = jnp.array([80e9, 102.2e9, 130e9])
    batch = simulate_batch(robot, short_helix, law, ts, {"E": Es}, rtol=1e-10, atol=1e-12)
    assert batch.p.shape == (3, 11, 3) and batch.tension.shape == (3, 11, 3)
    one = jax.jit(lambda E: simulate(robot.with_modulus(E), short_helix, law, ts, rtol=1e-10, atol=1e-12))
    for k, E in enumerate(Es):
        r = one(E)
        assert bool(r.ok) and bool(batch.ok[k])
        np.testing.assert_allclose(np.asarray(batch.p[k]), np.asarray(r.p), rtol=0, atol=1e-7)
        np.testing.assert_allclose(np.asarray(batch.tension[k]), np.asarray(r.tension), rtol=1e-6)
    # the moduli do change the response (so the comparison is not trivially the same run thrice)
    assert float(jnp.max(jnp.abs(batch.p[0] - batch.p[2]))) > 1e-4


def test_batch_over_mass(robot, short_helix):
    ts = jnp.linspace(0.0, 5.0, 11)
    law = make_law("log")
    masses = jnp.array([250.0, 300.0, 350.0])
    batch = simulate_batch(robot, short_helix, law, ts, {"mass": masses}, rtol=1e-10, atol=1e-12)
    assert bool(jnp.all(batch.ok))
    p0 = np.asarray(short_helix.start(robot))
    one = jax.jit(lambda mass: simulate(with_params(robot, mass=mass), short_helix, law, ts, rtol=1e-10,
                                        atol=1e-12))
    for k, mass in enumerate(masses):
        # initial tensions scale with the mass (independent statics)
        T0 = np_static_tensions(robot.exits, p0, float(mass), float(robot.g))
        np.testing.assert_allclose(np.asarray(batch.T0[k]), T0, rtol=1e-12)
        np.testing.assert_allclose(np.asarray(batch.p[k]), np.asarray(one(mass).p), rtol=0, atol=1e-7)


# ------------------------------------------------------------------------------------------------ trapezoid


def test_trapezoid_instant_stop(robot):
    accel = np.array([0.3, 0.25, -0.25])
    traj = Trapezoid(start_p=(28.86, 0.0, 5.0), accel=accel, v_max=1.0, t_move=7.0, stop="instant")
    l_start = np_geometry(robot.exits, np.array([28.86, 0.0, 5.0]))[1]
    t_a = 1.0 / np.abs(accel)
    reeled = np.sign(accel) * (0.5 * np.abs(accel) * t_a**2 + 1.0 * (7.0 - t_a))  # positive shortens
    np.testing.assert_allclose(np.asarray(traj.lengths(robot, 7.0)), l_start - reeled, rtol=1e-14)
    np.testing.assert_allclose(np.asarray(traj.lengths(robot, 9.0)), l_start - reeled, rtol=1e-14)  # stopped
    # during the acceleration phase, 0.5 a t^2
    np.testing.assert_allclose(np.asarray(traj.reeled(2.0)), np.sign(accel) * 0.5 * np.abs(accel) * 4.0,
                               rtol=1e-14)
    _, rate = traj.lengths_and_rates(robot, 5.0)
    np.testing.assert_allclose(-np.asarray(rate), np.sign(accel) * 1.0, rtol=1e-14)  # V = v_max, cruising
    _, rate = traj.lengths_and_rates(robot, 7.5)
    np.testing.assert_allclose(np.asarray(rate), 0.0, atol=1e-14)
    assert traj.duration == 7.0
    # rigid forward kinematics lands near the paper's P3 = (20.30, 0.23, 8.5)
    p_end = np.asarray(traj.desired(robot, 7.0))
    np.testing.assert_allclose(p_end, [20.30, 0.23, 8.5], atol=0.1)
    np.testing.assert_allclose(np_geometry(robot.exits, p_end)[1], l_start - reeled, atol=1e-9)


@pytest.mark.parametrize("decel", [None, (0.5, 0.5, 0.4)])
def test_trapezoid_decelerated_stop(robot, decel):
    accel = np.array([0.3, 0.25, -0.25])
    traj = Trapezoid(start_p=(28.86, 0.0, 5.0), accel=accel, v_max=1.0, t_move=7.0, stop="decelerate",
                     decel=decel)
    dec = np.abs(accel) if decel is None else np.asarray(decel)
    t_stop = 7.0 + 1.0 / dec  # every cable cruises at v_max at t_move
    assert traj.duration == pytest.approx(t_stop.max(), rel=1e-14)
    for i in range(3):
        assert any(abs(t - t_stop[i]) < 1e-12 for t in traj.jump_times)
    l_start = np_geometry(robot.exits, np.array([28.86, 0.0, 5.0]))[1]
    V = lambda t: -np.asarray(traj.lengths_and_rates(robot, t)[1])  # noqa: E731
    np.testing.assert_allclose(V(7.0), np.sign(accel), rtol=1e-14)
    for i in range(3):
        np.testing.assert_allclose(V(7.0 + 0.5 / dec[i])[i], 0.5 * np.sign(accel[i]), rtol=1e-12)  # ramp
        np.testing.assert_allclose(V(t_stop[i] + 1e-9)[i], 0.0, atol=1e-12)
        assert abs(V(t_stop[i] - 1e-3)[i]) == pytest.approx(1e-3 * dec[i], rel=1e-6)
    t_a = 1.0 / np.abs(accel)
    total = np.sign(accel) * (0.5 * np.abs(accel) * t_a**2 + (7.0 - t_a) + 1.0 / (2 * dec))
    l_end = np.asarray(traj.lengths(robot, t_stop.max() + 1.0))
    np.testing.assert_allclose(l_end, l_start - total, rtol=1e-14)


def test_forward_kinematics_inverts_inverse_kinematics(robot):
    p = jnp.array([35.0, -7.0, 12.0])
    q, ok = forward_kinematics(robot, cable_lengths(robot, p), jnp.array([28.86, 0.0, 5.0]))
    assert bool(ok)
    np.testing.assert_allclose(np.asarray(q), np.asarray(p), atol=1e-9)


# ------------------------------------------------------------------------------------------------ sampled


def test_sampled_path_interpolates_the_helix(robot, short_helix):
    """A C2 cubic spline through samples of the helix reproduces its positions, commanded lengths and
    winch velocities between the samples to interpolation accuracy (h^4, h^3), and starts at rest."""
    t = np.linspace(0.0, 5.0, 101)  # h = 0.05 s
    pos = jax.jit(jax.vmap(lambda s: short_helix.desired(robot, s)))
    traj = SampledPath.from_samples(t, np.asarray(pos(jnp.asarray(t))))
    assert traj.rest_start and traj.rest_end and traj.duration == 5.0 and traj.jump_times == ()
    tq = jnp.linspace(0.013, 4.987, 37)  # between the knots
    both = jax.jit(jax.vmap(lambda tr, s: (tr.desired(robot, s), *tr.lengths_and_rates(robot, s)),
                            in_axes=(None, 0)))
    p_ref, l_ref, v_ref = both(short_helix, tq)
    p, l, v = both(traj, tq)
    assert float(jnp.max(jnp.abs(p - p_ref))) < 1e-6  # m, on a 0.5 m radius
    assert float(jnp.max(jnp.abs(l - l_ref))) < 1e-6
    assert float(jnp.max(jnp.abs(v - v_ref))) < 1e-4 * float(jnp.max(jnp.abs(v_ref)))
    # before and after the samples the path holds still
    np.testing.assert_allclose(np.asarray(traj.desired(robot, 7.0)), np.asarray(pos(jnp.asarray([5.0])))[0],
                               atol=1e-12)
    # a path that starts (or ends) moving keeps its velocity there; the end is then a jump time
    moving = SampledPath.from_samples(t, np.asarray(pos(jnp.asarray(0.5 + 0.8 * t))))
    assert not moving.rest_start and not moving.rest_end and moving.jump_times == (5.0,)


def test_check_path_flags_every_pose(robot):
    """`check_path` on every output pose: inside the frame (z <= 50 m), static tensions in 0..10290 N
    (they grow without bound as the platform rises to the exits' plane)."""
    start = jnp.array([28.86, 0.0, 5.0])
    # rises to z = 49 m (inside the frame, tensions far above the window), then leaves the frame at z = 53 m
    up = UserTrajectory(fn=lambda t: start + jnp.array([0.0, 0.0, 4.8]) * t, t_end=10.0)
    ts = jnp.linspace(0.0, 10.0, 11)
    c = jax.jit(lambda r: check_path(r, up, ts))(robot)
    z = np.asarray(c.p_d[:, 2])
    np.testing.assert_allclose(z, 5.0 + 4.8 * np.asarray(ts), rtol=1e-14)
    assert np.all(np.asarray(c.defined)) and np.all(np.asarray(c.reachable))
    np.testing.assert_array_equal(np.asarray(c.inside), z <= 50.0)
    T = np.stack([np_static_tensions(robot.exits, q, float(robot.mass), float(robot.g))
                  for q in np.asarray(c.p_d)])
    np.testing.assert_allclose(np.asarray(c.T_static), T, rtol=1e-10)
    window = np.all((T >= 0.0) & (T <= 10290.0), axis=1)
    assert window[0] and not window[-2]  # the check has something to find
    np.testing.assert_array_equal(np.asarray(c.in_window), window)


def test_concrete_calls_run_the_catalogue_programs(robot, short_helix):
    """`simulate` and `check_path` on concrete inputs run the catalogue's programs `simulate` and
    `check_path` (keyed by the trajectory's, law's and settings' values) and give what the traced model
    gives; a trapezoid (Python floats in its switching times) works as a constant of the program; the same
    trajectory and law again is the same program, another law another one."""
    from cdpr_jax.engine import programs

    ts = jnp.linspace(0.0, 2.0, 5)
    law = make_law("log")
    ref = jax.jit(lambda r: simulate(r, short_helix, law, ts))(robot)  # traced: the model itself
    got = simulate(robot, short_helix, law, ts)  # concrete: the catalogue's program
    for a, b in zip(jax.tree_util.tree_leaves(ref), jax.tree_util.tree_leaves(got), strict=True):
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=1e-12, atol=1e-12)
    made = {k for k in programs.built() if k[0] == "simulate"}
    simulate(robot, short_helix, law, ts)
    assert {k for k in programs.built() if k[0] == "simulate"} == made
    simulate(robot, short_helix, make_law("linear-frozen"), ts)
    assert len({k for k in programs.built() if k[0] == "simulate"}) == len(made) + 1
    trap = Trapezoid(start_p=(28.86, 0.0, 5.0), accel=(0.3, 0.25, -0.25), v_max=1.0, t_move=7.0)
    tt = jnp.linspace(0.0, 8.0, 9)
    check = check_path(robot, trap, tt)
    want = jax.jit(lambda r: check_path(r, trap, tt))(robot)
    np.testing.assert_array_equal(np.asarray(check.in_window), np.asarray(want.in_window))
    np.testing.assert_allclose(np.asarray(check.p_d), np.asarray(want.p_d), rtol=1e-12)
    assert any(k[0] == "check_path" for k in programs.built())
