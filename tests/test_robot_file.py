"""Robot files: presets load and agree with independent computations; every invalid input is reported."""

import copy
import math
import re
import tomllib
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import cdpr_jax  # noqa: F401  (float64 on)
from cdpr_jax import Robot
from cdpr_jax.model.robot_file import (
    RobotFileError,
    RobotSpec,
    build_robot,
    list_presets,
    load_robot,
    load_robot_dict,
    parse_sections,
    validate_cable,
    validate_frame,
    validate_geometry,
    validate_header,
    validate_helix,
    validate_platform,
    validate_pulley,
    validate_sections,
    validate_tension_window,
    validate_trajectories,
    validate_trapezoid,
    validate_winch,
)

PRESETS = ("am15", "caroca3", "cogiro", "fast6", "illustrative3", "ipanema1")
DOCS = Path(__file__).resolve().parents[1] / "docs" / "robot-file.md"


def helix_pose(h, t):
    s = t / h["t_sim"]
    a = sum(c * s**k for k, c in enumerate(h["coeffs"]))
    return np.array(
        [h["R"] * math.cos(a) + h["beta0"], h["R"] * math.sin(a) + h["beta1"], h["pitch"] * a + h["beta2"]]
    )


def in_frame(robot, p):
    return bool(np.all(np.asarray(robot.frame_min) <= p) and np.all(p <= np.asarray(robot.frame_max)))


def static_tensions(robot, p):
    """Independent 3-cable statics: sum_i T_i u_i = m g z."""
    u = np.asarray(robot.exits) - p
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return np.linalg.solve(u.T, np.array([0.0, 0.0, float(robot.mass * robot.g)]))


# --------------------------------------------------------------------------------------------- presets


def test_list_presets():
    presets = dict(list_presets())
    assert tuple(sorted(presets)) == PRESETS
    assert all(presets.values())


@pytest.mark.parametrize("name", PRESETS)
def test_preset_loads(name):
    spec = load_robot(name)
    r = spec.robot
    assert isinstance(spec, RobotSpec) and isinstance(r, Robot) and r.name == name
    assert spec.description and spec.source and spec.provenance and Path(spec.path).name == f"{name}.toml"
    m = r.n_cables
    for leaf in jax.tree_util.tree_leaves(r):
        assert leaf.dtype == jnp.float64
    for field in ("E", "area", "linear_mass", "breaking_load", "tension_min", "tension_max", "damping"):
        assert getattr(r, field).shape == (m,)
    assert r.exits.shape == r.winch_exits.shape == (m, 3)
    assert np.all(r.tension_min < r.tension_max) and np.all(r.tension_max <= r.breaking_load)
    for traj in spec.trajectories.values():
        for v in traj.values():
            assert all(type(x) in (float, str) for x in (v if isinstance(v, tuple) else (v,)))


def test_illustrative3_lengths_tensions_and_helix_end():
    spec = load_robot("illustrative3")
    r, h = spec.robot, spec.trajectories["helix"]
    p1 = helix_pose(h, 0.0)
    np.testing.assert_allclose(p1, [28.86, 0.0, 5.0], atol=1e-12)
    np.testing.assert_allclose(spec.trajectories["trapezoid"]["start"], p1, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(np.asarray(r.exits) - p1, axis=1), 73.2, atol=0.05)
    np.testing.assert_allclose(static_tensions(r, p1), 1594.1, atol=1.0)  # paper: T_i0 = 1594.1 N
    np.testing.assert_allclose(h["coeffs"], np.pi * np.array([0, 0, 0, 60, -90, 36]), rtol=1e-14)
    assert helix_pose(h, h["t_sim"])[2] == pytest.approx(14.42, abs=0.005)  # documented mismatch (text: 20 m)
    assert float(r.g) == 9.8 and float(r.mass) == 300.0 and r.dead_length == "none"
    np.testing.assert_array_equal(r.winch_exits, r.exits)
    assert spec.trajectories["trapezoid"]["decel"] == (0.3, 0.25, 0.25)


def test_caroca3_helix_start_in_frame():
    spec = load_robot("caroca3")
    r, h = spec.robot, spec.trajectories["helix"]
    p1 = helix_pose(h, 0.0)
    np.testing.assert_allclose(p1, [1.0, 0.0, 0.1], atol=1e-12)
    assert in_frame(r, p1) and in_frame(r, helix_pose(h, h["t_sim"]))
    assert spec.trajectories["trapezoid"]["start"] == (1.0, 0.0, 0.1)
    assert "beta2" in " ".join(spec.provenance.values())


def test_fast6_home_lengths_and_helix():
    spec = load_robot("fast6")
    r, h = spec.robot, spec.trajectories["helix"]
    home = np.array([0.0, 0.0, -150.0])
    np.testing.assert_allclose(helix_pose(h, 0.0), home, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(np.asarray(r.exits) - home, axis=1), 284.7, atol=1e-6)
    az = np.degrees(np.arctan2(r.exits[:, 1], r.exits[:, 0])) % 360
    np.testing.assert_allclose(az, (90 + 60 * np.arange(6)) % 360, atol=1e-9)
    np.testing.assert_allclose(helix_pose(h, h["t_sim"]), [-19.64, 14.27, -138.7], atol=0.05)  # paper's P2
    assert in_frame(r, home) and float(r.tension_max[0]) == 5e5 and float(r.mass) == 1e4


def test_am15_universal_pulleys_and_dead_length():
    r = load_robot("am15").robot
    assert r.pulley.kind == "universal" and r.dead_length == "elastic" and r.n_cables == 4
    np.testing.assert_allclose(np.abs(r.exits), 7.5 * np.ones((4, 3)) * [1, 1, 2])
    np.testing.assert_allclose(r.winch_exits[:, :2], r.exits[:, :2])
    np.testing.assert_allclose(r.exits[:, 2] - r.winch_exits[:, 2], 15.0)
    np.testing.assert_allclose(r.tension_min / r.breaking_load, 0.05, atol=0.001)
    np.testing.assert_allclose(r.tension_max / r.breaking_load, 0.50, atol=0.001)
    assert float(r.pulley.radius) == 0.05 and float(r.pulley.lever_arm) == 0.104
    np.testing.assert_allclose(r.pulley.cog, [-0.0334, 0.0, 0.0])
    assert float(r.pulley.weight) == 6.85 and float(r.g) == 9.81


def test_robot_is_a_pytree_vmap_jit():
    r = load_robot("illustrative3").robot
    Es = jnp.linspace(0.7, 1.3, 5) * 102.2e9
    EA = jax.vmap(lambda E: r.with_modulus(E).EA)(Es)
    assert EA.shape == (5, 3) and EA.dtype == jnp.float64
    np.testing.assert_allclose(EA, np.outer(Es, np.full(3, 7.1675e-6)), rtol=1e-15)
    per_cable = jax.vmap(lambda E: r.with_modulus(E).EA)(jnp.outer(Es, jnp.array([1.0, 1.1, 0.9])))
    assert per_cable.shape == (5, 3)
    np.testing.assert_allclose(jax.jit(lambda rb: rb.EA)(r), r.EA)


def test_docs_full_example_loads():
    text = DOCS.read_text()
    block = re.search(r"## Full example.*?```toml\n(.*?)```", text, re.S).group(1)
    spec = load_robot_dict(tomllib.loads(block), origin=str(DOCS))
    r = spec.robot
    assert r.n_cables == 4 and r.dead_length == "rigid" and r.pulley.kind == "point"
    np.testing.assert_allclose(r.E, [100e9, 100e9, 98e9, 101e9])
    np.testing.assert_allclose(r.area, 3e-6)
    assert spec.trajectories["trapezoid"]["decel"] == (0.2,) * 4
    np.testing.assert_allclose(helix_pose(spec.trajectories["helix"], 0.0), [0.0, 0.0, 2.0], atol=1e-12)


# ---------------------------------------------------------------------------------------- valid base dict

BASE = {
    "name": "base3",
    "description": "test robot",
    "source": "tests",
    "provenance": {"all": "invented"},
    "platform": {"mass_kg": 300.0, "g_m_s2": 9.8},
    "frame": {"min_m": [-10.0, -60.0, 0.0], "max_m": [100.0, 60.0, 50.0]},
    "geometry": {"exits_m": [[0.0, 50.0, 50.0], [0.0, -50.0, 50.0], [86.6, 0.0, 50.0]]},
    "cable": {"E_pa": 102.2e9, "area_m2": 7.1675e-6, "area_kind": "metallic", "breaking_load_n": 10290.0},
    "trajectory": {
        "helix": {
            "radius_m": 5.0,
            "pitch_m": 0.5,
            "beta_m": [23.86, 0.0, 5.0],
            "t_sim_s": 50.0,
            "coeffs": [0, 0, 0, 60 * math.pi, -90 * math.pi, 36 * math.pi],
        },
        "trapezoid": {
            "start_m": [28.86, 0.0, 5.0],
            "accel_m_s2": [0.3, 0.25, -0.25],
            "v_max_m_s": 1.0,
            "t_move_s": 7.0,
        },
    },
}
UNIVERSAL = {
    "kind": "universal",
    "radius_m": 0.05,
    "lever_arm_m": 0.104,
    "weight_n": 6.85,
    "cog_m": [-0.03, 0, 0],
}
WINCH = {"dead_length": "elastic", "exits_m": [[0.0, 50.0, 0.0], [0.0, -50.0, 0.0], [86.6, 0.0, 0.0]]}


def load(d):
    return load_robot_dict(d, origin="test-origin")


def test_base_defaults():
    spec = load(copy.deepcopy(BASE))
    r = spec.robot
    assert float(r.g) == 9.8 and r.pulley.kind == "point" and r.dead_length == "none"
    np.testing.assert_array_equal(r.linear_mass, 0.0)
    np.testing.assert_array_equal(r.tension_min, 0.0)
    np.testing.assert_array_equal(r.tension_max, r.breaking_load)
    np.testing.assert_array_equal(r.damping, 0.0)
    tr = spec.trajectories["trapezoid"]
    assert tr["stop"] == "decelerate" and tr["decel"] == (0.3, 0.25, 0.25)
    assert spec.trajectories["helix"]["coeffs"][3] == 60 * math.pi
    d = copy.deepcopy(BASE)
    del d["platform"]["g_m_s2"]
    assert float(load(d).robot.g) == 9.81


def test_universal_pulley_and_dead_length_valid():
    d = copy.deepcopy(BASE)
    d["pulley"], d["winch"] = dict(UNIVERSAL), copy.deepcopy(WINCH)
    r = load(d).robot
    assert r.pulley.kind == "universal" and r.dead_length == "elastic"
    np.testing.assert_allclose(r.winch_exits[:, 2], 0.0)


def test_input_dict_not_modified():
    d = copy.deepcopy(BASE)
    load(d)
    assert d == BASE


def _set(path, value):
    """Mutator setting d[a][b]... = value (value None deletes the key)."""

    def mutate(d):
        *head, last = path
        for k in head:
            d = d[k]
        if value is None:
            del d[last]
        else:
            d[last] = value

    return mutate


def _both(*mutators):
    def mutate(d):
        for f in mutators:
            f(d)

    return mutate


INVALID = {
    "unknown_top_level_key": (_set(["colour"], "red"), "colour: unknown key; expected one of"),
    "unknown_nested_key": (_set(["cable", "E_Pa"], 1.0), "cable.E_Pa: unknown key; expected one of E_pa"),
    "unknown_trajectory_key": (
        _set(["trajectory", "helix", "radius"], 1.0),
        "trajectory.helix.radius: unknown",
    ),
    "unknown_trajectory_kind": (_set(["trajectory", "circle"], {}), "trajectory.circle: unknown key"),
    "missing_name": (_set(["name"], None), "name: required key is missing"),
    "missing_table": (_set(["frame"], None), "frame: required key is missing"),
    "table_not_a_table": (_set(["cable"], 3), "cable: must be a table"),
    "provenance_not_str": (_set(["provenance", "all"], 1), "provenance.all: must be a string"),
    "negative_modulus": (_set(["cable", "E_pa"], -1), "cable.E_pa: must be > 0, got -1"),
    "zero_modulus_one_cable": (
        _set(["cable", "E_pa"], [1e11, 0.0, 1e11]),
        "cable.E_pa[1]: must be > 0, got 0",
    ),
    "zero_area": (_set(["cable", "area_m2"], 0.0), "cable.area_m2: must be > 0"),
    "negative_linear_mass": (
        _set(["cable", "linear_mass_kg_m"], -0.1),
        "cable.linear_mass_kg_m: must be >= 0",
    ),
    "negative_damping": (_set(["cable", "damping_pa_s"], [0, 0, -1]), "cable.damping_pa_s[2]: must be >= 0"),
    "zero_mass": (_set(["platform", "mass_kg"], 0), "platform.mass_kg: must be > 0"),
    "nan_mass": (_set(["platform", "mass_kg"], math.nan), "platform.mass_kg: must be finite"),
    "inf_modulus": (_set(["cable", "E_pa"], math.inf), "cable.E_pa: must be finite"),
    "string_number": (_set(["cable", "area_m2"], "7e-6"), "cable.area_m2: must be a number"),
    "bool_number": (_set(["platform", "g_m_s2"], True), "platform.g_m_s2: must be a number"),
    "coincident_exits": (
        _set(["geometry", "exits_m", 2], [0.0, 50.0, 50.0]),
        "geometry.exits_m[2]: coincides with exits_m[0]",
    ),
    "too_few_exits": (
        _set(["geometry", "exits_m"], [[0.0, 50.0, 50.0], [0.0, -50.0, 50.0]]),
        "geometry.exits_m: must be a list of at least 3",
    ),
    "exit_row_length": (
        _set(["geometry", "exits_m", 1], [0.0, -50.0]),
        "geometry.exits_m[1]: must be a list of 3",
    ),
    "exit_not_number": (
        _set(["geometry", "exits_m", 1], [0.0, "a", 50.0]),
        "geometry.exits_m[1][1]: must be a num",
    ),
    "exit_outside_frame": (
        _set(["geometry", "exits_m", 0], [0.0, 50.0, 51.0]),
        "geometry.exits_m[0]: exit (0, 50, 51) is outside the frame",
    ),
    "frame_vector_length": (_set(["frame", "min_m"], [0.0, 0.0]), "frame.min_m: must be a list of 3 numbers"),
    "frame_max_not_above_min": (_set(["frame", "max_m"], [100.0, 60.0, 0.0]), "frame.max_m: must exceed"),
    "per_cable_list_length": (
        _set(["cable", "E_pa"], [1e11, 1e11]),
        "cable.E_pa: must be a scalar or a list of 3 values (one per cable), got 2",
    ),
    "bad_area_kind": (_set(["cable", "area_kind"], "nominal"), "cable.area_kind: must be one of 'metallic'"),
    "missing_area_kind": (_set(["cable", "area_kind"], None), "cable.area_kind: required key is missing"),
    "tension_min_ge_max": (
        _both(_set(["cable", "tension_min_n"], 600.0), _set(["cable", "tension_max_n"], 500.0)),
        "cable.tension_min_n[0]: must be < cable.tension_max_n[0], got 600 >= 500",
    ),
    "tension_max_above_breaking": (
        _set(["cable", "tension_max_n"], [5000.0, 5000.0, 20000.0]),
        "cable.tension_max_n[2]: must be <= cable.breaking_load_n[2]",
    ),
    "universal_missing_radius": (
        _set(["pulley"], {k: v for k, v in UNIVERSAL.items() if k != "radius_m"}),
        "pulley.radius_m: required key is missing",
    ),
    "universal_zero_lever_arm": (
        _set(["pulley"], {**UNIVERSAL, "lever_arm_m": 0.0}),
        "pulley.lever_arm_m: must be > 0",
    ),
    # a sheave larger than its lever arm, or a pulley larger than the frame, gave all-NaN statics (and
    # output that was not JSON compliant) before these checks
    "universal_radius_above_lever_arm": (
        _set(["pulley"], {**UNIVERSAL, "radius_m": 0.2}),
        "pulley.radius_m: must be <= pulley.lever_arm_m (0.104 m",
    ),
    "universal_radius_larger_than_frame": (
        _set(["pulley"], {**UNIVERSAL, "radius_m": 200.0, "lever_arm_m": 200.0}),
        "pulley.lever_arm_m: lever_arm_m + radius_m (400 m) must be smaller than the frame's smallest side "
        "(50 m)",
    ),
    "point_with_radius": (
        _set(["pulley"], {"kind": "point", "radius_m": 0.05}),
        "pulley.radius_m: must be absent or zero for kind = 'point'",
    ),
    "bad_pulley_kind": (
        _set(["pulley"], {"kind": "sheave"}),
        "pulley.kind: must be one of 'point', 'universal'",
    ),
    "elastic_without_winch_exits": (
        _set(["winch"], {"dead_length": "elastic"}),
        "winch.exits_m: required key",
    ),
    "bad_dead_length": (_set(["winch"], {"dead_length": "stiff"}), "winch.dead_length: must be one of"),
    "none_with_winch_exits": (
        _set(["winch"], {"dead_length": "none", "exits_m": WINCH["exits_m"]}),
        "winch.exits_m: must be absent when dead_length = 'none'",
    ),
    "winch_exits_count": (
        _set(["winch"], {"dead_length": "rigid", "exits_m": WINCH["exits_m"][:2]}),
        "winch.exits_m: must be a list of 3 (one per cable)",
    ),
    "winch_exit_at_cable_exit": (
        _set(["winch"], {"dead_length": "rigid", "exits_m": [[0.0, 50.0, 50.0]] + WINCH["exits_m"][1:]}),
        "winch.exits_m[0]: coincides with its cable's exit",
    ),
    "helix_start_outside_frame": (
        _set(["trajectory", "helix", "beta_m"], [23.86, 0.0, -1.0]),
        "trajectory.helix: start pose (28.86, 0, -1) is outside the frame",
    ),
    "helix_bad_coeffs_length": (
        _set(["trajectory", "helix", "coeffs"], [0, 0, 0, 1, 2]),
        "trajectory.helix.coeffs: must be a list of 6 numbers",
    ),
    "helix_zero_radius": (
        _set(["trajectory", "helix", "radius_m"], 0.0),
        "trajectory.helix.radius_m: must be > 0",
    ),
    "trapezoid_start_outside_frame": (
        _set(["trajectory", "trapezoid", "start_m"], [28.86, 70.0, 5.0]),
        "trajectory.trapezoid: start pose (28.86, 70, 5) is outside the frame",
    ),
    "trapezoid_zero_accel": (
        _set(["trajectory", "trapezoid", "accel_m_s2"], [0.0, 0.25, -0.25]),
        "trajectory.trapezoid.accel_m_s2[0]: must be nonzero",
    ),
    "trapezoid_accel_length": (
        _set(["trajectory", "trapezoid", "accel_m_s2"], [0.3, 0.25]),
        "trajectory.trapezoid.accel_m_s2: must be a scalar or a list of 3",
    ),
    "trapezoid_bad_stop": (
        _set(["trajectory", "trapezoid", "stop"], "brake"),
        "trajectory.trapezoid.stop: must be",
    ),
    "trapezoid_decel_with_instant": (
        _both(
            _set(["trajectory", "trapezoid", "stop"], "instant"),
            _set(["trajectory", "trapezoid", "decel_m_s2"], 0.5),
        ),
        "trajectory.trapezoid.decel_m_s2: must be absent when stop = 'instant'",
    ),
}


@pytest.mark.parametrize("case", sorted(INVALID))
def test_invalid(case):
    mutate, expected = INVALID[case]
    d = copy.deepcopy(BASE)
    mutate(d)
    with pytest.raises(RobotFileError) as info:
        load(d)
    msg = str(info.value)
    assert msg.startswith(expected), msg
    assert msg.endswith("(in test-origin)"), msg


# -------------------------------------------------------------------------------------------- loading files


def test_unknown_preset_lists_available():
    with pytest.raises(RobotFileError, match=r"^preset: unknown preset 'nope'") as info:
        load_robot("nope")
    assert all(name in str(info.value) for name in PRESETS)


def test_file_not_found(tmp_path):
    missing = tmp_path / "missing.toml"
    for arg in (missing, str(missing)):
        with pytest.raises(RobotFileError, match=r"^file: robot file not found") as info:
            load_robot(arg)
        assert str(missing) in str(info.value)


def test_load_from_file_and_errors_name_the_file(tmp_path):
    src = Path(load_robot("caroca3").path).read_text()
    good = tmp_path / "robot.toml"
    good.write_text(src)
    for arg in (good, str(good)):
        spec = load_robot(arg)
        assert spec.robot.name == "caroca3" and spec.path == str(good.resolve())
    bad = tmp_path / "bad.toml"
    bad.write_text(src.replace("mass_kg = 100.0", "mass_kg = -100.0"))
    with pytest.raises(RobotFileError, match=r"^platform\.mass_kg: must be > 0, got -100") as info:
        load_robot(bad)
    assert str(bad) in str(info.value)
    broken = tmp_path / "broken.toml"
    broken.write_text("name = \n")
    with pytest.raises(RobotFileError, match=r"^file: invalid TOML"):
        load_robot(broken)


def test_error_names_the_preset():
    with pytest.raises(RobotFileError) as info:
        load_robot_dict({"name": "x"}, origin="preset 'x'")
    assert str(info.value) == "platform: required key is missing (in preset 'x')"


# ------------------------------------------------------------------------------------- steps, one by one

FRAME = {"frame_min": (-10.0, -60.0, 0.0), "frame_max": (100.0, 60.0, 50.0)}
EXITS = [(0.0, 50.0, 50.0), (0.0, -50.0, 50.0), (86.6, 0.0, 50.0)]


def test_parse_sections_splits_tables_without_checking_values():
    d = copy.deepcopy(BASE)
    d["platform"]["mass_kg"] = -1.0  # a value error: not this step's business
    s = parse_sections(d, "o")
    assert set(s) == {"header", "platform", "frame", "geometry", "cable", "pulley", "winch", "trajectory"}
    assert s["header"] == {k: BASE[k] for k in ("name", "description", "source", "provenance")}
    assert s["platform"] == {"mass_kg": -1.0, "g_m_s2": 9.8} and s["cable"] == BASE["cable"]
    assert s["pulley"] == s["winch"] == {}  # optional tables absent
    assert s["trajectory"] == BASE["trajectory"]
    del d["trajectory"]
    assert parse_sections(d)["trajectory"] == {}


@pytest.mark.parametrize(
    ("mutate", "expected"),
    [
        (_set(["geometry"], None), "geometry: required key is missing (in o)"),
        (_set(["winch"], [1]), "winch: must be a table, got [1] (in o)"),
        (
            _set(["pulley"], {"kind": "point", "radius": 1}),
            "pulley.radius: unknown key; expected one of kind,",
        ),
        (_set(["trajectory", "helix"], 3), "trajectory.helix: must be a table, got 3 (in o)"),
        (_set(["trajectory", "trapezoid", "v_max"], 1.0), "trajectory.trapezoid.v_max: unknown key"),
        (_set(["Name"], "x"), "Name: unknown key; expected one of name,"),
    ],
)
def test_parse_sections_rejects(mutate, expected):
    d = copy.deepcopy(BASE)
    mutate(d)
    with pytest.raises(RobotFileError) as info:
        parse_sections(d, "o")
    assert str(info.value).startswith(expected), str(info.value)


def test_validate_header():
    h = validate_header({"name": "r"})
    assert h == {"name": "r", "description": "", "source": "", "provenance": {}}
    prov = {"a": "b"}
    assert validate_header({"name": "r", "provenance": prov})["provenance"] is not prov  # a copy


def test_validate_platform_and_frame():
    assert validate_platform({"mass_kg": 2}) == {"mass": 2.0, "g": 9.81}
    assert type(validate_platform({"mass_kg": 2})["mass"]) is float
    f = validate_frame({"min_m": [0, -1, 0], "max_m": [1, 1, 2.5]})
    assert f == {"frame_min": (0.0, -1.0, 0.0), "frame_max": (1.0, 1.0, 2.5)}


def test_validate_geometry_any_cable_count():
    exits = [[1, 1, 2], [-1, 1, 2], [-1, -1, 2], [1, -1, 2], [0, 0, 2]]
    frame = {"frame_min": (-1.0, -1.0, 0.0), "frame_max": (1.0, 1.0, 2.0)}  # exits on the boundary: allowed
    g = validate_geometry({"exits_m": exits}, frame)
    assert g == {"exits": [tuple(map(float, e)) for e in exits]}
    exits[4] = [0.0, 0.0, 2.0 + 0.5e-9]  # outside by less than the tolerance COINCIDENT_TOL_M = 1e-9 m
    assert validate_geometry({"exits_m": exits}, frame)["exits"][4][2] == 2.0 + 0.5e-9
    exits[4] = [0.0, 0.0, 2.0 + 2e-9]
    with pytest.raises(RobotFileError, match=r"^geometry\.exits_m\[4\]: exit \(0, 0, 2\) is outside"):
        validate_geometry({"exits_m": exits}, frame)


def test_validate_cable_per_cable_values_and_defaults():
    c = validate_cable(
        {"E_pa": [1e11, 2e11, 3e11, 4e11], "area_m2": 1e-6, "area_kind": "apparent", "breaking_load_n": 900},
        m=4,
    )
    assert c["E"] == (1e11, 2e11, 3e11, 4e11) and c["area"] == (1e-6,) * 4 and c["area_kind"] == "apparent"
    assert c["linear_mass"] == c["damping"] == c["tension_min"] == (0.0,) * 4
    assert c["breaking_load"] == c["tension_max"] == (900.0,) * 4


def test_validate_tension_window_defaults_to_breaking_load():
    w = validate_tension_window({"breaking_load_n": [1000, 2000, 3000], "tension_min_n": 50}, m=3)
    assert w == {
        "breaking_load": (1000.0, 2000.0, 3000.0),
        "tension_min": (50.0, 50.0, 50.0),
        "tension_max": (1000.0, 2000.0, 3000.0),
    }


def test_validate_pulley():
    assert validate_pulley({}) == {
        "kind": "point",
        "radius": 0.0,
        "lever_arm": 0.0,
        "weight": 0.0,
        "cog": (0.0, 0.0, 0.0),
        "alpha_max_deg": 180.0,
    }
    assert validate_pulley({"kind": "point", "radius_m": 0, "cog_m": [0, 0, 0]})["radius"] == 0.0
    u = validate_pulley({**UNIVERSAL, "alpha_max_deg": 45})
    assert u == {
        "kind": "universal",
        "radius": 0.05,
        "lever_arm": 0.104,
        "weight": 6.85,
        "cog": (-0.03, 0.0, 0.0),
        "alpha_max_deg": 45.0,
    }
    assert validate_pulley(UNIVERSAL)["alpha_max_deg"] == 180.0
    # the limits themselves: a sheave as large as its lever arm, a pulley just inside the frame
    assert validate_pulley({**UNIVERSAL, "radius_m": 0.104})["radius"] == 0.104
    assert validate_pulley({**UNIVERSAL, "lever_arm_m": 49.94}, frame=FRAME)["lever_arm"] == 49.94


def test_validate_winch():
    assert validate_winch({}, "point", EXITS) == {"dead_length": "none", "winch_exits": EXITS}
    below = [(x, y, z - 10.0) for x, y, z in EXITS]
    w = validate_winch({"exits_m": [list(p) for p in below]}, "universal", EXITS)
    assert w == {"dead_length": "none", "winch_exits": below}  # universal pulleys need the exits anyway
    w = validate_winch(copy.deepcopy(WINCH), "point", EXITS)
    assert w["dead_length"] == "elastic" and w["winch_exits"] == [tuple(p) for p in WINCH["exits_m"]]


def test_validate_trajectories():
    h = validate_helix(BASE["trajectory"]["helix"], FRAME, 3)
    assert (h["beta0"], h["beta1"], h["beta2"]) == (23.86, 0.0, 5.0) and "beta" not in h
    assert h["R"] == 5.0 and h["pitch"] == 0.5 and h["t_sim"] == 50.0 and len(h["coeffs"]) == 6
    t = validate_trapezoid({**BASE["trajectory"]["trapezoid"], "accel_m_s2": -0.4}, FRAME, 4)
    assert t["accel"] == (-0.4,) * 4 and t["decel"] == (0.4,) * 4 and t["stop"] == "decelerate"
    t = validate_trapezoid({**BASE["trajectory"]["trapezoid"], "stop": "instant"}, FRAME, 3)
    assert t["stop"] == "instant" and t["decel"] == (0.3, 0.25, 0.25)
    only = validate_trajectories({"trapezoid": BASE["trajectory"]["trapezoid"]}, FRAME, 3)
    assert set(only) == {"trapezoid"} and validate_trajectories({}, FRAME, 3) == {}


def test_validate_sections_passes_the_cable_count_on():
    d = copy.deepcopy(BASE)
    d["geometry"]["exits_m"].append([50.0, 0.0, 50.0])
    d["cable"]["E_pa"] = [1e11, 2e11, 3e11, 4e11]
    d["trajectory"]["trapezoid"]["accel_m_s2"] = 0.5
    v = validate_sections(parse_sections(d))
    assert len(v["geometry"]["exits"]) == 4 and v["cable"]["E"] == (1e11, 2e11, 3e11, 4e11)
    assert v["cable"]["area"] == (7.1675e-6,) * 4 and v["trajectories"]["trapezoid"]["decel"] == (0.5,) * 4
    assert v["winch"]["winch_exits"] is v["geometry"]["exits"]
    with pytest.raises(RobotFileError, match=r"^cable\.E_pa: must be a scalar or a list of 4 values"):
        validate_sections(parse_sections({**d, "cable": {**d["cable"], "E_pa": [1e11] * 3}}))


STEP_ERRORS = {
    "header_empty_name": (lambda: validate_header({"name": "  "}), "name: must be a non-empty string"),
    "header_provenance_not_table": (
        lambda: validate_header({"name": "r", "provenance": "x"}),
        "provenance: must be a table of strings, got 'x'",
    ),
    "platform_mass_list": (
        lambda: validate_platform({"mass_kg": [1.0]}),
        "platform.mass_kg: must be a number, got [1.0]",
    ),
    "platform_negative_g": (
        lambda: validate_platform({"mass_kg": 1, "g_m_s2": -9.8}),
        "platform.g_m_s2: must be > 0, got -9.8",
    ),
    "platform_unknown_key": (lambda: validate_platform({"mass": 1}), "platform.mass: unknown key"),
    "frame_degenerate": (
        lambda: validate_frame({"min_m": [0, 0, 0], "max_m": [1, 0, 1]}),
        "frame.max_m: must exceed frame.min_m componentwise, got (1, 0, 1) vs (0, 0, 0)",
    ),
    "frame_shape": (
        lambda: validate_frame({"min_m": [0, 0, 0], "max_m": [[1, 1, 1]]}),
        "frame.max_m: must be a list of 3 numbers",
    ),
    "geometry_coincident": (
        lambda: validate_geometry(
            {"exits_m": [list(EXITS[0]), list(EXITS[1]), [0.0, -50.0, 50.0 + 1e-10]]}, FRAME
        ),
        "geometry.exits_m[2]: coincides with exits_m[1] (0, -50, 50)",
    ),
    "geometry_outside": (
        lambda: validate_geometry({"exits_m": [list(EXITS[0]), list(EXITS[1]), [100.1, 0, 0]]}, FRAME),
        "geometry.exits_m[2]: exit (100.1, 0, 0) is outside the frame (-10, -60, 0)..(100, 60, 50)",
    ),
    "geometry_row_shape": (
        lambda: validate_geometry({"exits_m": [1.0, 2.0, 3.0]}, FRAME),
        "geometry.exits_m[0]: must be a list of 3 numbers, got 1.0",
    ),
    "cable_modulus_count": (
        lambda: validate_cable({**BASE["cable"], "E_pa": [1e11] * 3}, m=4),
        "cable.E_pa: must be a scalar or a list of 4 values (one per cable), got 3 values",
    ),
    "cable_area_nonpositive": (
        lambda: validate_cable({**BASE["cable"], "area_m2": [1e-6, -1e-6, 1e-6]}, m=3),
        "cable.area_m2[1]: must be > 0, got -1e-06",
    ),
    "cable_area_kind": (
        lambda: validate_cable({**BASE["cable"], "area_kind": "Metallic"}, m=3),
        "cable.area_kind: must be one of 'metallic', 'apparent', got 'Metallic'",
    ),
    "tension_min_ge_max": (
        lambda: validate_tension_window(
            {"breaking_load_n": 1000, "tension_min_n": [10, 200, 10], "tension_max_n": [500, 200, 500]}, m=3
        ),
        "cable.tension_min_n[1]: must be < cable.tension_max_n[1], got 200 >= 200",
    ),
    "tension_max_above_breaking": (
        lambda: validate_tension_window({"breaking_load_n": [1000, 800], "tension_max_n": 900}, m=2),
        "cable.tension_max_n[1]: must be <= cable.breaking_load_n[1], got 900 > 800",
    ),
    "tension_missing_breaking": (
        lambda: validate_tension_window({"tension_max_n": 900}, m=2),
        "cable.breaking_load_n: required key is missing",
    ),
    "pulley_cog_y": (
        lambda: validate_pulley({**UNIVERSAL, "cog_m": [0.0, 0.01, 0.0]}),
        "pulley.cog_m: the y component must be 0 (sheave plane x-z), got 0.01",
    ),
    "pulley_alpha_above_180": (
        lambda: validate_pulley({**UNIVERSAL, "alpha_max_deg": 181}),
        "pulley.alpha_max_deg: must be in (0, 180], got 181",
    ),
    "pulley_radius_above_lever_arm": (
        lambda: validate_pulley({**UNIVERSAL, "radius_m": 0.105}),
        "pulley.radius_m: must be <= pulley.lever_arm_m (0.104 m",
    ),
    "pulley_lever_arm_larger_than_frame": (
        lambda: validate_pulley({**UNIVERSAL, "lever_arm_m": 49.96}, frame=FRAME),
        "pulley.lever_arm_m: lever_arm_m + radius_m (50.01 m) must be smaller than the frame's smallest side",
    ),
    "pulley_point_with_cog": (
        lambda: validate_pulley({"cog_m": [0.0, 0.0, 0.1]}),
        "pulley.cog_m: must be absent or zero for kind = 'point', got [0.0, 0.0, 0.1]",
    ),
    "winch_universal_not_below": (
        lambda: validate_winch({"exits_m": [list(p) for p in EXITS]}, "universal", EXITS),
        "winch.exits_m[0]: must be straight below its universal joint geometry.exits_m[0] (0, 50, 50)",
    ),
    "winch_universal_needs_exits": (
        lambda: validate_winch({}, "universal", EXITS),
        "winch.exits_m: required key is missing",
    ),
    "winch_rigid_coincident": (
        lambda: validate_winch(
            {"dead_length": "rigid", "exits_m": [[0, 0, 0], [0, 0, 0], list(EXITS[2])]}, "point", EXITS
        ),
        "winch.exits_m[2]: coincides with its cable's exit geometry.exits_m[2] (86.6, 0, 50)",
    ),
    "helix_coeffs_shape": (
        lambda: validate_helix({**BASE["trajectory"]["helix"], "coeffs": 0.0}, FRAME, 3),
        "trajectory.helix.coeffs: must be a list of 6 numbers, got 0.0",
    ),
    "helix_start_outside": (
        lambda: validate_helix({**BASE["trajectory"]["helix"], "radius_m": 80.0}, FRAME, 3),
        "trajectory.helix: start pose (103.86, 0, 5) is outside the frame (-10, -60, 0)..(100, 60, 50)",
    ),
    "trapezoid_decel_nonpositive": (
        lambda: validate_trapezoid({**BASE["trajectory"]["trapezoid"], "decel_m_s2": [1, 0, 1]}, FRAME, 3),
        "trajectory.trapezoid.decel_m_s2[1]: must be > 0, got 0",
    ),
    "trapezoid_instant_with_bad_decel": (
        lambda: validate_trapezoid(
            {**BASE["trajectory"]["trapezoid"], "stop": "instant", "decel_m_s2": -1}, FRAME, 3
        ),
        "trajectory.trapezoid.decel_m_s2: must be absent when stop = 'instant'",
    ),
    "trajectories_unknown_kind": (
        lambda: validate_trajectories({"circle": {}}, FRAME, 3),
        "trajectory.circle: unknown key; expected one of helix, trapezoid",
    ),
}


@pytest.mark.parametrize("case", sorted(STEP_ERRORS))
def test_step_rejects(case):
    step, expected = STEP_ERRORS[case]
    with pytest.raises(RobotFileError) as info:
        step()
    msg = str(info.value)
    assert msg.startswith(expected), msg
    assert msg.endswith("(in <dict>)"), msg


def _validated4(diameter_m=0.004):
    """A hand-written `validate_sections` result: 4 cables, universal pulleys, rigid dead lengths."""
    exits = [(1.0, 1.0, 2.0), (-1.0, 1.0, 2.0), (-1.0, -1.0, 2.0), (1.0, -1.0, 2.0)]
    return {
        "header": {"name": "hand4", "description": "d", "source": "s", "provenance": {}},
        "platform": {"mass": 12.0, "g": 9.81},
        "frame": {"frame_min": (-1.0, -1.0, 0.0), "frame_max": (1.0, 1.0, 2.0)},
        "geometry": {"exits": exits},
        "cable": {
            "E": (1.0e11, 1.1e11, 0.9e11, 1.05e11),
            "area": (math.pi * diameter_m**2 / 4,) * 4,
            "area_kind": "apparent",
            "linear_mass": (0.01,) * 4,
            "damping": (0.0, 1.0, 2.0, 3.0),
            "breaking_load": (2000.0,) * 4,
            "tension_min": (10.0,) * 4,
            "tension_max": (1000.0, 1100.0, 1200.0, 1300.0),
        },
        "pulley": {
            "kind": "universal",
            "radius": 0.05,
            "lever_arm": 0.1,
            "weight": 5.0,
            "cog": (-0.03, 0.0, 0.01),
            "alpha_max_deg": 45.0,
        },
        "winch": {"dead_length": "rigid", "winch_exits": [(x, y, 0.0) for x, y, _ in exits]},
        "trajectories": {},
    }


def test_build_robot_from_a_hand_written_validated_dict():
    v = _validated4(diameter_m=0.004)
    r = build_robot(v)
    assert r.name == "hand4" and r.area_kind == "apparent" and r.dead_length == "rigid" and r.n_cables == 4
    assert r.pulley.kind == "universal"
    for leaf in jax.tree_util.tree_leaves(r):
        assert leaf.dtype == jnp.float64
    area = math.pi * 0.002**2  # pi r^2 of the 4 mm cable
    np.testing.assert_allclose(r.area, area, rtol=1e-15)
    np.testing.assert_allclose(r.EA, np.array([1.0, 1.1, 0.9, 1.05]) * 1e11 * area, rtol=1e-15)
    assert float(r.pulley.alpha_max) == pytest.approx(math.pi / 4, rel=1e-15)  # 45 degrees in radians
    assert v["pulley"]["alpha_max_deg"] == 45.0  # the validated dict is not modified
    np.testing.assert_array_equal(r.exits, np.array(v["geometry"]["exits"]))
    np.testing.assert_array_equal(r.winch_exits[:, 2], 0.0)
    np.testing.assert_array_equal(r.tension_max, [1000.0, 1100.0, 1200.0, 1300.0])
    np.testing.assert_array_equal(r.damping, [0.0, 1.0, 2.0, 3.0])
    np.testing.assert_array_equal(r.pulley.cog, [-0.03, 0.0, 0.01])
    assert float(r.mass * r.g) == pytest.approx(12.0 * 9.81) and r.frame_max.shape == (3,)


@pytest.mark.parametrize("name", PRESETS)
def test_load_robot_dict_is_the_composition_of_the_steps(name):
    d = tomllib.loads(Path(load_robot(name).path).read_text())
    a = load_robot_dict(d).robot
    b = build_robot(validate_sections(parse_sections(d)))
    assert jax.tree_util.tree_structure(a) == jax.tree_util.tree_structure(b)
    for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b), strict=True):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("name", [n for n, _ in list_presets()])
def test_write_robot_round_trip(name, tmp_path):
    """`write_robot` then `load_robot` gives back every leaf bit for bit (float64 repr), the trajectories,
    the static fields, and the added provenance; a changed leaf (as calibration writes) survives too."""
    from cdpr_jax.model.robot_file import write_robot

    spec = load_robot(name)
    changed = spec.robot.with_modulus(np.asarray(spec.robot.E) * (1 + 1e-3 * np.arange(spec.robot.n_cables)))
    new = tmp_path / "new" / f"{name}.toml"  # its directory does not exist yet
    path = write_robot(new, changed, spec, provenance={"calibrated": "by a test"})
    back = load_robot(path)
    for a, b in zip(jax.tree_util.tree_leaves(changed), jax.tree_util.tree_leaves(back.robot), strict=True):
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=2e-16, atol=0)
    assert (back.robot.name, back.robot.dead_length, back.robot.area_kind, back.robot.pulley.kind) == (
        changed.name, changed.dead_length, changed.area_kind, changed.pulley.kind)
    assert back.trajectories == spec.trajectories
    assert back.provenance == spec.provenance | {"calibrated": "by a test"}


def test_write_robot_refuses_a_batch_of_robots(tmp_path):
    from cdpr_jax.model.robot_file import write_robot

    r = load_robot("illustrative3").robot
    batch = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), r)
    with pytest.raises(ValueError, match="one robot"):
        write_robot(tmp_path / "x.toml", batch)
    assert not (tmp_path / "x.toml").exists()
