"""Natural frequencies (dyn. Sec. 4.2) against a stiffness matrix built independently by finite
differences."""

import jax.numpy as jnp
import numpy as np
import pytest

import cdpr_jax  # noqa: F401  (float64 on)
from cdpr_jax.cable.tension import CableState, make_law
from cdpr_jax.dynamics.modal import axial_stiffness, cartesian_stiffness, natural_modes
from cdpr_jax.dynamics.ode import cable_state, simulate, static_equilibrium
from cdpr_jax.model.trajectory import Stationary

PAPER_FREQUENCY_HZ = 1.67  # dyn. Sec. 4.2, illustrative robot at P1 (docs/model-readings.md: ours differs)


def np_geometry(exits, p):
    d = np.asarray(exits, dtype=float) - np.asarray(p, dtype=float)
    l = np.linalg.norm(d, axis=1)
    return d / l[:, None], l


class NumpyRobot:
    """Independent numpy model of the 3-cable robot with the log law and l_ref = l0 (no reeling)."""

    def __init__(self, exits, mass, g, EA, p_eq):
        self.exits, self.mass, self.g, self.EA = np.asarray(exits, dtype=float), mass, g, np.asarray(EA)
        u, self.l0 = np_geometry(self.exits, p_eq)
        self.T0 = np.linalg.solve(u.T, np.array([0.0, 0.0, mass * g]))  # sum T0_i u_i = m g e_z

    def tensions(self, p):
        _, l = np_geometry(self.exits, p)
        return self.T0 + self.EA * np.log(l / self.l0)

    def force(self, p):
        u, _ = np_geometry(self.exits, p)
        return self.tensions(p) @ u - np.array([0.0, 0.0, self.mass * self.g])

    def potential(self, p):
        """Gravity plus U_i = int_{l0}^{l} T_i = T0 (l - l0) + E S (l ln(l/l0) - l + l0)."""
        _, l = np_geometry(self.exits, p)
        U = self.T0 * (l - self.l0) + self.EA * (l * np.log(l / self.l0) - l + self.l0)
        return self.mass * self.g * p[2] + U.sum()

    def stiffness_fd(self, p, h=1e-3):
        """K = -dF/dp by central differences."""
        K = np.empty((3, 3))
        for j in range(3):
            e = np.zeros(3)
            e[j] = h
            K[:, j] = -(self.force(p + e) - self.force(p - e)) / (2 * h)
        return K

    def hessian_fd(self, p, h=1e-2):
        """Hessian of the potential by central second differences."""
        H = np.empty((3, 3))
        e = np.eye(3) * h
        V = self.potential
        for i in range(3):
            for j in range(3):
                d2 = V(p + e[i] + e[j]) - V(p + e[i] - e[j]) - V(p - e[i] + e[j]) + V(p - e[i] - e[j])
                H[i, j] = d2 / (4 * h * h)
        return H


def fd_frequencies(K, mass):
    w2 = np.linalg.eigvalsh(0.5 * (K + K.T) / mass)
    return np.sqrt(w2) / (2 * np.pi)


POSES = [(28.86, 0.0, 5.0), (40.0, 10.0, 12.0), (15.0, -20.0, 30.0)]


@pytest.mark.parametrize("pose", POSES)
def test_natural_frequencies_vs_finite_differences(robot, pose):
    p = np.array(pose)
    ref = NumpyRobot(robot.exits, float(robot.mass), float(robot.g), np.asarray(robot.EA), p)
    K_fd = ref.stiffness_fd(p)
    np.testing.assert_allclose(K_fd, K_fd.T, atol=1e-6 * np.abs(K_fd).max())
    f_fd = fd_frequencies(K_fd, ref.mass)

    # the potential's Hessian is the same matrix (conservative forces)
    np.testing.assert_allclose(ref.hessian_fd(p), K_fd, rtol=0, atol=1e-5 * np.abs(K_fd).max())
    np.testing.assert_allclose(ref.force(p), 0.0, atol=1e-9)  # p is an equilibrium

    eq = static_equilibrium(robot, jnp.asarray(p))
    np.testing.assert_allclose(np.asarray(eq.T0), ref.T0, rtol=1e-12)
    for name in ("log", "log-damped", "linear-frozen", "linear-current"):
        law = make_law(name)
        s = cable_state(robot, Stationary(p=p), eq, 0.0, jnp.asarray(p), jnp.zeros(3))
        u = (robot.exits - p) / s.l[:, None]
        modes = natural_modes(robot.mass, u, law(s), s.l, axial_stiffness(law, s))
        # at the equilibrium l = l_ref = l0, so all four laws have dT/dl = E S / l0
        np.testing.assert_allclose(np.asarray(modes.stiffness), K_fd, rtol=0, atol=1e-7 * np.abs(K_fd).max())
        np.testing.assert_allclose(np.asarray(modes.frequency_hz), f_fd, rtol=1e-6)
        # K phi = w^2 m phi with mass-normalised shapes
        phi, w2 = np.asarray(modes.shapes), (2 * np.pi * np.asarray(modes.frequency_hz)) ** 2
        np.testing.assert_allclose(phi.T @ (float(robot.mass) * phi), np.eye(3), atol=1e-12)
        np.testing.assert_allclose(phi.T @ K_fd @ phi, np.diag(w2), atol=1e-6 * w2.max())
        # each shape signed so that its largest component is positive (otherwise arbitrary)
        assert np.all(phi[np.argmax(np.abs(phi), axis=0), np.arange(3)] > 0)


def test_axial_stiffness_of_each_law():
    """dT/dl off equilibrium (l != l_ref != l0) against the hand derivatives."""
    a = lambda x: jnp.asarray(x, dtype=float)  # noqa: E731
    l, l_ref, l0 = np.array([50.2, 61.0]), np.array([50.0, 60.5]), np.array([50.1, 60.0])
    EA = np.array([7e5, 8e5])
    s = CableState(a(l), a([0.0, 0.0]), a(l_ref), a([0.1, -0.2]), a(l0), a([1e3, 2e3]), a(EA), a([1e4, 1e4]))
    expected = {
        "linear-frozen": EA / l0,
        "linear-current": EA * l_ref / l**2,  # d/dl [E S (l - l_ref) / l]
        "log": EA / l,
        "log-damped": EA / l,  # l_dot = 0: the damping term c S l_dot / l has no l-derivative
    }
    for name, k in expected.items():
        np.testing.assert_allclose(np.asarray(axial_stiffness(make_law(name), s)), k, rtol=1e-13)


def test_cartesian_stiffness_single_cable():
    """One vertical cable: axial stiffness along it, pendulum stiffness T/l across it."""
    K = np.asarray(cartesian_stiffness(jnp.array([[0.0, 0.0, 1.0]]), jnp.array([100.0]), jnp.array([2.0]),
                                       jnp.array([5e4])))
    np.testing.assert_allclose(K, np.diag([50.0, 50.0, 5e4]), rtol=1e-15)


def test_frequency_from_simulation_and_paper_start(robot, helix):
    """`SimulationResult.frequency_hz[0]` at the helix start (t = 0, static equilibrium) equals the FD
    frequencies; printed beside the paper's value (no assertion against the paper: see
    docs/model-readings.md)."""
    p = np.asarray(helix.start(robot))
    ref = NumpyRobot(robot.exits, float(robot.mass), float(robot.g), np.asarray(robot.EA), p)
    f_fd = fd_frequencies(ref.stiffness_fd(p), ref.mass)
    res = simulate(robot, helix, make_law("log"), jnp.array([0.0, 0.5]))
    assert bool(res.ok)
    f_sim = np.asarray(res.frequency_hz[0])
    np.testing.assert_allclose(f_sim, f_fd, rtol=1e-6)
    fmt = lambda x, n: np.array2string(np.asarray(x), precision=n)  # noqa: E731
    print(f"\nillustrative robot at the helix start {p}, E = {float(robot.E[0]) / 1e9:.1f} GPa: natural "
          f"frequencies {fmt(f_sim, 5)} Hz (FD numpy: {fmt(f_fd, 5)}); paper: {PAPER_FREQUENCY_HZ} Hz; "
          f"T0 = {fmt(ref.T0, 1)} N, l0 = {fmt(ref.l0, 3)} m")
    # docs/model-readings.md expects 0.89-0.98 Hz for this reading of the model
    assert 0.85 < f_sim.min() and f_sim.max() < 1.0
