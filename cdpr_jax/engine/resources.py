"""What a sweep will need, before it starts: memory (what this process may still allocate, from Linux's
`/proc/meminfo` and the cgroup's limit) and a rough time (`estimate_sweep`, `check_fits`)."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

# ----------------------------------------------------------------------------------------------------------
# what a sweep will need: memory and time, before it starts

BASE_BYTES = 512 * 2**20
"""Memory a sweep needs besides its rows (compiling, the runtime's buffers): rough."""

DEFAULT_MEMORY = 4 * 2**30
"""The memory assumed available where the system says nothing (conservative)."""


def _read_int(path: str) -> int | None:
    try:
        text = Path(path).read_text().split()[0]
    except (OSError, IndexError):
        return None
    return int(text) if text.isdigit() else None


def available_memory() -> int:
    """Bytes this process may still allocate, roughly: Linux's `MemAvailable` (else the physical memory,
    `os.sysconf`), no more than what the cgroup's limit leaves (a container); `DEFAULT_MEMORY` where the
    system tells none of these."""
    avail = None
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                avail = int(line.split()[1]) * 1024
                break
    except (OSError, ValueError, IndexError):
        pass
    if avail is None:
        try:
            avail = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        except (ValueError, OSError, AttributeError):
            avail = None
    for limit, usage in (("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
                         ("/sys/fs/cgroup/memory/memory.limit_in_bytes",
                          "/sys/fs/cgroup/memory/memory.usage_in_bytes")):
        cap, used = _read_int(limit), _read_int(usage)
        if cap is not None and cap < 2**60:  # cgroup v1 writes "no limit" as a huge number
            left = max(cap - (used or 0), 0)
            avail = left if avail is None else min(avail, left)
            break
    return int(avail) if avail and avail > 0 else DEFAULT_MEMORY


def _bytes(b: float) -> str:
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if b >= size:
            return f"{b / size:.3g} {unit}"
    return f"{b / 1e3:.3g} kB"


def _duration(s: float) -> str:
    for unit, size in (("days", 86400), ("h", 3600), ("min", 60)):
        if s >= size:
            return f"{s / size:.3g} {unit}"
    return f"{s:.2g} s"


@dataclasses.dataclass(frozen=True)
class SweepEstimate:
    """What a sweep of `rows` rows will need (`estimate_sweep`): peak `memory` (bytes), `seconds` (rough),
    against the `available` memory."""

    rows: int
    memory: int
    seconds: float
    available: int
    unit: str = "rows"
    compile_s: float = 0.0  # included in `seconds`: the programs not compiled yet

    @property
    def fits(self) -> bool:
        return self.memory <= self.available

    def __str__(self) -> str:
        first = f", of which ~{_duration(self.compile_s)} compiling (first run)" if self.compile_s else ""
        return (f"{self.rows} {self.unit}: about {_bytes(self.memory)} of memory ({_bytes(self.available)} "
                f"available), about {_duration(self.seconds)}{first} (rough)")


def estimate_sweep(rows: int, *, bytes_per_row: float, chunk: int, work_bytes_per_row: float,
                   rows_per_s: float, available: int | None = None, unit: str = "rows",
                   compile_s: float = 0.0) -> SweepEstimate:
    """Peak memory of a `run_chunked` sweep of `rows` rows: the assembled result (`bytes_per_row` each),
    one chunk's working memory (`min(chunk, rows)` rows of `work_bytes_per_row`) and `BASE_BYTES`; time at
    `rows_per_s`, plus `compile_s` for the programs not compiled yet. `available` defaults to
    `available_memory()`. The working rows are the padded call (`rows.bucket_size`), not the chunk size: a
    4-row sweep in chunks of 1e12 pads to a few hundred rows."""
    from .rows import bucket_size

    call = bucket_size(min(chunk, rows), chunk) if rows > 0 else 0
    memory = rows * bytes_per_row + call * work_bytes_per_row + BASE_BYTES
    return SweepEstimate(int(rows), int(memory), rows / rows_per_s + compile_s,
                         available_memory() if available is None else int(available), unit, float(compile_s))


def check_fits(estimate: SweepEstimate, what: str = "sweep") -> None:
    """Raise `ValueError` when `estimate` needs more memory than is available."""
    if not estimate.fits:
        raise ValueError(
            f"{what}: {estimate.rows} {estimate.unit} need about {_bytes(estimate.memory)} of memory, more "
            f"than the {_bytes(estimate.available)} available: refused before starting (make it smaller, "
            "or split it into several runs)"
        )
