"""Command line: `cdpr-jax run | simulate | statics | worst-case | map | robots`.

All argument validation happens here and in `study`/`robot_file`, before anything is jitted; errors are
printed as one line and exit with status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .cable.tension import LAWS


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="cdpr-jax", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="cmd", required=True)

    r = sub.add_parser("run", help="the built-in default study (writes figures and summary.json)")
    r.add_argument("--out", default="cdpr-out", help="output directory (default ./cdpr-out)")
    r.add_argument(
        "--study",
        choices=["dynamics", "accuracy"],
        default="accuracy",
        help="accuracy (default): the accuracy paper's study on am15 (Table 1 points, workspace, helix, "
        "planes, Omega; ~1.5 min on 2 CPU cores); dynamics: the illustrative helix with every tension law",
    )

    sub.add_parser("robots", help="list the built-in robot presets")

    s = sub.add_parser("simulate", help="simulate tension laws on a robot along a trajectory")
    s.add_argument("--robot", required=True, help="preset name or path to a robot TOML file")
    s.add_argument("--trajectory", choices=["helix", "trapezoid"], default=None)
    s.add_argument("--law", nargs="+", default=["log"], help=f"one or more of {', '.join(LAWS)}")
    g = s.add_mutually_exclusive_group()
    g.add_argument("--E", type=float, default=None, help="Young's modulus (Pa) on the robot's cable area")
    g.add_argument(
        "--E-dma",
        type=float,
        default=None,
        metavar="HZ",
        help="use E'(f) and c(f) from the DMA Table 1 at this frequency",
    )
    s.add_argument(
        "--damping-hz",
        type=float,
        default=2.0,
        help="DMA frequency for c when log-damped is asked and the robot has no damping",
    )
    s.add_argument("--unilateral", action="store_true", help="cables cannot push: T = max(T, 0)")
    s.add_argument("--n-out", type=int, default=501, help="number of output times")
    s.add_argument("--rtol", type=float, default=1e-8)
    s.add_argument("--atol", type=float, default=1e-10)
    s.add_argument("--no-figures", action="store_true")
    s.add_argument("--out", default="cdpr-out")

    st = sub.add_parser("statics", help="inverse and direct geometrico-catenary models at one pose")
    _statics_args(st)
    st.add_argument("--at", required=True, metavar="X,Y,Z", help="desired platform position p_ini (m)")
    st.add_argument("--json", action="store_true", help="print the result as JSON")

    wc = sub.add_parser("worst-case", help="worst-case error Delta p_max over a modulus box at one pose")
    _statics_args(wc)
    wc.add_argument("--at", required=True, metavar="X,Y,Z", help="desired platform position p_ini (m)")
    g = wc.add_mutually_exclusive_group()
    g.add_argument("--bounds", default=None, metavar="EMIN,EMAX", help="modulus bounds (Pa) for every cable")
    g.add_argument("--rel", type=float, default=0.3, help="E_nom +- rel (acc. Eq. 23; default 0.3)")
    wc.add_argument("--json", action="store_true", help="print the result as JSON")

    mp = sub.add_parser("map", help="Delta p_n and the accessible static workspace over a grid")
    _statics_args(mp)
    mp.add_argument("--grid", required=True, metavar="NX,NY[,NZ]", help="grid points per axis")
    mp.add_argument("--bounds", default=None, metavar="X0,X1,Y0,Y1,Z0,Z1", help="grid box (default: frame)")
    mp.add_argument(
        "--plane", type=float, default=None, metavar="Z", help="a horizontal plane at this height"
    )
    mp.add_argument("--chunk", type=int, default=4096, help="poses per jitted call (and per saved chunk)")
    mp.add_argument(
        "--worst-case",
        action="store_true",
        help="also Delta p_max and delta p over the modulus box (with --plane: Delta p_z min and max too)",
    )
    g = mp.add_mutually_exclusive_group()
    g.add_argument("--E-bounds", dest="bounds_E", default=None, metavar="EMIN,EMAX", help="modulus box (Pa)")
    g.add_argument("--rel", type=float, default=0.3, help="modulus box E_nom +- rel (default 0.3)")
    mp.add_argument("--no-progress", action="store_true")
    mp.add_argument("--no-figures", action="store_true")
    mp.add_argument("--out", default="cdpr-map")
    return p


def _statics_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--robot", required=True, help="preset name or path to a robot TOML file")
    p.add_argument(
        "--E", default=None, metavar="E1[,E2,...]", help="Young's moduli (Pa): one, or one per cable"
    )
    p.add_argument(
        "--dead-length",
        choices=["elastic", "rigid", "none"],
        default=None,
        help="override the robot file's dead-length model",
    )


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")  # files only, whatever the environment
    from .robot_file import RobotFileError, list_presets, load_robot

    try:
        if args.cmd == "robots":
            for name, desc in list_presets():
                print(f"{name:14s} {desc}")
            return 0
        if args.cmd in ("statics", "map", "worst-case"):
            from .statics_cli import run_map, run_statics, run_worst_case

            return {"statics": run_statics, "map": run_map, "worst-case": run_worst_case}[args.cmd](args)
        from .studies.dynamics import default_study, run_laws, write_outputs

        out = Path(args.out)
        if args.cmd == "run" and args.study == "accuracy":
            from .studies.accuracy import accuracy_study

            accuracy_study(out)
            print((out / "report.md").read_text())
            print(f"wrote {out}/summary.json, report.md, accuracy.npz and figures")
            return 0
        if args.cmd == "run":
            summary = default_study(out)
        else:
            unknown = [x for x in args.law if x not in LAWS]
            if unknown:
                raise ValueError(f"--law: unknown tension law(s) {unknown}; expected {list(LAWS)}")
            spec = load_robot(args.robot)
            kind, _, runs = run_laws(
                spec,
                tuple(args.law),
                trajectory=args.trajectory,
                E=args.E,
                E_dma_hz=args.E_dma,
                damping_hz=args.damping_hz,
                unilateral=args.unilateral,
                n_out=args.n_out,
                rtol=args.rtol,
                atol=args.atol,
            )
            summary = write_outputs(out, spec, kind, runs, figures=not args.no_figures)
    except (RobotFileError, ValueError, OSError) as e:
        print(f"cdpr-jax: error: {e}", file=sys.stderr)
        return 2
    _print_summary(summary, out)
    failed = [r["law"] for r in summary["runs"] if not r["solver"]["ok"]]
    if failed:
        print(
            f"cdpr-jax: {len(failed)} run(s) failed ({', '.join(failed)}): see solver in summary.json",
            file=sys.stderr,
        )
        return 1
    return 0


def _print_summary(summary: dict, out: Path) -> None:
    for run in summary["runs"]:
        e = run["max_error_mm"]
        print(
            f"{run['robot']:>13s} {run['trajectory']:9s} {run['law']:14s} max|err| {e['norm']:8.2f} mm "
            f"(x {e['x']:.2f}, y {e['y']:.2f}, z {e['z']:.2f})  max elong "
            f"{max(run['max_elongation_mm']):7.2f} mm  Tmin {run['min_tension_N']:9.1f} N  "
            f"f {run['natural_frequency_hz']['min']:.2f}-{run['natural_frequency_hz']['max']:.2f} Hz  "
            f"slack {run['slack']}  ok {run['solver']['ok']}"
        )
    for c in summary.get("comparisons", []):
        print(
            f"{c['law']} vs {c['reference']}: "
            + json.dumps({k: [round(x, 3) for x in v] for k, v in c.items() if isinstance(v, list)})
        )
    print(f"wrote {out}/summary.json, timeseries.npz and figures")


if __name__ == "__main__":
    sys.exit(main())
