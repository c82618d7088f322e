"""Throughput of the JAX backend beside the numba batch, measured in the same run.

Runs around Table 3 set 2 (the unicycle of the seed paper, Table 2 parameters, v* = 5 m/s,
PD gains (72); theta0, gamma0, psi0 drawn in +-8 deg), fixed-step RK4 at dt = 1e-3, final
states only. For each batch size N:

* ``simulate_batch(..., method="rk4", save="final")`` — the numba kernels, all cores
  (the baseline: every ratio is to it, measured in this process run);
* ``simulate_batch_jax(..., exact=True)`` — JAX, compiled without fused multiply-adds (the
  expressions' arithmetic as written);
* ``simulate_batch_jax(..., exact=False)`` — JAX as XLA compiles it by default, fusing
  multiply-adds as the numba kernels do (the agreement of both with numba is recorded);
* on every GPU JAX sees (none on a CPU-only machine; the entry then says so), the same runs
  on that device.

Batch sizes N = 1, 16, 128, 1,024, 10,000 (and 100,000 with ``--huge``: numba and JAX
fused only, timed once after the first call). Each row also gives nanoseconds per RK4 step (wall and process CPU time),
the per-core efficiency against the single-run kernel (``solver_core`` alone, measured in
this run: its ns/step over the row's CPU ns/step), and the process's peak RSS after the row.

The time of a JAX entry is its steady state (best of ``--repeat`` calls after the first);
the first call's extra time (tracing and XLA compilation, per batch size) is reported
apart. Run ``PYTHONPATH=src python3 benchmarks/bench_jax.py`` (``--quick``: smaller
batches). Writes ``benchmarks/results/jax.json`` and ``jax.md``. Nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import subprocess
import time
from typing import Any

import numpy as np
from _machine import RESULTS, ROOT, cpu_name
from bench_throughput import single_run_kernel

from appell.models.unicycle import Unicycle
from appell.simulate import simulate_batch
from appell.simulate.jax_backend import jax_devices, simulate_batch_jax

DT = 1e-3


def _machine() -> dict[str, Any]:
    cpu = cpu_name()
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    except OSError:
        commit = ""
    import jax
    import numba

    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "load_average": list(os.getloadavg()) if hasattr(os, "getloadavg") else None,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "numba_threads": numba.get_num_threads(),
        "jax": jax.__version__,
        "jax_devices": jax_devices(),
        "commit": commit,
    }


def _runs(model: Unicycle, n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    angles = np.radians(rng.uniform(-8.0, 8.0, size=(n, 3)))
    return np.stack([model.initial_state(speed=5.0, theta=a, gamma=b, psi=c) for a, b, c in angles])


def _timed(fn: Any, repeat: int) -> tuple[float, float, Any, float]:
    """(first call, best of the next ``repeat``, last result, process CPU time of the best call)."""
    t0 = time.perf_counter()
    out = fn()
    first = time.perf_counter() - t0
    best, best_cpu = math.inf, math.inf
    for _ in range(repeat):
        c0 = time.process_time()
        t0 = time.perf_counter()
        out = fn()
        wall = time.perf_counter() - t0
        if wall < best:
            best, best_cpu = wall, time.process_time() - c0
    return first, best, out, best_cpu


def _agreement(ref: Any, got: Any) -> dict[str, Any]:
    err = np.abs(ref.x_final - got.x_final) / np.maximum(1.0, np.abs(ref.x_final))
    return {
        "max_rel_diff_x_final": float(np.max(err)),
        "bitwise_equal_fraction": float(np.mean(ref.x_final == got.x_final)),
        "same_status": bool(np.array_equal(ref.status_code, got.status_code)),
    }


def _follower_runs(model: Unicycle, follower: Any, n: int, seed: int = 0) -> np.ndarray:
    """``n`` starts on the ISO lane change: its start trim, lean and heading off by up to 1 deg."""
    from appell.control.pathfollow import start_state

    x0 = start_state(model, follower.path, float(follower.speed.v[0]))
    rng = np.random.default_rng(seed)
    X0 = np.tile(x0, (n, 1))
    for name in ("theta", "psi"):
        X0[:, model.state_names.index(name)] += np.radians(rng.uniform(-1.0, 1.0, n))
    return X0


def _controller_rows(
    model: Unicycle, t_final: float, repeat: int, steps: int, sizes: tuple[int, ...] = (16, 1024)
) -> list[dict[str, Any]]:
    """Rows of the branching controllers: numba batch vs JAX (fused), agreement recorded."""
    from appell.control import PD, Sampled
    from appell.control.limits import Saturated
    from appell.control.pathfollow import PathFollower
    from appell.maneuver import route

    saturated = Saturated(PD(), torque_limit=1.5, flywheel_rate_limit=20.0)
    rt = route("iso_lane_change")
    follower = PathFollower(rt.path, rt.speed, torque_limit=5.0).bind(model)
    laws = [
        ("Saturated(PD)", saturated, _runs),
        ("Sampled(PD, 500 Hz, 1 late)", Sampled(PD(), rate_hz=500.0, delay_samples=1), _runs),
        ("Sampled(Saturated(PD), 500 Hz)", Sampled(saturated, rate_hz=500.0), _runs),
        ("PathFollower (ISO lane change)", follower, lambda m, n: _follower_runs(m, follower, n)),
    ]
    rows: list[dict[str, Any]] = []
    for name, law, starts in laws:
        for n in sizes:
            X0 = starts(model, n)
            _, t_nb, ref, _ = _timed(
                lambda X0=X0, law=law: simulate_batch(model, X0, t_final, DT, controller=law), repeat
            )
            first, best, got, _ = _timed(
                lambda X0=X0, law=law: simulate_batch_jax(model, X0, t_final=t_final, dt=DT, controller=law), repeat
            )
            for label, t, res, extra in (
                ("numba (all cores)", t_nb, ref, None),
                ("jax cpu, fused", best, got, first - best),
            ):
                row = {
                    "batch": n,
                    "controller": name,
                    "backend": label,
                    "seconds": t,
                    "runs_per_s": n / t,
                    "ratio_to_numba": t / t_nb,
                    "first_call_extra_s": extra,
                    "ns_per_step": t / (n * steps) * 1e9,
                }
                if res is not ref:
                    row.update(_agreement(ref, res))
                rows.append(row)
    return rows


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run the benchmark; print a table; write ``jax.json`` and ``jax.md``."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="batches of 16 and 128 runs")
    ap.add_argument("--t-final", type=float, default=1.0, help="duration of each run (s), default 1")
    ap.add_argument("--repeat", type=int, default=2, help="timed calls after the first, default 2")
    ap.add_argument("--huge", action="store_true", help="also N = 100,000 (timed once after the first call)")
    ap.add_argument(
        "--controllers-only",
        action="store_true",
        help="only the controller rows (Saturated, Sampled, the path follower); keep the PD rows of the last results",
    )
    ap.add_argument(
        "--controller-sizes",
        default="16,1024",
        help="batch sizes of the controller rows, comma-separated (default 16,1024)",
    )
    args = ap.parse_args(argv)
    import jax

    sizes = [16, 128] if args.quick else [1, 16, 128, 1024, 10_000]
    if args.huge:
        sizes.append(100_000)
    model = Unicycle()
    machine = _machine()
    steps = round(args.t_final / DT)
    simulate_batch(model, _runs(model, 2), t_final=0.01, dt=DT)  # numba kernels loaded
    simulate_batch(model, _runs(model, 16), t_final=0.01, dt=DT)  # and the lane kernels
    single = {} if args.controllers_only else single_run_kernel(args.t_final, 20)
    rows: list[dict[str, Any]] = []
    gpus = [d for d in jax.devices() if d.platform == "gpu"]
    cpu = jax.devices("cpu")[0]
    for n in [] if args.controllers_only else sizes:
        X0 = _runs(model, n)
        repeat = args.repeat if n <= 10_000 else 1
        _, t_nb, ref, c_nb = _timed(lambda X0=X0: simulate_batch(model, X0, args.t_final, DT), repeat)
        entries = [("numba (all cores)", None, t_nb, ref, None, c_nb)]
        variants = [("jax cpu, exact", True, cpu), ("jax cpu, fused", False, cpu)]
        if n > 10_000:  # the default (fused) only: exact takes ~3x as long, and its rows to 10,000 show the ratio
            variants = variants[1:]
        for label, exact, device in variants + [
            (f"jax {d.platform} {getattr(d, 'device_kind', '')}, fused", False, d) for d in gpus
        ]:
            first, best, got, cpu_s = _timed(
                lambda X0=X0, exact=exact, device=device: simulate_batch_jax(
                    model, X0, t_final=args.t_final, dt=DT, exact=exact, device=device
                ),
                repeat,
            )
            entries.append((label, first - best, best, got, exact, cpu_s))
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        for label, compile_s, t, got, _, cpu_s in entries:
            cpu_ns = cpu_s / (n * steps) * 1e9
            row = {
                "batch": n,
                "backend": label,
                "seconds": t,
                "runs_per_s": n / t,
                "steps_per_s": n * steps / t,
                "ratio_to_numba": t / t_nb,
                "first_call_extra_s": compile_s,
                "ns_per_step": t / (n * steps) * 1e9,
                "cpu_ns_per_step": cpu_ns,
                "per_core_vs_single_run": single["ns_per_step"] / cpu_ns,
                "peak_rss_mb": rss,
            }
            if got is not ref:
                row.update(_agreement(ref, got))
            rows.append(row)
    if args.controllers_only:  # the PD rows of the last full run, as measured then
        last = json.loads((RESULTS / "jax.json").read_text())
        rows, single, machine_pd = last["rows"], last["single_run_kernel"], last["machine"]
    else:
        machine_pd = machine
    controller_sizes = tuple(int(v) for v in args.controller_sizes.split(","))
    controller_rows = _controller_rows(model, args.t_final, args.repeat, steps, controller_sizes)
    result = {
        "benchmark": "jax",
        "run": f"unicycle, Table 3 set 2 +-8 deg random angles, PD gains (72), RK4 dt={DT}, t_final={args.t_final} s",
        "steps_per_run": steps,
        "machine": machine,
        "gpu": [{"platform": d.platform, "kind": getattr(d, "device_kind", "")} for d in gpus] or None,
        "gpu_note": None if gpus else "no GPU visible to JAX on this machine: no GPU figure",
        "single_run_kernel": single,
        "rows": rows,
        "pd_rows_machine": machine_pd,
        "controller_rows": controller_rows,
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "jax.json").write_text(json.dumps(result, indent=2) + "\n")
    lines = [
        "# appell JAX backend benchmark",
        "",
        f"Run: {result['run']}. Machine: {machine['cpu']}, {machine['cores']} cores (load average at start "
        f"{', '.join(f'{v:.2f}' for v in machine['load_average'] or [])}; the machine may be shared), "
        f"jax {machine['jax']}, numba {machine['numba']} ({machine['numba_threads']} threads). "
        f"GPU: {result['gpu'] or result['gpu_note']}.",
        "Regenerate with `PYTHONPATH=src python3 benchmarks/bench_jax.py` (`--huge`: also 100,000 runs).",
        "",
        f"Single-run kernel (`solver_core` alone, this run): {single['ns_per_step']:.0f} ns per RK4 step. "
        "ns/step = wall / steps of the batch; CPU ns/step = process CPU time / steps (all threads); "
        "per core vs single run = single-run ns/step / CPU ns/step (above 1: a core does more steps per "
        "second in the batch than alone); peak RSS: the process's, after the row.",
        "",
        "| batch | backend | runs/s | time (s) | ratio to numba | first call +s | ns/step | CPU ns/step "
        "| per core vs single run | peak RSS (MB) | max rel. diff | bitwise equal |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        diff = f"{r['max_rel_diff_x_final']:.2g}" if "max_rel_diff_x_final" in r else "—"
        same = f"{r['bitwise_equal_fraction']:.0%}" if "bitwise_equal_fraction" in r else "—"
        extra = f"{r['first_call_extra_s']:.1f}" if r["first_call_extra_s"] is not None else "—"
        lines.append(
            f"| {r['batch']} | {r['backend']} | {r['runs_per_s']:.1f} | {r['seconds']:.3f} | "
            f"{r['ratio_to_numba']:.2f} | {extra} | {r['ns_per_step']:.0f} | {r['cpu_ns_per_step']:.0f} | "
            f"{r['per_core_vs_single_run']:.2f}x | {r['peak_rss_mb']:.0f} | {diff} | {same} |"
        )
    lines += [
        "",
        "## Branching controllers (issue #27 item 5)",
        "",
        "The same runs closed by `Saturated(PD(), torque_limit=1.5, flywheel_rate_limit=20)` (its clips and "
        "flywheel blocking as selects on JAX; the offset of its limits a trace-time constant), by `Sampled` "
        "around PD and around that `Saturated` (the sample counter, held command and delay line carried per "
        "run through the scan), and the path follower on the ISO lane change (`PathFollower(torque_limit=5)`, "
        "the lean and heading of its start trim off by up to 1 deg; its loops on run-time values as "
        "`lax.while_loop`). `Sampled` with an estimator stays refused by the JAX backend (see "
        "docs/failure-modes.md). Controller rows measured at batch sizes "
        f"{', '.join(str(n) for n in controller_sizes)}"
        + (" (the PD rows above are those of the last full run, on its machine)." if args.controllers_only else "."),
        "",
        "| batch | controller | backend | runs/s | time (s) | ratio to numba | first call +s | ns/step "
        "| max rel. diff | bitwise equal |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in controller_rows:
        diff = f"{r['max_rel_diff_x_final']:.2g}" if "max_rel_diff_x_final" in r else "—"
        same = f"{r['bitwise_equal_fraction']:.0%}" if "bitwise_equal_fraction" in r else "—"
        extra = f"{r['first_call_extra_s']:.1f}" if r["first_call_extra_s"] is not None else "—"
        lines.append(
            f"| {r['batch']} | {r['controller']} | {r['backend']} | {r['runs_per_s']:.1f} | {r['seconds']:.3f} | "
            f"{r['ratio_to_numba']:.2f} | {extra} | {r['ns_per_step']:.0f} | {diff} | {same} |"
        )
    text = "\n".join(lines) + "\n"
    (RESULTS / "jax.md").write_text(text)
    print(text)
    return result


if __name__ == "__main__":
    main()
