"""The benchmarks' own machinery (issue 12): the chunked statics sweep (`benchmarks/statics.py: sweep`)
solves every pose of every chunk and keeps each answer with its pose (checked against scipy `root` on the
independent numpy equations, `benchmarks/scipy_statics.py`, at the chunks' edges), the resettable peak
memory (`benchmarks/_common.py`), checked against an allocation of known size, and `benchmarks/gpu.sh`
(syntax, the options it passes exist in each benchmark's parser, the end-to-end statics run it makes, its
summary). Calls of `engine.SMALL` rows: the programs the other test files compile."""

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cdpr_jax.engine import SMALL

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "benchmarks"


def _load(name: str):
    sys.path.insert(0, str(BENCH))  # the benchmarks import their neighbours (`_common`, `scipy_statics`)
    spec = importlib.util.spec_from_file_location(f"bench_{name}", BENCH / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


statics = _load("statics")
common = _load("_common")
scipy_statics = _load("scipy_statics")


def test_sweep_chunks_keep_every_pose_and_match_scipy(am15):
    """300 poses in chunks of 256 (256 + 44, the last padded to 256): every pose counted once, every
    answer next to its own pose (the equilibrium sags below the pose whose rigid lengths were commanded,
    by up to ~1 m here, but moves sideways by centimetres; a shifted row would be metres off), and equal
    to scipy's at the chunks' first and last rows to 1e-9 m."""
    n, width = 300, SMALL
    seen = set()
    case = statics.sweep(am15, n, width, np.random.default_rng(3), repeat=1, inverse_cap=SMALL, n_pick=n,
                         seen=seen)
    P, p, status = case.pop("pick")
    assert case["chunks"] == 2 and seen == {(SMALL, 0)}  # one call size, no pooled retry
    assert sum(case["cdpr_jax_status_counts"].values()) == n and len(P) == n
    assert np.isclose(case["us_per_pose"], 1e6 * case["steady_s"] / n)
    assert case["cdpr_jax_newton_steps_max"] >= case["cdpr_jax_newton_steps_mean"] > 0
    ok = ~np.any(np.isnan(p), axis=1)
    assert ok.mean() > 0.8
    assert np.max(np.linalg.norm(p[ok, :2] - P[ok, :2], axis=1)) < 0.05
    assert np.all(p[ok, 2] < P[ok, 2]) and np.max(P[ok, 2] - p[ok, 2]) < 1.5
    edges = [i for i in (0, width - 1, width, n - 1) if ok[i]]
    par = scipy_statics.params_from_robot(am15)
    cmp = statics.compare_scipy(par, P[edges], p[edges], status[edges])
    assert cmp["compared_poses"] == len(edges) >= 3
    assert cmp["max_abs_diff_m"] < 1e-9


def test_sweep_distinct_pool_solves_its_chunks_again(am15):
    """`distinct`: 512 poses from one drawn chunk of 256, solved twice: the same answers, row for row."""
    case = statics.sweep(am15, 2 * SMALL, SMALL, np.random.default_rng(4), repeat=1, inverse_cap=SMALL,
                         n_pick=2 * SMALL, seen=set(), distinct=SMALL)
    P, p, _ = case.pop("pick")
    assert case["chunks"] == 2 and case["distinct_poses"] == SMALL
    np.testing.assert_array_equal(P[:SMALL], P[SMALL:])
    np.testing.assert_array_equal(p[:SMALL], p[SMALL:])
    assert len(np.unique(P[:, 0])) == SMALL


def test_accessible_poses_as_the_other_benchmarks_draw_them(am15):
    """`_accessible_poses(robot, n, rng, chunk)` (compensation, calibration, worst case import it): the first
    `n` accessible rows of `chunk` uniform draws and their inverse models, recomputed here by hand."""
    from cdpr_jax.batch import inverse_batch

    P, inv = statics._accessible_poses(am15, 100, np.random.default_rng(5), chunk=512)
    Q = np.random.default_rng(5).uniform([-6.5, -6.5, 3.0], [6.5, 6.5, 14.0], size=(512, 3))
    ref = inverse_batch(am15, Q)
    keep = np.flatnonzero(ref.accessible)[:100]
    np.testing.assert_array_equal(P, Q[keep])
    np.testing.assert_array_equal(inv.lengths, ref.lengths[keep])
    assert np.all(inv.accessible)


def test_peak_memory_resets():
    """The peak resident size sees a 200 MB array, and forgets it once reset after the array is freed."""
    if not common.reset_peak_memory():
        pytest.skip("no /proc/self/clear_refs here: the peak cannot be reset")
    before = common.memory_mb()
    a = np.ones(25_000_000)  # 200 MB, touched
    during = common.memory_mb()
    del a
    assert during["peak"] >= before["rss"] + 150
    assert common.reset_peak_memory()
    after = common.memory_mb()
    assert after["peak"] <= during["peak"] - 150
    assert after["peak"] >= after["rss"] > 0


def test_statics_main_end_to_end(tmp_path):
    """`statics.main` (what `gpu.sh` runs), tiny: its JSON holds the case and memory figures, the stored
    results (`statics-latest.json`) are left alone, and the summary reads it back."""
    latest = BENCH / "results" / "statics-latest.json"
    stamp = latest.stat().st_mtime_ns if latest.exists() else None
    path = tmp_path / "statics.json"
    assert statics.main(["--sizes", str(SMALL), "--cap", str(SMALL), "--scipy-poses", "2", "--repeat", "1",
                         "--json", str(path)]) == 0
    import json

    res = json.loads(path.read_text())
    (case,) = res["cases"]
    assert case["n"] == SMALL and case["chunks"] == 1 and case["compared_poses"] <= 2
    assert case["rss_peak_mb"] >= case["rss_start_mb"] > 0
    assert res["machine"]["device"].startswith(res["backend"])
    assert (latest.stat().st_mtime_ns if latest.exists() else None) == stamp
    text = common.summarise(tmp_path)
    assert f"n={SMALL:>9d}" in text and "dynamics: no result" in text


@pytest.mark.parametrize("argv", [["--quick", "--sizes", "10"], ["--sizes", "10,x"], ["--cap", "0"],
                                  ["--scaling", "--sizes", "10"], ["--distinct", "-1"]])
def test_statics_rejects_bad_options(argv):
    with pytest.raises(SystemExit) as e:
        statics.main(argv)
    assert e.value.code == 2


def test_gpu_script_commands_use_existing_options(tmp_path):
    """`gpu.sh` parses (bash -n); its dry run in both modes names the three benchmarks, and every option it
    passes is one that benchmark's `--help` lists."""
    script = BENCH / "gpu.sh"
    subprocess.run(["bash", "-n", str(script)], check=True)
    env = {**os.environ, "BENCH_DRY_RUN": "1", "PYTHON": sys.executable}
    helps = {}
    for mode in ("quick", "full"):
        out = subprocess.run([str(script), str(tmp_path)], env={**env, "BENCH_MODE": mode},
                             capture_output=True, text=True, check=True).stdout
        cmds = [line.split(": ", 1)[1].split() for line in out.splitlines() if line.startswith("== ")]
        names = [Path(c[c.index(sys.executable) + 1]).stem for c in cmds]
        assert names == ["statics", "dynamics", "worst_case"]
        for c in cmds:
            script_py = c[c.index(sys.executable) + 1]
            if script_py not in helps:
                helps[script_py] = subprocess.run([sys.executable, script_py, "--help"], cwd=ROOT,
                                                  capture_output=True, text=True, check=True).stdout
            for opt in (w for w in c if w.startswith("--") and w != "--kill-after=15"):
                assert opt in helps[script_py], (mode, script_py, opt)
