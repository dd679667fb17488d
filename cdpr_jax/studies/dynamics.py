"""Dynamics studies: run tension laws on a robot and trajectory, summarise, and write the results.

This is the I/O edge of the dynamics part (the numerical core is `dynamics.py`): it resolves robot files,
moduli (quasi-static, or dynamic `E'(f)`, `c(f)` from the DMA of dyn. Table 1), runs one compiled
simulation per law, writes `summary.json`, `timeseries.npz` and figures in the spirit of the dynamics
paper's Figs. 7-8, 10-11 and 13-18.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ..cable import material
from ..cable.tension import LAWS, make_law
from ..dynamics import SimulationResult, simulate
from ..robot_file import RobotSpec, load_robot
from ..trajectory import Trajectory, from_spec

ALL_LAWS = tuple(LAWS)
DEFAULT_DAMPING_HZ = 2.0  # dyn. Sec. 4.3: the illustrative robot oscillates between 1 and 2 Hz


@dataclass
class Run:
    law: str
    E: np.ndarray
    c: np.ndarray
    result: SimulationResult
    wall_s: float
    notes: list[str] = field(default_factory=list)


def resolve_trajectory(spec: RobotSpec, kind: str | None) -> tuple[str, Trajectory]:
    if kind is None:
        if not spec.trajectories:
            raise ValueError(f"robot {spec.robot.name!r} has no default trajectory; give --trajectory")
        kind = "helix" if "helix" in spec.trajectories else next(iter(spec.trajectories))
    if kind not in spec.trajectories:
        raise ValueError(
            f"robot {spec.robot.name!r} defines no {kind!r} trajectory; it has {sorted(spec.trajectories)}"
        )
    return kind, from_spec(kind, spec.trajectories[kind])


def run_laws(
    spec: RobotSpec,
    laws: tuple[str, ...] = ALL_LAWS,
    *,
    trajectory: str | None = None,
    E: float | None = None,
    E_dma_hz: float | None = None,
    damping_hz: float = DEFAULT_DAMPING_HZ,
    unilateral: bool = False,
    n_out: int = 501,
    settle_s: float = 1.0,
    rtol: float = 1e-8,
    atol: float = 1e-10,
) -> tuple[str, Trajectory, list[Run]]:
    """Simulate each law on the robot; validation of every argument happens here, before jit."""
    for name in laws:
        make_law(name)  # raises on an unknown name
    if len(set(laws)) != len(laws):
        raise ValueError(f"law: each tension law at most once, got {list(laws)}")
    if E is not None and E_dma_hz is not None:
        raise ValueError("give either E or E_dma_hz, not both")
    if E is not None and not (np.isfinite(E) and E > 0):
        raise ValueError(f"E: the modulus must be finite and > 0 Pa, got {E}")
    if not (np.isfinite(rtol) and rtol >= 0 and np.isfinite(atol) and atol > 0):
        raise ValueError(f"rtol/atol: need finite rtol >= 0 and atol > 0, got rtol={rtol}, atol={atol}")
    undamped = not np.any(np.asarray(spec.robot.damping))
    needs_table = E_dma_hz is not None or ("log-damped" in laws and undamped)
    if needs_table and spec.robot.area_kind != "metallic":
        raise ValueError(
            "E_dma_hz/log-damped: Table 1's E' and c are on the metallic area A_c; this robot's cable area "
            f"is {spec.robot.area_kind!r} (give its damping_pa_s and --E on that area instead)"
        )
    if n_out < 2:
        raise ValueError(f"n_out: need at least 2 output times, got {n_out}")
    kind, traj = resolve_trajectory(spec, trajectory)
    robot = spec.robot
    t_end = traj.duration + (settle_s if kind == "trapezoid" else 0.0)
    ts = jnp.linspace(0.0, t_end, n_out)
    base_notes = []
    if E is not None:
        robot = robot.with_modulus(E)
    if E_dma_hz is not None:
        robot = robot.with_modulus(float(material.storage_modulus(E_dma_hz)))
        robot = robot.with_damping(float(material.damping_coefficient(E_dma_hz)))
        base_notes.append(f"E' and c from dyn. Table 1 at {E_dma_hz} Hz (log-linear interpolation)")
    runs = []
    for name in laws:
        r, notes = robot, list(base_notes)
        if name == "log-damped" and not np.any(np.asarray(r.damping) > 0):
            r = r.with_modulus(float(material.storage_modulus(damping_hz)))
            r = r.with_damping(float(material.damping_coefficient(damping_hz)))
            notes.append(
                f"no damping given: E' and c from dyn. Table 1 at {damping_hz} Hz (as dyn. Sec. 4.3)"
            )
        law = make_law(name, unilateral=unilateral)
        fn = jax.jit(lambda rob, law=law: simulate(rob, traj, law, ts, rtol=rtol, atol=atol))
        t0 = time.perf_counter()
        res = jax.block_until_ready(fn(r))
        runs.append(Run(name, np.asarray(r.E), np.asarray(r.damping), res, time.perf_counter() - t0, notes))
    return kind, traj, runs


def slack_intervals(ts: np.ndarray, slack: np.ndarray) -> list[dict]:
    """Maximal runs of saved times where a cable's bilateral tension is <= 0."""
    out = []
    for i in range(slack.shape[1]):
        s = slack[:, i].astype(int)
        edges = np.flatnonzero(np.diff(np.concatenate([[0], s, [0]])))
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            out.append({"cable": i, "t_start_s": float(ts[a]), "t_end_s": float(ts[b - 1])})
    return out


def summarise(spec: RobotSpec, kind: str, run: Run) -> dict:
    r = run.result
    ts = np.asarray(r.ts)
    err = np.asarray(r.error) * 1e3
    norm = np.linalg.norm(err, axis=1)
    freq = np.asarray(r.frequency_hz)
    return {
        "robot": spec.robot.name,
        "trajectory": kind,
        "law": run.law,
        "E_pa": run.E.tolist(),
        "c_pa_s": run.c.tolist(),
        "area_m2": np.asarray(spec.robot.area).tolist(),
        "area_kind": spec.robot.area_kind,
        "T0_N": np.asarray(r.T0).tolist(),
        "l0_m": np.asarray(r.l0).tolist(),
        "max_error_mm": {
            "x": float(np.max(np.abs(err[:, 0]))),
            "y": float(np.max(np.abs(err[:, 1]))),
            "z": float(np.max(np.abs(err[:, 2]))),
            "norm": float(np.max(norm)),
        },
        "final_error_mm": err[-1].tolist(),
        "max_elongation_mm": (np.max(np.abs(np.asarray(r.elongation)), axis=0) * 1e3).tolist(),
        "max_strain": np.max(np.abs(np.asarray(r.strain)), axis=0).tolist(),
        "min_tension_N": float(np.min(np.asarray(r.tension))),
        "max_tension_N": float(np.max(np.asarray(r.tension))),
        "slack": bool(np.any(np.asarray(r.slack))),
        "slack_intervals": slack_intervals(ts, np.asarray(r.slack)),
        "natural_frequency_hz": {
            "t0": freq[0].tolist(),
            "min": float(freq.min()),
            "max": float(freq.max()),
        },
        "solver": {
            "steps": int(r.num_steps),
            "accepted": int(r.num_accepted),
            "rejected": int(r.num_rejected),
            "status": int(r.status),
            "ok": bool(r.ok),
            "equilibrium_feasible": bool(r.equilibrium_feasible),
            "inputs_reachable": bool(r.reachable),
        },
        "t_end_s": float(ts[-1]),
        "wall_s": run.wall_s,
        "notes": run.notes,
    }


def compare(a: Run, b: Run) -> dict:
    """Differences of run `a` relative to run `b`, measured the way the dynamics paper quotes them.

    Elongation: the largest `|r_a - r_b|` per cable and, at that instant, its share of `|r_b|` (the paper's
    "x % of the global instantaneous elongation"); tracking error: the largest `|e_a - e_b|` per axis and its
    share of the largest `|e_b|` on that axis.
    """
    ra, rb = np.asarray(a.result.elongation), np.asarray(b.result.elongation)
    ea, eb = np.asarray(a.result.error), np.asarray(b.result.error)
    ts = np.asarray(a.result.ts)
    d = np.abs(ra - rb)
    k = np.argmax(d, axis=0)
    cols = np.arange(d.shape[1])
    de = np.abs(ea - eb)
    return {
        "law": a.law,
        "reference": b.law,
        "elongation_diff_mm": (d[k, cols] * 1e3).tolist(),
        "elongation_diff_at_s": ts[k].tolist(),
        "elongation_diff_pct_of_instantaneous": (100 * d[k, cols] / np.abs(rb[k, cols])).tolist(),
        "elongation_diff_pct_of_max": (100 * d[k, cols] / np.abs(rb).max(axis=0)).tolist(),
        "error_diff_mm": (de.max(axis=0) * 1e3).tolist(),
        "error_diff_pct_of_max_error": (100 * de.max(axis=0) / np.abs(eb).max(axis=0)).tolist(),
    }


def write_outputs(out: Path, spec: RobotSpec, kind: str, runs: list[Run], *, figures: bool = True) -> dict:
    out.mkdir(parents=True, exist_ok=True)
    summary = {"runs": [summarise(spec, kind, run) for run in runs]}
    by = {r.law: r for r in runs}
    ref = by.get("log")
    if ref is not None:
        summary["comparisons"] = [
            compare(r, ref) for r in runs if r.law in ("linear-frozen", "linear-current")
        ]
    arrays = {"ts": np.asarray(runs[0].result.ts)}
    for run in runs:
        for key in ("p", "p_d", "error", "tension", "elongation", "strain", "slack", "frequency_hz"):
            arrays[f"{run.law}/{key}"] = np.asarray(getattr(run.result, key))
    np.savez(out / "timeseries.npz", **arrays)
    if figures:
        from ..plotting import dynamics_figures

        summary["figures"] = [p.name for p in dynamics_figures(out, spec.robot.name, kind, runs)]
    (out / "summary.json").write_text(json.dumps(_finite(summary), indent=2, allow_nan=False))
    return summary


def _finite(x):
    """JSON-safe copy: non-finite numbers (a failed run) become null; `solver.ok` says why."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite(v) for v in x]
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


def default_study(out: Path) -> dict:
    """The README's main job: the dynamics paper's illustrative helix with every tension law."""
    spec = load_robot("illustrative3")
    kind, _, runs = run_laws(spec, ALL_LAWS, trajectory="helix")
    return write_outputs(out, spec, kind, runs)
