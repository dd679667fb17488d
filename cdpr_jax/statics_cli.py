"""CLI edge of the statics: `cdpr-jax statics` and `cdpr-jax map` (argument validation, printing, files).

Everything here runs before (or after) the jitted numerical core in `statics` and `workspace`: arguments
are checked and turned into clear `ValueError`s first.
"""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np

from .robot import Robot
from .robot_file import RobotSpec, load_robot
from .statics import STATUS


def parse_floats(text: str, name: str, n: int | tuple[int, ...] | None = None) -> list[float]:
    """`"1,2,3"` -> floats, all finite; `n` the allowed count(s)."""
    try:
        vals = [float(x) for x in text.split(",")]
    except ValueError:
        raise ValueError(f"{name}: expected comma-separated numbers, got {text!r}") from None
    counts = (n,) if isinstance(n, int) else n
    if counts is not None and len(vals) not in counts:
        raise ValueError(
            f"{name}: expected {' or '.join(map(str, counts))} numbers, got {len(vals)} in {text!r}"
        )
    if not all(math.isfinite(v) for v in vals):
        raise ValueError(f"{name}: numbers must be finite, got {text!r}")
    return vals


def robot_from_args(args) -> tuple[RobotSpec, Robot, np.ndarray | None]:
    """The robot with the `--dead-length` override and the `--E` moduli (validated)."""
    spec = load_robot(args.robot)
    robot = spec.robot
    if args.dead_length is not None and args.dead_length != robot.dead_length:
        if robot.pulley.kind == "point" and args.dead_length != "none":
            if np.allclose(np.asarray(robot.winch_exits), np.asarray(robot.exits)):
                raise ValueError(
                    f"--dead-length {args.dead_length}: robot {robot.name!r} has no winch exits "
                    "(winch.exits_m) to make a dead segment from"
                )
        robot = dataclasses.replace(robot, dead_length=args.dead_length)
    E = None
    if args.E is not None:
        vals = parse_floats(args.E, "--E", (1, robot.n_cables))
        if any(v <= 0 for v in vals):
            raise ValueError(f"--E: moduli must be > 0 Pa, got {args.E}")
        E = np.broadcast_to(np.asarray(vals, dtype=float), (robot.n_cables,)).copy()
    return spec, robot, E


def _inside(robot: Robot, p) -> bool:
    lo, hi = np.asarray(robot.frame_min), np.asarray(robot.frame_max)
    return bool(np.all(np.asarray(p) >= lo - 1e-9) and np.all(np.asarray(p) <= hi + 1e-9))


def statics_report(robot: Robot, p_ini, E=None) -> dict:
    """Inverse model at `p_ini`, then the direct model on its lengths: a JSON-able dict."""
    import jax

    from .statics import direct_geometry, inverse_geometry

    inv = jax.jit(inverse_geometry)(robot, np.asarray(p_ini, dtype=float))
    dg = jax.jit(lambda L, E, g: direct_geometry(robot, L, E, g, solver="auto"))(
        inv.lengths, None if E is None else np.asarray(E), inv
    )
    deg = lambda x: np.degrees(np.asarray(x)).tolist()  # noqa: E731
    dp = 1e3 * (np.asarray(dg.p) - np.asarray(p_ini, dtype=float))
    return {
        "robot": robot.name,
        "dead_length": robot.dead_length,
        "pulley": robot.pulley.kind,
        "E_pa": np.asarray(robot.E if E is None else E).tolist(),
        "p_ini_m": list(map(float, p_ini)),
        "inverse": {
            "L_T_m": np.asarray(inv.lengths).tolist(),
            "tension_N": np.asarray(inv.tension).tolist(),
            "useful_length_m": np.asarray(inv.useful_length).tolist(),
            "dead_length_m": np.asarray(inv.dead_length).tolist(),
            "wrap_length_m": np.asarray(inv.wrap_length).tolist(),
            "alpha_deg": deg(inv.alpha),
            "beta_deg": deg(inv.beta),
            "gamma_deg": deg(inv.gamma),
            "theta_deg": deg(inv.theta),
            "f_c_N": np.asarray(inv.f_c).tolist(),
            "f_p_N": np.asarray(inv.f_p).tolist(),
            "accessible": bool(inv.accessible),
            "status": STATUS[int(inv.status)],
        },
        "direct": {
            "p_m": np.asarray(dg.p).tolist(),
            "tension_N": np.asarray(dg.tension).tolist(),
            "tension_platform_N": np.asarray(dg.tension_platform).tolist(),
            "useful_length_m": np.asarray(dg.useful_length).tolist(),
            "dead_length_m": np.asarray(dg.dead_length).tolist(),
            "alpha_deg": deg(dg.alpha),
            "beta_deg": deg(dg.beta),
            "gamma_deg": deg(dg.gamma),
            "theta_deg": deg(dg.theta),
            "f_c_N": np.asarray(dg.f_c).tolist(),
            "f_p_N": np.asarray(dg.f_p).tolist(),
            "residual": float(dg.residual),
            "iterations": int(dg.iterations),
            "status": STATUS[int(dg.status)],
        },
        "dp_n_mm": {"vector": dp.tolist(), "norm": float(np.linalg.norm(dp))},
    }


def run_statics(args) -> int:
    _, robot, E = robot_from_args(args)
    p_ini = parse_floats(args.at, "--at", 3)
    if not _inside(robot, p_ini):
        raise ValueError(
            f"--at: {p_ini} is outside the frame {np.asarray(robot.frame_min).tolist()}.."
            f"{np.asarray(robot.frame_max).tolist()} of robot {robot.name!r}"
        )
    rep = statics_report(robot, p_ini, E)
    if args.json:
        print(json.dumps(rep, indent=2, allow_nan=False))
    else:
        inv, dg = rep["inverse"], rep["direct"]
        f = lambda xs, k=2: "[" + ", ".join(f"{x:.{k}f}" for x in xs) + "]"  # noqa: E731
        head = f"robot {rep['robot']} ({rep['pulley']} pulleys, dead length {rep['dead_length']})"
        print(head)
        print(
            f"p_ini       {f(rep['p_ini_m'], 4)} m   accessible {inv['accessible']}  "
            f"IGM status {inv['status']}"
        )
        print(f"L_T         {f(inv['L_T_m'], 6)} m")
        print(
            f"tensions    {f(inv['tension_N'])} N (inverse)   {f(dg['tension_N'])} N (direct, at the sheave)"
        )
        print(f"alpha       {f(inv['alpha_deg'])} deg   beta {f(inv['beta_deg'])} deg")
        print(f"gamma       {f(inv['gamma_deg'])} deg   theta {f(inv['theta_deg'])} deg")
        for i, (fc, fp) in enumerate(zip(inv["f_c_N"], inv["f_p_N"], strict=True)):
            print(f"pulley {i}    f_c {f(fc)} N   f_p {f(fp)} N")
        print(f"p           {f(dg['p_m'], 6)} m   status {dg['status']} ({dg['iterations']} Newton steps)")
        d = rep["dp_n_mm"]
        print(f"dp_n_mm     {f(d['vector'])}   norm {d['norm']:.3f}")
    return 0 if rep["direct"]["status"] != "not_converged" else 1


def map_points(robot: Robot, args) -> tuple[np.ndarray, tuple[int, int, int], np.ndarray]:
    from .workspace import box_grid, frame_bounds

    if args.plane is not None:
        nx, ny = (int(v) for v in parse_floats(args.grid, "--grid", (2, 3))[:2])
        shape = (nx, ny, 1)
    else:
        vals = parse_floats(args.grid, "--grid", 3)
        shape = tuple(int(v) for v in vals)
        if any(v != int(v) for v in vals):
            raise ValueError(f"--grid: expected integers, got {args.grid!r}")
    if any(n < 1 for n in shape) or math.prod(shape) > 50_000_000:
        raise ValueError(f"--grid: counts must be >= 1 (and at most 5e7 poses), got {args.grid!r}")
    if args.bounds is None:
        bounds = frame_bounds(robot)
    else:
        bounds = np.asarray(parse_floats(args.bounds, "--bounds", 6)).reshape(3, 2)
        if np.any(bounds[:, 0] > bounds[:, 1]):
            raise ValueError(f"--bounds: need X0 <= X1, Y0 <= Y1, Z0 <= Z1, got {args.bounds!r}")
    if args.plane is not None:
        bounds = bounds.copy()
        bounds[2] = (args.plane, args.plane)
    lo, hi = np.asarray(robot.frame_min), np.asarray(robot.frame_max)
    if np.any(bounds[:, 0] < lo - 1e-9) or np.any(bounds[:, 1] > hi + 1e-9):
        raise ValueError(
            f"--bounds/--plane: the grid {bounds.tolist()} leaves the frame {lo.tolist()}..{hi.tolist()}"
        )
    if args.chunk < 1:
        raise ValueError(f"--chunk: must be >= 1, got {args.chunk}")
    return box_grid(bounds, shape), shape, bounds


def summarise_fields(res: dict, fields) -> dict:
    """min / median / max (and where) of per-pose fields over the accessible poses where they are finite."""
    out = {}
    for f in fields:
        v = res.get(f)
        if v is None:
            continue
        ok = res["accessible"] & np.isfinite(v)
        if ok.any():
            d, pts = v[ok], res["p_ini"][ok]
            out[f] = {
                "min": float(d.min()),
                "median": float(np.median(d)),
                "max": float(d.max()),
                "argmin_m": pts[np.argmin(d)].tolist(),
                "argmax_m": pts[np.argmax(d)].tolist(),
            }
    return out


def run_map(args) -> int:
    from .workspace import statics_map, summarise_map

    spec, robot, E = robot_from_args(args)
    pts, shape, bounds = map_points(robot, args)
    if E is not None:
        import equinox as eqx

        robot = eqx.tree_at(lambda r: r.E, robot, np.asarray(E))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    key = {"grid": list(shape), "bounds": bounds.tolist(), "command": "map"}
    if args.worst_case:
        from .uncertainty import worst_case_chunk
        from .workspace import _digest, run_chunked

        box = box_from_args(robot, args, args.bounds_E)
        key.update(worst_case=True, box=_digest(box), robot=_digest(robot), dead_length=robot.dead_length)
        z_range = args.plane is not None
        res = run_chunked(
            lambda p: worst_case_chunk(robot, box, p, z_range=z_range, chunk=args.chunk),
            pts,
            out_dir=out,
            key=key,
            chunk=args.chunk,
            progress=not args.no_progress,
            desc="worst case",
        )
    else:
        res = statics_map(robot, pts, out_dir=out, key=key, chunk=args.chunk, progress=not args.no_progress)
    np.savez(out / "map.npz", shape=np.asarray(shape), bounds=bounds, **res)
    summary = {
        "robot": robot.name,
        "dead_length": robot.dead_length,
        "grid": list(shape),
        "bounds_m": bounds.tolist(),
        **summarise_map(res),
    }
    if args.worst_case:
        summary.update(summarise_fields(res, ("dp_max_mm", "delta_p_mm", "dp_z_min_mm", "dp_z_max_mm")))
    if not args.no_figures:
        from .plotting import map_figures

        figs = map_figures(out, robot.name, res, shape)
        if args.worst_case:
            figs += map_figures(
                out, robot.name, res, shape, field="dp_max_mm", label=r"$\Delta p_{max}$ (mm)"
            )
        summary["figures"] = [p.name for p in figs]
    (out / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False))
    d = summary.get("dp_n_mm")
    print(
        f"{robot.name}: {summary['n_poses']} poses, accessible {100 * summary['accessible_fraction']:.1f} %, "
        f"solver failures {summary['solver_failures']}"
        + (f", dp_n min {d['min']:.2f} / median {d['median']:.2f} / max {d['max']:.2f} mm" if d else "")
    )
    print(f"wrote {out}/map.npz, summary.json" + ("" if args.no_figures else " and figures"))
    return 0 if summary["solver_failures"] == 0 else 1


def box_from_args(robot: Robot, args, text: str | None = None):
    from .uncertainty import make_box, modulus_box

    text = text if text is not None else getattr(args, "bounds", None)
    if text is not None:
        lo, hi = parse_floats(text, "--bounds", 2)
        if lo <= 0 or hi <= 0:
            raise ValueError(f"--bounds: moduli must be > 0 Pa, got {text}")
        if lo > hi:
            raise ValueError(f"--bounds: EMIN > EMAX ({lo:g} > {hi:g})")
        return make_box(robot, {"E": (lo, hi)})
    if not (0 <= args.rel < 1):
        raise ValueError(f"--rel: must be in [0, 1), got {args.rel}")
    return modulus_box(robot, args.rel)


def run_worst_case(args) -> int:
    from .uncertainty import pose_accuracy

    _, robot, E = robot_from_args(args)
    if E is not None:
        robot = robot.with_modulus(E)
    p_ini = parse_floats(args.at, "--at", 3)
    if not _inside(robot, p_ini):
        raise ValueError(
            f"--at: {p_ini} is outside the frame {np.asarray(robot.frame_min).tolist()}.."
            f"{np.asarray(robot.frame_max).tolist()} of robot {robot.name!r}"
        )
    box = box_from_args(robot, args)
    r = pose_accuracy(robot, box, p_ini)
    mm = lambda v: (1e3 * np.asarray(v)).tolist()  # noqa: E731
    rep = {
        "robot": robot.name,
        "dead_length": robot.dead_length,
        "p_ini_m": list(map(float, p_ini)),
        "E_min_pa": np.asarray(box.lo["E"]).tolist(),
        "E_max_pa": np.asarray(box.hi["E"]).tolist(),
        "accessible": r["accessible"],
        "dp_max_mm": 1e3 * r["dp_max"],
        "dp_max_vector_mm": mm(r["dp_max_vector"]),
        "dp_n_mm": float(1e3 * np.linalg.norm(r["dp_n"])),
        "dp_n_vector_mm": mm(r["dp_n"]),
        "delta_p_mm": float(1e3 * np.linalg.norm(r["delta_p"])),
        "delta_p_vector_mm": mm(r["delta_p"]),
        "delta_p_max_mm": 1e3 * r["delta_p_max"],
        "E_star_pa": np.asarray(r["theta_star"]["E"]).tolist(),
        "omega_volume_m3": r["omega_volume"],
        "vertex_max_mm": 1e3 * r["vertex_max"] if "vertex_max" in r else None,
        "gap_mm": 1e3 * r["gap"] if "gap" in r else None,
        "iterations": r["iterations"],
        "failed_solves": r["n_failed"],
        "status": STATUS[r["status_star"]],
        "status_nominal": STATUS[r["dgm_status_nominal"]],
    }
    if args.json:
        print(json.dumps(rep, indent=2, allow_nan=False))
    else:
        print(
            f"robot {rep['robot']} (dead length {rep['dead_length']}), p_ini {rep['p_ini_m']} m, "
            f"accessible {rep['accessible']}"
        )
        print(f"E box       {np.min(rep['E_min_pa']):.4g} .. {np.max(rep['E_max_pa']):.4g} Pa")
        print(
            f"dp_max_mm   {rep['dp_max_mm']:.3f}"
            + (
                f"  (vertex max {rep['vertex_max_mm']:.3f}, gap {rep['gap_mm']:.2e})"
                if rep["vertex_max_mm"] is not None
                else ""
            )
        )
        print(
            f"dp_n_mm     {rep['dp_n_mm']:.3f}   delta_p_mm {rep['delta_p_mm']:.3f}   "
            f"max |delta p| over Omega {rep['delta_p_max_mm']:.3f}"
        )
        print(f"E_star_pa   {', '.join(f'{e:.4g}' for e in rep['E_star_pa'])}")
        print(
            f"omega_volume_m3 {rep['omega_volume_m3']:.4e}   iterations {rep['iterations']}   "
            f"failed solves {rep['failed_solves']}   status {rep['status']}"
        )
    return 0 if rep["status"] != "not_converged" else 1
