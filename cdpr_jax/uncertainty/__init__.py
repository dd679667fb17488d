"""The modulus uncertainty at one pose (acc. Sec. 3): the modulus box, its vertices and the worst-case
objective (acc. Eq. 25, `uncertainty.box`), and the robust compensation over the box
(`uncertainty.robust`, beyond the paper)."""

from ..core.lazy import exports as _lazy

# `cdpr_jax.uncertainty.<module>` on first use
__getattr__, __dir__, __all__ = _lazy(
    __name__, {}, ("box", "robust",)
)
