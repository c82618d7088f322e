"""Benchmarks of the analysis, simulation and report paths (issues 3, 4, 5).

Run: ``python benchmarks/bench_analysis.py [--skip-report]``. Writes
``benchmarks/results/analysis.json``. Times are wall-clock seconds on this machine,
measured in one process after the model is loaded (the derivation cache is warm),
with ratios against a baseline measured in the same run.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent
RESULTS = ROOT / "results"


def _best(fn, repeat: int = 3) -> float:
    best = math.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--skip-report", action="store_true", help="do not time `appell report`")
    args = parser.parse_args()

    from scipy.integrate import solve_ivp

    from appell.analysis import critical_speed, root_locus
    from appell.control import PD
    from appell.models.unicycle import Unicycle
    from appell.simulate import simulate

    model = Unicycle()
    model.rhs(model.operating_point(5.0))
    results: dict[str, object] = {"machine": platform.platform(), "python": sys.version.split()[0]}

    # issue 3: root locus over 1000 speeds (target < 1 s after loading)
    t_locus = _best(lambda: root_locus(model, 30.0, 30.0, v_max=10.0, n=1000))
    t_one_lin = _best(lambda: model.linearize(5.0, 30.0, 30.0), repeat=20)
    results["root_locus_1000_speeds_s"] = t_locus
    results["root_locus_target_s"] = 1.0
    results["one_linearization_s"] = t_one_lin
    results["root_locus_vs_1000_single_linearizations"] = t_locus / (1000 * t_one_lin)
    results["critical_speed_omega30_s"] = _best(lambda: critical_speed(model, 30.0, 30.0))

    # issue 4: one 20 s closed-loop run at dt = 1e-3, and scipy's DOP853 (rtol 1e-10) on the same model
    x0 = model.initial_state(5.0, math.radians(8), math.radians(8), math.radians(8))
    pd = PD()
    t_rk4 = _best(lambda: simulate(model, x0, 20.0, 1e-3, controller=pd, method="rk4"), repeat=2)
    try:
        t_rk4_py = _best(lambda: simulate(model, x0, 20.0, 1e-3, controller=pd, method="rk4-python"), repeat=1)
    except Exception:  # before the compiled path exists, "rk4" is the Python loop
        t_rk4_py = t_rk4

    def scipy_run() -> None:
        solve_ivp(lambda t, x: model.rhs(x, pd(x)), (0.0, 20.0), x0, method="DOP853", rtol=1e-10, atol=1e-12)

    t_scipy = _best(scipy_run, repeat=1)
    results["closed_loop_rk4_20s_s"] = t_rk4
    results["closed_loop_rk4_python_20s_s"] = t_rk4_py
    results["scipy_dop853_rtol1e-10_20s_s"] = t_scipy
    results["scipy_over_rk4"] = t_scipy / t_rk4

    # issue 5: `appell report` from a warm cache (target < 60 s)
    if not args.skip_report:
        with tempfile.TemporaryDirectory() as tmp:
            cmd = [sys.executable, "-m", "appell.cli", "report", "--out", str(Path(tmp) / "r")]
            t0 = time.perf_counter()
            subprocess.run(cmd, check=True, capture_output=True)
            results["report_warm_cache_s"] = time.perf_counter() - t0
            results["report_target_s"] = 60.0

    RESULTS.mkdir(exist_ok=True)
    (RESULTS / "analysis.json").write_text(json.dumps(results, indent=2) + "\n")
    for k, v in results.items():
        print(f"{k:45s} {v:.4g}" if isinstance(v, float) else f"{k:45s} {v}")


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
