"""Plug-in solvers and controllers run at the compiled speed of the built-in ones (issue #23).

A tableau solver and a controller, each in a separately installed package (the layout
``pip install`` writes: the module beside a ``*.dist-info`` with its ``entry_points.txt``, on
the path), are run from scenario files:

* ``classic4`` — the classical RK4 tableau registered from the package
  (``appell.solvers`` entry point, the package of ``docs/howto/add-a-solver.md``), against
  the built-in ``method = "rk4"``;
* ``pd_plugin`` — a controller factory returning the model's PD law
  (``appell.controllers`` entry point), against the built-in ``[controller] type = "pd"``.

The run: Table 3 set 2 of the seed paper (v* = 5 m/s, theta0 = gamma0 = psi0 = 8 deg, the
gains (72)) at dt = 1e-3. Two measurements, each case against the built-in one of the same
round (interleaved rounds after a warm-up, medians; target ratio <= 1.2):

* ``cli`` — ``appell simulate`` in a fresh process, 1000 s (10^6 RK4 steps, every 100th
  saved): the ``wall_time`` the command records in the written solution (the kernel's first
  call, which loads numba's cached machine code, and the loop; process start, model
  loading and writing left out);
* ``warm`` — the scenario file's run (``load_scenario(path).run()``) in this process with
  the package on ``sys.path``, 20 s (20,000 steps, every one saved), the kernels warm: the
  integration's ``wall_time``.

Every plug-in run is also checked to give the built-in run's numbers bit for bit.

Run ``PYTHONPATH=src python3 benchmarks/bench_plugins.py`` (``--repeat N``, default 5).
Writes ``benchmarks/results/plugins.json`` and ``plugins.md``. Nothing is asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from _machine import RESULTS, ROOT, SRC, machine_info

SOLVER_MODULE = """
from appell.simulate.solvers import ExplicitRungeKutta

CLASSIC4 = ExplicitRungeKutta(
    name="classic4",
    c=(0, 1 / 2, 1 / 2, 1),
    a=((), (1 / 2,), (0, 1 / 2), (0, 0, 1)),
    b=(1 / 6, 1 / 3, 1 / 3, 1 / 6),
    order=4,
)
"""

CONTROLLER_MODULE = '''
from appell.control import PD


def pd_plugin(model, gains):
    """The model's PD law (eq. 68) as a plug-in controller."""
    return PD(*(gains if gains is not None else type(model).pd_default_gains))
'''

SCENARIO = """
[operating_point]
speed = 5.0

[initial]
theta_deg = 8.0
gamma_deg = 8.0
psi_deg = 8.0

[controller]
type = "{controller}"
gains = [15.0, 15.0, 30.0, 15.0, 15.0, 15.0]

[solver]
method = "{method}"
dt = 1e-3
t_final = {t_final}
save_every = {save_every}

[output]
name = "{name}"
csv = false
figures = false
"""

CASES = {
    "builtin": ("rk4", "pd"),
    "solver_plugin": ("classic4", "pd"),
    "controller_plugin": ("rk4", "pd_plugin"),
}


def install(site: Path) -> None:
    """The two plug-in packages as installed distributions in ``site``."""
    for dist, source, group, entry in (
        ("my_solvers", SOLVER_MODULE, "appell.solvers", "classic4 = my_solvers:CLASSIC4"),
        ("my_controllers", CONTROLLER_MODULE, "appell.controllers", "pd_plugin = my_controllers:pd_plugin"),
    ):
        (site / f"{dist}.py").write_text(source)
        info = site / f"{dist}-0.1.dist-info"
        info.mkdir(parents=True)
        (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist.replace('_', '-')}\nVersion: 0.1\n")
        (info / "entry_points.txt").write_text(f"[{group}]\n{entry}\n")


def write_case(work: Path, case: str, name: str, t_final: float, save_every: int) -> Path:
    method, controller = CASES[case]
    path = work / f"{name}.toml"
    text = SCENARIO.format(method=method, controller=controller, name=name, t_final=t_final, save_every=save_every)
    path.write_text(text)
    return path


def run_cli(work: Path, site: Path, case: str, k: int) -> tuple[float, np.ndarray, dict[str, Any]]:
    """``appell simulate`` of a 1000 s run in a fresh process: (wall_time, x, meta)."""
    name = f"{case}_{k}"
    write_case(work, case, name, 1000.0, 100)
    env = os.environ | {"PYTHONPATH": os.pathsep.join([str(site), str(SRC)])}
    done = subprocess.run(
        [sys.executable, "-m", "appell.cli", "simulate", f"{name}.toml", "--out", "out"],
        cwd=work,
        env=env,
        capture_output=True,
        text=True,
    )
    if done.returncode != 0:
        raise SystemExit(f"{case}: appell simulate failed:\n{done.stderr}")
    with np.load(work / "out" / f"{name}.npz") as data:
        meta = json.loads(str(data["meta"]))
        x = data["x"].copy()
    return float(meta["wall_time"]), x, meta


def measure(
    runner: Any, repeat: int
) -> tuple[dict[str, list[float]], dict[str, list[float]], dict[str, bool], dict[str, str]]:
    """Warm-up, then ``repeat`` interleaved rounds: times, ratios to the built-in, same numbers, backends."""
    times: dict[str, list[float]] = {c: [] for c in CASES}
    ratios: dict[str, list[float]] = {c: [] for c in CASES if c != "builtin"}
    same: dict[str, bool] = {}
    backends: dict[str, str] = {}
    ref_x = None
    for case in CASES:
        _, x, meta = runner(case, -1)
        backends[case] = meta["backend"]
        ref_x = x if case == "builtin" else ref_x
        same[case] = bool(ref_x is not None and np.array_equal(x, ref_x))
    for k in range(repeat):
        order = list(CASES) if k % 2 == 0 else list(reversed(CASES))
        round_times = {}
        for case in order:
            round_times[case] = runner(case, k)[0]
            times[case].append(round_times[case])
        for case in ratios:
            ratios[case].append(round_times[case] / round_times["builtin"])
    return times, ratios, same, backends


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    results: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        site = work / "site"
        site.mkdir()
        install(site)
        results["cli"] = measure(lambda case, k: run_cli(work, site, case, k), args.repeat)
        sys.path.insert(0, str(site))  # the packages, installed for this process too
        from appell.scenario import load_scenario

        def run_warm(case: str, k: int) -> tuple[float, np.ndarray, dict[str, Any]]:
            sol = load_scenario(write_case(work, case, f"warm_{case}_{k}", 20.0, 1)).run()
            return float(sol.meta["wall_time"]), sol.x, sol.meta

        results["warm"] = measure(run_warm, args.repeat)
    runs = {
        "cli": "appell simulate in a fresh process, 1000 s at dt = 1e-3 (10^6 steps, every 100th saved)",
        "warm": "the scenario's run in this process, warm kernels, 20 s at dt = 1e-3 (20,000 steps, all saved)",
    }
    result: dict[str, Any] = {
        "benchmark": "plugins",
        "scenario": "Table 3 set 2 (v* = 5 m/s, 8 deg, gains (72)), PD law, RK4",
        "repeat": args.repeat,
        "machine": machine_info(ROOT),
        "target_ratio": 1.2,
    }
    lines = [
        "# Plug-in solver and controller against the built-in ones (issue #23)",
        "",
        f"{result['scenario']}; median of {args.repeat} interleaved rounds after a warm-up; "
        "ratio = plug-in / built-in in the same round (target <= 1.2).",
        "",
        "| measurement | case | method | controller | backend | same numbers | median wall (ms) | ratio |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for kind, (times, ratios, same, backends) in results.items():
        result[kind] = {
            "run": runs[kind],
            "backend": backends,
            "bit_for_bit_as_builtin": same,
            "wall_time_s": {c: {"median": statistics.median(v), "all": v} for c, v in times.items()},
            "ratio_to_builtin": {c: {"median": statistics.median(v), "all": v} for c, v in ratios.items()},
        }
        for case, (method, controller) in CASES.items():
            ratio = "1" if case == "builtin" else f"{statistics.median(ratios[case]):.3f}"
            lines.append(
                f"| {kind} | {case} | {method} | {controller} | {backends[case]} | {same[case]} | "
                f"{1e3 * statistics.median(times[case]):.1f} | {ratio} |"
            )
    lines += ["", *(f"* {k}: {v}" for k, v in runs.items()), "", f"Machine: {result['machine']}", ""]
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "plugins.json").write_text(json.dumps(result, indent=2) + "\n")
    (RESULTS / "plugins.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
