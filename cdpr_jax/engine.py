"""The batch engine: every batched solve of the package goes through here.

Given a per-row solve (a jitted, vmapped function of shared arguments and a batch of rows), the engine

1. cuts the rows into chunks and pads each to a shape bucket (`bucket_size`: few distinct shapes, so few
   compiles), repeating a real row so that padding never feeds the solver garbage;
2. shards each padded batch over every device (`batch_sharding`: a 1-D mesh over `jax.devices()`, all
   processes under `jax.distributed`) and gathers the result to host numpy (`device_map`);
3. runs the fast solver of a `cdpr_jax.solvers.Retry` on every row, then the robust one on the rows that
   failed (`result.failures > 0`), and keeps a retried row under the package's one acceptance rule
   `cdpr_jax.status.retry_wins` (`solve_rows`);
4. runs a long sweep chunk by chunk with a progress bar, writing each chunk to disk as soon as it is done
   (atomically, its checksum in the manifest), so that a rerun resumes, checking every chunk it loads and
   computing again the ones that do not belong to the sweep; one run at a time writes a directory
   (`dir_lock`) (`run_chunked`).

Rows are any pytree of arrays with a leading batch axis (a pose is 3 numbers today, a position and an
orientation for a 6-DOF platform tomorrow: the engine never looks inside). The numerical core never does
I/O; only `run_chunked` touches the disk, and only where the caller gives it a directory.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import json
import logging
import os
import secrets
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

import jax
import jax.numpy as jnp
import numpy as np

from .solvers import Retry
from .status import retry_wins

try:
    import fcntl
except ImportError:  # not POSIX: `dir_lock` locks nothing
    fcntl = None

log = logging.getLogger(__name__)

SMALL = 256
"""Batches of at most this many rows are padded to one bucket (compiling a second shape costs more than
the padding); larger ones to the smallest of `cap, cap/2, cap/4, cap/8` that holds them."""

RETRY_ROWS = 16
"""Rows per call of the robust solver in a retry pass: the failed rows are few, and a vmapped robust solve
runs every row for the slowest one's steps, so small calls of one size (one compile)."""

RETRY_SMALL = 32
"""A Newton-type retry pass of at most this many rows runs in one call of this size, not of `SMALL`: a
chunk of 1e3 am15 poses leaves ~6 to its second stage, and 12 steps on 256 padded rows took ~14 ms, more
than the first pass over the 1e3 (2 cores)."""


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


def retry_cap(solver, cap: int, n: int) -> int:
    """Rows per call of a retry pass of `n` rows with `solver`: `RETRY_ROWS` for a slow robust solver
    (Dogleg: every row of a vmapped call runs the slowest one's steps); for Newton-type ones, whose retry
    passes are compactions of the batch (a few more steps on the rows left unconverged), the normal `cap`
    (bucketed), or one call of `RETRY_SMALL` or `SMALL` rows where that holds them all."""
    from .solvers import FixedNewton, Newton

    if not isinstance(solver, Newton | FixedNewton):
        return min(cap, RETRY_ROWS)
    for size in (RETRY_SMALL, SMALL):
        if n <= size:
            return min(cap, size)
    return cap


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
    the first result where `status.retry_wins`. A `strategy.robust` that is itself a `Retry` is a chain:
    its stages run in turn, each on the rows the previous ones left failed (compaction: the converged rows
    leave the batch), in calls of `retry_cap` rows. Returns host numpy.
    """
    sharding = batch_sharding() if sharding == "auto" else sharding
    out = map_rows(make_fn(strategy.fast), shared, rows, cap=cap, sharding=sharding)
    robust = strategy.robust
    if robust is None:
        return out
    first = np.asarray(failures(out))
    again = np.flatnonzero(first > 0)
    if len(again) == 0:
        return out
    nxt = robust.fast if isinstance(robust, Retry) else robust
    log.info("%d of %d rows did not converge: solving them again with %s (first time: compiling)",
             len(again), len(first), type(nxt).__name__)
    sub = take_rows(rows, again)
    call = retry_cap(nxt, cap, len(again))
    if isinstance(robust, Retry):
        retry = solve_rows(make_fn, shared, sub, strategy=robust, cap=call, sharding=sharding,
                           failures=failures, status=status)
    else:
        retry = map_rows(make_fn(robust), shared, sub, cap=call, sharding=sharding)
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


TMP_MARK = ".cdpr-tmp-"
"""Temporary files of `write_atomic` are named `.<name>.cdpr-tmp-<random>` (a run killed while writing
leaves one; the next run holding the directory's lock removes them)."""

LOCK_NAME = ".lock"

POINTS = "_points"
"""The field under which `run_chunked` stores a chunk's points when `points_field` is None."""

MANIFEST_FLUSH_S = 5.0
"""`run_chunked` rewrites `manifest.json` (the chunks' checksums) at most this often while it runs, and once
at the end, stopped or not: a killed run loses the checksums of a few seconds of chunks (recomputed)."""


def write_atomic(path: Path | str, data: bytes | Callable[[BinaryIO], None]) -> None:
    """Write `path` atomically: into a new temporary file in the same directory, flushed to disk, then
    `os.replace`d over `path`, so that a reader (or a rerun after a crash) sees the old file or the whole new
    one, never a part of it. `data`: the bytes, or a function writing them to a binary file."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}{TMP_MARK}{secrets.token_hex(4)}")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "wb") as f:
            if callable(data):
                data(f)
            else:
                f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def remove_stale_temps(directory: Path | str) -> None:
    """Remove the temporary files `write_atomic` left in `directory` (call it holding `dir_lock`)."""
    for p in Path(directory).glob(f".*{TMP_MARK}*"):
        with contextlib.suppress(OSError):
            p.unlink()


class DirectoryBusy(OSError):
    """Another process (or another thread of this one) holds the directory's lock (`dir_lock`)."""


_HELD: dict[str, int] = {}  # resolved directory -> the id of the thread holding its lock, in this process
_HELD_GUARD = threading.Lock()


@contextlib.contextmanager
def dir_lock(directory: Path | str):
    """Hold the write lock of `directory` (created if missing): `fcntl.flock` on `directory/.lock`,
    non-blocking; the holder's pid is written in that file. A second holder (another process, or another
    thread of this one) gets `DirectoryBusy` at once: "another cdpr-jax map is writing DIR (pid N)". The
    thread that holds the lock may take it again (nested). The lock goes with the process (killed or not);
    the `.lock` file stays. Where the file system has no `flock`, a warning, and no lock."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    key = str(directory.resolve())
    me = threading.get_ident()
    with _HELD_GUARD:
        holder = _HELD.get(key)
    if holder is not None and holder != me:
        raise DirectoryBusy(_busy(directory, os.getpid()))
    if holder == me:  # nested: the outer one releases it
        yield
        return
    fd = os.open(directory / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        if fcntl is None:
            raise OSError("no fcntl.flock on this platform")
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        pid = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
        os.close(fd)
        raise DirectoryBusy(_busy(directory, pid)) from None
    except OSError as e:  # no flock here (some network file systems)
        log.warning("%s: cannot lock (%s): nothing stops two runs from writing it at once", directory, e)
    os.ftruncate(fd, 0)
    os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    with _HELD_GUARD:
        _HELD[key] = me
    try:
        yield
    finally:
        with _HELD_GUARD:
            del _HELD[key]
        os.close(fd)  # releases the flock


def _busy(directory: Path, pid) -> str:
    return (f"another cdpr-jax map is writing {directory} (pid {pid}); wait for it to end, or write "
            "somewhere else")


def _check_part(part, pts: np.ndarray, points_field: str | None) -> str | None:
    """Why the chunk `part` (a dict of arrays) does not belong to the poses `pts`, or None."""
    if not isinstance(part, dict) or not part:
        return "it holds no fields"
    for name, a in part.items():
        if not isinstance(a, np.ndarray) or a.ndim == 0 or len(a) != len(pts):
            return f"its field {name!r} has shape {np.shape(a)}, not {len(pts)} rows (the chunk's poses)"
    field = points_field or POINTS
    if field not in part:
        return f"it has no field {field!r} (the chunk's poses)"
    if part[field].shape != pts.shape or not np.array_equal(part[field], pts):
        return f"it holds other poses (its {field!r} differs from the chunk's poses)"
    return None


def _schema(part: dict) -> dict:
    """The fields of a chunk (their dtypes and shapes after the row axis), as JSON writes it."""
    return {name: [a.dtype.str, list(a.shape[1:])] for name, a in part.items() if name != POINTS}


class _Chunks:
    """The chunk files of one `run_chunked` directory; their sha256 and their fields in `manifest.json`."""

    def __init__(self, out_dir: Path, params: dict, writer: bool):
        self.dir = out_dir / "chunks"
        self.manifest = out_dir / "manifest.json"
        self.params, self.writer, self.sums, self.fields = params, writer, {}, None
        self.last_flush = -np.inf
        if writer:
            self.dir.mkdir(parents=True, exist_ok=True)
            remove_stale_temps(self.dir)
            remove_stale_temps(out_dir)
        if self.manifest.exists():
            try:
                old = json.loads(self.manifest.read_text())
                if not isinstance(old, dict):
                    raise ValueError("not a JSON object")
            except (OSError, ValueError) as e:
                raise ValueError(f"{self.manifest}: unreadable ({e}); use another directory or delete that "
                                 "one") from None
            sums, self.fields = old.pop("chunks", {}), old.pop("fields", None)
            if old != params:
                raise ValueError(
                    f"{out_dir}: holds a map made with other arguments ({self.manifest}); use another --out "
                    "or delete that directory"
                )
            if isinstance(sums, dict):
                self.sums = {k: v for k, v in sums.items() if isinstance(v, str)}
        else:
            self.flush()

    def path(self, k: int) -> Path:
        return self.dir / f"chunk_{k:05d}.npz"

    def load(self, k: int, pts: np.ndarray, points_field: str | None):
        """`(part, None)`: chunk `k`, checked; `(None, why)` where it cannot be used (`why` None: no file)."""
        path = self.path(k)
        if not path.exists():
            return None, None
        sha = self.sums.get(path.name)
        if sha is None:
            return None, ("manifest.json records no checksum of it (a run stopped before recording it, or "
                          "another version wrote it)")
        try:
            data = path.read_bytes()
        except OSError as e:
            return None, f"unreadable ({e})"
        if hashlib.sha256(data).hexdigest() != sha:
            return None, "its bytes differ from the checksum recorded in manifest.json when it was written"
        try:  # whatever is wrong with the file, the chunk is recomputed: no exception of np.load escapes
            with np.load(io.BytesIO(data), allow_pickle=False) as z:
                part = {name: z[name] for name in z.files}
        except Exception as e:  # noqa: BLE001
            return None, f"not a readable .npz file ({type(e).__name__}: {e})"
        why = _check_part(part, pts, points_field)
        if why is None and _schema(part) != self.fields:
            why = "its fields differ from the ones recorded in manifest.json"
        return (None, why) if why else (part, None)

    def check_fields(self, part: dict) -> bool:
        """Record the fields of a computed chunk; False where they differ from the ones recorded (another
        version wrote the chunks on disk: none of them is used any more)."""
        schema = _schema(part)
        if self.fields is None:
            self.fields = schema
        if self.fields == schema:
            return True
        self.fields, self.sums = schema, {}
        return False

    def save(self, k: int, part: dict) -> None:
        if not self.writer:
            return
        buf = io.BytesIO()
        np.savez(buf, **part)
        data = buf.getvalue()
        path = self.path(k)
        write_atomic(path, data)
        self.sums[path.name] = hashlib.sha256(data).hexdigest()
        if time.monotonic() - self.last_flush >= MANIFEST_FLUSH_S:
            self.flush()

    def flush(self) -> None:
        if self.writer:
            text = json.dumps({**self.params, "fields": self.fields, "chunks": self.sums}, indent=1)
            write_atomic(self.manifest, text.encode())
            self.last_flush = time.monotonic()


def run_chunked(
    compute: Callable[[np.ndarray], dict[str, np.ndarray]],
    points: np.ndarray,
    *,
    out_dir: Path | str | None = None,
    key: dict | None = None,
    chunk: int = 4096,
    progress: bool = True,
    desc: str = "poses",
    points_field: str | None = None,
) -> dict[str, np.ndarray]:
    """Run `compute` (host `(n, d)` points -> dict of arrays with leading axis `n`) over `points` in chunks;
    the result is assembled into arrays of `len(points)` rows as the chunks come.

    With `out_dir`, chunk `k` is written to `out_dir/chunks/chunk_<k>.npz` as soon as it is computed
    (atomically: `write_atomic`), with its sha256 in `out_dir/manifest.json`, and a chunk already there is
    loaded instead of recomputed: a rerun with the same arguments resumes. A chunk file is used only if its
    bytes match the recorded checksum, it reads as `.npz`, every field has the chunk's row count, its poses
    (the field `points_field`, e.g. `p_ini`, of `compute`'s result; else the engine stores them as
    `_points`) equal the chunk's points, and its fields are the other chunks'; any other chunk is computed
    again, with a warning saying which and why (a bad chunk file never stops the run). `key` (any JSON-able
    description of the arguments, plus a digest of `points`) goes to the manifest; a directory holding a
    map made with other arguments is refused. The run holds `dir_lock(out_dir)`: a second run into the same
    directory fails at once with `DirectoryBusy`.
    """
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or len(points) == 0:
        raise ValueError(f"points: expected a non-empty (N, d) array, got shape {points.shape}")
    if not np.all(np.isfinite(points)):
        raise ValueError(f"points: {int(np.sum(~np.isfinite(points).all(axis=1)))} rows are not finite")
    if int(chunk) != chunk or chunk < 1:
        raise ValueError(f"chunk: must be an integer >= 1, got {chunk}")
    chunk = int(chunk)

    run = dict(chunk=chunk, points_field=points_field, progress=progress, desc=desc)
    if out_dir is None:
        return _sweep(compute, points, None, **run)
    out_dir = Path(out_dir)
    # as JSON writes it (tuples become lists), so that a resume compares like with like
    params = json.loads(json.dumps({"key": key or {}, "points": digest(points), "n": len(points),
                                    "chunk": chunk}))
    writer = jax.process_index() == 0  # every process computes every chunk (sharded); process 0 writes
    with dir_lock(out_dir) if writer else contextlib.nullcontext():
        return _sweep(compute, points, _Chunks(out_dir, params, writer), **run)


class _Restart(Exception):
    """Chunks loaded from disk have other fields than the ones computed now: compute every chunk again."""


def _sweep(compute, points, store: _Chunks | None, *, chunk, points_field, progress, desc):
    """`run_chunked`'s loop: load or compute every chunk, assembled as they come."""
    try:
        return _sweep_once(compute, points, store, True, chunk, points_field, progress, desc)
    except _Restart:
        return _sweep_once(compute, points, store, False, chunk, points_field, progress, desc)


def _sweep_once(compute, points, store, trust, chunk, points_field, progress, desc):
    from tqdm import tqdm  # the text bar: tqdm.auto would need ipywidgets in notebooks (else it warns)

    n = len(points)
    out, schema, loaded_any = None, None, False
    bar = tqdm(total=n, desc=desc, unit="pose", disable=not progress, smoothing=0.1)
    try:
        for k, s in enumerate(range(0, n, chunk)):
            pts = points[s : s + chunk]
            part, why = store.load(k, pts, points_field) if store is not None and trust else (None, None)
            if why is not None:
                log.warning("%s: computing this chunk again: %s", store.path(k), why)
            if part is not None:
                loaded_any = True
            else:
                part = _compute(compute, k, pts, points_field)
                if store is not None and not store.check_fields(part):
                    log.warning("%s: the chunks on disk have other fields than the ones computed now "
                                "(another version wrote them?): computing every chunk again", store.dir)
                    if loaded_any:
                        raise _Restart
                    trust = False
                if schema is not None and _schema(part) != schema:
                    raise ValueError(f"run_chunked: compute returned other fields for chunk {k} than before")
                if store is not None:
                    store.save(k, part)
            part.pop(POINTS, None)
            if schema is None:
                schema = _schema(part)
                out = {name: np.empty((n, *a.shape[1:]), a.dtype) for name, a in part.items()}
            for name, a in part.items():
                out[name][s : s + len(pts)] = a
            bar.update(len(pts))
    finally:
        bar.close()
        if store is not None:
            store.flush()
    return out


def _compute(compute, k: int, pts: np.ndarray, points_field: str | None) -> dict:
    """`compute(pts)` as host arrays, checked (plus the points as `POINTS` where `points_field` is None)."""
    part = {name: np.asarray(a) for name, a in dict(compute(pts)).items()}
    if points_field is None:
        part[POINTS] = pts
    why = _check_part(part, pts, points_field)
    if why is not None:
        raise ValueError(f"run_chunked: compute's result for chunk {k} is wrong: {why}")
    return part


# ----------------------------------------------------------------------------------------------------------
# what a sweep will need: memory and time, before it starts

BASE_BYTES = 512 * 2**20
"""Memory a sweep needs besides its rows (compiling, the runtime's buffers): rough."""

DEFAULT_MEMORY = 4 * 2**30
"""The memory assumed available where the system says nothing (conservative)."""


def _read_int(path: str) -> int | None:
    try:
        text = Path(path).read_text().split()[0]
    except (OSError, IndexError):
        return None
    return int(text) if text.isdigit() else None


def available_memory() -> int:
    """Bytes this process may still allocate, roughly: Linux's `MemAvailable` (else the physical memory,
    `os.sysconf`), no more than what the cgroup's limit leaves (a container); `DEFAULT_MEMORY` where the
    system tells none of these."""
    avail = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                avail = int(line.split()[1]) * 1024
                break
    except (OSError, ValueError, IndexError):
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            avail = None
    for limit, usage in (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
                         ("/sys/fs/cgroup/memory/memory.limit_in_bytes",
                          "/sys/fs/cgroup/memory/memory.usage_in_bytes")):
        cap, used = _read_int(limit), _read_int(usage)
        if cap is not None and cap < 2**60:  # cgroup v1 writes "no limit" as a huge number
            left = max(cap - (used or 0), 0)
            avail = left if avail is None else min(avail, left)
            break
    return int(avail) if avail and avail > 0 else DEFAULT_MEMORY


def _bytes(b: float) -> str:
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if b >= size:
            return f"{b / size:.3g} {unit}"
    return f"{b / 1e3:.3g} kB"


def _duration(s: float) -> str:
    for unit, size in (("days", 86400), ("h", 3600), ("min", 60)):
        if s >= size:
            return f"{s / size:.3g} {unit}"
    return f"{s:.2g} s"


@dataclasses.dataclass(frozen=True)
class SweepEstimate:
    """What a sweep of `rows` rows will need (`estimate_sweep`): peak `memory` (bytes), `seconds` (rough),
    against the `available` memory."""

    rows: int
    memory: int
    seconds: float
    available: int
    unit: str = "rows"

    @property
    def fits(self) -> bool:
        return self.memory <= self.available

    def __str__(self) -> str:
        return (f"{self.rows} {self.unit}: about {_bytes(self.memory)} of memory ({_bytes(self.available)} "
                f"available), about {_duration(self.seconds)} (rough)")


def estimate_sweep(rows: int, *, bytes_per_row: float, chunk: int, work_bytes_per_row: float,
                   rows_per_s: float, available: int | None = None, unit: str = "rows") -> SweepEstimate:
    """Peak memory of a `run_chunked` sweep of `rows` rows: the assembled result (`bytes_per_row` each),
    one chunk's working memory (`min(chunk, rows)` rows of `work_bytes_per_row`) and `BASE_BYTES`; time at
    `rows_per_s`. `available` defaults to `available_memory()`."""
    memory = rows * bytes_per_row + min(chunk, rows) * work_bytes_per_row + BASE_BYTES
    return SweepEstimate(int(rows), int(memory), rows / rows_per_s,
                         available_memory() if available is None else int(available), unit)


def check_fits(estimate: SweepEstimate, what: str = "sweep") -> None:
    """Raise `ValueError` when `estimate` needs more memory than is available."""
    if not estimate.fits:
        raise ValueError(
            f"{what}: {estimate.rows} {estimate.unit} need about {_bytes(estimate.memory)} of memory, more "
            f"than the {_bytes(estimate.available)} available: refused before starting (make it smaller, "
            "or split it into several runs)"
        )
