"""Irvine's elastic catenary for one cable segment (accuracy paper, Sec. 2.2.1, Eq. 15-17; Irvine 1981).

This file owns the planar elastic catenary of one uniform cable segment: the span of the segment from its
end forces (`span`) and its closed-form derivatives (`span_jacobian`), the inverse problem, end forces from
the span (`forces`), the end stiffness at B (`stiffness`) and the deformed shape (`profile`). The direct
geometrico-catenary model of the accuracy paper uses it twice per cable (dead and useful lengths, Eq. 16 and
17) together with the equilibrium Eq. 15.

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
`optimistix.Newton` in the scaled unknowns `(log(H / H0), V_A / F)` from one of two guesses: the small-sag
elastic cable (taut and nearly taut: the tension that balances stretch against sag, a cubic) or the
inextensible catenary of the stretched length (slack; Peyrot-Goulois, as in MoorPy / FAST, is its parabolic
approximation); its derivatives come from the implicit function theorem (`optimistix.ImplicitAdjoint`).
"""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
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


@jax.jit  # one compiled program for a concrete call, not one per operation
def span(
    H: ArrayLike, V_A: ArrayLike, L: ArrayLike, EA: ArrayLike, w: ArrayLike
) -> tuple[_Scalar, _Scalar]:
    """Position `(X, Z)` of end B relative to end A (Irvine, acc. Eq. 16-17), from the end forces at A
    (the module's convention). Scalars (use `jax.vmap` for batches).

    Parameters:

    - `H`: the horizontal tension component (N), >= 0 (0 allowed: the vertical hanging cable).
    - `V_A`: the vertical tension component at A (N); at B it is `V_B = V_A + w L`.
    - `L`: the unstrained length (m).
    - `EA`: the axial rigidity (N); inf gives the inextensible catenary.
    - `w`: the weight per unit unstrained length (N/m), >= 0 (0: the straight elastic cable).

    Returns:

    - `(X, Z)`: the horizontal and vertical span of B from A (m), 0-d arrays. No input is checked.
    """
    return _span_parts(H, V_A, L, EA, w)


@jax.jit  # one compiled program for a concrete call, not one per operation
def span_jacobian(H: ArrayLike, V_A: ArrayLike, L: ArrayLike, EA: ArrayLike, w: ArrayLike) -> tuple:
    """`(X, Z, (X_H, X_V, X_L), (Z_H, Z_V, Z_L))`: `span` and its partial derivatives in `(H, V_A, L)`
    (`V_B = V_A + w L` follows `L`), in closed form, elementwise over arrays of any shape.

    Differentiating Irvine's span (module docstring) with `S = (V_B / T_B - V_A / T_A) / w` and `g / H`
    (`g` as in `span`: `(1 / (w L)) [asinh(V_B / H) - asinh(V_A / H)] H`):

        X_H = L / EA + L g / H - S     X_V = Z_H = -H L (V_A + V_B) / (T_A T_B (T_A + T_B))
        Z_V = L / EA + S               X_L = H (1 / EA + 1 / T_B),   Z_L = V_B (1 / EA + 1 / T_B)

    written without `1 / w` or cancellation as `span` is: same sign, `S = H^2 L q / (T_A T_B)` and
    `g / H = asinhc(w L q) q` with `q = (V_A + V_B) / (V_B T_A + V_A T_B)`; straddling (`V_A < 0 < V_B`),
    `S = L (V_B T_A - V_A T_B) / (w L T_A T_B)` (both terms positive) and `g / H = asinh(...) / (w L)`;
    `V_A = V_B = 0` (`span`'s constant `g = 1`), `g / H = S / L = 1 / H`. `w = 0` and `EA = inf` are
    exact. One `asinh` (of the branch's argument) for the span and its derivatives. Equal to `span` and
    `jax.jacfwd(span)` to round-off (tests/test_statics_jacobian.py).
    """
    H, V_A, L, EA, w = (jnp.asarray(a, dtype=float) for a in (H, V_A, L, EA, w))
    wL = w * L
    V_B = V_A + wL
    T_A = jnp.hypot(H, V_A)
    T_B = jnp.hypot(H, V_B)
    sumV = V_A + V_B
    sumT = T_A + T_B
    prodT = T_A * T_B
    prodT_s = jnp.where(prodT > 0, prodT, 1.0)
    sumT_s = jnp.where(sumT > 0, sumT, 1.0)
    pos = H > 0
    straddle = (V_A < 0) & (V_B > 0)
    den = V_B * T_A + V_A * T_B
    degenerate = den == 0
    ok_s = jnp.invert(straddle | degenerate)
    q = sumV / jnp.where(ok_s, den, 1.0)
    ok_o = straddle & pos
    H_o = jnp.where(ok_o, H, 1.0)
    wL_o = jnp.where(ok_o, wL, 1.0)
    T_Ao = jnp.where(ok_o, T_A, 1.0)
    T_Bo = jnp.where(ok_o, T_B, 1.0)
    num_o = V_B * T_Ao - V_A * T_Bo
    # one asinh for both branches: of the straddling argument, or of `w L q` (`_asinhc`'s series near 0)
    x = wL * q
    small = jnp.abs(x) < 1e-2
    u = jnp.where(ok_o, num_o / (H_o * H_o), jnp.where(small, 1.0, x))
    a = jnp.arcsinh(u)
    x2 = x * x
    series = 1.0 + x2 * (-1.0 / 6.0 + x2 * (3.0 / 40.0 + x2 * (-5.0 / 112.0)))
    gH_same = jnp.where(small, series, a / u) * q
    S_same = H * H * L * q / prodT_s
    gH_o = jnp.where(ok_o, a / wL_o, 0.0)
    S_o = jnp.where(ok_o, L * num_o / (wL_o * T_Ao * T_Bo), 0.0)
    inv_H = jnp.where(pos, 1.0 / jnp.where(pos, H, 1.0), 0.0)
    gH = jnp.where(straddle, gH_o, jnp.where(degenerate, inv_H, gH_same))
    S = jnp.where(straddle, S_o, jnp.where(degenerate, L * inv_H, S_same))
    inv_EA = 1.0 / EA
    # the span as `span` has it (g = H g / H; `span`'s g = 1 where V_A = V_B = 0 and H > 0)
    g = jnp.where(degenerate & ~straddle, jnp.where(pos, 1.0, 0.0), H * gH)
    X = H * L * inv_EA + L * g
    Z = 0.5 * L * sumV * inv_EA + L * sumV / sumT_s
    inv_TB = 1.0 / jnp.where(T_B > 0, T_B, 1.0)
    X_V = -H * L * sumV / (prodT_s * sumT_s)
    dX = (L * inv_EA + L * gH - S, X_V, H * (inv_EA + inv_TB))
    dZ = (X_V, L * inv_EA + S, V_B * (inv_EA + inv_TB))
    return X, Z, dX, dZ


# one compiled program for a concrete call, not one per operation
@functools.partial(jax.jit, static_argnames="n")
def profile(
    H: ArrayLike, V_A: ArrayLike, L: ArrayLike, EA: ArrayLike, w: ArrayLike, n: int
) -> tuple[Float[Array, " n"], Float[Array, " n"]]:
    """Points `(x(s), z(s))` of the deformed cable at `n` unstrained arc lengths `s = linspace(0, L, n)`.

    Irvine's parametric form: `x(s), z(s)` is the span of the first `s` of the segment (same forms).
    """
    s = jnp.linspace(0.0, 1.0, n) * jnp.asarray(L, dtype=float)
    return jax.vmap(lambda si: _span_parts(H, V_A, si, EA, w))(s)


@jax.jit  # one compiled program for a concrete call, not one per operation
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


_OFFSET_H = 3.0
_OFFSET_V = 3.0


class CatenarySolution(eqx.Module):
    """Result of `forces`: end forces (see the module convention) and solver diagnostics."""

    H: _Scalar  # horizontal tension component (N), >= 0
    V_A: _Scalar  # vertical tension component at A (N)
    V_B: _Scalar  # vertical tension component at B (N), V_A + w L
    residual: _Scalar  # max(|X(H, V_A) - X|, |Z(H, V_A) - Z|) (m) at the returned forces
    converged: Bool[Array, ""]  # Newton terminated successfully and residual <= 1e-9 L
    iterations: Int[Array, ""]  # Newton steps taken


def _taut_tension(X, Z, L, EA, w):
    """Chord tension `T` of the small-sag elastic cable: `T / EA - k / T^2 = chord / L - 1`.

    The stretched length `L (1 + T / EA)` equals the arc length `chord (1 + k / (L T^2))` of the parabola
    under the weight's component normal to the chord (`w L X / chord`), `k = w^2 L X^2 / (24 chord)`.
    With `delta = chord / L - 1` the cubic `T^3 / EA - delta T^2 - k = 0` has one positive root, bracketed
    within a factor 2 by `max(EA delta, (k EA)^(1/3)) <= T <= EA delta + (k EA)^(1/3)` (`delta >= 0`) and
    `m / sqrt(2) <= T <= m = min(sqrt(k / -delta), (k EA)^(1/3))` (`delta < 0`); 4 Newton steps in `log T`
    from the bracket's geometric mean, kept inside it, solve it far below the model's own `O((w L / T)^2)`
    error. Without a root: the straight elastic `EA max(delta, 0)` when `k = 0` (no weight normal to the
    chord), 0 or inf at `EA = inf`.
    """
    chord = jnp.hypot(X, Z)
    chord_s = jnp.where(chord > 0, chord, 1.0)
    delta = chord_s / L - 1.0
    a = 1.0 / EA  # 0 at EA = inf
    k = w * w * L * X * X / (24.0 * chord_s)
    pos_k = k > 0
    k_s = jnp.where(pos_k, k, 1.0)
    a_s = jnp.where(a > 0, a, 1.0)
    T_3 = jnp.where(a > 0, jnp.cbrt(k_s / a_s), jnp.inf)  # stretch and sag terms equal
    T_el = jnp.where(a > 0, jnp.maximum(delta, 0.0) / a_s, jnp.where(delta > 0, jnp.inf, 0.0))
    T_sag = jnp.where(delta < 0, jnp.sqrt(k_s / jnp.where(delta < 0, -delta, 1.0)), jnp.inf)
    taut = delta >= 0
    hi = jnp.where(taut, T_el + T_3, jnp.minimum(T_sag, T_3))
    lo = jnp.where(taut, jnp.maximum(T_el, T_3), hi / jnp.sqrt(2.0))
    ok = pos_k & jnp.isfinite(hi) & (lo > 0)
    log_lo = jnp.log(jnp.where(ok, lo, 1.0))
    log_hi = jnp.log(jnp.where(ok, hi, 1.0))
    u = 0.5 * (log_lo + log_hi)
    for _ in range(4):
        T = jnp.exp(u)
        f = a * T - k_s / (T * T) - delta
        u = jnp.clip(u - f / (a * T + 2.0 * k_s / (T * T)), log_lo, log_hi)
    return jnp.where(ok, jnp.exp(u), jnp.where(pos_k, hi, T_el))


def _catenary_parameter(r):
    """`lambda = w X / (2 H)` of the inextensible catenary from `r = sqrt(L^2 - Z^2) / X`, in [0.2, 1e6].

    Root of `sinh(lambda) / lambda = r`: Newton on the convex increasing `log(sinh(lambda) / lambda)` from
    Peyrot-Goulois' `sqrt(6 (r - 1))` (their parabolic approximation, to the right of the root, so Newton
    descends monotonically), 5 steps; 0.2 (taut) below `r = sinh(0.2) / 0.2`, as in Peyrot-Goulois.
    """
    lam = jnp.clip(jnp.sqrt(6.0 * jnp.maximum(r - 1.0, 0.0)), 0.2, 1e6)
    log_r = jnp.log(jnp.maximum(r, 1.0))
    for _ in range(5):
        h = lam + jnp.log1p(-jnp.exp(-2.0 * lam)) - jnp.log(2.0 * lam)  # log(sinh(lam) / lam)
        dh = 1.0 / jnp.tanh(lam) - 1.0 / lam
        lam = jnp.clip(lam - (h - log_r) / dh, 0.2, 1e6)
    return lam


def _slack_guess(X, Z, L, EA, w):
    """`(H, V_A, lambda)` of the inextensible catenary of the stretched length through the span (slack).

    The inextensible catenary of length `L` is exact in `lambda = w X / (2 H)` (`_catenary_parameter`)
    with `V_A + V_B = w Z coth(lambda)`; Peyrot-Goulois (MoorPy / FAST) is its parabolic approximation.
    It is solved twice: for `L`, then for the length stretched by the mean of its end tensions,
    `L_s = L (1 + T / EA)` (weight `w L / L_s` per stretched length), which puts the slack lower end of a
    near vertical cable (its hook below the lower support) where it is.
    """
    X_s = jnp.where(X > 0, X, 1.0)

    def catenary(L_s):
        r = jnp.sqrt(jnp.maximum(L_s * L_s - Z * Z, 0.0)) / X_s
        lam = jnp.where(X > 0, _catenary_parameter(r), 1e6)
        w_s = w * L / L_s
        return 0.5 * w_s * X / lam, 0.5 * (w_s * Z / jnp.tanh(lam) - w * L), lam

    H, V_A, _ = catenary(L)
    T = 0.5 * (jnp.hypot(H, V_A) + jnp.hypot(H, V_A + w * L))
    return catenary(L * (1.0 + T / EA))


def _initial_guess(X, Z, L, EA, w):
    """`(H0, V_A0)`: the small-sag elastic cable where its tension carries the weight, else `_slack_guess`.

    Small-sag elastic cable (`_taut_tension`): tension `T` along the chord, `H = T X / chord`,
    `V_A = T Z / chord - w L / 2`. It is exact in the straight elastic limit and accurate to
    `O((w L / T)^2)` when taut or nearly taut, where the tension is set by the balance of stretch and sag
    (where the straight elastic cable's `EA (chord / L - 1)` is 0 or far too small: the old guess, from
    which Newton diverged on a good part of near-taut inclined spans). It is used when
    `T >= b + 2 W + 0.02 w L`, with `b = w L |Z| / (2 chord)` half the weight's component along the chord
    (`T - b` is the tension at the lower end) and `W = w L X / chord` its normal component: below, the sag
    is deep (the catenary is the better guess) or the lower end of a near vertical cable is slack (its
    hook). Also where the catenary has no slack to take up (`lambda = 0.2`).
    """
    X, Z, L, EA, w = (jnp.asarray(a, dtype=float) for a in (X, Z, L, EA, w))
    chord = jnp.hypot(X, Z)
    chord_s = jnp.where(chord > 0, chord, 1.0)
    T = _taut_tension(X, Z, L, EA, w)
    T = jnp.where(jnp.isfinite(T), T, 0.0)  # EA = inf and chord >= L: no solution
    H_s, V_s, lam = _slack_guess(X, Z, L, EA, w)
    wL = w * L
    taut = (T >= wL * (0.5 * jnp.abs(Z) + 2.0 * X) / chord_s + 0.02 * wL) | (lam <= 0.2)
    H0 = jnp.where(taut, T * X / chord_s, H_s)
    V_A0 = jnp.where(taut, T * Z / chord_s - 0.5 * wL, V_s)
    # floor for H (log variable): a tiny fraction of the force scale
    F = jnp.hypot(H0, V_A0) + wL
    F = jnp.where(F > 0, F, jnp.where(jnp.isfinite(EA), EA, 1.0) * 1e-6)
    H0 = jnp.maximum(H0, 1e-12 * F)
    return H0, V_A0


_SPAN_RULES = {"X": ("> 0", lambda a: a > 0), "L": ("> 0", lambda a: a > 0), "EA": ("> 0", lambda a: a > 0),
               "w": (">= 0", lambda a: a >= 0)}


def _check_span_inputs(**values) -> None:
    """`ValueError` naming the first input of `forces` that has a value (not a tracer) and breaks its rule
    (`X`, `L`, `EA` > 0 and finite, `w` >= 0 and finite); traced inputs are checked in the result instead
    (`converged` False)."""
    for key, value in values.items():
        if isinstance(value, jax.core.Tracer):
            continue
        try:
            a = np.asarray(value, dtype=float)
        except (TypeError, ValueError):
            continue
        rule, ok = _SPAN_RULES[key]
        bad = ~(np.isfinite(a) & ok(a))
        if np.any(bad):
            got = a[bad].ravel()[:4].tolist()
            raise ValueError(f"catenary.forces: {key} must be {rule} and finite, got {got}")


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
    `((X / chord) log(X(H, V_A) / X), (Z(H, V_A) - Z) / L)` in the unknowns `(log(H / H0), V_A / F)` (plus
    offsets of 3 so that `rtol` bounds both steps, also when the guess is off by a factor of a few), with
    `(H0, V_A0)` from `_initial_guess` and `F = |T0| + w L`. `X` is nearly proportional to `H` when the
    segment is slack or near vertical, so the logs make Newton nearly linear there; the constant factor
    `X / chord` changes neither the root nor the steps, only puts the residual test in units of the chord
    (near vertical, `X` is determined by the span only to round-off relative to the chord). Newton stops
    one step after a point where the residual is below `atol` and the step below `atol + rtol |y|`, so the
    returned forces are at round-off accuracy (that last step is quadratically small); tighter tolerances
    only make ill-conditioned cases (stiff, near vertical) stall on round-off.
    Scalars (use `jax.vmap` for batches).

    Parameters:

    - `X`: the horizontal span of B from A (m), > 0.
    - `Z`: the vertical span of B from A (m), `z` up.
    - `L`: the unstrained length (m), > 0.
    - `EA`: the axial rigidity (N), > 0 (inf allowed).
    - `w`: the weight per unit unstrained length (N/m), >= 0.
    - `rtol`, `atol`: Newton's tolerances in the scaled unknowns (default 1e-7, 1e-10).
    - `max_steps`: the most Newton steps (default 64).

    Concrete inputs that break these rules (`X`, `L`, `EA` <= 0 or not finite, `w` < 0) raise
    `ValueError`; traced ones give `converged` False.

    Returns:

    - `CatenarySolution`: `H`, `V_A`, `V_B` (N), the span `residual` (m), `iterations`, and `converged`
      (Newton terminated successfully, or stalled with the span reproduced to 64 ulp, and `residual <=
      1e-9 L`). Check `converged`: with `w = 0` and a chord shorter than `L` there is no solution.
    """
    _check_span_inputs(X=X, L=L, EA=EA, w=w)
    return _forces(X, Z, L, EA, w, rtol=rtol, atol=atol, max_steps=max_steps)


@functools.partial(jax.jit, static_argnames=("rtol", "atol", "max_steps"))  # one program for a concrete call
def _forces(X, Z, L, EA, w, *, rtol, atol, max_steps) -> CatenarySolution:
    """`forces`' model (checked arguments, traced or not)."""
    X, Z, L, EA, w = (jnp.asarray(a, dtype=float) for a in (X, Z, L, EA, w))
    H0, V_A0 = _initial_guess(X, Z, L, EA, w)
    H0 = jax.lax.stop_gradient(H0)
    F = jax.lax.stop_gradient(jnp.hypot(H0, V_A0) + w * L)
    v0 = jax.lax.stop_gradient(V_A0) / F

    # unknowns offset away from 0 so that `rtol` (not the absolute `atol`) bounds every component's step
    def unscale(y, H0, F):
        return H0 * jnp.exp(y[0] - _OFFSET_H), F * (y[1] - _OFFSET_V)

    def fn(y, args):
        X, Z, L, EA, w, H0, F, sigma = args
        H, V_A = unscale(y, H0, F)
        Xc, Zc = _span_parts(H, V_A, L, EA, w)
        return jnp.stack([sigma * jnp.log(Xc / X), (Zc - Z) / L])

    # the X residual in units of the chord, `(X / chord) log(X(H, V_A) / X) ~ (X(H, V_A) - X) / chord`: a
    # constant factor, which changes neither the root nor Newton's steps, only the residual test, whose
    # relative form cannot be met near vertical (X << chord, ill-determined by V_A): it ran to max_steps
    chord = jnp.hypot(X, Z)
    sigma = jax.lax.stop_gradient(X / jnp.where(chord > 0, chord, 1.0))
    args = (X, Z, L, EA, w, H0, F, sigma)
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
    # traced inputs are not checked before the solve: a non-physical segment is never converged
    physical = (EA > 0) & (w >= 0) & (L > 0) & (X > 0)
    ok = successful & (residual <= 1e-9 * L) & finite & physical
    return CatenarySolution(
        H=H,
        V_A=V_A,
        V_B=V_A + w * L,
        residual=residual,
        converged=ok,
        iterations=sol.stats["num_steps"],
    )
