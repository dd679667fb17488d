"""Traced programs kept on disk, so that a later process calls a batched solve without tracing it again.

JAX's persistent compilation cache (`cdpr_jax.engine.cache`) saves the XLA compile, but every process still
traces the Python function to find the cache key: seconds for the differentiated direct model. `Exported`
wraps a jitted function: the first call with a given argument structure (pytree structure, shapes, dtypes)
exports it with `jax.export` and writes the serialized program next to the compilation cache
(`<cache>/exports/`); later calls, in this process or the next, deserialize it and call it without
tracing. The key includes a digest of the package's source and the versions of JAX and the libraries it
traces through, so a changed program is never reused. With the cache off, several devices (a sharded
call) or a program that cannot be exported, the jitted function is called as it is.
"""

from __future__ import annotations

import hashlib
import json
import logging
import pickle
import time
from functools import lru_cache
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from .cache import cache_dir, source_digest
from .io import write_atomic

log = logging.getLogger(__name__)


@lru_cache(maxsize=1)
def _code_digest() -> str:
    """Digest of this package's source and of the versions of what the programs are traced through
    (`cache.source_digest`), and of the backend they are compiled for."""
    h = hashlib.sha256(source_digest().encode())
    h.update(f"{jax.config.jax_enable_x64} {jax.default_backend()} {jax.devices()[0].device_kind}".encode())
    return h.hexdigest()[:20]


class Exported:
    """`fn(*args)` through a program exported once per argument structure (see the module docstring).

    `name` names the files; `static` is everything else the program depends on that is not in the
    arguments (e.g. the solver object `fn` closes over): its `repr` goes into the key."""

    def __init__(self, name: str, fn, static=None):
        self.name = name
        self.fn = fn
        self.static = repr(static)
        self._programs: dict[str, tuple] = {}
        self._pending: dict[str, dict] = {}  # exported here, not called yet: its record waits for the compile

    def __call__(self, *args):
        directory = cache_dir()
        leaves, tree = jax.tree_util.tree_flatten(args)
        if directory is None or jax.device_count() > 1 or any(_sharded(x) for x in leaves):
            return self.fn(*args)
        key = self._key(tree, leaves)
        if key in self._programs:
            entry = self._programs[key]
        else:
            entry = self._load(directory, key) or self._export(directory, key, tree, leaves)
        if entry is None:
            return self.fn(*args)
        call, out_tree = entry
        if key in self._pending:  # the first call of a program exported here: time its compile
            start = time.perf_counter()
            out = jax.block_until_ready(call(*leaves))
            self._record(directory, key, compile_s=time.perf_counter() - start)
            return jax.tree_util.tree_unflatten(out_tree, out)
        return jax.tree_util.tree_unflatten(out_tree, call(*leaves))

    def _named_call(self, program):
        """`program.call`, jitted under the program's name (the compilation cache's entry is then named
        `jit_<name>-...`, which `cdpr-jax cache info` lists)."""

        def call(*xs):
            return program.call(*xs)

        call.__name__ = call.__qualname__ = self.name
        return jax.jit(call)

    def _record(self, directory: Path, key: str, *, compile_s: float) -> None:
        """Write the program's record next to it (`cdpr-jax cache info`): name, rows, static settings,
        trace and first-call (compile) seconds, size."""
        rec = self._pending.pop(key) | {"compile_s": compile_s, "key": key}
        path = directory / "exports" / f"{self.name}-{key}.json"
        try:
            write_atomic(path, json.dumps(rec).encode())
        except OSError as e:
            log.debug("cannot write %s (%s)", path, e)

    def _key(self, tree, leaves) -> str:
        shapes = [(np.shape(x), str(jnp.result_type(x))) for x in leaves]
        sig = [self.name, self.static, str(tree), shapes, _code_digest()]
        return hashlib.sha256(repr(sig).encode()).hexdigest()[:32]

    def _load(self, directory: Path, key: str):
        path = directory / "exports" / f"{self.name}-{key}.bin"
        if not path.exists():
            return None
        try:
            blob, skeleton = pickle.loads(path.read_bytes())
            entry = (self._named_call(jax.export.deserialize(blob)), jax.tree_util.tree_structure(skeleton))
        except Exception as e:  # a truncated or foreign file: export again
            log.debug("exported program %s unreadable (%s): exporting again", path, e)
            return None
        self._programs[key] = entry
        return entry

    def _export(self, directory: Path, key: str, tree, leaves):
        box = {}

        def flat(*xs):
            out = self.fn(*jax.tree_util.tree_unflatten(tree, xs))
            out_leaves, box["tree"] = jax.tree_util.tree_flatten(out)
            return out_leaves

        specs = [jax.ShapeDtypeStruct(np.shape(x), jnp.result_type(x)) for x in leaves]
        # rows per call: the leading axis of the last argument (the rows; the shared arguments come first)
        last = jax.tree_util.tree_leaves(jax.tree_util.tree_unflatten(tree, leaves)[-1])
        rows = max((np.shape(x)[0] for x in last if np.ndim(x)), default=0)
        log.info("compiling %s (%d rows; first run with this cache only, then reused) ...", self.name, rows)
        start = time.perf_counter()
        try:
            program = jax.export.export(jax.jit(flat))(*specs)
            blob = program.serialize()
        except Exception as e:  # e.g. a host callback, or serialization unavailable: plain jit
            log.debug("%s cannot be exported (%s): calling the jitted function", self.name, e)
            self._programs[key] = None
            return None
        entry = (self._named_call(program), box["tree"])
        self._programs[key] = entry
        self._pending[key] = {"name": self.name, "rows": int(rows), "static": self.static[:200],
                              "trace_s": time.perf_counter() - start, "bytes": len(blob)}
        path = directory / "exports" / f"{self.name}-{key}.bin"
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            # the output structure as a skeleton (the output with integer leaves): a pickled treedef of
            # equinox modules does not round-trip, the modules themselves do
            n_out = box["tree"].num_leaves
            skeleton = jax.tree_util.tree_unflatten(box["tree"], list(range(n_out)))
            write_atomic(path, pickle.dumps((blob, skeleton)))
        except OSError as e:
            log.debug("cannot write %s (%s)", path, e)
        return entry


def _sharded(x) -> bool:
    return isinstance(x, jax.Array) and len(x.sharding.device_set) > 1
