"""The persistent compilation cache: on by default, moved or turned off by the environment, and complete:
a second process running the worst-case command (the differentiated solves that used to hold host
callbacks) compiles nothing.

The two processes use the test session's own cache (a fresh one only where the session runs without a
cache): whatever the first process finds there or compiles, the second must find every program it asks
for; and the first one's compiles then serve the rest of the suite instead of being thrown away."""

from __future__ import annotations

import json
import os
import subprocess
import sys

CHILD = r"""
import json, sys
from jax import monitoring
counts = {}
monitoring.register_event_listener(lambda name, **kw: counts.__setitem__(name, counts.get(name, 0) + 1))
from cdpr_jax.cli import main
rc = main(sys.argv[1:])
req = counts.get("/jax/compilation_cache/compile_requests_use_cache", 0)
hits = counts.get("/jax/compilation_cache/cache_hits", 0)
print("COUNTS" + json.dumps({"rc": rc, "requests": req, "hits": hits}))
"""


def _run(args, env):
    out = subprocess.run([sys.executable, "-c", CHILD, *args], env=env, capture_output=True, text=True,
                         timeout=600)
    line = [x for x in out.stdout.splitlines() if x.startswith("COUNTS")]
    assert line, out.stdout[-2000:] + out.stderr[-2000:]
    return json.loads(line[-1][len("COUNTS"):])


def _env(**extra):
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_COMPILATION_CACHE_DIR", "EQX_ON_ERROR")}
    env.update(extra)
    return env


def test_second_process_compiles_nothing(tmp_path):
    from cdpr_jax.engine.cache import cache_dir

    cache = cache_dir() or tmp_path / "cache"
    env = _env(CDPR_JAX_CACHE_DIR=str(cache))
    args = ["-q", "worst-case", "--robot", "am15", "--at", "0,0,7", "--json"]
    first = _run(args, env)
    assert first["rc"] == 0 and first["requests"] > 0
    assert any(cache.iterdir())
    second = _run(args, env)
    assert second["rc"] == 0
    assert second["requests"] > 0 and second["hits"] == second["requests"], second


def test_cache_off_and_moved(tmp_path):
    code = ("import cdpr_jax, jax, os; "
            "print(jax.config.jax_compilation_cache_dir, os.environ['EQX_ON_ERROR'], "
            "jax.config.jax_enable_x64)")
    off = subprocess.run([sys.executable, "-c", code], env=_env(CDPR_JAX_CACHE_DIR="off"),
                         capture_output=True, text=True, check=True).stdout.split()
    assert off == ["None", "nan", "True"]
    there = tmp_path / "elsewhere"
    moved = subprocess.run([sys.executable, "-c", code], env=_env(CDPR_JAX_CACHE_DIR=str(there)),
                           capture_output=True, text=True, check=True).stdout.split()
    assert moved[0] == str(there) and there.is_dir()


def test_default_is_per_user(tmp_path):
    env = {k: v for k, v in _env().items() if k != "CDPR_JAX_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path)
    code = "import cdpr_jax, jax; print(jax.config.jax_compilation_cache_dir)"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == str(tmp_path / "cdpr_jax" / "jax")


def test_jax_imported_first_still_configured():
    code = ("import jax; import cdpr_jax; import cdpr_jax.statics.equilibrium; "
            "print(jax.config.jax_enable_x64, jax.config.jax_compilation_cache_dir is not None)")
    out = subprocess.run([sys.executable, "-c", code], env=_env(), capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["True", "True"]


def test_cpu_fusion_setting_and_its_opt_outs():
    """On the jaxlib versions it was measured on, importing the package asks XLA for its former CPU fusion
    code generator (half the compile time); `CDPR_JAX_XLA_FUSION=1` keeps XLA's default, and a user's own
    `XLA_FLAGS` stay, their own choice of the flag included. A fresh process also compiles and runs with
    it (an unknown flag would abort XLA)."""
    import pytest

    from cdpr_jax.engine import cache

    version = cache._jaxlib_version()
    lo, hi = cache.FAST_COMPILE_JAXLIB
    if version is None or not lo <= version < hi:
        pytest.skip(f"jaxlib {version}: the setting is left to XLA's default")
    code = "import os, cdpr_jax; print(repr(os.environ.get('XLA_FLAGS')))"

    def flags(**extra):
        env = {k: v for k, v in _env(**extra).items() if k != "XLA_FLAGS" or "XLA_FLAGS" in extra}
        return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                              check=True).stdout.strip()

    assert flags() == repr("--xla_cpu_use_fusion_emitters=false")
    assert flags(CDPR_JAX_XLA_FUSION="1") == "None"
    other = "--xla_force_host_platform_device_count=2"
    assert flags(XLA_FLAGS=other) == repr(f"{other} --xla_cpu_use_fusion_emitters=false")
    own = "--xla_cpu_use_fusion_emitters=true"
    assert flags(XLA_FLAGS=own) == repr(own)
    run = ("import cdpr_jax, jax.numpy as jnp; x = jnp.linspace(0.0, 1.0, 5); "
           "print(float(jnp.sum(jnp.sin(x) ** 2 + x)))")
    env = {k: v for k, v in _env(CDPR_JAX_CACHE_DIR="off").items() if k != "XLA_FLAGS"}
    out = subprocess.run([sys.executable, "-c", run], env=env, capture_output=True, text=True, check=True)
    import numpy as np

    x = np.linspace(0.0, 1.0, 5)
    assert float(out.stdout) == pytest.approx(float(np.sum(np.sin(x) ** 2 + x)), rel=1e-14)
