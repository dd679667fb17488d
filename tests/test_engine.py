"""The batch engine (`cdpr_jax.engine`) on toy per-row solves (cheap jitted functions, no robot): shape
buckets, padding, chunked mapping, the fast-then-robust retry under `status.retry_wins`, devices, and the
chunked, resumable sweep on disk."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
import textwrap
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cdpr_jax import engine
from cdpr_jax.core.solvers import Dogleg, Newton, Retry
from cdpr_jax.core.status import Status

FAST, ROBUST = Newton(max_steps=3), Dogleg(max_steps=60)


class Root(NamedTuple):
    """A toy solve's result: the engine reads `failures` and `status` by default."""

    y: jax.Array
    id: jax.Array
    status: jax.Array
    failures: jax.Array


def sqrt_newton(a, steps):
    """`sqrt(a)` by `steps` Newton steps from 1 (converged where the residual is below 1e-10 a)."""
    y = jnp.ones_like(a)
    for _ in range(steps):
        y = 0.5 * (y + a / y)
    ok = jnp.abs(y * y - a) <= 1e-10 * a
    return y, ok


class Toy:
    """`make_fn` for `engine.solve_rows`: a jitted, vmapped toy solve per solver object, recording the rows
    (their `id`s, padding included) each solver's function saw. `poison(id)`: ids where the robust solver
    reports `poison_status` with `poison_failures` failed solves (and the garbage value -1)."""

    def __init__(self, poison=lambda i: jnp.zeros_like(i, dtype=bool), poison_status=Status.NOT_CONVERGED,
                 poison_failures=1):
        self.seen: dict = {}
        self.made: list = []
        self.poison, self.poison_status, self.poison_failures = poison, poison_status, poison_failures

    def __call__(self, solver):
        self.made.append(solver)

        def one(scale, row):
            y, ok = sqrt_newton(row["a"], solver.max_steps)
            st = jnp.where(ok, Status.CONVERGED, Status.NOT_CONVERGED)
            fails = (~ok).astype(jnp.int32)
            if solver is ROBUST:
                bad = self.poison(row["id"])
                y = jnp.where(bad, -1.0, y)
                st = jnp.where(bad, self.poison_status, st)
                fails = jnp.where(bad, self.poison_failures, fails)
            return Root(scale * y, row["id"], st.astype(jnp.int32), fails)

        f = jax.jit(jax.vmap(one, in_axes=(None, 0)))

        def record(shared, rows):
            self.seen.setdefault(solver, []).append(np.asarray(rows["id"]))
            return f(shared, rows)

        return record


def toy_rows(n, seed=0):
    """Rows `a` (half near 1, which 3 Newton steps solve; half large, which they do not) and their ids."""
    rng = np.random.default_rng(seed)
    a = np.where(np.arange(n) % 2 == 0, 1.0 + 1e-5 * rng.uniform(size=n), rng.uniform(50.0, 5e3, size=n))
    return {"a": a, "id": np.arange(n)}


# ---------------------------------------------------------------------------------------- rows, buckets


@pytest.mark.parametrize("cap", [1, 16, 256, 1000, 4096, 10**12])
def test_padding_follows_the_rows_not_the_call_size(cap):
    """Properties of the padding, whatever the ladder: a call holds its rows, never exceeds its call size
    (a multiple of the devices), pads a few rows to no more than `SMALL` (a 4-pose map in chunks of 1e12
    must not allocate 1e12 rows: the audit's 931 GiB), at most doubles a larger batch, and meets few
    distinct shapes over every row count."""
    sizes = set()
    for n in sorted({1, 2, 4, 7, 100, 255, 256, 257, 600, 999, 1000, 4000, 4096, 30000} | {cap}):
        if n > cap:
            continue
        b = engine.bucket_size(n, cap)
        sizes.add(b)
        assert n <= b <= cap
        assert b <= max(engine.SMALL, 2 * n)
        for n_dev in (3, 4):
            assert engine.bucket_size(n, cap, n_dev=n_dev) % n_dev == 0
            assert engine.bucket_size(n, cap, n_dev=n_dev) >= n
    assert len(sizes) <= 10


def test_padding_is_shared_across_call_sizes():
    """A small batch pads to the same shape whatever the call size above it (one program for a single pose,
    a small map and a chunk of any size)."""
    assert len({engine.bucket_size(4, cap) for cap in (256, 1000, 4096, 10**12)}) == 1
    with pytest.raises(ValueError, match="rows"):
        engine.bucket_size(10, 4)


def test_pad_take_put_concat():
    rows = {"a": np.arange(6.0).reshape(3, 2), "b": np.array([10, 20, 30])}
    padded = engine.pad_rows(rows, 5)
    assert padded["a"].shape == (5, 2) and padded["b"].shape == (5,)
    np.testing.assert_array_equal(padded["a"][:3], rows["a"])
    for i in (3, 4):  # padding repeats a real row (the first): the solver never sees garbage
        np.testing.assert_array_equal(padded["a"][i], rows["a"][0])
        assert padded["b"][i] == rows["b"][0]
    assert engine.pad_rows(rows, 3)["b"].tolist() == [10, 20, 30]
    with pytest.raises(ValueError, match="size 2 < 3"):
        engine.pad_rows(rows, 2)
    assert engine.n_rows(rows) == 3
    assert engine.take_rows(rows, [2, 0])["b"].tolist() == [30, 10]
    put = engine.put_rows(rows, np.array([1]), {"a": np.array([[-1.0, -2.0]]), "b": np.array([-3])})
    assert put["b"].tolist() == [10, -3, 30] and put["a"][1].tolist() == [-1.0, -2.0]
    assert rows["b"].tolist() == [10, 20, 30]  # a copy
    both = engine.concat_rows([rows, engine.take_rows(rows, slice(0, 1))])
    assert both["b"].tolist() == [10, 20, 30, 10] and both["a"].shape == (4, 2)


# ------------------------------------------------------------------------------------------ map_rows


@pytest.fixture(scope="module")
def poly():
    """A jitted, vmapped per-row function of pytree rows (a 2-D leaf and a 1-D one), and the batch shapes
    it was called with."""
    shapes = []
    f = jax.jit(jax.vmap(lambda s, r: {"u": s * r["x"] ** 2 + r["y"], "v": r["x"].sum() * r["y"]},
                         in_axes=(None, 0)))

    def fn(shared, rows):
        shapes.append(rows["x"].shape[0])
        return f(shared, rows)

    return fn, shapes


@pytest.mark.parametrize("n, cap, buckets", [
    (1, 16, [16]), (5, 16, [16]), (16, 16, [16]), (17, 16, [16, 16]), (37, 16, [16, 16, 16]),
    (100, 1024, [256]), (1100, 1024, [1024, 256]),
])
def test_map_rows_equals_per_row(poly, n, cap, buckets):
    fn, shapes = poly
    rng = np.random.default_rng(n)
    rows = {"x": rng.normal(size=(n, 2)), "y": rng.normal(size=n)}
    shapes.clear()
    out = engine.map_rows(fn, 3.0, rows, cap=cap, sharding=None)
    assert shapes == buckets
    assert out["u"].shape == (n, 2) and out["v"].shape == (n,)
    assert isinstance(out["u"], np.ndarray)
    for i in range(n):  # row by row, in numpy (to rounding: XLA may fuse a multiply-add)
        x, y = rows["x"][i], rows["y"][i]
        np.testing.assert_allclose(out["u"][i], 3.0 * x**2 + y, rtol=1e-14, atol=1e-15)
        np.testing.assert_allclose(out["v"][i], x.sum() * y, rtol=1e-14, atol=1e-15)


def test_device_map_single_device():
    assert engine.batch_sharding() is None  # one CPU device in this process
    assert engine.device_count(None) == 1
    out = engine.device_map(jax.jit(lambda s, r: s + r), 1.0, np.arange(4.0))
    assert isinstance(out, np.ndarray) and out.tolist() == [1.0, 2.0, 3.0, 4.0]


def test_map_rows_over_four_devices(tmp_path):
    """Four fake CPU devices: buckets are multiples of 4, rows are laid over the mesh, results unchanged."""
    script = textwrap.dedent(
        """
        import os, sys
        os.environ["XLA_FLAGS"] = "--xla_force_host_platform_device_count=4"
        import cdpr_jax, jax, jax.numpy as jnp, numpy as np
        from cdpr_jax import engine
        assert jax.device_count() == 4
        sh = engine.batch_sharding()
        assert sh is not None and engine.device_count(sh) == 4
        seen = []
        f = jax.jit(jax.vmap(lambda s, r: s * r ** 2, in_axes=(None, 0)))
        def fn(s, r):
            seen.append((r.shape[0], len(r.sharding.device_set)))
            return f(s, r)
        x = np.arange(11.0)
        out = engine.map_rows(fn, 2.0, x, cap=6)
        assert out.shape == (11,) and np.array_equal(out, 2.0 * x ** 2), out
        assert seen == [(8, 4), (8, 4)], seen  # cap 6 -> 8 rows per call (a multiple of 4), 2 calls
        print("OK")
        """
    )
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and out.stdout.strip().endswith("OK"), out.stdout[-2000:] + out.stderr[-2000:]


# ------------------------------------------------------------------------------------------ solve_rows


def test_solve_rows_reruns_only_failed_rows():
    n = 41
    toy = Toy()
    rows = toy_rows(n)
    first = engine.map_rows(toy(FAST), 2.0, rows, cap=64, sharding=None)
    bad = np.flatnonzero(first.failures > 0)
    assert engine.RETRY_ROWS < len(bad) < n  # the fast pass fails on the large `a`
    toy = Toy()
    out = engine.solve_rows(toy, 2.0, rows, strategy=Retry(FAST, ROBUST), cap=64, sharding=None)
    assert toy.made == [FAST, ROBUST]
    assert [len(s) for s in toy.seen[FAST]] == [64]
    # the robust function saw exactly the failed rows, in calls of `RETRY_ROWS` (the last one padded with
    # copies of a failed row)
    assert [len(s) for s in toy.seen[ROBUST]] == [engine.RETRY_ROWS] * -(-len(bad) // engine.RETRY_ROWS)
    seen = np.concatenate(toy.seen[ROBUST])
    assert set(seen.tolist()) == set(bad.tolist())
    assert set(np.concatenate(toy.seen[FAST]).tolist()) == set(range(n))
    # every row converged and is the root; the rows the fast pass solved are its own
    assert np.all(out.status == Status.CONVERGED) and np.all(out.failures == 0)
    np.testing.assert_allclose(out.y, 2.0 * np.sqrt(rows["a"]), rtol=1e-12)
    np.testing.assert_array_equal(out.id, rows["id"])
    ok = np.setdiff1d(np.arange(n), bad)
    np.testing.assert_array_equal(out.y[ok], first.y[ok])


def test_solve_rows_keeps_retry_only_where_it_wins():
    """Robust results that did not converge, or that count more failed solves, are discarded; a converged
    retry with another status (slack, window, ...) counts as converged and is kept."""
    rows = toy_rows(16)
    first = engine.map_rows(Toy()(FAST), 1.0, rows, cap=16, sharding=None)
    bad = first.failures > 0
    poison = lambda i: i % 4 == 1  # noqa: E731  (odd ids are the failed rows: half of them poisoned)
    for status, fails, kept in [
        (Status.NOT_CONVERGED, 1, True),  # the retry failed: keep the first result
        (Status.CONVERGED, 2, True),  # converged, but more failed solves than the first: keep the first
        (Status.SLACK, 1, False),  # converged (a check failed), no more failures: the retry wins
    ]:
        toy = Toy(poison=poison, poison_status=status, poison_failures=fails)
        out = engine.solve_rows(toy, 1.0, rows, strategy=Retry(FAST, ROBUST), cap=16, sharding=None)
        p = bad & (rows["id"] % 4 == 1)
        assert p.sum() >= 2
        if kept:
            np.testing.assert_array_equal(out.y[p], first.y[p])
            np.testing.assert_array_equal(out.status[p], Status.NOT_CONVERGED)
        else:
            np.testing.assert_array_equal(out.y[p], -1.0)
            np.testing.assert_array_equal(out.status[p], status)
        clean = bad & ~p  # the other failed rows: the good retry wins
        np.testing.assert_allclose(out.y[clean], np.sqrt(rows["a"][clean]), rtol=1e-12)
        np.testing.assert_array_equal(out.status[clean], Status.CONVERGED)


def test_solve_rows_without_robust_solver():
    rows = toy_rows(9)
    toy = Toy()
    out = engine.solve_rows(toy, 1.0, rows, strategy=Retry(FAST, None), cap=16, sharding=None)
    assert toy.made == [FAST] and ROBUST not in toy.seen
    ref = engine.map_rows(Toy()(FAST), 1.0, rows, cap=16, sharding=None)
    for a, b in zip(out, ref, strict=True):
        np.testing.assert_array_equal(a, b)
    assert np.any(out.failures > 0)  # failed rows are left as they are


def test_solve_rows_nothing_to_retry():
    rows = {"a": np.full(5, 1.0 + 1e-6), "id": np.arange(5)}
    toy = Toy()
    out = engine.solve_rows(toy, 1.0, rows, strategy=Retry(FAST, ROBUST), cap=16, sharding=None)
    assert ROBUST not in toy.seen and np.all(out.status == Status.CONVERGED)


def test_solve_rows_custom_failures_and_status():
    """`failures` / `status` select the fields of any result type."""
    f = jax.jit(jax.vmap(lambda s, r: {"x": r * s, "bad": (r < 0).astype(jnp.int32),
                                       "code": jnp.where(r < 0, 1, 0)}, in_axes=(None, 0)))
    calls = []

    def make_fn(solver):
        calls.append(solver)
        return f if solver is FAST else jax.jit(jax.vmap(lambda s, r: {"x": -r * s, "bad": r * 0,
                                                                       "code": jnp.zeros_like(r, int)},
                                                         in_axes=(None, 0)))

    r = np.array([1.0, -2.0, 3.0])
    out = engine.solve_rows(make_fn, 10.0, r, strategy=Retry(FAST, ROBUST), cap=8, sharding=None,
                            failures=lambda o: o["bad"], status=lambda o: o["code"])
    assert out["x"].tolist() == [10.0, 20.0, 30.0] and calls == [FAST, ROBUST]


# ---------------------------------------------------------------------------------------------- digest


def test_digest():
    a = {"x": np.arange(3.0), "y": np.ones((2, 2))}
    assert engine.digest(a) == engine.digest({"x": np.arange(3.0), "y": np.ones((2, 2))})
    assert len(engine.digest(a)) == 16
    others = [
        {"x": np.arange(3.0) + 1e-12, "y": np.ones((2, 2))},  # a value
        {"x": np.arange(3), "y": np.ones((2, 2))},  # a dtype
        {"x": np.arange(3.0), "y": np.ones(4)},  # a shape
        {"x": np.arange(3.0), "z": np.ones((2, 2))},  # the structure
        (np.arange(3.0), np.ones((2, 2))),
    ]
    assert len({engine.digest(a)} | {engine.digest(o) for o in others}) == 1 + len(others)


# ------------------------------------------------------------------------------------------- run_chunked


class Interrupted(Exception):
    """Stands for a killed run (KeyboardInterrupt would stop pytest itself)."""


def counting(fail_at=None):
    """`compute` for `run_chunked` recording the size of each chunk it computed; raises on call `fail_at`."""
    calls: list[int] = []

    def compute(pts):
        if fail_at is not None and len(calls) == fail_at:
            raise Interrupted
        calls.append(len(pts))
        return {"s": pts.sum(axis=1), "twice": 2 * pts, "n": np.full(len(pts), len(pts))}

    return compute, calls


def test_run_chunked_without_directory():
    pts = np.arange(30.0).reshape(10, 3)
    compute, calls = counting()
    res = engine.run_chunked(compute, pts, chunk=4, progress=False)
    assert calls == [4, 4, 2]
    np.testing.assert_array_equal(res["s"], pts.sum(1))
    np.testing.assert_array_equal(res["twice"], 2 * pts)
    assert res["n"].tolist() == [4] * 8 + [2] * 2


def test_run_chunked_writes_chunks_and_resumes(tmp_path):
    pts = np.random.default_rng(0).normal(size=(10, 3))
    kw = dict(out_dir=tmp_path, key={"t": 1, "name": "x"}, chunk=4, progress=False)
    compute, calls = counting(fail_at=2)
    with pytest.raises(Interrupted):
        engine.run_chunked(compute, pts, **kw)
    assert calls == [4, 4]
    assert sorted(p.name for p in (tmp_path / "chunks").iterdir()) == ["chunk_00000.npz", "chunk_00001.npz"]
    m = json.loads((tmp_path / "manifest.json").read_text())
    sums = m.pop("chunks")
    assert m.pop("fields") == {"s": ["<f8", []], "twice": ["<f8", [3]], "n": [np.dtype(int).str, []]}
    assert m == {"key": {"t": 1, "name": "x"}, "points": engine.digest(pts), "n": 10, "chunk": 4}
    assert sums == {name: hashlib.sha256((tmp_path / "chunks" / name).read_bytes()).hexdigest()
                    for name in ("chunk_00000.npz", "chunk_00001.npz")}  # recorded when stopped too
    with np.load(tmp_path / "chunks" / "chunk_00001.npz") as z:
        np.testing.assert_array_equal(z["twice"], 2 * pts[4:8])
    compute, calls = counting()
    res = engine.run_chunked(compute, pts, **kw)
    assert calls == [2]  # chunks 0 and 1 loaded, chunk 2 computed
    assert len(list((tmp_path / "chunks").glob("chunk_*.npz"))) == 3
    assert not list(tmp_path.rglob(f"*{engine.TMP_MARK}*"))
    assert "_points" not in res  # the engine's own field (the chunk's poses) stays in the files
    np.testing.assert_array_equal(res["twice"], 2 * pts)
    assert res["n"].tolist() == [4] * 8 + [2] * 2
    compute, calls = counting()
    again = engine.run_chunked(compute, pts, **kw)  # a third run computes nothing
    assert calls == []
    for k in res:
        np.testing.assert_array_equal(again[k], res[k])


@pytest.mark.parametrize("change", ["key", "points", "chunk"])
def test_run_chunked_refuses_other_arguments(tmp_path, change):
    pts = np.arange(12.0).reshape(4, 3)
    compute, calls = counting()
    engine.run_chunked(compute, pts, out_dir=tmp_path, key={"t": 1}, chunk=2, progress=False)
    kw = dict(out_dir=tmp_path, key={"t": 1}, chunk=2, progress=False)
    if change == "key":
        kw["key"] = {"t": 2}
    elif change == "chunk":
        kw["chunk"] = 3
    else:
        pts = pts + 1.0
    calls.clear()
    with pytest.raises(ValueError, match="other arguments"):
        engine.run_chunked(compute, pts, **kw)
    assert calls == []


def test_run_chunked_resumes_with_a_tuple_in_the_key(tmp_path):
    pts = np.arange(12.0).reshape(4, 3)
    compute, calls = counting()
    kw = dict(out_dir=tmp_path, key={"grid": (2, 2)}, chunk=2, progress=False)
    engine.run_chunked(compute, pts, **kw)
    engine.run_chunked(compute, pts, **kw)
    assert calls == [2, 2]


def test_run_chunked_six_dof_points(tmp_path):
    """Rows are any width: (N, 6) poses (position and orientation) go through unchanged, and resume."""
    pts = np.random.default_rng(1).normal(size=(7, 6))

    def compute(p):
        assert p.shape[1] == 6
        return {"pose": p, "norm": np.linalg.norm(p, axis=1)}

    res = engine.run_chunked(compute, pts, out_dir=tmp_path, chunk=3, progress=False)
    np.testing.assert_array_equal(res["pose"], pts)
    np.testing.assert_allclose(res["norm"], np.linalg.norm(pts, axis=1))
    again = engine.run_chunked(lambda p: pytest.fail("recomputed"), pts, out_dir=tmp_path, chunk=3,
                               progress=False)
    np.testing.assert_array_equal(again["pose"], pts)


@pytest.mark.parametrize("points", [np.zeros(3), np.zeros((0, 3)), np.zeros((2, 3, 1))])
def test_run_chunked_bad_points(points):
    with pytest.raises(ValueError, match="points"):
        engine.run_chunked(lambda p: {}, points, progress=False)


def test_run_chunked_bad_chunk():
    with pytest.raises(ValueError, match="chunk"):
        engine.run_chunked(lambda p: {}, np.zeros((3, 3)), chunk=0, progress=False)
