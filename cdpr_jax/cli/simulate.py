"""`cdpr-jax simulate`: tension laws on a robot along a trajectory (`studies.dynamics.run_laws`).

`finish_dynamics` prints the path check, the modulus and damping of each run with where they came from,
every note and the table of runs. Exit status (the one rule, docs/cli.md): 1 when a run failed; a desired
path that is not ok is a warning (`--strict`: 1).

`--compensate` (issue 11, sec. 1): each law runs again with compensated winch inputs
(`compensated_motion.Compensated`), and the summary puts both tracking errors side by side
(`compensation`, `compensated_runs`); the full catenary model's compensated lengths along the path
(`studies.compensation.along_trajectory`) go to `static_compensation` and `compensated_lengths.*`. A
compensated run that failed also gives exit status 1; a flagged pose of the catenary compensation is a
warning (the dynamics model has straight cables: that model's checks are the path check's).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys

from .common import figure_options, finish_dynamics, out_dir, use_agg, with_distribution_arg
from .options import DEFAULT_OUT, LAW_NAMES, distribution_arg, figure_args

HELP = "simulate tension laws on a robot along a trajectory"
"""The one-line help of `cdpr-jax simulate` (also its description)."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of `cdpr-jax simulate` (no JAX: `--help` does not import it)."""
    p.add_argument("--robot", required=True, help="preset name or path to a robot TOML file")
    distribution_arg(p)
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--trajectory",
        choices=["helix", "trapezoid"],
        default=None,
        help="trajectory of the robot file (default: its helix, else its first trajectory)",
    )
    g.add_argument(
        "--trajectory-csv",
        default=None,
        metavar="PATH",
        help="a trajectory from a CSV file with a header: columns t,x,y,z (platform positions, s and m) "
        "or t,l1,...,lm (cable lengths, m); for a rigid-body platform t,x,y,z,roll,pitch,yaw (poses, m and "
        "degrees) (default: off, the robot file's trajectory)",
    )
    p.add_argument(
        "--law", nargs="+", default=["log"], metavar="LAW", help=f"one or more of {', '.join(LAW_NAMES)}"
    )
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--E",
        type=float,
        default=None,
        help="Young's modulus (Pa) on the robot's cable area (default: the robot file's modulus)",
    )
    g.add_argument(
        "--E-dma",
        type=float,
        default=None,
        metavar="HZ",
        help="use E'(f) and c(f) from the DMA Table 1 at this frequency (default: off)",
    )
    p.add_argument(
        "--damping-hz",
        type=float,
        default=2.0,
        help="DMA frequency for c when log-damped is asked and the robot has no damping",
    )
    p.add_argument("--unilateral", action="store_true", help="cables cannot push: T = max(T, 0)")
    p.add_argument(
        "--compensate",
        nargs="?",
        const="dynamic",
        default=None,
        choices=["dynamic", "static"],
        help="also run each law with compensated winch inputs and report both tracking errors: l_ref such "
        "that the law's static tensions at p_d give the desired acceleration (dynamic, the default when "
        "the option is given: inverse dynamics feedforward) or balance the weight only (static); also the "
        "full catenary model's compensated lengths L_T along the path (default: off)",
    )
    p.add_argument(
        "--compensate-E",
        type=float,
        default=None,
        metavar="PA",
        help="with --compensate: the modulus the compensation assumes (the simulation keeps the robot's or "
        "--E's), to see the tracking error a modulus error leaves (default: the simulated modulus)",
    )
    p.add_argument("--n-out", type=int, default=501, help="number of output times")
    p.add_argument("--rtol", type=float, default=1e-8, help="relative tolerance of the ODE solver")
    p.add_argument("--atol", type=float, default=1e-10, help="absolute tolerance of the ODE solver")
    p.add_argument("--no-figures", action="store_true", help="write no figures")
    figure_args(p)
    p.add_argument("--out", default=DEFAULT_OUT["simulate"], help="output directory")


def handle(args) -> int:
    from ..cable.tension import LAWS

    unknown = [x for x in args.law if x not in LAWS]
    if unknown:
        raise ValueError(f"--law: unknown tension law(s) {unknown}; expected {list(LAWS)}")
    options = figure_options(args)
    use_agg()
    from ..model.robot_file import load_robot
    from ..studies.dynamics import run_laws, write_outputs

    out = out_dir(args, "simulate")
    spec = load_robot(args.robot)
    spec = dataclasses.replace(spec, robot=with_distribution_arg(spec.robot, args))
    if spec.robot.rigid_body:
        return _rigid(args, spec, out, options)
    compensate = getattr(args, "compensate", None)
    if args.compensate_E is not None and compensate is None:
        raise ValueError("--compensate-E: needs --compensate")
    kind, traj, runs = run_laws(
        spec,
        tuple(args.law),
        trajectory=args.trajectory,
        trajectory_csv=args.trajectory_csv,
        E=args.E,
        E_dma_hz=args.E_dma,
        damping_hz=args.damping_hz,
        unilateral=args.unilateral,
        n_out=args.n_out,
        rtol=args.rtol,
        atol=args.atol,
        compensate=compensate,
        compensate_E=args.compensate_E,
    )
    path_lengths = None
    if compensate:
        from ..studies.compensation import along_trajectory

        robot = spec.robot if args.E is None else spec.robot.with_modulus(args.E)
        path_lengths = along_trajectory(robot, traj, runs[0].result.ts)
    summary = write_outputs(out, spec, kind, runs, figures=not args.no_figures, options=options,
                            path_lengths=path_lengths)
    rc = finish_dynamics(summary, out, figures=not args.no_figures, strict=args.strict)
    failed = [r["law"] for r in summary.get("compensated_runs", []) if not r["solver"]["ok"]]
    if failed:
        print(f"cdpr-jax: {len(failed)} run(s) with compensated inputs failed ({', '.join(failed)}): see "
              "compensated_runs in summary.json", file=sys.stderr)
        rc = 1
    st = summary.get("static_compensation")
    if st is not None and not st["ok"]:
        print("cdpr-jax: warning: the catenary model's compensation is flagged along the path: "
              + "; ".join(f"{f['status']} at t = {f['from']:.4g}..{f['to']:.4g} s" for f in st["flagged"]),
              file=sys.stderr)
    return rc


def _rigid(args, spec, out, options) -> int:
    """A rigid-body platform: `studies.rigid_dynamics` (the Newton-Euler model) along the CSV's poses or the
    robot file's trajectory at zero orientation. Its options are the point mass's but the compensation and
    the DMA moduli, which model the point mass only (a clear error)."""
    from ..studies.rigid_dynamics import run_rigid_laws, write_rigid_outputs

    for flag, value in (("--compensate", args.compensate), ("--compensate-E", args.compensate_E),
                        ("--E-dma", args.E_dma)):
        if value is not None:
            raise ValueError(f"{flag}: not available yet for a rigid-body platform (platform.attachments_m); "
                             "simulate runs its Newton-Euler dynamics without it")
    summary, series = run_rigid_laws(spec, tuple(args.law), trajectory=args.trajectory,
                                     trajectory_csv=args.trajectory_csv, E=args.E, unilateral=args.unilateral,
                                     n_out=args.n_out, rtol=args.rtol, atol=args.atol)
    summary = write_rigid_outputs(out, summary, series, figures=not args.no_figures, options=options)
    for note in summary["notes"]:
        print(f"note: {note}")
    for run in summary["runs"]:
        f = ", ".join(f"{x:.2f}" for x in run.get("natural_frequency_hz", {}).get("t0", []))
        print(f"{run['robot']:>10s} {run['trajectory']:8s} {run['law']:14s} max|err| "
              f"{run['max_error_mm']:8.3f} mm  max dtheta {run['max_orientation_error_deg']:.4f} deg  T "
              f"{run['min_tension_N']:.1f}..{run['max_tension_N']:.1f} N  f(t=0) {f} Hz  "
              f"{'ok' if run['solver']['ok'] else 'FAILED'}")
    print(f"wrote {out}/summary.json, timeseries.npz" + (" and a figure" if summary.get("figures") else ""))
    failed = [r["law"] for r in summary["runs"] if not r["solver"]["ok"]]
    if failed:
        print(f"cdpr-jax: {len(failed)} run(s) failed ({', '.join(failed)}): see solver in summary.json",
              file=sys.stderr)
        return 1
    return 0
