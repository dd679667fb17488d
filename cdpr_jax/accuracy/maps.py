"""Workspace error maps (accuracy paper, Sec. 4.1, Fig. 9-13): the maps layer.

This file owns the map drivers: pose grids (3-D boxes, horizontal planes), the accessible static workspace
mask (tension window, pulley limits, inside the frame), the map `Delta p_n = p(L_T(p_ini), E_nom) - p_ini`
(`statics_chunk`, `statics_map`) and the worst-case fields `Delta p_max`, `delta p`, `Delta p_z` min / max
(`worst_case_chunk`, `worst_case_map`), for the commanded lengths of the rigid inverse model (the paper's
maps) and / or the compensated ones (`compensation.compensate`, beyond the paper: its Sec. 5 claim that only
`delta p` remains; fields with `_comp`: `COMMANDED`, `commanded_field`), in one search over every
(objective, commanded, pose) row and compared by `summarise_compensation`. Every solve goes through the
batch engine (`cdpr_jax.engine`: buckets, sharding over every device, Newton then Dogleg on the poses that
failed), and every long sweep through `engine.run_chunked` (chunks on disk, checked on resume, one run per
directory, progress bar); a map too large for the memory is refused before it starts (`map_estimate`).
"""

from __future__ import annotations

import logging
import math
from pathlib import Path

import equinox as eqx
import jax
import numpy as np

from ..batch import compensate_batch, direct_batch, inverse_batch
from ..core.solvers import MAPS, Retry
from ..core.status import Status, counts, failed
from ..engine import SweepEstimate, cache, check_fits, digest, estimate_sweep, run_chunked, take_rows
from ..engine.executors import Executor
from ..model.pose import angles_from, rotation_vectors
from ..model.robot import Robot
from ..uncertainty import box as unc
from .search import DEFAULT, SearchSettings, worst_case_batch

__all__ = [
    "box_grid", "plane_grid", "frame_bounds", "statics_chunk", "statics_chunk_with_inverse", "statics_map",
    "worst_case_chunk", "worst_case_map", "summarise_map", "direct_batch", "run_chunked", "map_estimate",
    "map_bytes_per_pose", "grid_shape", "COMMANDED", "commanded_readings", "commanded_field",
    "compensated_commands", "compensated_equilibria", "run_map", "summarise_compensation",
    "orientation_samples", "orientation_chunk",
    "orientation_workspace", "summarise_orientation",
]

log = logging.getLogger(__name__)


# ----------------------------------------------------------------------------------------------------------
# pose sets


def box_grid(bounds: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """The poses of a regular grid over a box (C order, `z` fastest).

    Parameters:

    - `bounds`: `[[x0, x1], [y0, y1], [z0, z1]]` (m), finite, `x0 <= x1` and so on (e.g.
      `frame_bounds`).
    - `shape`: `(nx, ny, nz)`, integer counts >= 1; an axis with one point sits at the middle of its
      bounds.

    Returns:

    - `np.ndarray`: the poses (nx * ny * nz, 3), m. A bad `bounds` or `shape` raises `ValueError`."""
    bounds = np.asarray(bounds, dtype=float)
    if bounds.shape != (3, 2) or not np.all(np.isfinite(bounds)) or np.any(bounds[:, 0] > bounds[:, 1]):
        raise ValueError(f"box_grid: bounds must be finite [[x0, x1], [y0, y1], [z0, z1]] with x0 <= x1, "
                         f"y0 <= y1, z0 <= z1, got {bounds.tolist()}")
    shape = grid_shape(shape, 3)
    axes = [
        np.linspace(lo, hi, n) if n > 1 else np.array([0.5 * (lo + hi)])
        for (lo, hi), n in zip(bounds, shape, strict=True)
    ]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def plane_grid(bounds: np.ndarray, shape: tuple[int, int], z: float) -> np.ndarray:
    """The poses of a regular grid on a horizontal plane (`box_grid` with one point in `z`).

    Parameters:

    - `bounds`: `[[x0, x1], [y0, y1], [z0, z1]]` (m); its `z` row is replaced by `z`.
    - `shape`: `(nx, ny)`, integer counts >= 1.
    - `z`: the plane's height (m), finite (else `ValueError`).

    Returns:

    - `np.ndarray`: the poses (nx * ny, 3), m."""
    if not math.isfinite(z):
        raise ValueError(f"plane_grid: the height z must be finite, got {z}")
    nx, ny = grid_shape(shape, 2)
    b = np.asarray(bounds, dtype=float).copy()
    b[2] = (z, z)
    return box_grid(b, (nx, ny, 1))


def grid_shape(shape, n: int) -> tuple[int, ...]:
    """`shape` as `n` integer counts >= 1 (`ValueError` otherwise: no count is truncated or dropped)."""
    shape = tuple(shape)
    ok = len(shape) == n and all(
        isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)
        and math.isfinite(v) and v == int(v) and v >= 1
        for v in shape
    )
    if not ok:
        raise ValueError(f"grid shape: expected {n} integer counts >= 1, got {shape}")
    return tuple(int(v) for v in shape)


def frame_bounds(robot: Robot, margin: float = 0.0) -> np.ndarray:
    """The robot's frame box, for `box_grid` and `plane_grid`.

    Parameters:

    - `robot`: the `Robot` (its `frame_min`, `frame_max`).
    - `margin`: how much to shrink the box on every side (m; default 0).

    Returns:

    - `np.ndarray`: `[[x0, x1], [y0, y1], [z0, z1]]` (3, 2), m (not checked: a margin larger than half
      the frame gives `x0 > x1`, which `box_grid` refuses)."""
    lo, hi = np.asarray(robot.frame_min) + margin, np.asarray(robot.frame_max) - margin
    return np.stack([lo, hi], axis=-1)


CHUNK = 4096
"""Poses per call (and per saved chunk) of the maps by default (`--chunk`): a call of fewer poses pads to
the engine's ladder (`engine.bucket_size`), never to its own pose count."""


def statics_chunk(
    robot: Robot, pts: np.ndarray, E: np.ndarray | None = None, *, chunk: int | None = None,
    strategy: Retry = MAPS,
):
    """IGM at every pose of `pts`, then the DGM (`E`, default `robot.E`) on the accessible ones.

    Returns a dict of host arrays (leading axis `len(pts)`); DGM fields are NaN and `dgm_status` is
    `Status.NOT_COMPUTED` outside the accessible workspace.
    """
    return statics_chunk_with_inverse(robot, pts, E, chunk=chunk, strategy=strategy)[0]


def statics_chunk_with_inverse(
    robot: Robot, pts: np.ndarray, E=None, *, chunk: int | None = None, strategy: Retry = MAPS
):
    """`(statics_chunk(...), inv)`: also the `InverseGeometry` of every pose (host arrays), for callers that
    go on from the IGM (the worst-case search)."""
    n = len(pts)
    cap = chunk or CHUNK  # calls of at most `cap` rows: the engine picks the bucket from its ladder
    inv = inverse_batch(robot, pts, cap=cap)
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
        "dgm_status": np.full(n, Status.NOT_COMPUTED, dtype=np.int32),
        "iterations": np.zeros(n, dtype=np.int32),
        "residual": np.full(n, np.nan),
    }
    idx = np.flatnonzero(acc)
    if len(idx):
        guess = jax.tree_util.tree_map(lambda x: np.asarray(x)[idx], inv)
        E_b = np.broadcast_to(np.asarray(robot.E if E is None else E, dtype=float), (len(idx), m)).copy()
        out = direct_batch(robot, guess.lengths, E_b, guess, strategy=strategy, cap=cap)
        res["p"][idx] = out.p
        res["tension"][idx] = out.tension
        res["dgm_status"][idx] = out.status
        res["iterations"][idx] = out.iterations
        res["residual"][idx] = out.residual
    res["dp_n"] = res["p"] - pts[:, :3]
    res["dp_n_mm"] = 1e3 * np.linalg.norm(res["dp_n"], axis=-1)
    if robot.rigid_body:  # the orientation error dtheta_n, the angle of R_d^T R
        res["rotation"] = np.full((n, 3, 3), np.nan)
        if len(idx):
            res["rotation"][idx] = out.rotation
        res["dtheta_n_deg"] = np.degrees(angles_from(pts[:, 3:], res["rotation"]))
    return res, inv


def statics_map(
    robot: Robot,
    points: np.ndarray,
    *,
    out_dir: Path | str | None = None,
    key: dict | None = None,
    chunk: int = CHUNK,
    progress: bool = True,
    executor: Executor | None = None,
) -> dict[str, np.ndarray]:
    """`Delta p_n` and the accessible static workspace over `points` (chunked, resumable, sharded):
    `statics_chunk` on every chunk, refused before it starts where it would not fit in memory
    (`map_estimate`).

    Parameters:

    - `robot`: the `Robot`.
    - `points`: the poses (N, 3), m (`box_grid`, `plane_grid`); another shape raises `ValueError`.
    - `out_dir`: a folder for the chunks and the manifest (`engine.run_chunked`: a rerun with the same
      arguments resumes, a folder holding another map is refused, a second run into it fails with
      `DirectoryBusy`); default None, nothing written.
    - `key`: more JSON-able entries for the manifest key (default None).
    - `chunk`: poses per call and per saved chunk (default `CHUNK`, 4096).
    - `progress`: show a progress bar (default True).
    - `executor`: where the chunks are computed (`engine.executors`): default None, this process; a
      `DaskExecutor`, the workers of a `dask.distributed` cluster (the same map, bit for bit).

    Returns:

    - `dict[str, np.ndarray]`: host arrays with leading axis N: the inverse model's `p_ini`,
      `accessible`, `feasible`, `igm_status`, `lengths`, `tension_igm`, `alpha`, `beta`, `f_c`, `f_p`;
      the direct model's `p`, `tension`, `dgm_status`, `iterations`, `residual` (NaN and
      `NOT_COMPUTED` outside the accessible workspace; `NOT_CONVERGED` where every solver failed); `dp_n`
      (N, 3), m, and `dp_n_mm` (mm). `summarise_map` condenses it."""
    return run_map(lambda pts: statics_chunk(robot, pts, chunk=chunk), robot, points, key, out_dir, chunk,
                   progress, "statics", executor=executor)


def run_map(chunk_fn, robot: Robot, points, key, out_dir, chunk, progress, desc, objectives=0,
            commanded=("rigid",), executor: Executor | None = None, **extra_key):
    """The one map driver: `engine.run_chunked` with a manifest key naming the robot and the settings
    (and the commanded lengths, where they are not the rigid inverse model's alone: a map made with other
    commanded lengths is never resumed from), refused before it starts where it would not fit in memory
    (`map_estimate`)."""
    points = np.asarray(points, dtype=float)
    k = robot.pose_size
    if points.ndim != 2 or points.shape[1] != k:
        what = "positions" if k == 3 else "rigid-body poses (x, y, z, roll, pitch, yaw)"
        raise ValueError(f"points: expected (N, {k}) {what}, got shape {points.shape}")
    estimate = map_estimate(robot, len(points), chunk=chunk, objectives=objectives, commanded=commanded)
    log.info("map of %s", estimate)
    check_fits(estimate, "map")
    if tuple(commanded) != ("rigid",):
        extra_key["commanded"] = list(commanded)
    key = {"robot": digest(robot), "dead_length": robot.dead_length, **extra_key, **(key or {})}
    return run_chunked(chunk_fn, points, out_dir=out_dir, key=key, chunk=chunk, progress=progress, desc=desc,
                       points_field="p_ini", executor=executor)


# ----------------------------------------------------------------------------------------------------------
# what a map will need, before it starts

_STATICS_FIELDS = {  # field: (bytes per value, values per pose: fixed + per cable x n_cables)
    "p_ini": (8, 3, 0), "accessible": (1, 1, 0), "feasible": (1, 1, 0), "igm_status": (4, 1, 0),
    "lengths": (8, 0, 1), "tension_igm": (8, 0, 1), "alpha": (8, 0, 1), "beta": (8, 0, 1),
    "f_c": (8, 0, 3), "f_p": (8, 0, 3), "p": (8, 3, 0), "tension": (8, 0, 1), "dgm_status": (4, 1, 0),
    "iterations": (4, 1, 0), "residual": (8, 1, 0), "dp_n": (8, 3, 0), "dp_n_mm": (8, 1, 0),
}
_WORST_CASE_FIELDS = {
    "dp_max_mm": (8, 1, 0), "delta_p_mm": (8, 1, 0), "dp_z_min_mm": (8, 1, 0), "dp_z_max_mm": (8, 1, 0),
    "wc_status": (4, 1, 0), "wc_failed": (4, 1, 0), "dp_max_vec": (8, 3, 0),
}

_COMPENSATION_FIELDS = {"comp_lengths": (8, 0, 1), "comp_status": (4, 1, 0), "comp_residual_mm": (8, 1, 0)}

MAP_OVERHEAD_BYTES = 128
"""Per pose, besides the result fields: the grid itself and its construction (`box_grid`), the masks and
copies of the summary and the figures."""

STATICS_WORK_BYTES = 16 * 2**10
"""Working memory per pose of a chunk of the statics map (the solves' buffers): rough."""

WORST_CASE_WORK_BYTES = 64 * 2**10
"""Working memory per (pose, objective) row of a chunk of the worst-case search: rough."""

STATICS_POSES_PER_S = 2000.0
WORST_CASE_ROWS_PER_S = 100.0
"""Rough rates on one CPU (two cores; am15 over its frame): the statics map, the worst-case search per
(accessible pose, objective) row. An accelerator is faster."""


def map_bytes_per_pose(n_cables: int, *, worst_case: bool = False, commanded="rigid") -> int:
    """Bytes per pose of a map's result fields: `statics_chunk`'s (and with `worst_case`
    `worst_case_chunk`'s for the `commanded` lengths)."""
    fields = dict(_STATICS_FIELDS)
    if worst_case:
        readings = commanded_readings(commanded)
        for r in readings:
            fields |= {commanded_field(f, r): v for f, v in _WORST_CASE_FIELDS.items()}
        if "compensated" in readings:
            fields |= _COMPENSATION_FIELDS
    return sum(b * (fixed + per_cable * n_cables) for b, fixed, per_cable in fields.values())


def map_estimate(robot: Robot, n_poses: int, *, chunk: int = CHUNK, objectives: int = 0,
                 available: int | None = None, commanded="rigid") -> SweepEstimate:
    """Memory and time of a map of `n_poses` poses in chunks of `chunk` (`objectives`: 0 for the statics
    map, 1 for the worst-case map, 3 with its `Delta p_z` range; each searched for every `commanded`
    reading), before it starts: the assembled fields (`map_bytes_per_pose`) plus `MAP_OVERHEAD_BYTES` per
    pose, one chunk's working memory; the time at the rough CPU rates, as if every pose were accessible
    (a compensation costs about one statics pose).

    Parameters:

    - `robot`: the `Robot` (its cable count).
    - `n_poses`: the poses of the map.
    - `chunk`: poses per call (default `CHUNK`, 4096).
    - `objectives`: searches per pose and reading: 0 for the statics map (default), 1 for the
      worst-case map, 3 with its `Delta p_z` range.
    - `available`: the memory available (bytes); default None, the machine's.
    - `commanded`: the commanded-length readings (`"rigid"`, `"compensated"` or both).

    Returns:

    - `SweepEstimate`: peak `memory` (bytes) against `available`, `seconds` (rough, with `compile_s` for
      the programs the persistent cache does not hold yet); `fits` says whether it fits."""
    readings = commanded_readings(commanded)
    per_pose = map_bytes_per_pose(robot.n_cables, worst_case=objectives > 0, commanded=readings)
    per_pose += MAP_OVERHEAD_BYTES
    comp = objectives > 0 and "compensated" in readings
    objectives *= len(readings)
    work = STATICS_WORK_BYTES + objectives * WORST_CASE_WORK_BYTES
    rate = 1.0 / ((1.0 + comp) / STATICS_POSES_PER_S + objectives / WORST_CASE_ROWS_PER_S)
    programs = ("inverse", "direct") + (("evaluate",) if objectives else ())
    programs += ("compensate",) if comp else ()
    compile_s = sum(COMPILE_S[name] for name in programs if not cache.holds(name))
    return estimate_sweep(n_poses, bytes_per_row=per_pose, chunk=chunk, work_bytes_per_row=work,
                          rows_per_s=rate, available=available, unit="poses", compile_s=compile_s)


COMPILE_S = {"inverse": 1.5, "direct": 4.0, "evaluate": 8.5, "compensate": 7.0}
"""First-time trace and compile seconds of a map's programs, 256-row calls on 2 quiet CPU cores
(`cdpr-jax cache info` after an empty-cache test run: inverse 1.5, direct 3.9, evaluate with and without
the gradient 4.5 + 4.0, compensate 7; a loaded machine takes up to 3x): `map_estimate` adds those the
persistent cache does not hold yet."""


def summarise_map(res: dict[str, np.ndarray]) -> dict:
    """The numbers of a statics map.

    Parameters:

    - `res`: a map's result (`statics_map`, `worst_case_map` or a chunk's), with at least `accessible`,
      `feasible`, `dgm_status`, `dp_n_mm` and `p_ini`.

    Returns:

    - `dict`: `n_poses`, `n_accessible`, `accessible_fraction`, `feasible_fraction`, `solver_failures`
      (accessible poses whose direct solve did not converge), `dgm_status_counts` over the accessible
      poses, and `dp_n_mm` (`field_stats`: min / median / max in mm and where) where a pose has it."""
    acc = res["accessible"]
    st = res["dgm_status"]
    ok = acc & ~failed(st) & np.isfinite(res["dp_n_mm"])
    by_name = counts(st, where=acc)
    by_name.pop(Status.NOT_COMPUTED.label)
    out = {
        "n_poses": int(len(acc)),
        "n_accessible": int(np.sum(acc)),
        "accessible_fraction": float(np.mean(acc)),
        "feasible_fraction": float(np.mean(res["feasible"])),
        "solver_failures": int(np.sum(acc & failed(st))),
        "dgm_status_counts": by_name,
    }
    stats = field_stats(res, "dp_n_mm", ok)
    if stats:
        out["dp_n_mm"] = stats
    return out


def field_stats(res: dict[str, np.ndarray], field: str, where=None) -> dict | None:
    """min / median / max of a per-pose field (and the poses `p_ini` where they are) over the accessible
    poses where it is finite (and `where`); None when there are none."""
    ok = res["accessible"] & np.isfinite(res[field]) & (True if where is None else np.asarray(where))
    if not ok.any():
        return None
    v, p = res[field][ok], res["p_ini"][ok]
    return {
        "min": float(v.min()),
        "median": float(np.median(v)),
        "max": float(v.max()),
        "argmin_m": p[np.argmin(v)].tolist(),
        "argmax_m": p[np.argmax(v)].tolist(),
        "n": int(ok.sum()),
    }


COMMANDED = ("rigid", "compensated")
"""Where a worst-case map's commanded lengths come from: `rigid`, the inverse geometric model (acc. Sec.
2.1: the paper's maps); `compensated`, `compensation.compensate` (the lengths that put the platform at the
pose under the full direct model with the nominal moduli)."""


def commanded_readings(commanded) -> tuple[str, ...]:
    """`commanded` (one of `COMMANDED`, or several) as a tuple in `COMMANDED` order (`ValueError` for
    anything else)."""
    names = (commanded,) if isinstance(commanded, str) else tuple(commanded)
    bad = [c for c in names if c not in COMMANDED]
    if bad or not names or len(set(names)) != len(names):
        raise ValueError(f"commanded: expected one or more distinct of {list(COMMANDED)}, got {commanded!r}")
    return tuple(c for c in COMMANDED if c in names)


def commanded_field(field: str, commanded: str) -> str:
    """The name of a worst-case field for the `commanded` lengths: the rigid ones keep the paper's names
    (`dp_max_mm`), the compensated ones have `_comp` before the unit (`dp_max_comp_mm`, `wc_status_comp`)."""
    if commanded == "rigid":
        return field
    return field[:-3] + "_comp_mm" if field.endswith("_mm") else field + "_comp"


def compensated_commands(robot: Robot, pts: np.ndarray, inv, *, cap: int | None = None,
                         strategy: Retry = MAPS) -> dict[str, np.ndarray]:
    """The compensated lengths at the poses `pts` (`batch.compensate_batch`) and their check: the direct
    model at those lengths with the nominal moduli, from the rigid start `inv` (the `InverseGeometry` of
    `pts`, host arrays). Returns `comp_lengths` (NaN where the compensation failed), `comp_p` (the check's
    position), `comp_residual_mm` (`|comp_p - pts|`) and `comp_status`: the compensation's status
    (`NOT_CONVERGED`, or a warning such as `TENSION_WINDOW`), else `NOT_CONVERGED` where the check did not
    converge; where it is `failed`, every number is NaN."""
    return compensated_equilibria(robot, pts, inv, cap=cap, strategy=strategy)[0]


def compensated_equilibria(robot: Robot, pts: np.ndarray, inv, *, cap: int | None = None,
                           strategy: Retry = MAPS) -> tuple[dict[str, np.ndarray], np.ndarray, object]:
    """`(compensated_commands(...), idx, d)`: also the direct model's equilibria `d` (a `DirectGeometry`,
    host arrays) at the compensated lengths on the rows `idx` where the compensation did not fail: the
    sagging cables at the poses themselves."""
    n = len(pts)
    cap = cap or CHUNK
    c = compensate_batch(robot, pts, cap=cap)
    status = np.asarray(c.status, dtype=np.int32).copy()
    lengths = np.asarray(c.lengths, dtype=float).copy()
    # a root of the compensation's equations with a cable of no length is not a robot's (seen on fast6
    # beyond its workspace: L_T < 0)
    status[~failed(status) & ~np.all(lengths > 0, axis=-1)] = Status.NOT_CONVERGED
    p = np.full((n, 3), np.nan)
    ok = np.flatnonzero(~failed(status))
    d = None
    if len(ok):
        d = direct_batch(robot, lengths[ok], None, take_rows(inv, ok), strategy=strategy, cap=cap)
        p[ok] = d.p
        status[ok] = np.where(failed(d.status), d.status, status[ok])
    bad = failed(status)
    lengths[bad], p[bad] = np.nan, np.nan
    out = {"comp_lengths": lengths, "comp_p": p, "comp_status": status,
           "comp_residual_mm": 1e3 * np.linalg.norm(p - pts[:, :3], axis=-1)}
    return out, ok, d


def worst_case_chunk(
    robot: Robot,
    box: unc.Box,
    pts: np.ndarray,
    *,
    z_range: bool = False,
    settings: SearchSettings = DEFAULT,
    chunk: int | None = None,
    commanded="rigid",
) -> dict:
    """The statics map fields of `statics_chunk` plus, on the accessible poses, `dp_max_mm` (Eq. 25),
    `delta_p_mm` (`|Delta p - Delta p_n|` at the maximiser), `dp_max_vec`, `wc_status`, `wc_failed` (solves
    of the norm search that did not converge), and with `z_range` the min and max of `Delta p_z` over the
    box (`dp_z_min_mm`, `dp_z_max_mm`, acc. Fig. 13).

    `commanded` (`COMMANDED`: `"rigid"`, `"compensated"` or both) says which commanded lengths those fields
    are for; the compensated ones are named by `commanded_field` (`dp_max_comp_mm`, `delta_p_comp_mm`:
    `|Delta p - Delta p_n|` with `Delta p_n` the compensated nominal error, ...), beside
    `compensated_commands`' `comp_lengths`, `comp_status`, `comp_residual_mm` (the check: `Delta p_n` of
    the compensated lengths). They are computed where the compensation did not fail (`comp_status`), NaN /
    `NOT_COMPUTED` elsewhere. Every reading and objective goes through ONE worst-case search."""
    readings = commanded_readings(commanded)
    res, inv_all = statics_chunk_with_inverse(robot, pts, chunk=chunk)
    n = len(pts)
    for r in readings:
        for k in ("dp_max_mm", "delta_p_mm", "dp_z_min_mm", "dp_z_max_mm"):
            res[commanded_field(k, r)] = np.full(n, np.nan)
        res[commanded_field("wc_status", r)] = np.full(n, Status.NOT_COMPUTED, dtype=np.int32)
        res[commanded_field("wc_failed", r)] = np.zeros(n, dtype=np.int32)
        res[commanded_field("dp_max_vec", r)] = np.full((n, 3), np.nan)
    acc = np.flatnonzero(res["accessible"])
    # per reading: (poses, commanded lengths, the nominal position Delta p_n is measured to)
    cmd = {}
    if "rigid" in readings:
        cmd["rigid"] = (acc, np.asarray(inv_all.lengths)[acc], res["p"][acc])
    if "compensated" in readings:
        res["comp_lengths"] = np.full((n, robot.n_cables), np.nan)
        res["comp_status"] = np.full(n, Status.NOT_COMPUTED, dtype=np.int32)
        res["comp_residual_mm"] = np.full(n, np.nan)
        if len(acc):
            c = compensated_commands(robot, pts[acc], take_rows(inv_all, acc), cap=chunk)
            for k in ("comp_lengths", "comp_status", "comp_residual_mm"):
                res[k][acc] = c[k]
            ok = ~failed(c["comp_status"])
            cmd["compensated"] = (acc[ok], c["comp_lengths"][ok], c["comp_p"][ok])
    cmd = {r: v for r, v in cmd.items() if len(v[0])}
    if not cmd:
        return res
    # every objective (the norm; with z_range also +-Delta p_z) of every reading in one search over
    # (objective, reading, pose) rows
    W = [unc.objective_weights()] + (
        [unc.objective_weights(2, 1.0), unc.objective_weights(2, -1.0)] if z_range else []
    )
    blocks = [(j, r) for j in range(len(W)) for r in cmd]
    rows = np.concatenate([cmd[r][0] for _, r in blocks])
    w_rows = np.concatenate([np.tile(np.asarray(W[j]), (len(cmd[r][0]), 1)) for j, r in blocks])
    inv = eqx.tree_at(lambda i: i.lengths, take_rows(inv_all, rows),
                      np.concatenate([cmd[r][1] for _, r in blocks]))
    out = worst_case_batch(robot, box, inv, pts[rows, :3], w_rows, settings=settings)
    value, p_star = np.asarray(out.value), np.asarray(out.p_star)
    s = 0
    for j, r in blocks:
        idx, _, p_n = cmd[r]
        b = slice(s, s + len(idx))
        s += len(idx)
        f = lambda k, r=r: commanded_field(k, r)  # noqa: E731
        if j == 0:
            res[f("dp_max_mm")][idx] = 1e3 * value[b]
            res[f("delta_p_mm")][idx] = 1e3 * np.linalg.norm(p_star[b] - p_n, axis=-1)
            res[f("wc_status")][idx] = np.asarray(out.status)[b]
            res[f("wc_failed")][idx] = np.asarray(out.n_failed)[b]
            res[f("dp_max_vec")][idx] = p_star[b] - pts[idx, :3]
        elif j == 1:
            res[f("dp_z_max_mm")][idx] = 1e3 * value[b]
        else:
            res[f("dp_z_min_mm")][idx] = -1e3 * value[b]
    if robot.rigid_body:  # dtheta_max: the orientation search, every reading's rows in one call
        rows = np.concatenate([cmd[r][0] for r in cmd])
        lengths = np.concatenate([cmd[r][1] for r in cmd])
        inv = eqx.tree_at(lambda i: i.lengths, take_rows(inv_all, rows), lengths)
        out = worst_case_batch(robot, box, inv, rotation_vectors(pts[rows, 3:]), settings=settings,
                               quantity="orientation")
        s = 0
        for r in cmd:
            idx = cmd[r][0]
            f = commanded_field("dtheta_max_deg", r)
            res.setdefault(f, np.full(n, np.nan))[idx] = np.degrees(np.asarray(out.value)[s:s + len(idx)])
            s += len(idx)
    return res


def worst_case_map(
    robot: Robot,
    box: unc.Box,
    points: np.ndarray,
    *,
    z_range: bool = False,
    settings: SearchSettings = DEFAULT,
    out_dir: Path | str | None = None,
    key: dict | None = None,
    chunk: int = CHUNK,
    progress: bool = True,
    commanded="rigid",
    executor: Executor | None = None,
) -> dict[str, np.ndarray]:
    """`worst_case_chunk` over `points` (chunked, resumable, sharded), refused before it starts where it
    would not fit in memory (`map_estimate`).

    Parameters:

    - `robot`: the nominal `Robot`.
    - `box`: the uncertainty `Box`.
    - `points`: the poses (N, 3), m.
    - `z_range`: also the min and max of `Delta p_z` over the box (acc. Fig. 13; three searches a pose
      instead of one; default False).
    - `settings`: the `SearchSettings` of the worst-case search.
    - `out_dir`: a folder for the chunks and the manifest (`engine.run_chunked`: a rerun with the same
      arguments resumes, a folder holding another map is refused, a second run into it fails with
      `DirectoryBusy`); default None, nothing written.
    - `key`: more JSON-able entries for the manifest key (default None).
    - `chunk`: poses per call and per saved chunk (default `CHUNK`, 4096).
    - `progress`: show a progress bar (default True).
    - `commanded`: the commanded lengths, `"rigid"` (default, the paper's maps), `"compensated"` or both
      (`COMMANDED`; anything else raises `ValueError`); part of the manifest key (a map of other
      commanded lengths is not resumed from).
    - `executor`: as `statics_map` (default None, this process).

    Returns:

    - `dict[str, np.ndarray]`: `statics_map`'s fields plus, on the accessible poses, `dp_max_mm` (Eq.
      25), `delta_p_mm`, `dp_max_vec`, `wc_status`, `wc_failed` (solves of the search that did not
      converge), with `z_range` `dp_z_min_mm`, `dp_z_max_mm`; for the compensated lengths the same names
      by `commanded_field` (`dp_max_comp_mm`, ...) beside `comp_lengths`, `comp_status`,
      `comp_residual_mm` (see `worst_case_chunk`)."""
    readings = commanded_readings(commanded)
    return run_map(
        lambda pts: worst_case_chunk(robot, box, pts, z_range=z_range, settings=settings, chunk=chunk,
                                     commanded=readings),
        robot, points, key, out_dir, chunk, progress, "worst case", objectives=3 if z_range else 1,
        commanded=readings, executor=executor, box=digest(box), settings=repr(settings), z_range=z_range,
    )


# ----------------------------------------------------------------------------------------------------------
# the orientation workspace of a rigid body


def orientation_samples(half_widths_deg, n: int = 5) -> np.ndarray:
    """The roll, pitch, yaw grid (n^3, 3), degrees, of the box `+- half_widths_deg` (3,), `n >= 1` values a
    side (its corners and its centre included for odd `n`; one value, 0, where a half-width is 0)."""
    h = np.asarray(half_widths_deg, dtype=float)
    if h.shape != (3,) or not np.all(np.isfinite(h)) or np.any(h < 0) or int(n) != n or n < 1:
        raise ValueError(f"orientation box: expected 3 finite half-widths >= 0 (deg) and n >= 1, got {h}, "
                         f"{n}")
    axes = [np.linspace(-x, x, int(n)) if x > 0 and n > 1 else np.zeros(1) for x in h]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def orientation_chunk(robot: Robot, pts: np.ndarray, rpy: np.ndarray, *, chunk: int | None = None) -> dict:
    """At every position of `pts` (n, 3), the inverse model at each orientation of `rpy` (k, 3), degrees:
    `orientation_accessible` (n, k), the accessible static workspace's test (tensions in the window, pulleys
    in range, inside the frame); `orientation_fraction` the fraction of the k orientations accessible;
    `total_orientation` all of them."""
    n, k = len(pts), len(rpy)
    poses = np.concatenate([np.repeat(pts, k, axis=0), np.tile(rpy, (n, 1))], axis=1)
    inv = inverse_batch(robot, poses, cap=chunk or CHUNK)
    acc = np.asarray(inv.accessible).reshape(n, k)
    return {"p_ini": pts, "orientation_accessible": acc, "orientation_fraction": acc.mean(axis=1),
            "total_orientation": acc.all(axis=1), "accessible": acc.any(axis=1)}


def orientation_workspace(
    robot: Robot,
    points: np.ndarray,
    half_widths_deg=(10.0, 10.0, 10.0),
    *,
    n: int = 5,
    out_dir: Path | str | None = None,
    key: dict | None = None,
    chunk: int = CHUNK,
    progress: bool = True,
    executor: Executor | None = None,
) -> dict[str, np.ndarray]:
    """The orientation workspace of a rigid-body platform over the positions `points` (chunked, resumable,
    sharded as the maps): at each position the fraction of the roll/pitch/yaw box `+- half_widths_deg`
    (sampled `n` a side, `orientation_samples`) whose poses are in the accessible static workspace, and
    the total-orientation workspace (every sampled orientation accessible).

    Parameters:

    - `robot`: a rigid-body `Robot` (a point mass raises `ValueError`).
    - `points`: the positions (N, 3), m (`box_grid`, `plane_grid`).
    - `half_widths_deg`: the box's half-widths in roll, pitch, yaw (degrees; default 10 each).
    - `n`: orientations a side (default 5: 125 orientations a position).
    - `out_dir`, `key`, `chunk`, `progress`, `executor`: as `statics_map` (`chunk` counts poses: a saved
      chunk holds `chunk // n^3` positions, at least one; each call runs at most `chunk` inverse solves).

    Returns:

    - `dict[str, np.ndarray]`: `p_ini` (N, 3); `orientation_fraction` (N,), `total_orientation` (N,),
      `accessible` (N,: some orientation is), `orientation_accessible` (N, n^3); `rpy_deg` (n^3, 3), the
      sampled orientations (not per position)."""
    if not robot.rigid_body:
        raise ValueError("orientation workspace: needs a rigid-body platform (platform.attachments_m); "
                         f"robot {robot.name!r} is a point mass")
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points: expected (N, 3) positions, got shape {points.shape}")
    rpy = orientation_samples(half_widths_deg, n)
    per_chunk = max(1, int(chunk) // len(rpy))
    key = {"robot": digest(robot), "dead_length": robot.dead_length, "rpy": digest(rpy), **(key or {})}
    res = run_chunked(lambda pts: orientation_chunk(robot, pts, rpy, chunk=chunk), points, out_dir=out_dir,
                      key=key, chunk=per_chunk, progress=progress, desc="orientations", points_field="p_ini",
                      executor=executor)
    res["rpy_deg"] = rpy
    return res


def summarise_orientation(res: dict[str, np.ndarray], cell_volume: float) -> dict:
    """The numbers of an orientation workspace: positions, mean fraction, the positions (and volume, with
    `cell_volume` the grid's volume per position) with some and with every orientation accessible."""
    frac, total = np.asarray(res["orientation_fraction"]), np.asarray(res["total_orientation"])
    some = np.asarray(res["accessible"])
    return {
        "n_positions": int(len(frac)),
        "n_orientations": int(len(res["rpy_deg"])),
        "mean_fraction": float(frac.mean()),
        "positions_some_orientation": int(some.sum()),
        "positions_total_orientation": int(total.sum()),
        "volume_some_orientation_m3": float(some.sum() * cell_volume),
        "volume_total_orientation_m3": float(total.sum() * cell_volume),
    }


PERCENTILES = (50, 90, 95)


def summarise_compensation(res: dict[str, np.ndarray]) -> dict:
    """The compensated worst case beside the uncompensated one (where the map has it), over the accessible
    poses where every reading's `Delta p_max` is finite (the same poses for both): `n`; per reading
    (`uncompensated`, `compensated`) `min`, `mean`, the `PERCENTILES` (`p50`, ...) and `max` of
    `Delta p_max` and `delta p`; `dp_max_ratio`, compensated / uncompensated, of their max and mean; the
    compensation's status counts, its failures and the largest residual of its check."""
    acc = np.asarray(res["accessible"], dtype=bool)
    readings = {"uncompensated": "rigid", "compensated": "compensated"}
    readings = {k: r for k, r in readings.items() if commanded_field("dp_max_mm", r) in res}
    both = acc.copy()
    for r in readings.values():
        both &= np.isfinite(res[commanded_field("dp_max_mm", r)])
    by_name = counts(res["comp_status"], where=acc)
    by_name.pop(Status.NOT_COMPUTED.label)
    out = {
        "n": int(both.sum()),
        "comp_status_counts": by_name,
        "compensation_failures": int(np.sum(acc & failed(res["comp_status"]))),
        "comp_residual_mm_max": None,
    }
    residual = res["comp_residual_mm"][acc]
    if np.isfinite(residual).any():
        out["comp_residual_mm_max"] = float(np.nanmax(residual))
    if not both.any():
        return out

    def stats(v):
        return {"min": float(v.min()), "mean": float(v.mean())} | {
            f"p{q}": float(np.percentile(v, q)) for q in PERCENTILES} | {"max": float(v.max())}

    for field in ("dp_max_mm", "delta_p_mm"):
        out[field] = {k: stats(res[commanded_field(field, r)][both]) for k, r in readings.items()}
    if len(readings) == 2:
        u, c = out["dp_max_mm"]["uncompensated"], out["dp_max_mm"]["compensated"]
        out["dp_max_ratio"] = {"max": c["max"] / u["max"], "mean": c["mean"] / u["mean"]}
    return out
