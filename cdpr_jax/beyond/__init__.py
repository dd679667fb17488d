"""Beyond the papers, through the direct model's implicit gradients: calibration of the model from
measured poses with experiment design (`beyond.calibration`) and design optimisation of a robot over a
region of poses (`beyond.design`)."""

from ..core.lazy import exports as _lazy

# `cdpr_jax.beyond.<module>` on first use
__getattr__, __dir__, __all__ = _lazy(
    __name__, {}, ("calibration", "design",)
)
