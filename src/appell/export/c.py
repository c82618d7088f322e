"""A controller as plain C99 for the board: ``appell_controller.h`` and ``appell_controller.c``.

:func:`export_c` takes a model and a bound controller with a compiled kernel (PD, state feedback
and LQR, ``Saturated``, ``Actuated`` motors, the path follower, a ``SymbolicController``, and
the wrappers of these) and writes the kernel as C with everything it reads baked in: the
model's parameters and the run-time array ``g`` (gains, limits, tables) as ``static const``
arrays. The code has no dynamic allocation and no global mutable state and includes only
``math.h`` and ``stdint.h``; a kernel that keeps memory (one that writes its array) keeps it in
the fixed-size ``appell_control_state`` the caller owns::

    appell_control_state s;
    appell_control_init(&s);
    for (;;) {                     /* once per sample */
        appell_control_step(&s, t, y, u);
    }

``y`` is the state vector in the model's order and units (the header lists them), ``u`` the
inputs. The header also documents the sample rate, the limits and every parameter baked in.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from appell._atomic import atomic_write_text
from appell.errors import InvalidInputError
from appell.export._translate import CUnit, translate
from appell.export.nmpc import ExportedIntervals, export_nmpc_intervals, is_nmpc
from appell.simulate.controller import Controller, as_controller

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = ["HEADER", "SOURCE", "ExportedC", "export_c"]

#: The names of the two files :func:`export_c` writes.
HEADER = "appell_controller.h"
SOURCE = "appell_controller.c"


class ExportedC:
    """What :func:`export_c` wrote.

    Parameters
    ----------
    folder : Path
        The output folder.
    n_y, n_u : int
        Lengths of ``y`` and ``u``.
    stateful : bool
        Whether the kernel keeps memory in ``appell_control_state``.
    sample_rate_hz : float or None
        The law's sample rate (Hz); ``None`` for a continuous law.
    description : str
        The controller's one-line description.

    Attributes
    ----------
    folder : Path
        The output folder.
    header, source : Path
        ``appell_controller.h`` and ``appell_controller.c``.
    n_y, n_u : int
        Lengths of ``y`` and ``u``.
    stateful : bool
        Whether the kernel keeps memory in ``appell_control_state`` (a copy of its array).
    sample_rate_hz : float or None
        The rate the law is designed for (``None``: a continuous law, called at the loop's rate).
    """

    def __init__(
        self, folder: Path, n_y: int, n_u: int, stateful: bool, sample_rate_hz: float | None, description: str
    ) -> None:
        self.folder = folder
        self.header = folder / HEADER
        self.source = folder / SOURCE
        self.n_y = n_y
        self.n_u = n_u
        self.stateful = stateful
        self.sample_rate_hz = sample_rate_hz
        self.description = description

    def __repr__(self) -> str:
        return f"ExportedC({str(self.folder)!r}, {self.description})"


def _layers(controller: Any) -> list[Any]:
    """The controller and the laws it wraps, outermost first (``inner`` links)."""
    out = [controller]
    while getattr(out[-1], "inner", None) is not None and len(out) < 16:
        out.append(out[-1].inner)
    return out


def _number(v: float) -> str:
    return repr(float(v)) if np.isfinite(v) else ("none" if v > 0 else "-inf")


def _limits_lines(model: Model, layers: list[Any]) -> list[str]:
    lines: list[str] = []
    names = tuple(model.input_names)
    for layer in layers:
        torque = getattr(layer, "torque_limits", None)
        rates = getattr(layer, "rate_limits", None)
        flags = getattr(layer, "rate_flags", None)
        if torque is not None and len(np.atleast_1d(torque)) == len(names):
            for i, n in enumerate(names):
                t = float(torque[i])
                text = f"|{n}| <= {_number(t)} N m" if np.isfinite(t) and t < 1e299 else f"{n}: no torque limit"
                if flags is not None and rates is not None and float(flags[i]) > 0.5:
                    text += f"; no torque that spins its flywheel past {_number(float(rates[i]))} rad/s"
                lines.append(text)
        motors = getattr(layer, "motors", None)
        if isinstance(motors, dict):
            for n, motor in motors.items():
                lines.append(f"{n}: {motor!r} (current and supply limits at the shaft speed)")
    return lines


def _sample_rate(layers: list[Any]) -> tuple[float | None, int]:
    for layer in layers:
        rate = getattr(layer, "rate_hz", None)
        if rate is not None:
            return float(rate), int(getattr(layer, "delay_samples", 0) or 0)
    return None, 0


def _gain_lines(controller: Any, g: np.ndarray) -> list[str]:
    names = tuple(getattr(controller, "gain_names", ()) or ())
    if names and len(g) >= len(names):
        try:  # the named gains lead the array only where a batch's gain row of them rebuilds it
            leading = np.array_equal(np.asarray(controller.gain_rows(g[: len(names)]))[0], g)
        except Exception:
            leading = False
        if leading:
            return [f"{n} = {float(v)!r}" for n, v in zip(names, g[: len(names)])]
    K = getattr(controller, "K", None)
    if isinstance(K, np.ndarray):
        return [f"K ({K.shape[0]} x {K.shape[1]}, row-major in appell_k_g[0 .. {K.size - 1}]), x* and u* after it"]
    return []


def _comment(lines: list[str]) -> str:
    """The lines as the body of a C comment (a ``*/`` in a description would end it early)."""
    safe = [line.replace("*/", "* /").replace("/*", "/ *") for line in lines]
    return "\n".join(" *" + (" " + line if line else "") for line in safe)


def _table(name: str, values: np.ndarray, kind: str = "double") -> str:
    items = [repr(float(v)) for v in values]
    rows = [", ".join(items[i : i + 4]) for i in range(0, len(items), 4)] or ["0.0"]
    body = ",\n    ".join(rows)
    return f"static const {kind} {name}[{max(len(items), 1)}] = {{\n    {body}\n}};"


def header_text(
    doc: list[str],
    defines: list[str],
    memory: str,
    state_fields: list[str],
    declarations: list[str],
    step_comment: str,
) -> str:
    """``appell_controller.h``: the comment, the sizes, the state struct and the entry points.

    Parameters
    ----------
    doc : list of str
        Lines of the leading comment.
    defines : list of str
        The ``#define`` lines (sizes, rate).
    memory : str
        What the state struct holds, for its comment (``"The controller's memory"``).
    state_fields : list of str
        The struct's members before ``steps``.
    declarations : list of str
        Lines declared between ``appell_control_init`` and ``appell_control_step``.
    step_comment : str
        The comment of ``appell_control_step``.
    """
    guard = "APPELL_CONTROLLER_H"
    return "\n".join(
        [
            "/*",
            _comment(doc),
            " */",
            f"#ifndef {guard}",
            f"#define {guard}",
            "",
            "#include <stdint.h>",
            "",
            *defines,
            "",
            f"/* {memory}: fixed size, owned by the caller. */",
            "typedef struct appell_control_state {",
            *state_fields,
            "    uint64_t steps; /* calls of appell_control_step since appell_control_init */",
            "} appell_control_state;",
            "",
            "/* Set the state to its start (call before the first step). */",
            "void appell_control_init(appell_control_state *s);",
            "",
            *declarations,
            f"/* {step_comment} */",
            "void appell_control_step(appell_control_state *s, double t, const double *y, double *u);",
            "",
            f"#endif /* {guard} */",
            "",
        ]
    )


def source_preamble(description: str, cls: type[Model], p: np.ndarray) -> list[str]:
    """The first lines of ``appell_controller.c``: its comment, includes and the model's parameters.

    Parameters
    ----------
    description : str
        The controller's one-line description.
    cls : type
        The model class (its name and parameter names).
    p : ndarray
        The parameter values baked in.
    """
    params = ", ".join(getattr(q, "name", str(q)) for q in cls.parameters)
    return [
        f"/* {SOURCE}: {_comment([description])[3:]} ({cls.__name__}); by appell.export, see {HEADER}. */",
        "#include <math.h>",
        "#include <stdint.h>",
        "",
        f'#include "{HEADER}"',
        "",
        f"/* model parameters: {params} */",
        _table("appell_k_p", p),
        "",
    ]


def export_c(
    model: Model,
    controller: Any,
    estimator: Any = None,
    out: str | os.PathLike[str] = "appell_c",
    *,
    origin: str = "",
    x0: Any = None,
) -> ExportedC | ExportedIntervals:
    """Write ``controller`` for ``model`` as C99: ``appell_controller.h`` and ``appell_controller.c`` in ``out``.

    An :class:`appell.control.NMPC` exports its interval functions instead
    (:func:`appell.export.nmpc.export_nmpc_intervals`: ``appell_nmpc_intervals.{c,h}``; its QP
    solve is not exported) and the result is an :class:`~appell.export.nmpc.ExportedIntervals`.

    Parameters
    ----------
    model : Model
        The model the law acts on (its parameters are baked in).
    controller : Controller
        A law with a compiled kernel (PD, StateFeedback, LQR, Saturated, Actuated,
        PathFollower, SymbolicController, ...); bound to ``model`` here.
    estimator : EKF, optional
        An estimator to export before the law: ``y`` is then the measurement vector (the
        sensors' channels) and the filter runs before the law on its estimate. ``controller``
        is then a ``Sampled`` law without an estimator (or a law, sampled at the EKF's rate);
        a ``Sampled`` law that has an estimator exports it without this argument.
    out : str or Path
        Output folder (created; the two files in it are replaced).
    origin : str, optional
        Where the law comes from (e.g. the scenario's name), for the header.
    x0 : array_like, optional
        With an estimator: its initial estimate baked in (the run's initial state; zero when
        not given; ``appell_control_set_initial_state`` changes it on the board).

    Returns
    -------
    ExportedC
        The paths written and the sizes of ``y`` and ``u``.

    Raises
    ------
    InvalidInputError
        A controller without a compiled kernel (a plain Python callable, NMPC), a kernel
        outside the exportable subset, an estimator, or an output folder that is a file.
    """
    folder = Path(out)
    if folder.exists() and not folder.is_dir():
        raise InvalidInputError(
            f"export folder {str(folder)!r} exists and is not a folder; give a folder to write "
            f"{HEADER} and {SOURCE} in."
        )
    if is_nmpc(controller):  # its QP solve stays on the host: its interval functions go to the board
        return export_nmpc_intervals(model, controller, folder, origin=origin)
    if estimator is not None:
        controller = _with_estimator(controller, estimator)
    header, source, info = render_c(model, controller, origin=origin, x0=x0)
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write_text(folder / HEADER, header)
    atomic_write_text(folder / SOURCE, source)
    return ExportedC(folder, *info)


def _with_estimator(controller: Any, estimator: Any) -> Any:
    """``controller`` as a ``Sampled`` law with ``estimator`` (the law sampled at the EKF's rate if it is not)."""
    from appell.control.sampled import Sampled

    if not hasattr(estimator, "kernel") or not hasattr(estimator, "bound_sensors"):
        raise InvalidInputError(
            f"estimator={estimator!r} does not export to C; give appell.estimation.EKF(...) or estimator=None."
        )
    if isinstance(controller, Sampled):
        if controller.estimator is not None:
            raise InvalidInputError(
                f"controller {controller.describe()} already has an estimator; give estimator=None to export it."
            )
        return Sampled(controller.inner, controller.rate_hz, controller.delay_samples, estimator)
    rate = getattr(estimator, "rate_hz", None)
    if rate is None:
        raise InvalidInputError(
            f"estimator {estimator.describe()} has no rate and the law is not sampled; give EKF(..., rate_hz=...) "
            "or a Sampled law."
        )
    return Sampled(controller, float(rate), 0, estimator)


def render_c(model: Model, controller: Any, *, origin: str = "", x0: Any = None) -> tuple[str, str, tuple[Any, ...]]:
    """``(header text, source text, (n_y, n_u, stateful, rate, description))`` of a controller's C export.

    Parameters
    ----------
    model : Model
        The model the law acts on.
    controller : Controller
        The law (see :func:`export_c`).
    origin : str, optional
        Where the law comes from, for the header.
    x0 : array_like, optional
        The initial estimate of an exported estimator (zero when not given).
    """
    if controller is None:
        raise InvalidInputError(
            'controller=None: there is no law to export (a scenario with [controller] type = "none" runs open '
            "loop); give a compiled controller such as PD()."
        )
    if not isinstance(controller, Controller):
        what = getattr(controller, "__name__", type(controller).__name__)
        raise InvalidInputError(
            f"cannot export controller {what}: a plain Python callable has no compiled form to translate to C; "
            "write the law as appell.control.SymbolicController (or PD, StateFeedback, ...) to export it."
        )
    bound = as_controller(controller, model)
    kernel = bound.kernel()
    if kernel is None:
        what = bound.describe()
        reason = bound.compiled_reason() or ""
        why = f" ({reason})" if reason and what not in reason else ""  # the default reason only repeats the name
        raise InvalidInputError(
            f"cannot export controller {what}: it has no compiled kernel to translate to C{why}; export a compiled "
            "law (PD, StateFeedback, Saturated, PathFollower, PlanTracker, SymbolicController; an NMPC solves its "
            "problem in Python at each sample)."
        )
    for depth, layer in enumerate(_layers(bound)):
        if getattr(layer, "estimator", None) is not None:
            if depth > 0:  # a wrapper outside the sampled loop (motors) would need the filter's y too
                raise InvalidInputError(
                    f"cannot export controller {bound.describe()}: an estimator exports only in the outermost "
                    "Sampled loop (no [motors] around it); export the loop without [motors]."
                )
            from appell.export._estimator_c import render_estimator_c

            return render_estimator_c(model, layer, origin, np.zeros(model.n_states) if x0 is None else x0)
    cls = type(model)
    constants = {
        "N_STATES": len(cls.state_names),
        "N_SIGMA": len(cls.sigma_names),
        "N_INPUTS": len(cls.input_names),
        "N_PARAMS": len(cls.parameters),
        "HOLD_INPUT": False,
    }
    unit: CUnit = translate(kernel.source, constants)
    if unit.writes.get("x") or unit.writes.get("p"):
        raise InvalidInputError(
            f"cannot export controller {bound.describe()}: its kernel writes its state or parameter array."
        )
    g = np.ascontiguousarray(kernel.gains, dtype=float).ravel()
    p = np.asarray(model.p, dtype=float).ravel()
    stateful = bool(unit.writes.get("g"))
    n, m = model.n_states, model.n_inputs
    layers = _layers(bound)
    rate, delay = _sample_rate(layers)
    description = bound.describe()
    header = _header(model, bound, layers, g, p, stateful, rate, delay, origin, description)
    body = _source(unit, g, p, stateful, n, m, model, description)
    return header, body, (n, m, stateful, rate, description)


def _header(
    model: Model,
    bound: Controller,
    layers: list[Any],
    g: np.ndarray,
    p: np.ndarray,
    stateful: bool,
    rate: float | None,
    delay: int,
    origin: str,
    description: str,
) -> str:
    from appell import __version__

    cls = type(model)
    n, m = model.n_states, model.n_inputs
    doc = [
        f"{HEADER}: {description}",
        f"for the model {cls.__name__}" + (f" (from {origin})" if origin else "") + f", by appell {__version__}.",
        "",
        "C99; no dynamic allocation, no global mutable state; needs only math.h and stdint.h.",
        "Call appell_control_init once, then appell_control_step once per sample:",
        "    appell_control_state s; appell_control_init(&s);",
        "    appell_control_step(&s, t, y, u);   t in s, y[APPELL_N_Y] in, u[APPELL_N_U] out",
        "",
        f"y: the state vector, APPELL_N_Y = {n} entries in this order (SI units, radians):",
        *[f"  y[{i}] {name} ({model.unit(name) or '-'})" for i, name in enumerate(cls.state_names)],
        f"u: the inputs, APPELL_N_U = {m} entries in this order:",
        *[f"  u[{i}] {name} ({model.unit(name) or '-'})" for i, name in enumerate(cls.input_names)],
        "",
    ]
    if rate is None:
        doc += [
            "Sample rate: the law is continuous (u = k(t, y)); call it at your loop's rate. A zero-order hold",
            "at rate f behaves as appell's held-input run with dt = 1/f (rk4, hold_input).",
        ]
    else:
        doc += [
            f"Sample rate: {rate:g} Hz (call once per sample, t = k / rate), delay {delay} sample(s).",
            "t is the time since the start (s): sample k is taken when t reaches k / rate, the command",
            "is held in between; a call at t = 0 starts the loop afresh (as appell_control_init).",
        ]
    limits = _limits_lines(model, layers)
    doc += ["", "Limits:"] + ([f"  {line}" for line in limits] or ["  none (the law's torques are not clipped)"])
    doc += ["", "Parameters baked in (model parameters, SI units):"]
    described = {row[0]: row for row in model.describe_parameters()}
    for name, value in zip(cls.parameters, p):
        pname = getattr(name, "name", str(name))
        row = described.get(pname)
        unit_text = f" {row[2]}" if row and row[2] else ""
        what = f"  ({row[3]})" if row and len(row) > 3 and row[3] else ""
        doc.append(f"  {pname} = {float(value)!r}{unit_text}{what}")
    gains = _gain_lines(bound, g)
    doc += ["Controller:", *[f"  {layer.describe()}" for layer in layers]]
    if gains:
        doc += ["Gains:", *[f"  {line}" for line in gains]]
    doc += [
        f"Run-time array: {len(g)} doubles (appell_k_g in {SOURCE})"
        + ("; the law keeps memory in it, so the state holds a copy." if stateful else ", read-only (flash).")
    ]
    state_fields = [f"    double g[{len(g)}]; /* the law's array: gains, tables and its memory */"] if stateful else []
    return header_text(
        doc,
        [
            f"#define APPELL_N_Y {n}",
            f"#define APPELL_N_U {m}",
            f"#define APPELL_SAMPLE_RATE_HZ {float(rate or 0.0)!r} /* 0: a continuous law */",
        ],
        "The controller's memory",
        state_fields,
        [],
        "One sample: the inputs u[APPELL_N_U] for the time t (s) and the state y[APPELL_N_Y].",
    )


def _source(
    unit: CUnit, g: np.ndarray, p: np.ndarray, stateful: bool, n: int, m: int, model: Model, description: str
) -> str:
    cls = type(model)
    g_arg = "s->g" if stateful else "appell_k_g"
    init = (
        ["    int64_t i;", f"    for (i = 0; i < {len(g)}; ++i) {{", "        s->g[i] = appell_k_g[i];", "    }"]
        if stateful
        else []
    )
    return "\n".join(
        [
            *source_preamble(description, cls, p),
            "/* the law's run-time array (gains, limits, tables) */",
            _table("appell_k_g", g),
            "",
            *[c + "\n" for c in unit.constants],
            *[f + "\n" for f in unit.functions],
            "void appell_control_init(appell_control_state *s)",
            "{",
            *init,
            "    s->steps = 0;",
            "}",
            "",
            "void appell_control_step(appell_control_state *s, double t, const double *y, double *u)",
            "{",
            f"    {unit.entry}(t, y, {n}, appell_k_p, {len(p)}, {g_arg}, {len(g)}, u, {m});",
            "    s->steps += 1;",
            "}",
            "",
        ]
    )


def source_digest(folder: Path) -> str:
    """SHA-256 of the two exported files (the key of a compiled library)."""
    h = hashlib.sha256()
    for name in (HEADER, SOURCE):
        h.update(name.encode())
        h.update((folder / name).read_bytes())
    return h.hexdigest()
