"""Speed and work–precision of appell's numerics on the closed-loop Table 3 set 2 run.

The run: the unicycle of the seed paper with Table 2 parameters, theta0 = gamma0 = psi0 =
8 deg at v* = 5 m/s (eq. 73), the PD law of eq. 68 with the gains (72) =
(15, 15, 30, 15, 15, 15), for 20 s. Everything below is measured in one process run:

* a C reference: the same rhs (``Model.symbolic()`` mass matrix, forcing and ``q'``)
  printed by sympy's C99 printer with the same common-subexpression elimination, a 6x6
  solve (the same unrolled sparse LDL^T as ours, and a dense Gaussian elimination with
  partial pivoting), the PD law and the RK4 loop, compiled by ``gcc -O3 -march=native``
  and called through ctypes; the loop is timed inside C (``clock_gettime``);
* scipy ``solve_ivp`` RK45 and DOP853 over a ``sympy.lambdify``'d rhs (``cse=True``), and
  a Python RK4 loop over the same lambdified rhs;
* our compiled RK4 and compiled DOP853 (:mod:`appell.simulate.solvers`, kernels called directly);
* our batched runs (:func:`appell.simulate.simulate_batch`) in a subprocess whose peak
  RSS is measured, and the warm start of a new process.

Work–precision: the error of a run is ``max_i |x_i(20 s) - x_ref,i(20 s)|`` over the 14
states, with ``x_ref`` from our DOP853 at rtol = 1e-13 (checked against RK4 at
dt = 6.25e-5 and DOP853 at rtol = 1e-12). The time at an error of 1e-8 is interpolated
log-log between the bracketing runs of each method.

Run ``PYTHONPATH=src python3 benchmarks/bench_numerics.py`` (``--quick`` for a short run).
Writes ``benchmarks/results/numerics.json``, ``numerics.md`` and ``work_precision.png``.
The targets are reported, not asserted.
"""

from __future__ import annotations

import argparse
import ctypes
import json
import math
import os
import platform
import resource
import shutil
import subprocess
import sys
import tempfile
import textwrap
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from _machine import RESULTS, SRC, cpu_name

from appell.control import PD
from appell.models.unicycle import Unicycle
from appell.simulate import DOP853, RK4, FallEvent, SaveAt
from appell.simulate.jit.module import call
from appell.simulate.runner import run_compiled, run_module_of
from appell.simulate.saving import fixed_steps
from appell.simulate.solution import STATUS_NAMES

T_FINAL = 20.0
DEG = math.pi / 180
TARGET_ERROR = 1e-8
FALL = 80 * DEG


# --------------------------------------------------------------------------- helpers
def best_of(fn: Callable[[], Any], repeats: int) -> tuple[float, Any]:
    """Smallest wall time of ``repeats`` calls and the last result."""
    best = math.inf
    out = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def machine() -> dict[str, Any]:
    cpu = cpu_name()
    import numba
    import scipy
    import sympy

    gcc = shutil.which("gcc")
    gcc_version = (
        subprocess.run([gcc, "--version"], capture_output=True, text=True).stdout.splitlines()[0] if gcc else None
    )
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "sympy": sympy.__version__,
        "numba": numba.__version__,
        "gcc": gcc_version,
        "load_average_start": os.getloadavg(),
    }


# --------------------------------------------------------------------------- C reference
def _c_printer() -> Any:
    import sympy as sm
    from sympy.printing.c import C99CodePrinter

    class Printer(C99CodePrinter):
        # powers as in appell.mechanics.codegen: repeated products, reciprocal, sqrt
        def _print_Pow(self, expr: Any) -> str:
            base, exp = expr.as_base_exp()
            prec = sm.printing.precedence.PRECEDENCE["Mul"]
            if exp.is_Integer and 1 < int(exp) <= 4:
                return "*".join([self.parenthesize(base, prec)] * int(exp))
            if exp.is_Integer and -4 <= int(exp) < 0:
                return "1.0/(" + "*".join([self.parenthesize(base, prec)] * -int(exp)) + ")"
            if exp == sm.S.Half:
                return f"sqrt({self._print(base)})"
            return super()._print_Pow(expr)

    return Printer()


def c_source(model: Unicycle, solve: str) -> str:
    """C source of ``rk4_pd`` (RK4 + PD + fall check) for the unicycle's symbolic rhs."""
    import sympy as sm

    sym = model.symbolic()
    n_s = len(sym.sigma)
    ren = {s: sm.Symbol(f"x_{i}") for i, s in enumerate(sym.state)}
    ren.update({s: sm.Symbol(f"u_{i}") for i, s in enumerate(sym.inputs)})
    ren.update({s: sm.Symbol(f"p_{i}") for i, s in enumerate(sym.params)})
    M = sm.Matrix(sym.mass_matrix).xreplace(ren)
    F = sm.Matrix(sym.forcing).xreplace(ren)
    qd = sm.Matrix(sym.qdot).xreplace(ren)
    flat = list(M) + list(F) + list(qd)
    repl, red = sm.cse(flat, symbols=sm.numbered_symbols("c"), optimizations="basic")
    pr = _c_printer()
    body = [f"    const double x_{i} = x[{i}];" for i in range(len(sym.state))]
    body += [f"    const double u_{i} = u[{i}];" for i in range(len(sym.inputs))]
    body += [f"    const double p_{i} = p[{i}];" for i in range(len(sym.params))]
    body += [f"    const double {pr.doprint(s)} = {pr.doprint(e)};" for s, e in repl]
    m_expr = {(i, j): red[i * n_s + j] for i in range(n_s) for j in range(n_s)}
    f_expr = red[n_s * n_s : n_s * n_s + n_s]
    q_expr = red[n_s * n_s + n_s :]
    for k, e in enumerate(q_expr):
        body.append(f"    out[{n_s + k}] = {pr.doprint(e)};")
    nz = {ij for ij, e in m_expr.items() if e != 0}
    if solve == "ldlt":
        assert all(m_expr[(i, j)] == m_expr[(j, i)] for i, j in nz), "M is not symmetric"
        for i, j in sorted(nz):
            if i >= j:
                body.append(f"    const double M_{i}_{j} = {pr.doprint(m_expr[(i, j)])};")
        for i in range(n_s):
            body.append(f"    const double F_{i} = {pr.doprint(f_expr[i])};")
        from appell.codegen.emit import sparse_ldlt_statements

        names = {"M": "M", "F": "F", "L": "L", "d": "d", "i": "i", "y": "y", "s": "s"}
        for target, expr in sparse_ldlt_statements(n_s, nz, set(range(n_s)), names):
            body.append(f"    const double {target} = {expr};")
        body += [f"    out[{i}] = s_{i};" for i in range(n_s)]
    else:
        body.append(f"    double A[{n_s}][{n_s}];")
        body.append(f"    double b[{n_s}];")
        for i in range(n_s):
            for j in range(n_s):
                body.append(f"    A[{i}][{j}] = {pr.doprint(m_expr[(i, j)])};")
            body.append(f"    b[{i}] = {pr.doprint(f_expr[i])};")
        body.append(
            textwrap.indent(
                textwrap.dedent(f"""\
            for (int k = 0; k < {n_s}; ++k) {{
                int piv = k; double best = fabs(A[k][k]);
                for (int i = k + 1; i < {n_s}; ++i) {{
                    double v = fabs(A[i][k]);
                    if (v > best) {{ best = v; piv = i; }}
                }}
                if (piv != k) {{
                    for (int j = k; j < {n_s}; ++j) {{
                        double t = A[k][j]; A[k][j] = A[piv][j]; A[piv][j] = t;
                    }}
                    double t = b[k]; b[k] = b[piv]; b[piv] = t;
                }}
                double inv = 1.0 / A[k][k];
                for (int i = k + 1; i < {n_s}; ++i) {{
                    double f = A[i][k] * inv;
                    for (int j = k + 1; j < {n_s}; ++j) A[i][j] -= f * A[k][j];
                    b[i] -= f * b[k];
                }}
            }}
            for (int i = {n_s} - 1; i >= 0; --i) {{
                double s = b[i];
                for (int j = i + 1; j < {n_s}; ++j) s -= A[i][j] * out[j];
                out[i] = s / A[i][i];
            }}"""),
                "    ",
            )
        )
    n = len(sym.state)
    idx = {name: model.state_names.index(name) for name in ("sigma1", "sigma3", "sigma4", "theta", "gamma", "psi")}
    return textwrap.dedent(f"""\
        #include <math.h>
        #include <string.h>
        #include <time.h>

        static inline void rhs(const double *restrict x, const double *restrict u,
                               const double *restrict p, double *restrict out) {{
        %BODY%
        }}

        static inline void pd(const double *restrict x, const double *restrict g,
                              double *restrict u) {{
            const double th = x[{idx["theta"]}], c = cos(th);
            u[0] = g[0] * x[{idx["gamma"]}] + g[1] * (x[{idx["sigma4"]}] - x[{idx["sigma3"]}] * sin(th) / c);
            u[1] = g[2] * th + g[3] * x[{idx["sigma1"]}];
            u[2] = g[4] * x[{idx["psi"]}] + g[5] * x[{idx["sigma3"]}] / c;
        }}

        int rk4_pd(const double *x0, const double *p, const double *g, double dt, long n_steps,
                   double fall, double *xf, double *seconds) {{
            struct timespec t0, t1;
            clock_gettime(CLOCK_MONOTONIC, &t0);
            double x[{n}], xn[{n}], tmp[{n}], k1[{n}], k2[{n}], k3[{n}], k4[{n}], u[3];
            const double h2 = dt / 2, h6 = dt / 6;
            int status = 0;
            memcpy(x, x0, sizeof x);
            for (long k = 1; k <= n_steps; ++k) {{
                pd(x, g, u); rhs(x, u, p, k1);
                for (int i = 0; i < {n}; ++i) tmp[i] = x[i] + h2 * k1[i];
                pd(tmp, g, u); rhs(tmp, u, p, k2);
                for (int i = 0; i < {n}; ++i) tmp[i] = x[i] + h2 * k2[i];
                pd(tmp, g, u); rhs(tmp, u, p, k3);
                for (int i = 0; i < {n}; ++i) tmp[i] = x[i] + dt * k3[i];
                pd(tmp, g, u); rhs(tmp, u, p, k4);
                double acc = 0.0;
                for (int i = 0; i < {n}; ++i) {{
                    const double v = x[i] + h6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
                    xn[i] = v;
                    acc += v - v;
                }}
                if (!(acc == 0.0)) {{ status = 2; break; }}
                memcpy(x, xn, sizeof x);
                if (fabs(x[{idx["theta"]}]) >= fall || fabs(x[{idx["gamma"]}]) >= fall) {{
                    status = 1; break;
                }}
            }}
            clock_gettime(CLOCK_MONOTONIC, &t1);
            *seconds = (double)(t1.tv_sec - t0.tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0.tv_nsec);
            memcpy(xf, x, sizeof x);
            return status;
        }}

        /* the same loop saving t, x and u at every step into the caller's arrays (what
           simulate returns): the like-for-like baseline of simulate, timed from Python */
        long rk4_pd_save(const double *x0, const double *p, const double *g, double dt, long n_steps,
                         double fall, double *T, double *X, double *U) {{
            double x[{n}], xn[{n}], tmp[{n}], k1[{n}], k2[{n}], k3[{n}], k4[{n}], u[3];
            const double h2 = dt / 2, h6 = dt / 6;
            long j = 0;
            memcpy(x, x0, sizeof x);
            pd(x, g, u);
            T[0] = 0.0; memcpy(X, x, sizeof x); memcpy(U, u, sizeof u); j = 1;
            for (long k = 1; k <= n_steps; ++k) {{
                rhs(x, u, p, k1);
                for (int i = 0; i < {n}; ++i) tmp[i] = x[i] + h2 * k1[i];
                pd(tmp, g, u); rhs(tmp, u, p, k2);
                for (int i = 0; i < {n}; ++i) tmp[i] = x[i] + h2 * k2[i];
                pd(tmp, g, u); rhs(tmp, u, p, k3);
                for (int i = 0; i < {n}; ++i) tmp[i] = x[i] + dt * k3[i];
                pd(tmp, g, u); rhs(tmp, u, p, k4);
                double acc = 0.0;
                for (int i = 0; i < {n}; ++i) {{
                    const double v = x[i] + h6 * (k1[i] + 2 * k2[i] + 2 * k3[i] + k4[i]);
                    xn[i] = v;
                    acc += v - v;
                }}
                if (!(acc == 0.0)) break;
                memcpy(x, xn, sizeof x);
                pd(x, g, u);  /* the saved input, reused by the next step's first stage */
                T[j] = k * dt; memcpy(X + j * {n}, x, sizeof x); memcpy(U + j * 3, u, sizeof u); ++j;
                if (fabs(x[{idx["theta"]}]) >= fall || fabs(x[{idx["gamma"]}]) >= fall) break;
            }}
            return j;
        }}
        """).replace("%BODY%", "\n".join(body))


class CReference:
    """A compiled C reference (``gcc -O3 -march=native``) called through ctypes."""

    def __init__(self, model: Unicycle, solve: str, workdir: Path, flags: tuple[str, ...] = ()) -> None:
        tag = solve + "".join("_" + f.strip("-").replace("=", "_").replace("-", "_") for f in flags)
        src = workdir / f"unicycle_{tag}.c"
        lib = workdir / f"libunicycle_{tag}.so"
        src.write_text(c_source(model, solve))
        cmd = ["gcc", "-O3", "-march=native", *flags, "-shared", "-fPIC", str(src), "-o", str(lib), "-lm"]
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, capture_output=True, text=True)
        self.compile_time = time.perf_counter() - t0
        self.command = " ".join(cmd[: 3 + len(flags)]) + " -shared -fPIC"
        self.lib = ctypes.CDLL(str(lib))
        dp = ctypes.POINTER(ctypes.c_double)
        self.fn = self.lib.rk4_pd
        self.fn.argtypes = [dp, dp, dp, ctypes.c_double, ctypes.c_long, ctypes.c_double, dp, dp]
        self.fn.restype = ctypes.c_int
        self.fn_save = self.lib.rk4_pd_save
        self.fn_save.argtypes = [dp, dp, dp, ctypes.c_double, ctypes.c_long, ctypes.c_double, dp, dp, dp]
        self.fn_save.restype = ctypes.c_long
        self.source_lines = len(src.read_text().splitlines())

    def run(
        self, x0: np.ndarray, p: np.ndarray, g: np.ndarray, dt: float, n_steps: int
    ) -> tuple[float, np.ndarray, int]:
        dp = ctypes.POINTER(ctypes.c_double)
        x0c, pc, gc = (np.ascontiguousarray(a, dtype=float) for a in (x0, p, g))
        xf = np.empty(len(x0c))
        sec = ctypes.c_double()
        status = self.fn(
            x0c.ctypes.data_as(dp),
            pc.ctypes.data_as(dp),
            gc.ctypes.data_as(dp),
            dt,
            n_steps,
            FALL,
            xf.ctypes.data_as(dp),
            ctypes.byref(sec),
        )
        return sec.value, xf, int(status)

    def run_saving(
        self, x0: np.ndarray, p: np.ndarray, g: np.ndarray, dt: float, n_steps: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The saving loop as a user calls it from Python: fresh output arrays, one call."""
        dp = ctypes.POINTER(ctypes.c_double)
        x0c, pc, gc = (np.ascontiguousarray(a, dtype=float) for a in (x0, p, g))
        T = np.empty(n_steps + 1)
        X = np.empty((n_steps + 1, len(x0c)))
        U = np.empty((n_steps + 1, 3))
        j = self.fn_save(
            x0c.ctypes.data_as(dp), pc.ctypes.data_as(dp), gc.ctypes.data_as(dp), dt, n_steps, FALL,
            T.ctypes.data_as(dp), X.ctypes.data_as(dp), U.ctypes.data_as(dp),
        )  # fmt: skip
        return T[:j], X[:j], U[:j]


# --------------------------------------------------------------------------- python rhs
def lambdified_field(model: Unicycle) -> Callable[[float, np.ndarray], np.ndarray]:
    """The closed loop ``f(t, x)`` over ``sympy.lambdify(..., cse=True)`` and numpy solve."""
    import sympy as sm

    sym = model.symbolic()
    fn = sm.lambdify(
        [sym.state, sym.inputs, sym.params], [sym.mass_matrix, sym.forcing, sym.qdot], modules="numpy", cse=True
    )
    p = [float(v) for v in model.p]
    g = PD().bind(model).gains

    def field(t: float, x: np.ndarray) -> np.ndarray:
        th = x[6]
        c = math.cos(th)
        u = [
            g[0] * x[7] + g[1] * (x[3] - x[2] * math.sin(th) / c),
            g[2] * th + g[3] * x[0],
            g[4] * x[8] + g[5] * x[2] / c,
        ]
        M, F, qd = fn(x, u, p)
        sd = np.linalg.solve(M, F)
        return np.concatenate([sd.ravel(), np.asarray(qd, dtype=float).ravel()])

    return field


def python_rk4(field: Callable[[float, np.ndarray], np.ndarray], x0: np.ndarray, dt: float, n_steps: int) -> np.ndarray:
    x = x0.copy()
    for k in range(n_steps):
        t = k * dt
        k1 = field(t, x)
        k2 = field(t + dt / 2, x + dt / 2 * k1)
        k3 = field(t + dt / 2, x + dt / 2 * k2)
        k4 = field(t + dt, x + dt * k3)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


# --------------------------------------------------------------------------- batch / start
BATCH_CHILD = r"""
import json, math, resource, sys, time
import numpy as np
t_start = time.perf_counter()
from appell.models.unicycle import Unicycle
from appell.simulate import simulate_batch
N = int(sys.argv[1]); t_final = float(sys.argv[2]); dt = float(sys.argv[3])
model = Unicycle()
rng = np.random.default_rng(2024)
deg = math.pi / 180
X0 = np.repeat(model.initial_state(5.0, 8 * deg, 8 * deg, 8 * deg)[None], N, axis=0)
X0[:, 6:9] = rng.uniform(-8 * deg, 8 * deg, size=(N, 3))
simulate_batch(model, X0[:16], 0.01, dt)         # load the lane kernels (disk cache; 16 runs: lanes)
t0 = time.perf_counter()
res = simulate_batch(model, X0, t_final, dt)     # PD gains (72), save="final"
wall = time.perf_counter() - t0
print(json.dumps({"n_runs": N, "wall": wall, "wall_total": time.perf_counter() - t_start,
                  "counts": res.counts(), "threads": res.meta["threads"],
                  "maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                  "peak_theta_max": float(res.metrics()["peak_abs_theta"].max())}))
"""


def run_batch(n_runs: int, t_final: float, dt: float) -> dict[str, Any]:
    env = dict(os.environ, PYTHONPATH=str(SRC))
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    proc = subprocess.run(
        [sys.executable, "-c", BATCH_CHILD, str(n_runs), str(t_final), str(dt)],
        capture_output=True,
        text=True,
        env=env,
        check=True,
    )
    out = json.loads(proc.stdout.strip().splitlines()[-1])
    after = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
    out["children_maxrss_mb"] = max(before, after) / 1024
    return out


WARM_RHS = "from appell.models.unicycle import Unicycle; m = Unicycle(); m.rhs(m.operating_point(5.0), [0.0, 0.0, 0.0])"
WARM_SIM = (
    "from appell.models.unicycle import Unicycle; from appell.control import PD; "
    "from appell.simulate import simulate; m = Unicycle(); "
    "simulate(m, m.initial_state(5.0, 0.14, 0.14, 0.14), 1.0, 1e-3, PD())"
)


def warm_start(code: str, repeats: int) -> float:
    env = dict(os.environ, PYTHONPATH=str(SRC))
    subprocess.run([sys.executable, "-c", code], check=True, env=env, capture_output=True)
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", code], check=True, env=env, capture_output=True)
        best = min(best, time.perf_counter() - t0)
    return best


# --------------------------------------------------------------------------- stiff solver rows
def radau_points(model: Unicycle, pd: Any, x0: np.ndarray, quick: bool) -> list[dict[str, Any]]:
    """Work–precision points of the compiled Radau IIA (issue #14) on this run (kernel called directly).

    The no-slip run is not stiff, so the implicit method is expected to cost more than
    DOP853 here; ``benchmarks/bench_stiff.py`` measures it where it is meant to be used.
    """
    from appell.simulate.solvers.radau import Radau

    mod = run_module_of(model, Radau(), pd)
    g = pd.kernel().gains
    n, m = model.n_states, model.n_inputs
    fidx = FallEvent.from_model(model).indices
    points = []
    for rtol in [1e-4, 1e-6, 1e-8, 1e-10] if not quick else [1e-5, 1e-8]:
        T, X, U = np.empty(1), np.empty((1, n)), np.empty((1, m))
        xf, uf, xdf = np.empty(n), np.empty(m), np.empty(n)
        ist, fst, peak = np.zeros(5, np.int64), np.zeros(4), np.zeros(n + m)
        opts = np.array([rtol, rtol * 1e-3, 1e7])
        args = (x0, model.p, g, T_FINAL, T_FINAL, np.array([0.0, T_FINAL]), 1, opts, fidx, FALL, False,
                T, X, U, xf, uf, xdf, ist, fst, peak, False)  # fmt: skip
        call(mod, "solver_core", *args)
        best = math.inf
        for _ in range(3):
            t0 = time.perf_counter()
            mod.solver_core(*args)
            best = min(best, time.perf_counter() - t0)
        point = {"setting": f"rtol={rtol:g}", "time": best, "x": xf.copy(), "n_fev": int(ist[3])}
        points.append({**point, "status": STATUS_NAMES[int(ist[0])]})
    return points


# --------------------------------------------------------------------------- work-precision
def time_at(points: list[dict[str, Any]], target: float) -> dict[str, Any]:
    """Log-log interpolated time at ``target`` error from (error, time) points."""
    pts = sorted(
        (
            p
            for p in points
            if p["error"] > 0 and math.isfinite(p["error"]) and p.get("status", "finished") == "finished"
        ),
        key=lambda p: p["time"],
    )
    reached = [p for p in pts if p["error"] <= target]
    if not reached:
        best = min(pts, key=lambda p: p["error"]) if pts else None
        return {"time": None, "how": "not reached", "best_error": best["error"] if best else None}
    first = reached[0]
    before = [p for p in pts if p["time"] < first["time"] and p["error"] > target]
    if not before:
        return {"time": first["time"], "how": "upper bound (cheapest run already below)"}
    a = before[-1]
    la, lb = math.log(a["error"]), math.log(first["error"])
    s = (math.log(target) - la) / (lb - la)
    t = math.exp(math.log(a["time"]) + s * (math.log(first["time"]) - math.log(a["time"])))
    return {"time": t, "how": "interpolated"}


def _tier_label() -> str:
    from appell.simulate.jit.ctier import tier

    which = tier()
    return "numba too (APPELL_C_TIER=0 or no compiler)" if which == "numba" else f"on the C tier ({which[2:]})"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer points, small batch")
    ap.add_argument("--batch-runs", type=int, default=None, help="runs of the batch benchmark")
    args = ap.parse_args(argv)
    quick = args.quick
    reps = 3 if quick else 7
    RESULTS.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    info = machine()
    model = Unicycle()
    x0 = model.initial_state(5.0, 8 * DEG, 8 * DEG, 8 * DEG)
    pd = PD().bind(model)
    gains = np.array(pd.gains)
    g = pd.kernel().gains
    mod_rk = run_module_of(model, RK4(), pd)
    mod_dop = run_module_of(model, DOP853(), pd)
    n, m = model.n_states, model.n_inputs
    fidx = FallEvent.from_model(model).indices
    print(f"[bench] machine: {info['cpu']}, {info['cores']} cores, load {info['load_average_start']}")

    # ---- compiled kernels, called directly (the integration loop only)
    def numba_rk4(dt: float) -> tuple[float, np.ndarray, str]:
        steps = fixed_steps(T_FINAL, dt)
        T, X, U = np.empty(1), np.empty((1, n)), np.empty((1, m))
        xf, uf, xdf = np.empty(n), np.empty(m), np.empty(n)
        ist, fst, peak = np.zeros(5, np.int64), np.zeros(4), np.zeros(n + m)
        args = (
            x0,
            model.p,
            g,
            T_FINAL,
            dt,
            np.zeros(1),
            1,
            np.array([float(steps)]),
            fidx,
            FALL,
            False,
            T,
            X,
            U,
            xf,
            uf,
            xdf,
            ist,
            fst,
            peak,
            False,
        )
        fn = mod_rk.solver_core
        call(mod_rk, "solver_core", *args)
        t0 = time.perf_counter()
        fn(*args)
        return time.perf_counter() - t0, xf.copy(), STATUS_NAMES[int(ist[0])]

    grid = np.array([0.0, T_FINAL])

    def numba_dop(rtol: float, atol: float) -> tuple[float, np.ndarray, int]:
        T, X, U = np.empty(1), np.empty((1, n)), np.empty((1, m))
        xf, uf, xdf = np.empty(n), np.empty(m), np.empty(n)
        ist, fst, peak = np.zeros(5, np.int64), np.zeros(4), np.zeros(n + m)
        args = (
            x0,
            model.p,
            g,
            T_FINAL,
            T_FINAL,
            grid,
            1,
            np.array([rtol, atol, 1e7]),
            fidx,
            FALL,
            False,
            T,
            X,
            U,
            xf,
            uf,
            xdf,
            ist,
            fst,
            peak,
            False,
        )
        call(mod_dop, "solver_core", *args)
        t0 = time.perf_counter()
        mod_dop.solver_core(*args)
        return time.perf_counter() - t0, xf.copy(), int(ist[3])

    numba_rk4(1e-2)
    numba_dop(1e-6, 1e-9)

    # ---- reference solution
    print("[bench] reference solution")
    _, x_ref, nfev_ref = numba_dop(1e-13, 1e-16)
    _, x_dop12, _ = numba_dop(1e-12, 1e-15)
    _, x_rk_fine, _ = numba_rk4(6.25e-5)
    reference = {
        "method": "compiled DOP853, rtol=1e-13, atol=1e-16",
        "n_fev": nfev_ref,
        "diff_vs_dop853_rtol_1e-12": float(np.max(np.abs(x_dop12 - x_ref))),
        "diff_vs_rk4_dt_6.25e-5": float(np.max(np.abs(x_rk_fine - x_ref))),
        "final_state": dict(zip(model.state_names, map(float, x_ref))),
    }

    def err(x: np.ndarray) -> float:
        return float(np.max(np.abs(np.asarray(x) - x_ref)))

    # ---- C vs compiled RK4 at 20,000 steps
    print("[bench] C reference vs compiled RK4 (20,000 steps)")
    c_results: dict[str, Any] = {}
    workdir = Path(tempfile.mkdtemp(prefix="appell-bench-c-"))
    c_refs: dict[str, CReference] = {}
    if shutil.which("gcc"):
        # gcc contracts a * b + c into FMAs by default (-ffp-contract=fast), as our kernels do
        # (numba fastmath={"contract"}); the no-FMA build shows what that is worth
        variants = {"ldlt": ("ldlt", ()), "dense": ("dense", ()), "ldlt_nofma": ("ldlt", ("-ffp-contract=off",))}
        for key, (solve, flags) in variants.items():
            try:
                c_refs[key] = CReference(model, solve, workdir, flags)
            except subprocess.CalledProcessError as exc:  # pragma: no cover
                c_results[key] = {"error": exc.stderr[-2000:]}
    steps = 20_000
    rk_times: list[float] = []
    c_times: dict[str, list[float]] = {k: [] for k in c_refs}
    c_save_times: dict[str, list[float]] = {}
    x_numba = None
    from appell.simulate import simulate

    event = FallEvent.from_model(model, FALL)
    sim_times: list[float] = []
    store_times: list[float] = []
    simulate(model, x0, T_FINAL, 1e-3, pd, method="rk4")  # warm
    # Rounds interleave the implementations (the machine may be shared); within a round each
    # one runs BURST times back to back, so that its later calls meet the caches in its own
    # steady state (a user's loop of runs) rather than as the previous implementation left them
    # (a C run saving 2.9 MB evicts the interpreter's data, which then costs simulate's Python
    # part a few tenths of a millisecond). Best of all calls.
    burst = 3
    for _ in range(max(reps, 9)):
        for _ in range(burst):
            tt, x_numba, _ = numba_rk4(1e-3)
            rk_times.append(tt)
        for k, ref in c_refs.items():
            for _ in range(burst):
                sec, xc, status = ref.run(x0, model.p, gains, 1e-3, steps)
                c_times[k].append(sec)
            c_results.setdefault(k, {})["final_diff_vs_numba"] = float(np.max(np.abs(xc - x_numba)))
            c_results[k]["status"] = status
            for _ in range(burst):
                t0 = time.perf_counter()
                _, xs, _ = ref.run_saving(x0, model.p, gains, 1e-3, steps)
                c_save_times.setdefault(k, []).append(time.perf_counter() - t0)
            c_results[k]["saving_final_diff_vs_numba"] = float(np.max(np.abs(xs[-1] - x_numba)))
        # the full simulate() (saving 20,001 samples and inputs, Solution with lazy derived columns)
        for _ in range(burst):
            t0 = time.perf_counter()
            sol = simulate(model, x0, T_FINAL, 1e-3, pd, method="rk4")
            sim_times.append(time.perf_counter() - t0)
        for _ in range(burst):
            t0 = time.perf_counter()
            run_compiled(model, RK4(), pd, event, SaveAt(), T_FINAL, 1e-3, x0[None, :], model.p[None, :], g[None, :])
            store_times.append(time.perf_counter() - t0)
    sim_final_diff = float(np.max(np.abs(sol.x[-1] - x_numba)))
    numba_rk4_time = min(rk_times)
    for k, ref in c_refs.items():
        c_results[k].update(
            time=min(c_times[k]),
            compile_time=ref.compile_time,
            command=ref.command,
            source_lines=ref.source_lines,
            ratio_numba_over_c=numba_rk4_time / min(c_times[k]),
            time_saving_every_step=min(c_save_times[k]),
        )
    shutil.rmtree(workdir, ignore_errors=True)
    sim_time = min(sim_times)
    kernel_store = min(store_times)

    # ---- work-precision
    print("[bench] work-precision sweeps")
    field = lambdified_field(model)
    from scipy.integrate import solve_ivp

    from appell.simulate import closed_loop_field

    appell_field, _ = closed_loop_field(model, pd)
    series: dict[str, list[dict[str, Any]]] = {}

    def add(name: str, **point: Any) -> None:
        point["error"] = err(point.pop("x"))
        point.setdefault("status", "finished")
        series.setdefault(name, []).append(point)
        print(f"    {name:34s} {point.get('setting', '')!s:>14} err={point['error']:.3e} t={point['time']:.4g}s")

    rk_dts = [8e-3, 4e-3, 2e-3, 1e-3, 5e-4, 2.5e-4, 1.25e-4] if not quick else [4e-3, 1e-3, 2.5e-4]
    for dt in rk_dts:
        tt = min(numba_rk4(dt)[0] for _ in range(3 if dt >= 5e-4 else 1))
        _, xf, status = numba_rk4(dt)
        add(
            "appell compiled RK4",
            setting=f"dt={dt:g}",
            time=tt,
            x=xf,
            status=status,
            n_fev=4 * fixed_steps(T_FINAL, dt),
        )
    # (the closed loop limits DOP853's step by stability: loose tolerances are accurate)
    dop_tols = [1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11, 1e-12] if not quick else [1e-4, 1e-6, 1e-9]
    for rtol in dop_tols:
        tt, xf, nfev = numba_dop(rtol, rtol * 1e-3)
        tt = min([tt] + [numba_dop(rtol, rtol * 1e-3)[0] for _ in range(2)])
        add("appell compiled DOP853", setting=f"rtol={rtol:g}", time=tt, x=xf, n_fev=nfev)
    for point in radau_points(model, pd, x0, quick):  # the stiff solver beside RK4 and DOP853
        add("appell compiled Radau IIA", **point)
    sc_tols = [1e-3, 1e-4, 1e-5, 1e-6, 1e-8, 1e-10, 1e-12] if not quick else [1e-4, 1e-6, 1e-9]
    for rtol in sc_tols:
        t0 = time.perf_counter()
        res = solve_ivp(field, (0.0, T_FINAL), x0, method="DOP853", rtol=rtol, atol=rtol * 1e-3)
        add(
            "scipy DOP853 + lambdify",
            setting=f"rtol={rtol:g}",
            time=time.perf_counter() - t0,
            x=res.y[:, -1],
            n_fev=int(res.nfev),
        )
    for rtol in (1e-6, 1e-10) if not quick else (1e-6,):
        t0 = time.perf_counter()
        res = solve_ivp(appell_field, (0.0, T_FINAL), x0, method="DOP853", rtol=rtol, atol=rtol * 1e-3)
        add(
            "scipy DOP853 + appell Model.rhs",
            setting=f"rtol={rtol:g}",
            time=time.perf_counter() - t0,
            x=res.y[:, -1],
            n_fev=int(res.nfev),
        )
    rk45_tols = [1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9] if not quick else [1e-5, 1e-7]
    for rtol in rk45_tols:
        t0 = time.perf_counter()
        res = solve_ivp(field, (0.0, T_FINAL), x0, method="RK45", rtol=rtol, atol=rtol * 1e-3)
        add(
            "scipy RK45 + lambdify",
            setting=f"rtol={rtol:g}",
            time=time.perf_counter() - t0,
            x=res.y[:, -1],
            n_fev=int(res.nfev),
        )
    py_dts = [4e-3, 2e-3, 1e-3] if not quick else [4e-3]
    for dt in py_dts:
        steps_py = fixed_steps(T_FINAL, dt)
        t0 = time.perf_counter()
        xf = python_rk4(field, x0, dt, steps_py)
        add("Python RK4 + lambdify", setting=f"dt={dt:g}", time=time.perf_counter() - t0, x=xf, n_fev=4 * steps_py)
    at_target = {name: time_at(pts, TARGET_ERROR) for name, pts in series.items()}
    ours = {k: v for k, v in at_target.items() if k.startswith("appell compiled") and v["time"] is not None}
    fastest = min(ours, key=lambda k: ours[k]["time"]) if ours else None
    scipy_t = at_target.get("scipy DOP853 + lambdify", {}).get("time")
    speedup = (scipy_t / ours[fastest]["time"]) if (fastest and scipy_t) else None

    # ---- batch
    n_batch = args.batch_runs or (400 if quick else 10_000)
    print(f"[bench] batch of {n_batch} runs (subprocess)")
    batch = run_batch(n_batch, T_FINAL, 1e-3)
    batch["extrapolated_10000_wall"] = batch["wall"] * 10_000 / n_batch

    # ---- warm start
    print("[bench] warm start")
    warm_rhs = warm_start(WARM_RHS, 3 if quick else 5)
    warm_sim = warm_start(WARM_SIM, 3 if quick else 5)

    c_ldlt = c_results.get("ldlt", {}).get("time")
    c_ldlt_save = c_results.get("ldlt", {}).get("time_saving_every_step")
    targets = {
        "compiled_rk4_within_1.25x_of_C": {
            "ratio_vs_C_same_algorithm": (numba_rk4_time / c_ldlt) if c_ldlt else None,
            "ratio_vs_C_dense_GE": c_results.get("dense", {}).get("ratio_numba_over_c"),
            "target": 1.25,
            "met": bool(c_ldlt and numba_rk4_time / c_ldlt <= 1.25),
        },
        "fastest_vs_scipy_dop853_at_1e-8": {
            "fastest": fastest,
            "speedup": speedup,
            "target": 20.0,
            "met": bool(speedup and speedup >= 20),
        },
        "batch_10000_runs": {
            "n_runs": n_batch,
            "wall": batch["wall"],
            "extrapolated_10000_wall": batch["extrapolated_10000_wall"],
            "peak_rss_mb": batch["maxrss_mb"],
            "target_wall": 60.0,
            "target_rss_mb": 1000.0,
            "met": bool(n_batch >= 10_000 and batch["wall"] < 60 and batch["maxrss_mb"] < 1000),
        },
        "warm_start_rhs": {"seconds": warm_rhs, "target": 1.5, "met": warm_rhs < 1.5},
        "simulate_within_1.15x_kernel": {
            "ratio": sim_time / numba_rk4_time,
            "target": 1.15,
            "met": sim_time / numba_rk4_time <= 1.15,
        },
        "simulate_within_1.1x_C": {
            "ratio": (sim_time / c_ldlt) if c_ldlt else None,
            "target": 1.1,
            "met": bool(c_ldlt and sim_time / c_ldlt <= 1.1),
        },
        "simulate_within_1.1x_C_saving": {
            "ratio": (sim_time / c_ldlt_save) if c_ldlt_save else None,
            "target": 1.1,
            "met": bool(c_ldlt_save and sim_time / c_ldlt_save <= 1.1),
        },
    }
    info["load_average_end"] = os.getloadavg()
    result = {
        "quick": quick,
        "run": "Table 3 set 2: theta0=gamma0=psi0=8 deg, v*=5 m/s, PD gains (72), 20 s",
        "machine": info,
        "reference": reference,
        "rk4_20000_steps": {
            "appell_compiled_kernel": numba_rk4_time,
            "appell_compiled_run_rk4_with_saving": kernel_store,
            "appell_simulate_total": sim_time,
            "simulate_final_state_diff_vs_kernel": sim_final_diff,
            "C": c_results,
        },
        "work_precision": series,
        "time_at_error_1e-8": at_target,
        "batch": batch,
        "warm_start": {"Unicycle().rhs": warm_rhs, "simulate(rk4, 1 s)": warm_sim},
        "targets": targets,
        "benchmark_wall": time.perf_counter() - started,
    }
    (RESULTS / "numerics.json").write_text(json.dumps(result, indent=2, default=float) + "\n")
    (RESULTS / "numerics.md").write_text(markdown(result))
    figure(series, RESULTS / "work_precision.png", quick)
    print((RESULTS / "numerics.md").read_text())
    return 0


def _fmt(v: Any, spec: str = ".3g") -> str:
    return "—" if v is None else format(v, spec)


def markdown(r: dict[str, Any]) -> str:
    t = r["targets"]
    rk = r["rk4_20000_steps"]
    lines = [
        "# appell numerics benchmark",
        "",
        f"Run: {r['run']}. Machine: {r['machine']['cpu']}, {r['machine']['cores']} cores "
        f"(load average at start {', '.join(f'{v:.2f}' for v in r['machine']['load_average_start'])}"
        "; the machine may be shared, so times are the best of repeated runs).",
        f"{'Quick run (--quick).' if r['quick'] else 'Full run.'} Regenerate with "
        "`PYTHONPATH=src python3 benchmarks/bench_numerics.py`.",
        "",
        "## Targets",
        "",
        "| target | measured | goal | met |",
        "|---|---|---|---|",
        f"| compiled RK4, 20,000 steps vs C (same algorithm) | "
        f"{_fmt(t['compiled_rk4_within_1.25x_of_C']['ratio_vs_C_same_algorithm'])}x | <= 1.25x | "
        f"{t['compiled_rk4_within_1.25x_of_C']['met']} |",
        f"| fastest of ours vs scipy DOP853 + lambdify at error 1e-8 | "
        f"{_fmt(t['fastest_vs_scipy_dop853_at_1e-8']['speedup'])}x faster "
        f"({t['fastest_vs_scipy_dop853_at_1e-8']['fastest']}) | >= 20x | "
        f"{t['fastest_vs_scipy_dop853_at_1e-8']['met']} |",
        f"| batch of {t['batch_10000_runs']['n_runs']} runs x 20 s, dt = 1e-3, final states | "
        f"{_fmt(t['batch_10000_runs']['wall'])} s wall "
        f"(10,000 runs: {_fmt(t['batch_10000_runs']['extrapolated_10000_wall'])} s), "
        f"peak RSS {_fmt(t['batch_10000_runs']['peak_rss_mb'], '.0f')} MB | < 60 s, < 1 GB | "
        f"{t['batch_10000_runs']['met']} |",
        f"| warm start `Unicycle().rhs(...)` in a new process | "
        f"{_fmt(t['warm_start_rhs']['seconds'])} s | < 1.5 s | {t['warm_start_rhs']['met']} |",
        f"| `simulate(method='rk4')`, every step saved, vs the compiled kernel alone | "
        f"{_fmt(t['simulate_within_1.15x_kernel']['ratio'])}x | <= 1.15x | "
        f"{t['simulate_within_1.15x_kernel']['met']} |",
        f"| `simulate(method='rk4')`, every step saved, vs C RK4 with run-time parameters (loop only, "
        f"timed inside C, nothing saved) | "
        f"{_fmt(t['simulate_within_1.1x_C']['ratio'])}x | <= 1.1x | {t['simulate_within_1.1x_C']['met']} |",
        f"| `simulate(method='rk4')` vs the same C RK4 saving t, x, u at every step into fresh arrays, "
        f"called from Python (the same work) | "
        f"{_fmt(t['simulate_within_1.1x_C_saving']['ratio'])}x | <= 1.1x | "
        f"{t['simulate_within_1.1x_C_saving']['met']} |",
        "",
        "## RK4, 20,000 steps (dt = 1e-3), integration loop only",
        "",
        "| implementation | time (ms) | ratio to ours |",
        "|---|---|---|",
        f"| appell compiled RK4 (numba kernel; the model's rhs {_tier_label()}) | "
        f"{rk['appell_compiled_kernel'] * 1e3:.2f} | 1 |",
    ]
    for k, label in (
        ("ldlt", "C, same sparse LDL^T solve"),
        ("ldlt_nofma", "C, same sparse LDL^T solve, no FMA"),
        ("dense", "C, dense GE with pivoting"),
    ):
        c = rk["C"].get(k, {})
        if "time" in c:
            lines.append(
                f"| {label} (`{c['command']}`) | {c['time'] * 1e3:.2f} | "
                f"{c['time'] / rk['appell_compiled_kernel']:.2f} |"
            )
            if "time_saving_every_step" in c:
                lines.append(
                    f"| {label}, saving every step, called from Python | "
                    f"{c['time_saving_every_step'] * 1e3:.2f} | "
                    f"{c['time_saving_every_step'] / rk['appell_compiled_kernel']:.2f} |"
                )
    lines += [
        f"| appell `runner.run_compiled` (RK4) saving 20,001 samples and inputs | "
        f"{rk['appell_compiled_run_rk4_with_saving'] * 1e3:.2f} | "
        f"{rk['appell_compiled_run_rk4_with_saving'] / rk['appell_compiled_kernel']:.2f} |",
        f"| appell `simulate(method='rk4')` (+ Solution; derived columns lazy) | "
        f"{rk['appell_simulate_total'] * 1e3:.2f} | "
        f"{rk['appell_simulate_total'] / rk['appell_compiled_kernel']:.2f} |",
        "",
        "gcc fuses `a * b + c` into FMA instructions by default (`-ffp-contract=fast`), and so do "
        'appell\'s kernels (numba `fastmath={"contract"}`, nothing else of fast-math); the no-FMA '
        "row is the same C with `-ffp-contract=off`, for what the fusion is worth here.",
        "",
        "## Work–precision (error = max |x_i(20 s) - x_ref,i| over the 14 states)",
        "",
        f"Reference: {r['reference']['method']}; it differs from DOP853 at rtol = 1e-12 by "
        f"{r['reference']['diff_vs_dop853_rtol_1e-12']:.2e} and from RK4 at dt = 6.25e-5 by "
        f"{r['reference']['diff_vs_rk4_dt_6.25e-5']:.2e}.",
        "",
        "| method | time at error 1e-8 (s) | how |",
        "|---|---|---|",
    ]
    for name, v in r["time_at_error_1e-8"].items():
        extra = f" (best error {v['best_error']:.2e})" if v.get("best_error") else ""
        lines.append(f"| {name} | {_fmt(v['time'], '.4g')} | {v['how']}{extra} |")
    lines += ["", "| method | setting | error | time (s) | f evaluations | status |", "|---|---|---|---|---|---|"]
    for name, pts in r["work_precision"].items():
        for p in pts:
            lines.append(
                f"| {name} | {p['setting']} | {p['error']:.2e} | {p['time']:.4g} | {p['n_fev']} | {p['status']} |"
            )
    b = r["batch"]
    lines += [
        "",
        "## Batch and start-up",
        "",
        f"- `simulate_batch`: {b['n_runs']} runs (angles uniform in +-8 deg, v* = 5 m/s, PD), "
        f"{b['threads']} threads, {b['wall']:.2f} s ({b['wall'] / b['n_runs'] * 1e3:.2f} ms per "
        f"run), statuses {b['counts']}, peak RSS of the process {b['maxrss_mb']:.0f} MB.",
        f"- warm start, new process: `Unicycle().rhs(...)` {r['warm_start']['Unicycle().rhs']:.2f} s;"
        f" `simulate(..., PD())` of 1 s with the compiled RK4 "
        f"{r['warm_start']['simulate(rk4, 1 s)']:.2f} s (both include the interpreter start).",
        f"- benchmark wall time {r['benchmark_wall']:.0f} s.",
        "",
        "Runs that did not finish (RK4 unstable at a large step: it fell) are left out of",
        "the interpolation and the figure. DOP853 and RK45 are held back by the stability of",
        "the closed loop here (the step count barely changes from rtol = 1e-3 to 1e-7), so",
        "their loose tolerances are already accurate.",
        "",
        "![work-precision](work_precision.png)",
        "",
    ]
    return "\n".join(lines)


def figure(series: dict[str, list[dict[str, Any]]], path: Path, quick: bool) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 5.2))
    markers = "os^vDPX*"
    for k, (name, pts) in enumerate(series.items()):
        pts = sorted((p for p in pts if p["status"] == "finished"), key=lambda p: p["time"])
        ax.loglog(
            [p["time"] for p in pts],
            [max(p["error"], 1e-16) for p in pts],
            marker=markers[k % len(markers)],
            label=name,
        )
    ax.axhline(TARGET_ERROR, color="0.5", ls="--", lw=1)
    ax.text(ax.get_xlim()[0] * 1.1, TARGET_ERROR * 1.3, "error 1e-8", color="0.4", fontsize=8)
    ax.set_xlabel("wall time of a 20 s run (s)")
    ax.set_ylabel("max |x(20 s) - x_ref| over the 14 states")
    ax.set_title("Work–precision, Table 3 set 2 closed loop" + (" (quick)" if quick else ""))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
