"""Closed-form residual and block-arrow Jacobian of the direct geometrico-catenary model (accuracy paper,
Sec. 2.2, Eq. 14-20; equations and unknowns as in `docs/statics-model.md` and `statics._cable_state`).

This file owns the hand-derived derivatives of one pose's equations: per cable, the useful span D -> P and
the dead span C -> K (`cable.catenary.span_jacobian`: Irvine's span differentiated in `(H, V_A, L)`), the
contact points `D = H + r (-V_uD, H_u) / T_uD` and `K = H + r (-V_dK, H_d) / T_dK` (tangency, Eq. 2) with
the sheave centre `H = |h| (cos beta, sin beta)`, the cable plane through `A_i` and `P` (`rho = |P_xy -
A_xy|`, `e_rho`), the wrap angle `phi = pi/2 - atan2(V_uD, H_u) + atan2(-H_d, V_dK)` (Eq. 11), the moment
about `A_i` (Eq. 6), which with equal tensions on both contact points reads

    M = H x (F_D - F_K) - r (T_uD - T_dK) - w_p ((|h| + c_x) cos beta - c_z sin beta)

(`F_D = (H_u, V_uD)`, `F_K = (H_d, V_dK)`, `a x b = a_rho b_z - a_z b_rho`), the length equation
`L_u + L_d + r phi = L_T` and the cable's pull on P, `-H_u e_rho - V_uP e_z` (Eq. 15). Every quantity is an
elementwise expression over the cables (arrays of shape `(m,)`), so XLA fuses the whole Jacobian into a few
loops instead of the 10 forward-mode passes of `statics.block_jacobian_forward`; equal to it (and to
`jax.jacfwd` of the residual) to round-off (tests/test_statics_jacobian.py). Measured on 1e4 am15 poses
(`jit(vmap)`, rigid starts, 2 shared CPU cores, best of 40 alternating): 2.2-4.4 us per pose against 24-33
us by forward mode (6-11x); by XLA's cost analysis 3.4k flops and 72 transcendentals per pose against 24k
and 128 (the residual alone: 1.9k flops).

Segment kinds: universal and point pulleys (point: `beta = 0` replaces the moment, the dead span is the
fixed chord from `C_i` to `A_i`, no wrap); dead length elastic (`EA_d = EA`), rigid (`EA_d = inf`, also
`dead_rigid = 1`) or none (`w_d = 0`, not counted; with point pulleys the dead unknowns are pinned to 0);
taut and slack (straddling) catenaries and `w = 0`, all through `span_jacobian`.
"""

from __future__ import annotations

import jax.numpy as jnp
from jaxtyping import Array, Float

from ..cable.catenary import span_jacobian
from ..core.block_arrow import BlockArrow
from ..model.robot import Robot

_M = Float[Array, " m"]


def _tangent(Hc: _M, Vc: _M, r) -> tuple:
    """`(T, o, do)` for a force `(Hc, Vc)` along the travel direction: its magnitude `T`, the contact offset
    `o = r (-Vc, Hc) / T` from the sheave centre and `do[k][j] = d o_k / d(Hc, Vc)_j`. NaN at `T = 0`, as
    the tangent `(Hc, Vc) / T` of `statics._cable_state` (a Newton step from there is not taken)."""
    T = jnp.hypot(Hc, Vc)
    c = r / (T * T * T)
    o = (-r * Vc / T, r * Hc / T)
    do = ((c * Hc * Vc, -c * Hc * Hc), (c * Vc * Vc, -c * Hc * Vc))
    return T, o, do


def _stack_rows(rows) -> Float[Array, "m r c"]:
    """`(m, r, c)` block from `r` rows of `c` per-cable entries (arrays of shape `(m,)`)."""
    return jnp.stack([jnp.stack(row, -1) for row in rows], -2)


def block_jacobian(
    robot: Robot,
    P: Float[Array, "3"],
    rest: Float[Array, "7 m"],
    lengths: _M,
    F,
    EA_d: _M,
    w_d: _M,
    counted: float,
    dead_chord: tuple[_M, _M],
    parts: bool = False,
) -> tuple[Float[Array, "3"], Float[Array, "m 7"], BlockArrow]:
    """`(r_b, r, J)` of `statics.block_jacobian_forward` in closed form: platform balance over `F = m g`,
    the per-cable residuals (rows `useful X, Z; dead X, Z, T_dK - T_uD; moment; length`) at the scaled
    unknowns `rest` (rows `beta, h_u, v_u, L_u, h_d, v_d, L_d`) and the block-arrow Jacobian.

    `EA_d, w_d, counted` are the dead segments' terms of the robot's dead-length model and `dead_chord` the
    fixed dead span `(X, Z)` of point pulleys (`statics.block_jacobian` passes them). `P` may be one point
    (3,) or one end point per cable (m, 3) (a rigid body's attachment points); `parts`: return instead
    `(res, A, C, B, pull, dpull)`, the per-cable blocks, each cable's pull over `F` (m, 3) and its
    derivative in the cable's end point (m, 3, 3), for the rigid body's platform blocks."""
    pul = robot.pulley
    point = pul.kind == "point"
    no_dead = robot.dead_length == "none"
    r = pul.radius
    la = pul.lever_arm
    w = robot.linear_mass * robot.g
    beta, hu, vu, Lu, hd, vd, Ld = rest
    zero = jnp.zeros_like(hu)
    one = jnp.ones_like(hu)

    # cable plane through A_i and P
    A = robot.exits
    P = jnp.broadcast_to(P, A.shape)
    dx, dy = P[:, 0] - A[:, 0], P[:, 1] - A[:, 1]
    rho = jnp.sqrt(dx * dx + dy * dy)
    rho_s = jnp.where(rho > 0, rho, 1.0)
    ex, ey = dx / rho_s, dy / rho_s
    zP = P[:, 2] - A[:, 2]

    # lever arm: sheave centre H and dH / dbeta
    cb, sb = jnp.cos(beta), jnp.sin(beta)
    H0, H1 = la * cb, la * sb
    dH0, dH1 = -la * sb, la * cb

    # useful segment D -> P (forces scaled by F: d/dh_u = F d/dH_u)
    Hu, VuD = F * hu, F * vu
    TuD, (oD0, oD1), dD = _tangent(Hu, VuD, r)
    Xu, Zu, dXu, dZu = span_jacobian(Hu, VuD, Lu, robot.EA, w)
    ru = (Xu - rho + H0 + oD0, Zu - zP + H1 + oD1)
    ru_rows = (
        (dH0, F * (dXu[0] + dD[0][0]), F * (dXu[1] + dD[0][1]), dXu[2], zero, zero, zero),
        (dH1, F * (dZu[0] + dD[1][0]), F * (dZu[1] + dD[1][1]), dZu[2], zero, zero, zero),
    )
    # tension continuity T_dK = T_uD and the wrap angle: their useful-segment parts
    dTu = (-Hu / TuD, -VuD / TuD)  # d(-T_uD / F) / d(h_u, v_u)

    if point and no_dead:
        rd = (hd, vd, Ld)
        rd_rows = tuple(tuple(one if j == k else zero for j in range(7)) for k in (4, 5, 6))
    else:
        Hd, VdC = F * hd, F * vd
        VdK = VdC + w_d * Ld
        sign = jnp.where(Hd >= 0, 1.0, -1.0)  # the signed span `statics._span_signed`
        Xd, Zd, dXd, dZd = span_jacobian(sign * Hd, VdC, Ld, EA_d, w_d)
        Xd = sign * Xd
        # (d/dH_d, d/dV_dC, d/dL_d) of the signed span
        dXd = (dXd[0], sign * dXd[1], sign * dXd[2])
        dZd = (sign * dZd[0], dZd[1], dZd[2])
        TdK, (oK0, oK1), dK = _tangent(Hd, VdK, r)
        dTd = (Hd / TdK, VdK / TdK)  # d(T_dK) / d(H_d, V_dK)
        rt = (TdK - TuD) / F
        rt_row = (zero, dTu[0], dTu[1], zero, dTd[0], dTd[1], w_d * dTd[1] / F)
        if point:
            Xp, Zp = dead_chord
            rd = (Xd - Xp, Zd - Zp, rt)
            rd_rows = (
                (zero, zero, zero, zero, F * dXd[0], F * dXd[1], dXd[2]),
                (zero, zero, zero, zero, F * dZd[0], F * dZd[1], dZd[2]),
                rt_row,
            )
        else:
            cz = robot.winch_exits[:, 2] - A[:, 2]
            # K = H + o_K(H_d, V_dK), V_dK = V_dC + w_d L_d
            rd = (Xd - H0 - oK0, Zd - H1 - oK1 + cz, rt)
            rd_rows = (
                (-dH0, zero, zero, zero, F * (dXd[0] - dK[0][0]), F * (dXd[1] - dK[0][1]),
                 dXd[2] - w_d * dK[0][1]),
                (-dH1, zero, zero, zero, F * (dZd[0] - dK[1][0]), F * (dZd[1] - dK[1][1]),
                 dZd[2] - w_d * dK[1][1]),
                rt_row,
            )

    if point:
        wrap = zero
        dwrap = (zero,) * 5  # d(r phi) / d(h_u, v_u, h_d, v_d, L_d)
        r_moment = beta
        moment_row = (one,) + (zero,) * 6
    else:
        # r phi = r (pi/2 - atan2(V_uD, H_u) + atan2(-H_d, V_dK))
        phi = 0.5 * jnp.pi - jnp.arctan2(VuD, Hu) + jnp.arctan2(-Hd, VdK)
        wrap = r * phi
        cu = r / (TuD * TuD)
        cd = r / (TdK * TdK)
        dwrap = (F * cu * VuD, -F * cu * Hu, -F * cd * VdK, F * cd * Hd, w_d * cd * Hd)
        # the moment over F |h| (module docstring), derivatives in the scaled unknowns
        f0, f1 = Hu - Hd, VuD - VdK
        wp, cog = pul.weight, pul.cog
        M = H0 * f1 - H1 * f0 - r * (TuD - TdK) - wp * ((la + cog[0]) * cb - cog[2] * sb)
        s = 1.0 / (F * la)
        r_moment = M * s
        dM_dbeta = dH0 * f1 - dH1 * f0 + wp * ((la + cog[0]) * sb + cog[2] * cb)
        dM_dVdK = -H0 + r * VdK / TdK
        moment_row = (
            dM_dbeta * s,
            (-H1 - r * Hu / TuD) / la,
            (H0 - r * VuD / TuD) / la,
            zero,
            (H1 + r * Hd / TdK) / la,
            dM_dVdK / la,
            w_d * dM_dVdK * s,
        )

    r_len = Lu + counted * Ld + wrap - lengths
    len_row = (zero, dwrap[0], dwrap[1], one, dwrap[2], dwrap[3], counted + dwrap[4])

    res = jnp.stack([*ru, *rd, r_moment, r_len], -1)
    rows = (*ru_rows, *rd_rows, moment_row, len_row)
    Ablk = _stack_rows(rows)  # (m, 7, 7)

    # dr / dP: only the useful span sees P, through rho and z_P
    C_rows = [(-ex, -ey, zero), (zero, zero, -one)] + [(zero, zero, zero)] * 5
    Cblk = _stack_rows(C_rows)  # (m, 7, 3)

    # the pull on P, -H_u e_rho - (V_uD + w L_u) e_z, over F
    VuP = VuD + w * Lu
    r_b = (jnp.stack([jnp.sum(-Hu * ex), jnp.sum(-Hu * ey), jnp.sum(-VuP)]) + robot.weight) / F
    B_rows = [
        (zero, -ex, zero, zero, zero, zero, zero),
        (zero, -ey, zero, zero, zero, zero, zero),
        (zero, zero, -one, -w / F, zero, zero, zero),
    ]
    Bblk = _stack_rows(B_rows)  # (m, 3, 7)
    # d e_rho / d P_xy = (I - e e^T) / rho, times -H_u / F
    k = -hu / rho_s
    if parts:
        pull = jnp.stack([-Hu * ex, -Hu * ey, -VuP], -1) / F
        dpull = _stack_rows([(k * (1 - ex * ex), -k * ex * ey, zero), (-k * ex * ey, k * (1 - ey * ey), zero),
                             (zero, zero, zero)])
        return res, Ablk, Cblk, Bblk, pull, dpull
    Dxy = jnp.stack([
        jnp.stack([jnp.sum(k * (1 - ex * ex)), jnp.sum(-k * ex * ey)]),
        jnp.stack([jnp.sum(-k * ex * ey), jnp.sum(k * (1 - ey * ey))]),
    ])
    Dblk = jnp.zeros((3, 3), dtype=Dxy.dtype).at[:2, :2].set(Dxy)
    return r_b, res, BlockArrow(A=Ablk, C=Cblk, B=Bblk, D=Dblk)
