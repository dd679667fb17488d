"""cdpr_jax: differentiable, vectorised simulation of cable-driven parallel robots on JAX.

Importing the package switches JAX to float64 (`jax_enable_x64`: millimetre errors on cables of hundreds
of metres need it) and turns the persistent compilation cache on (see `cdpr_jax.cache`). The public names
below are imported lazily, on first use, so that `import cdpr_jax` (and `cdpr-jax --help`) does not pay
for importing JAX.
"""

from __future__ import annotations

import importlib

from . import cache as _cache_settings

_cache_settings.configure()

_EXPORTS = {
    "cable.catenary": ("CatenarySolution", "forces", "span"),
    "cable.material": (
        "damping_coefficient",
        "identify_dma",
        "iso12076_modulus",
        "nominal_modulus",
        "storage_modulus",
    ),
    "cable.tension": (
        "CableState", "Hencky", "HenckyKelvinVoigt", "LinearCurrent", "LinearFrozen", "make_law",
    ),
    "calibration": ("Calibration", "calibrate", "calibrate_robust", "design_experiment"),
    "compensated_motion": ("Compensated", "compensated_inputs", "invert_static_tension"),
    "compensation": ("Compensation", "compensate"),
    "dynamics": (
        "DOPRI5", "FAST", "TSIT5", "SimulationResult", "simulate", "simulate_batch", "static_equilibrium",
    ),
    "modal": ("natural_modes",),
    "robot": ("Pulley", "Robot"),
    "robot_file": ("RobotFileError", "RobotSpec", "list_presets", "load_robot", "write_robot"),
    "robust": ("RobustCompensation", "RobustSettings", "robust_compensate"),
    "explicit_rk": ("FusedRK",),
    "solvers": ("Dogleg", "FixedNewton", "Newton", "NewtonThenDogleg", "Retry", "THROUGHPUT"),
    "statics": ("DirectGeometry", "InverseGeometry", "direct_geometry", "elastic_start", "inverse_geometry"),
    "status": ("Status",),
    "tension_distribution": ("distribute_tensions",),
    "trajectory": ("Helix", "Stationary", "Trapezoid", "UserTrajectory"),
}
_WHERE = {name: mod for mod, names in _EXPORTS.items() for name in names}
_SUBMODULES = (
    "batch", "block_arrow", "cable", "calibration", "compensated_motion", "compensation", "design",
    "dynamics", "engine", "explicit_rk", "implicit", "kinematics", "modal", "plotting", "pulley", "robot",
    "robot_file", "robust", "search", "solvers", "statics", "statics_jacobian", "status", "studies",
    "tension_distribution", "trajectory", "uncertainty", "workspace",
)

__all__ = sorted(_WHERE)
__version__ = "0.1.0"


def __getattr__(name: str):
    if name in _WHERE:
        value = getattr(importlib.import_module(f".{_WHERE[name]}", __name__), name)
        globals()[name] = value
        return value
    if name in _SUBMODULES:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(__all__))
