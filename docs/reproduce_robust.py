r"""Robust compensation against nominal compensation (issue 11, sec. 1; beyond the accuracy paper).

Robot `am15` (the accuracy paper's), `E_i in [0.7, 1.3] E_nom` independently on the four cables (acc.
Eq. 23), both dead-length readings (`elastic`: the preset; `rigid`):

    python docs/reproduce_robust.py [--n 5] [--z 7.5] [--half 3.5]

prints two markdown tables:

1. at the Table 1 points P1 and P2: the worst case `max_E |p - p_d|` that remains after the nominal
   compensation (`compensation.compensate`) and after the robust one (`robust.robust_compensate`), both by
   the independent worst-case search (`search.pose_accuracy(lengths=...)`, as `cdpr-jax compensate
   --robust`), the gain, where the robust lengths put the platform with `E_nom`, the iterations, and
   whether the tension window is active;
2. over an `n x n` grid of the plane `z` (`[-half, half]^2`, inside the accessible region: 3.7 m at 7.5 m,
   docs/reproduction.md): max and mean of both worst cases, each the largest error over the 16 vertices
   recomputed with the batched direct model (`batch.direct_batch`) at the lengths found.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import time

import jax
import numpy as np

import cdpr_jax as cj
from cdpr_jax.accuracy.search import pose_accuracy
from cdpr_jax.batch import direct_batch, inverse_batch, robust_compensate_batch
from cdpr_jax.core import status
from cdpr_jax.studies.accuracy import PAPER, READINGS
from cdpr_jax.uncertainty.box import modulus_box

REL = 0.3


def one(tree):
    return jax.tree_util.tree_map(lambda x: np.asarray(x)[0], tree)


def vertex_worst(robot, points, lengths):
    """The largest `|p - p_d|` over the 16 vertices (moduli written here) at each row's lengths."""
    E = np.asarray(robot.E)
    V = np.array(list(itertools.product(*[((1 - REL) * e, (1 + REL) * e) for e in E])))
    n, nv = len(points), len(V)
    inv = inverse_batch(robot, np.repeat(points, nv, 0))
    d = direct_batch(robot, np.repeat(lengths, nv, 0), np.tile(V, (n, 1)), inv)
    bad = int(np.sum(status.failed(np.asarray(d.status))))
    r = np.linalg.norm(np.asarray(d.p).reshape(n, nv, 3) - points[:, None], axis=-1)
    return r.max(1), bad


def table1(robot, box):
    rows = []
    for name in ("P1", "P2"):
        p = np.asarray(PAPER[name]["p"], dtype=float)
        r = one(robust_compensate_batch(robot, box, p[None], cap=1))
        nominal = pose_accuracy(robot, box, p, lengths=r.nominal_lengths, n_interior=0)["dp_max"]
        robust = pose_accuracy(robot, box, p, lengths=r.lengths, n_interior=0)["dp_max"]
        rows.append(
            f"| {name} | {robot.dead_length} | {1e3 * nominal:.1f} | {1e3 * robust:.1f} | "
            f"{1e3 * (nominal - robust):.1f} | {nominal / robust:.3f} | "
            f"{1e3 * np.linalg.norm(r.p_nominal - p):.1f} | {int(r.iterations)} | "
            f"{'yes' if r.window_active else 'no'} | {status.name(r.status)} |"
        )
    return rows


def plane(robot, box, n, z, half):
    g = np.linspace(-half, half, n)
    pts = np.array([(x, y, z) for x in g for y in g])
    pts = pts[np.asarray(inverse_batch(robot, pts).accessible)]
    r = robust_compensate_batch(robot, box, pts, cap=len(pts))
    f_nom, bad_nom = vertex_worst(robot, pts, np.asarray(r.nominal_lengths))
    f_rob, bad_rob = vertex_worst(robot, pts, np.asarray(r.lengths))
    own = np.max(np.abs(f_rob - np.asarray(r.value)))
    gain = f_nom - f_rob
    return (
        f"| {robot.dead_length} | {len(pts)} | {1e3 * f_nom.max():.1f} | {1e3 * f_rob.max():.1f} | "
        f"{1e3 * f_nom.mean():.1f} | {1e3 * f_rob.mean():.1f} | {1e3 * gain.min():.2f} .. "
        f"{1e3 * gain.max():.2f} | {np.mean(f_nom / f_rob):.3f} | {int(np.sum(status.is_ok(r.status)))} | "
        f"{bad_nom + bad_rob} | {1e3 * own:.1e} |"
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=5, help="grid points per side of the plane")
    ap.add_argument("--z", type=float, default=7.5, help="height of the plane (m)")
    ap.add_argument("--half", type=float, default=3.5, help="half side of the plane's square (m)")
    a = ap.parse_args(argv)
    base = cj.load_robot("am15").robot
    t0 = time.perf_counter()
    t1, maps = [], []
    for reading in READINGS:
        robot = dataclasses.replace(base, dead_length=reading)
        box = modulus_box(robot, REL)
        t1 += table1(robot, box)
        maps.append(plane(robot, box, a.n, a.z, a.half))
    print("| point | reading | nominal compensation (mm) | robust (mm) | gain (mm) | ratio | "
          "robust: `p(E_nom)` off `p_d` (mm) | iterations | window active | status |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    print("\n".join(t1))
    print()
    print(f"Plane z = {a.z} m, {a.n} x {a.n} grid over [-{a.half}, {a.half}]^2 m (accessible points):")
    print()
    print("| reading | points | max nominal (mm) | max robust (mm) | mean nominal (mm) | mean robust (mm) | "
          "gain min .. max (mm) | mean ratio | robust converged | failed vertex solves | "
          "robust's own max - recomputed (mm) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    print("\n".join(maps))
    print(f"\n({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
