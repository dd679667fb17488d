"""The dynamics' fast paths (issue 12): the series Hencky strain against high-precision logs, the
batch-last right-hand side against an independent numpy one, the fused Runge-Kutta loop against diffrax's
Dopri5 (helix, trapezoid with its jump times, a slack cable), the solver objects, and the batch split over
two host devices against one."""

import json
import os
import subprocess
import sys
import textwrap

import diffrax
import jax
import jax.numpy as jnp
import mpmath
import numpy as np
import pytest

import cdpr_jax  # noqa: F401  (float64 on)
from cdpr_jax.cable.tension import LOG_SERIES_MAX, log_ratio, make_law
from cdpr_jax.core.explicit_rk import FusedRK, fused_rk
from cdpr_jax.dynamics.ode import (
    DOPRI5,
    FAST,
    point_acceleration,
    point_mass,
    simulate,
    simulate_batch,
    static_equilibrium,
)
from cdpr_jax.model.trajectory import Stationary, Trapezoid

P1 = np.array([28.86, 0.0, 5.0])


def test_log_ratio_against_high_precision():
    """`ln(a / b)` to ~2 ulp of the strain over the series' range (the library `log(a / b)` is 1e-12 off
    there, since `a / b` rounds first), and to ~2 ulp through the library log outside it."""
    mpmath.mp.prec = 120
    rng = np.random.default_rng(3)
    b = rng.uniform(1.0, 100.0, 400)
    strain = np.concatenate([rng.uniform(-0.039, 0.039, 300), rng.uniform(-0.9, 3.0, 100)])
    a = b * (1.0 + strain)
    exact = np.array([float(mpmath.log(mpmath.mpf(x) / mpmath.mpf(y))) for x, y in zip(a, b, strict=True)])
    near = np.abs((a - b) / (a + b)) <= LOG_SERIES_MAX
    assert near.sum() >= 290 and (~near).sum() >= 90
    fn = jax.jit(log_ratio)
    for sel in (near, ~near, np.ones_like(near)):  # all in range (series only), none, mixed
        got = np.asarray(fn(jnp.asarray(a[sel]), jnp.asarray(b[sel])))
        np.testing.assert_allclose(got, exact[sel], rtol=5e-16 if sel is near else 2e-15, atol=0)
    # and its derivative in `a` is 1 / a (the axial stiffness of the log law is E S / l)
    da = jax.jvp(lambda x: log_ratio(x, jnp.asarray(b[near])), (jnp.asarray(a[near]),),
                 (jnp.ones(int(near.sum())),))[1]
    np.testing.assert_allclose(np.asarray(da), 1.0 / a[near], rtol=1e-15)


def np_acceleration(exits, p, v, l_ref, l_ref_dot, T0, EA, cA, mass, g):
    """dyn. Eq. 5 and 12 cable by cable in numpy (log1p of the exact elongation for the strain)."""
    acc = np.array([0.0, 0.0, -g])
    for b, lr, lrd, t0, ea, ca in zip(exits, l_ref, l_ref_dot, T0, EA, cA, strict=True):
        d = b - p
        l = np.linalg.norm(d)
        T = t0 + ea * np.log1p((l - lr) / lr) + ca * ((-(d @ v) / l) / l - lrd / lr)
        acc += T * d / l / mass
    return acc


def test_batch_last_rhs_against_numpy(robot, short_helix):
    """`point_acceleration` on a `(3, n)` state with per-sample moduli and masses, equal to the numpy
    right-hand side cable by cable."""
    law = make_law("log-damped")
    rng = np.random.default_rng(0)
    n = 5
    E = rng.uniform(0.7, 1.3, n) * 102.2e9
    mass = rng.uniform(250.0, 350.0, n)
    damping = 2.0e9
    eq = static_equilibrium(robot, jnp.asarray(P1))
    p = P1[:, None] + rng.normal(scale=0.05, size=(3, n))
    v = rng.normal(scale=0.3, size=(3, n))
    l_ref, l_ref_dot = (np.asarray(x) for x in short_helix.lengths_and_rates(robot, 1.3))
    T0 = np.asarray(eq.T0)[:, None] * (mass / float(robot.mass))  # any per-sample values will do
    pm = point_mass(robot, eq)
    area = np.asarray(robot.area)
    pm = type(pm)(exits=np.asarray(robot.exits)[..., None], EA=E[None, :] * area[:, None],
                  cA=np.full((3, n), damping) * area[:, None], mass=mass, g=np.asarray(robot.g)[None],
                  T0=T0, l0=np.asarray(eq.l0)[:, None])
    got = np.asarray(jax.jit(lambda p, v: point_acceleration(pm, law, l_ref[:, None], l_ref_dot[:, None], p,
                                                             v))(p, v))
    for k in range(n):
        want = np_acceleration(np.asarray(robot.exits), p[:, k], v[:, k], l_ref, l_ref_dot, T0[:, k],
                               E[k] * area, damping * area, mass[k], float(robot.g))
        np.testing.assert_allclose(got[:, k], want, rtol=1e-12, atol=1e-12 * np.abs(want).max())


@pytest.fixture(scope="module")
def cases(robot, short_helix):
    trapezoid = Trapezoid(start_p=P1, accel=np.array([0.3, 0.25, -0.25]), v_max=1.0, t_move=3.0)
    return {  # trajectory, output times, law, initial velocity
        "helix": (short_helix, jnp.linspace(0.0, 5.0, 26), make_law("log"), None),
        # jumps at 3 s (the winches stop) and at 3.33 s, 4 s (the cruise would start)
        "trapezoid": (trapezoid, jnp.linspace(0.0, 5.0, 26), make_law("log"), None),
        # thrown upwards at 12 m/s: the cables go slack (T = 0), their strains leave the Hencky series' range
        # (l / l_ref - 1 ~ -7 %: the fused loop's stages switch to the library log)
        "slack": (Stationary(p=P1, hold=3.0), jnp.linspace(0.0, 3.0, 31), make_law("log", unilateral=True),
                  jnp.array([0.0, 0.0, 12.0])),
    }


@pytest.mark.parametrize("name", ["helix", "trapezoid", "slack"])
def test_fused_loop_equals_diffrax_dopri5(robot, cases, name):
    """Tsit5 in the fused loop against diffrax's Dopri5 at tight tolerances: equal to 1e-9 m (each is
    within ~1e-11 m of the exact solution there), with a like number of steps."""
    traj, ts, law, v0 = cases[name]
    run = jax.jit(lambda solver: simulate(robot, traj, law, ts, rtol=1e-11, atol=1e-13, v0=v0, modal=False,
                                          solver=solver), static_argnums=0)
    ref, fast = run(DOPRI5), run(FAST)
    assert bool(ref.ok) and bool(fast.ok)
    assert float(jnp.max(jnp.abs(fast.p - ref.p))) < 1e-9
    assert abs(int(fast.num_steps) - int(ref.num_steps)) < 0.2 * int(ref.num_steps)
    if name == "slack":
        assert bool(jnp.any(ref.slack)) and float(jnp.min(ref.tension)) == 0.0
        u = jnp.abs(ref.elongation) / (2 * ref.length - ref.elongation)  # |l - l_ref| / (l + l_ref)
        assert float(jnp.max(u)) > 1.2 * LOG_SERIES_MAX


def test_fused_loop_on_a_closed_form():
    """`y'' = -w^2 y + F(t)`, `F` switched from 0 to 1 at t = 1 (a jump in the right-hand side):
    `y = cos(w t) + (1 - cos(w (t - 1))) / w^2` after it; exact to round-off when the loop is told the
    jump time, less so (the kink is inside a step) when not."""
    w = 3.0

    def f(t, y):
        force = jnp.where(t >= 1.0, 1.0, 0.0)  # constant forcing switched on at t = 1
        return jnp.stack([y[1], -w * w * y[0] + force])

    ts = jnp.linspace(0.0, 3.0, 31)

    def solve(jump_ts):
        return fused_rk(f, jnp.array([1.0, 0.0]), ts, 3.0, solver=FAST, rtol=1e-12, atol=1e-14,
                        max_steps=10_000, norm=lambda x: jnp.max(jnp.abs(x)), jump_ts=jump_ts)

    for jump_ts in ((1.0,), ()):
        sol = jax.jit(solve, static_argnums=0)(jump_ts)
        t = np.asarray(ts)
        s = np.clip(t - 1.0, 0.0, None)
        exact = np.cos(w * t) + (1.0 - np.cos(w * s)) / w**2
        assert bool(sol.success)
        err = np.max(np.abs(np.asarray(sol.ys[:, 0]) - exact))
        if jump_ts:
            assert err < 1e-11
        else:  # without the jump time the kink in the forcing costs accuracy but still converges
            assert err < 1e-8


def test_solver_objects():
    with pytest.raises(ValueError, match="first-same-as-last"):
        FusedRK(diffrax.Heun())
    assert isinstance(FAST.method, diffrax.Tsit5) and isinstance(DOPRI5, diffrax.Dopri5)


def test_batch_default_equals_dopri5_reference(robot, short_helix):
    """`simulate_batch`'s default (`FAST`) at the default tolerances against `simulate` with diffrax's
    Dopri5: positions equal to 1e-6 m; five samples (not a multiple of two devices)."""
    ts = jnp.linspace(0.0, 5.0, 11)
    law = make_law("log")
    E = jnp.linspace(0.7, 1.3, 5) * 102.2e9
    batch = jax.jit(lambda E: simulate_batch(robot, short_helix, law, ts, {"E": E}, modal=False))(E)
    one = jax.jit(lambda E: simulate(robot.with_modulus(E), short_helix, law, ts, modal=False))
    assert batch.p.shape == (5, 11, 3) and bool(jnp.all(batch.ok))
    for k in (0, 4):
        np.testing.assert_allclose(np.asarray(batch.p[k]), np.asarray(one(E[k]).p), rtol=0, atol=1e-6)


def test_two_host_devices_equal_one():
    """The batch split over two host devices (a subprocess with two XLA host devices; 3 samples, padded
    to 4) gives the single-device answers to the tolerance, with each group's own step count."""
    code = textwrap.dedent("""
        import json, sys
        sys.path.insert(0, "tests")
        import numpy as np
        import cdpr_jax
        import jax, jax.numpy as jnp
        from conftest import build_robot
        from cdpr_jax.cable.tension import make_law
        from cdpr_jax.dynamics.ode import simulate_batch
        from cdpr_jax.model.trajectory import Helix
        assert len(jax.devices()) == 2
        helix = Helix(R=0.5, pitch=0.05, beta0=28.36, beta1=0.0, beta2=5.0, t_sim=5.0,
                      coeffs=(0.0, 0.0, 0.0, 20 * np.pi, -30 * np.pi, 12 * np.pi))
        robot = build_robot()
        ts = jnp.linspace(0.0, 5.0, 6)
        E = jnp.array([0.7, 1.0, 1.3]) * 102.2e9
        run = jax.jit(lambda E, d: simulate_batch(robot, helix, make_law("log"), ts, {"E": E}, modal=True,
                                                  devices=d), static_argnums=1)
        two, one = run(E, 2), run(E, 1)
        assert two.p.shape == (3, 6, 3) and bool(jnp.all(two.ok)) and bool(jnp.all(one.ok))
        print(json.dumps([float(jnp.max(jnp.abs(two.p - one.p))),
                          float(jnp.max(jnp.abs(two.frequency_hz - one.frequency_hz))),
                          [int(x) for x in two.num_steps], [int(x) for x in one.num_steps]]))
    """)
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300,
                         cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    assert out.returncode == 0, out.stderr[-3000:]
    dp, dfreq, steps_two, steps_one = json.loads(out.stdout.strip().splitlines()[-1])
    assert dp < 1e-7 and dfreq < 1e-8
    # one shared step per group: samples 0, 1 on the first device, 2 (and its padding twin) on the second
    assert len(set(steps_one)) == 1 and steps_two[0] == steps_two[1]
