"""The accuracy paper's statics, one pose at a time: the tension distribution (acc. Sec. 2.1,
`statics.tension_distribution`), the inverse geometric and direct geometrico-catenary models
(acc. Secs. 2.1-2.2, `statics.equilibrium`) with their closed-form block Jacobian
(`statics.jacobian`), the compensated lengths (`statics.compensation`, the elasto-geometric inverse
model, beyond the paper), and the wrench-feasibility and wrench-closure tests with their metrics
(`statics.wrench`)."""

from ..core.lazy import exports as _lazy

# `cdpr_jax.statics.<module>` on first use
__getattr__, __dir__, __all__ = _lazy(
    __name__, {}, ("compensation", "equilibrium", "jacobian", "tension_distribution", "wrench")
)
