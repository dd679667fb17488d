"""Shared fixtures: the illustrative 3-cable robot of the dynamics paper, built directly with `Robot(...)`.

Exit `b1 = (0, 50, 50)` is our reconstruction (see ../shared/MODEL_NOTES.md); the rest is from the paper.
"""

import numpy as np
import pytest

import cdpr_jax  # noqa: F401  (float64 on)
from cdpr_jax import Pulley, Robot
from cdpr_jax.trajectory import Helix

ILLUSTRATIVE_EXITS = np.array([(0.0, 50.0, 50.0), (0.0, -50.0, 50.0), (86.60, 0.0, 50.0)])
E_NOM = 102.2e9
AREA = 7.1675e-6
BREAKING = 10290.0


def build_robot(exits=ILLUSTRATIVE_EXITS, *, mass=300.0, g=9.8, E=E_NOM, area=AREA, damping=0.0,
                tension_min=0.0, tension_max=BREAKING) -> Robot:
    exits = np.asarray(exits, dtype=float)
    m = exits.shape[0]
    full = lambda x: np.broadcast_to(np.asarray(x, dtype=float), (m,)).copy()  # noqa: E731
    return Robot(
        exits=exits, mass=np.asarray(mass, dtype=float), g=np.asarray(g, dtype=float), E=full(E),
        area=full(area), linear_mass=full(0.0), breaking_load=full(BREAKING), tension_min=full(tension_min),
        tension_max=full(tension_max), damping=full(damping), winch_exits=exits.copy(),
        frame_min=np.array([-10.0, -60.0, 0.0]), frame_max=np.array([100.0, 60.0, 50.0]), pulley=Pulley(),
        name="illustrative3-test",
    )


@pytest.fixture(scope="session")
def make_robot():
    """Factory: `make_robot(**overrides)` builds a variant of the illustrative robot."""
    return build_robot


@pytest.fixture(scope="session")
def robot():
    return build_robot()


@pytest.fixture(scope="session")
def helix():
    """The paper's illustrative helix (dyn. Eq. 13), 50 s, three turns."""
    return Helix(R=5.0, pitch=0.5, beta0=23.86, beta1=0.0, beta2=5.0, t_sim=50.0,
                 coeffs=(0.0, 0.0, 0.0, 60 * np.pi, -90 * np.pi, 36 * np.pi))


@pytest.fixture(scope="session")
def short_helix():
    """A small, quick helix (one turn of radius 0.5 m in 5 s) starting at (28.86, 0, 5)."""
    return Helix(R=0.5, pitch=0.05, beta0=28.36, beta1=0.0, beta2=5.0, t_sim=5.0,
                 coeffs=(0.0, 0.0, 0.0, 20 * np.pi, -30 * np.pi, 12 * np.pi))

