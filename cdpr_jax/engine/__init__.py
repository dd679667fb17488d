"""The engine: rows and devices (`engine.rows`, the call policy), long sweeps on disk (`engine.io`) and
what they need (`engine.resources`). It knows nothing of cables; every batched solve and every sweep of
the package goes through it. The public names of the three modules are re-exported here."""

from . import io, resources, rows
from .io import (
    LOCK_NAME,
    MANIFEST_FLUSH_S,
    POINTS,
    TMP_MARK,
    DirectoryBusy,
    digest,
    dir_lock,
    remove_stale_temps,
    run_chunked,
    write_atomic,
)
from .resources import BASE_BYTES, DEFAULT_MEMORY, SweepEstimate, available_memory, check_fits, estimate_sweep
from .rows import (
    RETRY_ROWS,
    RETRY_SMALL,
    SMALL,
    batch_sharding,
    bucket_size,
    concat_rows,
    device_count,
    device_map,
    map_rows,
    n_rows,
    pad_rows,
    put_rows,
    retry_call,
    solve_rows,
    take_rows,
)

__all__ = [
    "io", "resources", "rows",
    "LOCK_NAME", "MANIFEST_FLUSH_S", "POINTS", "TMP_MARK", "DirectoryBusy", "digest", "dir_lock",
    "remove_stale_temps", "run_chunked", "write_atomic",
    "BASE_BYTES", "DEFAULT_MEMORY", "SweepEstimate", "available_memory", "check_fits", "estimate_sweep",
    "RETRY_ROWS", "RETRY_SMALL", "SMALL", "batch_sharding", "bucket_size", "concat_rows", "device_count",
    "device_map", "map_rows", "n_rows", "pad_rows", "put_rows", "retry_call", "solve_rows", "take_rows",
]
