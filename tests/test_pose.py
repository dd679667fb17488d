"""`cdpr_jax.model.pose`: the orientation convention against scipy's `Rotation` (the issue's reference:
`from_euler("xyz", (roll, pitch, yaw), degrees=True)`), Rodrigues' formula against `from_rotvec` (near
zero too), the orientation error against the magnitude of scipy's relative rotation, and the attachment
points `b_i = p + R B_i`."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cdpr_jax.model import pose as ps

RNG = np.random.default_rng(7)
ANGLES = np.concatenate([RNG.uniform(-180, 180, (20, 3)) * np.array([1, 0.49, 1]),
                         [[0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10], [30, -89.9, 45]]])


@pytest.mark.parametrize("rpy", ANGLES.tolist())
def test_rotation_matrix_is_scipys_xyz(rpy):
    R = np.asarray(ps.rotation_matrix(np.array(rpy)))
    np.testing.assert_allclose(R, Rotation.from_euler("xyz", rpy, degrees=True).as_matrix(), atol=1e-15)
    if abs(rpy[1]) < 89:  # away from the pitch singularity the angles come back
        np.testing.assert_allclose(np.asarray(ps.roll_pitch_yaw(R)), rpy, atol=1e-10)


def test_exp_rotation_is_scipys_rotvec_and_smooth_through_zero():
    for v in [*RNG.normal(size=(10, 3)), 1e-5 * RNG.normal(size=3), 1e-9 * RNG.normal(size=3), np.zeros(3)]:
        np.testing.assert_allclose(np.asarray(ps.exp_rotation(v)), Rotation.from_rotvec(v).as_matrix(),
                                   atol=1e-15)
    # the derivative at the switch (1e-4 rad) is continuous: central differences on both sides agree
    import jax

    d = np.array([1.0, -2.0, 0.5]) / np.sqrt(5.25)
    f = lambda t: ps.exp_rotation(t * d)  # noqa: E731
    for t in (0.99e-4, 1.01e-4, 0.0):
        J = np.asarray(jax.jacfwd(f)(t))
        np.testing.assert_allclose(J, np.asarray(ps.skew(d) @ ps.exp_rotation(t * d)), atol=1e-12)


def test_angle_between_is_the_relative_rotations_angle():
    for a, b in zip(ANGLES[:-1], ANGLES[1:], strict=True):
        Ra, Rb = Rotation.from_euler("xyz", a, degrees=True), Rotation.from_euler("xyz", b, degrees=True)
        want = (Ra.inv() * Rb).magnitude()
        got = float(ps.angle_between(Ra.as_matrix(), Rb.as_matrix()))
        assert got == pytest.approx(want, abs=1e-13)
    R = Rotation.from_euler("xyz", ANGLES[0], degrees=True).as_matrix()
    tiny = Rotation.from_rotvec([3e-10, -4e-10, 0.0]).as_matrix()
    assert float(ps.angle_between(R, R @ tiny)) == pytest.approx(5e-10, rel=1e-6)  # arccos would give 0


def test_split_pose_and_attachment_points():
    p, R = ps.split_pose(np.array([1.0, 2.0, 3.0]))
    np.testing.assert_array_equal(np.asarray(R), np.eye(3))
    pose = np.array([1.0, -2.0, 3.0, 10.0, -20.0, 30.0])
    p, R = ps.split_pose(pose)
    B = RNG.normal(size=(8, 3))
    b = np.asarray(ps.attachment_points(p, R, B))
    want = pose[:3] + Rotation.from_euler("xyz", pose[3:], degrees=True).apply(B)
    np.testing.assert_allclose(b, want, atol=1e-14)
