"""Batch throughput: runs per second against batch size, per-run kernel vs lane kernel.

The run of every batch: the unicycle with Table 2 parameters at v* = 5 m/s, initial tilt,
pitch and yaw uniform in +-8 deg (eq. 73), the PD law with the gains (72), 20 s at
dt = 1e-3 with RK4, final states only (``save="final"``). For each batch size
N = 1, 10, 100, 1,000, 10,000 (100,000 with ``--huge``) and each path

* ``per-run`` — :func:`appell.simulate.simulate_batch` with ``lanes=False``: one
  ``solver_core`` per run, runs spread over numba's threads;
* ``lanes`` — the default path: blocks of ``LANES`` runs on the lane kernels
  (:mod:`appell.simulate.jit.lanes`), every expression evaluated for the block in SIMD
  registers, threads across blocks;

a fresh subprocess (so that its peak RSS is the batch's) loads the compiled kernels, runs
the batch once and reports the wall time. Derived: runs per second, nanoseconds per RK4
step per core (``wall * threads / steps``), and the per-core efficiency against the
single-run kernel (``solver_core`` called directly, no metrics, measured in this process
in the same run): ``single-run ns/step / batch ns/step/core`` (above 1: a core does more
steps per second in the batch than alone). The machine code of the lane rhs is inspected
for packed-double (SIMD) instructions.

Run ``PYTHONPATH=src python3 benchmarks/bench_throughput.py`` (``--quick``: N <= 1,000 and
2 s runs; ``--huge``: add N = 100,000; ``--baseline-src OTHER/src``: the batches of 1,000 runs and
more also run from another checkout, interleaved, and the CPU ratios reported). Writes
``benchmarks/results/throughput.json`` and ``throughput.md``. The targets (issue 15: <= 150 ns
per step per core, at least 2x the single-run kernel per core, peak memory < 1 GB for 10,000
runs) are reported, not asserted.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
from _machine import RESULTS, SRC, cpu_name

CHILD = r"""
import json, math, resource, sys, time
import numpy as np
from appell.models.unicycle import Unicycle
from appell.simulate import simulate_batch
N = int(sys.argv[1]); t_final = float(sys.argv[2]); lanes = sys.argv[3] == "lanes"
model = Unicycle()
rng = np.random.default_rng(2024)
deg = math.pi / 180
X0 = np.repeat(model.initial_state(5.0)[None], N, axis=0)
X0[:, 6:9] = rng.uniform(-8 * deg, 8 * deg, size=(N, 3))
simulate_batch(model, X0[:9], 0.01, 1e-3, lanes=lanes)  # load the compiled kernels (disk cache)
t0 = time.perf_counter()
c0 = time.process_time()
res = simulate_batch(model, X0, t_final, 1e-3, lanes=lanes)
cpu = time.process_time() - c0
wall = time.perf_counter() - t0
print(json.dumps({"n_runs": N, "wall": wall, "cpu": cpu, "steps": int(res.n_steps.sum()),
                  "threads": res.meta["threads"], "kernel": res.meta["kernel"], "counts": res.counts(),
                  "maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def child(n_runs: int, t_final: float, path: str, src: Path = SRC) -> dict[str, Any]:
    env = dict(os.environ, PYTHONPATH=str(src))
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, str(n_runs), str(t_final), path],
        capture_output=True,
        text=True,
        env=env,
        check=True,
    )
    return json.loads(proc.stdout.strip().splitlines()[-1])


def single_run_kernel(t_final: float, repeats: int) -> dict[str, Any]:
    """Best time of the per-run RK4 kernel alone (``solver_core``, no saving, no metrics)."""
    from appell.control import PD
    from appell.models.unicycle import Unicycle
    from appell.simulate import RK4, FallEvent
    from appell.simulate.jit.module import call
    from appell.simulate.runner import run_module_of
    from appell.simulate.saving import fixed_steps

    model = Unicycle()
    pd = PD().bind(model)
    mod = run_module_of(model, RK4(), pd)
    n, m = model.n_states, model.n_inputs
    x0 = model.initial_state(5.0, 8 * math.pi / 180, 8 * math.pi / 180, 8 * math.pi / 180)
    steps = fixed_steps(t_final, 1e-3)
    args = (
        x0, model.p, pd.kernel().gains, t_final, 1e-3, np.zeros(1), 1, np.array([float(steps)]),
        FallEvent.from_model(model).indices, math.radians(80), False, np.empty(1), np.empty((1, n)),
        np.empty((1, m)), np.empty(n), np.empty(m), np.empty(n), np.zeros(5, np.int64), np.zeros(4),
        np.zeros(n + m), False,
    )  # fmt: skip
    call(mod, "solver_core", *args)
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        mod.solver_core(*args)
        best = min(best, time.perf_counter() - t0)
    return {"wall": best, "steps": steps, "ns_per_step": best / steps * 1e9}


def simd_report() -> dict[str, Any]:
    """Packed- and scalar-double instruction counts of the lane rhs and the scalar rhs."""
    import numba

    from appell.control import PD
    from appell.models.unicycle import Unicycle
    from appell.simulate import RK4
    from appell.simulate.jit.lanes import LANES
    from appell.simulate.jit.module import model_module
    from appell.simulate.runner import lane_module_of

    model = Unicycle()
    lanes = lane_module_of(model, RK4(), PD().bind(model))
    out: dict[str, Any] = {"lanes": LANES, "cpu_name": numba.config.CPU_NAME or "host"}
    lane_fn = numba.njit(error_model="numpy")(lanes.rhs_lanes_s.py_func)
    lane_fn(np.zeros(lanes.N_ROWS * LANES))
    base = model_module(model)
    scalar_fn = numba.njit(error_model="numpy")(base.rhs.py_func)
    n = model.n_states
    scalar_fn(np.zeros(n), np.zeros(model.n_inputs), model.p, np.empty(n))
    for name, fn in (("rhs_lanes_s", lane_fn), ("rhs (scalar)", scalar_fn)):
        asm = next(iter(fn.inspect_asm().values()))
        out[name] = {
            "packed_double_ymm": len(re.findall(r"^\s+v\w+pd\s[^\n]*ymm", asm, re.M)),
            "packed_double_zmm": len(re.findall(r"^\s+v\w+pd\s[^\n]*zmm", asm, re.M)),
            "packed_double_xmm": len(re.findall(r"^\s+v\w+pd\s[^\n]*xmm", asm, re.M)),
            "scalar_double": len(re.findall(r"^\s+v\w+sd\s", asm, re.M)),
            "calls": len(re.findall(r"^\s+call", asm, re.M)),
        }
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="N <= 1,000 and 2 s runs")
    ap.add_argument("--huge", action="store_true", help="also N = 100,000")
    ap.add_argument("--render", action="store_true", help="only rewrite throughput.md from throughput.json")
    ap.add_argument(
        "--baseline-src",
        type=Path,
        default=None,
        help="another checkout's src/: its N = 1,000 and 10,000 batches measured beside ours (CPU ratios)",
    )
    args = ap.parse_args(argv)
    if args.render:
        result = json.loads((RESULTS / "throughput.json").read_text())
        for r in result["batches"]:
            r["cores"] = _cores(r, r["n_runs"], r["path"])
            r["ns_per_step_core"] = r["wall"] * r["cores"] / r["steps"] * 1e9
            r["efficiency_vs_single_run"] = result["single_run_kernel"]["best_ns_per_step"] / r["ns_per_step_core"]
        _targets(result)
        (RESULTS / "throughput.json").write_text(json.dumps(result, indent=2, default=float) + "\n")
        (RESULTS / "throughput.md").write_text(markdown(result))
        print((RESULTS / "throughput.md").read_text())
        return 0
    t_final = 2.0 if args.quick else 20.0
    sizes = [1, 10, 100, 1000] if args.quick else [1, 10, 100, 1000, 10_000]
    if args.huge:
        sizes.append(100_000)
    started = time.perf_counter()
    load0 = os.getloadavg()
    single = single_run_kernel(t_final, 5)
    print(f"[throughput] single-run kernel: {single['ns_per_step']:.0f} ns/step")
    rows: list[dict[str, Any]] = []
    for n_runs in sizes:
        for path in ("per-run", "lanes"):
            r = child(n_runs, t_final, path)
            r["path"] = path
            r["runs_per_s"] = n_runs / r["wall"]
            r["cores"] = _cores(r, n_runs, path)
            r["ns_per_step_core"] = r["wall"] * r["cores"] / r["steps"] * 1e9
            r["cpu_ns_per_step"] = r["cpu"] / r["steps"] * 1e9
            r["efficiency_vs_single_run"] = single["ns_per_step"] / r["ns_per_step_core"]
            rows.append(r)
            print(
                f"[throughput] N={n_runs:>6} {path:8s} {r['wall']:8.3f} s  {r['runs_per_s']:9.1f} runs/s  "
                f"{r['ns_per_step_core']:6.0f} ns/step/core  x{r['efficiency_vs_single_run']:.2f}  "
                f"{r['maxrss_mb']:.0f} MB"
            )
    single_after = single_run_kernel(t_final, 5)  # the machine may be shared: bracket the batches
    single_best = min(single["ns_per_step"], single_after["ns_per_step"])
    for r in rows:
        r["efficiency_vs_single_run"] = single_best / r["ns_per_step_core"]
    simd = simd_report()
    baseline = None if args.baseline_src is None else against_baseline(args.baseline_src, t_final, sizes)
    result = {
        "quick": args.quick,
        "t_final": t_final,
        "dt": 1e-3,
        "machine": {
            "cpu": _cpu(),
            "cores": os.cpu_count(),
            "python": platform.python_version(),
            "load_average_start": load0,
            "load_average_end": os.getloadavg(),
        },
        "single_run_kernel": {"before": single, "after": single_after, "best_ns_per_step": single_best},
        "batches": rows,
        "simd": simd,
        "baseline": baseline,
        "benchmark_wall": time.perf_counter() - started,
    }
    _targets(result)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "throughput.json").write_text(json.dumps(result, indent=2, default=float) + "\n")
    (RESULTS / "throughput.md").write_text(markdown(result))
    print((RESULTS / "throughput.md").read_text())
    return 0


def against_baseline(baseline_src: Path, t_final: float, sizes: list[int], repeat: int = 3) -> dict[str, Any]:
    """CPU ns per step of the large batches here and in ``baseline_src``, interleaved, best of ``repeat``.

    Parameters
    ----------
    baseline_src : Path
        The ``src`` folder of the other checkout (its kernels compile into the same cache).
    t_final : float
        Duration of each run (s).
    sizes : list of int
        The batch sizes of this run (those of 1,000 runs and more are compared).
    repeat : int
        Times each batch is run on each side.
    """
    rows = []
    for n_runs in [n for n in sizes if n >= 1000]:
        for path in ("per-run", "lanes"):
            child(min(n_runs, 10), 0.01, path, baseline_src)  # compile the baseline's kernels first
            best = {"ours": math.inf, "baseline": math.inf}
            for _ in range(repeat):
                for side, src in (("ours", SRC), ("baseline", baseline_src)):
                    r = child(n_runs, t_final, path, src)
                    best[side] = min(best[side], r["cpu"] / r["steps"] * 1e9)
            rows.append({"n_runs": n_runs, "path": path, **best, "ratio": best["ours"] / best["baseline"]})
            print(f"[throughput] vs baseline N={n_runs} {path}: {rows[-1]['ratio']:.3f}")
    return {"src": str(baseline_src), "repeat": repeat, "rows": rows}


def _targets(result: dict[str, Any]) -> None:
    """The issue-15 targets at 10,000 runs (the issue's batch; else the largest), from ``result``."""
    rows = result["batches"]
    sizes = {r["n_runs"] for r in rows}
    n_max = 10_000 if 10_000 in sizes else max(sizes)
    lane_big = next((r for r in rows if r["path"] == "lanes" and r["n_runs"] == n_max), None)
    per_big = next((r for r in rows if r["path"] == "per-run" and r["n_runs"] == n_max), None)
    single = result["single_run_kernel"]["best_ns_per_step"]
    for r in rows:
        r["cpu_efficiency_vs_single_run"] = single / r["cpu_ns_per_step"]
    result["targets"] = {
        "ns_per_step_core_at_most_150": {
            "n_runs": n_max,
            "lanes": lane_big["ns_per_step_core"] if lane_big else None,
            "per_run": per_big["ns_per_step_core"] if per_big else None,
            "met": bool(lane_big and lane_big["ns_per_step_core"] <= 150),
        },
        "cpu_ns_per_step_at_most_150": {
            "lanes": lane_big["cpu_ns_per_step"] if lane_big else None,
            "per_run": per_big["cpu_ns_per_step"] if per_big else None,
            "met": bool(lane_big and lane_big["cpu_ns_per_step"] <= 150),
        },
        "cpu_at_least_2x_single_run": {
            "lanes": lane_big["cpu_efficiency_vs_single_run"] if lane_big else None,
            "per_run": per_big["cpu_efficiency_vs_single_run"] if per_big else None,
            "met": bool(lane_big and lane_big["cpu_efficiency_vs_single_run"] >= 2.0),
        },
        "at_least_2x_single_run_per_core": {
            "lanes": lane_big["efficiency_vs_single_run"] if lane_big else None,
            "per_run": per_big["efficiency_vs_single_run"] if per_big else None,
            "met": bool(lane_big and lane_big["efficiency_vs_single_run"] >= 2.0),
        },
        "peak_rss_below_1GB": {
            "lanes_mb": lane_big["maxrss_mb"] if lane_big else None,
            "met": bool(lane_big and lane_big["maxrss_mb"] < 1000),
        },
    }


def _cores(r: dict[str, Any], n_runs: int, path: str) -> int:
    """Cores a batch can keep busy: its threads, at most one per run (per-run) or per block (lanes)."""
    from appell.simulate.api import LANE_MIN_RUNS
    from appell.simulate.jit.lanes import LANES

    if r["kernel"] == "lanes" and path == "lanes" and n_runs >= LANE_MIN_RUNS:
        units = -(-n_runs // LANES)
    else:
        units = n_runs
    return int(min(r["threads"], units))


def _cpu() -> str:
    return cpu_name()


def markdown(r: dict[str, Any]) -> str:
    t = r["targets"]
    m = r["machine"]
    load = ", ".join(f"{v:.2f}" for v in m["load_average_start"])
    lines = [
        "# appell batch throughput",
        "",
        f"Batches of the unicycle (PD gains (72), v* = 5 m/s, angles uniform in +-8 deg), "
        f"{r['t_final']:g} s at dt = 1e-3 with RK4, final states. Machine: {m['cpu']}, {m['cores']} cores "
        f"(load average at start {load}; the machine may be shared). "
        f"{'Quick run (--quick).' if r['quick'] else 'Full run.'} Regenerate with "
        "`PYTHONPATH=src python3 benchmarks/bench_throughput.py`.",
        "",
        f"Single-run kernel (`solver_core` alone, best of the runs before and after the batches): "
        f"{r['single_run_kernel']['best_ns_per_step']:.0f} ns per RK4 step.",
        "",
        "## Targets (issue 15)",
        "",
        "| target | lanes | per-run | met |",
        "|---|---|---|---|",
        f"| ns per step per core, N = {t['ns_per_step_core_at_most_150']['n_runs']:,} (<= 150) | "
        f"{_f(t['ns_per_step_core_at_most_150']['lanes'], '.0f')} | "
        f"{_f(t['ns_per_step_core_at_most_150']['per_run'], '.0f')} | {t['ns_per_step_core_at_most_150']['met']} |",
        f"| per-core throughput vs the single-run kernel (>= 2x) | "
        f"{_f(t['at_least_2x_single_run_per_core']['lanes'], '.2f')}x | "
        f"{_f(t['at_least_2x_single_run_per_core']['per_run'], '.2f')}x | "
        f"{t['at_least_2x_single_run_per_core']['met']} |",
        f"| CPU ns per step (process CPU time / steps; robust to a shared machine) (<= 150) | "
        f"{_f(t['cpu_ns_per_step_at_most_150']['lanes'], '.0f')} | "
        f"{_f(t['cpu_ns_per_step_at_most_150']['per_run'], '.0f')} | {t['cpu_ns_per_step_at_most_150']['met']} |",
        f"| single-run kernel ns/step over CPU ns per step (>= 2x) | "
        f"{_f(t['cpu_at_least_2x_single_run']['lanes'], '.2f')}x | "
        f"{_f(t['cpu_at_least_2x_single_run']['per_run'], '.2f')}x | {t['cpu_at_least_2x_single_run']['met']} |",
        f"| peak RSS of the process (< 1 GB) | {_f(t['peak_rss_below_1GB']['lanes_mb'], '.0f')} MB | | "
        f"{t['peak_rss_below_1GB']['met']} |",
        "",
        "On a machine shared with other jobs the wall-clock rows count the time our threads "
        "waited for a core; the CPU-time rows count only the time they ran.",
        "",
        "## Runs per second against batch size",
        "",
        "ns/step/core = wall x cores used / steps (cores used: the threads, at most one per run or "
        "per block of lanes); CPU ns/step = process CPU time / steps.",
        "",
        "| N | path | wall (s) | runs/s | cores | ns/step/core | CPU ns/step | vs single run per core | "
        "peak RSS (MB) | statuses |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for b in r["batches"]:
        lines.append(
            f"| {b['n_runs']:,} | {b['path']} | {b['wall']:.3f} | {b['runs_per_s']:.1f} | {b['cores']} | "
            f"{b['ns_per_step_core']:.0f} | {b['cpu_ns_per_step']:.0f} | {b['efficiency_vs_single_run']:.2f}x | "
            f"{b['maxrss_mb']:.0f} | {b['counts']} |"
        )
    s = r["simd"]
    lines += [
        "",
        "## SIMD in the machine code",
        "",
        f"Lane rhs (`rhs_lanes_s`, {s['lanes']} runs per block) and scalar rhs, compiled for this CPU "
        "(counts of instructions in numba's assembly):",
        "",
        "| function | packed double (ymm) | packed double (zmm) | packed double (xmm) | scalar double | calls |",
        "|---|---|---|---|---|---|",
    ]
    for name in ("rhs_lanes_s", "rhs (scalar)"):
        c = s[name]
        lines.append(
            f"| `{name}` | {c['packed_double_ymm']} | {c['packed_double_zmm']} | {c['packed_double_xmm']} | "
            f"{c['scalar_double']} | {c['calls']} |"
        )
    base = r.get("baseline")
    if base:
        lines += [
            "",
            "## Against a baseline checkout",
            "",
            f"The same batches run from `{base['src']}` (`--baseline-src`), interleaved with ours, best of "
            f"{base['repeat']}, process CPU ns per RK4 step (ratio above 1: ours slower).",
            "",
            "| N | path | ours (CPU ns/step) | baseline (CPU ns/step) | ours / baseline |",
            "|---|---|---|---|---|",
        ]
        for b in base["rows"]:
            lines.append(
                f"| {b['n_runs']:,} | {b['path']} | {b['ours']:.0f} | {b['baseline']:.0f} | {b['ratio']:.3f} |"
            )
    lines += ["", f"Benchmark wall time {r['benchmark_wall']:.0f} s.", ""]
    return "\n".join(lines)


def _f(v: Any, spec: str) -> str:
    return "—" if v is None else format(v, spec)


if __name__ == "__main__":
    raise SystemExit(main())
