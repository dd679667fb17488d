"""Cable tension laws of the dynamics paper (Baklouti et al. 2017, Eq. 1, 3 and 12).

Every law is a small `equinox.Module` called as `law(state) -> T` on a `CableState` of per-cable arrays:

- `LinearFrozen`   Eq. 1 with the stiffness frozen at the initial length, `T = T0 + (E S / l0) r`.
  This is the paper's "linear spring with constant stiffness k".
- `LinearCurrent`  Eq. 1 with the current stiffness `k(t) = E S / l(t)`, `T = T0 + (E S / l) r`.
- `Hencky`         Eq. 3, `T = T0 + E S ln(l / l_ref)`: Hencky (logarithmic) strain of the geometric length
  `l` over the commanded (unstretched) length `l_ref`; with no reeling `l_ref = l0` as in the paper.
- `HenckyKelvinVoigt` Eq. 12 (the extracted text lost a dot):
  `T = T0 + E' S ln(l / l_ref) + c S d/dt ln(l / l_ref)`, Kelvin-Voigt damping on the Hencky strain rate
  `l'/l - l_ref'/l_ref`, so reeling at constant strain is not damped.

Here `r = l - l_ref` is the elongation (dyn. Eq. 4 with `l_ref = l0 - integral(V)`). `unilateral=True`
applies `T = max(T, 0)` (a cable cannot push); slackness is reported by the dynamics outputs.

The Hencky strain `ln(l / l_ref)` is `log_ratio`: near `l = l_ref` (every strain a cable survives) the
odd series `2 atanh(u)`, `u = (l - l_ref) / (l + l_ref)`, which is one division and a short polynomial
instead of the library `log` (a scalar libm call on a CPU, most of the dynamics' right-hand side), and
more accurate too (`l - l_ref` is exact, where `l / l_ref` rounds before the log); outside the series'
range the library log.
"""

from __future__ import annotations

import functools
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

LOG_SERIES_MAX = 0.02
"""`|u| = |l - l_ref| / (l + l_ref)` up to which `log_ratio` uses its series (strains up to ~4 %): the first
omitted term, `2 u^11 / 11`, is below `2e-18 |2 u|` there."""


def log_series(u: Float[Array, "..."]) -> Float[Array, "..."]:
    """`2 atanh(u) = 2 (u + u^3/3 + u^5/5 + u^7/7 + u^9/9)`, to 1e-17 relative for `|u| <= LOG_SERIES_MAX`."""
    u2 = u * u
    return 2.0 * u * (1.0 + u2 * (1.0 / 3.0 + u2 * (1.0 / 5.0 + u2 * (1.0 / 7.0 + u2 * (1.0 / 9.0)))))


# one compiled program for a concrete call, not one per operation
@functools.partial(jax.jit, static_argnames="mode")
def log_ratio(a: Float[Array, "..."], b: Float[Array, "..."], mode: str = "auto") -> Float[Array, "..."]:
    """`ln(a / b)` for positive `a`, `b`: `log_series((a - b) / (a + b))` where the series is valid, the
    library `jnp.log(a / b)` elsewhere. `mode="auto"`: the series alone when every element lies in its
    range (a `lax.cond` on the whole array, so that the library log is not evaluated then), else
    elementwise; `"mixed"`: elementwise (both evaluated); `"series"`: the series alone (the caller has
    checked `log_series_valid`)."""
    u = (a - b) / (a + b)
    if mode == "series":
        return log_series(u)
    near = jnp.abs(u) <= LOG_SERIES_MAX

    def mixed(u):
        return jnp.where(near, log_series(u), jnp.log(a / b))

    if mode == "mixed":
        return mixed(u)
    return jax.lax.cond(jnp.all(near), log_series, mixed, u)


def log_series_valid(a: Float[Array, "..."], b: Float[Array, "..."]) -> Bool[Array, ""]:
    """Whether `log_ratio(a, b, "series")` holds for every element: `|a - b| <= LOG_SERIES_MAX (a + b)`."""
    return jnp.all(jnp.abs(a - b) <= LOG_SERIES_MAX * (a + b))


class CableState(eqx.Module):
    """What a tension law sees of each cable at one instant (all shapes `(m,)`)."""

    l: Float[Array, " m"]  # geometric length |p - b_i|
    l_dot: Float[Array, " m"]  # its rate
    l_ref: Float[Array, " m"]  # commanded unstretched length l0 - integral(V)
    l_ref_dot: Float[Array, " m"]  # its rate, -V
    l0: Float[Array, " m"]  # length at the initial static equilibrium
    T0: Float[Array, " m"]  # tension at the initial static equilibrium
    EA: Float[Array, " m"]  # E S
    cA: Float[Array, " m"]  # c S (N.s), damping coefficient times area
    log_mode: str = eqx.field(static=True, default="auto", kw_only=True)  # how `hencky_strain` is computed

    @property
    def elongation(self) -> Float[Array, " m"]:
        return self.l - self.l_ref

    @property
    def hencky_strain(self) -> Float[Array, " m"]:
        return log_ratio(self.l, self.l_ref, self.log_mode)

    @property
    def hencky_strain_rate(self) -> Float[Array, " m"]:
        return self.l_dot / self.l - self.l_ref_dot / self.l_ref


class TensionLaw(eqx.Module):
    """Base class: subclasses implement `bilateral(state)`; `__call__` applies the unilateral option."""

    unilateral: bool = eqx.field(static=True, default=False, kw_only=True)
    uses_log: ClassVar[bool] = False  # the law reads `hencky_strain` (then batched callers check the range)

    def bilateral(self, s: CableState) -> Float[Array, " m"]:
        raise NotImplementedError

    def __call__(self, s: CableState) -> Float[Array, " m"]:
        T = self.bilateral(s)
        return jnp.maximum(T, 0.0) if self.unilateral else T


class LinearFrozen(TensionLaw):
    """Dyn. Eq. 1 with `k = E S / l0` frozen at the initial static equilibrium."""

    def bilateral(self, s: CableState) -> Float[Array, " m"]:
        return s.T0 + s.EA / s.l0 * s.elongation


class LinearCurrent(TensionLaw):
    """Dyn. Eq. 1 with the current stiffness `k(t) = E S / l(t)`."""

    def bilateral(self, s: CableState) -> Float[Array, " m"]:
        return s.T0 + s.EA / s.l * s.elongation


class Hencky(TensionLaw):
    """Dyn. Eq. 3: `T = T0 + E S ln(l / l_ref)`."""

    uses_log: ClassVar[bool] = True

    def bilateral(self, s: CableState) -> Float[Array, " m"]:
        return s.T0 + s.EA * s.hencky_strain


class HenckyKelvinVoigt(TensionLaw):
    """Dyn. Eq. 10-12: Hencky elasticity plus Kelvin-Voigt damping `c S d/dt ln(l / l_ref)`."""

    uses_log: ClassVar[bool] = True

    def bilateral(self, s: CableState) -> Float[Array, " m"]:
        return s.T0 + s.EA * s.hencky_strain + s.cA * s.hencky_strain_rate


LAWS: dict[str, type[TensionLaw]] = {
    "linear-frozen": LinearFrozen,
    "linear-current": LinearCurrent,
    "log": Hencky,
    "log-damped": HenckyKelvinVoigt,
}


def make_law(name: str, *, unilateral: bool = False) -> TensionLaw:
    """Tension law by its CLI name.

    Parameters:

    - `name`: `linear-frozen` (`LinearFrozen`), `linear-current` (`LinearCurrent`), `log` (`Hencky`) or
      `log-damped` (`HenckyKelvinVoigt`); another name raises `ValueError`.
    - `unilateral`: clip the tension at 0 (a cable cannot push; default False, the bilateral law).

    Returns:

    - `TensionLaw`: the law, a callable `CableState -> tensions (m,), N`."""
    try:
        return LAWS[name](unilateral=unilateral)
    except KeyError:
        raise ValueError(f"unknown tension law {name!r}; expected one of {sorted(LAWS)}") from None


def law_name(law: TensionLaw) -> str:
    return {v: k for k, v in LAWS.items()}[type(law)]
