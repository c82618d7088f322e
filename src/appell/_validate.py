"""Small validators shared by the public API: a value's name, why it is wrong, how to fix it."""

from __future__ import annotations

import math
from typing import Any

from appell.errors import InvalidInputError

__all__ = ["finite"]


def finite(name: str, value: Any) -> float:
    """``value`` as a finite float, else :class:`InvalidInputError` naming ``name``."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InvalidInputError(f"{name}={value!r} is not a number.") from None
    if not math.isfinite(v):
        raise InvalidInputError(f"{name}={v} is not finite; give a finite number.")
    return v
