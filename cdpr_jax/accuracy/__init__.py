"""Accuracy over the modulus box, batched through the program catalogue (`cdpr_jax.batch`): the worst-case
search per pose (acc. Sec. 3.3, `Delta p_max`, `delta p`, Omega; `accuracy.search`) and the workspace
maps (acc. Sec. 4, Fig. 9; `accuracy.maps`)."""

from ..core.lazy import exports as _lazy

# `cdpr_jax.accuracy.<module>` on first use
__getattr__, __dir__, __all__ = _lazy(
    __name__, {}, ("maps", "search",)
)
