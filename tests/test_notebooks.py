"""Every notebook under `notebooks/` is stored with the outputs of a full run, executes (quick settings),
and computes what it says it computes.

Refresh the stored outputs after a change to the code or to a notebook (a few minutes per notebook):

    python notebooks/execute.py            # every notebook; or name some: python notebooks/execute.py x.ipynb

`notebooks/execute.py` runs each notebook in place through nbclient without `CDPR_NOTEBOOK_QUICK` (the full
settings), stores the outputs (PNG figures at a modest dpi) and strips what changes between runs (cell
timestamps, language_info), so that a rerun gives small diffs.

Here each notebook runs again top to bottom through nbclient with `CDPR_NOTEBOOK_QUICK=1` (notebooks read it
to cut output times and optional robots), from a temporary working directory, on the kernel named `python3`
of the interpreter running the tests. When the `python3` kernel spec that Jupyter finds would not start this
interpreter (or there is none), the test writes one for `sys.executable` into a temporary directory and
puts it first on `JUPYTER_PATH` for the duration of the test: nothing is registered globally.

The quick switch stays out of the reader's way: each notebook opens with a markdown cell (its title), and
reads `CDPR_NOTEBOOK_QUICK` in exactly one code cell, tagged `parameters`, which sets every setting the
quick run changes and prints them (`QUICK = False: GRID=...`). Each notebook's last code cell prints one
line `RESULTS {json}`: its settings (`quick`) and the key numbers of its sections. The checks below
(`CHECKS`, one function per notebook) test these numbers against independent computations (closed forms,
force balances, limit cases, two methods the notebook shows side by side) and against the paper's values
within the tolerances the notebooks and `docs/reproduction.md` state; they run on the fresh quick run and
on the stored full run alike.

The stored notebook must have outputs on every code cell from one top-to-bottom run (execution counts
1, 2, ...), no error output, no execution timestamps, a settings cell that printed `QUICK = False` and a
`RESULTS` line with `"quick": false`: the outputs of a full run.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

nbformat = pytest.importorskip("nbformat")
nbclient = pytest.importorskip("nbclient")
kernelspec = pytest.importorskip("jupyter_client.kernelspec")
pytest.importorskip("ipykernel")

NOTEBOOK_DIR = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOKS = sorted(NOTEBOOK_DIR.glob("*.ipynb"))
KERNEL = "python3"
CELL_TIMEOUT_S = 600


def _launches_this_python(argv: list[str]) -> bool:
    """jupyter_client replaces a bare `python`/`python3`/`python3.X` by `sys.executable` when it starts a
    kernel; any other executable has to be this interpreter itself."""
    if not argv:
        return False
    exe = argv[0]
    bare = {"python", f"python{sys.version_info[0]}", "python{}.{}".format(*sys.version_info[:2])}
    if exe in bare:
        return True
    found = shutil.which(exe) or exe
    try:
        return os.path.samefile(found, sys.executable)
    except OSError:
        return False


def _spec_ok() -> bool:
    try:
        spec = kernelspec.KernelSpecManager().get_kernel_spec(KERNEL)
    except kernelspec.NoSuchKernel:
        return False
    return _launches_this_python(list(spec.argv))


@pytest.fixture
def python3_kernel(tmp_path_factory, monkeypatch) -> str:
    """The name of a kernel spec that starts this interpreter (`python3`)."""
    if not _spec_ok():
        from ipykernel.kernelspec import install

        prefix = tmp_path_factory.mktemp("kernel-prefix")
        install(user=False, prefix=str(prefix), kernel_name=KERNEL)
        share = prefix / "share" / "jupyter"
        old = os.environ.get("JUPYTER_PATH")
        monkeypatch.setenv("JUPYTER_PATH", os.pathsep.join([str(share)] + ([old] if old else [])))
        assert _spec_ok(), "could not provide a python3 kernel spec for this interpreter"
    return KERNEL


def _load_executor():
    """`notebooks/execute.py` (not a package module): the runner that also refreshes the stored outputs."""
    spec = importlib.util.spec_from_file_location("cdpr_notebooks_execute", NOTEBOOK_DIR / "execute.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


EXECUTE = _load_executor()


def _errors(cells) -> list:
    return [
        (i, o.get("ename"), o.get("evalue"))
        for i, c in enumerate(cells)
        if c.get("cell_type") == "code"
        for o in c.get("outputs", [])
        if o.get("output_type") == "error"
    ]


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_is_stored_with_full_outputs(path: Path):
    nb = nbformat.read(path, as_version=4)
    code = [(i, c) for i, c in enumerate(nb.cells) if c.cell_type == "code"]
    refresh = "refresh them with `python notebooks/execute.py " + path.name + "`"
    missing = [i for i, c in code if not c.get("outputs") or c.get("execution_count") is None]
    assert not missing, f"{path.name}: cells {missing} have no stored output; {refresh}"
    counts = [c.execution_count for _, c in code]
    assert counts == list(range(1, len(code) + 1)), f"{path.name}: not one top-to-bottom run; {refresh}"
    assert not _errors(nb.cells), f"{path.name}: stored error outputs {_errors(nb.cells)}; {refresh}"
    timed = [i for i, c in enumerate(nb.cells) if "execution" in c.get("metadata", {})]
    assert not timed, f"{path.name}: cells {timed} keep execution timestamps; {refresh}"
    settings = [c for _, c in code if "parameters" in c.get("metadata", {}).get("tags", [])]
    printed = "".join(
        o.get("text", "") for c in settings for o in c.outputs if o.get("output_type") == "stream"
    )
    assert printed.startswith("QUICK = False:"), f"{path.name}: settings cell printed {printed!r}; {refresh}"
    results = EXECUTE.results(nb)
    assert results is not None, f"{path.name}: the last code cell printed no RESULTS line; {refresh}"
    assert results["quick"] is False, f"{path.name}: the stored outputs are from a quick run; {refresh}"
    size = path.stat().st_size
    assert size < 1.5e6, f"{path.name}: {size / 1e6:.2f} MB stored, lower the figures' dpi"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_stored_full_run_results(path: Path):
    """The stored full run passes the same checks as the quick run below."""
    results = EXECUTE.results(nbformat.read(path, as_version=4))
    assert results is not None and results["quick"] is False
    CHECKS[path.stem](results)


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_quick_switch_is_one_tagged_cell(path: Path):
    cells = json.loads(path.read_text())["cells"]
    assert cells and cells[0]["cell_type"] == "markdown", f"{path.name}: open with a markdown title cell"
    src = lambda c: "".join(c["source"]) if isinstance(c["source"], list) else c["source"]  # noqa: E731
    reading = [i for i, c in enumerate(cells) if c["cell_type"] == "code" and "CDPR_NOTEBOOK_QUICK" in src(c)]
    assert len(reading) == 1, f"{path.name}: read CDPR_NOTEBOOK_QUICK in one cell, not in cells {reading}"
    tags = cells[reading[0]].get("metadata", {}).get("tags", [])
    assert "parameters" in tags, f"{path.name}: tag the settings cell {reading[0]} 'parameters'"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=[p.name for p in NOTEBOOKS])
def test_notebook_executes(path: Path, tmp_path: Path, monkeypatch, python3_kernel: str):
    monkeypatch.chdir(tmp_path)
    nb = nbformat.read(path, as_version=4)
    try:
        EXECUTE.run(nb, quick=True, kernel_name=python3_kernel, cwd=tmp_path, timeout=CELL_TIMEOUT_S)
    except nbclient.exceptions.CellExecutionError as exc:
        pytest.fail(f"{path.name}: a cell failed\n{exc}", pytrace=False)
    assert not _errors(nb.cells), f"{path.name}: cells raised {_errors(nb.cells)}"
    results = EXECUTE.results(nb)
    assert results is not None, f"{path.name}: the last code cell printed no RESULTS line"
    assert results["quick"] is True, f"{path.name}: CDPR_NOTEBOOK_QUICK=1 did not switch the quick settings"
    CHECKS[path.stem](results)


# --- the checks on each notebook's RESULTS -------------------------------------------------------------


def _rel(a, b) -> float:
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b) / np.maximum(np.abs(b), 1e-300)))


def _force_balance(pose: dict, mass: float, g: float) -> float:
    """Relative residual of the platform's balance `sum_i T_i u_i = m g e_z` (rigid, weightless, straight
    cables from the platform point `p` to the exits `D_i`), computed here from the exposed geometry."""
    p, D, T = (np.asarray(pose[k], float) for k in ("p", "exit_m", "tension_n"))
    u = (D - p) / np.linalg.norm(D - p, axis=1)[:, None]
    return float(np.linalg.norm(u.T @ T - np.array([0.0, 0.0, mass * g])) / (mass * g))


def check_accuracy_statics(r: dict) -> None:
    # the inverse model's tensions balance the weight at the off-axis pose (closed form, here)
    assert _force_balance(r["pose"], r["mass_kg"], r["g"]) < 1e-9
    assert np.all(np.abs(r["pose"]["alpha_rad"]) <= np.radians(45.0) + 1e-9)  # the pulleys' azimuth limit
    # on the vertical axis the frame's four-fold symmetry gives four equal tensions: 4 T u_z = m g
    T1 = np.asarray(r["p1_igm_tension_n"])
    assert np.ptp(T1) < 1e-9 * T1.max()
    # sag only (E x 1000) is a limit case: under a millimetre (the notebook's claim), the drop is elasticity
    assert max(r["sag_only_dp_n_mm"].values()) < 1.0
    el, rig, paper = r["axis_dp_n_mm"]["elastic (preset)"], r["axis_dp_n_mm"]["rigid"], r["paper_dp_n_mm"]
    for tag in ("P1", "P2"):
        # rigid dead length: the paper's Table 1 within about 7 % (notebook section 3, docs/reproduction.md)
        assert abs(rig[tag] / paper[tag] - 1.0) < 0.08, (tag, rig[tag])
        # an elastic dead length stretches too: a larger drop (1.7 and 2.2 times the paper's)
        assert 1.5 < el[tag] / paper[tag] < 2.4, (tag, el[tag])
    # the paper: Delta p_n grows with altitude along the axis, every reading
    assert all(r["axis_increasing"].values())
    assert 13.25 < r["z_top_m"] < 15.0  # P2 is accessible, the top level of the frame is not
    assert 0.0 < r["accessible_fraction"] < 1.0


def check_accuracy_uncertainty(r: dict) -> None:
    lo, hi = np.asarray(r["box_E_lo_pa"]), np.asarray(r["box_E_hi_pa"])
    assert _rel(lo, hi / 1.3 * 0.7) < 1e-12  # E_nom +- 30 % (Eq. 23)
    for reading, rows in r["table1"].items():
        for tag, a in rows.items():
            # two methods: the gradient-based search and the maximum over the 16 vertices agree
            assert abs(a["vertex_max_mm"] - a["dp_max_mm"]) < 1e-6 * a["dp_max_mm"], (reading, tag)
            # on the vertical axis the softest cables everywhere are the worst case
            assert _rel(a["E_star_pa"], lo) < 1e-9, (reading, tag)
            dp, dpn, dlt = (
                np.asarray(a[k]) for k in ("dp_max_vector_mm", "dp_n_vector_mm", "delta_p_vector_mm")
            )
            # all three vectors point down on the axis: the norms add (29.3 = 19.5 + 9.8 mm in the paper)
            assert abs(
                np.linalg.norm(dp) - np.linalg.norm(dpn) - np.linalg.norm(dlt)
            ) < 1e-6 * np.linalg.norm(dp)
            assert dp[2] < 0 and np.hypot(dp[0], dp[1]) < 1e-6 * abs(dp[2])
            assert a["omega_m3"] > 0
            # a drop proportional to 1 / E gives delta p = (1 / 0.7 - 1) Delta p_n at E_min = 0.7 E_nom; the
            # sag does not scale, and large drops steepen the cables, which then carry less (0.7 of it at
            # P2, elastic); geometry adds a fraction of a percent at P1
            share = np.linalg.norm(dlt) / ((1 / 0.7 - 1) * np.linalg.norm(dpn))
            assert 0.5 < share < 1.01, (reading, tag, share)
    # the rigid dead length: Table 1's Delta p_max within 12 % (docs/reproduction.md: ratios 0.90, 1.02);
    # the elastic preset: 1.6 to 2 times the paper's
    for tag in ("P1", "P2"):
        ratio = r["table1"]["rigid"][tag]["dp_max_mm"] / r["paper"][tag]["dp_max_mm"]
        assert abs(ratio - 1) < 0.12, (tag, ratio)
        ratio = r["table1"]["elastic (preset)"][tag]["dp_max_mm"] / r["paper"][tag]["dp_max_mm"]
        assert 1.4 < ratio < 2.2, (tag, ratio)
    # jax.grad through the direct model against central finite differences
    assert max(r["grad_vs_fd_rel"].values()) < 1e-5
    # the workspace map's search at P1 and P2 against pose_accuracy (two code paths)
    elastic = r["table1"]["elastic (preset)"]
    assert _rel(r["map_table1_dp_max_mm"], [elastic["P1"]["dp_max_mm"], elastic["P2"]["dp_max_mm"]]) < 1e-6


def check_compensate_calibrate_design(r: dict) -> None:
    # compensated lengths: the direct model at those lengths puts the platform on p_d
    assert max(r["comp_residual_m"]) < 1e-6 and max(r["comp_hoist_residual_m"]) < 1e-6
    for tag, row in r["dp_max_mm"].items():
        assert row["compensated"] < row["rigid"], tag
    # robust compensation does no worse than the nominal one; the independent search agrees at P2
    rob = r["robust_mm"]
    assert all(b <= a + 1e-6 for a, b in zip(rob["nominal"], rob["robust"], strict=True))
    assert abs(rob["search_p2"] - rob["robust"][1]) < 1e-3 * rob["robust"][1]
    # compensated, what is left is the modulus error: about the box's half-width of the rigid worst case
    hw = r["box_half_width"]
    assert 0.5 * hw < r["plane_ratio"]["mean"] <= r["plane_ratio"]["max"] < 1.5 * hw
    # dynamics: inverse-dynamics compensation tracks to micrometres where the rigid inputs miss by ~70 mm
    e = r["tracking_max_mm"]
    assert e["compensated (inverse dynamics)"] < 1e-3 * e["rigid inputs"]
    # without the inertia terms the compensation misses by as much as the rigid inputs: the dynamics matter
    assert e["compensated (inverse dynamics)"] < 1e-3 * e["compensated (quasi-static)"]
    # calibration with a known truth and noise: estimates within 3 std, residual at the noise level
    for key in ("calibration", "calibration_hoist"):
        c = r[key]
        assert np.max(np.abs(c["z"])) < 3.5, key
        assert 0.5 < c["rms_per_coordinate_mm"] / r["calibration"]["noise_mm"] < 1.5, key
    assert not r["calibration_hoist"]["unidentifiable"]
    # weightless cables: scaling the mass and every E together leaves the geometry unchanged (not
    # identifiable); the rope's own weight breaks the symmetry
    assert r["unidentifiable_E_mass"]["weightless cables"]
    before, after = r["calibrated_p2_dp_max_mm"]["compensated"]
    assert after < before and after < r["calibrated_p2_dp_max_mm"]["rigid"][1]
    # design: the optimum is no worse; the map search agrees with the objective before and after
    d = r["design"]
    assert d["after_mm"] <= d["before_mm"] + 1e-9
    for when in ("before", "after"):
        assert abs(d[f"search_{when}_mm"] - d[f"{when}_mm"]) < 1e-3 * d[f"{when}_mm"], when


def check_dynamics_paper(r: dict) -> None:
    il = r["illustrative"]
    b, p0 = np.asarray(il["exits_m"]), np.asarray(il["p0_m"])
    # the initial static equilibrium, solved here: 3 cables, 3 equations U T = m g e_z
    U = ((b - p0) / np.linalg.norm(b - p0, axis=1)[:, None]).T
    T = np.linalg.solve(U, [0.0, 0.0, il["mass_kg"] * il["g"]])
    assert _rel(il["T0_n"], T) < 1e-9
    assert _rel(il["l0_m"], np.linalg.norm(b - p0, axis=1)) < 1e-12
    assert _rel(il["T0_n"], 1594.1) < 1e-3 and _rel(il["l0_m"], 73.2) < 1e-3  # the paper's values
    # dynamic stiffening: the frequency scales as sqrt(E' / E) at the same pose
    E, f = r["trapezoid_E_pa"], r["trapezoid_f1_hz_t0"]
    assert abs((f["E'"] / f["E"]) / np.sqrt(E["E'"] / E["E"]) - 1) < 1e-2
    # Kelvin-Voigt damping: the measured extra decay matches exp(-2 pi f zeta t) over 2.1 s within 15 %
    dmp = r["damping"]
    predicted = np.exp(-2 * np.pi * dmp["f1_hz"] * dmp["zeta"] * 2.1)
    (u0, u1), (d0, d1) = dmp["amplitude_mm"]["log"], dmp["amplitude_mm"]["log-damped"]
    assert abs((d1 / d0) / (u1 / u0) / predicted - 1) < 0.15
    # the current-stiffness linear law agrees with the log law to second order in strain (few 1e-2 %)
    assert max(r["linear_current_vs_log_error_pct"]) < 0.1
    # Table 1's consistency (Eq. 8, 9) to 1-3 %; 102.2 GPa metallic = 58.2 GPa apparent (the paper)
    assert np.max(np.abs(r["table1"]["eta_vs_tan_phi"])) < 0.03
    assert np.max(np.abs(r["table1"]["c_vs_eq9"])) < 0.03
    assert abs(r["table1"]["E_apparent_gpa"] / 58.2 - 1) < 5e-3


def check_model_your_own_robot(r: dict) -> None:
    assert _force_balance(r["pose"], r["mass_kg"], r["g"]) < 1e-9
    assert np.all(np.abs(r["pose"]["alpha_rad"]) <= np.radians(45.0) + 1e-9)
    # jax.grad's value is the direct model's |Delta p_n|
    assert abs(r["grad"]["value_mm"] - r["dp_n_mm"]) < 1e-9 * r["dp_n_mm"]
    # Euler: a drop proportional to 1 / E gives sum_i E_i d|dp|/dE_i = -|dp|; the sag (independent of E)
    # makes it a little smaller in magnitude
    euler = -sum(r["grad"]["E_dEdE_mm"]) / r["dp_n_mm"]
    assert 0.8 < euler <= 1.0 + 1e-9, euler
    w = r["worst"]
    assert _rel(w["E_star_pa"], w["E_lo_pa"]) < 1e-9  # the softest cables everywhere
    assert abs(w["vertex_max_mm"] - w["dp_max_mm"]) < 1e-6 * w["dp_max_mm"]
    # at E_min = 0.7 E_nom the elastic part of the drop grows by 1 / 0.7 (to first order) at most
    lo, hi = r["plane_ratio"]
    assert 1.0 < w["dp_max_mm"] / r["dp_n_mm"] < 1.01 / 0.7
    assert 1.0 < lo <= hi < 1.01 / 0.7
    m = r["map"]
    grid = [int(n) for n in r["map_grid"].split(",")]
    assert m["rc"] == 0 and m["n_poses"] == int(np.prod(grid)) and 0.0 < m["accessible_fraction"] <= 1.0


def check_rigid_body_robots(r: dict) -> None:
    # the direct model's force and moment balance, summed here from each cable's end forces (Eq. 15 and
    # the moment about the platform origin, gravity at p + R c)
    s = r["statics"]
    A, b, p = (np.asarray(s[k], float) for k in ("exits_m", "attachment_m", "p_m"))
    e = (b - A)[:, :2] / np.linalg.norm((b - A)[:, :2], axis=1, keepdims=True)
    f = np.concatenate([-np.asarray(s["H_u"])[:, None] * e, -np.asarray(s["V_uP"])[:, None]], axis=1)
    w = np.array([0.0, 0.0, -s["mass_kg"] * s["g"]])
    c_w = np.asarray(s["rotation"]) @ np.asarray(s["cog_m"])
    assert np.abs(f.sum(0) + w).max() < 1e-8 * abs(w[2])
    assert np.abs(np.cross(b - p, f).sum(0) + np.cross(c_w, w)).max() < 1e-8 * abs(w[2])
    R = np.asarray(s["rotation"])
    assert np.abs(R.T @ R - np.eye(3)).max() < 1e-12
    # the worst cases: at least the nominal errors (E_nom is in the box), and their own vertex checks
    wc = r["worst_case"]
    assert _rel(wc["dp_n_mm"], s["dp_n_mm"]) < 1e-9 and _rel(wc["dtheta_n_deg"], s["dtheta_n_deg"]) < 1e-9
    assert wc["dp_max_mm"] >= wc["dp_n_mm"] and wc["dtheta_max_deg"] >= wc["dtheta_n_deg"]
    assert wc["dp_max_mm"] >= wc["vertex_max_mm"] * (1 - 1e-3)
    assert wc["dtheta_max_deg"] >= wc["vertex_max_orientation_deg"] * (1 - 1e-3)
    # compensation holds the pose and leaves less error than the rigid lengths
    c = r["compensation"]
    assert c["residual_mm"] < 1e-9 and c["residual_deg"] < 1e-9
    assert c["dp_max_mm"] < wc["dp_max_mm"] and c["dtheta_max_deg"] < wc["dtheta_max_deg"]
    # the fully constrained robot: the geometric lengths leave the lower cables (5-8) below the window,
    # the compensated ones carry the pretension
    ipa = r["ipanema"]
    assert ipa["slack_cables"] == [5, 6, 7, 8]
    assert max(ipa["geometric_tension_N"][4:]) < ipa["tension_min_N"]
    assert min(ipa["compensated_tension_N"][4:]) > 0.5 * ipa["tension_min_N"]
    # the orientation workspace's fractions are fractions of the sampled box; total means all of it
    ows = r["orientation_workspace"]
    frac, total = np.asarray(ows["fraction"]), np.asarray(ows["total"])
    assert np.all((frac >= 0) & (frac <= 1)) and np.array_equal(total, frac == 1.0)
    assert total.any() and (frac < 1).any()
    # dynamics: the integrator succeeded, the platform tracks within millimetres, and the frequencies at
    # the start are the modes of the start's equilibrium (two code paths)
    d = r["dynamics"]
    assert d["status"] == "converged" and d["tracking_max_mm"] < 5.0
    assert _rel(d["frequency_hz_t0"], d["modes_hz"]) < 1e-6 and min(d["modes_hz"]) > 0.1


CHECKS = {
    "accuracy_statics": check_accuracy_statics,
    "accuracy_uncertainty": check_accuracy_uncertainty,
    "compensate_calibrate_design": check_compensate_calibrate_design,
    "dynamics_paper": check_dynamics_paper,
    "model_your_own_robot": check_model_your_own_robot,
    "rigid_body_robots": check_rigid_body_robots,
}


def test_every_notebook_has_checks():
    assert sorted(CHECKS) == sorted(p.stem for p in NOTEBOOKS)
