"""The single-pose models over batches of rows, through the batch engine (`cdpr_jax.engine`).

- `inverse_batch`: the inverse geometric model (acc. Sec. 2.1) at many poses (padded, sharded);
- `compensate_batch`: the compensated lengths (`compensation.compensate`) at many poses;
- `direct_batch`: the direct geometrico-catenary model (acc. Sec. 2.2) on many (lengths, moduli, warm
  start) rows, fast solver first and the robust one on the rows that failed (`cdpr_jax.core.solvers.MAPS`);
- `evaluate_batch`: the worst-case objective and its gradient (`cdpr_jax.uncertainty.box.evaluate`) on many
  (pose, parameters, weights) rows: the one compiled solve that every stage of the worst-case search,
  the vertex certificate and the Omega samples share.

Calls are of `cap` rows (default `engine.SMALL`, one bucket: a single pose and a map chunk of that size
share one compile). Each compiled function is made once per solver (and, by `jax.jit`, per robot
structure and bucket size) and takes the robot as an argument, so one compile serves every robot with the
same structure; through `cdpr_jax.engine.exported.Exported`, a later process calls it without tracing it
again.
Every program is the catalogue's (`engine.programs`), called with `robot.for_programs()` (the one
normalisation: no name, the rigid dead length as the elastic one with the leaf `dead_rigid = 1`): a
user's robot of a preset's structure reuses the preset's programs, and both dead-length readings share
theirs.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import numpy as np

from .core.solvers import MAPS, Dogleg, Newton, Retry
from .engine import SMALL, map_rows, n_rows, solve_rows, solve_rows_counted
from .engine.programs import program
from .model.robot import Robot, check_positive
from .statics.compensation import Compensation, compensate
from .statics.equilibrium import (
    DirectGeometry,
    InverseGeometry,
    WarmStart,
    check_lengths,
    direct_geometry,
    inverse_geometry,
    rigid_start,
)
from .statics.workspace_terms import NO_INTERFERENCE, PoseTerms, TermSettings, sagging_terms, straight_terms
from .uncertainty import box as unc
from .uncertainty.robust import DEFAULT as ROBUST_SETTINGS
from .uncertainty.robust import RobustCompensation, RobustSettings, check_box, robust_compensate


def _rowwise(one):
    """`one(shared, row)` vmapped over a batch of rows (every call, a single pose included, runs the batch
    program: no unbatched twin to compile)."""
    return jax.vmap(one, in_axes=(None, 0))


def _points(points, size: int = 3) -> np.ndarray:
    """`points` as a float `(n, size)` array, one platform pose a row (else `ValueError`): positions
    (size 3), or the poses `(x, y, z, roll, pitch, yaw)` of a rigid-body platform (size 6)."""
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != size:
        what = "platform position" if size == 3 else "platform pose (x, y, z, roll, pitch, yaw)"
        raise ValueError(f"points: expected shape (n, {size}), one {what} a row, got {points.shape}")
    return points


def _inverse_fn():
    return program("inverse", lambda: jax.jit(_rowwise(inverse_geometry)))


def _compensate_fn():
    return program("compensate", lambda: jax.jit(_rowwise(compensate)))


def compensate_batch(robot: Robot, points: np.ndarray, *, cap: int = SMALL, sharding="auto") -> Compensation:
    """`compensation.compensate` at every row of `points`.

    Parameters:

    - `robot`: the `Robot`.
    - `points`: the desired positions (n, 3), m, one a row, or a rigid-body platform's poses
      `(x, y, z, roll, pitch, yaw)` (n, 6) (else `ValueError`).
    - `cap`: rows per compiled call (default `engine.SMALL`, 256; each call padded to a bucket).
    - `sharding`: `"auto"` (default: split the rows over every device, none with one device), None, or a
      `NamedSharding`.

    Returns:

    - `Compensation`: host numpy arrays with leading axis `n` (`lengths` (n, m), m, NaN on the rows
      whose `status` is `NOT_CONVERGED`; see `compensate`)."""
    points = _points(points, robot.pose_size)
    return map_rows(_compensate_fn(), robot.for_programs(rigid_body=True), points, cap=cap, sharding=sharding)


def _rigid_start_fn():
    return program("rigid_start", lambda: jax.jit(_rowwise(rigid_start)))


def rigid_start_batch(robot: Robot, inv: InverseGeometry, *, cap: int = SMALL, sharding="auto") -> WarmStart:
    """`statics.rigid_start` of every row of `inv` for `robot`'s moduli (host arrays)."""
    return map_rows(_rigid_start_fn(), robot.for_programs(rigid_body=True), inv, cap=cap, sharding=sharding)


def _direct_program(solver):
    def one(args, row):  # an `InverseGeometry` guess: `direct_geometry` starts from its elastic prediction
        robot, budget = args
        return direct_geometry(robot, row["lengths"], row["E"], row["guess"], solver=solver, budget=budget)

    return program("direct", lambda: jax.jit(_rowwise(one)), static=solver)


def _direct_fn(solver):
    """`fn(robot, rows)` of `solver`: the program of `solver.program()`, its step budget an argument, made
    for the rows of the call (`solver.for_rows`: LAPACK's elimination in small calls)."""
    template, budget = solver.program()
    budget = None if budget is None else np.int32(budget)
    return lambda robot, rows: _direct_program(template.for_rows(n_rows(rows)))((robot, budget), rows)


def _evaluate_fn(solver, grad: bool = True, quantity: str = "position"):
    """`fn((robot, box), rows)`: the evaluate program of `solver`. It keeps the fixed-order elimination
    whatever the call size (no `for_rows`): a search calls it ~30 times per pose (its stages, the Adam
    steps), so its run time outweighs its compile. Measured on 2 cores: with LAPACK in its 256-row calls
    `cdpr-jax run` took 32.1 s from an empty cache and 10.1-10.4 s warm, with the fixed order 33.7 s and
    9.4-9.7 s; `worst-case` from an empty cache 6.2 against 8.3 s."""

    def one(args, row):
        robot, box = args
        return unc.evaluate(robot, box, row["lengths"], row["warm"], row["p_ref"], row["u"], row["w"],
                            solver=solver, grad=grad, quantity=quantity)

    static = (solver, grad) if quantity == "position" else (solver, grad, quantity)
    return program("evaluate", lambda: jax.jit(_rowwise(one)), static=static)


def inverse_batch(robot: Robot, points: np.ndarray, *, cap: int = SMALL, sharding="auto") -> InverseGeometry:
    """`inverse_geometry` at every row of `points`.

    Parameters:

    - `robot`: the `Robot`.
    - `points`: the platform positions (n, 3), m, one a row; for a rigid-body platform its poses (n, 6),
      `(x, y, z, roll, pitch, yaw)` in m and degrees (else `ValueError`).
    - `cap`: rows per compiled call (default `engine.SMALL`, 256; each call padded to a bucket).
    - `sharding`: `"auto"` (default: split the rows over every device, none with one device), None, or a
      `NamedSharding`.

    Returns:

    - `InverseGeometry`: host numpy arrays with leading axis `n` (`lengths` (n, m), m; `status` and
      `accessible` (n,) per row; see `inverse_geometry`)."""
    points = _points(points, robot.pose_size)
    return map_rows(_inverse_fn(), robot.for_programs(rigid_body=True), points, cap=cap, sharding=sharding)


def direct_batch(
    robot: Robot,
    lengths: np.ndarray,
    E: np.ndarray | None,
    guess,
    *,
    strategy: Retry = MAPS,
    cap: int = SMALL,
    sharding="auto",
) -> DirectGeometry:
    """`direct_geometry` over rows, by a chain of solvers: the first on every row, the next on the rows
    it left unconverged.

    Parameters:

    - `robot`: the `Robot`.
    - `lengths`: the unstrained total lengths (n, m), m (checked as `check_lengths`).
    - `E`: the moduli (Pa), broadcastable to (n, m) and positive (else `ValueError`), or None for
      `robot.E`.
    - `guess`: the warm starts, an `InverseGeometry`, `DirectGeometry` or `WarmStart` with leading axis
      `n` (an `InverseGeometry` starts from its elastic prediction).
    - `strategy`: a `Retry` chain (default `solvers.MAPS`: 3 Newton steps on every row, 8 more on the
      rows left unconverged, then Dogleg on what still failed).
    - `cap`: rows per compiled call (default `engine.SMALL`, 256; each call padded to a bucket).
    - `sharding`: `"auto"` (default: split the rows over every device, none with one device), None, or a
      `NamedSharding`.

    Returns:

    - `DirectGeometry`: host numpy arrays with leading axis `n`; each row's `status` as
      `direct_geometry`'s (`NOT_CONVERGED` where the last stage failed too, its float fields NaN).
      `direct_batch_counted` also says how many rows were solved again."""
    return direct_batch_counted(robot, lengths, E, guess, strategy=strategy, cap=cap, sharding=sharding)[0]


def direct_batch_counted(
    robot: Robot,
    lengths: np.ndarray,
    E: np.ndarray | None,
    guess,
    *,
    strategy: Retry = MAPS,
    cap: int = SMALL,
    sharding="auto",
) -> tuple[DirectGeometry, int]:
    """`(direct_batch(...), retried)`: also the number of rows the first solver of `strategy` left
    unconverged, which the later stages solved again (`engine.solve_rows_counted`); the arguments are
    `direct_batch`'s."""
    lengths = check_lengths(robot, lengths, batch=True)
    n, m = lengths.shape
    if E is not None:
        check_positive("E", E)
    try:
        E = np.broadcast_to(np.asarray(robot.E if E is None else E, dtype=float), (n, m))
    except ValueError:
        raise ValueError(f"E: expected a shape that broadcasts to (rows, cables) = {(n, m)}, got "
                         f"{np.shape(E)}") from None
    rows = {"lengths": lengths, "E": E, "guess": guess}
    return solve_rows_counted(_direct_fn, robot.for_programs(rigid_body=True), rows, strategy=strategy,
                              cap=cap, sharding=sharding)


def _terms_fn(settings: TermSettings, sag: bool):
    def one(args, row):
        robot, wrenches, scale, rho = args
        if sag:
            return sagging_terms(robot, row["d"], row["lengths"], wrenches, scale, rho, settings)
        return straight_terms(robot, row, wrenches, scale, settings)

    return program("workspace_terms", lambda: jax.jit(_rowwise(one)), static=(settings, sag))


def workspace_terms_batch(
    robot: Robot,
    geometry: InverseGeometry | DirectGeometry,
    wrenches: np.ndarray,
    scale: np.ndarray,
    *,
    lengths: np.ndarray | None = None,
    rho: float = 1.0,
    settings: TermSettings = NO_INTERFERENCE,
    cap: int = SMALL,
    sharding="auto",
) -> PoseTerms:
    """`workspace_terms.straight_terms` (an `InverseGeometry`) or `sagging_terms` (a `DirectGeometry` and
    its commanded `lengths` (n, m)) at every row of `geometry`: the wrench tests for the external
    `wrenches` (v, n), the wrench `scale` (n,), the metrics; host arrays with leading axis n."""
    sag = isinstance(geometry, DirectGeometry)
    if sag and lengths is None:
        raise ValueError("workspace_terms_batch: the sagging cables' terms need the commanded lengths")
    rows = {"d": geometry, "lengths": np.asarray(lengths, dtype=float)} if sag else geometry
    shared = (robot.for_programs(rigid_body=True), np.asarray(wrenches, dtype=float),
              np.asarray(scale, dtype=float), np.float64(rho))
    return map_rows(_terms_fn(settings, sag), shared, rows, cap=cap, sharding=sharding)


EVALUATE = Retry(Newton(), None)
"""The search's continuation solves: Newton from the box centre's equilibrium, no retry (a failed solve
is counted in `n_failed` and never taken as the maximum)."""


def evaluate_batch(
    robot: Robot,
    box: unc.Box,
    rows: dict,
    *,
    strategy: Retry = EVALUATE,
    cap: int = SMALL,
    sharding="auto",
    grad: bool = True,
    retry_grad: bool = False,
    quantity: str = "position",
) -> unc.Evaluation:
    """`uncertainty.evaluate` over rows `{"lengths" (n, m), "warm" (WarmStart, n), "p_ref" (n, 3),
    "u" (n, k), "w" (n, 4)}` (host arrays out). The fast pass computes gradients when `grad`; the robust
    pass does not (the rows it replaced have `grad = 0`) unless `retry_grad`: its callers (the box
    centre, Omega) use positions only, and the value-only program compiles in a third of the time. With
    `grad=False`, a pass of at most `SMALL` rows runs the gradient program and returns `grad = 0`: one
    program fewer to compile for a single pose (`cdpr-jax worst-case`: 2.5 s of its first run).

    Parameters:

    - `robot`: the nominal `Robot`.
    - `box`: the uncertainty `Box`.
    - `rows`: `{"lengths" (n, m), "warm" (WarmStart, n), "p_ref" (n, 3), "u" (n, k), "w" (n, 4)}`: the
      commanded lengths (m), the warm starts, the reference positions (m), the box coordinates in [0, 1]
      and the objective weights (`objective_weights`).
    - `strategy`: a `Retry` chain (default `Retry(Newton(), None)`: no retry; a failed row is counted,
      never taken as a maximum).
    - `cap`: rows per compiled call (default `engine.SMALL`, 256; each call padded to a bucket).
    - `sharding`: `"auto"` (default: split the rows over every device, none with one device), None, or a
      `NamedSharding`.
    - `grad`: compute the gradient in `u` in the fast pass (default True).
    - `retry_grad`: compute it in the retry passes too (default False).
    - `quantity`: `"position"` (default) or `"orientation"` (a rigid body: `p_ref` rows are rotation
      vectors; see `uncertainty.evaluate`).

    Returns:

    - `Evaluation`: host numpy arrays with leading axis `n`: `value` (m), `grad` (n, k; 0 where not
      computed), `p` (n, 3), m, `status` (the direct model's; `NOT_CONVERGED` where every stage failed)
      and `warm`."""

    # the call policy for the value-only program: it saves run time only where a pass is large; a pass
    # of at most `SMALL` rows (a single pose's search, Omega, a small map) runs the gradient program it
    # needs anyway and drops the gradient, so that no second program is compiled for it
    small = n_rows(rows) <= SMALL
    fast_grad = grad or small

    def make(solver):
        return _evaluate_fn(solver, fast_grad if solver == strategy.fast else retry_grad, quantity)

    out = solve_rows(make, (robot.for_programs(rigid_body=True), box), rows, strategy=strategy, cap=cap,
                     sharding=sharding)
    if fast_grad and not grad:
        out = dataclasses.replace(out, grad=np.zeros_like(np.asarray(out.grad)))
    return out


# ----------------------------------------------------------------------------------------------------------
# robust compensation (`cdpr_jax.uncertainty.robust`, issue 11 sec. 1): this block only


ROBUST_RETRY = Dogleg()
"""The direct solves of `robust_compensate_batch`'s retry pass (the rows where Newton failed)."""


def _robust_fn(settings: RobustSettings):
    def one(settings, args, row):
        robot, box = args
        return robust_compensate(robot, box, row["p"], row["lengths"], settings=settings)

    def rows(args, rows):  # the direct solves' elimination for the call's rows (`solvers.COMPILE_ROWS`)
        made = dataclasses.replace(settings, solver=settings.solver.for_rows(n_rows(rows)))
        return _rowwise(functools.partial(one, made))(args, rows)

    return program("robust", lambda: jax.jit(rows), static=settings)


def robust_compensate_batch(
    robot: Robot,
    box: unc.Box,
    points: np.ndarray,
    lengths: np.ndarray | None = None,
    *,
    settings: RobustSettings = ROBUST_SETTINGS,
    robust: Newton | Dogleg | None = ROBUST_RETRY,
    cap: int = SMALL,
    sharding="auto",
) -> RobustCompensation:
    """`robust.robust_compensate` at every row of `points`; the rows that fail with `settings.solver` run
    again with their direct solves by `robust`.

    Parameters:

    - `robot`: the nominal `Robot`.
    - `box`: the uncertainty `Box` (at most `SCREEN_MAX_PARAMS` parameters, else `ValueError`).
    - `points`: the desired positions (n, 3), m; a rigid-body platform's poses (n, 6) (the objective is
      then the combined position and orientation error, `robust.pose_vector`).
    - `lengths`: the starting lengths (n, m), m; default None, the nominal compensation
      (`compensate_batch`); another shape raises `ValueError`.
    - `settings`: the `RobustSettings` (default `RobustSettings()`).
    - `robust`: the direct solver of the retry pass (default `Dogleg()`; None: no retry).
    - `cap`: rows per compiled call (default `engine.SMALL`, 256; each call padded to a bucket).
    - `sharding`: `"auto"` (default: split the rows over every device, none with one device), None, or a
      `NamedSharding`.

    Returns:

    - `RobustCompensation`: host numpy arrays with leading axis `n` (see `robust_compensate`; `status`
      `NOT_CONVERGED` on the rows that failed with both solvers)."""
    points = _points(points, robot.pose_size)
    check_box(box)
    if lengths is None:
        lengths = compensate_batch(robot, points, cap=cap, sharding=sharding).lengths
    lengths = np.asarray(lengths, dtype=float)
    if lengths.shape != (len(points), robot.n_cables):
        raise ValueError(f"lengths: expected shape {(len(points), robot.n_cables)}, got {lengths.shape}")
    rows = {"p": points, "lengths": lengths}

    def make(solver):
        return _robust_fn(dataclasses.replace(settings, solver=solver))

    # a row costs 2^k + 1 direct solves with their Jacobians per outer step: a single pose (the CLI's)
    # runs as one row, not padded to `engine.SMALL` copies of itself (a rigid body: 1.5 s, not 6 min)
    return solve_rows(make, (robot.for_programs(rigid_body=True), box), rows,
                      strategy=Retry(settings.solver, robust), cap=cap, sharding=sharding, floor=1)
