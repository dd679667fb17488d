"""Maps under faults (issue 10, section 4): chunk files that do not belong to the map (other poses, wrong
size, truncated, emptied, garbage, unrecorded), atomic writes, two runs into one directory, a map with no
accessible pose, bad `--grid` / `--plane` / `--bounds`, JSON without NaN, and a grid too large for the
memory refused before anything is compiled.

The engine's faults run on a toy `compute` (no JAX); the CLI's on `am15` maps of a few hundred poses in
chunks of `engine.SMALL` rows (the package's one call size: compiled once for every test file)."""

from __future__ import annotations

import hashlib
import io
import json
import logging
import math
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest

from cdpr_jax import engine
from cdpr_jax.accuracy import maps as ws
from cdpr_jax.cli import main
from cdpr_jax.studies.report import json_safe

CHUNK = engine.SMALL


class Interrupted(Exception):
    """Stands for a killed run."""


def toy(fail_at=None):
    """`compute` for `run_chunked` recording the size of each chunk; raises on call `fail_at`."""
    calls: list[int] = []

    def compute(pts):
        if fail_at is not None and len(calls) == fail_at:
            raise Interrupted
        calls.append(len(pts))
        return {"s": pts.sum(axis=1), "twice": 2 * pts}

    return compute, calls


def npz_bytes(**arrays) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def record(out: Path, name: str, data: bytes | None) -> None:
    """Set (or with None remove) the checksum of chunk `name` in the manifest: a chunk that passes the
    checksum, so that the checks behind it are what catch it."""
    mpath = out / "manifest.json"
    m = json.loads(mpath.read_text())
    if data is None:
        m["chunks"].pop(name)
    else:
        m["chunks"][name] = hashlib.sha256(data).hexdigest()
    mpath.write_text(json.dumps(m))


PTS = np.random.default_rng(0).normal(size=(10, 3))  # chunks of 4: 4, 4, 2 poses


def damage(out: Path, how: str) -> str:
    """Damage chunk 0 (of `PTS` in chunks of 4) in the way `how`; returns the reason the warning gives."""
    c0, c1 = out / "chunks" / "chunk_00000.npz", out / "chunks" / "chunk_00001.npz"
    good = c0.read_bytes()
    if how == "swapped":  # a valid chunk file of other poses, not recorded for this name
        c0.write_bytes(c1.read_bytes())
        return "differ from the checksum"
    if how == "other poses":  # ... and its checksum recorded too
        data = c1.read_bytes()
        c0.write_bytes(data)
        record(out, c0.name, data)
        return "other poses"
    if how == "wrong size":
        data = npz_bytes(s=np.zeros(3), twice=np.zeros((3, 3)), _points=PTS[:3])
        c0.write_bytes(data)
        record(out, c0.name, data)
        return "not 4 rows"
    if how == "other fields":
        data = npz_bytes(s=np.zeros(4), _points=PTS[:4])
        c0.write_bytes(data)
        record(out, c0.name, data)
        return "fields differ"
    if how == "truncated":
        c0.write_bytes(good[: len(good) // 2])
        return "differ from the checksum"
    if how == "emptied":
        c0.write_bytes(b"")
        return "differ from the checksum"
    if how in ("garbage", "npy"):
        buf = io.BytesIO()
        np.save(buf, np.arange(4.0))
        data = buf.getvalue() if how == "npy" else b"\x00not a zip file" * 7
        c0.write_bytes(data)
        record(out, c0.name, data)
        return "not a readable .npz"
    if how == "unrecorded":
        record(out, c0.name, None)
        return "no checksum"
    raise AssertionError(how)


FAULTS = ["swapped", "other poses", "wrong size", "other fields", "truncated", "emptied", "garbage", "npy",
          "unrecorded"]


@pytest.mark.parametrize("how", FAULTS)
def test_bad_chunk_is_computed_again(tmp_path, how, caplog):
    """Each bad chunk 0 is computed again, with a warning naming it and why; the others load; the result
    is the uninterrupted one; the new chunk is recorded (a third run computes nothing)."""
    kw = dict(out_dir=tmp_path, key={"t": 1}, chunk=4, progress=False)
    compute, calls = toy()
    ref = engine.run_chunked(compute, PTS, **kw)
    why = damage(tmp_path, how)
    calls.clear()
    with caplog.at_level(logging.WARNING, logger="cdpr_jax"):
        res = engine.run_chunked(compute, PTS, **kw)
    assert calls == [4]
    warnings = [r.getMessage() for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "chunk_00000.npz" in warnings[0] and why in warnings[0], warnings
    for k in ref:
        np.testing.assert_array_equal(res[k], ref[k])
    calls.clear()
    engine.run_chunked(compute, PTS, **kw)
    assert calls == []


def test_chunks_from_another_version_are_all_computed_again(tmp_path, caplog):
    """Chunks on disk that pass every check but have other fields than `compute` returns now (written by
    another version): every chunk is computed again, not a mixed map."""
    kw = dict(out_dir=tmp_path, key={"t": 1}, chunk=4, progress=False)
    engine.run_chunked(lambda p: {"s": p.sum(axis=1)}, PTS, **kw)
    (tmp_path / "chunks" / "chunk_00001.npz").unlink()
    compute, calls = toy()
    with caplog.at_level(logging.WARNING, logger="cdpr_jax"):
        res = engine.run_chunked(compute, PTS, **kw)
    assert calls == [4, 4, 4, 2]  # chunk 0 loaded, chunk 1 computed: other fields, so all again
    assert "computing every chunk again" in caplog.text
    np.testing.assert_array_equal(res["twice"], 2 * PTS)


def test_compute_result_is_checked(tmp_path):
    with pytest.raises(ValueError, match="not 4 rows"):
        engine.run_chunked(lambda p: {"s": np.zeros(3)}, PTS, chunk=4, progress=False)
    with pytest.raises(ValueError, match="other poses"):
        engine.run_chunked(lambda p: {"p": p + 1}, PTS, chunk=4, progress=False, points_field="p")


def test_corrupt_manifest_is_set_aside_and_every_chunk_computed_again(tmp_path, caplog):
    """A corrupt `manifest.json` (the audit: the run asked the user to delete the directory) is set aside
    with a warning and the map computed again, equal to the uninterrupted one; the next run resumes."""
    kw = dict(out_dir=tmp_path, key={"t": 1}, chunk=4, progress=False)
    compute, calls = toy()
    ref = engine.run_chunked(compute, PTS, **kw)
    every = list(calls)
    (tmp_path / "manifest.json").write_text('{"key": ')
    calls.clear()
    with caplog.at_level(logging.WARNING, logger="cdpr_jax"):
        res = engine.run_chunked(compute, PTS, **kw)
    assert "manifest.json: unreadable" in caplog.text and (tmp_path / "manifest.json.bad").exists()
    assert calls == every
    for k in ref:
        np.testing.assert_array_equal(res[k], ref[k])
    calls.clear()
    engine.run_chunked(compute, PTS, **kw)
    assert calls == []


def test_writes_are_atomic(tmp_path, monkeypatch):
    """A write that fails leaves the old file whole and no temporary file; temporary files a killed run
    left are removed by the next run."""
    path = tmp_path / "f.bin"
    engine.write_atomic(path, b"old")

    def half(f):
        f.write(b"ne")
        raise Interrupted

    with pytest.raises(Interrupted):
        engine.write_atomic(path, half)
    assert path.read_bytes() == b"old" and list(tmp_path.iterdir()) == [path]
    (tmp_path / "chunks").mkdir()
    stale = tmp_path / "chunks" / f".chunk_00000.npz{engine.TMP_MARK}dead"
    stale.write_bytes(b"half")
    compute, _ = toy()
    engine.run_chunked(compute, PTS, out_dir=tmp_path, chunk=4, progress=False)
    assert not stale.exists()


# ------------------------------------------------------------------------------ one run per directory

HOLD = """
import fcntl, os, sys
fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT)
fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
os.write(fd, f"{os.getpid()}\\n".encode())
print("locked", flush=True)
sys.stdin.read()
"""


@pytest.fixture
def other_process(tmp_path):
    """A second process holding `tmp_path/out`'s lock until the test ends."""
    out = tmp_path / "out"
    out.mkdir()
    proc = subprocess.Popen([sys.executable, "-c", HOLD, str(out / engine.LOCK_NAME)], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "locked"
    yield out, proc.pid
    proc.stdin.close()
    proc.wait(timeout=10)


def test_second_process_is_refused_at_once(other_process):
    out, pid = other_process
    compute, calls = toy()
    with pytest.raises(engine.DirectoryBusy, match=f"another cdpr-jax map is writing .*out \\(pid {pid}\\)"):
        engine.run_chunked(compute, PTS, out_dir=out, chunk=4, progress=False)
    assert calls == [] and not (out / "manifest.json").exists()


def test_second_thread_is_refused_and_the_holder_may_nest(tmp_path):
    started, release = threading.Event(), threading.Event()
    result = {}

    def slow(pts):
        started.set()
        assert release.wait(10)
        return {"s": pts.sum(axis=1)}

    def first():
        result["res"] = engine.run_chunked(slow, PTS, out_dir=tmp_path, chunk=4, progress=False)

    t = threading.Thread(target=first)
    t.start()
    try:
        assert started.wait(10)
        compute, calls = toy()
        with pytest.raises(engine.DirectoryBusy, match="another cdpr-jax map is writing"):
            engine.run_chunked(compute, PTS, out_dir=tmp_path, chunk=4, progress=False)
        assert calls == []
    finally:
        release.set()
        t.join(10)
    np.testing.assert_array_equal(result["res"]["s"], PTS.sum(axis=1))
    with engine.dir_lock(tmp_path):  # the CLI holds the lock around run_chunked and its own files
        again = engine.run_chunked(lambda p: pytest.fail("recomputed"), PTS, out_dir=tmp_path, chunk=4,
                                   progress=False)
    np.testing.assert_array_equal(again["s"], result["res"]["s"])


def test_cli_refuses_a_directory_another_run_writes(other_process, capsys):
    out, pid = other_process
    assert main(["map", "--robot", "am15", "--grid", "2,2", "--plane", "1", "--out", str(out),
                 "--no-progress"]) == 2
    assert f"another cdpr-jax map is writing {out} (pid {pid})" in capsys.readouterr().err


# ----------------------------------------------------------------------------------------- arguments


@pytest.mark.parametrize(
    "args, msg",
    [
        (["--grid", "3.5,4", "--plane", "1"], "grid counts are integers"),
        (["--grid", "3,3,3", "--plane", "1"], "expected NX,NY (with --plane)"),
        (["--grid", "3,3,3,3"], "expected NX,NY,NZ"),
        (["--grid", "3,3"], "expected NX,NY,NZ"),
        (["--grid", "0,3", "--plane", "1"], "grid counts are integers >= 1"),
        (["--grid", "-1,3,3"], "grid counts are integers >= 1"),
        (["--grid", "3,3,3.0"], "grid counts are integers"),
        (["--grid", "3,3", "--plane", "nan"], "--plane: expected a finite height"),
        (["--grid", "3,3", "--plane", "inf"], "--plane: expected a finite height"),
        (["--grid", "3,3", "--plane", "16"], "frame's z range 0..15 m"),
        (["--grid", "3,3,3", "--bounds", "1,0,-1,1,1,2"], "X0 < X1"),
        (["--grid", "3,3,3", "--bounds", "0,0,-1,1,1,2"], "X0 < X1"),
        (["--grid", "3,3,3", "--bounds", "0,1,-1,1,2,1"], "Z0 < Z1"),
        (["--grid", "3,3,3", "--bounds", "0,1,-1,1,nan,1"], "finite"),
    ],
)
def test_cli_map_bad_grid_arguments(args, msg, tmp_path, capsys):
    out = tmp_path / "m"
    assert main(["map", "--robot", "am15", "--out", str(out), "--no-progress", *args]) == 2
    assert msg in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.parametrize("bad", [dict(shape=(3, 3.5, 2)), dict(shape=(3, 3)), dict(shape=(3, 0, 2)),
                                 dict(bounds=[[0, 1], [0, 1], [1, 0]]),
                                 dict(bounds=[[0, 1], [0, np.nan], [0, 1]])])
def test_box_grid_refuses_what_it_would_truncate(bad):
    kw = {"bounds": [[0, 1], [0, 1], [0, 1]], "shape": (3, 3, 2), **bad}
    with pytest.raises(ValueError, match="grid"):
        ws.box_grid(kw["bounds"], kw["shape"])
    with pytest.raises(ValueError, match="finite"):
        ws.plane_grid([[0, 1], [0, 1], [0, 1]], (3, 3), math.nan)
    with pytest.raises(ValueError, match="2 integer counts"):
        ws.plane_grid([[0, 1], [0, 1], [0, 1]], (3, 3, 3), 0.5)


def test_json_safe():
    s = json_safe({"a": math.nan, "b": [math.inf, 1.0, (np.float64(-np.inf), 2)], "c": np.float64(2.5),
                   "d": np.array([1.0, np.nan]), "e": "x", "f": None, "g": np.int32(3)})
    assert s == {"a": None, "b": [None, 1.0, [None, 2]], "c": 2.5, "d": [1.0, None], "e": "x", "f": None,
                 "g": 3}
    json.dumps(s, allow_nan=False)


# ------------------------------------------------------------------------------- memory, before a jit


def test_cli_refuses_a_grid_too_large_for_the_memory_before_any_jit(tmp_path, monkeypatch, capsys):
    def never(*a, **k):
        pytest.fail("started")

    for name in ("box_grid", "statics_map", "run_chunked"):
        monkeypatch.setattr(ws, name, never)
    monkeypatch.setattr(engine, "run_chunked", never)
    out = tmp_path / "m"
    assert main(["map", "--robot", "am15", "--grid", "100000,100000,100000", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "--grid 100000,100000,100000: the map of 1000000000000000 poses needs about" in err
    assert "GB available: refused before starting" in err and "compiling" not in err
    assert not out.exists()


def test_map_estimate_and_library_refusal(am15, monkeypatch):
    n = 10**6
    est = ws.map_estimate(am15, n, chunk=4096, available=2**40)
    per_pose = ws.map_bytes_per_pose(am15.n_cables) + ws.MAP_OVERHEAD_BYTES
    assert est.fits and est.memory >= n * per_pose and est.seconds > 0
    assert ws.map_estimate(am15, n, objectives=3, available=2**40).memory > est.memory
    assert not ws.map_estimate(am15, 5 * 10**7, available=16 * 10**9).fits  # the old cap: ~30 GB
    monkeypatch.setattr(engine.resources, "available_memory", lambda: 10**6)
    with pytest.raises(ValueError, match="refused before starting"):
        ws.statics_map(am15, np.zeros((10, 3)), chunk=CHUNK, progress=False)


# ------------------------------------------------------------------------------- the map CLI, end to end


def cli_map(out: Path, grid: str = "17,17", plane: str = "1") -> list[str]:
    return ["map", "--robot", "am15", "--grid", grid, "--plane", plane, "--out", str(out), "--no-progress",
            "--chunk", str(CHUNK), "--no-figures"]


def test_cli_map_over_bad_chunks_and_stopped_runs(tmp_path, monkeypatch, capsys):
    """A stopped run writes no map.npz / summary.json; chunk files of other poses (checksums recorded
    too) are computed again on resume, with a warning; the map and summary are the uninterrupted ones."""
    out = tmp_path / "m"
    real = ws.statics_chunk
    calls = []

    def stop_second(*a, **k):
        if len(calls) == 1:
            raise Interrupted
        calls.append(1)
        return real(*a, **k)

    monkeypatch.setattr(ws, "statics_chunk", stop_second)
    with pytest.raises(Interrupted):
        main(cli_map(out))
    assert (out / "chunks" / "chunk_00000.npz").exists()
    assert not (out / "map.npz").exists() and not (out / "summary.json").exists()
    monkeypatch.setattr(ws, "statics_chunk", real)
    assert main(cli_map(out)) == 0
    summary = json.loads((out / "summary.json").read_text())
    with np.load(out / "map.npz") as z:
        ref = {k: z[k] for k in z.files}
    assert summary["n_poses"] == 289 and summary["n_accessible"] == int(ref["accessible"].sum()) > 0
    c0, c1 = out / "chunks" / "chunk_00000.npz", out / "chunks" / "chunk_00001.npz"
    a, b = c0.read_bytes(), c1.read_bytes()
    c0.write_bytes(b)
    c1.write_bytes(a)
    record(out, c0.name, b)
    record(out, c1.name, a)
    capsys.readouterr()
    assert main(cli_map(out)) == 0
    err = capsys.readouterr().err
    assert "chunk_00000.npz: computing this chunk again" in err and "chunk_00001.npz: computing" in err
    assert json.loads((out / "summary.json").read_text()) == summary
    with np.load(out / "map.npz") as z:
        for k in ref:
            np.testing.assert_array_equal(z[k], ref[k], err_msg=k)
    assert not list(out.rglob(f"*{engine.TMP_MARK}*"))


def test_cli_map_with_no_accessible_pose(tmp_path, capsys):
    """2 x 2 poses at the frame's corners: none accessible. The map and a summary saying 0 accessible are
    written, the figures skipped with a warning; exit status 1 with a message."""
    out = tmp_path / "m"
    argv = ["map", "--robot", "am15", "--grid", "2,2", "--plane", "1", "--out", str(out), "--no-progress",
            "--chunk", str(CHUNK)]
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert "map of 4 poses: about" in err  # the estimate, at INFO level
    assert "no accessible pose with a finite dp_n_mm: no dp_n_mm figures" in err
    assert "no pose of the grid is accessible" in err
    s = json.loads((out / "summary.json").read_text())
    assert s["n_poses"] == 4 and s["n_accessible"] == 0 and s["accessible_fraction"] == 0
    assert s["figures"] == [] and "dp_n_mm" not in s
    assert not list(out.glob("*.png"))
    with np.load(out / "map.npz") as z:
        assert not z["accessible"].any() and np.isnan(z["dp_n_mm"]).all()


def test_write_errors_name_the_file_not_the_temporary(tmp_path, monkeypatch):
    """A full disk or a too-large file ("[Errno 27] File too large" in the audit, without a path) and a
    directory that cannot be written name the file asked for, never the temporary file beside it."""
    import errno
    import os

    target = tmp_path / "robot.toml"

    def full(fd):
        raise OSError(errno.EFBIG, os.strerror(errno.EFBIG))

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(OSError, match="cannot write .*robot.toml: File too large") as e:
        engine.write_atomic(target, b"x")
    assert engine.TMP_MARK not in str(e.value) and not list(tmp_path.iterdir())
    monkeypatch.undo()
    with pytest.raises(OSError, match="cannot write .*missing.*robot.toml") as e:
        engine.write_atomic(tmp_path / "missing" / "robot.toml", b"x")
    assert engine.TMP_MARK not in str(e.value)
