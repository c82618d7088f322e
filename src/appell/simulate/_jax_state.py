"""The batch program of the JAX backend: the numba loop's steps and calls, as one ``lax.scan``.

:func:`program` builds ``(X0, P, G, dt, fall_idx_mask, fall) -> outputs`` for a model and a
controller kernel: ``jax.vmap`` over the runs, a :func:`jax.lax.scan` over the steps of
classical RK4 (section 4.3) of the closed loop (eqs. 19, 51, 58), the fall event ending a
run. It calls the controller exactly where the numba loop
(:func:`~appell.simulate.solvers.loops.fixed_step_kernel`) does — once at ``t = 0``, at the
stages (not for a held input: ``HOLD_INPUT``), after each accepted step when the metrics
are tracked (that input starts the next step), and once at the end — because a controller
with memory (``Sampled``: its sample counter, held command and delay line live in its
run-time array ``g``) is a function of that sequence of calls. Such a kernel's ``g`` is
carried from step to step, per run; the calls of a step that stopped the run (a non-finite
state) still count, as in the numba loop, and a stopped run changes no more.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from appell.simulate._jax_gains import _Gains, unwrapped

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__: list[str] = []


def program(
    model_cls: type[Model],
    control_source: str,
    n_steps: int,
    metrics: bool,
    exact: bool,
    layout: tuple[tuple[int, float], ...] = (),
    n_gains: int = 0,
    dirty: frozenset[int] = frozenset(),
    shared: bool = False,
) -> Callable[..., Any]:
    """The jitted batch program ``(X0, P, G, dt, fall_idx_mask, fall) -> outputs``.

    ``layout``: the integers the controller reads from ``g``
    (:func:`~appell.simulate._jax_gains.gain_layout`), constants of the program; ``dirty``:
    the indices its kernel writes (its memory). The outputs hold ``"g"``, each run's array
    after the run, when the kernel writes it. ``shared``: ``G`` is one row for every run
    (``(1, n_gains)``), read by all of them rather than copied per run (the path follower's
    path and gain tables: 32,000 floats a run).
    """
    from appell.simulate.jax_backend import (
        EXACT_OPTIONS,
        _control_function,
        _jax,
        _lock,
        _model_functions,
        _model_key,
        _programs,
    )

    key = (*_model_key(model_cls), control_source, n_steps, metrics, exact, layout, n_gains, dirty, shared)
    with _lock:
        prog = _programs.get(key)
        if prog is not None:
            return prog
    jax = _jax()
    jnp = jax.numpy
    lax = jax.lax
    n, m = len(model_cls.state_names), len(model_cls.input_names)
    rhs_k, power_k = _model_functions(model_cls)
    control_k, how = _control_function(model_cls, control_source)
    writes_g, hold = how["writes_g"], how["hold"]
    static = np.full(max(n_gains, 1), math.nan)
    for i, v in layout:
        static[i] = v

    def control(t: Any, x: Any, p: Any, g: Any) -> tuple[Any, Any]:
        """``(u, g)``: the input and the controller's array after the call (the same without memory)."""
        gains = _Gains(g, static, set(), dirty=dirty) if (layout or writes_g) else g
        out = unwrapped(control_k(t, x, p, gains, jnp.zeros(m)))
        return (out[1], out[0]) if writes_g else (out, g)

    def rhs(x: Any, u: Any, p: Any) -> Any:
        return rhs_k(x, u, p, jnp.zeros(n))

    def update_metrics(x: Any, u: Any, p: Any, peak: Any, dt: Any, pw: Any, energy: Any) -> tuple[Any, Any, Any]:
        # _update_metrics of the numba kernels: peaks of |x|, |u|, trapezoidal input work
        v = jnp.abs(jnp.concatenate([x, u]))
        peak = jnp.where(v > peak, v, peak)
        if power_k is None:
            return peak, pw, energy
        c = power_k(x, p, jnp.zeros(m))
        pa = 0.0
        pn = 0.0
        for j in range(m):
            w = u[j] * c[j]
            pa = pa + jnp.abs(w)
            pn = pn + w
        energy = jnp.stack([energy[0] + 0.5 * dt * (pw[0] + pa), energy[1] + 0.5 * dt * (pw[1] + pn)])
        return peak, jnp.stack([pa, pn]), energy

    def one_run(x0: Any, p: Any, g: Any, dt: Any, mask: Any, fall: Any) -> dict[str, Any]:
        h2 = dt / 2
        h6 = dt / 6
        peak0 = jnp.zeros(n + m)
        pw0 = jnp.zeros(2)
        en0 = jnp.zeros(2)
        u0, g = control(0.0, x0, p, g)  # the loop's first call: step 1 starts with it
        if metrics:
            peak0, pw0, en0 = update_metrics(x0, u0, p, peak0, 0.0, pw0, en0)
        carry0 = (x0, u0, g, jnp.int32(0), jnp.int64(0), jnp.float64(0.0), jnp.bool_(True), peak0, pw0, en0)

        def stage(t: Any, x: Any, u: Any, g: Any) -> tuple[Any, Any]:
            return (u, g) if hold else control(t, x, p, g)

        def step(carry: Any, k: Any) -> tuple[Any, None]:
            x, u, g_start, status, done, t_end, active, peak, pw, en = carry
            t_prev = (k - 1).astype(jnp.float64) * dt
            g = g_start
            if not metrics:  # the input of the step's start: fresh at step 1 (and after metrics)
                u_new, g_new = control(t_prev, x, p, g)
                u = jnp.where(k == 1, u, u_new)
                g = jnp.where(k == 1, g, g_new)
            # the stages of RK4 (solvers/rk4.py), operation for operation
            k1 = rhs(x, u, p)
            tmp = x + h2 * k1
            u2, g = stage(t_prev + h2, tmp, u, g)
            k2 = rhs(tmp, u2, p)
            tmp = x + h2 * k2
            u3, g = stage(t_prev + h2, tmp, u, g)
            k3 = rhs(tmp, u3, p)
            tmp = x + dt * k3
            u4, g = stage(t_prev + dt, tmp, u, g)
            k4 = rhs(tmp, u4, p)
            xn = x + h6 * (k1 + 2 * k2 + 2 * k3 + k4)
            finite = jnp.all(jnp.isfinite(xn))
            ok = active & finite
            g = jnp.where(active, g, g_start)  # the calls of a step that ends the run count too
            x = jnp.where(ok, xn, x)
            t_new = k.astype(jnp.float64) * dt
            done = jnp.where(ok, k, done)
            t_end = jnp.where(ok, t_new, t_end)
            if metrics:
                u_m, g_m = control(t_new, x, p, g)
                pk, pw2, en2 = update_metrics(x, u_m, p, peak, dt, pw, en)
                u = jnp.where(ok, u_m, u)
                g = jnp.where(ok, g_m, g)
                peak = jnp.where(ok, pk, peak)
                pw = jnp.where(ok, pw2, pw)
                en = jnp.where(ok, en2, en)
            fell = jnp.any(mask & (jnp.abs(x) >= fall))
            status = jnp.where(active & ~finite, 2, jnp.where(ok & fell, 1, status))
            active = ok & ~fell
            return (x, u, g, status, done, t_end, active, peak, pw, en), None

        ks = jnp.arange(1, n_steps + 1, dtype=jnp.int64)
        (x, _, g, status, done, t_end, _, peak, _, en), _ = lax.scan(step, carry0, ks)
        uf, g = control(t_end, x, p, g)
        out = {
            "x": x,
            "u": uf,
            "xdot": rhs(x, uf, p),
            "status": status,
            "done": done,
            "t_end": t_end,
            "peak": peak,
            "energy": en,
        }
        if writes_g:
            out["g"] = g
        return out

    options = dict(EXACT_OPTIONS) if exact else {}
    mapped = jax.vmap(one_run, in_axes=(0, 0, None if shared else 0, None, None, None))
    batched = jax.jit(
        mapped if not shared else lambda X, P, G, *rest: mapped(X, P, G[0], *rest), compiler_options=options
    )
    with _lock:
        _programs[key] = batched
    return batched


def check_memory(G: np.ndarray, G_after: np.ndarray, dirty: frozenset[int], describe: str) -> None:
    """Refuse a run whose kernel changed ``g`` outside the indices it writes at fixed positions.

    Those are the ones the program read as constants (the controller's layout); a write at a
    run-time index elsewhere would have made them stale.

    Parameters
    ----------
    G, G_after : ndarray
        The batch's arrays before and after the runs.
    dirty : frozenset of int
        The indices the kernel writes at fixed positions.
    describe : str
        The controller, for the message.
    """
    from appell.errors import InvalidInputError

    keep = np.ones(G.shape[1], dtype=bool)
    keep[sorted(dirty)] = False
    if not np.array_equal(G[:, keep], G_after[:, keep], equal_nan=True):
        changed = np.flatnonzero(np.any(G[:, keep] != G_after[:, keep], axis=0))
        raise InvalidInputError(
            f"the kernel of {describe} wrote its run-time array at g[{np.flatnonzero(keep)[changed[0]]}], "
            "an index it does not write at a fixed position, which the JAX backend read as a constant; "
            "use simulate_batch."
        )
