"""Long sweeps on disk: atomic writes, the directory lock, chunks with their checksums in a manifest,
resume, progress (`run_chunked`).

A sweep runs chunk by chunk with a progress bar, writing each chunk to disk as soon as it is done
(atomically, its checksum in the manifest), so that a rerun resumes, checking every chunk it loads and
computing again the ones that do not belong to the sweep; one run at a time writes a directory
(`dir_lock`). `write_atomic` is the package's one atomic writer (robot files, exported programs, maps).
Only this module of the engine touches the disk, and only where the caller gives it a directory.
"""

from __future__ import annotations

import contextlib
import functools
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
from typing import BinaryIO

import jax
import numpy as np

from .executors import Executor, InProcess

try:
    import fcntl
except ImportError:  # not POSIX: `dir_lock` locks nothing
    fcntl = None

log = logging.getLogger("cdpr_jax.engine")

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
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    except OSError as e:
        raise OSError(e.errno, f"cannot write {path}: {e.strerror}") from None
    try:
        with os.fdopen(fd, "wb") as f:
            if callable(data):
                data(f)
            else:
                f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as e:  # a full disk, a file too large, a directory that became read-only: name the target
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise OSError(e.errno, f"cannot write {path}: {e.strerror}") from None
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
        old = self._read_manifest() if self.manifest.exists() else None
        if old is not None:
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

    def _read_manifest(self) -> dict | None:
        """The manifest, or None where it is unreadable: a writer then sets it aside (`manifest.json.bad`)
        and computes every chunk again (its checksums and arguments are lost, so no chunk on disk can be
        shown to belong to this sweep); a reader (no directory to write) refuses."""
        try:
            old = json.loads(self.manifest.read_text())
            if not isinstance(old, dict):
                raise ValueError("not a JSON object")
            return old
        except (OSError, ValueError) as e:
            if not self.writer:
                raise ValueError(f"{self.manifest}: unreadable ({e})") from None
            aside = self.manifest.with_name("manifest.json.bad")
            log.warning("%s: unreadable (%s): set aside as %s; every chunk is computed again (without its "
                        "checksums no chunk on disk can be shown to belong to this sweep)", self.manifest, e,
                        aside.name)
            os.replace(self.manifest, aside)
            self.flush()
            return None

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
    executor: Executor | None = None,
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

    `executor` (`engine.executors`): where the chunks not on disk are computed, default `InProcess` (here,
    in order); a `DaskExecutor` runs them as the tasks of a `dask.distributed` cluster (`compute` is
    pickled for its workers). Either way this process alone writes the directory, each chunk as its
    result arrives: the record on disk is the same.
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
        return _sweep(compute, points, None, executor, **run)
    out_dir = Path(out_dir)
    # as JSON writes it (tuples become lists), so that a resume compares like with like
    params = json.loads(json.dumps({"key": key or {}, "points": digest(points), "n": len(points),
                                    "chunk": chunk}))
    writer = jax.process_index() == 0  # every process computes every chunk (sharded); process 0 writes
    with dir_lock(out_dir) if writer else contextlib.nullcontext():
        return _sweep(compute, points, _Chunks(out_dir, params, writer), executor, **run)


class _Restart(Exception):
    """Chunks loaded from disk have other fields than the ones computed now: compute every chunk again."""


def _sweep(compute, points, store: _Chunks | None, executor: Executor | None, *, chunk, points_field,
           progress, desc):
    """`run_chunked`'s loop: load or compute every chunk, assembled as they come."""
    executor = executor if executor is not None else InProcess()
    run = (compute, points, store, executor, chunk, points_field, progress, desc)
    try:
        return _sweep_once(*run, trust=True)
    except _Restart:
        return _sweep_once(*run, trust=False)


class _Assembly:
    """The sweep's result arrays, filled chunk by chunk (in any order)."""

    def __init__(self, n: int):
        self.n, self.out, self.schema = n, None, None

    def put(self, s: int, part: dict) -> None:
        part.pop(POINTS, None)
        if self.schema is None:
            self.schema = _schema(part)
            self.out = {name: np.empty((self.n, *a.shape[1:]), a.dtype) for name, a in part.items()}
        for name, a in part.items():
            self.out[name][s : s + len(a)] = a


def _sweep_once(compute, points, store, executor, chunk, points_field, progress, desc, *, trust):
    """The chunks on disk first (checked), then the others through `executor`, each saved as it
    arrives."""
    from tqdm import tqdm  # the text bar: tqdm.auto would need ipywidgets in notebooks (else it warns)

    n = len(points)
    result, todo, loaded_any = _Assembly(n), [], False
    bar = tqdm(total=n, desc=desc, unit="pose", disable=not progress, smoothing=0.1)
    try:
        for k, s in enumerate(range(0, n, chunk)):
            pts = points[s : s + chunk]
            part, why = store.load(k, pts, points_field) if store is not None and trust else (None, None)
            if why is not None:
                log.warning("%s: computing this chunk again: %s", store.path(k), why)
            if part is None:
                todo.append(k)
                continue
            loaded_any = True
            result.put(s, part)
            bar.update(len(pts))
        fn = functools.partial(_compute, compute, points_field=points_field)
        tasks = ((k, points[k * chunk : (k + 1) * chunk]) for k in todo)
        with contextlib.closing(executor.map(fn, tasks)) as done:
            for k, part in done:
                if store is not None and not store.check_fields(part):
                    log.warning("%s: the chunks on disk have other fields than the ones computed now "
                                "(another version wrote them?): computing every chunk again", store.dir)
                    if loaded_any:
                        raise _Restart
                if result.schema is not None and _schema(part) != result.schema:
                    raise ValueError(f"run_chunked: compute returned other fields for chunk {k} than before")
                if store is not None:
                    store.save(k, part)
                result.put(k * chunk, part)
                bar.update(min(chunk, n - k * chunk))
    finally:
        bar.close()
        if store is not None:
            store.flush()
    return result.out


def _compute(compute, k: int, pts: np.ndarray, points_field: str | None) -> dict:
    """`compute(pts)` as host arrays, checked (plus the points as `POINTS` where `points_field` is None)."""
    part = {name: np.asarray(a) for name, a in dict(compute(pts)).items()}
    if points_field is None:
        part[POINTS] = pts
    why = _check_part(part, pts, points_field)
    if why is not None:
        raise ValueError(f"run_chunked: compute's result for chunk {k} is wrong: {why}")
    return part
