"""Sweep and study progress degrades to plain periodic lines when the output is not a terminal."""

from __future__ import annotations

import io

from rich.console import Console

from appell.sweep import load_sweep
from appell.sweep.run import _progress


def test_piped_sweep_progress_prints_plain_lines():
    spec = load_sweep("stability-map")
    buffer = io.StringIO()
    console = Console(file=buffer, force_terminal=False)
    with _progress(console, spec) as bar:
        task = bar.add_task("stability-map", total=4, failures=0)
        for k in range(4):
            bar.update(task, advance=1, failures=k)
    lines = buffer.getvalue().splitlines()
    assert lines[0].startswith("stability-map: 0/4") and lines[-1].startswith("stability-map: 4/4")
    assert "\x1b[" not in buffer.getvalue()  # no terminal control sequences in a log


def test_terminal_sweep_progress_is_a_rich_bar():
    spec = load_sweep("stability-map")
    console = Console(file=io.StringIO(), force_terminal=True)
    from rich.progress import Progress

    assert isinstance(_progress(console, spec), Progress)
