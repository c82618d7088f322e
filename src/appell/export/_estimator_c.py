"""The header and source of a sampled loop with an EKF (the C itself: :mod:`appell.export._ekf`)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from appell.export._ekf import channel_unit, render_ekf_parts
from appell.export.c import HEADER, _layers, _limits_lines, header_text, source_preamble

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = ["render_estimator_c"]


def render_estimator_c(model: Model, sampled: Any, origin: str, x0: Any) -> tuple[str, str, tuple[Any, ...]]:
    """``(header, source, (n_y, n_u, stateful, rate, description))`` of ``Sampled(..., estimator=EKF)``.

    Parameters
    ----------
    model : Model
        The model.
    sampled : Sampled
        The bound sampled law with its EKF.
    origin : str
        Where the law comes from, for the header.
    x0 : array_like
        The initial estimate baked in.
    """
    from appell import __version__

    parts = render_ekf_parts(model, sampled, x0)
    cls = type(model)
    n, m = model.n_states, model.n_inputs
    names = parts["names"]
    ny = len(names)
    rate, delay = parts["rate"], parts["delay"]
    description = sampled.describe()
    ekf = sampled.estimator
    p = np.asarray(model.p, dtype=float).ravel()
    doc = [
        f"{HEADER}: {description}",
        f"for the model {cls.__name__}" + (f" (from {origin})" if origin else "") + f", by appell {__version__}.",
        "",
        "C99; no dynamic allocation, no global mutable state; needs only math.h and stdint.h.",
        "An extended Kalman filter on the sensors' readings, then the law on its estimate:",
        "    appell_control_state s; appell_control_init(&s);",
        "    appell_control_set_initial_state(&s, x0);   optional: the initial estimate (else the one below)",
        "    appell_control_step(&s, t, y, u);   t in s, y[APPELL_N_Y] readings in, u[APPELL_N_U] out",
        "",
        f"y: the sensors' readings, APPELL_N_Y = {ny} channels in this order (SI units, radians; biased,",
        "   noisy and quantized as the sensors give them; a reading at its full scale is not used):",
        *[f"  y[{i}] {name} ({channel_unit(name)})" for i, name in enumerate(names)],
        "  gyro: the body's angular velocity in the body frame; accel: the mount point's acceleration",
        "  minus gravity in the body frame; enc: the encoder's angle (counts times 2 pi / counts per rev).",
        f"u: the inputs, APPELL_N_U = {m} entries in this order:",
        *[f"  u[{i}] {name} ({model.unit(name) or '-'})" for i, name in enumerate(cls.input_names)],
        f"The estimate (APPELL_N_STATES = {n}, the model's state order) is s.z[0 .. {n - 1}]:",
        *[f"  z[{i}] {name} ({model.unit(name) or '-'})" for i, name in enumerate(cls.state_names)],
        "",
        f"Sample rate: {rate:g} Hz (call once per sample, t = k / rate), delay {delay} sample(s).",
        "At each new sample the filter predicts over the interval with the command applied over it",
        "(the held u), updates on y, and the law runs on the estimate; a call at t = 0 starts the",
        "loop afresh (the estimate at the initial state, the covariance at P0).",
        f"Estimator: {ekf.describe()}, {int(ekf.substeps)} RK4 substep(s) per sample, exact Jacobians.",
    ]
    limits = [f"  {line}" for line in _limits_lines(model, _layers(sampled))]
    doc += ["", "Limits:"] + (limits or ["  none (the law's torques are not clipped)"])
    doc += ["", "Parameters baked in (model parameters, SI units):"]
    described = {row[0]: row for row in model.describe_parameters()}
    for name, value in zip(cls.parameters, p):
        pname = getattr(name, "name", str(name))
        row = described.get(pname)
        unit_text = f" {row[2]}" if row and row[2] else ""
        doc.append(f"  {pname} = {float(value)!r}{unit_text}")
    doc += ["Controller:", *[f"  {layer.describe()}" for layer in _layers(sampled)]]
    header = header_text(
        doc,
        [
            f"#define APPELL_N_Y {ny}",
            f"#define APPELL_N_U {m}",
            f"#define APPELL_N_STATES {n}",
            "#define APPELL_HAS_ESTIMATOR 1",
            f"#define APPELL_SAMPLE_RATE_HZ {float(rate)!r}",
        ],
        "The controller's memory (the filter's and the loop's)",
        parts["state_fields"],
        [
            "/* The initial estimate x0[APPELL_N_STATES] (after appell_control_init, before the first step). */",
            "void appell_control_set_initial_state(appell_control_state *s, const double *x0);",
            "",
        ],
        "One call per sample: the inputs u[APPELL_N_U] for the time t (s) and the readings y[APPELL_N_Y].",
    )
    source = "\n".join([*source_preamble(description, cls, p), parts["source"]])
    return header, source, (ny, m, True, rate, description)
