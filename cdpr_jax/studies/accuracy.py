"""The accuracy study (accuracy paper, Sec. 4): the README's main job `cdpr-jax run` on the `am15` preset.

I/O edge, in steps: `table1` (`search.pose_accuracy` at the Table 1 points P1 and P2: Delta p_n,
Delta p_max, delta p, the uncertainty region Omega with its hull volume and the vertex certificate),
`study_sets` (a workspace grid, a helical print path, the horizontal planes at 0 m and 7.5 m), `map_sets`
(`workspace.worst_case_map` over all of them in one resumable chunked pass: Delta p_n, Delta p_max,
delta p, Delta p_z min / max per pose), then figures, `summary.json` and `report.md`.

The paper's helix (Sec. 4.2, Figs. 11-12) is not given by parameters in the text; ours (`HELIX`) is a
reconstruction: radius 2 m about the vertical axis, from 0.25 m to 13.25 m, 1 m pitch.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import numpy as np

from ..robot_file import load_robot
from ..status import failed
from ..status import name as status_name
from ..workspace import field_stats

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
HELIX = {"radius_m": 2.0, "z0_m": 0.25, "z1_m": 13.25, "pitch_m": 1.0}


def helix_points(n: int) -> np.ndarray:
    z = np.linspace(HELIX["z0_m"], HELIX["z1_m"], n)
    a = 2 * np.pi * (z - HELIX["z0_m"]) / HELIX["pitch_m"]
    return np.stack([HELIX["radius_m"] * np.cos(a), HELIX["radius_m"] * np.sin(a), z], axis=-1)


def study_sets(robot, *, grid=(7, 7, 8), plane=(7, 7), n_helix=40) -> dict[str, np.ndarray]:
    """The map pose sets: a workspace grid, the helical print path, the planes at 0 m and 7.5 m."""
    from ..workspace import box_grid, frame_bounds, plane_grid

    bounds = frame_bounds(robot)
    return {
        "workspace": box_grid(bounds, grid),
        "helix": helix_points(n_helix),
        "plane_0": plane_grid(bounds, plane, 0.0),
        "plane_7.5": plane_grid(bounds, plane, 7.5),
    }


def map_sets(robot, box, sets: dict, *, out_dir=None, key=None, progress=True, chunk=256) -> dict:
    """`workspace.worst_case_map` (with the `Delta p_z` range) over all sets in one resumable pass,
    split back per set."""
    from ..workspace import worst_case_map

    pts = np.concatenate(list(sets.values()))
    res = worst_case_map(robot, box, pts, z_range=True, out_dir=out_dir, key=key, chunk=chunk,
                         progress=progress)
    parts, s = {}, 0
    for name, p in sets.items():
        parts[name] = {k: v[s : s + len(p)] for k, v in res.items()}
        s += len(p)
    return parts


def table1(robot, box, *, n_interior=128) -> dict[str, dict]:
    """`search.pose_accuracy` (Delta p_n, Delta p_max, delta p, Omega, vertex certificate) at P1 and P2."""
    from ..search import pose_accuracy

    return {tag: pose_accuracy(robot, box, PAPER[tag]["p"], n_interior=n_interior) for tag in ("P1", "P2")}


def accuracy_study(
    out: Path, *, grid=(7, 7, 8), plane=(7, 7), n_helix=40, n_interior=128, progress=True, dead_length=None,
    rel: float = 0.3,
) -> dict:
    """Run the study into `out` (resumable: rerunning reuses finished chunks). Returns the summary dict.

    The modulus box is `E_nom +- rel` (acc. Eq. 23)."""
    import dataclasses

    from ..plotting import accuracy_figures
    from ..uncertainty import modulus_box

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    robot = load_robot("am15").robot
    if dead_length is not None:
        robot = dataclasses.replace(robot, dead_length=dead_length)
    box = modulus_box(robot, rel)
    sets = study_sets(robot, grid=grid, plane=plane, n_helix=n_helix)
    key = {"study": "accuracy", "grid": list(grid), "plane": list(plane), "n_helix": n_helix}
    log.info("accuracy study: Table 1 points P1, P2 (search, Omega, vertex certificate)")
    points = table1(robot, box, n_interior=n_interior)
    log.info("accuracy study: worst-case maps over %d poses", sum(len(p) for p in sets.values()))
    parts = map_sets(robot, box, sets, out_dir=out / "run", key=key, progress=progress)
    omegas = {
        tag: {
            "points": a["omega_points"][~failed(a["omega_status"])],
            "p_n": a["p_n"],
            "volume": a["omega_volume"],
        }
        for tag, a in points.items()
    }
    summary = _summary(robot, box, points, parts)
    np.savez(
        out / "accuracy.npz",
        **{f"{n}/{k}": v for n, d in parts.items() for k, v in d.items()},
        **{f"omega_{t}": o["points"] for t, o in omegas.items()},
    )
    summary["figures"] = [p.name for p in accuracy_figures(out, parts, omegas, grid, plane)]
    (out / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False))
    (out / "report.md").write_text(_report(summary))
    return summary


def _summary(robot, box, points, parts) -> dict:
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
        table.append(row)
    helix = parts["helix"]
    lower = parts["workspace"]["p_ini"][:, 2] <= 7.5
    lower_d = {k: v[lower] for k, v in parts["workspace"].items()}
    return {
        "robot": robot.name,
        "dead_length": robot.dead_length,
        "E_box_pa": [float(np.min(box.lo["E"])), float(np.max(box.hi["E"]))],
        "table1": table,
        "workspace": {f: field_stats(parts["workspace"], f) for f in ("dp_n_mm", "dp_max_mm", "delta_p_mm")}
        | {"accessible_fraction": float(np.mean(parts["workspace"]["accessible"]))},
        "helix": {
            "params": HELIX,
            "dp_max_mm": field_stats(helix, "dp_max_mm"),
            "accessible_fraction": float(np.mean(helix["accessible"])),
            "paper_dp_max_mm": [50, 270],
        },
        "planes": {
            name: {
                "dp_z_max_mm": field_stats(parts[name], "dp_z_max_mm"),
                "dp_z_min_mm": field_stats(parts[name], "dp_z_min_mm"),
                "accessible_fraction": float(np.mean(parts[name]["accessible"])),
            }
            for name in ("plane_0", "plane_7.5")
        }
        | {"paper_dp_z_max_mm": {"plane_0": 61, "plane_7.5": 40}},
        "delta_p_lower_half_mm": field_stats(lower_d, "delta_p_mm") | {"paper_max": 28}
        if field_stats(lower_d, "delta_p_mm")
        else None,
    }


def _report(s: dict) -> str:
    lines = [
        f"# Accuracy study: {s['robot']} (dead length {s['dead_length']}, E in "
        f"[{s['E_box_pa'][0]:.4g}, {s['E_box_pa'][1]:.4g}] Pa)",
        "",
        "| point | quantity | ours | paper | ratio |",
        "|---|---|---|---|---|",
    ]
    for row in s["table1"]:
        for k in ("dp_max_mm", "dp_n_mm", "delta_p_mm", "omega_m3"):
            v = row[k]
            lines.append(f"| {row['point']} | {k} | {v['ours']:.4g} | {v['paper']:.4g} | {v['ratio']:.3f} |")
    w = s["workspace"]
    if w["dp_max_mm"]:
        lines += [
            "",
            f"Workspace (accessible fraction {w['accessible_fraction']:.3f}): Delta p_max "
            f"{w['dp_max_mm']['min']:.1f} mm at {w['dp_max_mm']['argmin_m']} .. "
            f"{w['dp_max_mm']['max']:.1f} mm at {w['dp_max_mm']['argmax_m']}.",
        ]
    h = s["helix"]["dp_max_mm"]
    if h:
        lines.append(f"Helix: Delta p_max {h['min']:.1f} .. {h['max']:.1f} mm (paper 50 .. 270 mm).")
    for name in ("plane_0", "plane_7.5"):
        p = s["planes"][name]["dp_z_max_mm"]
        q = s["planes"][name]["dp_z_min_mm"]
        if p and q:
            lines.append(
                f"Plane {name[6:]} m: Delta p_z in [{q['min']:.1f}, {p['max']:.1f}] mm "
                f"(paper: largest |Delta p_z| {s['planes']['paper_dp_z_max_mm'][name]} mm)."
            )
    d = s["delta_p_lower_half_mm"]
    if d:
        lines.append(f"delta p in the lower half: at most {d['max']:.1f} mm (paper 28 mm).")
    lines += [
        "",
        "The paper's helix parameters are not in its text: ours is a reconstruction "
        "(`cdpr_jax.studies.accuracy.HELIX`). See docs/reproduction.md for the readings.",
        "",
    ]
    return "\n".join(lines)
