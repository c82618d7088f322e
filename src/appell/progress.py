"""Progress display that degrades gracefully: a rich bar on a terminal, plain lines otherwise.

``appell report`` (the steps of sections 3–4 and Figs. 3–7 of the seed paper), ``appell
simulate`` and ``appell animate --gif/--mp4`` show their progress with :func:`make_progress`.
On a terminal it is a live :class:`rich.progress.Progress`; when the output is piped or
redirected (a log file, CI) rich would print nothing until the end, so a
:class:`PlainProgress` prints one line per step instead (for tasks of many small steps,
such as video frames, one line per tenth of the work).

Examples
--------
>>> from rich.console import Console
>>> import io
>>> buf = io.StringIO()
>>> with make_progress(Console(file=buf, width=80)) as p:
...     task = p.add_task("frames", total=4)
...     for _ in range(4):
...         p.advance(task)
>>> print(buf.getvalue().splitlines()[-1].split(" (")[0])
frames: 4/4
"""

from __future__ import annotations

import time
from typing import Any

__all__ = ["PlainProgress", "make_progress"]


class PlainProgress:
    """The part of :class:`rich.progress.Progress` that appell uses, printing plain lines.

    Parameters
    ----------
    console : rich.console.Console
        Where the lines go.
    every : float
        For a task of ``total`` steps, a line after each ``every * total`` steps (at least
        one step), at the first step and at the last; a changed description always prints.
    """

    def __init__(self, console: Any, *, every: float = 0.1) -> None:
        self.console = console
        self.every = every
        self._tasks: dict[int, dict[str, Any]] = {}
        self._started = time.perf_counter()

    def __enter__(self) -> PlainProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def add_task(self, description: str, total: float | None = None, completed: float = 0, **fields: Any) -> int:
        """A new task, ``completed`` steps of it already done (a resumed sweep); prints its description.

        Parameters
        ----------
        description : str
            Text printed before the count.
        total : float, optional
            Number of steps; ``None`` when unknown.
        completed : float, optional
            Steps already done.
        **fields
            Extra fields of the rich API (ignored).
        """
        key = len(self._tasks)
        self._tasks[key] = {"description": description, "total": total, "completed": float(completed), "printed": -1.0}
        self._print(key)
        return key

    def update(
        self,
        task: int,
        *,
        description: str | None = None,
        advance: float | None = None,
        completed: float | None = None,
        total: float | None = None,
        **fields: Any,
    ) -> None:
        """Change a task's description, progress or total (extra rich fields are ignored).

        Parameters
        ----------
        task : int
            The task's key (from :meth:`add_task`).
        description : str, optional
            New description.
        advance : float, optional
            Steps to add to those done.
        completed : float, optional
            Steps done in all (replaces the count).
        total : float, optional
            New number of steps.
        **fields
            Extra fields of the rich API (ignored).
        """
        t = self._tasks[task]
        changed = description is not None and description != t["description"]
        if description is not None:
            t["description"] = description
        if total is not None:
            t["total"] = total
        if completed is not None:
            t["completed"] = float(completed)
        if advance:
            t["completed"] += float(advance)
        if changed or self._due(t):
            self._print(task)

    def advance(self, task: int, advance: float = 1) -> None:
        """Count ``advance`` steps of ``task`` as done.

        Parameters
        ----------
        task : int
            The task's key (from :meth:`add_task`).
        advance : float, optional
            Steps to add to those done.
        """
        self.update(task, advance=advance)

    def _due(self, t: dict[str, Any]) -> bool:
        total, done = t["total"], t["completed"]
        if not total:
            return False
        step = max(1.0, self.every * float(total))
        return done >= total or done - max(t["printed"], 0.0) >= step or (t["printed"] < 0 and done > 0)

    def _print(self, task: int) -> None:
        t = self._tasks[task]
        t["printed"] = t["completed"]
        elapsed = time.perf_counter() - self._started
        count = f": {t['completed']:g}/{t['total']:g}" if t["total"] else ""
        self.console.print(f"{t['description']}{count} ({elapsed:.1f} s)", markup=False, highlight=False)


def make_progress(console: Any, *columns: Any, transient: bool = False) -> Any:
    """A rich progress bar on a terminal, else a :class:`PlainProgress` printing lines.

    Parameters
    ----------
    console : rich.console.Console or None
        Where to show progress; ``None`` shows nothing (a disabled rich progress).
    *columns
        Rich columns (default: description, bar, ``done/total``, elapsed time).
    transient : bool
        Remove the rich bar when done.
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    cols = columns or (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    if console is None:
        return Progress(*cols, disable=True)
    if not console.is_terminal:
        return PlainProgress(console)
    return Progress(*cols, console=console, transient=transient)
