"""The dynamics paper's model, one run at a time: the point-mass ODE driven by winch inputs (dyn. Sec. 3,
`dynamics.ode`), the natural frequencies (`dynamics.modal`) and the compensated inputs that put the
platform on the desired path under its own weight (`dynamics.compensated_motion`)."""

from ..core.lazy import exports as _lazy

# `cdpr_jax.dynamics.<module>` on first use
__getattr__, __dir__, __all__ = _lazy(
    __name__, {}, ("compensated_motion", "modal", "ode",)
)
