"""Root-finding settings as objects: which method, its tolerances and its step budget.

The direct geometrico-catenary model (acc. Sec. 2.2, Eq. 20) and every batch driver take one of these
instead of a string and loose numbers:

- `Newton`: the fast solver (optimistix `Newton` with the block-arrow step of `cdpr_jax.statics`;
  4-6 steps from the inverse model, may diverge where a cable nearly slackens);
- `Dogleg`: the robust solver (optimistix `Dogleg` trust region, ~3x the steps);
- `NewtonThenDogleg`: inside one jitted call, Newton, then Dogleg from the same start where Newton failed
  (`lax.cond`; under `vmap` both always run, so batch drivers use `cdpr_jax.engine` with
  `Retry(Newton(...), Dogleg(...))` instead, which reruns only the rows that failed).

They are static pytrees (hashable): usable as `jax.jit` static arguments and as cache keys. `Retry` pairs
a fast and a robust solver for the batch engine.
"""

from __future__ import annotations

import equinox as eqx


class Newton(eqx.Module):
    """Newton's method; converged when the scaled step is below `rtol`/`atol` (optimistix's test)."""

    rtol: float = eqx.field(static=True, default=1e-10)
    atol: float = eqx.field(static=True, default=1e-10)
    max_steps: int = eqx.field(static=True, default=32)


class Dogleg(eqx.Module):
    """Dogleg trust region (robust where Newton diverges, more steps)."""

    rtol: float = eqx.field(static=True, default=1e-10)
    atol: float = eqx.field(static=True, default=1e-10)
    max_steps: int = eqx.field(static=True, default=128)


class NewtonThenDogleg(eqx.Module):
    """Newton, then Dogleg from the same start where Newton did not converge (one jitted call)."""

    newton: Newton = eqx.field(static=True, default=Newton())
    dogleg: Dogleg = eqx.field(static=True, default=Dogleg())


class Retry(eqx.Module):
    """For the batch engine: `fast` on every row, then `robust` on the rows that failed (`None`: no retry)."""

    fast: Newton | Dogleg = eqx.field(static=True, default=Newton(max_steps=6))
    robust: Newton | Dogleg | None = eqx.field(static=True, default=Dogleg())


FAST = Newton(max_steps=6)
"""The first pass of maps: converged poses need 4-6 steps from the inverse model's start, so a few hard
poses do not hold the vmapped batch in lockstep for 32 steps."""

MAPS = Retry(FAST, Dogleg())
"""The maps' default: `FAST`, then Dogleg (128 steps) on the poses that did not converge."""

ROBUST = Retry(Newton(), Dogleg())
"""Single poses and small batches: Newton with the full budget, then Dogleg on what failed."""
