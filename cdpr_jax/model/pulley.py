"""Universal-joint pulley geometry in the cable plane (accuracy paper, Sec. 2.1.2, Eq. 2-6 and 11-13).

This file owns the planar geometry of one pulley: the cable plane through `A_i` and `P` (azimuth
`alpha_i`), the lever arm `h_i` at elevation `beta_i`, the tangency points `K_i` (entry) and `D_i` (exit)
for a given cable direction (Eq. 2), the wrap angle `gamma_i - theta_i` (Eq. 11), the moment balance about
`A_i` with the pulley's own weight (Eq. 6) and its closed-form solution for `beta_i`, and the forces
`f_c` (Eq. 4) and `f_p` (Eq. 5). The conventions are written out in `docs/statics-model.md`:
in-plane points are `(rho, z)` relative to `A_i`, the cable runs `C -> K -> (clockwise over the sheave)
-> D -> P`, and a contact point with travel direction `t` is `H + r (-t_z, t_rho)`.

All functions are pure and act on one cable; `jax.vmap` them over cables and poses.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from .robot import Robot

_V2 = Float[Array, "2"]
_S = Float[Array, ""]


def cross2(a: _V2, b: _V2) -> _S:
    """2-D cross product `a_rho b_z - a_z b_rho` (moment about the pulley's `y` axis)."""
    return a[0] * b[1] - a[1] * b[0]


def cable_plane(A: Float[Array, "3"], p: Float[Array, "3"]) -> tuple[_V2, Float[Array, "3"]]:
    """`(P in the plane, e_rho)`: `P = (|P_xy - A_xy|, z_P - z_A)` and the plane's horizontal unit vector."""
    dx, dy = p[0] - A[0], p[1] - A[1]
    rho = jnp.sqrt(dx * dx + dy * dy)
    rho_s = jnp.where(rho > 0, rho, 1.0)
    e_rho = jnp.stack([dx / rho_s, dy / rho_s, jnp.zeros_like(dx)])
    return jnp.stack([rho, p[2] - A[2]]), e_rho


def to_base(v: _V2, e_rho: Float[Array, "3"]) -> Float[Array, "3"]:
    """In-plane vector `(v_rho, v_z)` in the base frame."""
    return v[0] * e_rho + v[1] * jnp.array([0.0, 0.0, 1.0])


def zero_directions(robot: Robot) -> Float[Array, "m 2"]:
    """Each pulley's `alpha = 0` direction: horizontal, from `A_i` towards the centroid of the `A_j`."""
    A = robot.exits[:, :2]
    d = jnp.mean(A, axis=0) - A
    n = jnp.linalg.norm(d, axis=-1, keepdims=True)
    return jnp.where(n > 0, d / jnp.where(n > 0, n, 1.0), jnp.array([1.0, 0.0]))


def azimuth(zero: Float[Array, "2"], e_rho: Float[Array, "3"]) -> _S:
    """`alpha_i`: signed angle about `z_b` from the pulley's zero direction to the cable plane."""
    return jnp.arctan2(zero[0] * e_rho[1] - zero[1] * e_rho[0], zero[0] * e_rho[0] + zero[1] * e_rho[1])


def lever(beta: _S, lever_arm: _S) -> tuple[_V2, _V2, _V2]:
    """`(H, x_pul, z_pul)`: sheave centre `H = |h| (cos beta, sin beta)` and the pulley frame axes."""
    c, s = jnp.cos(beta), jnp.sin(beta)
    x = jnp.stack([c, s])
    return lever_arm * x, x, jnp.stack([-s, c])


def centre_of_gravity(beta: _S, lever_arm: _S, cog: Float[Array, "3"]) -> _V2:
    """`G = H + c_x x_pul + c_z z_pul` (the pulley frame is centred at `H`)."""
    H, x, z = lever(beta, lever_arm)
    return H + cog[0] * x + cog[2] * z


def contact_point(H: _V2, t: _V2, radius: _S) -> _V2:
    """Tangency point of a cable travelling along unit `t` with the sheave centred at `H` (Eq. 2)."""
    return H + radius * jnp.stack([-t[1], t[0]])


def wrap_angle(t_K: _V2, t_D: _V2) -> _S:
    """`gamma - theta`: the angle the cable turns through over the sheave, from entry `K` to exit `D`."""
    return (0.5 * jnp.pi - jnp.arctan2(t_D[1], t_D[0])) + jnp.arctan2(-t_K[0], t_K[1])


def tangency_angles(H: _V2, K: _V2, D: _V2) -> tuple[_S, _S]:
    """`(gamma, theta)`: polar angles of `K` and `D` about `H` in the cable plane (`gamma` unwrapped so that
    `gamma - theta` is the wrap angle)."""
    gamma = jnp.arctan2(K[1] - H[1], K[0] - H[0])
    theta = jnp.arctan2(D[1] - H[1], D[0] - H[0])
    return jnp.where(gamma < theta, gamma + 2 * jnp.pi, gamma), theta


def tangent_from(H: _V2, radius: _S, Q: _V2, exit_side: bool) -> tuple[_V2, _S]:
    """Straight cable from the external point `Q` tangent to the sheave: `(contact point, free length)`.

    `exit_side=True` for the exit `D` (cable towards `Q = P`), False for the entry `K` (from `Q = C`).
    """
    v = Q - H
    d = jnp.sqrt(v[0] * v[0] + v[1] * v[1])
    psi = jnp.arctan2(v[1], v[0])
    delta = jnp.arccos(jnp.clip(radius / jnp.where(d > 0, d, 1.0), -1.0, 1.0))
    ang = psi + delta if exit_side else psi - delta
    return H + radius * jnp.stack([jnp.cos(ang), jnp.sin(ang)]), jnp.sqrt(
        jnp.maximum(d * d - radius * radius, 0.0)
    )


def lever_elevation(f_c: _V2, lever_arm: _S, weight: _S, cog: Float[Array, "3"]) -> _S:
    """`beta` solving the moment balance about `A_i` (Eq. 6) for a resultant cable load `f_c` through `H`.

    `M = |h| x_pul x f_c + G x W_p = 0` with `G = (|h| + c_x) x_pul + c_z z_pul`, `W_p = (0, -w_p)`;
    the stable root: the arm points along the effective load.
    """
    return jnp.arctan2(
        lever_arm * f_c[1] - (lever_arm + cog[0]) * weight, lever_arm * f_c[0] - cog[2] * weight
    )


def sheave_moment(
    D: _V2, F_D: _V2, K: _V2, F_K: _V2, beta: _S, lever_arm: _S, weight: _S, cog: Float[Array, "3"]
) -> _S:
    """Moment about `A_i` of the cable forces at `D`, `K` and of the pulley weight at `G` (Eq. 6)."""
    G = centre_of_gravity(beta, lever_arm, cog)
    return cross2(D, F_D) + cross2(K, F_K) + cross2(G, jnp.stack([0.0 * weight, -weight]))
