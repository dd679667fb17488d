"""The one status type (`cdpr_jax.core.status`): codes, labels, messages, helpers and the retry rule."""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cdpr_jax.core import status as st
from cdpr_jax.core.status import Status

CODES = {"not_computed": -1, "converged": 0, "not_converged": 1, "slack": 2, "tension_window": 3,
         "pulley_limit": 4, "outside_frame": 5}


def test_codes_and_labels():
    assert {s.label: int(s) for s in Status} == CODES
    assert st.LABELS == ("converged", "not_converged", "slack", "tension_window", "pulley_limit",
                         "outside_frame")
    for code in range(len(st.LABELS)):
        assert st.LABELS[code] == st.name(code) == Status(code).label
    assert st.name(-1) == "not_computed"
    assert st.name(np.int32(3)) == "tension_window" and st.name(jnp.asarray(4)) == "pulley_limit"
    assert st.name(5) == "outside_frame" and "outside the robot's frame" in st.message(5)
    with pytest.raises(ValueError):
        st.name(7)


def test_every_status_has_a_distinct_message():
    messages = [s.message for s in Status]
    assert all(isinstance(m, str) and len(m) > 5 for m in messages)
    assert len(set(messages)) == len(messages)
    for s in Status:
        assert st.message(int(s)) == s.message
    assert "outside the accessible workspace" in st.message(-1)
    assert "did not converge" in st.message(Status.NOT_CONVERGED)


def test_is_ok_and_failed_on_arrays():
    s = np.array([-1, 0, 1, 2, 3, 4, 5])
    np.testing.assert_array_equal(st.is_ok(s), [False, True, False, False, False, False, False])
    np.testing.assert_array_equal(st.failed(s), [False, False, True, False, False, False, False])
    np.testing.assert_array_equal(np.asarray(st.failed(jnp.asarray(s))), st.failed(s))


def test_codes_inside_jit():
    """`IntEnum` members are plain integers in traced code and in the arrays it returns."""

    @jax.jit
    def f(x):
        return jnp.where(x > 0, Status.CONVERGED, Status.NOT_CONVERGED)

    out = np.asarray(f(jnp.array([1.0, -1.0])))
    np.testing.assert_array_equal(out, [0, 1])
    assert [st.name(c) for c in out] == ["converged", "not_converged"]


def test_counts():
    s = np.array([0, 0, 1, 3, -1, 0, 4, 3, 5])
    c = st.counts(s)
    assert list(c) == [m.label for m in Status]  # every label, in code order
    assert c == {"not_computed": 1, "converged": 3, "not_converged": 1, "slack": 0, "tension_window": 2,
                 "pulley_limit": 1, "outside_frame": 1}
    assert sum(c.values()) == len(s)
    where = np.array([1, 1, 1, 0, 0, 0, 1, 1, 0], dtype=bool)
    cw = st.counts(s, where=where)
    assert cw["converged"] == 2 and cw["not_computed"] == 0 and cw["tension_window"] == 1
    assert sum(cw.values()) == where.sum()
    assert st.counts(jnp.asarray(s)) == c  # jax arrays too
    assert sum(st.counts(np.zeros(0, dtype=int)).values()) == 0


def test_retry_wins_truth_table():
    """The retry replaces the first result iff it converged (any status but NOT_CONVERGED) and failed no
    more often than the first."""
    for first, retry, code in itertools.product(range(3), range(3), [int(s) for s in Status]):
        expected = code != int(Status.NOT_CONVERGED) and retry <= first
        assert bool(st.retry_wins(first, retry, code)) == expected, (first, retry, code)
    # elementwise on numpy and jax arrays
    first = np.array([1, 1, 1, 2, 0])
    retry = np.array([0, 1, 0, 3, 0])
    code = np.array([0, 2, 1, 0, 3])
    expected = [True, True, False, False, True]
    np.testing.assert_array_equal(st.retry_wins(first, retry, code), expected)
    out = jax.jit(st.retry_wins)(jnp.asarray(first), jnp.asarray(retry), jnp.asarray(code))
    np.testing.assert_array_equal(np.asarray(out), expected)


def test_first_failed_follows_check_order():
    """`first_failed` returns the first failed check of `CHECK_ORDER` (every member but NOT_COMPUTED and
    CONVERGED is in it once), `CONVERGED` when none failed, elementwise and inside jit."""
    assert sorted(st.CHECK_ORDER) == sorted(s for s in Status if s > Status.CONVERGED)
    assert st.CHECK_ORDER[:2] == (Status.NOT_CONVERGED, Status.OUTSIDE_FRAME)
    f = jax.jit(lambda flags: st.first_failed(dict(zip(st.CHECK_ORDER, flags, strict=True))))
    for flags in itertools.product([False, True], repeat=len(st.CHECK_ORDER)):
        expected = next((c for c, x in zip(st.CHECK_ORDER, flags, strict=True) if x), Status.CONVERGED)
        assert int(f(jnp.asarray(flags))) == expected, flags
    assert int(st.first_failed({Status.SLACK: jnp.asarray(False)})) == Status.CONVERGED
    both = st.first_failed({Status.SLACK: jnp.array([True, False]),
                            Status.PULLEY_LIMIT: jnp.array([True, True])})
    np.testing.assert_array_equal(np.asarray(both), [Status.SLACK, Status.PULLEY_LIMIT])
