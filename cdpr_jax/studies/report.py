"""What the studies share to write their reports: JSON with non-finite numbers as null (`json_safe`,
`json_text`) and the runs of a flagged sample (`intervals`). Numpy only, no JAX: the command line's
`--help` and text output import it too."""

from __future__ import annotations

import json
import math

import numpy as np


def json_safe(obj):
    """`obj` with every non-finite float as None (JSON null) and numpy scalars and arrays as Python's."""
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def json_text(obj) -> str:
    """Strict JSON text of `obj` (`json_safe`: a failed run's NaN is null; the statuses say why)."""
    return json.dumps(json_safe(obj), indent=2, allow_nan=False)


def intervals(ts: np.ndarray, bad: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs `[a, b]` (sample indices, inclusive) where `bad` is true."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], bad.astype(int), [0]])))
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2], strict=True)]
