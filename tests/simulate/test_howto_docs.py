"""The worked examples of docs/howto/add-a-solver.md and add-a-controller.md run and print what they say.

Each how-to's plug-in package (its ``pyproject.toml`` and module, as the page shows them) is
written as an installed distribution — the module beside a ``*.dist-info`` folder with
``METADATA`` and the ``entry_points.txt`` of the pyproject's entry-point table, which is what
``pip install`` writes — on a folder put on ``PYTHONPATH`` of a fresh process, and the page's
scenario file is run there through ``appell simulate``: the plug-in is found with no change
to appell and gives the numbers of the built-in (solver) or of the script (controller).
"""

from __future__ import annotations

import importlib.util
import json
import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

DOCS = Path(__file__).resolve().parents[2] / "docs" / "howto"
SRC = Path(__file__).resolve().parents[2] / "src"


def _blocks(name: str, lang: str) -> list[str]:
    return re.findall(rf"```{lang}\n(.*?)```", (DOCS / name).read_text(encoding="utf-8"), re.S)


def _run(name: str, capsys: pytest.CaptureFixture[str], tmp_path: Path) -> list[str]:
    block = _blocks(name, "python")[0]
    # a real module file: CompiledFunction reads the law's source
    path = tmp_path / ("howto_" + name.replace("-", "_").replace(".md", ".py"))
    path.write_text(block)
    spec = importlib.util.spec_from_file_location(path.stem, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[path.stem] = module
    try:
        spec.loader.exec_module(module)
    finally:
        sys.modules.pop(path.stem, None)
    return capsys.readouterr().out.strip().splitlines()


def test_add_a_solver_example(capsys, tmp_path):
    from appell.simulate import METHODS
    from appell.simulate.solvers import SOLVERS

    try:
        lines = _run("add-a-solver.md", capsys, tmp_path)
    finally:
        for name in ("midpoint", "bs32"):
            for key in (name, f"{name}-compiled", f"{name}-python"):
                METHODS.pop(key, None)
            SOLVERS.pop(name, None)
    assert lines[0] == "compiled python"
    diff = float(lines[1].split(": ")[1])
    order = float(lines[2].split(": ")[1])
    assert diff < 1e-10 and 1.8 < order < 2.2, lines
    steps, error = re.fullmatch(r"bs32: (\d+) steps, error (\S+)", lines[3]).groups()  # type: ignore[union-attr]
    assert int(steps) > 10 and float(error) < 1e-6, lines


def install_plugin(page: str, site: Path) -> tuple[str, str]:
    """Write the page's plug-in package into ``site`` as an installed distribution.

    Returns the entry point's ``(group, name)`` and leaves the page's scenario file in
    ``site.parent / "scenario.toml"``.
    """
    pyproject_text, scenario_text = _blocks(page, "toml")
    module_text = _blocks(page, "python")[1]
    project = tomllib.loads(pyproject_text)["project"]
    ((group, points),) = project["entry-points"].items()
    ((ep_name, target),) = points.items()
    module = target.split(":")[0]
    site.mkdir(parents=True)
    (site / f"{module}.py").write_text(module_text, encoding="utf-8")
    dist = site / f"{project['name'].replace('-', '_')}-{project['version']}.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text(
        f"Metadata-Version: 2.1\nName: {project['name']}\nVersion: {project['version']}\n", encoding="utf-8"
    )
    (dist / "entry_points.txt").write_text(f"[{group}]\n{ep_name} = {target}\n", encoding="utf-8")
    (site.parent / "scenario.toml").write_text(scenario_text, encoding="utf-8")
    return group, ep_name


def appell_simulate(site: Path, cwd: Path) -> subprocess.CompletedProcess[str]:
    """``appell simulate scenario.toml`` in a fresh process that has ``site`` on its path."""
    env = os.environ | {"PYTHONPATH": os.pathsep.join([str(site), str(SRC)])}
    return subprocess.run(
        [sys.executable, "-m", "appell.cli", "simulate", "scenario.toml", "--out", "out"],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=900,
    )


def _written(cwd: Path, name: str) -> tuple[np.ndarray, dict]:
    with np.load(cwd / "out" / f"{name}.npz") as data:
        return data["x"].copy(), json.loads(str(data["meta"]))


def test_a_solver_plugin_package_runs_from_a_scenario_file(tmp_path):
    """The how-to's tableau package, installed: `appell simulate` runs it compiled, as the built-in RK4."""
    from appell.scenario import load_scenario
    from appell.simulate.solvers import METHODS

    group, name = install_plugin("add-a-solver.md", tmp_path / "site")
    assert group == "appell.solvers" and name not in METHODS  # not known to appell itself
    done = appell_simulate(tmp_path / "site", tmp_path)
    assert done.returncode == 0, done.stderr
    x, meta = _written(tmp_path, "classic4")
    assert meta["method"] == name and meta["backend"] == "compiled"
    text = (tmp_path / "scenario.toml").read_text().replace(f'method = "{name}"', 'method = "rk4"')
    (tmp_path / "builtin.toml").write_text(text)
    builtin = load_scenario(tmp_path / "builtin.toml").run()
    np.testing.assert_array_equal(x, builtin.x)  # the same tableau: the same numbers
    # without the package on the path the file is refused, naming the registered methods
    plain = subprocess.run(
        [sys.executable, "-m", "appell.cli", "simulate", "scenario.toml", "--out", "out2"],
        cwd=tmp_path,
        env=os.environ | {"PYTHONPATH": str(SRC)},
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert plain.returncode == 2 and "unknown method 'classic4'" in plain.stderr and "rk4" in plain.stderr


def test_a_controller_plugin_package_runs_from_a_scenario_file(tmp_path):
    """The how-to's controller package, installed: `appell simulate` runs it compiled, as the script does."""
    from appell.control import CompiledFunction
    from appell.control.registry import available_controllers
    from appell.scenario import load_scenario
    from appell.simulate import simulate

    group, name = install_plugin("add-a-controller.md", tmp_path / "site")
    assert group == "appell.controllers" and name not in available_controllers()
    done = appell_simulate(tmp_path / "site", tmp_path)
    assert done.returncode == 0, done.stderr
    x, meta = _written(tmp_path, "saturated")
    assert meta["backend"] == "compiled" and "saturated_pd_law" in str(meta["controller"])
    # the script's run of the same law (the module imported from the written file)
    spec = importlib.util.spec_from_file_location("my_controllers", tmp_path / "site" / "my_controllers.py")
    assert spec is not None and spec.loader is not None
    laws = importlib.util.module_from_spec(spec)
    sys.modules["my_controllers"] = laws
    try:
        spec.loader.exec_module(laws)
        text = (tmp_path / "scenario.toml").read_text().replace(f'type = "{name}"', 'type = "none"')
        # type = "none" takes no gains (a scenario refuses what it would ignore)
        text = "\n".join(line for line in text.splitlines() if not line.strip().startswith("gains"))
        (tmp_path / "plain.toml").write_text(text)
        sc = load_scenario(tmp_path / "plain.toml")
        model, x0, _ = sc.build()
        mine = simulate(
            model, x0, sc.solver.t_final, sc.solver.dt, CompiledFunction(laws.saturated_pd_law, laws.DEFAULT_GAINS)
        )
    finally:
        sys.modules.pop("my_controllers", None)
    np.testing.assert_array_equal(x, mine.x)
    assert np.max(np.abs(mine.u)) == pytest.approx(2.0)  # the torque limit of the gains is reached


def test_add_a_controller_example(capsys, tmp_path):
    lines = _run("add-a-controller.md", capsys, tmp_path)
    assert lines[0] == "compiled compiled python"
    assert lines[1] == "finished; peak |u| = 2.000 N m"  # the torque limit is reached and the run recovers
    numbers = [float(v) for v in re.findall(r"(\d\.\d+e[-+]\d+)", lines[2])]
    assert len(numbers) == 2 and max(numbers) < 1e-10, lines


_SWEEP = """
import json, sys, tomllib
from appell.sweep import spec_from_dict
from appell.sweep.rows import evaluate

base = tomllib.loads(open("scenario.toml").read())
base["solver"]["method"] = sys.argv[1]
spec = spec_from_dict({"name": "plug", "kind": "simulate", "base": base,
                       "axes": {"initial.theta_deg": {"values": [2.0, 6.0]}}})
df = evaluate(spec, threads=1)
print(json.dumps(df.to_dict(orient="list"), default=float))
"""


def test_a_solver_plugin_runs_in_a_sweep(tmp_path):
    """A sweep whose base scenario names the plug-in solver computes its rows (what a sweep worker does)."""
    install_plugin("add-a-solver.md", tmp_path / "site")
    env = os.environ | {"PYTHONPATH": os.pathsep.join([str(tmp_path / "site"), str(SRC)])}
    rows = {}
    for method in ("classic4", "rk4"):
        done = subprocess.run(
            [sys.executable, "-c", _SWEEP, method], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900
        )
        assert done.returncode == 0, done.stderr
        rows[method] = json.loads(done.stdout.strip().splitlines()[-1])
    mine, builtin = rows["classic4"], rows["rk4"]
    assert mine["status"] == builtin["status"] == ["finished", "finished"]
    assert set(mine) == set(builtin) and "peak_theta_deg" in mine
    for column in set(mine) - {"status"}:  # the same tableau on the same (lane) kernels: the same numbers
        np.testing.assert_array_equal(mine[column], builtin[column], err_msg=column)
