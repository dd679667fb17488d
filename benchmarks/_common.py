"""The benchmarks' shared edges: the machine description stored with every result, the load average and
memory (the process's peak, and the current and peak resident sizes with a resettable peak, so that a
case's own growth is visible), and the results files (`benchmarks/results/<name>-<UTC timestamp>.json` plus
`<name>-latest.json`, overwritten by every full run without `--json`; a `--quick` run writes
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


def _proc_status_mb(*keys: str) -> dict[str, float | None]:
    """The `/proc/self/status` sizes `keys` (`VmRSS`, `VmHWM`, ...) in MB; None where there is no procfs."""
    out: dict[str, float | None] = dict.fromkeys(keys)
    try:
        with open("/proc/self/status") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key in out:
                    out[key] = float(value.split()[0]) / 1024.0  # kB
    except OSError:
        pass
    return out


def reset_peak_memory() -> bool:
    """Reset the process's peak resident size (`VmHWM`) to its current one (Linux: `5` written to
    `/proc/self/clear_refs`); False where that is not possible (the peak then stays the process's)."""
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")
        return True
    except OSError:
        return False


def memory_mb() -> dict[str, float | None]:
    """`{"rss": current, "peak": peak since the last reset_peak_memory}` resident sizes (MB); without
    procfs, both the monotonic `ru_maxrss`."""
    mem = _proc_status_mb("VmRSS", "VmHWM")
    if mem["VmRSS"] is None or mem["VmHWM"] is None:
        return {"rss": rss_mb(), "peak": rss_mb()}
    return {"rss": mem["VmRSS"], "peak": mem["VmHWM"]}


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
        help=f"output JSON, and only there (default: benchmarks/results/{name}-<UTC timestamp>.json, "
        f"overwriting {name}-latest.json; with --quick: {name}-quick-<UTC timestamp>.json, "
        f"{name}-latest.json untouched)",
    )


def write_results(name: str, out: dict, path: Path | None = None, *, quick: bool = False) -> Path:
    """Write `out` to `path`, and only there (a test's or `gpu.sh`'s run leaves the stored results alone);
    by default to `RESULTS/<name>-<UTC timestamp>.json` and, for a full run, `RESULTS/<name>-latest.json`.
    A quick run (`quick`: smaller sizes, not comparable) defaults to
    `RESULTS/<name>-quick-<UTC timestamp>.json` and never replaces `<name>-latest.json`."""
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    default = RESULTS / f"{name}-quick-{stamp}.json" if quick else RESULTS / f"{name}-{stamp}.json"
    given = path is not None
    path = Path(path) if given else default
    path.parent.mkdir(parents=True, exist_ok=True)
    text = json.dumps(out, indent=2) + "\n"
    path.write_text(text)
    if not quick and not given:
        RESULTS.mkdir(parents=True, exist_ok=True)
        (RESULTS / f"{name}-latest.json").write_text(text)
    return path


def _fmt(x, spec: str) -> str:
    return "-" if x is None else format(x, spec)


def summarise(directory: Path | str) -> str:
    """A short text summary of the `statics.json`, `dynamics.json` and `worst_case.json` in `directory`
    (as `benchmarks/gpu.sh` writes them; a missing or unreadable one is named as such)."""
    directory = Path(directory)
    lines = []
    for name in ("statics", "dynamics", "worst_case"):
        path = directory / f"{name}.json"
        try:
            res = json.loads(path.read_text())
        except (OSError, ValueError) as e:
            lines.append(f"{name}: no result ({type(e).__name__}: {path})")
            continue
        mach = res.get("machine", {})
        lines.append(f"{name}: {mach.get('device')} x{mach.get('n_devices')}, load at start "
                     f"{_fmt(mach.get('load_average_1min_at_start'), '.1f')}")
        for c in res.get("cases", []):
            if name == "statics":
                lines.append(f"  n={c['n']:>9d}  {c['cdpr_jax_per_s']:12.4g}/s  "
                             f"{c['us_per_pose']:8.3f} us/pose  x{c['ratio']:.0f} scipy  "
                             f"max|dp| {c['max_abs_diff_m']:.1e} m  "
                             f"rss peak {_fmt(c.get('rss_peak_mb'), '.0f')} MB")
            elif name == "dynamics":
                lines.append(f"  n={c['n']:>6d}  {c['cdpr_jax_traj_per_s']:10.4g} traj/s  x{c['ratio']:.0f} "
                             f"solve_ivp  max|dp| {c['max_abs_diff_m']:.1e} m  steps {c['steps']}")
            else:
                within = None if c.get("frac_within") is None else 100 * c["frac_within"]
                lines.append(f"  k={c['params']:>2d} n={c['n']:>6d} {c['method']:<10s} {c['per_s']:10.4g} "
                             f"poses/s  within 0.1 %: {_fmt(within, '.2f')} %")
        if name == "statics":
            lines.append(f"  time per pose spread {100 * res['time_per_pose_spread']:.1f} %")
            if "resident" in res:
                r = res["resident"]
                lines.append(f"  resident (fast solver, inputs on the device): {r['per_s']:.4g}/s at "
                             f"n={r['n']} (target 1e7/s on one H100)")
    return "\n".join(lines)


def set_host_devices(ap: argparse.ArgumentParser, n: int | None) -> int:
    """`n` XLA host devices (`--xla_force_host_platform_device_count`, set in `XLA_FLAGS` before JAX is
    imported) for a `--host-devices` option; None or 1: JAX's default, one. Returns the device count."""
    n = 1 if n is None else n
    if n < 1:
        ap.error(f"--host-devices: expected a positive integer, got {n}")
    if n > 1:
        if "jax" in sys.modules:
            raise RuntimeError("--host-devices must be set before JAX is imported")
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                                   + f" --xla_force_host_platform_device_count={n}").strip()
    return n


def finish(name: str, args: argparse.Namespace, load: float | None, cases: list, **fields) -> int:
    """Write a benchmark's results (`write_results`: its name, date, machine, `fields`, cases and the load
    at the end), print where, and return 0 (the exit status)."""
    out = {"benchmark": name, "date": datetime.now(UTC).isoformat(timespec="seconds"), **fields,
           "machine": machine_info(load), "cases": cases, "load_average_1min_at_end": load_average()}
    path = write_results(name, out, args.json, quick=args.quick)
    print(f"wrote {path}")
    return 0
