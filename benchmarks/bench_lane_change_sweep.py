"""The 1,000-run lane-change study on a local Dask cluster, and the cost of the actuator columns.

* **lane change** — ``appell study lane-change --fine``
  (:func:`appell.sweep.lane_change.lane_change_study`: 10 speeds 2–4.5 m/s x 10 torque limits
  1–8 N m x 10 lateral offsets +-5 cm, 1,000 runs of the path-following LQR) on a local
  cluster (one worker process per core). Baseline measured in the same run: one speed's
  100 runs computed in this process (:func:`~appell.sweep.lane_change.lane_change_chunk`,
  warm), times the 10 speeds — the serial cost. Reported: the study's wall time, its ratio
  to the serial cost, the success fraction and how many runs fell.
* **actuator columns** — a 200-run basin chunk (20 s runs from +-10 degrees of the PD law (72) under 5 N m
  limits) through :func:`appell.sweep.evaluate` (one thread), against the batch itself
  (:func:`appell.simulate.simulate_batch` with the samples the chunk keeps) and the time of
  :func:`appell.sweep.actuator_row` on those runs: the share of a chunk the
  ``saturated_fraction_<input>`` and ``peak_<coordinate>_dot`` columns cost.

Run from the repository root::

    PYTHONPATH=src python3 benchmarks/bench_lane_change_sweep.py              # both, ~2 min
    PYTHONPATH=src python3 benchmarks/bench_lane_change_sweep.py --skip-study # the overhead only

Results: ``benchmarks/results/lane_change_sweep.json`` and ``.md``, the success map
``benchmarks/results/lane_change_sweep.png``.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from _machine import RESULTS, ROOT, machine_info


def _machine() -> dict[str, Any]:
    return machine_info(ROOT)


def actuator_overhead(n_runs: int = 200) -> dict[str, Any]:
    """Share of a basin chunk spent on the actuator columns."""
    from appell.sweep import actuator_row, evaluate, load_sweep
    from appell.sweep.rows import _settle_every

    spec = load_sweep("basin-theta-gamma")
    lim = spec.base.limits.model_copy(update={"torque_Nm": 5.0})
    # +-10 degrees: most runs recover and run the full 20 s (the ones that fall are cheap)
    side = max(1, n_runs // 10)
    axes = {
        "initial.theta_deg": {"start": -10.0, "stop": 10.0, "num": 10},
        "initial.gamma_deg": {"start": -10.0, "stop": 10.0, "num": side},
    }
    spec = spec.with_overrides(base=spec.base.model_copy(update={"limits": lim}), axes=axes, chunk_size=n_runs)
    n_runs = spec.n_runs
    runs = range(n_runs)
    evaluate(spec, range(16), threads=1)  # warm: compile the kernels (16 runs: the lane kernels too)
    t = time.perf_counter()
    df = evaluate(spec, runs, threads=1)
    t_eval = time.perf_counter() - t

    from appell.simulate import simulate_batch

    scenarios = [spec.scenario(i) for i in runs]
    built = [sc.build() for sc in scenarios]
    model = built[0][0]
    X0 = np.stack([b[1] for b in built])
    s = spec.base.solver
    t = time.perf_counter()
    res = simulate_batch(
        model,
        X0,
        s.t_final,
        s.dt,
        controller=built[0][2],
        save="all",
        save_every=_settle_every(s.dt),
        gains=np.array([scenarios[0].controller.gains] * n_runs),
        fall_angle=scenarios[0].fall_angle(),
        threads=1,
        memory_limit=math.inf,
    )
    t_batch = time.perf_counter() - t
    torque = np.full(model.n_inputs, 5.0)
    t = time.perf_counter()
    for i in range(n_runs):
        k = int(res.n_saved[i])
        actuator_row(model, res.x[i, :k], res.u[i, :k], torque)
    t_act = time.perf_counter() - t
    return {
        "runs": n_runs,
        "evaluate_s": t_eval,
        "batch_s": t_batch,
        "actuator_columns_s": t_act,
        "actuator_share_of_evaluate": t_act / t_eval,
        "actuator_over_batch": t_act / t_batch,
        "evaluate_over_batch": t_eval / t_batch,
        "fell": int((df["status"] == "fell").sum()),
    }


def lane_change(workers: int | None) -> dict[str, Any]:
    """The 1,000-run study on a local cluster, and its serial baseline."""
    from appell.sweep import local_cluster
    from appell.sweep.lane_change import lane_change_chunk, lane_change_grid, lane_change_study

    g = lane_change_grid(fine=True)
    # warm: 9 runs, so that the lane kernels' parallel loop is compiled too (a task runs on the lanes)
    lane_change_chunk("unicycle", g["speeds"][0], g["torque_limits"][:3], g["offsets"][:3])
    t = time.perf_counter()
    lane_change_chunk("unicycle", g["speeds"][len(g["speeds"]) // 2], g["torque_limits"], g["offsets"])
    t_chunk = time.perf_counter() - t
    serial = t_chunk * len(g["speeds"])
    with tempfile.TemporaryDirectory() as tmp:
        t = time.perf_counter()
        with local_cluster(workers) as cluster:
            t_start = time.perf_counter() - t
            n_workers = len(cluster.workers)
            t = time.perf_counter()
            res = lane_change_study(Path(tmp), fine=True, scheduler=cluster.scheduler_address)
            wall = time.perf_counter() - t
        shutil.copy(Path(tmp) / "lane_change.png", RESULTS / "lane_change_sweep.png")
    s = res.summary
    return {
        "runs": s["runs"],
        "workers": n_workers,
        "wall_s": wall,
        "cluster_start_s": t_start,
        "serial_one_speed_s": t_chunk,
        "serial_estimate_s": serial,
        "wall_over_serial": wall / serial,
        "success": s["success"],
        "success_fraction": s["success_fraction"],
        "fell": s["fell"],
        "status": s["status"],
        "mean_saturated_fraction": s["mean_saturated_fraction"],
        "max_peak_flywheel_rate": s["max_peak_flywheel_rate"],
        "grid": g,
    }


def _markdown(result: dict[str, Any]) -> str:
    lines = ["# Lane-change study and actuator columns", "", f"machine: {result['machine']['machine']}, "
             f"{result['machine']['cores']} cores, commit {result['machine']['commit'][:10]}", ""]  # fmt: skip
    if "lane_change" in result:
        lc = result["lane_change"]
        lines += [
            "| lane change (local cluster) | value |",
            "| --- | --- |",
            f"| runs | {lc['runs']} on {lc['workers']} workers |",
            f"| wall time | {lc['wall_s']:.1f} s (cluster start {lc['cluster_start_s']:.1f} s apart) |",
            f"| serial baseline (one speed x {len(lc['grid']['speeds'])}) | {lc['serial_estimate_s']:.1f} s |",
            f"| wall / serial | {lc['wall_over_serial']:.2f} |",
            f"| pass every gate | {lc['success']} ({100 * lc['success_fraction']:.1f} %) |",
            f"| fell | {lc['fell']} |",
            "",
        ]
    ao = result["actuator_overhead"]
    lines += [
        "| actuator columns (basin chunk, 1 thread) | value |",
        "| --- | --- |",
        f"| runs | {ao['runs']} x 20 s |",
        f"| evaluate | {ao['evaluate_s']:.2f} s |",
        f"| simulate_batch alone | {ao['batch_s']:.2f} s |",
        f"| actuator_row on those runs | {ao['actuator_columns_s']:.3f} s |",
        f"| actuator share of evaluate | {100 * ao['actuator_share_of_evaluate']:.1f} % |",
        "",
    ]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--workers", type=int, default=None, help="local cluster workers (default: cores)")
    ap.add_argument("--skip-study", action="store_true", help="only the actuator-column overhead")
    ap.add_argument("--runs", type=int, default=200, help="runs of the basin chunk")
    args = ap.parse_args()
    result: dict[str, Any] = {"machine": _machine()}
    result["actuator_overhead"] = ao = actuator_overhead(args.runs)
    print(
        f"basin chunk of {ao['runs']} runs: evaluate {ao['evaluate_s']:.2f} s, batch {ao['batch_s']:.2f} s, "
        f"actuator columns {ao['actuator_columns_s']:.3f} s ({100 * ao['actuator_share_of_evaluate']:.1f} %)"
    )
    if not args.skip_study:
        result["lane_change"] = lc = lane_change(args.workers)
        print(
            f"lane change: {lc['runs']} runs on {lc['workers']} workers in {lc['wall_s']:.1f} s "
            f"(serial baseline {lc['serial_estimate_s']:.1f} s, ratio {lc['wall_over_serial']:.2f}); "
            f"{lc['success']} pass every gate, {lc['fell']} fell"
        )
    RESULTS.mkdir(parents=True, exist_ok=True)
    out = RESULTS / "lane_change_sweep.json"
    out.write_text(json.dumps(result, indent=2) + "\n")
    (RESULTS / "lane_change_sweep.md").write_text(_markdown(result) + "\n")
    print(f"written {out}")


if __name__ == "__main__":
    main()
