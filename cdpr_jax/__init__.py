"""cdpr_jax: differentiable, vectorised simulation of cable-driven parallel robots on JAX.

Importing the package switches JAX to float64 (`jax_enable_x64`): millimetre errors on cables of
hundreds of metres need it.
"""

import jax

jax.config.update("jax_enable_x64", True)

from .robot import Pulley, Robot  # noqa: E402

__all__ = ["Pulley", "Robot"]
__version__ = "0.1.0"
