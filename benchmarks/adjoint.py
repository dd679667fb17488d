"""The implicit adjoint of the direct model, old against new in one process: `uncertainty.evaluate` (the
worst-case objective and its gradient in the 4 normalised moduli of am15's `E_nom +- 30 %` box) over
`--rows` rows, vmapped in calls of `--cap` rows as `batch.evaluate_batch` makes them.

- `new`: `statics.direct_geometry` as it is (`cdpr_jax.core.implicit.implicit_root`: one `jax.jvp` of the
  residual, the closed-form block-arrow Jacobian at the root, `block_arrow.solve` and its transpose);
- `optimistix`: the same program traced with `implicit_root` replaced by the bare solve, so that
  `jax.value_and_grad` goes through optimistix's `ImplicitAdjoint` (lineax materialises the dense
  `(7m+3)^2` Jacobian by `7m+3` JVPs and runs a dense LU), the path before issue 12;
- `value`: no gradient (`grad=False`), the solves alone.

Rows: accessible poses uniform in `[-6.5, 6.5]^2 x [3, 14]` m, the box centre's equilibrium as the warm
start (`search.solve_at`), `u` uniform in the box, objective the norm. Calls alternate between the
programs (`--repeat` rounds, best of each); the machine may be shared (load average printed): read the
ratios. Answers: max |grad_new - grad_optimistix| relative to max |grad| over the converged rows.

`--search N`: instead, the whole worst-case search (`search.worst_case_batch`, default settings, the
benchmark's 4-modulus box) over N accessible poses, new against optimistix in the same process
(alternating, best of `--repeat`; the persistent cache off so that each path traces its own programs),
with the largest difference of the two searches' values.

Usage: python benchmarks/adjoint.py [--rows 4096] [--cap 256] [--repeat 5] [--search N]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from unittest import mock

import numpy as np


def _poses(robot, n: int, rng):
    from cdpr_jax.batch import inverse_batch

    keep = []
    while sum(len(k) for k in keep) < n:
        P = rng.uniform([-6.5, -6.5, 3.0], [6.5, 6.5, 14.0], size=(2 * n, 3))
        inv = inverse_batch(robot, P)
        keep.append(P[np.asarray(inv.accessible)])
    return np.concatenate(keep)[:n]


def bare(solve, jacobian, y0, robot, lengths, **kw):
    """`implicit_root` replaced by the bare solve: derivatives through optimistix's `ImplicitAdjoint`."""
    return solve(robot, lengths, y0)


def _search(robot, box, inv, repeat: int) -> int:
    """The worst-case search over the poses of `inv`, new and optimistix adjoints alternating."""
    import functools

    import jax

    from cdpr_jax import batch
    from cdpr_jax.accuracy import search
    from cdpr_jax.engine.exported import Exported
    from cdpr_jax.statics import equilibrium as statics
    from cdpr_jax.uncertainty import box as unc

    def factory_for(name):
        @functools.lru_cache(maxsize=16)
        def make(solver, grad=True):  # batch's "evaluate" program, under its own name per adjoint
            def one(args, row):
                robot, box = args
                return unc.evaluate(robot, box, row["lengths"], row["warm"], row["p_ref"], row["u"],
                                    row["w"], solver=solver, grad=grad)

            fn = jax.jit(jax.vmap(one, in_axes=(None, 0)))
            return Exported(f"evaluate-{name}", fn, static=(solver, grad))

        return make

    factories = {name: factory_for(name) for name in ("new", "optimistix")}
    best, out = {}, {}
    load0 = os.getloadavg()[0]
    for r in range(repeat + 1):  # round 0 compiles
        for name, factory in factories.items():
            with mock.patch.object(batch, "_evaluate_fn", factory), mock.patch.object(
                    statics, "implicit_root", bare if name == "optimistix" else statics.implicit_root):
                t0 = time.perf_counter()
                w = search.worst_case_batch(robot, box, inv, inv.p)
                dt = time.perf_counter() - t0
            if r == 0:
                print(f"  {name}: first search (compiles) {dt:.1f} s", flush=True)
                continue
            best[name] = min(best.get(name, np.inf), dt)
            out[name] = w
    n = len(np.asarray(inv.p))
    print(f"worst-case search, am15, 4-modulus box, {n} poses, load average {load0:.1f} -> "
          f"{os.getloadavg()[0]:.1f} (2 shared cores: noisy)")
    for name in factories:
        print(f"  {name:<10s} {n / best[name]:8.1f} poses/s (best {best[name]:.2f} s of {repeat})")
    v_new, v_old = np.asarray(out["new"].value), np.asarray(out["optimistix"].value)
    same = np.isfinite(v_new) & np.isfinite(v_old)
    print(f"  new / optimistix: {best['optimistix'] / best['new']:.2f}x; max |value difference| "
          f"{np.max(np.abs(v_new - v_old)[same]):.1e} m over {same.sum()} poses; u_star equal at "
          f"{np.mean(np.all(out['new'].u_star == out['optimistix'].u_star, axis=1)):.1%}")
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--rows", type=int, default=4096)
    ap.add_argument("--cap", type=int, default=256, help="rows per vmapped call (evaluate_batch's)")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--search", type=int, default=0, help="time the worst-case search over this many poses")
    args = ap.parse_args(argv)
    if args.search:
        os.environ["CDPR_JAX_CACHE_DIR"] = "off"  # each path traces its own programs (same source digest)

    import cdpr_jax as cj  # first: float64, EQX_ON_ERROR and the cache before JAX loads

    robot = cj.load_robot("am15").robot

    import jax
    import jax.numpy as jnp

    from cdpr_jax.accuracy import search
    from cdpr_jax.batch import inverse_batch
    from cdpr_jax.statics import equilibrium as statics
    from cdpr_jax.uncertainty import box as unc

    box = unc.modulus_box(robot, 0.3)
    rng = np.random.default_rng(0)
    if args.search:
        return _search(robot, box, inverse_batch(robot, _poses(robot, args.search, rng)), args.repeat)
    n, cap = args.rows, args.cap
    n = cap * max(1, n // cap)
    inv = inverse_batch(robot, _poses(robot, n, rng))
    centre = search.solve_at(robot, box, inv, np.full(box.size, 0.5))
    rows = {"lengths": np.asarray(inv.lengths), "warm": centre.warm, "p_ref": np.asarray(inv.p),
            "u": rng.uniform(size=(n, box.size)), "w": np.tile(np.asarray(unc.objective_weights()), (n, 1))}

    def make(grad: bool):
        def one(row):
            return unc.evaluate(robot, box, row["lengths"], row["warm"], row["p_ref"], row["u"], row["w"],
                                grad=grad)

        return jax.jit(jax.vmap(one))

    chunk = jax.tree_util.tree_map(lambda x: jnp.asarray(np.asarray(x)[:cap]), rows)

    programs, compile_s = {}, {}
    for name, grad in (("new", True), ("optimistix", True), ("value", False)):
        t0 = time.perf_counter()
        if name == "optimistix":
            with mock.patch.object(statics, "implicit_root", bare):
                programs[name] = make(grad).lower(chunk).compile()
        else:
            programs[name] = make(grad).lower(chunk).compile()
        compile_s[name] = time.perf_counter() - t0

    def run(name):
        outs = []
        for s in range(0, n, cap):
            c = jax.tree_util.tree_map(lambda x, s=s: np.asarray(x)[s : s + cap], rows)
            outs.append(jax.block_until_ready(programs[name](c)))
        return jax.tree_util.tree_map(lambda *xs: np.concatenate([np.asarray(x) for x in xs]), *outs)

    best = dict.fromkeys(programs, np.inf)
    out = {}
    load0 = os.getloadavg()[0]
    for _ in range(args.repeat):
        for name in programs:
            t0 = time.perf_counter()
            out[name] = run(name)
            best[name] = min(best[name], time.perf_counter() - t0)
    ok = np.asarray(out["new"].status) != int(cj.Status.NOT_CONVERGED)
    g_new, g_old = np.asarray(out["new"].grad)[ok], np.asarray(out["optimistix"].grad)[ok]
    rel = float(np.max(np.abs(g_new - g_old)) / np.max(np.abs(g_old)))
    dv = float(np.nanmax(np.abs(np.asarray(out["new"].value) - np.asarray(out["optimistix"].value))))
    print(f"am15, {n} rows in calls of {cap}, load average {load0:.1f} -> {os.getloadavg()[0]:.1f} "
          f"(2 shared cores: noisy)")
    for name in programs:
        print(f"  {name:<10s} {n / best[name]:10.0f} rows/s  (best {best[name]:.3f} s of {args.repeat}; "
              f"compile {compile_s[name]:.1f} s)")
    t_adj_new, t_adj_old = best["new"] - best["value"], best["optimistix"] - best["value"]
    print(f"  new / optimistix: {best['optimistix'] / best['new']:.2f}x end to end; the gradient's own time "
          f"{t_adj_old:.3f} -> {t_adj_new:.3f} s ({t_adj_old / max(t_adj_new, 1e-9):.1f}x)")
    print(f"  converged rows {ok.sum()} / {n}; max |grad_new - grad_optimistix| / max |grad| = {rel:.1e}; "
          f"max |value difference| = {dv:.1e} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
