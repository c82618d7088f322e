"""Closed-form linearization of the Appell equations at an operating point.

For ``M(x) sigma' = F(x, u)`` and ``q' = W(q) sigma`` the Jacobian at an operating
point ``(x*, u*)`` with ``s* = M^-1 F`` there is

    d sigma'/dx = M^-1 d(F - M s*)/dx,    d sigma'/du = M^-1 dF/du,
    d q'/dx     = d(W sigma)/dx,

which keeps the terms where W depends on q and sigma* != 0 (e.g. y_G' picks up
v* psi) and stays correct at points that are not equilibria. This is how eqs. 60–61
and Appendix B are obtained, for any model.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import sympy as sm

__all__ = ["linearize_symbolic"]


def linearize_symbolic(
    sym: Any,
    operating_point: Mapping[Any, Any],
    input_point: Mapping[Any, Any] | None = None,
    *,
    simplify: bool = True,
) -> tuple[sm.Matrix, sm.Matrix]:
    """Symbolic ``(A, B)`` of a :class:`~appell.models.base.SymbolicResult`.

    Parameters
    ----------
    sym : SymbolicResult
        Equations in plain symbols (``Model.symbolic()``).
    operating_point : mapping
        State symbol -> value (an expression in parameters and operating-point symbols
        such as ``v``); unspecified states are taken as 0.
    input_point : mapping, optional
        Input symbol -> value (default 0).
    simplify : bool
        Cancel and factor each entry.

    Returns
    -------
    A : Matrix (n x n), B : Matrix (n x m)
        In the state order of ``sym.state`` (sigma first for the unicycle, eq. 54).

    Raises
    ------
    ModelDefinitionError
        For an implicit-form result (no symbolic ``M``, ``F``): linearize it numerically
        with ``Model.jacobian`` / ``Model.constrained_jacobian`` or ``AppellMethod.linearize``.
    """
    if getattr(sym, "form", "explicit") == "implicit":
        from appell.errors import ModelDefinitionError

        raise ModelDefinitionError(
            "linearize_symbolic needs the explicit form (symbolic M and F); this result is in the implicit "
            "form. Use Model.constrained_jacobian(x, u) or AppellMethod.linearize(op_point, params), which "
            "are exact (complex step on the generated code)."
        )
    point = {s: sm.sympify(operating_point.get(s, 0)) for s in sym.state}
    point.update({u: sm.sympify((input_point or {}).get(u, 0)) for u in sym.inputs})
    x = sm.Matrix(sym.state)
    u = sm.Matrix(sym.inputs)
    M0 = sym.mass_matrix.subs(point)
    F0 = sym.forcing.subs(point)
    s_star = M0.LUsolve(F0).applyfunc(sm.cancel)
    residual = sym.forcing - sym.mass_matrix * s_star
    dr = residual.jacobian(x).subs(point)
    dF = sym.forcing.jacobian(u).subs(point) if len(u) else sm.zeros(len(sym.sigma), 0)
    A_s = M0.LUsolve(dr)
    B_s = M0.LUsolve(dF) if len(u) else dF
    A_q = sym.qdot.jacobian(x).subs(point)
    n_s = len(sym.sigma)
    index = {s: i for i, s in enumerate(sym.state)}
    n = len(sym.state)
    A = sm.zeros(n, n)
    B = sm.zeros(n, len(u))
    for k, s in enumerate(sym.sigma):
        A[index[s], :] = A_s[k, :]
        B[index[s], :] = B_s[k, :]
    for k, q in enumerate(sym.q):
        A[index[q], :] = A_q[k, :]
    del n_s
    if simplify:
        A = A.applyfunc(lambda e: sm.factor(sm.cancel(e)))
        B = B.applyfunc(lambda e: sm.factor(sm.cancel(e)))
    return A, B
