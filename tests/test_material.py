"""Tests of `cdpr_jax.cable.material` against independent references: synthetic signals built from known
moduli, and Table 1 of Baklouti et al. 2017 transcribed here by hand from the paper."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cdpr_jax.cable import material as mat

A_C = 7.1675e-6  # metallic area of the 4 mm Carl Stahl 1692 cable [m^2]
BREAK = 10.29e3  # breaking load [N]
L_C = 0.35  # free length of the ISO test [m]

# Table 1 as printed: f [Hz], sigma_max [MPa], eps_max, |E*| [GPa], E' [GPa], phi [deg], eta, c [Pa.s]
PAPER = np.array(
    [
        [0.1, 69.731, 5.7439e-4, 121.4, 120.5, 6.8, 0.12, 22.8e9],
        [1.0, 67.136, 4.8474e-4, 138.5, 137.3, 7.5, 0.13, 2.87e9],
        [2.0, 62.379, 4.5499e-4, 137.1, 134.8, 11.0, 0.19, 2.08e9],
        [5.0, 58.654, 4.3159e-4, 135.9, 131.0, 14.1, 0.25, 1.04e9],
        [10.0, 41.618, 3.0490e-4, 136.5, 130.1, 17.6, 0.31, 0.65e9],
        [20.0, 24.025, 1.7447e-4, 137.7, 126.2, 23.5, 0.43, 0.44e9],
    ]
)
F_HZ, SIG, EPS, EABS, E1, PHI_DEG, ETA, C = PAPER.T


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


def test_area_conversion_paper_values():
    S_app = np.pi * 0.004**2 / 4
    assert mat.apparent_area(0.004) == pytest.approx(S_app, rel=1e-14)
    assert mat.convert_modulus(102.2e9, A_C, mat.apparent_area(0.004)) == pytest.approx(58.2e9, rel=0.01)
    # round trip and E*S invariance
    E_app = mat.convert_modulus(102.2e9, A_C, S_app)
    assert E_app * S_app == pytest.approx(102.2e9 * A_C, rel=1e-14)
    # 1 x 0.5 mm + 6 x 0.3 mm wires
    expected = np.pi / 4 * (0.5e-3**2 + 6 * 0.3e-3**2)
    assert mat.metallic_area([0.5e-3, 0.3e-3], [1, 6]) == pytest.approx(expected, rel=1e-14)


@pytest.mark.parametrize("row", range(6))
def test_dma_identification_recovers_known_modulus_and_damping(row):
    f, E1_true, eta_true = F_HZ[row], E1[row] * 1e9, ETA[row]
    phi = np.arctan(eta_true)
    E_abs = E1_true / np.cos(phi)
    F_amp = SIG[row] * 1e6 * A_C
    x_amp = F_amp / A_C / E_abs * L_C
    rng = np.random.default_rng(10 + row)
    t = np.linspace(0.0, 5.0 / f, 1001) + 0.123 / f  # 5 periods, arbitrary phase origin
    w = 2 * np.pi * f
    F = 1500.0 + F_amp * np.cos(w * t) + 0.01 * F_amp * rng.standard_normal(t.size)
    x = 1.5e-3 + 2e-2 * x_amp * (t - t[0]) * f + x_amp * np.cos(w * t - phi)  # static part + creep drift
    x = x + 0.01 * x_amp * rng.standard_normal(t.size)
    r = mat.identify_dma(t, F, x, frequency=f, area=A_C, free_length=L_C)
    assert r.E_storage == pytest.approx(E1_true, rel=0.01)
    assert r.eta == pytest.approx(eta_true, rel=0.02)
    assert r.c == pytest.approx(E1_true * eta_true / w, rel=0.02)
    assert r.force_amplitude == pytest.approx(F_amp, rel=0.01)
    assert r.sigma_max == pytest.approx(SIG[row] * 1e6, rel=0.01)
    assert r.E_abs == pytest.approx(E_abs, rel=0.01)
    assert r.E_loss == pytest.approx(E1_true * eta_true, rel=0.02)


def test_table_loaded_matches_paper():
    T = mat.DMA_TABLE1
    np.testing.assert_allclose(T.frequency, F_HZ, rtol=1e-15)
    np.testing.assert_allclose(T.sigma_max, SIG * 1e6, rtol=1e-15)
    np.testing.assert_allclose(T.eps_max, EPS, rtol=1e-15)
    np.testing.assert_allclose(T.E_abs, EABS * 1e9, rtol=1e-15)
    np.testing.assert_allclose(T.E_storage, E1 * 1e9, rtol=1e-15)
    np.testing.assert_allclose(T.phi, np.radians(PHI_DEG), rtol=1e-15)
    np.testing.assert_allclose(T.eta, ETA, rtol=1e-15)
    np.testing.assert_allclose(T.c, C, rtol=1e-15)
    assert (T.preload, T.breaking_load, T.E_iso, T.E_iso_apparent) == (1500.0, 10290.0, 102.2e9, 58.2e9)
    assert T.area_kind == "metallic"


def test_table1_self_consistency():
    # Every printed row satisfies Eq. 8 and Eq. 9 within 3 % (largest: eta vs tan(phi) 2.3 % at 2 and
    # 10 Hz, c vs Eq. 9 2.1 % at 2 Hz): no outlier row. |E*| = sigma/eps and E' = |E*| cos(phi) hold
    # within 1 %.
    assert np.all(np.abs(ETA / np.tan(np.radians(PHI_DEG)) - 1) < 0.03)
    assert np.all(np.abs(C / (E1 * 1e9 * ETA / (2 * np.pi * F_HZ)) - 1) < 0.03)
    assert np.all(np.abs(EABS * 1e9 / (SIG * 1e6 / EPS) - 1) < 1e-3)
    assert np.all(np.abs(E1 / (EABS * np.cos(np.radians(PHI_DEG))) - 1) < 0.01)
    rep = mat.table1_consistency()
    np.testing.assert_allclose(rep["eta_vs_tan_phi"], ETA / np.tan(np.radians(PHI_DEG)) - 1, atol=1e-12)
    np.testing.assert_allclose(rep["c_vs_eq9"], C / (E1 * 1e9 * ETA / (2 * np.pi * F_HZ)) - 1, atol=1e-12)
    np.testing.assert_allclose(rep["E_storage_vs_cos_phi"], E1 / (EABS * np.cos(np.radians(PHI_DEG))) - 1)


def test_interpolation_nodes_and_between():
    np.testing.assert_allclose(np.asarray(mat.storage_modulus(F_HZ)), E1 * 1e9, rtol=1e-14)
    np.testing.assert_allclose(np.asarray(mat.damping_coefficient(F_HZ)), C, rtol=1e-14)
    mid = np.sqrt(F_HZ[:-1] * F_HZ[1:])  # geometric midpoints: halfway in log10(f)
    np.testing.assert_allclose(np.asarray(mat.storage_modulus(mid)), 0.5e9 * (E1[:-1] + E1[1:]), rtol=1e-14)
    np.testing.assert_allclose(np.asarray(mat.damping_coefficient(mid)), 0.5 * (C[:-1] + C[1:]), rtol=1e-14)
    fs = np.geomspace(0.1, 20.0, 400)
    for vals, y in ((E1 * 1e9, mat.storage_modulus(fs)), (C, mat.damping_coefficient(fs))):
        y = np.asarray(y)
        k = np.clip(np.searchsorted(F_HZ, fs, side="right") - 1, 0, 4)
        lo, hi = np.minimum(vals[k], vals[k + 1]), np.maximum(vals[k], vals[k + 1])
        assert np.all((y >= lo * (1 - 1e-14)) & (y <= hi * (1 + 1e-14)))  # stays between its nodes
        same = k[1:] == k[:-1]  # consecutive samples inside one segment follow that segment's trend
        assert np.all((np.sign(np.diff(y)) * np.sign(vals[k + 1] - vals[k])[1:])[same] >= 0)


def test_out_of_range_frequency():
    for bad in (0.05, 25.0, np.array([1.0, 30.0])):
        with pytest.raises(ValueError, match="f:"):
            mat.storage_modulus(bad)
        with pytest.raises(ValueError, match="f:"):
            mat.damping_coefficient(bad)
    with pytest.raises(ValueError, match="f:"):
        mat.storage_modulus(-1.0, extrapolate=True)
    assert float(mat.storage_modulus(0.01, extrapolate=True)) == pytest.approx(120.5e9)
    assert float(mat.damping_coefficient(100.0, extrapolate=True)) == pytest.approx(0.44e9)
    assert np.isnan(float(jax.jit(mat.storage_modulus)(50.0)))  # traced: cannot raise, gives NaN


def test_jit_vmap_grad_on_traced_frequency():
    f = jnp.asarray(3.0)
    y = jax.jit(mat.storage_modulus)(f)
    s = (np.log10(3.0) - np.log10(2.0)) / (np.log10(5.0) - np.log10(2.0))
    assert float(y) == pytest.approx((134.8 + s * (131.0 - 134.8)) * 1e9, rel=1e-13)
    ys = jax.jit(jax.vmap(mat.damping_coefficient))(jnp.asarray(F_HZ))
    np.testing.assert_allclose(np.asarray(ys), C, rtol=1e-14)
    dE = jax.grad(mat.storage_modulus)(f)
    expected = (131.0 - 134.8) * 1e9 / (np.log10(5.0) - np.log10(2.0)) / (3.0 * np.log(10.0))
    assert float(dE) == pytest.approx(expected, rel=1e-12)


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
