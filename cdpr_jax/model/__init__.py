"""The robot: its parameters (`model.robot`), its file (`model.robot_file`, TOML presets and user files),
the straight-cable kinematics (`model.kinematics`), rigid-body poses (`model.pose`), the universal-joint
pulleys (acc. Sec. 2.1, `model.pulley`) and the desired trajectories (dyn. Sec. 4: helix, trapezoid,
user paths; `model.trajectory`)."""

from ..core.lazy import exports as _lazy

# `cdpr_jax.model.<module>` on first use
__getattr__, __dir__, __all__ = _lazy(
    __name__, {}, ("kinematics", "pose", "pulley", "robot", "robot_file", "trajectory",)
)
