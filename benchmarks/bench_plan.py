"""Benchmark: optimal maneuvers of the unicycle by multiple shooting (issue #25, item 2).

The issue's lane change, 3.5 m lateral at 5 m/s with every |M| <= 5 N m:

* minimum effort over 6 s (60 intervals of 4 RK4 substeps; target <= 5 s of CPU);
* minimum time under a 20 deg lean limit (40 intervals, ``t_final = 6 s`` the bound);

each planned ``--repeat`` times (CPU seconds of this process, build and solve, the best and
the median), then replayed under the TV-LQR tracking law on a grid twice as fine as the
plan's (target: within 5 mm of the plan). Usage::

    PYTHONPATH=src python3 benchmarks/bench_plan.py [--repeat 3] [--out benchmarks/results/plan.json]

Writes ``plan.json`` and ``plan.md`` to ``benchmarks/results/``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _machine import RESULTS, ROOT, machine_info


def run(out: Path, repeat: int = 3) -> dict[str, Any]:
    """Plan and replay both maneuvers; write ``out`` (JSON) and its ``.md`` beside it."""
    import casadi

    from appell.models.registry import create_model
    from appell.optimal import Problem, plan, replay

    model = create_model("unicycle")
    lane = {"t_final": 6.0, "start": {"speed": 5.0}, "end": {"y_G": 3.5, "speed": 5.0}}
    problems = {
        "min-effort": Problem(**lane, limits={"torque_Nm": 5.0}),
        "min-time-lean-20deg": Problem(
            **lane, objective="time", intervals=40, limits={"torque_Nm": 5.0, "lean_deg": 20.0}
        ),
    }
    rows: dict[str, Any] = {}
    for name, problem in problems.items():
        plans = [plan(model, problem) for _ in range(repeat)]
        cpu = [p.stats["cpu_time_s"] for p in plans]
        p = plans[-1]
        sol = replay(model, p)
        rows[name] = {
            "status": p.status,
            "objective": p.objective,
            "t_final_s": p.t_final,
            "iterations": p.stats["iterations"],
            "cpu_s_best": min(cpu),
            "cpu_s_median": statistics.median(cpu),
            "wall_s_median": statistics.median(q.stats["wall_time_s"] for q in plans),
            "peak_torque_Nm": float(abs(p.u).max()),
            "replay_status": sol.status,
            "replay_error_mm": 1e3 * sol.meta["replay_error"]["position_m"],
        }
    result = {
        "benchmark": "plan",
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "casadi": casadi.__version__,
        **machine_info(ROOT),
        "targets": {"min-effort cpu_s": 5.0, "replay_error_mm": 5.0},
        "rows": rows,
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    from appell._atomic import atomic_write_text

    atomic_write_text(out, json.dumps(result, indent=2) + "\n")
    lines = [
        "| maneuver | status | T (s) | iterations | CPU best / median (s) | replay error (mm) |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for name, r in rows.items():
        lines.append(
            f"| {name} | {r['status']} | {r['t_final_s']:.4g} | {r['iterations']} | "
            f"{r['cpu_s_best']:.2f} / {r['cpu_s_median']:.2f} | {r['replay_error_mm']:.3g} |"
        )
    table = "\n".join(lines)
    atomic_write_text(out.with_suffix(".md"), table + "\n")
    print(table)
    return result


def main() -> None:
    """Parse the options and run."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--out", type=Path, default=RESULTS / "plan.json")
    args = parser.parse_args()
    run(args.out, args.repeat)


if __name__ == "__main__":
    main()
