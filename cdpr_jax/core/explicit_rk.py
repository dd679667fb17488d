"""A fused explicit Runge-Kutta loop for the dynamics' ODE (issue 12, throughput).

`diffrax.diffeqsolve` carries a general solver state through its step loop (stage buffers, the dense
output's coefficients, the controller's and the event machinery's state, a nested save loop); on a CPU,
with 1e3 point-mass trajectories laid out `(6, n)`, that machinery costs about three times the
right-hand side itself. `fused_rk` is the same method in one `lax.while_loop` whose body is the seven
stages of the step, the error estimate and the step-size update, fused by XLA:

- the Butcher tableau and the dense output of a diffrax explicit method (`method.tableau`,
  `method.interpolation_cls`: Dopri5's or Tsit5's, both first-same-as-last), so that both use the same
  coefficients;
- the step-size controller of `diffrax.PIDController` with its defaults (an integral controller: accept
  when the scaled error `norm(err / (atol + rtol max(|y0|, |y1|)))` is below 1, next step
  `h clip(0.9 err^(-1 / (order + 1)), 1 or 0.2, 10 or 0.9)`) and the initial step of Hairer, Norsett and
  Wanner (Sec. II.4) as diffrax computes it;
- steps clipped to end just before each jump time and restarted just after it with a fresh derivative,
  as `diffrax.ClipStepSizeController(jump_ts=...)` does;
- outputs at the times `ts` by the method's interpolant on the step that contains them.

It is forward-mode only (a `while_loop`: no reverse-mode gradients; use diffrax for those).
`tests/test_dynamics_fast.py` checks it against diffrax's Dopri5 on the helix, the trapezoid and a slack
cable.
"""

from __future__ import annotations

from collections.abc import Callable

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int


class FusedRK(eqx.Module):
    """Solver object: `method`'s tableau and interpolant stepped by `fused_rk` (default Tsit5)."""

    method: diffrax.AbstractERK = diffrax.Tsit5()
    safety: float = 0.9
    factormin: float = 0.2
    factormax: float = 10.0

    def __check_init__(self):
        t = self.method.tableau
        if not (t.fsal and t.ssal and float(t.c[-1]) == 1.0):
            raise ValueError(f"FusedRK: {type(self.method).__name__} is not a first-same-as-last explicit "
                             f"method (Dopri5, Tsit5)")


class RKSolution(eqx.Module):
    """`fused_rk`'s answer: the states at the output times and the step statistics (as diffrax's)."""

    ys: Float[Array, "n_ts ..."]
    num_steps: Int[Array, ""]
    num_accepted: Int[Array, ""]
    num_rejected: Int[Array, ""]
    success: Bool[Array, ""]


def _initial_step(f, t0, y0, f0, order, rtol, atol, norm):
    """Hairer-Norsett-Wanner's starting step, as `diffrax.PIDController` selects it."""
    scale = atol + jnp.abs(y0) * rtol
    d0, d1 = norm(y0 / scale), norm(f0 / scale)
    small = (d0 < 1e-5) | (d1 < 1e-5)
    h0 = jnp.where(small, 1e-6, 0.01 * (d0 / jnp.where(small, 1.0, d1)))
    f1 = f(t0 + h0, y0 + h0 * f0)
    d2 = norm((f1 - f0) / scale) / h0
    max_d = jnp.maximum(d1, d2)
    h1 = jnp.where(max_d <= 1e-15, jnp.maximum(1e-6, h0 * 1e-3), (0.01 / max_d) ** (1.0 / (order + 1)))
    return jnp.minimum(100 * h0, h1)


def _combine(y, h, coeffs, fs):
    """`y + h sum_j a_j f_j` over the nonzero coefficients."""
    acc = None
    for a, fj in zip(coeffs, fs, strict=False):
        if a != 0.0:
            acc = a * fj if acc is None else acc + a * fj
    return y if acc is None else y + h * acc


def fused_rk(
    f: Callable,
    y0: Float[Array, "..."],
    ts: Float[Array, " n_ts"],
    t1,
    *,
    solver: FusedRK,
    rtol: float,
    atol: float,
    max_steps: int,
    norm: Callable[[Array], Array],
    jump_ts: tuple[float, ...] = (),
    t0: float = 0.0,
    fast: tuple[Callable, Callable] | None = None,
) -> RKSolution:
    """Integrate `y' = f(t, y)` (one array `y`) from `t0` to `t1` with adaptive steps; `ys[k] = y(ts[k])`
    (`t0 <= ts[k] <= t1`). `success` is False where `max_steps` ran out or the step size collapsed.

    `fast = (f_fast, valid)`: a cheaper right-hand side, equal to `f` wherever `valid(t, y)` holds. A
    step's stages then use `f_fast` while the previous step ended where it is valid; a step with a stage
    where it is not is void (it counts as rejected) and is attempted again with `f`. The choice is one
    `lax.cond` per step, so each variant's stages stay one fused computation."""
    tab = solver.method.tableau
    a_rows = [np.asarray(a, dtype=float) for a in tab.a_lower]
    c = np.asarray(tab.c, dtype=float)
    b_err = np.asarray(tab.b_error, dtype=float)
    order = solver.method.order(None)
    interp = solver.method.interpolation_cls
    ts = jnp.asarray(ts, dtype=float)
    t0 = jnp.asarray(t0, dtype=float)
    t1 = jnp.asarray(t1, dtype=float)
    jumps = jnp.asarray(sorted(jump_ts) or [np.inf], dtype=float)
    n_ts = ts.shape[0]
    expand = (slice(None),) + (None,) * y0.ndim

    f_start = f(t0, y0)
    h_start = _initial_step(f, t0, y0, f_start, order, rtol, atol, norm)
    ys = jnp.where(ts[expand] <= t0, y0, jnp.nan)
    i_start = jnp.sum(ts <= t0)
    zero = jnp.zeros((), dtype=int)

    def stages(g, valid, t, dt, y, fy):
        """The derivatives at the stages (the last at `(t + dt, y1)`) and whether `g` held at them."""
        fs, ok = [fy], jnp.asarray(True)
        for k, a in enumerate(a_rows):
            y_k = _combine(y, dt, a, fs)
            fs.append(g(t + c[k] * dt, y_k))
            if valid is not None:
                ok = ok & valid(t + c[k] * dt, y_k)
        return jnp.stack(fs), ok

    def step(carry):
        t, h, y, fy, ys, i, n_steps, n_acc, failed, use_fast = carry
        t_next = jnp.minimum(t + h, t1)
        jump = jnp.min(jnp.where(jumps > t, jumps, jnp.inf))
        jumped = t_next >= jump
        t_next = jnp.where(jumped, jnp.nextafter(jump, -jnp.inf), t_next)
        dt = t_next - t
        if fast is None:
            fs, ok = stages(f, None, t, dt, y, fy)
        else:  # the safe variant reports whether the next step may try the fast one
            fs, ok = jax.lax.cond(use_fast, lambda: stages(*fast, t, dt, y, fy),
                                  lambda: stages(f, fast[1], t, dt, y, fy))
        fs_list = list(fs)
        y1 = _combine(y, dt, a_rows[-1], fs_list)
        err = _combine(jnp.zeros_like(y), dt, b_err, fs_list)
        y1_safe = jnp.where(jnp.isnan(y1), y, y1)
        scaled = norm(err / (atol + rtol * jnp.maximum(jnp.abs(y), jnp.abs(y1_safe))))
        void = use_fast & ~ok  # the fast variant left its range: try again with f
        accept = (scaled < 1.0) & ~void
        factor = jnp.clip(solver.safety * scaled ** (-1.0 / (order + 1)),
                          jnp.where(accept, 1.0, solver.factormin),
                          jnp.where(accept, solver.factormax, solver.safety))
        factor = jnp.where(jnp.isnan(scaled), solver.factormin, factor)
        h_new = jnp.where(void, h, dt * factor)
        t_new = jnp.where(jumped, jnp.nextafter(jnp.nextafter(t_next, jnp.inf), jnp.inf), t_next)
        t_new = jnp.where(accept, t_new, t)

        def save(sc):
            k, ys = sc
            value = interp(t0=t, t1=t_next, y0=y, y1=y1, k=dt * fs).evaluate(ts[k])
            return k + 1, jax.lax.dynamic_update_index_in_dim(ys, value, k, 0)

        def pending(sc):
            k, _ = sc
            return accept & (k < n_ts) & (ts[jnp.minimum(k, n_ts - 1)] <= t_new)

        i, ys = jax.lax.while_loop(pending, save, (i, ys))
        f_next = jax.lax.cond(accept & jumped, lambda: f(t_new, y1), lambda: fs[-1])
        y = jnp.where(accept, y1, y)
        fy = jnp.where(accept, f_next, fy)
        failed = failed | ~(h_new > 1e-14 * jnp.maximum(jnp.abs(t), 1.0))
        use_fast = ok  # False after a void step, or where the safe variant's stages left the fast range
        return t_new, h_new, y, fy, ys, i, n_steps + 1, n_acc + accept.astype(int), failed, use_fast

    def running(carry):
        t, *_, n_steps, _, failed, _ = carry
        return (t < t1) & (n_steps < max_steps) & ~failed

    no, try_fast = jnp.asarray(False), jnp.asarray(fast is not None)
    carry = (t0, h_start, y0, f_start, ys, i_start, zero, zero, no, try_fast)
    t, _, _, _, ys, i, n_steps, n_acc, failed, _ = jax.lax.while_loop(running, step, carry)
    return RKSolution(ys=ys, num_steps=n_steps, num_accepted=n_acc, num_rejected=n_steps - n_acc,
                      success=(t >= t1) & (i == n_ts) & ~failed)
