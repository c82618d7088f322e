"""The measurement functions of a sensor set, from the model's own symbolic mechanics.

The gyro of an IMU on body ``b`` reads ``omega_b`` (the body frame's angular velocity in the
inertial frame) in body-frame components; its accelerometer reads the specific force
``a_S - g`` of its mount point ``S`` (fixed in ``b`` at ``position`` from the body's mass
centre), in body-frame components; an encoder reads the angle the model declares for it
(:class:`~appell.models.components.SensorMounts`). The expressions are built from the frames
and points of :meth:`~appell.models.base.Model.build` (the mechanics the equations of motion
are derived from), with the coordinate rates replaced by the kinematic equations (eq. 19), so

``y = h(x, s)``,  ``s = sigma'`` (the pseudo-accelerations, from the model's rhs),

and the exact Jacobians ``dh/dx`` and ``dh/ds`` are sympy's derivatives of the same
expressions. The mount positions are run-time constants ``c`` (a moved IMU compiles nothing).

For an implicit model (the bicycle) the expressions hold the dependent speeds too: ``y =
h(x, w, s)`` with ``w`` the dependent speeds and ``s`` the derivatives of all speeds
(independent first); :func:`measurement_sources` then writes the NumPy form only.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeGuard

from appell.codegen.parse import parse_generated
from appell.errors import InvalidInputError
from appell.mechanics import cache, shipped

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = ["MeasurementSources", "emit_writer", "measurement_sources", "sensors_made", "sensors_shipped_key"]

_FORMAT = "4"
_memo: dict[str, MeasurementSources] = {}
#: ``(model class, identity) -> stored fields`` of every layout this process made or loaded
_by_identity: dict[tuple[type, str], dict[str, Any]] = {}
_FIELDS = frozenset({"names", "reads", "n_dependent", "numpy", "kernel", "rhs_jacobian"})


def sensors_shipped_key(model_cls: type[Model], identity: str) -> str:
    """Portable key of a sensor layout's shipped sources (:mod:`appell.mechanics.shipped`).

    Parameters
    ----------
    model_cls : type of Model
        The model (its :func:`~appell.models.parts.derivation.shipped_key` is part of the key).
    identity : str
        The layout: the IMUs' bodies and the encoders (as :func:`measurement_sources` names it).
    """
    from pathlib import Path

    from appell.codegen import emit
    from appell.mechanics import codegen
    from appell.models import components
    from appell.models.parts.derivation import shipped_key, source_fingerprint

    # what writes the sources: this module, the generators, the mounts' declarations
    here = Path(emit.__file__)
    files = [Path(__file__), Path(codegen.__file__), here, here.with_name("parse.py"), Path(components.__file__)]
    return cache.digest("appell-sensors", _FORMAT, shipped_key(model_cls), identity, source_fingerprint(files))


def sensors_made() -> list[tuple[type[Model], str, dict[str, Any]]]:
    """``(model class, layout identity, stored fields)`` of every sensor layout this process made or loaded."""
    return [(cls, identity, stored) for (cls, identity), stored in _by_identity.items()]


@dataclass(frozen=True)
class MeasurementSources:
    """Generated code of a sensor layout on a model class.

    Attributes
    ----------
    names : tuple of str
        The channels, in order (``gyro_x``, ..., ``enc_wheel``).
    numpy : str
        ``measure(x, w, s, p, c) -> (y, Hx, Hw, Hs)`` (NumPy, one state; ``w`` empty for an
        explicit model).
    kernel : str
        Numba ``_ekf_h(x, s, p, c, y, Hx, Hs)`` writing ``y`` ``(ny,)``, ``Hx`` ``(ny, n)``
        and ``Hs`` ``(ny, n_sigma)``, and ``_ekf_y(x, s, p, c, y)`` writing ``y`` only
        (explicit models; empty for implicit ones).
    rhs_jacobian : str
        Numba ``_ekf_fjac(x, u, s, p, A)`` writing ``A = df/dx`` ``(n, n)`` of the explicit
        equations (eqs. 51, 19) at ``s = sigma'``: ``M dsigma'/dx = d(F - M s)/dx``, solved
        in the kernel; empty for implicit models.
    n_dependent : int
        Number of dependent speeds ``w`` (0 for an explicit model).
    reads : tuple of str
        The states the readings depend on directly (besides through ``sigma'``).
    """

    names: tuple[str, ...]
    numpy: str
    kernel: str
    rhs_jacobian: str
    n_dependent: int
    reads: tuple[str, ...] = ()


def emit_writer(name: str, outputs: Mapping[str, Any], arguments: Mapping[str, Sequence[Any]]) -> str:
    """Numba source of ``name(<arguments>, <outputs>)`` writing each output array in place.

    Parameters
    ----------
    name : str
        Function name.
    outputs : dict
        Output name -> sympy Matrix; a column matrix is written as a vector ``out[i]``.
    arguments : dict
        Argument name -> the sympy symbols it holds, in order.
    """
    from appell.mechanics.codegen import generate_source

    gen = generate_source(name, outputs, arguments, scalar=True)
    parsed = parse_generated(gen.source)
    lines = ["@njit(**_JIT)", f"def {name}({', '.join([*arguments, *outputs])}):"]
    for out, mat in outputs.items():  # only the nonzero entries are written below
        rows, cols = mat.shape
        if cols == 1:
            lines += [f"    for _i in range({rows}):", f"        {out}[_i] = 0.0"]
        else:
            lines += [
                f"    for _i in range({rows}):",
                f"        for _j in range({cols}):",
                f"            {out}[_i, _j] = 0.0",
            ]
    lines += parsed.unpack + parsed.body
    for out, mat in outputs.items():
        for (i, j), value in sorted(parsed.outputs.get(out, {}).items()):
            target = f"{out}[{i}]" if mat.shape[1] == 1 else f"{out}[{i}, {j}]"
            lines.append(f"    {target} = {value}")
    lines.append("    return 0")
    return "\n".join(lines) + "\n"


def _speed_forms(method: Any) -> tuple[dict[Any, Any], dict[Any, Any], list[Any], list[Any]]:
    """``(rates, coordinates, independent speeds, dependent speeds)`` of a derived method."""
    import sympy as sm
    import sympy.physics.mechanics as me

    t = me.dynamicsymbols._t
    if getattr(method, "form", "explicit") == "implicit":
        rates = {q.diff(t): qd for q, qd in zip(method.q_all, method.qdot)}
        return rates, {}, list(method.u), list(method.u_dependent)
    kin = dict(method._kin_subs)  # q' = W(q) sigma (eq. 19) and the dependent coordinates
    rates = {k: v for k, v in kin.items() if isinstance(k, sm.Derivative)}
    coords = {k: v for k, v in kin.items() if not isinstance(k, sm.Derivative)}
    return rates, coords, list(method.u), []


def _build(model_cls: type[Model], imus: Sequence[str], encoders: Sequence[tuple[str, str]]) -> dict[str, Any]:
    """The measurement expressions and their generated sources (see :class:`MeasurementSources`)."""
    import sympy as sm
    import sympy.physics.mechanics as me

    from appell.mechanics.codegen import generate_source
    from appell.models.components import sensor_mounts_of

    t = me.dynamicsymbols._t
    method, psyms = model_cls.build()
    sym = model_cls.symbolic()
    rates, coords, u_ind, u_dep = _speed_forms(method)
    speeds = [*u_ind, *u_dep]
    plain = {s: sm.Symbol(model_cls.state_names[i]) for i, s in enumerate(method.state)}
    w_syms = [sm.Symbol(f"_w{i}") for i in range(len(u_dep))]
    plain.update(dict(zip(u_dep, w_syms)))
    s_syms = [sm.Symbol(f"_s{i}") for i in range(len(speeds))]
    accel = {s.diff(t): v for s, v in zip(speeds, s_syms)}
    to_param = {psyms[p.name]: sym.symbol(p.name) for p in model_cls.parameters}

    def speed_form(expr: Any) -> Any:
        out = sm.sympify(expr).xreplace(rates)
        return out.xreplace(coords) if coords else out

    def to_plain(expr: Any) -> Any:
        return sm.sympify(expr).xreplace(plain).xreplace(to_param)

    mounts = sensor_mounts_of(model_cls)
    g_name, g_dir = mounts.gravity
    bodies = {b.name: b for b in method.bodies}
    N = method.frame
    exprs: list[Any] = []
    names: list[str] = []
    consts: list[Any] = []
    for k, body_name in enumerate(imus):
        body = bodies[body_name]
        F = body.frame
        prefix = "" if len(imus) == 1 else f"{body_name}{k}_"
        r = [sm.Symbol(f"_c{3 * k + i}") for i in range(3)]
        consts += r
        omega = F.ang_vel_in(N)
        exprs += [to_plain(speed_form(omega.dot(e))) for e in (F.x, F.y, F.z)]
        names += [f"{prefix}gyro_{a}" for a in "xyz"]
        v = body.masscenter.vel(N) + omega.cross(r[0] * F.x + r[1] * F.y + r[2] * F.z)
        v_n = [speed_form(v.dot(e)) for e in (N.x, N.y, N.z)]
        a_n = [speed_form(sm.diff(vi, t).xreplace(accel)) for vi in v_n]
        g = psyms[g_name]
        f = sum(((ai - g * d) * e for ai, d, e in zip(a_n, g_dir, (N.x, N.y, N.z))), me.Vector(0))
        exprs += [to_plain(speed_form(f.dot(e))) for e in (F.x, F.y, F.z)]
        names += [f"{prefix}accel_{a}" for a in "xyz"]
    state_syms = {n: sm.Symbol(n) for n in model_cls.state_names}
    for name, angle in encoders:
        exprs.append(sm.sympify(angle, locals=state_syms))
        names.append(f"enc_{name}")
    from sympy.core.function import AppliedUndef

    leftover = set().union(*(sm.sympify(e).atoms(AppliedUndef, sm.Derivative) for e in exprs)) if exprs else set()
    if leftover:  # pragma: no cover - a model whose frames use functions of time the kinematics do not give
        raise InvalidInputError(
            f"the sensor expressions of {model_cls.name} still hold {sorted(map(str, leftover))[:3]}; "
            "the model's kinematic equations do not give every rate its frames use."
        )
    h = sm.Matrix(exprs)
    x = list(sym.state)
    n_sigma = len(model_cls.sigma_names)
    args = {"x": x, "w": w_syms, "s": s_syms, "p": list(sym.params), "c": consts}
    out: dict[str, Any] = {
        "names": tuple(names),
        "n_dependent": len(u_dep),
        "numpy": generate_source(
            "measure",
            {
                "y": h,
                "Hx": h.jacobian(sm.Matrix(x)),
                "Hw": h.jacobian(sm.Matrix(w_syms)) if w_syms else sm.zeros(len(exprs), 0),
                "Hs": h.jacobian(sm.Matrix(s_syms)),
            },
            args,
        ).source,
        "kernel": "",
        "rhs_jacobian": "",
    }
    out["reads"] = _reads(model_cls, out["numpy"], h, x, len(w_syms), len(s_syms), len(consts))
    if sym.form == "implicit":
        return out
    kargs = {"x": x, "s": s_syms[:n_sigma], "p": list(sym.params), "c": consts}
    out["kernel"] = (
        emit_writer("_ekf_y", {"y": h}, kargs)
        + "\n\n"
        + emit_writer(
            "_ekf_h", {"y": h, "Hx": h.jacobian(sm.Matrix(x)), "Hs": h.jacobian(sm.Matrix(s_syms[:n_sigma]))}, kargs
        )
    )
    sdot = sm.Matrix(s_syms[:n_sigma])
    residual = model_cls._residual(sym, sdot)
    xs = sm.Matrix(x)
    out["rhs_jacobian"] = emit_writer(
        "_ekf_fjac_pieces",
        {"M": sym.mass_matrix, "dr": residual.jacobian(xs), "dqd": sym.qdot.jacobian(xs)},
        {"x": x, "u": list(sym.inputs), "s": s_syms[:n_sigma], "p": list(sym.params)},
    )
    return out


def _reads(
    model_cls: type[Model], numpy_source: str, h: Any, x: Sequence[Any], nw: int, ns: int, nc: int
) -> tuple[str, ...]:
    """The states the readings depend on: free in ``h`` and with a nonzero derivative somewhere.

    A body-frame reading of a yaw-invariant system holds the yaw symbolically (rotated into the
    inertial frame and back) but does not depend on it; the exact derivative, evaluated at a few
    random states, shows it (the filter then need not carry that coordinate's covariance).
    """
    import numpy as np

    from appell.mechanics._runtime import compile_source

    measure = compile_source(numpy_source, "measure")
    free = h.free_symbols
    p = np.array([prm.default for prm in model_cls.parameters], dtype=float)
    rng = np.random.default_rng(0)
    seen = np.zeros(len(x))
    for _ in range(4):
        xs = rng.uniform(-0.7, 0.7, len(x))
        _y, Hx, _Hw, _Hs = measure(xs, rng.uniform(-1, 1, nw), rng.uniform(-1, 1, ns), p, rng.uniform(-0.2, 0.2, nc))
        seen = np.maximum(seen, np.abs(np.asarray(Hx, dtype=float).reshape(-1, len(x))).max(axis=0))
    scale = max(float(seen.max()), 1.0)
    return tuple(str(v) for i, v in enumerate(x) if v in free and seen[i] > 1e-10 * scale)


def _entry(stored: Any) -> TypeGuard[dict[str, Any]]:
    return isinstance(stored, dict) and set(stored) == _FIELDS


def measurement_sources(
    model_cls: type[Model], imus: Sequence[str], encoders: Sequence[tuple[str, str]]
) -> MeasurementSources:
    """The generated measurement code of a sensor layout (cached on disk with the model's derivation).

    Parameters
    ----------
    model_cls : type of Model
        The model class (its mechanics give the frames and points).
    imus : sequence of str
        The body each IMU sits on (names of :class:`~appell.models.components.SensorMounts`).
    encoders : sequence of (str, str)
        ``(name, angle expression)`` of each encoder.
    """
    identity = repr((tuple(imus), tuple(encoders)))
    key = cache.digest("appell-sensors", _FORMAT, model_cls.cache_key(), identity)
    hit = _memo.get(key)
    if hit is not None:
        return hit
    stored = cache.load_pickle(key, "sensors")
    if not _entry(stored):  # the shipped sources (the shipped scenarios' layouts), if the sources are these
        stored = shipped.load_pickle(sensors_shipped_key(model_cls, identity), "sensors")
        if _entry(stored):
            try:
                cache.store_pickle(key, "sensors", stored)
            except OSError:  # a read-only cache must not stop the work
                pass
    if not _entry(stored):
        stored = _build(model_cls, imus, encoders)
        try:
            cache.store_pickle(key, "sensors", stored)
        except OSError:  # a read-only cache must not stop the work
            pass
    _by_identity[(model_cls, identity)] = stored
    out = MeasurementSources(
        tuple(stored["names"]),
        stored["numpy"],
        stored["kernel"],
        stored["rhs_jacobian"],
        int(stored["n_dependent"]),
        tuple(stored["reads"]),
    )
    _memo[key] = out
    return out
