"""The system C compiler (the export's builds and the simulation's C tier)."""

from __future__ import annotations

import os
import shutil

from appell.errors import InvalidInputError

__all__ = ["find_compiler"]


def find_compiler() -> str:
    """The C compiler: ``$CC`` or the first of ``cc``, ``gcc``, ``clang`` on the path.

    Raises
    ------
    InvalidInputError
        No C compiler is installed.
    """
    for name in [os.environ.get("CC", ""), "cc", "gcc", "clang"]:
        if name and shutil.which(name):
            return str(shutil.which(name))
    raise InvalidInputError(
        "no C compiler found (tried $CC, cc, gcc, clang); install gcc or set CC to build the export."
    )
