"""The accuracy study (accuracy paper, Sec. 4): the README's main job `cdpr-jax run` on the `am15` preset.

I/O edge, in steps, for one dead-length reading (`accuracy_study`): `table1` (`search.pose_accuracy` at
the Table 1 points P1 and P2: Delta p_n, Delta p_max, delta p, the uncertainty region Omega with its hull
volume and the vertex certificate), `study_sets` (a workspace grid over the frame and a helical print
path) and `plane_sets` (the horizontal planes at 0 m and 7.5 m, each gridded over its accessible region,
found first by `accessible_extent`: coarse passes of the inverse model's accessibility, no direct solve),
`map_sets` (`workspace.worst_case_map`, resumable and chunked: Delta p_n, Delta p_max, delta p; on the
planes also Delta p_z min / max), `compensated_points` (beyond the paper, its Sec. 5 claim: the worst case
left at P1 and P2 when the commanded lengths are the compensated ones, `compensation.compensate`), then
figures, `summary.json` and `report.md`.

`default_study` runs one or both readings of the dead segment (`READINGS`, each into its own
subdirectory) and puts them beside the paper in one `report.md` and `summary.json`: the paper's equations
read literally (`elastic`) give 1.5-3.4x its Table 1; an inextensible dead segment (`rigid`) lands near it
(`docs/reproduction.md`). Both readings share their compiled programs (`batch` passes the rigid one as the
elastic one with an infinite dead-segment stiffness, a leaf), so the second costs its run time only.

The paper's helix (Sec. 4.2, Figs. 11-12) is not given by parameters in the text; ours (`HELIX`) is a
reconstruction: radius 2 m about the vertical axis, from 0.25 m to 13.25 m, 1 m pitch.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from pathlib import Path

import numpy as np

from ..accuracy.maps import field_stats
from ..core.status import failed
from ..core.status import name as status_name
from ..model.robot_file import load_robot
from ..plotting.style import FigureOptions
from .report import json_text

log = logging.getLogger(__name__)

PAPER = {
    "P1": {"p": (0.0, 0.0, 0.0), "dp_max_mm": 29.3, "dp_n_mm": 19.5, "delta_p_mm": 9.8, "omega_m3": 3.126e-6},
    "P2": {
        "p": (0.0, 0.0, 13.25),
        "dp_max_mm": 302.6,
        "dp_n_mm": 214.6,
        "delta_p_mm": 88.3,
        "omega_m3": 1.513e-4,
    },
}
PAPER_MAPS = {"helix_dp_max_mm": [50, 270], "plane_dp_z_max_mm": {"plane_0": 61, "plane_7.5": 40},
              "delta_p_lower_half_mm": 28}
"""The paper's map numbers (acc. Sec. 4.2-4.3): `Delta p_max` along the helix 50-270 mm (Fig. 11), the
largest vertical error on the planes at 0 m and 7.5 m (Fig. 13), `delta p` at most 28 mm in the lower half.
The workspace's smallest and largest `Delta p_max` (Fig. 9) are Table 1's P1 and P2 (`PAPER`)."""
RATIO_BAND = (0.8, 1.2)
"""`map_comparison` flags a ratio ours / paper outside this band (+-20 %)."""
HELIX = {"radius_m": 2.0, "z0_m": 0.25, "z1_m": 13.25, "pitch_m": 1.0}
PLANES = {"plane_0": 0.0, "plane_7.5": 7.5}
"""The planes of acc. Fig. 13: name -> height (m)."""
READINGS = ("elastic", "rigid")
"""The dead-length readings `default_study` runs with `dead_length="both"`, in this order."""
QUANTITIES = ("dp_max_mm", "dp_n_mm", "delta_p_mm", "omega_m3")
COARSE = (25, 3)
"""`accessible_extent`'s coarse passes: grid points per side, number of passes."""

WHY = (
    "The readings differ in the ~15 m dead segment between winch and pulley: the paper's equations read "
    "literally (Eq. 11 and the direct model) make it an elastic catenary, whose stretch adds to the "
    "platform's drop and, under the uncertain E, to its spread; the paper's numbers match a dead length "
    "that does not stretch (rigid, or absent)."
)
DOCS_RATIOS = (
    "docs/reproduction.md: elastic 1.46-3.36x the paper's Table 1; rigid 0.90-1.07x for Delta p_max and "
    "Delta p_n, 0.80-0.90x for delta p, 0.28-0.57x for the Omega volume"
)


def helix_points(n: int) -> np.ndarray:
    z = np.linspace(HELIX["z0_m"], HELIX["z1_m"], n)
    a = 2 * np.pi * (z - HELIX["z0_m"]) / HELIX["pitch_m"]
    return np.stack([HELIX["radius_m"] * np.cos(a), HELIX["radius_m"] * np.sin(a), z], axis=-1)


def study_sets(robot, *, grid=(7, 7, 8), n_helix=120) -> dict[str, np.ndarray]:
    """The map pose sets besides the planes: a workspace grid over the frame and the helical print path."""
    from ..accuracy.maps import box_grid, frame_bounds

    return {"workspace": box_grid(frame_bounds(robot), grid), "helix": helix_points(n_helix)}


def accessible_extent(robot, z: float, *, n: int = COARSE[0], passes: int = COARSE[1]) -> np.ndarray | None:
    """`[[x0, x1], [y0, y1]]` (m): the bounding box of the accessible poses of the horizontal plane at `z`,
    by the inverse model's accessibility only (cheap: no direct solve). First an `n x n` grid over the
    frame; then, `passes - 1` times, each of the box's four sides again on a grid of `m x m` poses
    (`m = (n + 1) // 2`) over the band one step either side of it (and one step beyond the box along the
    side, clipped to the frame), which divides that step by `(m - 1) / 2`. None when no pose of the first
    grid is accessible."""
    from ..accuracy.maps import frame_bounds, plane_grid
    from ..batch import inverse_batch

    def accessible_xy(b, k):
        pts = plane_grid(np.vstack([b, [z, z]]), (k, k), z)
        return pts[np.asarray(inverse_batch(robot, pts).accessible, dtype=bool), :2]

    frame = frame_bounds(robot)[:2]
    xy = accessible_xy(frame, n)
    if len(xy) == 0:
        return None
    found = np.stack([xy.min(axis=0), xy.max(axis=0)], axis=-1)
    step = (frame[:, 1] - frame[:, 0]) / max(n - 1, 1)
    m = max((n + 1) // 2, 3)
    for _ in range(passes - 1):
        grown = np.clip(found + np.stack([-step, step], axis=-1), frame[:, :1], frame[:, 1:])
        new = found.copy()
        for axis in (0, 1):
            for side in (0, 1):
                band = grown.copy()
                band[axis] = np.clip(found[axis, side] + np.array([-1.0, 1.0]) * step[axis], *frame[axis])
                xy = accessible_xy(band, m)
                if len(xy):
                    ends = (min(new[axis, 0], xy[:, axis].min()), max(new[axis, 1], xy[:, axis].max()))
                    new[axis, side] = ends[side]
        found = new
        step = 2 * step / (m - 1)
    return found


def plane_sets(robot, shape=(9, 9), heights: dict[str, float] = PLANES) -> tuple[dict, dict]:
    """The planes of acc. Fig. 13: each an `nx x ny` grid over its accessible region (`accessible_extent`),
    else (no accessible pose found, with a warning) over the frame. Returns `(sets, planes)`: the poses and,
    per plane, `z_m`, `shape`, `bounds_m` (x, y) and `accessible_extent_found`."""
    from ..accuracy.maps import frame_bounds, plane_grid

    sets, planes = {}, {}
    for name, z in heights.items():
        ext = accessible_extent(robot, z)
        if ext is None:
            log.warning("plane z = %g m: no accessible pose on the coarse grid: its panel would be empty "
                        "(gridded over the frame)", z)
        b = frame_bounds(robot)[:2] if ext is None else ext
        sets[name] = plane_grid(np.vstack([b, [z, z]]), tuple(shape), z)
        planes[name] = {"z_m": float(z), "shape": [int(s) for s in shape], "bounds_m": b.tolist(),
                        "accessible_extent_found": ext is not None}
    return sets, planes


def map_sets(robot, box, sets: dict, *, z_range=False, out_dir=None, key=None, progress=True,
             chunk=None) -> dict:
    """`workspace.worst_case_map` (with `z_range` the `Delta p_z` range) over all sets in one resumable
    pass, split back per set. `chunk` defaults to `engine.SMALL`, the package's one call size."""
    from ..accuracy.maps import worst_case_map
    from ..engine import SMALL

    pts = np.concatenate(list(sets.values()))
    res = worst_case_map(robot, box, pts, z_range=z_range, out_dir=out_dir, key=key, chunk=chunk or SMALL,
                         progress=progress)
    parts, s = {}, 0
    for name, p in sets.items():
        parts[name] = {k: v[s : s + len(p)] for k, v in res.items()}
        s += len(p)
    return parts


def table1(robot, box, *, n_interior=128) -> dict[str, dict]:
    """`search.pose_accuracy` (Delta p_n, Delta p_max, delta p, Omega, vertex certificate) at P1 and P2."""
    from ..accuracy.search import pose_accuracy

    return {tag: pose_accuracy(robot, box, PAPER[tag]["p"], n_interior=n_interior) for tag in ("P1", "P2")}


def compensated_points(robot, box) -> dict[str, dict]:
    """The worst case left at the Table 1 points with the compensated commanded lengths (one search for
    both, `workspace.worst_case_chunk(commanded="compensated")`): per point `dp_max_mm`, `delta_p_mm`,
    `residual_mm` (the direct model at those lengths and the nominal moduli, from the pose: the check),
    `status` (the compensation's) and `status_star` (the direct model's at the maximiser)."""
    from ..accuracy.maps import worst_case_chunk
    from ..engine import SMALL

    tags = ("P1", "P2")
    r = worst_case_chunk(robot, box, np.array([PAPER[t]["p"] for t in tags]), chunk=SMALL,
                         commanded="compensated")
    return {
        t: {"dp_max_mm": float(r["dp_max_comp_mm"][i]), "delta_p_mm": float(r["delta_p_comp_mm"][i]),
            "residual_mm": float(r["comp_residual_mm"][i]), "status": status_name(r["comp_status"][i]),
            "status_star": status_name(r["wc_status_comp"][i])}
        for i, t in enumerate(tags)
    }


def study_robot(dead_length: str | None = None, distribution=None):
    """The `am15` preset, with `dead_length` (one of `robot.DEAD_LENGTH_MODELS`) and the tension
    `distribution` (`Robot.with_distribution`) when given."""
    robot = load_robot("am15").robot
    robot = robot if dead_length is None else dataclasses.replace(robot, dead_length=dead_length)
    return robot if distribution is None else robot.with_distribution(distribution)


def accuracy_study(
    out: Path, *, grid=(7, 7, 8), plane=(9, 9), n_helix=120, n_interior=128, progress=True, dead_length=None,
    rel: float = 0.3, options: FigureOptions | None = None, distribution=None,
) -> dict:
    """Run the study for one dead-length reading (`dead_length`, default the preset's) with the tension
    `distribution` (a name or object, `Robot.with_distribution`; default the preset's) into `out`
    (resumable: rerunning reuses finished chunks): `accuracy.npz`, figures (`options`: format, dpi),
    `summary.json`, `report.md`. Returns the summary dict.

    The modulus box is `E_nom +- rel` (acc. Eq. 23); `grid` the workspace grid over the frame, `plane` the
    grid of each plane over its accessible region, `n_helix` poses along the helix, `n_interior` interior
    samples of Omega besides the box's vertices."""
    from ..plotting import accuracy_figures
    from ..uncertainty.box import modulus_box

    t0 = time.perf_counter()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    robot = study_robot(dead_length, distribution)
    box = modulus_box(robot, rel)
    sets = study_sets(robot, grid=grid, n_helix=n_helix)
    psets, planes = plane_sets(robot, plane)
    setup = _setup(robot, box, rel, grid, n_helix, n_interior, planes)
    log.info("accuracy study, dead length %s: Table 1 points P1, P2 (search, Omega, vertex certificate)",
             robot.dead_length)
    points = table1(robot, box, n_interior=n_interior)
    log.info("accuracy study, dead length %s: the worst case left with the compensated lengths at P1, P2",
             robot.dead_length)
    compensated = compensated_points(robot, box)
    key = {"study": "accuracy", "grid": list(grid), "n_helix": n_helix}
    log.info("accuracy study, dead length %s: worst-case maps over %d poses (workspace %s, helix %d), planes "
             "over %d poses", robot.dead_length, sum(len(p) for p in sets.values()),
             " x ".join(map(str, grid)), n_helix, sum(len(p) for p in psets.values()))
    parts = map_sets(robot, box, sets, out_dir=out / "run" / "maps", key=key, progress=progress)
    parts |= map_sets(robot, box, psets, z_range=True, out_dir=out / "run" / "planes", progress=progress,
                      key={"study": "accuracy", "planes": planes})
    omegas = {
        tag: {
            "points": a["omega_points"][~failed(a["omega_status"])],
            "p_ini": a["p_ini"],
            "p_n": a["p_n"],
            "p_star": a["p_ini"] + a["dp_max_vector"],
            "volume": a["omega_volume"],
        }
        for tag, a in points.items()
    }
    summary = _summary(robot, box, points, parts, compensated) | {"setup": setup}
    summary["maps_vs_paper"] = map_comparison(summary)
    np.savez(
        out / "accuracy.npz",
        **{f"{n}/{k}": v for n, d in parts.items() for k, v in d.items()},
        **{f"omega_{t}": o["points"] for t, o in omegas.items()},
        **{f"omega_{t}_{k}": o[k] for t, o in omegas.items() for k in ("p_ini", "p_n", "p_star")},
    )
    figs = accuracy_figures(out, parts, omegas, grid, planes, robot=robot.name,
                            reading=f"dead length {robot.dead_length}", path_xyz=helix_points(2000),
                            options=options)
    summary["figures"] = [p.name for p in figs]
    summary["figure_panels"] = {p.name: c for p, c in figs.items()}
    summary["time_s"] = time.perf_counter() - t0
    (out / "summary.json").write_text(json_text(summary))
    (out / "report.md").write_text(report({robot.dead_length: summary}, figure_dir={robot.dead_length: "."}))
    return summary


def default_study(out: Path, *, dead_length: str = "both", options: FigureOptions | None = None,
                  progress: bool = True, **kw) -> dict:
    """`cdpr-jax run`: `accuracy_study` for each reading of `dead_length` (`"both"`: `READINGS`, else one
    of `robot.DEAD_LENGTH_MODELS`), each into `out/<reading>/` (its own figures, `accuracy.npz`,
    `summary.json`, `report.md`), then `out/summary.json` and `out/report.md` with the readings side by
    side beside the paper. Returns the combined summary: `dead_lengths`, `note` (why the readings
    differ), `table1` (per point: `paper` and, per reading, the single-reading row), `readings` (per
    reading: the single-reading summary without `table1`, and `dir`), `figures` (paths relative to
    `out`), `time_s`."""
    from ..model.robot import DEAD_LENGTH_MODELS

    readings = READINGS if dead_length == "both" else (dead_length,)
    for r in readings:
        if r not in DEAD_LENGTH_MODELS:
            raise ValueError(f"dead length: expected 'both' or one of {list(DEAD_LENGTH_MODELS)}, got {r!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    runs = {}
    for r in readings:
        log.info("accuracy study: dead-length reading %s (%d of %d) into %s", r, len(runs) + 1, len(readings),
                 out / r)
        runs[r] = accuracy_study(out / r, dead_length=r, options=options, progress=progress, **kw)
    first = runs[readings[0]]
    combined = {
        "robot": first["robot"],
        "dead_lengths": list(readings),
        "note": note(runs),
        "E_box_pa": first["E_box_pa"],
        "table1": [
            {"point": row["point"], "p_ini_m": row["p_ini_m"],
             "paper": {k: PAPER[row["point"]][k] for k in QUANTITIES}}
            | {r: _row(runs[r], row["point"]) for r in readings}
            for row in first["table1"]
        ],
        "readings": {r: {"dir": r} | {k: v for k, v in s.items() if k != "table1"} for r, s in runs.items()},
        "figures": [f"{r}/{name}" for r, s in runs.items() for name in s["figures"]],
        "time_s": {r: s["time_s"] for r, s in runs.items()} | {"total": time.perf_counter() - t0},
    }
    (out / "summary.json").write_text(json_text(combined))
    (out / "report.md").write_text(report(runs, figure_dir={r: r for r in readings}))
    return combined




def _row(summary: dict, point: str) -> dict:
    row = next(r for r in summary["table1"] if r["point"] == point)
    return {k: v for k, v in row.items() if k not in ("point", "p_ini_m")}


def _setup(robot, box, rel, grid, n_helix, n_interior, planes) -> dict:
    from ..accuracy.maps import frame_bounds

    return {
        "dead_length": robot.dead_length,
        "distribution": robot.distribution_name,
        "E_box_pa": [float(np.min(box.lo["E"])), float(np.max(box.hi["E"]))],
        "rel": rel,
        "omega_samples": {"vertices": 2**box.size, "interior": n_interior},
        "workspace": {"grid": list(grid), "bounds_m": frame_bounds(robot).tolist(),
                      "n_poses": int(np.prod(grid))},
        "helix": HELIX | {"n_poses": n_helix},
        "planes": planes,
        "plane_extent": f"{COARSE[1]} passes of a {COARSE[0]} x {COARSE[0]} grid of the inverse model's "
        "accessibility",
    }


def _summary(robot, box, points, parts, compensated: dict | None = None) -> dict:
    table = []
    for tag, a in points.items():
        ours = {
            "dp_max_mm": 1e3 * a["dp_max"],
            "dp_n_mm": 1e3 * float(np.linalg.norm(a["dp_n"])),
            "delta_p_mm": 1e3 * float(np.linalg.norm(a["delta_p"])),
            "omega_m3": a["omega_volume"],
        }
        row = {
            "point": tag,
            "p_ini_m": list(PAPER[tag]["p"]),
            "accessible": a["accessible"],
            "status": status_name(a["status_star"]),
            "vertex_max_mm": 1e3 * a["vertex_max"] if "vertex_max" in a else None,
        }
        for k, v in ours.items():
            row[k] = {"ours": v, "paper": PAPER[tag][k], "ratio": v / PAPER[tag][k]}
        if compensated is not None:
            c = compensated[tag]
            row["compensated"] = c | {"dp_max_ratio": c["dp_max_mm"] / ours["dp_max_mm"]}
        table.append(row)
    helix = parts["helix"]
    lower = parts["workspace"]["p_ini"][:, 2] <= 7.5
    lower_d = {k: v[lower] for k, v in parts["workspace"].items()}

    def counts(d):
        return {"n_poses": int(len(d["accessible"])), "n_accessible": int(np.sum(d["accessible"]))}

    def plane(d, name):
        lo, hi = field_stats(d, "dp_z_min_mm"), field_stats(d, "dp_z_max_mm")
        largest = max(abs(lo["min"]), abs(hi["max"])) if lo and hi else None
        return {"dp_z_max_mm": hi, "dp_z_min_mm": lo, "largest_abs_dp_z_mm": largest,
                "paper_largest_abs_dp_z_mm": PAPER_MAPS["plane_dp_z_max_mm"].get(name),
                "accessible_fraction": float(np.mean(d["accessible"]))} | counts(d)

    return {
        "robot": robot.name,
        "dead_length": robot.dead_length,
        "distribution": robot.distribution_name,
        "E_box_pa": [float(np.min(box.lo["E"])), float(np.max(box.hi["E"]))],
        "table1": table,
        "workspace": {f: field_stats(parts["workspace"], f) for f in ("dp_n_mm", "dp_max_mm", "delta_p_mm")}
        | {"accessible_fraction": float(np.mean(parts["workspace"]["accessible"]))}
        | counts(parts["workspace"]),
        "helix": {
            "params": HELIX,
            "dp_max_mm": field_stats(helix, "dp_max_mm"),
            "accessible_fraction": float(np.mean(helix["accessible"])),
            "paper_dp_max_mm": PAPER_MAPS["helix_dp_max_mm"],
        } | counts(helix),
        "planes": {name: plane(parts[name], name) for name in parts if name.startswith("plane_")}
        | {"paper_dp_z_max_mm": PAPER_MAPS["plane_dp_z_max_mm"]},
        "delta_p_lower_half_mm": field_stats(lower_d, "delta_p_mm") | {"paper_max": 28}
        if field_stats(lower_d, "delta_p_mm")
        else None,
    }


def _versus(quantity: str, ours, paper: float) -> dict:
    ours = np.nan if ours is None else float(ours)
    ratio = ours / paper
    lo, hi = RATIO_BAND
    flag = "-" if not np.isfinite(ratio) else "ok" if lo <= ratio <= hi else "outside +-20 %"
    return {"quantity": quantity, "paper": paper, "ours": ours, "ratio": ratio, "flag": flag}


def map_comparison(summary: dict) -> list[dict]:
    """The maps' numbers beside the paper's (`PAPER_MAPS`, and Table 1's P1 / P2 for the workspace's range):
    per quantity `paper`, `ours` (NaN where the map has no accessible pose), `ratio` ours / paper and
    `flag` ("ok" inside `RATIO_BAND`, "outside +-20 %" outside it, "-" without a value). `summary`: an
    `accuracy_study` summary (`workspace`, `helix`, `planes`, `delta_p_lower_half_mm`)."""
    get = lambda st, k: None if not st else st[k]  # noqa: E731
    ws, hx = summary["workspace"]["dp_max_mm"], summary["helix"]["dp_max_mm"]
    rows = [
        _versus("workspace `Delta p_max`, min (mm)", get(ws, "min"), PAPER["P1"]["dp_max_mm"]),
        _versus("workspace `Delta p_max`, max (mm)", get(ws, "max"), PAPER["P2"]["dp_max_mm"]),
        _versus("helix `Delta p_max`, min (mm)", get(hx, "min"), PAPER_MAPS["helix_dp_max_mm"][0]),
        _versus("helix `Delta p_max`, max (mm)", get(hx, "max"), PAPER_MAPS["helix_dp_max_mm"][1]),
    ]
    for name, paper in PAPER_MAPS["plane_dp_z_max_mm"].items():
        plane = summary["planes"].get(name)
        rows.append(_versus(f"plane {PLANES[name]:g} m: largest \\|`Delta p_z`\\| (mm)",
                            get(plane, "largest_abs_dp_z_mm"), paper))
    rows.append(_versus("`delta p` in the lower half (z <= 7.5 m), max (mm)",
                        get(summary["delta_p_lower_half_mm"], "max"), PAPER_MAPS["delta_p_lower_half_mm"]))
    return rows


def _ratio_range(summary: dict, keys) -> tuple[float, float] | None:
    r = [row[k]["ratio"] for row in summary["table1"] for k in keys if np.isfinite(row[k]["ratio"])]
    return (min(r), max(r)) if r else None


def note(runs: dict) -> str:
    """`WHY`, with the ratio ranges to the paper's Table 1 of the readings run (`runs`: reading -> summary),
    or those of docs/reproduction.md where a reading is missing."""
    parts = []
    for r, s in runs.items():
        groups = (("Delta p_max and Delta p_n", ("dp_max_mm", "dp_n_mm")), ("delta p", ("delta_p_mm",)),
                  ("the Omega volume", ("omega_m3",)))
        ranges = [(g, _ratio_range(s, k)) for g, k in groups]
        parts.append(f"{r}: " + ", ".join(f"{rg[0]:.2f}-{rg[1]:.2f}x for {g}" for g, rg in ranges if rg))
    missing = [r for r in READINGS if r not in runs]
    text = f"{WHY} In this run, ours / paper: " + "; ".join(parts) + "."
    if missing:
        text += f" This run leaves out {', '.join(missing)} (`--dead-length both` runs it); {DOCS_RATIOS}."
    return text


def _fmt(v, spec=".4g") -> str:
    return "-" if v is None or not np.isfinite(v) else format(v, spec)


def _stats(st: dict | None, unit="mm") -> str:
    if not st:
        return "no accessible pose"
    at = lambda p: "(" + ", ".join(f"{c:g}" for c in np.round(p, 2)) + ") m"  # noqa: E731
    return f"{st['min']:.1f} {unit} at {at(st['argmin_m'])} .. {st['max']:.1f} {unit} at {at(st['argmax_m'])}"


def maps_lines(runs: dict, setup: dict) -> list[str]:
    """The report's maps section: `map_comparison` of each reading beside the paper (ours, ratio, flag),
    then where the extremes lie and how many poses are accessible (`setup`: the study's, for the planes)."""
    readings = list(runs)
    lo, hi = RATIO_BAND
    lines = ["## Maps", "",
             f"Ours beside the paper's numbers; flag: the ratio ours / paper outside {lo:g}-{hi:g} "
             "(+-20 %).", "",
             "| quantity | paper | " + " | ".join(f"ours, {r} | ratio | flag" for r in readings) + " |",
             "|---|---|" + "---|---|---|" * len(readings)]
    tables = [map_comparison(runs[r]) for r in readings]
    for rows in zip(*tables, strict=True):
        cells = [f"{_fmt(v['ours'], '.1f')} | {_fmt(v['ratio'], '.3f')} | {v['flag']}" for v in rows]
        lines.append(f"| {rows[0]['quantity']} | {rows[0]['paper']:.4g} | " + " | ".join(cells) + " |")
    lines += ["", "| where and how many | " + " | ".join(readings) + " |", "|---|" + "---|" * len(readings)]
    rows = [
        ("workspace `Delta p_max`", lambda s: _stats(s["workspace"]["dp_max_mm"])),
        ("workspace accessible poses",
         lambda s: f"{s['workspace']['n_accessible']} of {s['workspace']['n_poses']}"),
        ("helix `Delta p_max`", lambda s: _stats(s["helix"]["dp_max_mm"])),
        ("helix accessible poses", lambda s: f"{s['helix']['n_accessible']} of {s['helix']['n_poses']}"),
    ]
    for name, p in setup["planes"].items():
        rows.append((f"plane {p['z_m']:g} m accessible poses",
                     lambda s, n=name: f"{s['planes'][n]['n_accessible']} of {s['planes'][n]['n_poses']}"))
    for label, f in rows:
        lines.append(f"| {label} | " + " | ".join(f(runs[r]) for r in readings) + " |")
    return lines


def report(runs: dict, figure_dir: dict | None = None) -> str:
    """`report.md` for one or more readings (`runs`: reading -> `accuracy_study` summary): what the run
    shows (box, points, grids), Table 1 beside the paper, the maps, the figures, why the readings differ."""
    readings = list(runs)
    first = runs[readings[0]]
    st = first["setup"]
    lines = [
        f"# Accuracy study: {first['robot']}, dead length {' and '.join(readings)}",
        "",
        "What this run shows (accuracy paper, Sec. 4): the worst-case error `Delta p_max` (Eq. 25) over the "
        f"modulus box E in [{st['E_box_pa'][0] / 1e9:.2f}, {st['E_box_pa'][1] / 1e9:.2f}] GPa "
        f"(E_nom +- {100 * st['rel']:g} %, acc. Eq. 23, each of the 4 cables independently), `Delta p_n` "
        "(nominal E) and `delta p` = `Delta p_max - Delta p_n`, and the uncertainty region Omega (convex "
        f"hull of the positions at the box's {st['omega_samples']['vertices']} vertices and "
        f"{st['omega_samples']['interior']} interior samples) at the Table 1 points P1 (0, 0, 0) m and P2 "
        f"(0, 0, 13.25) m; `Delta p_max` over a {' x '.join(map(str, st['workspace']['grid']))} grid of the "
        f"frame ({st['workspace']['n_poses']} poses) and along the helix ({st['helix']['n_poses']} poses, "
        f"radius {HELIX['radius_m']:g} m, {HELIX['z0_m']:g}-{HELIX['z1_m']:g} m, pitch {HELIX['pitch_m']:g} "
        "m, reconstructed); `Delta p_z` min / max over the box on the planes "
        + ", ".join(
            f"z = {p['z_m']:g} m ({p['shape'][0]} x {p['shape'][1]} over x, y in "
            f"[{p['bounds_m'][0][0]:.2f}, {p['bounds_m'][0][1]:.2f}] x [{p['bounds_m'][1][0]:.2f}, "
            f"{p['bounds_m'][1][1]:.2f}] m)"
            for p in st["planes"].values()
        )
        + f", each gridded over the bounding box of its accessible region (found by {st['plane_extent']}).",
        "",
        "## Table 1",
        "",
        "| point | quantity | paper | " + " | ".join(f"ours, {r} | ratio" for r in readings) + " |",
        "|---|---|---|" + "---|---|" * len(readings),
    ]
    for i, row in enumerate(first["table1"]):
        for k in QUANTITIES:
            vals = [runs[r]["table1"][i][k] for r in readings]
            cells = [f"{_fmt(v['ours'])} | {_fmt(v['ratio'], '.3f')}" for v in vals]
            paper = f"{PAPER[row['point']][k]:.4g}"
            lines.append(f"| {row['point']} | {k} | {paper} | " + " | ".join(cells) + " |")
        status = [f"{runs[r]['table1'][i]['status']} | -" for r in readings]
        lines.append(f"| {row['point']} | status at the maximiser | - | " + " | ".join(status) + " |")
    rows_t1 = [row for r in readings for row in runs[r]["table1"]]
    outside = sorted({row["point"] for row in rows_t1 if row["status"] == "outside_frame"})
    if outside:
        lines += ["", f"`outside_frame` at the maximiser ({', '.join(outside)}): the pose lies on the "
                  "frame's boundary (P1 on the floor, z = 0) and the platform, hanging free in the model, "
                  "settles outside the frame box; the errors are those of the free-hanging equilibrium (a "
                  "real platform would touch the floor)."]
    comp = [(r, row) for r in readings for row in runs[r]["table1"] if "compensated" in row]
    if comp:
        lines += ["", "## Compensated lengths at the Table 1 points (beyond the paper)", "",
                  "The commanded lengths are the compensated ones (`cdpr-jax compensate`: the direct model "
                  "with the nominal moduli lands on the pose; residual below), not the rigid inverse "
                  "model's: `Delta p_max` over the same box is what remains.", "",
                  "| point | dead length | `Delta p_max` rigid lengths (mm) | `Delta p_max` compensated (mm) "
                  "| ratio | `delta p` compensated (mm) | residual (mm) | status |",
                  "|---|---|---|---|---|---|---|---|"]
        for r, row in comp:
            c = row["compensated"]
            lines.append(f"| {row['point']} | {r} | {_fmt(row['dp_max_mm']['ours'], '.1f')} | "
                         f"{_fmt(c['dp_max_mm'], '.1f')} | {_fmt(c['dp_max_ratio'], '.3f')} | "
                         f"{_fmt(c['delta_p_mm'], '.1f')} | {_fmt(c['residual_mm'], '.1e')} | {c['status']}, "
                         f"{c['status_star']} at the maximiser |")
    lines += ["", note(runs), "", *maps_lines(runs, st)]
    lines += ["", "## Figures", ""]
    for r in readings:
        d = (figure_dir or {}).get(r, ".")
        prefix = "" if d == "." else f"{d}/"
        lines.append(f"- {r}: " + ", ".join(f"`{prefix}{n}`" for n in runs[r]["figures"]))
    lines += [
        "",
        "Run time: " + ", ".join(f"{r} {runs[r]['time_s']:.0f} s" for r in readings)
        + " (the first reading run pays the compilation, when the cache is empty; the readings share "
        "their programs).",
        "",
        "The paper's helix parameters are not in its text: ours is a reconstruction "
        "(`cdpr_jax.studies.accuracy.HELIX`). See docs/reproduction.md for the readings.",
        "",
    ]
    return "\n".join(lines)
