"""The robot's tension distribution (`Robot.distribution`) wired through the inverse model, the digests and
program keys, the robot file and the command line.

- Each distribution of `DISTRIBUTIONS` on a few poses of am15 (universal pulleys, point mass) or cogiro
  (point pulleys, rigid body), through the batch engine (`inverse_batch`): the inverse model's tensions
  against `distribute_tensions(W, f, lo, hi, method)` on the structure matrix rebuilt here, in numpy, from
  the returned geometry (the pull towards each sheave exit `D_i`, or exit `A_i`, from `b_i`), and against
  the independent scipy / numpy reference of `benchmarks/scipy_distributions.py` (linprog for the LPs,
  SLSQP polished on its active set for the 2-norms, numpy's closed forms, scipy's polygon centroid). Each
  method runs on one robot (four each, both with an LP, a 2-norm and a closed form) to keep the compiles
  few.
- The default (None) and an explicit `MinNorm()` give the same arrays bit for bit.
- The robot digest of the map manifests and the exported programs' keys differ between distributions.
- `cdpr-jax statics --distribution min-inf-norm`: the largest tension is at most the default's.
- The robot file's `cable.tension_distribution`: written back, loaded back, bad names refused.
"""

from __future__ import annotations

import contextlib
import io
import json
import sys
import tomllib
from pathlib import Path

import jax
import numpy as np
import pytest

import cdpr_jax as cj
from cdpr_jax.batch import inverse_batch
from cdpr_jax.cli.options import DISTRIBUTION_NAMES as CLI_NAMES
from cdpr_jax.engine.exported import Exported
from cdpr_jax.engine.io import digest
from cdpr_jax.model.robot import DISTRIBUTION_NAMES
from cdpr_jax.model.robot_file import RobotFileError, load_robot_dict, robot_dict, write_robot
from cdpr_jax.statics.tension_distribution import DISTRIBUTIONS, MinNorm, distribute_tensions

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from scipy_distributions import reference  # noqa: E402

AM15_POSES = np.array([[0.5, 0.3, 1.0], [-2.0, 1.0, 3.0], [3.0, -3.0, 6.0]])
COGIRO_POSES = np.array([[0.03, -0.03, 2.0, 0, 0, 0], [2.03, -1.03, 3.0, 5, -3, 10],
                         [-2.97, 0.97, 1.5, 0, 4, -8]])
ON = {  # distribution -> robot it runs on (both robots: an LP, a 2-norm, a closed form)
    "min-2-norm": "am15", "min-inf-norm": "am15", "barycentre": "am15", "improved-closed-form": "am15",
    "weighted-2-norm": "cogiro", "min-1-norm": "cogiro", "far-from-bounds": "cogiro", "closed-form": "cogiro",
}
TOL = 1e-8  # of the window's scale, max(tau_max)


def _robot(name: str):
    return cj.load_robot(name).robot


def _poses(name: str) -> np.ndarray:
    return AM15_POSES if name == "am15" else COGIRO_POSES


def _wrench(robot, g, k):
    """`(W, f)` at row `k` of the inverse model's result, rebuilt in numpy: unit pulls from `b_i` towards the
    sheave exits `D_i` (`exit`, which is `A_i` for point pulleys); moments about `p` for a rigid body,
    gravity at `p + R c`."""
    b, p = np.asarray(g.attachment[k]), np.asarray(g.p[k])
    d = np.asarray(g.exit[k]) - b
    u = d / np.linalg.norm(d, axis=1, keepdims=True)
    w = np.array([0.0, 0.0, -float(robot.mass) * float(robot.g)])
    if not robot.rigid_body:
        return u.T, -w
    c = np.asarray(g.rotation[k]) @ np.asarray(robot.centre_of_mass)
    return np.vstack([u.T, np.cross(b - p, u).T]), -np.r_[w, np.cross(c, w)]


def test_names_agree():
    """The name lists kept where JAX or the statics wing cannot be imported are `DISTRIBUTIONS`' names."""
    assert tuple(DISTRIBUTIONS) == DISTRIBUTION_NAMES == CLI_NAMES
    assert set(ON) == set(DISTRIBUTIONS)


@pytest.mark.parametrize("name", list(DISTRIBUTIONS))
def test_inverse_model_uses_the_robots_distribution(name):
    robot_name = ON[name]
    base = _robot(robot_name)
    robot = base.with_distribution(name)
    g = inverse_batch(robot, _poses(robot_name))
    lo, hi = np.asarray(robot.tension_min), np.asarray(robot.tension_max)
    scale = float(np.max(hi))
    compared = 0
    for k in range(len(g.tension)):
        W, f = _wrench(robot, g, k)
        td = distribute_tensions(W, f, lo, hi, DISTRIBUTIONS[name])  # one pose a call: the cheaper compile
        assert bool(td.feasible) == bool(g.feasible[k]), (name, k)
        if bool(g.feasible[k]):
            np.testing.assert_allclose(np.asarray(g.tension[k]), np.asarray(td.tau), rtol=0,
                                       atol=1e-10 * scale)
        feasible, tau, comparable = reference(name, W, f, lo, hi)
        if name != "closed-form":  # the closed form's flag is its own test (tau in the window)
            assert bool(g.feasible[k]) == feasible, (name, k)
        if comparable and bool(g.feasible[k]):
            np.testing.assert_allclose(np.asarray(g.tension[k]), tau, rtol=0, atol=TOL * scale, err_msg=name)
            compared += 1
    assert compared >= 1
    if name != "min-2-norm":  # another method gives other tensions (the distribution is not ignored)
        default = inverse_batch(base, _poses(robot_name)) if robot_name == "am15" else None
        if default is not None:
            assert np.max(np.abs(np.asarray(default.tension) - np.asarray(g.tension))) > 1e-3


def test_default_is_explicit_min_norm_bit_for_bit():
    robot = _robot("am15")
    default = inverse_batch(robot, AM15_POSES)
    explicit = inverse_batch(robot.with_distribution(MinNorm()), AM15_POSES)
    for a, b in zip(jax.tree.leaves(default), jax.tree.leaves(explicit), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert robot.with_distribution("min-2-norm").distribution is None  # the default's name is the default


def test_digests_and_program_keys_differ():
    robot = _robot("am15")
    robots = [robot.with_distribution(n) for n in DISTRIBUTIONS]
    robots.append(robot.with_distribution(MinNorm(weights=(1.0, 2.0, 3.0, 4.0))))
    digests = [digest(r.for_programs()) for r in robots]
    assert len(set(digests)) == len(robots)
    assert digest(robot) == digest(robot.with_distribution("min-2-norm")) != digest(robots[3])
    probe = Exported("probe", lambda r: r)
    keys = set()
    for r in robots:
        leaves, tree = jax.tree_util.tree_flatten((r.for_programs(),))
        keys.add(probe._key(tree, leaves))
        assert "0x" not in str(tree)  # no memory address: the same key in the next process
    assert len(keys) == len(robots)


def _statics_json(*extra):
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = cj.cli.main(["statics", "--robot", "am15", "--at", "0.5,0.3,1.0", "--json", *extra])
    assert rc == 0
    return json.loads(buf.getvalue())


def test_cli_statics_distribution():
    default = _statics_json()
    inf = _statics_json("--distribution", "min-inf-norm")
    assert default["distribution"] == "min-2-norm" and inf["distribution"] == "min-inf-norm"
    t_default, t_inf = np.asarray(default["inverse"]["tension_N"]), np.asarray(inf["inverse"]["tension_N"])
    assert t_inf.max() <= t_default.max() + 1e-9 * t_default.max()
    assert t_inf.max() < t_default.max() - 1.0  # here the minimum norm's largest tension is not the least


def test_robot_file_round_trip(tmp_path):
    spec = cj.load_robot("am15")
    robot = spec.robot.with_distribution("min-inf-norm")
    path = write_robot(tmp_path / "r.toml", robot, spec)
    text = path.read_text()
    assert 'tension_distribution = "min-inf-norm"' in text
    back = cj.load_robot(path).robot
    assert back.distribution == "min-inf-norm" and digest(back) == digest(robot)
    assert "tension_distribution" not in robot_dict(spec.robot)["cable"]  # the default: no key written
    d = tomllib.loads(text)
    d["cable"]["tension_distribution"] = "min-2-norm"
    assert load_robot_dict(d).robot.distribution is None
    d["cable"]["tension_distribution"] = "min-3-norm"
    bad = r"^cable\.tension_distribution: must be one of .*'min-inf-norm'"
    with pytest.raises(RobotFileError, match=bad):
        load_robot_dict(d)
    with pytest.raises(ValueError, match="unknown tension distribution 'min-3-norm'; one of min-2-norm, "):
        spec.robot.with_distribution("min-3-norm")
    with pytest.raises(ValueError, match="Robot.distribution: expected None, a name"):
        spec.robot.with_distribution(3)
    with pytest.raises(ValueError, match="has no robot-file form"):
        write_robot(tmp_path / "o.toml", spec.robot.with_distribution(MinNorm(weights="window")))
