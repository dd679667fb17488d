"""`cdpr_jax.engine.exported.Exported`: a program exported once is called by a later instance (a new process)
without tracing the Python function again, gives the same numbers, and is keyed by all it depends on."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cdpr_jax.core.solvers import Dogleg, Newton
from cdpr_jax.engine import exported


@pytest.fixture
def disk(tmp_path, monkeypatch):
    monkeypatch.setattr(exported, "cache_dir", lambda: tmp_path)
    return tmp_path


def _counting(scale):
    calls = {"n": 0}

    def f(shared, rows):
        calls["n"] += 1  # runs only while tracing
        return {"y": jnp.sin(rows["x"]) * shared["a"] * scale, "n": jnp.sum(rows["x"] > 0)}

    return calls, jax.jit(f)


def test_second_instance_does_not_trace(disk):
    calls, f = _counting(2.0)
    shared, rows = {"a": jnp.asarray(3.0)}, {"x": np.linspace(-1, 1, 7)}
    first = exported.Exported("toy", f)(shared, rows)
    assert calls["n"] == 1 and len(list((disk / "exports").glob("*.bin"))) == 1
    # its record for `cdpr-jax cache info`: name, rows, the seconds of its first (compiling) call
    import json

    (meta,) = (disk / "exports").glob("*.json")
    rec = json.loads(meta.read_text())
    assert rec["name"] == "toy" and rec["rows"] == 7 and rec["compile_s"] > 0 and rec["trace_s"] > 0
    def boom(shared, rows):
        raise AssertionError("traced again")

    again = exported.Exported("toy", jax.jit(boom))(shared, rows)  # a new process: loads from disk
    assert calls["n"] == 1
    expected = np.sin(rows["x"]) * 3.0 * 2.0
    np.testing.assert_allclose(first["y"], expected, rtol=1e-15)
    np.testing.assert_allclose(again["y"], expected, rtol=1e-15)
    assert int(again["n"]) == 3


def test_new_shape_or_static_is_a_new_program(disk):
    calls, f = _counting(1.0)
    e = exported.Exported("toy", f, static=Newton())
    e({"a": 1.0}, {"x": np.ones(4)})
    e({"a": 1.0}, {"x": np.ones(5)})
    exported.Exported("toy", f, static=Dogleg())({"a": 1.0}, {"x": np.ones(4)})
    assert len(list((disk / "exports").glob("*.bin"))) == 3


def test_corrupt_file_is_exported_again(disk):
    calls, f = _counting(1.0)
    exported.Exported("toy", f)({"a": 1.0}, {"x": np.ones(4)})
    (path,) = (disk / "exports").glob("*.bin")
    path.write_bytes(b"not a program")
    calls2, f2 = _counting(1.0)
    out = exported.Exported("toy", f2)({"a": 2.0}, {"x": np.ones(4)})
    assert calls2["n"] == 1
    np.testing.assert_allclose(out["y"], 2.0 * np.sin(1.0))


def test_cache_off_calls_the_function(monkeypatch):
    monkeypatch.setattr(exported, "cache_dir", lambda: None)
    calls, f = _counting(1.0)
    out = exported.Exported("toy", f)({"a": 1.0}, {"x": np.ones(3)})
    np.testing.assert_allclose(out["y"], np.sin(1.0))


def test_code_digest_covers_every_module_of_the_package(monkeypatch):
    """A program traced through `statics`, `dynamics`, ... is stale once any of the package's modules
    changes, not only the engine's: the digest changes with the bytes of `statics/equilibrium.py` (as an
    edit or an upgrade would change them)."""
    from pathlib import Path

    from cdpr_jax.engine import exported

    exported._code_digest.cache_clear()
    before = exported._code_digest()
    real = Path.read_bytes

    def edited(self):
        data = real(self)
        hit = self.name == "equilibrium.py" and self.parent.name == "statics"
        return data + b"\n# edited" if hit else data

    monkeypatch.setattr(Path, "read_bytes", edited)
    exported._code_digest.cache_clear()
    try:
        assert exported._code_digest() != before
    finally:
        monkeypatch.undo()
        exported._code_digest.cache_clear()
    assert exported._code_digest() == before
