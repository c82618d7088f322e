"""Issue 27, item 1: what the first run of a fresh cache compiles.

Before the fix, the first compiled run of a built-in model in an empty cache imported sympy
to write the model module (the input-power kernel was derived again: 0.3-0.5 s of CPU), and
every helper kernel of a run module (``field``, ``_finish``, ``_save``, ``_store``, the
metrics, the fall test) was compiled with its own CPython and C wrappers and written to
numba's cache on its own, although only ``solver_core`` is ever called from Python; and
``_store`` was compiled twice (once more for the literal ``0`` of the first sample).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from appell.codegen.emit import power_source
from appell.mechanics import shipped
from appell.models.registry import _BUILTIN, model_class
from appell.simulate.jit import module as jit

SRC = Path(__file__).resolve().parents[2] / "src"

# a short closed-loop run of the unicycle (RK4 + PD, every step saved) in a fresh cache
_FIRST_RUN = """
import json, sys
from pathlib import Path
from appell.models.unicycle import Unicycle
from appell.simulate import simulate
from appell.simulate.jit import module as jit

model = Unicycle()
sol = simulate(model, model.initial_state(5.0, 0.1), 0.01, 1e-3, model.default_controller(), "rk4")
run = [m for name, m in jit._modules.items() if name.startswith("appell_run_unicycle_rk4")][0]
pycache = Path(run.__file__).parent / "__pycache__"
cached = sorted({p.name.split(".")[1].rsplit("-", 1)[0] for p in pycache.glob(run.__name__ + ".*.nbi")})
print(json.dumps({
    "sympy": "sympy" in sys.modules,
    "cached": cached,
    "store_signatures": len(run._store.signatures),
    "core_signatures": len(run.solver_core.signatures),
    "c_loop": len(list(Path(run.__file__).parent.glob(run.__name__ + ".*.so"))),
    "status": sol.status,
}))
"""


@pytest.fixture(scope="module", params=["c", "numba"])
def first_run(request, tmp_path_factory):
    """What a fresh process with an empty cache compiled and imported for one run (C tier, numba only)."""
    from appell.simulate.jit import ctier

    if request.param == "c" and ctier.tier() == "numba":
        pytest.skip("no C compiler (or APPELL_C_TIER=0)")
    cache = tmp_path_factory.mktemp("first-run-cache")
    env = dict(os.environ, PYTHONPATH=str(SRC), APPELL_CACHE_DIR=str(cache))
    if request.param == "numba":
        env["APPELL_C_TIER"] = "0"
    env.pop("NUMBA_CACHE_DIR", None)
    env.pop("APPELL_NO_SHIPPED", None)
    done = subprocess.run(
        [sys.executable, "-c", _FIRST_RUN], env=env, capture_output=True, text=True, timeout=600, check=False
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return request.param, json.loads(done.stdout.strip().splitlines()[-1])


def test_a_first_run_of_a_shipped_model_imports_no_sympy(first_run):
    assert first_run[1]["status"] == "finished"
    assert first_run[1]["sympy"] is False


def test_only_the_entry_points_of_a_run_module_have_cache_entries(first_run):
    tier, got = first_run
    if tier == "c":  # the loop is C (appell.simulate.jit.crun): numba compiles nothing of it
        assert got["c_loop"] == 1 and got["cached"] == [] and got["core_signatures"] == 0, got
        return
    # solver_core is what Python calls; the helpers live inside its cached code
    assert got["c_loop"] == 0 and got["core_signatures"] == 1
    assert "solver_core" in got["cached"]
    helpers = {"field", "_finish", "_save", "_store", "_update_metrics", "_fell"}
    assert helpers.isdisjoint(got["cached"]), got["cached"]


def test_the_first_sample_compiles_no_second_store(first_run):
    tier, got = first_run
    assert got["store_signatures"] == (0 if tier == "c" else 1)


@pytest.mark.parametrize("name", sorted(_BUILTIN))
def test_the_shipped_input_power_kernel_is_the_one_the_emitter_writes(name):
    """Fails after a model, engine or emitter source changes until build_shipped runs again."""
    cls = model_class(name)
    listed = shipped.manifest()["entries"].get(f"{jit.power_shipped_key(cls)}.pow")
    assert listed is not None, f"{cls.__name__}: no shipped .pow; run python -m appell.cli.build_shipped"
    source, has_power = jit.model_power_source(cls)
    assert (source, has_power) == power_source(cls)
    assert source.startswith("@njit(**_JIT)\ndef power_coeffs(x, p, out):\n")
    assert has_power == (len(cls.input_names) > 0)  # the rolling disc has no inputs
