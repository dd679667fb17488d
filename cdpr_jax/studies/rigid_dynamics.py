"""Dynamics study of a rigid-body platform (`cdpr-jax simulate` on a robot with `attachments_m`): each
tension law along a 6-DOF motion, summarised and written.

The motion is a CSV file of poses `t,x,y,z,roll,pitch,yaw` (`studies.dynamics.read_trajectory_csv`: a C2
spline through them) or the robot file's trajectory at zero orientation (`ConstantOrientation`). Each law
runs as one compiled Newton-Euler simulation (`dynamics.rigid_body`, through `cj.simulate`). The summary
per run: the solver's verdict, the tracking errors of the position (mm) and of the orientation (the angle
of `R_d^T R`, degrees), the tension range and the slack intervals, the six natural frequencies at the
start and their range along the motion. `timeseries.npz` has every output; one figure shows the errors
and the tensions.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import jax
import numpy as np

from ..cable.tension import make_law
from ..dynamics.ode import simulate
from ..model.robot_file import RobotSpec
from ..model.trajectory import ConstantOrientation, Trajectory, from_spec
from .dynamics import read_trajectory_csv, slack_intervals
from .report import json_text

log = logging.getLogger(__name__)


def rigid_trajectory(spec: RobotSpec, trajectory: str | None,
                     trajectory_csv) -> tuple[str, Trajectory, list]:
    """`(kind, trajectory, notes)`: the CSV file's poses, else the robot file's trajectory at zero
    orientation; neither is an error naming both."""
    if trajectory_csv is not None:
        traj, notes = read_trajectory_csv(trajectory_csv, spec.robot)
        return "csv", traj, notes
    if not spec.trajectories:
        raise ValueError(f"robot {spec.robot.name!r} (a rigid-body platform) has no trajectory in its file: "
                         "give --trajectory-csv with columns t,x,y,z,roll,pitch,yaw")
    kind = trajectory or ("helix" if "helix" in spec.trajectories else next(iter(spec.trajectories)))
    if kind not in spec.trajectories:
        raise ValueError(f"robot {spec.robot.name!r} defines no {kind!r} trajectory; it has "
                         f"{sorted(spec.trajectories)}")
    path = from_spec(kind, spec.trajectories[kind])
    return kind, ConstantOrientation(path=path, rpy_deg=np.zeros(3)), [
        f"the robot file's {kind} at zero orientation (roll = pitch = yaw = 0)"]


def summarise_rigid(robot_name: str, kind: str, law: str, res, wall_s: float) -> dict:
    """The numbers of one rigid-body run (see the module docstring)."""
    ts = np.asarray(res.ts)
    err = 1e3 * np.linalg.norm(np.asarray(res.error), axis=1)
    dth = np.degrees(np.asarray(res.orientation_error))
    T = np.asarray(res.tension)
    out = {
        "robot": robot_name,
        "trajectory": kind,
        "law": law,
        "solver": {"status": int(res.status), "ok": bool(res.ok), "num_steps": int(res.num_steps),
                   "wall_s": wall_s},
        "equilibrium_feasible": bool(res.equilibrium_feasible),
        "max_error_mm": float(np.max(err)),
        "rms_error_mm": float(np.sqrt(np.mean(err**2))),
        "max_orientation_error_deg": float(np.max(dth)),
        "min_tension_N": float(np.min(T)),
        "max_tension_N": float(np.max(T)),
        "slack": slack_intervals(ts, np.asarray(res.slack)),
        "T0_N": np.asarray(res.T0).tolist(),
    }
    if res.frequency_hz is not None:
        f = np.asarray(res.frequency_hz)
        out["natural_frequency_hz"] = {"t0": f[0].tolist(), "min": float(f.min()), "max": float(f.max())}
    return out


def run_rigid_laws(spec: RobotSpec, laws: tuple[str, ...], *, trajectory: str | None = None,
                   trajectory_csv=None, E: float | None = None, unilateral: bool = False, n_out: int = 501,
                   settle_s: float = 1.0, rtol: float = 1e-8, atol: float = 1e-10) -> tuple[dict, dict]:
    """Each law along the motion: `(summary, timeseries)` (the arrays of every run, `<law>/<field>`)."""
    for name in laws:
        make_law(name)
    if n_out < 2:
        raise ValueError(f"n_out: need at least 2 output times, got {n_out}")
    robot = spec.robot if E is None else spec.robot.with_modulus(E)
    kind, traj, notes = rigid_trajectory(spec, trajectory, trajectory_csv)
    ts = np.linspace(0.0, traj.duration + settle_s, n_out)
    runs, series = [], {}
    for name in laws:
        t0 = time.perf_counter()
        law = make_law(name, unilateral=unilateral)
        res = jax.block_until_ready(simulate(robot, traj, law, ts, rtol=rtol, atol=atol))
        wall = time.perf_counter() - t0
        log.info("simulated %s in %.1f s", name, wall)
        runs.append(summarise_rigid(robot.name, kind, name, res, wall))
        fields = ("p", "rotation", "p_d", "error", "orientation_error", "tension", "length", "frequency_hz")
        for field in fields:
            value = getattr(res, field)
            if value is not None:
                series[f"{name}/{field}"] = np.asarray(value)
    series["ts"] = ts
    summary = {"robot": robot.name, "rigid_body": True, "distribution": robot.distribution_name,
               "trajectory": kind, "notes": notes, "runs": runs}
    return summary, series


def write_rigid_outputs(out: Path, summary: dict, series: dict, *, figures: bool = True,
                        options=None) -> dict:
    """`summary.json`, `timeseries.npz` and (with `figures`) `rigid_errors.<format>` in `out`."""
    from ..engine import write_atomic

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    write_atomic(out / "timeseries.npz", lambda f: np.savez(f, **series))
    if figures:
        import matplotlib.pyplot as plt

        from ..plotting.style import save

        ts = series["ts"]
        fig, axes = plt.subplots(3, 1, figsize=(7.0, 7.5), sharex=True, layout="constrained")
        for run in summary["runs"]:
            law = run["law"]
            axes[0].plot(ts, 1e3 * np.linalg.norm(series[f"{law}/error"], axis=1), label=law)
            axes[1].plot(ts, np.degrees(series[f"{law}/orientation_error"]), label=law)
            axes[2].plot(ts, series[f"{law}/tension"], lw=0.8)
        axes[0].set_ylabel("|p - p_d| (mm)")
        axes[1].set_ylabel(r"$\Delta\theta$ (deg)")
        axes[2].set_ylabel("tensions (N)")
        axes[2].set_xlabel("t (s)")
        axes[0].legend(fontsize=8)
        axes[0].set_title(f"{summary['robot']}: {summary['trajectory']} (rigid body)", fontsize=10)
        summary["figures"] = [save(fig, out, "rigid_errors", options).name]
    write_atomic(out / "summary.json", json_text(summary).encode())
    return summary
