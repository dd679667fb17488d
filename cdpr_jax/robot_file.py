"""Robot files: TOML descriptions of a cable-driven parallel robot, validated into a `Robot`.

The schema (every key, its unit and default) is documented in `docs/robot-file.md`. Presets ship as TOML
files in `cdpr_jax/presets/`. All validation of user input happens here, never in `Robot`: every error is a
`RobotFileError` whose message starts with the dotted name of the offending field (indices are 0-based,
e.g. `cable.E_pa[1]`) and ends with the file or preset it came from.
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import jax.numpy as jnp

from .robot import AREA_KINDS, DEAD_LENGTH_MODELS, PULLEY_KINDS, Pulley, Robot

__all__ = ["RobotFileError", "RobotSpec", "list_presets", "load_robot", "load_robot_dict"]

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
    "platform": ("mass_kg", "g_m_s2"),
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

    def choice(self, key: str, options: tuple[str, ...], default: Any = _REQ) -> str:
        v = self.raw(key, default)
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

    def num(self, key: str, default: Any = _REQ, cond: str | None = None) -> float:
        if key not in self.data and default is not _REQ:
            return default
        return self._number(key, self.raw(key), cond)

    def vec(self, key: str, n: int = 3, cond: str | None = None, value: Any = _REQ) -> tuple[float, ...]:
        """A list of exactly `n` numbers (`value` overrides the lookup, for the rows of a matrix)."""
        v = self.raw(key) if value is _REQ else value
        if not isinstance(v, list) or len(v) != n:
            self.fail(key, f"must be a list of {n} numbers, got {v!r}")
        return tuple(self._number(f"{key}[{i}]", x, cond) for i, x in enumerate(v))

    def per_cable(self, key: str, m: int, cond: str | None, default: Any = _REQ) -> tuple[float, ...]:
        """A scalar (the same for every cable) or a list of one value per cable, each satisfying `cond`."""
        if key not in self.data and default is not _REQ:
            return tuple(default) if isinstance(default, tuple) else (float(default),) * m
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


def _inside(p, lo, hi) -> bool:
    return all(a - COINCIDENT_TOL_M <= x <= b + COINCIDENT_TOL_M for x, a, b in zip(p, lo, hi, strict=True))


def load_robot_dict(d: dict, origin: str = "<dict>", path: str | None = None) -> RobotSpec:
    """Validate an already-parsed robot file (a dict, as `tomllib` returns it); `d` is not modified."""
    top = _Section(d, "", origin)
    name = top.text("name")
    if not name.strip():
        top.fail("name", "must be a non-empty string")
    provenance = top.raw("provenance", {})
    if not isinstance(provenance, dict):
        top.fail("provenance", f"must be a table of strings, got {provenance!r}")
    for k, v in provenance.items():
        if not isinstance(v, str):
            top.fail(f"provenance.{k}", f"must be a string, got {v!r}")

    plat = top.sub("platform")
    mass, g = plat.num("mass_kg", cond="pos"), plat.num("g_m_s2", 9.81, "pos")

    frame = top.sub("frame")
    fmin, fmax = frame.vec("min_m"), frame.vec("max_m")
    if any(b <= a for a, b in zip(fmin, fmax, strict=True)):
        frame.fail("max_m", f"must exceed frame.min_m componentwise, got {_fmt(fmax)} vs {_fmt(fmin)}")

    geom = top.sub("geometry")
    exits = geom.points("exits_m")
    m = len(exits)
    for i in range(m):
        if not _inside(exits[i], fmin, fmax):
            geom.fail(
                f"exits_m[{i}]", f"exit {_fmt(exits[i])} is outside the frame {_fmt(fmin)}..{_fmt(fmax)}"
            )
        for j in range(i):
            if math.dist(exits[i], exits[j]) < COINCIDENT_TOL_M:
                geom.fail(f"exits_m[{i}]", f"coincides with exits_m[{j}] {_fmt(exits[j])}")

    cab = top.sub("cable")
    E, area = cab.per_cable("E_pa", m, "pos"), cab.per_cable("area_m2", m, "pos")
    area_kind = cab.choice("area_kind", AREA_KINDS)
    linear_mass = cab.per_cable("linear_mass_kg_m", m, "nonneg", 0.0)
    breaking = cab.per_cable("breaking_load_n", m, "pos")
    t_min = cab.per_cable("tension_min_n", m, "nonneg", 0.0)
    t_max = cab.per_cable("tension_max_n", m, "pos", breaking)
    damping = cab.per_cable("damping_pa_s", m, "nonneg", 0.0)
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

    pul = top.sub("pulley", required=False) or _Section({}, "pulley", origin)
    kind = pul.choice("kind", PULLEY_KINDS, "point")
    if kind == "universal":
        pulley_vals = (
            pul.num("radius_m", cond="pos"),
            pul.num("lever_arm_m", cond="pos"),
            pul.num("weight_n", cond="nonneg"),
            pul.vec("cog_m"),
        )
        if pulley_vals[3][1] != 0:
            pul.fail("cog_m", f"the y component must be 0 (sheave plane x-z), got {pulley_vals[3][1]:g}")
        alpha_max = pul.num("alpha_max_deg", 180.0, cond="pos")
        if alpha_max > 180:
            pul.fail("alpha_max_deg", f"must be in (0, 180], got {alpha_max:g}")
    else:
        pulley_vals = (0.0, 0.0, 0.0, (0.0, 0.0, 0.0))
        alpha_max = 180.0
        keys = ("radius_m", "lever_arm_m", "weight_n", "cog_m", "alpha_max_deg")
        for key in (k for k in keys if k in pul.data):
            if any(x != 0 for x in (pul.vec(key) if key == "cog_m" else (pul.num(key),))):
                pul.fail(key, f"must be absent or zero for kind = 'point', got {pul.data[key]!r}")

    win = top.sub("winch", required=False) or _Section({}, "winch", origin)
    dead_length = win.choice("dead_length", DEAD_LENGTH_MODELS, "none")
    if kind == "universal":
        # the dead segment's direction matters for the pulley equilibrium even when it is not modelled
        winch_exits = win.points("exits_m", m)
        for i, (c, b) in enumerate(zip(winch_exits, exits, strict=True)):
            if math.hypot(c[0] - b[0], c[1] - b[1]) > 1e-6 or c[2] >= b[2]:
                win.fail(
                    f"exits_m[{i}]",
                    f"must be straight below its universal joint geometry.exits_m[{i}] {_fmt(b)} (the "
                    f"accuracy paper's a_i along z_b), got {_fmt(c)}",
                )
    elif dead_length == "none":
        if "exits_m" in win.data:
            win.fail(
                "exits_m", "must be absent when dead_length = 'none' (the winch exits are the cable exits)"
            )
        winch_exits = exits
    else:
        winch_exits = win.points("exits_m", m)
        for i, (c, b) in enumerate(zip(winch_exits, exits, strict=True)):
            if math.dist(c, b) < COINCIDENT_TOL_M:
                win.fail(f"exits_m[{i}]", f"coincides with its cable's exit geometry.exits_m[{i}] {_fmt(b)}")

    trajectories: dict[str, dict] = {}
    traj = top.sub("trajectory", required=False)
    helix = traj and traj.sub("helix", required=False)
    if helix:
        R, pitch, t_sim = (
            helix.num("radius_m", cond="pos"),
            helix.num("pitch_m"),
            helix.num("t_sim_s", cond="pos"),
        )
        beta, coeffs = helix.vec("beta_m"), helix.vec("coeffs", 6)
        a0 = coeffs[0]
        start = (R * math.cos(a0) + beta[0], R * math.sin(a0) + beta[1], pitch * a0 + beta[2])
        if not _inside(start, fmin, fmax):
            helix.fail(None, f"start pose {_fmt(start)} is outside the frame {_fmt(fmin)}..{_fmt(fmax)}")
        trajectories["helix"] = {
            "R": R,
            "pitch": pitch,
            "beta0": beta[0],
            "beta1": beta[1],
            "beta2": beta[2],
            "t_sim": t_sim,
            "coeffs": coeffs,
        }
    trap = traj and traj.sub("trapezoid", required=False)
    if trap:
        start = trap.vec("start_m")
        if not _inside(start, fmin, fmax):
            trap.fail(None, f"start pose {_fmt(start)} is outside the frame {_fmt(fmin)}..{_fmt(fmax)}")
        accel = trap.per_cable("accel_m_s2", m, "nonzero")
        stop = trap.choice("stop", STOP_KINDS, "decelerate")
        if stop == "instant" and "decel_m_s2" in trap.data:
            trap.fail("decel_m_s2", "must be absent when stop = 'instant'")
        trajectories["trapezoid"] = {
            "start": start,
            "accel": accel,
            "v_max": trap.num("v_max_m_s", cond="pos"),
            "t_move": trap.num("t_move_s", cond="pos"),
            "stop": stop,
            "decel": trap.per_cable("decel_m_s2", m, "pos", tuple(abs(a) for a in accel)),
        }

    f64 = lambda x: jnp.asarray(x, dtype=jnp.float64)  # noqa: E731
    radius, lever_arm, weight, cog = pulley_vals
    robot = Robot(
        exits=f64(exits),
        mass=f64(mass),
        g=f64(g),
        E=f64(E),
        area=f64(area),
        linear_mass=f64(linear_mass),
        breaking_load=f64(breaking),
        tension_min=f64(t_min),
        tension_max=f64(t_max),
        damping=f64(damping),
        winch_exits=f64(winch_exits),
        frame_min=f64(fmin),
        frame_max=f64(fmax),
        pulley=Pulley(
            kind=kind, radius=f64(radius), lever_arm=f64(lever_arm), weight=f64(weight), cog=f64(cog),
            alpha_max=f64(math.radians(alpha_max)),
        ),
        name=name,
        area_kind=area_kind,
        dead_length=dead_length,
    )
    return RobotSpec(
        robot=robot,
        trajectories=trajectories,
        description=top.text("description", ""),
        source=top.text("source", ""),
        provenance=dict(provenance),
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
    """(name, description) of every preset shipped in `cdpr_jax/presets/`, sorted by name."""
    return [
        (n, str(_parse(f.read_text(encoding="utf-8"), f"preset '{n}'").get("description", "")))
        for n, f in sorted(_presets().items())
    ]


def load_robot(name_or_path: str | os.PathLike) -> RobotSpec:
    """Load a preset by name (e.g. `"illustrative3"`) or a robot file by path (a `PathLike`, or a string
    ending in `.toml` or containing a path separator)."""
    s = os.fspath(name_or_path)
    if isinstance(name_or_path, os.PathLike) or s.endswith(".toml") or "/" in s or os.sep in s:
        p = Path(s)
        if not p.is_file():
            raise RobotFileError(f"file: robot file not found (in {s})")
        try:
            text = p.read_text(encoding="utf-8")
        except (UnicodeDecodeError, OSError) as e:
            raise RobotFileError(f"file: cannot read the robot file as UTF-8 TOML: {e} (in {s})") from e
        return load_robot_dict(_parse(text, s), origin=s, path=str(p.resolve()))
    presets = _presets()
    if s not in presets:
        raise RobotFileError(f"preset: unknown preset {s!r}; available presets: {', '.join(sorted(presets))}")
    origin = f"preset '{s}'"
    f = presets[s]
    return load_robot_dict(_parse(f.read_text(encoding="utf-8"), origin), origin=origin, path=str(f))
