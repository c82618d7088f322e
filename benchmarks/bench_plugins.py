"""Plug-in solvers and controllers run at the compiled speed of the built-in ones (issue #23).

A tableau solver and a controller, each in a separately installed package (the layout
``pip install`` writes: the module beside a ``*.dist-info`` with its ``entry_points.txt``, on
``PYTHONPATH``), are run from a scenario file through ``appell simulate`` in fresh processes:

* ``classic4`` — the classical RK4 tableau registered from the package
  (``appell.solvers`` entry point, the package of ``docs/howto/add-a-solver.md``), against
  the built-in ``method = "rk4"``;
* ``pd_plugin`` — a controller factory returning the model's PD law
  (``appell.controllers`` entry point), against the built-in ``[controller] type = "pd"``.

The run: Table 3 set 2 of the seed paper (v* = 5 m/s, theta0 = gamma0 = psi0 = 8 deg, the
gains (72)), 20 s at dt = 1e-3 (20,000 RK4 steps), saving every step. The time of a run is the
integration's ``wall_time`` that ``appell simulate`` records in the written solution (the
compiled kernel's loop with its saving; process start, model loading and writing are left
out). Each case runs once to warm numba's cache, then ``--repeat`` times interleaved with the
others; the median is reported, with its ratio to the built-in case of the same round (target
<= 1.2). Every plug-in run is also checked to give the built-in run's numbers bit for bit.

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
t_final = 20.0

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


def run_case(work: Path, site: Path, case: str, k: int) -> tuple[float, np.ndarray, dict[str, Any]]:
    method, controller = CASES[case]
    name = f"{case}_{k}"
    (work / f"{name}.toml").write_text(SCENARIO.format(method=method, controller=controller, name=name))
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        site = work / "site"
        site.mkdir()
        install(site)
        times: dict[str, list[float]] = {c: [] for c in CASES}
        ratios: dict[str, list[float]] = {c: [] for c in CASES if c != "builtin"}
        ref_x: np.ndarray | None = None
        same: dict[str, bool] = {}
        backends: dict[str, str] = {}
        for case in CASES:  # warm numba's cache of every run module
            _, x, meta = run_case(work, site, case, -1)
            backends[case] = meta["backend"]
            if case == "builtin":
                ref_x = x
            same[case] = bool(ref_x is not None and np.array_equal(x, ref_x))
        for k in range(args.repeat):
            order = list(CASES) if k % 2 == 0 else list(reversed(CASES))
            round_times = {}
            for case in order:
                wall, _, _ = run_case(work, site, case, k)
                round_times[case] = wall
                times[case].append(wall)
            for case in ratios:
                ratios[case].append(round_times[case] / round_times["builtin"])
    result = {
        "benchmark": "plugins",
        "run": "Table 3 set 2, 20 s at dt = 1e-3 (20,000 RK4 steps), saved every step, through `appell simulate`",
        "repeat": args.repeat,
        "machine": machine_info(ROOT),
        "backend": backends,
        "bit_for_bit_as_builtin": same,
        "wall_time_s": {c: {"median": statistics.median(v), "all": v} for c, v in times.items()},
        "ratio_to_builtin": {c: {"median": statistics.median(v), "all": v} for c, v in ratios.items()},
        "target_ratio": 1.2,
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "plugins.json").write_text(json.dumps(result, indent=2) + "\n")
    lines = [
        "# Plug-in solver and controller against the built-in ones (issue #23)",
        "",
        f"{result['run']}; median of {args.repeat} interleaved rounds after a warm-up; "
        "ratio = plug-in / built-in in the same round (target <= 1.2).",
        "",
        "| case | method | controller | backend | same numbers | median wall (ms) | ratio |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for case, (method, controller) in CASES.items():
        ratio = "1" if case == "builtin" else f"{result['ratio_to_builtin'][case]['median']:.3f}"
        lines.append(
            f"| {case} | {method} | {controller} | {backends[case]} | {same[case]} | "
            f"{1e3 * result['wall_time_s'][case]['median']:.2f} | {ratio} |"
        )
    lines += ["", f"Machine: {result['machine']}", ""]
    (RESULTS / "plugins.md").write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
