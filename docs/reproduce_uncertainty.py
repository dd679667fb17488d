r"""Reproduce the Young's-modulus-uncertainty numbers of the accuracy paper (Sec. 4.1-4.3) on fine grids.

Paty, Binaud, Bugarin, Segonds, "Accuracy of large-scale cable-driven parallel robot with universal joint
pulleys", 2021 ("the paper"); robot `am15` (see docs/reproduce_statics.py), `E_i in [0.7, 1.3] E_nom`
independently on the four cables (acc. Eq. 23).

    python docs/reproduce_uncertainty.py [--out DIR] [--step0 0.1] [--step75 0.2] [--step-lower 0.5]

prints markdown tables and writes them to `DIR/uncertainty_table.md`, every number to
`DIR/uncertainty.json` (default DIR: `out/reproduction_uncertainty`); the sweeps are chunked and
resumable (`DIR/<reading>/<sweep>/chunks`). `cdpr-jax run` (the accuracy study) gives the Table 1 points,
the helix and coarse maps; this script adds what needs finer grids, for the preset (dead length elastic)
and the rigid dead-length reading:

1. the planes at 0 m and 7.5 m (Fig. 13): `Delta p_z` min and max over the box at every accessible pose
   of a fine grid (`--step0`, `--step75`; the accessible part of each plane is found first by the IGM on
   that grid over the whole frame), `workspace.worst_case_map(..., z_range=True)`;
2. `delta p` over the lower half `z <= 7.5 m` (Sec. 4.3, "at most 28 mm") on a grid of step
   `--step-lower`, in two readings: `|Delta p - Delta p_n|` at the maximiser of `Delta p_max` (the Table 1
   definition), and the largest `|p(E) - p(E_nom)|` over the box (its own search: `search.worst_case_batch`
   with the reference `p_ref = p_n`, the nominal position), each checked against the 16-vertex maximum;
3. the x-y projection of Omega (Sec. 4.1: "always square") at P1, P2 and off-axis poses: the 2-D convex
   hull of the 16 vertex images (the map `E -> p` is nearly linear, so these span Omega's projection),
   its number of corners, side lengths and corner angles.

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
import numpy as np

import cdpr_jax as cj
from cdpr_jax.accuracy import maps as ws
from cdpr_jax.accuracy.search import vertex_values, worst_case_batch
from cdpr_jax.batch import inverse_batch
from cdpr_jax.core import status
from cdpr_jax.statics.equilibrium import rigid_start
from cdpr_jax.uncertainty.box import modulus_box

sys.path.insert(0, str(Path(__file__).resolve().parent))
from reproduce_statics import DETAILS, markdown, num, row, table, vec  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CHUNK = 256  # poses per chunk of the maps and of the lower-half search
LOWER_Z = 7.5
OMEGA_POSES = {
    "P1": (0.0, 0.0, 0.0),
    "P2": (0.0, 0.0, 13.25),
    "(3, 0, 7.5)": (3.0, 0.0, 7.5),
    "(2, 2, 10)": (2.0, 2.0, 10.0),
    "(1, -0.5, 3)": (1.0, -0.5, 3.0),
}


def readings():
    robot = cj.load_robot("am15").robot
    return {"elastic (preset)": robot, "rigid": dataclasses.replace(robot, dead_length="rigid")}


def accessible(robot, pts: np.ndarray) -> np.ndarray:
    """The poses of `pts` that the IGM says are accessible (the batch engine pads and chunks them)."""
    return pts[np.asarray(inverse_batch(robot, pts).accessible)]


def warm(robot, p) -> tuple[np.ndarray, object]:
    """`(L_T, warm start)` at pose `p`: the nominal IGM's lengths and its rigid start (the search's own
    warm-start type, so that the vertex solves share the search's compiled solve)."""
    inv = jax.tree_util.tree_map(lambda x: x[0], inverse_batch(robot, np.asarray(p, dtype=float)[None]))
    return np.asarray(inv.lengths), rigid_start(robot, inv)


def grid_at(robot, z0: float, z1: float, step: float) -> np.ndarray:
    b = ws.frame_bounds(robot)
    n_xy = [int(round((hi - lo) / step)) + 1 for lo, hi in b[:2]]
    nz = int(round((z1 - z0) / step)) + 1 if z1 > z0 else 1
    b[2] = (z0, z1)
    return ws.box_grid(b, (*n_xy, nz))


def sweep(robot, box, pts, out: Path, name: str, z_range: bool) -> dict:
    return ws.worst_case_map(
        robot, box, pts, z_range=z_range, out_dir=out / name, key={"sweep": name}, chunk=CHUNK
    )


def planes(tag, robot, box, out: Path, steps: dict) -> None:
    rows = []
    for z, step, paper in ((0.0, steps[0.0], 61.0), (7.5, steps[7.5], 40.0)):
        pts = accessible(robot, grid_at(robot, z, z, step))
        res = sweep(robot, box, pts, out, f"plane_{z:g}", z_range=True)
        ok = ~status.failed(res["wc_status"])
        lo, hi = res["dp_z_min_mm"][ok], res["dp_z_max_mm"][ok]
        P = res["p_ini"][ok]
        worst = max(np.abs(lo).max(), np.abs(hi).max())
        i_lo, i_hi = np.argmin(lo), np.argmax(hi)
        half = np.abs(P[:, :2]).max(0)
        row(
            f"Fig. 13 planes ({tag})",
            f"z = {z:g} m: largest |Delta p_z| over the box (mm)",
            paper,
            float(worst),
            f"{len(pts)} accessible poses, step {step:g} m, |x|, |y| <= {vec(half, 2)} m; Delta p_z_min "
            f"{num(lo.min(), 1)} at {vec(P[i_lo], 2)}, Delta p_z_max {num(hi.max(), 1)} at {vec(P[i_hi], 2)}",
        )
        n_z = 1e3 * res["dp_n"][ok, 2]
        rows.append(
            [
                f"{z:g}",
                step,
                len(pts),
                num(lo.min(), 1),
                num(lo.max(), 1),
                num(hi.min(), 1),
                num(hi.max(), 1),
                num(n_z.min(), 1),
                num(n_z.max(), 1),
                num((hi - lo).max(), 1),
            ]
        )
        DETAILS.setdefault(tag, {})[f"plane_{z:g}"] = {
            "n": len(pts),
            "step_m": step,
            "dp_z_min_mm": [float(lo.min()), float(lo.max())],
            "dp_z_max_mm": [float(hi.min()), float(hi.max())],
            "half_extent_m": half.tolist(),
            "not_converged": int((~ok).sum()),
        }
    table(
        f"Delta p_z over the box on the planes ({tag}; mm)",
        [
            "z (m)",
            "step (m)",
            "poses",
            "min Dp_z_min",
            "max Dp_z_min",
            "min Dp_z_max",
            "max Dp_z_max",
            "min Dp_n,z",
            "max Dp_n,z",
            "max band width",
        ],
        rows,
        "`Delta p_z` is negative (the platform drops): the largest vertical error is `-min Delta p_z_min`. "
        "The band width `Delta p_z_max - Delta p_z_min` is the vertical extent of Omega at that pose.",
    )


def lower_half(tag, robot, box, out: Path, step: float) -> None:
    pts = accessible(robot, grid_at(robot, 0.0, LOWER_Z, step))
    res = sweep(robot, box, pts, out, "lower_half", z_range=False)
    ok = ~status.failed(res["wc_status"]) & ~status.failed(res["dgm_status"])
    # the largest |p(E) - p_n| over the box: the same search with the reference p_n (its own maximiser)
    P, P_n = res["p_ini"][ok], res["p"][ok]
    vals, st = [], []
    for s in range(0, len(P), CHUNK):
        inv = inverse_batch(robot, P[s : s + CHUNK])
        w = worst_case_batch(robot, box, inv, P_n[s : s + CHUNK])
        vals.append(1e3 * np.asarray(w.value))
        st.append(np.asarray(w.status))
    dmax, st = np.concatenate(vals), np.concatenate(st)
    good = ~status.failed(st)
    d_at = res["delta_p_mm"][ok]
    i1, i2 = np.argmax(d_at), np.argmax(np.where(good, dmax, -np.inf))
    # certificate at the two maximisers: the 16-vertex maxima of both objectives
    cert = []
    for i, kind in ((i1, "at the Delta p_max maximiser"), (i2, "max over the box")):
        L, w0 = warm(robot, P[i])
        v, pv, sv = vertex_values(robot, box, L, w0, P_n[i])
        cert.append(f"{kind}: 16-vertex max of |p - p_n| {num(1e3 * v[~status.failed(sv)].max(), 2)} mm")
    row(
        f"Sec. 4.3 lower half ({tag})",
        "max `delta p` over z <= 7.5 m (mm), at the `Delta p_max` maximiser",
        28.0,
        float(d_at.max()),
        f"{len(P)} accessible poses, step {step:g} m; at {vec(P[i1], 2)}; {cert[0]}",
    )
    row(
        f"Sec. 4.3 lower half ({tag})",
        "max `delta p` over z <= 7.5 m (mm), largest |p(E) - p(E_nom)| over the box",
        28.0,
        float(dmax[good].max()),
        f"at {vec(P[i2], 2)}; {cert[1]}; solves not converged: {int((~good).sum())}",
    )
    DETAILS.setdefault(tag, {})["lower_half"] = {
        "n": len(P),
        "step_m": step,
        "delta_p_at_maximiser_mm": float(d_at.max()),
        "delta_p_box_max_mm": float(dmax[good].max()),
        "where_m": [P[i1].tolist(), P[i2].tolist()],
    }


def _angles_deg(poly: np.ndarray) -> np.ndarray:
    a = np.roll(poly, 1, 0) - poly
    b = np.roll(poly, -1, 0) - poly
    c = np.sum(a * b, 1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
    return np.degrees(np.arccos(np.clip(c, -1, 1)))


def omega_projection(tag, robot, box) -> None:
    from scipy.spatial import ConvexHull

    rows = []
    for name, p in OMEGA_POSES.items():
        p = np.asarray(p, dtype=float)
        if not bool(inverse_batch(robot, p[None]).accessible[0]):
            rows.append([name, "not accessible", "", "", "", ""])
            continue
        L, w0 = warm(robot, p)
        _, pv, sv = vertex_values(robot, box, L, w0, p)
        xy = 1e3 * pv[~status.failed(sv), :2]
        hull = ConvexHull(xy)
        poly = xy[hull.vertices]
        # corners: hull vertices whose interior angle is clearly below 180 deg
        ang = _angles_deg(poly)
        corners = poly[ang < 175.0]
        sides = np.linalg.norm(np.roll(corners, -1, 0) - corners, axis=1)
        ang_c = _angles_deg(corners)
        rows.append(
            [
                name,
                len(corners),
                f"{num(sides.min(), 2)} - {num(sides.max(), 2)}",
                num(sides.max() / sides.min(), 3),
                f"{num(ang_c.min(), 1)} - {num(ang_c.max(), 1)}",
                f"{hull.volume:.3g}",
            ]
        )
        DETAILS.setdefault(tag, {}).setdefault("omega_xy", {})[name] = {
            "corners": len(corners),
            "sides_mm": sides.tolist(),
            "angles_deg": ang_c.tolist(),
            "area_mm2": float(hull.volume),
        }
    table(
        f"Omega's x-y projection ({tag}): 2-D hull of the 16 vertex images",
        ["pose", "corners", "sides (mm)", "max/min side", "corner angles (deg)", "area (mm^2)"],
        rows,
        "The paper (Sec. 4.1, Fig. 10c-d): the projection of Omega on the x-y plane is always square.",
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "reproduction_uncertainty")
    ap.add_argument("--step0", type=float, default=0.1, help="grid step on the 0 m plane (m)")
    ap.add_argument("--step75", type=float, default=0.2, help="grid step on the 7.5 m plane (m)")
    ap.add_argument("--step-lower", type=float, default=0.5, help="grid step of the lower half (m)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    for tag, robot in readings().items():
        box = modulus_box(robot, 0.3)
        out = args.out / ("rigid" if tag == "rigid" else "elastic")
        planes(tag, robot, box, out, {0.0: args.step0, 7.5: args.step75})
        lower_half(tag, robot, box, out, args.step_lower)
        omega_projection(tag, robot, box)
    text = markdown()
    print(text)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "uncertainty_table.md").write_text(text)
    (args.out / "uncertainty.json").write_text(json.dumps(DETAILS, indent=2))
    print(f"wall {time.perf_counter() - t0:.0f} s; wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
