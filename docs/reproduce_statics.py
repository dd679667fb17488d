r"""Reproduce the statics numbers of the accuracy paper (Sec. 2.1-2.2, 3.2, 4.1) with cdpr_jax.

Paty, Binaud, Bugarin, Segonds, "Accuracy of large-scale cable-driven parallel robot with universal joint
pulleys", 2021 ("the paper"). The robot is the `am15` preset (geometry reconstructed: see its
[provenance] table and docs/reproduction.md, section "Accuracy paper: statics").

    python docs/reproduce_statics.py [--out DIR] [--grid 21,21,21]

prints markdown tables (`quantity | paper | ours | ratio ours/paper | reading/notes`, then tables of ours
only where the paper gives no number) and writes them to `DIR/statics_table.md`, with every number and
the per-pose arrays of the vertical axis in `DIR/statics.json` (default DIR: `out/reproduction_statics`).

What it computes, all through the package's API (`cdpr_jax.statics.equilibrium.inverse_geometry`,
`direct_geometry`, `cdpr_jax.accuracy.maps.statics_map`, `box_grid`, `frame_bounds`):

1. `Delta p_n = p(L_T(p_ini), E_nom) - p_ini` at P1 = (0, 0, 0) and P2 = (0, 0, 13.25) for the three
   dead-length readings of the preset (`elastic`, as the paper's equations say and as `am15` ships;
   `rigid`; `none`) and for point pulleys without dead length (`examples/am15_point_pulleys.toml`),
   against the paper's Table 1 (19.5 and 214.6 mm); two diagnostics split the preset's `Delta p_n` into
   sag (E x 1000) and elasticity (linear mass x 1e-6);
2. the IGM tensions at P1 and P2;
3. the accessible static workspace (IGM tensions in [0.51, 5.15] kN, pulleys within +-45 deg, inside
   the frame) on a grid over the frame, per height level: fraction accessible, x-y extent, `Delta p_n`
   min / median / max; the half-widths of the workspace along the x axis and the diagonal on fine
   lines; the top of the workspace on the vertical axis (bisection on the IGM);
4. where `Delta p_n` is smallest and largest, and its trend with height on the vertical axis;
5. the pulley angles and loads (`f_c`, `f_p`) at the paper's Sec. 3.2 pose (-2.25, -6.75, 13) m, the
   ABAQUS load case (the paper prints no number for them).

CLI equivalents (same numbers, one pose or one map at a time):

    cdpr-jax statics --robot am15 --at 0,0,0
    cdpr-jax statics --robot am15 --at 0,0,13.25 --dead-length rigid
    cdpr-jax statics --robot examples/am15_point_pulleys.toml --at 0,0,13.25
    cdpr-jax map --robot am15 --grid 21,21,21 --out out/map_am15

Nothing here is tuned to the paper.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import cdpr_jax as cj
from cdpr_jax.accuracy import maps as ws
from cdpr_jax.core import status
from cdpr_jax.statics.equilibrium import direct_geometry, inverse_geometry

sys.path.insert(0, str(Path(__file__).resolve().parent))
from reproduce_dynamics import cell, fmt  # noqa: E402  (the same table formatting as the dynamics tables)

ROOT = Path(__file__).resolve().parents[1]
POINT_FILE = ROOT / "examples" / "am15_point_pulleys.toml"

P1 = (0.0, 0.0, 0.0)
P2 = (0.0, 0.0, 13.25)
SEC32 = (-2.25, -6.75, 13.0)  # Sec. 3.2 / Fig. 6 pose
PAPER_DPN = {"P1": 19.5, "P2": 214.6}  # Table 1, Delta p_n (mm)
PAPER_DPMAX = {"P1": 29.3, "P2": 302.6}  # Table 1, Delta p_max (mm): not computed here
AXIS_STEP = 0.25  # m, vertical-axis scan (P1 and P2 lie on it)
LINE_STEP = 0.025  # m, workspace half-width scans
LINE_HEIGHTS = (
    0.0,
    1.5,
    3.0,
    4.5,
    6.0,
    7.5,
    9.0,
    10.5,
    12.0,
    13.0,
    13.25,
    13.5,
    13.75,
    14.0,
    14.25,
    14.5,
    14.75,
)
AXIS_TABLE_Z = (
    0.0,
    1.0,
    2.0,
    3.0,
    4.0,
    5.0,
    6.0,
    7.0,
    8.0,
    9.0,
    10.0,
    11.0,
    12.0,
    12.5,
    13.0,
    13.25,
    13.5,
    13.75,
)

ROWS: list[dict] = []
TABLES: list[tuple[str, list[str], list[list[str]], str]] = []  # (title, header, rows, note)
DETAILS: dict = {}


# ------------------------------------------------------------------------------------------ formatting


def num(x, d: int) -> str:
    """`x` with `d` decimals, without a sign on a printed zero."""
    t = f"{float(x):.{d}f}"
    return t[1:] if t.startswith("-") and float(t) == 0.0 else t


def vec(v, d: int = 1) -> str:
    return "(" + ", ".join(num(x, d) for x in np.asarray(v).ravel()) + ")"


def row(section: str, quantity: str, paper, ours, notes: str = "") -> None:
    ratio = None
    if isinstance(paper, int | float) and isinstance(ours, int | float | np.floating) and paper != 0:
        ratio = float(ours) / float(paper)
    ROWS.append(
        {
            "section": section,
            "quantity": quantity,
            "paper": paper,
            "ours": None if ours is None else (ours if isinstance(ours, str) else float(ours)),
            "ratio": ratio,
            "notes": notes,
        }
    )


def table(title: str, header: list[str], rows: list[list], note: str = "") -> None:
    TABLES.append((title, header, [[cell(c) for c in r] for r in rows], note))


def markdown() -> str:
    out, section = [], None
    for r in ROWS:
        if r["section"] != section:
            section = r["section"]
            out += [
                "",
                f"### {section}",
                "",
                "| quantity | paper | ours | ratio ours/paper | reading/notes |",
                "|---|---|---|---|---|",
            ]
        ratio = "-" if r["ratio"] is None else f"{r['ratio']:.3g}"
        vals = (r["quantity"], fmt(r["paper"], 0), fmt(r["ours"]), ratio, r["notes"])
        out.append("| " + " | ".join(cell(v) for v in vals) + " |")
    for title, header, rows, note in TABLES:
        out += ["", f"### {title}", ""]
        if note:
            out += [note, ""]
        out.append("| " + " | ".join(cell(h) for h in header) + " |")
        out.append("|" + "---|" * len(header))
        out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out).lstrip("\n") + "\n"


# ------------------------------------------------------------------------------------------ robots


def robots():
    """The readings compared against Table 1, and two diagnostics of the preset (same statics otherwise)."""
    base = cj.load_robot("am15").robot
    assert base.dead_length == "elastic" and base.pulley.kind == "universal"
    point = cj.load_robot(POINT_FILE).robot
    readings = {
        "elastic": (base, "am15 preset: universal pulleys, dead length elastic (Eq. 11, 16-19 as written)"),
        "rigid": (
            dataclasses.replace(base, dead_length="rigid"),
            "dead length rigid (in L_T, weighs, inextensible)",
        ),
        "none": (
            dataclasses.replace(base, dead_length="none"),
            "dead length none (not in L_T, no dead catenary)",
        ),
        "point": (point, "point pulleys at the A_i, no dead length (examples/am15_point_pulleys.toml)"),
    }
    diagnostics = {
        "sag only": (base.with_modulus(1e3 * base.E), "preset with E x 1000: the sag part of Delta p_n"),
        "elasticity only": (
            dataclasses.replace(base, linear_mass=1e-6 * base.linear_mass),
            "preset with linear mass x 1e-6: the elastic part of Delta p_n",
        ),
    }
    return base, point, readings, diagnostics


_IGM = jax.jit(inverse_geometry)
_DGM = jax.jit(lambda robot, lengths, guess: direct_geometry(robot, lengths, guess=guess))


def top_on_axis(robot, lo: float = P2[2], hi: float = 14.99, iters: int = 45) -> float:
    """Highest z of the accessible workspace on the vertical axis (bisection on the IGM's `accessible`)."""
    assert bool(_IGM(robot, jnp.array([0.0, 0.0, lo])).accessible)
    assert not bool(_IGM(robot, jnp.array([0.0, 0.0, hi])).accessible)
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        if bool(_IGM(robot, jnp.array([0.0, 0.0, mid])).accessible):
            lo = mid
        else:
            hi = mid
    return lo


def ok_mask(res: dict) -> np.ndarray:
    """Accessible poses with a converged DGM (`tension_window` kept: only the IGM defines accessibility)."""
    return res["accessible"] & ~status.failed(res["dgm_status"]) & np.isfinite(res["dp_n_mm"])


# ------------------------------------------------------------------------------------------ sections


def vertical_axis(base, point, readings, diagnostics) -> dict:
    """Statics maps on the vertical axis for every reading; P1, P2 and just below the tops are on it."""
    z_top_u, z_top_p = top_on_axis(base), top_on_axis(point)
    z = np.arange(0.0, 15.0 - 1e-9, AXIS_STEP)
    z = np.unique(np.concatenate([z, [z_top_u - 1e-4, z_top_p - 1e-4]]))
    pts = np.stack([np.zeros_like(z), np.zeros_like(z), z], -1)
    maps = {}
    for name, (robot, _) in {**readings, **diagnostics}.items():
        maps[name] = ws.statics_map(robot, pts, progress=False)
    return {"z": z, "pts": pts, "maps": maps, "z_top_universal": z_top_u, "z_top_point": z_top_p}


def at(axis: dict, name: str, zq: float) -> int:
    k = int(np.argmin(np.abs(axis["z"] - zq)))
    assert abs(axis["z"][k] - zq) < 1e-9, (name, zq)
    return k


def table1(axis: dict, readings, diagnostics, base) -> None:
    sec = "Table 1: Delta p_n at P1 and P2 (IGM lengths, then DGM with E_nom = 102.2 GPa, 200 kg)"
    details = {}
    for pname, p in (("P1", P1), ("P2", P2)):
        inv = _IGM(base, jnp.asarray(p))
        T, lu, ld = float(inv.tension[0]), float(inv.useful_length[0]), float(inv.dead_length[0])
        sin = abs(float(inv.t_useful[0, 1]))
        EA = float(base.EA[0])
        est = {
            "useful": 1e3 * T * lu / EA / sin,
            "useful+dead": 1e3 * T * (lu + ld) / EA / sin,
        }
        details[pname] = {"first_order_mm": est, "T_igm": T, "l_u": lu, "l_d": ld, "sin_elevation": sin}
        for name, (_, label) in {**readings, **diagnostics}.items():
            res = axis["maps"][name]
            k = at(axis, name, p[2])
            d = res["dp_n_mm"][k]
            dp = 1e3 * res["dp_n"][k]
            st = status.name(res["dgm_status"][k])
            note = (
                f"{label}; Delta p_n = {vec(dp, 2)} mm; DGM {st}; T IGM {res['tension_igm'][k][0]:.1f} N, "
                f"DGM {res['tension'][k][0]:.1f} N (all four equal)"
            )
            if name == "elastic":
                note += (
                    f"; first order (straight elastic cables, T l / (E S sin phi), sin phi = {sin:.4f}): "
                    f"{est['useful']:.1f} mm useful segment only, {est['useful+dead']:.1f} mm with the "
                    f"{ld:.2f} m dead segment"
                )
            paper = PAPER_DPN[pname] if name in readings else "-"
            row(sec, f"{pname} {vec(p, 2)}: Delta p_n (mm), {name}", paper, d, note)
            details[pname][name] = {"dp_n_mm": float(d), "dp_n_vec_mm": dp.tolist(), "dgm_status": st}
        e, r_ = details[pname]["elastic"]["dp_n_mm"], details[pname]["rigid"]["dp_n_mm"]
        row(
            sec,
            f"{pname}: Delta p_n elastic / rigid",
            "-",
            e / r_,
            "the dead segment's own stretch; sag only + elasticity only = "
            f"{details[pname]['sag only']['dp_n_mm'] + details[pname]['elasticity only']['dp_n_mm']:.2f} mm "
            f"vs {e:.2f} mm",
        )
        row(
            sec,
            f"{pname}: Delta p_max (mm)",
            PAPER_DPMAX[pname],
            "not computed",
            "needs the E_i box of Eq. 25 (delta p, Omega): not part of this script",
        )
    DETAILS["table1"] = details


def tensions(axis: dict, readings) -> None:
    sec = "Tensions at P1 and P2 (IGM: min ||tau||_2 in the window [0.51, 5.15] kN)"
    for pname, p in (("P1", P1), ("P2", P2)):
        for name in ("elastic", "point"):
            res = axis["maps"][name]
            k = at(axis, name, p[2])
            row(
                sec,
                f"{pname}: IGM tension (N), {'universal pulleys' if name == 'elastic' else 'point pulleys'}",
                "-",
                res["tension_igm"][k][0],
                f"all four {vec(res['tension_igm'][k], 1)} N; after the DGM ({name}): "
                f"{res['tension'][k][0]:.1f} N at the sheave (the platform has dropped by "
                f"{res['dp_n_mm'][k]:.1f} mm)",
            )
    row(
        sec,
        "tension window (N)",
        "510 .. 5150",
        "510 .. 5150",
        "the paper's 5 % and 50 % of the 10.29 kN breaking load, as quoted; the paper: 'the tensions are "
        "more and more important when the MP increases its altitude'",
    )


def workspace_map(base, shape: tuple[int, int, int]) -> dict:
    pts = ws.box_grid(ws.frame_bounds(base), shape)
    # The top level z = 15 m is the plane of the A_i: cables horizontal there, no pose is accessible, and
    # its degenerate poses run the IGM to its iteration cap, which in one vmapped batch would hold every
    # other pose for as long (about 10 x the run time). So it gets a batch of its own.
    top = pts[:, 2] >= base.frame_max[2] - 1e-9
    t0 = time.perf_counter()
    parts = [ws.statics_map(base, pts[~top], chunk=len(pts), progress=False)]
    if top.any():
        parts.append(ws.statics_map(base, pts[top], chunk=len(pts), progress=False))
    res = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    order = np.lexsort((res["p_ini"][:, 2], res["p_ini"][:, 1], res["p_ini"][:, 0]))  # back to C order
    res = {k: v[order] for k, v in res.items()}
    assert np.allclose(res["p_ini"], pts)
    return {"res": res, "shape": shape, "wall_s": time.perf_counter() - t0}


def workspace_sections(mp: dict, axis: dict, lines: dict, base) -> None:
    res, shape = mp["res"], mp["shape"]
    P, acc, st, d = res["p_ini"], res["accessible"], res["dgm_status"], res["dp_n_mm"]
    ok = ok_mask(res)
    summ = ws.summarise_map(res)
    sec = (
        f"Accessible static workspace and Delta p_n over a {shape[0]} x {shape[1]} x {shape[2]} grid of the "
        "frame (am15 preset, dead length elastic)"
    )
    ax_e = axis["maps"]["elastic"]
    counts = summ["dgm_status_counts"]
    row(
        sec,
        "accessible fraction of the frame grid",
        "-",
        summ["accessible_fraction"],
        f"{int(acc.sum())} of {len(acc)} poses; DGM on them: "
        + ", ".join(f"{k} {v}" for k, v in counts.items() if v)
        + " (tension_window: the DGM's own tension distribution leaves the window by more than 1 %; "
        "kept, as accessibility is the IGM's; not_converged: excluded below)",
    )
    i_min, i_max = int(np.argmin(np.where(ok, d, np.inf))), int(np.argmax(np.where(ok, d, -np.inf)))
    row(
        sec,
        "smallest Delta p_n (mm) and where",
        "P1 = (0, 0, 0)",
        d[i_min],
        f"at {vec(P[i_min], 2)} m (the paper's P1 is where Delta p_max is smallest; it gives Delta p_n "
        "19.5 mm there)",
    )
    k_top = at(axis, "elastic", axis["z_top_universal"] - 1e-4)
    on_axis = np.all(np.abs(P[:, :2]) < 1e-9, axis=1)
    axis_acc = on_axis & ok
    where = (
        "the highest accessible grid pose on the vertical axis"
        if on_axis[i_max] and P[i_max, 2] >= P[axis_acc, 2].max() - 1e-9
        else "off the vertical axis"
        if not on_axis[i_max]
        else "on the vertical axis"
    )
    p2_note = (
        "P2's 13.25 m is on this grid"
        if np.any(np.abs(P[:, 2] - P2[2]) < 1e-9)
        else ("P2's 13.25 m is not on this grid")
    )
    row(
        sec,
        "largest Delta p_n (mm) and where",
        "P2 = (0, 0, 13.25)",
        d[i_max],
        f"at {vec(P[i_max], 2)} m, {where} ({p2_note}; on the vertical axis Delta p_n is "
        f"{ax_e['dp_n_mm'][at(axis, 'elastic', P2[2])]:.1f} mm at 13.25 m and "
        f"{ax_e['dp_n_mm'][k_top]:.1f} mm just below the top of the workspace, "
        f"{axis['z_top_universal']:.4f} m)",
    )
    with_tw = res["accessible"] & status.is_ok(st)
    j_max = int(np.argmax(np.where(with_tw, d, -np.inf)))
    row(
        sec,
        "largest Delta p_n (mm), DGM status converged only",
        "-",
        d[j_max],
        f"at {vec(P[j_max], 2)} m; median over the accessible poses {np.median(d[ok]):.1f} mm "
        f"(converged only: {np.median(d[with_tw]):.1f} mm)",
    )
    nc = acc & status.failed(st)
    if nc.any():
        zs_nc = sorted({float(z) for z in P[nc, 2]})
        edges = sorted(set(np.abs(P[nc, :2]).max(axis=1).tolist()))
        row(
            sec,
            "accessible poses where the DGM does not converge",
            "-",
            int(nc.sum()),
            f"at z = {', '.join(f'{z:g}' for z in zs_nc)} m, max(|x|, |y|) = "
            f"{', '.join(f'{v:g}' for v in edges)} m (next to the walls); neither Newton (6 steps) nor "
            "Dogleg (128 steps, on the poses Newton failed) converges from the IGM start; excluded from the "
            "statistics",
        )
    zt_u, zt_p = axis["z_top_universal"], axis["z_top_point"]
    k_u = at(axis, "elastic", zt_u - 1e-4)
    row(
        sec,
        "top of the accessible workspace on the vertical axis (m)",
        "P2 = 13.25 'at the top'",
        zt_u,
        f"bisection on the IGM: the tension reaches 5.15 kN there ({ax_e['tension_igm'][k_u][0]:.1f} N "
        f"1e-4 m below); point pulleys: {zt_p:.4f} m; docs/model-readings.md: 'a little below 14 m'",
    )
    zmax_line = max(
        (h for h in LINE_HEIGHTS if lines["x"][h]["intervals"] or lines["diag"][h]["intervals"]), default=None
    )
    row(
        sec,
        "highest accessible level of the line scans (m)",
        "-",
        zmax_line,
        "x axis and diagonal scans every 2.5 cm at the heights of the half-width table: above the top of "
        "the vertical axis the workspace survives only near the pillars",
    )
    DETAILS["map"] = {"summary": summ, "wall_s": mp["wall_s"], "shape": list(shape)}

    # per level
    levels = []
    zs = np.unique(P[:, 2])
    for z in zs:
        lev = np.abs(P[:, 2] - z) < 1e-9
        a, o = lev & acc, lev & ok
        if a.any():
            ext = f"x {P[a, 0].min():g}..{P[a, 0].max():g}, y {P[a, 1].min():g}..{P[a, 1].max():g}"
            centre = bool((a & (np.abs(P[:, 0]) < 1e-9) & (np.abs(P[:, 1]) < 1e-9)).any())
        else:
            ext, centre = "-", False
        if o.any():
            dd = d[o]
            imx = np.flatnonzero(o)[np.argmax(dd)]
            stats = [f"{dd.min():.1f}", f"{np.median(dd):.1f}", f"{dd.max():.1f}", vec(P[imx, :2], 2)]
        else:
            stats = ["-", "-", "-", "-"]
        cnt = status.counts(st, where=a)
        levels.append(
            [
                f"{z:g}",
                f"{a.sum() / lev.sum():.3f}",
                ext,
                "yes" if centre else "no",
                *stats,
                f"{cnt['converged']} / {cnt['tension_window']} / {cnt['outside_frame']} / "
                f"{cnt['not_converged']}",
            ]
        )
    table(
        f"Workspace per height level ({shape[0]} x {shape[1]} x {shape[2]} grid, spacing "
        f"{(P[:, 0].max() - P[:, 0].min()) / (shape[0] - 1):g} m in x, y and "
        f"{(zs[-1] - zs[0]) / (shape[2] - 1):g} m in z; am15 preset)",
        [
            "z (m)",
            "accessible fraction",
            "accessible x-y extent (m)",
            "centre accessible",
            "Delta p_n min (mm)",
            "median",
            "max",
            "max at (x, y)",
            "DGM converged / tension_window / outside_frame / not_converged",
        ],
        levels,
        "Delta p_n statistics over the accessible poses whose DGM solve did not fail (tension_window and "
        "outside_frame kept: at z = 0 the platform hangs below the floor; ours only: the paper's Fig. 9 is "
        "not in the text).",
    )
    DETAILS["levels"] = levels

    # half-widths
    rows_ = []
    for h in LINE_HEIGHTS:
        fx = "; ".join(f"{a:.3f}..{b:.3f}" for a, b in lines["x"][h]["intervals"]) or "none"
        fd = "; ".join(f"{a:.3f}..{b:.3f}" for a, b in lines["diag"][h]["intervals"]) or "none"
        rows_.append([f"{h:g}", fx, fd])
    table(
        "Accessible intervals on fine lines (IGM, every 2.5 cm)",
        ["z (m)", "x on the line y = 0, x >= 0 (m)", "s on the diagonal x = y = s, s >= 0 (m)"],
        rows_,
        "By symmetry the workspace is the same in the four quadrants. Intervals are the sampled points that "
        "are accessible (end points to within the 2.5 cm step). IGM not converged (so counted as not "
        "accessible) on these lines: "
        + (", ".join(f"{n} at z = {h:g}" for h, n in lines["igm_not_converged"].items() if n) or "none")
        + ".",
    )


def line_scans(base) -> dict:
    """Accessible intervals on the line y = 0 and on the diagonal, one IGM batch per height (a batch runs
    as long as its slowest pose: infeasible poses near the top can take the IGM's 64 iterations)."""
    s = np.arange(0.0, 7.5 + 1e-9, LINE_STEP)
    out = {"x": {}, "diag": {}, "igm_not_converged": {}}
    igm = jax.jit(jax.vmap(inverse_geometry, in_axes=(None, 0)))
    for h in LINE_HEIGHTS:
        pts = np.concatenate([np.stack([s, 0 * s, 0 * s + h], -1), np.stack([s, s, 0 * s + h], -1)])
        inv = igm(base, jnp.asarray(pts))
        acc = np.asarray(inv.accessible).reshape(2, len(s))
        out["igm_not_converged"][h] = int(np.sum(~np.asarray(inv.converged)))
        for kind, a in zip(("x", "diag"), acc, strict=True):
            iv, start = [], None
            for j, flag in enumerate(a):
                if flag and start is None:
                    start = j
                if start is not None and (not flag or j == len(a) - 1):
                    end = j if flag else j - 1
                    iv.append((float(s[start]), float(s[end])))
                    start = None
            out[kind][h] = {"intervals": iv}
    return out


def axis_trend(axis: dict, mp: dict) -> None:
    names = ("elastic", "rigid", "none", "point", "sag only", "elasticity only")
    res_map, P = mp["res"], mp["res"]["p_ini"]
    ok = ok_mask(res_map)
    rows_ = []
    for zq in (*AXIS_TABLE_Z, axis["z_top_universal"] - 1e-4):
        k = int(np.argmin(np.abs(axis["z"] - zq)))
        m = axis["maps"]
        vals = []
        for n in names:
            v = m[n]["dp_n_mm"][k]
            vals.append(f"{v:.1f}" if m[n]["accessible"][k] and np.isfinite(v) else "n/a")
        lev = ok & (np.abs(P[:, 2] - axis["z"][k]) < 1e-9)
        med = f"{np.median(res_map['dp_n_mm'][lev]):.1f}" if lev.any() else "-"
        e, r_ = m["elastic"]["dp_n_mm"][k], m["rigid"]["dp_n_mm"][k]
        rows_.append(
            [
                f"{axis['z'][k]:.4g}" if zq in AXIS_TABLE_Z else f"{axis['z'][k]:.4f} (top - 0.1 mm)",
                f"{m['elastic']['tension_igm'][k][0]:.1f}",
                f"{m['elastic']['tension'][k][0]:.1f}",
                *vals,
                f"{e / r_:.2f}" if np.isfinite(e / r_) else "-",
                med,
            ]
        )
    table(
        "Delta p_n on the vertical axis x = y = 0 (mm; step 0.25 m, plus just below the top)",
        [
            "z (m)",
            "T IGM (N)",
            "T DGM, elastic (N)",
            "elastic (preset)",
            "rigid",
            "none",
            "point pulleys",
            "sag only",
            "elasticity only",
            "elastic / rigid",
            "median of the grid level (elastic)",
        ],
        rows_,
        "Delta p_n is vertical on the axis (x, y components below 1e-12 mm). 'n/a': not accessible. The "
        "paper gives only P1 and P2 (Table 1) and the statement that the error grows with altitude.",
    )
    # monotonic?
    m = axis["maps"]["elastic"]
    a = m["accessible"] & np.isfinite(m["dp_n_mm"])
    dz = np.diff(m["dp_n_mm"][a])
    DETAILS["axis"] = {
        "z": axis["z"].tolist(),
        "z_top_universal": axis["z_top_universal"],
        "z_top_point": axis["z_top_point"],
        "monotonic_elastic": bool(np.all(dz > 0)),
        **{
            n: {
                "dp_n_mm": axis["maps"][n]["dp_n_mm"].tolist(),
                "tension_igm": axis["maps"][n]["tension_igm"][:, 0].tolist(),
                "tension_dgm": axis["maps"][n]["tension"][:, 0].tolist(),
                "accessible": axis["maps"][n]["accessible"].tolist(),
            }
            for n in names
        },
    }
    sec = "Trend of Delta p_n with height"

    def ratio(n):
        dp = axis["maps"][n]["dp_n_mm"]
        return dp[at(axis, n, P2[2])] / dp[at(axis, n, P1[2])]

    row(
        sec,
        "Delta p_n on the vertical axis, P2 / P1 (paper: 214.6 / 19.5)",
        round(PAPER_DPN["P2"] / PAPER_DPN["P1"], 2),
        axis["maps"]["elastic"]["dp_n_mm"][at(axis, "elastic", P2[2])]
        / axis["maps"]["elastic"]["dp_n_mm"][at(axis, "elastic", P1[2])],
        "elastic (preset); " + ", ".join(f"{n} {ratio(n):.2f}" for n in ("rigid", "none", "point")) + "; "
        f"increasing with z all the way up the axis: {DETAILS['axis']['monotonic_elastic']}",
    )


def sec32(base) -> None:
    p = jnp.asarray(SEC32)
    inv = _IGM(base, p)
    sec = f"Sec. 3.2 pose {vec(SEC32, 2)} m (the ABAQUS load case; the paper prints no pulley loads)"
    near = {
        q: bool(_IGM(base, jnp.asarray(q)).accessible) for q in ((-2.25, -6.5, 13.0), (-2.25, -6.75, 13.5))
    }
    row(
        sec,
        "accessible with the preset's window [0.51, 5.15] kN",
        "-",
        "yes" if bool(inv.accessible) else "no",
        f"the paper computes the cable tensions there; ours: IGM feasible {bool(inv.feasible)} (the pose is "
        f"{7.5 - abs(SEC32[1]):g} m from the wall y = -7.5 m), tensions in the window "
        f"[{float(base.tension_min[0]):g}, {float(base.tension_max[0]):g}] N; accessible: "
        + ", ".join(f"{vec(q, 2)} {'yes' if a else 'no'}" for q, a in near.items()),
    )
    variants = [("preset window", base)]
    if not bool(inv.feasible):
        relaxed = dataclasses.replace(base, tension_min=jnp.full_like(base.tension_min, 1e-3))
        variants = [("lower bound 1 mN (0.51 kN dropped)", relaxed)]
    variants.append(("nearest accessible (-2.25, -6.5, 13), preset window", base))
    det = {}
    for label, robot in variants:
        pose = jnp.asarray((-2.25, -6.5, 13.0)) if "nearest" in label else p
        g = _IGM(robot, pose)
        assert bool(g.feasible), label
        d = _DGM(robot, g.lengths, g)
        fc, fp = np.asarray(g.f_c), np.asarray(g.f_p)
        rows_ = []
        for i in range(base.n_cables):
            rows_.append(
                [
                    str(i + 1),
                    vec(base.exits[i], 1),
                    f"{float(g.tension[i]):.1f}",
                    f"{np.degrees(float(g.alpha[i])):.2f}",
                    f"{np.degrees(float(g.beta[i])):.2f}",
                    f"{np.degrees(float(g.gamma[i])):.2f}",
                    f"{np.degrees(float(g.theta[i])):.2f}",
                    f"{1e3 * float(g.wrap_length[i]):.1f}",
                    vec(fc[i], 1),
                    f"{np.linalg.norm(fc[i]):.1f}",
                    vec(fp[i], 1),
                    f"{np.linalg.norm(fp[i]):.1f}",
                ]
            )
        hi = int(np.argmax(np.linalg.norm(fp, axis=1)))
        table(
            f"Pulleys at {vec(np.asarray(pose), 2)} m, IGM, {label} (am15 preset otherwise)",
            [
                "cable",
                "A_i (m)",
                "tension (N)",
                "alpha (deg)",
                "beta (deg)",
                "gamma (deg)",
                "theta (deg)",
                "wrap r(gamma - theta) (mm)",
                "f_c (N)",
                "|f_c| (N)",
                "f_p (N)",
                "|f_p| (N)",
            ],
            rows_,
            "alpha: azimuth from the direction of the frame centre; beta: lever-arm elevation (negative: "
            "hanging); gamma, theta: polar angles of K and D about the sheave centre in the cable plane. "
            "f_c: resultant cable force on the sheave (Eq. 4), f_p = -(f_c + w_pul) the force the lever arm "
            f"takes at A_i (Eq. 5), base frame. Highest loaded pulley: {hi + 1} "
            f"(|f_p| = {np.linalg.norm(fp[hi]):.1f} N). "
            f"DGM at this pose: Delta p_n = {vec(1e3 * (np.asarray(d.p) - np.asarray(pose)), 1)} mm, status "
            f"{status.name(d.status)}, tensions {vec(d.tension, 1)} N.",
        )
        det[label] = {
            "pose": np.asarray(pose).tolist(),
            "tension": np.asarray(g.tension).tolist(),
            "alpha_deg": np.degrees(np.asarray(g.alpha)).tolist(),
            "beta_deg": np.degrees(np.asarray(g.beta)).tolist(),
            "gamma_deg": np.degrees(np.asarray(g.gamma)).tolist(),
            "theta_deg": np.degrees(np.asarray(g.theta)).tolist(),
            "f_c": fc.tolist(),
            "f_p": fp.tolist(),
            "dgm_dp_n_mm": (1e3 * (np.asarray(d.p) - np.asarray(pose))).tolist(),
            "dgm_status": status.name(d.status),
        }
        row(
            sec,
            f"highest |f_p| (N), {label}",
            "-",
            float(np.linalg.norm(fp[hi])),
            f"pulley {hi + 1}, tension {float(g.tension[hi]):.1f} N, "
            f"beta {np.degrees(float(g.beta[hi])):.2f} deg; the paper's von Mises 107.9 MPa (universal "
            "joint) / 170.1 MPa (conventional) are FE results, out of scope",
        )
    DETAILS["sec32"] = det


# ------------------------------------------------------------------------------------------ main


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/reproduction_statics", help="output directory")
    ap.add_argument("--grid", default="21,21,21", help="nx,ny,nz of the workspace grid over the frame")
    args = ap.parse_args(argv)
    shape = tuple(int(v) for v in args.grid.split(","))
    assert len(shape) == 3 and all(n >= 2 for n in shape), "--grid: three integers >= 2"
    out = Path(args.out)
    t0 = time.perf_counter()
    timings = {}
    base, point, readings, diagnostics = robots()
    t = time.perf_counter()
    axis = vertical_axis(base, point, readings, diagnostics)
    timings["vertical axis, 6 robots"] = time.perf_counter() - t
    table1(axis, readings, diagnostics, base)
    tensions(axis, readings)
    t = time.perf_counter()
    mp = workspace_map(base, shape)
    timings["workspace map"] = time.perf_counter() - t
    t = time.perf_counter()
    lines = line_scans(base)
    timings["line scans"] = time.perf_counter() - t
    workspace_sections(mp, axis, lines, base)
    axis_trend(axis, mp)
    t = time.perf_counter()
    sec32(base)
    timings["Sec. 3.2 pose"] = time.perf_counter() - t
    md = markdown()
    wall = time.perf_counter() - t0
    out.mkdir(parents=True, exist_ok=True)
    (out / "statics_table.md").write_text(md)
    (out / "statics.json").write_text(
        json.dumps(
            {
                "rows": ROWS,
                "details": DETAILS,
                "timings_s": timings,
                "wall_s": wall,
                "cdpr_jax": cj.__version__,
            },
            indent=1,
            default=float,
        )
    )
    sys.stdout.write(md)
    print(
        f"\n(wall {wall:.0f} s: "
        + ", ".join(f"{k} {v:.0f} s" for k, v in timings.items())
        + f"; written to {out}/statics_table.md and statics.json)"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
