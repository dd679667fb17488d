"""`cdpr-jax robots`: list the built-in robot presets."""

from __future__ import annotations


def handle(args) -> int:
    from ..robot_file import list_presets

    for name, desc in list_presets():
        print(f"{name:14s} {desc}")
    return 0
