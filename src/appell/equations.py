"""The equations of motion of any model, printed: as text, as LaTeX, as C.

:func:`equations_text`, :func:`equations_latex` and :func:`equations_c` print the kinematic
equations (eq. 19), the pseudo-forces (eq. 49) and ``M(q) sigma' = F`` (eqs. 50-51) of a
model's derivation (:meth:`appell.models.base.Model.symbolic`); a model with implicit
constraints prints its implicit system. ``appell equations`` writes them; they are
re-exported from :mod:`appell.report`.
"""

from __future__ import annotations

import re
from typing import Any

from appell.errors import InvalidInputError

__all__ = ["equations_c", "equations_latex", "equations_text"]


# --------------------------------------------------------------------- equations
def _model_class(model: Any) -> Any:
    from appell.models.registry import DEFAULT_MODEL, model_class

    if model is None:
        return model_class(DEFAULT_MODEL)
    if isinstance(model, str):
        return model_class(model)
    return model if isinstance(model, type) else type(model)


def equations_text(model: Any = None) -> str:
    """Kinematic equations (eq. 19), pseudo-forces (eq. 49) and Appell equations (eqs. 50–51) as text.

    Parameters
    ----------
    model : Model class, instance or registry name, optional
        Whose equations (default: the default model, the unicycle).
    """
    import sympy as sm

    cls = _model_class(model)
    sym = cls.symbolic()
    if sym.implicit is not None and sym.mass_matrix is None:
        return _implicit_text(cls.name, sym)
    n = len(sym.sigma)
    lines = [
        f"# det of the kinematic system (eq. 18), rows sigma1..{n} then the constraints: "
        f"{sm.sstr(sym.kinematic_determinant)}",
        "",
        "# Kinematic equations q' = W(q) sigma (eq. 19)",
    ]
    for q, e in zip(_rate_names(sym), sym.qdot, strict=True):
        lines.append(f"d{q}/dt = {sm.sstr(e)}")
    lines.append("")
    lines.append("# Pseudo-forces Pi (eq. 49)")
    for i, e in enumerate(sym.pseudo_forces):
        lines.append(f"Pi_{i + 1} = {sm.sstr(e)}")
    lines.append("")
    lines.append("# Appell equations M(q) sigma' = F(q, sigma, u) (eqs. 50-51)")
    for i in range(n):
        for j in range(n):
            if sym.mass_matrix[i, j] != 0:
                lines.append(f"M[{i + 1},{j + 1}] = {sm.sstr(sym.mass_matrix[i, j])}")
    for i in range(n):
        lines.append(f"F[{i + 1}] = {sm.sstr(sym.forcing[i])}")
    return "\n".join(lines) + "\n"


def _rate_names(sym: Any) -> list[Any]:
    """The states whose rates ``sym.qdot`` gives.

    The coordinates, and any further state that is not a pseudo-velocity (a tyre's lag states).
    """
    if len(sym.qdot) == len(sym.q):
        return list(sym.q)
    speeds = set(sym.sigma)
    return [x for x in sym.state if x not in speeds]


def _implicit_intro(name: str, sym: Any) -> list[str]:
    imp = sym.implicit
    n_dep = len(imp.u) - imp.n_ind_u
    return [
        f"{name}: implicit form. The equations of motion are assembled numerically at each state from the "
        "pieces below (appell.mechanics.implicit): the kinematic equations, the velocity constraints "
        f"A_c(q) u = 0 ({n_dep} dependent speeds), the configuration constraints f_h(q) = 0 and the "
        "generalized active forces f; the inertia terms come from each body's mass, inertia and "
        "partial velocities.",
        f"independent coordinates: {', '.join(map(str, imp.q[: imp.n_ind_q]))}; "
        f"dependent: {', '.join(map(str, imp.q[imp.n_ind_q :])) or 'none'}",
        f"independent speeds: {', '.join(map(str, imp.u[: imp.n_ind_u]))}; "
        f"dependent: {', '.join(map(str, imp.u[imp.n_ind_u :])) or 'none'}",
        f"bodies: {', '.join(b.name for b in imp.bodies)}",
    ]


def _implicit_text(name: str, sym: Any) -> str:
    """:func:`equations_text` of a model in implicit form (no closed-form mass matrix)."""
    import sympy as sm

    imp = sym.implicit
    lines = [f"# {line}" for line in _implicit_intro(name, sym)]
    lines += ["", "# Kinematic equations q' = q'(q, u)"]
    lines += [f"d{q}/dt = {sm.sstr(e)}" for q, e in zip(imp.q, imp.qdot, strict=True)]
    lines += ["", "# Velocity constraints A_c(q) u = 0"]
    for i in range(imp.constraint_matrix.shape[0]):
        row = sum((imp.constraint_matrix[i, j] * u for j, u in enumerate(imp.u)), sm.Integer(0))
        lines.append(f"0 = {sm.sstr(row)}")
    lines += ["", "# Configuration constraints f_h(q) = 0"]
    lines += [f"0 = {sm.sstr(e)}" for e in imp.configuration_constraints]
    lines += ["", "# Generalized active forces f (linear in the inputs)"]
    lines += [f"f[{u}] = {sm.sstr(e)}" for u, e in zip(imp.u, imp.active_forces, strict=True)]
    return "\n".join(lines) + "\n"


def _implicit_latex(name: str, sym: Any) -> str:
    """:func:`equations_latex` of a model in implicit form."""
    import sympy as sm

    imp = sym.implicit
    out = [f"% {line}" for line in _implicit_intro(name, sym)]
    out += ["% Kinematic equations", r"\begin{align}"]
    out.append(" \\\\\n".join(rf"\dot{{{sm.latex(q)}}} &= {sm.latex(e)}" for q, e in zip(imp.q, imp.qdot, strict=True)))
    out += [r"\end{align}", "% Velocity constraints A_c(q) u = 0", r"\begin{equation}"]
    out.append(rf"A_c(q) = {sm.latex(imp.constraint_matrix)}")
    out += [r"\end{equation}", "% Configuration constraints f_h(q) = 0", r"\begin{align}"]
    out.append(" \\\\\n".join(rf"0 &= {sm.latex(e)}" for e in imp.configuration_constraints))
    out += [r"\end{align}", "% Generalized active forces", r"\begin{align}"]
    out.append(
        " \\\\\n".join(rf"f_{{{sm.latex(u)}}} &= {sm.latex(e)}" for u, e in zip(imp.u, imp.active_forces, strict=True))
    )
    out.append(r"\end{align}")
    return "\n".join(out) + "\n"


def equations_latex(model: Any = None) -> str:
    """The equations of :func:`equations_text` as LaTeX (``align`` environments)."""
    import sympy as sm

    cls = _model_class(model)
    sym = cls.symbolic()
    if sym.implicit is not None and sym.mass_matrix is None:
        return _implicit_latex(cls.name, sym)
    out = ["% Kinematic equations (eq. 19)", r"\begin{align}"]
    rows = [rf"\dot{{{sm.latex(q)}}} &= {sm.latex(e)}" for q, e in zip(_rate_names(sym), sym.qdot, strict=True)]
    out.append(" \\\\\n".join(rows))
    out += [r"\end{align}", "% Pseudo-forces (eq. 49)", r"\begin{align}"]
    out.append(" \\\\\n".join(rf"\Pi_{{{i + 1}}} &= {sm.latex(e)}" for i, e in enumerate(sym.pseudo_forces)))
    out += [r"\end{align}", "% Appell equations M(q) sigma' = F (eqs. 50-51): M by named entries", r"\begin{equation}"]
    n = sym.mass_matrix.shape[0]
    names = [
        [f"M_{{{min(i, j) + 1}{max(i, j) + 1}}}" if sym.mass_matrix[i, j] != 0 else "0" for j in range(n)]
        for i in range(n)
    ]
    out.append(r"M(q) = \begin{bmatrix} " + r" \\ ".join(" & ".join(r) for r in names) + r" \end{bmatrix}")
    out += [r"\end{equation}", r"\begin{align}"]
    entries = [
        rf"M_{{{i + 1}{j + 1}}} &= {sm.latex(sym.mass_matrix[i, j])}"
        for i in range(n)
        for j in range(i, n)
        if sym.mass_matrix[i, j] != 0
    ]
    out.append(" \\\\\n".join(entries))
    out += [r"\end{align}", r"\begin{align}"]
    out.append(" \\\\\n".join(rf"F_{{{i + 1}}} &= {sm.latex(e)}" for i, e in enumerate(sym.forcing)))
    out.append(r"\end{align}")
    return "\n".join(out) + "\n"


def equations_c(model: Any = None) -> str:
    """C code (sympy's C99 printer with CSE) of M(q), F(q, sigma, u) and q' = W(q) sigma.

    The function is ``void appell_<model name>(x, u, p, M, F, qd)`` with the state, the
    inputs and the parameters in the model's order.
    """
    import sympy as sm
    from sympy.printing.c import C99CodePrinter

    cls = _model_class(model)
    sym = cls.symbolic()
    if sym.mass_matrix is None:
        raise InvalidInputError(
            f"{cls.name}'s equations are in implicit form (the mass matrix is assembled numerically from "
            "per-body pieces), so there is no closed-form M, F to print as C; use --text or --latex"
        )
    printer = C99CodePrinter()
    exprs = list(sym.mass_matrix) + list(sym.forcing) + list(sym.qdot)
    reps, reduced = sm.cse(exprs, symbols=sm.numbered_symbols("c"))
    n, nq = len(sym.sigma), len(sym.q)
    fname = "appell_" + re.sub(r"\W", "_", cls.name)
    lines: list[str] = [
        f"/* Generated by appell: the Appell equations M sigma' = F and q' = W sigma of {cls.name}.",
        " * x: state, u: inputs, p: parameters (the model's order:",
        f" *   x = ({', '.join(str(s) for s in sym.state)}),",
        f" *   u = ({', '.join(str(s) for s in sym.inputs)}),",
        f" *   p = ({', '.join(str(s) for s in sym.params)})).",
        f" * Outputs: M (row-major {n}x{n}), F ({n}), qd ({nq}). */",
        "#include <math.h>",
        f"void {fname}(const double *x, const double *u, const double *p,",
        " " * (len(fname) + 6) + "double *M, double *F, double *qd) {",
    ]
    # declare only what the expressions use: no unused variables under gcc -Wall
    used = set().union(*(e.free_symbols for _, e in reps), *(e.free_symbols for e in reduced))
    for i, s in enumerate(sym.state):
        if s in used:
            lines.append(f"    const double {s} = x[{i}];")
    for i, s in enumerate(sym.inputs):
        if s in used:
            lines.append(f"    const double {s} = u[{i}];")
    for i, s in enumerate(sym.params):
        if s in used:
            lines.append(f"    const double {s} = p[{i}];")
    for s, e in reps:
        lines.append(f"    const double {s} = {printer.doprint(e)};")
    for k, e in enumerate(reduced):
        if k < n * n:
            target = f"M[{k}]"
        elif k < n * n + n:
            target = f"F[{k - n * n}]"
        else:
            target = f"qd[{k - n * n - n}]"
        lines.append(f"    {target} = {printer.doprint(e)};")
    lines.append("}")
    return "\n".join(lines) + "\n"
