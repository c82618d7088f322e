"""The first run of a fresh install against the same command run warm (issue #27, item 1).

For each command (``appell simulate table3-set2``, ``whipple-self-stable``,
``table3-set3-ice``, the issue's three; ``lane-change`` and ``table3-set2-ekf`` beside
them): a fresh, empty cache directory (``APPELL_CACHE_DIR``; numba's machine
code goes beside the generated modules in it), the command once (the **first run**), then
``--repeat`` more times (the **warm** runs, median). Each number is CPU time — user +
system of the command's process and its children (``resource.getrusage(RUSAGE_CHILDREN)``
around each run) — not wall time, so a loaded machine changes it little. The shipped
derivations (:mod:`appell.mechanics.shipped`) serve the first run; what is left is numba
compiling the generated kernels.

Targets (issue #27), reported, not asserted: first run at most 2 s of CPU above the warm
run of the same command; warm ``table3-set2`` at most 3 s.

Run ``PYTHONPATH=src python3 benchmarks/bench_first_run.py`` (``--repeat N``, default 3;
``--only NAME``; ``--src OTHER/src`` measures another checkout and writes nothing).
Writes ``benchmarks/results/first_run.json`` and ``first_run.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from _machine import RESULTS, ROOT, SRC, cpu_name, machine_info

#: The issue's three commands, then the path follower's and the estimator's scenarios (their loops in C too).
COMMANDS = ("table3-set2", "whipple-self-stable", "table3-set3-ice", "lane-change", "table3-set2-ekf")
FIRST_RUN_EXCESS_TARGET_S = 2.0
WARM_TARGET_S = 3.0


def _cpu_of(argv: list[str], env: dict[str, str]) -> tuple[float, float]:
    """``(CPU seconds, wall seconds)`` of one command (user + system, with its children)."""
    import time

    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run(argv, env=env, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if done.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed ({done.returncode}):\n{done.stderr[-2000:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return cpu, wall


def measure(name: str, repeat: int, src: Path = SRC) -> dict[str, Any]:
    """First-run and warm CPU of ``appell simulate <name>`` in a fresh cache directory.

    Parameters
    ----------
    name : str
        A shipped scenario.
    repeat : int
        Warm runs after the first (their median is reported).
    src : Path, optional
        The ``src`` folder of the appell to run (default this checkout's; another checkout's
        for a before/after comparison).
    """
    with tempfile.TemporaryDirectory(prefix="appell-first-run-") as tmp:
        env = dict(os.environ, APPELL_CACHE_DIR=str(Path(tmp) / "cache"), PYTHONPATH=str(src))
        env.pop("NUMBA_CACHE_DIR", None)
        argv = [sys.executable, "-m", "appell.cli", "simulate", name, "--out", str(Path(tmp) / "out")]
        first_cpu, first_wall = _cpu_of(argv, env)
        warm = [_cpu_of(argv, env) for _ in range(repeat)]
    warm_cpu = statistics.median(c for c, _ in warm)
    return {
        "command": f"appell simulate {name}",
        "first_cpu_s": first_cpu,
        "first_wall_s": first_wall,
        "warm_cpu_s": warm_cpu,
        "warm_cpu_all_s": [c for c, _ in warm],
        "warm_wall_s": statistics.median(w for _, w in warm),
        "excess_cpu_s": first_cpu - warm_cpu,
        "excess_target_met": first_cpu - warm_cpu <= FIRST_RUN_EXCESS_TARGET_S,
    }


def write(rows: list[dict[str, Any]], repeat: int) -> None:
    """Write ``first_run.json`` and ``first_run.md``.

    Parameters
    ----------
    rows : list of dict
        The rows of :func:`measure`.
    repeat : int
        Warm runs per command.
    """
    info = machine_info(ROOT) | {"cpu": cpu_name(), "repeat": repeat}
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "first_run.json").write_text(json.dumps({"machine": info, "rows": rows}, indent=2) + "\n")
    lines = [
        "# First run against warm (CPU seconds, user + system, process and children)",
        "",
        f"{info['cpu']}, {info['cores']} cores, Python {info['python']}, commit {info['commit'][:10]}; "
        f"fresh empty cache per command, then {repeat} warm runs (median).",
        "",
        "| command | first run CPU (s) | warm CPU (s) | first − warm (s) | target ≤ 2 s | first run wall (s) |",
        "|---|---:|---:|---:|---|---:|",
    ]
    for r in rows:
        lines.append(
            f"| `{r['command']}` | {r['first_cpu_s']:.2f} | {r['warm_cpu_s']:.2f} | {r['excess_cpu_s']:.2f} | "
            f"{'met' if r['excess_target_met'] else 'not met'} | {r['first_wall_s']:.1f} |"
        )
    set2 = next((r for r in rows if r["command"].endswith("table3-set2")), None)
    if set2 is not None:
        met = "met" if set2["warm_cpu_s"] <= WARM_TARGET_S else "not met"
        lines += ["", f"Warm `appell simulate table3-set2`: {set2['warm_cpu_s']:.2f} s of CPU (target ≤ 3 s: {met})."]
    (RESULTS / "first_run.md").write_text("\n".join(lines) + "\n")


def main() -> None:
    """Measure and write the results."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--only", choices=COMMANDS, action="append")
    parser.add_argument("--src", type=Path, default=SRC, help="another checkout's src (printed, not written)")
    args = parser.parse_args()
    rows = []
    for name in args.only or COMMANDS:
        row = measure(name, args.repeat, args.src)
        print(
            f"{row['command']:<36} first {row['first_cpu_s']:6.2f} s  warm {row['warm_cpu_s']:6.2f} s  "
            f"excess {row['excess_cpu_s']:6.2f} s CPU"
        )
        rows.append(row)
    if args.src.resolve() == SRC.resolve():
        write(rows, args.repeat)


if __name__ == "__main__":
    main()
