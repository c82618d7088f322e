"""The emitters, moved to :mod:`appell.codegen.emit` (below the models); this path still imports them."""

from __future__ import annotations

from appell.codegen.emit import *  # noqa: F403
from appell.codegen.emit import __all__ as __all__
