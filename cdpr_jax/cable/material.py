"""Cable material data and identification: quasi-static modulus, DMA, and Table 1 of the dynamics paper.

This module owns what the papers say about the cable *material* (not the tension laws, which live
elsewhere in `cdpr_jax.cable`):

- ISO 12076 secant modulus, dynamics paper (Baklouti et al. 2017) Sec. 3.1, Eq. 7:
  `E_10-30 = l_c (F_30% - F_10%) / (A_c (x2 - x1))`, with `x1`, `x2` the elongations at 10 % and 30 % of
  the nominal breaking force read on the *loading* path and `A_c` the metallic area (sum of the nominal
  areas of the individual wires). `iso12076_modulus`.
- Nominal modulus, accuracy paper (Paty et al. 2021) Sec. 2.3, Eq. 22:
  `E_nom = l_init (0.5 tau_lim - 0.05 tau_lim) / (S0 Delta l)`, where `Delta l` is the cable elongation
  between a loading of 5 % and one of 50 % of the breaking load `tau_lim`, `l_init` the initial cable
  length at 5 % of `tau_lim`, and `S0` the metallic area (`S0 = A_c`). It is Eq. 7 with other levels:
  `nominal_modulus` (pass the length at the 5 % load as `free_length`).
- Areas: `metallic_area` (sum of `pi d^2 / 4` over the wires), `apparent_area` (`pi d^2 / 4` of the
  apparent diameter) and `convert_modulus`: only the product `E S` is physical, so a modulus identified on
  one area is `E * from_area / to_area` on another (102.2 GPa on `A_c` is 58.2 GPa on the 4 mm disc,
  Sec. 3.1).
- Dynamic mechanical analysis, dynamics paper Sec. 3.2: `|E*| = sigma_max / eps_max`, `E' = |E*| cos(phi)`,
  `E'' = |E*| sin(phi)`, loss factor `eta = E''/E' = tan(phi)` (Eq. 8) and equivalent viscous coefficient
  `c = E' eta / (2 pi f)` (Eq. 9, in Pa.s although Table 1 prints N.m^-1.s). `identify_dma` extracts them
  from recorded force/elongation signals.
- Table 1 (DMA of the 4 mm Carl Stahl 1692 cable preloaded at 1500 N, 0.1-20 Hz) as data,
  `cdpr_jax/data/dma_table1.toml`, loaded once into `DMA_TABLE1` (SI units), with the jittable
  interpolants `storage_modulus(f)` (E') and `damping_coefficient(f)` (c), and `table1_consistency`.

Identification (`iso12076_modulus`, `nominal_modulus`, `identify_dma`) is numpy data processing and is not
traced; `storage_modulus` and `damping_coefficient` are pure `jnp` and work on traced `f` (jit, vmap, grad).
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.resources
import tomllib
from typing import Literal

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float

AreaKind = Literal["metallic", "apparent"]  # same names as `cdpr_jax.model.robot.AREA_KINDS`

# ----------------------------------------------------------------------------------------- validation


def _array_1d(name: str, value, n: int | None = None, min_size: int = 2) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    if a.ndim != 1:
        raise ValueError(f"{name}: expected a 1-D array, got shape {a.shape}")
    if n is not None and a.size != n:
        raise ValueError(f"{name}: expected {n} samples (same length as the first signal), got {a.size}")
    if a.size < min_size:
        raise ValueError(f"{name}: expected at least {min_size} samples, got {a.size}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: contains non-finite values")
    return a


def _positive(name: str, value) -> float:
    v = float(value)
    if not (np.isfinite(v) and v > 0.0):
        raise ValueError(f"{name}: must be a finite positive number, got {value!r}")
    return v


# ------------------------------------------------------------------------------------------------ areas


def apparent_area(diameter: float) -> float:
    """Area of the cable's apparent (circumscribed) diameter, `pi d^2 / 4` [m^2]."""
    d = _positive("diameter", diameter)
    return float(np.pi * d**2 / 4.0)


def metallic_area(wire_diameters, counts=None) -> float:
    """Metallic area `A_c` [m^2]: sum of `pi d^2 / 4` over the individual wires (ISO 12076, Eq. 7).

    `wire_diameters`: nominal diameters of the wire kinds; `counts`: how many wires of each kind (default 1).
    """
    d = _array_1d("wire_diameters", np.atleast_1d(wire_diameters), min_size=1)
    if np.any(d <= 0.0):
        raise ValueError("wire_diameters: must all be positive")
    if counts is None:
        n = np.ones_like(d)
    else:
        n = _array_1d("counts", np.atleast_1d(counts), n=d.size, min_size=1)
        if np.any(n < 0.0) or np.any(n != np.round(n)) or n.sum() == 0:
            raise ValueError("counts: must be non-negative integers, not all zero")
    return float(np.sum(n * np.pi * d**2 / 4.0))


def convert_modulus(E, from_area, to_area):
    """Modulus identified on `from_area` expressed on `to_area`: `E * from_area / to_area` (`E S` is what
    is physical). Works on floats, numpy and jnp arrays."""
    return E * from_area / to_area


# ------------------------------------------------------------------------------- quasi-static modulus


def iso12076_modulus(
    force,
    elongation,
    *,
    breaking_load: float,
    free_length: float,
    area: float,
    lower: float = 0.10,
    upper: float = 0.30,
) -> float:
    """Secant modulus of ISO 12076 (dynamics paper Eq. 7) from a recorded load-elongation test [Pa].

    `E = l_c (F_upper - F_lower) / (A (x2 - x1))` with `F_lower = lower * breaking_load`,
    `F_upper = upper * breaking_load` and `x1`, `x2` the elongations at these forces, linearly interpolated
    on the loading path. The loading path is the record up to the first sample of maximum force (pass the
    steady-state cycle you want); between the last sample at or below `F_lower` and the first one at or
    above `F_upper` the force must be strictly increasing.

    Parameters:

    - `force`: the recorded force (N), 1-D, finite, at least 2 samples.
    - `elongation`: the recorded elongation (m), as many samples as `force`.
    - `breaking_load`: the cable's breaking load (N), > 0.
    - `free_length`: the free length `l_c` of the specimen (m), > 0.
    - `area`: the cross-section (m^2), > 0: it decides whether the result is on the metallic or the
      apparent area.
    - `lower`, `upper`: the two force levels as fractions of `breaking_load` (default 0.10 and 0.30;
      `0 < lower < upper`).

    Returns:

    - `float`: the secant modulus `E` (Pa). Raises `ValueError` on a bad input or a loading path that
      does not reach both levels, or is not strictly increasing between them.
    """
    F = _array_1d("force", force)
    x = _array_1d("elongation", elongation, n=F.size)
    bl = _positive("breaking_load", breaking_load)
    lc = _positive("free_length", free_length)
    A = _positive("area", area)
    if not (0.0 < lower < upper):
        raise ValueError(f"lower/upper: need 0 < lower < upper, got lower={lower!r}, upper={upper!r}")
    f_lo, f_hi = lower * bl, upper * bl
    k = int(np.argmax(F))
    Fb, xb = F[: k + 1], x[: k + 1]
    below = np.flatnonzero(Fb <= f_lo)
    if below.size == 0:
        raise ValueError(f"force: the loading path never goes down to the lower level {f_lo:.6g} N")
    if Fb[-1] < f_hi:
        raise ValueError(f"force: the maximum force {Fb[-1]:.6g} N is below the upper level {f_hi:.6g} N")
    i0 = int(below[-1])
    i1 = i0 + int(np.flatnonzero(Fb[i0:] >= f_hi)[0])
    seg_F, seg_x = Fb[i0 : i1 + 1], xb[i0 : i1 + 1]
    if np.any(np.diff(seg_F) <= 0.0):
        raise ValueError(
            f"force: the loading path is not strictly increasing between {f_lo:.6g} N and {f_hi:.6g} N"
        )
    x1, x2 = np.interp(f_lo, seg_F, seg_x), np.interp(f_hi, seg_F, seg_x)
    if not x2 > x1:
        raise ValueError("elongation: does not increase between the two force levels on the loading path")
    return float(lc * (f_hi - f_lo) / (A * (x2 - x1)))


def nominal_modulus(force, elongation, *, breaking_load: float, free_length: float, area: float) -> float:
    """`E_nom` of the accuracy paper, Eq. 22: the ISO-style secant modulus between 5 % and 50 % of the
    breaking load on the loading path (`iso12076_modulus` with `lower=0.05`, `upper=0.50`).

    Parameters:

    - `force`: the recorded force (N), 1-D.
    - `elongation`: the recorded elongation (m), as many samples as `force`.
    - `breaking_load`: the cable's breaking load (N).
    - `free_length`: `l_init`, the cable length at 5 % of the load (m).
    - `area`: the cross-section (m^2; metallic or apparent, as the result).

    Returns:

    - `float`: `E_nom` (Pa); `ValueError` as `iso12076_modulus`."""
    return iso12076_modulus(
        force,
        elongation,
        breaking_load=breaking_load,
        free_length=free_length,
        area=area,
        lower=0.05,
        upper=0.50,
    )


# ------------------------------------------------------------------------------------------------- DMA


@dataclasses.dataclass(frozen=True)
class DMAResult:
    """One DMA test (dynamics paper Sec. 3.2). SI units: N, m, Pa, rad, Pa.s."""

    frequency: float
    force_amplitude: float
    elongation_amplitude: float
    sigma_max: float  # F_amp / area
    eps_max: float  # x_amp / free_length
    E_abs: float  # |E*| = sigma_max / eps_max
    phi: float  # phase lag of the elongation behind the force, in [0, pi/2)
    E_storage: float  # E' = |E*| cos(phi)
    E_loss: float  # E'' = |E*| sin(phi)
    eta: float  # tan(phi), Eq. 8
    c: float  # E' eta / (2 pi f), Eq. 9 [Pa.s]


def identify_dma(
    t, force, elongation, *, frequency: float, area: float, free_length: float, drift: bool = True
) -> DMAResult:
    """Dynamic modulus and damping from a force-controlled sine test at `frequency` [Hz].

    Each signal is fitted by linear least squares on `[1, cos(2 pi f t), sin(2 pi f t)]` (plus a linear
    drift term when `drift`); the constant absorbs the preload and the static elongation. Amplitudes and
    phases come from the cos/sin coefficients; `phi` is the lag of the elongation behind the force and must
    lie in [0, pi/2) (a passive viscoelastic response).

    Parameters:

    - `t`: the sample times (s), 1-D, strictly increasing, spanning at least 2 full periods.
    - `force`: the force signal (N), as many samples as `t`.
    - `elongation`: the elongation signal (m), as many samples as `t`.
    - `frequency`: the test frequency `f` (Hz), > 0.
    - `area`: the cross-section (m^2), > 0 (the moduli are on this area).
    - `free_length`: the specimen's free length (m), > 0.
    - `drift`: fit a linear drift term as well (default True).

    Returns:

    - `DMAResult`: the amplitudes, `sigma_max` (Pa), `eps_max`, `E_abs`, `E_storage`, `E_loss` (Pa),
      the lag `phi` (rad), `eta = tan(phi)` and the damping coefficient `c` (Pa.s, Eq. 9). Raises
      `ValueError` on a bad input, a record too short, a rank-deficient fit, no component at `f`, or a
      lag outside [0, pi/2).
    """
    t = _array_1d("t", t)
    F = _array_1d("force", force, n=t.size)
    x = _array_1d("elongation", elongation, n=t.size)
    f = _positive("frequency", frequency)
    A = _positive("area", area)
    lc = _positive("free_length", free_length)
    if np.any(np.diff(t) <= 0.0):
        raise ValueError("t: must be strictly increasing")
    periods = (t[-1] - t[0]) * f
    if periods < 2.0 * (1.0 - 1e-9):
        raise ValueError(f"t: the record spans {periods:.4g} periods at {f:.6g} Hz; at least 2 are needed")
    w = 2.0 * np.pi * f
    cols = [np.ones_like(t), np.cos(w * t), np.sin(w * t)]
    if drift:
        cols.append((t - 0.5 * (t[0] + t[-1])) / (t[-1] - t[0]))
    M = np.stack(cols, axis=1)
    coef, _, rank, _ = np.linalg.lstsq(M, np.stack([F, x], axis=1), rcond=None)
    if rank < M.shape[1]:
        raise ValueError(f"t: the sampling does not resolve a sine at {f:.6g} Hz (rank-deficient fit)")
    (aF, ax), (bF, bx) = coef[1], coef[2]  # signal = a cos(wt) + b sin(wt) = amp cos(wt - theta)
    F_amp, x_amp = float(np.hypot(aF, bF)), float(np.hypot(ax, bx))
    if F_amp == 0.0 or x_amp == 0.0:
        raise ValueError("force/elongation: no component at the test frequency")
    phi = float(np.angle(np.exp(1j * (np.arctan2(bx, ax) - np.arctan2(bF, aF)))))
    if not (0.0 <= phi < np.pi / 2):
        raise ValueError(
            f"elongation: phase lag behind the force is {np.degrees(phi):.3g} deg, outside [0, 90) deg; "
            "not a passive viscoelastic response (check signal signs and channels)"
        )
    sigma, eps = F_amp / A, x_amp / lc
    E_abs = sigma / eps
    E1, eta = E_abs * np.cos(phi), np.tan(phi)
    return DMAResult(
        frequency=f,
        force_amplitude=F_amp,
        elongation_amplitude=x_amp,
        sigma_max=sigma,
        eps_max=eps,
        E_abs=E_abs,
        phi=phi,
        E_storage=float(E1),
        E_loss=float(E_abs * np.sin(phi)),
        eta=float(eta),
        c=float(E1 * eta / w),
    )


# --------------------------------------------------------------------------------------------- Table 1


@dataclasses.dataclass(frozen=True, eq=False)
class DMATable:
    """Table 1 of the dynamics paper plus the quasi-static cable data of Sec. 3.1, in SI units.

    Arrays (read-only, one entry per tested frequency) use the metallic area; `*_unc` are the printed
    +- uncertainties (none are printed for sigma_max, eps_max, c).
    """

    frequency: np.ndarray  # Hz
    sigma_max: np.ndarray  # Pa
    eps_max: np.ndarray
    E_abs: np.ndarray  # Pa
    E_abs_unc: np.ndarray
    E_storage: np.ndarray  # Pa
    E_storage_unc: np.ndarray
    phi: np.ndarray  # rad
    phi_unc: np.ndarray
    eta: np.ndarray
    eta_unc: np.ndarray
    c: np.ndarray  # Pa.s (printed as N.m^-1.s)
    preload: float  # N
    area_kind: AreaKind
    breaking_load: float  # N
    diameter: float  # m
    metallic_area: float  # m^2
    E_iso: float  # Pa, ISO 12076 on the metallic area
    E_iso_unc: float
    E_iso_apparent: float  # Pa, same test on the apparent area
    E_iso_apparent_unc: float
    iso_free_length: float  # m


def load_dma_table1(path=None) -> DMATable:
    """Read `cdpr_jax/data/dma_table1.toml` (or `path`) into a `DMATable` in SI units."""
    if path is None:
        raw = (importlib.resources.files("cdpr_jax") / "data" / "dma_table1.toml").read_bytes()
    else:
        with open(path, "rb") as fh:
            raw = fh.read()
    d = tomllib.loads(raw.decode())
    rows = d["dma"]["rows"]

    def col(key: str, scale: float = 1.0) -> np.ndarray:
        a = np.array([r[key] for r in rows], dtype=float) * scale
        a.setflags(write=False)
        return a

    cab, qs = d["cable"], d["quasi_static"]
    deg = np.pi / 180.0
    table = DMATable(
        frequency=col("frequency_hz"),
        sigma_max=col("sigma_max_mpa", 1e6),
        eps_max=col("eps_max"),
        E_abs=col("E_abs_gpa", 1e9),
        E_abs_unc=col("E_abs_uncertainty_gpa", 1e9),
        E_storage=col("E_storage_gpa", 1e9),
        E_storage_unc=col("E_storage_uncertainty_gpa", 1e9),
        phi=col("phi_deg", deg),
        phi_unc=col("phi_uncertainty_deg", deg),
        eta=col("eta"),
        eta_unc=col("eta_uncertainty"),
        c=col("c_pa_s"),
        preload=float(d["dma"]["preload_n"]),
        area_kind=d["dma"]["area"],
        breaking_load=float(cab["breaking_load_kn"]) * 1e3,
        diameter=float(cab["diameter_mm"]) * 1e-3,
        metallic_area=float(cab["metallic_area_m2"]),
        E_iso=float(qs["E_iso_gpa"]) * 1e9,
        E_iso_unc=float(qs["E_iso_uncertainty_gpa"]) * 1e9,
        E_iso_apparent=float(qs["E_iso_apparent_gpa"]) * 1e9,
        E_iso_apparent_unc=float(qs["E_iso_apparent_uncertainty_gpa"]) * 1e9,
        iso_free_length=float(qs["free_length_mm"]) * 1e-3,
    )
    if np.any(np.diff(table.frequency) <= 0.0):
        raise ValueError("dma_table1.toml: rows must be sorted by strictly increasing frequency")
    return table


DMA_TABLE1: DMATable = load_dma_table1()


def _interp_table(f, values: np.ndarray, extrapolate: bool) -> Float[Array, "*batch"]:
    nodes = DMA_TABLE1.frequency
    lo, hi = float(nodes[0]), float(nodes[-1])
    if not isinstance(f, jax.core.Tracer):  # concrete value: check eagerly
        fv = np.asarray(f, dtype=float)
        if np.any(~np.isfinite(fv)) or np.any(fv <= 0.0):
            raise ValueError(f"f: frequencies must be finite and positive, got {f!r}")
        if not extrapolate and (np.any(fv < lo) or np.any(fv > hi)):
            raise ValueError(
                f"f: {f!r} Hz is outside the tested range [{lo:g}, {hi:g}] Hz (extrapolate=False)"
            )
    nodes, values = np.asarray(nodes, dtype=float), np.asarray(values, dtype=float)
    return _interp_log(f, nodes, values, lo, hi, extrapolate)


@functools.partial(jax.jit, static_argnames="extrapolate")  # one program for a concrete call
def _interp_log(f, nodes, values, lo, hi, extrapolate: bool):
    """Linear interpolation of `values` at `log10(f)` over `log10(nodes)`; NaN outside `[lo, hi]` unless
    `extrapolate` (then NaN where `f <= 0`)."""
    f = jnp.asarray(f, dtype=float)
    y = jnp.interp(jnp.log10(f), jnp.log10(nodes), values)
    ok = (f > 0.0) if extrapolate else (f >= lo) & (f <= hi)
    return jnp.where(ok, y, jnp.nan)


def storage_modulus(
    f: float | Float[ArrayLike, "*batch"], extrapolate: bool = False
) -> Float[Array, "*batch"]:
    """E'(f) [Pa] from Table 1 (metallic area): piecewise-linear in log10(f) between the six tested
    frequencies (0.1, 1, 2, 5, 10, 20 Hz).

    Outside [0.1, 20] Hz: a concrete `f` raises ValueError, a traced `f` gives NaN; with `extrapolate=True`
    the end values are held constant (a linear extension in log10 f would make c negative above ~85 Hz).

    Parameters:

    - `f`: the frequency (Hz), a scalar or an array, > 0 (a concrete non-positive or non-finite value
      raises `ValueError`).
    - `extrapolate`: hold the end values outside [0.1, 20] Hz instead of failing (default False).

    Returns:

    - `Array`: E' (Pa) of `f`'s shape (NaN where a traced `f` is out of range).
    """
    return _interp_table(f, DMA_TABLE1.E_storage, extrapolate)


def damping_coefficient(
    f: float | Float[ArrayLike, "*batch"], extrapolate: bool = False
) -> Float[Array, "*batch"]:
    """c(f) [Pa.s] from Table 1 (Eq. 9), interpolated and range-checked as `storage_modulus`.

    Parameters:

    - `f`: the frequency (Hz), a scalar or an array, > 0.
    - `extrapolate`: hold the end values outside [0.1, 20] Hz instead of failing (default False).

    Returns:

    - `Array`: c (Pa.s) of `f`'s shape; outside the range a concrete `f` raises `ValueError`, a traced
      one gives NaN."""
    return _interp_table(f, DMA_TABLE1.c, extrapolate)


def table1_consistency(table: DMATable | None = None) -> dict[str, np.ndarray]:
    """Per-row relative errors `printed / recomputed - 1` of the relations Table 1 should satisfy.

    Keys: `frequency`; `eta_vs_tan_phi` (Eq. 8); `c_vs_eq9` (c against `E' eta / (2 pi f)` with the printed
    E' and eta); `E_abs_vs_stress_strain` (|E*| against `sigma_max / eps_max`); `E_storage_vs_cos_phi`
    (E' against `|E*| cos(phi)`).
    """
    T = DMA_TABLE1 if table is None else table
    return {
        "frequency": T.frequency.copy(),
        "eta_vs_tan_phi": T.eta / np.tan(T.phi) - 1.0,
        "c_vs_eq9": T.c / (T.E_storage * T.eta / (2.0 * np.pi * T.frequency)) - 1.0,
        "E_abs_vs_stress_strain": T.E_abs / (T.sigma_max / T.eps_max) - 1.0,
        "E_storage_vs_cos_phi": T.E_storage / (T.E_abs * np.cos(T.phi)) - 1.0,
    }
