"""Robot files: TOML descriptions of a cable-driven parallel robot, validated into a `Robot`.

The schema (every key, its unit and default) is documented in `docs/robot-file.md`. Presets ship as TOML
files in `cdpr_jax/presets/`. All validation of user input happens here, never in `Robot`: every error is a
`RobotFileError` whose message starts with the dotted name of the offending field (indices are 0-based,
e.g. `cable.E_pa[1]`) and ends with the file or preset it came from.

`load_robot_dict` runs three steps, each usable alone: `parse_sections` (the raw tables: unknown keys, missing
tables), `validate_sections` (one `validate_<table>` a table, each reading its keys through a table of
`Field`s: plain Python numbers, tuples and strings, named as the `Robot` fields they become) and
`build_robot` (float64 arrays, degrees to radians).
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, NamedTuple

import jax
import numpy as np

from .robot import (
    AREA_KINDS,
    DEAD_LENGTH_MODELS,
    DISTRIBUTION_NAMES,
    PULLEY_KINDS,
    Pulley,
    Robot,
    inertia_problem,
)

__all__ = [
    "Field",
    "RobotFileError",
    "RobotSpec",
    "build_robot",
    "list_presets",
    "load_robot",
    "load_robot_dict",
    "parse_sections",
    "robot_dict",
    "robot_toml",
    "validate_cable",
    "validate_frame",
    "validate_geometry",
    "validate_header",
    "validate_helix",
    "validate_platform",
    "validate_pulley",
    "validate_sections",
    "validate_tension_window",
    "validate_trajectories",
    "validate_trapezoid",
    "validate_winch",
    "write_robot",
]

COINCIDENT_TOL_M = 1e-9
"""Two points closer than this (m) are coincident; also the tolerance of the frame-boundary tests."""

_REQ = object()  # marks a required key
_CONDS = {  # name -> (predicate, text for the message)
    None: (lambda x: True, ""),
    "pos": (lambda x: x > 0, "> 0"),
    "nonneg": (lambda x: x >= 0, ">= 0"),
    "nonzero": (lambda x: x != 0, "nonzero"),
}
_KEYS = {
    "": (
        "name",
        "description",
        "source",
        "provenance",
        "platform",
        "frame",
        "geometry",
        "cable",
        "pulley",
        "winch",
        "trajectory",
    ),
    "platform": ("mass_kg", "g_m_s2", "attachments_m", "cog_m", "inertia_kgm2"),
    "frame": ("min_m", "max_m"),
    "geometry": ("exits_m",),
    "cable": (
        "E_pa",
        "area_m2",
        "area_kind",
        "linear_mass_kg_m",
        "breaking_load_n",
        "tension_min_n",
        "tension_max_n",
        "damping_pa_s",
        "tension_distribution",
    ),
    "pulley": ("kind", "radius_m", "lever_arm_m", "weight_n", "cog_m", "alpha_max_deg"),
    "winch": ("dead_length", "exits_m"),
    "trajectory": ("helix", "trapezoid"),
    "trajectory.helix": ("radius_m", "pitch_m", "beta_m", "t_sim_s", "coeffs"),
    "trajectory.trapezoid": ("start_m", "accel_m_s2", "v_max_m_s", "t_move_s", "stop", "decel_m_s2"),
}
STOP_KINDS = ("decelerate", "instant")


class RobotFileError(ValueError):
    """An invalid robot file. The message starts with the dotted field name and names the file/preset."""


@dataclass(frozen=True)
class RobotSpec:
    """A validated robot file: the `Robot` plus what the file says about it."""

    robot: Robot
    trajectories: dict[str, dict]
    description: str
    source: str
    provenance: dict[str, str]
    path: str


class Field(NamedTuple):
    """One key of a table and what its value must be; `_Section.read` checks it."""

    key: str
    shape: tuple = ()
    """() a number, (n,) n numbers, ("m",) per cable (a scalar or m values), (None or "m", 3) [x, y, z] rows
    (at least 3, or one per cable)."""
    cond: str | None = None
    """A key of `_CONDS`, for every number."""
    default: Any = _REQ
    """The value when the key is absent (a scalar is broadcast for shape ("m",)), or a function of the fields
    read before it; `_REQ` for a required key."""
    options: tuple[str, ...] | None = None
    """For a string key: its allowed values (`shape` and `cond` unused)."""


class _Section:
    """One TOML table: rejects unknown keys, reads typed and range-checked values by key."""

    def __init__(self, data: Any, prefix: str, origin: str):
        self.prefix, self.origin = prefix, origin
        if not isinstance(data, dict):
            self.fail(None, f"must be a table, got {data!r}")
        allowed = _KEYS[prefix]
        for key in data:
            if key not in allowed:
                self.fail(key, f"unknown key; expected one of {', '.join(allowed)}")
        self.data = data

    def name(self, key: str | None) -> str:
        return ".".join(p for p in (self.prefix, key) if p) or "<top level>"

    def fail(self, key: str | None, msg: str):
        raise RobotFileError(f"{self.name(key)}: {msg} (in {self.origin})")

    def raw(self, key: str, default: Any = _REQ) -> Any:
        if key in self.data:
            return self.data[key]
        if default is _REQ:
            self.fail(key, "required key is missing")
        return default

    def sub(self, key: str, required: bool = True) -> _Section | None:
        if key not in self.data and not required:
            return None
        return _Section(self.raw(key), self.name(key), self.origin)

    def text(self, key: str, default: Any = _REQ) -> str:
        v = self.raw(key, default)
        if not isinstance(v, str):
            self.fail(key, f"must be a string, got {v!r}")
        return v

    def read(self, fields: dict[str, Field], m: int = 0) -> dict[str, Any]:
        """The one field reader: {name: value} of each `Field` in order; "m" in a shape is `m` cables."""
        out: dict[str, Any] = {}
        for name, f in fields.items():
            if f.key not in self.data and f.default is not _REQ:
                d = f.default(out) if callable(f.default) else f.default
                out[name] = (float(d),) * m if f.shape == ("m",) and not isinstance(d, tuple) else d
            elif f.options is not None:
                out[name] = self.choice(f.key, f.options)
            elif f.shape == ():
                out[name] = self.num(f.key, f.cond)
            elif f.shape == ("m",):
                out[name] = self.per_cable(f.key, m, f.cond)
            elif len(f.shape) == 1:
                out[name] = self.vec(f.key, f.shape[0], f.cond)
            else:
                out[name] = self.points(f.key, m if f.shape[0] == "m" else None)
        return out

    def choice(self, key: str, options: tuple[str, ...]) -> str:
        v = self.raw(key)
        if v not in options:
            self.fail(key, f"must be one of {', '.join(map(repr, options))}, got {v!r}")
        return v

    def _number(self, field: str, v: Any, cond: str | None) -> float:
        """The one value check: a finite real number satisfying `cond`."""
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.fail(field, f"must be a number, got {v!r}")
        x = float(v)
        if not math.isfinite(x):
            self.fail(field, f"must be finite, got {x}")
        ok, what = _CONDS[cond]
        if not ok(x):
            self.fail(field, f"must be {what}, got {x:g}")
        return x

    def num(self, key: str, cond: str | None = None) -> float:
        return self._number(key, self.raw(key), cond)

    def vec(self, key: str, n: int = 3, cond: str | None = None, value: Any = _REQ) -> tuple[float, ...]:
        """A list of exactly `n` numbers (`value` overrides the lookup, for the rows of a matrix)."""
        v = self.raw(key) if value is _REQ else value
        if not isinstance(v, list) or len(v) != n:
            self.fail(key, f"must be a list of {n} numbers, got {v!r}")
        return tuple(self._number(f"{key}[{i}]", x, cond) for i, x in enumerate(v))

    def per_cable(self, key: str, m: int, cond: str | None) -> tuple[float, ...]:
        """A scalar (the same for every cable) or a list of one value per cable, each satisfying `cond`."""
        v = self.raw(key)
        if isinstance(v, list):
            if len(v) != m:
                self.fail(
                    key, f"must be a scalar or a list of {m} values (one per cable), got {len(v)} values"
                )
            return self.vec(key, m, cond=cond)
        return (self._number(key, v, cond),) * m

    def points(self, key: str, m: int | None = None) -> list[tuple[float, float, float]]:
        """A list of [x, y, z] rows: `m` of them, or at least 3 when `m` is None."""
        v = self.raw(key)
        if not isinstance(v, list) or (m is None and len(v) < 3) or (m is not None and len(v) != m):
            want = "at least 3" if m is None else f"{m} (one per cable)"
            self.fail(key, f"must be a list of {want} [x, y, z] rows, got {v!r}")
        return [self.vec(f"{key}[{i}]", value=row) for i, row in enumerate(v)]


def _fmt(p) -> str:
    return "(" + ", ".join(f"{x:g}" for x in p) + ")"


def _require_inside(sec: _Section, key: str | None, what: str, p, frame: dict) -> None:
    """Fail at `key` unless the point `p` lies in the validated `frame` (closed box, tolerance 1e-9 m)."""
    lo, hi = frame["frame_min"], frame["frame_max"]
    if not all(a - COINCIDENT_TOL_M <= x <= b + COINCIDENT_TOL_M for x, a, b in zip(p, lo, hi, strict=True)):
        sec.fail(key, f"{what} {_fmt(p)} is outside the frame {_fmt(lo)}..{_fmt(hi)}")


# ------------------------------------------------------------------------------------------- 1. sections

_TABLES = {  # top-level table -> required
    "platform": True,
    "frame": True,
    "geometry": True,
    "cable": True,
    "pulley": False,
    "winch": False,
    "trajectory": False,
}


def parse_sections(d: dict, origin: str = "<dict>") -> dict[str, dict]:
    """Split a parsed file into raw tables (`header`: top-level keys); unknown keys, missing tables fail."""
    top = _Section(d, "", origin)
    tables = {name: top.sub(name, required) for name, required in _TABLES.items()}
    if tables["trajectory"] is not None:
        for kind in _KEYS["trajectory"]:
            tables["trajectory"].sub(kind, required=False)
    header = {k: v for k, v in d.items() if k not in _TABLES}
    return {"header": header} | {name: {} if t is None else t.data for name, t in tables.items()}


# ------------------------------------------------------------------------------ 2. one validator a section

# validated name (a `Robot` field where there is one) -> Field, in the order they are checked
_PLATFORM = {"mass": Field("mass_kg", cond="pos"), "g": Field("g_m_s2", cond="pos", default=9.81)}
_FRAME = {"frame_min": Field("min_m", (3,)), "frame_max": Field("max_m", (3,))}
_GEOMETRY = {"exits": Field("exits_m", (None, 3))}
_CABLE = {
    "E": Field("E_pa", ("m",), "pos"),
    "area": Field("area_m2", ("m",), "pos"),
    "area_kind": Field("area_kind", options=AREA_KINDS),
    "linear_mass": Field("linear_mass_kg_m", ("m",), "nonneg", 0.0),
    "damping": Field("damping_pa_s", ("m",), "nonneg", 0.0),
    "distribution": Field("tension_distribution", default=None, options=DISTRIBUTION_NAMES),
}
_TENSION = {
    "breaking_load": Field("breaking_load_n", ("m",), "pos"),
    "tension_min": Field("tension_min_n", ("m",), "nonneg", 0.0),
    "tension_max": Field("tension_max_n", ("m",), "pos", lambda v: v["breaking_load"]),
}
_POINT_PULLEY = {
    "radius": 0.0,
    "lever_arm": 0.0,
    "weight": 0.0,
    "cog": (0.0, 0.0, 0.0),
    "alpha_max_deg": 180.0,
}
_UNIVERSAL_PULLEY = {
    "radius": Field("radius_m", cond="pos"),
    "lever_arm": Field("lever_arm_m", cond="pos"),
    "weight": Field("weight_n", cond="nonneg"),
    "cog": Field("cog_m", (3,)),
    "alpha_max_deg": Field("alpha_max_deg", cond="pos", default=180.0),
}
_HELIX = {
    "R": Field("radius_m", cond="pos"),
    "pitch": Field("pitch_m"),
    "t_sim": Field("t_sim_s", cond="pos"),
    "beta": Field("beta_m", (3,)),
    "coeffs": Field("coeffs", (6,)),
}
_TRAPEZOID = {
    "start": Field("start_m", (3,)),
    "accel": Field("accel_m_s2", ("m",), "nonzero"),
    "v_max": Field("v_max_m_s", cond="pos"),
    "t_move": Field("t_move_s", cond="pos"),
    "stop": Field("stop", default="decelerate", options=STOP_KINDS),
    "decel": Field("decel_m_s2", ("m",), "pos", lambda v: tuple(abs(a) for a in v["accel"])),
}


def validate_header(raw: dict, origin: str = "<dict>") -> dict:
    """The top-level keys: a non-empty `name`, `description` and `source` strings, `provenance` of strings."""
    top = _Section(raw, "", origin)
    name = top.text("name")
    if not name.strip():
        top.fail("name", "must be a non-empty string")
    provenance = top.raw("provenance", {})
    if not isinstance(provenance, dict):
        top.fail("provenance", f"must be a table of strings, got {provenance!r}")
    for k, v in provenance.items():
        if not isinstance(v, str):
            top.fail(f"provenance.{k}", f"must be a string, got {v!r}")
    return {
        "name": name,
        "description": top.text("description", ""),
        "source": top.text("source", ""),
        "provenance": dict(provenance),
    }


def validate_platform(raw: dict, origin: str = "<dict>") -> dict:
    """`[platform]`: the mass (kg, > 0) and gravity (m/s^2, > 0, default 9.81)."""
    return _Section(raw, "platform", origin).read(_PLATFORM)


def validate_rigid_body(raw: dict, m: int, origin: str = "<dict>") -> dict:
    """`[platform]`'s rigid-body keys (none: the point mass): `attachments_m`, one [x, y, z] row per
    cable in the platform frame; `cog_m` (default the origin); `inertia_kgm2`, 3 rows, symmetric positive
    definite (optional: statics need none)."""
    sec = _Section(raw, "platform", origin)
    if "attachments_m" not in raw:
        for key in ("cog_m", "inertia_kgm2"):
            if key in raw:
                sec.fail(key, "needs attachments_m (a rigid-body platform); a point mass has neither")
        return {}
    out = {"attachments": sec.points("attachments_m", m), "cog": sec.vec("cog_m") if "cog_m" in raw else
           (0.0, 0.0, 0.0)}
    if "inertia_kgm2" in raw:
        rows = sec.raw("inertia_kgm2")
        if not isinstance(rows, list) or len(rows) != 3:
            sec.fail("inertia_kgm2", f"must be 3 rows of 3 numbers (kg m^2), got {rows!r}")
        J = np.array([sec.vec(f"inertia_kgm2[{i}]", value=r) for i, r in enumerate(rows)])
        problem = inertia_problem(J)
        if problem:
            sec.fail("inertia_kgm2", problem)
        out["inertia"] = J.tolist()
    return out


def validate_frame(raw: dict, origin: str = "<dict>") -> dict:
    """`[frame]`: the bounding box's corners, `max_m` above `min_m` componentwise."""
    frame = _Section(raw, "frame", origin)
    v = frame.read(_FRAME)
    fmin, fmax = v["frame_min"], v["frame_max"]
    if any(b <= a for a, b in zip(fmin, fmax, strict=True)):
        frame.fail("max_m", f"must exceed frame.min_m componentwise, got {_fmt(fmax)} vs {_fmt(fmin)}")
    return v


def validate_geometry(raw: dict, frame: dict, origin: str = "<dict>") -> dict:
    """`[geometry]`: at least 3 distinct cable exits, each inside the validated `frame`."""
    geom = _Section(raw, "geometry", origin)
    v = geom.read(_GEOMETRY)
    exits = v["exits"]
    for i, e in enumerate(exits):
        _require_inside(geom, f"exits_m[{i}]", "exit", e, frame)
        for j in range(i):
            if math.dist(e, exits[j]) < COINCIDENT_TOL_M:
                geom.fail(f"exits_m[{i}]", f"coincides with exits_m[{j}] {_fmt(exits[j])}")
    return v


def validate_tension_window(raw: dict, m: int, origin: str = "<dict>") -> dict:
    """`[cable]`'s tension window: 0 <= tension_min < tension_max <= breaking_load (tension_max's default)."""
    cab = _Section(raw, "cable", origin)
    v = cab.read(_TENSION, m)
    breaking, t_min, t_max = v["breaking_load"], v["tension_min"], v["tension_max"]
    for i in range(m):
        if t_min[i] >= t_max[i]:
            cab.fail(
                f"tension_min_n[{i}]", f"must be < cable.tension_max_n[{i}], got {t_min[i]:g} >= {t_max[i]:g}"
            )
        if t_max[i] > breaking[i]:
            cab.fail(
                f"tension_max_n[{i}]",
                f"must be <= cable.breaking_load_n[{i}], got {t_max[i]:g} > {breaking[i]:g}",
            )
    return v


def validate_cable(raw: dict, m: int, origin: str = "<dict>") -> dict:
    """`[cable]` for `m` cables: modulus, area and its kind, linear mass, damping, and the tension window."""
    return _Section(raw, "cable", origin).read(_CABLE, m) | validate_tension_window(raw, m, origin)


def validate_pulley(raw: dict, origin: str = "<dict>", *, frame: dict | None = None) -> dict:
    """`[pulley]`: point pulleys (the default; other keys absent or 0) or universal-joint pulleys, whose
    sheave radius is at most the lever arm and which fit in the validated `frame` (when given): lever arm
    plus radius smaller than the frame's smallest side."""
    pul = _Section(raw, "pulley", origin)
    kind = pul.read({"kind": Field("kind", default="point", options=PULLEY_KINDS)})["kind"]
    if kind == "point":
        for key in (f.key for f in _UNIVERSAL_PULLEY.values() if f.key in pul.data):
            if any(x != 0 for x in (pul.vec(key) if key == "cog_m" else (pul.num(key),))):
                pul.fail(key, f"must be absent or zero for kind = 'point', got {pul.data[key]!r}")
        return {"kind": kind, **_POINT_PULLEY}
    v = pul.read(_UNIVERSAL_PULLEY)
    if v["cog"][1] != 0:
        pul.fail("cog_m", f"the y component must be 0 (sheave plane x-z), got {v['cog'][1]:g}")
    if v["alpha_max_deg"] > 180:
        pul.fail("alpha_max_deg", f"must be in (0, 180], got {v['alpha_max_deg']:g}")
    r, h = v["radius"], v["lever_arm"]
    if r > h:
        pul.fail(
            "radius_m",
            f"must be <= pulley.lever_arm_m ({h:g} m: a larger sheave encloses the universal joint), "
            f"got {r:g}",
        )
    if frame is not None:
        side = min(b - a for a, b in zip(frame["frame_min"], frame["frame_max"], strict=True))
        if h + r >= side:
            pul.fail(
                "lever_arm_m",
                f"lever_arm_m + radius_m ({h + r:g} m) must be smaller than the frame's smallest side "
                f"({side:g} m), got lever_arm_m {h:g}",
            )
    return {"kind": kind, **v}


def validate_winch(raw: dict, pulley_kind: str, exits: list, origin: str = "<dict>") -> dict:
    """`[winch]`: the dead-length model and winch exits, checked against the cable `exits` and pulley kind."""
    win = _Section(raw, "winch", origin)
    dead_length = win.read({"dead_length": Field("dead_length", default="none", options=DEAD_LENGTH_MODELS)})
    if pulley_kind != "universal" and dead_length["dead_length"] == "none":
        if "exits_m" in win.data:
            win.fail(
                "exits_m", "must be absent when dead_length = 'none' (the winch exits are the cable exits)"
            )
        return dead_length | {"winch_exits": exits}
    winch_exits = win.points("exits_m", len(exits))
    for i, (c, b) in enumerate(zip(winch_exits, exits, strict=True)):
        if pulley_kind == "universal":
            # the dead segment's direction matters for the pulley equilibrium even when it is not modelled
            if math.hypot(c[0] - b[0], c[1] - b[1]) > 1e-6 or c[2] >= b[2]:
                win.fail(
                    f"exits_m[{i}]",
                    f"must be straight below its universal joint geometry.exits_m[{i}] {_fmt(b)} (the "
                    f"accuracy paper's a_i along z_b), got {_fmt(c)}",
                )
        elif math.dist(c, b) < COINCIDENT_TOL_M:
            win.fail(f"exits_m[{i}]", f"coincides with its cable's exit geometry.exits_m[{i}] {_fmt(b)}")
    return dead_length | {"winch_exits": winch_exits}


def validate_helix(raw: dict, frame: dict, m: int, origin: str = "<dict>") -> dict:
    """`[trajectory.helix]`: radius, pitch, duration, offset, 6 angle coefficients; start pose in `frame`."""
    helix = _Section(raw, "trajectory.helix", origin)
    v = helix.read(_HELIX)
    R, pitch, beta, a0 = v["R"], v["pitch"], v.pop("beta"), v["coeffs"][0]
    start = (R * math.cos(a0) + beta[0], R * math.sin(a0) + beta[1], pitch * a0 + beta[2])
    _require_inside(helix, None, "start pose", start, frame)
    return v | {f"beta{i}": b for i, b in enumerate(beta)}


def validate_trapezoid(raw: dict, frame: dict, m: int, origin: str = "<dict>") -> dict:
    """`[trajectory.trapezoid]`: start pose in `frame`, nonzero per-cable accelerations, speed, time, stop."""
    trap = _Section(raw, "trajectory.trapezoid", origin)
    if trap.data.get("stop") == "instant" and "decel_m_s2" in trap.data:  # before decel_m_s2's value
        trap.fail("decel_m_s2", "must be absent when stop = 'instant'")
    v = trap.read(_TRAPEZOID, m)
    _require_inside(trap, None, "start pose", v["start"], frame)
    return v


TRAJECTORY_VALIDATORS = {"helix": validate_helix, "trapezoid": validate_trapezoid}


def validate_trajectories(raw: dict, frame: dict, m: int, origin: str = "<dict>") -> dict[str, dict]:
    """`[trajectory]`: each sub-table present, validated by its kind's entry of `TRAJECTORY_VALIDATORS`."""
    _Section(raw, "trajectory", origin)
    return {
        kind: check(raw[kind], frame, m, origin)
        for kind, check in TRAJECTORY_VALIDATORS.items()
        if kind in raw
    }


def validate_sections(sections: dict[str, dict], origin: str = "<dict>") -> dict[str, dict]:
    """Validate `parse_sections`' tables in dependency order (frame -> exits -> cables, pulley -> winch)."""
    v = {
        "header": validate_header(sections["header"], origin),
        "platform": validate_platform(sections["platform"], origin),
        "frame": validate_frame(sections["frame"], origin),
    }
    v["geometry"] = validate_geometry(sections["geometry"], v["frame"], origin)
    m = len(v["geometry"]["exits"])
    v["platform"] |= validate_rigid_body(sections["platform"], m, origin)
    v["cable"] = validate_cable(sections["cable"], m, origin)
    v["pulley"] = validate_pulley(sections["pulley"], origin, frame=v["frame"])
    v["winch"] = validate_winch(sections["winch"], v["pulley"]["kind"], v["geometry"]["exits"], origin)
    v["trajectories"] = validate_trajectories(sections["trajectory"], v["frame"], m, origin)
    return v


# --------------------------------------------------------------------------------------------- 3. build


def _arrays(fields: dict) -> dict:
    """Every number (or nested list of numbers) as a float64 array; strings and None (static fields)
    unchanged."""
    # `device_put` of a numpy array: `jnp.asarray` of a list compiles a conversion per shape
    return {k: x if x is None or isinstance(x, str) else jax.device_put(np.asarray(x, dtype=np.float64))
            for k, x in fields.items()}


def build_robot(validated: dict) -> Robot:
    """The `Robot` of `validate_sections`' result: float64 arrays, `alpha_max` from degrees to radians."""
    pulley = dict(validated["pulley"])
    pulley["alpha_max"] = math.radians(pulley.pop("alpha_max_deg"))
    fields = {}
    for section in ("platform", "frame", "geometry", "cable", "winch"):
        fields |= _arrays(validated[section])
    return Robot(**fields, pulley=Pulley(**_arrays(pulley)), name=validated["header"]["name"])


def load_robot_dict(d: dict, origin: str = "<dict>", path: str | None = None) -> RobotSpec:
    """Validate an already-parsed robot file (a dict, as `tomllib` returns it); `d` is not modified."""
    validated = validate_sections(parse_sections(d, origin), origin)
    header = validated["header"]
    return RobotSpec(
        robot=build_robot(validated),
        trajectories=validated["trajectories"],
        description=header["description"],
        source=header["source"],
        provenance=header["provenance"],
        path=path or origin,
    )


def _presets() -> dict[str, Any]:
    folder = resources.files("cdpr_jax").joinpath("presets")
    return {Path(f.name).stem: f for f in folder.iterdir() if f.name.endswith(".toml")}


def _parse(text: str, origin: str) -> dict:
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise RobotFileError(f"file: invalid TOML: {e} (in {origin})") from e


def list_presets() -> list[tuple[str, str]]:
    """The presets shipped in `cdpr_jax/presets/`.

    Parameters: none.

    Returns:

    - `list[tuple[str, str]]`: `(name, description)` of every preset, sorted by name (the description
      is "" where a file has none; a preset that is not valid TOML raises `RobotFileError`)."""
    return [
        (n, str(_parse(f.read_text(encoding="utf-8"), f"preset '{n}'").get("description", "")))
        for n, f in sorted(_presets().items())
    ]


def load_robot(name_or_path: str | os.PathLike) -> RobotSpec:
    """Load a preset by name or a robot file by path (the format of `docs/robot-file.md`), validated.

    Parameters:

    - `name_or_path`: a preset name (e.g. `"illustrative3"`, see `list_presets`) or a robot file's path
      (a `PathLike`, or a string ending in `.toml` or containing a path separator).

    Returns:

    - `RobotSpec`: the `robot`, its `trajectories`, `description`, `source`, `provenance` and the `path`
      it was read from. An unknown preset, a missing or unreadable file, invalid TOML or an invalid
      field raises `RobotFileError` (a `ValueError`; the message starts with the dotted field name)."""
    s = os.fspath(name_or_path)
    if isinstance(name_or_path, os.PathLike) or s.endswith(".toml") or "/" in s or os.sep in s:
        p = Path(s)
        if p.is_dir():
            raise RobotFileError(f"file: {s} is a directory, not a robot file (give a .toml file's path)")
        if not p.is_file():
            raise RobotFileError(f"file: robot file not found (in {s})")
        try:
            text = p.read_text(encoding="utf-8-sig")  # without the UTF-8 byte-order mark some editors write
        except (UnicodeDecodeError, OSError) as e:
            raise RobotFileError(f"file: cannot read the robot file as UTF-8 TOML: {e} (in {s})") from e
        return load_robot_dict(_parse(text, s), origin=s, path=str(p.resolve()))
    presets = _presets()
    if s not in presets:
        raise RobotFileError(f"preset: unknown preset {s!r}; available presets: {', '.join(sorted(presets))}")
    origin = f"preset '{s}'"
    f = presets[s]
    return load_robot_dict(_parse(f.read_text(encoding="utf-8"), origin), origin=origin, path=str(f))


# --------------------------------------------------------------------------------------------- 4. write


def _plain(x) -> Any:
    """A leaf as plain Python floats (nested lists for arrays)."""
    import numpy as np

    a = np.asarray(x, dtype=float)
    return float(a) if a.ndim == 0 else a.tolist()


def _per_cable(values: list[float]) -> Any:
    """A scalar when every cable has the same value (as a file would say it), else the list."""
    return values[0] if all(v == values[0] for v in values) else values


def robot_dict(
    robot: Robot, like: RobotSpec | None = None, *, provenance: dict[str, str] | None = None
) -> dict:
    """The robot file (as the dict `tomllib` would return) that `load_robot_dict` turns back into `robot`:
    every `Robot` leaf from `robot`, the description, source, provenance and trajectories from `like` (a
    loaded file, e.g. the one `robot` was calibrated or optimised from), `provenance` entries added or
    replaced. The keys come from the same `Field` tables the loader reads."""
    import numpy as np

    if np.ndim(robot.exits) != 2:
        raise ValueError(f"robot: expected one robot (exits of shape (m, 3)), got {np.shape(robot.exits)}")
    rigid = float(np.asarray(robot.dead_rigid)) > 0 and robot.dead_length == "elastic"
    dead = "rigid" if rigid else robot.dead_length
    values = {
        "mass": robot.mass, "g": robot.g, "frame_min": robot.frame_min, "frame_max": robot.frame_max,
        "exits": robot.exits, "E": robot.E, "area": robot.area, "linear_mass": robot.linear_mass,
        "damping": robot.damping, "breaking_load": robot.breaking_load, "tension_min": robot.tension_min,
        "tension_max": robot.tension_max,
    }

    def table(fields: dict[str, Field]) -> dict:
        out = {}
        for name, f in fields.items():
            if name == "area_kind":
                out[f.key] = robot.area_kind
                continue
            if name == "distribution":
                if robot.distribution is not None:
                    out[f.key] = _distribution_key(robot)
                continue
            v = _plain(values[name])
            out[f.key] = _per_cable(v) if f.shape == ("m",) else v
        return out

    d: dict[str, Any] = {
        "name": robot.name,
        "description": like.description if like else "",
        "source": like.source if like else "",
        "provenance": dict(like.provenance if like else {}) | dict(provenance or {}),
        "platform": table(_PLATFORM) | _rigid_body_table(robot),
        "frame": table(_FRAME),
        "geometry": table(_GEOMETRY),
        "cable": table(_CABLE) | table(_TENSION),
    }
    p = robot.pulley
    if p.kind == "universal":
        d["pulley"] = {
            "kind": p.kind, "radius_m": _plain(p.radius), "lever_arm_m": _plain(p.lever_arm),
            "weight_n": _plain(p.weight), "cog_m": _plain(p.cog),
            "alpha_max_deg": math.degrees(_plain(p.alpha_max)),
        }
    d["winch"] = {"dead_length": dead}
    if p.kind == "universal" or dead != "none":
        d["winch"]["exits_m"] = _plain(robot.winch_exits)
    trajectories = {}
    for kind, spec in (like.trajectories if like else {}).items():
        fields = {"helix": _HELIX, "trapezoid": _TRAPEZOID}[kind]
        t = {}
        for name, f in fields.items():
            if name == "beta":
                t[f.key] = [float(spec[f"beta{i}"]) for i in range(3)]
            elif name == "decel" and spec.get("stop") == "instant":
                continue  # the loader refuses a deceleration with an instant stop (it fills in its own)
            elif spec.get(name) is not None:
                v = spec[name]
                t[f.key] = v if isinstance(v, str) else _plain(v)
        trajectories[kind] = t
    if trajectories:
        d["trajectory"] = trajectories
    return d


def _distribution_key(robot: Robot) -> str:
    """`cable.tension_distribution` of `robot` (set, not the default): its name; a distribution object has
    none (`ValueError`)."""
    d = robot.distribution
    if not isinstance(d, str):
        raise ValueError(f"Robot.distribution: {d!r} has no robot-file form (cable.tension_distribution "
                         f"takes a name: {', '.join(DISTRIBUTION_NAMES)})")
    return d


def _rigid_body_table(robot: Robot) -> dict:
    """`[platform]`'s rigid-body keys of `robot` (none for the point mass)."""
    if not robot.rigid_body:
        return {}
    out = {"attachments_m": _plain(robot.attachments), "cog_m": _plain(robot.centre_of_mass)}
    if robot.inertia is not None:
        out["inertia_kgm2"] = _plain(robot.inertia)
    return out


def _toml_value(v: Any, indent: str = "") -> str:
    import json

    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string: the same escapes
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(float(v))  # repr round-trips float64 exactly
    if v and isinstance(v[0], list):  # rows: one a line
        return "[\n" + "".join(f"{indent}    {_toml_value(r)},\n" for r in v) + f"{indent}]"
    return "[" + ", ".join(_toml_value(x) for x in v) + "]"


def robot_toml(
    robot: Robot, like: RobotSpec | None = None, *, provenance: dict[str, str] | None = None
) -> str:
    """`robot_dict` as TOML text (the robot file format of `docs/robot-file.md`)."""
    d = robot_dict(robot, like, provenance=provenance)
    lines = [f"{k} = {_toml_value(d[k])}" for k in ("name", "description", "source")]

    def table(name: str, t: dict) -> None:
        lines.extend(["", f"[{name}]"])
        lines.extend(f"{k} = {_toml_value(v)}" for k, v in t.items())

    table("provenance", d["provenance"])
    for name in ("platform", "frame", "geometry", "cable", "pulley", "winch"):
        if name in d:
            table(name, d[name])
    for kind, t in d.get("trajectory", {}).items():
        table(f"trajectory.{kind}", t)
    return "\n".join(lines) + "\n"


def write_robot(path: str | os.PathLike, robot: Robot, like: RobotSpec | None = None, *,
                provenance: dict[str, str] | None = None) -> Path:
    """Write `robot_toml(robot, like, provenance=...)` to `path` (atomically, creating its folder); the
    file loads back with `load_robot` to `robot`'s parameters.

    Parameters:

    - `path`: the file to write (str or `PathLike`; replaced if it exists).
    - `robot`: the `Robot` whose every leaf is written (one robot: exits of shape (m, 3), else
      `ValueError`).
    - `like`: a loaded `RobotSpec` (e.g. the one `robot` was calibrated or optimised from) whose
      description, source, provenance and trajectories are kept; default None.
    - `provenance`: entries added to or replacing the provenance table; default None.

    Returns:

    - `Path`: `path`. What would not load back raises `RobotFileError` before anything is written."""
    from ..engine.io import write_atomic

    text = robot_toml(robot, like, provenance=provenance)
    load_robot_dict(tomllib.loads(text), origin=os.fspath(path))  # what is written must load
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, text.encode("utf-8"))
    return Path(path)
