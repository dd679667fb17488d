"""One pose's workspace tests and quality metrics, for the straight and for the sagging cables (beyond the
papers; the workspace kinds of CASPR and WireX on the accuracy paper's models).

- `straight_terms(robot, inv, ...)`: at the rigid inverse model's pose `inv` (acc. Sec. 2.1), the straight,
  massless cables (`structure.straight_structure`);
- `sagging_terms(robot, d, lengths, ...)`: at the direct geometrico-catenary model's equilibrium `d` for the
  commanded `lengths` (acc. Sec. 2.2), the sagging cables (`structure.sagging_structure`), and the full
  model's stiffness and lowest natural frequency (`stiffness.stiffness`).

Each gives the capacity margin of the weight alone (the static workspace: some tensions in the window hold
the platform) and of the external wrenches (the wrench-feasible workspace), the wrench-closure margin
(fully constrained robots), the tension factor of the model's own tensions, the condition number of the
structure matrix (`statics.wrench`), and with `interference` settings the cable-cable and cable-platform
margins on the model's cable shapes (chords or catenaries, `statics.interference`). Margins are in
newtons (moments over the length `rho`, `wrench.wrench_scale`), the interference margins in metres.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from ..model.robot import Robot
from . import wrench as wr
from .equilibrium import DirectGeometry, InverseGeometry
from .interference import InterferenceSettings, interference
from .stiffness import stiffness
from .structure import Structure, sagging_structure, straight_structure


class TermSettings(eqx.Module):
    """What `straight_terms` and `sagging_terms` compute beyond the wrench tests (static: one program per
    setting): `interference`, an `InterferenceSettings` or None (no interference check)."""

    interference: InterferenceSettings | None = eqx.field(static=True, default=None)


NO_INTERFERENCE = TermSettings()
"""The default `TermSettings`: the wrench tests and metrics, no interference check."""


class PoseTerms(eqx.Module):
    """One pose's tests for one cable model (see the module docstring). Margins are NaN / False where the
    model has no solution at the pose (an unconverged direct solve)."""

    gravity_margin: Float[Array, ""]  # N: capacity margin of the weight alone (>= 0: statically feasible)
    gravity_feasible: Bool[Array, ""]
    wrench_margin: Float[Array, ""]  # N: capacity margin over the external wrenches' vertices
    wrench_feasible: Bool[Array, ""]
    closure_margin: Float[Array, ""]  # in [0, 1]: > 0 where the cables positively span the wrench space
    closed: Bool[Array, ""]
    condition: Float[Array, ""]  # 2-norm condition number of the scaled structure matrix
    tension_factor: Float[Array, ""]  # min tau / max tau of the model's tensions
    cable_margin: Float[Array, ""]  # m: cable-cable clearance (inf without the interference check)
    platform_margin: Float[Array, ""]  # m: cable-platform clearance
    interference_free: Bool[Array, ""]
    stiffness_eigenvalues: Float[Array, " k"]  # N/m, ascending (NaN for the straight cables)
    least_stiff: Float[Array, " k"]  # unit direction of the smallest (scaled coordinates)
    frequency_hz: Float[Array, ""]  # lowest natural frequency (NaN for the straight cables)


def _wrench_terms(s: Structure, tau, ok, wrenches, scale) -> dict:
    grav = wr.capacity_margin(s.W, s.f, s.lo, s.hi, None, scale)
    ext = wr.capacity_margin(s.W, s.f, s.lo, s.hi, wrenches, scale)
    clo = wr.wrench_closure(s.W, scale)
    nan = jnp.where(ok, 0.0, jnp.nan)
    return dict(
        gravity_margin=grav.margin + nan, gravity_feasible=grav.feasible & ok,
        wrench_margin=ext.margin + nan, wrench_feasible=ext.feasible & ok,
        closure_margin=clo.margin + nan, closed=clo.closed & ok,
        condition=wr.structure_condition(s.W, scale) + nan,
        tension_factor=wr.tension_factor(tau) + nan,
    )


def _interference_terms(robot, geometry, settings: TermSettings) -> dict:
    if settings.interference is None:
        inf = jnp.asarray(jnp.inf)
        return dict(cable_margin=inf, platform_margin=inf, interference_free=jnp.asarray(True))
    it = interference(robot, geometry, settings.interference)
    return dict(cable_margin=it.cable_margin, platform_margin=it.platform_margin, interference_free=it.free)


def straight_terms(
    robot: Robot, inv: InverseGeometry, wrenches: Float[Array, "v n"], scale: Float[Array, " n"],
    settings: TermSettings = NO_INTERFERENCE,
) -> PoseTerms:
    """The straight cables' tests at the inverse model's pose `inv` (module docstring); `wrenches` (v, n)
    the external wrenches on the platform (the vertices of a box or a list), `scale` (n,) the wrench
    scale (`wrench.wrench_scale`)."""
    k = robot.pose_size
    s = straight_structure(robot, inv)
    nan = jnp.full(k, jnp.nan)
    return PoseTerms(
        **_wrench_terms(s, inv.tension, inv.converged, wrenches, scale),
        **_interference_terms(robot, inv, settings),
        stiffness_eigenvalues=nan, least_stiff=nan, frequency_hz=jnp.asarray(jnp.nan),
    )


def sagging_terms(
    robot: Robot, d: DirectGeometry, lengths: Float[Array, " m"], wrenches: Float[Array, "v n"],
    scale: Float[Array, " n"], rho, settings: TermSettings = NO_INTERFERENCE,
) -> PoseTerms:
    """The sagging cables' tests and the full model's stiffness at the direct model's equilibrium `d` for
    the commanded `lengths` (module docstring); `rho` (m) the length of the stiffness' eigenvalues
    (`stiffness.stiffness`)."""
    s = sagging_structure(robot, d)
    K = stiffness(robot, d, lengths, rho)
    return PoseTerms(
        **_wrench_terms(s, d.tension, d.converged, wrenches, scale),
        **_interference_terms(robot, d, settings),
        stiffness_eigenvalues=K.eigenvalues, least_stiff=K.least_stiff, frequency_hz=K.frequency_hz,
    )
