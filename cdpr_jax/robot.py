"""The robot as a pytree: exit points, platform, cables, pulleys, winches.

A `Robot` is an `equinox.Module` whose array fields are leaves, so a whole robot can be vmapped (a batch of
moduli, of masses, of anchor positions) and differentiated through. Static fields (names, model choices)
are plain Python values. Validation of user input happens in `cdpr_jax.robot_file`, never here.

Symbols follow the papers: `b_i` exit points of the dynamics paper (Eq. 6) are the universal-joint centres
`A_i` of the accuracy paper when the robot has universal-joint pulleys; `C_i` are the winch exits.
"""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array, Float

AREA_KINDS = ("metallic", "apparent")
PULLEY_KINDS = ("point", "universal")
DEAD_LENGTH_MODELS = ("elastic", "rigid", "none")


class Pulley(eqx.Module):
    """Pulley model shared by all cables of a robot.

    `kind="point"`: the cable leaves the frame at the exit point itself (dynamics paper, Sec. 2.2).
    `kind="universal"`: universal-joint pulley of the accuracy paper (Sec. 2.1, Fig. 1-2) with sheave
    radius `r_p`, lever arm `|h_i|`, weight of the moving parts and their centre of gravity `G_i` in the
    pulley frame (centred at the sheave centre `H_i`, `x` along the lever arm), and the largest pulley
    azimuth `|alpha_i|` (rad) about the vertical, measured from the direction towards the robot's centre.
    """

    kind: str = eqx.field(static=True, default="point")
    radius: Float[Array, ""] = eqx.field(default_factory=lambda: jnp.asarray(0.0), converter=jnp.asarray)
    lever_arm: Float[Array, ""] = eqx.field(default_factory=lambda: jnp.asarray(0.0), converter=jnp.asarray)
    weight: Float[Array, ""] = eqx.field(default_factory=lambda: jnp.asarray(0.0), converter=jnp.asarray)
    cog: Float[Array, "3"] = eqx.field(default_factory=lambda: jnp.zeros(3), converter=jnp.asarray)
    alpha_max: Float[Array, ""] = eqx.field(
        default_factory=lambda: jnp.asarray(jnp.pi), converter=jnp.asarray
    )


class Robot(eqx.Module):
    """A point-mass cable-driven parallel robot with `m` cables.

    Array fields (leaves) are float64 and carry one value per cable where the shape says `m`.
    `E` is Young's modulus on the area `area`, whose meaning (`metallic` A_c of ISO 12076, or `apparent`
    S_c = pi d^2 / 4) is `area_kind`: the product `E * area` is what the tension laws use, and it is the
    same physical stiffness whichever convention is used, provided both come from the same identification
    (dynamics paper, Sec. 3.1).
    """

    exits: Float[Array, "m 3"]
    mass: Float[Array, ""]
    g: Float[Array, ""]
    E: Float[Array, " m"]
    area: Float[Array, " m"]
    linear_mass: Float[Array, " m"]
    breaking_load: Float[Array, " m"]
    tension_min: Float[Array, " m"]
    tension_max: Float[Array, " m"]
    damping: Float[Array, " m"]
    winch_exits: Float[Array, "m 3"]
    frame_min: Float[Array, "3"]
    frame_max: Float[Array, "3"]
    pulley: Pulley
    name: str = eqx.field(static=True, default="robot")
    area_kind: str = eqx.field(static=True, default="metallic")
    dead_length: str = eqx.field(static=True, default="none")

    @property
    def n_cables(self) -> int:
        return self.exits.shape[-2]

    @property
    def gravity(self) -> Float[Array, "3"]:
        """Gravity acceleration vector `g u` with `u = -z` (dynamics paper, Eq. 5)."""
        return jnp.array([0.0, 0.0, -1.0]) * self.g

    @property
    def weight(self) -> Float[Array, "3"]:
        """Platform weight `w = m g u`."""
        return self.mass * self.gravity

    @property
    def EA(self) -> Float[Array, " m"]:
        """Axial rigidity `E S` of each cable (N)."""
        return self.E * self.area

    def with_modulus(self, E) -> Robot:
        """The same robot with Young's modulus `E` (scalar or one per cable)."""
        E = jnp.broadcast_to(jnp.asarray(E, dtype=float), self.E.shape)
        return eqx.tree_at(lambda r: r.E, self, E)

    def with_damping(self, c) -> Robot:
        """The same robot with Kelvin-Voigt damping coefficient `c` in Pa.s (dyn. Eq. 9-12)."""
        c = jnp.broadcast_to(jnp.asarray(c, dtype=float), self.damping.shape)
        return eqx.tree_at(lambda r: r.damping, self, c)
