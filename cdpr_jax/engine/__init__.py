"""The engine, the ground floor of the package: rows and devices (`engine.rows`, the call policy), long
sweeps on disk (`engine.io`) and where their chunks run (`engine.executors`: this process or a Dask
cluster), what they need (`engine.resources`), the persistent compilation cache
(`engine.cache`), exported programs (`engine.exported`) and the program catalogue's mechanism
(`engine.programs`). It knows nothing of cables; every batched solve and every sweep of the package goes
through it. The public names of rows, io and resources are re-exported here, lazily: `cdpr_jax` imports
`engine.cache` before JAX is imported."""

from ..core.lazy import exports as _lazy

_EXPORTS = {
    "executors": ("ClusterError", "DaskExecutor", "Executor", "InProcess"),
    "io": (
        "LOCK_NAME", "MANIFEST_FLUSH_S", "POINTS", "TMP_MARK", "DirectoryBusy", "digest", "dir_lock",
        "remove_stale_temps", "run_chunked", "write_atomic",
    ),
    "resources": (
        "BASE_BYTES", "DEFAULT_MEMORY", "SweepEstimate", "available_memory", "check_fits", "estimate_sweep",
    ),
    "rows": (
        "RETRY_ROWS", "RETRY_SMALL", "SMALL", "batch_mesh", "batch_sharding", "bucket_size", "concat_rows",
        "device_count", "device_map", "map_rows", "n_rows", "pad_rows", "put_rows", "retry_call",
        "solve_rows", "solve_rows_counted", "take_rows",
    ),
}
__getattr__, __dir__, __all__ = _lazy(
    __name__, _EXPORTS, ("cache", "executors", "exported", "io", "programs", "resources", "rows")
)
