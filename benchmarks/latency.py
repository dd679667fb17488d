"""Command latency of the `cdpr-jax` CLI in fresh processes, with an empty and a warm persistent
compilation cache.

For each command a fresh temporary cache directory is made; the command runs once in a new process with
`CDPR_JAX_CACHE_DIR=<that dir>` (`empty`: everything is compiled and stored), then again in a new process
with the same directory (`warm`: the compiled programs are loaded). `cdpr-jax --help` does not need the
cache: it runs 3 times and the median is reported (`empty` only). Each run records its wall time
(`time.perf_counter` around `subprocess.run`: interpreter start, imports, compilation or cache loads, the
work and the exit), its exit code, the number of files in the cache directory after it, and the 1-minute
load average before it (the machine may be shared: timings are noisy when it is high).

The children's environment is the parent's, less `CDPR_JAX_CACHE_DIR`, `JAX_COMPILATION_CACHE_DIR` and
`JAX_PERSISTENT_CACHE_*` (so that no user cache leaks in), plus `CDPR_JAX_CACHE_DIR`. They run in a
temporary working directory; `run` writes into a fresh temporary `--out` directory per run. The CLI is
invoked as `python -m cdpr_jax.cli` (the interpreter running this script), or the `cdpr-jax` script next
to it where the module cannot be run (`--cli`).

Commands and targets (s, empty / warm; issue 18): `--help` 0.5; `statics --robot am15 --at 0,0,13.25`
5 / 1.5; `worst-case --robot am15 --at 0,0,0` 10 / 2.5; the README's `design` example 40 (empty); `run`
(the accuracy study) 45 / 10; `design` and `run` are skipped with `--quick`.
`ratio` is measured / target (<= 1: on target). Results go to benchmarks/results/.

Usage: python benchmarks/latency.py [--quick] [--json PATH] [--cli auto|module|script] [--timeout S]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import add_json_argument, load_average, machine_info, write_results  # noqa: E402

# Snapshot before anything here imports JAX or cdpr_jax (cdpr_jax.engine.cache.configure writes to
# os.environ).
PARENT_ENV = dict(os.environ)
CACHE_ENV = "CDPR_JAX_CACHE_DIR"
DROPPED_ENV = ("CDPR_JAX_CACHE_DIR", "JAX_COMPILATION_CACHE_DIR")
DROPPED_PREFIXES = ("JAX_PERSISTENT_CACHE_",)
HELP_REPEATS = 3
STDERR_TAIL = 2000  # characters of a failed run's stderr kept in the JSON

# name, CLI arguments ("{out}": a fresh temporary directory per run), target empty s, target warm s, quick
COMMANDS = [
    ("help", ["--help"], 0.5, None, True),
    ("statics", ["statics", "--robot", "am15", "--at", "0,0,13.25"], 5.0, 1.5, True),
    ("worst-case", ["worst-case", "--robot", "am15", "--at", "0,0,0"], 10.0, 2.5, True),
    ("design", ["design", "--robot", "am15", "--vary", "winch_z_shared,cable_diameter", "--region",
                "-2,2,-2,2,6,9", "--grid", "2,2,2", "--steps", "10", "--write-robot", "{out}/design.toml"],
     40.0, None, False),
    ("run", ["run", "--out", "{out}"], 45.0, 10.0, False),
]


def child_env(cache: Path) -> dict:
    env = {
        k: v for k, v in PARENT_ENV.items() if k not in DROPPED_ENV and not k.startswith(DROPPED_PREFIXES)
    }
    env[CACHE_ENV] = str(cache)
    return env


def count_files(path: Path) -> int:
    return sum(1 for p in path.rglob("*") if p.is_file())


def cli_prefix(mode: str, workdir: Path) -> tuple[list[str], str]:
    """How to start the CLI: `python -m cdpr_jax.cli` if it answers `--help`, else the `cdpr-jax` script."""
    module = [sys.executable, "-m", "cdpr_jax.cli"]
    script = Path(sys.executable).with_name("cdpr-jax")
    if mode == "module":
        return module, "module"
    if mode == "script":
        return [str(script)], "script"
    with tempfile.TemporaryDirectory(prefix="cdpr-latency-probe-") as cache:
        r = subprocess.run(
            [*module, "--help"], env=child_env(Path(cache)), cwd=workdir, capture_output=True, text=True
        )
    if r.returncode == 0 and "usage" in r.stdout.lower():
        return module, "module"
    if not script.exists():
        sys.exit(f"latency: neither `python -m cdpr_jax.cli` nor {script} works:\n{r.stderr[-STDERR_TAIL:]}")
    return [str(script)], "script"


def run_once(prefix: list[str], args: list[str], cache: Path, workdir: Path, timeout: float) -> dict:
    out_dir = None
    if any("{out}" in a for a in args):
        out_dir = Path(tempfile.mkdtemp(prefix="cdpr-latency-out-"))
        args = [a.replace("{out}", str(out_dir)) for a in args]
    load = load_average()
    t0 = time.perf_counter()
    try:
        r = subprocess.run(
            [*prefix, *args], env=child_env(cache), cwd=workdir, capture_output=True, text=True,
            timeout=timeout,
        )
        rc, stderr, timed_out = r.returncode, r.stderr, False
    except subprocess.TimeoutExpired as e:
        rc, timed_out = None, True
        stderr = e.stderr.decode(errors="replace") if isinstance(e.stderr, bytes) else (e.stderr or "")
    wall = time.perf_counter() - t0
    if out_dir is not None:
        shutil.rmtree(out_dir, ignore_errors=True)
    run = {
        "wall_s": wall,
        "exit_code": rc,
        "timed_out": timed_out,
        "cache_files": count_files(cache),
        "load_average_1min_before": load,
    }
    if rc != 0:
        run["stderr_tail"] = stderr[-STDERR_TAIL:]
    return run


def ratio(measured: float | None, target: float | None) -> float | None:
    return None if measured is None or target is None else measured / target


def measure(name, args, t_empty, t_warm, prefix, workdir, timeout) -> dict:
    with tempfile.TemporaryDirectory(prefix=f"cdpr-latency-cache-{name}-") as tmp:
        cache = Path(tmp)
        if args == ["--help"]:  # the cache does not matter, median of a few runs
            runs = [run_once(prefix, args, cache, workdir, timeout) for _ in range(HELP_REPEATS)]
            ok = all(r["exit_code"] == 0 for r in runs)
            empty = statistics.median(r["wall_s"] for r in runs)
            warm = None
            phases = {"runs": runs}
        else:
            e = run_once(prefix, args, cache, workdir, timeout)
            w = run_once(prefix, args, cache, workdir, timeout)
            ok = e["exit_code"] == 0 and w["exit_code"] == 0
            empty, warm = e["wall_s"], w["wall_s"]
            phases = {"empty_run": e, "warm_run": w}
    return {
        "name": name,
        "command": ["cdpr-jax", *args],
        "ok": ok,
        "empty_s": empty,
        "warm_s": warm,
        "target_empty_s": t_empty,
        "target_warm_s": t_warm,
        "ratio_empty": ratio(empty, t_empty),
        "ratio_warm": ratio(warm, t_warm),
        "cache_files_empty": (phases.get("empty_run") or phases["runs"][-1])["cache_files"],
        "cache_files_warm": phases["warm_run"]["cache_files"] if "warm_run" in phases else None,
        **phases,
    }


def _f(x, fmt):
    return "-" if x is None else format(x, fmt)


def print_row(c: dict) -> None:
    files = _f(c["cache_files_empty"], "d")
    if c["cache_files_warm"] is not None:
        files += f" -> {c['cache_files_warm']}"
    print(
        f"{c['name']:<11s} {_f(c['empty_s'], '8.2f'):>8s} {_f(c['warm_s'], '8.2f'):>8s} "
        f"{_f(c['target_empty_s'], '7.1f'):>7s} {_f(c['target_warm_s'], '7.1f'):>7s} "
        f"{_f(c['ratio_empty'], '7.1f'):>7s} {_f(c['ratio_warm'], '7.1f'):>7s}  {files:<12s}"
        f"{'' if c['ok'] else ' FAILED (see stderr_tail in the JSON)'}",
        flush=True,
    )


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="skip `cdpr-jax run` (the accuracy study, minutes)")
    ap.add_argument(
        "--cli", choices=("auto", "module", "script"), default="auto",
        help="auto (default): `python -m cdpr_jax.cli` if it works, else the cdpr-jax script",
    )
    ap.add_argument("--timeout", type=float, default=1800.0, help="per-run timeout in seconds (default 1800)")
    add_json_argument(ap, "latency")
    args = ap.parse_args(argv)
    load = load_average()

    commands = [c for c in COMMANDS if c[4] or not args.quick]
    with tempfile.TemporaryDirectory(prefix="cdpr-latency-cwd-") as wd:
        workdir = Path(wd)
        prefix, mode = cli_prefix(args.cli, workdir)
        print(f"CLI: {' '.join(prefix)}  (fresh process per run; ratio = measured / target)", flush=True)
        print(
            f"{'command':<11s} {'empty s':>8s} {'warm s':>8s} {'tgt emp':>7s} {'tgt wrm':>7s} "
            f"{'r empty':>7s} {'r warm':>7s}  cache files"
        )
        results = []
        for name, cargs, t_empty, t_warm, _ in commands:
            c = measure(name, cargs, t_empty, t_warm, prefix, workdir, args.timeout)
            results.append(c)
            print_row(c)

    out = {
        "benchmark": "latency",
        "timestamp": datetime.now(UTC).isoformat(),
        "machine": machine_info(load),  # imports JAX in this process only now, after the children ran
        "quick": args.quick,
        "cli": {"mode": mode, "argv_prefix": prefix},
        "help_repeats": HELP_REPEATS,
        "targets": {c[0]: {"empty_s": c[2], "warm_s": c[3]} for c in COMMANDS},
        "commands": results,
    }
    path = write_results("latency", out, args.json)
    print(f"wrote {path}")
    return 0 if all(c["ok"] for c in results) else 1


if __name__ == "__main__":
    sys.exit(main())
