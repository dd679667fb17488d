"""Tension laws (dyn. Eq. 1, 3, 12) against hand-derived values and their limit cases."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cdpr_jax  # noqa: F401  (float64 on)
from cdpr_jax.cable.tension import (
    LAWS,
    CableState,
    Hencky,
    HenckyKelvinVoigt,
    LinearCurrent,
    LinearFrozen,
    law_name,
    make_law,
)

# A hand-made state of three taut cables: one stretched, one shorter than l_ref (held by T0), one moving.
L = [10.1, 20.15, 30.3]
L_DOT = [0.02, -0.01, 0.3]
L_REF = [10.0, 20.2, 30.0]
L_REF_DOT = [-0.05, 0.0, 0.1]
L0 = [10.05, 20.1, 30.1]
T0 = [1000.0, 2500.0, 800.0]
EA = [7.0e5, 7.3e5, 6.9e5]
CA = [1.5e4, 1.4e4, 1.6e4]


def state(l=L, l_dot=L_DOT, l_ref=L_REF, l_ref_dot=L_REF_DOT, l0=L0, T0=T0, EA=EA, cA=CA):
    a = lambda x: jnp.asarray(x, dtype=float)  # noqa: E731
    return CableState(a(l), a(l_dot), a(l_ref), a(l_ref_dot), a(l0), a(T0), a(EA), a(cA))


def hand(law):
    """The same laws written out with `math`, cable by cable (`ln(l / l_ref)` as `log1p((l - l_ref) / l_ref)`:
    `math.log(l / l_ref)` rounds `l / l_ref` first, 1e-14 off in the strain)."""
    out = []
    for l, ld, lr, lrd, l0, t0, ea, ca in zip(L, L_DOT, L_REF, L_REF_DOT, L0, T0, EA, CA, strict=True):
        if law == "linear-frozen":
            out.append(t0 + ea / l0 * (l - lr))
        elif law == "linear-current":
            out.append(t0 + ea / l * (l - lr))
        elif law == "log":
            out.append(t0 + ea * math.log1p((l - lr) / lr))
        elif law == "log-damped":
            out.append(t0 + ea * math.log1p((l - lr) / lr) + ca * (ld / l - lrd / lr))
    return np.array(out)


@pytest.mark.parametrize(
    "cls,name", [(LinearFrozen, "linear-frozen"), (LinearCurrent, "linear-current"), (Hencky, "log"),
                 (HenckyKelvinVoigt, "log-damped")],
)
def test_laws_match_hand_values(cls, name):
    s = state()
    np.testing.assert_allclose(np.asarray(cls()(s)), hand(name), rtol=1e-14)
    law = make_law(name)
    assert type(law) is cls and law_name(law) == name
    np.testing.assert_allclose(np.asarray(law(s)), hand(name), rtol=1e-14)


def test_state_derived_quantities():
    s = state()
    np.testing.assert_allclose(np.asarray(s.elongation), np.subtract(L, L_REF), rtol=1e-14)
    exact = np.log1p(np.subtract(L, L_REF) / L_REF)  # l - l_ref is exact here
    np.testing.assert_allclose(np.asarray(s.hencky_strain), exact, rtol=1e-14)
    # the Hencky strain rate is d/dt ln(l/l_ref) along l(t) = l + t l_dot, l_ref(t) = l_ref + t l_ref_dot
    def path(t):
        a = jnp.asarray
        return jnp.log((a(L) + t * a(L_DOT)) / (a(L_REF) + t * a(L_REF_DOT)))

    rate = jax.jvp(path, (0.0,), (1.0,))[1]
    np.testing.assert_allclose(np.asarray(s.hencky_strain_rate), np.asarray(rate), rtol=1e-13)


@pytest.mark.parametrize("name", sorted(LAWS))
def test_unilateral_clipping(name):
    # a large slack (l well below l_ref) gives a negative bilateral tension in every law
    s = state(l=[9.0, 19.0, 29.0], l_dot=[0.0, 0.0, 0.0], l_ref_dot=[0.0, 0.0, 0.0])
    bil = np.asarray(make_law(name).bilateral(s))
    assert np.all(bil < 0)
    np.testing.assert_array_equal(np.asarray(make_law(name)(s)), bil)  # bilateral by default
    np.testing.assert_array_equal(np.asarray(make_law(name, unilateral=True)(s)), np.zeros(3))
    # taut cables are not touched by the unilateral option
    s = state()
    assert np.all(np.asarray(make_law(name)(s)) > 0)
    T, T_uni = make_law(name)(s), make_law(name, unilateral=True)(s)
    np.testing.assert_array_equal(np.asarray(T_uni), np.asarray(T))
    # mixed: only the slack cable is clipped
    s = state(l=[9.0, 20.5, 30.3])
    T = np.asarray(make_law(name, unilateral=True)(s))
    assert T[0] == 0.0 and T[1] > 0 and T[2] > 0


def test_make_law_unknown_raises():
    with pytest.raises(ValueError, match="unknown tension law"):
        make_law("hooke")
    with pytest.raises(ValueError):
        make_law("")


@pytest.mark.parametrize("linear", ["linear-frozen", "linear-current"])
@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_linear_and_log_agree_to_first_order(linear, sign):
    """With no reeling (l_ref = l0) and l = l0 (1 + eps):
    frozen  eps - ln(1+eps) = +eps^2/2 + O(eps^3), current eps/(1+eps) - ln(1+eps) = -eps^2/2 + O(eps^3).
    So (T_lin - T_log) / (E S eps) -> 0 linearly in eps, and (T_lin - T_log) / (E S eps^2) -> +-1/2."""
    l0, ea = 50.0, 7.3e5
    expected = 0.5 if linear == "linear-frozen" else -0.5
    ratios = []
    for eps in sign * np.array([1e-2, 1e-3, 1e-4, 1e-5]):
        s = state(l=[l0 * (1 + eps)], l_dot=[0.0], l_ref=[l0], l_ref_dot=[0.0], l0=[l0], T0=[0.0], EA=[ea],
                  cA=[0.0])
        diff = float(make_law(linear)(s)[0] - make_law("log")(s)[0])
        ratios.append(diff / (ea * eps))
        # second-order coefficient; the next terms are -eps/3 (frozen) and +2 eps/3 (current)
        assert diff / (ea * eps**2) == pytest.approx(expected, abs=1.0 * abs(eps))
    ratios = np.abs(ratios)
    # first-order agreement: each decade of strain divides the ratio by ~10
    np.testing.assert_allclose(ratios[:-1] / ratios[1:], 10.0, rtol=2e-2)
    assert ratios[-1] < 1e-5


def test_damping_acts_on_hencky_rate_only():
    law_d, law_e = HenckyKelvinVoigt(), Hencky()
    # reeling at constant strain: l = lam l_ref, l_dot = lam l_ref_dot, so l_dot/l = l_ref_dot/l_ref
    lam = 1.002
    l_ref = np.array([40.0, 60.0, 80.0])
    l_ref_dot = np.array([-1.0, 0.5, 2.0])  # fast reeling
    s = state(l=lam * l_ref, l_dot=lam * l_ref_dot, l_ref=l_ref, l_ref_dot=l_ref_dot)
    np.testing.assert_allclose(np.asarray(s.hencky_strain_rate), 0.0, atol=1e-16)
    np.testing.assert_allclose(np.asarray(law_d(s)), np.asarray(law_e(s)), rtol=1e-15)
    # winch reels but the geometric length is held: the strain rate is -l_ref_dot / l_ref, and it is damped
    s = state(l=lam * l_ref, l_dot=[0.0, 0.0, 0.0], l_ref=l_ref, l_ref_dot=l_ref_dot)
    np.testing.assert_allclose(np.asarray(law_d(s) - law_e(s)), -np.asarray(CA) * l_ref_dot / l_ref,
                               rtol=1e-12)
    # and with no reeling the damping force is c S l_dot / l
    s = state(l_ref_dot=[0.0, 0.0, 0.0])
    np.testing.assert_allclose(np.asarray(law_d(s) - law_e(s)), np.multiply(CA, L_DOT) / np.asarray(L),
                               rtol=1e-12)
