"""The benchmarks' shared edges: the machine description stored with every result, the load average and
peak memory, and the results files (`benchmarks/results/<name>-<UTC timestamp>.json` plus
`<name>-latest.json`, overwritten by every full run; a `--quick` run writes
`<name>-quick-<UTC timestamp>.json` and leaves `<name>-latest.json`, the last full run's, alone)."""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

RESULTS = Path(__file__).resolve().parent / "results"


def first_and_best(fn, repeat: int = 3) -> tuple[float, float, object]:
    """`(first_s, best_s, result)` of `fn()` (blocked until ready) over `1 + repeat` calls: the first call
    (compile, or load from the cache) and the best steady one."""
    import jax

    t0 = time.perf_counter()
    out = jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - t0)
    return first, best, out


def load_average() -> float | None:
    """1-minute load average (the machine may be shared: timings are noisy when it is high)."""
    try:
        return os.getloadavg()[0]
    except (AttributeError, OSError):
        return None


def rss_mb() -> float:
    """Peak resident memory of this process (MB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def machine_info(load_at_start: float | None) -> dict:
    import jax
    import scipy

    dev = jax.devices()[0]
    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:
        affinity = os.cpu_count()
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "python": sys.version.split()[0],
        "cpu_count": os.cpu_count(),
        "cpu_affinity": affinity,
        "jax_version": jax.__version__,
        "numpy_version": np.__version__,
        "scipy_version": scipy.__version__,
        "device": f"{dev.platform}:{dev.device_kind}",
        "n_devices": jax.device_count(),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "load_average_1min_at_start": load_at_start,
    }


def add_json_argument(ap: argparse.ArgumentParser, name: str) -> None:
    ap.add_argument(
        "--json",
        type=Path,
        default=None,
        help=f"output JSON (default: benchmarks/results/{name}-<UTC timestamp>.json, overwriting "
        f"{name}-latest.json; with --quick: {name}-quick-<UTC timestamp>.json, {name}-latest.json untouched)",
    )


def write_results(name: str, out: dict, path: Path | None = None, *, quick: bool = False) -> Path:
    """Write `out` to `path` (default `RESULTS/<name>-<UTC timestamp>.json`) and, for a full run, to
    `RESULTS/<name>-latest.json`. A quick run (`quick`: smaller sizes, not comparable) defaults to
    `RESULTS/<name>-quick-<UTC timestamp>.json` and never replaces `<name>-latest.json`."""
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    default = RESULTS / f"{name}-quick-{stamp}.json" if quick else RESULTS / f"{name}-{stamp}.json"
    path = Path(path) if path is not None else default
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(out, indent=2) + "\n"
    path.write_text(text)
    if not quick:
        RESULTS.mkdir(parents=True, exist_ok=True)
        (RESULTS / f"{name}-latest.json").write_text(text)
    return path
