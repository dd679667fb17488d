"""Newton-Euler dynamics of a rigid-body platform (issue 19, dynamics): `cj.simulate` of a robot with
attachment points.

Independent checks: the mechanical energy (kinetic energy of translation and rotation about the centre of
mass, gravity, the Hencky law's strain energy, all recomputed here from the outputs) is conserved by the
undamped motion; every `B_i = 0`, `c = 0` is the point mass's simulation (a separate code path); a damped
motion under constant inputs settles where the straight elastic cables' statics (a root find, no time
integration) puts it; the natural frequencies against scipy's generalised eigenproblem of a stiffness by
central differences of a numpy wrench and the mass matrix of the kinetic energy."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest
import scipy.linalg
from scipy.spatial.transform import Rotation

import cdpr_jax as cj
from cdpr_jax.model.robot_file import load_robot_dict
from cdpr_jax.model.trajectory import ConstantOrientation, Stationary, Trajectory

sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_rigid_body import POSES, _box8  # noqa: E402

POSE = POSES[1]


@pytest.fixture(scope="module")
def box8():
    return load_robot_dict(_box8(), origin="box8").robot


def _numpy_state(robot, p, R):
    B, A = np.asarray(robot.attachments), np.asarray(robot.exits)
    b = p + B @ R.T
    d = A - b
    return b, d, np.linalg.norm(d, axis=1)


def test_undamped_motion_conserves_energy(box8):
    """A free oscillation about the start pose (displaced by 3 mm and 0.2 degrees, Hencky law): the energy
    recomputed from `p, R, v, omega` and the chord lengths stays constant to 1e-7 of its oscillating part."""
    ts = np.linspace(0.0, 1.0, 101)
    res = cj.simulate(box8, Stationary(p=POSE, hold=1.0), cj.make_law("log"), ts, rtol=1e-10, atol=1e-12,
                      dp0=np.array([0.003, -0.001, 0.002, 0.002, -0.003, 0.001]), modal=False)
    assert int(res.status) == 0
    m, g = float(box8.mass), float(box8.g)
    c, I = np.asarray(box8.cog), np.asarray(box8.inertia)
    EA, T0, l0 = np.asarray(box8.EA), np.asarray(res.T0), np.asarray(res.l0)
    energy = []
    states = (np.asarray(res.p), np.asarray(res.rotation), np.asarray(res.v), np.asarray(res.omega))
    for p, R, v, w in zip(*states, strict=True):
        cw = R @ c
        vc = v + np.cross(w, cw)
        _, _, l = _numpy_state(box8, p, R)
        strain = T0 * (l - l0) + EA * (l * np.log(l / l0) - l + l0)
        energy.append(0.5 * m * vc @ vc + 0.5 * w @ (R @ I @ R.T) @ w + m * g * (p + cw)[2] + strain.sum())
    energy = np.array(energy)
    swing = np.ptp(m * g * (np.asarray(res.p)[:, 2]))  # the potential energy's swing
    assert swing > 1e-3 and np.ptp(energy) < 1e-7 * swing
    assert np.max(res.orientation_error) > np.radians(0.1)  # it does rotate


def test_point_mass_limit_is_the_point_mass_simulation(box8):
    """Every `B_i = 0` and `c = 0`: the rigid body's translation is the point mass's (whatever its inertia),
    and it does not rotate."""
    point = dataclasses.replace(box8, attachments=None, cog=None, inertia=None)
    rigid = dataclasses.replace(box8, attachments=np.zeros((8, 3)), cog=np.zeros(3))
    ts = np.linspace(0.0, 0.5, 51)
    dp = np.array([0.002, 0.001, -0.003])
    a = cj.simulate(point, Stationary(p=POSE[:3], hold=0.5), cj.make_law("log"), ts, dp0=dp, rtol=1e-10,
                    atol=1e-12, modal=False)
    b = cj.simulate(rigid, Stationary(p=POSE, hold=0.5), cj.make_law("log"), ts,
                    dp0=np.concatenate([dp, np.zeros(3)]), rtol=1e-10, atol=1e-12, modal=False)
    np.testing.assert_allclose(np.asarray(b.p), np.asarray(a.p), rtol=0, atol=1e-9)
    np.testing.assert_allclose(np.asarray(b.tension), np.asarray(a.tension), rtol=1e-6)
    R0 = Rotation.from_euler("xyz", POSE[3:], degrees=True).as_matrix()
    np.testing.assert_allclose(np.asarray(b.rotation), np.broadcast_to(R0, (51, 3, 3)), atol=1e-12)


class HeldLengths(Trajectory):
    """Constant winch inputs `l_ref` that differ from the start pose's chords (the platform moves to a new
    rest)."""

    pose: jnp.ndarray
    l_ref: jnp.ndarray

    def desired(self, robot, t):
        return self.pose + 0.0 * t

    def lengths(self, robot, t):
        return self.l_ref + 0.0 * t

    @property
    def duration(self):
        return 4.0


def test_damped_motion_settles_at_the_straight_elastic_statics(box8):
    """Inputs shortened by 2 mm on cables 1-4 and lengthened by 1 mm on 5-8, Kelvin-Voigt damping: the
    platform settles (velocity below 1e-9) at the pose where the same law's static tensions balance the
    weight, solved without time (`statics.straight`), to 1e-9 m and 1e-9 rad."""
    from cdpr_jax.model.pose import angle_between
    from cdpr_jax.statics.straight import straight_equilibrium

    robot = box8.with_damping(1e10)
    law = cj.make_law("log-damped")
    eq = cj.inverse_geometry(robot, POSE)  # the start's chords
    l0 = np.linalg.norm(np.asarray(robot.exits) - np.asarray(eq.attachment), axis=1)
    l_ref = l0 + np.array([-2e-3] * 4 + [1e-3] * 4)
    ts = np.linspace(0.0, 4.0, 5)
    res = cj.simulate(robot, HeldLengths(pose=jnp.asarray(POSE), l_ref=jnp.asarray(l_ref)), law, ts,
                      rtol=1e-10, atol=1e-12, modal=False)
    assert int(res.status) == 0
    assert np.abs(np.asarray(res.v)[-1]).max() < 1e-9 and np.abs(np.asarray(res.omega)[-1]).max() < 1e-9
    st = straight_equilibrium(robot, l_ref, POSE, law=law, T0=res.T0, l0=res.l0)
    assert int(st.status) == 0
    moved = np.linalg.norm(np.asarray(st.p) - POSE[:3])
    assert moved > 1e-3
    np.testing.assert_allclose(np.asarray(res.p)[-1], np.asarray(st.p), rtol=0, atol=1e-9)
    assert float(angle_between(st.rotation, res.rotation[-1])) < 1e-9
    np.testing.assert_allclose(np.asarray(res.tension)[-1], np.asarray(st.tension), rtol=1e-7)


def test_natural_frequencies_match_scipy(box8):
    """At the start equilibrium: `K phi = w^2 M phi` (6 x 6) against scipy's `eigh(K, M)` with `K` by
    central differences of a numpy wrench (Hencky law, moments about the origin, gravity at `p + R c`) and
    `M` the kinetic energy's Hessian in `(v, omega)`, also by differences."""
    from cdpr_jax.dynamics.rigid_body import rigid_equilibrium, rigid_modes

    law = cj.make_law("log")
    eq = rigid_equilibrium(box8, jnp.asarray(POSE))
    p0 = POSE[:3]
    R0 = Rotation.from_euler("xyz", POSE[3:], degrees=True).as_matrix()
    modes = rigid_modes(box8, jnp.asarray(p0), jnp.asarray(R0), eq.l0, eq, law)
    T0, l0, EA = np.asarray(eq.T0), np.asarray(eq.l0), np.asarray(box8.EA)
    m, g, c, I = float(box8.mass), float(box8.g), np.asarray(box8.cog), np.asarray(box8.inertia)

    def wrench(x):
        p = p0 + x[:3]
        R = Rotation.from_rotvec(x[3:]).as_matrix() @ R0
        b, d, l = _numpy_state(box8, p, R)
        f = (T0 + EA * np.log(l / l0))[:, None] * d / l[:, None]
        w = np.array([0.0, 0.0, -m * g])
        return np.concatenate([f.sum(0) + w, np.cross(b - p, f).sum(0) + np.cross(R @ c, w)])

    h = 1e-6
    K = -np.stack([(wrench(h * e) - wrench(-h * e)) / (2 * h) for e in np.eye(6)], axis=1)
    K = 0.5 * (K + K.T)

    def kinetic(z):
        v, w = z[:3], z[3:]
        vc = v + np.cross(w, R0 @ c)
        return 0.5 * m * vc @ vc + 0.5 * w @ (R0 @ I @ R0.T) @ w

    E = np.eye(6)

    def second(i, j):  # d2 T / dz_i dz_j (exact for a quadratic form)
        a, b = E[i], E[j]
        return (kinetic(a + b) - kinetic(a - b) - kinetic(b - a) + kinetic(-a - b)) / 4

    M = np.array([[second(i, j) for j in range(6)] for i in range(6)])
    w2 = scipy.linalg.eigh(K, M, eigvals_only=True)
    np.testing.assert_allclose(np.asarray(modes.frequency_hz), np.sqrt(w2) / (2 * np.pi), rtol=1e-6)
    phi = np.asarray(modes.shapes)
    np.testing.assert_allclose(phi.T @ M @ phi, np.eye(6), atol=1e-9)


def test_helix_at_constant_orientation_tracks_and_vmaps_over_moduli(box8):
    """`ConstantOrientation(Helix)`: the winch inputs are the rigid inverse kinematics of the 6-DOF
    motion; the platform follows within millimetres, and a vmapped batch over moduli is the loop of
    single simulations."""
    import jax

    from cdpr_jax.model.trajectory import UserTrajectory

    path = UserTrajectory(fn=lambda t: jnp.array([0.3, -0.2, 2.0]) + 0.05 * jnp.array(
        [jnp.sin(t), 1.0 - jnp.cos(t), 0.5 * t * t * (3 - 2 * t)]), t_end=1.0)
    traj = ConstantOrientation(path=path, rpy_deg=POSE[3:])
    ts = np.linspace(0.0, 1.0, 11)
    law = cj.make_law("log")

    def run(E):
        return cj.simulate(box8.with_modulus(E), traj, law, ts, modal=False).p

    E = jnp.asarray(box8.E)[None] * jnp.array([[0.9], [1.1]])
    batch = np.asarray(jax.jit(jax.vmap(run))(E))
    one = cj.simulate(box8.with_modulus(E[1]), traj, law, ts, modal=False)
    np.testing.assert_allclose(batch[1], np.asarray(one.p), rtol=0, atol=1e-9)
    assert 1e-6 < np.abs(np.asarray(one.error)).max() < 5e-3 and float(np.max(one.orientation_error)) < 0.01


def test_cli_simulate_of_a_rigid_body_follows_a_csv_of_poses(box8, tmp_path, capsys):
    """`cdpr-jax simulate --trajectory-csv` with columns `t,x,y,z,roll,pitch,yaw`: the Newton-Euler run
    follows the poses (its commanded lengths are the rigid inverse kinematics of the spline through them),
    the summary's errors are the time series' (recomputed here: `|p - p_d|` and the angle of `R_d^T R` by
    scipy); a 4-column CSV for a rigid body and the point mass's options are one-line errors."""
    import json

    from cdpr_jax.cli import main

    t = np.linspace(0.0, 1.0, 11)
    h = t * t * (3 - 2 * t)
    rows = np.column_stack([t, 0.3 + 0.2 * h, -0.2 + 0 * t, 2.0 + 0.1 * h, 2.0 + 0 * t, -3.0 * (1 - h),
                            5.0 + 5.0 * h])
    csv = tmp_path / "poses.csv"
    csv.write_text("t,x,y,z,roll,pitch,yaw\n" + "\n".join(",".join(f"{v:.9g}" for v in r) for r in rows))
    robot = cj.write_robot(tmp_path / "box8.toml", box8)
    out = tmp_path / "sim"
    assert main(["simulate", "--robot", str(robot), "--trajectory-csv", str(csv), "--law", "log",
                 "--n-out", "51", "--out", str(out), "--no-figures"]) == 0
    capsys.readouterr()
    run = json.loads((out / "summary.json").read_text())["runs"][0]
    ts = np.load(out / "timeseries.npz")
    p, p_d, R = ts["log/p"], ts["log/p_d"], ts["log/rotation"]
    np.testing.assert_allclose(p_d[-1], rows[-1, 1:4], atol=1e-12)  # the spline ends on the last sample
    err = 1e3 * np.linalg.norm(p - p_d, axis=1)
    # (the inputs carry the start's pretension to every pose: the platform settles millimetres off)
    assert run["max_error_mm"] == pytest.approx(err.max(), rel=1e-12) and 1e-3 < err.max() < 20.0
    R_d = Rotation.from_euler("xyz", rows[-1, 4:], degrees=True)  # where the spline ends, and holds
    last = (R_d.inv() * Rotation.from_matrix(R[-1])).magnitude()
    assert np.degrees(ts["log/orientation_error"][-1]) == pytest.approx(np.degrees(last), rel=1e-6, abs=1e-9)
    assert run["solver"]["ok"] and len(run["natural_frequency_hz"]["t0"]) == 6
    bad = tmp_path / "xyz.csv"
    bad.write_text("t,x,y,z\n0,0,0,2\n1,0.1,0,2\n")
    assert main(["simulate", "--robot", str(robot), "--trajectory-csv", str(bad), "--out", str(out)]) == 2
    assert "expected 't,x,y,z,roll,pitch,yaw'" in capsys.readouterr().err
    assert main(["simulate", "--robot", str(robot), "--trajectory-csv", str(csv), "--compensate",
                 "--out", str(out)]) == 2
    assert "not available yet for a rigid-body platform" in capsys.readouterr().err


def test_simulate_batch_of_a_rigid_body_is_the_loop_of_single_simulations():
    """`simulate_batch` on `cogiro` (one ODE, the batch on the last axis, the Newton-Euler equations by
    component about the centre of mass, the fused Tsit5 loop with a shared step) against `cj.simulate`
    sample by sample (diffrax's Dopri5 with its own steps, the 6 x 6 mass matrix's solve): 3 samples with
    moduli per cable and masses, a 0.3 s motion at a tilted orientation; positions, rotations, tensions
    and the six natural frequencies agree to the integration tolerance (rtol 1e-8: 3e-11 m, 2e-8 of the
    tensions here). Bad inputs (a trajectory of positions, an inertia that is not positive definite, none)
    are one-line errors before anything compiles."""
    from cdpr_jax.dynamics.ode import with_params
    from cdpr_jax.model.trajectory import Helix, UserTrajectory

    robot = cj.load_robot("cogiro").robot
    path = UserTrajectory(fn=lambda t: jnp.array([0.2, -0.1, 2.5]) + 0.05 * jnp.array(
        [1.0 - jnp.cos(4 * t), jnp.sin(4 * t) ** 2, t * t]), t_end=0.3)
    traj = ConstantOrientation(path=path, rpy_deg=[3.0, -2.0, 10.0])
    law = cj.make_law("log")
    ts = np.linspace(0.0, 0.3, 7)
    E = float(robot.E[0]) * np.random.default_rng(1).uniform(0.7, 1.3, size=(3, 8))
    mass = np.array([80.0, 91.058, 100.0])
    batch = cj.simulate_batch(robot, traj, law, ts, {"E": E, "mass": mass})
    assert batch.p.shape == (3, 7, 3) and batch.rotation.shape == (3, 7, 3, 3)
    assert batch.frequency_hz.shape == (3, 7, 6) and batch.mode_shapes.shape == (3, 7, 6, 6)
    assert np.all(batch.ok) and len(set(batch.num_steps.tolist())) == 1  # one shared step
    for k in range(3):
        one = cj.simulate(with_params(robot, E=E[k], mass=mass[k]), traj, law, ts)
        assert bool(one.ok)
        np.testing.assert_allclose(batch.p[k], one.p, rtol=0, atol=1e-9)
        np.testing.assert_allclose(batch.rotation[k], one.rotation, rtol=0, atol=1e-9)
        np.testing.assert_allclose(batch.omega[k], one.omega, rtol=0, atol=1e-7)
        np.testing.assert_allclose(batch.tension[k], one.tension, rtol=1e-7)
        np.testing.assert_allclose(batch.frequency_hz[k], one.frequency_hz, rtol=1e-9)
        np.testing.assert_allclose(batch.T0[k], one.T0, rtol=1e-12)
    # the samples differ (not the same run thrice), and the platform does turn
    assert np.max(np.abs(batch.p[0] - batch.p[2])) > 1e-4 and np.max(batch.orientation_error) > 1e-3
    helix = Helix(R=0.1, pitch=0.0, beta0=0.0, beta1=0.0, beta2=2.5, t_sim=1.0, coeffs=(0.0, 1.0))
    point_path = lambda: cj.simulate_batch(robot, helix, law, ts, {"E": E})  # noqa: E731
    bad_inertia = lambda: cj.simulate_batch(robot, traj, law, ts, {"inertia": -np.eye(3)[None]})  # noqa: E731
    no_inertia = dataclasses.replace(robot, inertia=None)
    for call, match in ((point_path, "needs poses"), (bad_inertia, "positive definite"),
                        (lambda: cj.simulate_batch(no_inertia, traj, law, ts, {"E": E}), "need its inertia")):
        with pytest.raises(ValueError, match=match) as e:
            call()
        assert "\n" not in str(e.value)
