"""The per-run columns of a sweep and the metric groups ``metrics = [...]`` may name, by model."""

from __future__ import annotations

from appell.models.base import Model
from appell.models.components import TYRE_METRICS as _TYRE_METRICS
from appell.models.components import components_of

__all__ = [
    "LINEAR_METRICS",
    "TYRE_METRICS",
    "component_columns",
    "flywheel_peak_columns",
    "linear_metrics",
    "metric_groups",
    "peak_column",
    "saturation_column",
    "simulate_metrics",
]

#: Generic per-run columns of a ``kind = "linear"`` sweep (eigenvalues of the linearization);
#: a model adds its own mode columns (:attr:`appell.models.base.Model.mode_metric_names`).
LINEAR_METRICS = ("open_max_re", "n_unstable", "closed_max_re", "closed_stable")

#: Per-run columns of a simulate sweep on a tyre model (the tyre contact's columns,
#: :attr:`appell.models.components.TyreContact.columns`; kept here by its old name).
TYRE_METRICS = _TYRE_METRICS


def peak_column(model_cls: type[Model], name: str) -> str:
    """Column of the peak magnitude of a state or input: ``peak_<angle>_deg`` or ``peak_<name>``.

    Parameters
    ----------
    model_cls : type[Model]
        The model class (which of its states are angles).
    name : str
        A state or input name.
    """
    return f"peak_{name}_deg" if name in model_cls.angle_states else f"peak_{name}"


def saturation_column(input_name: str) -> str:
    """Column of the fraction of a run's saved samples at which motor ``input_name`` is at its torque limit."""
    return f"saturated_fraction_{input_name}"


def flywheel_peak_columns(model_cls: type[Model]) -> dict[str, str]:
    """Input name -> column of its flywheel's peak speed, ``peak_<coordinate>_dot`` (rad/s).

    One per motor the model declares a flywheel for (``motor_coordinates``; for the
    unicycle ``peak_alpha_dot`` and ``peak_beta_dot``, the rates of eq. 19).
    """
    from appell.control.limits import motor_coordinates

    # by name: the rate of coordinate c, whatever the model appends to eq. 54's states
    return {inp: f"peak_{c}_dot" for inp, c in motor_coordinates(model_cls).items()}


def simulate_metrics(model_cls: type[Model]) -> tuple[str, ...]:
    """Per-run columns of a ``kind = "simulate"`` sweep of ``model_cls`` (units in the names or SI).

    The ``saturated_fraction_<input>`` columns of the limited motors depend on the sweep's
    limits and are added by :attr:`SweepSpec.all_metrics`.
    """
    cols = ["status", "t_end", "settle_time"]
    cols += [peak_column(model_cls, s) for s in model_cls.reported_states()]
    cols += [peak_column(model_cls, u) for u in model_cls.input_names]
    cols += list(flywheel_peak_columns(model_cls).values())
    cols += list(model_cls.final_outputs)
    if model_cls.input_names:
        cols.append("energy")
    for component in components_of(model_cls):  # what each declared component records per run
        cols += component.columns
    return tuple(cols)


def component_columns(model_cls: type[Model]) -> tuple[str, ...]:
    """The per-run columns the components of ``model_cls`` record (the friction report of a tyre)."""
    return tuple(c for component in components_of(model_cls) for c in component.columns)


def linear_metrics(model_cls: type[Model]) -> tuple[str, ...]:
    """Per-run columns of a ``kind = "linear"`` sweep of ``model_cls``."""
    return tuple(model_cls.mode_metric_names) + LINEAR_METRICS


def metric_groups(model_cls: type[Model]) -> dict[str, tuple[str, ...]]:
    """Names accepted in ``metrics = [...]`` besides single column names."""
    angles = tuple(peak_column(model_cls, s) for s in model_cls.reported_states() if s in model_cls.angle_states)
    groups: dict[str, tuple[str, ...]] = {
        "peak_angles": angles,
        "peak_inputs": tuple(peak_column(model_cls, u) for u in model_cls.input_names),
        "peak_torques": tuple(peak_column(model_cls, u) for u in model_cls.input_names),
        "final_outputs": tuple(model_cls.final_outputs),
        "peak_flywheel_rates": tuple(flywheel_peak_columns(model_cls).values()),
        "open_loop": (*model_cls.mode_metric_names, "open_max_re", "n_unstable"),
        "closed_loop": ("closed_max_re", "closed_stable"),
    }
    for component in components_of(model_cls):  # a component's columns by its section's name
        if component.section is not None and component.columns:
            groups[component.section] = tuple(component.columns)
    for st in model_cls.reported_states():
        groups[f"peak_{st}"] = (peak_column(model_cls, st),)
    groups.update(model_cls.metric_groups)
    return {k: v for k, v in groups.items() if v}
