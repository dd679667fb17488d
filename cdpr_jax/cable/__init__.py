"""Cable models: tension laws, material identification, catenaries."""

from ..core.lazy import exports as _lazy

# `cdpr_jax.cable.<module>` on first use
__getattr__, __dir__, __all__ = _lazy(
    __name__, {}, ("catenary", "material", "tension",)
)
