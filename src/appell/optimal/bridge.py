"""The bridge to CasADi: a model's equations of motion as CasADi functions.

The symbolic equations of a model (:meth:`appell.models.base.Model.symbolic`) are crossed
once into CasADi's scalar graph (``SX``): every sympy node becomes one CasADi node, with a
memo on the sympy node so that a subexpression shared in the sympy tree is shared in the
graph (CasADi's own common-subexpression pass, :func:`casadi.cse`, then folds the rest).
From that graph:

* :func:`casadi_rhs` — ``f(x, u, p) -> x'`` of an explicit model (``M sigma' = F`` solved with
  the structural sparsity of ``M``, ``q' = W(q) sigma``), laid out in the model's state order;
  an implicit model (the Whipple bicycle) gets the same function from its assembled Appell
  equations (:mod:`appell.mechanics._implicit_runtime`, written in CasADi operations);
* :func:`casadi_residual` — ``r(x, xdot, u, p) = [M sigma' - F; q' - qd]``, zero exactly
  when ``xdot = f(x, u, p)``: the form an implicit model is integrated or collocated in;
* :func:`casadi_friction_use` — ``|F| / (mu N)`` of a tyre model's contact (the
  ``contact`` expressions of its derivation at ``sigma' = f``), for friction-use limits;
* :func:`interval_integrator` — ``F(x, u, p) -> x(t + dt)`` by ``steps`` classical RK4
  substeps with the input held: the one interval function a multiple-shooting problem or an
  NMPC calls ``N`` times (generating code for a whole NLP as one graph does not finish).

Parameters enter as the model's parameter vector (:attr:`Model.p`, in the order of
:attr:`Model.parameters`); states and inputs in :attr:`Model.state_names` and
:attr:`Model.input_names` order. CasADi is an optional dependency (``pip install
"appell[optimal]"``); without it these functions raise :class:`~appell.errors.InvalidInputError` saying so.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from appell.errors import InvalidInputError, ModelDefinitionError
from appell.mechanics.numeric import state_layout

__all__ = [
    "casadi_friction_use",
    "casadi_residual",
    "casadi_rhs",
    "import_casadi",
    "interval_integrator",
    "to_casadi",
]

_memo: dict[tuple[str, ...], Any] = {}


def import_casadi() -> Any:
    """The ``casadi`` module, or a clear error saying how to install it.

    Raises
    ------
    InvalidInputError
        When CasADi (>= 3.8) is not installed, saying how to install it.
    """
    try:
        import casadi
    except ImportError:  # pragma: no cover - the test extra installs it
        raise InvalidInputError(
            "appell.optimal needs CasADi: install it with pip install 'appell[optimal]' (casadi>=3.8)."
        ) from None
    return casadi


def _functions(ca: Any) -> dict[str, Callable[..., Any]]:
    return {
        "sin": ca.sin,
        "cos": ca.cos,
        "tan": ca.tan,
        "asin": ca.asin,
        "acos": ca.acos,
        "atan": ca.atan,
        "sinh": ca.sinh,
        "cosh": ca.cosh,
        "tanh": ca.tanh,
        "exp": ca.exp,
        "log": ca.log,
        "sqrt": ca.sqrt,
        "Abs": ca.fabs,
        "sign": ca.sign,
        "atan2": ca.atan2,
    }


def to_casadi(exprs: Sequence[Any], symbols: dict[Any, Any]) -> list[Any]:
    """Sympy expressions as CasADi ``SX`` scalars, one CasADi node per distinct sympy node.

    Parameters
    ----------
    exprs : sequence of sympy.Expr
        The expressions.
    symbols : dict
        sympy symbol -> CasADi ``SX`` scalar for every free symbol of the expressions.

    Returns
    -------
    list of casadi.SX
        One scalar per expression.

    Raises
    ------
    ModelDefinitionError
        For a free symbol without a CasADi counterpart or a function CasADi has no
        equivalent of (naming it).
    """
    import sympy as sm

    ca = import_casadi()
    funcs = _functions(ca)
    memo: dict[Any, Any] = dict(symbols)

    def leaf(e: Any) -> Any:
        if e.is_Number or e.is_NumberSymbol:
            return ca.SX(float(e))
        raise ModelDefinitionError(
            f"the symbol {e} has no CasADi counterpart: it is neither a state, an input nor a parameter of the model."
        )

    def combine(e: Any, args: list[Any]) -> Any:
        if isinstance(e, sm.Add):
            out = args[0]
            for a in args[1:]:
                out = out + a
            return out
        if isinstance(e, sm.Mul):
            out = args[0]
            for a in args[1:]:
                out = out * a
            return out
        if isinstance(e, sm.Pow):
            exponent = e.args[1]
            if exponent.is_Integer:
                n = int(exponent)
                if n == -1:
                    return 1 / args[0]
                return ca.constpow(args[0], n)
            if exponent == sm.Rational(1, 2):
                return ca.sqrt(args[0])
            if exponent == sm.Rational(-1, 2):
                return 1 / ca.sqrt(args[0])
            return args[0] ** args[1]
        name = type(e).__name__
        if name in funcs:
            return funcs[name](*args)
        if isinstance(e, sm.Min | sm.Max):
            f = ca.fmin if isinstance(e, sm.Min) else ca.fmax
            out = args[0]
            for a in args[1:]:
                out = f(out, a)
            return out
        raise ModelDefinitionError(
            f"the function {name} of the model's equations has no CasADi equivalent in appell.optimal; "
            "write the model with elementary functions (sin, cos, tan, tanh, atan, sqrt, exp, log, Abs, Min, Max)."
        )

    # an explicit stack, not recursion: generated expressions can nest deeper than Python's limit
    out = []
    for root in exprs:
        root = sm.sympify(root)
        stack: list[tuple[Any, bool]] = [(root, False)]
        while stack:
            node, expanded = stack.pop()
            if node in memo:
                continue
            if not node.args:
                memo[node] = leaf(node)
                continue
            if expanded:
                memo[node] = combine(node, [memo[a] for a in node.args])
                continue
            stack.append((node, True))
            stack.extend((a, False) for a in node.args if a not in memo)
        out.append(memo[root])
    return out


def _sym(ca: Any, name: str, n: int) -> Any:
    return ca.SX.sym(name, n)


def _matrix(ca: Any, expr: Any, symbols: dict[Any, Any]) -> Any:
    """A sympy matrix as an SX matrix whose structural zeros are the sympy zeros (sparse solves)."""
    rows, cols = expr.shape
    entries = [(i, j, expr[i, j]) for i in range(rows) for j in range(cols) if expr[i, j] != 0]
    values = to_casadi([e for _, _, e in entries], symbols)
    out = ca.SX(rows, cols)
    for (i, j, _), v in zip(entries, values):
        out[i, j] = v
    return out


def _symbols(sym: Any, x: Any, u: Any, p: Any) -> dict[Any, Any]:
    mapping: dict[Any, Any] = {}
    for vec, names in ((x, sym.state), (u, sym.inputs), (p, sym.params)):
        for i, s in enumerate(names):
            mapping[s] = vec[i]
    return mapping


def _explicit_parts(model: Any, x: Any, u: Any, p: Any) -> tuple[Any, Any, Any, list[int], list[int]]:
    """``M``, ``F``, ``qd`` and the state positions of ``sigma'`` and ``q'`` of an explicit model."""
    ca = import_casadi()
    sym = model.symbolic()
    mapping = _symbols(sym, x, u, p)
    M = _matrix(ca, sym.mass_matrix, mapping)
    F = ca.vertcat(*to_casadi(list(sym.forcing), mapping))
    qd = ca.vertcat(*to_casadi(list(sym.qdot), mapping))
    n_s, n_q = len(sym.sigma), len(sym.qdot)
    # where the model puts sigma' and q' in x' (the tyre unicycle lists its slip speeds last):
    # x'[k] is solved[layout[k]] in the solved order [sigma'; q']
    found = state_layout(model.state_names, model.sigma_names)
    layout = np.arange(n_s + n_q) if found is None else np.asarray(found)
    sigma_at = [int(np.flatnonzero(layout == k)[0]) for k in range(n_s)]
    q_at = [int(np.flatnonzero(layout == n_s + k)[0]) for k in range(n_q)]
    return M, F, qd, sigma_at, q_at


def _implicit_parts(model: Any, x: Any, u: Any, p: Any) -> tuple[Any, Any, Any, list[int], list[int]]:
    """The implicit form's ``M``, ``F`` (eq. 51) and ``q'`` assembled from the per-body pieces.

    The CasADi transcription of :func:`appell.mechanics._implicit_runtime._assemble`: dependent
    speeds ``w = T sigma`` from the constraint matrix, then the Gibbs–Appell sums over bodies.
    """
    import sympy as sm

    ca = import_casadi()
    sym = model.symbolic()
    pieces = sym.implicit
    mapping = _symbols(sym, x, u, p)
    index = {s: i for i, s in enumerate(sym.state)}
    ns, nu = pieces.n_ind_u, len(pieces.u)
    nd = nu - ns
    sigma_at = [index[s] for s in pieces.u[:ns]]
    q_at = [index[s] for s in pieces.q]
    sigma = ca.vertcat(*[x[i] for i in sigma_at])
    T = ca.SX(nu, ns)
    T[:ns, :] = ca.SX.eye(ns)
    if nd:
        Ac = _matrix(ca, sm.Matrix(pieces.constraint_matrix), mapping)
        Ai, Ad = Ac[:, :ns], Ac[:, ns:]
        X = ca.solve(Ad, Ai)
        T[ns:, :] = -X
        w = ca.vertcat(sigma, -X @ sigma)
    else:
        w = sigma
    speeds = dict(mapping)
    for k, s in enumerate(pieces.u):
        speeds[s] = w[k]
    qd = ca.vertcat(*to_casadi(list(pieces.qdot), speeds))
    fu = ca.vertcat(*to_casadi(list(pieces.active_forces), speeds))
    t0 = ca.SX(nu, 1)
    if nd:
        bc = ca.vertcat(*to_casadi(list(pieces.constraint_rest), speeds))
        t0[ns:] = -ca.solve(Ad, bc)
    M = ca.SX(ns, ns)
    F = T.T @ fu
    for b in pieces.bodies:
        V = _matrix(ca, sm.Matrix(b.partial_velocity), speeds)
        W = _matrix(ca, sm.Matrix(b.partial_angular_velocity), speeds)
        a0 = ca.vertcat(*to_casadi(list(b.acceleration_rest), speeds))
        al0 = ca.vertcat(*to_casadi(list(b.angular_acceleration_rest), speeds))
        J = _matrix(ca, sm.Matrix(b.inertia), speeds)
        (m,) = to_casadi([b.mass], speeds)
        VT, WT = V @ T, W @ T
        ar = V @ t0 + a0
        alr = W @ t0 + al0
        om = W @ w
        M = M + m * (VT.T @ VT) + WT.T @ J @ WT
        rest = J @ alr + ca.cross(om, J @ om)
        F = F - m * (VT.T @ ar) - WT.T @ rest
    return M, F, qd, sigma_at, q_at


def _parts(model: Any, x: Any, u: Any, p: Any) -> tuple[Any, Any, Any, list[int], list[int]]:
    form = model.symbolic().form
    return (_implicit_parts if form == "implicit" else _explicit_parts)(model, x, u, p)


def _key(model: Any, kind: str, *extra: str) -> tuple[str, ...]:
    return (type(model).cache_key(), kind, *extra)


def _symbols_of(model: Any) -> tuple[Any, Any, Any]:
    ca = import_casadi()
    return (
        _sym(ca, "x", model.n_states),
        _sym(ca, "u", model.n_inputs),
        _sym(ca, "p", len(model.parameters)),
    )


def casadi_rhs(model: Any) -> Any:
    """The right-hand side ``x' = f(x, u, p)`` of a model as a CasADi function.

    Parameters
    ----------
    model : appell.models.base.Model
        Any model; an explicit one solves ``M sigma' = F`` with the structural zeros of ``M``,
        an implicit one assembles ``M`` and ``F`` from its per-body pieces first.

    Returns
    -------
    casadi.Function
        ``Function('f', [x, u, p], [xdot])`` with ``x`` (n,), ``u`` (m,), ``p`` the model's
        parameter vector (:attr:`Model.p`); ``xdot`` in the model's state order. It agrees
        with :meth:`Model.rhs` to round-off.
    """
    key = _key(model, "rhs")
    if key in _memo:
        return _memo[key]
    ca = import_casadi()
    x, u, p = _symbols_of(model)
    M, F, qd, sigma_at, q_at = _parts(model, x, u, p)
    sd = ca.solve(M, F)
    xdot = ca.SX(model.n_states, 1)
    for k, i in enumerate(sigma_at):
        xdot[i] = sd[k]
    for k, i in enumerate(q_at):
        xdot[i] = qd[k]
    f = ca.Function("f", [x, u, p], [ca.cse(xdot)], ["x", "u", "p"], ["xdot"])
    _memo[key] = f
    return f


def casadi_residual(model: Any) -> Any:
    """The equations of motion as a residual ``r(x, xdot, u, p)``, zero on the motion.

    Parameters
    ----------
    model : appell.models.base.Model
        Any model (explicit or implicit).

    Returns
    -------
    casadi.Function
        ``Function('r', [x, xdot, u, p], [r])`` with ``r = [M(q) sigma' - F(x, u); q' - qd(x)]``:
        the ``n_sigma`` Appell equations (eq. 51, ``sigma'`` read from ``xdot`` at the
        pseudo-velocities' positions) then the kinematic equations (eq. 19, ``q'`` read from
        ``xdot`` at the coordinates' positions). It vanishes exactly when
        ``xdot = model.rhs(x, u)``; an implicit model is integrated or collocated in this form
        without forming ``M^-1``.
    """
    key = _key(model, "residual")
    if key in _memo:
        return _memo[key]
    ca = import_casadi()
    x, u, p = _symbols_of(model)
    xdot = _sym(ca, "xdot", model.n_states)
    M, F, qd, sigma_at, q_at = _parts(model, x, u, p)
    sd = ca.vertcat(*[xdot[i] for i in sigma_at])
    qdot = ca.vertcat(*[xdot[i] for i in q_at])
    r = ca.vertcat(M @ sd - F, qdot - qd)
    f = ca.Function("r", [x, xdot, u, p], [ca.cse(r)], ["x", "xdot", "u", "p"], ["r"])
    _memo[key] = f
    return f


def interval_integrator(model: Any, dt: float, steps: int = 1) -> Any:
    """One interval of the dynamics with the input held: ``x(t + dt) = F(x(t), u, p)``.

    Parameters
    ----------
    model : appell.models.base.Model
        Any model (:func:`casadi_rhs`).
    dt : float
        Length of the interval (s), positive.
    steps : int
        Classical RK4 substeps per interval (each ``dt / steps`` long), at least 1.

    Returns
    -------
    casadi.Function
        ``Function('F', [x, u, p], [x_next])``, one ``SX`` graph (a few copies of the
        right-hand side): the function a multiple-shooting problem calls once per interval,
        and the unit whose C code (with its derivatives) is generated and compiled.

    Raises
    ------
    InvalidInputError
        For a non-positive or non-finite ``dt`` or ``steps`` below 1.
    """
    if not (isinstance(dt, int | float) and np.isfinite(dt) and dt > 0):
        raise InvalidInputError(f"dt = {dt!r} is not a positive finite number of seconds; give the interval length.")
    if isinstance(steps, bool) or not isinstance(steps, int | np.integer) or steps < 1:
        raise InvalidInputError(f"steps = {steps!r} is not a whole number of at least 1; give the RK4 substeps.")
    key = _key(model, "interval", repr(float(dt)), str(int(steps)))
    if key in _memo:
        return _memo[key]
    ca = import_casadi()
    f = casadi_rhs(model)
    x, u, p = _symbols_of(model)
    h = float(dt) / int(steps)
    xk = x
    for _ in range(int(steps)):
        k1 = f(xk, u, p)
        k2 = f(xk + 0.5 * h * k1, u, p)
        k3 = f(xk + 0.5 * h * k2, u, p)
        k4 = f(xk + h * k3, u, p)
        xk = xk + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
    F = ca.Function("F", [x, u, p], [ca.cse(xk)], ["x", "u", "p"], ["x_next"])
    _memo[key] = F
    return F


def casadi_friction_use(model: Any, squared: bool = False) -> Any:
    """A tyre model's friction use ``sqrt(F_x^2 + F_y^2) / (mu N)`` as a CasADi function.

    The tyre forces and the normal force are the contact expressions of the model's own
    derivation (those ``model.contact`` evaluates), at the accelerations ``sigma'`` of
    :func:`casadi_rhs`; they agree with :meth:`TyreContactModel.friction_use` to round-off.

    Parameters
    ----------
    model : appell.models.base.Model
        A model whose contact is a tyre (the ``tyre_unicycle`` family).
    squared : bool
        Return the square of the friction use instead: smooth where the tyre force vanishes
        (the square root's derivative is infinite there), the form a constraint takes.

    Returns
    -------
    casadi.Function
        ``Function('friction_use', [x, u, p], [use])`` (or its square).

    Raises
    ------
    InvalidInputError
        A model without tyre-contact expressions (a no-slip contact has no friction use).
    """
    key = _key(model, "friction_use", str(bool(squared)))
    if key in _memo:
        return _memo[key]
    sym = model.symbolic()
    contact = getattr(sym, "extras", {}).get("contact")
    if not contact or "mu" not in model.params or not {"N", "F_x", "F_y"} <= set(contact):
        raise InvalidInputError(
            f"model {model.name!r} has no tyre contact (its contact rolls without slip), so it has no friction "
            "use to limit; plan on a tyre model (e.g. tyre_unicycle) or leave friction_use out."
        )
    ca = import_casadi()
    x, u, p = _symbols_of(model)
    xdot = casadi_rhs(model)(x, u, p)
    found = state_layout(model.state_names, model.sigma_names)  # where x' holds each sigma' (as in the rhs)
    layout = np.arange(model.n_states) if found is None else np.asarray(found)
    mapping = _symbols(sym, x, u, p)
    for k, s in enumerate(sym.extras["contact_args"]):  # sigma' in the derivation's order
        mapping[s] = xdot[int(np.flatnonzero(layout == k)[0])]
    N, Fx, Fy = to_casadi([contact["N"], contact["F_x"], contact["F_y"]], mapping)
    mu = p[[q.name for q in model.parameters].index("mu")]
    square = (Fx**2 + Fy**2) / (mu * N) ** 2
    out = square if squared else ca.sqrt(square)
    f = ca.Function("friction_use", [x, u, p], [ca.cse(out)], ["x", "u", "p"], ["use"])
    _memo[key] = f
    return f
