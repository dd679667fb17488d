"""`cdpr-jax calibrate`: identify robot parameters from measured (commanded lengths, platform position)
pairs (`calibration.calibrate`), and where to measure (`--suggest N`: `calibration.design_experiment`).

The measurements are a CSV file with a header row `L1,...,Lm,x,y,z` (m; for a rigid-body platform
`L1,...,Lm,x,y,z,roll,pitch,yaw`, m and degrees; lines starting with `#` and blank lines skipped), one
measurement a row: `read_measurements` / `write_measurements` are this edge. JSON
keys: `E_pa`, `E_std_pa` (per cable; `null` where not identified or unidentifiable), the other
parameters' `<name>_<unit>` / `<name>_std_<unit>`, `rms_residual_mm`, `sigma_mm`, `singular_values`,
`unidentifiable` (labels), `at_bound`, `status`; `--write-robot OUT.toml` writes the calibrated robot
file (`robot_file.write_robot`, which loads back to the estimate; refused, exit 1, when the fit did not
converge or left a parameter unidentifiable). `--suggest N` picks where to measure among a grid of
candidate poses and `--plan-csv` writes them as a measurement file (the nominal model's predicted
positions in place of the measured ones); `--accuracy-at` shows the worst case and delta p before and
after calibration (`calibration.accuracy_before_after`). A least squares that did not converge is a
failed check (exit 1); unidentifiable parameters are a warning.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

import numpy as np

from ..core import status
from .common import box_from_args, check, json_text, parse_floats, problem, report_failures, robot_from_args
from .options import modulus_box_args, statics_args

HELP = ("identify the moduli (and optionally exits, winch exits, mass, pulley centre of gravity) from "
        "measured (cable lengths, platform position) pairs by least squares through the direct model")
"""The one-line help of `cdpr-jax calibrate` (also its description)."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of `cdpr-jax calibrate` (no JAX: `--help` does not import it)."""
    statics_args(p)
    p.add_argument(
        "--data",
        default=None,
        metavar="F.csv",
        help="measurements: a CSV with a header row L1,...,Lm,x,y,z (m), one measurement a row; for a "
        "rigid-body platform L1,...,Lm,x,y,z,roll,pitch,yaw (m, degrees) (required unless --suggest)",
    )
    p.add_argument(
        "--params",
        default="E",
        metavar="NAME[,NAME..]",
        help="parameters to identify: E, exits, winch_exits, mass, pulley_cog; for a rigid-body platform "
        "also attachments, cog",
    )
    p.add_argument(
        "--noise-mm",
        type=float,
        default=None,
        help="known measurement noise per coordinate (mm) for the covariance (default: estimated from the "
        "residuals)",
    )
    p.add_argument(
        "--suggest",
        type=int,
        default=None,
        metavar="N",
        help="also choose the N poses that best determine the parameters (greedy D-optimal) among the "
        "--candidates grid (default: off)",
    )
    p.add_argument(
        "--candidates",
        default="5,5,5",
        metavar="NX,NY,NZ",
        help="--suggest: candidate poses at the cell centres of this grid over the robot's frame",
    )
    p.add_argument(
        "--plan-csv",
        default=None,
        metavar="OUT.csv",
        help="--suggest: write the suggested poses as a measurement CSV (commanded lengths; x,y,z the "
        "nominal model's prediction, to be replaced by the measured positions)",
    )
    p.add_argument(
        "--accuracy-at",
        action="append",
        default=[],
        metavar="X,Y,Z",
        help="also the worst case and delta p at this pose (repeatable) before (the --rel/--E-bounds box) "
        "and after calibration (E +- --k-sigma std inside it) (default: none)",
    )
    modulus_box_args(p)
    p.add_argument("--k-sigma", type=float, default=2.0, help="--accuracy-at: the calibrated box E +- k std")
    p.add_argument(
        "--compensated",
        action="store_true",
        help="--accuracy-at: command each robot's compensated lengths (as compensate) instead of the rigid "
        "inverse model's, so that only the uncertainty over its box is left",
    )
    p.add_argument(
        "--reject-outliers",
        action="store_true",
        help="fit again without the measurements whose residuals exceed 5 robust standard deviations "
        "(trimmed least squares, until none is left); without it they are only flagged (a warning)",
    )
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--write-robot", default=None, metavar="OUT.toml", help="write the calibrated robot file")

_JSON_UNITS = {"E": "pa", "exits": "m", "winch_exits": "m", "mass": "kg", "pulley_cog": "m",
               "attachments": "m", "cog": "m"}
"""The JSON key suffix of each parameter (`E_pa`, `exits_m`, ...)."""


def measurement_header(m: int, rigid_body: bool = False) -> list[str]:
    """`L1,...,Lm,x,y,z`, and for a rigid-body platform `roll,pitch,yaw` (degrees) after them."""
    angles = ("roll", "pitch", "yaw") if rigid_body else ()
    return [*(f"L{i + 1}" for i in range(m)), "x", "y", "z", *angles]


def read_measurements(path, m: int, *, min_rows: int = 1, rigid_body: bool = False
                      ) -> tuple[np.ndarray, np.ndarray]:
    """`(lengths (N, m), positions (N, 3))` from a CSV with the header `L1,...,Lm,x,y,z` (case and spaces
    ignored); for a rigid-body platform `L1,...,Lm,x,y,z,roll,pitch,yaw` and poses (N, 6). Raises
    ValueError naming the file and line: no file, a wrong header, a row with another column count, a
    value that is not a finite number, a length <= 0, fewer than `min_rows` rows."""
    name = f"--data {path}"
    try:
        text = Path(path).read_text()
    except FileNotFoundError:
        raise ValueError(f"{name}: file not found") from None
    except OSError as e:
        raise ValueError(f"{name}: cannot read ({e.strerror})") from None
    lines = [(k, r) for k, r in enumerate(csv.reader(text.splitlines()), start=1)
             if any(c.strip() for c in r) and not r[0].lstrip().startswith("#")]
    want = measurement_header(m, rigid_body)
    if not lines:
        raise ValueError(f"{name}: empty file (expected a header {','.join(want)})")
    k0, head = lines[0]
    if [c.strip().lower() for c in head] != [c.lower() for c in want]:
        raise ValueError(f"{name}: header {','.join(c.strip() for c in head)!r} (line {k0}): expected "
                         f"{','.join(want)!r} (the {m} cable lengths, then the measured "
                         f"{'pose, m and degrees' if rigid_body else 'position, m'})")
    rows = []
    for k, r in lines[1:]:
        if len(r) != len(want):
            raise ValueError(f"{name}: line {k} has {len(r)} columns, the header {len(want)}")
        try:
            vals = [float(c) for c in r]
        except ValueError:
            raise ValueError(f"{name}: line {k}: expected numbers, got {','.join(r)!r}") from None
        if not all(math.isfinite(v) for v in vals):
            raise ValueError(f"{name}: line {k}: numbers must be finite, got {','.join(r)!r}")
        if any(v <= 0 for v in vals[:m]):
            raise ValueError(f"{name}: line {k}: cable lengths must be > 0 m")
        rows.append(vals)
    if len(rows) < min_rows:
        raise ValueError(f"{name}: {len(rows)} measurement row(s); the parameters need at least {min_rows}")
    a = np.asarray(rows, dtype=float)
    return a[:, :m], a[:, m:]


def write_measurements(path, lengths, positions) -> Path:
    """Write the measurement CSV that `read_measurements` reads (full float precision, atomically)."""
    from ..engine import write_atomic

    lengths, positions = np.atleast_2d(lengths), np.atleast_2d(positions)
    lines = [",".join(measurement_header(lengths.shape[1], positions.shape[1] == 6))]
    lines += [",".join(repr(float(v)) for v in (*L, *p)) for L, p in zip(lengths, positions, strict=True)]
    write_atomic(path, ("\n".join(lines) + "\n").encode())
    return Path(path)


def _params(text: str) -> tuple[str, ...]:
    from ..beyond.calibration import check_params

    return check_params([t.strip() for t in text.split(",") if t.strip()])


def candidate_grid(robot, counts) -> np.ndarray:
    """Cell centres of a `NX x NY x NZ` grid over the robot's frame (no point on its faces); a rigid
    body's candidates at zero orientation (poses (M, 6))."""
    lo, hi = np.asarray(robot.frame_min, dtype=float), np.asarray(robot.frame_max, dtype=float)
    axes = [lo[i] + (np.arange(n) + 0.5) / n * (hi[i] - lo[i]) for i, n in enumerate(counts)]
    pts = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    return np.concatenate([pts, np.zeros_like(pts)], axis=1) if robot.rigid_body else pts


def _suggest(robot, params, args) -> dict:
    """`--suggest N` over the `--candidates` grid: the chosen poses, their commanded lengths and the
    nominal model's predicted positions (the plan's CSV, to be replaced by the measured ones)."""
    from ..beyond.calibration import design_experiment

    counts = [int(v) for v in parse_floats(args.candidates, "--candidates", 3)]
    if any(c < 1 or c != v for c, v in zip(counts, parse_floats(args.candidates, "--candidates", 3),
                                           strict=True)):
        raise ValueError(f"--candidates: expected three integers >= 1, got {args.candidates}")
    cands = candidate_grid(robot, counts)
    d = design_experiment(robot, cands, args.suggest, params)
    pred = d.predicted  # a rigid body: the predicted position at the candidate's orientation
    if robot.rigid_body:
        pred = np.concatenate([pred, d.points[:, 3:]], axis=1)
    if args.plan_csv is not None:
        write_measurements(args.plan_csv, d.lengths, pred)
    return {"n_candidates": len(cands), "n_valid": int(d.valid.sum()), "log_det": float(d.log_det[-1]),
            "points_m": d.points.tolist(), "lengths_m": d.lengths.tolist(), "predicted_m": pred.tolist(),
            "plan_csv": args.plan_csv}


def _report(robot, cal, n: int) -> dict:
    rep = {"robot": robot.name, "dead_length": robot.dead_length, "distribution": robot.distribution_name,
           "params": list(cal.names),
           "n_measurements": n}
    for k, unit in _JSON_UNITS.items():
        if k in cal.names:
            rep[f"{k}_{unit}"] = np.asarray(cal.estimate[k]).tolist()
            rep[f"{k}_std_{unit}"] = np.asarray(cal.std[k]).tolist()
    if "E" not in cal.names:
        rep["E_pa"] = np.asarray(robot.E).tolist()
        rep["E_std_pa"] = [None] * robot.n_cables
    r = np.asarray(cal.residuals)
    rep.update({
        "rms_residual_mm": 1e3 * float(cal.rms_residual),
        "max_residual_mm": 1e3 * float(np.max(np.linalg.norm(r, axis=1))),
        "sigma_mm": 1e3 * float(cal.sigma),
        "singular_values": np.asarray(cal.singular_values).tolist(),
        "labels": list(cal.labels),
        "unidentifiable": cal.unidentifiable,
        "at_bound": [lab for lab, b in zip(cal.labels, np.asarray(cal.at_bound), strict=True) if b],
        "iterations": int(cal.iterations),
        "n_failed": int(cal.n_failed),
        "residuals_mm": (1e3 * r).tolist(),
        "status": status.name(cal.status),
    })
    return rep


def _before_after(robot, cal, args) -> dict:
    from ..beyond.calibration import accuracy_before_after

    points = {}
    for i, text in enumerate(args.accuracy_at, start=1):
        points[f"at{i}"] = parse_floats(text, "--accuracy-at", 3)
    res = accuracy_before_after(robot, cal, box_from_args(robot, args), points, k_sigma=args.k_sigma,
                                compensated=args.compensated)
    mm = 1e3
    out = {"compensated": bool(args.compensated),
           "E_box_before_pa": [np.asarray(v).tolist() for v in res["box_before"]["E"]],
           "E_box_after_pa": [np.asarray(v).tolist() for v in res["box_after"]["E"]], "points": []}
    for tag in points:
        r = res[tag]
        out["points"].append({"p_m": r["p"].tolist(), **{
            when: {"dp_max_mm": mm * r[when]["dp_max"], "delta_p_mm": mm * r[when]["delta_p"],
                   "dp_n_mm": mm * r[when]["dp_n"], "status_star": status.name(r[when]["status_star"])}
            for when in ("before", "after")}})
    return out


def _write(args, spec, robot, cal, rep: dict, n: int) -> dict | None:
    """`--write-robot`: the calibrated robot file, only from a converged fit that determined every
    parameter (else a failed check: an arbitrary value must not land in a robot file)."""
    from ..beyond.calibration import calibrated_robot
    from ..model.robot_file import write_robot

    why = None
    if not status.is_ok(int(cal.status)):
        why = "the calibration did not converge"
    elif rep["unidentifiable"]:
        why = f"the measurements do not determine {', '.join(rep['unidentifiable'])}"
    if why is not None:
        return {"model": "--write-robot", "status": "not written", "message": why, "severity": "error"}
    prov = {"calibration": f"cdpr-jax calibrate: {', '.join(cal.names)} from {n} measurements in "
            f"{args.data} (rms residual {rep['rms_residual_mm']:.3g} mm, sigma {rep['sigma_mm']:.3g} mm)"}
    write_robot(args.write_robot, calibrated_robot(robot, cal), like=spec, provenance=prov)
    rep["robot_file"] = str(args.write_robot)
    return None


def _outlier_check(cal, rejected, rep: dict) -> dict | None:
    """The measurements whose residuals stand out (`calibration.outliers`): a warning naming their rows
    (1-based, as in the CSV after its header) and residuals; with `--reject-outliers`, the ones left out."""
    from ..beyond.calibration import OUTLIER_K, outliers

    r = 1e3 * np.linalg.norm(np.asarray(cal.residuals), axis=1)
    if rejected is not None:
        rows = (np.flatnonzero(rejected) + 1).tolist()
        rep["rejected_rows"] = rows
        if not rows:
            return None
        return problem("calibration", f"{len(rows)} measurement(s) left out as outliers (rows {rows}); the "
                       "fit is on the others", severity="warning")
    bad = outliers(cal)
    rows = (np.flatnonzero(bad) + 1).tolist()
    rep["outlier_rows"] = rows
    if not rows:
        return None
    worst = ", ".join(f"row {i}: {r[i - 1]:.1f} mm" for i in rows[:5])
    return problem("calibration", f"{len(rows)} measurement(s) have residuals above {OUTLIER_K:g} robust "
                   f"standard deviations ({worst}): the estimate is pulled by them; check those rows or "
                   "rerun with --reject-outliers", severity="warning")


def handle(args) -> int:
    from ..beyond.calibration import calibrate, calibrate_robust, labels

    spec, robot, E = robot_from_args(args)
    if E is not None:
        robot = robot.with_modulus(E)
    params = _params(args.params)
    if args.data is None and args.suggest is None:
        raise ValueError("give --data F.csv (the measurements to calibrate from) or --suggest N (where to "
                         "measure)")
    if args.suggest is not None and args.suggest < 1:
        raise ValueError(f"--suggest: expected a number of poses >= 1, got {args.suggest}")
    if args.plan_csv is not None and args.suggest is None:
        raise ValueError("--plan-csv: needs --suggest N")
    if args.noise_mm is not None and not (math.isfinite(args.noise_mm) and args.noise_mm > 0):
        raise ValueError(f"--noise-mm: must be > 0, got {args.noise_mm}")
    if args.k_sigma <= 0 or not math.isfinite(args.k_sigma):
        raise ValueError(f"--k-sigma: must be > 0, got {args.k_sigma}")
    if (args.compensated or args.accuracy_at) and args.data is None:
        raise ValueError("--accuracy-at / --compensated: need --data (a calibration to compare with)")
    if args.accuracy_at and robot.rigid_body:
        raise ValueError("--accuracy-at: not available yet for a rigid-body platform (the calibration is)")
    if args.accuracy_at and "E" not in params:
        raise ValueError("--accuracy-at: the calibrated box is a modulus box; --params must include E")
    if args.data is not None and args.accuracy_at:
        box_from_args(robot, args)  # checked before anything runs
    k = len(labels(robot, params))
    rep: dict = {}
    if args.suggest is not None:
        rep["suggest"] = _suggest(robot, params, args)
    checks = []
    if args.data is not None:
        lengths, positions = read_measurements(args.data, robot.n_cables, min_rows=-(-k // robot.pose_size),
                                               rigid_body=robot.rigid_body)
        noise = None if args.noise_mm is None else 1e-3 * args.noise_mm
        if args.reject_outliers:
            cal, rejected = calibrate_robust(robot, lengths, positions, params, noise=noise)
        else:
            cal, rejected = calibrate(robot, lengths, positions, params, noise=noise), None
        rep.update(_report(robot, cal, int(len(lengths) - (0 if rejected is None else rejected.sum()))))
        checks.append(check("calibration (least squares through the direct model)", cal.status))
        checks.append(_outlier_check(cal, rejected, rep))
        if args.accuracy_at:
            rep["accuracy"] = _before_after(robot, cal, args)
        if args.write_robot is not None:
            checks.append(_write(args, spec, robot, cal, rep, len(lengths)))
    if args.json:
        print(json_text(rep))
    else:
        _print(rep)
    if rep.get("unidentifiable"):
        print(f"cdpr-jax: warning: calibration: the measurements do not determine "
              f"{', '.join(rep['unidentifiable'])} (std reported as null/inf; measure at more varied poses, "
              "see --suggest)", file=sys.stderr)
    return report_failures(checks, args.strict)


_TEXT_UNITS = {"E": "Pa", "exits": "m", "winch_exits": "m", "mass": "kg", "pulley_cog": "m"}


def _pm(value: float, std) -> str:
    """`1.1490e+11 ± 3.3e+08` (the value to the digits its std supports, at least 5 significant)."""
    if std is None or not np.isfinite(std):
        return f"{value:.5g} ± (not determined)"
    return f"{value:.4e} ± {std:.1e}"


def _with_std(values, stds, unit: str) -> str:
    """A parameter with its standard deviation, for people (full precision stays in the JSON)."""
    v, sd = np.asarray(values, dtype=float), np.asarray([np.nan if x is None else x for x in np.ravel(stds)])
    sd = sd.reshape(v.shape)
    if v.ndim == 0:
        return f"{_pm(float(v), float(sd))} {unit}"
    rows = [", ".join(_pm(float(a), float(b)) for a, b in zip(np.ravel(r), np.ravel(e), strict=True))
            for r, e in zip(np.atleast_2d(v), np.atleast_2d(sd), strict=True)]
    return ("[" + "; ".join(rows) + "] " + unit) if v.ndim == 2 else (rows[0] + " " + unit)


def _print(rep: dict) -> None:
    if "suggest" in rep:
        s = rep["suggest"]
        print(f"suggested poses ({s['n_valid']} of {s['n_candidates']} candidates usable), log det "
              f"{s['log_det']:.3f}:")
        for p, L in zip(s["points_m"], s["lengths_m"], strict=True):
            print(f"  p {np.round(p, 4).tolist()} m  lengths {np.round(L, 6).tolist()} m")
        if s["plan_csv"]:
            print(f"wrote {s['plan_csv']} (x,y,z: the nominal model's prediction; replace with the measured)")
    if "status" not in rep:
        return
    print(f"robot {rep['robot']} (dead length {rep['dead_length']}), {rep['n_measurements']} measurements, "
          f"params {','.join(rep['params'])}: status {rep['status']}, {rep['iterations']} iterations")
    for k in rep["params"]:
        unit = _JSON_UNITS[k]
        print(f"  {k}: " + _with_std(rep[f"{k}_{unit}"], rep[f"{k}_std_{unit}"], _TEXT_UNITS[k]))
    print(f"  rms_residual_mm  {rep['rms_residual_mm']:.4g}  sigma_mm {rep['sigma_mm']:.4g}")
    print(f"  singular_values  {np.array2string(np.asarray(rep['singular_values']), precision=3)}")
    for pt in rep.get("accuracy", {}).get("points", []):
        b, a = pt["before"], pt["after"]
        print(f"  at {pt['p_m']}: dp_max_mm {b['dp_max_mm']:.3f} -> {a['dp_max_mm']:.3f}, delta_p_mm "
              f"{b['delta_p_mm']:.3f} -> {a['delta_p_mm']:.3f}")
    if "robot_file" in rep:
        print(f"wrote {rep['robot_file']}")
