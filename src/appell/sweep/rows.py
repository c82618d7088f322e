"""What one chunk of a sweep computes: the rows (metrics) of its runs.

:func:`evaluate` builds the runs' scenarios and computes their metric columns: for
``kind = "simulate"`` with the batched compiled solver (:func:`appell.simulate.simulate_batch`;
one batch per solver setting, controller, limits and model class), the settling time,
peak flywheel speeds and saturated fractions tracked in the lane kernels when no other
column needs samples; for ``kind = "linear"``, batched eigenvalues of the linearization.
:func:`run_chunk` is the Dask task around it. The row helpers (:func:`metrics_from_solution`,
:func:`actuator_row`, :func:`component_row`) read a single run the same way; the columns of a
model's components (a tyre's friction report) come from the components it declares
(:mod:`appell.models.components`).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from appell._validate import values_checked
from appell.analysis.metrics import linear_metrics
from appell.models.base import Model
from appell.models.components import FLAG_COLUMNS, components_of, contact_of, motors_of
from appell.scenario import sections_key
from appell.sweep.spec import (
    SETTLE_DT,
    SweepError,
    SweepSpec,
    flywheel_peak_columns,
    peak_column,
    saturation_column,
)

__all__ = [
    "actuator_row",
    "batch_actuator_columns",
    "component_row",
    "evaluate",
    "metrics_from_solution",
    "run_chunk",
    "tyre_row",
]

_SETTLE_DT = SETTLE_DT  # spacing (s) of the samples the settling time is read from
#: Compute the settling time, the peak flywheel speeds and the saturated fractions inside the kernels
#: (``simulate_batch(save="final", settle=SettleBand(...))``, so that RK4 batches run on
#: the lane kernels) when they are the only columns read from samples; ``False`` keeps
#: the saved-samples path (for comparisons, ``benchmarks/bench_basin.py``).
_SETTLE_IN_KERNEL = True


def _settle_every(dt: float) -> int:
    return max(1, int(round(_SETTLE_DT / dt)))


def _settle_time(t: np.ndarray, angles: np.ndarray, band: float, finished: bool) -> float:
    """First saved time after which every saved max |angle| stays within ``band`` (NaN if none)."""
    from appell.simulate.settle import settle_time

    return settle_time(t, angles, band, finished)


def metrics_from_solution(sol: Any, spec: SweepSpec) -> dict[str, Any]:
    """The metrics of one run computed from a full :class:`~appell.simulate.Solution`.

    The reference for a sweep's rows: ``sol`` must be saved at every step
    (``save_every=1``); peaks are taken over all steps, the settling time, the saturation
    fractions and the peak flywheel speeds over the samples every ``0.01 s`` (the spacing
    the batched path saves), plus the last sample.

    Parameters
    ----------
    sol : Solution
        A run of the sweep's model (e.g. ``spec.scenario(i).run()``, whose
        ``meta["actuators"]["torque_limit"]`` gives the torque limits; none without it).
    spec : SweepSpec
        Gives the model and the settling band.

    Returns
    -------
    dict
        Column name to value, as in a sweep's row.
    """
    cls = spec.model_class
    names = sol.state_names
    reported = cls.reported_states()
    idx = [names.index(n) for n in reported]
    dt = float(sol.meta.get("dt", sol.t[1] - sol.t[0] if len(sol.t) > 1 else 1.0))
    every = _settle_every(dt)
    steps = np.rint(sol.t / dt).astype(np.int64)
    keep = (steps % every == 0) | (np.arange(len(sol.t)) == len(sol.t) - 1)
    band = math.radians(spec.settle_band_deg)
    peak = np.max(np.abs(sol.x[:, idx]), axis=0)
    upeak = np.max(np.abs(sol.u), axis=0) if sol.u.shape[1] else np.zeros(0)
    row: dict[str, Any] = {
        "status": sol.status,
        "t_end": float(sol.t[-1]),
        "settle_time": _settle_time(sol.t[keep], sol.x[keep][:, idx], band, sol.status == "finished"),
    }
    for name, value in zip(reported, peak):
        row[peak_column(cls, name)] = math.degrees(value) if name in cls.angle_states else float(value)
    for name, value in zip(cls.input_names, upeak):
        row[peak_column(cls, name)] = float(value)
    for column, derived in cls.final_outputs.items():
        row[column] = float(np.asarray(sol[derived])[-1])
    model = cls(**sol.meta.get("params", {}))
    if cls.input_names:
        power = np.abs(_input_powers(model, sol.x, sol.u)).sum(axis=1)
        row["energy"] = float(np.sum(0.5 * np.diff(sol.t) * (power[1:] + power[:-1])))
    given = (sol.meta.get("actuators") or {}).get("torque_limit", {})
    torque = np.array([float(given.get(n, math.inf)) for n in cls.input_names])
    row.update(actuator_row(model, sol.x[keep], sol.u[keep], torque))
    if spec.component_columns:
        row.update(component_row(model, sol.t, sol.x, sol.u))
    return {k: row[k] for k in spec.metric_columns}


def component_row(model: Model, t: np.ndarray, x: np.ndarray, u: np.ndarray) -> dict[str, Any]:
    """The columns every declared component of ``model`` records for one run, from its samples.

    Parameters
    ----------
    model : Model
        The run's model (:func:`appell.models.components.components_of`).
    t, x, u : ndarray, shapes (K,), (K, n), (K, m)
        The run's samples.
    """
    row: dict[str, Any] = {}
    for component in components_of(model):
        if component.columns:
            row.update(component.row(model, t, x, u))
    return row


def tyre_row(model: Model, t: np.ndarray, x: np.ndarray, u: np.ndarray) -> dict[str, Any]:
    """The contact's columns of one run (a tyre's :data:`~appell.sweep.spec.TYRE_METRICS`), by the old name.

    :meth:`appell.models.components.TyreContact.row`: the friction report ``appell simulate``
    prints, with ``slip_onset_time`` NaN when the tyre never slid.

    Parameters
    ----------
    model : Model
        The run's model (its declared contact gives the columns; none for a no-slip model).
    t, x, u : ndarray, shapes (K,), (K, n), (K, m)
        The run's samples.
    """
    return contact_of(model).row(model, t, x, u)


def actuator_row(model: Model, x: np.ndarray, u: np.ndarray, torque: Any) -> dict[str, float]:
    """The actuator columns of one run from its samples (:func:`appell.maneuver.metrics.actuator_metrics`).

    Parameters
    ----------
    model : Model
        The run's model (its parameters enter the flywheel rates of eq. 19).
    x, u : ndarray, shapes (K, n) and (K, m)
        The run's samples.
    torque : array_like, shape (m,)
        Torque limits (N m), ``inf`` where none.

    Returns
    -------
    dict
        ``saturated_fraction_<input>`` for every input and ``peak_<coordinate>_dot`` (rad/s)
        for every flywheel (:func:`~appell.sweep.spec.flywheel_peak_columns`).
    """
    from appell.maneuver.metrics import actuator_metrics

    act = actuator_metrics(model, x, u, torque)
    row = {saturation_column(n): v for n, v in act["saturation_fraction"].items()}
    for inp, column in flywheel_peak_columns(type(model)).items():
        row[column] = act["peak_flywheel_rate"].get(inp, math.nan)
    return row


def _input_powers(model: Model, x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Power of each input, ``u_j dP/du_j`` (one column per input)."""
    m = u.shape[1]
    out = np.empty_like(u)
    for j in range(m):
        e = np.zeros_like(u)
        e[:, j] = u[:, j]
        out[:, j] = np.asarray(model.input_power(x, e), dtype=float)
    return out


def _scenarios(spec: SweepSpec, runs: range | np.ndarray) -> list[Any]:
    from appell.scenario import Scenario

    design = spec.design(runs)
    out = []
    for i in range(len(runs)):
        values = {p: float(design[p][i]) for p in spec.axes}
        out.append(Scenario.model_validate(spec.scenario_data(values)))
    return out


def _build_all(scenarios: list[Any]) -> list[tuple[Any, Any, Any]]:
    """``Scenario.build()`` of each run, one model per parameter set and component sections (not per run)."""
    models: dict[tuple[Any, ...], Any] = {}
    out = []
    for sc in scenarios:
        key = (tuple(sorted(sc.model.values().items())), sections_key(sc))
        model = models.get(key)
        if model is None:
            model = models[key] = sc.make_model()
        out.append(sc.build(model))
    return out


def _simulate_rows(spec: SweepSpec, scenarios: list[Any], threads: int | None = None) -> dict[str, np.ndarray]:
    """Metrics of the runs with the batched compiled solver, grouped by solver settings."""
    from appell.simulate import simulate_batch

    n = len(scenarios)
    cols: dict[str, np.ndarray] = {c: _empty_column(c, n) for c in spec.metric_columns}
    groups: dict[tuple[Any, ...], list[int]] = {}
    own_cols = spec.component_columns  # a component's columns (a tyre's friction report)
    for i, sc in enumerate(scenarios):
        s = sc.solver
        key = (sc.controller.type, s.method, s.dt, s.t_final, s.rtol, s.atol, sc.fall_angle())
        # one batch per model class: a tyre axis may change the law family (relaxation_length > 0
        # adds lag states); the law's values are run-time parameters, shared by one kernel
        extra = (sc.model_class().name, s.save_every if own_cols else 1)
        # a PD law's gains are per-run rows of one batch; any other controller (a plug-in) is built
        # once per batch, so runs with other gains (a controller.gains axis) make another batch
        gains = None if sc.controller.type == "pd" else sc.controller.gains
        groups.setdefault(key + (_limits_key(sc), *extra, gains), []).append(i)
    band = math.radians(spec.settle_band_deg)
    want_samples = spec.needs_trajectories
    for (ctype, method, dt, t_final, rtol, atol, fall, _, _, every_saved, _), members in groups.items():
        built = _build_all([scenarios[i] for i in members])
        model = built[0][0]
        from appell.control.limits import limits_arrays

        lim = scenarios[members[0]].limits
        torque = limits_arrays(model, lim.torque_Nm, lim.flywheel_rate)[0]
        # the settling time, peak flywheel speeds and saturated fractions: tracked in the kernels (lanes)
        flywheels = flywheel_peak_columns(type(model))
        saturation = {saturation_column(n) for n in type(model).input_names}
        in_kernel = (
            _SETTLE_IN_KERNEL
            and want_samples
            and not own_cols
            and set(spec.actuator_columns) <= set(flywheels.values()) | saturation
        )
        X0 = np.stack([b[1] for b in built])
        P = np.stack([np.asarray(b[0].p, dtype=float) for b in built])
        kwargs: dict[str, Any] = {}
        if ctype == "pd":
            kwargs["gains"] = np.stack(
                [np.asarray(scenarios[i].controller.gains or type(model).pd_default_gains, float) for i in members]
            )
        if fall is not None:
            kwargs["fall_angle"] = fall
        settle_every = _settle_every(dt)
        # the friction report reads the steps the single run saves: keep both sample sets
        save_every = math.gcd(settle_every, every_saved) if own_cols else settle_every
        if in_kernel:
            from appell.simulate.settle import SettleBand

            limited = {n: float(v) for n, v in zip(type(model).input_names, torque) if math.isfinite(v)}
            kwargs["settle"] = SettleBand(
                type(model).reported_states(),
                band,
                settle_every,
                rates=tuple(motors_of(model).flywheels[inp] for inp in flywheels) if spec.actuator_columns else (),
                torque_limits=limited if set(spec.actuator_columns) & saturation else {},
            )
        samples = want_samples and not in_kernel
        # validate once: the group's [solver] values and its gain rows were checked with the sweep's scenarios
        with values_checked(**scenarios[members[0]].checked_values(), gains=kwargs.get("gains")):
            res = simulate_batch(
                model,
                X0,
                t_final,
                dt,
                controller=built[0][2],
                method=method.removesuffix("-python").removesuffix("-scipy"),
                save="all" if samples else "final",
                params=P,
                save_every=save_every if samples else 1,
                rtol=rtol,
                atol=atol,
                threads=threads,
                memory_limit=math.inf,
                **kwargs,
            )
        actuators = (torque, [b[0] for b in built]) if spec.actuator_columns else None
        keep = None
        if want_samples and save_every != settle_every and res.t is not None and res.n_saved is not None:
            saved_t, n_saved = np.asarray(res.t), np.asarray(res.n_saved)
            keep = [_on_steps(saved_t[i][: int(n_saved[i])], dt, settle_every) for i in range(len(members))]
        got = _batch_columns(res, band, type(model), actuators, keep)
        if own_cols:
            got.update(_component_columns(res, [b[0] for b in built], dt, every_saved, own_cols))
        idx = np.asarray(members)
        for c in cols:
            cols[c][idx] = got[c]
    return cols


def _empty_column(name: str, n: int) -> np.ndarray:
    if name == "status":
        return np.empty(n, dtype=object)
    if name in FLAG_COLUMNS:  # a component's yes/no column (a tyre's ``slipped``)
        return np.zeros(n, dtype=bool)
    return np.full(n, np.nan)


def _on_steps(t: np.ndarray, dt: float, every: int) -> np.ndarray:
    """Mask of the samples at steps ``0, every, 2 every, ...`` and the last (as :func:`metrics_from_solution`)."""
    steps = np.rint(t / dt).astype(np.int64)
    keep = steps % every == 0
    if len(keep):
        keep[-1] = True
    return keep


def _component_columns(
    res: Any, models: list[Model], dt: float, every: int, columns: Sequence[str]
) -> dict[str, np.ndarray]:
    """The components' columns of every run of a batch, over the steps ``[solver] save_every`` keeps (and the last)."""
    n = len(models)
    out = {c: _empty_column(c, n) for c in columns}
    for i in range(n):
        k = int(res.n_saved[i])
        t = res.t[i, :k]
        m = _on_steps(t, dt, every)  # the steps a single run saves, and its last (end or fall)
        row = component_row(models[i], t[m], res.x[i, :k][m], res.u[i, :k][m])
        for c in columns:
            out[c][i] = row[c]
    return out


def _limits_key(sc: Any) -> str:
    """What else a batch shares: the actuator limits, the path and the sampling (one controller per group)."""
    lim = sc.limits
    sampling = None if sc.sampling is None else [sc.sampling.rate_hz, sc.sampling.delay_samples]
    return json.dumps([lim.torque_Nm, lim.flywheel_rate, sc.path, sampling], sort_keys=True, default=str)


def _batch_columns(
    res: Any,
    band: float,
    cls: type[Model],
    actuators: tuple[np.ndarray, list[Model]] | None = None,
    keep: list[np.ndarray] | None = None,
) -> dict[str, np.ndarray]:
    """The sweep's metric columns from a :class:`appell.simulate.BatchResult`.

    With ``actuators`` (the batch's torque limits and each run's model, whose parameters
    the flywheel rates of eq. 19 depend on) and saved samples, also the actuator columns
    (saturation fractions, peak flywheel speeds) from each run's samples. ``keep`` (one
    mask per run) picks the samples every ``0.01 s`` when the batch saved more of them.
    """
    if keep is not None and res.x is not None:
        res = _subsampled(res, keep)
    m = res.metrics()
    status = np.asarray(res.status, dtype=object)
    out: dict[str, np.ndarray] = {"status": status, "t_end": np.asarray(m["t_end"], dtype=float)}
    for name in cls.reported_states():
        peak = np.asarray(m[f"peak_abs_{name}"], dtype=float)
        out[peak_column(cls, name)] = np.degrees(peak) if name in cls.angle_states else peak
    for name in cls.input_names:
        out[peak_column(cls, name)] = m[f"peak_abs_{name}"]
    for column, derived in cls.final_outputs.items():
        out[column] = m[f"final_{derived}"]
    if cls.input_names:
        out["energy"] = m["motor_energy_abs"]
    if res.x is None and res.meta.get("settle") is not None:  # tracked in the kernels
        out["settle_time"] = np.asarray(res.settle_time, dtype=float)
        if actuators is not None and res.sample_rate_peak is not None:
            for j, column in enumerate(flywheel_peak_columns(cls).values()):
                out[column] = res.sample_rate_peak[:, j]
        if actuators is not None and res.saturated_fraction is not None:
            for j, name in enumerate(cls.input_names):
                out[saturation_column(name)] = res.saturated_fraction[:, j]
    if res.x is not None:
        idx = [res.state_names.index(n) for n in cls.reported_states()]
        settle = np.full(len(status), np.nan)
        for i in range(len(status)):
            k = int(res.n_saved[i])
            settle[i] = _settle_time(res.t[i, :k], res.x[i, :k][:, idx], band, status[i] == "finished")
        out["settle_time"] = settle
        if actuators is not None:
            out.update(batch_actuator_columns(res, actuators[0], models=actuators[1]))
    return out


def _subsampled(res: Any, keep: list[np.ndarray]) -> Any:
    """A copy of a batch result whose saved samples are only those ``keep`` marks."""
    import dataclasses

    n_max = max((int(m.sum()) for m in keep), default=0)
    t = np.zeros((len(keep), n_max))
    x = np.zeros((len(keep), n_max, res.x.shape[2]))
    u = np.zeros((len(keep), n_max, res.u.shape[2]))
    n_saved = np.zeros(len(keep), dtype=np.int64)
    for i, m in enumerate(keep):
        k = int(res.n_saved[i])
        j = int(m.sum())
        t[i, :j], x[i, :j], u[i, :j] = res.t[i, :k][m], res.x[i, :k][m], res.u[i, :k][m]
        n_saved[i] = j
    return dataclasses.replace(res, t=t, x=x, u=u, n_saved=n_saved)


def batch_actuator_columns(
    result: Any, torque_limits: Any = None, *, models: Sequence[Model] | None = None
) -> dict[str, np.ndarray]:
    """The actuator columns of every run of a batch (issue #13), from its saved samples.

    :func:`actuator_row` on each run of a :class:`~appell.simulate.BatchResult` computed
    with ``save="all"``: the fractions are over the saved samples (``save_every``) and the
    peaks of the flywheel speeds too (the compiled kernels track only |x| and |u|).

    Parameters
    ----------
    result : BatchResult
        From :func:`appell.simulate.simulate_batch` with ``save="all"``.
    torque_limits : array_like, shape (m,), optional
        The torque limits the batch ran with (N m; none by default).
    models : sequence of Model, optional
        Each run's model; by default built from the batch's parameter rows.

    Returns
    -------
    dict of str to ndarray, shape (N,)
        ``saturated_fraction_<input>`` and ``peak_<coordinate>_dot`` (rad/s).

    Raises
    ------
    InvalidInputError
        A batch without saved samples (``save="final"``).
    """
    from appell.errors import InvalidInputError

    if result.x is None or result.n_saved is None:
        raise InvalidInputError(
            "saturation fractions and peak flywheel speeds need the saved samples; run simulate_batch with "
            "save='all' (e.g. save_every=10) for them."
        )
    model = result.model
    n = len(result.status)
    torque = np.full(model.n_inputs, np.inf) if torque_limits is None else np.asarray(torque_limits, dtype=float)
    if models is None:
        P = np.asarray(result.meta.get("params", model.p[None, :]), dtype=float)
        names = result.meta.get("parameter_names", tuple(p.name for p in model.parameters))
        built: dict[bytes, Model] = {}
        models = []
        for i in range(n):
            row = P[i if P.shape[0] > 1 else 0]
            key = row.tobytes()
            if key not in built:
                built[key] = type(model)(**dict(zip(names, map(float, row))))
            models.append(built[key])
    rows = [
        actuator_row(models[i], result.x[i, : int(result.n_saved[i])], result.u[i, : int(result.n_saved[i])], torque)
        for i in range(n)
    ]
    columns = list(rows[0]) if rows else []
    return {c: np.array([r[c] for r in rows], dtype=float) for c in columns}


def _linear_rows(spec: SweepSpec, scenarios: list[Any]) -> dict[str, Any]:
    """Open- and closed-loop eigenvalue metrics of the runs, batched per parameter set and operating point."""
    import pandas as pd

    cls = spec.model_class
    n = len(scenarios)
    cols = {c: np.full(n, np.nan) for c in spec.all_metrics}
    groups: dict[tuple[Any, ...], list[int]] = {}
    for i, sc in enumerate(scenarios):
        others = tuple(sorted((k, v) for k, v in sc.operating_point.values().items() if k != "speed"))
        sections = sections_key(sc)  # a component's axis (a tyre law's field): one model each
        groups.setdefault((tuple(sorted(sc.model.params().items())), others, sections), []).append(i)
    closed = "closed_max_re" in spec.metric_columns or "closed_stable" in spec.metric_columns
    declared = {p.name: p.default for p in cls.operating_point_parameters}
    for (_, others, _), members in groups.items():
        model = scenarios[members[0]].make_model()  # its parameters and its components' sections
        idx = np.asarray(members)
        speeds = np.array(
            [scenarios[i].operating_point.values().get("speed", declared.get("speed", 0.0)) for i in members]
        )
        controllers = [scenarios[i].controller_for(model) for i in members] if closed else None
        got = linear_metrics(model, speeds, controllers, **dict(others))
        for c, v in got.items():
            if c in cols:
                cols[c][idx] = v
    re = cols["closed_max_re"]
    out: dict[str, Any] = {}
    for c in spec.metric_columns:
        if c.endswith("_stable") and c != "closed_stable":
            out[c] = cols[c].astype(bool)
        elif c == "n_unstable":
            out[c] = cols[c].astype(np.int64)
        elif c == "closed_stable":
            out[c] = pd.array([None if np.isnan(r) else bool(r < 0) for r in re], dtype="boolean")
        else:
            out[c] = cols[c]
    return out


def evaluate(
    spec: SweepSpec, runs: Sequence[int] | range | np.ndarray | None = None, *, threads: int | None = None
) -> Any:
    """Compute the rows of some runs in this process (what one chunk task does).

    Parameters
    ----------
    spec : SweepSpec
    runs : range or sequence of int, optional
        Run ids (all runs by default).
    threads : int, optional
        Threads of the batched solver (default: numba's, i.e. all cores).

    Returns
    -------
    pandas.DataFrame
        ``run_id``, one column per axis, then the metric columns.
    """
    import pandas as pd

    ids: range | np.ndarray
    if runs is None:
        ids = range(spec.n_runs)
    elif isinstance(runs, range):
        ids = runs
    else:
        ids = np.asarray(runs, dtype=np.int64)
    runs = ids
    scenarios = _scenarios(spec, ids)
    rows = _simulate_rows(spec, scenarios, threads) if spec.kind == "simulate" else _linear_rows(spec, scenarios)
    design = spec.design(runs)
    data: dict[str, Any] = {"run_id": np.asarray(runs, dtype=np.int64)}
    data.update(design)
    for c in spec.metric_columns:
        v = rows[c]
        data[c] = np.asarray(v, dtype=str) if c == "status" else v
    return pd.DataFrame(data)


_SPEC_CACHE: dict[str, SweepSpec] = {}


def run_chunk(spec_json: str, chunk: int, spec_hash: str | None = None, model: type[Model] | None = None) -> Any:
    """The Dask task: the rows of one chunk (the numba kernels use one thread per task).

    Parameters
    ----------
    spec_json : str
        ``SweepSpec.model_dump_json()`` of the sweep.
    chunk : int
        Chunk id.
    spec_hash : str, optional
        The client's :meth:`~appell.sweep.SweepSpec.spec_hash`; a worker whose appell reads
        the spec differently (another version) refuses to compute.
    model : type, optional
        The model class, sent along when the client registered it at run time (a model
        defined in a script, which the worker cannot import by name).

    Returns
    -------
    pandas.DataFrame
    """
    if model is not None:
        from appell.models.registry import register

        register(model.name, model)
    spec = _SPEC_CACHE.get(spec_json)
    if spec is None:
        spec = SweepSpec.model_validate_json(spec_json)
        if spec_hash is not None and spec.spec_hash() != spec_hash:
            from appell import __version__

            raise SweepError(
                f"this worker (appell {__version__}) reads the sweep as spec hash {spec.spec_hash()[:12]}, "
                f"the client as {spec_hash[:12]}; install the same appell on the client and the workers"
            )
        _SPEC_CACHE.clear()
        _SPEC_CACHE[spec_json] = spec
    return evaluate(spec, spec.chunk_range(chunk), threads=1)
