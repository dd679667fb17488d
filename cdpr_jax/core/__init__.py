"""The ground floor: what every model shares and nothing of cables — the statuses (`core.status`, one
enum with messages), the solver objects (`core.solvers`), the block-arrow linear algebra of the statics'
Jacobian (`core.block_arrow`) and its implicit adjoint (`core.implicit`), the fused explicit Runge-Kutta
integrator (`core.explicit_rk`) and lazy re-exports (`core.lazy`)."""
