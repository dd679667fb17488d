"""Irvine's elastic catenary for one cable segment (accuracy paper, Sec. 2.2.1, Eq. 15-17; Irvine 1981).

This file owns the planar elastic catenary of one uniform cable segment: the span of the segment from its
end forces (`span`), the inverse problem, end forces from the span (`forces`), the end stiffness at B
(`stiffness`) and the deformed shape (`profile`). The direct geometrico-catenary model of the accuracy paper
uses it twice per cable (dead and useful lengths, Eq. 16 and 17) together with the equilibrium Eq. 15.

Convention (all quantities in the cable's vertical plane, `z` up against gravity):

- end A at the origin, end B at `(X, Z)`; `L` is the unstrained length, `EA` the axial rigidity (N),
  `w = mu_0 g >= 0` the weight per unit unstrained length (N/m);
- `s in [0, L]` is the unstrained arc length from A to B. The tension vector inside the cable at `s`,
  pointing along the tangent towards B, is `(H, V(s))` with `V(s) = V_A + w s` and magnitude
  `T(s) = sqrt(H^2 + V(s)^2)`. `H >= 0` is constant along the segment.
- At B the cable pulls the support with the force `(-H, -V_B)` (towards A horizontally when `H > 0`), so
  the support at B applies `(H, V_B)` to the cable. At A the cable pulls the support with `(H, V_A)` and the
  support applies `(-H, -V_A)` to the cable. The segment equilibrium (Eq. 15) is `V_B - V_A = w L`.
  With `X > 0` this means `H > 0`; `V_A < 0 < V_B` is a slack segment whose lowest point lies inside it.

Irvine's span (the paper's Eq. 16-17 with `tau_x = H`, `tau_z = V_B`, `tau_z - mu_0 g l = V_A`):

    X = H L / EA + (H / w) [asinh(V_B / H) - asinh(V_A / H)]
    Z = (V_B^2 - V_A^2) / (2 w EA) + (1 / w) [T_B - T_A]

Both are evaluated without cancellation and without dividing by `w` or `H`:

- `(V_B^2 - V_A^2) / (2 w) = L (V_A + V_B) / 2` and `(T_B - T_A) / w = L (V_A + V_B) / (T_A + T_B)`;
- `asinh(a) - asinh(b) = asinh(a sqrt(1 + b^2) - b sqrt(1 + a^2))`; with `a = V_B/H`, `b = V_A/H` the
  argument is `(V_B T_A - V_A T_B) / H^2`. When `V_A` and `V_B` have the same sign it is rationalised to
  `w L (V_A + V_B) / (V_B T_A + V_A T_B)` (no `1/H`, no cancellation), and `X` is written with
  `asinh(x) / x` (a series near 0), which gives the straight-cable limit at `w = 0` exactly. When
  `V_A < 0 < V_B` both terms of `V_B T_A - V_A T_B` are positive and the direct form is exact.

Limits: `w -> 0` gives the straight elastic cable `X = H L (1/EA + 1/T)`, `Z = V L (1/EA + 1/T)`;
`EA -> inf` (inf allowed) the inextensible catenary; `H -> 0` the vertical hanging cable (`X -> 0`
smoothly, relative accuracy kept for `H / (w L)` down to 1e-6 and beyond). Every branch is a "double
where", so `w = 0` and `H = 0` evaluate without NaNs; gradients are finite except at the physical
singularities `T_A = 0` or `T_B = 0` (a slack end) and `H = 0` inside a slack segment (`X ~ H log H`).

All functions are scalar, pure, `jit`- and `vmap`-able. `forces` solves the inverse problem with
`optimistix.Newton` in the scaled unknowns `(log(H / H0), V_A / F)` from the straight elastic cable guess
(taut) or the Peyrot-Goulois guess (slack, as in MoorPy / FAST); its derivatives come from the implicit
function theorem (`optimistix.ImplicitAdjoint`).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import optimistix as optx
from jaxtyping import Array, ArrayLike, Bool, Float, Int

_Scalar = Float[Array, ""]


def _asinhc(x: Float[Array, "..."]) -> Float[Array, "..."]:
    """`asinh(x) / x`, 1 at 0, smooth (series for |x| < 1e-2, error below 1e-17)."""
    small = jnp.abs(x) < 1e-2
    xs = jnp.where(small, 1.0, x)
    x2 = x * x
    series = 1.0 + x2 * (-1.0 / 6.0 + x2 * (3.0 / 40.0 + x2 * (-5.0 / 112.0)))
    return jnp.where(small, series, jnp.arcsinh(xs) / xs)


def _horizontal_ratio(H, V_A, V_B, wL):
    """`g = X_inextensible / L = (H / (w L)) [asinh(V_B / H) - asinh(V_A / H)]`, cancellation free.

    `g` is the mean of `H / T(s)` over the segment (in [0, 1]).
    """
    T_A = jnp.hypot(H, V_A)
    T_B = jnp.hypot(H, V_B)
    straddle = (V_A < 0) & (V_B > 0)  # lowest point strictly inside the segment
    pos = H > 0
    # same sign (or a zero end): asinh argument w L (V_A + V_B) / den, no 1/H
    den = V_B * T_A + V_A * T_B
    degenerate = den == 0  # V_A = V_B = 0 (horizontal weightless cable, g = 1) or H = 0 with a zero end
    ok_s = jnp.invert(straddle | degenerate)
    den_s = jnp.where(ok_s, den, 1.0)
    q = (V_A + V_B) / den_s  # ~ 1 / T
    g_same = _asinhc(wL * q) * q * H
    g_degenerate = jnp.where(pos, 1.0, 0.0)
    # straddling: asinh((V_B T_A - V_A T_B) / H^2), both terms positive
    ok_o = straddle & pos
    H_o = jnp.where(ok_o, H, 1.0)
    wL_o = jnp.where(ok_o, wL, 1.0)
    T_Ao = jnp.where(ok_o, T_A, 1.0)
    T_Bo = jnp.where(ok_o, T_B, 1.0)
    arg_o = (V_B * T_Ao - V_A * T_Bo) / (H_o * H_o)
    g_straddle = jnp.where(ok_o, jnp.arcsinh(arg_o) * H_o / wL_o, 0.0)
    return jnp.where(straddle, g_straddle, jnp.where(degenerate, g_degenerate, g_same))


def _span_parts(H, V_A, L, EA, w):
    H, V_A, L, EA, w = (jnp.asarray(a, dtype=float) for a in (H, V_A, L, EA, w))
    wL = w * L
    V_B = V_A + wL
    T_A = jnp.hypot(H, V_A)
    T_B = jnp.hypot(H, V_B)
    g = _horizontal_ratio(H, V_A, V_B, wL)
    sumT = T_A + T_B
    sumT_s = jnp.where(sumT > 0, sumT, 1.0)
    sumV = V_A + V_B
    X = H * L / EA + L * g
    Z = 0.5 * L * sumV / EA + L * sumV / sumT_s
    return X, Z


def span(
    H: ArrayLike, V_A: ArrayLike, L: ArrayLike, EA: ArrayLike, w: ArrayLike
) -> tuple[_Scalar, _Scalar]:
    """Position `(X, Z)` of end B relative to end A (Irvine, acc. Eq. 16-17), from `H >= 0` and `V_A`.

    `V_B = V_A + w L`. Scalars (use `jax.vmap` for batches).
    """
    return _span_parts(H, V_A, L, EA, w)


def profile(
    H: ArrayLike, V_A: ArrayLike, L: ArrayLike, EA: ArrayLike, w: ArrayLike, n: int
) -> tuple[Float[Array, " n"], Float[Array, " n"]]:
    """Points `(x(s), z(s))` of the deformed cable at `n` unstrained arc lengths `s = linspace(0, L, n)`.

    Irvine's parametric form: `x(s), z(s)` is the span of the first `s` of the segment (same forms).
    """
    s = jnp.linspace(0.0, 1.0, n) * jnp.asarray(L, dtype=float)
    return jax.vmap(lambda si: _span_parts(H, V_A, si, EA, w))(s)


def stiffness(H: ArrayLike, V_A: ArrayLike, L: ArrayLike, EA: ArrayLike, w: ArrayLike) -> Float[Array, "2 2"]:
    """End stiffness at B, `d(H, V_B) / d(X, Z)` with A fixed (rows H, V_B; columns X, Z).

    `(H, V_B)` is the force the support at B applies to the cable, so moving B by `(dX, dZ)` changes the
    force the cable exerts on B by `-K @ (dX, dZ)`. It is the inverse of the jacobian of `span` in
    `(H, V_B)` at fixed `V_B - V_A = w L`; symmetric.
    """
    wL = jnp.asarray(w, dtype=float) * jnp.asarray(L, dtype=float)

    def f(y):
        X, Z = _span_parts(y[0], y[1] - wL, L, EA, w)
        return jnp.stack([X, Z])

    y = jnp.stack([jnp.asarray(H, dtype=float), jnp.asarray(V_A, dtype=float) + wL])
    return jnp.linalg.inv(jax.jacfwd(f)(y))


_OFFSET_H = 1.0
_OFFSET_V = 3.0


class CatenarySolution(eqx.Module):
    """Result of `forces`: end forces (see the module convention) and solver diagnostics."""

    H: _Scalar  # horizontal tension component (N), >= 0
    V_A: _Scalar  # vertical tension component at A (N)
    V_B: _Scalar  # vertical tension component at B (N), V_A + w L
    residual: _Scalar  # max(|X(H, V_A) - X|, |Z(H, V_A) - Z|) (m) at the returned forces
    converged: Bool[Array, ""]  # Newton terminated successfully and residual <= 1e-9 L
    iterations: Int[Array, ""]  # Newton steps taken


def _initial_guess(X, Z, L, EA, w):
    """`(H0, V_A0)`: straight elastic cable when taut, Peyrot-Goulois (MoorPy / FAST) when slack."""
    X, Z, L, EA, w = (jnp.asarray(a, dtype=float) for a in (X, Z, L, EA, w))
    chord = jnp.hypot(X, Z)
    chord_s = jnp.where(chord > 0, chord, 1.0)
    X_s = jnp.where(X > 0, X, 1.0)
    # straight elastic cable, tension from the strain of the chord (weight neglected)
    T_el = jnp.maximum(EA * (chord / L - 1.0), 0.0)
    T_el = jnp.where(jnp.isfinite(T_el), T_el, 0.0)  # EA = inf
    H_el = T_el * X / chord_s
    # Peyrot-Goulois: inextensible catenary with the parabola's sag; lambda = 0.2 when taut
    ratio = (L * L - Z * Z) / (X_s * X_s) - 1.0
    lam = jnp.where(L > chord, jnp.sqrt(3.0 * jnp.maximum(ratio, 0.0)), 0.2)
    lam = jnp.where(X > 0, jnp.clip(lam, 0.2, 1e6), 1e6)
    H_pg = 0.5 * w * X / lam
    use_el = H_el >= H_pg
    H0 = jnp.where(use_el, H_el, H_pg)
    V_A0 = jnp.where(use_el, H_el * Z / X_s - 0.5 * w * L, 0.5 * w * (Z / jnp.tanh(lam) - L))
    # floor for H (log variable): a tiny fraction of the force scale
    F = jnp.hypot(H0, V_A0) + w * L
    F = jnp.where(F > 0, F, jnp.where(jnp.isfinite(EA), EA, 1.0) * 1e-6)
    H0 = jnp.maximum(H0, 1e-12 * F)
    return H0, V_A0


def forces(
    X: ArrayLike,
    Z: ArrayLike,
    L: ArrayLike,
    EA: ArrayLike,
    w: ArrayLike,
    *,
    rtol: float = 1e-7,
    atol: float = 1e-10,
    max_steps: int = 64,
) -> CatenarySolution:
    """End forces `(H, V_A, V_B)` of a segment of span `(X > 0, Z)` (inverse of `span`).

    Newton (`optimistix.Newton`, implicit adjoint, `throw=False`) on the residual
    `(log(X(H, V_A) / X), (Z(H, V_A) - Z) / L)` in the unknowns `(log(H / H0), V_A / F)` (plus O(1)
    offsets so that `rtol` bounds both steps), with `(H0, V_A0)`
    from `_initial_guess` and `F = |T0| + w L`. `X` is nearly proportional to `H` when the segment is slack
    or near vertical, so the logs make Newton nearly linear there. Newton stops one step after a point
    where the residual (relative in `X`, in units of `L` in `Z`) is below `atol` and the step below
    `atol + rtol |y|`, so the returned forces are at round-off accuracy (that last step is quadratically
    small); tighter tolerances only make ill-conditioned cases (stiff, near vertical) stall on round-off.
    `converged`: Newton terminated successfully (or stalled with the span reproduced to 64 ulp) and
    `residual <= 1e-9 L`.
    Check `converged`: with `w = 0` and a chord shorter than `L` there is no solution.
    """
    X, Z, L, EA, w = (jnp.asarray(a, dtype=float) for a in (X, Z, L, EA, w))
    H0, V_A0 = _initial_guess(X, Z, L, EA, w)
    H0 = jax.lax.stop_gradient(H0)
    F = jax.lax.stop_gradient(jnp.hypot(H0, V_A0) + w * L)
    v0 = jax.lax.stop_gradient(V_A0) / F

    # unknowns offset to O(1) so that `rtol` (not the absolute `atol`) bounds every component's step
    def unscale(y, H0, F):
        return H0 * jnp.exp(y[0] - _OFFSET_H), F * (y[1] - _OFFSET_V)

    def fn(y, args):
        X, Z, L, EA, w, H0, F = args
        H, V_A = unscale(y, H0, F)
        Xc, Zc = _span_parts(H, V_A, L, EA, w)
        return jnp.stack([jnp.log(Xc / X), (Zc - Z) / L])

    args = (X, Z, L, EA, w, H0, F)
    solver = optx.Newton(rtol=rtol, atol=atol)
    sol = optx.root_find(
        fn, solver, jnp.stack([jnp.full_like(v0, _OFFSET_H), v0 + _OFFSET_V]), args=args, throw=False,
        max_steps=max_steps,
    )
    H, V_A = unscale(sol.value, H0, F)
    Xc, Zc = _span_parts(H, V_A, L, EA, w)
    residual = jax.lax.stop_gradient(jnp.maximum(jnp.abs(Xc - X), jnp.abs(Zc - Z)))
    finite = jnp.isfinite(H) & jnp.isfinite(V_A)
    # a solve that stalls on round-off (forces ill-determined by the span, e.g. T << EA at w ~ 0) counts
    # as converged when the span is reproduced to round-off
    stalled_at_roundoff = residual <= 64 * jnp.finfo(float).eps * jnp.maximum(L, jnp.abs(X) + jnp.abs(Z))
    successful = (sol.result == optx.RESULTS.successful) | stalled_at_roundoff
    ok = successful & (residual <= 1e-9 * L) & finite
    return CatenarySolution(
        H=H,
        V_A=V_A,
        V_B=V_A + w * L,
        residual=residual,
        converged=ok,
        iterations=sol.stats["num_steps"],
    )
