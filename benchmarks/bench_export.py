"""The exported C controllers (issue #26): flash and RAM from ``size``, and the step time on this machine.

For each law (the PD law (72) of Table 3 set 2, the same with torque and flywheel limits, the
LQR state feedback at 5 m/s, the PD law sampled at 500 Hz with one sample of delay, the DC
motors of ``table3-set2-small-motor``, the gain-scheduled path follower of ``lane-change``
with its tables, and the PD law at 500 Hz with one sample of delay on the EKF of an IMU and
three encoders, ``table3-set2-ekf``, whose ``y`` is the sensors' readings):

* the time ``export_c`` takes (translation and writing) and the time ``gcc -std=c99 -O2 -c``
  takes;
* ``size`` of the object built with ``-Os`` and with ``-O2``: ``text`` is what goes to flash
  (code and the ``static const`` tables), ``data + bss`` the static RAM (zero: no mutable
  globals); ``sizeof(appell_control_state)`` is the RAM the caller owns; ``-fstack-usage``
  gives each function's frame, whose sum bounds the step's stack;
* the step time: a C harness (``-O2``) calls ``appell_control_step`` over 1,000 states of the
  run (the sampled law takes a sample at every call; the EKF loop gets the readings of the
  first 1,000 samples of its run, each call one filter step and one law step), ``--repeat``
  passes, best pass, in ns per
  call; beside it one call through ``ctypes`` (:meth:`appell.export.CController.step`), what
  the software-in-the-loop run pays.

Run from the repository root::

    PYTHONPATH=src python3 benchmarks/bench_export.py            # --repeat 20

Output: ``benchmarks/results/export.json``, ``export.md``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np
from _machine import RESULTS, ROOT, cpu_name, machine_info

_HARNESS = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "appell_controller.h"

int main(int argc, char **argv)
{
    int k, r, reps = atoi(argv[2]);
    long n = 0;
    double *buf, best = 1e300, sink = 0.0, u[APPELL_N_U];
    FILE *f = fopen(argv[1], "rb");
    appell_control_state s;
    fseek(f, 0, SEEK_END);
    n = ftell(f) / (long)sizeof(double) / (APPELL_N_Y + 1);
    fseek(f, 0, SEEK_SET);
    buf = malloc(sizeof(double) * (size_t)n * (APPELL_N_Y + 1));
    if (fread(buf, sizeof(double), (size_t)n * (APPELL_N_Y + 1), f) == 0) return 1;
    fclose(f);
    appell_control_init(&s);
    for (r = 0; r < reps; ++r) {
        struct timespec a, b;
        double dt;
        clock_gettime(CLOCK_MONOTONIC, &a);
        for (k = 0; k < n; ++k) {
            const double *row = buf + (long)k * (APPELL_N_Y + 1);
            appell_control_step(&s, row[0], row + 1, u);
            sink += u[0];
        }
        clock_gettime(CLOCK_MONOTONIC, &b);
        dt = (double)(b.tv_sec - a.tv_sec) * 1e9 + (double)(b.tv_nsec - a.tv_nsec);
        if (dt < best) best = dt;
    }
    printf("%.3f %zu %g\n", best / (double)n, sizeof(appell_control_state), sink);
    return 0;
}
"""


def _size(obj: Path) -> dict[str, int]:
    out = subprocess.run(["size", str(obj)], capture_output=True, text=True, check=True).stdout.splitlines()[1]
    text, data, bss = (int(v) for v in out.split()[:3])
    return {"text": text, "data": data, "bss": bss}


def _laws() -> dict[str, tuple[object, object, np.ndarray, np.ndarray]]:
    """(model, law, times, states) per row: the states of the law's own run (1,000 of them)."""
    from appell.control import PD, lqr_full_state
    from appell.control.limits import Saturated
    from appell.control.sampled import Sampled
    from appell.scenario import load_scenario

    rows = {}
    for name, scenario, wrap in (
        ("pd_set2", "table3-set2", None),
        ("saturated_pd", "table3-set2", "sat"),
        ("lqr", "table3-set2", "lqr"),
        ("sampled_pd_500hz_delay1", "table3-set2", "sampled"),
        ("motors_small", "table3-set2-small-motor", None),
        ("path_follower_lane_change", "lane-change", None),
    ):
        sc = load_scenario(scenario)
        model, _, law = sc.build()
        if wrap == "sat":
            law = Saturated(PD(), torque_limit=10.0, flywheel_rate_limit=150.0).bind(model)
        elif wrap == "lqr":
            law = lqr_full_state(model, speed=5.0).controller
        elif wrap == "sampled":
            law = Sampled(law, 500.0, delay_samples=1).bind(model)
        sol = sc.run()
        t = np.asarray(sol.t)
        pick = np.linspace(0, len(t) - 1, 1000).astype(int)
        rows[name] = (model, law, t[pick], np.asarray(sol.x)[pick])
    rows["ekf_pd_500hz_delay1"] = _ekf_row()
    return rows


def _ekf_row() -> tuple[object, object, np.ndarray, np.ndarray]:
    """The EKF loop: the readings of its first 1,000 samples (from its own compiled run)."""
    from appell.export import simulated_readings
    from appell.scenario import load_scenario
    from appell.simulate import simulate

    model, x0, law = load_scenario("table3-set2-ekf").build()
    law = law.bind(model)
    dt, n = 1e-3, 1000
    sol = simulate(model, x0, 2 * n * dt, dt, controller=law, method="rk4")
    X = np.asarray(sol.x)
    U = np.column_stack([np.asarray(sol[name]) for name in model.input_names])
    sensors = simulated_readings(model, law)
    t = np.arange(n) / law.rate_hz
    Y = np.array([sensors.read(t[k], k, X[2 * k], U[2 * k - 1] if k else np.zeros(3)) for k in range(n)])
    return model, (law, x0, sensors), t, Y


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=20)
    args = ap.parse_args()

    from appell.export import SOURCE, export_c, load_c

    gcc = shutil.which("gcc") or "cc"
    results: dict[str, dict[str, object]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, (model, law, t, X) in _laws().items():
            folder = Path(tmp) / name
            readings = None
            if isinstance(law, tuple):  # the EKF loop: its initial estimate and its sensors
                law, x0, readings = law
                started = time.perf_counter()
                done = export_c(model, law, out=folder, x0=x0)
            else:
                started = time.perf_counter()
                done = export_c(model, law, out=folder)
            export_s = time.perf_counter() - started
            started = time.perf_counter()
            subprocess.run([gcc, "-std=c99", "-O2", "-c", SOURCE, "-o", "o2.o"], cwd=folder, check=True)
            compile_s = time.perf_counter() - started
            subprocess.run(
                [gcc, "-std=c99", "-Os", "-fstack-usage", "-c", SOURCE, "-o", "os.o"], cwd=folder, check=True
            )
            # every function's frame added up: a bound on the deepest call chain's stack
            stack = sum(int(line.split("\t")[1]) for line in (folder / "os.su").read_text().splitlines() if line)
            (folder / "harness.c").write_text(_HARNESS)
            subprocess.run(
                [gcc, "-O2", "-o", "harness", "harness.c", SOURCE, "-lm"], cwd=folder, check=True, capture_output=True
            )
            np.ascontiguousarray(np.column_stack([t, X]), dtype=float).tofile(folder / "states.bin")
            line = subprocess.run(
                [str(folder / "harness"), str(folder / "states.bin"), str(args.repeat)],
                capture_output=True,
                text=True,
                check=True,
            ).stdout.split()
            c = load_c(folder, readings=readings).bind(model)
            started = time.perf_counter()
            for tk, xk in zip(t, X):
                c.step(tk, xk)
            ctypes_ns = (time.perf_counter() - started) / len(t) * 1e9
            results[name] = {
                "controller": done.description,
                "source_lines": len((folder / SOURCE).read_text().splitlines()),
                "export_s": export_s,
                "compile_O2_s": compile_s,
                "size_Os": _size(folder / "os.o"),
                "size_O2": _size(folder / "o2.o"),
                "state_struct_bytes": int(line[1]),
                "stack_bytes_Os_bound": stack,
                "step_ns": float(line[0]),
                "ctypes_step_ns": ctypes_ns,
            }
    out = {**machine_info(ROOT), "cpu": cpu_name(), "compiler": gcc, "repeat": args.repeat, "laws": results}
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "export.json").write_text(json.dumps(out, indent=2) + "\n")
    lines = [
        f"# Exported C controllers ({cpu_name()}, gcc -O2 harness, best of {args.repeat})",
        "",
        "| law | C lines | flash -Os (B) | flash -O2 (B) | static RAM (B) | state (B) | stack -Os (B, bound) "
        "| step (ns) | via ctypes (ns) | export (s) | gcc -O2 -c (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, r in results.items():
        os_, o2 = r["size_Os"], r["size_O2"]
        lines.append(
            f"| {name} | {r['source_lines']} | {os_['text']} | {o2['text']} | {os_['data'] + os_['bss']} | "  # type: ignore[index]
            f"{r['state_struct_bytes']} | {r['stack_bytes_Os_bound']} | {r['step_ns']:.0f} | "
            f"{r['ctypes_step_ns']:.0f} | {r['export_s']:.2f} | {r['compile_O2_s']:.2f} |"
        )
    text = "\n".join(lines) + "\n"
    (RESULTS / "export.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
