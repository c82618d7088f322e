"""The parser, moved to :mod:`appell.codegen.parse` (below the models); this path still imports it."""

from __future__ import annotations

from appell.codegen.parse import *  # noqa: F403
from appell.codegen.parse import __all__ as __all__
