"""The basin study's sweep with the settling time tracked in the kernels, against saved samples.

The workload is one map of ``appell study basin`` (:func:`appell.papers.cao2024.studies.basin`):
the ``theta-gamma`` sweep of the PD law (72) at v* = 5 m/s, ``n x n`` runs (21 x 21 by
default) of 20 s with RK4 at dt = 1e-3 s, computed in this process by
:func:`appell.sweep.evaluate` (what one chunk task does, all cores) in two ways, interleaved
in the same run:

* **new** — the sweep's default: ``simulate_batch(save="final", settle=SettleBand(...))``,
  the settling time and the peak flywheel speeds tracked inside the RK4 lane kernels
  (issue #15);
* **old** — ``appell.sweep.rows._SETTLE_IN_KERNEL = False``: the path before, the per-run
  kernel saving every 10 steps (``save="all"``) and the columns read from the samples.

Reported: the wall time of each (best of ``--repeat``), their ratio (old / new), and how
the rows agree (``settle_time`` exactly; the largest relative difference of the others).
The same comparison runs on the sweep with torque limits of ``--torque-limit`` N m per motor
(``[limits] torque_Nm``; the PD law within ``Saturated``, whose saturated fractions the lane
kernels count at the same samples).

Run from the repository root::

    PYTHONPATH=src python3 benchmarks/bench_basin.py            # 21 x 21 runs of 20 s, ~1-2 min on 2 cores
    PYTHONPATH=src python3 benchmarks/bench_basin.py --n 11 --t-final 5

Results: ``benchmarks/results/basin.json`` and ``basin.md``.
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np
from _machine import RESULTS, ROOT, cpu_name, machine_info


def _machine() -> dict[str, Any]:
    import numba

    return {"cpu": cpu_name(), "numba": numba.__version__, **machine_info(ROOT)}


def _evaluate(spec: Any, in_kernel: bool) -> tuple[Any, float]:
    import appell.sweep.rows as sweep_rows

    sweep_rows._SETTLE_IN_KERNEL = in_kernel
    try:
        t = time.perf_counter()
        df = sweep_rows.evaluate(spec)
        return df, time.perf_counter() - t
    finally:
        sweep_rows._SETTLE_IN_KERNEL = True


def _agreement(new: Any, old: Any) -> dict[str, Any]:
    a, b = new["settle_time"].to_numpy(float), old["settle_time"].to_numpy(float)
    worst = 0.0
    for c in new.columns:
        if c in ("settle_time", "run_id") or new[c].dtype.kind != "f":
            continue
        x, y = new[c].to_numpy(float), old[c].to_numpy(float)
        ok = np.isfinite(x) & np.isfinite(y)
        if ok.any():
            worst = max(worst, float(np.max(np.abs(x[ok] - y[ok]) / np.maximum(1.0, np.abs(y[ok])))))
    return {
        "status_equal": bool((new["status"].to_numpy() == old["status"].to_numpy()).all()),
        "settle_time_equal": bool(np.array_equal(a, b, equal_nan=True)),
        "settled_runs": int(np.count_nonzero(np.isfinite(a))),
        "max_rel_diff_other_columns": worst,
    }


def _limited(spec: Any, torque: float) -> Any:
    """The sweep with ``[limits] torque_Nm = torque`` in its base scenario."""
    from appell.sweep import spec_from_dict

    data = spec.model_dump(mode="json", exclude_none=True)
    data["base"].setdefault("limits", {})["torque_Nm"] = torque
    return spec_from_dict(data)


def basin_sweep(n: int, t_final: float, repeat: int, torque: float | None = None) -> dict[str, Any]:
    """Wall times of the basin ``theta-gamma`` rows, new (lanes) and old (saved samples)."""
    from appell.papers.cao2024.studies import basin_specs

    spec = basin_specs(n=n, t_final=t_final)["theta-gamma"]
    warm = basin_specs(n=3, t_final=0.1)["theta-gamma"]
    if torque is not None:
        spec, warm = _limited(spec, torque), _limited(warm, torque)
    for mode in (True, False):  # compile (or load) both kernels first
        _evaluate(warm, mode)
    new_s: list[float] = []
    old_s: list[float] = []
    new = old = None
    for _ in range(repeat):
        new, t = _evaluate(spec, True)
        new_s.append(t)
        old, t = _evaluate(spec, False)
        old_s.append(t)
    assert new is not None and old is not None
    runs = len(new)
    return {
        "sweep": "basin-theta-gamma" + (f", torque_Nm = {torque:g}" if torque is not None else ""),
        "grid": f"{n} x {n}",
        "runs": runs,
        "t_final_s": t_final,
        "dt_s": spec.base.solver.dt,
        "repeat": repeat,
        "new_s": min(new_s),
        "old_s": min(old_s),
        "new_all_s": new_s,
        "old_all_s": old_s,
        "old_over_new": min(old_s) / min(new_s),
        "new_runs_per_s": runs / min(new_s),
        "old_runs_per_s": runs / min(old_s),
        "status": {str(k): int(v) for k, v in new["status"].value_counts().items()},
        "agreement": _agreement(new, old),
    }


def _markdown(result: dict[str, Any]) -> str:
    m = result["machine"]
    head = [
        "# Basin study: settling time in the kernels",
        "",
        f"machine: {m['cpu']}, {m['cores']} cores, numba {m['numba']}, commit {m['commit'][:10]}",
        "",
    ]
    parts = [_table(result["basin"])]
    if "torque_limited" in result:
        parts.append(_table(result["torque_limited"]))
    return "\n".join(head) + "\n" + "\n".join(parts)


def _table(r: dict[str, Any]) -> str:
    ag = r["agreement"]
    return "\n".join(
        [
            f"`appell.sweep.evaluate` of `{r['sweep']}` ({r['grid']} = {r['runs']} runs of {r['t_final_s']:g} s, "
            f"RK4 dt = {r['dt_s']:g} s, all cores), best of {r['repeat']}:",
            "",
            "| path | wall time | runs/s |",
            "| --- | --- | --- |",
            f'| new: `save="final", settle=SettleBand(...)` (lane kernels) | {r["new_s"]:.2f} s | '
            f"{r['new_runs_per_s']:.0f} |",
            f'| old: `save="all"` every 10 steps (per-run kernel) | {r["old_s"]:.2f} s | {r["old_runs_per_s"]:.0f} |',
            f"| **old / new** | **{r['old_over_new']:.2f}x** | |",
            "",
            f"Rows: statuses equal {ag['status_equal']}, settle_time equal {ag['settle_time_equal']} "
            f"({ag['settled_runs']} settled), other columns within {ag['max_rel_diff_other_columns']:.1e} relative.",
            "",
        ]
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    ap.add_argument("--n", type=int, default=21, help="points per axis (default 21)")
    ap.add_argument("--t-final", type=float, default=20.0, help="run length (s, default 20)")
    ap.add_argument("--repeat", type=int, default=2, help="interleaved repetitions (best is reported)")
    ap.add_argument("--torque-limit", type=float, default=5.0, help="N m per motor of the limited sweep (default 5)")
    args = ap.parse_args()
    result: dict[str, Any] = {"machine": _machine()}
    result["basin"] = basin_sweep(args.n, args.t_final, args.repeat)
    result["torque_limited"] = basin_sweep(args.n, args.t_final, args.repeat, args.torque_limit)
    for r in (result["basin"], result["torque_limited"]):
        print(
            f"{r['sweep']}: {r['runs']} runs x {r['t_final_s']:g} s: new {r['new_s']:.2f} s, old {r['old_s']:.2f} s, "
            f"old / new = {r['old_over_new']:.2f}; agreement {r['agreement']}"
        )
    RESULTS.mkdir(parents=True, exist_ok=True)
    out = RESULTS / "basin.json"
    out.write_text(json.dumps(result, indent=2) + "\n")
    (RESULTS / "basin.md").write_text(_markdown(result))
    print(f"written {out}")


if __name__ == "__main__":
    main()
