"""One status type for every solve of the package (as optimistix's `RESULTS`): names, messages, helpers.

`Status` is an `IntEnum`, so its members are plain integers inside jitted code
(`jnp.where(converged, Status.CONVERGED, Status.NOT_CONVERGED)`) and in saved arrays; outside, use the
helpers: `is_ok(s)`, `failed(s)`, `name(s)`, `message(s)`, `counts(array)`. No other module compares a
status with a literal integer. A solve checks several things (convergence, the platform inside the frame,
no slack useful segment, tensions in the window, pulley azimuths) and reports the first that failed in
`CHECK_ORDER` (`first_failed`, in jitted code).

`retry_wins(first_failures, retry_failures, retry_status)` is the one acceptance rule of the package's
"fast solver first, robust solver on the rows that failed" passes (in jitted code and in the batch engine):
a retried row replaces the first result when the retry converged and failed no more often.
"""

from __future__ import annotations

import enum

import numpy as np


class Status(enum.IntEnum):
    NOT_COMPUTED = -1
    CONVERGED = 0
    NOT_CONVERGED = 1
    SLACK = 2
    TENSION_WINDOW = 3
    PULLEY_LIMIT = 4
    OUTSIDE_FRAME = 5

    @property
    def label(self) -> str:
        """Lower-case name as written in JSON and reports (`"not_converged"`)."""
        return self.name.lower()

    @property
    def message(self) -> str:
        return _MESSAGES[self]


_MESSAGES = {
    Status.NOT_COMPUTED: "not computed (the pose is outside the accessible workspace)",
    Status.CONVERGED: "converged",
    Status.NOT_CONVERGED: "the solver did not converge: the returned values are not an equilibrium",
    Status.SLACK: "converged, but a useful cable segment is slack (it would push or has no tension)",
    Status.TENSION_WINDOW: "converged, but a tension is outside the window [tension_min, tension_max]",
    Status.PULLEY_LIMIT: "converged, but a pulley azimuth exceeds alpha_max",
    Status.OUTSIDE_FRAME: "converged, but the platform position is outside the robot's frame",
}

CHECK_ORDER = (
    Status.NOT_CONVERGED,
    Status.OUTSIDE_FRAME,
    Status.SLACK,
    Status.TENSION_WINDOW,
    Status.PULLEY_LIMIT,
)
"""The failed checks in the order a solve reports them: a solve returns the first that applies (codes are
appended as checks are added, so that saved arrays keep their meaning; this is the priority)."""

LABELS = tuple(s.label for s in Status if s >= 0)
"""Labels of the statuses a solve can return, in code order (`LABELS[code]` for `code >= 0`)."""


def first_failed(checks: dict) -> object:
    """The status code of the first failed check in `CHECK_ORDER` (`CONVERGED` when none failed), for
    jitted code: `checks` maps a `Status` member to a boolean "this check failed" (jax arrays; members
    absent are not checked)."""
    import jax.numpy as jnp

    s = jnp.asarray(Status.CONVERGED, dtype=jnp.int32)
    for code in reversed(CHECK_ORDER):
        if code in checks:
            s = jnp.where(checks[code], code, s)
    return s.astype(jnp.int32)


def name(code) -> str:
    """Label of one status code (`"converged"`, ...)."""
    return Status(int(code)).label


def message(code) -> str:
    return Status(int(code)).message


def is_ok(status):
    """True where the solve converged with every check passed (numpy or jax arrays)."""
    return status == Status.CONVERGED


def failed(status):
    """True where the solver did not converge (the values are not a solution)."""
    return status == Status.NOT_CONVERGED


def counts(status, where=None) -> dict[str, int]:
    """`{label: count}` of the statuses in `status` (optionally only where `where`), every label present."""
    s = np.asarray(status)
    if where is not None:
        s = s[np.asarray(where, dtype=bool)]
    return {m.label: int(np.sum(s == m)) for m in Status}


def retry_wins(first_failures, retry_failures, retry_status):
    """The acceptance rule of every retry pass: the retried result replaces the first where the retry
    converged and counts no more failed solves (works on numpy and jax arrays)."""
    return (retry_status != Status.NOT_CONVERGED) & (retry_failures <= first_failures)
