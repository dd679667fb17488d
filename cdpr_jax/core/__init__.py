"""The ground floor: what every model shares and nothing of cables — the statuses (`core.status`, one
enum with messages), the solver objects (`core.solvers`), the block-arrow linear algebra of the statics'
Jacobian (`core.block_arrow`) and its implicit adjoint (`core.implicit`), the fused explicit Runge-Kutta
integrator (`core.explicit_rk`) and lazy re-exports (`core.lazy`)."""

from .lazy import exports as _lazy

# `cdpr_jax.core.<module>` on first use
__getattr__, __dir__, __all__ = _lazy(
    __name__, {}, ("block_arrow", "explicit_rk", "implicit", "lazy", "solvers", "status",)
)
