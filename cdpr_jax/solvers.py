"""Root-finding settings as objects: which method, its tolerances and its step budget.

The direct geometrico-catenary model (acc. Sec. 2.2, Eq. 20) and every batch driver take one of these
instead of a string and loose numbers:

- `Newton`: the fast solver (optimistix `Newton` with the block-arrow step of `cdpr_jax.statics`;
  4-6 steps from the inverse model, may diverge where a cable nearly slackens);
- `Dogleg`: the robust solver (optimistix `Dogleg` trust region, ~3x the steps);
- `FixedNewton`: exactly `steps` Newton steps (written out, or a `fori_loop`; no early exit, no per-step
  test across a vmapped batch), the iterate frozen once converged; converged by optimistix's test. The first
  pass of maps: the engine solves the rows it leaves unconverged again (`Retry` chains);
- `NewtonThenDogleg`: inside one jitted call, Newton, then Dogleg from the same start where Newton failed
  (`lax.cond`; under `vmap` both always run, so batch drivers use `cdpr_jax.engine` with
  `Retry(Newton(...), Dogleg(...))` instead, which reruns only the rows that failed).

They are static pytrees (hashable): usable as `jax.jit` static arguments and as cache keys. `Retry` pairs
a fast and a robust solver for the batch engine; its robust member may itself be a `Retry` (a chain of
stages, each on the rows the previous one left unconverged).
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


class FixedNewton(eqx.Module):
    """`steps` Newton steps with the block-arrow step, no early exit (under `vmap` no pose waits for a
    test of the others); converged where the last step taken met optimistix's test (scaled step below
    `rtol`/`atol`, residual below `atol`); the iterate is frozen from the step that converged on."""

    steps: int = eqx.field(static=True, default=4)
    rtol: float = eqx.field(static=True, default=1e-10)
    atol: float = eqx.field(static=True, default=1e-10)
    unroll: bool = eqx.field(static=True, default=True)  # the steps written out (False: a fori_loop)


class NewtonThenDogleg(eqx.Module):
    """Newton, then Dogleg from the same start where Newton did not converge (one jitted call)."""

    newton: Newton = eqx.field(static=True, default=Newton())
    dogleg: Dogleg = eqx.field(static=True, default=Dogleg())


class Retry(eqx.Module):
    """For the batch engine: `fast` on every row, then `robust` on the rows that failed (`None`: no retry;
    a `Retry`: a further chain of stages on those rows)."""

    fast: Newton | Dogleg | FixedNewton = eqx.field(static=True, default=Newton(max_steps=6))
    robust: Newton | Dogleg | FixedNewton | Retry | None = eqx.field(static=True, default=Dogleg())

    @property
    def stages(self) -> tuple:
        """The solvers of the chain, in the order they run."""
        rest = () if self.robust is None else (
            self.robust.stages if isinstance(self.robust, Retry) else (self.robust,))
        return (self.fast, *rest)


FIXED = FixedNewton(steps=3)
"""The first pass of `THROUGHPUT`: 3 Newton steps on every pose, no pose waiting for the others. From the
elastic start (`statics.elastic_start`) Newton converges quadratically within 3-4 steps, the 4th only
confirming the 3rd: the equations then hold to round-off (`statics.equilibrium` counts a residual below
1e-12 as converged), so 3 steps serve 99.4 % of 1e4 accessible am15 poses (positions within 3e-14 m of 4
steps'), and the engine solves the rest again."""

MORE = FixedNewton(steps=8, unroll=False)
"""The second stage of `THROUGHPUT`: 8 Newton steps (a `fori_loop`) from the same start on the few poses
`FIXED` left unconverged. On 1e4 am15 poses `FIXED` leaves 59, of which Newton converges 58 in 6-8 steps
and one not in 32 (Dogleg's). Under `vmap` optimistix's early-exit `Newton` runs as many steps as the
slowest row anyway; this loop, without the per-step test and optimistix's state, took 14.8 vs 33.5 ms for
12 steps on those 59 poses (a 256-row call, 2 cores), the same iterates."""

THROUGHPUT = Retry(FIXED, Retry(MORE, Dogleg()))
"""Large batches: `FIXED` on every pose; `MORE` from the same start on the poses it left unconverged
(compaction: a smaller batch); Dogleg (128 steps) on what still failed. Same equilibria as the former
`Retry(Newton(max_steps=6), Dogleg())` to round-off (not bit for bit: other steps)."""

MAPS = THROUGHPUT
"""The maps' default (every batch driver's): `THROUGHPUT`. Measured on 1e4 am15 poses (2 cores, issue 12):
~3.5x the equilibria per second of the former `Retry(Newton(max_steps=6), Dogleg())` at the same
positions (8e-14 m)."""

ROBUST = Retry(Newton(), Dogleg())
"""Single poses and small batches: Newton with the full budget, then Dogleg on what failed."""
