"""The README's API tour runs as written and prints what it shows.

Every fenced ``python`` block of README.md runs, in order, in one namespace (in a temporary
folder, since the tour writes ``run.csv``), except blocks preceded by a ``<!-- sketch -->``
comment. Each ``print(...)`` line whose comment reads ``# -> TEXT`` must print exactly TEXT,
in order.
"""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest

README = Path(__file__).resolve().parent.parent / "README.md"
BLOCK = re.compile(r"(?P<before>[^\n]*)\n```python\n(?P<code>.*?)\n```", re.S)


def readme_blocks(text: str) -> list[tuple[bool, str]]:
    """``(is_sketch, code)`` of every fenced python block of ``text``, in order."""
    out = []
    for m in BLOCK.finditer(text):
        out.append((m.group("before").strip() == "<!-- sketch -->", m.group("code")))
    return out


def expected_output(code: str) -> list[str]:
    """The ``# -> TEXT`` comments of the ``print(...)`` lines of ``code``."""
    return [m.group(1).rstrip() for m in re.finditer(r"^print\(.*#\s*->\s*(.*)$", code, re.M)]


def test_readme_blocks_are_found_and_only_the_first_is_a_sketch():
    blocks = readme_blocks(README.read_text())
    assert len(blocks) >= 5
    assert [sketch for sketch, _ in blocks] == [True] + [False] * (len(blocks) - 1)
    assert "AppellMethod(" in blocks[0][1]  # the sketch with undefined names
    assert all(expected_output(code) for _, code in blocks[1:])


def test_the_checker_notices_a_wrong_number():
    """A snippet whose comment shows another number than it prints is caught."""
    code = 'print(f"{1.5577:.3f}")  # -> 1.509\n'
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        exec(compile(code, "<snippet>", "exec"), {})
    assert buf.getvalue().splitlines() != expected_output(code)


@pytest.mark.slow
def test_readme_snippets_run_as_written_and_print_what_they_show(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, object] = {"__name__": "__readme__"}
    for k, (sketch, code) in enumerate(readme_blocks(README.read_text())):
        if sketch:
            continue
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            exec(compile(code, f"README.md block {k}", "exec"), namespace)
        assert buf.getvalue().splitlines() == expected_output(code), f"README block {k}:\n{code}"
    assert (tmp_path / "run.csv").exists() and (tmp_path / "run.npz").exists()


def test_every_shipped_scenario_is_named_in_the_readme_with_its_file():
    """The README's table of shipped scenarios lists each one (by name) and where its file is."""
    from appell.scenario import shipped_scenarios

    text = README.read_text()
    table = text.split("### Shipped scenarios", 1)[1].split("\n## ", 1)[0]
    rows = [line for line in table.splitlines() if line.startswith("| `")]
    for name, path in shipped_scenarios().items():
        row = next((r for r in rows if f"`{name}`" in r.split("|")[1]), None)
        assert row is not None, f"{name} is not in the README's table of shipped scenarios"
        folder = Path(path).resolve().parent.relative_to(README.parent.resolve()).as_posix()
        assert f"`{folder}/" in row, f"{name}: the row does not name {folder}/"
