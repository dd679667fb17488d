"""Worst-case position error under parameter uncertainty (accuracy paper, Eq. 25): `Delta p_max = max over a
box of |p(theta) - p_ini|`, by `cdpr_jax.accuracy.search.worst_case_batch` (staged search: linearisation,
vertex
screening, projected Adam ascent through the implicit adjoint of the direct model, vertex polish) against
exhaustive vertex enumeration and a scipy SLSQP search (the fmincon analog).

Robot `am15`, poses drawn as in `benchmarks/statics.py` (`_accessible_poses`: uniform in
`[-6.5, 6.5]^2 x [3, 14]` m, kept where the inverse model says they are accessible); at each pose the
unstrained lengths and the warm start are the nominal inverse model at `p_ini`.

1. Box of the 4 moduli, `E_nom +- 30 %` (`modulus_box`, Eq. 23), for n poses:
   - `search`: `cdpr_jax.accuracy.search.worst_case_batch` with the default `SearchSettings` (the box centre's
     equilibrium by Newton, then Dogleg where it failed; every later solve Newton from it: centre +
     linearised vertex + 1 random start, 5 Adam steps, 4 vertices screened on the linearisation, 2 rounds
     of vertex polish), every stage one batch of one compiled solve (with and without the adjoint; the batch
     engine calls it in whole calls of `SearchSettings.rows_large` rows, the rest in calls of
     `SearchSettings.rows`), on chunks of `--batch` poses;
   - `search_alt`: the same with `--alt` settings (`n_random,steps,polish`; default `2,10,0`, the
     previous default without the vertex polish, for comparison);
   - `vertex`: `|p - p_ini|` at the 16 vertices, `direct_geometry` vmapped over (pose, vertex) pairs via
     `cdpr_jax.batch.direct_batch` (`solvers.MAPS`: 3 fixed Newton steps, 8 more on the pairs left
     unconverged, then Dogleg). Its maximum over the converged vertices is the reference;
   - `scipy`: per pose on a subset, `scipy.optimize.minimize(method="SLSQP", bounds=[0, 1]^4)` on the
     normalised moduli from the centre, finite-difference gradients (scipy's default 2-point, step 1.5e-8
     in the normalised coordinates) of the numpy/scipy direct model (`benchmarks/scipy_statics.py`,
     `root("hybr")` per evaluation, warm-started from the numpy inverse model).
   Agreement: `rel_gap = (vertex_max - value) / vertex_max` per pose (> 0: the method fell short of the
   vertex maximum, < 0: it found more, e.g. an interior maximum or a solve that did not converge);
   `frac_within` is the fraction of all poses with `|rel_gap| <= 1e-3` and a converged solve at the
   method's maximiser (target >= 99.9 %).
2. Box of 16 parameters: the 4 moduli `+- 30 %` and the 12 anchor coordinates (`exits`) `+- 5 mm`, on a few
   poses: `search` (`worst_case_batch` over the poses, default settings) against the 65,536 vertices
   (`direct_geometry` vmapped over chunks of 4096 vertices, Newton from the search's box-centre
   equilibrium, no gradient, one jit). Target: search >= 10x faster.

Timings exclude compilation (`compile_s`: first chunk minus its steady time) and the inverse models (warm
starts); scipy's numpy inverse models are not timed either. The machine may be shared with other jobs
(see `load_average_1min_at_start`): timings are noisy. Results go to benchmarks/results/.

Usage: python benchmarks/worst_case.py [--quick] [--json PATH] [--sizes 1000,10000] [--scipy-poses 20]
       [--poses16 5 (0: skip the 16-parameter box)] [--alt none]
"""

from __future__ import annotations

import argparse
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import add_json_argument, load_average, machine_info, rss_mb, write_results  # noqa: E402
from scipy_statics import direct_geometry_np, inverse_geometry_np, params_from_robot  # noqa: E402
from statics import _accessible_poses  # noqa: E402

SEED = 0
TOL = 1e-3  # |rel_gap| counted as agreement
TARGETS = {"frac_within": 0.999, "rel_gap_tol": TOL, "search_vs_enumeration_16": 10.0}


def _failed(st):
    from cdpr_jax.core.status import failed

    return failed(np.asarray(st))


def _status_counts(st) -> dict:
    from cdpr_jax.core.status import counts

    return counts(st)


def _settings(**kw):
    from cdpr_jax.accuracy.search import SearchSettings

    return SearchSettings(**kw)


def _settings_dict(settings) -> dict:
    """The search settings as JSON (solver objects by their repr)."""
    import dataclasses

    return {
        f.name: (v if isinstance(v, int | float) else repr(v))
        for f in dataclasses.fields(settings)
        for v in [getattr(settings, f.name)]
    }


def _tree_take(tree, idx):
    import jax

    return jax.tree_util.tree_map(lambda x: np.asarray(x)[idx], tree)


def _chunked(fn, tree, n: int, batch: int):
    """`fn` (jitted, batch of `batch` poses) over the `n` poses of `tree`, padding the last chunk; returns
    `(host outputs, compile_s, steady_s)` (the first chunk is run once more, untimed, to compile)."""
    import jax

    def call(s):
        idx = np.arange(s, s + batch)
        idx = np.where(idx < n, idx, 0)
        out = fn(_tree_take(tree, idx))
        return jax.tree_util.tree_map(np.asarray, jax.block_until_ready(out))

    t0 = time.perf_counter()
    call(0)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    outs = [call(s) for s in range(0, n, batch)]
    steady = time.perf_counter() - t0
    out = jax.tree_util.tree_map(lambda *xs: np.concatenate(xs)[:n], *outs)
    return out, max(first - steady / len(outs), 0.0), steady


def _agreement(values, ok, vmax) -> dict:
    """Relative gaps to the vertex maximum over the poses where the method's solve converged (`ok`)."""
    gap = (vmax - values) / vmax
    within = ok & (np.abs(gap) <= TOL)
    g = gap[ok]
    return {
        "max_rel_gap": float(np.max(g)) if g.size else None,
        "min_rel_gap": float(np.min(g)) if g.size else None,
        "frac_within": float(np.mean(within)),
        "n_compared": int(values.size),
        "n_not_converged": int(np.sum(~ok)),
        "n_short": int(np.sum(ok & (gap > TOL))),
        "n_over": int(np.sum(ok & (gap < -TOL))),
        "worst_short_idx": [int(i) for i in np.flatnonzero(ok & (gap > TOL))[:10]],
    }


def _search_fn(robot, box, settings):
    from cdpr_jax.accuracy import search
    from cdpr_jax.core.solvers import Retry

    def fn(inv):
        w = search.worst_case_batch(robot, box, inv, inv.p, settings=settings)
        return {"value": w.value, "status": w.status, "u_star": w.u_star, "n_failed": w.n_failed}

    def warm_up(inv):
        """Compile the retry pass (the box centre by the robust solver, in the engine's retry call size) so
        that its one-off compilation lands in `compile_s`, not in the steady time of the chunk that first
        needs it."""
        from cdpr_jax.engine import RETRY_ROWS

        sub = _tree_take(inv, np.arange(min(RETRY_ROWS, len(inv.p))))
        robust = Retry(settings.centre.robust, None)
        # value only, as the retry pass runs it (evaluate_batch: no gradient in the robust pass)
        search.solve_at(robot, box, sub, np.full(box.size, 0.5), strategy=robust, cap=RETRY_ROWS, grad=False)

    fn.warm_up = warm_up
    return fn


def _vertex_4(robot, box, inv, n: int, batch: int):
    """`|p - p_ini|` at the 16 vertices of the modulus box, via `direct_batch` on (pose, vertex) pairs."""
    import jax

    from cdpr_jax.batch import direct_batch
    from cdpr_jax.core.solvers import MAPS
    from cdpr_jax.uncertainty.box import vertices

    V = vertices(box.size)
    lo, hi = np.asarray(box.lo["E"]), np.asarray(box.hi["E"])
    E_v = lo + V * (hi - lo)  # (16, m)
    nv = len(V)

    def fn(inv_b):
        b = len(inv_b.p)
        rep = jax.tree_util.tree_map(lambda x: np.repeat(np.asarray(x), nv, 0), inv_b)
        E = np.tile(E_v, (b, 1))
        out = direct_batch(robot, rep.lengths, E, rep, strategy=MAPS, cap=b * nv)
        val = np.linalg.norm(np.asarray(out.p) - rep.p, axis=1).reshape(b, nv)
        return {"values": val, "status": np.asarray(out.status).reshape(b, nv)}

    return _chunked(fn, inv, n, batch)


def _scipy_search(par, box, p, maxiter: int = 100) -> dict:
    """SLSQP over the normalised moduli `u in [0, 1]^4` from the centre, finite-difference gradients."""
    from scipy.optimize import minimize

    lo, hi = np.asarray(box.lo["E"], float), np.asarray(box.hi["E"], float)
    guess = inverse_geometry_np(par, p)
    nfev = [0, 0]  # objective calls, calls that did not converge

    def f(u):
        d = direct_geometry_np(par, guess["L_T"], lo + u * (hi - lo), guess)
        nfev[0] += 1
        nfev[1] += not d["success"]
        return -float(np.linalg.norm(d["p"] - p))

    t0 = time.perf_counter()
    res = minimize(
        f,
        np.full(lo.size, 0.5),
        method="SLSQP",
        bounds=[(0.0, 1.0)] * lo.size,
        options=dict(maxiter=maxiter, ftol=1e-10),
    )
    wall = time.perf_counter() - t0
    d = direct_geometry_np(par, guess["L_T"], lo + np.clip(res.x, 0, 1) * (hi - lo), guess)
    return {
        "value": float(np.linalg.norm(d["p"] - p)),
        "ok": bool(d["success"]),
        "wall": wall,
        "nfev": nfev[0],
        "nfev_failed": nfev[1],
        "nit": int(res.nit),
        "u": np.asarray(res.x),
    }


def _modulus_cases(robot, box, n, rng, args, alt, cases) -> None:
    from cdpr_jax.core.solvers import MAPS

    P, inv = _accessible_poses(robot, n, rng)
    ref, c_v, s_v = _vertex_4(robot, box, inv, n, args.vertex_batch)
    vals = np.where(~_failed(ref["status"]), ref["values"], -np.inf)
    vmax = vals.max(1)
    v_arg = vals.argmax(1)
    has_ref = np.isfinite(vmax)
    base = {"n": n, "params": box.size, "n_vertices": 2**box.size}
    cases.append(
        base
        | {
            "method": "vertex",
            "per_s": n / s_v,
            "steady_s": s_v,
            "compile_s": c_v,
            "max_rel_gap": 0.0,
            "frac_within": 1.0,
            "status_counts": _status_counts(ref["status"]),
            "poses_without_converged_vertex": int(np.sum(~has_ref)),
            "solver": f"direct_batch, solvers.MAPS = {MAPS!r}",
            "chunk_poses": args.vertex_batch,
        }
    )
    _print(cases[-1])
    settings = [("search", _settings())]
    if alt is not None:
        alt_kw = dict(zip(("n_random", "steps", "polish"), alt, strict=True))
        settings.append(("search_alt", _settings(**alt_kw)))
    for name, S in settings:
        fn = _search_fn(robot, box, S)
        t0 = time.perf_counter()
        fn.warm_up(inv)
        c_retry = time.perf_counter() - t0
        out, c_s, s_s = _chunked(fn, inv, n, args.batch)
        c_s += c_retry
        ok = ~_failed(out["status"]) & has_ref
        vertex_hit = np.all(out["u_star"] == np.asarray(_vertices(box.size))[v_arg], axis=1)
        case = (
            base
            | {
                "method": name,
                "per_s": n / s_s,
                "steady_s": s_s,
                "compile_s": c_s,
                "settings": _settings_dict(S),
                "chunk_poses": args.batch,
                "status_counts": _status_counts(out["status"]),
                "frac_same_vertex": float(np.mean(vertex_hit)),
                "poses_with_failed_solves": int(np.sum(out["n_failed"] > 0)),
            }
            | _agreement(out["value"], ok, vmax)
        )
        cases.append(case)
        _print(case)
    # scipy on a subset
    k = min(args.scipy_poses, n)
    idx = rng.choice(n, size=k, replace=False)
    par = params_from_robot(robot)
    res = [_scipy_search(par, box, P[i]) for i in idx]
    wall = sum(r["wall"] for r in res)
    ok = np.array([r["ok"] for r in res]) & has_ref[idx]
    case = (
        base
        | {
            "method": "scipy",
            "per_s": k / wall,
            "steady_s": wall,
            "scipy_poses": k,
            "settings": {
                "method": "SLSQP",
                "jac": "2-point finite differences",
                "x0": "centre",
                "ftol": 1e-10,
            },
            "nfev_mean": float(np.mean([r["nfev"] for r in res])),
            "nit_mean": float(np.mean([r["nit"] for r in res])),
            "nfev_failed_total": int(sum(r["nfev_failed"] for r in res)),
            "frac_at_vertex": float(np.mean([np.all(np.abs(r["u"] - np.round(r["u"])) < 1e-6) for r in res])),
        }
        | _agreement(np.array([r["value"] for r in res]), ok, vmax[idx])
    )
    cases.append(case)
    _print(case)


def _vertices(k):
    from cdpr_jax.uncertainty.box import vertices

    return vertices(k)


def _box16_cases(robot, n, rng, cases) -> dict:
    import jax
    import jax.numpy as jnp

    from cdpr_jax.accuracy import search
    from cdpr_jax.statics.equilibrium import direct_geometry
    from cdpr_jax.uncertainty import box as unc

    E = np.asarray(robot.E, float)
    X = np.asarray(robot.exits, float)
    box = unc.make_box(robot, {"E": (0.7 * E, 1.3 * E), "exits": (X - 0.005, X + 0.005)})
    _, inv = _accessible_poses(robot, n, rng)
    # search: worst_case_batch over the poses (first call compiles)
    t0 = time.perf_counter()
    w = search.worst_case_batch(robot, box, inv, inv.p)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    w = search.worst_case_batch(robot, box, inv, inv.p)
    s_s = time.perf_counter() - t0
    # enumeration: 2^16 vertices per pose, chunks of 4096, the direct model alone (no gradient), Newton from
    # the search's box-centre equilibrium (the same continuation start as the search's own solves), one jit
    chunk = 4096
    V = unc.vertices(box.size)

    def one(L, warm, p_ref, u):
        d = direct_geometry(unc.apply(robot, box.from_unit(u)), L, None, warm)
        return jnp.linalg.norm(d.p - p_ref), d.status

    g = jax.jit(jax.vmap(one, in_axes=(None, None, None, 0)))
    warm = [jax.tree_util.tree_map(lambda x, i=i: jnp.asarray(np.asarray(x)[i]), w.centre) for i in range(n)]
    t0 = time.perf_counter()
    jax.block_until_ready(g(inv.lengths[0], warm[0], inv.p[0], jnp.asarray(V[:chunk])))
    c_first = time.perf_counter() - t0
    vmax, n_nc, chunk_s = np.empty(n), 0, []
    t0 = time.perf_counter()
    for i in range(n):
        best = -np.inf
        for s in range(0, len(V), chunk):
            tc = time.perf_counter()
            v, st = g(inv.lengths[i], warm[i], inv.p[i], jnp.asarray(V[s : s + chunk]))
            v, bad = np.asarray(v), _failed(st)
            chunk_s.append(time.perf_counter() - tc)
            n_nc += int(np.sum(bad))
            if np.any(~bad):
                best = max(best, float(np.max(v[~bad])))
        vmax[i] = best
    s_v = time.perf_counter() - t0
    ok = ~_failed(w.status)
    base = {"n": n, "params": box.size, "n_vertices": len(V)}
    cv = base | {
        "method": "vertex",
        "per_s": n / s_v,
        "steady_s": s_v,
        "compile_s": max(c_first - float(np.median(chunk_s)), 0.0),
        "vertex_solves_not_converged": n_nc,
        "chunk_vertices": chunk,
        "solver": "direct_geometry Newton (32 steps) from the search's centre equilibrium, vmapped over each "
        "chunk",
        "max_rel_gap": 0.0,
        "frac_within": 1.0,
    }
    cs = (
        base
        | {
            "method": "search",
            "per_s": n / s_s,
            "steady_s": s_s,
            "compile_s": max(first - s_s, 0.0),
            "settings": _settings_dict(_settings()),
            "values_m": [float(x) for x in np.asarray(w.value)],
            "vertex_max_m": [float(x) for x in vmax],
            "u_star_at_vertex": [bool(np.all((u == 0) | (u == 1))) for u in np.asarray(w.u_star)],
        }
        | _agreement(np.asarray(w.value), ok & np.isfinite(vmax), vmax)
    )
    cases.extend([cv, cs])
    _print(cv)
    _print(cs)
    return {"exits_halfwidth_m": 0.005, "E_rel": 0.3}


def _print(c) -> None:
    gap = c.get("max_rel_gap")
    gap_s = "" if gap is None else f"max gap {gap:9.2e}  min gap {c.get('min_rel_gap', 0.0):9.2e}  "
    extra = ""
    if "n_not_converged" in c:
        extra = (
            f"within {100 * c['frac_within']:.2f} %  (not conv. {c['n_not_converged']}, "
            f"short {c['n_short']}, over {c['n_over']})"
        )
    comp = f"  compile {c['compile_s']:.1f} s" if "compile_s" in c else ""
    print(
        f"k={c['params']:>2d} n={c['n']:>6d} {c['method']:<10s} {c['per_s']:10.2f} poses/s "
        f"({c['steady_s']:.1f} s{comp})  {gap_s}{extra}",
        flush=True,
    )


def _table(cases) -> list[dict]:
    rows = []
    print("\nsummary (poses/s; ratios = search rate / other rate)")
    print(
        f"{'params':>6s} {'n':>6s} {'method':<10s} {'poses/s':>10s} {'max gap':>10s} {'within':>8s} "
        f"{'search/x':>9s} {'alt/x':>8s}"
    )
    for c in cases:
        same = [d for d in cases if d["n"] == c["n"] and d["params"] == c["params"]]
        s = next((d for d in same if d["method"] == "search"), None)
        a = next((d for d in same if d["method"] == "search_alt"), None)
        r_s = s["per_s"] / c["per_s"] if s else None
        r_a = a["per_s"] / c["per_s"] if a else None
        c["search_ratio"] = r_s
        if a:
            c["search_alt_ratio"] = r_a
        gap = c.get("max_rel_gap")
        fw = c.get("frac_within")
        print(
            f"{c['params']:>6d} {c['n']:>6d} {c['method']:<10s} {c['per_s']:>10.2f} "
            f"{'' if gap is None else f'{gap:.1e}':>10s} {'' if fw is None else f'{100 * fw:.2f}%':>8s} "
            f"{'' if r_s is None else f'{r_s:.2f}':>9s} {'' if r_a is None else f'{r_a:.2f}':>8s}"
        )
        rows.append(c)
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="n = 100, 5 scipy poses, 1 pose for the 16-box")
    ap.add_argument("--sizes", default=None, help="comma-separated pose counts (default 1000,10000)")
    ap.add_argument("--scipy-poses", type=int, default=None, help="scipy poses per size (default 20)")
    ap.add_argument("--poses16", type=int, default=None,
                    help="poses for the 16-parameter box (default 5; 0: skip that case)")
    ap.add_argument("--batch", type=int, default=1000,
                    help="poses per worst_case_batch call (default 1000: the engine fills its 256-row calls)")
    ap.add_argument("--vertex-batch", type=int, default=1000, help="poses per vertex chunk (default 1000)")
    ap.add_argument(
        "--alt",
        default="2,10,0",
        help="extra search settings 'n_random,steps,polish' ('none' to skip; default 2,10,0)",
    )
    ap.add_argument(
        "--time-cap", type=float, default=600.0, help="skip sizes once this many seconds have gone (600)"
    )
    add_json_argument(ap, "worst_case")
    args = ap.parse_args(argv)
    args.t_start = time.perf_counter()
    load = load_average()

    import cdpr_jax as cj
    from cdpr_jax.uncertainty.box import modulus_box

    sizes = [100] if args.quick else [int(s) for s in (args.sizes or "1000,10000").split(",")]
    n_scipy = args.scipy_poses or (5 if args.quick else 20)
    n16 = (1 if args.quick else 5) if args.poses16 is None else args.poses16
    args.scipy_poses = n_scipy
    args.vertex_batch = min(args.vertex_batch, max(sizes))
    args.batch = min(args.batch, max(sizes))
    alt = None if args.alt == "none" else tuple(int(x) for x in args.alt.split(","))
    robot = cj.load_robot("am15").robot
    box = modulus_box(robot, 0.3)
    rng = np.random.default_rng(SEED)
    cases, skipped = [], []
    for n in sizes:
        elapsed = time.perf_counter() - args.t_start
        if args.time_cap and elapsed > args.time_cap:
            skipped.append(n)
            print(f"n={n}: skipped ({elapsed:.0f} s gone, over --time-cap {args.time_cap:.0f} s)", flush=True)
            continue
        _modulus_cases(robot, box, n, rng, args, alt, cases)
    box16 = _box16_cases(robot, n16, rng, cases) if n16 > 0 else None
    rows = _table(cases)
    c16 = {c["method"]: c for c in cases if c["params"] == 16}
    speedup16 = c16["search"]["per_s"] / c16["vertex"]["per_s"] if c16 else None
    if c16:
        print(f"16-parameter box: search {speedup16:.1f}x faster than enumeration (target >= 10x)")
    for c in cases:
        if c["method"].startswith("search") and c["params"] == 4:
            print(
                f"n={c['n']} {c['method']}: within 0.1 % of the vertex max at {100 * c['frac_within']:.2f} % "
                f"of poses (target >= 99.9 %: {'met' if c['frac_within'] >= 0.999 else 'NOT met'})"
            )
    out = {
        "benchmark": "worst_case",
        "robot": "am15",
        "timestamp": datetime.now(UTC).isoformat(),
        "machine": machine_info(load),
        "targets": TARGETS,
        "quick": args.quick,
        "sizes": sizes,
        "sizes_skipped": skipped,
        "box4": {"E_rel": 0.3},
        "box16": box16,
        "search16_vs_enumeration": speedup16,
        "wall_s": time.perf_counter() - args.t_start,
        "peak_rss_mb": rss_mb(),
        "note": "shared machine: timings are noisy (see machine.load_average_1min_at_start)",
        "cases": rows,
    }
    path = write_results("worst_case", out, args.json, quick=args.quick)
    print(f"wall {out['wall_s']:.0f} s; wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
