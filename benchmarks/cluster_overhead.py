"""The per-chunk overhead of the dask executor (`engine.executors.DaskExecutor`) against the in-process one
(`InProcess`, the default), on the same machine, and from the measured per-chunk times an estimate of the
wall time of a 1e9-pose orientation workspace on 8 and on 64 workers.

Two sweeps, each at `--chunk` poses a chunk (default 1e4) over `--chunks` chunks (default 12), both into a
fresh output directory (chunk files, checksums, manifest: the record a long sweep keeps):

- `statics_am15`: `accuracy.maps.statics_map` of am15 over a box grid of its frame;
- `orientation_cogiro`: `accuracy.maps.orientation_workspace` of cogiro, 5 orientations a side (125 a
  position) of +-10 deg, a chunk of `--chunk` poses (`chunk // 125` positions).

For each: a warm-up sweep (the programs compiled, or loaded from the persistent cache, in this process and
in every worker), then the timed sweep:

- `in_process_s_per_chunk`: wall time / chunks of the sweep in this process;
- `dask1_s_per_chunk`: the same through a `LocalCluster` of ONE worker process (one chunk at a time, as
  in-process): `overhead_1_worker_pct = dask1 / in_process - 1`, the executor's cost at equal
  parallelism (scheduling, pickling, transfer, the client's checks and writes); `dask1_task_s` the
  mean time a task computed on the worker (what is left is the executor's);
- `dask2_s_per_chunk`: wall / chunks through a `LocalCluster` of 2 worker processes (the issue's setting:
  the 2 cores of this machine shared by 2 workers); `task_s`: the mean compute time of a task on a
  worker (dask's task stream), `dispatch_s_per_chunk = 2 * dask2_s_per_chunk - task_s` (a
  worker's time per chunk spent on anything but computing it) and `overhead_2_workers_pct` its share of
  `in_process_s_per_chunk`; `speedup_2_workers = in_process / dask2`;
- `client_save_s`: the client's own serial work per chunk (the chunk's `.npz` bytes, their sha256, the
  atomic write with fsync), which bounds the chunks per second a single client can record.

The estimate (`estimate_1e9`): a 1e9-pose orientation workspace is `1e9 / chunk` chunks; on `W` workers
(one core each, like these) `wall ~ chunks * (task_s + dispatch_s) / W`, but never below the client's
serial `chunks * client_save_s`, plus a start (the cluster, each worker importing the package and loading
its programs: measured here as the cluster's start plus the warm-up sweep's time beyond the timed one's).

The machine is shared: the load average at the start and at the end is stored with the results; read the
percentages with it.

Usage: python benchmarks/cluster_overhead.py [--quick] [--chunk 10000] [--chunks 12] [--json PATH].
Results: `benchmarks/results/cluster_overhead-<UTC timestamp>.json` (and `cluster_overhead-latest.json`;
`--quick`: 2000-pose chunks, 6 of them, `cluster_overhead-quick-<stamp>.json`).
"""

from __future__ import annotations

import argparse
import io
import math
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import add_json_argument, finish, load_average  # noqa: E402

ORIENTATION_HALF_DEG = (10.0, 10.0, 10.0)
ORIENTATION_N = 5
TARGET_POSES = 1e9
WORKERS = (8, 64)


def sweeps(chunk: int, n_chunks: int):
    """`name -> (run(executor, out_dir), poses per chunk)` of the two sweeps."""
    import cdpr_jax as cj
    from cdpr_jax.accuracy import maps

    am15 = cj.load_robot("am15").robot
    n = chunk * n_chunks
    side = math.ceil(n ** (1 / 3))
    grid = maps.box_grid(maps.frame_bounds(am15, 0.5), (side, side, side))[:n]

    def statics(executor, out):
        return maps.statics_map(am15, grid, chunk=chunk, out_dir=out, progress=False, executor=executor)

    cogiro = cj.load_robot("cogiro").robot
    k = ORIENTATION_N**3
    positions = (chunk // k) * n_chunks
    side = math.ceil(positions ** (1 / 3))
    pos = maps.box_grid(maps.frame_bounds(cogiro, 1.0), (side, side, side))[:positions]

    def orientation(executor, out):
        return maps.orientation_workspace(cogiro, pos, ORIENTATION_HALF_DEG, n=ORIENTATION_N, chunk=chunk,
                                          out_dir=out, progress=False, executor=executor)

    return {"statics_am15": (statics, chunk), "orientation_cogiro": (orientation, (chunk // k) * k)}


def timed(run, executor, tmp: Path, tag: str) -> tuple[float, dict]:
    t0 = time.perf_counter()
    res = run(executor, tmp / tag)
    return time.perf_counter() - t0, res


def client_save_s(res: dict, rows: int, tmp: Path, repeat: int = 5) -> float:
    """The client's serial work to record one chunk of `rows` rows of `res`: its npz bytes, sha256, the
    atomic write (fsync), best of `repeat`."""
    import hashlib

    from cdpr_jax.engine import write_atomic

    n = len(res["p_ini"])
    part = {name: a[:rows] for name, a in res.items() if len(a) == n}
    best = math.inf
    for i in range(repeat):
        t0 = time.perf_counter()
        buf = io.BytesIO()
        np.savez(buf, **part)
        data = buf.getvalue()
        hashlib.sha256(data).hexdigest()
        write_atomic(tmp / f"save_{i}.npz", data)
        best = min(best, time.perf_counter() - t0)
    return best


def on_cluster(run, n_workers: int, tmp: Path, tag: str) -> dict:
    """Warm-up then timed sweep through a fresh `LocalCluster` of `n_workers` processes; the task stream's
    compute times of the timed sweep."""
    from distributed import get_task_stream

    from cdpr_jax.engine.executors import DaskExecutor

    t0 = time.perf_counter()
    with DaskExecutor(n_workers=n_workers, show=False) as ex:
        ex.check_workers()
        start_s = time.perf_counter() - t0
        warm_s, _ = timed(run, ex, tmp, f"{tag}-warm")
        with get_task_stream(ex.client) as ts:
            wall, res = timed(run, ex, tmp, tag)
        tasks = [sum(s["stop"] - s["start"] for s in t["startstops"] if s["action"] == "compute")
                 for t in ts.data if str(t["key"]).startswith("cdpr-chunk-")]
    return {"start_s": start_s, "warm_s": warm_s, "wall_s": wall, "task_s": tasks, "res": res}


def case(name: str, run, poses_per_chunk: int, n_chunks: int, tmp: Path) -> dict:
    from cdpr_jax.engine.executors import InProcess

    print(f"{name}: {n_chunks} chunks of {poses_per_chunk} poses", flush=True)
    first_s, _ = timed(run, InProcess(), tmp, f"{name}-inproc-warm")
    wall_in, res_in = timed(run, InProcess(), tmp, f"{name}-inproc")
    one = on_cluster(run, 1, tmp, f"{name}-dask1")
    two = on_cluster(run, 2, tmp, f"{name}-dask2")
    same = all(np.array_equal(res_in[k], two["res"][k], equal_nan=True) for k in res_in)
    t_in, t1, t2 = wall_in / n_chunks, one["wall_s"] / n_chunks, two["wall_s"] / n_chunks
    # means, not medians: a chunk of inaccessible poses skips the direct solve (a skewed distribution)
    task = float(np.mean(two["task_s"])) if two["task_s"] else math.nan
    dispatch = 2 * t2 - task
    rows = len(res_in["p_ini"]) // n_chunks
    out = {
        "name": name, "chunks": n_chunks, "poses_per_chunk": poses_per_chunk,
        "in_process_first_s": first_s, "in_process_s_per_chunk": t_in,
        "dask1_s_per_chunk": t1, "overhead_1_worker_pct": 100 * (t1 / t_in - 1),
        "dask1_task_s": float(np.mean(one["task_s"])) if one["task_s"] else math.nan,
        "dask2_s_per_chunk": t2, "task_s": task,
        "task_s_median": float(np.median(two["task_s"])) if two["task_s"] else math.nan,
        "task_s_max": float(max(two["task_s"], default=math.nan)),
        "dispatch_s_per_chunk": dispatch, "overhead_2_workers_pct": 100 * dispatch / t_in,
        "speedup_2_workers": t_in / t2, "cluster_start_s": two["start_s"],
        "cluster_warm_sweep_s": two["warm_s"],
        "client_save_s": client_save_s(res_in, rows, tmp), "bit_for_bit": bool(same),
        "us_per_pose_in_process": 1e6 * t_in / poses_per_chunk,
    }
    print(f"  in-process {t_in:.3f} s/chunk; dask 1 worker {t1:.3f} s/chunk (task {out['dask1_task_s']:.3f} "
          f"s) "
          f"({out['overhead_1_worker_pct']:+.1f} %); dask 2 workers {t2:.3f} s/chunk (task {task:.3f} s, "
          f"dispatch {dispatch:.4f} s = "
          f"{out['overhead_2_workers_pct']:+.1f} % of a chunk, x{out['speedup_2_workers']:.2f}); client save "
          f"{out['client_save_s'] * 1e3:.1f} ms; bit for bit {same}", flush=True)
    return out


def estimate(c: dict) -> dict:
    """Wall time of `TARGET_POSES` poses of the orientation workspace on `WORKERS` workers from case `c`."""
    chunks = TARGET_POSES / c["poses_per_chunk"]
    per_chunk = c["task_s"] + max(c["dispatch_s_per_chunk"], 0.0)
    # the start: the cluster, and each worker's first chunks loading its programs (the warm-up sweep's
    # time beyond the timed one's)
    warm_up = max(c["cluster_warm_sweep_s"] - c["dask2_s_per_chunk"] * c["chunks"], 0.0)
    out = {"poses": TARGET_POSES, "chunks": chunks, "worker_s_per_chunk": per_chunk,
           "client_bound_s": chunks * c["client_save_s"], "start_s": c["cluster_start_s"] + warm_up}
    for w in WORKERS:
        wall = max(chunks * per_chunk / w, out["client_bound_s"]) + out["start_s"]
        out[f"wall_h_{w}_workers"] = wall / 3600
    out["wall_h_in_process"] = chunks * c["in_process_s_per_chunk"] / 3600
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="2000-pose chunks, 6 of them")
    ap.add_argument("--chunk", type=int, default=None, help="poses per chunk (default 10000)")
    ap.add_argument("--chunks", type=int, default=None, help="chunks per sweep (default 12)")
    add_json_argument(ap, "cluster_overhead")
    args = ap.parse_args()
    chunk = args.chunk or (2000 if args.quick else 10_000)
    n_chunks = args.chunks or (6 if args.quick else 12)
    load = load_average()
    cases = []
    with tempfile.TemporaryDirectory(prefix="cdpr-cluster-bench-") as tmp:
        for name, (run, per) in sweeps(chunk, n_chunks).items():
            cases.append(case(name, run, per, n_chunks, Path(tmp)))
    est = estimate(next(c for c in cases if c["name"] == "orientation_cogiro"))
    print(f"1e9-pose orientation workspace (cogiro, {ORIENTATION_N ** 3} orientations a position): "
          f"{est['chunks']:.3g} chunks of {cases[-1]['poses_per_chunk']} poses, "
          f"{est['worker_s_per_chunk']:.3f} s a chunk on a worker: about "
          + ", ".join(f"{est[f'wall_h_{w}_workers']:.3g} h on {w} workers" for w in WORKERS)
          + f" (one process: {est['wall_h_in_process']:.3g} h; the client alone needs "
          f"{est['client_bound_s'] / 3600:.3g} h to record the chunks)")
    return finish("cluster_overhead", args, load, cases, chunk=chunk, estimate_1e9=est)


if __name__ == "__main__":
    sys.exit(main())
