"""Backward-compatible alias of :mod:`appell.papers.cao2024.studies`.

The built-in studies (stability map, basin of attraction, robustness) are the seed
paper's and live in its package; ``from appell.sweep.studies import ...`` keeps working.
"""

from __future__ import annotations

from appell.papers.cao2024.studies import *  # noqa: F403
from appell.papers.cao2024.studies import __all__ as __all__
