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
