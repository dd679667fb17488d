"""Batched dynamics benchmark: `cdpr_jax.dynamics.ode.simulate_batch` against scipy `solve_ivp` (RK45).

The illustrative 3-cable robot of the dynamics paper follows its helix (Eq. 13, t in [0, 50] s, outputs at
501 times) with the logarithmic tension law (Eq. 3), for batches of Young's moduli E drawn uniformly in
[0.7, 1.3] * 102.2 GPa. Both sides use rtol = 1e-8, atol = 1e-10; scipy Dormand-Prince 5(4), cdpr_jax
`--solver` (default `fast`: `dynamics.FAST`, Tsit5 5(4) in the fused loop of `explicit_rk`; `dopri5`:
diffrax's Dopri5, the method of scipy's RK45; `tsit5`: diffrax's Tsit5; `fused-dopri5`: Dopri5 in the
fused loop).

- cdpr_jax: `simulate_batch(robot, helix, law, ts, {"E": E}, modal=False, solver=...)`, jitted once per
  batch size n:
  positions, velocities, tensions, elongations, strains and slack flags at every output time, without the
  natural frequencies (`--modal` adds them; scipy computes none of these). `compile_s` is
  the first call minus the steady time; the steady time is the best of several repeats.
- scipy: `solve_ivp(method="RK45", t_eval=ts)` one trajectory at a time, with the same model written
  independently here in plain Python/numpy (point mass `m p'' = sum T_i u_i + m g`,
  `T_i = T0_i + E S ln(l_i / l_ref_i(t))`, `l_ref` the rigid inverse kinematics of the helix, `T0` from
  `W T0 = -m g` at `p_d(0)`). Its rate is measured on a subset of each batch and reported per trajectory.

`max_abs_diff_m` is the largest |p_cdpr_jax - p_scipy| over the compared trajectories and output times.

`--host-devices N` runs on N XLA host devices (`--xla_force_host_platform_device_count`, set before JAX
loads): `simulate_batch` then integrates one group of samples per device.

`--baseline NAME` also times another solver at each n, alternating with `--solver` in the same process.

`--rigid`: a rigid-body platform instead (`rigid_main`): `cogiro` (8 cables, 91 kg, Newton-Euler with
its inertia) follows one rest-to-rest turn of a helix (radius 5 cm, 10 cm rise, t in [0, 2] s, 101
outputs) at the constant orientation (3, -2, 10) degrees with the log law, for 64 and 256 moduli per
cable (E_nom x U(0.7, 1.3)); `simulate_batch` (`--solver`, the batch on the last axis, one shared step)
against `jax.jit(jax.vmap(simulate))` with `simulate`'s default solver (diffrax's Dopri5, per-sample
adaptive steps) and with `FAST` (the same fused Tsit5 loop, vmapped), alternating in one process; no
scipy. Results go to `dynamics_rigid-<UTC timestamp>.json`.

Usage: python benchmarks/dynamics.py [--quick] [--json PATH] [--solver NAME] [--baseline NAME]
       [--host-devices N] [--rigid]
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
from scipy.integrate import solve_ivp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import add_json_argument, load_average, machine_info, write_results  # noqa: E402

SOLVERS = {  # --solver name -> the solver object, from the dynamics module
    "fast": lambda d: d.FAST,
    "dopri5": lambda d: d.DOPRI5,
    "tsit5": lambda d: d.TSIT5,
    "fused-dopri5": lambda d: d.FusedRK(d.DOPRI5),
}
E_NOMINAL_PA = 102.2e9
RTOL, ATOL = 1e-8, 1e-10
T_END, N_OUT = 50.0, 501
SEED = 0


# --------------------------------------------------------------------------------------------------------
# Independent numpy model (no cdpr_jax inside the right-hand side)
# --------------------------------------------------------------------------------------------------------
class NumpyModel:
    """Point-mass CDPR on a Hencky (log) tension law, following the dynamics paper's equations.

    `exits` (m, 3), `mass`, `g`, `EA` (m,) N, helix parameters of Eq. 13. The constants are plain Python
    floats so the right-hand side is scalar `math` code (for three cables this is several times faster
    than small-array numpy, whose per-call overhead dominates); `rhs_numpy` is the vectorised form.
    """

    def __init__(self, exits, mass, g, EA, helix: dict):
        self.helix = dict(helix)
        self.b = np.asarray(exits, dtype=float)
        self.m = float(mass)
        self.g = float(g)
        self.EA = np.asarray(EA, dtype=float)
        self.R, self.pitch = float(helix["R"]), float(helix["pitch"])
        self.beta = (float(helix["beta0"]), float(helix["beta1"]), float(helix["beta2"]))
        self.t_sim = float(helix["t_sim"])
        self.coeffs = tuple(float(a) for a in helix["coeffs"])
        self._horner = tuple(reversed(self.coeffs))
        self.p0 = self.desired(0.0)
        # static equilibrium at p_d(0): W T0 = -m g with W = [u_1 .. u_m], u_i = (b_i - p) / |b_i - p|
        d = self.b - self.p0
        u = d / np.linalg.norm(d, axis=1, keepdims=True)
        weight = np.array([0.0, 0.0, -self.m * self.g])
        if len(self.b) == 3:
            self.T0 = np.linalg.solve(u.T, -weight)
        else:  # minimum-norm solution (not used for the 3-cable benchmark robot)
            self.T0 = np.linalg.lstsq(u.T, -weight, rcond=None)[0]
        self._b = [tuple(float(x) for x in row) for row in self.b]
        self._EA_m = [float(x) / self.m for x in self.EA]
        self._T0_m = [float(x) / self.m for x in self.T0]

    def with_EA(self, EA) -> NumpyModel:
        """The same robot and helix with other axial rigidities (T0 does not depend on them)."""
        return NumpyModel(self.b, self.m, self.g, np.broadcast_to(EA, self.EA.shape), self.helix)

    def angle(self, t: float) -> float:
        s = min(max(t, 0.0), self.t_sim) / self.t_sim
        ta = 0.0
        for a in self._horner:
            ta = ta * s + a
        return ta

    def desired(self, t: float) -> np.ndarray:
        ta = self.angle(t)
        b0, b1, b2 = self.beta
        return np.array([self.R * math.cos(ta) + b0, self.R * math.sin(ta) + b1, self.pitch * ta + b2])

    def y0(self) -> np.ndarray:
        return np.concatenate([self.p0, np.zeros(3)])

    def rhs(self, t, y):
        """`[v, a]` with `a = sum_i T_i u_i / m + g`, scalar math (fast for a handful of cables)."""
        x, yy, z, vx, vy, vz = y
        ta = self.angle(t)
        b0, b1, b2 = self.beta
        px = self.R * math.cos(ta) + b0
        py = self.R * math.sin(ta) + b1
        pz = self.pitch * ta + b2
        ax = ay = 0.0
        az = -self.g
        for (bx, by, bz), EA_m, T0_m in zip(self._b, self._EA_m, self._T0_m, strict=True):
            dx, dy, dz = bx - x, by - yy, bz - z
            l2 = dx * dx + dy * dy + dz * dz
            lr2 = (bx - px) ** 2 + (by - py) ** 2 + (bz - pz) ** 2
            l = math.sqrt(l2)
            # T = T0 + E S ln(l / l_ref);  force T u = T d / l
            f = (T0_m + EA_m * 0.5 * math.log(l2 / lr2)) / l
            ax += f * dx
            ay += f * dy
            az += f * dz
        return [vx, vy, vz, ax, ay, az]

    def rhs_numpy(self, t, y):
        """The same right-hand side with numpy arrays over the cables."""
        p, v = y[:3], y[3:]
        d = self.b - p
        l = np.sqrt(np.einsum("ij,ij->i", d, d))
        dr = self.b - self.desired(t)
        l_ref = np.sqrt(np.einsum("ij,ij->i", dr, dr))
        T = self.T0 + self.EA * np.log(l / l_ref)
        a = (T / l) @ d / self.m
        a[2] -= self.g
        return np.concatenate([v, a])

    def solve(self, ts: np.ndarray, rhs=None):
        return solve_ivp(
            rhs or self.rhs, (float(ts[0]), float(ts[-1])), self.y0(), method="RK45", t_eval=ts, rtol=RTOL,
            atol=ATOL,
        )


# --------------------------------------------------------------------------------------------------------


def _best_times(fns, arg, repeats: int) -> list[float]:
    """Best wall time of each function over `repeats` rounds, the functions alternating within a round
    (so that a side-by-side ratio sees the same machine load)."""
    best = [math.inf] * len(fns)
    for _ in range(repeats):
        for j, fn in enumerate(fns):
            t0 = time.perf_counter()
            fn(arg).p.block_until_ready()
            best[j] = min(best[j], time.perf_counter() - t0)
    return best


def _scipy_run(model: NumpyModel, E: np.ndarray, area: np.ndarray, ts: np.ndarray, progress: bool):
    """Integrate each modulus in `E` with scipy; returns (wall seconds, list of (501, 3) positions, nfev)."""
    iterator = range(len(E))
    if progress:
        try:
            from tqdm import tqdm

            iterator = tqdm(iterator, desc="scipy", leave=False, file=sys.stderr)
        except ImportError:
            pass
    ps, nfev = [], []
    t0 = time.perf_counter()
    for k in iterator:
        sol = model.with_EA(E[k] * area).solve(ts)
        if sol.status != 0:
            raise RuntimeError(f"scipy solve_ivp failed for E = {E[k]:.6g}: {sol.message}")
        ps.append(sol.y[:3].T)
        nfev.append(sol.nfev)
    return time.perf_counter() - t0, ps, nfev


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="batches 1 and 64 only, 4 scipy trajectories each")
    add_json_argument(ap, "dynamics")
    ap.add_argument("--modal", action="store_true",
                    help="also compute natural frequencies and mode shapes at every output time")
    ap.add_argument("--no-progress", action="store_true", help="no tqdm bar for the scipy loop")
    ap.add_argument("--solver", choices=sorted(SOLVERS), default="fast", help="cdpr_jax's integrator")
    ap.add_argument("--baseline", choices=sorted(SOLVERS), default=None,
                    help="also time this solver, alternating with --solver in one process (speed-up, diff)")
    ap.add_argument("--host-devices", type=int, default=None, metavar="N",
                    help="XLA host devices to split the batch over (default: JAX's, usually 1)")
    ap.add_argument("--rigid", action="store_true",
                    help="cogiro's rigid body: simulate_batch against jax.vmap(simulate), no scipy")
    args = ap.parse_args(argv)
    load0 = load_average()
    if args.host_devices is not None:
        if "jax" in sys.modules:
            raise RuntimeError("--host-devices must be set before JAX is imported")
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                                   + f" --xla_force_host_platform_device_count={args.host_devices}").strip()
    if args.rigid:
        return rigid_main(args, load0)

    import jax
    import jax.numpy as jnp

    import cdpr_jax  # noqa: F401  (switches JAX to float64)
    from cdpr_jax.cable.tension import make_law
    from cdpr_jax.dynamics import ode as dynamics
    from cdpr_jax.dynamics.ode import simulate_batch
    from cdpr_jax.model.robot_file import load_robot
    from cdpr_jax.model.trajectory import from_spec

    spec = load_robot("illustrative3")
    robot = spec.robot
    helix_spec = spec.trajectories["helix"]
    helix = from_spec("helix", helix_spec)
    law = make_law("log")
    solver = SOLVERS[args.solver](dynamics)
    ts_np = np.linspace(0.0, T_END, N_OUT)
    ts = jnp.asarray(ts_np)

    ns = (1, 64) if args.quick else (1, 64, 256, 1024)
    n_scipy_max = 4 if args.quick else 8
    rng = np.random.default_rng(SEED)
    area = np.asarray(robot.area)
    exits = np.asarray(robot.exits)
    model = NumpyModel(exits, float(robot.mass), float(robot.g), np.asarray(robot.EA), helix_spec)

    # sanity: the scalar (timed) and the vectorised numpy right-hand sides agree
    y_test = model.y0() + np.array([0.01, -0.02, 0.03, 0.1, 0.2, -0.1])
    assert np.allclose(model.rhs(3.7, y_test), model.rhs_numpy(3.7, y_test), rtol=1e-12, atol=1e-9)

    cases = []
    print(f"illustrative3 helix, log law, t in [0, {T_END:g}] s, {N_OUT} outputs, "
          f"rtol {RTOL:g}, atol {ATOL:g}")
    print(f"jax {jax.__version__} on {len(jax.devices())} x {jax.devices()[0]} ({os.cpu_count()} CPUs), "
          f"solver {args.solver}")
    header = (
        f"{'n':>6} {'compile_s':>10} {'jax_s':>9} {'jax traj/s':>11} {'scipy traj/s':>13} {'ratio':>8} "
        f"{'max diff (m)':>13} {'steps':>6}"
    )
    print(header)
    print("-" * len(header))
    for n in ns:
        E = rng.uniform(0.7, 1.3, size=n) * E_NOMINAL_PA

        def batch(s):
            return jax.jit(lambda E_: simulate_batch(robot, helix, law, ts, {"E": E_}, modal=args.modal,
                                                     solver=s))

        fn = batch(solver)
        E_j = jnp.asarray(E)
        t0 = time.perf_counter()
        res = fn(E_j)
        res.p.block_until_ready()
        first = time.perf_counter() - t0
        repeats = 5 if n <= 64 else (3 if n <= 256 else 2)
        fns = [fn]
        if args.baseline:
            fns.append(batch(SOLVERS[args.baseline](dynamics)))
            p_base = np.asarray(fns[1](E_j).p)
        steady, *base = _best_times(fns, E_j, repeats)
        if not bool(np.all(np.asarray(res.ok))):
            raise RuntimeError(f"cdpr_jax simulation failed for n = {n}")
        p_jax = np.asarray(res.p)

        k = min(n, n_scipy_max)
        scipy_s, p_sp, nfev = _scipy_run(model, E[:k], area, ts_np, progress=not args.no_progress)
        diff = max(float(np.max(np.abs(p_jax[i] - p_sp[i]))) for i in range(k))

        case = {
            "n": n,
            "cdpr_jax_traj_per_s": n / steady,
            "scipy_traj_per_s": k / scipy_s,
            "ratio": (n / steady) / (k / scipy_s),
            "max_abs_diff_m": diff,
            "compile_s": max(first - steady, 0.0),
            "steps": int(np.max(np.asarray(res.num_steps))),  # the most of any device's group
            "cdpr_jax_steady_s": steady,
            "cdpr_jax_first_call_s": first,
            "cdpr_jax_repeats": repeats,
            "scipy_trajectories": k,
            "scipy_s": scipy_s,
            "scipy_nfev_mean": float(np.mean(nfev)),
        }
        if args.baseline:
            case.update(baseline_steady_s=base[0], speedup_vs_baseline=base[0] / steady,
                        max_abs_diff_to_baseline_m=float(np.max(np.abs(p_jax - p_base))))
        cases.append(case)
        print(f"{n:>6} {case['compile_s']:>10.2f} {steady:>9.4f} {case['cdpr_jax_traj_per_s']:>11.1f} "
              f"{case['scipy_traj_per_s']:>13.3f} {case['ratio']:>8.1f} {diff:>13.2e} {case['steps']:>6}",
              flush=True)
        if args.baseline:
            print(f"{'':>6} baseline {args.baseline}: {base[0]:.4f} s in the same process, "
                  f"{base[0] / steady:.2f}x the time, max diff {case['max_abs_diff_to_baseline_m']:.2e} m",
                  flush=True)

    out = {
        "benchmark": "dynamics",
        "timestamp_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "machine": machine_info(load0),
        "settings": {
            "robot": "illustrative3",
            "trajectory": "helix",
            "tension_law": "log",
            "t_span_s": [0.0, T_END],
            "n_outputs": N_OUT,
            "rtol": RTOL,
            "atol": ATOL,
            "E_nominal_pa": E_NOMINAL_PA,
            "E_range_factor": [0.7, 1.3],
            "E_sampling": f"numpy default_rng({SEED}).uniform, one draw per batch size in order {list(ns)}",
            "batch_sizes": list(ns),
            "cdpr_jax": f"jax.jit(simulate_batch) per n, solver {args.solver}, shared step per device, "
                        "max norm over the device's samples",
            "solver": args.solver,
            "baseline": args.baseline,
            "host_devices": len(jax.devices()),
            "scipy": "solve_ivp RK45 per trajectory, t_eval = ts, scalar-math Python RHS",
            "scipy_trajectories_max": n_scipy_max,
            "quick": args.quick,
            "modal": args.modal,
        },
        "cases": cases,
    }
    path = write_results("dynamics", out, args.json, quick=args.quick)
    print(f"wrote {path}")
    return 0


RIGID_T_END, RIGID_N_OUT = 2.0, 101


def rigid_main(args, load0) -> int:
    """`--rigid`: `simulate_batch` on cogiro's rigid body against `jax.vmap(simulate)` (see the module
    docstring)."""
    import jax
    import jax.numpy as jnp

    import cdpr_jax as cj
    from cdpr_jax.dynamics import ode as dynamics
    from cdpr_jax.model.trajectory import ConstantOrientation, Helix

    robot = cj.load_robot("cogiro").robot
    turn = 2 * math.pi  # t_a(s) = 2 pi (10 s^3 - 15 s^4 + 6 s^5): one turn, at rest at both ends
    helix = Helix(R=0.05, pitch=0.1 / turn, beta0=0.15, beta1=-0.1, beta2=2.5, t_sim=RIGID_T_END,
                  coeffs=(0.0, 0.0, 0.0, 10 * turn, -15 * turn, 6 * turn))
    rpy = (3.0, -2.0, 10.0)
    traj = ConstantOrientation(path=helix, rpy_deg=rpy)
    law = cj.make_law("log")
    solver = SOLVERS[args.solver](dynamics)
    ts = jnp.linspace(0.0, RIGID_T_END, RIGID_N_OUT)
    ns = (16, 64) if args.quick else (64, 256)
    rng = np.random.default_rng(SEED)
    m = robot.n_cables
    print(f"cogiro rigid body, helix turn at rpy {rpy} deg, log law, t in [0, {RIGID_T_END:g}] s, "
          f"{RIGID_N_OUT} outputs, rtol {RTOL:g}, atol {ATOL:g}, modal {args.modal}")
    print(f"jax {jax.__version__} on {len(jax.devices())} x {jax.devices()[0]} ({os.cpu_count()} CPUs), "
          f"simulate_batch solver {args.solver}")
    header = (f"{'n':>5} {'batch_s':>8} {'vmap_s':>8} {'ratio':>6} {'vmapfast_s':>10} {'ratio':>6} "
              f"{'compile b/v/vf (s)':>19} {'steps b/v':>10} {'max|dp| (m)':>12}")
    print(header)
    print("-" * len(header))
    cases = []
    for n in ns:
        E = jnp.asarray(float(robot.E[0]) * rng.uniform(0.7, 1.3, size=(n, m)))
        fns = {
            "batch": jax.jit(lambda E_: cj.simulate_batch(robot, traj, law, ts, {"E": E_}, modal=args.modal,
                                                          solver=solver)),
            "vmap": jax.jit(jax.vmap(lambda e: cj.simulate(robot.with_modulus(e), traj, law, ts,
                                                           modal=args.modal))),
            "vmap_fast": jax.jit(jax.vmap(lambda e: cj.simulate(robot.with_modulus(e), traj, law, ts,
                                                                modal=args.modal, solver=dynamics.FAST))),
        }
        first, res = {}, {}
        for name, fn in fns.items():
            t0 = time.perf_counter()
            res[name] = fn(E)
            res[name].p.block_until_ready()
            first[name] = time.perf_counter() - t0
            if not bool(np.all(np.asarray(res[name].ok))):
                raise RuntimeError(f"{name} failed for n = {n}")
        repeats = 3 if n <= 64 else 2
        steady = dict(zip(fns, _best_times(list(fns.values()), E, repeats), strict=True))
        p_b = np.asarray(res["batch"].p)
        diff = {k: float(np.max(np.abs(p_b - np.asarray(res[k].p)))) for k in ("vmap", "vmap_fast")}
        dtheta = float(np.max(np.abs(np.asarray(res["batch"].orientation_error)
                                     - np.asarray(res["vmap"].orientation_error))))
        case = {
            "n": n,
            "batch_steady_s": steady["batch"],
            "vmap_steady_s": steady["vmap"],
            "vmap_fast_steady_s": steady["vmap_fast"],
            "ratio_vs_vmap": steady["vmap"] / steady["batch"],
            "ratio_vs_vmap_fast": steady["vmap_fast"] / steady["batch"],
            "batch_traj_per_s": n / steady["batch"],
            "vmap_traj_per_s": n / steady["vmap"],
            "compile_s": {k: max(first[k] - steady[k], 0.0) for k in fns},
            "batch_steps": int(np.max(np.asarray(res["batch"].num_steps))),
            "vmap_steps_max": int(np.max(np.asarray(res["vmap"].num_steps))),
            "vmap_steps_mean": float(np.mean(np.asarray(res["vmap"].num_steps))),
            "max_abs_diff_m_vs_vmap": diff["vmap"],
            "max_abs_diff_m_vs_vmap_fast": diff["vmap_fast"],
            "max_orientation_error_diff_rad_vs_vmap": dtheta,
            "min_tension_n": float(np.min(np.asarray(res["batch"].tension))),
            "repeats": repeats,
        }
        cases.append(case)
        c = case["compile_s"]
        print(f"{n:>5} {steady['batch']:>8.3f} {steady['vmap']:>8.3f} {case['ratio_vs_vmap']:>6.2f} "
              f"{steady['vmap_fast']:>10.3f} {case['ratio_vs_vmap_fast']:>6.2f} "
              f"{c['batch']:>7.1f}/{c['vmap']:.1f}/{c['vmap_fast']:.1f} "
              f"{case['batch_steps']:>5}/{case['vmap_steps_max']:<4} {max(diff.values()):>12.2e}", flush=True)

    out = {
        "benchmark": "dynamics_rigid",
        "timestamp_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "machine": machine_info(load0),
        "settings": {
            "robot": "cogiro",
            "trajectory": f"ConstantOrientation(Helix(R=0.05, rise 0.1 m, one rest-to-rest turn), rpy {rpy})",
            "tension_law": "log",
            "t_span_s": [0.0, RIGID_T_END],
            "n_outputs": RIGID_N_OUT,
            "rtol": RTOL,
            "atol": ATOL,
            "E_sampling": f"E_nom x numpy default_rng({SEED}).uniform(0.7, 1.3, (n, 8)), one draw per n "
                          f"in order {list(ns)}",
            "batch_sizes": list(ns),
            "batch": f"jax.jit(simulate_batch) per n, solver {args.solver}, one shared step (max norm)",
            "vmap": "jax.jit(jax.vmap(simulate)) per n, simulate's default DOPRI5 (diffrax), rms norm",
            "vmap_fast": "jax.jit(jax.vmap(simulate(..., solver=FAST))) per n",
            "timing": "best of `repeats` calls, the three alternating within a round",
            "host_devices": len(jax.devices()),
            "quick": args.quick,
            "modal": args.modal,
        },
        "cases": cases,
    }
    path = write_results("dynamics_rigid", out, args.json, quick=args.quick)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
