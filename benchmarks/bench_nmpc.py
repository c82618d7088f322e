"""Solve time per control step of the NMPC (issue #25, item 3) from the Table 3 set 2 start.

The unicycle at v* = 5 m/s from theta0 = gamma0 = psi0 = 8 deg under |M| <= 5 N m, for 5 s
(RK4, dt = 1e-3), controlled by :class:`appell.control.NMPC` at 50 Hz with a 1 s horizon in
50 intervals, the interval function as compiled C (built beforehand: the cache is warm):

* ``mode="rti"`` (one Gauss–Newton SQP iteration per sample) — targets: median <= 10 ms,
  99th percentile <= 20 ms;
* ``mode="converged"`` (iterations until the largest input step is below 0.01 N m) — target:
  median <= 25 ms;
* ``--no-compile``: the same through CasADi's virtual machine, for comparison.

Reported, never asserted (the tests assert the torque limits and the angles). The machine is
recorded with its load average: on a shared machine the percentiles move with the load.

Run from the repository root::

    PYTHONPATH=src python3 benchmarks/bench_nmpc.py

Results: ``benchmarks/results/nmpc.json`` and ``nmpc.md``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

import numpy as np
from _machine import RESULTS, ROOT, cpu_name, machine_info


def _run(mode: str, compile: bool, t_final: float) -> dict[str, object]:
    from appell.control import NMPC
    from appell.models.unicycle import Unicycle
    from appell.simulate import simulate

    model = Unicycle()
    ctrl = NMPC(model, 1.0, 50, 50.0, limits=5.0, mode=mode, reference={"speed": 5.0}, compile=compile)
    x0 = model.initial_state(speed=5.0, theta=math.radians(8), gamma=math.radians(8), psi=math.radians(8))
    started = time.perf_counter()
    sol = simulate(model, x0, t_final, 1e-3, ctrl, method="rk4")
    wall = time.perf_counter() - started
    rec = sol.meta["nmpc"]
    times = np.asarray(rec["solve_time_s"])
    t, x, u = np.asarray(sol.t), np.asarray(sol.x), np.asarray(sol.u)
    angles = [model.state_names.index(s) for s in ("theta", "gamma", "psi")]
    late = t >= 4.0
    return {
        "mode": mode,
        "compiled": compile,
        "steps": len(times),
        "median_ms": 1e3 * float(np.median(times)),
        "p99_ms": 1e3 * float(np.percentile(times, 99)),
        "max_ms": 1e3 * float(times.max()),
        "mean_iterations": float(np.mean(rec["iterations"])),
        "status_counts": rec["status_counts"],
        "max_abs_torque_Nm": float(np.abs(u).max()),
        "max_angle_after_4s_deg": float(np.degrees(np.abs(x[late][:, angles]).max())),
        "run_wall_s": wall,
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--t-final", type=float, default=5.0)
    ap.add_argument("--no-compile", action="store_true", help="also the runs without generated C")
    args = ap.parse_args()

    from appell.control import NMPC
    from appell.models.unicycle import Unicycle

    t0 = time.perf_counter()
    NMPC(Unicycle(), 1.0, 50, 50.0, limits=5.0)  # generates and compiles the C, or finds it cached
    build = time.perf_counter() - t0
    load_before = os.getloadavg()
    runs = [_run("rti", True, args.t_final), _run("converged", True, args.t_final)]
    if args.no_compile:
        runs.append(_run("rti", False, args.t_final))
    results = {
        **machine_info(ROOT),
        "cpu": cpu_name(),
        "load_average_before": load_before,
        "load_average_after": os.getloadavg(),
        "build_or_load_s": build,
        "targets": {"rti_median_ms": 10.0, "rti_p99_ms": 20.0, "converged_median_ms": 25.0},
        "runs": runs,
    }
    RESULTS.mkdir(exist_ok=True)
    from appell._atomic import atomic_write_text

    atomic_write_text(RESULTS / "nmpc.json", json.dumps(results, indent=2) + "\n")
    lines = [
        "# NMPC solve time per control step (Table 3 set 2, |M| <= 5 N m, 50 Hz, N = 50)",
        "",
        f"{results['cpu']}, {results['cores']} cores, load average {load_before[0]:.1f} before the runs",
        "",
        "| mode | compiled | steps | median (ms) | p99 (ms) | max (ms) | SQP iterations | max angle after 4 s (deg) |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in runs:
        lines.append(
            f"| {r['mode']} | {r['compiled']} | {r['steps']} | {r['median_ms']:.2f} | {r['p99_ms']:.2f} | "
            f"{r['max_ms']:.2f} | {r['mean_iterations']:.1f} | {r['max_angle_after_4s_deg']:.3f} |"
        )
    atomic_write_text(RESULTS / "nmpc.md", "\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
