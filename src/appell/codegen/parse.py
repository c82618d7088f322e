"""Parser of the scalar source written by :func:`appell.mechanics.codegen.generate_source`.

``generate_source(..., scalar=True)`` writes one function: unpacking of the argument
arrays, ``zeros`` for each output, common subexpressions ``_cN = ...``, output entries
``M[i, j] = ...`` and a ``return``. :func:`parse_generated` splits it into these pieces so
the emitters of :mod:`appell.codegen.emit` can rewrite them (keep ``M`` and ``F`` of
eq. 51 in locals, write outputs into a caller's array, ...). Any other layout raises
:class:`GeneratedFormatError`, and the caller falls back to the function unchanged.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

__all__ = ["RE_DEF", "GeneratedFormatError", "ParsedFunction", "parse_generated"]


@dataclass
class ParsedFunction:
    """The pieces of one generated scalar function.

    Attributes
    ----------
    name : str
        Function name.
    args : tuple of str
        Argument names.
    unpack : list of str
        Lines ``    name = arg[i]``.
    shapes : dict
        Output name -> ``(rows, cols)``.
    body : list of str
        Common-subexpression lines ``    _cN = ...``.
    outputs : dict
        Output name -> ``{(i, j): expression}`` of its nonzero entries.
    """

    name: str
    args: tuple[str, ...]
    unpack: list[str]
    shapes: dict[str, tuple[int, int]]
    body: list[str]
    outputs: dict[str, dict[tuple[int, int], str]] = field(default_factory=dict)


class GeneratedFormatError(ValueError):
    """The generated source does not have the layout the emitters rewrite."""


RE_DEF = re.compile(r"^def (\w+)\(([\w, ]*)\):$")
_RE_UNPACK = re.compile(r"^    (\w+) = (\w+)\[(\d+)\]$")
_RE_ZEROS = re.compile(r"^    (\w+) = zeros\(\(\) \+ \((\d+),\s*(\d+)?\)\)$")
_RE_CSE = re.compile(r"^    (_c\d+) = (.+)$")
_RE_OUT = re.compile(r"^    (\w+)\[(\d+)(?:, (\d+))?\] = (.+)$")
_RE_RETURN = re.compile(r"^    return \((.*)\)$")


def parse_generated(source: str) -> ParsedFunction:
    """Split generated scalar source into a :class:`ParsedFunction`.

    Raises
    ------
    GeneratedFormatError
        When a line does not have one of the expected forms.
    """
    lines = source.rstrip("\n").split("\n")
    head = RE_DEF.match(lines[0])
    if head is None:
        raise GeneratedFormatError(f"unexpected first line {lines[0]!r}")
    args = tuple(a.strip() for a in head.group(2).split(",") if a.strip())
    parsed = ParsedFunction(head.group(1), args, [], {}, [])
    returned = False
    for line in lines[1:]:
        if returned:
            raise GeneratedFormatError(f"code after the return statement: {line!r}")
        if (m := _RE_ZEROS.match(line)) is not None:
            rows, cols = int(m.group(2)), int(m.group(3) or 1)
            parsed.shapes[m.group(1)] = (rows, cols)
            parsed.outputs[m.group(1)] = {}
        elif (m := _RE_UNPACK.match(line)) is not None and m.group(2) in args:
            parsed.unpack.append(line)
        elif (m := _RE_CSE.match(line)) is not None:
            parsed.body.append(line)
        elif (m := _RE_OUT.match(line)) is not None and m.group(1) in parsed.shapes:
            i, j = int(m.group(2)), int(m.group(3) or 0)
            parsed.outputs[m.group(1)][(i, j)] = m.group(4)
        elif (m := _RE_RETURN.match(line)) is not None:
            returned = True
        else:
            raise GeneratedFormatError(f"unrecognised line {line!r}")
    if not returned:
        raise GeneratedFormatError("no return statement")
    return parsed
