"""The stages of an explicit Runge–Kutta step, written as source from the method's tableau.

Coefficients that are exact binary images of small fractions (``1/6``, ``2/3``) are written
as ``(dt / d) * (n_1 k_1 + n_2 k_2 + ...)`` with integer ``n_j`` (:func:`rational_weights`;
the classical RK4 is then the hand-written kernel operation for operation), others as float
literals ``dt * (b_1 k_1 + ...)`` (DOP853's loops over its tableau: :mod:`.loops`). Used by the loops of
:mod:`appell.simulate.solvers.loops` and :mod:`appell.simulate.solvers.lane_loops`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from fractions import Fraction

__all__ = ["Row", "rational_weights"]

#: Largest common denominator written as ``dt / d`` with integer weights.
_MAX_DENOMINATOR = 100_000


Row = tuple[float, ...]


def rational_weights(values: Row) -> tuple[int, list[int]] | None:
    """``(d, [n_j])`` with ``values[j] == n_j / d`` exactly in binary, or None."""
    fracs = [Fraction(v).limit_denominator(_MAX_DENOMINATOR) for v in values]
    if any(float(f) != float(v) for f, v in zip(fracs, values)):
        return None
    d = math.lcm(*(f.denominator for f in fracs)) if fracs else 1
    if d > _MAX_DENOMINATOR:
        return None
    return d, [int(f * d) for f in fracs]


class _Coefficients:
    """Names the step fractions ``dt / d`` a kernel needs and writes its linear combinations."""

    def __init__(self, rational: bool = True) -> None:
        self.factors: dict[int, str] = {}
        self.rational = rational

    def factor(self, d: int) -> str:
        if d == 1:
            return "dt"
        return self.factors.setdefault(d, f"h_{d}")

    def prelude(self, indent: str) -> str:
        return "".join(f"{indent}{name} = dt / {d}\n" for d, name in sorted(self.factors.items()))

    def combination(self, weights: Row, names: list[str], index: str = "[i]") -> str | None:
        """``dt * sum_j weights[j] names[j][i]`` as kernel source, None when all weights are 0.

        ``names[j] + index`` is the element ``i`` of stage ``j`` (``k1[i]``, ``Ks[0, i]``).
        """
        terms = [(w, nm) for w, nm in zip(weights, names) if w != 0.0]
        if not terms:
            return None
        exact = rational_weights(tuple(w for w, _ in terms)) if self.rational else None
        if exact is not None:
            d, nums = exact
            parts = []
            for k, (num, (_, nm)) in enumerate(zip(nums, terms)):
                mag = abs(num)
                term = f"{nm}{index}" if mag == 1 else f"{mag} * {nm}{index}"
                if k == 0:
                    parts.append(term if num > 0 else f"-{term}")
                else:
                    parts.append(f" + {term}" if num > 0 else f" - {term}")
            body = "".join(parts)
            if len(terms) == 1 and nums[0] == 1:
                return f"{self.factor(d)} * {body}"
            return f"{self.factor(d)} * ({body})"
        body = "".join(
            (f"{w!r} * {nm}{index}" if k == 0 else f" {'-' if w < 0 else '+'} {abs(w)!r} * {nm}{index}")
            for k, (w, nm) in enumerate(terms)
        )
        return f"dt * ({body})"

    def time(self, c: float, base: str) -> str:
        """``base + c dt`` as kernel source."""
        if c == 0.0:
            return base
        exact = rational_weights((c,)) if self.rational else None
        if exact is not None:
            d, (num,) = exact
            h = self.factor(d)
            return f"{base} + {h}" if num == 1 else f"{base} + {num} * {h}"
        return f"{base} + {c!r} * dt"


def _stage_lines(
    coef: _Coefficients,
    a: tuple[Row, ...],
    c: Row,
    t0: str,
    y: str,
    ks: list[str],
    hold: bool,
    indent: str,
    index: str = "[i]",
    out: Callable[[int], str] | None = None,
) -> str:
    """Stages 2..s of a step from (t0, y): ``tmp = y + dt sum a_sj k_j``, then control and rhs.

    ``out(j)`` names the array stage ``j`` is written to (default ``ks[j]``).
    """
    lines = []
    for s in range(1, len(c)):
        lines.append(f"{indent}for i in range(n):\n")
        combo = coef.combination(a[s], ks[:s], index)
        lines.append(f"{indent}    tmp[i] = {y}[i] + {combo}\n" if combo else f"{indent}    tmp[i] = {y}[i]\n")
        call = f"control({coef.time(c[s], t0)}, tmp, p, g, u)\n"
        if hold:
            lines.append(f"{indent}if not HOLD_INPUT:  # a compile-time constant: a held input skips the stage calls\n")
            lines.append(f"{indent}    {call}")
        else:
            lines.append(f"{indent}{call}")
        lines.append(f"{indent}rhs(tmp, u, p, {out(s) if out else ks[s]})\n")
    return "".join(lines)
