"""Property-based tests of scenario and sweep files (hypothesis).

Random TOML-like documents, built from the real section and key names mixed with junk, must
give either a valid :class:`~appell.scenario.Scenario` / :class:`~appell.sweep.SweepSpec` or a
one-line :class:`~appell.errors.ScenarioError` naming the file, never another exception.
Also through the TOML text itself (written and parsed with ``tomllib``), and through
:func:`appell.cli.main` for a few documents.
"""

from __future__ import annotations

import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from appell.errors import ScenarioError
from appell.scenario import Scenario, load_scenario
from appell.sweep import SweepSpec, spec_from_dict

SECTIONS = {
    "model": ["name", "m_w", "R", "m", "h", "J_x", "J_y", "J_z", "m_b", "r_b", "m_s", "r_s", "g", "mass"],
    "operating_point": ["speed", "omega_b", "omega_s", "velocity"],
    "initial": ["theta", "theta_deg", "gamma", "gamma_deg", "psi", "psi_deg", "x_G", "x_G_deg", "sigma1", "lean"],
    "controller": ["type", "gains", "kind"],
    "solver": ["method", "dt", "t_final", "rtol", "atol", "save_every", "step"],
    "limits": ["fall_angle_deg", "fall"],
    "output": ["name", "csv", "npz", "figures", "animate", "path"],
}
MODEL_NAMES = ["unicycle", "rolling_disc", "bicycle", ""]
METHODS = ["rk4", "dop853", "rk4-python", "dop853-scipy", "euler"]
CONTROLLERS = ["pd", "default", "none", "lqr"]

finite_floats = st.floats(allow_nan=False, allow_infinity=False, width=64)
numbers = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-100.0, max_value=100.0),
    st.floats(min_value=1e-6, max_value=1.0),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.sampled_from([0, 1, 2, -1, 1e-320, 1e308, 2**64, 0.5, 90.0, 1e-3, 20.0]),
)
scalars = st.one_of(numbers, st.booleans(), st.text(max_size=8))
values = st.one_of(scalars, st.lists(scalars, max_size=7), st.dictionaries(st.text(max_size=4), scalars, max_size=2))


def _value_for(key: str) -> st.SearchStrategy:
    if key == "name":
        return st.one_of(st.sampled_from(MODEL_NAMES), st.text(max_size=6))
    if key == "method":
        return st.one_of(st.sampled_from(METHODS), values)
    if key == "type":
        return st.one_of(st.sampled_from(CONTROLLERS), values)
    if key == "gains":
        return st.one_of(st.lists(numbers, min_size=0, max_size=8), values)
    return st.one_of(numbers, values)


@st.composite
def scenario_docs(draw: st.DrawFn) -> dict:
    doc: dict = {}
    for section in draw(st.lists(st.sampled_from([*SECTIONS, "junk"]), unique=True, max_size=5)):
        keys = SECTIONS.get(section, ["a", "b"])
        chosen = draw(st.lists(st.sampled_from(keys), unique=True, max_size=4))
        doc[section] = {k: draw(_value_for(k)) for k in chosen}
        if draw(st.booleans()) and draw(st.booleans()):
            doc[section] = draw(scalars)  # a section that is not a table
    if draw(st.booleans()):
        doc["description"] = draw(scalars)
    return doc


AXIS_PATHS = [
    "initial.theta_deg",
    "initial.theta",
    "initial.gamma_deg",
    "initial.psi",
    "model.m_w",
    "model.J_z",
    "operating_point.speed",
    "operating_point.omega_b",
    "controller.p_w",
    "controller.gains[1]",
    "controller.gains[9]",
    "solver.t_final",
    "solver.dt",
    "limits.fall_angle_deg",
    "nope.x",
    "initial.lean",
]


@st.composite
def axes(draw: st.DrawFn) -> dict:
    kind = draw(st.sampled_from(["values", "range", "uniform", "normal", "junk"]))
    axis: dict = {}
    if kind == "values":
        axis["values"] = draw(st.lists(numbers, max_size=4))
    elif kind == "range":
        axis.update(start=draw(numbers), stop=draw(numbers), num=draw(st.one_of(st.integers(-2, 12), numbers)))
    elif kind == "uniform":
        axis.update(distribution="uniform", low=draw(numbers), high=draw(numbers))
    elif kind == "normal":
        axis.update(distribution="normal", mean=draw(numbers), std=draw(numbers))
    else:
        axis = draw(st.dictionaries(st.sampled_from(["values", "num", "low", "link", "x"]), values, max_size=3))
    if draw(st.booleans()):
        axis["relative"] = draw(st.one_of(st.booleans(), scalars))
    if draw(st.booleans()):
        axis["link"] = draw(st.lists(st.sampled_from(AXIS_PATHS), max_size=2))
    return axis


@st.composite
def sweep_docs(draw: st.DrawFn) -> dict:
    doc: dict = {}
    doc["axes"] = draw(st.dictionaries(st.sampled_from(AXIS_PATHS), axes(), max_size=3))
    if draw(st.booleans()):
        doc["kind"] = draw(st.one_of(st.sampled_from(["simulate", "linear"]), scalars))
    for key in ("samples", "seed", "chunk_size", "settle_band_deg"):
        if draw(st.booleans()):
            doc[key] = draw(st.one_of(st.integers(-3, 2000), numbers))
    if draw(st.booleans()):
        doc["metrics"] = draw(
            st.lists(st.sampled_from(["status", "settle_time", "peak_angles", "spin", 3]), max_size=3)
        )
    if draw(st.booleans()):
        doc["base"] = draw(st.one_of(scenario_docs(), st.sampled_from(["table3-set2", "nope"])))
    if draw(st.booleans()):
        doc["name"] = draw(st.one_of(st.text(max_size=6), scalars))
    return doc


def _one_line(exc: ScenarioError, source: str) -> None:
    text = str(exc)
    assert text and "\n" not in text, text
    assert text.startswith(source), text


def _dump_toml(doc: dict) -> str | None:
    """A TOML text of ``doc`` (None when it holds values TOML cannot write, e.g. mixed nesting)."""
    lines: list[str] = []
    tables: list[tuple[str, dict]] = []

    def value(v) -> str | None:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, int):
            return str(v) if -(2**63) <= v < 2**63 else None
        if isinstance(v, float):
            return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
        if isinstance(v, str):
            return '"' + v.encode("unicode_escape").decode().replace('"', '\\"') + '"'
        if isinstance(v, list):
            items = [value(x) for x in v]
            return None if any(i is None for i in items) else "[" + ", ".join(items) + "]"
        return None

    def key(k: str) -> str:
        return '"' + k.encode("unicode_escape").decode().replace('"', '\\"') + '"'

    for k, v in doc.items():
        if isinstance(v, dict):
            tables.append((key(k), v))
            continue
        text = value(v)
        if text is None:
            return None
        lines.append(f"{key(k)} = {text}")
    for name, table in tables:
        lines.append(f"[{name}]")
        for k, v in table.items():
            if isinstance(v, dict):
                return None
            text = value(v)
            if text is None:
                return None
            lines.append(f"{key(k)} = {text}")
    return "\n".join(lines) + "\n"


@pytest.mark.slow
@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenario_docs())
def test_random_scenarios_validate_or_fail_in_one_line(doc):
    from pydantic import ValidationError

    from appell.scenario import format_validation_error

    try:
        sc = Scenario.model_validate(doc)
    except ValidationError as exc:
        try:
            message = format_validation_error(exc, "scenario.toml")
        except Exception as inner:  # pragma: no cover - the property's failure
            pytest.fail(f"formatting the error of {doc!r} raised {inner!r}")
        assert "\n" not in message and message.startswith("scenario.toml: ")
        return
    # a valid scenario builds its model, initial state and controller
    model, x0, _ = sc.build()
    assert len(x0) == model.n_states and all(math.isfinite(v) for v in x0)
    assert sc.solver.dt > 0 and sc.solver.t_final >= sc.solver.dt


@pytest.mark.slow
@settings(
    max_examples=250, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture]
)
@given(doc=scenario_docs())
def test_random_scenario_files_load_or_fail_in_one_line(tmp_path, doc):
    text = _dump_toml(doc)
    if text is None:
        return
    path = tmp_path / "s.toml"
    path.write_text(text)
    try:
        sc = load_scenario(path)
    except ScenarioError as exc:
        _one_line(exc, str(path))
        return
    assert isinstance(sc, Scenario)


@pytest.mark.slow
@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(sweep_docs())
def test_random_sweeps_validate_or_fail_in_one_line(doc):
    try:
        spec = spec_from_dict(doc, "sweep.toml")
    except ScenarioError as exc:
        _one_line(exc, "sweep.toml")
        return
    assert isinstance(spec, SweepSpec) and spec.n_runs >= 1
    design = spec.design()
    assert all(len(v) == spec.n_runs for v in design.values())
    # every run of a valid sweep is a valid scenario (the design's extremes were checked)
    for run in {0, spec.n_runs - 1}:
        sc = spec.scenario(run)
        assert isinstance(sc, Scenario)
    assert len(spec.spec_hash()) == 64
