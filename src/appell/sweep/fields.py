"""Axis paths: the numeric scenario fields a sweep axis may address, and reading and writing them."""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from appell.models.base import Model
from appell.models.components import COMPONENT_SECTIONS, components_of, contact_of
from appell.scenario import initial_states

__all__ = ["FieldRef", "resolve_path", "section_fields"]

_SOLVER_FIELDS = ("dt", "t_final", "rtol", "atol")
_PATH = re.compile(r"^([a-z_]+)\.([A-Za-z_][A-Za-z0-9_]*)(?:\[(\d+)\])?$")


def _component_fields(model_cls: type[Model]) -> dict[str, tuple[str, ...]]:
    """The numeric keys of each declared component's scenario section (its sweep axes), by section."""
    out: dict[str, tuple[str, ...]] = {}
    for component in components_of(model_cls):
        fields = component.section_fields()
        if component.section is not None and fields:
            out[component.section] = fields
    return out


def section_fields(model_cls: type[Model]) -> dict[str, tuple[str, ...]]:
    """The numeric scenario fields an axis may address, by section, for ``model_cls``.

    A component's fields are in its own section (a tyre law's in ``tyre``, the ``[tyre]``
    section), not in ``model``.
    """
    owned = _component_fields(model_cls)
    taken = {key for keys in owned.values() for key in keys}
    fields = {
        "model": tuple(p.name for p in model_cls.parameters if p.name not in taken),
        "operating_point": tuple(p.name for p in model_cls.operating_point_parameters),
        "initial": initial_states(model_cls)
        + tuple(f"{a}_deg" for a in initial_states(model_cls) if a in model_cls.angle_states),
        "solver": _SOLVER_FIELDS,
        "limits": (("fall_angle_deg",) if model_cls.fall is not None else ()) + ("torque_Nm", "flywheel_rate"),
        "sampling": ("rate_hz", "delay_samples"),
    }
    fields.update(owned)
    return fields


@dataclass(frozen=True)
class FieldRef:
    """A numeric scenario field addressed by an axis path.

    Attributes
    ----------
    section, key : str
        Scenario section and field (``"controller"``, ``"gains"``).
    index : int or None
        Element of ``controller.gains``.
    """

    section: str
    key: str
    index: int | None = None

    @property
    def quantity(self) -> str:
        """The physical quantity written, whatever the unit: ``initial.<angle>`` for ``initial.<angle>_deg``."""
        if self.section == "initial":
            return f"initial.{self.key.removesuffix('_deg')}"
        return self.canonical

    @property
    def canonical(self) -> str:
        """``section.key`` or ``controller.gains[i]``."""
        return f"{self.section}.{self.key}" + (f"[{self.index}]" if self.index is not None else "")

    def get(self, data: Mapping[str, Any]) -> float | None:
        """The field's value in a scenario dump (``None`` when unset)."""
        value: Any = (data[self.section] or {}).get(self.key)
        if self.index is not None:
            value = value[self.index]
        return None if value is None else float(value)

    def set(self, data: dict[str, Any], value: float) -> None:
        """Write ``value`` into a scenario dump (clearing the other unit of an angle).

        Parameters
        ----------
        data : dict
            A scenario as ``Scenario.model_dump()`` gives it (written in place).
        value : float
            The field's new value, in the unit the path names.
        """
        if self.section in COMPONENT_SECTIONS:  # a plain table: write a copy, the base dump stays as it was
            data[self.section] = {**(data.get(self.section) or {}), self.key: value}
            return
        if self.section == "sampling":  # a base without [sampling] gains one; a delay is a whole number
            data["sampling"] = {**(data.get("sampling") or {})}
            whole = self.key == "delay_samples" and float(value).is_integer()
            data["sampling"][self.key] = int(value) if whole else value
            return
        section = data[self.section]
        if self.index is not None:
            gains = list(section[self.key])
            gains[self.index] = value
            section[self.key] = gains
            return
        section[self.key] = value
        if self.section == "initial":  # the axis overrides the base angle in either unit
            other = self.key.removesuffix("_deg") if self.key.endswith("_deg") else f"{self.key}_deg"
            section.pop(other, None)

    def base_value(self, data: Mapping[str, Any], model_cls: type[Model]) -> float:
        """The value in the base scenario, with the model's default for unset fields.

        Parameters
        ----------
        data : mapping
            The base scenario as ``Scenario.model_dump()`` gives it.
        model_cls : type[Model]
            Its model class (the defaults of unset fields).
        """
        value = self.get(data)
        if value is not None:
            return value
        if self.section == "model":
            return float(model_cls.parameter(self.key).default)
        if self.section in COMPONENT_SECTIONS:  # the component's own default (a tyre law's stiffnesses)
            return contact_of(model_cls).section_default(self.key)
        if self.section == "operating_point":
            declared = {p.name: p for p in model_cls.operating_point_parameters}
            return float(declared[self.key].default)
        if self.section == "controller" and self.index is not None:
            return float(model_cls.pd_default_gains[self.index])
        if self.section == "initial":
            name = self.key.removesuffix("_deg")
            other = data["initial"].get(name if self.key.endswith("_deg") else f"{name}_deg")
            if other is None:
                return 0.0
            return math.degrees(other) if self.key.endswith("_deg") else math.radians(other)
        if self.section == "limits" and model_cls.fall is not None:
            return math.degrees(model_cls.fall.limit)
        return 0.0


def _examples(model_cls: type[Model]) -> str:
    fields = section_fields(model_cls)
    ex = [f"{sec}.{names[0]}" for sec, names in fields.items() if names]
    if model_cls.gain_names():
        ex.append(f"controller.{model_cls.gain_names()[0]}")
    return "e.g. " + ", ".join(ex)


def resolve_path(path: str, model_cls: type[Model]) -> FieldRef:
    """The scenario field named by an axis path, for a scenario of ``model_cls``.

    Parameters
    ----------
    path : str
        The axis path: ``"model.<parameter>"``, ``"initial.<state>_deg"``,
        ``"controller.<gain>"`` or ``"controller.gains[2]"``.
    model_cls : type[Model]
        The model class of the sweep's scenarios.

    Raises
    ------
    ValueError
        If the path does not name a numeric scenario field of that model.
    """
    m = _PATH.match(path.strip())
    if m is None:
        raise ValueError(f"unknown axis (write section.field, {_examples(model_cls)})")
    section, key, index = m.group(1), m.group(2), m.group(3)
    gains = model_cls.gain_names()
    if section == "controller":
        if key in gains and index is None:
            return FieldRef("controller", "gains", gains.index(key))
        if key == "gains" and index is not None and gains:
            i = int(index)
            if not 0 <= i < len(gains):
                raise ValueError(f"unknown axis: controller.gains has indices 0..{len(gains) - 1}")
            return FieldRef("controller", "gains", i)
        if not gains:
            raise ValueError(f"unknown axis: {model_cls.name} declares no PD gains")
        raise ValueError(f"unknown axis: controller fields are gains[0..{len(gains) - 1}] or " + ", ".join(gains))
    all_fields = section_fields(model_cls)
    fields = all_fields.get(section)
    if fields is None:
        hint = (
            f" ({section} axes need a base scenario with a [{section}] section)"
            if section in COMPONENT_SECTIONS
            else ""
        )
        raise ValueError(
            f"unknown axis: no numeric section {section!r} (sections: controller, {', '.join(all_fields)}){hint}"
        )
    if key not in fields or index is not None:
        for owner, keys in _component_fields(model_cls).items():
            if section == "model" and key in keys:
                raise ValueError(f"unknown axis: {key} is a {owner} field; sweep it as {owner}.{key}")
        raise ValueError(f"unknown axis: {section} has the numeric fields {', '.join(fields) or 'none'}")
    return FieldRef(section, key)
