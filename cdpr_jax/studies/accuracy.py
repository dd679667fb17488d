"""The accuracy study (accuracy paper, Sec. 4): the README's main job `cdpr-jax run` on the `am15` preset.

I/O edge: builds the pose sets (Table 1 points P1 and P2, a workspace grid, a helical print path, the
horizontal planes at 0 m and 7.5 m), runs `uncertainty.worst_case_chunk` over all of them in one
resumable chunked pass (Delta p_n, Delta p_max, delta p, Delta p_z min / max per pose), the uncertainty
regions Omega at P1 and P2 with their hull volumes and vertex certificates, and writes figures,
`summary.json` and `report.md`.

The paper's helix (Sec. 4.2, Figs. 11-12) is not given by parameters in the text; ours (`HELIX`) is a
reconstruction: radius 2 m about the vertical axis, from 0.25 m to 13.25 m, 1 m pitch.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..robot_file import load_robot
from ..statics import STATUS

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


def accuracy_study(
    out: Path, *, grid=(7, 7, 8), plane=(7, 7), n_helix=40, n_interior=128, progress=True, dead_length=None
) -> dict:
    """Run the study into `out` (resumable: rerunning reuses finished chunks). Returns the summary dict."""
    import jax

    from ..plotting import accuracy_figures
    from ..statics import direct_geometry, inverse_geometry
    from ..uncertainty import modulus_box, omega_points, omega_volume, vertex_values, worst_case_chunk
    from ..workspace import box_grid, frame_bounds, plane_grid, run_chunked

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    spec = load_robot("am15")
    robot = spec.robot
    if dead_length is not None:
        import dataclasses

        robot = dataclasses.replace(robot, dead_length=dead_length)
    box = modulus_box(robot, 0.3)
    bounds = frame_bounds(robot)
    sets = {
        "table1": np.array([PAPER["P1"]["p"], PAPER["P2"]["p"]]),
        "workspace": box_grid(bounds, grid),
        "helix": helix_points(n_helix),
        "plane_0": plane_grid(bounds, plane, 0.0),
        "plane_7.5": plane_grid(bounds, plane, 7.5),
    }
    pts = np.concatenate(list(sets.values()))
    key = {
        "study": "accuracy",
        "grid": list(grid),
        "plane": list(plane),
        "n_helix": n_helix,
        "dead_length": robot.dead_length,
    }
    res = run_chunked(
        lambda p: worst_case_chunk(robot, box, p, z_range=True, chunk=256),
        pts,
        out_dir=out / "run",
        key=key,
        chunk=256,
        progress=progress,
        desc="accuracy study",
    )
    parts, s = {}, 0
    for name, p in sets.items():
        parts[name] = {k: v[s : s + len(p)] for k, v in res.items()}
        s += len(p)
    # Omega at P1, P2 (acc. Fig. 10) with the vertex certificate
    omegas = {}
    for _i, tag in enumerate(("P1", "P2")):
        p = np.asarray(PAPER[tag]["p"])
        inv = jax.jit(inverse_geometry)(robot, p)
        pts_o, st, _ = omega_points(robot, box, inv.lengths, inv, n_interior=n_interior)
        vals, _, vst = vertex_values(robot, box, inv.lengths, inv, p)
        p_n = np.asarray(jax.jit(direct_geometry)(robot, inv.lengths, None, inv).p)
        omegas[tag] = {
            "points": pts_o,
            "p_n": p_n,
            "volume": omega_volume(pts_o[st != 1]),
            "vertex_max_mm": 1e3 * float(np.max(vals[vst != 1])),
        }
    summary = _summary(robot, parts, omegas)
    np.savez(
        out / "accuracy.npz",
        **{f"{n}/{k}": v for n, d in parts.items() for k, v in d.items()},
        **{f"omega_{t}": o["points"] for t, o in omegas.items()},
    )
    summary["figures"] = [p.name for p in accuracy_figures(out, parts, omegas, grid, plane)]
    (out / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False))
    (out / "report.md").write_text(_report(summary))
    return summary


def _stat(d: dict, field: str) -> dict | None:
    ok = d["accessible"] & np.isfinite(d[field])
    if not ok.any():
        return None
    v, p = d[field][ok], d["p_ini"][ok]
    return {
        "min": float(v.min()),
        "median": float(np.median(v)),
        "max": float(v.max()),
        "argmin_m": p[np.argmin(v)].tolist(),
        "argmax_m": p[np.argmax(v)].tolist(),
        "n": int(ok.sum()),
    }


def _summary(robot, parts, omegas) -> dict:
    t1 = parts["table1"]
    table = []
    for i, tag in enumerate(("P1", "P2")):
        ours = {
            "dp_max_mm": float(t1["dp_max_mm"][i]),
            "dp_n_mm": float(t1["dp_n_mm"][i]),
            "delta_p_mm": float(t1["delta_p_mm"][i]),
            "omega_m3": omegas[tag]["volume"],
        }
        row = {
            "point": tag,
            "p_ini_m": list(PAPER[tag]["p"]),
            "accessible": bool(t1["accessible"][i]),
            "status": STATUS[int(t1["wc_status"][i])] if t1["wc_status"][i] >= 0 else "not computed",
            "vertex_max_mm": omegas[tag]["vertex_max_mm"],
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
        "E_box_pa": [float(0.7 * robot.E[0]), float(1.3 * robot.E[0])],
        "table1": table,
        "workspace": {f: _stat(parts["workspace"], f) for f in ("dp_n_mm", "dp_max_mm", "delta_p_mm")}
        | {"accessible_fraction": float(np.mean(parts["workspace"]["accessible"]))},
        "helix": {
            "params": HELIX,
            "dp_max_mm": _stat(helix, "dp_max_mm"),
            "accessible_fraction": float(np.mean(helix["accessible"])),
            "paper_dp_max_mm": [50, 270],
        },
        "planes": {
            name: {
                "dp_z_max_mm": _stat(parts[name], "dp_z_max_mm"),
                "dp_z_min_mm": _stat(parts[name], "dp_z_min_mm"),
                "accessible_fraction": float(np.mean(parts[name]["accessible"])),
            }
            for name in ("plane_0", "plane_7.5")
        }
        | {"paper_dp_z_max_mm": {"plane_0": 61, "plane_7.5": 40}},
        "delta_p_lower_half_mm": _stat(lower_d, "delta_p_mm") | {"paper_max": 28}
        if _stat(lower_d, "delta_p_mm")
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
