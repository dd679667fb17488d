"""Cable interference (`cdpr_jax.statics.interference`): `--n` cogiro poses (default 1e4), straight cables
(the inverse model's chords) and sagging ones (the direct model's catenaries at the inverse lengths),
against a per-pose numpy implementation.

Poses are drawn uniformly (seed `SEED`) in `BOX`; their geometry comes from `batch.inverse_batch` and
`batch.direct_batch` (untimed). Rows whose direct solve did not converge are dropped from both cases.

- cdpr_jax: `jax.jit(jax.vmap(interference))` in chunks of `CHUNK` rows (the last one padded); the first
  pass (trace and compile, or load from the persistent cache) gives `compile_s = first_s - steady_s`, the
  best of 2 more `steady_s`; `cdpr_jax_per_s = n / steady_s`.
- numpy, one pose at a time (`numpy_interference`, on `--numpy-poses` poses, default 200): the shapes
  (the chords, or Irvine's catenary written out with `arcsinh`), the cable-cable distances by Ericson's
  clamped closest-point algorithm ("Real-Time Collision Detection", 5.1.9) vectorised over the segment pairs
  of each cable pair, and the cable-platform distance from the box signed distance of `PLATFORM_SUBSAMPLES`
  points per segment (cogiro shares no cable end: no exclusion but the platform's own-attachment arc).
  `ratio = cdpr_jax_per_s / numpy_per_s`; `max_cable_margin_diff` (exact against exact) and
  `max_platform_margin_diff` (the point sampling's error, <= the sample spacing) on those poses.

Usage: python benchmarks/interference.py [--quick] [--n 10000] [--numpy-poses 200] [--json PATH].
Results: `benchmarks/results/interference-<UTC timestamp>.json` (and `interference-latest.json`;
`--quick`: 1e3 poses, 30 numpy poses, `interference-quick-<stamp>.json`).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import add_json_argument, load_average, machine_info, write_results  # noqa: E402

SEED = 0
BOX = ([-5.0, -3.5, 1.0, -15.0, -15.0, -30.0], [5.0, 3.5, 4.0, 15.0, 15.0, 30.0])
CHUNK = 1000
PLATFORM_SUBSAMPLES = 64


# ----------------------------------------------------------------------------------------------------------
# numpy reference, one pose


def _catenary_np(A, b, H, V_P, L, EA, w, K):
    """Irvine's catenary from b (arc 0) to the exit, in the vertical plane of A and b (numpy)."""
    e = np.array([b[0] - A[0], b[1] - A[1], 0.0])
    e /= np.hypot(e[0], e[1])
    s = np.linspace(0.0, L, K)
    V_A = V_P - w * s  # the lower end of the last s of the segment
    X = H * s / EA + H / w * (np.arcsinh(V_P / H) - np.arcsinh(V_A / H))
    Z = (V_P**2 - V_A**2) / (2 * w * EA) + (np.hypot(H, V_P) - np.hypot(H, V_A)) / w
    return b - X[:, None] * e - Z[:, None] * np.array([0.0, 0.0, 1.0])


def _ericson(p0, p1, q0, q1):
    """Closest distance of segment arrays (..., 3) by Ericson's clamped algorithm (numpy)."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e, f = (d1 * d1).sum(-1), (d2 * d2).sum(-1), (d2 * r).sum(-1)
    c, b = (d1 * r).sum(-1), (d1 * d2).sum(-1)
    den = a * e - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(den > 1e-14 * a * e, np.clip((b * f - c * e) / den, 0, 1), 0.0)
        t = (b * s + f) / e
        s = np.where(t < 0, np.clip(-c / a, 0, 1), np.where(t > 1, np.clip((b - c) / a, 0, 1), s))
    t = np.clip(t, 0, 1)
    return np.linalg.norm(p0 + s[..., None] * d1 - q0 - t[..., None] * d2, axis=-1)


def numpy_interference(shapes, p, R, diam, centre, half, rho_own):
    """`(cable_margin, platform_margin)` of one pose's polylines (m, K, 3), attachment first (numpy)."""
    m = len(shapes)
    best = np.inf
    for i in range(m):
        for j in range(i + 1, m):
            X, Y = shapes[i], shapes[j]
            d = _ericson(X[:-1, None], X[1:, None], Y[None, :-1], Y[None, 1:]).min()
            best = min(best, d - (diam[i] + diam[j]) / 2)
    t = np.linspace(0.0, 1.0, PLATFORM_SUBSAMPLES)[None, :, None]
    plat = np.inf
    for i in range(m):
        X = (shapes[i] - p) @ R
        pts = (X[:-1, None] + t * (X[1:] - X[:-1])[:, None]).reshape(-1, 3)
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
        q = np.abs(pts - centre) - half
        sdf = np.linalg.norm(np.maximum(q, 0), axis=-1) + np.minimum(q.max(-1), 0)
        plat = min(plat, sdf[arc >= rho_own[i]].min() - diam[i] / 2)
    return best, plat


# ----------------------------------------------------------------------------------------------------------


def _chunked(fn, g, n):
    """`fn` on `CHUNK`-row slices of the pytree `g` (the last padded by repeating its last row)."""
    import jax

    def rows_at(x, k):
        x = x[k:k + CHUNK]
        return np.concatenate([x, np.repeat(x[-1:], CHUNK - len(x), 0)])

    outs = [fn(jax.tree_util.tree_map(lambda x, k=k: rows_at(x, k), g)) for k in range(0, n, CHUNK)]
    out = jax.block_until_ready(outs)
    return jax.tree_util.tree_map(lambda *x: np.concatenate(x)[:n], *out)


def run_case(kind: str, robot, g, n_np: int, rng) -> dict:
    import jax

    from cdpr_jax.statics import interference as itf

    n = len(g.p)
    fn = jax.jit(jax.vmap(lambda r, x: itf.interference(r, x), in_axes=(None, 0)))
    rp = robot.for_programs(rigid_body=True)
    t0 = time.perf_counter()
    out = _chunked(lambda rows: fn(rp, rows), g, n)
    first = time.perf_counter() - t0
    steady = math.inf
    for _ in range(2):
        t0 = time.perf_counter()
        out = _chunked(lambda rows: fn(rp, rows), g, n)
        steady = min(steady, time.perf_counter() - t0)
    # numpy, one pose at a time
    K = itf.DEFAULT.samples
    diam = np.asarray(itf.cable_diameters(robot))
    centre, half = (np.asarray(x) for x in itf.platform_box(robot))
    rho_own = diam / 2 / math.sin(itf.DEFAULT.shared_angle)
    EA, w, A = np.asarray(robot.EA), np.asarray(robot.linear_mass * robot.g), np.asarray(robot.exits)
    pick = rng.choice(n, size=min(n_np, n), replace=False)
    ref = []
    t0 = time.perf_counter()
    for k in pick:
        if kind == "straight":
            s = np.linspace(0.0, 1.0, K)[:, None]
            shapes = g.attachment[k][:, None] + s * (g.exit[k] - g.attachment[k])[:, None]
        else:
            shapes = np.stack([_catenary_np(A[i], g.attachment[k, i], g.H_u[k, i], g.V_uP[k, i],
                                            g.useful_length[k, i], EA[i], w[i], K) for i in range(len(A))])
        ref.append(numpy_interference(shapes, g.p[k], g.rotation[k], diam, centre, half, rho_own))
    np_s = time.perf_counter() - t0
    ref = np.array(ref)
    dc = np.abs(ref[:, 0] - out.cable_margin[pick])
    dp = np.abs(ref[:, 1] - out.platform_margin[pick])
    case = {
        "kind": kind, "n": n, "first_s": first, "steady_s": steady, "compile_s": first - steady,
        "cdpr_jax_per_s": n / steady, "numpy_poses": len(pick), "numpy_per_s": len(pick) / np_s,
        "ratio": (n / steady) / (len(pick) / np_s), "free_fraction": float(np.mean(out.free)),
        "max_cable_margin_diff_m": float(dc.max()), "max_platform_margin_diff_m": float(dp.max()),
    }
    print(f"cogiro {kind:8s} n={n}: {case['cdpr_jax_per_s']:.4g} poses/s (compile {case['compile_s']:.1f} "
          f"s), numpy {case['numpy_per_s']:.4g}/s, x{case['ratio']:.0f}; free "
          f"{100 * case['free_fraction']:.1f} %, "
          f"max diff cable {dc.max():.1e} m, platform {dp.max():.1e} m", flush=True)
    return case, out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="1e3 poses, 30 numpy poses")
    ap.add_argument("--n", type=int, default=10000, help="poses (default 1e4)")
    ap.add_argument("--numpy-poses", type=int, default=200, help="numpy poses per case (default 200)")
    add_json_argument(ap, "interference")
    args = ap.parse_args(argv)
    n, n_np = (1000, 30) if args.quick else (args.n, args.numpy_poses)

    import jax

    import cdpr_jax as cj
    from cdpr_jax.batch import direct_batch, inverse_batch

    load = load_average()
    rng = np.random.default_rng(SEED)
    robot = cj.load_robot("cogiro").robot
    lo, hi = (np.asarray(x) for x in BOX)
    poses = lo + (hi - lo) * rng.random((n, 6))
    t0 = time.perf_counter()
    inv = inverse_batch(robot, poses)
    d = direct_batch(robot, inv.lengths, None, inv)
    geometry_s = time.perf_counter() - t0
    ok = np.asarray(d.converged)
    inv, d = (jax.tree_util.tree_map(lambda x: x[ok], g) for g in (inv, d))
    c1, straight = run_case("straight", robot, inv, n_np, rng)
    c2, sag = run_case("sagging", robot, d, n_np, rng)
    flips = int(np.sum(straight.free != sag.free))
    dm = sag.cable_margin - straight.cable_margin
    c2["verdict_changed_vs_straight"] = flips
    c2["cable_margin_change_m"] = [float(dm.min()), float(dm.max())]
    print(f"sag vs the inverse model's chords: verdict changed at {flips} of {ok.sum()} poses, cable margin "
          f"change in [{dm.min():.4f}, {dm.max():.4f}] m")
    run = {"robot": "cogiro", "n_drawn": n, "n_converged": int(ok.sum()), "geometry_s_untimed": geometry_s,
           "chunk": CHUNK, "cases": [c1, c2]}
    stamp = datetime.now(UTC).isoformat(timespec="seconds")
    run.update(benchmark="interference", date=stamp, machine=machine_info(load),
               load_average_1min_at_end=load_average())
    print(f"wrote {write_results('interference', run, args.json, quick=args.quick)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
