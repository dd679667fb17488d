"""The batch engine: every batched solve of the package goes through here.

Given a per-row solve (a jitted, vmapped function of shared arguments and a batch of rows), the engine

1. cuts the rows into chunks and pads each to a shape bucket (`bucket_size`: few distinct shapes, so few
   compiles), repeating a real row so that padding never feeds the solver garbage;
2. shards each padded batch over every device (`batch_sharding`: a 1-D mesh over `jax.devices()`, all
   processes under `jax.distributed`) and gathers the result to host numpy (`device_map`);
3. runs the fast solver of a `cdpr_jax.solvers.Retry` on every row, then the robust one on the rows that
   failed (`result.failures > 0`), and keeps a retried row under the package's one acceptance rule
   `cdpr_jax.status.retry_wins` (`solve_rows`);
4. runs a long sweep chunk by chunk with a progress bar, writing each chunk to disk as soon as it is done,
   so that a rerun resumes (`run_chunked`).

Rows are any pytree of arrays with a leading batch axis (a pose is 3 numbers today, a position and an
orientation for a 6-DOF platform tomorrow: the engine never looks inside). The numerical core never does
I/O; only `run_chunked` touches the disk, and only where the caller gives it a directory.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .solvers import Retry
from .status import retry_wins

log = logging.getLogger(__name__)

SMALL = 256
"""Batches of at most this many rows are padded to one bucket (compiling a second shape costs more than
the padding); larger ones to the smallest of `cap, cap/2, cap/4, cap/8` that holds them."""

RETRY_ROWS = 16
"""Rows per call of the robust solver in a retry pass: the failed rows are few, and a vmapped robust solve
runs every row for the slowest one's steps, so small calls of one size (one compile)."""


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


def pad_rows(rows, size: int):
    """`rows` padded to `size` rows by repeating the first (a valid row: the solver sees no garbage)."""
    n = n_rows(rows)
    if size < n:
        raise ValueError(f"pad_rows: size {size} < {n} rows")
    take = np.concatenate([np.arange(n), np.zeros(size - n, dtype=int)])
    return take_rows(rows, take)


def concat_rows(parts):
    return jax.tree_util.tree_map(lambda *xs: np.concatenate([np.asarray(x) for x in xs]), *parts)


def bucket_size(n: int, cap: int, n_dev: int = 1) -> int:
    """The padded size for `n` rows in calls of at most `cap` rows (a multiple of `n_dev`): `cap` when
    `cap <= SMALL`, else the smallest of `cap, cap/2, cap/4, cap/8` holding `n`."""
    size = max(cap, 1)
    if size > SMALL:
        while size // 2 >= n and size // 2 >= max(cap // 8, 1):
            size //= 2
    return -(-size // n_dev) * n_dev


# ----------------------------------------------------------------------------------------------------------
# devices


def batch_sharding():
    """`NamedSharding` of a 1-D mesh over every device (all processes), or None with a single device."""
    devices = jax.devices()
    if len(devices) == 1:
        return None
    mesh = jax.sharding.Mesh(np.array(devices), ("batch",))
    return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))


def device_count(sharding) -> int:
    return 1 if sharding is None else int(sharding.mesh.devices.size)


def device_map(fn: Callable, shared, rows, *, sharding=None):
    """`fn(shared, rows)` with the rows (leading axis a multiple of the device count) laid over the mesh;
    the result gathered to host numpy."""
    if sharding is None:
        out = fn(shared, jax.tree_util.tree_map(jnp.asarray, rows))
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


def map_rows(fn: Callable, shared, rows, *, cap: int = 4096, sharding: Any = "auto"):
    """`fn(shared, rows)` over any number of rows: chunks of at most `cap` rows, each padded to a bucket,
    sharded, gathered; returns host numpy with the input's row count. `fn` is jitted and vmapped over the
    rows (one compile per bucket size and shared-argument structure)."""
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
        out = device_map(fn, shared, pad_rows(part, bucket_size(k, cap, n_dev)), sharding=sharding)
        parts.append(take_rows(out, slice(0, k)))
    return concat_rows(parts)


def solve_rows(
    make_fn: Callable[[Any], Callable],
    shared,
    rows,
    *,
    strategy: Retry,
    cap: int = 4096,
    sharding: Any = "auto",
    failures: Callable[[Any], np.ndarray] = lambda out: out.failures,
    status: Callable[[Any], np.ndarray] = lambda out: out.status,
):
    """The fast solver on every row, then the robust one on the rows that failed, under one rule.

    `make_fn(solver)` returns the jitted, vmapped `fn(shared, rows) -> result` for one
    `cdpr_jax.solvers` object (cache it: the engine calls it once per solver). `failures(result)` counts
    the failed solves of each row (> 0: rerun), `status(result)` is its `Status`; a retried row replaces
    the first result where `status.retry_wins`. Returns host numpy.
    """
    sharding = batch_sharding() if sharding == "auto" else sharding
    out = map_rows(make_fn(strategy.fast), shared, rows, cap=cap, sharding=sharding)
    if strategy.robust is None:
        return out
    first = np.asarray(failures(out))
    again = np.flatnonzero(first > 0)
    if len(again) == 0:
        return out
    log.info("%d of %d rows did not converge: solving them again with %s (first time: compiling)",
             len(again), len(first), type(strategy.robust).__name__)
    retry = map_rows(make_fn(strategy.robust), shared, take_rows(rows, again), cap=min(cap, RETRY_ROWS),
                     sharding=sharding)
    wins = np.asarray(retry_wins(first[again], np.asarray(failures(retry)), np.asarray(status(retry))))
    return put_rows(out, again[wins], take_rows(retry, wins))


# ----------------------------------------------------------------------------------------------------------
# long sweeps: chunks on disk, resume, progress


def digest(obj) -> str:
    """A short hash of a pytree's leaves (dtypes, shapes, values) and structure."""
    h = hashlib.sha256()
    for leaf in jax.tree_util.tree_leaves(obj):
        a = np.asarray(leaf)
        h.update(str((a.dtype, a.shape)).encode())
        h.update(np.ascontiguousarray(a).tobytes())
    h.update(str(jax.tree_util.tree_structure(obj)).encode())
    return h.hexdigest()[:16]


def run_chunked(
    compute: Callable[[np.ndarray], dict[str, np.ndarray]],
    points: np.ndarray,
    *,
    out_dir: Path | str | None = None,
    key: dict | None = None,
    chunk: int = 4096,
    progress: bool = True,
    desc: str = "poses",
) -> dict[str, np.ndarray]:
    """Run `compute` (host `(n, d)` points -> dict of arrays with leading axis `n`) over `points` in chunks.

    With `out_dir`, chunk `k` is written to `out_dir/chunks/chunk_<k>.npz` as soon as it is computed
    (atomically), and a chunk already there is loaded instead of recomputed: a rerun with the same
    arguments resumes. `key` (any JSON-able description of the arguments, plus a digest of `points`)
    goes to `out_dir/manifest.json`; a directory holding a map made with other arguments is refused.
    """
    from tqdm import tqdm  # the text bar: tqdm.auto would need ipywidgets in notebooks (else it warns)

    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or len(points) == 0:
        raise ValueError(f"points: expected a non-empty (N, d) array, got shape {points.shape}")
    if chunk < 1:
        raise ValueError(f"chunk: must be >= 1, got {chunk}")
    n = len(points)
    chunk_dir = None
    if out_dir is not None:
        out_dir = Path(out_dir)
        chunk_dir = out_dir / "chunks"
        chunk_dir.mkdir(parents=True, exist_ok=True)
        # as JSON writes it (tuples become lists), so that a resume compares like with like
        manifest = {"key": key or {}, "points": digest(points), "n": n, "chunk": chunk}
        manifest = json.loads(json.dumps(manifest))
        mpath = out_dir / "manifest.json"
        if mpath.exists():
            old = json.loads(mpath.read_text())
            if old != manifest:
                raise ValueError(
                    f"{out_dir}: holds a map made with other arguments ({mpath}); use another --out "
                    "or delete that directory"
                )
        elif jax.process_index() == 0:
            mpath.write_text(json.dumps(manifest, indent=1))
    parts: list[dict[str, np.ndarray]] = []
    bar = tqdm(total=n, desc=desc, unit="pose", disable=not progress, smoothing=0.1)
    for k, s in enumerate(range(0, n, chunk)):
        pts = points[s : s + chunk]
        path = chunk_dir / f"chunk_{k:05d}.npz" if chunk_dir is not None else None
        if path is not None and path.exists():
            with np.load(path) as z:
                part = {name: z[name] for name in z.files}
        else:
            part = compute(pts)
            if path is not None and jax.process_index() == 0:
                tmp = path.with_suffix(".tmp.npz")
                np.savez(tmp, **part)
                os.replace(tmp, path)
        parts.append(part)
        bar.update(len(pts))
    bar.close()
    return {name: np.concatenate([p[name] for p in parts]) for name in parts[0]}
