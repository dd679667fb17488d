"""The accuracy paper's statics, one pose at a time: the tension distribution (acc. Sec. 2.1,
`statics.tension_distribution`), the inverse geometric and direct geometrico-catenary models
(acc. Secs. 2.1-2.2, `statics.equilibrium`) with their closed-form block Jacobian
(`statics.jacobian`), the compensated lengths (`statics.compensation`, the elasto-geometric inverse
model, beyond the paper), the wrench-feasibility and wrench-closure tests with their metrics
(`statics.wrench`), the cables' interference (`statics.interference`), the structure matrices of the
straight and sagging cables (`statics.structure`), the full model's stiffness (`statics.stiffness`) and
one pose's workspace tests (`statics.workspace_terms`)."""

from ..core.lazy import exports as _lazy

# `cdpr_jax.statics.<module>` on first use
__getattr__, __dir__, __all__ = _lazy(
    __name__, {}, ("compensation", "equilibrium", "interference", "jacobian", "stiffness", "structure",
                   "tension_distribution", "workspace_terms", "wrench")
)
