"""Workspace kinds as CASPR and WireX define them, on the accuracy paper's sagging, elastic, pulley-equipped
model and under modulus uncertainty (beyond the papers): the maps layer.

Every kind is a boolean map with a margin per pose, for the straight cables (the rigid inverse model, acc.
Sec. 2.1: what CASPR and WireX compute) and for the sagging ones (the direct geometrico-catenary model at
the compensated lengths, acc. Sec. 2.2: the cables as they hang when the platform is at the pose), side
by side (`<kind>_straight`, `<kind>_sag`; `workspace` is the sagging verdict):

- `static`: some tensions in the window hold the platform under its weight (capacity margin of the
  weight, N), pulleys in range, inside the frame (the accuracy paper's accessible static workspace is the
  straight verdict with its min-2-norm tensions);
- `wrench-feasible`: the same for every external wrench of a box or a list (capacity margin over its
  vertices, N; moments over the length `rho`);
- `wrench-closure`: the cables positively span the wrench space (fully constrained robots; margin in
  [0, 1], `statics.wrench.wrench_closure`);
- `interference`: statically feasible and no two cables (catenaries, or chords) and no cable and the
  platform box closer than the cable diameter plus a clearance (margin, m, `statics.interference`);
- `robust`: statically feasible and, with the commanded lengths held, the direct model's equilibrium
  converged, every tension at both ends in the window, no slack and the pulleys in range at every vertex
  of the modulus box (margin: the least tension margin over the vertices, N);
- `tolerance`: accessible and `Delta p_max` (acc. Eq. 25; and `Delta theta_max` for a rigid body) within
  the user's tolerance over the modulus box (margin: tolerance minus `Delta p_max`, mm).

Beside the kind, every pose has the metrics of both models: capacity margins, tension factor, condition
number of the structure matrix (`statics.workspace_terms`), and for the sagging cables the full model's
stiffness eigenvalues, least-stiff direction and lowest natural frequency (`statics.stiffness`). Sweeps
are chunked, resumable and sharded as the maps (`maps.run_map`); `summarise_workspace` gives the volume
(the grid's fraction times its box, converging as the grid is refined), the accessible fraction and the
bounding box.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np

from ..batch import direct_batch, inverse_batch, workspace_terms_batch
from ..core.status import Status, failed
from ..engine import Executor, digest, take_rows
from ..model.pose import orientation_scale
from ..model.robot import Robot
from ..statics import wrench as wr
from ..statics.equilibrium import WINDOW_TOL
from ..statics.interference import InterferenceSettings
from ..statics.workspace_terms import TermSettings
from ..uncertainty import box as unc
from . import maps
from .search import DEFAULT, SearchSettings

KINDS = ("static", "wrench-feasible", "wrench-closure", "interference", "robust", "tolerance")
"""The workspace kinds (module docstring), `cdpr-jax workspace --kind`."""

SIDE_BY_SIDE = ("static", "wrench-feasible", "wrench-closure", "interference")
"""The kinds with a straight-cable and a sagging-cable verdict (the others are the full model's)."""

SAG_BAND = (0.25, 3.0)
"""`(a, b)`: the sagging cables are solved where the straight cables' capacity margin of the weight is at
least `-(a m g + b sum_i w_i l_i)` (`w_i l_i` the weight of cable i's useful length); the poses further out
stay out of the sagging verdicts (`comp_status` NOT_COMPUTED), where the compensation would only fail,
slowly. Measured with every pose solved (9 x 9 x 6 frame grids, 2026-12-24), sag moved that margin by at
most: am15 0.0064 m g (0.61 of the cables' weight), CoGiRo 0.0069 m g (0.27), IPAnema 1 0.028 m g (9.0:
light cables, a 25 kg platform), CAROCA 0.0008 m g (0.22), FAST 1.63 m g (0.97: 6 kg/m cables over 300 m),
the illustrative robot 0.015 m g (0.83); and it moved no pose into the static workspace."""

_TERMS = ("gravity_margin", "gravity_feasible", "wrench_margin", "wrench_feasible", "closure_margin",
          "closed",
          "condition", "tension_factor", "cable_margin", "platform_margin", "interference_free")
_SAG_ONLY = ("stiffness_eigenvalues", "least_stiff", "frequency_hz")


@dataclasses.dataclass(frozen=True)
class WorkspaceSpec:
    """What `workspace_map` computes.

    - `kind`: one of `KINDS`.
    - `wrenches`: the external wrenches on the platform (v, n), N and N m (n = 3 forces for a point mass,
      6 for a rigid body), the vertices of a box (`statics.wrench.wrench_box_vertices`) or a list; None:
      no external wrench (the `wrench-feasible` kind needs them).
    - `sag`: also the sagging cables' verdicts and the full model's metrics (default True; False: the
      straight cables only, CASPR's model, fast).
    - `box`: the modulus box (`uncertainty.box.modulus_box`) of the `robust` and `tolerance` kinds.
    - `tolerance_mm`, `tolerance_deg`: the `tolerance` kind's bounds on `Delta p_max` (mm) and, for a rigid
      body, `Delta theta_max` (degrees; None: not bounded).
    - `commanded`: the lengths held by the `robust` and `tolerance` kinds: `"rigid"` (the inverse model's,
      the paper's) or `"compensated"` (`maps.COMMANDED`).
    - `interference`: the `InterferenceSettings` of the `interference` kind (default ones).
    - `rho`: the length (m) that puts moments in newtons (default: the farthest attachment point from the
      platform origin; 1 for a point mass).
    - `search`: the worst-case search's settings (`tolerance`)."""

    kind: str = "static"
    wrenches: np.ndarray | None = None
    sag: bool = True
    box: unc.Box | None = None
    tolerance_mm: float | None = None
    tolerance_deg: float | None = None
    commanded: str = "rigid"
    interference: InterferenceSettings | None = None
    rho: float | None = None
    search: SearchSettings = DEFAULT

    def __post_init__(self):
        if self.kind not in KINDS:
            raise ValueError(f"workspace kind: expected one of {', '.join(KINDS)}, got {self.kind!r}")
        if self.kind == "wrench-feasible" and self.wrenches is None:
            raise ValueError("the wrench-feasible workspace needs external wrenches (a box or a list)")
        if self.kind in ("robust", "tolerance") and self.box is None:
            raise ValueError(f"the {self.kind} workspace needs a modulus box")
        if self.box is not None and tuple(self.box.names) != ("E",):
            raise ValueError(f"the {self.kind} workspace takes a box of the moduli E only, got "
                             f"{self.box.names}")
        if self.kind == "tolerance" and self.tolerance_mm is None and self.tolerance_deg is None:
            raise ValueError("the tolerance workspace needs a tolerance (tolerance_mm and / or "
                             "tolerance_deg)")
        for name in ("tolerance_mm", "tolerance_deg", "rho"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be > 0 and finite, got {v}")
        if self.commanded not in maps.COMMANDED:
            raise ValueError(f"commanded: expected one of {list(maps.COMMANDED)}, got {self.commanded!r}")
        if self.kind in ("robust", "tolerance") and not self.sag and self.commanded == "compensated":
            raise ValueError("commanded = compensated needs the sagging model (sag = True)")

    def check(self, robot: Robot) -> None:
        """What depends on the robot: the wrenches' width, `tolerance_deg` only for a rigid body."""
        n = robot.pose_size
        if self.wrenches is not None:
            wr.wrench_list(self.wrenches, n)
        if self.tolerance_deg is not None and not robot.rigid_body:
            raise ValueError("tolerance_deg: a point mass has no orientation (use tolerance_mm)")

    def key(self) -> dict:
        """The manifest key's entries (a map of other settings is never resumed from)."""
        wrenches = None if self.wrenches is None else digest(np.asarray(self.wrenches))
        inter = repr(self.interference or InterferenceSettings()) if self.kind == "interference" else None
        return {"kind": self.kind, "wrenches": wrenches,
                "sag": self.sag, "box": None if self.box is None else digest(self.box),
                "tolerance_mm": self.tolerance_mm, "tolerance_deg": self.tolerance_deg,
                "commanded": self.commanded, "interference": inter, "rho": self.rho,
                "search": repr(self.search) if self.kind == "tolerance" else None}


def moment_length(robot: Robot, spec: WorkspaceSpec) -> float:
    """`rho` (m): `spec.rho`, else `pose.orientation_scale` (the farthest attachment point from the platform
    origin, as the calibration and the robust compensation weigh orientations; 1 for a point mass, which
    has no moments)."""
    if spec.rho is not None:
        return float(spec.rho)
    return float(orientation_scale(robot.attachments)) if robot.rigid_body else 1.0


def _wrenches(robot: Robot, spec: WorkspaceSpec) -> np.ndarray:
    n = robot.pose_size
    if spec.wrenches is None:
        return np.zeros((1, n))
    return wr.wrench_list(spec.wrenches, n)


def _terms(res: dict, terms, suffix: str, idx, n: int) -> None:
    """The `PoseTerms` of rows `idx` into `res` as `<field>_<suffix>` (NaN / False elsewhere)."""
    for name in _TERMS + (_SAG_ONLY if suffix == "sag" else ()):
        v = np.asarray(getattr(terms, name))
        shape = (n,) + v.shape[1:]
        full = np.zeros(shape, dtype=bool) if v.dtype == bool else np.full(shape, np.nan)
        full[idx] = v
        res[f"{name}_{suffix}"] = full


def _verdicts(res: dict, kind: str, suffix: str, base) -> None:
    """`<kind>_<suffix>` and `margin_<suffix>` of a side-by-side kind from the model's terms and its `base`
    (converged, inside the frame, pulleys in range; the margin is NaN where the base fails: a pose beyond
    its pulleys' range has no wrench margin to speak of)."""
    t = lambda name: res[f"{name}_{suffix}"]  # noqa: E731
    static = base & t("gravity_feasible")
    if kind == "static":
        mask, margin = static, t("gravity_margin")
    elif kind == "wrench-feasible":
        mask, margin = base & t("wrench_feasible"), t("wrench_margin")
    elif kind == "wrench-closure":
        mask, margin = base & t("closed"), t("closure_margin")
    else:  # interference
        mask = static & t("interference_free")
        margin = np.minimum(t("cable_margin"), t("platform_margin"))
    res[f"static_{suffix}"] = static
    res[f"{kind}_{suffix}"] = mask
    res[f"margin_{suffix}"] = np.where(base, margin, np.nan)


def workspace_chunk(robot: Robot, pts: np.ndarray, spec: WorkspaceSpec, *, chunk: int | None = None) -> dict:
    """`spec`'s workspace at the poses `pts` (n, k): host arrays with leading axis n (module docstring);
    the fields are listed in `workspace_map`."""
    spec.check(robot)
    n = len(pts)
    cap = chunk or maps.CHUNK
    rho = moment_length(robot, spec)
    W = _wrenches(robot, spec)
    scale = wr.wrench_scale(robot.pose_size, rho if robot.rigid_body else None)
    settings = TermSettings(interference=(spec.interference or InterferenceSettings())
                            if spec.kind == "interference" else None)
    inv = inverse_batch(robot, pts, cap=cap)
    res = {"p_ini": pts, "igm_status": np.asarray(inv.status), "inside": np.asarray(inv.inside_frame),
           "lengths": np.asarray(inv.lengths), "tension_igm": np.asarray(inv.tension)}
    st = workspace_terms_batch(robot, inv, W, scale, settings=settings, cap=cap)
    _terms(res, st, "straight", slice(None), n)
    base = np.asarray(inv.converged & inv.inside_frame & inv.pulley_ok)
    kind = spec.kind if spec.kind in SIDE_BY_SIDE else "static"
    _verdicts(res, kind, "straight", base)
    d = None
    if spec.sag:
        a, b = SAG_BAND
        cables = np.sum(np.asarray(inv.useful_length) * np.asarray(robot.linear_mass * robot.g), axis=-1)
        near = res["gravity_margin_straight"] >= -(a * float(robot.mass * robot.g) + b * cables)
        todo = np.flatnonzero(np.asarray(inv.converged & inv.inside_frame) & near)
        res["comp_status"] = np.full(n, Status.NOT_COMPUTED, dtype=np.int32)
        res["comp_lengths"] = np.full((n, robot.n_cables), np.nan)
        res["dgm_status"] = np.full(n, Status.NOT_COMPUTED, dtype=np.int32)
        idx = np.zeros(0, dtype=int)
        if len(todo):
            c, ok, d = maps.compensated_equilibria(robot, pts[todo], take_rows(inv, todo), cap=cap)
            res["comp_status"][todo] = c["comp_status"]
            res["comp_lengths"][todo] = c["comp_lengths"]
            idx = todo[ok]
        sg = None
        if len(idx):
            res["dgm_status"][idx] = d.status
            sg = workspace_terms_batch(robot, d, W, scale, lengths=res["comp_lengths"][idx], rho=rho,
                                       settings=settings, cap=cap)
        _sag_terms(res, sg, idx, n, robot.pose_size)
        base_sag = np.zeros(n, dtype=bool)
        if len(idx):
            base_sag[idx] = np.asarray(d.converged & d.pulley_ok) & res["inside"][idx]
        _verdicts(res, kind, "sag", base_sag)
        d = (idx, d)
    model = "sag" if spec.sag else "straight"
    if spec.kind in SIDE_BY_SIDE:
        res["workspace"], res["margin"] = res[f"{kind}_{model}"], res[f"margin_{model}"]
    elif spec.kind == "robust":
        _robust(res, robot, spec, inv, d, model, cap)
    else:
        _tolerance(res, robot, spec, pts, model, cap)
    return res


def _sag_terms(res, sg, idx, n, k) -> None:
    """The sagging cables' terms of rows `idx` (NaN / False everywhere where no pose had a sagging solve)."""
    if sg is not None:
        _terms(res, sg, "sag", idx, n)
        return
    for name in _TERMS:
        bool_ = name in ("gravity_feasible", "wrench_feasible", "closed", "interference_free")
        res[f"{name}_sag"] = np.zeros(n, dtype=bool) if bool_ else np.full(n, np.nan)
    res["stiffness_eigenvalues_sag"] = np.full((n, k), np.nan)
    res["least_stiff_sag"] = np.full((n, k), np.nan)
    res["frequency_hz_sag"] = np.full(n, np.nan)


def _robust(res, robot: Robot, spec: WorkspaceSpec, inv, sag, model: str, cap: int) -> None:
    """The `robust` kind: at every vertex of the modulus box, the direct model at the commanded lengths
    (rigid: from the inverse model's start; compensated: from the nominal sagging equilibrium) converged,
    both ends' tensions in the window, no slack, pulleys in range (`DirectGeometry.status` CONVERGED);
    margin the least `min(T - lo, hi - T)` over the vertices, cables and ends (N), with the window the
    status allows (`lo = tau_min (1 - WINDOW_TOL)`, `hi = tau_max (1 + WINDOW_TOL)`), -inf where a
    vertex's solve failed."""
    n = len(res["p_ini"])
    static = res[f"static_{model}"]
    lo, hi = np.asarray(spec.box.lo["E"], dtype=float), np.asarray(spec.box.hi["E"], dtype=float)
    V = unc.vertices(robot.n_cables)
    E_v = np.broadcast_to(lo, V.shape) + V * np.broadcast_to(hi - lo, V.shape)
    if spec.commanded == "compensated":
        idx_all, d = sag
        keep = static[idx_all]
        idx = idx_all[keep]
        lengths, guess = res["comp_lengths"][idx], take_rows(d, np.flatnonzero(keep))
    else:
        idx = np.flatnonzero(static)
        lengths, guess = res["lengths"][idx], take_rows(inv, idx)
    res["robust"] = np.zeros(n, dtype=bool)
    res["margin"] = np.full(n, np.nan)
    res["robust_failed_vertices"] = np.zeros(n, dtype=np.int32)
    if len(idx):
        nv = len(V)
        rows = np.repeat(np.arange(len(idx)), nv)
        out = direct_batch(robot, lengths[rows], np.tile(E_v, (len(idx), 1)), take_rows(guess, rows), cap=cap)
        tmin = np.asarray(robot.tension_min) * (1 - WINDOW_TOL)
        tmax = np.asarray(robot.tension_max) * (1 + WINDOW_TOL)
        T = np.stack([np.asarray(out.tension), np.asarray(out.tension_platform)])  # (2, rows, m)
        mt = np.min(np.minimum(T - tmin, tmax - T), axis=(0, 2))
        mt = np.where(failed(out.status), -np.inf, mt).reshape(len(idx), nv)
        ok = (np.asarray(out.status) == Status.CONVERGED).reshape(len(idx), nv)
        res["robust"][idx] = ok.all(axis=1)
        res["margin"][idx] = mt.min(axis=1)
        res["robust_failed_vertices"][idx] = (~ok).sum(axis=1)
    res["workspace"] = res["robust"]


def _tolerance(res, robot: Robot, spec: WorkspaceSpec, pts, model: str, cap: int) -> None:
    """The `tolerance` kind: `maps.worst_case_chunk` on the statically feasible poses; within tolerance where
    the search succeeded and `Delta p_max <= tolerance_mm` (and `Delta theta_max <= tolerance_deg`);
    margin `tolerance_mm - Delta p_max` (mm; `tolerance_deg - Delta theta_max`, degrees, where only the
    orientation is bounded: never a minimum of the two, which have other units)."""
    n = len(pts)
    idx = np.flatnonzero(res[f"static_{model}"])
    f = lambda name: maps.commanded_field(name, spec.commanded)  # noqa: E731
    res["dp_max_mm"] = np.full(n, np.nan)
    if robot.rigid_body:
        res["dtheta_max_deg"] = np.full(n, np.nan)
    res["tolerance"] = np.zeros(n, dtype=bool)
    res["margin"] = np.full(n, np.nan)
    if len(idx):
        wc = maps.worst_case_chunk(robot, spec.box, pts[idx], settings=spec.search, chunk=cap,
                                   commanded=spec.commanded)
        good = wc["accessible"] & ~failed(wc[f("wc_status")])
        dp = np.where(good, wc[f("dp_max_mm")], np.nan)
        res["dp_max_mm"][idx] = dp
        ok = good & np.isfinite(dp)
        if spec.tolerance_mm is not None:
            ok &= dp <= spec.tolerance_mm
        if robot.rigid_body:  # absent where the chunk had no pose the search could start from
            dth = np.where(good, wc.get(f("dtheta_max_deg"), np.nan), np.nan)
            res["dtheta_max_deg"][idx] = dth
            if spec.tolerance_deg is not None:
                ok &= np.isfinite(dth) & (dth <= spec.tolerance_deg)
        res["tolerance"][idx] = ok
        # one unit per map: mm where the positions are bounded, else degrees
        res["margin"][idx] = (spec.tolerance_mm - dp if spec.tolerance_mm is not None
                              else spec.tolerance_deg - dth)
    res["workspace"] = res["tolerance"]


def workspace_map(
    robot: Robot,
    points: np.ndarray,
    spec: WorkspaceSpec,
    *,
    out_dir: Path | str | None = None,
    key: dict | None = None,
    chunk: int = maps.CHUNK,
    progress: bool = True,
    executor: Executor | None = None,
) -> dict[str, np.ndarray]:
    """`spec`'s workspace over `points` (chunked, resumable, sharded: `maps.run_map`).

    Parameters:

    - `robot`: the `Robot` (its tension distribution for the inverse model's tensions).
    - `points`: the poses (N, k): positions (N, 3) for a point mass, `(x, y, z, roll, pitch, yaw)` (N, 6)
      for a rigid body (`maps.box_grid`).
    - `spec`: the `WorkspaceSpec` (kind, wrenches, box, tolerances...).
    - `out_dir`, `key`, `chunk`, `progress`, `executor`: as `maps.statics_map`.

    Returns:

    - `dict[str, np.ndarray]`: leading axis N. `workspace` (bool) and `margin` (the kind's, module
      docstring); for the side-by-side kinds `<kind>_straight`, `<kind>_sag`, `margin_straight`,
      `margin_sag`, `static_straight`, `static_sag`; the metrics per model (`_straight`, `_sag`):
      `gravity_margin`, `wrench_margin` (N), `gravity_feasible`, `wrench_feasible`, `closure_margin`,
      `closed`, `condition`, `tension_factor`, `cable_margin`, `platform_margin` (m),
      `interference_free`; for the sagging cables `stiffness_eigenvalues_sag` (N, k), N/m,
      `least_stiff_sag` (N, k), `frequency_hz_sag`; `p_ini`, `igm_status`, `inside`, `lengths`,
      `tension_igm`, `comp_status`, `comp_lengths`, `dgm_status`; `robust`, `robust_failed_vertices`
      (robust); `dp_max_mm`, `dtheta_max_deg`, `tolerance` (tolerance)."""
    spec.check(robot)
    objectives = 1 if spec.kind == "tolerance" else 0
    return maps.run_map(lambda pts: workspace_chunk(robot, pts, spec, chunk=chunk), robot, points, key,
                        out_dir, chunk, progress, f"{spec.kind} workspace", objectives=objectives,
                        executor=executor, workspace=spec.key())


def grid_volume(bounds: np.ndarray, plane: bool = False) -> float:
    """The volume (m^3; area m^2 for a plane) of a grid's box `[[x0, x1], [y0, y1], [z0, z1]]`."""
    span = np.diff(np.asarray(bounds, dtype=float), axis=1).ravel()
    return float(np.prod(span[:2] if plane else span))


def summarise_workspace(res: dict[str, np.ndarray], bounds: np.ndarray, spec: WorkspaceSpec, *,
                        plane: bool = False) -> dict:
    """The numbers of a workspace map over the grid box `bounds`: per verdict (the kind's, and for the
    side-by-side kinds `straight` and `sag`), the poses in it, its fraction, its volume (fraction times
    the box's volume; an area on a plane) and bounding box; where sag changes the answer (poses in only
    one verdict); the margin's and metrics' min / median / max over the workspace."""
    box_v = grid_volume(bounds, plane)
    n = len(res["p_ini"])

    def verdict(mask):
        mask = np.asarray(mask, dtype=bool)
        out = {"n": int(mask.sum()), "fraction": float(mask.mean()) if n else 0.0,
               "volume": float(mask.mean() * box_v) if n else 0.0}
        if mask.any():
            p = res["p_ini"][mask, :3]
            out["bounding_box_m"] = [p.min(axis=0).tolist(), p.max(axis=0).tolist()]
        return out

    out = {"kind": spec.kind, "n_poses": int(n), "volume_unit": "m^2" if plane else "m^3",
           "grid_box_volume": box_v, "workspace": verdict(res["workspace"])}
    if spec.kind in SIDE_BY_SIDE:
        s, g = np.asarray(res[f"{spec.kind}_straight"]), None
        out["straight"] = verdict(s)
        if spec.sag:
            g = np.asarray(res[f"{spec.kind}_sag"])
            out["sag"] = verdict(g)
            solved = np.asarray(res["dgm_status"]) != Status.NOT_COMPUTED
            solved &= ~failed(res["dgm_status"])
            out["sag_changes"] = {"only_straight": int((s & ~g & solved).sum()),
                                  "only_sag": int((g & ~s).sum()), "sag_unsolved": int((s & ~solved).sum())}
    where = np.asarray(res["workspace"], dtype=bool)
    stats = {}
    metrics = ("gravity_margin", "wrench_margin", "closure_margin", "condition", "tension_factor")
    fields = ["margin"] + [f"{t}_{m}" for t in metrics for m in ("straight", "sag")]
    fields += ["frequency_hz_sag", "dp_max_mm", "dtheta_max_deg", "cable_margin_sag", "platform_margin_sag"]
    for name in fields:
        v = res.get(name)
        if v is None:
            continue
        ok = where & np.isfinite(v)
        if ok.any():
            stats[name] = _stats(v[ok])
    k = res.get("stiffness_eigenvalues_sag")
    if k is not None and (where & np.isfinite(k[:, 0])).any():
        kk = k[where & np.isfinite(k[:, 0]), 0]
        stats["least_stiffness_n_per_m"] = _stats(kk)
    out["stats"] = stats
    if "dgm_status" in res:  # where the straight cables hold the platform, the sagging solve should work
        expected = np.asarray(res["static_straight"], dtype=bool)
        bad = failed(res["dgm_status"]) | failed(res["comp_status"])
        out["solver_failures"] = int(np.sum(expected & bad))
    return out


def _stats(v: np.ndarray) -> dict:
    return {"min": float(v.min()), "median": float(np.median(v)), "max": float(v.max())}
