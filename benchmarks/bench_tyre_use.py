"""Benchmark: what the user-facing tyre features (issue #14) cost beside the run they describe.

Measured in one process, on Table 3 set 3 on ice (Magic Formula, mu = 0.1; 15 deg, v* = 5 m/s,
PD gains 72), RK4 at dt = 1 ms:

* the tyre run itself (the Python reference solver until the tyre model is compiled), beside
  the compiled no-slip run of the same scenario: the baseline of every ratio below;
* the friction summary (``appell.scenario.tyre_summary``: friction use at every saved sample,
  slip onset, time sliding) as a fraction of the tyre run;
* the viewer's slip flags (``slip_flags`` at the saved samples, mapped to frames) as a fraction
  of writing the HTML page;
* the no-slip design adapter (``NoSlipDesign``) around the lane-change path follower,
  per call of ``law(t, x)``, against calling the inner law directly.

Ratios, not absolute times, are the result (the machine is shared). Usage::

    PYTHONPATH=src python3 benchmarks/bench_tyre_use.py [--t-final 5] [--out benchmarks/results/tyre_use.json]

Writes ``tyre_use.json`` and ``tyre_use.md`` to ``benchmarks/results/``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any


def _best(fn: Any, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def run(out: Path, t_final: float = 5.0, repeat: int = 3) -> dict[str, Any]:
    """Time the pieces and write ``out`` (JSON) and its ``.md`` beside it."""
    import numpy as np

    from appell.scenario import Scenario, load_scenario, shipped_scenarios, tyre_summary
    from appell.viz.animation import write_html
    from appell.viz.clip import _prepare

    def scenario(name: str) -> Scenario:
        import tomllib

        data = tomllib.loads(Path(shipped_scenarios()[name]).read_text())
        data["solver"].update(t_final=t_final)
        return Scenario.model_validate(data)

    ice, plain = scenario("table3-set3-ice"), scenario("table3-set3")
    plain.run()  # warm: compile the no-slip kernels
    t_plain = _best(plain.run, repeat)
    t0 = time.perf_counter()
    sol = ice.run()
    t_tyre = time.perf_counter() - t0
    model = ice.make_model()
    t_summary = _best(lambda: tyre_summary(model, sol), repeat)
    with tempfile.TemporaryDirectory() as tmp:
        t_html = _best(lambda: write_html(sol, Path(tmp) / "ice.html", fps=60), repeat)
    clip = _prepare(sol, model=None, scene=None, params=None, fps=60)
    assert clip.slip is not None
    from appell.viz.clip import _slip_frames

    keep = np.arange(len(sol.t))
    t_flags = _best(lambda: _slip_frames(sol, model, keep, np.asarray(sol.t), clip.t), repeat)

    lane = load_scenario("tyre-lane-change")
    _, x0, ctrl = lane.build()
    xs = np.repeat(x0[None, :], 2000, axis=0)
    xs[:, 14:] = np.random.default_rng(0).normal(scale=0.05, size=(2000, 2))

    def via_adapter() -> None:
        for x in xs:
            ctrl.law(0.5, x)

    def direct() -> None:
        for x in xs:
            ctrl.inner.law(0.5, x[:14])

    ctrl.law(0.5, x0)  # warm
    t_adapter, t_direct = _best(via_adapter, repeat), _best(direct, repeat)

    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=False).stdout
    except OSError:  # pragma: no cover
        commit = ""
    results: dict[str, Any] = {
        "benchmark": "tyre_use",
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "commit": commit.strip(),
        "machine": {"platform": platform.platform(), "python": platform.python_version(), "cpus": os.cpu_count()},
        "run": {
            "scenario": "table3-set3-ice",
            "t_final_s": t_final,
            "samples": len(sol.t),
            "backend": sol.meta.get("backend"),
            "slipped": sol.meta["tyre"]["slipped"],
        },
        "seconds": {
            "tyre_run": round(t_tyre, 4),
            "no_slip_run_compiled": round(t_plain, 4),
            "tyre_summary": round(t_summary, 5),
            "write_html": round(t_html, 4),
            "slip_flags_for_viewer": round(t_flags, 5),
            "path_law_2000_calls_adapter": round(t_adapter, 4),
            "path_law_2000_calls_direct": round(t_direct, 4),
        },
        "ratios": {
            "tyre_run_over_no_slip_run": round(t_tyre / t_plain, 2),
            "summary_over_tyre_run": round(t_summary / t_tyre, 5),
            "slip_flags_over_write_html": round(t_flags / t_html, 4),
            "adapter_over_direct_law": round(t_adapter / t_direct, 3),
        },
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    r, s = results["ratios"], results["seconds"]
    md = [
        "# tyre_use benchmark (issue #14)",
        "",
        f"Table 3 set 3 on ice, {t_final:g} s, RK4 dt = 1 ms; {results['date']}, commit {results['commit'][:10]}.",
        "",
        "| quantity | seconds | ratio |",
        "|---|---|---|",
        f"| no-slip run, compiled (baseline) | {s['no_slip_run_compiled']} | 1 |",
        f"| tyre run ({results['run']['backend']} backend) | {s['tyre_run']} | {r['tyre_run_over_no_slip_run']} |",
        f"| friction summary of the tyre run | {s['tyre_summary']} | {r['summary_over_tyre_run']} of the run |",
        f"| viewer slip flags | {s['slip_flags_for_viewer']} | {r['slip_flags_over_write_html']} of write_html |",
        f"| NoSlipDesign path law, 2000 calls | {s['path_law_2000_calls_adapter']} | "
        f"{r['adapter_over_direct_law']} x the direct law |",
        "",
    ]
    out.with_suffix(".md").write_text("\n".join(md), encoding="utf-8")
    return results


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--t-final", type=float, default=5.0)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "tyre_use.json")
    args = parser.parse_args(argv)
    res = run(args.out, args.t_final, args.repeat)
    print(json.dumps(res["ratios"], indent=2))
    print(f"written to {args.out} and {args.out.with_suffix('.md')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
