"""The package's two studies, the I/O edge that runs the numerical core and writes figures and reports.

- `studies.dynamics`: tension laws on a robot along a trajectory (`cdpr-jax simulate`,
  `cdpr-jax run --study dynamics`);
- `studies.accuracy`: the accuracy paper's study on `am15` (`cdpr-jax run`, the default).

The submodules are imported on use (`from cdpr_jax.studies import accuracy`): each imports JAX.
"""

from ..core.lazy import exports as _lazy

# `cdpr_jax.studies.<module>` on first use
__getattr__, __dir__, __all__ = _lazy(
    __name__, {}, ("accuracy", "compensation", "dynamics", "report",)
)
