"""Cost of the compiled path follower: a 20 s lane change against a 20 s PD run, and a Dask sweep.

* one 20 s run of the scaled ISO 3888-1 lane change with
  :class:`appell.control.PathFollower` (RK4, dt = 1e-3, warm: compiled and designed
  beforehand), beside one 20 s run of the PD law (72) from Table 3 set 2 (target: the path
  follower costs no more than 1.5x the PD run; reported, not asserted); best of ``--repeat``;
* the run with the input held over each 1 ms step (``hold_input=True``, as a digital
  controller at 1 kHz; the law is called once a step), the default law evaluated at every
  RK4 stage (``hold_input=False``, a continuous-time law), and the brute-force window
  projection (``projection="window"``, the reference the O(1) projection reproduces); the
  cost per control call above the PD law's (the continuous law is called four times a
  step: the first stage reuses the saved sample's input);
* one task of the lane-change study: its batch (20 runs over torque limit x offset at
  4 m/s, samples every 10 steps) on the lane kernels (which save the samples in the kernel)
  and on the per-run kernels, CPU time, and the study's rows both ways;
* ``--sweep N``: a lane-change sweep of about N runs over (speed, torque limit, offset) on a
  local Dask cluster (:func:`appell.sweep.lane_change.lane_change_sweep`), wall time and
  success fraction.

Run from the repository root::

    PYTHONPATH=src python3 benchmarks/bench_pathfollow.py              # the 1.5x check only
    PYTHONPATH=src python3 benchmarks/bench_pathfollow.py --sweep 1000 # and the 1,000-run sweep

Results: ``benchmarks/results/pathfollow.json`` (a run without ``--sweep`` keeps the sweep
section of the previous results, with the commit it was measured at).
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
from _machine import ROOT


def _best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return min(times)


def _best_cpu(fn, repeat: int) -> float:
    """Best process CPU time (less sensitive than the wall clock on a shared machine)."""
    times = []
    for _ in range(repeat):
        t = time.process_time()
        fn()
        times.append(time.process_time() - t)
    return min(times)


def _study_chunk(model, repeat: int) -> dict:
    """The batch of one lane-change study task, on the lanes and per run, and its rows both ways."""
    from appell.control.pathfollow import PathFollower, start_state
    from appell.maneuver import route
    from appell.simulate import simulate_batch
    from appell.sweep.lane_change import lane_change_chunk

    speed, limits, offsets, save_every = 4.0, np.linspace(1.0, 8.0, 5), np.linspace(-0.05, 0.05, 4), 10
    rt = route("iso_lane_change", cruise=speed)
    ctrl = PathFollower(rt.path, rt.speed).bind(model)
    pairs = [(float(L), float(o)) for L in limits for o in offsets]
    X0 = np.stack([start_state(model, rt.path, rt.speed.v_start, lateral=o) for _, o in pairs])
    G = np.array([[L] * model.n_inputs for L, _ in pairs])
    t_final = math.ceil((rt.speed.duration + 2.0) / (1e-3 * save_every)) * 1e-3 * save_every

    def batch(lanes: bool):
        return simulate_batch(
            model, X0, t_final, 1e-3, controller=ctrl, gains=G, save="all", save_every=save_every,
            memory_limit=math.inf, lanes=lanes,
        )  # fmt: skip

    cpu = {}
    for key, lanes in (("lanes", True), ("per_run", False)):
        batch(lanes)  # warm-up (compile)
        cpu[key] = _best_cpu(lambda lanes=lanes: batch(lanes), max(1, repeat // 2))
    chunk = ("unicycle", speed, limits.tolist(), offsets.tolist(), 1e-3, save_every, None)
    a, b = lane_change_chunk(*chunk), lane_change_chunk(*chunk, lanes=False)
    worst, same = 0.0, True
    for ra, rb in zip(a, b):
        for k, v in rb.items():
            if isinstance(v, float) and not isinstance(v, bool):
                worst = max(worst, abs(ra[k] - v) / max(1.0, abs(v)))
            else:
                same = same and ra[k] == v
    return {
        "runs": len(pairs),
        "speed": speed,
        "save_every": save_every,
        "cpu_s": cpu,
        "rows_max_rel": worst,
        "rows_identical": same,
        "fell": sum(r["status"] == "fell" for r in b),
    }


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--sweep", type=int, default=0, help="also a lane-change sweep of about N runs (0: skip)")
    ap.add_argument("--workers", type=int, default=None)
    args = ap.parse_args()

    from appell.control import PD
    from appell.control.pathfollow import PathFollower, start_state
    from appell.maneuver import route
    from appell.models.unicycle import Unicycle
    from appell.simulate import simulate

    model = Unicycle()
    rt = route("iso_lane_change")
    t0 = time.perf_counter()
    ctrl = PathFollower(rt.path, rt.speed, torque_limit=5.0, flywheel_rate_limit=300.0, hold_input=True).bind(model)
    design = time.perf_counter() - t0
    x_path = start_state(model, rt.path, rt.speed.v_start)
    x_pd = model.initial_state(speed=5.0, theta=math.radians(8), gamma=math.radians(8), psi=math.radians(8))
    pd = PD().bind(model)
    ref = PathFollower(rt.path, rt.speed, torque_limit=5.0, flywheel_rate_limit=300.0, projection="window")
    ref = ref.bind(model)
    cont = PathFollower(rt.path, rt.speed, torque_limit=5.0, flywheel_rate_limit=300.0)  # the default
    cont = cont.bind(model)
    sol = simulate(model, x_path, 20.0, 1e-3, controller=ctrl)  # warm-up (compile)
    sol_ref = simulate(model, x_path, 20.0, 1e-3, controller=ref)
    sol_cont = simulate(model, x_path, 20.0, 1e-3, controller=cont)
    simulate(model, x_pd, 20.0, 1e-3, controller=pd)
    runs = {
        "path": lambda: simulate(model, x_path, 20.0, 1e-3, controller=ctrl),
        "continuous": lambda: simulate(model, x_path, 20.0, 1e-3, controller=cont),
        "window": lambda: simulate(model, x_path, 20.0, 1e-3, controller=ref),
        "pd": lambda: simulate(model, x_pd, 20.0, 1e-3, controller=pd),
    }
    wall = {k: _best(f, args.repeat) for k, f in runs.items()}
    cpu = {k: _best_cpu(f, args.repeat) for k, f in runs.items()}
    # a lane-change batch (16 runs, offsets +-5 cm, final states): on the lanes and per run
    from appell.simulate import simulate_batch

    X_batch = np.stack([start_state(model, rt.path, rt.speed.v_start, lateral=o) for o in np.linspace(-0.05, 0.05, 16)])
    batch_runs = {
        "batch_lanes": lambda: simulate_batch(model, X_batch, 20.0, 1e-3, controller=cont, lanes=True),
        "batch_per_run": lambda: simulate_batch(model, X_batch, 20.0, 1e-3, controller=cont, lanes=False),
    }
    got_batch = {k: f() for k, f in batch_runs.items()}  # warm-up (compile) and the agreement
    batch_cpu = {k: _best_cpu(f, max(1, args.repeat // 2)) for k, f in batch_runs.items()}
    study = _study_chunk(model, args.repeat)
    t_path, t_pd = wall["path"], wall["pd"]
    calls = 4 * 20000  # the continuous law: four RK4 stages a step
    result = {
        "machine": platform.platform(),
        "python": sys.version.split()[0],
        "commit": subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=ROOT).stdout.strip(),
        "design_s": design,
        "path_20s_run_s": t_path,
        "pd_20s_run_s": t_pd,
        "ratio": t_path / t_pd,
        "target_ratio": 1.5,
        "path_status": sol.status,
        "window_20s_run_s": wall["window"],
        "window_ratio": wall["window"] / t_pd,
        "cpu_s": cpu,
        "cpu_ratio": cpu["path"] / cpu["pd"],
        "continuous_20s_run_s": wall["continuous"],
        "continuous_ratio": wall["continuous"] / t_pd,
        "continuous_status": sol_cont.status,
        "held_minus_continuous_max_abs": float(np.max(np.abs(sol.x[:, :3] - sol_cont.x[:, :3]))),
        "extra_ns_per_call": 1e9 * (wall["continuous"] - t_pd) / calls,
        "fast_equals_window_run": bool(np.max(np.abs(sol_cont.x - sol_ref.x)) <= 1e-9),
        "batch_16_cpu_s": batch_cpu,
        "batch_lanes_vs_per_run_max_abs": float(
            np.max(np.abs(got_batch["batch_lanes"].x_final - got_batch["batch_per_run"].x_final))
        ),
        "batch_kernels": {k: r.meta["kernel"] for k, r in got_batch.items()},
        "study_chunk": study,
    }
    print(f"design (trims, LQR tables): {design:.2f} s")
    print(
        f"20 s lane change, path follower: {t_path * 1e3:.1f} ms; 20 s PD run: {t_pd * 1e3:.1f} ms; "
        f"ratio {t_path / t_pd:.2f} (target <= 1.5; CPU time {result['cpu_ratio']:.2f})"
    )
    print(
        f"brute-force window projection: {wall['window'] * 1e3:.1f} ms (ratio {wall['window'] / t_pd:.2f}); "
        f"continuous law: {wall['continuous'] * 1e3:.1f} ms (ratio {wall['continuous'] / t_pd:.2f}), "
        f"{result['extra_ns_per_call']:.0f} ns per control call above PD"
    )
    if args.sweep:
        from appell.sweep.lane_change import lane_change_sweep

        n_side = max(2, round(args.sweep ** (1 / 3)))
        speeds = np.linspace(2.0, 4.5, n_side)
        limits = np.linspace(1.0, 8.0, n_side)
        offsets = np.linspace(-0.05, 0.05, max(1, args.sweep // (n_side * n_side)))
        t = time.perf_counter()
        with tempfile.TemporaryDirectory() as tmp:
            from appell.sweep import local_cluster

            with local_cluster(args.workers) as cluster:
                t_start = time.perf_counter() - t
                t = time.perf_counter()
                df = lane_change_sweep(tmp, speeds, limits, offsets, scheduler=cluster.scheduler_address)
                sweep_wall = time.perf_counter() - t
                out_fig = ROOT / "benchmarks" / "results" / "lane_change_sweep.png"
                (Path(tmp) / "lane_change.png").replace(out_fig)
        result["sweep"] = {
            "commit": result["commit"],
            "runs": len(df),
            "wall_s": sweep_wall,
            "cluster_start_s": t_start,
            "success_fraction": float(df["success"].mean()),
            "status": {str(k): int(v) for k, v in df["status"].value_counts().items()},
            "speeds": speeds.tolist(),
            "torque_limits": limits.tolist(),
            "offsets": offsets.tolist(),
        }
        print(
            f"sweep: {len(df)} runs in {sweep_wall:.1f} s (cluster start {t_start:.1f} s), "
            f"success {100 * df['success'].mean():.1f} %"
        )
    out = ROOT / "benchmarks" / "results" / "pathfollow.json"
    if not args.sweep and out.exists():  # keep the last sweep, with the commit it was measured at
        old = json.loads(out.read_text())
        if "sweep" in old:
            result["sweep"] = {**old["sweep"], "commit": old["sweep"].get("commit", old.get("commit"))}
    out.write_text(json.dumps(result, indent=2) + "\n")
    md = [
        "# Path follower cost (benchmarks/bench_pathfollow.py)",
        "",
        f"commit {result['commit'][:10]}, {result['machine']}, Python {result['python']}; best of {args.repeat}",
        "",
        "| 20 s run (RK4, dt = 1e-3) | wall (ms) | CPU (ms) | / PD (wall) | / PD (CPU) |",
        "|---|---|---|---|---|",
    ]
    labels = (
        ("pd", "PD law (72)"),
        ("path", "PathFollower, hold_input=True (input held over each step, 1 kHz)"),
        ("continuous", "PathFollower, default (law at every stage)"),
        ("window", "PathFollower, window search"),
    )
    for key, label in labels:
        md.append(
            f"| {label} | {wall[key] * 1e3:.1f} | {cpu[key] * 1e3:.1f} | {wall[key] / t_pd:.2f} | "
            f"{cpu[key] / cpu['pd']:.2f} |"
        )
    md += ["", f"target: PathFollower / PD <= 1.5; above PD: {result['extra_ns_per_call']:.0f} ns per control call", ""]
    md += [
        "| 16 lane-change runs x 20 s, default law, final states | CPU (ms) | / per run |",
        "|---|---|---|",
        f"| per-run kernels | {batch_cpu['batch_per_run'] * 1e3:.1f} | 1.00 |",
        f"| lane kernels (the follower's scalar kernel lane by lane) | {batch_cpu['batch_lanes'] * 1e3:.1f} | "
        f"{batch_cpu['batch_lanes'] / batch_cpu['batch_per_run']:.2f} |",
        "",
        f"lanes vs per run: max |x_final difference| {result['batch_lanes_vs_per_run_max_abs']:.1e}",
        "",
        f"| lane-change study chunk ({study['runs']} runs at {study['speed']:g} m/s, samples every "
        f"{study['save_every']} steps, save='all') | CPU (ms) | / per run |",
        "|---|---|---|",
        f"| per-run kernels | {study['cpu_s']['per_run'] * 1e3:.1f} | 1.00 |",
        f"| lane kernels (saving in the kernel) | {study['cpu_s']['lanes'] * 1e3:.1f} | "
        f"{study['cpu_s']['lanes'] / study['cpu_s']['per_run']:.2f} |",
        "",
        f"the study's rows (lane_change_chunk) on the lanes vs per run: largest relative difference "
        f"{study['rows_max_rel']:.1e}, statuses and gates identical: {study['rows_identical']}",
        "",
    ]
    out.with_suffix(".md").write_text("\n".join(md))
    print(f"written {out} (and .md)")


if __name__ == "__main__":
    main()
