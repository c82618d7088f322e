"""Components a model declares (issue #23, item 3): the contact and the motors, never probed by name."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any, ClassVar

import pytest

from appell.models.components import (
    TYRE_METRICS,
    Motors,
    NoSlip,
    TyreContact,
    components_of,
    contact_of,
    motors_of,
)
from appell.models.tyre import LinearTyre, MagicFormulaTyre
from appell.models.tyre_unicycle import (
    LaggedMagicFormulaTyreUnicycle,
    LaggedTyreUnicycle,
    MagicFormulaTyreUnicycle,
    TyreUnicycle,
    tyre_model_class,
)
from appell.models.unicycle import Unicycle
from appell.sweep.spec import metric_groups, resolve_path, section_fields, simulate_metrics

SRC = Path(__file__).resolve().parents[2] / "src" / "appell"
#: The generic layers: they learn what a model has from its declared components only.
GENERIC = [SRC / "report.py"] + [
    p for d in ("scenario", "cli", "sweep", "analysis", "viz") for p in sorted((SRC / d).rglob("*.py"))
]
#: What a generic layer must not do to find tyre (or other contact) support: probe the model
#: for attribute names, test its class, or import the tyre model to compare with.
PROBES = [
    r"(has|get)attr\([^)]*[\"'](tyre\w*|friction\w*|slip\w*|no_slip\w*|lagged)[\"']",
    # on the model (a declared component's own method of the same name is what to call)
    r"(?<!contact)(?<!component)\.(tyre_class|tyre_variant|friction_report|no_slip_model|slip_flags|lagged)\b",
    r"isinstance\([^)]*Tyre",
    r"[\"']tyre[\"']\s*(in|==|!=)|(==|!=)\s*[\"']tyre[\"']",
    r"\"tyre\"\s*:",
]
#: Analysis modules about the tyre model itself (they build it by name, they do not probe).
TYRE_SPECIFIC = {SRC / "analysis" / "stiff_limit.py"}


@pytest.mark.parametrize("path", GENERIC, ids=lambda p: str(p.relative_to(SRC)))
def test_generic_layers_do_not_probe_for_tyre_support(path):
    text = path.read_text()
    found = [m.group(0) for pattern in PROBES for m in re.finditer(pattern, text)]
    assert not found, f"{path.relative_to(SRC)} probes a model by name: {found}; ask appell.models.components"
    if path not in TYRE_SPECIFIC:
        assert not re.search(r"appell\.models\.tyre_unicycle import", text), path


def test_the_probe_patterns_catch_the_old_code():
    # the shapes the generic layers used before the components (so the guard can fail)
    old = [
        'hasattr(model_cls, "tyre_class") and hasattr(model_cls, "friction_report")',
        'getattr(cls, "tyre_variant", None)',
        'getattr(model, "no_slip_model", None)',
        'flags_of = getattr(model, "slip_flags", None)',
        'if self.section == "tyre":',
        '"tyre": TYRE_METRICS if _is_tyre_model(model_cls) else (),',
        "model_cls.tyre_class()",
    ]
    for line in old:
        assert any(re.search(p, line) for p in PROBES), line


@pytest.mark.parametrize(
    ("cls", "law", "lagged"),
    [
        (TyreUnicycle, LinearTyre, False),
        (MagicFormulaTyreUnicycle, MagicFormulaTyre, False),
        (LaggedTyreUnicycle, LinearTyre, True),
        (LaggedMagicFormulaTyreUnicycle, MagicFormulaTyre, True),
    ],
)
def test_each_tyre_model_declares_the_contact_it_is_derived_for(cls, law, lagged):
    contact = contact_of(cls)
    assert isinstance(contact, TyreContact)
    assert (contact.law_class, contact.lagged) == (law, lagged) == (cls.tyre_class, cls.lagged)
    assert contact.section == "tyre" and contact.columns == TYRE_METRICS and contact.can_slide
    assert contact.section_fields() == law.field_names()
    tyre = law(relaxation_length=0.1) if lagged else law()
    assert contact.tyre_models is not None and contact.tyre_models(tyre) is cls is tyre_model_class(tyre)
    # the sweep reads the law's fields and columns from the component
    assert section_fields(cls)["tyre"] == law.field_names()
    assert not set(law.field_names()) & set(section_fields(cls)["model"])
    assert set(TYRE_METRICS) <= set(simulate_metrics(cls))
    assert metric_groups(cls)["tyre"] == TYRE_METRICS


def test_the_unicycle_rolls_without_slipping_and_offers_the_tyre_variants():
    contact, motors = components_of(Unicycle)[:2]
    assert isinstance(contact, NoSlip) and contact.section == "tyre" and not contact.can_slide
    assert contact.tyre_models is not None and contact.tyre_models(MagicFormulaTyre()) is MagicFormulaTyreUnicycle
    assert motors == Motors(("M_w", "M_b", "M_s"), {"M_b": "alpha", "M_s": "beta"}, {"M_w": ("phi", "gamma")})
    # the wheel motor sits between the wheel and the body: its shaft turns at phi' - gamma'
    assert motors.shaft_coordinates("M_w") == ("phi", "gamma") and motors.shaft_coordinates("M_b") == ("alpha", None)
    assert "tyre" not in section_fields(Unicycle)
    assert not set(TYRE_METRICS) & set(simulate_metrics(Unicycle))


class _LooksLikeATyreModel(Unicycle):
    """Has the attributes the old probes looked for, but declares no tyre contact."""

    name = "looks_like_a_tyre_model"
    tyre_class: ClassVar[Any] = LinearTyre
    lagged: ClassVar[bool] = False
    components: ClassVar[tuple[Any, ...]] = (NoSlip(),)

    def friction_report(self, *args: Any, **kwargs: Any) -> dict[str, float]:  # pragma: no cover - never called
        raise AssertionError("a generic layer probed friction_report")


def test_a_model_is_what_it_declares_not_what_its_attributes_are_named():
    cls = _LooksLikeATyreModel
    assert contact_of(cls) == NoSlip() and contact_of(cls).section is None
    assert "tyre" not in section_fields(cls)  # the old probe found tyre_class and friction_report
    assert not set(TYRE_METRICS) & set(simulate_metrics(cls))
    assert "tyre" not in metric_groups(cls)
    assert set(LinearTyre.field_names()) & set(section_fields(cls)["model"]) == set()  # not its parameters
    with pytest.raises(ValueError, match="no numeric section 'tyre'"):
        resolve_path("tyre.mu", cls)


def test_a_model_without_declarations_gets_no_slip_and_its_inputs_as_motors():
    from appell.models.registry import model_class

    whipple = model_class("whipple")
    assert contact_of(whipple) == NoSlip() and contact_of(whipple).section is None
    assert motors_of(whipple) == Motors(tuple(whipple.input_names), {})


def test_a_tyre_section_on_a_model_without_tyre_variants_is_refused_from_its_contact():
    from pydantic import ValidationError

    from appell.scenario import Scenario, format_validation_error

    with pytest.raises(ValidationError) as err:
        Scenario.model_validate({"model": {"name": "rolling_disc"}, "tyre": {}})
    assert format_validation_error(err.value, "f.toml") == (
        "f.toml: tyre: rolling_disc has no tyre-contact variant (its contact is NoSlip); "
        'a [tyre] section needs a model that has one, such as name = "unicycle"'
    )


def test_a_friction_report_of_a_no_slip_model_is_refused_by_its_contact():
    from appell.errors import InvalidInputError
    from appell.scenario import tyre_summary

    with pytest.raises(InvalidInputError, match=r"unicycle has no tyre contact \(its contact is NoSlip\)"):
        tyre_summary(Unicycle(), None)


_VARIANTS = (TyreUnicycle, MagicFormulaTyreUnicycle, LaggedTyreUnicycle, LaggedMagicFormulaTyreUnicycle)
#: the steps of a model's derivation, numerics and kernel that a contact must not need overridden
_STEPS = {"build", "derive", "symbolic", "numeric_code", "rhs_kernel_source", "rhs_kernel_variant", "jacobian"}


def _private_methods(*classes: type) -> set[str]:
    return {n for k in classes for n in vars(k) if n.startswith("_") and not (n.startswith("__") and n.endswith("__"))}


@pytest.mark.parametrize("cls", _VARIANTS, ids=lambda c: c.name)
def test_a_tyre_unicycle_is_the_unicycle_with_a_tyre_component_and_only_declares(cls):
    import inspect

    from appell.models.base import Model
    from appell.models.tyre_model import TyreContactModel

    assert issubclass(cls, Unicycle)
    own = vars(cls)
    # its body: declarations only (components, parameters, names, units), no method of any kind
    methods = [
        n for n, v in own.items() if inspect.isfunction(v) or isinstance(v, (classmethod, staticmethod, property))
    ]
    assert methods == []
    assert not set(own) & (_private_methods(Model, Unicycle) | _STEPS)
    # the tyre-model face it shares overrides no private method and no step of the derivation either
    assert not set(vars(TyreContactModel)) & (_private_methods(Model, Unicycle) | _STEPS)
    # every class between it and Model that defines a step is the unicycle or Model itself
    for step in _STEPS | {"_assemble", "_residual", "_generate", "_extras", "_source_files"}:
        owner = next(k for k in cls.__mro__ if step in vars(k))
        assert owner in (Unicycle, Model), (step, owner)
    contact = contact_of(cls)
    assert (cls.tyre_class, cls.lagged) == (contact.law_class, contact.lagged)
    assert cls.state_names == (*Unicycle.state_names, "v_sx", "v_sy", *contact.added_states())


def test_the_contact_gives_the_derivation_its_slip_speeds_and_the_unicycle_its_constraints():
    from appell.mechanics.numeric import state_layout

    tyre = TyreUnicycle.symbolic()
    plain = Unicycle.symbolic()
    # the same bodies: the tyre's sigma are the unicycle's and the contact's two slip speeds
    assert [s.name for s in tyre.sigma] == [*(s.name for s in plain.sigma), "v_sx", "v_sy"]
    assert tyre.mass_matrix.shape == (8, 8) and plain.mass_matrix.shape == (6, 6)
    # the contact's closing step ran: the law's symbols are in the forcing, the placeholders are gone
    names = {s.name for s in tyre.forcing.free_symbols}
    assert {"cornering_stiffness", "low_speed"} <= names and not names & {"F_x_c", "F_y_c", "M_roll_c", "N_c"}
    assert state_layout(Unicycle.state_names, Unicycle.sigma_names) is None
    lag = LaggedTyreUnicycle.symbolic()
    assert [s.name for s in lag.state][-2:] == ["kappa_lag", "s_y_lag"] and lag.qdot.shape == (10, 1)


def test_a_tyre_unicycle_sweeps_its_own_linearization_not_the_no_slip_modes():
    """Analysis computes the unicycle's pitch and tilt columns for the no-slip states only.

    A tyre variant extends the unicycle, so it declares the generic columns (its 16 states'
    eigenvalues) instead of inheriting the unicycle's mode columns.
    """
    import numpy as np

    from appell.analysis.metrics import linear_metrics

    model = TyreUnicycle()
    cols = linear_metrics(model, [3.0])
    assert set(cols) == {"open_max_re", "n_unstable", "closed_max_re"}
    A, _ = model.linearize(speed=3.0)
    assert A.shape == (16, 16)
    assert cols["open_max_re"][0] == pytest.approx(np.max(np.linalg.eigvals(A).real), rel=1e-9)
