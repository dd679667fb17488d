r"""Reproduce every number of Sec. 4 of the dynamics paper with cdpr_jax.

Baklouti, Courteille, Caro, Dkhil, "Dynamic and oscillatory motions of cable-driven parallel robots based
on a non-linear cable tension model", J. Mechanisms and Robotics 2017 ("the paper").

    python docs/reproduce_dynamics.py [--out DIR]

prints one markdown table per subsection (`quantity | paper | ours | ratio ours/paper | reading/notes`)
and writes it to `DIR/reproduction_table.md`, with every row and the run summaries in
`DIR/reproduction.json` (default DIR: `out/reproduction`). Everything goes through the package's API:
`cdpr_jax.studies.dynamics.run_laws` (engine of `cdpr-jax simulate`), `study.compare`, `study.summarise`, the
presets `illustrative3`, `caroca3`, `fast6`, and `cdpr_jax.cable.material`. Nothing here is tuned to the
paper: the robots are the presets as shipped (see their [provenance] tables), and where the paper's text
admits two readings both are run.

CLI equivalents of the main runs (same numbers, `summary.json` instead of this table):

    cdpr-jax simulate --robot illustrative3 --law linear-frozen linear-current log --n-out 1001
    cdpr-jax simulate --robot caroca3 --law linear-frozen linear-current log --n-out 1001
    cdpr-jax simulate --robot fast6 --law linear-frozen linear-current log --n-out 1001
    cdpr-jax simulate --robot illustrative3 --trajectory trapezoid --law log --unilateral --n-out 1601
    cdpr-jax simulate --robot illustrative3 --trajectory trapezoid --law log --unilateral --E-dma 2 \
        --n-out 1601
    cdpr-jax simulate --robot caroca3 --trajectory trapezoid --law log --unilateral --n-out 2501
    cdpr-jax simulate --robot caroca3 --trajectory trapezoid --law log --unilateral --E-dma 10 \
        --n-out 2501
    cdpr-jax simulate --robot illustrative3 --trajectory trapezoid --law log log-damped --unilateral \
        --E-dma 2 --n-out 1601
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

import cdpr_jax as cj
from cdpr_jax.cable import material
from cdpr_jax.dynamics.ode import static_equilibrium, with_params
from cdpr_jax.studies import dynamics as study

HELIX_N_OUT = 1001
TRAP_DT = 0.005  # s between saved samples on the trapezoids (200 Hz; CAROCA below: 500 Hz)
CAROCA_TRAP_DT = 0.002

ROWS: list[dict] = []
DETAILS: dict = {}


# ------------------------------------------------------------------------------------------ formatting


def fmt(x, sig: int = 4) -> str:
    """Ours: `sig` significant digits (one decimal from 1000 up); the paper's values: as printed (`g`)."""
    if x is None:
        return "-"
    if isinstance(x, str):
        return x
    x = float(x)
    if sig == 0 or x == 0.0 or not np.isfinite(x):
        return f"{x:g}"
    if 1e3 <= abs(x) < 1e5:
        return f"{x:.1f}"
    if 1e-3 <= abs(x) < 1e3:
        return f"{x:.{sig}g}"
    return f"{x:.{sig - 1}e}"


def cell(x) -> str:
    """A markdown table cell: `|` escaped."""
    return str(x).replace("|", "\\|")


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
    return "\n".join(out).lstrip("\n") + "\n"


def mm_list(x, sig: int = 3) -> str:
    return ", ".join(f"{v:.{sig}g}" for v in x)


# ---------------------------------------------------------------------------------------- measurements


def max_diff(a: np.ndarray, b: np.ndarray, ts: np.ndarray) -> dict:
    """Per column: largest |a - b|, when, and its share (%) of |b| at that instant."""
    d = np.abs(a - b)
    k = np.argmax(d, axis=0)
    cols = np.arange(d.shape[1])
    ref = np.abs(b[k, cols])
    return {
        "max": d[k, cols],
        "t": ts[k],
        "pct": np.where(ref > 0, 100 * d[k, cols] / np.where(ref > 0, ref, 1.0), np.inf),
    }


def at_time(a: np.ndarray, b: np.ndarray, ts: np.ndarray, t: float, col: int) -> tuple[float, float, float]:
    """|a - b| at the saved time closest to `t`, its share (%) of |b|, and that time."""
    k = int(np.argmin(np.abs(ts - t)))
    d = abs(a[k, col] - b[k, col])
    return d, 100 * d / abs(b[k, col]), float(ts[k])


def error_diffs(ea: np.ndarray, eb: np.ndarray, ts: np.ndarray, mask: np.ndarray | None = None) -> dict:
    """Tracking-error differences of `a` against the reference `b` (metres in, mm out).

    `per_axis_pct`: max |e_a - e_b| over max |e_b| per axis (study.compare's definition);
    `norm_pct`: max ||e_a - e_b|| over max ||e_b||; `inst_pct`: ||e_a - e_b|| / ||e_b|| at the instant of
    the largest ||e_a - e_b||.
    """
    if mask is None:
        mask = np.ones(ts.shape, bool)
    ea, eb, ts = 1e3 * ea[mask], 1e3 * eb[mask], ts[mask]
    de = np.abs(ea - eb)
    dn = np.linalg.norm(ea - eb, axis=1)
    nb = np.linalg.norm(eb, axis=1)
    k = int(np.argmax(dn))
    return {
        "max_mm": de.max(axis=0),
        "t_max_s": ts[np.argmax(de, axis=0)],
        "per_axis_pct": 100 * de.max(axis=0) / np.abs(eb).max(axis=0),
        "norm_mm": dn.max(),
        "norm_pct": 100 * dn.max() / nb.max(),
        "inst_pct": 100 * dn[k] / nb[k] if nb[k] > 0 else np.inf,
        "t_norm_max_s": float(ts[k]),
        "ref_max_mm": np.abs(eb).max(axis=0),
    }


def dominant_frequency(ts: np.ndarray, x: np.ndarray, f_min: float) -> float:
    """Frequency (Hz) of the largest spectral peak above `f_min` of `x` minus a cubic trend."""
    tt = ts - ts[0]
    resid = x - np.polyval(np.polyfit(tt, x, 3), tt)
    n = 16 * len(resid)
    spec = np.abs(np.fft.rfft(resid * np.hanning(len(resid)), n=n))
    f = np.fft.rfftfreq(n, d=float(ts[1] - ts[0]))
    keep = f >= f_min
    return float(f[keep][np.argmax(spec[keep])])


def oscillation_amplitude(ts, x, phase: tuple[float, float], window: tuple[float, float]) -> float:
    """Half peak-to-peak of `x` about a cubic trend fitted over `phase`, within `window`."""
    m = (ts >= phase[0]) & (ts <= phase[1])
    tt = ts[m] - phase[0]
    resid = x[m] - np.polyval(np.polyfit(tt, x[m], 3), tt)
    w = (ts[m] >= window[0]) & (ts[m] <= window[1])
    return 0.5 * float(resid[w].max() - resid[w].min())


def rel_note(er: dict) -> str:
    return (
        f"max||de|| / max||e_ref|| ({er['norm_mm']:.3g} / {er['norm_mm'] * 100 / er['norm_pct']:.3g} mm); "
        f"per axis max|de|/max|e_ref|: {mm_list(er['per_axis_pct'])} %; ||de||/||e_ref|| at the largest "
        f"||de|| ({er['t_norm_max_s']:.3g} s): {er['inst_pct']:.3g} % (the paper does not define it)"
    )


def slack_text(summary: dict) -> str:
    iv = summary["slack_intervals"]
    if not iv:
        return "no slack"
    return "; ".join(f"c{s['cable'] + 1} {s['t_start_s']:.3g}-{s['t_end_s']:.3g} s" for s in iv)


def fundamental(res, mask) -> np.ndarray:
    return np.asarray(res.frequency_hz)[mask, 0]


# --------------------------------------------------------------------------------- Sec. 4.1: helices


def helix_runs(spec, n_out=HELIX_N_OUT):
    kind, traj, runs = study.run_laws(
        spec, ("linear-frozen", "linear-current", "log"), trajectory="helix", n_out=n_out
    )
    return traj, {r.law: r for r in runs}


def length_change_pct(res, t: float, col: int) -> float:
    """`100 (l_i0 - l_ref) / l_ref` at time `t`: the first-order share of the frozen-vs-log elongation
    difference when both laws carry the same tension (`r_frozen / r_log = l_i0 / l_ref`)."""
    ts = np.asarray(res.ts)
    k = int(np.argmin(np.abs(ts - t)))
    l_ref = np.asarray(res.length)[k, col] - np.asarray(res.elongation)[k, col]
    return float(100 * (np.asarray(res.l0)[col] - l_ref) / l_ref)


def geo(law: str, res, t: float, col: int) -> str:
    if law != "linear-frozen":
        return ""
    return f"; first-order share (l_i0 - l_ref) / l_ref there: {length_change_pct(res, t, col):.3g} %"


def helix_metrics(by: dict, law: str) -> dict:
    a, b = by[law].result, by["log"].result
    ts = np.asarray(b.ts)
    ra, rb = np.asarray(a.elongation), np.asarray(b.elongation)
    sa, sb = np.asarray(a.strain), np.asarray(b.strain)
    Ta, Tb = np.asarray(a.tension), np.asarray(b.tension)
    return {
        "ts": ts,
        "ra": ra,
        "rb": rb,
        "elong": max_diff(ra, rb, ts),
        "strain": max_diff(sa, sb, ts),
        "tension": max_diff(Ta, Tb, ts),
        "err": error_diffs(np.asarray(a.error), np.asarray(b.error), ts),
    }


def sec411() -> None:
    S = "Sec. 4.1.1 illustrative robot, helix (E = 102.2 GPa on A_c, g = 9.8)"
    spec = cj.load_robot("illustrative3")
    traj, by = helix_runs(spec)
    log = by["log"]
    rob = spec.robot
    s_log = study.summarise(spec, "helix", log)
    DETAILS["illustrative3_helix"] = {law: study.summarise(spec, "helix", r) for law, r in by.items()}
    l0, T0 = np.asarray(log.result.l0), np.asarray(log.result.T0)
    p1 = np.asarray(traj.desired(rob, 0.0))
    p2 = np.asarray(traj.desired(rob, traj.duration))
    T0_981 = np.asarray(static_equilibrium(with_params(rob, g=9.81), p1).T0)
    row(S, "P1 (m)", "(28.86, 0, 5)", f"({p1[0]:.2f}, {p1[1]:.2f}, {p1[2]:.2f})", "helix start, Eq. 13")
    row(
        S,
        "P2 z (m)",
        20.0,
        float(p2[2]),
        f"helix end ({p2[0]:.2f}, {p2[1]:.2f}, {p2[2]:.2f}): Eq. 13 with p = 0.5 gives z = 5 + 0.5 * 6 pi; "
        "the text's 20 m would need p = 0.796 m",
    )
    row(S, "l_i0 (m)", 73.2, float(l0.mean()), f"per cable {mm_list(l0, 6)} (b1 = (0, 50, 50) reconstructed)")
    row(
        S,
        "T_i0 (N)",
        1594.1,
        float(T0.mean()),
        f"per cable {mm_list(T0, 6)} with g = 9.8; g = 9.81 gives {mm_list(T0_981, 6)}; b3 = 86.60 puts P1 "
        "7 mm off the exits' centroid (x = 28.867), hence the unequal T_30",
    )
    f0 = np.asarray(log.result.frequency_hz)[0]
    row(
        S,
        "natural frequencies at P1 (Hz)",
        "-",
        f"{mm_list(f0)}",
        "K phi = w^2 M phi, axial + geometric "
        f"stiffness, log law; fundamental {s_log['natural_frequency_hz']['min']:.3g}-"
        f"{s_log['natural_frequency_hz']['max']:.3g} Hz along the helix (paper: none quoted for the helix)",
    )
    for law, reading in (
        ("linear-frozen", "k = ES/l_i0 (frozen)"),
        ("linear-current", "k = ES/l(t) (current)"),
    ):
        m = helix_metrics(by, law)
        e, st, er, tn = m["elong"], m["strain"], m["err"], m["tension"]
        tag = f"[{law} vs log]"
        d275, p275, t275 = at_time(m["ra"], m["rb"], m["ts"], 27.5, 0)
        row(
            S,
            f"{tag} cable 1 elongation diff, max (mm)",
            2.4,
            1e3 * e["max"][0],
            f"{reading}: at {e['t'][0]:.3g} s (paper 27.5 s); at 27.5 s ours is {1e3 * d275:.3g} mm "
            f"= {p275:.3g} % of the log elongation {1e3 * m['rb'][np.argmin(abs(m['ts'] - 27.5)), 0]:.3g} mm",
        )
        row(
            S,
            f"{tag} cable 1 elongation diff (% of instantaneous)",
            14.0,
            float(e["pct"][0]),
            "share of the log law's elongation at the instant of the largest difference: ours "
            f"{1e3 * e['max'][0] / e['pct'][0] * 100:.3g} mm, the paper's implied 2.4 mm / 14 % = 17.1 mm"
            + geo(law, log.result, e["t"][0], 0),
        )
        row(
            S,
            f"{tag} cable 1 strain diff, max (%)",
            0.003,
            100 * st["max"][0],
            f"strain r/l; at {st['t'][0]:.3g} s",
        )
        row(
            S,
            f"{tag} cable 1 strain diff (% of instantaneous)",
            12.0,
            float(st["pct"][0]),
            "with strain = r/l and l equal to 1e-4 for both laws, strain and elongation shares are equal at "
            "one instant: the paper's 12 % vs 14 % are not at the same instant",
        )
        row(
            S,
            f"{tag} cable 2 elongation diff, max (mm)",
            2.9,
            1e3 * e["max"][1],
            f"at {e['t'][1]:.3g} s (paper 39 s), {e['pct'][1]:.3g} % of instantaneous"
            + geo(law, log.result, e["t"][1], 1)
            + f"; cable 3: {1e3 * e['max'][2]:.3g} mm at {e['t'][2]:.3g} s",
        )
        for ax, name, pv in ((0, "x", 1.5), (1, "y", 1.4), (2, "z", 2.9)):
            row(
                S,
                f"{tag} tracking error diff {name}, max (mm)",
                pv,
                float(er["max_mm"][ax]),
                f"at {er['t_max_s'][ax]:.3g} s; max |e_{name}| (log) = {er['ref_max_mm'][ax]:.3g} mm",
            )
        row(S, f"{tag} tracking error diff, relative (%)", 22.0, float(er["norm_pct"]), rel_note(er))
        row(
            S,
            f"{tag} tension diff, max (N)",
            "superimposed",
            float(tn["max"].max()),
            f"per cable {mm_list(tn['max'])} N = {mm_list(tn['pct'])} % of T (paper: 'the tensions are "
            "the same')",
        )


def sec412_caroca() -> None:
    S = "Sec. 4.1.2 CAROCA, helix (paper's exits, m = 100 kg, same cable)"
    spec = cj.load_robot("caroca3")
    variants = [("beta2 = 0.1 (preset)", spec)]
    h = dict(spec.trajectories["helix"])
    h["beta2"] = 1.0
    variants.append(
        ("beta2 = 1 (text's P1)", dataclasses.replace(spec, trajectories={**spec.trajectories, "helix": h}))
    )
    for vname, sp in variants:
        traj, by = helix_runs(sp)
        rob = sp.robot
        p1 = np.asarray(traj.desired(rob, 0.0))
        p2 = np.asarray(traj.desired(rob, traj.duration))
        DETAILS[f"caroca3_helix_{vname.split()[0]}{vname.split()[2]}"] = {
            law: study.summarise(sp, "helix", r) for law, r in by.items()
        }
        row(
            S,
            f"({vname}) P1 -> P2 (m)",
            "(1, 0, 1) -> (-0.4, 1, 1.37)",
            f"({p1[0]:.3g}, {p1[1]:.3g}, {p1[2]:.3g}) -> ({p2[0]:.3g}, {p2[1]:.3g}, {p2[2]:.3g})",
            "Eq. 13 with the quoted parameters; the text's z values need beta2 = 1",
        )
        T0 = np.asarray(by["log"].result.T0)
        row(S, f"({vname}) T_i0 (N)", "-", mm_list(T0), "static equilibrium at P1 (exact for 3 cables)")
        for law in ("linear-frozen", "linear-current"):
            m = helix_metrics(by, law)
            e, st, er = m["elong"], m["strain"], m["err"]
            tag = f"({vname}) [{law} vs log]"
            d4, p4, t4 = at_time(m["ra"], m["rb"], m["ts"], 4.0, 1)
            row(
                S, f"{tag} cable 2 strain diff, max (%)", 0.0014, 100 * st["max"][1], f"at {st['t'][1]:.3g} s"
            )
            row(S, f"{tag} cable 2 strain diff (% of instantaneous)", 15.06, float(st["pct"][1]), "")
            row(
                S,
                f"{tag} cable 2 elongation diff at 4 s (mm)",
                0.034,
                1e3 * d4,
                f"largest: {1e3 * e['max'][1]:.3g} mm at {e['t'][1]:.3g} s ({e['pct'][1]:.3g} %)",
            )
            row(
                S,
                f"{tag} cable 2 elongation diff at 4 s (% of elongation)",
                25.27,
                p4,
                geo(law, by["log"].result, 4.0, 1).lstrip("; "),
            )
            row(
                S,
                f"{tag} tracking error diff, max (mm)",
                0.06,
                float(er["max_mm"].max()),
                f"per axis {mm_list(er['max_mm'])} mm; norm {er['norm_mm']:.3g} mm",
            )
            row(S, f"{tag} tracking error diff, relative (%)", 6.26, float(er["norm_pct"]), rel_note(er))


def sec412_fast() -> None:
    S = "Sec. 4.1.2 FAST, helix (RECONSTRUCTED geometry and cable area, see fast6.toml)"
    spec = cj.load_robot("fast6")
    traj, by = helix_runs(spec)
    rob = spec.robot
    p2 = np.asarray(traj.desired(rob, traj.duration))
    DETAILS["fast6_helix"] = {law: study.summarise(spec, "helix", r) for law, r in by.items()}
    T0 = np.asarray(by["log"].result.T0)
    EA = float(np.asarray(rob.EA)[0])
    row(S, "P2 (m)", "(-19.64, 14.27, -138.7)", f"({p2[0]:.2f}, {p2[1]:.2f}, {p2[2]:.2f})", "Eq. 13")
    row(
        S, "l_i0 (m)", 284.7, float(np.asarray(by["log"].result.l0).mean()), "reconstructed exits on a circle"
    )
    row(
        S,
        "T_i0 (N)",
        "-",
        float(T0.mean()),
        f"min-norm tension distribution, ES = {EA:.3g} N (E = 102.2 GPa on a reconstructed 7.1e-4 m^2)",
    )
    for law in ("linear-frozen", "linear-current"):
        m = helix_metrics(by, law)
        e, st, er, tn = m["elong"], m["strain"], m["err"], m["tension"]
        tag = f"[{law} vs log]"
        d38, p38, _ = at_time(m["ra"], m["rb"], m["ts"], 38.0, 1)
        row(
            S,
            f"{tag} cable 2 elongation diff, max (mm)",
            8.7,
            1e3 * e["max"][1],
            f"at {e['t'][1]:.3g} s (paper 38 s); at 38 s: {1e3 * d38:.3g} mm ({p38:.3g} %)",
        )
        row(
            S,
            f"{tag} cable 2 elongation diff (% of instantaneous)",
            7.2,
            float(e["pct"][1]),
            f"ours {1e3 * e['max'][1] / e['pct'][1] * 100:.3g} mm of elongation there, the paper's implied "
            "8.7 mm / 7.2 % = 121 mm"
            + geo(law, by["log"].result, e["t"][1], 1)
            + (" (6 cables: the two laws' tensions differ)" if law == "linear-frozen" else ""),
        )
        row(
            S,
            f"{tag} cable 2 tension diff, max (N)",
            71.35,
            float(tn["max"][1]),
            f"reading: |T_lin - T_log| (the text's 'sudden tension change'); at {tn['t'][1]:.3g} s; the "
            "paper's 71.35 N / 8.7 mm = 8.2 kN/m would be ES/l with ES = 2.3 MN, ours "
            f"ES = {EA / 1e6:.3g} MN",
        )
        row(S, f"{tag} cable 2 strain diff, max (%)", 0.0031, 100 * st["max"][1], f"at {st['t'][1]:.3g} s")
        row(
            S,
            f"{tag} cable 2 strain diff (% of instantaneous)",
            7.42,
            float(st["pct"][1]),
            f"the paper's implied strain 0.0031 % / 7.42 % = {0.0031e-2 / 0.0742:.3g}, ours "
            f"{st['max'][1] / (st['pct'][1] / 100):.3g}",
        )
        row(
            S,
            f"{tag} tracking error diff, max (mm)",
            21.52,
            float(er["norm_mm"]),
            f"||de|| at {er['t_norm_max_s']:.3g} s (paper 40 s); per axis {mm_list(er['max_mm'])} mm at "
            f"{mm_list(er['t_max_s'])} s",
        )


# ------------------------------------------------------------------------ Sec. 4.2: dynamic stiffening


def trapezoid_pair(spec, hz: float, dt: float):
    """log law, unilateral, quasi-static E (preset) and E'(hz) from Table 1."""
    traj_kind = "trapezoid"
    n_out = int(round((spec.trajectories[traj_kind]["t_move"] + 1.0) / dt)) + 1
    _, traj, (qs,) = study.run_laws(spec, ("log",), trajectory=traj_kind, unilateral=True, n_out=n_out)
    _, _, (dyn,) = study.run_laws(
        spec, ("log",), trajectory=traj_kind, unilateral=True, n_out=n_out, E_dma_hz=hz
    )
    return traj, qs, dyn


def sec42(
    name: str,
    S: str,
    hz: float,
    dt: float,
    P3: tuple,
    P3_text: str,
    paper_diff: tuple,
    paper_pct: float,
    paper_freq: dict,
    osc_paper: str,
) -> None:
    spec = cj.load_robot(name)
    traj, qs, dyn = trapezoid_pair(spec, hz, dt)
    ts = np.asarray(qs.result.ts)
    tm = traj.t_move
    move = ts <= tm + 1e-9
    sq, sd = study.summarise(spec, "trapezoid", qs), study.summarise(spec, "trapezoid", dyn)
    DETAILS[f"{name}_trapezoid"] = {"quasi_static": sq, f"dynamic_{hz:g}Hz": sd}
    pd = np.asarray(qs.result.p_d)[np.argmin(np.abs(ts - tm))]
    ax3 = int(np.argmax(np.abs(pd - np.asarray(P3))))
    Eq, Ed = float(qs.E[0]), float(dyn.E[0])
    row(
        S,
        "P3 = p_d(t_move) (m)",
        P3_text,
        f"({pd[0]:.3g}, {pd[1]:.3g}, {pd[2]:.3g})",
        f"rigid forward kinematics of the commanded lengths at t_move = {tm:g} s; |p_d - P3| = "
        f"{1e3 * np.linalg.norm(pd - np.asarray(P3)):.3g} mm, mostly along {'xyz'[ax3]} "
        f"({pd[ax3]:.4g} vs {P3[ax3]:g} m)",
    )
    row(
        S,
        "E quasi-static (GPa)",
        paper_freq["E"],
        Eq / 1e9,
        "preset (ISO 12076, 102.2 GPa; the text rounds to 102 in Sec. 4.2)",
    )
    row(S, f"E' at {hz:g} Hz (GPa)", paper_freq["Ed"], Ed / 1e9, "material.storage_modulus (Table 1 node)")
    for wname, mask in (("over [0, t_move]", move), ("whole run incl. 1 s after the stop", None)):
        er = error_diffs(np.asarray(dyn.result.error), np.asarray(qs.result.error), ts, mask)
        for ax, an in enumerate("xyz"):
            row(
                S,
                f"tracking error diff {an}, {wname} (mm)",
                paper_diff[ax],
                float(er["max_mm"][ax]),
                f"at {er['t_max_s'][ax]:.3g} s; max |e_{an}| (E) = {er['ref_max_mm'][ax]:.3g} mm",
            )
        row(S, f"tracking error diff, relative, {wname} (%)", paper_pct, float(er["norm_pct"]), rel_note(er))
    fq_m, fd_m = fundamental(qs.result, move), fundamental(dyn.result, move)
    fq_r, fd_r = fundamental(qs.result, slice(None)), fundamental(dyn.result, slice(None))
    for lbl, r, fm, fr, pv in (
        ("E", qs, fq_m, fq_r, paper_freq["fq"]),
        ("E'", dyn, fd_m, fd_r, paper_freq["fd"]),
    ):
        fa = np.asarray(r.result.frequency_hz)
        row(
            S,
            f"fundamental frequency f1, {lbl} (Hz)",
            pv,
            float(np.median(fm)),
            f"median over [0, t_move]; range {fm.min():.3g}-{fm.max():.3g} (move), {fr.min():.3g}-"
            f"{fr.max():.3g} (whole run); over the move f2 {fa[move, 1].min():.3g}-{fa[move, 1].max():.3g}, "
            f"f3 {fa[move, 2].min():.3g}-{fa[move, 2].max():.3g} Hz",
        )
    pr = round(paper_freq["fd"] / paper_freq["fq"], 4) if isinstance(paper_freq["fq"], float) else "-"
    row(
        S,
        "frequency ratio f1(E')/f1(E)",
        pr,
        float(np.median(fd_m / fq_m)),
        f"sqrt(E'/E) = {np.sqrt(Ed / Eq):.4g}: the ratio is set by the moduli, the level by the model",
    )
    f_obs = [
        dominant_frequency(ts[move], np.asarray(r.result.elongation)[move, 0], 0.5 * f.min())
        for r, f in ((qs, fq_m), (dyn, fd_m))
    ]
    row(
        S,
        "cable-1 elongation oscillation frequency, E / E' (Hz)",
        osc_paper,
        f"{f_obs[0]:.3g} / {f_obs[1]:.3g}",
        "largest spectral peak of the cable-1 elongation minus a cubic "
        f"trend over [0, t_move] (resolution about 1/t_move = {1 / tm:.2g} Hz); compare with f1..f3 above",
    )
    row(S, "slack (E)", "-", slack_text(sq), "unilateral law; slack = bilateral tension <= 0")
    row(S, "slack (E')", "-", slack_text(sd), f"min tension {sd['min_tension_N']:.3g} N")


# ------------------------------------------------------------------------------- Sec. 4.3: damping


def sec43() -> None:
    S = "Sec. 4.3 damping, illustrative trapezoid (E' = 134.8 GPa, c = 2.08e9 Pa.s at 2 Hz)"
    spec = cj.load_robot("illustrative3")
    n_out = int(round(8.0 / TRAP_DT)) + 1
    _, traj, runs = study.run_laws(
        spec, ("log", "log-damped"), trajectory="trapezoid", E_dma_hz=2.0, unilateral=True, n_out=n_out
    )
    by = {r.law: r for r in runs}
    und, dam = by["log"], by["log-damped"]
    DETAILS["illustrative3_damping"] = {k: study.summarise(spec, "trapezoid", r) for k, r in by.items()}
    ts = np.asarray(und.result.ts)
    Ed, c = float(dam.E[0]), float(dam.c[0])
    row(S, "c at 2 Hz (Pa.s)", 2.08e9, c, "material.damping_coefficient; Table 1 prints N.m^-1.s")
    f = float(np.median(np.asarray(und.result.frequency_hz)[ts <= 3.3, 0]))
    zeta = np.pi * f * c / Ed
    row(
        S,
        "Kelvin-Voigt damping ratio of the fundamental",
        "-",
        zeta,
        f"zeta = c w / (2 E') = pi f c / E' at f1 = {f:.3g} Hz (our fundamental, median over 0-3.3 s), for "
        "a purely axial mode",
    )
    phases = [((0.0, 3.3), (0.2, 1.2), (2.3, 3.3)), ((4.0, 7.0), (4.0, 5.0), (6.0, 7.0))]
    for ph, early, late in phases:
        amps = {}
        for k, r in by.items():
            x = 1e3 * np.asarray(r.result.elongation)[:, 0]
            amps[k] = (oscillation_amplitude(ts, x, ph, early), oscillation_amplitude(ts, x, ph, late))
        (ue, ul), (de, dl) = amps["log"], amps["log-damped"]
        dt = 0.5 * (late[0] + late[1]) - 0.5 * (early[0] + early[1])
        P = f"cable-1 elongation oscillation, {ph[0]:g}-{ph[1]:g} s:"
        row(
            S,
            f"{P} late/early amplitude, undamped",
            "no decay",
            ul / ue,
            f"half peak-to-peak about a cubic trend fitted over the phase: {ue:.3g} mm in {early} s, "
            f"{ul:.3g} mm in {late} s; the undamped amplitude varies too "
            "(three close modes beat, their frequencies drift, the trend is only fitted): compare the "
            "decays below",
        )
        row(
            S,
            f"{P} late/early amplitude, damped",
            "decays",
            dl / de,
            f"{de:.3g} mm in {early} s, {dl:.3g} mm in {late} s",
        )
        row(
            S,
            f"{P} damped decay / undamped decay",
            "-",
            (dl / de) / (ul / ue),
            f"Kelvin-Voigt prediction exp(-2 pi f1 zeta dt) = {np.exp(-2 * np.pi * f * zeta * dt):.3g} "
            f"for dt = {dt:g} s between the window centres; damped/undamped amplitude in the late window "
            f"{dl / ul:.3g}",
        )
    move = ts <= traj.t_move + 1e-9
    er = error_diffs(np.asarray(dam.result.error), np.asarray(und.result.error), ts, move)
    row(
        S,
        "tracking error diff damped vs undamped, over [0, t_move] (mm)",
        "significant",
        f"{mm_list(er['max_mm'])}",
        "x, y, z; " + rel_note(er),
    )
    sd = DETAILS["illustrative3_damping"]["log-damped"]
    row(S, "slack (damped)", "-", slack_text(sd), "unilateral law")


# ---------------------------------------------------------------------------------- Table 1 checks


def table1() -> None:
    S = "Table 1 and Sec. 3.1: consistency of the printed DMA data"
    T = material.DMA_TABLE1
    chk = material.table1_consistency()
    for i, f in enumerate(T.frequency):
        row(
            S,
            f"{f:g} Hz: eta printed vs tan(phi)",
            float(T.eta[i]),
            float(np.tan(T.phi[i])),
            f"printed/recomputed - 1 = {100 * chk['eta_vs_tan_phi'][i]:+.3g} % (phi = "
            f"{np.degrees(T.phi[i]):.3g} deg, eta printed to 2 digits)",
        )
    for i, f in enumerate(T.frequency):
        c9 = T.E_storage[i] * T.eta[i] / (2 * np.pi * f)
        row(
            S,
            f"{f:g} Hz: c printed vs E' eta / (2 pi f) (Pa.s)",
            float(T.c[i]),
            float(c9),
            f"printed/recomputed - 1 = {100 * chk['c_vs_eq9'][i]:+.3g} %; unit is Pa.s, not N.m^-1.s",
        )
    for i, f in enumerate(T.frequency):
        row(
            S,
            f"{f:g} Hz: |E*| printed vs sigma_max/eps_max (GPa)",
            float(T.E_abs[i] / 1e9),
            float(T.sigma_max[i] / T.eps_max[i] / 1e9),
            f"printed/recomputed - 1 = {100 * chk['E_abs_vs_stress_strain'][i]:+.3g} %",
        )
    A_app = material.apparent_area(T.diameter)
    E_app = material.convert_modulus(T.E_iso, T.metallic_area, A_app)
    row(
        S,
        "E on the apparent area (GPa)",
        58.2,
        E_app / 1e9,
        f"102.2 GPa x A_c / (pi (4 mm)^2 / 4) = 102.2 x {T.metallic_area:.5g} / {A_app:.5g}; the paper's "
        "58.2 +- 1.3 is consistent",
    )
    row(
        S,
        "E'(2 Hz) / E_iso",
        1.3,
        float(material.storage_modulus(2.0)) / T.E_iso,
        "the paper's 'about 30 % higher'",
    )


# --------------------------------------------------------------------------------------------- main


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/reproduction", help="output directory (default out/reproduction)")
    args = ap.parse_args(argv)
    out = Path(args.out)
    t0 = time.perf_counter()
    sec411()
    sec412_caroca()
    sec412_fast()
    sec42(
        "illustrative3",
        "Sec. 4.2 dynamic stiffening, illustrative trapezoid (log law, unilateral, stop = instant)",
        2.0,
        TRAP_DT,
        (20.30, 0.23, 8.5),
        "(20.30, 0.23, 8.5)",
        (8.0, 4.5, 9.0),
        24.0,
        {"E": 102.0, "Ed": 134.8, "fq": 1.67, "fd": 1.9},
        "1-2",
    )
    sec42(
        "caroca3",
        "Sec. 4.2 dynamic stiffening, CAROCA trapezoid (log law, unilateral, stop = instant)",
        10.0,
        CAROCA_TRAP_DT,
        (0.74, -0.4, 2.6),
        "(0.74, -0.4, 2.6)",
        (0.1, 0.05, 1.26),
        16.2,
        {"E": 102.0, "Ed": 130.1, "fq": "-", "fd": "-"},
        "10-11",
    )
    sec43()
    table1()
    md = markdown()
    wall = time.perf_counter() - t0
    out.mkdir(parents=True, exist_ok=True)
    (out / "reproduction_table.md").write_text(md)
    (out / "reproduction.json").write_text(
        json.dumps(
            {"rows": ROWS, "runs": DETAILS, "wall_s": wall, "cdpr_jax": cj.__version__},
            indent=1,
            default=float,
        )
    )
    sys.stdout.write(md)
    print(f"\n(wall {wall:.0f} s; written to {out}/reproduction_table.md and reproduction.json)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
