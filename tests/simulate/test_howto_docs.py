"""The worked examples of docs/howto/add-a-solver.md and add-a-controller.md run and print what they say."""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parents[2] / "docs" / "howto"


def _run(name: str, capsys: pytest.CaptureFixture[str], tmp_path: Path) -> list[str]:
    text = (DOCS / name).read_text(encoding="utf-8")
    (block,) = re.findall(r"```python\n(.*?)```", text, re.S)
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
        for key in ("midpoint", "midpoint-compiled", "midpoint-python"):
            METHODS.pop(key, None)
        SOLVERS.pop("midpoint", None)
    assert lines[0] == "compiled python"
    diff = float(lines[1].split(": ")[1])
    order = float(lines[2].split(": ")[1])
    assert diff < 1e-10 and 1.8 < order < 2.2, lines


def test_add_a_controller_example(capsys, tmp_path):
    lines = _run("add-a-controller.md", capsys, tmp_path)
    assert lines[0] == "compiled compiled python"
    assert lines[1] == "finished; peak |u| = 2.000 N m"  # the torque limit is reached and the run recovers
    numbers = [float(v) for v in re.findall(r"(\d\.\d+e[-+]\d+)", lines[2])]
    assert len(numbers) == 2 and max(numbers) < 1e-10, lines
