"""A finite-difference reference for `statics.stiffness`, shared by the test files (not a test module).

`fd_stiffness(robot, d, lengths)`: `-d(wrench)/d(pose)` of the cables on the platform by central differences,
the commanded lengths held and every cable's equations re-solved by scipy `fsolve` at each displaced pose
(`statics.equilibrium.cable_equations`); a rigid body's rotation is the small rotation `dtheta` in the base
frame, `exp([dtheta]x) R`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from scipy.optimize import fsolve
from scipy.spatial.transform import Rotation

from cdpr_jax.statics.equilibrium import cable_equations


def fd_stiffness(robot, d, lengths, h=1e-5):
    """`-d(wrench)/d(pose)` (k, k) at the direct model's equilibrium `d` (host arrays, one pose) for the
    unstrained `lengths` (m,), by central differences of step `h` (m; rad)."""
    k, m = robot.pose_size, robot.n_cables
    F = float(robot.mass * robot.g)
    rest0 = np.stack([d.beta, d.H_u / F, d.V_uD / F, d.useful_length, d.H_d / F, d.V_dC / F,
                      d.dead_length])
    eqs = jax.jit(lambda pose, rest: cable_equations(robot, pose, rest))

    def wrench(pose):
        def f(x):
            _, per, q = eqs(jnp.asarray(pose), jnp.asarray(x.reshape(7, m)))
            return np.concatenate([np.asarray(per).T.ravel(), np.asarray(q["L_T"]) - lengths])

        x = fsolve(f, np.asarray(rest0).ravel(), xtol=1e-13)
        return np.asarray(eqs(jnp.asarray(pose), jnp.asarray(x.reshape(7, m)))[0]) * F

    p0 = np.asarray(d.p)
    R0 = np.asarray(d.rotation) if robot.rigid_body else np.eye(3)
    K = np.zeros((k, k))
    for j in range(k):
        w = []
        for s in (1.0, -1.0):
            dq = np.zeros(k)
            dq[j] = s * h
            if robot.rigid_body:  # the small rotation in the base frame: exp([dtheta]x) R
                rpy = Rotation.from_matrix(Rotation.from_rotvec(dq[3:]).as_matrix() @ R0).as_euler(
                    "ZYX", degrees=True)[::-1]
                w.append(wrench(np.concatenate([p0 + dq[:3], rpy])))
            else:
                w.append(wrench(p0 + dq))
        K[:, j] = -(w[0] - w[1]) / (2 * h)
    return K
