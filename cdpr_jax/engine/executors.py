"""Where the chunks of a long sweep are computed (`run_chunked(..., executor=)`): `InProcess`, this process,
one chunk after the other (the default), or `DaskExecutor`, the tasks of a `dask.distributed` cluster (an
existing one by its scheduler's address, or a `LocalCluster` of worker processes on this machine).

An executor computes chunks and nothing else: the client (`run_chunked`) loads the chunks already on disk,
hands the others to the executor, and writes each result through its one writer (the chunk file, its
checksum in the manifest) as it arrives, in whatever order; the record on disk is the in-process one. A
chunk is a task (`client.submit`, dask's `retries`; a task whose worker dies is run again elsewhere by the
scheduler), at most `in_flight` tasks per worker thread outstanding, so that the client holds a bounded
number of chunks whatever the sweep's length. The compute function is pickled once (cloudpickle, as dask
would) and sent with each task; a worker imports `cdpr_jax` before it unpickles it (float64 and the
persistent compilation cache set first, `engine.cache`) and loads the compiled programs from the
persistent cache it shares with the client (`CDPR_JAX_CACHE_DIR`, given to a `LocalCluster`'s workers).
Before the first task, and in every task, a worker's `cache.source_digest` (the package's source and the
versions of JAX and its libraries) is compared with the client's: a worker that would compute other
programs, or that cannot import `cdpr_jax`, is refused with a `ClusterError` naming it.
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import os
import re
import sys
import threading
import time
import uuid
from collections.abc import Callable, Iterable, Iterator
from functools import lru_cache
from typing import Protocol

import numpy as np

from . import cache

log = logging.getLogger(__name__)

Task = tuple[int, np.ndarray]
"""A chunk to compute: its number and its points."""

ChunkFn = Callable[[int, np.ndarray], dict]
"""`fn(k, points) -> part`: the computation of chunk `k` (a dict of host arrays)."""


class Executor(Protocol):
    """What `run_chunked` needs of an executor."""

    def map(self, fn: ChunkFn, tasks: Iterable[Task]) -> Iterator[tuple[int, dict]]:
        """`(k, fn(k, points))` for every task, as each is done (in any order)."""
        ...


class InProcess:
    """The chunks in this process, in order, each computed when the previous one is saved."""

    def map(self, fn: ChunkFn, tasks: Iterable[Task]) -> Iterator[tuple[int, dict]]:
        for k, pts in tasks:
            yield k, fn(k, pts)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        pass

    def close(self) -> None:
        pass


class ClusterError(RuntimeError):
    """A cluster's worker cannot compute the sweep's chunks (no `cdpr_jax` there, another version of it or
    of JAX, no persistent cache), or a chunk failed on every worker it was tried on."""


ADDRESS = re.compile(r"^(tcp|tls|ucx|inproc)://[^\s/]+$")
"""A scheduler address, `tcp://HOST:PORT` (or `tls://`, `ucx://`)."""

RETRIES = 2
"""`DaskExecutor`'s default: times dask runs a task again after it raised (a task whose worker died is run
again by the scheduler, up to `distributed.scheduler.allowed-failures` deaths)."""

IN_FLIGHT = 2
"""`DaskExecutor`'s default: tasks outstanding per worker thread (one running, one queued behind it)."""


MALLOC_TRIM = "distributed.nanny.pre-spawn-environ.MALLOC_TRIM_THRESHOLD_"
"""Dask's nanny starts its workers with `MALLOC_TRIM_THRESHOLD_=65536` (to give memory back to the system
sooner); any setting of it turns glibc's dynamic mmap threshold off, so that every large buffer of a
chunk's solves is mapped and unmapped again: the statics map of am15 in chunks of 1e4 poses took 7.3 s a
chunk with it, 5.0 s without (one process, 2 cores, benchmarks/cluster_overhead.py). A `LocalCluster` of
`DaskExecutor` unsets it (a user's own `MALLOC_TRIM_THRESHOLD_` in the environment still wins);
docs/cluster.md says how for the workers of an existing cluster."""


class DaskExecutor:
    """The chunks as the tasks of a `dask.distributed` cluster (module docstring).

    - `address`: an existing cluster's scheduler, `"tcp://HOST:PORT"` (or `tls://...`: pass `security`);
      reaching it is the user's choice. None (default): a `LocalCluster` on this machine, listening on
      127.0.0.1 only, of `n_workers` processes of one thread each, whose workers get this process's
      persistent cache directory.
    - `n_workers`: the `LocalCluster`'s worker processes (default: the machine's cores); not with
      `address`.
    - `client`: a `distributed.Client` to use as it is (not closed by `close`); not with the others.
    - `retries`: dask's task retries (`RETRIES`); `in_flight`: tasks outstanding per worker thread
      (`IN_FLIGHT`).
    - `security`: a `distributed.security.Security` (TLS) for `address`.
    - `show`: print the cluster's workers and the dashboard's address on stderr when it starts.
    - `cluster_kwargs`: more keywords for `LocalCluster`.

    The cluster is started (or reached) on first use, not here; `close()` (or a `with` block) ends what was
    started. Bad arguments raise `ValueError` before anything starts."""

    def __init__(self, address: str | None = None, *, n_workers: int | None = None, client=None,
                 retries: int = RETRIES, in_flight: int = IN_FLIGHT, security=None, show: bool = True,
                 **cluster_kwargs):
        if address is not None and n_workers is not None:
            raise ValueError("DaskExecutor: an existing cluster's address or a LocalCluster's n_workers, "
                             "not both")
        if client is not None and (address is not None or n_workers is not None):
            raise ValueError("DaskExecutor: a client, or an address / n_workers, not both")
        if address is not None and not ADDRESS.match(str(address)):
            raise ValueError(f"scheduler address: expected tcp://HOST:PORT (or tls://HOST:PORT), got "
                             f"{address!r}")
        if n_workers is not None and (int(n_workers) != n_workers or n_workers < 1):
            raise ValueError(f"dask workers: expected an integer >= 1, got {n_workers!r}")
        if int(retries) != retries or retries < 0 or int(in_flight) != in_flight or in_flight < 1:
            raise ValueError(f"DaskExecutor: retries >= 0 and in_flight >= 1 (integers), got {retries!r}, "
                             f"{in_flight!r}")
        self.address, self.n_workers, self.security, self.show = address, n_workers, security, show
        self.retries, self.in_flight, self.cluster_kwargs = int(retries), int(in_flight), cluster_kwargs
        self._client, self._own, self._cluster, self._checked = client, client is None, None, set()
        self._lock = threading.Lock()

    # -- the cluster

    @property
    def client(self):
        """The `distributed.Client` (the cluster started or reached on first use)."""
        with self._lock:
            if self._client is None:
                self._start()
            return self._client

    def _start(self) -> None:
        distributed = _import_distributed()
        if self.address is None:
            import dask

            env = {cache.ENV: os.environ.get(cache.ENV, "off")}
            kw = dict(n_workers=self.n_workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                      host="127.0.0.1", dashboard_address="127.0.0.1:0", env=env)
            with dask.config.set({MALLOC_TRIM: None}):  # the workers keep glibc's own malloc thresholds
                self._cluster = distributed.LocalCluster(**{**kw, **self.cluster_kwargs})
            self._client = distributed.Client(self._cluster)
        else:
            self._client = distributed.Client(self.address, security=self.security)
        info = self._client.scheduler_info()
        workers = info.get("workers", {})
        if self.show:
            where = self._client.scheduler.address
            board = self._client.dashboard_link if "dashboard" in info.get("services", {}) else None
            print(f"cdpr-jax: dask cluster {where}: {len(workers)} workers"
                  + (f", dashboard {board}" if board else ""), file=sys.stderr)

    @property
    def dashboard_link(self) -> str | None:
        return self.client.dashboard_link

    def worker_pids(self) -> dict[str, int]:
        """The process id of every worker, by address."""
        return self.client.run(os.getpid)

    def close(self) -> None:
        """End the client and the `LocalCluster` this executor started (not a client it was given)."""
        with self._lock:
            if self._own and self._client is not None:
                with contextlib.suppress(Exception):
                    self._client.close()
                if self._cluster is not None:
                    with contextlib.suppress(Exception):
                        self._cluster.close()
                self._client = self._cluster = None

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- the chunks

    def check_workers(self, expected: str | None = None) -> dict[str, dict]:
        """Every worker's `cdpr_jax` (`worker_report`), checked against this process's: `ClusterError` for
        a worker that cannot import it or whose `source_digest` is not `expected` (default: this
        process's), or that has no persistent cache where this process has one. Returns the reports."""
        expected = expected or cache.source_digest()
        client = self.client
        try:
            reports = client.run(worker_report)
        except Exception as e:  # noqa: BLE001  (whatever the worker raised: it cannot run our tasks)
            raise ClusterError(f"a worker of {client.scheduler.address} cannot import cdpr_jax ("
                               f"{type(e).__name__}: {e}): install the same cdpr-jax, JAX and libraries on "
                               "every worker as on this machine") from None
        bad = {a: r for a, r in reports.items() if r["digest"] != expected}
        if bad:
            lines = "; ".join(f"{a} (pid {r['pid']}): {r['package']}, digest {r['digest']}"
                              for a, r in sorted(bad.items()))
            raise ClusterError(f"{len(bad)} worker(s) of {client.scheduler.address} run another cdpr-jax "
                               f"or JAX than this client (digest {expected}, cdpr_jax at "
                               f"{_package_dir()}): {lines}; install the same versions (and source) on every "
                               "worker: they would compute other programs")
        mine = cache.cache_dir()
        if mine is not None:
            off = sorted(a for a, r in reports.items() if r["cache_dir"] is None)
            if off:
                raise ClusterError(f"worker(s) {', '.join(off)} have no persistent compilation cache "
                                   f"(CDPR_JAX_CACHE_DIR off or not writable there): they cannot load the "
                                   f"programs; give them this client's ({mine}, on a shared file system)")
            other = sorted(a for a, r in reports.items() if r["cache_dir"] != str(mine))
            if other:
                log.warning("worker(s) %s use another persistent cache than this client (%s): each "
                            "compiles its programs once", ", ".join(other), mine)
        self._checked |= set(reports)
        return reports

    def map(self, fn: ChunkFn, tasks: Iterable[Task]) -> Iterator[tuple[int, dict]]:
        """Submit the tasks (at most `in_flight` per worker thread outstanding) and yield `(k, part)` as
        each is done; the tasks still outstanding are cancelled when the caller stops."""
        distributed = _import_distributed()
        blob = _pickle(fn)
        expected = cache.source_digest()
        client = self.client
        if not self._checked:
            self.check_workers(expected)
        window = _Window(client, self.in_flight)
        run = uuid.uuid4().hex[:8]
        todo = iter(tasks)
        pending = distributed.as_completed()
        futures: dict = {}  # key -> (chunk, future), the outstanding ones

        def submit() -> None:
            while len(futures) < window.size():
                task = next(todo, None)
                if task is None:
                    return
                k, pts = task
                fut = client.submit(run_task, blob, expected, k, pts, key=f"cdpr-chunk-{run}-{k}",
                                    retries=self.retries, pure=False)
                futures[fut.key] = (k, fut)
                pending.add(fut)

        try:
            submit()
            for fut in pending:
                k, _ = futures.pop(fut.key)
                try:
                    got_k, part = fut.result()
                except (ClusterError, ImportError) as e:
                    raise ClusterError(f"chunk {k}: a worker cannot compute it: {e}") from None
                except distributed.KilledWorker as e:
                    raise ClusterError(f"chunk {k}: its workers died every time it ran ({e}): too "
                                       "little memory per worker for its chunk size?") from None
                fut.release()
                if got_k != k:
                    raise ClusterError(f"chunk {k}: the cluster returned chunk {got_k} in its place")
                yield k, part
                submit()
        finally:
            if futures:
                with contextlib.suppress(Exception):
                    client.cancel([f for _, f in futures.values()], force=True)


class _Window:
    """Tasks to keep outstanding: `in_flight` per worker thread of the cluster (at least 2), counted again
    every `REFRESH_S` (workers join and leave: a Slurm cluster scales up after the sweep started)."""

    REFRESH_S = 2.0

    def __init__(self, client, in_flight: int):
        self.client, self.in_flight, self.at, self.n = client, in_flight, -float("inf"), 2

    def size(self) -> int:
        now = time.monotonic()
        if now - self.at >= self.REFRESH_S:
            threads = sum(self.client.nthreads().values())
            self.n, self.at = max(2, self.in_flight * threads), now
        return self.n


def _import_distributed():
    try:
        import distributed
    except ImportError:
        raise ValueError("the dask executor needs dask.distributed: pip install 'cdpr-jax[cluster]' (or "
                         "'dask[distributed]')") from None
    return distributed


def _pickle(fn) -> bytes:
    import cloudpickle

    try:
        return cloudpickle.dumps(fn)
    except Exception as e:  # noqa: BLE001  (a lock, an open file, a device buffer... in the closure)
        raise ValueError(f"the sweep's compute function cannot be sent to a cluster's workers: it does not "
                         f"pickle ({type(e).__name__}: {e})") from None


def _package_dir() -> str:
    return os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@lru_cache(maxsize=1)
def _worker_digest() -> str:
    return cache.source_digest()


def worker_report() -> dict:
    """What a worker runs (through `client.run`): its pid, where its `cdpr_jax` is, the package's
    `source_digest`, its persistent cache directory (None: off)."""
    path = cache.cache_dir()
    if path is not None and not (path.is_dir() and os.access(path, os.W_OK)):
        path = None
    return {"pid": os.getpid(), "package": _package_dir(), "digest": _worker_digest(),
            "cache_dir": None if path is None else str(path)}


@lru_cache(maxsize=2)
def _unpickle(blob_sha: str, blob: bytes):
    import pickle

    return pickle.loads(blob)


def run_task(blob: bytes, expected: str, k: int, pts: np.ndarray) -> tuple[int, dict]:
    """A chunk on a worker: `cdpr_jax` imported (this module is part of it), its digest checked against
    the client's, the compute function unpickled (once per sweep and worker), chunk `k` computed."""
    got = _worker_digest()
    if got != expected:
        raise ClusterError(f"worker pid {os.getpid()} runs cdpr_jax at {_package_dir()} (digest {got}), "
                           f"not the client's (digest {expected}): install the same versions on every worker")
    fn = _unpickle(hashlib.sha256(blob).hexdigest(), blob)
    return k, fn(k, pts)
