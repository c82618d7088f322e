"""The engine: Gibbs–Appell equations, code generation and the derivation cache."""

from __future__ import annotations

from typing import Any

__all__ = ["AppellMethod", "BodyGibbs"]


def __getattr__(name: str) -> Any:
    # sympy is imported only when the symbolic engine is used
    if name in __all__:
        from appell.mechanics import appell

        return getattr(appell, name)
    raise AttributeError(name)
