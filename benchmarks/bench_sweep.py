"""Speed of sweeps on Dask: a basin map of the PD law (72), local cluster vs a direct batch call.

The workload is the basin of attraction over (theta0, gamma0) at psi0 = 0, v* = 5 m/s of the
shipped ``basin-theta-gamma`` sweep: ``n x n`` runs (100 x 100 = 10,000 by default) of 20 s
each with RK4 at dt = 1e-3 s. It is computed

* by :func:`appell.simulate.simulate_batch` called directly on all runs, with every core
  (numba threads): keeping final states only (``save="final"``); with the settling time and
  the peak flywheel speeds tracked in the kernels (``save="final", settle=SettleBand(...)``,
  the lane kernels) — the same work the sweep does; and, for reference, saving the samples
  the sweep read them from before (``save="all"``, every 10 steps, the per-run kernels);
* by :func:`appell.sweep.run_sweep` on a local Dask cluster (one worker process per core,
  one thread each), chunks written to Parquet; the cluster start is timed apart.

The engine overhead is the sweep's wall time (cluster already started) over the direct
same-work call made just before it, minus one, the median over the repeats (the machine may be
shared, and its speed drifts from one minute to the next); target < 10 % (reported, not asserted).

Run from the repository root::

    PYTHONPATH=src python3 benchmarks/bench_sweep.py            # 10,000 runs, a few minutes
    PYTHONPATH=src python3 benchmarks/bench_sweep.py --quick    # 1,600 runs

Results go to ``benchmarks/results/sweep.json``, which keeps the latest full and the latest
``--quick`` result side by side (keys ``"full"`` and ``"quick"``).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from _machine import ROOT, cpu_name

DEFAULT_OUTPUT = ROOT / "benchmarks" / "results" / "sweep.json"
TARGET_OVERHEAD = 0.10


def machine() -> dict[str, Any]:
    """CPU, core count, library versions and git commit."""
    import dask
    import distributed
    import numba

    cpu = cpu_name()
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True, check=False
        ).stdout.strip()
    except OSError:
        commit = ""
    return {
        "cpu": cpu,
        "cores": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "dask": dask.__version__,
        "distributed": distributed.__version__,
        "git_commit": commit,
        "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def workload(n: int, workers: int) -> Any:
    """The ``n x n`` basin sweep, in about eight chunks per worker."""
    from appell.sweep import load_sweep

    spec = load_sweep("basin-theta-gamma")
    axes = {p: a.model_copy(update={"num": n}) for p, a in spec.axes.items()}
    runs = n * n
    chunk = min(1000, max(25, math.ceil(runs / (8 * workers))))
    return spec.with_overrides(name=f"bench-basin-{n}x{n}", axes=axes, chunk_size=chunk)


class Direct:
    """``simulate_batch`` on all runs at once with every core; inputs built (and kernels compiled) once."""

    def __init__(self, spec: Any) -> None:
        from appell.control import PD

        built = [spec.scenario(i).build() for i in range(spec.n_runs)]
        self.model = built[0][0]
        self.X0 = np.stack([b[1] for b in built])
        self.spec = spec
        self.controller = PD(*spec.base.controller.gains)
        for mode in ("final", "settle", "all"):
            self.run(mode, 0.01, self.X0[:16])

    def run(self, mode: str, t_final: float | None = None, X0: np.ndarray | None = None) -> dict[str, Any]:
        """One timed call: ``"final"``, ``"settle"`` (what the sweep runs) or ``"all"`` (every 10th step saved)."""
        from appell.simulate import SettleBand, simulate_batch
        from appell.sweep.spec import flywheel_peak_columns

        s = self.spec.base.solver
        X = self.X0 if X0 is None else X0
        every = max(1, round(0.01 / s.dt))
        extra: dict[str, Any] = {}
        if mode == "settle":  # the band the sweep builds (sweep.rows._simulate_rows)
            cls = type(self.model)
            rates = tuple(self.model.motor_coordinates[i] for i in flywheel_peak_columns(cls))
            band = math.radians(self.spec.settle_band_deg)
            extra["settle"] = SettleBand(cls.reported_states(), band, every, rates=rates)
        t0 = time.perf_counter()
        res = simulate_batch(
            self.model,
            X,
            t_final or s.t_final,
            s.dt,
            controller=self.controller,
            save="all" if mode == "all" else "final",
            save_every=every if mode == "all" else 1,
            memory_limit=math.inf,
            **extra,
        )
        wall = time.perf_counter() - t0
        return {"wall_s": wall, "runs_per_s": len(X) / wall, "threads": res.meta["threads"], "counts": res.counts()}


def on_dask(spec: Any, client: Any, out: Path) -> dict[str, Any]:
    """One timed ``run_sweep`` on a running cluster into a fresh folder."""
    from appell.sweep import load, run_sweep

    t0 = time.perf_counter()
    res = run_sweep(spec, out, client=client, progress=False)
    wall = time.perf_counter() - t0
    df = load(out, require_complete=True)
    assert len(df) == spec.n_runs and list(df["run_id"]) == list(range(spec.n_runs))
    return {
        "wall_s": wall,
        "runs_per_s": spec.n_runs / wall,
        "counts": res.status_counts,
        "parquet_bytes": sum(p.stat().st_size for p in (out / "runs").glob("*.parquet")),
    }


def _stats(values: list[float]) -> dict[str, float]:
    return {"min": min(values), "median": float(np.median(values)), "max": max(values), "all": values}


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and write the JSON results."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="40 x 40 runs instead of 100 x 100")
    parser.add_argument("--n", type=int, default=None, help="grid points per axis (overrides --quick)")
    parser.add_argument("--workers", type=int, default=None, help="Dask workers (default: cores)")
    parser.add_argument("--repeat", type=int, default=None, help="timed repeats (default 3, or 1 without --quick)")
    parser.add_argument("--output", type=Path, default=DEFAULT_OUTPUT)
    args = parser.parse_args(argv)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    workers = args.workers or cores
    n = args.n or (40 if args.quick else 100)
    args.repeat = args.repeat or (3 if args.quick else 1)
    load_before = os.getloadavg()[0] if hasattr(os, "getloadavg") else None
    spec = workload(n, workers)
    print(f"basin map {n} x {n} = {spec.n_runs} runs of {spec.base.solver.t_final:g} s, dt = {spec.base.solver.dt:g}")
    from distributed import Client

    from appell.sweep import local_cluster, run_sweep

    direct = Direct(spec)
    tmp = Path(tempfile.mkdtemp(prefix="appell-bench-sweep-"))
    finals: list[float] = []
    sames: list[float] = []
    saving: list[float] = []
    sweeps: list[float] = []
    try:
        t0 = time.perf_counter()
        with local_cluster(workers) as cluster, Client(cluster, set_as_default=False) as client:
            client.wait_for_workers(workers)
            t1 = time.perf_counter()
            # first use of the kernels in each worker (numba's on-disk cache), timed apart
            warm = spec.with_overrides(name="warm", axes={p: {"values": [1.0, 2.0]} for p in spec.axes}, chunk_size=1)
            run_sweep(warm, tmp / "warm", client=client, progress=False)
            t2 = time.perf_counter()
            for r in range(args.repeat):  # interleaved, so that load from other processes hits both alike
                final = direct.run("final")
                saved = direct.run("all")
                same = direct.run("settle")  # right before the sweep it is compared with
                dask_res = on_dask(spec, client, tmp / f"sweep{r}")
                finals.append(final["wall_s"])
                sames.append(same["wall_s"])
                saving.append(saved["wall_s"])
                sweeps.append(dask_res["wall_s"])
                print(
                    f"  repeat {r + 1}: simulate_batch final {final['wall_s']:.2f} s, same work "
                    f"{same['wall_s']:.2f} s, saving samples {saved['wall_s']:.2f} s; "
                    f"Dask sweep {dask_res['wall_s']:.2f} s"
                )
            t3 = time.perf_counter()
        t4 = time.perf_counter()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    best_same, best_sweep = min(sames), min(sweeps)
    # the machine may be shared and its speed drifts between minutes: each sweep is compared
    # with the same-work call made just before it, and the median of those pairs is the figure
    paired = [w / d - 1 for w, d in zip(sweeps, sames)]
    overhead = float(np.median(paired))
    overhead_best = best_sweep / best_same - 1
    startup = (t1 - t0) + (t2 - t1) + (t4 - t3)
    overhead_total = (best_sweep + startup) / best_same - 1
    print(f"  simulate_batch, save='final': {min(finals):.2f} s ({spec.n_runs / min(finals):.0f} runs/s), best")
    print(f"  simulate_batch, same work:    {best_same:.2f} s ({spec.n_runs / best_same:.0f} runs/s), best")
    print(f"  simulate_batch, saving every 10th step (the former sweep path): {min(saving):.2f} s, best")
    print(
        f"  Dask ({workers} workers, {spec.n_chunks} chunks of {spec.chunk_size}): {best_sweep:.2f} s "
        f"({spec.n_runs / best_sweep:.0f} runs/s), best; cluster start {t1 - t0:.2f} s, worker warm-up "
        f"{t2 - t1:.2f} s, close {t4 - t3:.2f} s"
    )
    print(f"  Dask vs the direct call keeping final states only: {100 * (best_sweep / min(finals) - 1):+.1f} %")
    status = "met" if overhead < TARGET_OVERHEAD else "MISSED"
    print(
        f"  engine overhead vs the direct same-work call made just before: median "
        f"{100 * overhead:+.1f} % over {len(paired)} pairs ({', '.join(f'{100 * p:+.1f}' for p in paired)}; "
        f"target < {100 * TARGET_OVERHEAD:.0f} %: {status}); best against best {100 * overhead_best:+.1f} %; "
        f"with cluster start, warm-up and close {100 * overhead_total:+.1f} %"
    )
    result = {
        "benchmark": "sweep",
        "quick": args.n is None and args.quick,
        "machine": machine(),
        "workload": {
            "sweep": "basin-theta-gamma",
            "grid": [n, n],
            "runs": spec.n_runs,
            "t_final_s": spec.base.solver.t_final,
            "dt_s": spec.base.solver.dt,
            "method": spec.base.solver.method,
        },
        "repeat": args.repeat,
        "direct_final_s": _stats(finals),
        "direct_same_work_s": _stats(sames),
        "direct_same_work": "save='final', settle=SettleBand(...) (lane kernels), as the sweep runs",
        "direct_saving_samples_s": _stats(saving),
        "direct_threads": final["threads"],
        "dask_sweep_s": _stats(sweeps),
        "dask": {
            "workers": workers,
            "threads_per_worker": 1,
            "chunks": spec.n_chunks,
            "chunk_size": spec.chunk_size,
            "cluster_start_s": t1 - t0,
            "worker_warmup_s": t2 - t1,
            "cluster_close_s": t4 - t3,
            "counts": dask_res["counts"],
            "parquet_bytes": dask_res["parquet_bytes"],
        },
        "runs_per_s": {
            "direct_final": spec.n_runs / min(finals),
            "direct_same_work": spec.n_runs / best_same,
            "dask": spec.n_runs / best_sweep,
            "dask_with_startup": spec.n_runs / (best_sweep + startup),
        },
        "overhead": overhead,
        "overhead_pairs": paired,
        "overhead_best_vs_best": overhead_best,
        "overhead_vs_direct_final": best_sweep / min(finals) - 1,
        "overhead_with_cluster_start": overhead_total,
        "target_overhead": TARGET_OVERHEAD,
        "target_met": bool(overhead < TARGET_OVERHEAD),
        # other processes on the machine skew the timings; the 1-minute load average before and after
        "load_average_1m": [load_before, os.getloadavg()[0] if hasattr(os, "getloadavg") else None],
    }
    # one file, the latest result of each size: {"full": ..., "quick": ...} (or "n=<n>")
    label = "quick" if result["quick"] else ("full" if n == 100 else f"n={n}")
    try:
        stored = json.loads(args.output.read_text())
        if not isinstance(stored, dict) or "results" not in stored:
            stored = {}
    except (OSError, json.JSONDecodeError):
        stored = {}
    stored = {"benchmark": "sweep", "results": {**stored.get("results", {}), label: result}}
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(stored, indent=2) + "\n")
    print(f"written: {args.output} ({label!r})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
