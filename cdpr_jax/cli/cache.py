"""`cdpr-jax cache info | clear`: what the persistent compilation cache holds, and emptying it.

`info` lists the package's exported programs (name, rows per call, size, trace and compile seconds of the
process that made them, the solver settings they were made for) and a summary of JAX's compiled programs
by name; `--json` prints every entry. `clear` removes everything (always safe: a later run compiles
again).
"""

from __future__ import annotations

import argparse

HELP = "list (info) or empty (clear) the persistent compilation cache"
"""The one-line help of `cdpr-jax cache` (also its description)."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of `cdpr-jax cache`."""
    p.add_argument("action", choices=["info", "clear"], help="info: list the programs; clear: remove them")
    p.add_argument("--json", action="store_true", help="info: every entry as JSON")


def handle(args) -> int:
    from ..engine import cache
    from .common import json_text

    path = cache.cache_dir()
    if path is None:
        print("the persistent compilation cache is off (CDPR_JAX_CACHE_DIR=off or --no-cache)")
        return 0
    if args.action == "clear":
        files, size = cache.clear(path)
        print(f"removed {files} files ({size / 1e6:.1f} MB) from {path}")
        return 0
    entries = cache.programs(path)
    if args.json:
        print(json_text({"dir": str(path), "programs": entries}))
        return 0
    exported = [e for e in entries if e["kind"] == "exported"]
    xla = [e for e in entries if e["kind"] == "xla"]
    print(f"{path}: {len(exported)} exported programs, {len(xla)} compiled programs, "
          f"{sum(e['bytes'] for e in entries) / 1e6:.1f} MB")
    if exported:
        print(f"{'program':12s} {'rows':>6s} {'MB':>6s} {'trace s':>8s} {'compile s':>10s}  settings")
        for e in sorted(exported, key=lambda e: (e["name"], e.get("rows", 0))):
            t, c = e.get("trace_s"), e.get("compile_s")
            print(f"{e['name']:12s} {e.get('rows', 0):>6d} {e['bytes'] / 1e6:>6.2f} "
                  f"{'-' if t is None else f'{t:.1f}':>8s} {'-' if c is None else f'{c:.1f}':>10s}  "
                  f"{e.get('static', '')[:60]}")
    by_name: dict[str, list] = {}
    for e in xla:
        by_name.setdefault(e["name"], []).append(e)
    if by_name:
        print(f"{'compiled (by name)':28s} {'count':>5s} {'MB':>7s} {'compile s':>10s}")
        for name, es in sorted(by_name.items(), key=lambda kv: -sum(e["bytes"] for e in kv[1]))[:20]:
            secs = sum(e["compile_s"] or 0.0 for e in es)
            print(f"{name[:28]:28s} {len(es):>5d} {sum(e['bytes'] for e in es) / 1e6:>7.2f} {secs:>10.0f}")
    return 0
