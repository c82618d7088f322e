"""Shared fixtures: one cache directory for the whole session, and the Table 2 model."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

# Keep the derivation cache inside the test run unless the caller chose one, so a
# clean CI clone derives once and every test shares it.
os.environ.setdefault("APPELL_CACHE_DIR", str(Path(__file__).resolve().parent.parent / ".pytest_cache" / "appell"))


@pytest.fixture(scope="session")
def unicycle():
    """The unicycle with Table 2 parameters (derived once, then cached on disk)."""
    from appell.models.unicycle import Unicycle

    model = Unicycle()
    model.rhs(model.operating_point(5.0))
    return model
