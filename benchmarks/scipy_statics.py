"""Scipy/numpy baseline of the accuracy paper's statics (Paty et al. 2021, Sec. 2.1-2.2).

The model is the one of docs/statics-model.md.

Written independently of `cdpr_jax` (only `load_robot` is used, for the parameters), the way a scipy or
MATLAB user would: the rigid inverse geometric model (IGM) with universal-joint pulleys (fixed point on the
lever-arm tilt beta, exact minimum-norm tension distribution), and the direct geometrico-catenary model
(DGM) as the square system of 7 m + 3 equations solved pose by pose with `scipy.optimize.root("hybr")`.

In-plane coordinates of cable i are `(rho, z)` from A_i, `rho` along `e_rho = (P - A)_xy / |(P - A)_xy|`.
Unknowns of the DGM: P, then per cable `(beta, H_u, V_uD, L_u, H_d, V_dC, L_d)`, forces in units of m g.

Rigid-body (6-DOF) platform (a `par` with key "B"; without it, the point mass above): a pose is
`(x, y, z, roll, pitch, yaw)`, `R = Rz(yaw) Ry(pitch) Rx(roll)` (scipy `from_euler("xyz", degrees=True)`);
cable i ends at `b_i = p + R B_i`, the centre of mass is at `p + R c`, gravity `(0, 0, -m g)` acts there.
Each cable's planar model is the point mass's with P replaced by its own `b_i`. Structure matrix
`W = [u_i ; (b_i - p) x u_i]` (6 x m), `W tau = -[w ; (R c) x w]`, `w = (0, 0, -m g)`. DGM unknowns:
p, a rotation vector `phi` with `R = exp([phi]x) R_d`, then the 7 per cable; equations: the 7 per cable,
then the force balance and the moment balance about p (both in units of m g).

Usage: python benchmarks/scipy_statics.py [--robot am15] [--poses 50]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.optimize import nnls, root
from scipy.spatial.transform import Rotation

NV = 7  # unknowns per cable


def params_from_robot(robot, dead_length: str | None = None) -> dict:
    """Plain numpy parameters of a `cdpr_jax` robot; `dead_length` overrides the robot's reading."""
    A = np.asarray(robot.exits, dtype=float)
    m = A.shape[0]

    def per_cable(a):
        return np.broadcast_to(np.asarray(a, dtype=float), (m,)).copy()

    pul = robot.pulley
    rigid = {}
    if getattr(robot, "attachments", None) is not None:  # rigid-body platform
        rigid["B"] = np.asarray(robot.attachments, dtype=float).reshape(m, 3)
        rigid["c"] = np.zeros(3) if robot.cog is None else np.asarray(robot.cog, dtype=float).reshape(3)
    return dict(
        A=A,
        C=np.asarray(robot.winch_exits, dtype=float),
        E=per_cable(robot.E),
        S=per_cable(robot.area),
        w=per_cable(robot.linear_mass) * float(robot.g),
        mg=float(robot.mass) * float(robot.g),
        tau_min=per_cable(robot.tension_min),
        tau_max=per_cable(robot.tension_max),
        kind=str(pul.kind),
        r=float(pul.radius),
        h=float(pul.lever_arm),
        wp=float(pul.weight),
        cog=np.asarray(pul.cog, float),
        dead_length=dead_length or str(robot.dead_length),
        **rigid,
    )


# ----------------------------------------------------------------------------- Irvine catenary (Eq. 16-17)
def span(H, V_A, L, EA, w):
    """Span `(X, Z)` of end B from end A of an elastic catenary, `H >= 0`, `V_B = V_A + w L` (arrays).

    `X = H L / EA + (H / w) [asinh(V_B / H) - asinh(V_A / H)]`,
    `Z = L (V_A + V_B) / (2 EA) + (T_B - T_A) / w`, evaluated without cancellation:
    `(T_B - T_A) / w = L (V_A + V_B) / (T_A + T_B)` and, with
    `asinh a - asinh b = asinh(a sqrt(1 + b^2) - b sqrt(1 + a^2))`, the bracket is `asinh(w L q)` with
    `q = (V_A + V_B) / (V_B T_A + V_A T_B)` when `V_A, V_B` have the same sign (no 1/H, no 1/w: `w = 0` gives
    the straight cable `X = H L (1/EA + 1/T)`), `asinh((V_B T_A - V_A T_B) / H^2)` when they straddle 0.
    """
    H, V_A, L, EA, w = np.broadcast_arrays(*(np.asarray(a, dtype=float) for a in (H, V_A, L, EA, w)))
    wL = w * L
    V_B = V_A + wL
    T_A, T_B = np.hypot(H, V_A), np.hypot(H, V_B)
    sV = V_A + V_B
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        den = V_B * T_A + V_A * T_B
        q = sV / den
        x = wL * q
        g_same = np.where(x == 0, H * q, H * q * np.arcsinh(x) / x)
        g_same = np.where(den == 0, (H > 0) * 1.0, g_same)  # V_A = V_B = 0, or H = 0 with a zero end
        g_str = np.where(H > 0, H * np.arcsinh((V_B * T_A - V_A * T_B) / (H * H)) / wL, 0.0)
        g = np.where((V_A < 0) & (V_B > 0), g_str, g_same)  # g = mean of H / T(s)
        X = H * L / EA + L * g
        Z = 0.5 * L * sV / EA + np.where(T_A + T_B > 0, L * sV / (T_A + T_B), 0.0)
    return X, Z


def span_signed(H, V_A, L, EA, w):
    """`span` for a horizontal force of either sign: `(sign(H) X(|H|), Z(|H|))`."""
    X, Z = span(np.abs(H), V_A, L, EA, w)
    return np.sign(H) * X, Z


def span_plain(H, V_A, L, EA, w):
    """The textbook formula (what a MATLAB user would type), for comparison only; needs H > 0, w > 0."""
    V_B = V_A + w * L
    X = H * L / EA + H / w * (np.arcsinh(V_B / H) - np.arcsinh(V_A / H))
    Z = (V_B**2 - V_A**2) / (2 * w * EA) + (np.hypot(H, V_B) - np.hypot(H, V_A)) / w
    return X, Z


# ----------------------------------------------------------------------------- geometry helpers
def _planes(par, p):
    """`e_rho` (m, 3), P and C in the cable planes (m, 2); `p` is P (3,) or one end point per cable (m, 3)."""
    A, C = par["A"], par["C"]
    d = p[..., :2] - A[:, :2]
    rho = np.hypot(d[:, 0], d[:, 1])
    e = np.zeros_like(A)
    e[:, :2] = d / rho[:, None]
    P2 = np.stack([rho, p[..., 2] - A[:, 2]], 1)
    C2 = np.stack([np.einsum("ij,ij->i", C[:, :2] - A[:, :2], e[:, :2]), C[:, 2] - A[:, 2]], 1)
    return e, P2, C2


def _to_base(v2, e):
    """In-plane vectors (m, 2) -> base frame (m, 3)."""
    return v2[:, :1] * e + v2[:, 1:] * np.array([0.0, 0.0, 1.0])


def _tangent_point(Hc, Q, r, sign):
    """Point of contact on the sheave (centre Hc, radius r) of the tangent from Q; sign +1: D, -1: K."""
    d = Q - Hc
    a = np.arctan2(d[:, 1], d[:, 0]) + sign * np.arccos(r / np.hypot(d[:, 0], d[:, 1]))
    return Hc + r * np.stack([np.cos(a), np.sin(a)], 1)


def _cross(a, b):
    return a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]


def _wrap(tD, tK):
    """Wrap angle `phi = angle(t_K) - angle(t_D)` without a branch cut in the working range."""
    return (np.pi / 2 - np.arctan2(tD[:, 1], tD[:, 0])) + np.arctan2(-tK[:, 0], tK[:, 1])


def _dead_fixed(par):
    """Point pulleys: the dead segment C -> A in its own vertical plane."""
    d = par["A"] - par["C"]
    return np.stack([np.hypot(d[:, 0], d[:, 1]), d[:, 2]], 1)


def is_rigid(par) -> bool:
    """A rigid-body platform (attachments "B", centre of mass "c"); otherwise the point mass."""
    return "B" in par


def rotation_matrix(rpy_deg):
    """`R = Rz(yaw) Ry(pitch) Rx(roll)` of `(roll, pitch, yaw)` in degrees."""
    return Rotation.from_euler("xyz", np.asarray(rpy_deg, dtype=float), degrees=True).as_matrix()


def roll_pitch_yaw(R):
    """`(roll, pitch, yaw)` in degrees of `R` (scipy `as_euler("xyz")`, pitch in [-90, 90])."""
    return Rotation.from_matrix(R).as_euler("xyz", degrees=True)


def split_pose(pose):
    """`(p, R)` of a pose `(x, y, z)` (R the identity) or `(x, y, z, roll, pitch, yaw)` (degrees)."""
    pose = np.asarray(pose, dtype=float).ravel()
    if pose.shape[0] == 3:
        return pose, np.eye(3)
    if pose.shape[0] != 6:
        raise ValueError(f"a pose has 3 or 6 numbers, got {pose.shape[0]}")
    return pose[:3].copy(), rotation_matrix(pose[3:])


def _rigid_terms(par, p, R):
    """Cable end points `b` (m, 3), lever arm `R c` of the weight, the weight `w` (3,)."""
    return p + par["B"] @ R.T, R @ par["c"], np.array([0.0, 0.0, -par["mg"]])


def _ldp(G, h):
    """Least-distance programming `min |x|_2` s.t. `G x >= h` (Lawson & Hanson 1974, ch. 23), exact.

    The dual is the NNLS `min |E u - e_{n+1}|`, `u >= 0`, `E = [G^T; h^T]` (scipy `nnls`, the
    Lawson-Hanson active set, finite termination); `x = -r[:n] / r[n]`, `r = E u - e_{n+1}`, and `r = 0`
    means no feasible x. The result is then polished on its active set (the min-norm solution of the active
    constraints as equalities, kept if it is feasible and its multipliers are >= 0). Returns (x, feasible).
    """
    M, n = G.shape
    scale = max(1.0, float(np.max(np.abs(h)))) if M else 1.0
    Gs, hs = G, h / scale
    E = np.vstack([Gs.T, hs[None, :]])
    fv = np.zeros(n + 1)
    fv[n] = 1.0
    u, _ = nnls(E, fv, maxiter=50 * (M + n + 1))
    r = E @ u - fv
    if abs(r[n]) < 1e-14:
        return np.zeros(n), False
    x = -r[:n] / r[n]
    tol = 1e-11 * (1.0 + np.abs(hs))
    act = np.flatnonzero(Gs @ x - hs <= tol)
    if act.size:  # polish: x = G_a^T mu, G_a x = h_a, mu >= 0
        mu = np.linalg.lstsq(Gs[act] @ Gs[act].T, hs[act], rcond=None)[0]
        xp = Gs[act].T @ mu
        if np.all(Gs @ xp - hs >= -tol) and np.all(mu >= -1e-12 * (1.0 + np.max(np.abs(mu)))):
            x = xp
    else:
        x = np.zeros(n)
    return x * scale, bool(np.all(Gs @ x - hs >= -tol))


def tension_distribution(W, f, lo, hi):
    """`min |tau|_2` s.t. `W tau = f`, `lo <= tau <= hi` (acc. Eq. 8-10). Returns (tau, feasible).

    `W` may be rank-deficient (e.g. a rigid body with all attachments at one point: rank 3 of 6 rows) if
    `f` is in its range: `tau0` is the least-squares min-norm solution and the null space is from the SVD.
    Exact for a null space of dimension 0 or 1 (`tau = tau0 + lam n`, `tau0 _|_ n`: clip `lam = 0` into the
    feasible interval). Dimension k > 1: `tau = tau0 + N^T lam` with `tau0 _|_ N`, so `|tau|^2 = |tau0|^2 +
    |lam|^2`, the least-distance problem `min |lam|` s.t. `lo - tau0 <= N^T lam <= hi - tau0`, solved
    exactly by `_ldp` (NNLS dual, Lawson-Hanson). Infinite bounds are dropped. No feasible point:
    `tau0` clipped into the window is returned (not balanced), `feasible = False`.
    """
    tau0 = np.linalg.lstsq(W, f, rcond=None)[0]
    N = np.linalg.svd(W)[2][np.linalg.matrix_rank(W) :]
    if N.shape[0] == 0:
        return tau0, bool(np.all((tau0 >= lo) & (tau0 <= hi)))
    if N.shape[0] == 1:
        n = N[0]
        with np.errstate(divide="ignore", invalid="ignore"):
            a, b = (lo - tau0) / n, (hi - tau0) / n
        lam_lo, lam_hi = np.nanmax(np.minimum(a, b)), np.nanmin(np.maximum(a, b))
        lam = np.clip(0.0, lam_lo, lam_hi) if lam_lo <= lam_hi else 0.5 * (lam_lo + lam_hi)
        return tau0 + lam * n, bool(lam_lo <= lam_hi)
    G = np.vstack([N.T, -N.T])
    h = np.concatenate([lo - tau0, tau0 - hi])
    keep = np.isfinite(h)
    lam, feasible = _ldp(G[keep], h[keep])
    if not feasible:
        return np.clip(tau0, lo, hi), False
    return tau0 + N.T @ lam, True


# ----------------------------------------------------------------------------- inverse geometric model
def inverse_geometry_np(par, p, tol=1e-14, max_iter=100) -> dict:
    """Rigid IGM at P (acc. Sec. 2.1): fixed point on beta, min-norm tensions, `L_T` (Eq. 11).

    Rigid-body `par` (key "B"): `p` is the pose `(x, y, z, roll, pitch, yaw)` (degrees; 3 numbers: no
    rotation); each cable ends at its `b_i`, `W` has the 6 rows `[u_i; (b_i - p) x u_i]`, and the result
    also has "b" (m, 3), "R" (3, 3) and "pose" (6,); its "p" is the position (3,).
    """
    rigid = is_rigid(par)
    if rigid:
        p, R = split_pose(p)
        b, Rc, wvec = _rigid_terms(par, p, R)
        f_ext = np.concatenate([-wvec, -np.cross(Rc, wvec)])
    else:
        p = np.asarray(p, dtype=float)
        b, f_ext = p, np.array([0, 0, par["mg"]])
    m = par["A"].shape[0]
    point = par["kind"] == "point"
    r, hl, wp, (cx, _, cz) = par["r"], par["h"], par["wp"], par["cog"]
    e, P2, C2 = _planes(par, b)
    beta = np.zeros(m) if point else np.full(m, -np.pi / 2)
    it = 0
    while it < max_iter:
        it += 1
        if point:
            Hc = D = K = np.zeros((m, 2))
            dK = _dead_fixed(par)
        else:
            Hc = hl * np.stack([np.cos(beta), np.sin(beta)], 1)
            D, K = _tangent_point(Hc, P2, r, 1.0), _tangent_point(Hc, C2, r, -1.0)
            dK = K - C2
        l_u, l_d = np.linalg.norm(P2 - D, axis=1), np.linalg.norm(dK, axis=1)
        tD, tK = (P2 - D) / l_u[:, None], dK / l_d[:, None]
        W = -_to_base(tD, e).T  # columns u_i = -t_D: the cables pull P towards the pulleys
        if rigid:
            W = np.vstack([W, np.cross(b - p, W.T).T])
        tau, feasible = tension_distribution(W, f_ext, par["tau_min"], par["tau_max"])
        fc = tau[:, None] * (tD - tK)  # on the sheave, in plane (point pulleys: dead plane ignored)
        if point:
            break
        b_new = np.arctan2(hl * fc[:, 1] - (hl + cx) * wp, hl * fc[:, 0] - cz * wp)
        if np.max(np.abs(b_new - beta)) < tol:
            break
        beta = b_new
    theta = np.arctan2(D[:, 1] - Hc[:, 1], D[:, 0] - Hc[:, 0])
    phi = np.zeros(m) if point else _wrap(tD, tK)
    gamma = theta + phi  # = angle(K - H) up to 2 pi (atan2 wraps there when t_K leans to -rho)
    L_T = l_u + r * phi + (0.0 if par["dead_length"] == "none" else l_d)
    tK3 = (par["A"] - par["C"]) / l_d[:, None] if point else _to_base(tK, e)
    fc3 = tau[:, None] * (_to_base(tD, e) - tK3)  # base frame
    extra = dict(b=b, R=R, pose=np.concatenate([p, roll_pitch_yaw(R)]), W=W, f=f_ext) if rigid else {}
    return dict(
        **extra,
        p=p,
        L_T=L_T,
        tensions=tau,
        feasible=feasible,
        beta=beta,
        gamma=gamma,
        theta=theta,
        phi=phi,
        l_u=l_u,
        l_d=l_d,
        t_D=tD,
        t_K=tK,
        D=D,
        K=K,
        H=Hc,
        e_rho=e,
        iterations=it,
        f_c=fc3,
        f_p=-(fc3 + np.array([0.0, 0.0, -wp])),
    )


# ----------------------------------------------------------------------------- direct geometrico-catenary
def _dead_model(par, EA):
    dl = par["dead_length"]
    EAd = EA if dl == "elastic" else np.full_like(EA, np.inf)
    return EAd, (np.zeros_like(EA) if dl == "none" else par["w"])


def rotation_basis(par, R_d, rtol=1e-12):
    """Orthonormal basis Q (3, k) of the rotation directions that move the platform's points at `R_d`.

    A direction n with `n x R_d B_i = 0` for all i and `n x R_d c = 0` moves neither the cable ends nor the
    weight: its rotation unknown and its moment row vanish identically (all points at p: k = 0, the point
    mass; all on one line through p: k = 2). The DGM solves for `phi = Q z` and the moment rows `Q^T M`.
    """
    q = np.vstack([par["B"], par["c"][None, :]]) @ np.asarray(R_d, float).T
    z = np.zeros(len(q))
    S = np.stack([z, -q[:, 2], q[:, 1], q[:, 2], z, -q[:, 0], -q[:, 1], q[:, 0], z], 1).reshape(-1, 3)  # [q]x
    _, sv, vt = np.linalg.svd(S)
    k = 0 if sv[0] == 0 else int(np.sum(sv > rtol * sv[0]))
    return vt[:k].T


def _platform(x, par, R_d, Q=None):
    """Point mass: `(P, P, None, 3)`. Rigid body: `(p, b, R, 3 + k)`, `R = exp([phi]x) R_d`, `phi = Q z`,
    `z = x[3:3 + k]` (Q default: the identity, `phi = x[3:6]`)."""
    if not is_rigid(par):
        return x[:3], x[:3], None, 3
    Q = np.eye(3) if Q is None else Q
    k = Q.shape[1]
    phi = Q @ x[3 : 3 + k]
    R = Rotation.from_rotvec(phi).as_matrix() @ (np.eye(3) if R_d is None else np.asarray(R_d, float))
    return x[:3], x[:3] + par["B"] @ R.T, R, 3 + k


def dgm_residual(x, par, L_T, EA, R_d=None, Q=None):
    """Scaled residual of the DGM (docs/statics-model.md): per cable 7 rows, then the platform balance.

    Rigid-body `par`: `x = (p, phi, cables)`, `R = exp([phi]x) R_d` (`R_d` default: identity), the cable
    rows at each `b_i`, then the force balance (3) and the moment balance about p (3), in units of m g
    (moments: m g times metres). With `Q` (3, k) (`rotation_basis`): `phi = Q z`, `x = (p, z, cables)`,
    and the moment rows are `Q^T M` (k rows).
    """
    m, F0, dl = par["A"].shape[0], par["mg"], par["dead_length"]
    r, hl, wp, (cx, _, cz) = par["r"], par["h"], par["wp"], par["cog"]
    EAd, wd = _dead_model(par, EA)
    P, b, R, n0 = _platform(x, par, R_d, Q)
    beta, Hu, Vu, Lu, Hd, Vd, Ld = x[n0:].reshape(m, NV).T
    Hu, Vu, Hd, Vd = Hu * F0, Vu * F0, Hd * F0, Vd * F0
    e, P2, C2 = _planes(par, b)
    TuD, VdK = np.hypot(Hu, Vu), Vd + wd * Ld
    TdK = np.hypot(Hd, VdK)
    with np.errstate(divide="ignore", invalid="ignore"):  # T_dK = 0: point pulleys without dead length
        tD, tK = np.stack([Hu, Vu], 1) / TuD[:, None], np.stack([Hd, VdK], 1) / TdK[:, None]
    Xu, Zu = span(Hu, Vu, Lu, EA, par["w"])
    if par["kind"] == "point":
        D = np.zeros((m, 2))
        Xd, Zd = span(Hd, Vd, Ld, EAd, wd)
        dK, phi, mom = _dead_fixed(par), np.zeros(m), beta
    else:
        xp, zp = np.stack([np.cos(beta), np.sin(beta)], 1), np.stack([-np.sin(beta), np.cos(beta)], 1)
        Hc = hl * xp
        D = Hc + r * np.stack([-tD[:, 1], tD[:, 0]], 1)
        K = Hc + r * np.stack([-tK[:, 1], tK[:, 0]], 1)
        Xd, Zd = span_signed(Hd, Vd, Ld, EAd, wd)
        dK, phi = K - C2, _wrap(tD, tK)
        G = (hl + cx) * xp + cz * zp
        mom = (_cross(D, TuD[:, None] * tD) - _cross(K, TdK[:, None] * tK) - wp * G[:, 0]) / (F0 * hl)
    rows = [
        Xu - (P2[:, 0] - D[:, 0]),
        Zu - (P2[:, 1] - D[:, 1]),
        Xd - dK[:, 0],
        Zd - dK[:, 1],
        (TdK - TuD) / F0,
        mom,
        Lu + r * phi + (0.0 if dl == "none" else Ld) - L_T,
    ]
    if dl == "none" and par["kind"] == "point":
        rows[2:5] = [Hd / F0, Vd / F0, Ld]
    VuP = Vu + par["w"] * Lu
    if R is not None:  # rigid body: f_i on the platform at b_i, weight at p + R c
        fi = -Hu[:, None] * e - VuP[:, None] * np.array([0.0, 0.0, 1.0])
        wvec = np.array([0.0, 0.0, -F0])
        force = (fi.sum(0) + wvec) / F0
        moment = (np.cross(b - P, fi).sum(0) + np.cross(R @ par["c"], wvec)) / F0
        if Q is not None:
            moment = Q.T @ moment
        return np.concatenate([np.stack(rows, 1).ravel(), force, moment])
    force = (-(Hu[:, None] * e).sum(0) - np.array([0.0, 0.0, VuP.sum()]) - np.array([0.0, 0.0, F0])) / F0
    return np.concatenate([np.stack(rows, 1).ravel(), force])


def dgm_guess(par, ig, EA):
    """Warm start from the IGM: P = p_ini, straight tensions, unstrained lengths `l / (1 + T / EA)`.

    Rigid body: `(p_ini, phi = 0, cables)`, to be used with `R_d = ig["R"]`.
    """
    F0 = par["mg"]
    EAd, wd = _dead_model(par, EA)
    T, tD, tK = ig["tensions"], ig["t_D"], ig["t_K"]
    Lu, Ld = ig["l_u"] / (1 + T / EA), ig["l_d"] / (1 + T / EAd)
    y = np.stack(
        [
            ig["beta"],
            T * tD[:, 0] / F0,
            T * tD[:, 1] / F0,
            Lu,
            T * tK[:, 0] / F0,
            (T * tK[:, 1] - wd * Ld) / F0,
            Ld,
        ],
        1,
    )
    if par["dead_length"] == "none" and par["kind"] == "point":
        y[:, 4:] = 0.0
    if is_rigid(par):
        return np.concatenate([ig["p"], np.zeros(3), y.ravel()])
    return np.concatenate([ig["p"], y.ravel()])


def direct_geometry_np(par, L_T, E, guess, xtol=1e-13, tol=1e-10, R_d=None) -> dict:
    """DGM (acc. Sec. 2.2) for unstrained lengths `L_T` and moduli `E`, warm-started from the IGM dict.

    `success`: the scaled residual (m, m g) is below `tol` (hybr's own flag is `hybr_success`).
    Rigid-body `par`: unknowns `(p, phi, cables)` with `R = exp([phi]x) R_d`, `R_d` default `guess["R"]`
    (the guess's cable unknowns are from the IGM at that orientation); the result also has "R", "rpy"
    (degrees), "phi", "b", "pose", "moment_residual"; "force_residual" is over force and moment rows.
    """
    m, F0 = par["A"].shape[0], par["mg"]
    EA = np.broadcast_to(np.asarray(E, dtype=float), (m,)) * par["S"]
    L_T = np.asarray(L_T, dtype=float)
    rigid = is_rigid(par)
    x0 = dgm_guess(par, guess, EA)
    if rigid:
        R_d = np.asarray(guess["R"] if R_d is None else R_d, dtype=float)
        Q = rotation_basis(par, R_d)
        k = Q.shape[1]
        x0 = np.concatenate([x0[:3], np.zeros(k), x0[6:]])
        args, nb, n0 = (par, L_T, EA, R_d, None if k == 3 else Q), 3 + k, 3 + k
    else:
        args, nb, n0 = (par, L_T, EA), 3, 3
    sol = root(
        dgm_residual,
        x0,
        args=args,
        method="hybr",
        options=dict(xtol=xtol, maxfev=200 * (NV * m + n0 + 1)),
    )
    res = dgm_residual(sol.x, *args)
    y = sol.x[n0:].reshape(m, NV)
    Hu, Vu = y[:, 1] * F0, y[:, 2] * F0
    VuP = Vu + par["w"] * y[:, 3]
    rmax = float(np.max(np.abs(res)))
    extra = {}
    if rigid:
        Q_used = args[4]  # the basis the solve used (None: phi = z, the full rotation)
        p, b, R, _ = _platform(sol.x, par, R_d, Q_used)
        rpy = roll_pitch_yaw(R)
        extra = dict(
            R=R,
            rpy=rpy,
            phi=(np.eye(3) if Q_used is None else Q_used) @ sol.x[3:n0],
            b=b,
            pose=np.concatenate([p, rpy]),
            rotation_rank=k,
            moment_residual=float(np.max(np.abs(res[len(res) - k :]), initial=0.0)),
        )
    return dict(
        **extra,
        p=sol.x[:3],
        tensions=np.hypot(Hu, Vu),
        tensions_P=np.hypot(Hu, VuP),
        beta=y[:, 0],
        H_u=Hu,
        V_uD=Vu,
        V_uP=VuP,
        L_u=y[:, 3],
        H_d=y[:, 4] * F0,
        V_dC=y[:, 5] * F0,
        L_d=y[:, 6],
        x=sol.x,
        residual=rmax,
        force_residual=float(np.max(np.abs(res[-nb:]))),
        nfev=int(sol.nfev),
        slack=bool(np.any((VuP > 0) | (Hu <= 0))),
        success=rmax <= tol,
        hybr_success=bool(sol.success),
    )


# ----------------------------------------------------------------------------- demo and timing
def _report(par, name, p):
    ig = inverse_geometry_np(par, p)
    dg = direct_geometry_np(par, ig["L_T"], par["E"], ig)
    dp = 1e3 * np.linalg.norm(dg["p"] - ig["p"])
    print(f"  {name} = {np.array2string(ig['p'], precision=2)}  [{par['dead_length']}]")
    print(
        f"    IGM: L_T = {np.array2string(ig['L_T'], precision=6)} m, tensions = "
        f"{np.array2string(ig['tensions'], precision=3)} N, beta = {np.degrees(ig['beta'][0]):.4f} deg, "
        f"{ig['iterations']} iterations, feasible {ig['feasible']}"
    )
    print(
        f"    DGM: p = {np.array2string(dg['p'], precision=6)} m, |p - p_ini| = {dp:.3f} mm, "
        f"tensions at D = {np.array2string(dg['tensions'], precision=3)} N, "
        f"residual {dg['residual']:.1e}, force {dg['force_residual']:.1e} m g, nfev {dg['nfev']}, "
        f"success {dg['success']}"
    )
    return dp


def main():
    from cdpr_jax import load_robot

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="am15")
    ap.add_argument("--poses", type=int, default=50)
    args = ap.parse_args()
    robot = load_robot(args.robot).robot
    P1, P2 = np.array([0.0, 0.0, 0.0]), np.array([0.0, 0.0, 13.25])
    print(f"{args.robot}: Delta p_n = |p(DGM, E_nom) - p_ini| (paper: 19.5 mm at P1, 214.6 mm at P2)")
    for dl in ("elastic", "rigid", "none"):
        par = params_from_robot(robot, dl)
        _report(par, "P1", P1)
        _report(par, "P2", P2)
    par = params_from_robot(robot)
    poses = np.random.default_rng(0).uniform([-6, -6, 0], [6, 6, 13], size=(args.poses, 3))
    t_ig = t_dg = 0.0
    ok = fe = 0
    dps, nfev = [], []
    for p in poses:
        t0 = time.perf_counter()
        ig = inverse_geometry_np(par, p)
        t1 = time.perf_counter()
        dg = direct_geometry_np(par, ig["L_T"], par["E"], ig)
        t2 = time.perf_counter()
        t_ig, t_dg = t_ig + t1 - t0, t_dg + t2 - t1
        fe += ig["feasible"]
        ok += dg["success"] and dg["force_residual"] < 1e-9
        dps.append(1e3 * np.linalg.norm(dg["p"] - p))
        nfev.append(dg["nfev"])
    n = len(poses)
    print(
        f"timing over {n} random poses in [-6, 6] x [-6, 6] x [0, 13] [{par['dead_length']}]: "
        f"IGM {1e3 * t_ig / n:.2f} ms/pose, DGM (hybr) {1e3 * t_dg / n:.2f} ms/pose, "
        f"mean nfev {np.mean(nfev):.0f}; IGM window-feasible {fe}/{n}, DGM converged {ok}/{n}, "
        f"Delta p_n {min(dps):.1f} .. {max(dps):.1f} mm"
    )


if __name__ == "__main__":
    main()
