"""JAX settings the package needs before anything is compiled: float64 and the persistent compilation cache.

`configure()` runs when `cdpr_jax` is imported, before JAX is (so that importing the package, and
`cdpr-jax --help`, does not pay for importing JAX):

- float64 (`jax_enable_x64`): millimetre errors on cables of hundreds of metres need it;
- the persistent compilation cache, on by default in a per-user directory
  (`$XDG_CACHE_HOME/cdpr_jax/jax`, else `~/.cache/cdpr_jax/jax`), so that a second process running the
  same command loads its compiled programs instead of compiling them again. `CDPR_JAX_CACHE_DIR=PATH`
  moves it, `CDPR_JAX_CACHE_DIR=off` turns it off (the CLI's `--cache-dir` / `--no-cache` set the same
  variable); without it, a `JAX_COMPILATION_CACHE_DIR` set by the user is used;
- `EQX_ON_ERROR=nan` unless the user set it: JAX never stores a program that holds host callbacks, and
  equinox's runtime checks (the implicit adjoint's linear solve) are host callbacks. Our solvers report
  failures in their `status` instead, so nothing is lost. If equinox was imported before `cdpr_jax`
  without that setting, a warning says the cache will miss the differentiated solves.

- on CPUs, XLA's former (non-MLIR) fusion code generator (`--xla_cpu_use_fusion_emitters=false` in
  `XLA_FLAGS`), for the jaxlib versions it was measured on (`FAST_COMPILE_JAXLIB`): the package's
  programs then compile in about half the time (the test suite from an empty cache: 7:11 -> 5:02 on 2
  cores; `cdpr-jax run` 36 -> 29 s cold) and run up to ~9 % slower (1e4-pose direct maps, 8.1 -> 8.8
  us/pose), which only pays back past ~3e6 equilibria per program. `CDPR_JAX_XLA_FUSION=1` keeps XLA's
  default (for long CPU sweeps); a user's own setting of the flag in `XLA_FLAGS` always wins, and other
  jaxlib versions (an accelerator machine's, whose flags may differ) are left alone. It only
  changes the generated code's instruction order: results agree to round-off (docs/performance.md).

Settings are made through the environment when JAX is not imported yet (so subprocesses and notebook
kernels started from here share them) and through `jax.config` when it is.
"""

from __future__ import annotations

import os
import sys
import warnings
from pathlib import Path

ENV = "CDPR_JAX_CACHE_DIR"
OFF = ("off", "0", "false", "no", "none", "")
MIN_COMPILE_SECS = 0.0  # every program: a second process then compiles nothing at all


FUSION_ENV = "CDPR_JAX_XLA_FUSION"
FUSION_FLAG = "xla_cpu_use_fusion_emitters"
FAST_COMPILE_JAXLIB = ((0, 10), (0, 11))
"""`[from, to)`: the jaxlib versions the fusion setting above was measured on (an unknown flag in
`XLA_FLAGS` aborts XLA, so another version keeps XLA's default)."""


def default_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "cdpr_jax" / "jax"


def cache_dir() -> Path | None:
    """The persistent cache directory in effect (None: off)."""
    value = os.environ.get(ENV)
    if value is None:
        user = os.environ.get("JAX_COMPILATION_CACHE_DIR")
        return Path(user) if user else default_dir()
    if value.strip().lower() in OFF:
        return None
    return Path(value).expanduser()


def set_cache(path: str | Path | None) -> None:
    """Move the cache to `path`, or turn it off with None (before compiling anything)."""
    os.environ[ENV] = "off" if path is None else str(path)
    configure()


def _set(name: str, env: str, value) -> None:
    if "jax" in sys.modules:
        import jax

        jax.config.update(name, value)
    os.environ[env] = str(value)


def _jaxlib_version() -> tuple[int, ...] | None:
    from importlib import metadata

    try:
        return tuple(int(x) for x in metadata.version("jaxlib").split(".")[:2])
    except (metadata.PackageNotFoundError, ValueError):
        return None


def _fast_compile_flags() -> None:
    """XLA's former CPU fusion code generator (see the module docstring), set in `XLA_FLAGS` before the
    backend starts (a backend already running keeps its flags)."""
    flags = os.environ.get("XLA_FLAGS", "")
    if FUSION_FLAG in flags or os.environ.get(FUSION_ENV, "").strip().lower() not in OFF:
        return
    lo, hi = FAST_COMPILE_JAXLIB
    version = _jaxlib_version()
    if version is None or not lo <= version < hi:
        return
    os.environ["XLA_FLAGS"] = f"{flags} --{FUSION_FLAG}=false".strip()


def configure() -> None:
    """Apply the settings above (idempotent)."""
    if "equinox" in sys.modules and "EQX_ON_ERROR" not in os.environ:
        warnings.warn(
            "equinox was imported before cdpr_jax without EQX_ON_ERROR set: the differentiated solves "
            "hold host callbacks and the persistent compilation cache will not store them; set "
            "EQX_ON_ERROR=nan or import cdpr_jax first",
            stacklevel=3,
        )
    os.environ.setdefault("EQX_ON_ERROR", "nan")
    _fast_compile_flags()
    _set("jax_enable_x64", "JAX_ENABLE_X64", True)
    path = cache_dir()
    os.environ[ENV] = "off" if path is None else str(path)  # children (kernels, CLI runs) agree
    if path is None:
        if "jax" in sys.modules:
            import jax

            jax.config.update("jax_compilation_cache_dir", None)
        os.environ.pop("JAX_COMPILATION_CACHE_DIR", None)
        return
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:  # a read-only home: run without the cache rather than fail
        warnings.warn(f"cdpr_jax: persistent compilation cache off ({path}: {e})", stacklevel=3)
        return
    _set("jax_compilation_cache_dir", "JAX_COMPILATION_CACHE_DIR", str(path))
    _set("jax_persistent_cache_min_compile_time_secs", "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS",
         MIN_COMPILE_SECS)
    _set("jax_persistent_cache_min_entry_size_bytes", "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES", 0)


def programs(path: Path | None = None) -> list[dict]:
    """What the cache holds (`cdpr-jax cache info`), without importing JAX: one dict per entry, the
    package's exported programs (`kind` "exported": `name`, `rows`, `bytes`, `trace_s`, `compile_s` of the
    process that exported it, `static`: its solver settings) and JAX's compiled programs (`kind` "xla":
    `name` from the jitted function, `bytes`, `compile_s` as JAX stores it, whole seconds)."""
    import json

    path = cache_dir() if path is None else Path(path)
    if path is None or not path.is_dir():
        return []
    out = []
    exports = path / "exports"
    for bin_path in sorted(exports.glob("*.bin")) if exports.is_dir() else ():
        rec = {"kind": "exported", "name": bin_path.stem.rsplit("-", 1)[0], "bytes": bin_path.stat().st_size}
        meta = bin_path.with_suffix(".json")
        if meta.exists():
            try:
                rec |= {k: v for k, v in json.loads(meta.read_text()).items() if k != "bytes"}
            except (OSError, ValueError):
                pass
        out.append(rec)
    for entry in sorted(path.glob("*-cache")):
        name = entry.name.rsplit("-", 2)[0]
        rec = {"kind": "xla", "name": name[4:] if name.startswith("jit_") else name,
               "bytes": entry.stat().st_size, "compile_s": _xla_compile_seconds(entry)}
        out.append(rec)
    return out


def _xla_compile_seconds(entry: Path) -> float | None:
    """The compile time JAX wrote in a cache entry (its first bytes after decompression), or None."""
    import zlib

    try:
        blob = entry.read_bytes()
    except OSError:
        return None
    for decompress in (_zstd_decompress, zlib.decompress):
        try:
            raw = decompress(blob)
        except Exception:  # noqa: BLE001  (another compression, or a corrupt entry)
            continue
        if raw is not None and len(raw) >= 4:
            return float(int.from_bytes(raw[:4], "big"))
    return None


def _zstd_decompress(blob: bytes):
    try:
        from compression import zstd  # Python >= 3.14
    except ImportError:
        try:
            import zstandard
        except ImportError:
            return None
        return zstandard.ZstdDecompressor().decompress(blob)
    return zstd.decompress(blob)


def clear(path: Path | None = None) -> tuple[int, int]:
    """Remove every entry of the cache directory (`cdpr-jax cache clear`): `(files, bytes)` removed. Always
    safe: a later run compiles again."""
    import shutil

    path = cache_dir() if path is None else Path(path)
    if path is None or not path.is_dir():
        return 0, 0
    files = [p for p in path.rglob("*") if p.is_file()]
    size = sum(p.stat().st_size for p in files)
    for child in path.iterdir():
        if child.is_dir():
            shutil.rmtree(child, ignore_errors=True)
        else:
            child.unlink(missing_ok=True)
    return len(files), size


DIGEST_DISTS = ("jax", "jaxlib", "equinox", "optimistix", "lineax", "optax", "diffrax", "numpy")
"""The distributions whose versions `source_digest` covers: what the programs are traced through, and the
host arrays they take and give."""


def source_digest() -> str:
    """Digest of this package's source (every module: a program is traced through all of them) and of the
    versions of `DIGEST_DISTS`, without importing JAX: what two processes must share to make the same
    programs (`engine.exported` keys its programs with it; `engine.executors` refuses a cluster's worker
    whose digest is not the client's)."""
    import hashlib
    from importlib import metadata

    h = hashlib.sha256()
    package = Path(__file__).resolve().parents[1]  # cdpr_jax
    for path in sorted(package.rglob("*.py")):
        h.update(path.relative_to(package).as_posix().encode() + path.read_bytes())
    for dist in DIGEST_DISTS:
        try:
            h.update(f"{dist}={metadata.version(dist)}".encode())
        except metadata.PackageNotFoundError:
            pass
    return h.hexdigest()[:20]


def holds(name: str, path: Path | None = None) -> bool:
    """Whether the cache holds an exported program called `name` (of any shape): a rough "compiled
    already" for time estimates."""
    path = cache_dir() if path is None else Path(path)
    return path is not None and any((path / "exports").glob(f"{name}-*.bin"))
