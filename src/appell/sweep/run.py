"""Running sweeps on Dask: chunks of runs as tasks, one Parquet file per chunk, resumable.

Layout of an output folder ``DIR``::

    DIR/manifest.json                 spec hash, chunk size, chunk ids, total runs, the spec
    DIR/runs/chunk-000000.parquet     one file per completed chunk (run_id, axes, metrics)
    DIR/runs/chunk-000001.parquet
    ...

Each chunk is computed by one task (:func:`run_chunk`) with the batched compiled solver
(:func:`appell.simulate.simulate_batch`; one batch per tyre-law family on a tyre model,
whose law values are run-time parameters) or, for ``kind = "linear"``, batched eigenvalues of
the linearization; the client writes its table to a temporary file and moves it into place
with :func:`os.replace`, so a chunk file is either complete or absent. Running again into
the same folder computes only the chunks without a file; a folder whose manifest belongs to
another spec is refused.
"""

from __future__ import annotations

import json
import logging
import math
import os
import time
import uuid
from collections import Counter
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from appell.models.base import Model
from appell.sweep.spec import (
    SETTLE_DT,
    TYRE_METRICS,
    SweepError,
    SweepSpec,
    flywheel_peak_columns,
    load_sweep,
    peak_column,
    saturation_column,
)

__all__ = [
    "MANIFEST_NAME",
    "RUNS_DIR",
    "SweepResult",
    "actuator_row",
    "batch_actuator_columns",
    "check_chunks",
    "chunk_path",
    "completed_chunks",
    "evaluate",
    "load",
    "local_cluster",
    "metrics_from_solution",
    "quarantine",
    "read_manifest",
    "run_chunk",
    "run_sweep",
    "sweep_client",
]

MANIFEST_NAME = "manifest.json"
RUNS_DIR = "runs"
_FORMAT = 1
#: How long a client waits for ``--scheduler`` to answer.
SCHEDULER_TIMEOUT = "10s"
_SETTLE_DT = SETTLE_DT  # spacing (s) of the samples the settling time is read from
#: Compute the settling time, the peak flywheel speeds and the saturated fractions inside the kernels
#: (``simulate_batch(save="final", settle=SettleBand(...))``, so that RK4 batches run on
#: the lane kernels) when they are the only columns read from samples; ``False`` keeps
#: the saved-samples path (for comparisons, ``benchmarks/bench_basin.py``).
_SETTLE_IN_KERNEL = True


# ============================================================================ evaluation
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
    if spec.tyre_columns:
        row.update(tyre_row(model, sol.t, sol.x, sol.u))
    return {k: row[k] for k in spec.metric_columns}


def tyre_row(model: Model, t: np.ndarray, x: np.ndarray, u: np.ndarray) -> dict[str, Any]:
    """The tyre columns of one run (:data:`~appell.sweep.spec.TYRE_METRICS`) from its samples.

    :func:`appell.scenario.tyre_summary` (the friction report ``appell simulate`` prints),
    with ``slip_onset_time`` NaN when the tyre never slid.

    Parameters
    ----------
    model : Model
        The run's model, with a tyre law (``friction_report``, ``tyre``, ``mu``).
    t, x, u : ndarray, shapes (K,), (K, n), (K, m)
        The run's samples.
    """
    from types import SimpleNamespace

    from appell.scenario import tyre_summary

    rep = tyre_summary(model, SimpleNamespace(t=t, x=x, u=u))
    onset = rep["slip_onset_time"]
    row: dict[str, Any] = {c: rep[c] for c in TYRE_METRICS}
    row["slip_onset_time"] = math.nan if onset is None else float(onset)
    return row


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
    """``Scenario.build()`` of each run, one model per parameter set and tyre (not per run)."""
    models: dict[tuple[Any, ...], Any] = {}
    out = []
    for sc in scenarios:
        key = (tuple(sorted(sc.model.values().items())), repr(sorted(sc.tyre.items())) if sc.tyre else None)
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
    tyre_cols = spec.tyre_columns
    for i, sc in enumerate(scenarios):
        s = sc.solver
        key = (sc.controller.type, s.method, s.dt, s.t_final, s.rtol, s.atol, sc.fall_angle())
        # one batch per model class: a tyre axis may change the law family (relaxation_length > 0
        # adds lag states); the law's values are run-time parameters, shared by one kernel
        extra = (sc.model_class().name, s.save_every if tyre_cols else 1)
        groups.setdefault(key + (_limits_key(sc), *extra), []).append(i)
    band = math.radians(spec.settle_band_deg)
    want_samples = spec.needs_trajectories
    for (ctype, method, dt, t_final, rtol, atol, fall, _, _, every_saved), members in groups.items():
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
            and not tyre_cols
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
        save_every = math.gcd(settle_every, every_saved) if tyre_cols else settle_every
        if in_kernel:
            from appell.simulate.settle import SettleBand

            limited = {n: float(v) for n, v in zip(type(model).input_names, torque) if math.isfinite(v)}
            kwargs["settle"] = SettleBand(
                type(model).reported_states(),
                band,
                settle_every,
                rates=tuple(model.motor_coordinates[inp] for inp in flywheels) if spec.actuator_columns else (),
                torque_limits=limited if set(spec.actuator_columns) & saturation else {},
            )
        samples = want_samples and not in_kernel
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
        if tyre_cols:
            got.update(_tyre_columns(res, [b[0] for b in built], dt, every_saved))
        idx = np.asarray(members)
        for c in cols:
            cols[c][idx] = got[c]
    return cols


def _empty_column(name: str, n: int) -> np.ndarray:
    if name == "status":
        return np.empty(n, dtype=object)
    if name == "slipped":
        return np.zeros(n, dtype=bool)
    return np.full(n, np.nan)


def _on_steps(t: np.ndarray, dt: float, every: int) -> np.ndarray:
    """Mask of the samples at steps ``0, every, 2 every, ...`` and the last (as :func:`metrics_from_solution`)."""
    steps = np.rint(t / dt).astype(np.int64)
    keep = steps % every == 0
    if len(keep):
        keep[-1] = True
    return keep


def _tyre_columns(res: Any, models: list[Model], dt: float, every: int) -> dict[str, np.ndarray]:
    """The tyre columns of every run of a batch, over the steps ``[solver] save_every`` keeps (and the last)."""
    n = len(models)
    out = {c: _empty_column(c, n) for c in TYRE_METRICS}
    for i in range(n):
        k = int(res.n_saved[i])
        t = res.t[i, :k]
        m = _on_steps(t, dt, every)  # the steps a single run saves, and its last (end or fall)
        row = tyre_row(models[i], t[m], res.x[i, :k][m], res.u[i, :k][m])
        for c in TYRE_METRICS:
            out[c][i] = row[c]
    return out


def _limits_key(sc: Any) -> str:
    """What else a batch shares: the actuator limits and the path (one controller per group)."""
    import json

    lim = sc.limits
    return json.dumps([lim.torque_Nm, lim.flywheel_rate, sc.path], sort_keys=True, default=str)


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
        tyre = repr(sorted(sc.tyre.items())) if sc.tyre is not None else None  # a tyre axis: one model each
        groups.setdefault((tuple(sorted(sc.model.params().items())), others, tyre), []).append(i)
    closed = "closed_max_re" in spec.metric_columns or "closed_stable" in spec.metric_columns
    declared = {p.name: p.default for p in cls.operating_point_parameters}
    for (_, others, _), members in groups.items():
        model = scenarios[members[0]].make_model()  # its parameters and its [tyre] law
        idx = np.asarray(members)
        speeds = np.array(
            [scenarios[i].operating_point.values().get("speed", declared.get("speed", 0.0)) for i in members]
        )
        controllers = [scenarios[i].controller_for(model) for i in members] if closed else None
        got = model.linear_metrics(speeds, controllers, **dict(others))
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


# ============================================================================ storage
def chunk_path(out: str | Path, chunk: int) -> Path:
    """Path of the Parquet file of one chunk."""
    return Path(out) / RUNS_DIR / f"chunk-{chunk:06d}.parquet"


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


#: Keys of the identity every chunk file carries in its Parquet metadata.
META_SPEC_HASH = b"appell.spec_hash"
META_CHUNK = b"appell.chunk"
META_VERSION = b"appell.version"
QUARANTINE_DIR = "quarantine"
LOCK_NAME = ".lock"


def _write_chunk(out: Path, chunk: int, df: Any, spec_hash: str) -> Path:
    """Write one chunk atomically, with its identity (spec hash, chunk id) in the Parquet metadata."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from appell import __version__

    path = chunk_path(out, chunk)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    table = pa.Table.from_pandas(df, preserve_index=False)
    meta = dict(table.schema.metadata or {})
    meta.update(
        {META_SPEC_HASH: spec_hash.encode(), META_CHUNK: str(chunk).encode(), META_VERSION: __version__.encode()}
    )
    table = table.replace_schema_metadata(meta)
    try:
        pq.write_table(table, tmp)
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def _manifest(spec: SweepSpec) -> dict[str, Any]:
    from appell import __version__

    return {
        "format": _FORMAT,
        "name": spec.name,
        "spec_hash": spec.spec_hash(),
        "chunk_size": spec.chunk_size,
        "n_chunks": spec.n_chunks,
        "chunk_ids": list(range(spec.n_chunks)),
        "total_runs": spec.n_runs,
        "kind": spec.kind,
        "axes": list(spec.axis_names),
        "metrics": list(spec.metric_columns),
        "appell_version": __version__,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "spec": json.loads(spec.model_dump_json()),
    }


def read_manifest(out: str | Path) -> dict[str, Any]:
    """The manifest of a sweep folder.

    Raises
    ------
    SweepError
        If the folder has no readable manifest.
    """
    path = Path(out) / MANIFEST_NAME
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise SweepError(f"{out}: not a sweep folder (no {MANIFEST_NAME})") from None
    except (OSError, json.JSONDecodeError) as exc:
        raise SweepError(f"{path}: unreadable manifest ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != _FORMAT or "spec_hash" not in data:
        raise SweepError(f"{path}: not a manifest of appell sweep format {_FORMAT}")
    return data


def _prepare(out: Path, spec: SweepSpec) -> list[str]:
    """Create the folder and manifest, or check that an existing one is for this spec.

    Returns the notes for the user (a manifest written by another appell version).
    """
    from appell import __version__

    if out.exists() and not out.is_dir():
        raise SweepError(f"{out} is a file; --out must be a folder")
    path = out / MANIFEST_NAME
    notes: list[str] = []
    if path.exists():
        m = read_manifest(out)
        if m["spec_hash"] != spec.spec_hash():
            raise SweepError(
                f"{out} holds the results of a different sweep ({m.get('name')!r}, spec hash "
                f"{m['spec_hash'][:12]} != {spec.spec_hash()[:12]}); choose another --out or remove the folder"
            )
        if m["chunk_size"] != spec.chunk_size or m["total_runs"] != spec.n_runs:
            raise SweepError(
                f"{out} was started with chunk_size = {m['chunk_size']} ({m['total_runs']} runs); "
                f"resume with the same chunk size (got {spec.chunk_size})"
            )
        if m.get("appell_version") != __version__:
            notes.append(
                f"{out} was started by appell {m.get('appell_version', '?')}, this is appell {__version__}; the spec "
                "hash matches, so the chunks are resumed (each chunk file records the version that wrote it)"
            )
        (out / RUNS_DIR).mkdir(parents=True, exist_ok=True)
        return notes
    if (out / RUNS_DIR).exists() and any((out / RUNS_DIR).iterdir()):
        raise SweepError(f"{out}/{RUNS_DIR} has files but no {MANIFEST_NAME}; choose another --out")
    (out / RUNS_DIR).mkdir(parents=True, exist_ok=True)
    _atomic_write_bytes(path, (json.dumps(_manifest(spec), indent=2) + "\n").encode())
    return notes


def _chunk_problem(path: Path, chunk: int, size: int, spec_hash: str) -> str | None:
    """Why the file of ``chunk`` is not a valid part of the sweep (None when it is)."""
    import pyarrow.parquet as pq

    try:
        meta = pq.read_metadata(path)
        kv = meta.metadata or {}
        if meta.num_rows != size:
            return f"{meta.num_rows} rows instead of {size}"
        got_hash = kv.get(META_SPEC_HASH)
        if got_hash is None:
            return "no spec hash in its metadata (written by another program or an older appell)"
        if got_hash.decode() != spec_hash:
            return f"spec hash {got_hash.decode()[:12]} (another sweep) instead of {spec_hash[:12]}"
        got_chunk = kv.get(META_CHUNK)
        if got_chunk is None or got_chunk.decode() != str(chunk):
            return f"chunk id {got_chunk.decode() if got_chunk else '?'} instead of {chunk}"
    except (OSError, ValueError, KeyError, UnicodeDecodeError) as exc:
        return f"unreadable ({type(exc).__name__})"
    return None


def _expected(out: Path, spec: SweepSpec | None) -> tuple[dict[int, range], str]:
    if spec is None:
        m = read_manifest(out)
        size = m["chunk_size"]
        ranges = {k: range(k * size, min((k + 1) * size, m["total_runs"])) for k in m["chunk_ids"]}
        return ranges, m["spec_hash"]
    return {k: spec.chunk_range(k) for k in range(spec.n_chunks)}, spec.spec_hash()


def check_chunks(out: str | Path, spec: SweepSpec | None = None) -> tuple[set[int], dict[int, str]]:
    """The valid chunk files of a sweep folder, and why the others present are not valid.

    A chunk is valid when its Parquet file holds the chunk's number of rows, carries the
    sweep's spec hash and its own chunk id in its metadata, and its run ids are those of the
    chunk.

    Returns
    -------
    done : set of int
    rejected : dict
        Chunk id to the reason its file does not belong (absent files are not listed).
    """
    import pyarrow.parquet as pq

    out = Path(out)
    ranges, spec_hash = _expected(out, spec)
    done: set[int] = set()
    rejected: dict[int, str] = {}
    for k, rng in ranges.items():
        path = chunk_path(out, k)
        if not path.exists():
            continue
        problem = _chunk_problem(path, k, len(rng), spec_hash)
        if problem is None:
            try:
                ids = pq.read_table(path, columns=["run_id"]).column("run_id").to_numpy()
            except (OSError, ValueError, KeyError) as exc:
                problem = f"unreadable ({type(exc).__name__})"
            else:
                if not np.array_equal(np.sort(ids), np.arange(rng.start, rng.stop)):
                    problem = f"the run ids of another chunk (expected {rng.start}..{rng.stop - 1})"
        if problem is None:
            done.add(k)
        else:
            rejected[k] = problem
    return done, rejected


def completed_chunks(out: str | Path, spec: SweepSpec | None = None) -> set[int]:
    """Chunk ids whose Parquet file is present and valid (see :func:`check_chunks`)."""
    return check_chunks(out, spec)[0]


def quarantine(out: str | Path, chunks: Sequence[int]) -> list[Path]:
    """Move the files of ``chunks`` aside into ``out/quarantine/`` (kept for inspection, never read)."""
    out = Path(out)
    qdir = out / QUARANTINE_DIR
    moved = []
    stamp = time.strftime("%Y%m%dT%H%M%S")
    for k in chunks:
        src = chunk_path(out, k)
        if not src.exists():
            continue
        qdir.mkdir(exist_ok=True)
        dst = qdir / f"{src.stem}.{stamp}.{uuid.uuid4().hex[:6]}{src.suffix}"
        os.replace(src, dst)
        moved.append(dst)
    return moved


def load(out: str | Path, *, require_complete: bool = False) -> Any:
    """The results of a sweep folder: one row per run, sorted by ``run_id``.

    Parameters
    ----------
    out : str or Path
        Folder written by :func:`run_sweep` (or ``appell sweep``), or the folder of a study
        (``appell study NAME --out DIR``), whose sub-folders are sweeps.
    require_complete : bool
        Raise when chunks are missing (default: return the completed runs).

    Returns
    -------
    pandas.DataFrame or dict of str to pandas.DataFrame
        ``run_id``, the axis values (columns named by their paths) and the metrics.
        ``df.attrs`` holds ``spec_hash``, ``total_runs``, ``complete`` and ``rejected``
        (chunk id to the reason a file present does not belong to the sweep; such chunks
        count as missing and are recomputed by the next run). For a study folder, a dict
        of such frames keyed by the sub-folder (map) name.

    Raises
    ------
    SweepError
        No manifest (and no sweep sub-folders), missing chunks with ``require_complete``.
    """
    import pandas as pd

    out = Path(out)
    if not (out / MANIFEST_NAME).exists() and out.is_dir():
        subs = sorted(p for p in out.iterdir() if p.is_dir() and (p / MANIFEST_NAME).exists())
        if subs:
            return {p.name: load(p, require_complete=require_complete) for p in subs}
    m = read_manifest(out)
    done, rejected = check_chunks(out)
    missing = sorted(set(m["chunk_ids"]) - done)
    if require_complete and missing:
        why = f" ({len(rejected)} rejected: chunk {min(rejected)}: {rejected[min(rejected)]})" if rejected else ""
        raise SweepError(f"{out}: {len(missing)} of {m['n_chunks']} chunks are missing{why}; run the sweep again")
    frames = [pd.read_parquet(chunk_path(out, k)) for k in sorted(done)]
    if frames:
        df = pd.concat(frames, ignore_index=True).sort_values("run_id", kind="stable").reset_index(drop=True)
    else:
        df = pd.DataFrame({"run_id": pd.Series([], dtype="int64")})
    df.attrs.update(
        {"spec_hash": m["spec_hash"], "total_runs": m["total_runs"], "complete": not missing, "rejected": rejected}
    )
    return df


# ============================================================================ execution
@dataclass
class SweepResult:
    """What :func:`run_sweep` did.

    Attributes
    ----------
    out : Path
        The output folder.
    spec : SweepSpec
    computed : list of int
        Chunks computed by this call.
    skipped : list of int
        Chunks already on disk (resumed).
    status_counts : dict
        Outcomes of the runs computed by this call (``finished``/``fell``/``non-finite``).
    wall_time : float
        Seconds spent (cluster start included).
    notes : list of str
        One-line notes: chunk files quarantined and recomputed, a manifest written by
        another appell version.
    """

    out: Path
    spec: SweepSpec
    computed: list[int] = field(default_factory=list)
    skipped: list[int] = field(default_factory=list)
    status_counts: dict[str, int] = field(default_factory=dict)
    wall_time: float = 0.0
    notes: list[str] = field(default_factory=list)

    @property
    def n_runs(self) -> int:
        """Total runs of the sweep."""
        return self.spec.n_runs

    def load(self) -> Any:
        """The results as a DataFrame (see :func:`load`)."""
        return load(self.out)


def local_cluster(n_workers: int | None = None, **kwargs: Any) -> Any:
    """A :class:`distributed.LocalCluster` of worker processes with one thread each.

    Dask's statistical profiler is off in its workers (``distributed.worker.profile.enabled``):
    it costs CPU time beside kernels that use every core. Workers of a cluster of your own
    (``dask worker``) take it from their own configuration; see ``docs/sweeps.md``.

    Parameters
    ----------
    n_workers : int, optional
        Number of worker processes (default: the cores available to this process).
    **kwargs
        Passed on to ``LocalCluster``.
    """
    from distributed import LocalCluster

    if n_workers is None:
        n_workers = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    options: dict[str, Any] = {
        "n_workers": n_workers,
        "threads_per_worker": 1,
        "processes": True,
        "dashboard_address": None,
        # no dashboard; the scheduler's small HTTP server (metrics) on a free port, so that a
        # second cluster on this machine does not warn that port 8787 is taken
        "scheduler_kwargs": {"dashboard_address": "127.0.0.1:0"},
        "silence_logs": logging.ERROR,
    }
    options.update(kwargs)
    import dask

    # Dask's statistical profiler samples every worker thread each 10 ms; beside kernels that
    # keep every core busy it took ~10 % of a sweep on 2 cores (benchmarks/results/sweep.json).
    # The workers take the configuration they are started with.
    with dask.config.set({"distributed.worker.profile.enabled": False}):
        return LocalCluster(**options)


@contextmanager
def sweep_client(scheduler: str | None = None, n_workers: int | None = None, client: Any = None) -> Iterator[Any]:
    """A Dask client for sweeps: ``client`` itself, one connected to ``scheduler``, or a local cluster's.

    The client (and the local cluster) are closed on exit unless ``client`` was given.
    """
    if client is not None:
        yield client
        return
    from distributed import Client

    if scheduler:
        try:
            c = Client(scheduler, set_as_default=False, timeout=SCHEDULER_TIMEOUT)
        except (OSError, TimeoutError, ValueError) as exc:
            first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            raise SweepError(
                f"--scheduler {scheduler}: cannot connect within {SCHEDULER_TIMEOUT} ({first[:160]}); "
                "start the scheduler or check the address"
            ) from None
        with c:
            yield c
        return
    with local_cluster(n_workers) as cluster, Client(cluster, set_as_default=False) as c:
        yield c


def _progress(progress: Any, spec: SweepSpec) -> Any:
    """A rich bar on a terminal, plain periodic lines when the output is piped, or nothing."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from appell.progress import make_progress

    if progress is False:
        return make_progress(None)
    console = progress if isinstance(progress, Console) else Console(stderr=True)
    label = "fell/non-finite" if spec.kind == "simulate" else "unstable"
    return make_progress(
        console,
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("runs"),
        TextColumn("[red]{task.fields[failures]}[/red] " + label),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
    )


def _failures(spec: SweepSpec, df: Any) -> int:
    if spec.kind == "simulate":
        return int((df["status"] != "finished").sum())
    if "tilt_stable" in df:
        return int((~df["tilt_stable"].astype(bool)).sum())
    return 0


def run_sweep(
    spec: SweepSpec | str | Path,
    out: str | Path,
    *,
    scheduler: str | None = None,
    n_workers: int | None = None,
    client: Any = None,
    progress: Any = True,
    max_in_flight: int | None = None,
) -> SweepResult:
    """Run (or resume) a sweep on Dask and write its results to ``out``.

    Parameters
    ----------
    spec : SweepSpec, str or Path
        The sweep, or a sweep file / shipped name for :func:`~appell.sweep.load_sweep`.
    out : str or Path
        Output folder; chunks already there (for the same spec) are not recomputed.
    scheduler : str, optional
        Address of a running scheduler (``tcp://HOST:PORT``); by default a
        :func:`local_cluster` on this machine's cores is started and closed again.
    n_workers : int, optional
        Workers of the local cluster.
    client : distributed.Client, optional
        Use this client (and its cluster) instead.
    progress : bool or rich.console.Console
        Show a progress bar (runs done, failures, ETA); ``False`` for none.
    max_in_flight : int, optional
        Chunks submitted at a time (default: four per worker thread, at least 8).

    Returns
    -------
    SweepResult

    Raises
    ------
    SweepError
        ``out`` holds another sweep, or a chunk task failed (completed chunks are kept).

    Notes
    -----
    The local cluster starts its worker processes with ``spawn``: a script that calls
    ``run_sweep`` without ``scheduler`` or ``client`` needs the ``if __name__ == "__main__":``
    guard. An interruption (``KeyboardInterrupt``, a killed client) keeps every chunk
    written so far; calling again with the same ``out`` resumes.
    """
    started = time.perf_counter()
    if not isinstance(spec, SweepSpec):
        spec = load_sweep(spec)
    out = Path(out)
    with _sweep_lock(out):
        return _run_locked(spec, out, started, scheduler, n_workers, client, progress, max_in_flight)


def _run_locked(
    spec: SweepSpec,
    out: Path,
    started: float,
    scheduler: str | None,
    n_workers: int | None,
    client: Any,
    progress: Any,
    max_in_flight: int | None,
) -> SweepResult:
    notes = _prepare(out, spec)
    # this client holds the lock: temporary files left in the folder are from dead clients
    for stale in (out / RUNS_DIR).glob(".chunk-*.tmp"):
        stale.unlink(missing_ok=True)
    done, rejected = check_chunks(out, spec)
    if rejected:
        moved = quarantine(out, sorted(rejected))
        k = min(rejected)
        notes.append(
            f"{len(rejected)} chunk file(s) did not belong to this sweep (chunk {k}: {rejected[k]}); "
            f"moved to {out / QUARANTINE_DIR} and recomputed"
            + (f" ({len(moved)} moved)" if len(moved) != len(rejected) else "")
        )
    todo = [k for k in range(spec.n_chunks) if k not in done]
    result = SweepResult(out, spec, skipped=sorted(done), notes=notes)
    if progress is not False and notes:
        from rich.console import Console

        console = progress if isinstance(progress, Console) else Console(stderr=True)
        for line in notes:
            console.print(f"note: {line}", markup=False, highlight=False)
    counts: Counter[str] = Counter()
    if todo:
        spec_json = spec.model_dump_json()
        token = uuid.uuid4().hex[:8]
        with sweep_client(scheduler, n_workers, client) as c, _progress(progress, spec) as bar:
            task = bar.add_task(
                spec.name, total=spec.n_runs, completed=sum(len(spec.chunk_range(k)) for k in done), failures=0
            )
            counts = _drive(c, spec, spec_json, token, todo, out, bar, task, max_in_flight, result)
    result.status_counts = dict(counts)
    result.wall_time = time.perf_counter() - started
    return result


@contextmanager
def _sweep_lock(out: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``out/.lock`` (``fcntl.flock``) while a client runs the sweep.

    Raises
    ------
    SweepError
        If another client holds it (naming its pid), or the folder cannot be created.
    """
    import fcntl

    if out.exists() and not out.is_dir():
        raise SweepError(f"{out} is a file; --out must be a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd = os.open(out / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise SweepError(f"{out}: cannot create the sweep folder ({exc.strerror or exc})") from None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "?"
            raise SweepError(
                f"{out} is in use by another sweep client (pid {holder}); wait for it to finish or stop it, "
                "then run again to resume"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        try:
            yield
        finally:
            os.ftruncate(fd, 0)
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def _drive(
    client: Any,
    spec: SweepSpec,
    spec_json: str,
    token: str,
    todo: list[int],
    out: Path,
    bar: Any,
    task: Any,
    max_in_flight: int | None,
    result: SweepResult,
) -> Counter[str]:
    from distributed import as_completed

    threads = sum(client.nthreads().values()) or 1
    window = max_in_flight or max(8, 4 * threads)
    queue = list(todo)
    spec_hash = spec.spec_hash()
    counts: Counter[str] = Counter()
    failures = 0
    key_of: dict[str, int] = {}

    from appell.models.registry import runtime_registered

    model = runtime_registered(spec.base.model.name)

    def submit(k: int) -> Any:
        fut = client.submit(run_chunk, spec_json, k, spec_hash, model, key=f"appell-sweep-{token}-{k:06d}", pure=False)
        key_of[fut.key] = k
        return fut

    initial = [submit(queue.pop(0)) for _ in range(min(window, len(queue)))]
    stream = as_completed(initial, loop=client.loop)
    try:
        for fut in stream:
            k = key_of.pop(fut.key)
            try:
                df = fut.result()
            except Exception as exc:
                first = str(exc).splitlines()[0] if str(exc) else ""
                raise SweepError(
                    f"chunk {k} failed on the cluster: {type(exc).__name__}: {first} "
                    f"({len(result.computed)} chunks saved in {out}; run again to resume)"
                ) from exc
            finally:
                fut.release()
            _write_chunk(out, k, df, spec_hash)
            result.computed.append(k)
            if spec.kind == "simulate":
                counts.update(df["status"].astype(str).tolist())
            failures += _failures(spec, df)
            bar.update(task, advance=len(df), failures=failures)
            if queue:
                stream.add(submit(queue.pop(0)))
    except BaseException:
        for f in list(stream.futures):
            f.cancel()
        raise
    return counts
