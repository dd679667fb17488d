"""Issue 18: the defects an adversarial audit found, and the one exit-code rule, each checked against an
independent computation or the command's own definition of an answer.

- the worst-case search over an absurd modulus box (1e9..1e20 Pa) returned the best case (0.003 mm) as
  "converged" while its own vertex check found 6709 mm: a result below its vertex check, or below
  `Delta p_n` when the nominal moduli lie inside the box, must never read as converged;
- `map --chunk 1000000000000` on a 2 x 2 plane padded to the chunk size (931 GiB): padding follows the poses;
- one measurement 0.5 m off moved `calibrate`'s E with no warning: outliers are flagged, and
  `calibrate_robust` leaves them out;
- `direct_geometry(robot, L, E, guess)`, the plain single-pose call, has the batch's retry;
- a directory as the robot file, a UTF-8 byte-order mark;
- the accuracy paper's own Table 1 point P1 = (0, 0, 0) settles 18 mm below the floor: `statics` exits 0
  with a warning (`--strict`: 1), as every command under the one rule (docs/cli.md).
"""

from __future__ import annotations

import json

import jax
import numpy as np
import pytest

import cdpr_jax as cj
from cdpr_jax.batch import direct_batch, inverse_batch
from cdpr_jax.beyond import calibration
from cdpr_jax.cli import main
from cdpr_jax.cli.calibrate import read_measurements
from cdpr_jax.core.solvers import Newton
from cdpr_jax.core.status import Status
from cdpr_jax.statics import equilibrium as st

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


def test_p1_exits_0_with_a_warning_and_strict_exits_1(capsys):
    """P1 = (0, 0, 0): the direct model converges, the platform ends below the floor (outside the frame).
    An answer: exit 0, the status in the JSON, a warning on stderr; `--strict` turns it into exit 1."""
    assert main(["statics", "--robot", "am15", "--at", "0,0,0", "--json"]) == 0
    cap = capsys.readouterr()
    rep = json.loads(cap.out)
    assert rep["direct"]["status"] == "outside_frame"
    assert rep["direct"]["p_m"][2] < 0.0  # below the floor z = 0 of the frame: the reason of the status
    assert [c["severity"] for c in rep["failed_checks"]] == ["warning"]
    assert "warning: direct model: outside_frame" in cap.err
    assert main(["-q", "statics", "--robot", "am15", "--at", "0,0,0", "--json", "--strict"]) == 1


def test_worst_case_below_its_own_vertex_check_is_not_converged(capsys):
    """The audit's command: the search's value must not be reported as converged when its vertex check or
    `Delta p_n` (both values of the objective over the box) exceed it; exit 1, the reasons in the JSON."""
    rc = main(["-q", "worst-case", "--robot", "am15", "--at", "0,0,13.25", "--E-bounds", "1e9,1e20",
               "--json"])
    rep = json.loads(capsys.readouterr().out)
    lower_bounds = [b for b in (rep["vertex_max_mm"], rep["dp_n_mm"]) if b is not None]
    if rep["dp_max_mm"] is not None and all(rep["dp_max_mm"] >= b * (1 - 1e-3) for b in lower_bounds):
        assert rc == 0 and rep["status"] != "not_converged"  # a search that found the worst case is fine
    else:
        assert rc == 1 and rep["status"] == "not_converged" and rep["search_problems"]


def test_map_padding_follows_the_poses_not_the_chunk(tmp_path, capsys):
    """A 4-pose map in chunks of 1e12: it runs (the audit: a traceback after 931 GiB in `pad_rows`) and
    equals the default chunk's map."""
    args = ["map", "--robot", "am15", "--grid", "2,2", "--plane", "7", "--bounds", "-2,2,-2,2,0,15",
            "--no-figures", "--no-progress", "-q"]
    assert main([*args, "--chunk", "1000000000000", "--out", str(tmp_path / "a")]) == 0
    assert main([*args, "--out", str(tmp_path / "b")]) == 0
    a, b = (np.load(tmp_path / d / "map.npz") for d in ("a", "b"))
    assert a["accessible"].all()
    np.testing.assert_array_equal(a["accessible"], b["accessible"])
    np.testing.assert_allclose(a["dp_n_mm"], b["dp_n_mm"], rtol=0, atol=1e-9, equal_nan=True)


def test_calibration_flags_and_rejects_an_outlier(am15):
    """One measurement 0.5 m off (the audit's case): the plain fit is pulled by it and `outliers` names it;
    `calibrate_robust` leaves it out and recovers the fit of the other measurements (an independent
    least-squares fit on exactly those rows)."""
    L, P = read_measurements(ROOT / "examples" / "am15_measurements.csv", am15.n_cables)
    bad = P.copy()
    bad[3] += np.array([0.5, 0.0, 0.0])
    plain = calibration.calibrate(am15, L, bad, ("E",))
    flags = calibration.outliers(plain)
    assert flags[3] and flags.sum() == 1
    assert not calibration.outliers(calibration.calibrate(am15, L, P, ("E",))).any()
    robust, rejected = calibration.calibrate_robust(am15, L, bad, ("E",))
    assert rejected.tolist() == [i == 3 for i in range(len(L))]
    keep = ~rejected
    ref = calibration.calibrate(am15, L[keep], P[keep], ("E",))  # the same rows, clean: the same moduli
    np.testing.assert_allclose(robust.estimate["E"], ref.estimate["E"], rtol=1e-6)
    assert np.max(np.abs(np.asarray(plain.estimate["E"]) / np.asarray(ref.estimate["E"]) - 1)) > 1e-3


def test_single_pose_call_has_the_batch_retry(am15):
    """Next to the wall near the top Newton diverges from the rigid start; the plain single-pose call
    (default solver) converges there, to the batch engine's equilibrium."""
    p = np.array([-6.75, -4.5, 13.5])
    inv = st.inverse_geometry(am15, p)
    start = st.rigid_start(am15, inv)
    newton = jax.jit(lambda L, g: st.direct_geometry(am15, L, None, g, solver=Newton()))(inv.lengths, start)
    assert int(newton.status) == Status.NOT_CONVERGED
    one = jax.jit(lambda L, g: st.direct_geometry(am15, L, None, g))(inv.lengths, start)
    assert int(one.status) != Status.NOT_CONVERGED
    ib = inverse_batch(am15, p[None])
    db = direct_batch(am15, ib.lengths, None, ib)
    np.testing.assert_allclose(np.asarray(one.p), db.p[0], rtol=0, atol=1e-9)


def test_robot_file_messages(tmp_path):
    with pytest.raises(cj.RobotFileError, match="is a directory"):
        cj.load_robot(str(tmp_path) + "/")
    text = (ROOT / "cdpr_jax" / "presets" / "am15.toml").read_text(encoding="utf-8")
    bom = tmp_path / "bom.toml"
    bom.write_bytes("\ufeff".encode() + text.encode())
    assert cj.load_robot(bom).robot.n_cables == 4
