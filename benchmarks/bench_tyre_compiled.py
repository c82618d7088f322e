"""Benchmark: the tyre runs compiled (issue #14) against the paths they replace.

Two measurements, each a ratio against a baseline measured in the same run:

* **Lane change on the tyre model** (``tyre-lane-change``: ISO 3888-1, Magic Formula with
  mu = 0.8, the path follower designed on the no-slip model through ``NoSlipDesign``, RK4 at
  dt = 1 ms): the compiled run (the inner path-follower kernel inlined, warm) against the
  Python reference solver (``rk4-python``, what the adapter forced before), over
  ``--lane-seconds`` of the manoeuvre. The largest state difference is reported too.
* **The tyre-friction map** (``appell study tyre-friction``: set 3 over mu x v*, RK4 at
  dt = 2 ms), the whole study (runs, rows, figure, summary): one ``simulate`` per Dask task
  (the study before, kept here verbatim as :func:`per_task_study`) against the sweep path
  (:func:`tyre_friction`: chunks of the shipped ``tyre-friction`` sweep, each one compiled
  ``simulate_batch``), on the same local cluster, both warm (the workers ran each path once before the timed run).

Usage::

    PYTHONPATH=src python3 benchmarks/bench_tyre_compiled.py [--workers 2] [--maps 4:3,8:10] [--lane-seconds 3]

Writes ``benchmarks/results/tyre_compiled.json`` and ``tyre_compiled.md``. Nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from _machine import RESULTS


def lane_change(seconds: float) -> dict[str, Any]:
    """Compiled vs Python reference on the tyre lane change (same process, warm)."""
    from appell.scenario import load_scenario
    from appell.simulate import simulate

    sc = load_scenario("tyre-lane-change")
    model, x0, controller = sc.build()
    fall = sc.fall_angle()

    def run(method: str) -> Any:
        return simulate(model, x0, seconds, 1e-3, controller=controller, method=method, fall_angle=fall)

    run("rk4")  # compile / load the kernel
    t0 = time.perf_counter()
    fast = run("rk4")
    t_fast = time.perf_counter() - t0
    t0 = time.perf_counter()
    ref = run("rk4-python")
    t_ref = time.perf_counter() - t0
    # the whole scenario run (9 s manoeuvre, path metrics and friction report included)
    import tomllib

    from appell.scenario import Scenario, shipped_scenarios

    data = tomllib.loads(Path(shipped_scenarios()["tyre-lane-change"]).read_text())
    whole = {}
    for method in ("rk4", "rk4-python"):
        data["solver"]["method"] = method
        full = Scenario.model_validate(data)
        t0 = time.perf_counter()
        sol = full.run()
        whole[method] = (time.perf_counter() - t0, bool(sol.meta["path_metrics"]["all_gates_passed"]))
    return {
        "scenario_run_compiled_s": whole["rk4"][0],
        "scenario_run_python_s": whole["rk4-python"][0],
        "scenario_gates_passed": [whole["rk4"][1], whole["rk4-python"][1]],
        "seconds_simulated": seconds,
        "compiled_s": t_fast,
        "python_reference_s": t_ref,
        "speedup": t_ref / t_fast,
        "backend": fast.meta["backend"],
        "max_abs_state_difference": float(np.max(np.abs(fast.x - ref.x))),
    }


def per_task_study(
    out: str | Path,
    *,
    fine: bool = False,
    mus: Sequence[float] | None = None,
    speeds: Sequence[float] | None = None,
    t_final: float | None = None,
    dt: float = 2e-3,
    angle_deg: float = 15.0,
    law: str = "magic_formula",
    scheduler: str | None = None,
    n_workers: int | None = None,
    client: Any = None,
    progress: Any = False,
) -> Any:
    """The study before the sweep path: one ``friction_point`` per Dask task (verbatim)."""
    import pandas as pd

    from appell.papers.cao2024.tyre_studies import (
        _FINE_MUS,
        _FINE_SPEEDS,
        DEFAULT_MUS,
        DEFAULT_SPEEDS,
        _grid,
        friction_point,
        friction_study_result,
    )
    from appell.sweep.run import sweep_client

    out = Path(out)
    mu_grid = _grid(mus, _FINE_MUS if fine and mus is None else DEFAULT_MUS, "mus", 2.0)
    v_grid = _grid(speeds, _FINE_SPEEDS if fine and speeds is None else DEFAULT_SPEEDS, "speeds", 20.0)
    duration = float(t_final if t_final is not None else (10.0 if fine else 3.0))
    points = [(m, v) for m in mu_grid for v in v_grid]
    options = {"t_final": duration, "dt": dt, "angle_deg": angle_deg, "law": law}
    from appell.scenario import Scenario

    # validate once here (a bad dt or law is one line before any worker starts)
    Scenario.model_validate(
        {
            "tyre": {"law": law, "mu": mu_grid[0]},
            "initial": {f"{n}_deg": float(angle_deg) for n in ("theta", "gamma", "psi")},
            "solver": {"dt": float(dt), "t_final": duration},
        }
    )
    out.mkdir(parents=True, exist_ok=True)
    rows: list[dict[str, Any]] = []
    with sweep_client(scheduler, n_workers, client) as c:
        futures = [c.submit(friction_point, m, v, **options, pure=False) for m, v in points]
        for done, fut in enumerate(futures, start=1):  # in grid order (the client is not the default one)
            row = fut.result()
            rows.append(row)
            if progress:
                con = progress if hasattr(progress, "print") else None
                text = (
                    f"[{done}/{len(points)}] mu = {row['mu']:g}, v* = {row['speed']:g} m/s: "
                    f"peak friction use {row['max_friction_use']:.3f}, "
                    f"{'slid' if row['slipped'] else 'no slip'}, {row['status']}"
                )
                con.print(text, highlight=False) if con is not None else print(text)
    df = pd.DataFrame(rows).sort_values(["mu", "speed"]).reset_index(drop=True)
    return friction_study_result(df, out, mu_grid, v_grid, duration, angle_deg, law)


def friction_map(workers: int, grid: int, t_final: float) -> dict[str, Any]:
    """Per-run Dask tasks (the old study) vs the sweep path (chunks of compiled batches)."""
    from distributed import Client

    from appell.papers.cao2024.tyre_studies import friction_point, tyre_friction
    from appell.sweep import local_cluster

    mus = list(np.round(np.linspace(0.1, 0.8, grid), 3))
    speeds = list(np.round(np.linspace(3.0, 6.0, grid), 3))
    points = [(m, v) for m in mus for v in speeds]

    with local_cluster(workers) as cluster, Client(cluster, set_as_default=False) as client:

        def per_task(out: Path) -> Any:
            return per_task_study(out, mus=mus, speeds=speeds, t_final=t_final, client=client)

        def sweep(out: Path) -> Any:
            return tyre_friction(out, mus=mus, speeds=speeds, t_final=t_final, client=client)

        with tempfile.TemporaryDirectory() as tmp:
            # warm: every worker compiles / loads both paths' kernels once
            client.run(lambda: friction_point(0.5, 4.0, t_final=0.01))
            sweep(Path(tmp) / "warm")
            per_task(Path(tmp) / "warm-task")
            t0 = time.perf_counter()
            old = per_task(Path(tmp) / "timed-task")
            t_task = time.perf_counter() - t0
            t0 = time.perf_counter()
            res = sweep(Path(tmp) / "timed")
            t_sweep = time.perf_counter() - t0
        df = res.data["rows"]
        diff = float(np.max(np.abs(old.data["rows"]["max_friction_use"] - df["max_friction_use"])))
    return {
        "runs": len(points),
        "workers": workers,
        "t_final": t_final,
        "per_task_simulate_s": t_task,
        "sweep_batched_s": t_sweep,
        "speedup": t_task / t_sweep,
        "max_friction_use_difference": float(diff),
    }


def markdown(result: dict[str, Any]) -> str:
    """The results as a Markdown table."""
    lc = result["lane_change"]
    maps = [
        f"| tyre-friction study, {fm['runs']} runs of {fm['t_final']:g} s on {fm['workers']} workers | one "
        f"simulate per task {fm['per_task_simulate_s']:.2f} s | sweep (batched) {fm['sweep_batched_s']:.2f} s "
        f"| {fm['speedup']:.2f}x |"
        for fm in result["friction_map"]
    ]
    diff = max(fm["max_friction_use_difference"] for fm in result["friction_map"])
    return "\n".join(
        [
            "# Tyre runs compiled (issue #14)",
            "",
            f"{result['machine']}, {result['date']}. Ratios against the baseline of the same run.",
            "",
            "| measurement | baseline | new | ratio |",
            "| --- | --- | --- | --- |",
            f"| tyre lane change, {lc['seconds_simulated']:g} s simulated | Python reference "
            f"{lc['python_reference_s']:.3f} s | compiled {lc['compiled_s']:.4f} s | {lc['speedup']:.0f}x faster |",
            f"| `tyre-lane-change` scenario run (9 s, with path metrics and friction report) | Python reference "
            f"{lc['scenario_run_python_s']:.2f} s | compiled {lc['scenario_run_compiled_s']:.2f} s | "
            f"{lc['scenario_run_python_s'] / lc['scenario_run_compiled_s']:.1f}x faster |",
            *maps,
            "",
            f"Lane change: largest state difference compiled vs reference {lc['max_abs_state_difference']:.1e}. "
            f"Map: largest difference of the peak friction use between the two paths "
            f"{diff:.1e}.",
            "",
        ]
    )


def main() -> None:
    """Run both measurements and write the results."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument(
        "--maps", default="4:3,8:10", help="maps as points-per-axis:seconds, comma-separated (the default and --fine)"
    )
    ap.add_argument("--lane-seconds", type=float, default=3.0, help="seconds of the lane change")
    args = ap.parse_args()
    result = {
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}",
        "lane_change": lane_change(args.lane_seconds),
        "friction_map": [
            friction_map(args.workers, int(g), float(t)) for g, t in (m.split(":") for m in args.maps.split(","))
        ],
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "tyre_compiled.json").write_text(json.dumps(result, indent=2) + "\n")
    (RESULTS / "tyre_compiled.md").write_text(markdown(result))
    print(markdown(result))


if __name__ == "__main__":
    main()
