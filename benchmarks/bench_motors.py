"""Cost of DC motors in the compiled loop: Table 3 set 2 through motors against the plain PD run.

Rows, each a 20 s RK4 run at dt = 1e-3 (warm: compiled beforehand), best of ``--repeat``,
interleaved so both see the same machine load:

* ``pd`` — the PD law (72), ideal torques (the reference of the ratios);
* ``motors`` — the same law through :class:`appell.actuators.Actuated` with a DC motor on each
  of the three inputs (back-EMF from the shaft speeds, current and supply limits; generous:
  no motor saturates, so the trajectory is the PD run's and only the cost differs);
* ``small_motor`` — the shipped ``table3-set2-small-motor`` (the balancing motor saturates and
  the run falls at about 8 s: shorter, so its ratio is per simulated second).

The compiled loop's own time (``meta["wall_time"]``) is reported beside the wall time of
``simulate``. Also the post-run work (:meth:`Actuated.annotate`: the motor columns and the saturation report)
as a fraction of the motor run. Run from the repository root::

    PYTHONPATH=src python3 benchmarks/bench_motors.py            # --repeat 5

Output: ``benchmarks/results/motors.json``, ``motors.md``.
"""

from __future__ import annotations

import argparse
import json
import time

from _machine import RESULTS, ROOT, machine_info


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()

    from appell.actuators import Actuated, DCMotor
    from appell.scenario import load_scenario
    from appell.simulate import simulate

    model, x0, law = load_scenario("table3-set2").build()
    motors = {
        "M_w": DCMotor(0.2, 1e-4, 0.05, 5.0, 1e-5, 48.0, 40.0),
        "M_b": DCMotor(0.2, 1e-4, 0.05, 5.0, 1e-5, 96.0, 40.0),
        "M_s": DCMotor(0.2, 1e-4, 0.05, 5.0, 1e-5, 48.0, 40.0),
    }
    actuated = Actuated(law, motors).bind(model)
    small = load_scenario("table3-set2-small-motor")
    s_model, s_x0, s_law = small.build()
    runs = {
        "pd": lambda: simulate(model, x0, 20.0, 1e-3, controller=law),
        "motors": lambda: simulate(model, x0, 20.0, 1e-3, controller=actuated),
        "small_motor": lambda: simulate(s_model, s_x0, 20.0, 1e-3, controller=s_law),
    }
    sols = {k: f() for k, f in runs.items()}  # warm-up: compile every kernel
    best = dict.fromkeys(runs, float("inf"))
    kernel = dict.fromkeys(runs, float("inf"))  # the compiled loop alone (meta["wall_time"])
    for _ in range(args.repeat):
        for k, f in runs.items():
            t = time.perf_counter()
            run = f()
            best[k] = min(best[k], time.perf_counter() - t)
            kernel[k] = min(kernel[k], float(run.meta["wall_time"]))
    sol = sols["motors"]
    t = time.perf_counter()
    for _ in range(args.repeat):
        actuated.annotate(sol)
    annotate = (time.perf_counter() - t) / args.repeat
    per_second = {k: best[k] / float(sols[k].t_final) for k in runs}
    result = {
        **machine_info(ROOT),
        "repeat": args.repeat,
        "wall_s": best,
        "kernel_s": kernel,
        "kernel_ratio_motors_to_pd": kernel["motors"] / kernel["pd"],
        "simulated_s": {k: float(s.t_final) for k, s in sols.items()},
        "status": {k: s.status for k, s in sols.items()},
        "backend": {k: s.meta["backend"] for k, s in sols.items()},
        "ratio_motors_to_pd": best["motors"] / best["pd"],
        "ratio_small_motor_to_pd_per_simulated_s": per_second["small_motor"] / per_second["pd"],
        "annotate_s": annotate,
        "annotate_fraction_of_motor_run": annotate / best["motors"],
        "motors_saturated": {k: v["saturated"] for k, v in sol.meta["motors"].items()},
    }
    lines = [
        "# DC motors in the compiled loop (Table 3 set 2, 20 s, RK4, dt = 1e-3)",
        "",
        f"commit {result['commit']}, {result['machine']}, best of {args.repeat}",
        "",
        "| run | wall (ms) | compiled loop (ms) | simulated (s) | status | ratio to the PD run (per simulated s) |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for k in runs:
        lines.append(
            f"| {k} | {1e3 * best[k]:.1f} | {1e3 * kernel[k]:.1f} | {sols[k].t_final:g} | {sols[k].status} | "
            f"{per_second[k] / per_second['pd']:.2f} |"
        )
    lines += [
        "",
        f"post-run motor columns and report: {1e3 * annotate:.1f} ms ({100 * annotate / best['motors']:.1f} %)",
    ]
    print("\n".join(lines))
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "motors.json").write_text(json.dumps(result, indent=2) + "\n")
    (RESULTS / "motors.md").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
