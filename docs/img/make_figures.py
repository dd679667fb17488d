"""Figures of docs/robot-file.md: the universal-joint pulley in its cable plane, and seen from above.

    python docs/img/make_figures.py        # writes docs/img/pulley_frame.png and docs/img/pulley_top.png

Only numpy and matplotlib: the geometry is drawn from the formulas of docs/statics-model.md with the
`am15` pulley (sheave radius 50 mm, lever arm 104 mm, centre of gravity (-33.4, 0, 0) mm). The lever
elevation beta is set by hand (-35 deg) instead of the moment balance, and the cable segments are cut
short, so that everything fits on one picture.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
R = 50.0  # sheave radius r_p (mm)
ARM = 104.0  # lever arm |h| (mm)
COG = (-33.4, 0.0)  # (c_x, c_z) of the am15 pulley (mm), pulley frame
BETA = np.radians(-35.0)  # lever elevation, drawn (the model gets it from the moment balance)
C = np.array([0.0, -330.0])  # winch exit, straight below A (really ~15 m below: cut short)
P = np.array([330.0, -300.0])  # platform direction (cut short)


def tangent(H, Q, sign):
    """Tangent point on the sheave (centre H, radius R) of the line from Q: psi_Q + sign * delta_Q."""
    d = Q - H
    psi, delta = np.arctan2(d[1], d[0]), np.arccos(R / np.linalg.norm(d))
    a = psi + sign * delta
    return H + R * np.array([np.cos(a), np.sin(a)])


def arrow(ax, start, vec, text, color, offset=(4, 4)):
    ax.annotate(
        "", xy=start + vec, xytext=start, arrowprops=dict(arrowstyle="-|>", color=color, lw=1.6)
    )
    ax.annotate(text, start + vec, textcoords="offset points", xytext=offset, color=color, fontsize=10)


def finish(fig, ax, name: str, xlim, ylim, labels, title: str, legend_loc: str) -> Path:
    """Equal axes, limits, labels, title and legend; write `docs/img/<name>` and close the figure."""
    ax.set_aspect("equal")
    ax.set_xlim(*xlim)
    ax.set_ylim(*ylim)
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    ax.set_title(title, fontsize=10)
    ax.legend(loc=legend_loc, fontsize=8)
    fig.tight_layout()
    out = HERE / name
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def pulley_frame() -> Path:
    x_pul = np.array([np.cos(BETA), np.sin(BETA)])
    z_pul = np.array([-np.sin(BETA), np.cos(BETA)])
    A = np.zeros(2)
    H = ARM * x_pul
    D = tangent(H, P, +1.0)  # exit towards P (statics-model.md: psi_P + delta_P)
    K = tangent(H, C, -1.0)  # entry from the winch (psi_C - delta_C)
    G = H + COG[0] * x_pul + COG[1] * z_pul

    fig, ax = plt.subplots(figsize=(7.5, 6.2))
    t = np.linspace(0, 2 * np.pi, 300)
    ax.fill(H[0] + R * np.cos(t), H[1] + R * np.sin(t), color="0.93", ec="k", lw=1)
    # wrapped arc, from K over the top to D (clockwise)
    a_k, a_d = np.arctan2(*(K - H)[::-1]), np.arctan2(*(D - H)[::-1])
    arc = np.linspace(a_k, a_d - (2 * np.pi if a_d > a_k else 0.0), 100)
    ax.plot(H[0] + R * np.cos(arc), H[1] + R * np.sin(arc), color="C0", lw=2.5)
    ax.plot(*np.stack([C, K]).T, color="0.45", lw=2.5, label="dead segment C -> K (from the winch)")
    ax.plot(*np.stack([D, P]).T, color="C0", lw=2.5, label="useful segment D -> P (to the platform)")
    ax.plot(*np.stack([A, H]).T, color="C3", lw=5, solid_capstyle="round", label="lever arm A -> H, |h|")
    ax.axvline(0.0, color="k", lw=0.6, ls=":")
    ax.text(3, -300, "vertical through A\n(rotation axis of alpha)", fontsize=8, va="bottom")
    ax.axhline(0.0, color="k", lw=0.4, ls=":")

    for name, q, off in (("A", A, (-16, 8)), ("H", H, (6, -12)), ("K", K, (-16, -4)), ("D", D, (6, 2)),
                         ("C", C, (6, 0)), ("P", P, (6, 0))):
        ax.plot(*q, "ko", ms=4)
        ax.annotate(name, q, textcoords="offset points", xytext=off, fontsize=11, weight="bold")
    ax.plot(*G, marker="o", ms=9, mfc="gold", mec="k")
    ax.annotate(f"G: cog_m = ({COG[0]:g}, 0, {COG[1]:g}) mm\nc_x < 0: from H back towards A",
                G, textcoords="offset points", xytext=(-165, 95), fontsize=9,
                arrowprops=dict(arrowstyle="-", color="0.3", lw=0.8))

    arrow(ax, H, 70 * x_pul, "x_pul", "C2", offset=(2, -12))
    arrow(ax, H, 70 * z_pul, "z_pul", "C2", offset=(4, 0))
    ax.plot(*H, marker="o", ms=11, mfc="none", mec="C2")
    ax.annotate("y_pul (at H): normal to the sheave\nplane; cog_m's y must be 0", H,
                textcoords="offset points", xytext=(-190, -110), fontsize=8, color="C2",
                arrowprops=dict(arrowstyle="-", color="C2", lw=0.6))
    arc_b = np.linspace(0.0, BETA, 30)
    ax.plot(45 * np.cos(arc_b), 45 * np.sin(arc_b), color="C3", lw=1)
    ax.text(48, 2, "beta < 0", color="C3", fontsize=9)

    return finish(fig, ax, "pulley_frame.png", (-190, 380), (-345, 170),
                  ("rho (mm): horizontal, from A towards P", "z - z_A (mm)"),
                  "Universal-joint pulley in its cable plane (the vertical plane through A and P)\n"
                  "pulley frame: origin H, x_pul along A -> H, z_pul perpendicular, 'up' in the plane",
                  "upper right")


def pulley_top() -> Path:
    A = np.array([[7.5, 7.5], [-7.5, 7.5], [-7.5, -7.5], [7.5, -7.5]])
    centroid = A.mean(axis=0)
    P = np.array([-2.0, 3.5])
    i = 0
    zero = (centroid - A[i]) / np.linalg.norm(centroid - A[i])
    e_rho = (P - A[i]) / np.linalg.norm(P - A[i])
    alpha = np.arctan2(zero[0] * e_rho[1] - zero[1] * e_rho[0], zero @ e_rho)

    fig, ax = plt.subplots(figsize=(6.2, 5.6))
    ax.plot(*np.vstack([A, A[:1]]).T, color="0.7", lw=1, ls="--")
    for j, a in enumerate(A):
        ax.plot(*a, "ks", ms=6)
        ax.annotate(f"A_{j + 1} (C_{j + 1} below)", a, textcoords="offset points",
                    xytext=(-40 if a[0] > 0 else 6, 8 if a[1] > 0 else -14), fontsize=8)
    ax.plot(*centroid, "k+", ms=10)
    ax.annotate("centroid of the A_j", centroid, textcoords="offset points", xytext=(6, -12), fontsize=8)
    ax.plot(*P, "ro")
    ax.annotate("P", P, textcoords="offset points", xytext=(6, 4), color="r")
    ax.plot(*np.stack([A[i], A[i] + 7.5 * zero]).T, "k", lw=1)
    ax.text(*(A[i] + 7.7 * zero), "alpha = 0", fontsize=8, ha="right", va="top")
    ax.plot(*np.stack([A[i], P]).T, color="C0", lw=2, label="sheave plane of pulley 1 (contains P)")
    arc = np.linspace(np.arctan2(zero[1], zero[0]), np.arctan2(zero[1], zero[0]) + alpha, 30)
    ax.plot(A[i, 0] + 3.0 * np.cos(arc), A[i, 1] + 3.0 * np.sin(arc), color="C3")
    ax.text(A[i, 0] - 2.4, A[i, 1] - 3.4, f"alpha_1 = {np.degrees(alpha):.0f} deg", color="C3", fontsize=9)
    return finish(fig, ax, "pulley_top.png", (-9.5, 9.5), (-9.5, 9.5), ("x (m)", "y (m)"),
                  "Seen from above (am15): the pulley turns about the vertical\nthrough A_i; "
                  "a winch exit on that vertical stays in the sheave plane", "lower left")


def _rpy(roll, pitch, yaw):
    """R = Rz(yaw) Ry(pitch) Rx(roll), degrees (docs/robot-file.md's convention)."""
    a, b, c = np.radians([roll, pitch, yaw])
    Rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    Ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    Rz = np.array([[np.cos(c), -np.sin(c), 0], [np.sin(c), np.cos(c), 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def platform_frame() -> Path:
    """The base frame, a rigid platform's frame at the pose (p, R), its attachment points B_i (platform
    frame) at b_i = p + R B_i, its centre of mass p + R c, and two cables to their exits A_i."""
    B = np.array([[sx * 0.5, sy * 0.5, sz * 0.25] for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1))
                  for sz in (1, -1)])
    c = np.array([0.0, 0.0, -0.1])
    p = np.array([1.6, 1.0, 1.2])
    R = _rpy(10.0, -15.0, 25.0)
    b = p + B @ R.T
    fig = plt.figure(figsize=(6.4, 5.6), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    for k, (axis, name) in enumerate(zip(np.eye(3), "XYZ", strict=True)):
        ax.quiver(0, 0, 0, *(0.9 * axis), color="k", arrow_length_ratio=0.12)
        ax.text(*(1.0 * axis), f"{name} (base)", fontsize=8)
        ax.quiver(*p, *(0.7 * R[:, k]), color="C3", arrow_length_ratio=0.15)
        ax.text(*(p + 0.78 * R[:, k]), f"{name.lower()} (platform)", color="C3", fontsize=8)
    for i in range(8):
        for j in range(i + 1, 8):
            if np.sum(np.abs(B[i] - B[j]) > 1e-9) == 1:  # the box's edges
                ax.plot(*b[[i, j]].T, color="C3", lw=1)
    ax.scatter(*b.T, color="C3", s=14)
    for i in (0, 2):
        ax.text(*b[i], f" b_{i + 1} = p + R B_{i + 1}", fontsize=7, color="C3")
    cg = p + R @ c
    ax.scatter(*cg, marker="x", color="C2", s=40)
    ax.text(*cg, " p + R c", color="C2", fontsize=8)
    ax.scatter(*p, color="k", s=14)
    ax.plot(*np.stack([np.zeros(3), p]).T, "k:", lw=1)
    ax.text(*(0.5 * p), " p", fontsize=9)
    A = np.array([[3.5, 3.0, 3.0], [-0.6, 3.0, 3.0]])
    for i, k in enumerate((0, 2)):
        ax.plot(*np.stack([b[k], A[i]]).T, color="C0", lw=1.5)
        ax.scatter(*A[i], color="C0", s=14)
        ax.text(*A[i], f" A_{k + 1}", color="C0", fontsize=8)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_box_aspect((1, 1, 0.9))
    ax.set_title("The platform frame: pose p, R = Rz(yaw) Ry(pitch) Rx(roll)\n"
                 "(here roll 10, pitch -15, yaw 25 deg)", fontsize=9)
    out = HERE / "platform_frame.png"
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


if __name__ == "__main__":
    for path in (pulley_frame(), pulley_top(), platform_frame()):
        print(path)
