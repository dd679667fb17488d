"""Sweeps on a real `dask.distributed` cluster (issue 21): a `LocalCluster` of 2 worker processes with its
scheduler (`engine.executors.DaskExecutor`, no mocks), against the same sweep in this process.

- the statics map of `am15` from the cluster equals the in-process map bit for bit (every field), through
  the Python API, `cdpr-jax map --scheduler` and `cdpr-jax map --dask-workers 1` (its own LocalCluster,
  on 127.0.0.1, its address printed);
- a worker process killed by its pid mid-sweep (SIGKILL, while it runs a chunk): the map is still the
  in-process one (the scheduler runs the chunk again elsewhere);
- the client killed mid-sweep (a subprocess, SIGKILL): a second client into its directory is refused while
  it runs (`DirectoryBusy`, its pid); the rerun resumes from the manifest, the chunks recorded there not
  computed again (their files untouched: same inode and mtime), a damaged one computed again, and the map
  is the in-process one;
- a worker whose package differs from the client's (`cache.source_digest`, simulated by another digest
  on the client's side) is refused with a `ClusterError` naming it, before the sweep and inside a task;
  a worker that cannot import the package (hidden from it by a preload script) too.

The in-process map runs FIRST, in the same persistent cache, so that the workers load its programs (one
program: `statics_chunk` at `engine.SMALL` rows) instead of compiling them; the slow sweeps sleep in
their compute so that the kills land mid-sweep."""

from __future__ import annotations

import importlib.util
import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import threading
import time

import numpy as np
import pytest

from cdpr_jax import engine
from cdpr_jax.accuracy import maps as ws
from cdpr_jax.cli import main
from cdpr_jax.engine import cache
from cdpr_jax.engine.executors import ClusterError, DaskExecutor

CHUNK = engine.SMALL
SHAPE = (7, 7, 18)  # 882 poses: 4 chunks of CHUNK rows (the last 114)
SLOW_CHUNK = CHUNK // 2  # the slow sweeps: 7 chunks, each padded to the one program
DELAY_S = 0.8


@pytest.fixture(scope="module")
def grid(am15):
    return ws.box_grid(ws.frame_bounds(am15), SHAPE)


@pytest.fixture(scope="module")
def local(am15, grid):
    """The in-process map (first: its program goes to the persistent cache the workers read)."""
    return ws.statics_map(am15, grid, chunk=CHUNK, progress=False)


@pytest.fixture(scope="module")
def cluster(local):
    with DaskExecutor(n_workers=2, show=False) as ex:
        reports = ex.check_workers()
        assert len(reports) == 2 and all(r["cache_dir"] == str(cache.cache_dir()) for r in reports.values())
        assert {r["pid"] for r in reports.values()}.isdisjoint({os.getpid()})
        yield ex


def assert_same(a: dict, b: dict) -> None:
    assert sorted(a) == sorted(b)
    for name in a:
        assert a[name].dtype == b[name].dtype, name
        assert np.array_equal(a[name], b[name], equal_nan=True), f"{name} differs"


def slow(robot, delay=DELAY_S):
    """`statics_chunk` that takes `delay` seconds more (pickled by value for the workers)."""

    def compute(pts):
        time.sleep(delay)
        return ws.statics_chunk(robot, pts, chunk=CHUNK)

    return compute


def test_cluster_map_equals_local_bit_for_bit(am15, grid, local, cluster, tmp_path):
    res = ws.statics_map(am15, grid, chunk=CHUNK, progress=False, out_dir=tmp_path, executor=cluster)
    assert_same(res, local)
    assert len(json.loads((tmp_path / "manifest.json").read_text())["chunks"]) == 4
    # the record on disk is the in-process one: a local rerun loads every chunk, computing none
    again = engine.run_chunked(_refuse, grid, out_dir=tmp_path, chunk=CHUNK, progress=False,
                               points_field="p_ini", key=_map_key(am15))
    assert_same(again, local)


def _refuse(pts):
    raise AssertionError("a chunk on disk was computed again")


def _map_key(robot) -> dict:
    return {"robot": engine.digest(robot), "dead_length": robot.dead_length}


def test_worker_killed_mid_sweep(am15, grid, local, cluster, tmp_path):
    """SIGKILL to a worker while it runs a chunk, from a thread, once the first chunk is on disk."""
    client, pids = cluster.client, cluster.worker_pids()
    killed: list[int] = []

    def killer():
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not killed:
            if any((tmp_path / "chunks").glob("chunk_*.npz")):
                busy = [a for a, keys in client.processing().items() if keys and a in pids]
                if busy:
                    os.kill(pids[busy[0]], signal.SIGKILL)
                    killed.append(pids[busy[0]])
            time.sleep(0.02)

    t = threading.Thread(target=killer)
    t.start()
    res = engine.run_chunked(slow(am15), grid, out_dir=tmp_path, chunk=SLOW_CHUNK, progress=False,
                             points_field="p_ini", executor=cluster)
    t.join()
    assert killed, "no worker was killed mid-sweep"
    with pytest.raises(ProcessLookupError):
        os.kill(killed[0], 0)
    assert_same(res, local)


CLIENT = """
import sys, time
import cdpr_jax as cj
from cdpr_jax import engine
from cdpr_jax.accuracy import maps as ws
from cdpr_jax.engine import io

io.MANIFEST_FLUSH_S = 0.0  # the manifest after every chunk: the test kills this client mid-sweep
robot = cj.load_robot("am15").robot

def compute(pts):
    time.sleep({delay})
    return ws.statics_chunk(robot, pts, chunk={chunk})

grid = ws.box_grid(ws.frame_bounds(robot), {shape})
with cj.DaskExecutor(sys.argv[1], show=False) as ex:
    engine.run_chunked(compute, grid, out_dir=sys.argv[2], chunk={slow_chunk}, progress=False,
                       points_field="p_ini", executor=ex, key={{"test": "client killed"}})
print("finished")
"""


def test_client_killed_rerun_resumes(am15, grid, local, cluster, tmp_path):
    out = tmp_path / "out"
    script = tmp_path / "client.py"
    script.write_text(textwrap.dedent(CLIENT).format(delay=DELAY_S, chunk=CHUNK, shape=SHAPE,
                                                      slow_chunk=SLOW_CHUNK))
    proc = subprocess.Popen([sys.executable, str(script), cluster.client.scheduler.address, str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    manifest, recorded = out / "manifest.json", {}
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                recorded = json.loads(manifest.read_text())["chunks"]
            except (OSError, ValueError, KeyError):
                recorded = {}
            if len(recorded) >= 2:
                break
            time.sleep(0.02)
        assert len(recorded) >= 2, f"the client recorded no chunk: {proc.communicate(timeout=30)}"
        # a second client into the directory is refused while the first one holds it
        with pytest.raises(engine.DirectoryBusy, match=f"pid {proc.pid}"):
            engine.run_chunked(_refuse, grid, out_dir=out, chunk=SLOW_CHUNK, progress=False,
                               points_field="p_ini", executor=cluster, key={"test": "client killed"})
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    recorded = json.loads(manifest.read_text())["chunks"]
    n_chunks = -(-len(grid) // SLOW_CHUNK)
    assert 2 <= len(recorded) < n_chunks, f"killed too late: {len(recorded)} of {n_chunks} chunks recorded"
    files = {name: (out / "chunks" / name).stat() for name in recorded}
    damaged = sorted(recorded)[0]
    path = out / "chunks" / damaged
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))
    stamp = {name: (s.st_ino, s.st_mtime_ns) for name, s in files.items() if name != damaged}
    res = engine.run_chunked(lambda pts: ws.statics_chunk(am15, pts, chunk=CHUNK), grid, out_dir=out,
                             chunk=SLOW_CHUNK, progress=False, points_field="p_ini", executor=cluster,
                             key={"test": "client killed"})
    assert_same(res, local)
    for name, (ino, mtime) in stamp.items():
        s = (out / "chunks" / name).stat()
        assert (s.st_ino, s.st_mtime_ns) == (ino, mtime), f"{name} was computed again"
    assert (out / "chunks" / damaged).stat().st_ino != files[damaged].st_ino, "the damaged chunk was kept"
    assert len(json.loads(manifest.read_text())["chunks"]) == n_chunks


def test_worker_with_another_package_is_refused(am15, grid, cluster, tmp_path, monkeypatch):
    with pytest.raises(ClusterError, match=r"2 worker\(s\) of tcp://127\.0\.0\.1:\d+ run another cdpr-jax"):
        cluster.check_workers(expected="0" * 20)
    # in the task too (a worker that joined after the check): the client's digest "changed"
    monkeypatch.setattr(cache, "source_digest", lambda: "0" * 20)
    with pytest.raises(ClusterError, match=r"chunk 0: a worker cannot compute it: .*not the client's"):
        ws.statics_map(am15, grid[:CHUNK], chunk=CHUNK, progress=False, executor=cluster)


def test_worker_without_the_package_is_refused(tmp_path):
    """A worker that cannot import `cdpr_jax` (hidden by a preload script run at the worker's start)."""
    hide = tmp_path / "hide_cdpr_jax.py"
    hide.write_text("import sys\nsys.modules['cdpr_jax'] = None\n")
    with DaskExecutor(n_workers=1, show=False, preload=[str(hide)]) as ex:
        with pytest.raises(ClusterError, match=r"cannot import cdpr_jax \(.*Error.*\): install the same"):
            ex.check_workers()


def test_cli_map_on_the_cluster(local, cluster, tmp_path, capsys):
    address = cluster.client.scheduler.address
    grid_arg = ",".join(map(str, SHAPE))
    args = ["map", "--robot", "am15", "--grid", grid_arg, "--chunk", str(CHUNK), "--no-figures",
            "--no-progress", "-q"]
    assert main([*args, "--out", str(tmp_path / "dask"), "--scheduler", address]) == 0
    with np.load(tmp_path / "dask" / "map.npz") as z:
        res = {name: z[name] for name in local}
    assert_same(res, local)
    capsys.readouterr()
    # --dask-workers: a LocalCluster of its own, its address (and dashboard, with bokeh) printed
    assert main([*args[:-1], "--out", str(tmp_path / "local"), "--dask-workers", "1"]) == 0
    err = capsys.readouterr().err
    assert re.search(r"dask cluster tcp://127\.0\.0\.1:\d+: 1 workers", err), err
    if importlib.util.find_spec("bokeh") is not None:
        assert "dashboard http://127.0.0.1:" in err
    with np.load(tmp_path / "local" / "map.npz") as z:
        assert_same({name: z[name] for name in local}, local)
    assert main([*args, "--out", str(tmp_path / "bad"), "--scheduler", "localhost:8786"]) == 2
    assert "expected tcp://HOST:PORT" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([*args, "--scheduler", address, "--dask-workers", "2"])
