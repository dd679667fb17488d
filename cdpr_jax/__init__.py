"""cdpr_jax: differentiable, vectorised simulation of cable-driven parallel robots on JAX.

Importing the package switches JAX to float64 (`jax_enable_x64`): millimetre errors on cables of
hundreds of metres need it.
"""

import jax

jax.config.update("jax_enable_x64", True)

from .cable.catenary import CatenarySolution, forces, span  # noqa: E402
from .cable.material import (  # noqa: E402,E501
    damping_coefficient,
    identify_dma,
    iso12076_modulus,
    nominal_modulus,
    storage_modulus,
)
from .cable.tension import CableState, Hencky, HenckyKelvinVoigt, LinearCurrent, LinearFrozen, make_law  # noqa: E402
from .dynamics import SimulationResult, simulate, simulate_batch, static_equilibrium  # noqa: E402
from .modal import natural_modes  # noqa: E402
from .robot import Pulley, Robot  # noqa: E402
from .robot_file import RobotFileError, RobotSpec, list_presets, load_robot  # noqa: E402
from .statics import DirectGeometry, InverseGeometry, direct_geometry, inverse_geometry  # noqa: E402
from .tension_distribution import distribute_tensions  # noqa: E402
from .trajectory import Helix, Stationary, Trapezoid, UserTrajectory  # noqa: E402

__all__ = [
    "CableState",
    "CatenarySolution",
    "DirectGeometry",
    "InverseGeometry",
    "direct_geometry",
    "inverse_geometry",
    "forces",
    "span",
    "Hencky",
    "HenckyKelvinVoigt",
    "Helix",
    "LinearCurrent",
    "LinearFrozen",
    "Pulley",
    "Robot",
    "RobotFileError",
    "RobotSpec",
    "SimulationResult",
    "Stationary",
    "Trapezoid",
    "UserTrajectory",
    "damping_coefficient",
    "distribute_tensions",
    "identify_dma",
    "iso12076_modulus",
    "list_presets",
    "load_robot",
    "make_law",
    "natural_modes",
    "nominal_modulus",
    "simulate",
    "simulate_batch",
    "static_equilibrium",
    "storage_modulus",
]
__version__ = "0.1.0"
