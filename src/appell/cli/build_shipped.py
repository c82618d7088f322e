"""Write the shipped derivations: ``python -m appell.cli.build_shipped``.

Derives, in a fresh temporary cache, every built-in model (its symbolic result and its
generated numeric source), the PD and actuator-rate laws of each, the laws that the
shipped scenarios bind and the sensor layouts of their estimators, then
writes them to ``appell/mechanics/shipped/`` under their portable keys
(:mod:`appell.mechanics.shipped`). Run it after editing a model or the engine:
``tests/mechanics/test_shipped.py`` fails while a built-in model's sources have no shipped
derivation.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Any

__all__ = ["build_shipped", "main"]


def build_shipped(directory: Path | None = None) -> Path:
    """Derive the built-in models, the shipped scenarios' laws and sensor layouts; write them; the manifest's path.

    Parameters
    ----------
    directory : Path, optional
        Where to write (default :data:`appell.mechanics.shipped.SHIPPED_DIR`).
    """
    from appell.codegen.emit import power_source
    from appell.control import symbolic
    from appell.control.limits import motor_rate_bounds_source, motor_rates_source
    from appell.control.pd import PD
    from appell.control.symbolic import law_shipped_key, laws_made
    from appell.mechanics import shipped
    from appell.models.parts.derivation import shipped_key
    from appell.models.registry import _BUILTIN, model_class
    from appell.scenario import load_scenario
    from appell.scenario.files import shipped_scenarios
    from appell.sensors import symbolic as sensor_sources
    from appell.sensors.symbolic import sensors_made, sensors_shipped_key
    from appell.simulate.jit.module import power_shipped_key

    entries: dict[tuple[str, str], tuple[Any, str]] = {}
    previous = {name: os.environ.get(name) for name in ("APPELL_CACHE_DIR", "APPELL_NO_SHIPPED")}
    # only the laws the build itself makes (a process that made others before, e.g. a test run, keeps them)
    made_before = dict(symbolic._by_identity)
    symbolic._by_identity.clear()
    sensors_before = dict(sensor_sources._by_identity)
    sensor_sources._by_identity.clear()
    sensor_sources._memo.clear()
    with tempfile.TemporaryDirectory(prefix="appell-build-shipped-") as fresh:
        os.environ["APPELL_CACHE_DIR"] = fresh  # derive from the sources: no cache, no shipped entry
        os.environ["APPELL_NO_SHIPPED"] = "1"
        try:
            for name in _BUILTIN:
                cls = model_class(name)
                code = dict(cls.numeric_code())
                code.pop("functions", None)  # compiled in the user's process
                entries[(shipped_key(cls), "sym")] = (cls.symbolic(), cls.__name__)
                entries[(shipped_key(cls), "num")] = (code, cls.__name__)
                # the input-power kernel: writing the model module then imports no sympy
                entries[(power_shipped_key(cls), "pow")] = (power_source(cls), cls.__name__)
                model = cls()
                motor_rates_source(model)  # the actuator report's law
                motor_rate_bounds_source(model)  # the limits' skip of the rates (Saturated, PathFollower)
                if cls.pd_channels:
                    PD().bind(model)
            for path in shipped_scenarios().values():
                model, _, law = load_scenario(path).build()
                if hasattr(law, "bind"):  # as simulate binds it: its symbolic laws
                    law.bind(model)
            for cls, identity, sources in laws_made():
                if cls.__module__.startswith("appell."):
                    entries[(law_shipped_key(cls, identity), "law")] = (sources, cls.__name__)
            for cls, identity, stored in sensors_made():  # the estimators' sensor layouts (table3-set2-ekf)
                if cls.__module__.startswith("appell."):
                    entries[(sensors_shipped_key(cls, identity), "sensors")] = (stored, cls.__name__)
        finally:
            symbolic._by_identity.update(made_before)
            sensor_sources._by_identity.update(sensors_before)
            for name, value in previous.items():
                if value is None:
                    os.environ.pop(name, None)
                else:
                    os.environ[name] = value
    return shipped.write(entries, directory)


def main() -> None:
    """Entry point of ``python -m appell.cli.build_shipped``."""
    path = build_shipped()
    print(f"wrote {path}")


if __name__ == "__main__":  # pragma: no cover
    main()
