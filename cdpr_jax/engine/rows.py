"""The call policy: every batched solve of the package goes through here (rows and devices).

Given a per-row solve (a jitted, vmapped function of shared arguments and a batch of rows), the engine

1. cuts the rows into calls and pads each to a shape bucket (`bucket_size`: the ladder `SMALL, 2 SMALL,
   4 SMALL, ...` up to the call size, whatever the call size; few distinct shapes, so few compiles),
   repeating a real row so that padding never feeds the solver garbage;
2. shards each padded batch over every device (`batch_sharding`: a 1-D mesh over `jax.devices()`, all
   processes under `jax.distributed`) and gathers the result to host numpy (`device_map`);
3. runs the fast solver of a `cdpr_jax.core.solvers.Retry` on every row, then the robust one on the rows that
   failed (`result.failures > 0`), in calls sized by the solver's own `retry_rows` attribute, and keeps a
   retried row under the package's one acceptance rule `cdpr_jax.core.status.retry_wins` (`solve_rows`).

Rows are any pytree of arrays with a leading batch axis (a pose is 3 numbers today, a position and an
orientation for a 6-DOF platform tomorrow: the engine never looks inside). No I/O here: long sweeps on
disk are `engine.io`, memory and time estimates `engine.resources`.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import jax
import numpy as np

from ..core import solvers
from ..core.solvers import Retry
from ..core.status import retry_wins

log = logging.getLogger("cdpr_jax.engine")

SMALL = 256
"""The smallest call of a first pass: a batch of at most this many rows (a single pose included) is padded
to it, so that one compiled program serves a single pose, a small batch and a map chunk of that size."""

RETRY_ROWS = solvers.RETRY_ROWS
"""`Dogleg.retry_rows`: rows per call of a slow robust solver in a retry pass (a vmapped robust solve runs
every row for the slowest one's steps, so small calls of one size: one compile)."""

RETRY_SMALL = solvers.RETRY_SMALL
"""`Newton.retry_rows`, `FixedNewton.retry_rows`: the smallest call of a Newton-type retry pass (a chunk of
1e3 am15 poses leaves ~6 rows to its second stage, and 12 steps on 256 padded rows took ~14 ms, more than
the first pass over the 1e3, 2 cores); a larger pass takes the first pass's ladder (`bucket_size`)."""


# ----------------------------------------------------------------------------------------------------------
# rows: padding, gathering, scattering


def n_rows(rows) -> int:
    return int(np.shape(jax.tree_util.tree_leaves(rows)[0])[0])


def take_rows(rows, idx):
    """The rows `idx` of every leaf (host numpy)."""
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[idx], rows)


def put_rows(rows, idx, values):
    """A copy of `rows` with rows `idx` replaced by `values` (host numpy)."""

    def put(a, b):
        a = np.array(a)
        a[idx] = np.asarray(b)
        return a

    return jax.tree_util.tree_map(put, rows, values)


def pad_rows(rows, size: int, repeat: int = 0):
    """`rows` padded to `size` rows by repeating row `repeat` (default the first; -1 the last): a valid row,
    so the solver sees no garbage. Host numpy, or traced arrays under `jit` (`dynamics.simulate_batch`)."""
    n = n_rows(rows)
    if size < n:
        raise ValueError(f"pad_rows: size {size} < {n} rows")
    take = np.concatenate([np.arange(n), np.full(size - n, repeat % n, dtype=int)])
    return jax.tree_util.tree_map(
        lambda x: x[take] if isinstance(x, jax.core.Tracer) else np.asarray(x)[take], rows)


def concat_rows(parts):
    return jax.tree_util.tree_map(lambda *xs: np.concatenate([np.asarray(x) for x in xs]), *parts)


def bucket_size(n: int, cap: int, n_dev: int = 1, floor: int = SMALL) -> int:
    """The padded size of a call of `n` rows in calls of at most `cap` rows (a multiple of `n_dev`): the
    ladder `floor, SMALL, 2 SMALL, 4 SMALL, ...`, its first rung that holds `n`, never above `cap`. The
    ladder depends neither on `cap` nor on the pose count beyond `n` (a 4-pose map in chunks of 1e12 pads
    to `SMALL`), so every caller meets the same few shapes."""
    if n > cap:
        raise ValueError(f"bucket_size: {n} rows > call size {cap}")
    size = min(floor, cap)
    if size < n:
        size = SMALL
        while size < n:
            size *= 2
    size = min(size, cap)
    return -(-size // n_dev) * n_dev


# ----------------------------------------------------------------------------------------------------------
# devices


def batch_mesh(n_dev: int | None = None) -> jax.sharding.Mesh:
    """The package's one device mesh: 1-D (`"batch"`), over the first `n_dev` of `jax.devices()` (default
    every one, all processes)."""
    devices = jax.devices()
    n_dev = len(devices) if n_dev is None else n_dev
    if not 1 <= n_dev <= len(devices):
        raise ValueError(f"devices must be in 1..{len(devices)}, got {n_dev}")
    return jax.sharding.Mesh(np.array(devices[:n_dev]), ("batch",))


def batch_sharding():
    """`NamedSharding` of rows over `batch_mesh()`, or None with a single device."""
    if len(jax.devices()) == 1:
        return None
    return jax.sharding.NamedSharding(batch_mesh(), jax.sharding.PartitionSpec("batch"))


def device_count(sharding) -> int:
    return 1 if sharding is None else int(sharding.mesh.devices.size)


def device_map(fn: Callable, shared, rows, *, sharding=None):
    """`fn(shared, rows)` with the rows (leading axis a multiple of the device count) laid over the mesh;
    the result gathered to host numpy."""
    if sharding is None:
        # `device_put`, not `jnp.asarray`: JAX compiles a small program per shape for the latter
        out = fn(shared, jax.tree_util.tree_map(jax.device_put, rows))
    else:
        def put(a):
            a = np.asarray(a)
            return jax.make_array_from_callback(a.shape, sharding, lambda idx: a[idx])

        rows = jax.tree_util.tree_map(put, rows)
        out = fn(shared, rows)
        if jax.process_count() > 1:
            from jax.experimental import multihost_utils

            out = multihost_utils.process_allgather(out, tiled=True)
    return jax.tree_util.tree_map(np.asarray, out)


# ----------------------------------------------------------------------------------------------------------
# solving rows


def map_rows(fn: Callable, shared, rows, *, cap: int = 4096, sharding: Any = "auto", floor: int = SMALL):
    """`fn(shared, rows)` over any number of rows: chunks of at most `cap` rows, each padded to a bucket
    (`bucket_size`, from `floor`), sharded, gathered; returns host numpy with the input's row count. `fn`
    is jitted and vmapped over the rows (one compile per bucket size and shared-argument structure)."""
    sharding = batch_sharding() if sharding == "auto" else sharding
    n_dev = device_count(sharding)
    n = n_rows(rows)
    if n == 0:
        raise ValueError("map_rows: no rows (the batch is empty)")
    cap = -(-max(cap, 1) // n_dev) * n_dev
    parts = []
    for s in range(0, n, cap):
        part = take_rows(rows, slice(s, min(s + cap, n)))
        k = n_rows(part)
        out = device_map(fn, shared, pad_rows(part, bucket_size(k, cap, n_dev, floor)), sharding=sharding)
        parts.append(take_rows(out, slice(0, k)))
    return concat_rows(parts)


def retry_call(solver, cap: int) -> tuple[int, int]:
    """`(call size, floor)` of a retry pass with `solver`, from its `retry_rows` attribute `(floor,
    ceiling)`: calls of at most `ceiling` rows (None: the pass's `cap`), bucketed from `floor` (None: the
    first pass's, `SMALL`)."""
    floor, ceiling = solver.retry_rows
    return (cap if ceiling is None else min(cap, ceiling)), (SMALL if floor is None else floor)


def solve_rows(make_fn: Callable[[Any], Callable], shared, rows, **options):
    """The fast solver on every row, then the robust one on the rows that failed, under one rule:
    `solve_rows_counted(make_fn, shared, rows, **options)`'s result (host numpy), without the count."""
    return solve_rows_counted(make_fn, shared, rows, **options)[0]


def solve_rows_counted(
    make_fn: Callable[[Any], Callable],
    shared,
    rows,
    *,
    strategy: Retry,
    cap: int = 4096,
    sharding: Any = "auto",
    failures: Callable[[Any], np.ndarray] = lambda out: out.failures,
    status: Callable[[Any], np.ndarray] = lambda out: out.status,
    floor: int = SMALL,
) -> tuple[Any, int]:
    """`(result, retried)`: the fast solver on every row, then the robust one on the rows that failed,
    under one rule, and the number of rows the fast solver left failed, which the robust stages solved
    again (0 without `strategy.robust`).

    `make_fn(solver)` returns the jitted, vmapped `fn(shared, rows) -> result` for one
    `cdpr_jax.core.solvers` object (cache it: the engine calls it once per solver). `failures(result)` counts
    the failed solves of each row (> 0: rerun), `status(result)` is its `Status`; a retried row replaces
    the first result where `status.retry_wins`. A `strategy.robust` that is itself a `Retry` is a chain:
    its stages run in turn, each on the rows the previous ones left failed (compaction: the converged rows
    leave the batch), in calls sized by each solver's `retry_rows` (`retry_call`). The result is host
    numpy; the rows still failed after every stage are those whose `failures` are > 0."""
    sharding = batch_sharding() if sharding == "auto" else sharding
    out = map_rows(make_fn(strategy.fast), shared, rows, cap=cap, sharding=sharding, floor=floor)
    robust = strategy.robust
    if robust is None:
        return out, 0
    first = np.asarray(failures(out))
    again = np.flatnonzero(first > 0)
    if len(again) == 0:
        return out, 0
    nxt = robust.fast if isinstance(robust, Retry) else robust
    log.debug("%d of %d rows did not converge: solving them again with %s (first time: compiling)",
             len(again), len(first), type(nxt).__name__)
    sub = take_rows(rows, again)
    call, floor = retry_call(nxt, cap)
    if isinstance(robust, Retry):
        retry = solve_rows(make_fn, shared, sub, strategy=robust, cap=call, sharding=sharding,
                           failures=failures, status=status, floor=floor)
    else:
        retry = map_rows(make_fn(robust), shared, sub, cap=call, sharding=sharding, floor=floor)
    wins = np.asarray(retry_wins(first[again], np.asarray(failures(retry)), np.asarray(status(retry))))
    return put_rows(out, again[wins], take_rows(retry, wins)), len(again)
