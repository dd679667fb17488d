"""Independent scipy / numpy references for the tension distributions of
`cdpr_jax.statics.tension_distribution` (`tests/test_distributions.py` and `benchmarks/distributions.py`).

- `lp_reference`: the LPs (`min-1-norm`, `min-inf-norm`, `far-from-bounds`) by `scipy.optimize.linprog`
  (HiGHS), the vertex solved again exactly from the constraints whose multipliers are non-zero (unique
  where those pin every variable);
- `qp_reference`: `min sum d (tau - ref)^2` by SLSQP, polished on its active set (the equality-constrained
  QP solved exactly), its KKT signs checked;
- `closed_form`, `improved_closed_form`: Pott's closed form and its improved loop in numpy (`pinv`);
- `barycentre`: the centroid of the feasible polygon by `scipy.spatial.HalfspaceIntersection` and
  `ConvexHull` in `scipy.linalg.null_space` coordinates (the midpoint of the segment for redundancy 1);
- `reference(name, W, f, lo, hi)`: the one for a name of `DISTRIBUTIONS`.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import null_space
from scipy.optimize import linprog, minimize
from scipy.spatial import ConvexHull, HalfspaceIntersection

LP_KINDS = {"min-1-norm": "one", "min-inf-norm": "inf", "far-from-bounds": "far"}


def lp_reference(kind, W, f, lo, hi):
    """`(feasible, tau, unique, t)` of the LP by HiGHS: the vertex solved again exactly from the
    constraints whose multipliers are non-zero, unique where those pin every variable."""
    n, m = W.shape
    A_ub = b_ub = None
    if kind == "one":
        c, A_eq, bounds = np.ones(m), W, list(zip(lo, hi, strict=True))
    elif kind == "inf":
        c = np.r_[np.zeros(m), 1.0]
        A_ub, b_ub = np.hstack([np.eye(m), -np.ones((m, 1))]), np.zeros(m)
        A_eq, bounds = np.hstack([W, np.zeros((n, 1))]), [*zip(lo, hi, strict=True), (None, None)]
    else:
        c = np.r_[np.zeros(m), -1.0]
        A_ub = np.vstack([np.hstack([-np.eye(m), np.ones((m, 1))]), np.hstack([np.eye(m), np.ones((m, 1))])])
        b_ub, A_eq, bounds = np.r_[-lo, hi], np.hstack([W, np.zeros((n, 1))]), [(None, None)] * (m + 1)
    r = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=f, bounds=bounds, method="highs")
    if r.status != 0:
        assert r.status == 2  # infeasible, nothing else
        return False, None, False, None
    x = r.x
    if kind == "far" and x[-1] < -1e-9 * np.max(hi):
        return False, None, False, x[-1]
    rows, rhs = [A_eq], [f]
    if A_ub is not None:
        act = np.abs(r.ineqlin.marginals) > 1e-9
        rows.append(A_ub[act])
        rhs.append(b_ub[act])
    for marginals, side in ((r.lower.marginals, 0), (r.upper.marginals, 1)):
        for j in np.nonzero(np.abs(marginals) > 1e-9)[0]:
            rows.append(np.eye(x.size)[j][None])
            rhs.append([bounds[j][side]])
    A, b = np.vstack(rows), np.concatenate([np.atleast_1d(v) for v in rhs])
    unique = np.linalg.matrix_rank(A, tol=1e-9 * np.linalg.norm(A, 2)) == x.size
    if unique:
        x = np.linalg.lstsq(A, b, rcond=None)[0]
    return True, x[:m], unique, (None if kind == "one" else x[-1])


def qp_reference(W, f, lo, hi, d, ref, ftol=1e-10):
    """`min sum d (tau - ref)^2` s.t. `W tau = f` in the window: SLSQP, polished on its active set (the
    equality-constrained QP solved exactly), its KKT signs checked (SLSQP again, tighter, where not)."""
    x0 = np.clip(ref + np.linalg.pinv(W) @ (f - W @ ref), lo, hi)
    r = minimize(lambda t: 0.5 * np.sum(d * (t - ref) ** 2), x0, jac=lambda t: d * (t - ref), method="SLSQP",
                 bounds=list(zip(lo, hi, strict=True)),
                 constraints=[{"type": "eq", "fun": lambda t: W @ t - f, "jac": lambda t: W}],
                 options={"ftol": ftol, "maxiter": 1000})
    tol = 1e-6 * np.max(hi)
    at_lo = r.x <= lo + tol
    at_hi = ~at_lo & (r.x >= hi - tol)
    pinned = hi - lo <= 2 * tol  # both limits active: the multiplier takes either sign
    free = ~(at_lo | at_hi)
    tau = np.where(at_lo, lo, hi)
    Wf, Di = W[:, free], 1.0 / d[free]
    lam = np.linalg.lstsq((Wf * Di) @ Wf.T, f - W[:, ~free] @ tau[~free] - Wf @ ref[free], rcond=None)[0]
    tau[free] = ref[free] + Di * (Wf.T @ lam)
    g = d * (tau - ref) - W.T @ lam  # the bounds' multipliers: >= 0 at tau_min, <= 0 at tau_max
    eps = 1e-9 * np.max(np.abs(d * (tau - ref)))
    ok = (np.all(tau >= lo - 1e-9 * np.max(hi)) and np.all(tau <= hi + 1e-9 * np.max(hi))
          and np.all(g[at_lo & ~pinned] >= -eps) and np.all(g[at_hi & ~pinned] <= eps)
          and np.linalg.norm(W @ tau - f) <= 1e-9 * np.linalg.norm(f))
    if not ok:
        assert ftol > 1e-16, "SLSQP found no KKT point"
        return qp_reference(W, f, lo, hi, d, ref, ftol=1e-16)
    return tau


def closed_form(W, f, lo, hi):
    tm = 0.5 * (lo + hi)
    return tm + np.linalg.pinv(W) @ (f - W @ tm)


def improved_closed_form(W, f, lo, hi):
    """Pott's improved closed form, written out: `(feasible, tau)`."""
    n, m = W.shape
    tm = 0.5 * (lo + hi)
    free, tau = np.ones(m, bool), np.zeros(m)
    tol = 1e-9 * np.max(np.abs(np.r_[lo, hi]))
    while True:
        Wf = W[:, free]
        tau[free] = tm[free] + np.linalg.pinv(Wf) @ (f - W[:, ~free] @ tau[~free] - Wf @ tm[free])
        v = np.where(free, np.maximum(lo - tau, tau - hi), -np.inf)
        i = int(np.argmax(v))
        if v[i] <= tol:
            return True, tau
        if free.sum() <= n:
            return False, tau
        tau[i] = lo[i] if lo[i] - tau[i] > tau[i] - hi[i] else hi[i]
        free[i] = False


def barycentre(W, f, lo, hi):
    """The centroid of the feasible polygon (redundancy 2; the segment's midpoint for 1) by scipy, None
    where the window holds no tensions (or only a degenerate set)."""
    N = null_space(W)
    tp = np.linalg.pinv(W) @ f
    A, b = np.vstack([-N, N]), np.r_[lo - tp, tp - hi]  # A lam + b <= 0
    r = N.shape[1]
    norms = np.linalg.norm(A, axis=1)
    cheb = linprog(np.r_[np.zeros(r), -1.0], A_ub=np.hstack([A, norms[:, None]]), b_ub=-b,
                   bounds=[(None, None)] * r + [(0, None)], method="highs")
    if cheb.status != 0 or cheb.x[-1] <= 1e-9 * np.max(hi):
        return None
    if r == 1:
        ends = [linprog([s], A_ub=A, b_ub=-b, bounds=[(None, None)], method="highs").x[0] for s in (1, -1)]
        return tp + N[:, 0] * np.mean(ends)
    hs = HalfspaceIntersection(np.hstack([A, b[:, None]]), cheb.x[:r])
    P = hs.intersections[ConvexHull(hs.intersections).vertices]  # counter-clockwise
    Q = np.roll(P, -1, axis=0)
    cross = P[:, 0] * Q[:, 1] - P[:, 1] * Q[:, 0]
    return tp + N @ (((P + Q) * cross[:, None]).sum(0) / (3 * cross.sum()))


def reference(name: str, W, f, lo, hi):
    """`(feasible, tau, comparable)` by the reference of the distribution `name` (a key of
    `cdpr_jax.statics.tension_distribution.DISTRIBUTIONS`); `comparable`: the optimum is unique (LPs) or
    the method's answer is defined (the closed forms where they succeed)."""
    if name in LP_KINDS:
        feasible, tau, unique, _ = lp_reference(LP_KINDS[name], W, f, lo, hi)
        return feasible, tau, feasible and unique
    if name == "closed-form":
        tau = closed_form(W, f, lo, hi)
        s = 1e-9 * np.max(np.abs(np.r_[lo, hi]))
        ok = bool(np.all(tau >= lo - s) and np.all(tau <= hi + s))
        return ok, tau, ok
    if name == "improved-closed-form":
        ok, tau = improved_closed_form(W, f, lo, hi)
        return ok, tau, ok
    if name == "barycentre":
        tau = barycentre(W, f, lo, hi)
        return tau is not None, tau, tau is not None
    feasible = lp_reference("one", W, f, lo, hi)[0]
    if not feasible:
        return False, None, False
    m = W.shape[1]
    if name == "min-2-norm":
        return True, qp_reference(W, f, lo, hi, np.ones(m), np.zeros(m)), True
    if name == "weighted-2-norm":
        return True, qp_reference(W, f, lo, hi, 1.0 / (hi - lo) ** 2, 0.5 * (lo + hi)), True
    raise ValueError(f"no reference for {name!r}")
