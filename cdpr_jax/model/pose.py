"""Platform poses of a rigid-body platform: position and orientation.

A pose is `(x, y, z, roll, pitch, yaw)`: the platform frame's origin in the base frame (m) and its
orientation in degrees, `R = Rz(yaw) Ry(pitch) Rx(roll)` (rotations about the fixed base axes X, then Y,
then Z; the matrix of scipy's `Rotation.from_euler("xyz", (roll, pitch, yaw), degrees=True)`). Cable `i`
pulls on the platform at `b_i = p + R B_i`, with `B_i` its attachment point in the platform frame; the
centre of mass is at `p + R c`. A point-mass platform is the case `B_i = 0`, `c = 0`, whose pose is
`(x, y, z)` alone.

Inside the solvers an orientation is a rotation vector `phi`, `R = exp([phi]x)` (Rodrigues' formula,
smooth through `phi = 0`, singular only at a half turn; Euler angles have a singularity at pitch = +-90
deg). The orientation error of a pose against the desired one is the rotation vector `log(R_d^T R)`
(`orientation_error`), whose length is the angle of `R_d^T R` (`angle_between`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, ArrayLike, Float


@jax.jit  # a concrete call runs one compiled program, not one per operation
def rotation_matrix(rpy_deg: ArrayLike) -> Float[Array, "3 3"]:
    """`R = Rz(yaw) Ry(pitch) Rx(roll)` of `rpy_deg = (roll, pitch, yaw)` in degrees."""
    r, p, y = jnp.deg2rad(jnp.asarray(rpy_deg, dtype=float))
    cr, sr, cp, sp, cy, sy = jnp.cos(r), jnp.sin(r), jnp.cos(p), jnp.sin(p), jnp.cos(y), jnp.sin(y)
    return jnp.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


@jax.jit  # a concrete call runs one compiled program, not one per operation
def roll_pitch_yaw(R: Float[Array, "3 3"]) -> Float[Array, "3"]:
    """The `(roll, pitch, yaw)` in degrees of `R` (the inverse of `rotation_matrix`, pitch in [-90, 90])."""
    pitch = jnp.arcsin(jnp.clip(-R[2, 0], -1.0, 1.0))
    roll = jnp.arctan2(R[2, 1], R[2, 2])
    yaw = jnp.arctan2(R[1, 0], R[0, 0])
    return jnp.rad2deg(jnp.stack([roll, pitch, yaw]))


@jax.jit  # a concrete call runs one compiled program, not one per operation
def skew(v: Float[Array, "3"]) -> Float[Array, "3 3"]:
    """`[v]x`, the matrix of `x -> v x x`."""
    return jnp.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


@jax.jit  # a concrete call runs one compiled program, not one per operation
def exp_rotation(phi: Float[Array, "3"]) -> Float[Array, "3 3"]:
    """`exp([phi]x)`: the rotation by the angle `|phi|` about `phi` (Rodrigues), smooth through 0 (the
    series of `sin(t)/t` and `(1 - cos t)/t^2` below t = 1e-4 rad, exact to round-off there)."""
    t2 = jnp.dot(phi, phi)
    small = t2 < 1e-8
    t = jnp.sqrt(jnp.where(small, 1.0, t2))
    a = jnp.where(small, 1.0 - t2 / 6.0, jnp.sin(t) / t)
    b = jnp.where(small, 0.5 - t2 / 24.0, (1.0 - jnp.cos(t)) / (t * t))
    K = skew(phi)
    return jnp.eye(3) + a * K + b * (K @ K)


def _axis_angle(R):
    """`(s_vec, s, t)` of a rotation `R`: `s_vec = sin(t) n` from its skew part, `s = |s_vec|` (with a
    finite derivative at `R = I`), and the angle `t = atan2(s, cos t)`, accurate at small angles too
    (not `arccos` of the trace)."""
    s_vec = 0.5 * jnp.stack([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    ss = jnp.dot(s_vec, s_vec)
    s = jnp.sqrt(jnp.where(ss > 0, ss, 1.0)) * (ss > 0)
    return s_vec, s, jnp.arctan2(s, 0.5 * (jnp.trace(R) - 1.0))


@jax.jit  # a concrete call runs one compiled program, not one per operation
def angle_between(R_d: Float[Array, "3 3"], R: Float[Array, "3 3"]) -> Float[Array, ""]:
    """The angle (rad) of the rotation `R_d^T R`, accurate at small angles too."""
    return _axis_angle(R_d.T @ R)[2]


@jax.jit  # a concrete call runs one compiled program, not one per operation
def split_pose(pose: ArrayLike) -> tuple[Float[Array, "3"], Float[Array, "3 3"]]:
    """`(p, R)` of a pose `(x, y, z)` (R the identity) or `(x, y, z, roll, pitch, yaw)` (degrees)."""
    pose = jnp.asarray(pose, dtype=float)
    if pose.shape[-1] == 3:
        return pose, jnp.eye(3)
    return pose[:3], rotation_matrix(pose[3:])


@jax.jit  # a concrete call runs one compiled program, not one per operation
def attachment_points(
    p: Float[Array, "3"], R: Float[Array, "3 3"], attachments: Float[Array, "m 3"]
) -> Float[Array, "m 3"]:
    """`b_i = p + R B_i` in the base frame, one row per cable."""
    return p + attachments @ R.T


@jax.jit  # a concrete call runs one compiled program, not one per operation
def log_rotation(R: Float[Array, "3 3"]) -> Float[Array, "3"]:
    """The rotation vector `phi` with `exp_rotation(phi) = R` (|phi| < pi; the series near 0)."""
    s_vec, s, t = _axis_angle(R)
    small = s < 1e-8
    factor = jnp.where(small, 1.0 + t * t / 6.0, t / jnp.where(small, 1.0, s))
    return factor * s_vec


@jax.jit  # a concrete call runs one compiled program, not one per operation
def orientation_error(phi_ref: Float[Array, "3"], R: Float[Array, "3 3"]) -> Float[Array, "3"]:
    """`log(R_ref^T R)` with `R_ref = exp([phi_ref]x)`: the orientation error as a rotation vector (rad;
    its length is the angle of `R_ref^T R`)."""
    return log_rotation(exp_rotation(phi_ref).T @ R)


@jax.jit  # a concrete call runs one compiled program, not one per operation
def angle_from(rpy_deg: Float[Array, "3"], R: Float[Array, "3 3"]) -> Float[Array, ""]:
    """The orientation error `Delta theta` of `R` from the desired roll, pitch, yaw `rpy_deg` (degrees):
    the angle of `R_d^T R` (rad), `R_d = rotation_matrix(rpy_deg)`."""
    return angle_between(rotation_matrix(rpy_deg), R)


def angles_from(rpy_deg: ArrayLike, R: ArrayLike) -> np.ndarray:
    """`angle_from` row by row on the host: the angle of `R_d^T R` (rad) per row of the roll, pitch, yaw
    rows `rpy_deg` (n, 3) and the rotations `R` (n, 3, 3); NaN where `R` is not finite."""
    rpy_deg, R = np.asarray(rpy_deg, dtype=float), np.asarray(R, dtype=float)
    ok = np.all(np.isfinite(R), axis=(1, 2))
    out = np.full(len(R), np.nan)
    if ok.any():
        out[ok] = np.asarray(jax.vmap(angle_from)(rpy_deg[ok], R[ok]))
    return out


def rotation_vectors(rpy_deg: ArrayLike) -> np.ndarray:
    """The rotation vectors `log(R_d)` of the roll, pitch, yaw rows `rpy_deg` (n, 3), on the host (the
    references of the orientation search, `search.worst_case_batch(..., quantity="orientation")`)."""
    return np.asarray(jax.vmap(lambda a: log_rotation(rotation_matrix(a)))(jnp.asarray(rpy_deg, dtype=float)))


@jax.jit  # a concrete call runs one compiled program, not one per operation
def left_jacobian(phi: Float[Array, "3"]) -> Float[Array, "3 3"]:
    """`J_l(phi)`: `exp([phi + d]x) = exp([J_l d]x) exp([phi]x)` to first order, so that
    `d(exp([phi]x) v) = -[exp([phi]x) v]x J_l(phi) d` (series below 1e-4 rad)."""
    t2 = jnp.dot(phi, phi)
    small = t2 < 1e-8
    t = jnp.sqrt(jnp.where(small, 1.0, t2))
    a = jnp.where(small, 0.5 - t2 / 24.0, (1.0 - jnp.cos(t)) / (t * t))
    b = jnp.where(small, 1.0 / 6.0 - t2 / 120.0, (t - jnp.sin(t)) / (t * t * t))
    K = skew(phi)
    return jnp.eye(3) + a * K + b * (K @ K)


def orientation_scale(attachments: ArrayLike) -> Float[Array, ""]:
    """The length (m per rad) that turns a rigid body's orientation error into a distance commensurate with
    its position error: the largest distance of an attachment point `B_i` from the platform origin (an
    error of `theta` rad moves that point by about `theta` times it), at least 1 mm. The calibration's
    residuals and the robust compensation's objective weigh the orientation by it."""
    B = jnp.asarray(attachments, dtype=float)
    return jnp.maximum(jnp.max(jnp.linalg.norm(B, axis=-1)), 1e-3)
