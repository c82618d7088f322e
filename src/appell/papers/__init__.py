"""What is specific to one paper, built on appell's public API (placeholder index)."""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["PAPERS", "papers_for"]

#: Paper packages and the model each reports on.
PAPERS: dict[str, str] = {"cao2024": "unicycle"}


def papers_for(model_name: str) -> list[ModuleType]:
    """The paper packages about ``model_name``, imported (which registers their plug-ins)."""
    out = []
    for package, model in PAPERS.items():
        if model == model_name:
            out.append(importlib.import_module(f"appell.papers.{package}"))
            importlib.import_module(f"appell.papers.{package}.analysis")
    return out
