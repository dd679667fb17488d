"""Compensated lengths along a path (issue 11, sec. 1): `L_T(t)` under the full catenary model.

`compensation.compensate` gives, at one pose, the total unstrained lengths `L_T` that put the platform at
`p_d` under the direct geometrico-catenary model (sag, elasticity, pulleys; acc. Sec. 2.2). Along a motion
the winches must follow `L_T(t)` instead of the rigid inverse model's `L_rigid(t)` (acc. Eq. 11);
`along_points` / `along_trajectory` give both and their difference at a path's sampled poses in one
batched call (`batch.compensate_batch`), with every pose whose compensation is flagged (not converged:
NaN lengths; converged but slack, outside the tension window or the frame: the lengths stand, the pose
is flagged). `summarise` makes it JSON-ready; `print_helix` is the accuracy study's print helix on am15
(`studies.accuracy.helix_points`), with its figure (`plotting.dynamics.path_lengths_figure`).

This is the I/O edge (host arrays, files); the numerical core is `compensation.compensate`.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..core.status import Status
from ..core.status import counts as status_counts
from ..core.status import name as status_name
from .report import intervals, json_text

if TYPE_CHECKING:
    from ..model.robot import Robot
    from ..model.trajectory import Trajectory
    from ..plotting.style import FigureOptions


@dataclasses.dataclass(frozen=True)
class PathLengths:
    """Compensated and rigid total lengths at the poses of a path (host arrays, leading axis: pose).

    `s` is the path's parameter at each pose (time, or any monotone parameter) and `s_label` its name with
    its unit, for tables and figures; `status` the `Status` code of each pose's compensation."""

    robot: str
    s: np.ndarray  # (n,)
    s_label: str
    points: np.ndarray  # (n, 3) desired poses (m)
    lengths: np.ndarray  # (n, m) compensated L_T (m)
    rigid_lengths: np.ndarray  # (n, m) the rigid inverse model's L_T (m)
    tension: np.ndarray  # (n, m) platform-end tensions of the compensated equilibrium (N)
    status: np.ndarray  # (n,)
    dead_length: str = ""
    E: np.ndarray | None = None  # (m,) the moduli used (Pa)

    @property
    def delta(self) -> np.ndarray:
        """`L_T - L_rigid` (m), `(n, m)`; NaN where the compensation did not converge."""
        return self.lengths - self.rigid_lengths

    @property
    def flagged(self) -> np.ndarray:
        """Poses whose compensation did not pass every check (`(n,)` bool)."""
        return self.status != Status.CONVERGED


def along_points(
    robot: Robot, points, s=None, *, s_label: str = "pose index", cap: int | None = None
) -> PathLengths:
    """`compensate_batch` at the rows of `points (n, 3)`; `s (n,)` their path parameter (default the
    index)."""
    from ..batch import compensate_batch
    from ..engine import SMALL

    points = np.asarray(points, dtype=float)
    c = compensate_batch(robot, points, cap=SMALL if cap is None else cap)
    s = np.arange(len(points), dtype=float) if s is None else np.asarray(s, dtype=float)
    if s.shape != (len(points),):
        raise ValueError(f"s: expected one path parameter per pose, shape ({len(points)},), got {s.shape}")
    return PathLengths(robot=robot.name, s=s, s_label=s_label, points=points, lengths=np.asarray(c.lengths),
                       rigid_lengths=np.asarray(c.rigid_lengths), tension=np.asarray(c.tension),
                       status=np.asarray(c.status), dead_length=robot.dead_length, E=np.asarray(robot.E))


def along_trajectory(robot: Robot, traj: Trajectory, ts) -> PathLengths:
    """`along_points` at the desired poses `p_d(t)` of a trajectory at the times `ts` (s)."""
    import jax
    import jax.numpy as jnp

    ts = np.asarray(ts, dtype=float)
    points = np.asarray(jax.jit(jax.vmap(lambda t: traj.desired(robot, t)))(jnp.asarray(ts)))
    return along_points(robot, points, ts, s_label="t (s)")


def summarise(path: PathLengths) -> dict:
    """JSON-ready: the largest `|L_T - L_rigid|` per cable (mm) and where, its range, the tensions, the
    status counts and the intervals of `s` where the compensation is flagged (`flagged`, one per status)."""

    d = 1e3 * path.delta
    finite = np.all(np.isfinite(d), axis=1)
    out = {
        "robot": path.robot,
        "dead_length": path.dead_length,
        "E_pa": None if path.E is None else np.asarray(path.E).tolist(),
        "poses": int(len(path.s)),
        "parameter": path.s_label,
        "model": "full catenary model (compensation.compensate: sag, elasticity, pulleys)",
        "status": status_counts(path.status),
        "ok": bool(not path.flagged.any()),
        "flagged": [
            {"status": status_name(code), "from": float(path.s[a]), "to": float(path.s[b])}
            for code in np.unique(path.status[path.flagged])
            for a, b in intervals(path.s, path.status == code)
        ],
    }
    if not finite.any():
        return {**out, "delta_mm": None}
    df, k = d[finite], np.flatnonzero(finite)
    at = k[np.argmax(np.abs(df), axis=0)]
    cols = np.arange(d.shape[1])
    out["delta_mm"] = {
        "max_abs": float(np.max(np.abs(df))),
        "max_abs_per_cable": np.max(np.abs(df), axis=0).tolist(),
        "at": path.s[at].tolist(),
        "at_value": d[at, cols].tolist(),
        "min_per_cable": df.min(axis=0).tolist(),
        "max_per_cable": df.max(axis=0).tolist(),
    }
    T = path.tension[finite]
    out["tension_N"] = {"min": float(T.min()), "max": float(T.max())}
    return out


def write(out: Path, path: PathLengths, *, stem: str = "compensated_lengths", title: str = "",
          figures: bool = True, options: FigureOptions | None = None) -> dict:
    """`<stem>.json` (`summarise`), `<stem>.npz` (the arrays) and the figure `<stem>.<format>`; returns
    the summary with `figure` (the file name, when drawn)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary = summarise(path)
    np.savez(out / f"{stem}.npz", s=path.s, points=path.points, lengths=path.lengths,
             rigid_lengths=path.rigid_lengths, tension=path.tension, status=path.status)
    if figures:
        from ..plotting.dynamics import path_lengths_figure
        from ..plotting.style import FigureOptions, save

        fig = path_lengths_figure(path, title=title)
        summary["figure"] = save(fig, out, stem, FigureOptions() if options is None else options).name

    (out / f"{stem}.json").write_text(json_text(summary))
    return summary


def print_helix(out: Path | None = None, *, robot: str = "am15", n: int = 391, dead_length: str | None = None,
                figures: bool = True, options: FigureOptions | None = None) -> tuple[PathLengths, dict]:
    """The accuracy study's print helix (`studies.accuracy.helix_points(n)`) on `robot`: compensated and
    rigid lengths with the parameter the helix height `z`; writes `write`'s files into `out` (if given).
    `dead_length` overrides the robot file's reading of the dead segment."""
    from ..model.robot_file import load_robot
    from .accuracy import helix_points

    if n < 2:
        raise ValueError(f"n: need at least 2 poses along the helix, got {n}")
    rob = load_robot(robot).robot
    if dead_length is not None:
        rob = dataclasses.replace(rob, dead_length=dead_length)
    pts = helix_points(n)
    path = along_points(rob, pts, pts[:, 2], s_label="helix height z (m)")
    if out is None:
        return path, summarise(path)
    title = f"{rob.name} ({rob.dead_length} dead length), print helix: compensated minus rigid lengths"
    return path, write(out, path, title=title, figures=figures, options=options)
