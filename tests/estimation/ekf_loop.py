"""A small compiled sampled loop for the EKF tests: sample, estimate, PD on the estimate, RK4.

Independent of :class:`appell.control.Sampled`: the plant is integrated by RK4 at ``dt``; at
each sample ``k`` (every ``steps_per_sample`` steps) the estimator's ``estimate(...)`` is
called with the true state and the input of the last interval, the law ``control`` is
evaluated on the estimate, and its command is applied ``delay`` samples later (zero before).
The module is written next to appell's jit modules (numba caches its machine code).
"""

from __future__ import annotations

import hashlib
import importlib.util
import sys
from typing import Any

import numpy as np

from appell.mechanics._runtime import namespace_source
from appell.mechanics.cache import cache_dir
from appell.simulate.jit.module import model_module

LOOP = """
@njit(**_JIT)
def estimator_only(x, p, g, o, lg, u, k):
    xs = np.zeros(N_STATES)
    estimate(0.0, k, x, p, g, o, u, xs, lg)
    return xs


@njit(**_JIT)
def run_loop(x0, p, gc, g, o, lg, n_log, dt, n_steps, sps, delay, fall):
    n = N_STATES
    m = N_INPUTS
    x = x0.copy()
    X = np.zeros((n_steps + 1, n))
    XS = np.zeros((n_steps + 1, n))
    U = np.zeros((n_steps + 1, m))
    LOG = np.zeros((n_steps // sps + 1, n_log))
    X[0] = x
    u_app = np.zeros(m)
    ucmd = np.zeros(m)
    buf = np.zeros((max(delay, 1), m))
    xs = np.zeros(n)
    k1 = np.zeros(n)
    k2 = np.zeros(n)
    k3 = np.zeros(n)
    k4 = np.zeros(n)
    w = np.zeros(n)
    last = n_steps
    for i in range(n_steps):
        if i % sps == 0:
            k = i // sps
            t = k * sps * dt
            estimate(t, k, x, p, g, o, u_app, xs, lg)
            for j in range(n_log):
                LOG[k, j] = g[lg + j]
            control(t, xs, p, gc, ucmd)
            if delay == 0:
                for j in range(m):
                    u_app[j] = ucmd[j]
            else:
                s = k % delay
                for j in range(m):
                    u_app[j] = buf[s, j]
                    buf[s, j] = ucmd[j]
        XS[i] = xs
        U[i] = u_app
        rhs(x, u_app, p, k1)
        for j in range(n):
            w[j] = x[j] + 0.5 * dt * k1[j]
        rhs(w, u_app, p, k2)
        for j in range(n):
            w[j] = x[j] + 0.5 * dt * k2[j]
        rhs(w, u_app, p, k3)
        for j in range(n):
            w[j] = x[j] + dt * k3[j]
        rhs(w, u_app, p, k4)
        for j in range(n):
            x[j] += dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
        X[i + 1] = x
        if abs(x[6]) > fall or abs(x[7]) > fall or not np.isfinite(x[6]):
            last = i + 1
            break
    return X[: last + 1], XS[: last + 1], U[: last + 1], LOG, last
"""

_loaded: dict[str, Any] = {}


def loop_module(model: Any, control_source: str, estimator_source: str) -> Any:
    """The compiled loop for the model, the law's kernel source and the estimator's source."""
    base = model_module(model)
    body = "".join(
        [
            "import numpy as np\n",
            namespace_source(True),
            "from numba import njit\n",
            "_JIT = {'cache': True, 'error_model': 'numpy', 'nogil': True}\n",
            f"from {base.__name__} import rhs, N_STATES, N_SIGMA, N_INPUTS, N_PARAMS\n",
            "HOLD_INPUT = False\n\n",
            control_source,
            "\n\n",
            estimator_source,
            "\n\n",
            LOOP,
        ]
    )
    key = hashlib.sha256(body.encode()).hexdigest()[:16]
    if key in _loaded:
        return _loaded[key]
    directory = cache_dir() / "h4_ekf_loops"
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / f"ekf_loop_{key}.py"
    if not path.exists():
        tmp = path.with_suffix(".tmp")
        tmp.write_text(body)
        tmp.replace(path)
    name = f"ekf_loop_{key}"
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    _loaded[key] = mod
    return mod


def run(model: Any, controller: Any, ekf: Any, x0: Any, t_final: float, dt: float, rate_hz: float, delay: int) -> dict:
    """A closed-loop run: states, estimates, inputs on the step grid; the log per sample."""
    ker = ekf.kernel(model, rate_hz)
    ck = controller.bind(model).kernel()
    mod = loop_module(model, ck.source, ker.source)
    n_log = len(ker.log_names)
    g = np.concatenate([ker.block, np.zeros(n_log)])
    sps = int(round(1.0 / (rate_hz * dt)))
    n_steps = int(round(t_final / dt))
    X, XS, U, LOG, last = mod.run_loop(
        np.asarray(x0, dtype=float), model.p, ck.gains, g, 0, len(ker.block), n_log, dt, n_steps, sps, delay,
        np.radians(80.0),
    )  # fmt: skip
    t = np.arange(len(X)) * dt
    return {"t": t, "x": X, "x_est": XS, "u": U, "log": LOG[: last // sps + 1], "finished": last == n_steps,
            "names": ker.log_names, "module": mod}  # fmt: skip
