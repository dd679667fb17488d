"""Worst-case errors of a rigid-body (6-DOF) platform under modulus uncertainty: the position error
`Delta p_max = max over the box |p(theta) - p_d|` and the orientation error `Delta theta_max = max over the
box angle(R_d^T R(theta))`, by `cdpr_jax.accuracy.search.worst_case_batch` (the staged search of
`benchmarks/worst_case.py`, `quantity="position"` and `"orientation"`) against exhaustive enumeration of
the box's 2^8 = 256 vertices.

Robot `cogiro` (`cj.load_robot("cogiro").robot`: 8 cables, 6-DOF platform, 62 unknowns per equilibrium).
Box: the 8 moduli `E_nom +- 30 %` (`modulus_box(robot, 0.3)`). Poses `(x, y, z, roll, pitch, yaw)` drawn
as in `benchmarks/rigid_direct.py` (`accessible_poses`: uniform, seed `SEED`, in x in [-4, 4], y in [-3, 3],
z in [1, 3.5] m, each angle in [-10, 10] deg, kept where `batch.inverse_batch` says `accessible`); at every
pose the unstrained lengths and the warm start are the nominal inverse model's (untimed).

Per size n (`--sizes`, default 100,1000):

- `vertex` (enumeration, both objectives at once: one solve gives p and R): `direct_batch` on the
  (pose, vertex) rows, `n * 256` of them, from the inverse model's elastic prediction by `solvers.MAPS`
  (3 Newton steps, 8 more on the rows left, then Dogleg), as `worst_case.py` enumerates the point mass's
  16 vertices; in chunks of `--vertex-batch` poses (default 100: 25,600 rows) and calls of
  `--vertex-cap` rows (default 1024: on 2 cores, 100 poses, 2.8 s at 1024 rows a call against 2.9 s at
  256, 3.3 s at 2560 or 4096, 4.2 s at 25,600; the retry stages then run on small calls). The values are
  `|p - p_d|` and `angle_between(R_d, R)` (`R_d = rotation_matrix(roll, pitch, yaw)`); the maximum over
  the vertices whose solve converged is the reference. Timed as `worst_case._chunked` times it: the first
  chunk once more, untimed, to compile (`compile_s` its first time minus a steady chunk's), `steady_s`
  the sweep, evaluation of the objectives and the max over the vertices included.
- `search` per objective: `worst_case_batch(robot, box, inv, p_ref, quantity=...)` on all n poses in one
  call, default `SearchSettings` (`p_ref = inv.p` for the position, the rotation vectors
  `log_rotation(rotation_matrix(rpy))` for the orientation, as `_orientation_accuracy` and
  `maps.worst_case_chunk` call it); `first_s` is the first call (trace, compile or load from the
  persistent cache, `--no-cache` to turn it off, and run), `steady_s` the second (the same inputs),
  `compile_s = first_s - steady_s`. The search's programs (calls of 256 and 1024 rows) are shared
  between the sizes and objectives: the 1024-row ones first compile at the first size with a stage of
  1024 rows or more (n = 1000 by default: 100 poses need only 256-row calls).
- agreement: `rel_gap = (vertex_max - value) / vertex_max` per pose (> 0: the search fell short, < 0: it
  found more); `max_rel_diff = max |rel_gap|`, `n_short` / `n_over` the poses with `rel_gap > REL_TOL`
  / `< -REL_TOL` (1e-6), over the poses where both have a converged maximum; `frac_same_vertex`: the
  search's maximiser is the enumeration's argmax vertex.
- `ratio = vertex steady_s / search steady_s` per objective, against `TARGETS["ratio"]` (5x): PASS/FAIL;
  `ratio_both`: the enumeration against the two searches together (one enumeration gives both maxima).

Timings exclude the inverse models. The machine may be shared (`load_average_1min_at_start`): timings are
noisy. Results: `benchmarks/results/rigid_worst_case-<UTC timestamp>.json` and `rigid_worst_case-latest.json`
(`--quick`: `rigid_worst_case-quick-<stamp>.json`), as the other benchmarks (`_common.write_results`).

Usage: python benchmarks/rigid_worst_case.py [--quick] [--sizes 100,1000] [--vertex-batch 100]
       [--vertex-cap 1024] [--steps 5] [--n-random 1] [--no-cache] [--time-cap 600] [--json PATH]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import add_json_argument, load_average, machine_info, rss_mb, write_results  # noqa: E402
from rigid_direct import BOX, accessible_poses  # noqa: E402
from worst_case import _chunked, _failed, _settings_dict, _status_counts  # noqa: E402

SEED = 0
ROBOT = "cogiro"
SIZES = "100,1000"
E_REL = 0.3
REL_TOL = 1e-6  # |rel_gap| counted as the same maximum
TARGETS = {"ratio": 5.0, "rel_tol": REL_TOL}
OBJECTIVES = ("position", "orientation")
UNITS = {"position": ("mm", 1e3), "orientation": ("deg", float(np.degrees(1.0)))}


def _reference_rotations(rpy_deg: np.ndarray) -> np.ndarray:
    """`log_rotation(rotation_matrix(rpy))` per row: the orientation search's `p_ref`."""
    import jax

    from cdpr_jax.model.pose import log_rotation, rotation_matrix

    return np.asarray(jax.jit(jax.vmap(lambda a: log_rotation(rotation_matrix(a))))(rpy_deg))


def _vertex_fn(robot, box, cap: int):
    """Enumeration on a chunk `{"inv", "rpy"}` of poses: both objectives at the 256 vertices (`direct_batch`
    on the (pose, vertex) rows), their maxima over the converged vertices and the argmax."""
    import jax

    from cdpr_jax.batch import direct_batch
    from cdpr_jax.core.solvers import MAPS
    from cdpr_jax.model.pose import angle_between, rotation_matrix
    from cdpr_jax.uncertainty.box import vertices

    V = vertices(box.size)
    lo, hi = np.asarray(box.lo["E"]), np.asarray(box.hi["E"])
    E_v = lo + V * (hi - lo)  # (256, m)
    nv = len(V)
    angle = jax.jit(jax.vmap(lambda rpy, R: angle_between(rotation_matrix(rpy), R)))

    def fn(chunk):
        inv = chunk["inv"]
        b = len(inv.p)
        rep = jax.tree_util.tree_map(lambda x: np.repeat(np.asarray(x), nv, 0), inv)
        out = direct_batch(robot, rep.lengths, np.tile(E_v, (b, 1)), rep, strategy=MAPS,
                           cap=min(cap, b * nv))
        st = np.asarray(out.status).reshape(b, nv)
        bad = _failed(st)
        res = {"status": st}
        vals = {
            "position": np.linalg.norm(np.asarray(out.p) - rep.p, axis=1),
            "orientation": np.asarray(angle(np.repeat(chunk["rpy"], nv, 0), np.asarray(out.rotation))),
        }
        for q, v in vals.items():
            v = np.where(bad, -np.inf, v.reshape(b, nv))
            res[f"{q}_max"], res[f"{q}_arg"] = v.max(1), v.argmax(1)
        return res

    return fn, V


def _search(robot, box, inv, p_ref, quantity: str):
    """`worst_case_batch` on every pose twice: `(result, first_s, steady_s)`."""
    from cdpr_jax.accuracy.search import worst_case_batch

    times, w = [], None
    for _ in range(2):
        t0 = time.perf_counter()
        w = worst_case_batch(robot, box, inv, p_ref, quantity=quantity, settings=_settings())
        w = {k: np.asarray(getattr(w, k)) for k in ("value", "u_star", "status", "n_failed")}
        times.append(time.perf_counter() - t0)
    return w, times[0], times[1]


def _agreement(values, ok, vmax) -> dict:
    """Relative gaps of the search's maxima to the enumeration's, over the poses where both converged."""
    gap = (vmax - values) / vmax
    g = gap[ok]
    return {
        "max_rel_diff": float(np.max(np.abs(g))) if g.size else None,
        "max_rel_gap": float(np.max(g)) if g.size else None,
        "min_rel_gap": float(np.min(g)) if g.size else None,
        "n_compared": int(np.sum(ok)),
        "n_not_compared": int(np.sum(~ok)),
        "n_short": int(np.sum(ok & (gap > REL_TOL))),
        "n_over": int(np.sum(ok & (gap < -REL_TOL))),
        "worst_short_idx": [int(i) for i in np.flatnonzero(ok & (gap > REL_TOL))[:10]],
    }


def _git_state() -> dict | None:
    """The commit and the modified tracked files of the checkout the package is imported from (None outside
    a git checkout): the figures are those of the working tree, which may differ from the commit."""
    import subprocess

    import cdpr_jax

    root = Path(cdpr_jax.__file__).resolve().parents[1]
    try:
        def git(*a):
            return subprocess.run(["git", "-C", str(root), *a], capture_output=True, text=True, check=True,
                                  timeout=10).stdout.rstrip("\n")

        return {"commit": git("rev-parse", "HEAD"),
                "modified": [line[3:] for line in git("status", "--porcelain", "--untracked-files=no")
                             .splitlines()]}
    except (OSError, subprocess.SubprocessError):
        return None


def _e(x, spec: str = ".1e") -> str:
    return "-" if x is None else format(x, spec)


def _verdict(value: float, target: float) -> str:
    return "PASS" if value >= target else f"FAIL (missed by {target / value:.2f}x)"


def _size_cases(robot, box, n: int, rng, args) -> list[dict]:
    from cdpr_jax.core.solvers import MAPS
    from cdpr_jax.engine import SMALL

    t0 = time.perf_counter()
    inv, P, drawn, _ = accessible_poses(robot, n, rng, cap=SMALL)
    t_inv = time.perf_counter() - t0
    batch = min(args.vertex_batch, n)
    fn, V = _vertex_fn(robot, box, args.vertex_cap)
    ref, c_v, s_v = _chunked(fn, {"inv": inv, "rpy": P[:, 3:]}, n, batch)
    base = {"n": n, "params": box.size, "n_vertices": len(V)}
    cv = base | {
        "method": "vertex",
        "objective": "both",
        "steady_s": s_v,
        "compile_s": c_v,
        "per_s": n / s_v,
        "rows_per_s": n * len(V) / s_v,
        "status_counts": _status_counts(ref["status"]),
        "poses_without_converged_vertex": int(np.sum(~np.isfinite(ref["position_max"]))),
        "solver": f"direct_batch from the inverse model, solvers.MAPS = {MAPS!r}",
        "chunk_poses": batch,
        "cap": args.vertex_cap,
        "drawn": drawn,
        "inverse_s": t_inv,
    }
    print(f"n={n:>5d} vertex      {n * len(V)} rows in chunks of {batch} poses, calls of {args.vertex_cap} "
          f"rows: steady {s_v:.2f} s ({cv['rows_per_s']:.0f} rows/s), compile {c_v:.2f} s; statuses "
          f"{ {k: v for k, v in cv['status_counts'].items() if v} }", flush=True)
    cases = [cv]
    refs = {"position": np.asarray(inv.p), "orientation": _reference_rotations(P[:, 3:])}
    for q in OBJECTIVES:
        w, first, steady = _search(robot, box, inv, refs[q], q)
        vmax = ref[f"{q}_max"]
        ok = ~_failed(w["status"]) & np.isfinite(vmax)
        same = np.all(w["u_star"] == V[ref[f"{q}_arg"]], axis=1)
        unit, scale = UNITS[q]
        c = base | {
            "method": "search",
            "objective": q,
            "first_s": first,
            "steady_s": steady,
            "compile_s": max(first - steady, 0.0),
            "per_s": n / steady,
            "ratio": s_v / steady,
            "settings": _settings_dict(_settings()),
            "status_counts": _status_counts(w["status"]),
            "poses_with_failed_solves": int(np.sum(w["n_failed"] > 0)),
            "frac_same_vertex": float(np.mean(same[ok])) if ok.any() else None,
            f"value_max_{unit}": float(scale * np.max(w["value"][ok])) if ok.any() else None,
            f"value_median_{unit}": float(scale * np.median(w["value"][ok])) if ok.any() else None,
        } | _agreement(w["value"], ok, vmax)
        c["ratio_met"] = bool(c["ratio"] >= TARGETS["ratio"])
        c["agree_met"] = bool(c["n_short"] == 0 and c["n_over"] == 0 and c["n_not_compared"] == 0)
        cases.append(c)
        print(f"n={n:>5d} search {q:<11s} first {first:.2f} s, steady {steady:.2f} s; "
              f"ratio {c['ratio']:.1f}x; max rel diff {_e(c['max_rel_diff'])} (short {c['n_short']}, over "
              f"{c['n_over']}, not compared {c['n_not_compared']}); same vertex "
              f"{_e(c['frac_same_vertex'], '.1%')}", flush=True)
    both = sum(c["steady_s"] for c in cases[1:])
    for c in cases[1:]:
        c["ratio_both"] = s_v / both
    return cases


SEARCH = {}
"""`SearchSettings` fields set from the command line (`--steps`, `--n-random`); empty: the defaults."""


def _settings():
    from cdpr_jax.accuracy.search import SearchSettings

    return SearchSettings(**SEARCH)


def _table(cases) -> None:
    print("\nsummary (steady times; ratio = enumeration steady / search steady; target >= "
          f"{TARGETS['ratio']:.0f}x, same maximum to {REL_TOL:.0e} relative)")
    head = (f"{'n':>5s} {'method':<7s} {'objective':<11s} {'first s':>8s} {'compile s':>9s} "
            f"{'steady s':>8s} {'poses/s':>8s} {'ratio':>6s} {'max rel diff':>12s} {'short':>5s} "
            f"{'over':>4s} {'verdict':<24s}")
    print(head)
    print("-" * len(head))
    for c in cases:
        first = c.get("first_s")
        if c["method"] == "vertex":
            tail = f"{'':>6s} {'':>12s} {'':>5s} {'':>4s}"
            verdict = ""
        else:
            tail = f"{c['ratio']:>6.1f} {_e(c['max_rel_diff']):>12s} {c['n_short']:>5d} {c['n_over']:>4d}"
            verdict = (f"speed {'PASS' if c['ratio_met'] else 'FAIL'}, "
                       f"max {'PASS' if c['agree_met'] else 'FAIL'}")
        print(f"{c['n']:>5d} {c['method']:<7s} {c['objective']:<11s} "
              f"{'' if first is None else f'{first:.2f}':>8s} {c['compile_s']:>9.2f} {c['steady_s']:>8.2f} "
              f"{c['per_s']:>8.1f} {tail} {verdict}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="n = 50 only")
    ap.add_argument("--steps", type=int, default=None,
                    help="the search's Adam steps (SearchSettings.steps; default its default, 5)")
    ap.add_argument("--n-random", type=int, default=None,
                    help="the search's random starts (SearchSettings.n_random; default its default, 1)")
    ap.add_argument("--sizes", default=None, help=f"comma-separated pose counts (default {SIZES})")
    ap.add_argument("--vertex-batch", type=int, default=100,
                    help="poses per enumeration chunk (default 100: 25,600 (pose, vertex) rows)")
    ap.add_argument("--vertex-cap", type=int, default=1024,
                    help="rows per direct_batch call of the enumeration (default 1024)")
    ap.add_argument("--no-cache", action="store_true",
                    help="no persistent compilation cache (CDPR_JAX_CACHE_DIR=off): first calls compile")
    ap.add_argument("--time-cap", type=float, default=600.0,
                    help="skip sizes once this many seconds have gone (default 600; 0: never)")
    add_json_argument(ap, "rigid_worst_case")
    args = ap.parse_args(argv)
    if args.steps is not None:
        SEARCH["steps"] = args.steps
    if args.n_random is not None:
        SEARCH["n_random"] = args.n_random
    if args.quick and args.sizes:
        ap.error("--quick runs n = 50 only: not with --sizes")
    try:
        sizes = [50] if args.quick else [int(s) for s in (args.sizes or SIZES).split(",")]
    except ValueError:
        ap.error(f"--sizes: expected comma-separated integers, got {args.sizes!r}")
    for name, value in (("sizes", min(sizes)), ("vertex-batch", args.vertex_batch),
                        ("vertex-cap", args.vertex_cap)):
        if value < 1:
            ap.error(f"--{name}: expected positive integers, got {value}")
    if args.no_cache:
        os.environ["CDPR_JAX_CACHE_DIR"] = "off"
    t_start = time.perf_counter()
    load = load_average()

    import jax

    import cdpr_jax as cj
    from cdpr_jax.engine.cache import cache_dir
    from cdpr_jax.uncertainty.box import modulus_box

    git_state = _git_state()
    robot = cj.load_robot(ROBOT).robot
    box = modulus_box(robot, E_REL)
    rng = np.random.default_rng(SEED)
    print(f"{ROBOT} rigid-body worst case, {box.size} moduli +- {100 * E_REL:.0f} % ({2**box.size} "
          f"vertices), on {jax.devices()[0]} ({os.cpu_count()} CPUs); cache {cache_dir() or 'off'}; "
          f"load {load}; git {git_state and git_state['commit'][:7]}, modified "
          f"{git_state and git_state['modified']}", flush=True)
    cases, skipped = [], []
    for n in sizes:
        elapsed = time.perf_counter() - t_start
        if args.time_cap and elapsed > args.time_cap:
            skipped.append(n)
            print(f"n={n}: skipped ({elapsed:.0f} s gone, over --time-cap {args.time_cap:.0f} s)", flush=True)
            continue
        cases.extend(_size_cases(robot, box, n, rng, args))
    _table(cases)
    searches = [c for c in cases if c["method"] == "search"]
    print("targets:")
    for c in searches:
        same = c["n_compared"] - c["n_short"] - c["n_over"]
        print(f"  n={c['n']:>5d} {c['objective']:<11s} ratio {c['ratio']:6.1f}x vs >= "
              f"{TARGETS['ratio']:.0f}x: {_verdict(c['ratio'], TARGETS['ratio'])}; both searches together "
              f"{c['ratio_both']:.1f}x; same maximum (|rel diff| <= {REL_TOL:.0e}) at {same}/{c['n']} poses, "
              f"max rel diff {_e(c['max_rel_diff'])}: {'PASS' if c['agree_met'] else 'FAIL'}")
    verdicts = {
        "ratio": all(c["ratio_met"] for c in searches),
        "agree": all(c["agree_met"] for c in searches),
    }
    print(f"overall: speed {'PASS' if verdicts['ratio'] else 'FAIL'}, same maximum "
          f"{'PASS' if verdicts['agree'] else 'FAIL'}")
    out = {
        "benchmark": "rigid_worst_case",
        "robot": ROBOT,
        "n_cables": robot.n_cables,
        "timestamp": datetime.now(UTC).isoformat(),
        "machine": machine_info(load),
        "load_average_1min_at_end": load_average(),
        "cache_dir": None if cache_dir() is None else str(cache_dir()),
        "git": git_state,
        "targets": TARGETS,
        "verdicts": verdicts,
        "quick": args.quick,
        "seed": SEED,
        "pose_box": {"lo": BOX[0].tolist(), "hi": BOX[1].tolist()},
        "box": {"E_rel": E_REL},
        "sizes": sizes,
        "sizes_skipped": skipped,
        "vertex_batch": args.vertex_batch,
        "vertex_cap": args.vertex_cap,
        "wall_s": time.perf_counter() - t_start,
        "peak_rss_mb": rss_mb(),
        "note": "shared machine: timings are noisy (see machine.load_average_1min_at_start)",
        "cases": cases,
    }
    path = write_results("rigid_worst_case", out, args.json, quick=args.quick)
    print(f"wall {out['wall_s']:.0f} s; wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
