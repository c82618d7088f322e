"""Sweep files: many runs of one base scenario, described in TOML and validated like scenarios.

A sweep is a base :class:`~appell.scenario.Scenario` and a set of *axes*, each varying one
numeric scenario field addressed by its dotted path. Grid axes (``values = [...]`` or
``start``/``stop``/``num``) form a Cartesian product; random axes (``distribution =
"uniform"`` or ``"normal"``) are drawn jointly, ``samples`` times from a generator seeded by
``seed``, and every draw is combined with every grid point (the draws are shared by all grid
points, so grid points are compared on the same random parameter sets). Example::

    name = "yaw-and-spin"
    kind = "simulate"            # "simulate" (nonlinear runs) or "linear" (eigenvalues)
    base = "table3-set2"         # a shipped scenario, a path, or an inline [base] table
    chunk_size = 200             # runs per task (and per Parquet file)
    metrics = ["status", "settle_time", "peak_angles", "peak_torques", "energy"]
    settle_band_deg = 0.5

    [axes."initial.psi_deg"]
    start = -40.0
    stop = 40.0
    num = 81

    [axes."operating_point.omega_b"]
    values = [0.0, 10.0, 20.0]
    link = ["operating_point.omega_s"]  # these fields take the same value

    [axes."model.m_w"]
    distribution = "uniform"     # or "normal" with mean/std
    low = 0.8
    high = 1.2
    relative = true              # values multiply the base value (here: +-20 %)

with ``samples = 500`` and ``seed = 1`` at the top level when any axis is random.

Axis paths come from the base scenario's model (``[model] name``, its declared protocol):
``model.<parameter>``, ``operating_point.<keyword>``, ``initial.<state>`` (rad for angles)
or ``initial.<angle>_deg``, ``controller.gains[i]`` or ``controller.<gain name>`` (the
model's PD gains, e.g. ``p_w`` for the unicycle), ``solver.dt|t_final|rtol|atol`` and
``limits.fall_angle_deg``. A base scenario with a ``[tyre]`` section (issue #14) adds
``tyre.<field>``, the fields of its law (``tyre.mu``, ``tyre.cornering_stiffness``, ...;
:func:`appell.models.tyre.tyre_from_dict`), and its rows carry the friction report
(:data:`TYRE_METRICS`, from :func:`appell.scenario.tyre_summary`)::

    base = "table3-set3-asphalt"

    [axes."tyre.mu"]
    values = [0.1, 0.3, 0.5, 0.8]
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from collections.abc import Iterator, Mapping, Sequence
from functools import cached_property
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from appell._validate import check_budget, check_memory
from appell.errors import AppellError, ScenarioError
from appell.models.base import Model
from appell.models.components import COMPONENT_SECTIONS
from appell.scenario import (
    FiniteFloat,
    SBool,
    Scenario,
    SInt,
    format_validation_error,
    load_scenario,
    more_errors,
    read_toml,
    resolve_input_file,
)
from appell.sweep.columns import (
    LINEAR_METRICS,
    TYRE_METRICS,
    component_columns,
    flywheel_peak_columns,
    linear_metrics,
    metric_groups,
    peak_column,
    saturation_column,
    simulate_metrics,
)
from appell.sweep.fields import FieldRef, resolve_path, section_fields

__all__ = [
    "LINEAR_METRICS",
    "TYRE_METRICS",
    "Axis",
    "FieldRef",
    "SweepError",
    "SweepSpec",
    "component_columns",
    "flywheel_peak_columns",
    "linear_metrics",
    "load_sweep",
    "metric_groups",
    "peak_column",
    "resolve_path",
    "saturation_column",
    "section_fields",
    "shipped_sweeps",
    "simulate_metrics",
    "spec_from_dict",
]

#: Most runs one sweep may have.
MAX_RUNS = 1e9
#: Spacing (s) of the samples a simulate sweep keeps to read the settling time from.
SETTLE_DT = 0.01

#: Sections whose fields do not change the linearization (rejected on ``kind = "linear"``).
_NOT_LINEAR = ("initial", "solver", "limits", "sampling")


class SweepError(AppellError, RuntimeError):
    """A sweep cannot run or be read: mismatched output folder, failed chunk, missing data."""


class _KeyedError(ValueError):
    """A validation error whose message names its own location (``axes.<path>...``)."""

    def __init__(self, loc: str, msg: str) -> None:
        super().__init__(f"{loc}: {msg}")
        self.loc = loc
        self.msg = msg


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Axis(_Strict):
    """One swept field: a grid (``values`` or ``start``/``stop``/``num``) or a distribution."""

    values: tuple[FiniteFloat, ...] | None = Field(None, min_length=1, description="explicit grid")
    start: FiniteFloat | None = Field(None, description="first grid value")
    stop: FiniteFloat | None = Field(None, description="last grid value (included)")
    num: SInt | None = Field(None, ge=1, le=10**12, description="number of grid values")
    distribution: Literal["uniform", "normal"] | None = Field(None, description="random axis")
    low: FiniteFloat | None = Field(None, description="uniform: lower bound")
    high: FiniteFloat | None = Field(None, description="uniform: upper bound")
    mean: FiniteFloat | None = Field(None, description="normal: mean")
    std: FiniteFloat | None = Field(None, gt=0, description="normal: standard deviation")
    relative: SBool = Field(False, description="values multiply the base value")
    link: tuple[str, ...] = Field((), description="other fields set to the same value")

    @model_validator(mode="after")
    def _one_kind(self) -> Axis:
        grid_range = [self.start, self.stop, self.num]
        kinds = [
            self.values is not None,
            any(v is not None for v in grid_range),
            self.distribution is not None,
        ]
        if sum(kinds) != 1:
            raise ValueError('give exactly one of values = [...], start/stop/num, or distribution = "uniform"|"normal"')
        if kinds[1] and any(v is None for v in grid_range):
            missing = [n for n, v in zip(("start", "stop", "num"), grid_range) if v is None]
            raise ValueError(f"a range needs start, stop and num (missing {', '.join(missing)})")
        if self.distribution == "uniform":
            if self.low is None or self.high is None:
                raise ValueError("uniform needs low and high")
            if not self.low < self.high:
                raise ValueError(f"empty range: low = {self.low} must be below high = {self.high}")
        elif self.low is not None or self.high is not None:
            raise ValueError('low/high belong to distribution = "uniform"')
        if self.distribution == "normal":
            if self.mean is None or self.std is None:
                raise ValueError("normal needs mean and std")
        elif self.mean is not None or self.std is not None:
            raise ValueError('mean/std belong to distribution = "normal"')
        return self

    @property
    def length(self) -> int:
        """Number of grid values (1 for a random axis), without building the grid."""
        if self.values is not None:
            return len(self.values)
        return int(self.num) if self.num is not None else 1

    @property
    def is_random(self) -> bool:
        """Whether the axis is sampled (``distribution``) rather than a grid."""
        return self.distribution is not None

    def grid(self) -> np.ndarray:
        """The grid values (raw, before ``relative`` scaling)."""
        if self.values is not None:
            return np.asarray(self.values, dtype=float)
        if self.num is not None:
            return np.linspace(float(self.start), float(self.stop), int(self.num))  # type: ignore[arg-type]
        raise ValueError("a random axis has no grid")

    def sample(self, rng: np.random.Generator, n: int) -> np.ndarray:
        """``n`` draws (raw, before ``relative`` scaling).

        Parameters
        ----------
        rng : numpy.random.Generator
            The sweep's generator (seeded by ``seed``).
        n : int
            Number of draws.
        """
        if self.distribution == "uniform":
            return rng.uniform(float(self.low), float(self.high), n)  # type: ignore[arg-type]
        return rng.normal(float(self.mean), float(self.std), n)  # type: ignore[arg-type]


class SweepSpec(_Strict):
    """A validated sweep: base scenario, axes, sampling, chunking and metrics.

    Build it with :func:`load_sweep` from a TOML file, or directly (``base`` as a
    :class:`~appell.scenario.Scenario`, ``axes`` as a mapping of paths to :class:`Axis`).
    """

    name: str = Field("sweep", pattern=r"^[A-Za-z0-9_.-]+$")
    description: str = ""
    kind: Literal["simulate", "linear"] = "simulate"
    base: Scenario = Scenario()
    axes: dict[str, Axis] = Field(..., min_length=1)
    samples: SInt | None = Field(None, ge=1, le=10**12, description="number of joint random draws")
    seed: SInt = Field(0, ge=0, lt=2**63, description="seed of the random draws")
    chunk_size: SInt = Field(100, ge=1, le=10**7, description="runs per task and per Parquet file")
    metrics: tuple[str, ...] | None = Field(None, description="metrics to record (default: all)")
    settle_band_deg: FiniteFloat = Field(0.5, gt=0, lt=90, description="settling band on the model's reported states")

    @model_validator(mode="after")
    def _semantics(self) -> SweepSpec:
        seen: dict[str, tuple[str, str]] = {}
        base = self.base.model_dump()
        cls = self.model_class
        for path, axis in self.axes.items():
            for target in (path, *axis.link):
                loc = f"axes.{path}" if target == path else f"axes.{path}.link"
                try:
                    ref = resolve_path(target, cls)
                except ValueError as exc:
                    raise _KeyedError(loc, f"{exc} (got {target!r})") from None
                quantity = ref.quantity
                if quantity in seen:
                    other, canonical = seen[quantity]
                    if canonical == ref.canonical:
                        raise _KeyedError(loc, f"{ref.canonical} is already swept by axes.{other} (same quantity)")
                    raise _KeyedError(
                        loc,
                        f"{target} sets the same quantity as axes.{other} ({canonical}) in another unit; "
                        "the run would use one value and record both: keep one of them",
                    )
                seen[quantity] = (path, ref.canonical)
                if self.kind == "linear" and ref.section in COMPONENT_SECTIONS:
                    raise _KeyedError(
                        loc,
                        f'{target}: {ref.section} axes need kind = "simulate" '
                        f"(linear sweeps of a {ref.section} model are not built)",
                    )
                if self.kind == "linear" and ref.section in _NOT_LINEAR:
                    raise _KeyedError(loc, f'{target} does not change the linearization (kind = "linear")')
                if axis.relative and ref.base_value(base, cls) == 0.0:
                    raise _KeyedError(loc, f"relative = true needs a nonzero base value of {target}")
        self._check_size()
        random = [p for p, a in self.axes.items() if a.is_random]
        if random and self.samples is None:
            raise _KeyedError("samples", f"random axes ({', '.join(random)}) need samples = N (and seed)")
        if self.samples is not None and not random:
            raise _KeyedError("samples", "samples is given but no axis has a distribution")
        if self.metrics is not None:
            allowed = set(self.all_metrics) | {
                g for g, cols in metric_groups(cls).items() if set(cols) <= set(self.all_metrics)
            }
            for i, name in enumerate(self.metrics):
                if name not in allowed:
                    raise _KeyedError(
                        f"metrics[{i}]",
                        f"unknown metric {name!r} for kind = {self.kind!r} (choose from {', '.join(sorted(allowed))})",
                    )
        return self

    def _check_size(self) -> None:
        """Refuse a design whose arrays would not fit the memory budget (estimated, nothing allocated)."""
        n_runs = float(math.prod(float(a.length) for a in self.axes.values() if not a.is_random))
        n_runs *= float(self.samples or 1)
        # the design (one float per axis and run, plus the mesh and a copy while it is built) and run ids
        need = n_runs * 8.0 * (3 * len(self.axes) + 1)
        try:
            check_budget("the sweep's design", n_runs, MAX_RUNS, "runs", "use fewer grid points or samples", need=need)
        except AppellError as exc:
            raise _KeyedError("axes", str(exc).rstrip(".")) from None

    # ------------------------------------------------------------------ layout
    @property
    def model_class(self) -> type[Model]:
        """The model of the base scenario."""
        return self.base.model_class()

    @property
    def limited_inputs(self) -> tuple[str, ...]:
        """The motors with a torque limit in some run.

        Those finite in the base's ``[limits]``, or all of them when an axis writes
        ``limits.torque_Nm``.
        """
        cls = self.model_class
        if self.kind != "simulate" or not cls.input_names:
            return ()
        if any(ref.canonical == "limits.torque_Nm" for refs in self.refs.values() for ref in refs):
            return tuple(cls.input_names)
        torque = self.base.limits.torque_Nm
        if torque is None:
            return ()
        if isinstance(torque, Mapping):
            return tuple(n for n in cls.input_names if n in torque and math.isfinite(float(torque[n])))
        return tuple(cls.input_names) if math.isfinite(float(torque)) else ()

    @property
    def actuator_columns(self) -> tuple[str, ...]:
        """Columns every row of a simulate sweep carries (issue #13).

        ``saturated_fraction_<input>`` per limited motor and ``peak_<coordinate>_dot`` per
        flywheel, read from the samples every ``SETTLE_DT``.
        """
        if self.kind != "simulate":
            return ()
        return tuple(saturation_column(n) for n in self.limited_inputs) + tuple(
            flywheel_peak_columns(self.model_class).values()
        )

    @property
    def all_metrics(self) -> tuple[str, ...]:
        """Every metric column of this kind of sweep."""
        cls = self.model_class
        if self.kind != "simulate":
            return linear_metrics(cls)
        return simulate_metrics(cls) + tuple(saturation_column(n) for n in self.limited_inputs)

    @property
    def metric_columns(self) -> tuple[str, ...]:
        """The metric columns recorded per run.

        ``status``, ``t_end`` and :attr:`actuator_columns` always, when simulating.
        """
        if self.metrics is None:
            return self.all_metrics
        wanted: set[str] = set()
        for name in self.metrics:
            wanted |= set(metric_groups(self.model_class).get(name, (name,)))
        if self.kind == "simulate":
            wanted |= {"status", "t_end", *self.actuator_columns}
        return tuple(c for c in self.all_metrics if c in wanted)

    @property
    def needs_trajectories(self) -> bool:
        """Whether a chunk keeps its runs' samples every ``SETTLE_DT`` (settling time, actuator columns)."""
        cols = self.metric_columns
        return self.kind == "simulate" and (
            "settle_time" in cols or any(c in cols for c in (*self.actuator_columns, *self.component_columns))
        )

    @property
    def component_columns(self) -> tuple[str, ...]:
        """The recorded columns of the model's components (a tyre's friction report; none without)."""
        owned = component_columns(self.model_class)
        return tuple(c for c in self.metric_columns if c in owned)

    @property
    def tyre_columns(self) -> tuple[str, ...]:
        """:attr:`component_columns` by its old name (the friction-report columns of a tyre model)."""
        return self.component_columns

    @property
    def axis_names(self) -> tuple[str, ...]:
        """Axis paths in declaration order (the design's columns)."""
        return tuple(self.axes)

    @cached_property
    def refs(self) -> dict[str, tuple[FieldRef, ...]]:
        """Scenario fields written by each axis (the axis itself, then its links)."""
        return {p: tuple(resolve_path(t, self.model_class) for t in (p, *a.link)) for p, a in self.axes.items()}

    @property
    def grid_shape(self) -> tuple[int, ...]:
        """Lengths of the grid axes (declaration order)."""
        return tuple(len(a.grid()) for a in self.axes.values() if not a.is_random)

    @property
    def n_runs(self) -> int:
        """Total number of runs: product of grid lengths times ``samples``."""
        return int(math.prod(self.grid_shape)) * (self.samples or 1)

    @property
    def n_chunks(self) -> int:
        """Number of chunks (tasks, Parquet files)."""
        return -(-self.n_runs // self.chunk_size)

    def chunk_range(self, chunk: int) -> range:
        """Run ids of one chunk."""
        if not 0 <= chunk < self.n_chunks:
            raise IndexError(f"chunk {chunk} is outside 0..{self.n_chunks - 1}")
        lo = chunk * self.chunk_size
        return range(lo, min(lo + self.chunk_size, self.n_runs))

    # ------------------------------------------------------------------ design
    @cached_property
    def _design(self) -> dict[str, np.ndarray]:
        grid_axes = [(p, a) for p, a in self.axes.items() if not a.is_random]
        random_axes = [(p, a) for p, a in self.axes.items() if a.is_random]
        base = self.base.model_dump()
        n_samples = self.samples or 1
        grids = [a.grid() for _, a in grid_axes]
        mesh = np.meshgrid(*grids, indexing="ij") if grids else []
        cols: dict[str, np.ndarray] = {}
        for (path, _), m in zip(grid_axes, mesh):
            cols[path] = np.repeat(m.reshape(-1), n_samples)
        n_grid = int(math.prod(len(g) for g in grids))
        rng = np.random.default_rng(self.seed)
        for path, axis in random_axes:
            cols[path] = np.tile(axis.sample(rng, n_samples), n_grid)
        out: dict[str, np.ndarray] = {}
        for path, axis in self.axes.items():
            raw = cols[path]
            if axis.relative:
                raw = raw * self.refs[path][0].base_value(base, self.model_class)
            out[path] = np.ascontiguousarray(raw, dtype=float)
        return out

    def design(self, runs: Sequence[int] | range | np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Axis values of the runs (all runs by default), one array per axis path.

        Grid axes vary in C order (the first axis slowest); random draws are innermost.
        ``relative`` axes are already multiplied by their base value.
        """
        d = self._design
        if runs is None:
            return {k: v.copy() for k, v in d.items()}
        idx = np.asarray(runs, dtype=np.int64) if not isinstance(runs, range) else slice(runs.start, runs.stop)
        return {k: np.array(v[idx]) for k, v in d.items()}

    def values_for(self, path: str, value: float) -> Iterator[tuple[FieldRef, float]]:
        """The (field, value) writes of one axis value (links included, relative applied).

        Parameters
        ----------
        path : str
            The axis (a key of :attr:`axes`).
        value : float
            One value of that axis (a factor of the base value for a ``relative`` axis).
        """
        axis = self.axes[path]
        refs = self.refs[path]
        if not axis.relative:  # the common case: no base values needed (a sweep asks per run)
            for ref in refs:
                yield ref, value
            return
        base = self.base.model_dump()
        cls = self.model_class
        factor = value / refs[0].base_value(base, cls)
        for ref in refs:
            yield ref, factor * ref.base_value(base, cls)

    def scenario_data(self, values: Mapping[str, float]) -> dict[str, Any]:
        """Scenario dump of the base with the given axis values written in."""
        data = self.base.model_dump()
        for path, value in values.items():
            for ref, v in self.values_for(path, float(value)):
                if ref.section == "controller" and ref.key == "gains" and data["controller"].get("gains") is None:
                    # a gain axis over a base that leaves the gains to the model: start from its defaults
                    data["controller"]["gains"] = list(self.model_class.pd_default_gains)
                ref.set(data, v)
        # a base whose step was chosen for its rate leaves dt out of the dump: each run's rate chooses its own
        return data

    def scenario(self, run: int) -> Scenario:
        """The complete :class:`~appell.scenario.Scenario` of one run (for checks and replays)."""
        if not 0 <= run < self.n_runs:
            raise IndexError(f"run {run} is outside 0..{self.n_runs - 1}")
        d = self._design
        return Scenario.model_validate(self.scenario_data({p: d[p][run] for p in self.axes}))

    def check_design(self, source: str = "sweep") -> None:
        """Validate the scenarios at the extremes of every axis (each alone, then all at once).

        Raises
        ------
        ScenarioError
            Naming the axis and the scenario field that an extreme value makes invalid.
        """
        d = self._design
        if self.n_runs == 0:  # pragma: no cover - excluded by validation
            raise ScenarioError(f"{source}: the sweep has no runs")
        lo = {p: float(np.min(v)) for p, v in d.items()}
        hi = {p: float(np.max(v)) for p, v in d.items()}
        trials: list[tuple[str, dict[str, float]]] = []
        for p in self.axes:
            trials += [(f"axes.{p}", {p: lo[p]}), (f"axes.{p}", {p: hi[p]})]
        for p, axis in self.axes.items():
            # solver axes: every value, since t_final must be a whole number of steps dt
            if any(ref.section in ("solver", "sampling") for ref in self.refs[p]) and not axis.is_random:
                trials += [(f"axes.{p}", {p: float(v)}) for v in np.unique(d[p])[:10_000]]
        if len(self.axes) > 1:
            trials += [("axes", lo), ("axes", hi)]
        for loc, values in trials:
            try:
                Scenario.model_validate(self.scenario_data(values))
            except ValidationError as exc:
                where = format_validation_error(exc, "scenario").removeprefix("scenario: ")
                shown = ", ".join(f"{k} = {v:g}" for k, v in values.items())
                raise ScenarioError(f"{source}: {loc}: {shown} makes the run invalid: {where}") from None
        self._check_parameter_sets(source)
        self._check_chunk_memory(source)

    def _check_parameter_sets(self, source: str, limit: int = 2_000_000) -> None:
        """Every distinct model parameter set of the design must be valid as a whole.

        The extremes of each axis can be valid while a combination is not (e.g. random
        inertias violating the triangle inequality); this finds it before any run starts.
        """
        paths = [p for p in self.axes if any(ref.section == "model" for ref in self.refs[p])]
        if not paths or self.n_runs > limit:
            return
        cls = self.model_class
        base = self.base.model_dump()
        d = self._design
        names = [p.name for p in cls.parameters]
        columns = {n: np.full(self.n_runs, float(cls.parameter(n).default)) for n in names}
        for n, v in self.base.model.params().items():
            columns[n][:] = float(v)
        for path in paths:
            axis, refs = self.axes[path], self.refs[path]
            for ref in refs:
                if ref.section != "model":
                    continue
                if axis.relative:
                    columns[ref.key] = d[path] / refs[0].base_value(base, cls) * ref.base_value(base, cls)
                else:
                    columns[ref.key] = d[path]
        table = np.column_stack([columns[n] for n in names])
        unique, first = np.unique(table, axis=0, return_index=True)
        for row, run in zip(unique, first):
            try:
                cls(**dict(zip(names, map(float, row))))
            except AppellError as exc:
                swept = ", ".join(f"{n} = {v:g}" for n, v in zip(names, row) if f"model.{n}" in self._model_paths())
                raise ScenarioError(
                    f"{source}: axes: run {int(run)} ({swept}) has an invalid parameter set: {str(exc).rstrip('.')}"
                ) from None

    def _check_chunk_memory(self, source: str) -> None:
        """Refuse chunks whose trajectories (kept for the settling time) would not fit the memory budget."""
        if not self.needs_trajectories:
            return
        cls = self.model_class
        t_final = self.base.solver.t_final
        dt = self.base.solver.dt
        for path, refs in self.refs.items():
            for ref in refs:
                if ref.canonical == "solver.t_final":
                    t_final = max(t_final, float(np.max(self._design[path])))
                if ref.canonical == "solver.dt":
                    dt = min(dt, float(np.min(self._design[path])))
        # a component's columns (the friction report) read every saved step of the run ([solver] save_every)
        spacing = dt * self.base.solver.save_every if self.component_columns else SETTLE_DT
        samples = t_final / max(dt, min(spacing, SETTLE_DT)) + 2
        runs = min(self.chunk_size, self.n_runs)
        need = runs * samples * (len(cls.state_names) + len(cls.input_names) + 1) * 8.0
        try:
            check_memory(
                f"one chunk ({runs} runs of {samples:.3g} samples each, for the settling time, actuator use "
                "and friction report)",
                need,
                "use a smaller chunk_size or a shorter t_final",
            )
        except AppellError as exc:
            raise ScenarioError(f"{source}: chunk_size: {str(exc).rstrip('.')}") from None

    def _model_paths(self) -> set[str]:
        return {ref.canonical for refs in self.refs.values() for ref in refs if ref.section == "model"}

    # ------------------------------------------------------------------ identity
    def identity(self) -> dict[str, Any]:
        """Everything that determines the runs and their results (hashed by :meth:`spec_hash`)."""
        return {
            "kind": self.kind,
            "base": self.base.model_dump(mode="json", exclude={"output", "description"}),
            "axes": {p: a.model_dump(mode="json") for p, a in self.axes.items()},
            "samples": self.samples,
            "seed": self.seed,
            "metrics": list(self.metric_columns),
            "settle_band_deg": self.settle_band_deg,
        }

    def spec_hash(self) -> str:
        """SHA-256 of :meth:`identity` (names, descriptions and chunking do not enter)."""
        text = json.dumps(self.identity(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()

    def with_overrides(self, **changes: Any) -> SweepSpec:
        """A copy with some top-level fields replaced (validated again)."""
        data = {k: getattr(self, k) for k in type(self).model_fields}
        data.update(changes)
        try:
            spec = type(self).model_validate(data)
        except ValidationError as exc:
            raise ScenarioError(_format(exc, self.name)) from None
        if "chunk_size" in changes:
            spec._check_chunk_memory(self.name)
        return spec


def _format(exc: ValidationError, source: str) -> str:
    err = exc.errors()[0]
    inner = (err.get("ctx") or {}).get("error")
    if isinstance(inner, _KeyedError):
        return f"{source}: {inner.loc}: {inner.msg}{more_errors(exc)}"
    return format_validation_error(exc, source)


def shipped_sweeps() -> dict[str, Path]:
    """Sweep files shipped with the package, by name.

    Those of ``appell/sweeps/`` and of every paper package's ``sweeps/`` folder
    (:func:`appell.registry.shipped_files`).
    """
    from appell.registry import shipped_files

    return shipped_files("sweeps")


def _resolve_base(value: Any, root: Path, source: str) -> Any:
    if not isinstance(value, str):
        return value
    candidate = Path(value)
    if not candidate.is_absolute() and (root / candidate).exists():
        candidate = root / candidate
    try:
        return load_scenario(candidate if candidate.exists() else value)
    except ScenarioError as exc:
        raise ScenarioError(f"{source}: base: {exc}") from None


def spec_from_dict(data: Mapping[str, Any], source: str = "sweep", root: Path | None = None) -> SweepSpec:
    """Validate a parsed sweep (TOML tables as dicts); ``base`` may be a name or path.

    Parameters
    ----------
    data : mapping
        The sweep's tables (``base``, ``axes``, ...), as read from TOML.
    source : str
        Where they come from, for the messages (a file name).
    root : Path, optional
        Folder against which a relative ``base`` path is resolved (default: the working folder).

    Raises
    ------
    ScenarioError
        One line naming the source, the key and the problem.
    """
    data = dict(data)
    if "base" in data:
        data["base"] = _resolve_base(data["base"], root or Path.cwd(), source)
    try:
        spec = SweepSpec.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(_format(exc, source)) from None
    spec.check_design(source)
    return spec


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate a sweep file (or a shipped name such as ``stability-map``).

    Parameters
    ----------
    path : str or Path
        TOML file; a relative ``base = "file.toml"`` is looked up next to it first.

    Returns
    -------
    SweepSpec

    Raises
    ------
    ScenarioError
        One-line message naming the file, the key and the problem (unknown axis, empty
        range, negative sample count, invalid base scenario, ...).
    """
    p = resolve_input_file(path, shipped_sweeps(), "sweep")
    data = read_toml(p)
    data.setdefault("name", re.sub(r"[^A-Za-z0-9_.-]", "-", p.stem) or "sweep")
    return spec_from_dict(data, str(p), p.parent)
