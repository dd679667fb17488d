"""cdpr_jax: differentiable, vectorised simulation of cable-driven parallel robots on JAX.

Importing the package switches JAX to float64 (`jax_enable_x64`: millimetre errors on cables of hundreds
of metres need it) and turns the persistent compilation cache on (see `cdpr_jax.engine.cache`). The public
names
below are imported lazily, on first use, so that `import cdpr_jax` (and `cdpr-jax --help`) does not pay
for importing JAX.
"""

from .core.lazy import exports as _lazy
from .engine import cache as _cache_settings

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
    "beyond.calibration": ("Calibration", "calibrate", "calibrate_robust", "design_experiment"),
    "dynamics.compensated_motion": ("Compensated", "compensated_inputs", "invert_static_tension"),
    "statics.compensation": ("Compensation", "compensate"),
    "dynamics.ode": (
        "DOPRI5", "FAST", "TSIT5", "SimulationResult", "simulate", "simulate_batch", "static_equilibrium",
    ),
    "dynamics.modal": ("natural_modes",),
    "engine.executors": ("DaskExecutor", "InProcess"),
    "dynamics.rigid_body": ("RigidSimulation", "rigid_modes"),
    "model.robot": ("Pulley", "Robot"),
    "model.robot_file": ("RobotFileError", "RobotSpec", "list_presets", "load_robot", "write_robot"),
    "uncertainty.robust": ("RobustCompensation", "RobustSettings", "robust_compensate"),
    "core.explicit_rk": ("FusedRK",),
    "core.solvers": ("Dogleg", "FixedNewton", "Newton", "NewtonThenDogleg", "Retry", "THROUGHPUT"),
    "statics.equilibrium": (
        "DirectGeometry", "InverseGeometry", "direct_geometry", "elastic_start", "inverse_geometry",
    ),
    "core.status": ("Status",),
    "statics.tension_distribution": (
        "DISTRIBUTIONS", "Barycentre", "ClosedForm", "Distribution", "FarFromBounds", "ImprovedClosedForm",
        "MinInfNorm", "MinNorm", "MinOneNorm", "TensionDistribution", "distribute_tensions",
        "get_distribution", "robot_distribution",
    ),
    "model.trajectory": ("ConstantOrientation", "Helix", "SampledPath", "Stationary", "Trapezoid",
                         "UserTrajectory"),
    "statics.straight": ("StraightEquilibrium", "straight_equilibrium"),
    "statics.interference": (
        "Interference", "InterferenceSettings", "cable_shapes", "interference", "segment_distance",
        "shape_interference",
    ),
    "statics.wrench": (
        "CapacityMargin", "WrenchClosure", "WrenchFacets", "available_wrench_facets", "capacity_margin",
        "structure_condition", "tension_factor", "wrench_box_vertices", "wrench_closure", "wrench_list",
        "wrench_scale",
    ),
}
_WINGS = (
    "core", "engine", "model", "cable", "statics", "dynamics", "uncertainty", "batch", "accuracy", "beyond",
    "plotting", "studies", "cli",
)
"""The package's wings, from the ground up: a module imports only from its own wing and those before it
(tests/test_layers.py checks)."""

__version__ = "0.1.0"
__getattr__, __dir__, __all__ = _lazy(__name__, _EXPORTS, _WINGS)
