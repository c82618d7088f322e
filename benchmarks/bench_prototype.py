"""Cost of the prototype's loop (issue #24): sampled control (and, as they land, sensors, estimator, motors).

Every row is one 20 s run of Table 3 set 2 (v* = 5 m/s, theta0 = gamma0 = psi0 = 8 deg, the
PD gains (72)) with RK4 at dt = 1e-3, compiled and warm (the kernels loaded beforehand),
timed beside the continuous PD run in the same process, interleaved, best of ``--repeat``, in
process CPU time (the ratios; a shared machine's wall clock counts the waits for a core) and
wall time:

* ``pd`` — the continuous PD law (the reference, called at every RK4 stage);
* ``sampled-500-d1`` — :class:`appell.control.Sampled` ``(PD(), 500 Hz, delay_samples=1)``:
  the law every second step, its command held and applied one sample late, the per-sample
  log kept (``<input>_cmd`` columns) — target: within 1.5x of the PD run;
* ``sampled-1000`` — the same at 1 kHz without delay (the law at every step);
* ``ekf-500-d1`` / ``ekf-1000-d1`` — the same sampled law on the estimate of
  :class:`appell.estimation.EKF` (the default IMU and encoders, issue #24 item 4; its step
  compiled into the kernel) — target: within 5x of the PD run;
* ``ekf-motors-500-d1`` — the shipped ``table3-set2-ekf`` scenario (500 Hz, one sample of
  delay, the EKF on the default sensors, calibrated biases) plus a ``[motors]`` table of
  generous DC motors on all three inputs (:data:`MOTORS`: none saturates), built from the
  scenario as ``appell simulate`` builds it; its post-run motor columns and report included —
  target: within 5x of the PD run;
* ``sampled-500-d1-batch`` — 64 such runs in one ``simulate_batch`` (per-run kernels; the
  lanes refuse a controller with memory), per run, against 64 PD runs on the per-run kernel.

Targets are reported, not asserted. Run from the repository root::

    PYTHONPATH=src python3 benchmarks/bench_prototype.py       # --repeat 7

Results: ``benchmarks/results/prototype.json`` and ``prototype.md``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time
from collections.abc import Callable
from typing import Any

# OpenMP's idle workers spin after the batch row; in process CPU time they would count in the
# rows timed next (set before numba loads its threading layer)
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np
from _machine import RESULTS, ROOT, machine_info

#: The issue's target: a sampled run costs at most this many PD runs.
TARGET_RATIO = 1.5
#: ... and a sampled run on the EKF at most this many (issue #24, "compiled").
EKF_TARGET_RATIO = 5.0


#: The ``[motors]`` table of the ``ekf-motors`` row: bench_motors.py's generous motors.
MOTORS = {
    name: {
        "resistance": 0.2,
        "inductance": 1e-4,
        "torque_constant": 0.05,
        "gear_ratio": 5.0,
        "rotor_inertia": 1e-5,
        "voltage_limit": volts,
        "current_limit": 40.0,
    }
    for name, volts in (("M_w", 48.0), ("M_b", 96.0), ("M_s", 48.0))
}


def _ekf_motors_scenario() -> tuple[Any, Any, Any]:
    """The shipped ``table3-set2-ekf`` scenario with :data:`MOTORS` as its ``[motors]`` table, built."""
    import tomllib

    from appell.scenario.core import Scenario
    from appell.scenario.files import resolve_input_file, shipped_scenarios

    path = resolve_input_file("table3-set2-ekf", shipped_scenarios(), "scenario")
    data = tomllib.loads(path.read_text(encoding="utf-8"))
    data["motors"] = MOTORS
    return Scenario.model_validate(data).build()


def _interleaved(runs: dict[str, Callable[[], Any]], repeat: int) -> tuple[dict[str, float], dict[str, float]]:
    """Best wall and process CPU time of each run, the runs taken in turn ``repeat`` times.

    On a shared machine the wall clock counts the time the process waits for a core; the CPU
    time (``time.process_time``) does not, so the ratios are taken from it.
    """
    wall = {k: math.inf for k in runs}
    cpu = {k: math.inf for k in runs}
    for _ in range(repeat):
        for key, fn in runs.items():
            t, c = time.perf_counter(), time.process_time()
            fn()
            wall[key] = min(wall[key], time.perf_counter() - t)
            cpu[key] = min(cpu[key], time.process_time() - c)
    return wall, cpu


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--batch", type=int, default=64, help="runs of the batch rows")
    args = ap.parse_args()

    from appell._atomic import atomic_write_text
    from appell.control import PD, Sampled
    from appell.estimation import EKF
    from appell.models.unicycle import Unicycle
    from appell.simulate import simulate, simulate_batch

    model = Unicycle()
    deg = math.radians(8.0)
    x0 = model.initial_state(speed=5.0, theta=deg, gamma=deg, psi=deg)
    X0 = np.repeat(x0[None], args.batch, axis=0)
    controllers = {
        "pd": PD().bind(model),
        "sampled-500-d1": Sampled(PD(), 500.0, 1).bind(model),
        "sampled-1000": Sampled(PD(), 1000.0).bind(model),
        "ekf-500-d1": Sampled(PD(), 500.0, 1, estimator=EKF(model)).bind(model),
        "ekf-1000-d1": Sampled(PD(), 1000.0, 1, estimator=EKF(model)).bind(model),
    }
    runs: dict[str, Callable[[], Any]] = {
        key: (lambda c=c: simulate(model, x0, 20.0, 1e-3, controller=c)) for key, c in controllers.items()
    }
    m_model, m_x0, m_law = _ekf_motors_scenario()
    runs["ekf-motors-500-d1"] = lambda: simulate(m_model, m_x0, 20.0, 1e-3, controller=m_law)
    runs["pd-batch"] = lambda: simulate_batch(model, X0, 20.0, 1e-3, controller=controllers["pd"], lanes=False)
    runs["sampled-500-d1-batch"] = lambda: simulate_batch(
        model, X0, 20.0, 1e-3, controller=controllers["sampled-500-d1"]
    )
    status = {key: fn() for key, fn in runs.items()}  # warm-up: compile or load every kernel
    wall, cpu = _interleaved(runs, args.repeat)
    rows = {  # label, the run, its reference
        "pd": ("continuous PD law (72), at every RK4 stage", "pd", "pd"),
        "sampled-500-d1": ("Sampled(PD(), 500 Hz, 1 sample of delay)", "sampled-500-d1", "pd"),
        "sampled-1000": ("Sampled(PD(), 1 kHz)", "sampled-1000", "pd"),
        "ekf-500-d1": ("Sampled(PD(), 500 Hz, 1 delay) on an EKF (IMU, 3 encoders)", "ekf-500-d1", "pd"),
        "ekf-1000-d1": ("Sampled(PD(), 1 kHz, 1 delay) on an EKF (IMU, 3 encoders)", "ekf-1000-d1", "pd"),
        "ekf-motors-500-d1": (
            "sampled + EKF + motors: table3-set2-ekf (500 Hz, 1 delay) with [motors] on all three inputs",
            "ekf-motors-500-d1",
            "pd",
        ),
        "sampled-500-d1-batch": (
            f"{args.batch} x Sampled(PD(), 500 Hz, 1 delay) (vs {args.batch} PD runs, per-run kernel)",
            "sampled-500-d1-batch",
            "pd-batch",
        ),
    }
    result: dict[str, Any] = {
        **machine_info(ROOT),
        "repeat": args.repeat,
        "batch": args.batch,
        "target_ratio": TARGET_RATIO,
        "ekf_target_ratio": EKF_TARGET_RATIO,
        "rows": {
            key: {
                "label": label,
                "wall_s": wall[run],
                "cpu_s": cpu[run],
                "reference_wall_s": wall[ref],
                "reference_cpu_s": cpu[ref],
                "ratio": cpu[run] / cpu[ref],
                "wall_ratio": wall[run] / wall[ref],
                "status": getattr(status[key], "status", None)
                if not key.endswith("batch")
                else dict(status[key].counts()),
            }
            for key, (label, run, ref) in rows.items()
        },
    }
    md = [
        "# The prototype's loop: cost against the continuous PD run (benchmarks/bench_prototype.py)",
        "",
        f"commit {result['commit'][:10]}, {result['machine']}, Python {result['python']}; "
        f"best of {args.repeat}, interleaved",
        "",
        "| 20 s run of Table 3 set 2 (RK4, dt = 1e-3) | CPU (ms) | / PD (CPU) | wall (ms) | / PD (wall) |",
        "|---|---|---|---|---|",
    ]
    for row in result["rows"].values():
        md.append(
            f"| {row['label']} | {row['cpu_s'] * 1e3:.2f} | {row['ratio']:.2f} | {row['wall_s'] * 1e3:.2f} | "
            f"{row['wall_ratio']:.2f} |"
        )
    md += [
        "",
        f"targets: a sampled run within {TARGET_RATIO}x of the PD run, with the EKF within {EKF_TARGET_RATIO}x "
        "(the CPU-time ratio; reported, not asserted)",
        "",
    ]
    out = RESULTS / "prototype.json"
    atomic_write_text(out, json.dumps(result, indent=2) + "\n")
    atomic_write_text(out.with_suffix(".md"), "\n".join(md))
    print("\n".join(md))
    print(f"written {out} (and .md)")


if __name__ == "__main__":
    main()
