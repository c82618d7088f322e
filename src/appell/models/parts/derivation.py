"""The derivation of a model: symbolic equations, generated code, both cached on disk.

:class:`~appell.models.base.Model` keeps the declarations (states, inputs, parameters,
:meth:`~appell.models.base.Model.build`); the steps from a declared model to its numbers live
here, as functions of the model class that the model's classmethods delegate to (so that a
subclass still overrides a step by overriding the classmethod):

* :func:`derive` — :class:`~appell.mechanics.AppellMethod` to a :class:`SymbolicResult` in
  plain symbols (eqs. 19, 49–51), in the explicit or the implicit form;
* :func:`symbolic` — the same, loaded from the disk cache or derived and stored;
* :func:`generate` and :func:`numeric_code` — the numeric source of one code-generation
  pipeline (:func:`appell.mechanics.codegen.generate_source`), cached, and compiled.

The model's contact component (:func:`appell.models.components.contact_of`) takes part in
each step through its hooks: its symbolic extras and closing step in :func:`derive` (a tyre
law inserted, the normal force eliminated), the states it adds in :func:`check_state_order`,
its residual and its extra generated functions in :func:`generate` and :func:`numeric_code`.
The model class overrides none of these steps for its contact.

The cache is keyed by :func:`cache_key`: the model's name, the sources that shape the result
(``Model._source_files``, the contact's source files included) and the library versions.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeGuard

from appell.errors import ModelDefinitionError
from appell.mechanics import cache, shipped
from appell.models.components import contact_of

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = [
    "SymbolicResult",
    "cache_key",
    "check_state_order",
    "derive",
    "generate",
    "numeric_code",
    "shipped_key",
    "source_fingerprint",
]

_CACHE_FORMAT = "3"
_GENERATED = ("core", "core_scalar", "energy", "jacobians")
_IMPLICIT_GENERATED = ("constraint", "constraint_scalar", "pieces", "pieces_scalar", "config", "layout")


@dataclass
class SymbolicResult:
    """The symbolic equations of motion in plain sympy symbols.

    Attributes
    ----------
    state, inputs, params : list of Symbol
        Plain symbols for the state (model order), the inputs and the parameters.
    sigma, q : list of Symbol
        Pseudo-velocities and independent coordinates (plain symbols).
    mass_matrix, forcing : Matrix
        Appell equations ``mass_matrix @ sigma' = forcing`` (eq. 51).
    qdot : Matrix
        Kinematic equations ``q' = W(q) sigma`` (eq. 19).
    kinematic_matrix : Matrix
        ``W(q)``.
    kinematic_determinant : Expr
        Determinant of the kinematic system of eq. 18.
    pseudo_forces : Matrix
        ``Pi`` (eq. 49).
    energy, input_power : Expr
        Total mechanical energy and the power of the inputs.
    extras : dict
        Model-specific expressions (e.g. reduced Gibbs functions for display).
    form : str
        ``"explicit"`` (the fields above are formed) or ``"implicit"`` (``mass_matrix``,
        ``forcing``, ``kinematic_matrix``, ``pseudo_forces``, ``input_power`` are ``None``;
        :attr:`implicit` holds the per-body pieces, see :mod:`appell.mechanics.implicit`).
    implicit : ImplicitPieces or None
        The implicit form's pieces in plain symbols.
    """

    state: list[Any]
    inputs: list[Any]
    params: list[Any]
    sigma: list[Any]
    q: list[Any]
    mass_matrix: Any
    forcing: Any
    qdot: Any
    kinematic_matrix: Any
    kinematic_determinant: Any
    pseudo_forces: Any
    energy: Any
    input_power: Any
    extras: dict[str, Any]
    form: str = "explicit"
    implicit: Any = None

    def symbol(self, name: str) -> Any:
        """The plain symbol (state, input or parameter) called ``name``."""
        for s in [*self.state, *self.inputs, *self.params]:
            if s.name == name:
                return s
        raise KeyError(name)


def source_fingerprint(paths: Sequence[Path]) -> str:
    """Digest of the files' contents (a missing file counts as empty)."""
    parts = []
    for path in paths:
        try:
            parts.append(path.read_bytes())
        except OSError:
            parts.append(b"")
    return cache.digest(*parts)


def cache_key(cls: type[Model]) -> str:
    """Key of the cached derivation: model name, sources and library versions."""
    memo = cls._loaded.get(f"key:{cls.__module__}.{cls.__qualname__}")
    if memo is not None:
        return memo
    import numpy

    try:
        from importlib.metadata import version

        sympy_version = version("sympy")
    except Exception:  # pragma: no cover
        sympy_version = "unknown"
    key = cache.digest(
        _CACHE_FORMAT,
        cls.__name__,
        sympy_version,
        numpy.__version__,
        source_fingerprint(cls._source_files()),
    )
    cls._loaded[f"key:{cls.__module__}.{cls.__qualname__}"] = key
    return key


def shipped_key(cls: type[Model]) -> str:
    """Portable key of a model's shipped derivation: name and sources, no library versions.

    A shipped entry (:mod:`appell.mechanics.shipped`) serves any installed sympy and numpy;
    an edited source file changes the key, so a stale shipped derivation is never used.
    """
    memo = cls._loaded.get(f"shipped:{cls.__module__}.{cls.__qualname__}")
    if memo is not None:
        return memo
    key = cache.digest("appell-shipped", _CACHE_FORMAT, cls.__name__, source_fingerprint(cls._source_files()))
    cls._loaded[f"shipped:{cls.__module__}.{cls.__qualname__}"] = key
    return key


def derive(cls: type[Model]) -> SymbolicResult:
    """Derive the equations of motion symbolically (no cache)."""
    import sympy as sm

    method, psyms = cls.build()
    contact = contact_of(cls)
    dyn = list(method.state)
    cls._check_state_order(method)
    plain = {s: sm.Symbol(cls.state_names[i]) for i, s in enumerate(dyn)}
    to_plain_map = dict(plain)

    def to_plain(expr: Any) -> Any:
        # xreplace: exact replacement of the dynamicsymbols, much faster than subs
        return sm.sympify(expr).xreplace(to_plain_map) if expr is not None else None

    for s, name in zip(method.inputs, cls.input_names):
        if not isinstance(s, sm.Symbol):  # dynamicsymbol input
            to_plain_map[s] = sm.Symbol(name)
    inputs = [to_plain_map.get(s, s) for s in method.inputs]
    if getattr(method, "form", "explicit") == "implicit":
        for s in method.u_all:
            to_plain_map.setdefault(s, sm.Symbol(str(s.func)))
        pieces = method.implicit.xreplace(to_plain_map)
        # input power w . (df/du_in) u_in; kept when it needs only the state (the compiled
        # solvers' motor-energy metrics), e.g. T_phi phi' + T_delta delta' + T_R theta_R'
        power = None
        if inputs:
            u_in = sm.Matrix(inputs)
            power = (sm.Matrix(pieces.u).T * pieces.active_forces.jacobian(u_in) * u_in)[0]
            if power.free_symbols & (set(pieces.u) - set(plain.values())):
                power = None
        result = SymbolicResult(
            state=[plain[s] for s in dyn],
            inputs=list(inputs),
            params=[psyms[p.name] for p in cls.parameters],
            sigma=[plain[s] for s in method.u],
            q=[plain[s] for s in method.q_all],
            mass_matrix=None,
            forcing=None,
            qdot=pieces.qdot,
            kinematic_matrix=None,
            kinematic_determinant=None,
            pseudo_forces=None,
            energy=None,
            input_power=power,
            extras={**cls._extras(method, to_plain), **contact.derivation_extras(method, to_plain)},
            form="implicit",
            implicit=pieces,
        )
        result.extras.setdefault("timings", dict(method.timings))
        return result
    result = SymbolicResult(
        state=[plain[s] for s in dyn],
        inputs=list(inputs),
        params=[psyms[p.name] for p in cls.parameters],
        sigma=[plain[s] for s in method.u],
        q=[plain[s] for s in method.q],
        mass_matrix=to_plain(method.mass_matrix),
        forcing=to_plain(method.forcing),
        qdot=to_plain(method.qdot),
        kinematic_matrix=to_plain(method.kinematic_matrix),
        kinematic_determinant=to_plain(method.kinematic_determinant),
        pseudo_forces=to_plain(method.pseudo_forces),
        energy=to_plain(method.energy),
        input_power=to_plain(method.input_power()),
        extras={**cls._extras(method, to_plain), **contact.derivation_extras(method, to_plain)},
    )
    result.extras.setdefault("timings", dict(method.timings))
    contact.close_derivation(cls, result)
    return result


def check_state_order(cls: type[Model], method: Any, custom_layout: bool) -> None:
    """The model's :attr:`state_names` must be the method's state, in its order (note item 7).

    The states the contact adds (:meth:`~appell.models.components.Contact.added_states`)
    follow the method's. The explicit numeric layer solves ``[sigma'; q']`` (eq. 54), so an
    explicit method's coordinates must keep that order in the state (its pseudo-velocities
    may sit anywhere: :func:`appell.mechanics.numeric.state_layout`); an implicit one may use
    any order.

    Parameters
    ----------
    cls : type[Model]
        The model class.
    method : AppellMethod or ImplicitAppellMethod
        Its derived equations.
    custom_layout : bool
        Whether the model assembles its own state layout (then any order is allowed).
    """
    added = list(contact_of(cls).added_states())
    names = [*(str(getattr(s, "func", s)) for s in method.state), *added]
    if names != list(cls.state_names) and not custom_layout:
        raise ModelDefinitionError(
            f"{cls.__name__}.state_names = {list(cls.state_names)} does not match the state of the method "
            f"{names}; pass state=[...] to the method in the order of state_names (or fix state_names)."
        )
    sigma = [str(s.func) for s in method.u]
    if sigma != list(cls.sigma_names):
        raise ModelDefinitionError(
            f"{cls.__name__}.sigma_names = {list(cls.sigma_names)} does not match the method's pseudo-velocities "
            f"{sigma}; list them in the same order."
        )
    if getattr(method, "form", "explicit") == "implicit" or custom_layout:
        return
    # the explicit form solves [sigma'; q'; added']: the coordinates (and the contact's added
    # states) keep that order in the state, the pseudo-velocities may sit anywhere
    # (appell.mechanics.numeric.state_layout, e.g. the tyre's slip speeds after the coordinates)
    solved = [*sigma, *(str(s.func) for s in method.q), *added]
    coordinates = [n for n in names if n not in sigma]
    if sorted(names) != sorted(solved) or coordinates != solved[len(sigma) :]:
        raise ModelDefinitionError(
            f"{cls.__name__}: the explicit form needs the state [*sigma, *q] = "
            f"{[str(s.func) for s in [*method.u, *method.q]]} (eq. 54), got {names}; pass that order as state=."
        )


def symbolic(cls: type[Model]) -> SymbolicResult:
    """The symbolic equations, loaded from the disk cache or derived and stored."""
    key = cls.cache_key()
    memo = cls._loaded.get(key + ".sym")
    if memo is not None:
        return memo
    result = cache.load_pickle(key, "sym")
    if not isinstance(result, SymbolicResult):  # the shipped derivation, if its sources are these
        result = shipped.load_pickle(shipped_key(cls), "sym")
        if isinstance(result, SymbolicResult):
            cls._loaded[key + ".sym"] = result
            return result
        result = cls.derive()
        try:
            cache.store_pickle(key, "sym", result)
        except OSError:  # a read-only cache directory must not stop the work
            pass
    cls._loaded[key + ".sym"] = result
    return result


def generate(cls: type[Model]) -> dict[str, Any]:
    """The numeric source: explicit ``M``, ``F``, ``q'``, energy and Jacobians, or the implicit pieces."""
    import sympy as sm

    from appell.mechanics.codegen import generate_source

    sym = cls.symbolic()
    x, u, p = sym.state, sym.inputs, sym.params
    if sym.form == "implicit":
        from appell.mechanics.implicit import generate_implicit

        code = generate_implicit(sym.implicit, x, u, p)
        code["form"] = "implicit"
        return code
    args = {"x": x, "u": u, "p": p}
    n_s = len(sym.sigma)
    sdot = sm.Matrix(sm.symbols(f"_sd0:{n_s}"))
    core_outputs = {"M": sym.mass_matrix, "F": sym.forcing, "qd": sym.qdot}
    core = generate_source("core", core_outputs, args)
    core_scalar = generate_source("core_scalar", core_outputs, args, scalar=True)
    energy = generate_source("energy", {"E": sm.Matrix([sym.energy]), "P": sm.Matrix([sym.input_power])}, args)
    contact = contact_of(cls)
    residual = contact.residual(sym, sdot)
    if residual is None:
        residual = cls._residual(sym, sdot)
    xs = sm.Matrix(x)
    jac = generate_source(
        "jacobians",
        {
            "M": sym.mass_matrix,
            "dr_dx": residual.jacobian(xs),
            "dF_du": sym.forcing.jacobian(sm.Matrix(u)) if u else sm.zeros(n_s, 0),
            "dqd_dx": sym.qdot.jacobian(xs),
        },
        {"x": x, "u": u, "s": list(sdot), "p": p},
    )
    return {
        "core": core.source,
        "core_scalar": core_scalar.source,
        "energy": energy.source,
        "jacobians": jac.source,
        "ops": {
            "core": [core.ops_before_cse, core.ops_after_cse],
            "energy": [energy.ops_before_cse, energy.ops_after_cse],
            "jacobians": [jac.ops_before_cse, jac.ops_after_cse],
        },
        **contact.generate(sym),
    }


def _complete(code: Any, extra: tuple[str, ...] = ()) -> TypeGuard[dict[str, Any]]:
    """Whether a loaded ``.num`` entry holds every generated source its form needs.

    Parameters
    ----------
    code : object
        The loaded entry (a dict of generated sources, or anything a damaged file held).
    extra : tuple of str
        The contact's generated functions (e.g. the tyre's contact forces) an explicit form needs.
    """
    if not isinstance(code, dict):
        return False
    needed = _IMPLICIT_GENERATED if code.get("form") == "implicit" else (*_GENERATED, *extra)
    return set(needed) | {"ops"} <= set(code)


def numeric_code(cls: type[Model]) -> dict[str, Any]:
    """Generated numeric source (cached on disk)."""
    key = cls.cache_key()
    memo = cls._loaded.get(key + ".num")
    if memo is not None:
        return memo
    code = cache.load_pickle(key, "num")
    extra = contact_of(cls).generated
    if not _complete(code, extra):
        code = shipped.load_pickle(shipped_key(cls), "num")
    if not _complete(code, extra):
        code = cls._generate()
        try:
            cache.store_pickle(key, "num", code)
        except OSError:
            pass
    from appell.mechanics._runtime import compile_source

    code = dict(code)
    if code.get("form") == "implicit":
        from appell.mechanics._implicit_runtime import ImplicitFunctions

        code["functions"] = {"implicit": ImplicitFunctions(code)}
    else:
        code["functions"] = {
            name: compile_source(code[name], name, scalar=name.endswith("_scalar")) for name in _GENERATED
        }
        # the contact's functions (e.g. the tyre's contact forces), array code
        code["functions"].update({name: compile_source(code[name], name) for name in extra})
    cls._loaded[key + ".num"] = code
    return code
