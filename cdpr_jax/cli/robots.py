"""`cdpr-jax robots`: list the built-in robot presets (`--json`: with their cables, pulleys, dead-length
model and frame)."""

from __future__ import annotations

import argparse

HELP = "list the built-in robot presets"
"""The one-line help of `cdpr-jax robots` (also its description)."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of `cdpr-jax robots` (no JAX: `--help` does not import it)."""
    p.add_argument("--json", action="store_true", help="print the presets as JSON")


def handle(args) -> int:
    from ..model.robot_file import list_presets

    presets = list_presets()
    if not getattr(args, "json", False):
        for name, desc in presets:
            print(f"{name:14s} {desc}")
        return 0
    import numpy as np

    from ..model.robot_file import load_robot
    from .common import json_text

    out = []
    for name, desc in presets:
        r = load_robot(name).robot
        out.append({"name": name, "description": desc, "n_cables": r.n_cables, "pulley": r.pulley.kind,
                    "dead_length": r.dead_length, "mass_kg": float(np.asarray(r.mass)),
                    "frame_min_m": np.asarray(r.frame_min).tolist(),
                    "frame_max_m": np.asarray(r.frame_max).tolist()})
    print(json_text({"presets": out}))
    return 0
