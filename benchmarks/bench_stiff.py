"""Work–precision of the stiff solver on a 20 s slipping run of the tyre-contact unicycle (issue #14).

The run: :class:`appell.models.tyre_unicycle.TyreUnicycle` (16 states, Table 2 parameters)
from Table 3 set 3 of the seed paper (theta0 = gamma0 = psi0 = 15 deg at v* = 5 m/s, no
slip at t = 0) under the PD law of eq. 68 with the gains (72), for 20 s, with the default
linear tyre and with one 1e2 times stiffer (:func:`appell.models.tyre.scale_stiffness`,
every ``*stiffness*`` field). The tyre slips all along (the contact force comes from the
slip velocities ``v_sx``, ``v_sy``); its largest slip and friction use are reported.

Methods, all on the same closed loop and measured in the same process:

* appell compiled Radau IIA (``method="radau"``) and compiled DOP853 (``"dop853"``) over
  tolerances, and compiled RK4 over step sizes (the kernels are called directly, warm:
  the integration loop only; best of three for runs under a second);
* scipy ``solve_ivp`` ``Radau`` and ``BDF`` with the model's exact closed-loop Jacobian
  (:func:`appell.analysis.stiff_limit.stiff_reference`, Python ``Model.rhs``).

The error of a run is ``max_i |x_i(20 s) - x_ref,i(20 s)|`` over the 16 states, with
``x_ref`` from compiled Radau at rtol = 1e-12 (checked against compiled DOP853 at
rtol = 1e-13). The cost at an error of 1e-6 is interpolated log-log between the
bracketing runs of each method, and reported as a ratio against compiled DOP853 on the
same run.

Run ``PYTHONPATH=src python3 benchmarks/bench_stiff.py`` (``--quick`` for fewer points).
Writes ``benchmarks/results/stiff.json`` and ``stiff.md``. Nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from _machine import RESULTS

from appell.control import PD
from appell.models.tyre import LinearTyre, scale_stiffness
from appell.models.tyre_unicycle import TyreUnicycle
from appell.simulate import DOP853, RK4, FallEvent, Solver, simulate
from appell.simulate.jit.module import call
from appell.simulate.runner import run_module_of
from appell.simulate.saving import fixed_steps
from appell.simulate.solution import STATUS_NAMES
from appell.simulate.solvers.radau import Radau

T_FINAL = 20.0
DEG = math.pi / 180
TARGET_ERROR = 1e-6
SET3 = {"speed": 5.0, "theta": 15 * DEG, "gamma": 15 * DEG, "psi": 15 * DEG}


def time_at(points: list[dict[str, Any]], target: float, key: str = "time") -> dict[str, Any]:
    """Log-log interpolated cost (``key``) at ``target`` error from the finished runs."""
    pts = sorted(
        (p for p in points if p["status"] == "finished" and math.isfinite(p["error"]) and p["error"] > 0),
        key=lambda p: p[key],
    )
    reached = [p for p in pts if p["error"] <= target]
    if not reached:
        best = min(pts, key=lambda p: p["error"]) if pts else None
        return {key: None, "how": "not reached", "best_error": best["error"] if best else None}
    first = reached[0]
    before = [p for p in pts if p[key] < first[key] and p["error"] > target]
    if not before:
        return {key: first[key], "how": "upper bound (cheapest run already below)"}
    a = before[-1]
    s = (math.log(target) - math.log(a["error"])) / (math.log(first["error"]) - math.log(a["error"]))
    return {key: math.exp(math.log(a[key]) + s * (math.log(first[key]) - math.log(a[key]))), "how": "interpolated"}


class Kernel:
    """A warm compiled ``solver_core`` of one model, solver and controller, called directly."""

    def __init__(self, model: TyreUnicycle, solver: Solver, pd: Any, x0: np.ndarray) -> None:
        self.mod = run_module_of(model, solver, pd)
        self.model, self.solver, self.x0 = model, solver, x0
        self.g = pd.kernel().gains
        self.fidx = FallEvent.from_model(model).indices

    def __call__(self, opts: np.ndarray, dt: float) -> tuple[float, np.ndarray, np.ndarray]:
        n, m = self.model.n_states, self.model.n_inputs
        T, X, U = np.empty(1), np.empty((1, n)), np.empty((1, m))
        xf, uf, xdf = np.empty(n), np.empty(m), np.empty(n)
        ist, fst, peak = np.zeros(5, np.int64), np.zeros(4), np.zeros(n + m)
        grid = np.array([0.0, T_FINAL])
        args = (self.x0, self.model.p, self.g, T_FINAL, dt, grid, 1, opts, self.fidx, 80 * DEG, False,
                T, X, U, xf, uf, xdf, ist, fst, peak, False)  # fmt: skip
        call(self.mod, "solver_core", *args) if not hasattr(self, "_warm") else None
        self._warm = True
        t0 = time.perf_counter()
        self.mod.solver_core(*args)
        return time.perf_counter() - t0, xf.copy(), ist.copy()


def best(fn: Callable[[], tuple[float, np.ndarray, np.ndarray]]) -> tuple[float, np.ndarray, np.ndarray]:
    out = fn()
    if out[0] < 1.0:
        for _ in range(2):
            again = fn()
            out = (min(out[0], again[0]), out[1], out[2])
    return out


def scipy_run(model: TyreUnicycle, x0: np.ndarray, method: str, rtol: float) -> tuple[float, np.ndarray, int, str]:
    """scipy Radau / BDF with the exact closed-loop Jacobian: (time, x(20 s), n_fev, status)."""
    from scipy.integrate import solve_ivp

    pd = PD().bind(model)

    def field(_t: float, x: np.ndarray) -> np.ndarray:
        return model.rhs(x, pd(x))

    def jac(_t: float, x: np.ndarray) -> np.ndarray:
        A, B = model.jacobian(x, pd(x))
        return A + B @ np.asarray(pd.jacobian(x), dtype=float)

    t0 = time.perf_counter()
    res = solve_ivp(field, (0.0, T_FINAL), x0, method=method, jac=jac, rtol=rtol, atol=rtol * 1e-3)
    wall = time.perf_counter() - t0
    # a Jacobian costs about n rhs evaluations' worth of generated code: count it as such
    return wall, res.y[:, -1], int(res.nfev + model.n_states * res.njev), "finished" if res.success else "failed"


def sweep(factor: float, quick: bool) -> dict[str, Any]:
    model = TyreUnicycle(tyre=scale_stiffness(LinearTyre(), factor))
    pd = PD().bind(model)
    x0 = model.initial_state(**SET3)
    print(f"[bench] tyre stiffness x{factor:g}: compiling")
    radau = Kernel(model, Radau(), pd, x0)
    dop = Kernel(model, DOP853(), pd, x0)
    rk4 = Kernel(model, RK4(), pd, x0)

    print("[bench]   reference")
    _, x_ref, ist_ref = radau(np.array([1e-12, 1e-15, 1e7]), T_FINAL)
    _, x_dop13, _ = dop(np.array([1e-13, 1e-16, 1e8]), T_FINAL)
    reference = {
        "method": "compiled Radau IIA, rtol=1e-12, atol=1e-15",
        "n_steps": int(ist_ref[1]),
        "n_fev": int(ist_ref[3]),
        "diff_vs_compiled_dop853_rtol_1e-13": float(np.max(np.abs(x_dop13 - x_ref))),
        "final_state": dict(zip(model.state_names, map(float, x_ref))),
    }
    # how much it slips: a saved run at the reference tolerance
    sol = simulate(model, x0, T_FINAL, 0.01, pd, method="radau", rtol=1e-9, atol=1e-12)
    d = {k: sol[k] for k in ("slip_ratio", "slip_angle", "friction_use")}
    slipping = {
        "max_abs_v_sx": float(np.max(np.abs(sol.x[:, 14]))),
        "max_abs_v_sy": float(np.max(np.abs(sol.x[:, 15]))),
        "max_abs_slip_ratio": float(np.max(np.abs(d["slip_ratio"]))),
        "max_abs_slip_angle_deg": float(np.max(np.abs(d["slip_angle"])) / DEG),
        "max_friction_use": float(np.max(d["friction_use"])),
    }

    series: dict[str, list[dict[str, Any]]] = {}

    def add(name: str, setting: str, wall: float, x: np.ndarray, n_fev: int, n_steps: int | None, status: str) -> None:
        e = float(np.max(np.abs(x - x_ref))) if np.all(np.isfinite(x)) else math.inf
        point = {"setting": setting, "time": wall, "error": e, "n_fev": n_fev, "n_steps": n_steps, "status": status}
        series.setdefault(name, []).append(point)
        print(f"    {name:38s} {setting:>12} err={e:.3e} t={wall:.4g}s fev={n_fev} {status}")

    tols = [1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10] if not quick else [1e-4, 1e-6, 1e-8]
    for rtol in tols:
        opts = np.array([rtol, rtol * 1e-3, 1e7])
        wall, xf, ist = best(lambda opts=opts: radau(opts, T_FINAL))
        add("appell compiled Radau IIA", f"rtol={rtol:g}", wall, xf, int(ist[3]), int(ist[1]), STATUS_NAMES[ist[0]])
    for rtol in tols + ([1e-11] if not quick else []):
        opts = np.array([rtol, rtol * 1e-3, 1e8])
        wall, xf, ist = best(lambda opts=opts: dop(opts, T_FINAL))
        add("appell compiled DOP853", f"rtol={rtol:g}", wall, xf, int(ist[3]), int(ist[1]), STATUS_NAMES[ist[0]])
    dts = [1e-3, 5e-4, 2.5e-4, 1.25e-4, 6.25e-5] if factor <= 1 else [1e-4, 5e-5, 2.5e-5, 1.25e-5]
    for dt in dts if not quick else dts[::2]:
        steps = fixed_steps(T_FINAL, dt)
        opts = np.array([float(steps)])
        wall, xf, ist = best(lambda opts=opts, dt=dt: rk4(opts, dt))
        add("appell compiled RK4", f"dt={dt:g}", wall, xf, 4 * steps, steps, STATUS_NAMES[int(ist[0])])
    sc_tols = {"Radau": [1e-5, 1e-6, 1e-7, 1e-8], "BDF": [1e-7, 1e-8, 1e-9, 1e-10, 1e-11]}
    for method in ("Radau", "BDF"):
        for rtol in sc_tols[method] if not quick else [1e-6]:
            wall, xf, nfev, status = scipy_run(model, x0, method, rtol)
            add(f"scipy {method} + exact Jacobian", f"rtol={rtol:g}", wall, xf, nfev, None, status)

    at_target = {name: time_at(pts, TARGET_ERROR) for name, pts in series.items()}
    fev_at_target = {name: time_at(pts, TARGET_ERROR, key="n_fev") for name, pts in series.items()}
    base = at_target["appell compiled DOP853"]["time"]
    ratios = {name: (v["time"] / base) if (base and v["time"]) else None for name, v in at_target.items()}
    return {
        "stiffness_factor": factor,
        "tyre": {k: float(v) for k, v in model.tyre.values(False).items()},
        "reference": reference,
        "slipping": slipping,
        "work_precision": series,
        "time_at_error_1e-6": at_target,
        "n_fev_at_error_1e-6": fev_at_target,
        "time_ratio_vs_compiled_dop853_at_1e-6": ratios,
    }


def markdown(r: dict[str, Any]) -> str:
    lines = [
        "# Stiff solver: work–precision on a 20 s slipping run (issue #14)",
        "",
        f"Run: {r['run']}. Machine: {r['machine']['cpu']} ({r['machine']['cores']} cores, load "
        f"{r['machine']['load_average_start']}). Error = max over the 16 states of |x(20 s) - x_ref|; "
        "cost at error 1e-6 interpolated log-log; ratios against compiled DOP853 measured in the same run.",
        "",
    ]
    for case in r["cases"]:
        f = case["stiffness_factor"]
        s = case["slipping"]
        lines += [
            f"## Tyre stiffness x{f:g}",
            "",
            f"Reference: {case['reference']['method']} ({case['reference']['n_steps']} steps); differs from "
            f"compiled DOP853 at rtol 1e-13 by {case['reference']['diff_vs_compiled_dop853_rtol_1e-13']:.2e}. "
            f"Slip: max |v_sx| = {s['max_abs_v_sx']:.3g} m/s, max |v_sy| = {s['max_abs_v_sy']:.3g} m/s, "
            f"max |slip ratio| = {s['max_abs_slip_ratio']:.3g}, "
            f"max slip angle = {s['max_abs_slip_angle_deg']:.3g} deg, "
            f"max friction use = {s['max_friction_use']:.3g}.",
            "",
            "| method | time at 1e-6 (s) | ratio vs DOP853 | n_fev at 1e-6 | how |",
            "|---|---|---|---|---|",
        ]
        for name, v in case["time_at_error_1e-6"].items():
            t = v["time"]
            ratio = case["time_ratio_vs_compiled_dop853_at_1e-6"][name]
            nf = case["n_fev_at_error_1e-6"][name]["n_fev"]
            lines.append(
                f"| {name} | {t:.3g} | {ratio:.3g} | {nf:.3g} | {v['how']} |"
                if t is not None and ratio is not None and nf is not None
                else f"| {name} | — | — | — | {v['how']} (best error {v.get('best_error')}) |"
            )
        lines += [
            "",
            "| method | setting | error | time (s) | n_fev | steps | status |",
            "|---|---|---|---|---|---|---|",
        ]
        for name, pts in case["work_precision"].items():
            for p in pts:
                lines.append(
                    f"| {name} | {p['setting']} | {p['error']:.2e} | {p['time']:.3g} | {p['n_fev']} | "
                    f"{p['n_steps'] if p['n_steps'] is not None else '—'} | {p['status']} |"
                )
        lines.append("")
    lines += [
        "n_fev counts closed-loop field evaluations, including the finite-difference Jacobians of the "
        "compiled Radau (16 each); for scipy, each exact Jacobian is counted as 16 evaluations.",
        "",
        "Regenerate: `PYTHONPATH=src python3 benchmarks/bench_stiff.py`.",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer points")
    args = ap.parse_args(argv)
    started = time.perf_counter()
    info = {
        "cpu": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "load_average_start": [round(v, 2) for v in os.getloadavg()],
    }
    cases = [sweep(factor, args.quick) for factor in (1.0, 1e2)]
    info["load_average_end"] = [round(v, 2) for v in os.getloadavg()]
    result = {
        "quick": args.quick,
        "run": "TyreUnicycle, Table 3 set 3 (theta0=gamma0=psi0=15 deg, v*=5 m/s), PD gains (72), 20 s",
        "target_error": TARGET_ERROR,
        "machine": info,
        "cases": cases,
        "benchmark_wall": time.perf_counter() - started,
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "stiff.json").write_text(json.dumps(result, indent=2, default=float) + "\n")
    (RESULTS / "stiff.md").write_text(markdown(result))
    print((RESULTS / "stiff.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
