"""Tests of `cdpr_jax.cable.material` against independent references only: synthetic signals built from known
moduli (ISO secant, DMA), closed forms (areas, log-linear interpolation and its derivative), round trips
(a table written here and read back, a DMA record built from a table row), and the physical relations
(Eq. 8, Eq. 9, `|E*| = sigma / eps`) that the shipped Table 1 data must satisfy, recomputed here. No test
compares the module's data with a copy of the same numbers."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cdpr_jax.cable import material as mat

A_C = 7.1675e-6  # metallic area of the 4 mm Carl Stahl 1692 cable [m^2] (test input, any value works)
BREAK = 10.29e3  # breaking load [N]
L_C = 0.35  # free length of the ISO test [m]
T1 = mat.DMA_TABLE1


def loading_cycle(E, toe_end, f_max, n=3000, seed=0):
    """Force/elongation of one cycle: loading path linear with slope l/(E A) above `toe_end` [N], softer
    (quadratic toe, continuous slope) below it, then a hysteretic unloading branch back to zero."""
    rng = np.random.default_rng(seed)
    F_up = np.sort(np.concatenate([[0.0, f_max], rng.uniform(0.0, f_max, n)]))
    a = 2e-7  # extra compliance at zero load [m/N]
    Fc = np.minimum(F_up, toe_end)
    x_up = L_C * F_up / (E * A_C) + a * (Fc - Fc**2 / (2 * toe_end))
    F_down = F_up[::-1][1:]
    x_down = np.interp(F_down, F_up, x_up) + 5e-5 * np.sin(np.pi * F_down / f_max)  # unloading lags
    return np.concatenate([F_up, F_down]), np.concatenate([x_up, x_down])


def test_iso12076_recovers_modulus_despite_toe_and_hysteresis():
    E = 102.2e9
    F, x = loading_cycle(E, toe_end=0.09 * BREAK, f_max=0.30 * BREAK)
    got = mat.iso12076_modulus(F, x, breaking_load=BREAK, free_length=L_C, area=A_C)
    assert got == pytest.approx(E, rel=1e-6)
    # the same data read with the toe inside the window gives a lower (wrong) secant: the levels matter
    soft = mat.iso12076_modulus(F, x, breaking_load=BREAK, free_length=L_C, area=A_C, lower=0.02)
    assert soft < 0.99 * E


def test_nominal_modulus_5_50():
    E = 102.2e9
    F, x = loading_cycle(E, toe_end=0.045 * BREAK, f_max=0.55 * BREAK, seed=1)
    got = mat.nominal_modulus(F, x, breaking_load=BREAK, free_length=L_C, area=A_C)
    assert got == pytest.approx(E, rel=1e-6)


def test_iso_secant_closed_form_on_a_two_slope_path():
    """A piecewise-linear loading path with a kink between the levels: the secant is the closed form
    `l (F2 - F1) / (A (x2 - x1))` of the interpolated elongations, not either slope."""
    F1, F2 = 0.1 * BREAK, 0.3 * BREAK
    Fk = 0.2 * BREAK  # kink
    k1, k2 = 2e-8, 1e-8  # compliances [m/N] below and above the kink
    F = np.linspace(0.0, 0.35 * BREAK, 701)
    x = np.where(F <= Fk, k1 * F, k1 * Fk + k2 * (F - Fk))
    x1, x2 = k1 * F1, k1 * Fk + k2 * (F2 - Fk)
    want = L_C * (F2 - F1) / (A_C * (x2 - x1))
    got = mat.iso12076_modulus(F, x, breaking_load=BREAK, free_length=L_C, area=A_C)
    assert got == pytest.approx(want, rel=1e-12)


def test_area_conversion_paper_values():
    S_app = np.pi * 0.004**2 / 4
    assert mat.apparent_area(0.004) == pytest.approx(S_app, rel=1e-14)
    # the paper's 102.2 GPa on the metallic area is its 58.2 GPa on the 4 mm disc (Sec. 3.1)
    assert mat.convert_modulus(102.2e9, A_C, mat.apparent_area(0.004)) == pytest.approx(58.2e9, rel=0.01)
    # round trip and E*S invariance
    E_app = mat.convert_modulus(102.2e9, A_C, S_app)
    assert E_app * S_app == pytest.approx(102.2e9 * A_C, rel=1e-14)
    assert mat.convert_modulus(E_app, S_app, A_C) == pytest.approx(102.2e9, rel=1e-14)
    # 1 x 0.5 mm + 6 x 0.3 mm wires
    expected = np.pi / 4 * (0.5e-3**2 + 6 * 0.3e-3**2)
    assert mat.metallic_area([0.5e-3, 0.3e-3], [1, 6]) == pytest.approx(expected, rel=1e-14)
    assert mat.metallic_area(0.5e-3) == pytest.approx(mat.apparent_area(0.5e-3), rel=1e-14)


# ------------------------------------------------------------------------------------------------ DMA


def dma_record(f, E1, E2, *, sigma=50e6, periods=5.0, n=1001, noise=0.0, drift=0.0, seed=0):
    """Force/elongation samples of a sine test at `f` [Hz] on a material with `E* = E1 + i E2` [Pa]:
    stress amplitude `sigma`, elongation lagging by `atan(E2 / E1)` with amplitude `sigma / |E*| l`."""
    rng = np.random.default_rng(seed)
    E_abs, phi = np.hypot(E1, E2), np.arctan2(E2, E1)
    F_amp = sigma * A_C
    x_amp = sigma / E_abs * L_C
    t = np.linspace(0.0, periods / f, n) + 0.123 / f  # arbitrary phase origin
    w = 2 * np.pi * f
    F = 1500.0 + F_amp * np.cos(w * t) + noise * F_amp * rng.standard_normal(t.size)
    x = 1.5e-3 + drift * x_amp * (t - t[0]) * f + x_amp * np.cos(w * t - phi)
    x = x + noise * x_amp * rng.standard_normal(t.size)
    return t, F, x, F_amp, x_amp


# (f [Hz], E' [GPa], E'' [GPa]): made-up materials spanning the tested range, from nearly elastic to lossy
MATERIALS = [(0.1, 120.0, 6.0), (1.0, 137.0, 20.0), (3.7, 95.0, 38.0), (12.0, 130.0, 1.3), (20.0, 60.0, 30.0)]


@pytest.mark.parametrize("f, E1, E2", MATERIALS)
def test_identify_dma_exact_signals_recover_E_storage_and_loss(f, E1, E2):
    E1, E2 = E1 * 1e9, E2 * 1e9
    t, F, x, F_amp, x_amp = dma_record(f, E1, E2)
    for drift in (True, False):  # no drift in the signal: both fits are exact
        r = mat.identify_dma(t, F, x, frequency=f, area=A_C, free_length=L_C, drift=drift)
        assert r.E_storage == pytest.approx(E1, rel=1e-10)
        assert r.E_loss == pytest.approx(E2, rel=1e-8)
        assert r.eta == pytest.approx(E2 / E1, rel=1e-8)
        assert r.phi == pytest.approx(np.arctan2(E2, E1), rel=1e-9)
        assert r.E_abs == pytest.approx(np.hypot(E1, E2), rel=1e-10)
        assert r.c == pytest.approx(E2 / (2 * np.pi * f), rel=1e-8)  # Eq. 9: E' eta / w = E'' / w
        assert r.force_amplitude == pytest.approx(F_amp, rel=1e-10)
        assert r.elongation_amplitude == pytest.approx(x_amp, rel=1e-10)
        assert r.sigma_max == pytest.approx(F_amp / A_C, rel=1e-10)
        assert r.eps_max == pytest.approx(x_amp / L_C, rel=1e-10)
        assert r.frequency == f


@pytest.mark.parametrize("f, E1, E2", MATERIALS)
def test_identify_dma_noisy_drifting_signals(f, E1, E2):
    """1 % noise on both channels and a creep drift of 2 % of the amplitude per period: still within 1-2 %."""
    E1, E2 = E1 * 1e9, E2 * 1e9
    t, F, x, _, _ = dma_record(f, E1, E2, noise=0.01, drift=0.02, seed=int(10 * f))
    r = mat.identify_dma(t, F, x, frequency=f, area=A_C, free_length=L_C)
    assert r.E_storage == pytest.approx(E1, rel=0.01)
    assert r.E_abs == pytest.approx(np.hypot(E1, E2), rel=0.01)
    assert r.E_loss == pytest.approx(E2, abs=0.02 * np.hypot(E1, E2))


def test_identify_dma_invariances():
    """Scaling the force scales the moduli; a longer specimen with proportionally larger elongation, or a
    shifted time origin, changes nothing."""
    f, E1, E2 = 2.0, 110e9, 15e9
    t, F, x, _, _ = dma_record(f, E1, E2)
    base = mat.identify_dma(t, F, x, frequency=f, area=A_C, free_length=L_C)
    k = 3.0
    s = mat.identify_dma(t, 1500.0 + k * (F - 1500.0), x, frequency=f, area=A_C, free_length=L_C)
    assert s.E_storage == pytest.approx(k * base.E_storage, rel=1e-12)
    assert s.phi == pytest.approx(base.phi, rel=1e-12)
    long = mat.identify_dma(t, F, 2.0 * x, frequency=f, area=A_C, free_length=2.0 * L_C)
    assert long.E_storage == pytest.approx(base.E_storage, rel=1e-12)
    shifted = mat.identify_dma(t + 7.0 / f, F, x, frequency=f, area=A_C, free_length=L_C)
    assert shifted.E_storage == pytest.approx(base.E_storage, rel=1e-9)
    assert shifted.phi == pytest.approx(base.phi, rel=1e-9)


@pytest.mark.parametrize("row", range(len(T1.frequency)))
def test_table1_row_round_trip_through_identify_dma(row):
    """A record synthesised from a table row's stress amplitude, strain amplitude and phase is identified
    as `|E*| = sigma / eps`, `E' = |E*| cos(phi)`, `eta = tan(phi)`."""
    f, sig, eps, phi = T1.frequency[row], T1.sigma_max[row], T1.eps_max[row], T1.phi[row]
    E_abs = sig / eps
    t, F, x, _, _ = dma_record(f, E_abs * np.cos(phi), E_abs * np.sin(phi), sigma=sig)
    r = mat.identify_dma(t, F, x, frequency=f, area=A_C, free_length=L_C)
    assert r.sigma_max == pytest.approx(sig, rel=1e-10)
    assert r.eps_max == pytest.approx(eps, rel=1e-10)
    assert r.E_abs == pytest.approx(E_abs, rel=1e-10)
    assert r.E_storage == pytest.approx(E_abs * np.cos(phi), rel=1e-10)
    assert r.eta == pytest.approx(np.tan(phi), rel=1e-8)


# --------------------------------------------------------------------------------------------- Table 1


def test_table1_data_satisfies_the_papers_relations():
    """The shipped data obeys Eq. 8 (eta = tan phi) and Eq. 9 (c = E' eta / (2 pi f)) within 3 %, and
    |E*| = sigma / eps, E' = |E*| cos(phi) within 1 % (relations recomputed here, row by row); the two
    printed ISO moduli are one modulus on the two areas."""
    f, E1, eta, phi, c = T1.frequency, T1.E_storage, T1.eta, T1.phi, T1.c
    assert np.all(np.diff(f) > 0) and np.all(f > 0)
    assert np.all(np.abs(eta / np.tan(phi) - 1) < 0.03)
    assert np.all(np.abs(c / (E1 * eta / (2 * np.pi * f)) - 1) < 0.03)
    assert np.all(np.abs(T1.E_abs / (T1.sigma_max / T1.eps_max) - 1) < 1e-3)
    assert np.all(np.abs(E1 / (T1.E_abs * np.cos(phi)) - 1) < 0.01)
    assert np.all((0 < phi) & (phi < np.pi / 4))  # passive, moderately lossy
    for unc in (T1.E_abs_unc, T1.E_storage_unc, T1.phi_unc, T1.eta_unc):
        assert np.all(unc > 0)
    assert T1.area_kind == "metallic"
    assert T1.metallic_area < mat.apparent_area(T1.diameter)  # wires do not fill the disc
    E_app = mat.convert_modulus(T1.E_iso, T1.metallic_area, mat.apparent_area(T1.diameter))
    assert E_app == pytest.approx(T1.E_iso_apparent, rel=0.01)
    for a in (T1.frequency, T1.E_storage, T1.c):
        assert not a.flags.writeable


def synthetic_table(**over) -> mat.DMATable:
    """A `DMATable` whose rows satisfy every relation of `table1_consistency` exactly."""
    f = np.array([0.5, 2.0, 8.0])
    phi = np.radians([5.0, 10.0, 20.0])
    E_abs = np.array([100e9, 110e9, 120e9])
    eps = np.array([4e-4, 3e-4, 2e-4])
    E1, eta = E_abs * np.cos(phi), np.tan(phi)
    cols = dict(
        frequency=f, sigma_max=E_abs * eps, eps_max=eps, E_abs=E_abs, E_abs_unc=0.02 * E_abs,
        E_storage=E1, E_storage_unc=0.02 * E1, phi=phi, phi_unc=0.1 * phi, eta=eta, eta_unc=0.1 * eta,
        c=E1 * eta / (2 * np.pi * f),
    )
    scalars = dict(
        preload=1000.0, area_kind="metallic", breaking_load=5e3, diameter=3e-3, metallic_area=4e-6,
        E_iso=90e9, E_iso_unc=1e9, E_iso_apparent=90e9 * 4e-6 / (np.pi * 3e-3**2 / 4),
        E_iso_apparent_unc=1e9, iso_free_length=0.3,
    )
    return mat.DMATable(**(cols | scalars | over))


def test_table1_consistency_zero_on_an_exact_table_and_flags_a_perturbed_row():
    exact = mat.table1_consistency(synthetic_table())
    for key in ("eta_vs_tan_phi", "c_vs_eq9", "E_abs_vs_stress_strain", "E_storage_vs_cos_phi"):
        np.testing.assert_allclose(exact[key], 0.0, atol=1e-14)
    T = synthetic_table()
    c = T.c.copy()
    c[1] *= 1.05
    eta = T.eta.copy()
    eta[2] *= 0.9
    bad = mat.table1_consistency(dataclasses.replace(T, c=c, eta=eta))
    np.testing.assert_allclose(bad["c_vs_eq9"], [0.0, 0.05, 1 / 0.9 - 1], atol=1e-14)  # c / (E' eta)
    np.testing.assert_allclose(bad["eta_vs_tan_phi"], [0.0, 0.0, -0.1], atol=1e-14)
    np.testing.assert_allclose(bad["E_abs_vs_stress_strain"], 0.0, atol=1e-14)


TOML = """
source = "test"
[cable]
diameter_mm = 3.0
breaking_load_kn = 5.0
metallic_area_m2 = 4e-6
[quasi_static]
E_iso_gpa = 90.0
E_iso_uncertainty_gpa = 1.5
E_iso_apparent_gpa = 50.9
E_iso_apparent_uncertainty_gpa = 0.5
free_length_mm = 300.0
[dma]
preload_n = 1000.0
area = "metallic"
"""


def toml_row(f, sig_mpa, eps, E_abs_gpa, E1_gpa, phi_deg, eta, c):
    return (
        f"[[dma.rows]]\nfrequency_hz = {f}\nsigma_max_mpa = {sig_mpa}\neps_max = {eps}\n"
        f"E_abs_gpa = {E_abs_gpa}\nE_abs_uncertainty_gpa = 2.0\nE_storage_gpa = {E1_gpa}\n"
        f"E_storage_uncertainty_gpa = 1.0\nphi_deg = {phi_deg}\nphi_uncertainty_deg = 3.0\n"
        f"eta = {eta}\neta_uncertainty = 0.05\nc_pa_s = {c}\n"
    )


def test_load_dma_table_round_trip_in_si_units(tmp_path):
    rows = [
        (0.5, 40.0, 4e-4, 100.0, 99.0, 8.0, 0.14, 4.4e9),
        (4.0, 30.0, 2.5e-4, 120.0, 115.0, 16.0, 0.29, 1.3e9),
    ]
    path = tmp_path / "t.toml"
    path.write_text(TOML + "".join(toml_row(*r) for r in rows))
    T = mat.load_dma_table1(path)
    r = np.array(rows).T
    np.testing.assert_allclose(T.frequency, r[0], rtol=1e-15)
    np.testing.assert_allclose(T.sigma_max, r[1] * 1e6, rtol=1e-15)
    np.testing.assert_allclose(T.eps_max, r[2], rtol=1e-15)
    np.testing.assert_allclose(T.E_abs, r[3] * 1e9, rtol=1e-15)
    np.testing.assert_allclose(T.E_storage, r[4] * 1e9, rtol=1e-15)
    np.testing.assert_allclose(T.phi, np.radians(r[5]), rtol=1e-15)
    np.testing.assert_allclose(T.eta, r[6], rtol=1e-15)
    np.testing.assert_allclose(T.c, r[7], rtol=1e-15)
    np.testing.assert_allclose(T.E_abs_unc, 2e9, rtol=1e-15)
    np.testing.assert_allclose(T.phi_unc, np.radians(3.0), rtol=1e-15)
    got = (T.preload, T.breaking_load, T.diameter, T.iso_free_length)
    assert got == pytest.approx((1000.0, 5e3, 3e-3, 0.3), rel=1e-15)
    assert (T.E_iso, T.E_iso_unc, T.E_iso_apparent) == pytest.approx((90e9, 1.5e9, 50.9e9), rel=1e-15)
    assert T.area_kind == "metallic" and T.metallic_area == 4e-6
    assert not T.frequency.flags.writeable
    path.write_text(TOML + "".join(toml_row(*r) for r in rows[::-1]))  # rows out of order
    with pytest.raises(ValueError, match="increasing frequency"):
        mat.load_dma_table1(path)


# ---------------------------------------------------------------------------------------- interpolation


def test_interpolation_nodes_and_between():
    F_HZ, E1, C = T1.frequency, T1.E_storage, T1.c
    np.testing.assert_allclose(np.asarray(mat.storage_modulus(F_HZ)), E1, rtol=1e-14)
    np.testing.assert_allclose(np.asarray(mat.damping_coefficient(F_HZ)), C, rtol=1e-14)
    mid = np.sqrt(F_HZ[:-1] * F_HZ[1:])  # geometric midpoints: halfway in log10(f)
    np.testing.assert_allclose(np.asarray(mat.storage_modulus(mid)), 0.5 * (E1[:-1] + E1[1:]), rtol=1e-14)
    np.testing.assert_allclose(np.asarray(mat.damping_coefficient(mid)), 0.5 * (C[:-1] + C[1:]), rtol=1e-14)
    fs = np.geomspace(F_HZ[0], F_HZ[-1], 400)
    last = len(F_HZ) - 2
    for vals, y in ((E1, mat.storage_modulus(fs)), (C, mat.damping_coefficient(fs))):
        y = np.asarray(y)
        k = np.clip(np.searchsorted(F_HZ, fs, side="right") - 1, 0, last)
        lo, hi = np.minimum(vals[k], vals[k + 1]), np.maximum(vals[k], vals[k + 1])
        assert np.all((y >= lo * (1 - 1e-14)) & (y <= hi * (1 + 1e-14)))  # stays between its nodes
        same = k[1:] == k[:-1]  # consecutive samples inside one segment follow that segment's trend
        assert np.all((np.sign(np.diff(y)) * np.sign(vals[k + 1] - vals[k])[1:])[same] >= 0)
        # closed form: linear in log10(f) between the neighbouring nodes
        s = (np.log10(fs) - np.log10(F_HZ[k])) / (np.log10(F_HZ[k + 1]) - np.log10(F_HZ[k]))
        np.testing.assert_allclose(y, vals[k] + s * (vals[k + 1] - vals[k]), rtol=1e-12)


def test_out_of_range_frequency():
    lo, hi = T1.frequency[0], T1.frequency[-1]
    for bad in (0.5 * lo, 1.25 * hi, np.array([lo, 1.5 * hi])):
        with pytest.raises(ValueError, match="f:"):
            mat.storage_modulus(bad)
        with pytest.raises(ValueError, match="f:"):
            mat.damping_coefficient(bad)
    with pytest.raises(ValueError, match="f:"):
        mat.storage_modulus(-1.0, extrapolate=True)
    # extrapolation holds the end values
    assert float(mat.storage_modulus(0.1 * lo, extrapolate=True)) == pytest.approx(T1.E_storage[0], rel=1e-14)
    assert float(mat.damping_coefficient(5 * hi, extrapolate=True)) == pytest.approx(T1.c[-1], rel=1e-14)
    assert np.isnan(float(jax.jit(mat.storage_modulus)(2.5 * hi)))  # traced: cannot raise, gives NaN


def test_jit_vmap_grad_on_traced_frequency():
    F_HZ, E1, C = T1.frequency, T1.E_storage, T1.c
    k = 2
    f0, f1 = F_HZ[k], F_HZ[k + 1]
    f = float(np.sqrt(f0 * f1) * 1.1)  # inside segment k, not at its midpoint
    y = jax.jit(mat.storage_modulus)(jnp.asarray(f))
    s = (np.log10(f) - np.log10(f0)) / (np.log10(f1) - np.log10(f0))
    assert float(y) == pytest.approx(E1[k] + s * (E1[k + 1] - E1[k]), rel=1e-13)
    ys = jax.jit(jax.vmap(mat.damping_coefficient))(jnp.asarray(F_HZ))
    np.testing.assert_allclose(np.asarray(ys), C, rtol=1e-14)
    dE = jax.grad(mat.storage_modulus)(jnp.asarray(f))
    expected = (E1[k + 1] - E1[k]) / (np.log10(f1) - np.log10(f0)) / (f * np.log(10.0))  # d/df of log10
    assert float(dE) == pytest.approx(expected, rel=1e-12)
    h = 1e-6 * f  # and a central difference of the interpolant itself
    fd = (float(mat.storage_modulus(f + h)) - float(mat.storage_modulus(f - h))) / (2 * h)
    assert float(dE) == pytest.approx(fd, rel=1e-6)


# ------------------------------------------------------------------------------------------- bad inputs


def _iso(**kw):
    F, x = loading_cycle(102.2e9, 0.09 * BREAK, 0.3 * BREAK)
    args = dict(force=F, elongation=x, breaking_load=BREAK, free_length=L_C, area=A_C) | kw
    return mat.iso12076_modulus(args.pop("force"), args.pop("elongation"), **args)


@pytest.mark.parametrize(
    "kw, name",
    [
        ({"area": -1.0}, "area"),
        ({"free_length": 0.0}, "free_length"),
        ({"breaking_load": np.nan}, "breaking_load"),
        ({"elongation": np.zeros(5)}, "elongation"),
        ({"force": np.array([1.0])}, "force"),
        ({"force": np.linspace(0.0, 2000.0, 6003)}, "force: the maximum force"),  # does not reach 30 %
        ({"lower": 0.4}, "lower"),
    ],
)
def test_iso_bad_inputs(kw, name):
    with pytest.raises(ValueError, match=name):
        _iso(**kw)


def test_iso_non_monotone_loading_and_nonfinite():
    F, x = loading_cycle(102.2e9, 0.09 * BREAK, 0.3 * BREAK)
    F2 = F.copy()
    i = np.searchsorted(F[: F.argmax()], 2000.0)
    F2[i] = F2[i - 2]  # a dip in the force on the used portion
    with pytest.raises(ValueError, match="force: the loading path is not strictly increasing"):
        mat.iso12076_modulus(F2, x, breaking_load=BREAK, free_length=L_C, area=A_C)
    x[3] = np.inf
    with pytest.raises(ValueError, match="elongation"):
        mat.iso12076_modulus(F, x, breaking_load=BREAK, free_length=L_C, area=A_C)


def test_dma_bad_inputs():
    t = np.linspace(0.0, 3.0, 301)
    F = 1500.0 + 100.0 * np.cos(2 * np.pi * t)
    x = 1e-4 * np.cos(2 * np.pi * t - 0.2)
    kw = dict(frequency=1.0, area=A_C, free_length=L_C)
    with pytest.raises(ValueError, match="frequency"):
        mat.identify_dma(t, F, x, **(kw | {"frequency": -1.0}))
    with pytest.raises(ValueError, match="t: the record spans"):
        mat.identify_dma(t[:150], F[:150], x[:150], **kw)
    with pytest.raises(ValueError, match="elongation"):
        mat.identify_dma(t, F, x[:-1], **kw)
    with pytest.raises(ValueError, match="area"):
        mat.identify_dma(t, F, x, **(kw | {"area": 0.0}))
    with pytest.raises(ValueError, match="t: must be strictly increasing"):
        mat.identify_dma(t[::-1], F, x, **kw)
    with pytest.raises(ValueError, match="elongation: phase lag"):  # elongation leading the force
        mat.identify_dma(t, F, 1e-4 * np.cos(2 * np.pi * t + 0.2), **kw)
