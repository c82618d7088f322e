"""Small validators shared by the public API: a value's name, why it is wrong, how to fix it."""

from __future__ import annotations

import math
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from typing import Any

from appell.errors import InvalidInputError

__all__ = [
    "DEFAULT_MEMORY_BUDGET",
    "CheckedValues",
    "check_budget",
    "check_memory",
    "finite",
    "format_bytes",
    "is_checked",
    "memory_budget",
    "values_checked",
]


def finite(name: str, value: Any) -> float:
    """``value`` as a finite float, else :class:`InvalidInputError` naming ``name``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name}={value!r} is not a number.") from None
    if not math.isfinite(v):
        raise InvalidInputError(f"{name}={v} is not finite; give a finite number.")
    return v


class CheckedValues(tuple):  # type: ignore[type-arg]
    """A tuple of numbers checked where they entered (a scenario file's gains): trusted below.

    Validate once, at the boundary: the layer that checked the values hands them on in this
    type, and a constructor that would check them again (``pd_factory``) takes them as they
    are. A plain tuple is checked as always.
    """

    __slots__ = ()


#: The values a caller checked where they entered, by name, while it runs (:func:`values_checked`).
_CHECKED: ContextVar[dict[str, Any] | None] = ContextVar("appell_values_checked", default=None)


@contextmanager
def values_checked(**values: Any) -> Iterator[None]:
    """Inside, a check of one of these values (the very object given) is skipped: it was checked.

    Validate once, at the boundary: a scenario's ``[solver]`` section checks ``dt``,
    ``t_final``, ``rtol`` and ``atol`` when the file is validated, and a sweep spec its gain
    rows; the layer that checked them runs ``simulate`` inside this context, and the checks
    below (:func:`is_checked`) trust those objects. Any other object, a copy or a value
    given from Python outside the context is checked as always.

    Parameters
    ----------
    **values
        Name (``"dt"``, ``"t_final"``, ``"rtol"``, ``"atol"``, ``"gains"``) -> the checked object.
    """
    token = _CHECKED.set({**(_CHECKED.get() or {}), **values})
    try:
        yield
    finally:
        _CHECKED.reset(token)


def is_checked(name: str, value: Any) -> bool:
    """Whether ``value`` is the very object checked as ``name`` (:func:`values_checked`); identity, not equality.

    Parameters
    ----------
    name : str
        The value's name, as given to :func:`values_checked`.
    value : object
        The value about to be checked again.
    """
    checked = _CHECKED.get()
    return value is not None and checked is not None and checked.get(name) is value


#: Default budget (bytes) for the arrays a scenario, a sweep or a locus allocates up front.
DEFAULT_MEMORY_BUDGET = 4_000_000_000


def memory_budget() -> float:
    """The memory budget in bytes: ``$APPELL_MEMORY_LIMIT`` (e.g. ``8e9``, ``16G``, ``500M``) or 4 GB."""
    import os

    text = os.environ.get("APPELL_MEMORY_LIMIT", "").strip()
    if not text:
        return float(DEFAULT_MEMORY_BUDGET)
    scale = {"K": 1e3, "M": 1e6, "G": 1e9, "T": 1e12}.get(text[-1].upper(), 1.0)
    try:
        value = float(text[:-1] if scale != 1.0 else text) * scale
    except ValueError:
        raise InvalidInputError(f"APPELL_MEMORY_LIMIT={text!r} is not a size; write bytes or e.g. 8G, 500M.") from None
    if not value > 0:
        raise InvalidInputError(f"APPELL_MEMORY_LIMIT={text!r} must be positive.")
    return value


def format_bytes(n: float) -> str:
    """``n`` bytes as ``'7.45 GiB'`` (binary units)."""
    for unit, size in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n:.0f} B"


def check_memory(what: str, need: float, fix: str) -> None:
    """Refuse an allocation of ``need`` bytes above :func:`memory_budget`, naming ``what`` and a fix."""
    budget = memory_budget()
    if need > budget:
        raise InvalidInputError(
            f"{what} needs about {format_bytes(need)} of memory, above the budget of {format_bytes(budget)} "
            f"(APPELL_MEMORY_LIMIT); {fix}."
        )


def check_budget(what: str, count: float, limit: float, unit: str, fix: str, *, need: float | None = None) -> None:
    """Refuse a job before it starts: ``count`` ``unit`` above ``limit``, or ``need`` bytes above the budget.

    The one size check of the runs, studies and tables appell builds ahead of the work (the
    sweeps' designs, the lane-change study, a speed profile's grid, the path follower's
    tables): the message states the estimate and how to reduce it.

    Parameters
    ----------
    what : str
        What is being sized, e.g. ``"the lane-change study"``.
    count : float
        Its size in ``unit`` (runs, grid points, samples).
    limit : float
        The most ``unit`` allowed.
    unit : str
        E.g. ``"runs"``.
    fix : str
        What to change, naming the key or option (``"use a smaller --grid"``).
    need : float, optional
        Estimated memory (bytes), checked against :func:`memory_budget`.

    Raises
    ------
    InvalidInputError
        Above either bound.
    """
    memory = f" (about {format_bytes(need)})" if need is not None else ""
    if not count <= limit:  # also refuses a NaN count
        raise InvalidInputError(f"{what} has {count:.3g} {unit}{memory}, more than {limit:.3g}; {fix}.")
    if need is not None:
        check_memory(f"{what} with {count:.3g} {unit}", need, fix)
