"""What a run keeps: :class:`SaveAt` (every k-th step, a time grid, or the final state only).

Fixed-step solvers save at ``t = 0``, every ``every``-th step and the last step; adaptive
solvers save on a time grid — multiples of ``dt * every`` up to ``t_final`` (always ending
on ``t_final``), or explicit times ``ts`` — by their continuous extension. ``final=True``
keeps nothing but the final state and the run's statistics (memory ``O(1)`` per run).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from appell.errors import InvalidInputError

__all__ = ["SaveAt", "fixed_steps", "save_grid"]


def fixed_steps(t_final: float, dt: float) -> int:
    """Number of fixed steps for ``t_final`` (round, else ceil).

    Parameters
    ----------
    t_final : float
        Duration (s).
    dt : float
        Step (s).
    """
    n_steps = int(round(t_final / dt))
    if abs(n_steps * dt - t_final) > 1e-9 * t_final:
        n_steps = math.ceil(t_final / dt)
    return max(n_steps, 1)


def save_grid(t_final: float, save_dt: float) -> np.ndarray:
    """Multiples of ``save_dt`` up to ``t_final``, always ending on ``t_final``.

    Parameters
    ----------
    t_final : float
        Duration (s).
    save_dt : float
        Spacing of the saved samples (s).
    """
    n = int(round(t_final / save_dt))
    grid = np.linspace(0.0, n * save_dt, n + 1)
    grid = grid[grid <= t_final + 1e-12]
    if t_final - grid[-1] > 1e-9 * max(1.0, t_final):
        grid = np.append(grid, t_final)
    return np.ascontiguousarray(np.minimum(grid, t_final))


@dataclass(frozen=True)
class SaveAt:
    """Which samples a run keeps.

    Parameters
    ----------
    every : int
        Keep every ``every``-th step (fixed step) or grid point ``dt * every`` (adaptive).
    ts : array_like, optional
        Explicit save times in ``[0, t_final]``, increasing (adaptive solvers only).
    final : bool
        Keep only the final state and statistics.
    """

    every: int = 1
    ts: Any = None
    final: bool = False

    def __post_init__(self) -> None:
        if not (isinstance(self.every, int) and not isinstance(self.every, bool) and self.every >= 1):
            raise InvalidInputError(f"save_every={self.every!r} must be an integer >= 1.")
        if self.ts is not None:
            ts = np.ascontiguousarray(np.asarray(self.ts, dtype=float).reshape(-1))
            if not (len(ts) and np.all(np.isfinite(ts)) and np.all(np.diff(ts) > 0) and ts[0] >= 0):
                raise InvalidInputError("SaveAt(ts=...) needs increasing finite times >= 0.")
            object.__setattr__(self, "ts", ts)

    @property
    def store(self) -> bool:
        """Whether samples are kept."""
        return not self.final

    def grid(self, t_final: float, dt: float) -> np.ndarray:
        """Save times of an adaptive solver.

        Parameters
        ----------
        t_final : float
            Duration of the run (s).
        dt : float
            The fixed step; the samples are ``every`` steps apart (s).
        """
        if self.final:
            return save_grid(t_final, t_final)
        if self.ts is not None:
            if self.ts[-1] > t_final:
                raise InvalidInputError(f"SaveAt(ts=...) ends at {self.ts[-1]:g} s, after t_final={t_final:g} s.")
            return self.ts
        return save_grid(t_final, dt * self.every)

    def capacity(self, adaptive: bool, t_final: float, dt: float) -> int:
        """Samples a run saves at most (t = 0, the saves, the end or the event).

        Parameters
        ----------
        adaptive : bool
            Whether the solver is adaptive (it saves on :meth:`grid`).
        t_final : float
            Duration of the run (s).
        dt : float
            Fixed step, or the spacing of the saved samples (s).
        """
        if adaptive:
            return len(self.grid(t_final, dt)) + 1
        n_steps = fixed_steps(t_final, dt)
        return 1 + n_steps // self.every + (1 if n_steps % self.every else 0) + 1
