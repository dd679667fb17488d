"""`cdpr-jax show`: a robot at one pose, drawn (`plotting.robot.robot_figure`): the frame, the pulleys, the
sagging cables of the direct model at the inverse model's lengths and the platform, so that a user can
check a robot file by eye. The pose's models run as `statics` runs them (`statics_report`'s batch calls);
a pose the direct model cannot solve is drawn with the inverse model's straight cables and says so.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .common import parse_pose, robot_from_args, use_agg
from .options import statics_args

HELP = "draw a robot at one pose (frame, pulleys, sagging cables, platform) to check a robot file by eye"
"""The one-line help of `cdpr-jax show` (also its description)."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of `cdpr-jax show` (no JAX: `--help` does not import it)."""
    statics_args(p)
    p.add_argument("--at", required=True, metavar="X,Y,Z[,ROLL,PITCH,YAW]",
                   help="platform pose: x,y,z (m) for a point mass, x,y,z,roll,pitch,yaw (m, degrees) for a "
                        "rigid-body platform")
    p.add_argument("--sag-scale", type=float, default=1.0, metavar="K",
                   help="draw each cable's sag (its deviation from the chord) K times (millimetres on metres "
                        "are invisible at scale 1)")
    p.add_argument("--out", default="robot.png", metavar="F.png",
                   help="the figure's file (png, pdf or svg by its suffix)")


def handle(args) -> int:
    import jax
    import numpy as np

    from ..batch import direct_batch, inverse_batch
    from ..core import status
    from ..plotting.robot import robot_figure

    use_agg()
    _, robot, E = robot_from_args(args)
    if E is not None:
        robot = robot.with_modulus(E)
    pose = np.asarray(parse_pose(robot, args.at), dtype=float)
    out = Path(args.out)
    if not (np.isfinite(args.sag_scale) and args.sag_scale >= 0):
        raise ValueError(f"--sag-scale: expected a finite number >= 0, got {args.sag_scale}")
    if out.suffix.lstrip(".") not in ("png", "pdf", "svg"):
        raise ValueError(f"--out: the suffix says the format: .png, .pdf or .svg, got {args.out!r}")
    first = lambda tree: jax.tree_util.tree_map(lambda x: np.asarray(x)[0], tree)  # noqa: E731
    inv_b = inverse_batch(robot, pose[None])
    inv, dg = first(inv_b), first(direct_batch(robot, inv_b.lengths, None, inv_b))
    dp = 1e3 * np.linalg.norm(np.asarray(dg.p) - pose[:3])
    title = (f"{robot.name} at {', '.join(f'{v:g}' for v in pose)}: inverse {status.name(inv.status)}, "
             f"direct {status.name(dg.status)}" + (f", dp_n {dp:.1f} mm" if np.isfinite(dp) else ""))
    out.parent.mkdir(parents=True, exist_ok=True)
    path = robot_figure(robot, inv, dg, out, title=title, sag_scale=args.sag_scale)
    print(f"wrote {path} ({title})")
    if not np.all(np.isfinite(np.asarray(dg.p))):
        print("cdpr-jax: warning: the direct model has no solution at the inverse model's lengths: the "
              "cables are drawn straight (see `cdpr-jax statics`)", file=sys.stderr)
    return 0
