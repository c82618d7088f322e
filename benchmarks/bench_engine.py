"""Speed of the Gibbs–Appell engine on the unicycle of the seed paper (eqs. 19, 51).

Measures, on this machine:

* the cold symbolic derivation ``Unicycle.derive()`` in a fresh process with an empty
  cache directory, beside the KanesMethod derivation of ``tests/kane_unicycle.py``
  (also in fresh processes, same run);
* the first use (``symbolic()`` + ``numeric_code()`` into an empty cache) and the cached
  load in a fresh process (derivation and code generation disabled, so a miss fails);
* the operation counts of ``M`` and ``F`` (eq. 51) before and after common-subexpression
  elimination, and those the code generator reports (``numeric_code()["ops"]``);
* one ``rhs`` call for a single state, and per state for a batch of 10,000.

Targets (reported, not asserted): cold derivation no slower than Kane's; cached load
< 2 s; batched rhs < 2 µs/state.

Run from the repository root::

    PYTHONPATH=src python3 benchmarks/bench_engine.py [--repeat 3] [--batch 10000]

Results go to ``benchmarks/results/engine.json``.

With ``--model bicycle`` it measures the Whipple bicycle (Meijaard et al. 2007) in the implicit
form instead: in each fresh process both the cold ``AppellMethod`` derivation
(``WhippleBicycle.build()``, then ``derive()``) and sympy's ``KanesMethod`` on the bicycle of
``sympy/physics/mechanics/tests/test_kane3.py`` (its setup and ``kanes_equations``, executed
from that file), in alternating order; the code generation (first ``numeric_code()``), the
operation counts before/after CSE, and the cached load in a fresh process. Targets: the
AppellMethod derivation no slower than KanesMethod's; cached load < 1 s. Results go to
``benchmarks/results/engine_bicycle.json``::

    PYTHONPATH=src python3 benchmarks/bench_engine.py --model bicycle --repeat 3
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from _machine import cpu_name

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
TESTS = ROOT / "tests"
DEFAULT_OUTPUT = ROOT / "benchmarks" / "results" / "engine.json"

TARGET_CACHED_LOAD_S = 2.0
TARGET_BATCH_US = 2.0

_COLD_DERIVE = r"""
import json, time
t0 = time.perf_counter()
from appell.models.unicycle import Unicycle
import sympy
import sympy.physics.mechanics  # imported before timing, as the Kane script's import does
import appell.mechanics.appell
t1 = time.perf_counter()
result = Unicycle.derive()
t2 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "derive_s": t2 - t1,
                  "engine_timings": result.extras.get("timings", {})}))
"""

_COLD_BUILD = r"""
import json, time
from appell.models.unicycle import Unicycle
import sympy
import sympy.physics.mechanics  # imported before timing, as the Kane script's import does
import appell.mechanics.appell
t1 = time.perf_counter()
method, _ = Unicycle.build()
t2 = time.perf_counter()
print(json.dumps({"build_s": t2 - t1}))
"""

_KANE = r"""
import json, time
t0 = time.perf_counter()
from kane_unicycle import derive_kane
t1 = time.perf_counter()
k = derive_kane()
t2 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "derive_s": k.derive_seconds,
                  "lambdify_s": k.lambdify_seconds, "total_s": t2 - t1}))
"""

_FIRST_USE = r"""
import json, time
from appell.models.unicycle import Unicycle
t1 = time.perf_counter()
Unicycle.symbolic()
t2 = time.perf_counter()
Unicycle.numeric_code()
t3 = time.perf_counter()
print(json.dumps({"symbolic_s": t2 - t1, "numeric_code_s": t3 - t2}))
"""

_CACHED_LOAD = r"""
import json, time
t0 = time.perf_counter()
from appell.models.unicycle import Unicycle
def refuse(cls):
    raise RuntimeError("cache miss: a derivation was attempted")
Unicycle.derive = classmethod(refuse)
Unicycle._generate = classmethod(refuse)
t1 = time.perf_counter()
Unicycle.symbolic()
t2 = time.perf_counter()
model = Unicycle()
model.rhs(model.operating_point(1.0), [0.0, 0.0, 0.0])
t3 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "symbolic_s": t2 - t1, "numeric_s": t3 - t2}))
"""


_KANE3 = r"""
import inspect, textwrap
import sympy.physics.mechanics.tests.test_kane3 as _t3

def kane3_kanes_equations():
    # the test's own setup, executed up to and including KM.kanes_equations(BL, FL)
    src = inspect.getsource(_t3.test_bicycle)
    body = src.split("def test_bicycle():", 1)[1]
    end = body.index("(fr, frstar) = KM.kanes_equations(BL, FL)") + len("(fr, frstar) = KM.kanes_equations(BL, FL)")
    code = textwrap.dedent(body[:end])
    ns = dict(vars(_t3))
    t0 = time.perf_counter()
    exec(compile(code, "test_kane3_setup", "exec"), ns)
    return time.perf_counter() - t0
"""

_BICYCLE_COLD = (
    r"""
import json, sys, time
import sympy
import sympy.physics.mechanics
import appell.mechanics.appell
from appell.models.bicycle import WhippleBicycle
"""
    + _KANE3
    + r"""
order = sys.argv[1]
out = {"order": order}
def appell():
    t0 = time.perf_counter()
    method, _ = WhippleBicycle.build()
    t1 = time.perf_counter()
    out["appell_build_s"] = t1 - t0
    out["engine_timings"] = dict(method.timings)
    t1 = time.perf_counter()
    WhippleBicycle.derive()
    out["appell_derive_s"] = time.perf_counter() - t1
def kane():
    out["kane3_s"] = kane3_kanes_equations()
for step in ((appell, kane) if order == "appell-first" else (kane, appell)):
    step()
print(json.dumps(out))
"""
)

_BICYCLE_FIRST_USE = r"""
import json, time
from appell.models.bicycle import WhippleBicycle
t1 = time.perf_counter()
WhippleBicycle.symbolic()
t2 = time.perf_counter()
code = WhippleBicycle.numeric_code()
t3 = time.perf_counter()
print(json.dumps({"symbolic_s": t2 - t1, "numeric_code_s": t3 - t2, "ops": code["ops"]}))
"""

_BICYCLE_CACHED = r"""
import json, sys, time
t0 = time.perf_counter()
from appell.models.bicycle import WhippleBicycle
def refuse(cls):
    raise RuntimeError("cache miss: a derivation was attempted")
WhippleBicycle.derive = classmethod(refuse)
WhippleBicycle._generate = classmethod(refuse)
t1 = time.perf_counter()
model = WhippleBicycle()
model.rhs(model.operating_point(5.0))
t2 = time.perf_counter()
print(json.dumps({"import_s": t1 - t0, "load_and_first_rhs_s": t2 - t1, "sympy_imported": "sympy" in sys.modules}))
"""


def _run(script: str, cache_dir: Path, extra_path: Path | None = None, args: tuple[str, ...] = ()) -> dict[str, Any]:
    """Run ``script`` in a fresh interpreter; return its JSON line and the wall time."""
    env = dict(os.environ, APPELL_CACHE_DIR=str(cache_dir))
    paths = [str(SRC)] + ([str(extra_path)] if extra_path else [])
    env["PYTHONPATH"] = os.pathsep.join([*paths, env.get("PYTHONPATH", "")])
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", script, *args], env=env, capture_output=True, text=True, check=False)
    wall = time.perf_counter() - t0
    if out.returncode != 0:
        raise RuntimeError(f"benchmark subprocess failed:\n{out.stderr}")
    data = json.loads(out.stdout.strip().splitlines()[-1])
    data["process_wall_s"] = wall
    return data


def _summary(values: list[float]) -> dict[str, float]:
    return {"min": min(values), "median": statistics.median(values), "max": max(values)}


def _time_call(fn: Any, min_time: float = 0.5, repeat: int = 7) -> float:
    """Median over ``repeat`` rounds of the mean time of ``fn()`` (seconds)."""
    fn()
    n = 1
    while True:
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        if time.perf_counter() - t0 > min_time / repeat:
            break
        n *= 2
    rounds = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        rounds.append((time.perf_counter() - t0) / n)
    return statistics.median(rounds)


def bench_derivation(repeat: int) -> dict[str, Any]:
    """Cold Appell derivation (build and derive) and Kane's, alternating, fresh processes."""
    derive, build, kane = [], [], []
    with tempfile.TemporaryDirectory(prefix="appell-bench-empty-") as empty:
        for _ in range(repeat):
            derive.append(_run(_COLD_DERIVE, Path(empty)))
            build.append(_run(_COLD_BUILD, Path(empty)))
            kane.append(_run(_KANE, Path(empty), TESTS))
        assert not any(Path(empty).iterdir()), "derive() must not write the cache"
    return {
        "appell_derive_s": _summary([d["derive_s"] for d in derive]),
        "appell_build_s": _summary([b["build_s"] for b in build]),
        "appell_engine_timings": derive[-1]["engine_timings"],
        "kane_derive_s": _summary([k["derive_s"] for k in kane]),
        "kane_lambdify_s": _summary([k["lambdify_s"] for k in kane]),
        "import_s": _summary([d["import_s"] for d in derive]),
    }


def bench_cache(repeat: int, cache_dir: Path) -> dict[str, Any]:
    """First use into an empty cache, then cached loads in fresh processes."""
    first = _run(_FIRST_USE, cache_dir)
    loads = [_run(_CACHED_LOAD, cache_dir) for _ in range(repeat)]
    total = [ld["symbolic_s"] + ld["numeric_s"] for ld in loads]
    return {
        "first_use_symbolic_s": first["symbolic_s"],
        "first_use_numeric_code_s": first["numeric_code_s"],
        "cached_symbolic_s": _summary([ld["symbolic_s"] for ld in loads]),
        "cached_numeric_s": _summary([ld["numeric_s"] for ld in loads]),
        "cached_load_s": _summary(total),
        "cached_import_s": _summary([ld["import_s"] for ld in loads]),
        "cached_process_wall_s": _summary([ld["process_wall_s"] for ld in loads]),
    }


def bench_ops() -> dict[str, Any]:
    """Operation counts of M and F (eq. 51) before/after CSE, and the generator's counts."""
    import sympy as sm

    from appell.models.unicycle import Unicycle

    sym = Unicycle.symbolic()
    code = Unicycle.numeric_code()
    M, F = list(sym.mass_matrix), list(sym.forcing)
    out: dict[str, Any] = {"generated": code["ops"]}
    for name, exprs in (("M", M), ("F", F), ("M+F", M + F)):
        before = int(sum(sm.count_ops(e) for e in exprs))
        repl, red = sm.cse(exprs, symbols=sm.numbered_symbols("_c"), optimizations="basic")
        after = int(sum(sm.count_ops(r) for _, r in repl) + sum(sm.count_ops(e) for e in red))
        out[name] = {"before_cse": before, "after_cse": after}
    return out


def bench_rhs(batch: int) -> dict[str, Any]:
    """rhs for one state and for a batch (µs per call / per state)."""
    from appell.models.unicycle import Unicycle

    model = Unicycle()
    rng = np.random.default_rng(0)
    X = model.operating_point(3.0) + rng.normal(0.0, 0.1, (batch, 14))
    U = rng.normal(0.0, 1.0, (batch, 3))
    x1, u1 = X[0], U[0]
    single = _time_call(lambda: model.rhs(x1, u1))
    batched = _time_call(lambda: model.rhs(X, U), min_time=2.0)
    out = {
        "single_state_us": single * 1e6,
        "batch_size": batch,
        "batch_call_ms": batched * 1e3,
        "batch_per_state_us": batched / batch * 1e6,
    }
    sys.path.insert(0, str(TESTS))
    try:
        from kane_unicycle import TABLE_2, derive_kane

        kane = derive_kane()
        out["kane_lambdified_single_state_us"] = _time_call(lambda: kane.rhs(x1, u1, TABLE_2)) * 1e6
    finally:
        sys.path.remove(str(TESTS))
    return out


def machine() -> dict[str, Any]:
    import sympy

    cpu = cpu_name()
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=False,
        ).stdout.strip()
    except OSError:
        commit = ""
    return {
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "sympy": sympy.__version__,
        "git_commit": commit,
        "date": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }


def _table(res: dict[str, Any]) -> str:
    d, c, r, o = res["derivation"], res["cache"], res["rhs"], res["ops"]
    kane = d["kane_derive_s"]["median"]
    derive = d["appell_derive_s"]["median"]
    build = d["appell_build_s"]["median"]
    load = c["cached_load_s"]["median"]
    per = r["batch_per_state_us"]

    def mark(ok: bool) -> str:
        return "met" if ok else "MISSED"

    rows = [
        (
            "cold Unicycle.derive() (fresh process)",
            f"{derive:.2f} s",
            f"<= Kane {kane:.2f} s: {mark(derive <= kane)}",
        ),
        (
            "  of which AppellMethod (Unicycle.build())",
            f"{build:.2f} s",
            f"<= Kane: {mark(build <= kane)}",
        ),
        ("KanesMethod derivation (tests/kane_unicycle.py)", f"{kane:.2f} s", ""),
        (
            "first use: symbolic() + numeric_code()",
            f"{c['first_use_symbolic_s'] + c['first_use_numeric_code_s']:.2f} s",
            "",
        ),
        (
            "cached load: symbolic() + numeric code + 1st rhs",
            f"{load:.3f} s",
            f"< {TARGET_CACHED_LOAD_S:g} s: {mark(load < TARGET_CACHED_LOAD_S)}",
        ),
        (
            "  (+ interpreter start and imports)",
            f"{c['cached_process_wall_s']['median'] - load:.2f} s",
            "",
        ),
        ("ops M before / after CSE", f"{o['M']['before_cse']} / {o['M']['after_cse']}", ""),
        ("ops F before / after CSE", f"{o['F']['before_cse']} / {o['F']['after_cse']}", ""),
        (
            "ops M+F before / after CSE (joint)",
            f"{o['M+F']['before_cse']} / {o['M+F']['after_cse']}",
            "",
        ),
        (
            "ops generated core (M, F, qdot)",
            f"{o['generated']['core'][0]} / {o['generated']['core'][1]}",
            "",
        ),
        (
            "ops generated jacobians",
            f"{o['generated']['jacobians'][0]} / {o['generated']['jacobians'][1]}",
            "",
        ),
        ("rhs, one state", f"{r['single_state_us']:.1f} µs", ""),
        (
            f"rhs, batch of {r['batch_size']}",
            f"{per:.3f} µs/state",
            f"< {TARGET_BATCH_US:g} µs: {mark(per < TARGET_BATCH_US)}",
        ),
    ]
    if "kane_lambdified_single_state_us" in r:
        rows.append(("Kane lambdified rhs, one state", f"{r['kane_lambdified_single_state_us']:.1f} µs", ""))
    w0 = max(len(a) for a, _, _ in rows)
    w1 = max(len(b) for _, b, _ in rows)
    lines = [f"{'quantity':<{w0}}  {'value':>{w1}}  target", "-" * (w0 + w1 + 30)]
    lines += [f"{a:<{w0}}  {b:>{w1}}  {t}" for a, b, t in rows]
    return "\n".join(lines)


def bench_bicycle(repeat: int) -> dict[str, Any]:
    """The Whipple bicycle: cold AppellMethod vs test_kane3's KanesMethod, codegen, cached load."""
    rows = []
    with tempfile.TemporaryDirectory(prefix="appell-bench-empty-") as empty:
        for k in range(repeat):
            order = "appell-first" if k % 2 == 0 else "kane-first"
            rows.append(_run(_BICYCLE_COLD, Path(empty), args=(order,)))
    with tempfile.TemporaryDirectory(prefix="appell-bench-cache-") as cache_dir:
        first = _run(_BICYCLE_FIRST_USE, Path(cache_dir))
        loads = [_run(_BICYCLE_CACHED, Path(cache_dir)) for _ in range(repeat)]
    build = [r["appell_build_s"] for r in rows]
    derive = [r["appell_derive_s"] for r in rows]
    kane = [r["kane3_s"] for r in rows]
    load = [ld["load_and_first_rhs_s"] for ld in loads]
    return {
        "runs": rows,
        "appell_build_s": _summary(build),
        "appell_derive_s": _summary(derive),
        "kane3_setup_and_kanes_equations_s": _summary(kane),
        "first_use_symbolic_s": first["symbolic_s"],
        "first_use_numeric_code_s": first["numeric_code_s"],
        "ops_before_after_cse": first["ops"],
        "cached_load_s": _summary(load),
        "cached_import_s": _summary([ld["import_s"] for ld in loads]),
        "cached_load_imports_sympy": any(ld["sympy_imported"] for ld in loads),
        "targets": {
            "appell_derivation_not_slower_than_kane": statistics.median(build) <= statistics.median(kane),
            "cached_load_below_1s": statistics.median(load) < 1.0,
        },
    }


def main(argv: list[str] | None = None) -> dict[str, Any]:
    """Run all measurements, write the JSON file and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="fresh processes per timing")
    parser.add_argument("--batch", type=int, default=10_000, help="states in the batched rhs")
    parser.add_argument("--output", type=Path, default=None)
    parser.add_argument("--model", choices=("unicycle", "bicycle"), default="unicycle")
    args = parser.parse_args(argv)
    if args.repeat < 1 or args.batch < 1:
        parser.error("--repeat and --batch must be positive")
    if args.model == "bicycle":
        output = args.output or DEFAULT_OUTPUT.with_name("engine_bicycle.json")
        res = {"machine": machine(), "repeat": args.repeat, "bicycle": bench_bicycle(args.repeat)}
        output.parent.mkdir(parents=True, exist_ok=True)
        output.write_text(json.dumps(res, indent=2) + "\n")
        b = res["bicycle"]
        print(f"AppellMethod (WhippleBicycle.build): {b['appell_build_s']['median']:.2f} s")
        print(f"  derive() incl. plain symbols:      {b['appell_derive_s']['median']:.2f} s")
        kane = b["kane3_setup_and_kanes_equations_s"]["median"]
        print(f"KanesMethod (test_kane3 setup + kanes_equations): {kane:.2f} s")
        gen = b["first_use_numeric_code_s"]
        print(f"code generation (first numeric_code): {gen:.2f} s, ops {b['ops_before_after_cse']}")
        print(f"cached load + first rhs: {b['cached_load_s']['median']:.3f} s; targets {b['targets']}")
        print(f"\nwritten to {output}")
        return res
    args.output = args.output or DEFAULT_OUTPUT

    results: dict[str, Any] = {"machine": machine(), "repeat": args.repeat}
    results["derivation"] = bench_derivation(args.repeat)
    with tempfile.TemporaryDirectory(prefix="appell-bench-cache-") as cache_dir:
        results["cache"] = bench_cache(args.repeat, Path(cache_dir))
        os.environ["APPELL_CACHE_DIR"] = cache_dir  # the in-process numbers load from it
        results["ops"] = bench_ops()
        results["rhs"] = bench_rhs(args.batch)
    d, c, r = results["derivation"], results["cache"], results["rhs"]
    results["targets"] = {
        "cold_derivation_not_slower_than_kane": (d["appell_derive_s"]["median"] <= d["kane_derive_s"]["median"]),
        "cached_load_below_2s": c["cached_load_s"]["median"] < TARGET_CACHED_LOAD_S,
        "batched_rhs_below_2us": r["batch_per_state_us"] < TARGET_BATCH_US,
    }
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text(json.dumps(results, indent=2) + "\n")
    print(_table(results))
    print(f"\nwritten to {args.output}")
    return results


if __name__ == "__main__":
    main()
