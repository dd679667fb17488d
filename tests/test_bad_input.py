"""Bad input through the Python API and the statics / worst-case commands (issue 10, section 4).

- `Robot` / `Pulley` construction (directly or by `dataclasses.replace`), `Robot.with_modulus` and the
  public functions that take moduli or lengths raise a clear `ValueError` on concrete values (moduli <= 0
  or not finite, coincident exits, wrong shapes, a pulley larger than its lever arm or the frame), before
  anything is jitted, while jitted and vmapped code (tracers) is not checked;
- `cdpr-jax statics` and `worst-case` exit 1 and name the failed check (its `Status` message) at a pose
  that is not accessible or where a solve fails, and their JSON has `null` (never `NaN`) for the numbers
  of a solve that did not converge.
"""

from __future__ import annotations

import dataclasses
import json

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from cdpr_jax import Pulley
from cdpr_jax.batch import direct_batch, inverse_batch
from cdpr_jax.cli import main
from cdpr_jax.core.status import Status
from cdpr_jax.statics import equilibrium as statics

# ------------------------------------------------------------------------------------ the Python API


@pytest.mark.parametrize("E", [-1e11, 0.0, np.nan, np.inf])
def test_bad_modulus_raises_before_anything_is_jitted(am15, E):
    """A modulus <= 0 or not finite used to give status `slack` (or NaN) from the solves."""
    per_cable = np.array([1e11, E, 1e11, 1e11])
    with pytest.raises(ValueError, match=r"Robot\.E: must be > 0 and finite"):
        dataclasses.replace(am15, E=per_cable)
    with pytest.raises(ValueError, match="E: must be > 0 and finite"):
        am15.with_modulus(E)
    L = np.full(4, 25.0)
    with pytest.raises(ValueError, match="E: must be > 0 and finite"):
        statics.direct_geometry(am15, L, per_cable)
    with pytest.raises(ValueError, match="E: must be > 0 and finite"):
        direct_batch(am15, L[None], per_cable[None], None)


def test_traced_moduli_are_not_checked(am15):
    """Under jit / vmap the moduli are tracers: nothing is checked, the program runs."""
    EA = jax.jit(lambda E: am15.with_modulus(E).EA)(-1.0)
    np.testing.assert_allclose(EA, -np.asarray(am15.area))
    EA = jax.vmap(lambda E: am15.with_modulus(E).EA)(jnp.array([-1.0, 2.0]))
    assert EA.shape == (2, 4)
    r = jax.jit(lambda E: dataclasses.replace(am15, E=E))(jnp.zeros(4))  # constructed inside jit
    np.testing.assert_array_equal(r.E, 0.0)
    # rebuilt from leaves (tree_at, tree_map) is not checked either: the sharding / vmap machinery does it
    assert float(eqx.tree_at(lambda r: r.E, am15, jnp.zeros(4)).E[0]) == 0.0
    assert jax.tree_util.tree_map(lambda _: None, am15).E is None


@pytest.mark.parametrize(
    "change, message",
    [
        ({"exits": [[7.5, 7.5, 15.0], [-7.5, 7.5, 15.0], [7.5, 7.5, 15.0], [7.5, -7.5, 15.0]]},
         r"Robot\.exits: exits\[2\] coincides with exits\[0\]"),
        ({"exits": np.zeros((4, 2))}, r"Robot\.exits: expected shape \(m, 3\)"),
        ({"exits": np.zeros(3)}, r"Robot\.exits: expected shape \(m, 3\)"),
        ({"E": np.full(3, 1e11)}, r"Robot\.E: expected shape \(4,\), got shape \(3,\)"),
        ({"tension_max": np.full(5, 1e3)}, r"Robot\.tension_max: expected shape \(4,\)"),
        ({"winch_exits": np.zeros((3, 3))}, r"Robot\.winch_exits: expected shape \(4, 3\)"),
        ({"frame_min": np.zeros(2)}, r"Robot\.frame_min: expected shape \(3,\)"),
        ({"mass": np.ones(2)}, r"Robot\.mass: expected a scalar"),
        ({"mass": -1.0}, r"Robot\.mass: must be > 0"),
        ({"area": np.zeros(4)}, r"Robot\.area: must be > 0"),
        ({"frame_max": np.array([7.5, 7.5, -1.0])}, r"Robot\.frame_max: must exceed frame_min"),
        ({"dead_length": "elastc"}, r"Robot\.dead_length: must be one of"),
        ({"area_kind": "Metallic"}, r"Robot\.area_kind: must be one of"),
    ],
    ids=["coincident", "exit_columns", "exit_rank", "E_shape", "per_cable_shape", "winch_shape",
         "frame_shape", "mass_shape", "mass", "area", "frame", "dead_length", "area_kind"],
)
def test_robot_construction_checks(am15, change, message):
    with pytest.raises(ValueError, match=message):
        dataclasses.replace(am15, **change)


def test_pulley_must_fit_its_lever_arm_and_the_frame(am15):
    """A sheave larger than its lever arm (it would enclose the universal joint), or a pulley larger than
    the frame, gave all-NaN statics: rejected by `Pulley` and `Robot`, also when `tree_at` made the pulley."""
    cog = am15.pulley.cog
    with pytest.raises(ValueError, match=r"Pulley\.radius: must be <= the lever arm 0\.104 m"):
        Pulley(kind="universal", radius=0.2, lever_arm=0.104, weight=6.85, cog=cog)
    with pytest.raises(ValueError, match=r"Pulley\.radius: must be > 0"):
        Pulley(kind="universal", radius=0.0, lever_arm=0.104, weight=6.85, cog=cog)
    with pytest.raises(ValueError, match=r"Pulley\.kind: must be one of"):
        Pulley(kind="swivel")
    big = eqx.tree_at(lambda p: p.radius, am15.pulley, jnp.asarray(20.0))  # not checked: tree_at
    with pytest.raises(ValueError, match=r"Pulley\.radius: must be <= the lever arm"):
        dataclasses.replace(am15, pulley=big)
    long_arm = Pulley(kind="universal", radius=0.05, lever_arm=20.0, weight=6.85, cog=cog)
    with pytest.raises(ValueError, match=r"lever arm \+ radius \(20\.05 m\) must be smaller than the frame's "
                                         r"smallest side 15 m"):
        dataclasses.replace(am15, pulley=long_arm)
    ok = Pulley(kind="universal", radius=0.104, lever_arm=0.104, weight=6.85, cog=cog)  # the limit
    assert float(dataclasses.replace(am15, pulley=ok).pulley.radius) == 0.104


def test_wrong_shapes_of_lengths_moduli_and_points(am15):
    with pytest.raises(ValueError, match=r"lengths: expected shape \(4,\)"):
        statics.direct_geometry(am15, np.full(3, 25.0))
    with pytest.raises(ValueError, match=r"lengths: must be > 0 and finite, got \[-1\.0\]"):
        statics.direct_geometry(am15, np.array([25.0, 25.0, -1.0, 25.0]))
    with pytest.raises(ValueError, match=r"lengths: expected shape \(rows, 4\)"):
        direct_batch(am15, np.full((2, 3), 25.0), None, None)
    with pytest.raises(ValueError, match=r"E: expected a shape that broadcasts to \(rows, cables\)"):
        direct_batch(am15, np.full((2, 4), 25.0), np.full((2, 3), 1e11), None)
    with pytest.raises(ValueError, match=r"E: expected a scalar or one modulus per cable"):
        am15.with_modulus(np.full(3, 1e11))
    with pytest.raises(ValueError, match=r"points: expected shape \(n, 3\)"):
        inverse_batch(am15, np.zeros(3))


# ------------------------------------------------------------------------------------ the commands


def test_one_exit_code_rule():
    """Issue 18's rule: a converged answer with a failed check (outside the frame, slack, tension window,
    pulley limit) is a warning (exit 0; `--strict`: 1); no answer (not converged, or the inverse model at a
    pose it finds inaccessible: `warn=False`) is an error (exit 1)."""
    from cdpr_jax.cli.common import check, report_failures

    for code in (Status.OUTSIDE_FRAME, Status.SLACK, Status.TENSION_WINDOW, Status.PULLEY_LIMIT):
        c = check("direct model", code)
        assert c["severity"] == "warning" and report_failures([c]) == 0
        assert report_failures([c], strict=True) == 1
        assert report_failures([check("inverse model", code, warn=False)]) == 1
    for code in (Status.NOT_CONVERGED, Status.NOT_COMPUTED):
        assert report_failures([check("direct model", code)]) == 1
    assert check("direct model", Status.CONVERGED) is None and report_failures([None], strict=True) == 0


def test_cli_statics_not_accessible_exits_1_and_names_the_check(capsys):
    """At the top of the frame the rigid tensions leave the window: the pose is not accessible. The command
    used to exit 0 and print only the direct model's "converged"."""
    assert main(["-q", "statics", "--robot", "am15", "--at", "0,0,15", "--json"]) == 1
    cap = capsys.readouterr()
    rep = json.loads(cap.out)
    assert rep["inverse"]["status"] == "tension_window" and not rep["inverse"]["accessible"]
    assert rep["failed_checks"] == [{
        "model": "inverse model at p_ini (not accessible)",
        "status": "tension_window",
        "message": Status.TENSION_WINDOW.message,
        "severity": "error",
    }]
    line = "inverse model at p_ini (not accessible): tension_window: " + Status.TENSION_WINDOW.message
    assert line in cap.err


def test_cli_worst_case_reports_failed_checks_and_writes_nulls(monkeypatch, capsys):
    """The worst-case command on a result whose nominal solve did not converge and whose every search solve
    failed (values NaN and -inf, as `search.pose_accuracy` returns them): exit 1, each failed check named on
    stderr, `null` in the JSON (it used to stop with "Out of range float values are not JSON compliant")."""
    from cdpr_jax.accuracy import search

    nan3 = np.full(3, np.nan)
    fake = {
        "accessible": True, "igm_status": int(Status.CONVERGED),
        "dgm_status_nominal": int(Status.NOT_CONVERGED),
        "dp_max": -np.inf, "dp_max_vector": nan3, "dp_n": nan3, "delta_p": nan3, "delta_p_max": np.nan,
        "theta_star": {"E": np.full(4, 1e11)}, "omega_volume": np.nan, "vertex_max": np.nan, "gap": np.nan,
        "iterations": 15, "n_failed": 42, "status_star": int(Status.NOT_CONVERGED),
        "status": int(Status.NOT_CONVERGED),
        "search_problems": ["no solve of the search converged (42 failed)"],
    }
    monkeypatch.setattr(search, "pose_accuracy", lambda robot, box, p_ini: fake)
    assert main(["-q", "worst-case", "--robot", "am15", "--at", "0,0,13.25", "--json"]) == 1
    cap = capsys.readouterr()
    rep = json.loads(cap.out)
    assert rep["dp_max_mm"] is None and rep["dp_n_mm"] is None and rep["dp_n_vector_mm"] == [None] * 3
    assert rep["omega_volume_m3"] is None and rep["gap_mm"] is None and rep["failed_solves"] == 42
    assert [c["model"] for c in rep["failed_checks"]] == ["nominal direct model",
                                                          "direct model at the worst-case moduli",
                                                          "worst-case search"]
    assert rep["status"] == "not_converged" and all(c["severity"] == "error" for c in rep["failed_checks"])
    assert cap.err.count("not_converged: " + Status.NOT_CONVERGED.message) == 2
    assert main(["-q", "worst-case", "--robot", "am15", "--at", "0,0,13.25"]) == 1  # the text output too
    assert "dp_max_mm   nan" in capsys.readouterr().out


def test_cli_statics_not_converged_writes_nulls(capsys):
    """A modulus of 1 kPa: the direct solve does not converge. Its position used to be printed as an
    equilibrium (`p = p_ini` where every step was non-finite, `dp_n_mm 0.000`); now `null` in the JSON,
    `nan` in the text, and exit status 1 naming the check."""
    argv = ["-q", "statics", "--robot", "am15", "--at", "0,0,13.25", "--E", "1000"]
    assert main([*argv, "--json"]) == 1
    cap = capsys.readouterr()
    rep = json.loads(cap.out)
    d = rep["direct"]
    assert d["status"] == "not_converged" and d["p_m"] == [None] * 3 and d["tension_N"] == [None] * 4
    assert rep["dp_n_mm"] == {"vector": [None] * 3, "norm": None} and isinstance(d["residual"], float)
    assert rep["inverse"]["accessible"] and [c["model"] for c in rep["failed_checks"]] == ["direct model"]
    assert "direct model: not_converged: " + Status.NOT_CONVERGED.message in cap.err
    assert main(argv) == 1
    assert "norm nan" in capsys.readouterr().out


def test_simulate_batch_refuses_bad_moduli_before_jit(robot, short_helix):
    """`simulate_batch` replaces moduli inside the vmap (`tree_at`, which the robot's own check does not
    see): its `params` are checked first."""
    from cdpr_jax.cable.tension import LAWS
    from cdpr_jax.dynamics.ode import simulate_batch

    for bad in (np.array([1e11, -1e11]), np.array([1e11, np.nan])):
        with pytest.raises(ValueError, match=r"params\['E'\]: must be > 0 and finite"):
            simulate_batch(robot, short_helix, LAWS["log"], np.linspace(0, 1, 3), {"E": bad})
