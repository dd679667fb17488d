"""Workspace error maps (accuracy paper, Sec. 4.1): grids, the accessible static workspace, `Delta p_n`.

This file owns the batch drivers around `cdpr_jax.statics`: pose grids (3-D boxes, horizontal planes,
trajectories), the accessible static workspace mask (tension window, pulley limits, inside the frame) and
the map `Delta p_n = p(L_T(p_ini), E_nom) - p_ini`, computed chunk by chunk. Every chunk is one jitted,
vmapped call whose pose batch is sharded over all local devices (a 1-D `jax.sharding.Mesh` over the batch
axis; with `jax.distributed` the mesh spans every process), and is written to disk as soon as it is done,
so that a rerun with the same arguments resumes where an interrupted one stopped.

`run_chunked` is the one chunk/resume/progress engine; `statics_map` plugs the statics into it (the
worst-case maps of `cdpr_jax.uncertainty` plug in the same way).
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from .robot import Robot
from .statics import STATUS, direct_geometry, inverse_geometry

NOT_COMPUTED = -1  # DGM status of a pose outside the accessible workspace (the DGM is not run there)


# ----------------------------------------------------------------------------------------------------------
# pose sets


def box_grid(bounds: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """`(N, 3)` poses of a regular grid over `bounds = [[x0, x1], [y0, y1], [z0, z1]]`, `shape = (nx, ny, nz)`
    (C order, `z` fastest). An axis with one point sits at the middle of its bounds."""
    bounds = np.asarray(bounds, dtype=float)
    axes = [
        np.linspace(lo, hi, n) if n > 1 else np.array([0.5 * (lo + hi)])
        for (lo, hi), n in zip(bounds, shape, strict=True)
    ]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def plane_grid(bounds: np.ndarray, shape: tuple[int, int], z: float) -> np.ndarray:
    """`(nx * ny, 3)` poses of a horizontal plane at height `z`."""
    b = np.asarray(bounds, dtype=float).copy()
    b[2] = (z, z)
    return box_grid(b, (shape[0], shape[1], 1))


def frame_bounds(robot: Robot, margin: float = 0.0) -> np.ndarray:
    """The robot's frame box `[[x0, x1], [y0, y1], [z0, z1]]`, shrunk by `margin` (m) on every side."""
    lo, hi = np.asarray(robot.frame_min) + margin, np.asarray(robot.frame_max) - margin
    return np.stack([lo, hi], axis=-1)


# ----------------------------------------------------------------------------------------------------------
# devices


def batch_sharding():
    """`NamedSharding` of a 1-D mesh over every device (all processes), or None with a single device."""
    devices = jax.devices()
    if len(devices) == 1:
        return None
    mesh = jax.sharding.Mesh(np.array(devices), ("batch",))
    return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))


def device_map(fn: Callable, *arrays: np.ndarray, sharding=None):
    """Apply the jitted batch function `fn` to host arrays whose leading axis is the batch, sharded.

    The batch is padded (by repeating its first row) to a multiple of the device count; outputs are
    gathered back to host numpy and cut to the input length.
    """
    n = arrays[0].shape[0]
    if sharding is None:
        out = fn(*(jnp.asarray(a) for a in arrays))
        return jax.tree_util.tree_map(np.asarray, out)
    n_dev = sharding.mesh.devices.size
    n_pad = -(-n // n_dev) * n_dev
    padded = [np.concatenate([a, np.repeat(a[:1], n_pad - n, axis=0)]) if n_pad > n else a for a in arrays]
    dev = [jax.make_array_from_callback(a.shape, sharding, lambda idx, a=a: a[idx]) for a in padded]
    out = fn(*dev)
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        out = multihost_utils.process_allgather(out, tiled=True)
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[:n], out)


# ----------------------------------------------------------------------------------------------------------
# chunk engine


def _digest(obj) -> str:
    h = hashlib.sha256()
    for leaf in jax.tree_util.tree_leaves(obj):
        a = np.asarray(leaf)
        h.update(str((a.dtype, a.shape)).encode())
        h.update(np.ascontiguousarray(a).tobytes())
    h.update(str(jax.tree_util.tree_structure(obj)).encode())
    return h.hexdigest()[:16]


def run_chunked(
    compute: Callable[[np.ndarray], dict[str, np.ndarray]],
    points: np.ndarray,
    *,
    out_dir: Path | str | None = None,
    key: dict | None = None,
    chunk: int = 4096,
    progress: bool = True,
    desc: str = "poses",
) -> dict[str, np.ndarray]:
    """Run `compute` (host `(n, 3)` poses -> dict of arrays with leading axis `n`) over `points` in chunks.

    With `out_dir`, chunk `k` is written to `out_dir/chunks/chunk_<k>.npz` as soon as it is computed
    (atomically), and a chunk already there is loaded instead of recomputed: a rerun with the same
    arguments resumes. `key` (any JSON-able description of the arguments, plus a digest of `points`)
    goes to `out_dir/manifest.json`; a directory holding a map made with other arguments is refused.
    """
    from tqdm import tqdm  # the text bar: tqdm.auto would need ipywidgets in notebooks (else it warns)

    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise ValueError(f"points: expected a non-empty (N, 3) array, got shape {points.shape}")
    if chunk < 1:
        raise ValueError(f"chunk: must be >= 1, got {chunk}")
    n = len(points)
    starts = list(range(0, n, chunk))
    chunk_dir = None
    if out_dir is not None:
        out_dir = Path(out_dir)
        chunk_dir = out_dir / "chunks"
        chunk_dir.mkdir(parents=True, exist_ok=True)
        manifest = {"key": key or {}, "points": _digest(points), "n": n, "chunk": chunk}
        mpath = out_dir / "manifest.json"
        if mpath.exists():
            old = json.loads(mpath.read_text())
            if old != manifest:
                raise ValueError(
                    f"{out_dir}: holds a map made with other arguments ({mpath}); use another --out "
                    "or delete that directory"
                )
        elif jax.process_index() == 0:
            mpath.write_text(json.dumps(manifest, indent=1))
    parts: list[dict[str, np.ndarray]] = []
    bar = tqdm(total=n, desc=desc, unit="pose", disable=not progress, smoothing=0.1)
    for k, s in enumerate(starts):
        pts = points[s : s + chunk]
        path = chunk_dir / f"chunk_{k:05d}.npz" if chunk_dir is not None else None
        if path is not None and path.exists():
            with np.load(path) as z:
                part = {name: z[name] for name in z.files}
        else:
            part = compute(pts)
            if path is not None and jax.process_index() == 0:
                tmp = path.with_suffix(".tmp.npz")
                np.savez(tmp, **part)
                os.replace(tmp, path)
        parts.append(part)
        bar.update(len(pts))
    bar.close()
    return {name: np.concatenate([p[name] for p in parts]) for name in parts[0]}


# ----------------------------------------------------------------------------------------------------------
# statics map


@lru_cache(maxsize=16)
def _batched(kind: str, max_steps: int = 32, solver: str = "newton"):
    if kind == "igm":
        return jax.jit(jax.vmap(inverse_geometry, in_axes=(None, 0)))

    def dgm(robot, L, E, g):
        return direct_geometry(robot, L, E, g, max_steps=max_steps, solver=solver)

    return jax.jit(jax.vmap(dgm, in_axes=(None, 0, 0, 0)))


FAST_STEPS = 6  # Newton steps of the first pass (converged poses need 4-6 from the inverse model's start)


def direct_batch(robot: Robot, lengths: np.ndarray, E: np.ndarray, guess, *, sharding=None, bucket: int = 0):
    """`direct_geometry` over a batch (host arrays), in two passes so that a few hard poses do not hold the
    whole vmapped batch in lockstep: every pose with Newton and `FAST_STEPS` (6) steps, then the poses that
    did not converge again with the robust Dogleg solver (128 steps; a small batch)."""
    n_dev = 1 if sharding is None else sharding.mesh.devices.size
    flat, tree = jax.tree_util.tree_flatten(guess)

    def run(idx, steps, size, solver="newton"):
        size = -(-size // n_dev) * n_dev
        take = np.concatenate([idx, np.repeat(idx[:1], max(size - len(idx), 0))])
        fn = _batched("dgm", steps, solver)
        leaves = [np.asarray(x)[take] for x in flat]
        out = device_map(
            lambda L, Eb, *lv: fn(robot, L, Eb, jax.tree_util.tree_unflatten(tree, lv)),
            lengths[take],
            E[take],
            *leaves,
            sharding=sharding,
        )
        return jax.tree_util.tree_map(lambda x: np.asarray(x)[: len(idx)], out)

    n = len(lengths)
    out = run(np.arange(n), FAST_STEPS, _buckets(n, max(bucket, n), n_dev))
    again = np.flatnonzero(out.status == 1)
    if len(again):
        retry = run(
            again, 32, max(8, 1 << (len(again) - 1).bit_length()), "dogleg"
        )  # powers of 2: few compiles
        out = jax.tree_util.tree_map(lambda a, b: _put(a, again, b), out, retry)
    return out


def _put(a, idx, b):
    a = np.array(a)
    a[idx] = b
    return a


def _buckets(n: int, chunk: int, n_dev: int) -> int:
    """Smallest of `chunk, chunk/2, chunk/4, chunk/8` (device multiples) holding `n`: few compiles."""
    size = chunk
    while size // 2 >= n and size // 2 >= max(chunk // 8, 1):
        size //= 2
    return -(-size // n_dev) * n_dev


def statics_chunk(robot: Robot, pts: np.ndarray, E: np.ndarray | None = None, *, chunk: int | None = None):
    """IGM at every pose of `pts`, then the DGM (`E`, default `robot.E`) on the accessible ones.

    Returns a dict of host arrays (leading axis `len(pts)`); DGM fields are NaN and `dgm_status` is
    `NOT_COMPUTED` outside the accessible workspace.
    """
    return statics_chunk_with_inverse(robot, pts, E, chunk=chunk)[0]


def statics_chunk_with_inverse(robot: Robot, pts: np.ndarray, E=None, *, chunk: int | None = None):
    """`(statics_chunk(...), inv)`: also the `InverseGeometry` of every pose (host arrays), for callers that
    go on from the IGM (the worst-case search)."""
    sharding = batch_sharding()
    n = len(pts)
    igm_fn = _batched("igm")
    inv = device_map(lambda P: igm_fn(robot, P), pts, sharding=sharding)
    acc = np.asarray(inv.accessible)
    m = robot.n_cables
    res = {
        "p_ini": pts,
        "accessible": acc,
        "feasible": np.asarray(inv.feasible),
        "igm_status": np.asarray(inv.status),
        "lengths": inv.lengths,
        "tension_igm": inv.tension,
        "alpha": inv.alpha,
        "beta": inv.beta,
        "f_c": inv.f_c,
        "f_p": inv.f_p,
        "p": np.full((n, 3), np.nan),
        "tension": np.full((n, m), np.nan),
        "dgm_status": np.full(n, NOT_COMPUTED, dtype=np.int32),
        "iterations": np.zeros(n, dtype=np.int32),
        "residual": np.full(n, np.nan),
    }
    idx = np.flatnonzero(acc)
    if len(idx):
        guess = jax.tree_util.tree_map(lambda x: np.asarray(x)[idx], inv)
        E_b = np.broadcast_to(np.asarray(robot.E if E is None else E, dtype=float), (len(idx), m)).copy()
        out = direct_batch(robot, guess.lengths, E_b, guess, sharding=sharding, bucket=chunk or n)
        res["p"][idx] = out.p
        res["tension"][idx] = out.tension
        res["dgm_status"][idx] = out.status
        res["iterations"][idx] = out.iterations
        res["residual"][idx] = out.residual
    res["dp_n"] = res["p"] - pts
    res["dp_n_mm"] = 1e3 * np.linalg.norm(res["dp_n"], axis=-1)
    return res, inv


def statics_map(
    robot: Robot,
    points: np.ndarray,
    *,
    out_dir: Path | str | None = None,
    key: dict | None = None,
    chunk: int = 4096,
    progress: bool = True,
) -> dict[str, np.ndarray]:
    """`Delta p_n` and the accessible static workspace over `points` (chunked, resumable, sharded)."""
    key = {"robot": _digest(robot), "dead_length": robot.dead_length, **(key or {})}
    return run_chunked(
        lambda pts: statics_chunk(robot, pts, chunk=chunk),
        points,
        out_dir=out_dir,
        key=key,
        chunk=chunk,
        progress=progress,
        desc="statics",
    )


def summarise_map(res: dict[str, np.ndarray]) -> dict:
    """min / max / median `dp_n_mm` over the accessible poses, feasible fraction, solver failures."""
    acc = res["accessible"]
    st = res["dgm_status"]
    ok = acc & (st != 1) & np.isfinite(res["dp_n_mm"])
    d = res["dp_n_mm"][ok]
    out = {
        "n_poses": int(len(acc)),
        "accessible_fraction": float(np.mean(acc)),
        "feasible_fraction": float(np.mean(res["feasible"])),
        "solver_failures": int(np.sum(acc & (st == 1))),
        "dgm_status_counts": {STATUS[s]: int(np.sum(acc & (st == s))) for s in range(len(STATUS))},
    }
    if len(d):
        pts = res["p_ini"][ok]
        out["dp_n_mm"] = {
            "min": float(d.min()),
            "max": float(d.max()),
            "median": float(np.median(d)),
            "argmin_m": pts[np.argmin(d)].tolist(),
            "argmax_m": pts[np.argmax(d)].tolist(),
        }
    return out
