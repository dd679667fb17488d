"""Root-finding settings as objects: which method, its tolerances and its step budget.

The direct geometrico-catenary model (acc. Sec. 2.2, Eq. 20) and every batch driver take one of these
instead of a string and loose numbers:

- `Newton`: the fast solver (optimistix `Newton` with the block-arrow step of `cdpr_jax.statics.equilibrium`;
  4-6 steps from the inverse model, may diverge where a cable nearly slackens);
- `Dogleg`: the robust solver (optimistix `Dogleg` trust region, ~3x the steps);
- `FixedNewton`: at most `steps` Newton steps (a `while_loop` that stops once every row has converged, its
  budget a traced argument so that one compiled program serves every budget; or the steps written out),
  the iterate frozen once converged; converged by optimistix's test. The first pass of maps: the engine
  solves the rows it leaves unconverged again (`Retry` chains);
- `Retry`: a fast solver, then a robust one from the same start where the fast one failed; a chain when
  the robust member is itself a `Retry`. The batch engine (`cdpr_jax.engine.solve_rows`) runs each stage
  on the rows the previous ones left unconverged; a single jitted solve (`statics.solve_unknowns`) runs
  the later stages under `lax.cond` (under `vmap` every stage then runs, so batch drivers go through the
  engine). Both keep a retried result under the one rule `status.retry_wins`. `NewtonThenDogleg()` is
  `Retry(Newton(), Dogleg())`.

They are static pytrees (hashable): usable as `jax.jit` static arguments and as cache keys. `Retry` pairs
a fast and a robust solver for the batch engine; its robust member may itself be a `Retry` (a chain of
stages, each on the rows the previous one left unconverged).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import equinox as eqx

RETRY_ROWS = 16
RETRY_SMALL = 32
COMPILE_ROWS = 256
"""Calls of at most this many rows (`engine.SMALL`: a single pose, a small map, a calibration) solve the
Newton step's block-arrow system by LAPACK's partial pivoting (`lapack=True`, `for_rows`): on am15 (2
cores) the `direct` program then traces and compiles in 2.3 s against 3.8 s with the fixed-order
elimination, which runs 1024 rows in 10 ms against 13 ms: where few rows run, compiling dominates. The
programs that apply it: direct, calibrate, sensitivities, robust and a single pose's stages; not the
search's evaluate, called ~30 times per pose (`batch._evaluate_fn`)."""


def _for_rows(solver, n: int):
    """`solver` for calls of `n` rows: LAPACK's elimination where `n <= COMPILE_ROWS` (see there)."""
    return dataclasses.replace(solver, lapack=n <= COMPILE_ROWS)


class Newton(eqx.Module):
    """Newton's method; converged when the scaled step is below `rtol`/`atol` (optimistix's test)."""

    rtol: float = eqx.field(static=True, default=1e-10)
    atol: float = eqx.field(static=True, default=1e-10)
    max_steps: int = eqx.field(static=True, default=32)
    lapack: bool = eqx.field(static=True, default=False)
    """The step by LAPACK's partial pivoting instead of the fixed-order elimination (`COMPILE_ROWS`)."""
    retry_rows: ClassVar[tuple[int, int | None]] = (RETRY_SMALL, None)
    """`(floor, ceiling)` of the calls of a retry pass with this solver (`engine.retry_call`): a Newton-type
    pass is a compaction of the batch, bucketed from a small floor up to the pass's call size."""

    def for_rows(self, n: int) -> Newton:
        """This solver for a compiled call of `n` rows (`COMPILE_ROWS`)."""
        return _for_rows(self, n)

    def program(self):
        """`(solver, budget)`: the solver a compiled program is made for, and the step budget it takes as
        a traced argument (None: the budget is part of the program)."""
        return self, None


class Dogleg(eqx.Module):
    """Dogleg trust region (robust where Newton diverges, more steps)."""

    rtol: float = eqx.field(static=True, default=1e-10)
    atol: float = eqx.field(static=True, default=1e-10)
    max_steps: int = eqx.field(static=True, default=128)
    retry_rows: ClassVar[tuple[int, int | None]] = (RETRY_ROWS, RETRY_ROWS)
    """Calls of `RETRY_ROWS` rows: a vmapped Dogleg runs every row for the slowest one's many steps."""

    def for_rows(self, n: int) -> Dogleg:
        """This solver for a compiled call of `n` rows: itself (optimistix's dense step)."""
        return self

    def program(self):
        """`(solver, budget)`: the solver a compiled program is made for, and the step budget it takes as
        a traced argument (None: the budget is part of the program)."""
        return self, None


class FixedNewton(eqx.Module):
    """At most `steps` Newton steps with the block-arrow step (`statics.fixed_newton`), stopping once the
    solve (under `vmap`, every row) has converged; converged where the last step taken met optimistix's test
    (scaled step below `rtol`/`atol`, residual below `atol`); the iterate is frozen from the step that
    converged on. `unroll=True` writes the steps out instead (the budget is then part of the program)."""

    steps: int = eqx.field(static=True, default=4)
    rtol: float = eqx.field(static=True, default=1e-10)
    atol: float = eqx.field(static=True, default=1e-10)
    unroll: bool = eqx.field(static=True, default=False)  # the steps written out (default: a while_loop)
    lapack: bool = eqx.field(static=True, default=False)
    """The step by LAPACK's partial pivoting instead of the fixed-order elimination (`COMPILE_ROWS`)."""
    retry_rows: ClassVar[tuple[int | None, int | None]] = (None, None)
    """A retry pass of the loop runs in the first pass's calls (floor None: `engine.SMALL`), so that its
    program, whatever its budget, is the first pass's (`program`)."""

    def program(self):
        """`(solver, budget)` (see `Newton.program`): the loop takes its step budget as a traced argument,
        so `FixedNewton(8)` and `FixedNewton(32)` share one compiled program;
        written-out steps are part of the program."""
        if self.unroll:
            return self, None
        return dataclasses.replace(self, steps=0), self.steps

    def for_rows(self, n: int) -> FixedNewton:
        """This solver for a compiled call of `n` rows (`COMPILE_ROWS`)."""
        return _for_rows(self, n)


class Retry(eqx.Module):
    """For the batch engine: `fast` on every row, then `robust` on the rows that failed (`None`: no retry;
    a `Retry`: a further chain of stages on those rows)."""

    fast: Newton | Dogleg | FixedNewton = eqx.field(static=True, default=Newton(max_steps=6))
    robust: Newton | Dogleg | FixedNewton | Retry | None = eqx.field(static=True, default=Dogleg())

    def program(self):
        return self, None

    def for_rows(self, n: int) -> Retry:
        """Every stage for a compiled call of `n` rows (`COMPILE_ROWS`)."""
        return Retry(self.fast.for_rows(n), None if self.robust is None else self.robust.for_rows(n))

    @property
    def stages(self) -> tuple:
        """The solvers of the chain, in the order they run."""
        rest = () if self.robust is None else (
            self.robust.stages if isinstance(self.robust, Retry) else (self.robust,))
        return (self.fast, *rest)


def NewtonThenDogleg(newton: Newton | None = None, dogleg: Dogleg | None = None) -> Retry:  # noqa: N802
    """Newton, then Dogleg from the same start where Newton did not converge: `Retry(newton, dogleg)` (in
    one jitted call, `statics.solve_unknowns` runs the second stage under `lax.cond`; the batch engine
    runs it on the failed rows only, `statics.direct_geometry` on concrete inputs stage by stage). Kept
    as a name for the README's `solver=cj.NewtonThenDogleg()`.

    Parameters:

    - `newton`: the first stage (default `Newton()`: rtol = atol = 1e-10, 32 steps).
    - `dogleg`: the second stage (default `Dogleg()`: rtol = atol = 1e-10, 128 steps).

    Returns:

    - `Retry`: `Retry(fast=newton, robust=dogleg)`, a solver for `direct_geometry(..., solver=)` and the
      batch engine."""
    return Retry(Newton() if newton is None else newton, Dogleg() if dogleg is None else dogleg)


FIXED = FixedNewton(steps=3)
"""The first pass of `THROUGHPUT`: 3 Newton steps on every pose, no pose waiting for the others. From the
elastic start (`statics.elastic_start`) Newton converges quadratically within 3-4 steps, the 4th only
confirming the 3rd: the equations then hold to round-off (`statics.equilibrium` counts a residual below
1e-12 as converged), so 3 steps serve 99.4 % of 1e4 accessible am15 poses (positions within 3e-14 m of 4
steps'), and the engine solves the rest again. A `while_loop` with a traced budget: on 2 cores (load 5)
it compiled in 10.7 s against 20.0 s for the same steps written out, and ran 4096 poses in 75 against
86 ms (issue 18; docs/performance.md)."""

MORE = FixedNewton(steps=8)
"""The second stage of `THROUGHPUT`: 8 Newton steps from the same start on the few poses `FIXED` left
unconverged. The same compiled program as `FIXED` (the budget is an argument), in calls of the first
pass's size: no compile of its own. On 1e4 am15 poses `FIXED` leaves 59, of which Newton converges 58 in
6-8 steps and one not in 32 (Dogleg's)."""

THROUGHPUT = Retry(FIXED, Retry(MORE, Dogleg()))
"""Large batches: `FIXED` on every pose; `MORE` from the same start on the poses it left unconverged
(compaction: a smaller batch); Dogleg (128 steps) on what still failed. Same equilibria as the former
`Retry(Newton(max_steps=6), Dogleg())` to round-off (not bit for bit: other steps)."""

MAPS = THROUGHPUT
"""The maps' default (every batch driver's): `THROUGHPUT`. Measured on 1e4 am15 poses (2 cores, issue 12):
~3.5x the equilibria per second of the former `Retry(Newton(max_steps=6), Dogleg())` at the same
positions (8e-14 m)."""

ONE = Retry(FixedNewton(steps=32), Dogleg())
"""`statics.direct_geometry`'s default for one pose: Newton (the loop, which stops when it has converged)
with the full budget, then Dogleg from the same start where it failed. On concrete inputs each stage is
its own jitted solve and Dogleg is compiled only where it is needed; traced (under `jit`, `vmap`, `grad`)
both stages sit under `lax.cond`. The batch's retry for a single call, without the batch's compaction
stages, which only pay where many poses wait for a few."""

ROBUST = Retry(Newton(), Dogleg())
"""Single poses and small batches: Newton with the full budget, then Dogleg on what failed."""
