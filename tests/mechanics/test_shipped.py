"""Issue 27, items 1-2: the shipped derivations serve a fresh, read-only or absent cache.

Before the fix every process with an empty (or unwritable) cache derived each model with
sympy again: seconds for the unicycle, about a minute for a tyre model on every run when
the cache could not be written. The derivations of the built-in models now ship inside
the package (``appell/mechanics/shipped``), integrity-checked, keyed by the sources.
"""

from __future__ import annotations

import hashlib
import json
import logging
import shutil
import tempfile

import numpy as np
import pytest

from appell.control import pd as pd_module
from appell.control import symbolic as law_module
from appell.control.pd import PD
from appell.mechanics import shipped
from appell.models.base import Model
from appell.models.parts.derivation import shipped_key
from appell.models.registry import _BUILTIN, model_class
from appell.simulate.jit import module as jit

BUILTIN = sorted(_BUILTIN)


@pytest.fixture
def unwritable_cache(tmp_path, monkeypatch):
    """A cache directory that cannot be created (below a regular file: as root too), no memo."""
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    monkeypatch.setenv("APPELL_CACHE_DIR", str(blocker / "cache"))
    monkeypatch.setattr(Model, "_loaded", {})
    monkeypatch.setattr(law_module, "_memo", {})
    monkeypatch.setattr(law_module, "_by_identity", {})
    return tmp_path


def _no_sympy_work(monkeypatch):
    def refuse(cls):
        raise AssertionError(f"{cls.__name__} was derived again")

    monkeypatch.setattr(Model, "derive", classmethod(refuse))
    monkeypatch.setattr(Model, "_generate", classmethod(refuse))
    monkeypatch.setattr(pd_module, "_pd_expressions", lambda *a: pytest.fail("a PD law was generated again"))


@pytest.mark.parametrize("name", BUILTIN)
def test_every_builtin_model_has_a_shipped_derivation_of_its_current_sources(name):
    """Fails after a model or engine source changes until `python -m appell.cli.build_shipped` runs."""
    cls = model_class(name)
    entries = shipped.manifest()["entries"]
    for kind in ("sym", "num"):
        listed = entries.get(f"{shipped_key(cls)}.{kind}")
        assert listed is not None, f"{cls.__name__}: no shipped .{kind}; run python -m appell.cli.build_shipped"
        assert listed["model"] == cls.__name__
    if cls.pd_channels:
        pd_key = law_module.law_shipped_key(cls, f"pd:{tuple(cls.pd_channels)!r}")
        assert f"{pd_key}.law" in entries


def test_every_shipped_file_is_listed_and_hashes_as_the_manifest_says():
    entries = shipped.manifest()["entries"]
    files = {p.name for p in shipped.SHIPPED_DIR.iterdir() if p.name != "manifest.json"}
    assert files == set(entries)
    for name, listed in entries.items():
        assert hashlib.sha256((shipped.SHIPPED_DIR / name).read_bytes()).hexdigest() == listed["sha256"]


@pytest.mark.parametrize("name", ["unicycle", "whipple", "tyre_unicycle_mf"])
def test_an_unwritable_cache_never_derives_a_shipped_model(name, unwritable_cache, monkeypatch):
    _no_sympy_work(monkeypatch)
    cls = model_class(name)
    model = cls()
    x = model.operating_point(5.0) if name != "whipple" else np.zeros(len(cls.state_names))
    xdot = model.rhs(x)  # symbolic + numeric code, from the shipped entries
    assert xdot.shape == (len(cls.state_names),) and np.all(np.isfinite(xdot))
    if cls.pd_channels:
        law = PD().bind(model)
        assert law.gains == tuple(cls.pd_default_gains)
    assert not (unwritable_cache / "file" / "cache").exists()


def test_the_shipped_estimator_scenario_derives_no_sensor_layout(unwritable_cache, monkeypatch):
    """table3-set2-ekf's IMU and encoders (7 s of sympy on a cold cache before) come shipped."""
    from appell.scenario import shipped_scenarios
    from appell.scenario.files import load_scenario
    from appell.sensors import symbolic as sensor_sources

    _no_sympy_work(monkeypatch)
    monkeypatch.setattr(sensor_sources, "_memo", {})
    monkeypatch.setattr(sensor_sources, "_by_identity", {})
    stale = "a sensor layout was derived again: run python -m appell.cli.build_shipped"
    monkeypatch.setattr(sensor_sources, "_build", lambda *a: pytest.fail(stale))
    model, _, _ = load_scenario(shipped_scenarios()["table3-set2-ekf"]).build()
    (cls, identity, stored), *_ = sensor_sources.sensors_made()
    assert cls is type(model)
    assert f"{sensor_sources.sensors_shipped_key(cls, identity)}.sensors" in shipped.manifest()["entries"]
    assert stored["names"][:6] == tuple(f"{k}_{a}" for k in ("gyro", "accel") for a in "xyz")
    assert "def _ekf_h(" in stored["kernel"] and "def _ekf_fjac_pieces(" in stored["rhs_jacobian"]
    assert not (unwritable_cache / "file" / "cache").exists()


@pytest.mark.parametrize("scenario", ["lane-change", "tyre-lane-change"])
def test_the_path_follower_and_the_limits_derive_no_law(scenario, unwritable_cache, monkeypatch):
    """The flywheel rates and their trig-free bounds (both kernels' limits) come shipped."""
    from appell.control.limits import Saturated
    from appell.scenario import shipped_scenarios
    from appell.scenario.files import load_scenario

    _no_sympy_work(monkeypatch)
    stale = "a law was generated again: run python -m appell.cli.build_shipped"
    monkeypatch.setattr(law_module, "sympy_numpy", lambda *a, **k: pytest.fail(stale))
    model, _, law = load_scenario(shipped_scenarios()[scenario]).build()
    source = law.bind(model).kernel().source
    assert "near = " in source and "_mb_" in source  # the bounds, inlined
    assert "_motor_rate_bound(" in Saturated(PD(), flywheel_rate_limit=300.0).bind(model).kernel().source
    assert not (unwritable_cache / "file" / "cache").exists()


def test_a_shipped_model_gives_the_same_equations_as_a_fresh_derivation(tmp_path, monkeypatch):
    monkeypatch.setenv("APPELL_CACHE_DIR", str(tmp_path / "cache"))
    cls = model_class("unicycle")
    shipped_sym = shipped.load_pickle(shipped_key(cls), "sym")
    fresh = cls.derive()
    import sympy as sm

    assert [s.name for s in shipped_sym.state] == [s.name for s in fresh.state]
    assert sm.simplify(shipped_sym.mass_matrix - fresh.mass_matrix) == sm.zeros(*fresh.mass_matrix.shape)
    assert sm.simplify(shipped_sym.forcing - fresh.forcing) == sm.zeros(*fresh.forcing.shape)


def test_a_damaged_or_unlisted_shipped_entry_is_never_used(tmp_path, monkeypatch):
    copy = tmp_path / "shipped"
    shutil.copytree(shipped.SHIPPED_DIR, copy)
    monkeypatch.setattr(shipped, "SHIPPED_DIR", copy)
    try:
        key = shipped_key(model_class("unicycle"))
        assert shipped.load_pickle(key, "sym") is not None
        raw = bytearray((copy / f"{key}.sym").read_bytes())
        raw[-5] ^= 0xFF  # one flipped byte of the payload
        (copy / f"{key}.sym").write_bytes(bytes(raw))
        assert shipped.load(key, "sym") is None
        assert shipped.load("0" * 64, "sym") is None  # not in the manifest
        data = json.loads((copy / "manifest.json").read_text())
        data["entries"].pop(f"{key}.num")
        (copy / "manifest.json").write_text(json.dumps(data))
        shipped._manifest_of.cache_clear()
        assert shipped.load(key, "num") is None  # present, but not listed: unused
    finally:
        shipped._manifest_of.cache_clear()


def test_an_unwritable_cache_says_once_where_compiled_code_goes(unwritable_cache, monkeypatch, caplog):
    monkeypatch.setattr(tempfile, "tempdir", str(unwritable_cache / "tmp"))
    (unwritable_cache / "tmp").mkdir()
    monkeypatch.setattr(jit, "_told", set())
    cls = model_class("unicycle")
    with caplog.at_level(logging.WARNING, logger="appell"):
        first = jit.ensure_module_file(cls)
        jit.ensure_module_file(cls)
    said = [r.getMessage() for r in caplog.records if "compiled code goes to" in r.getMessage()]
    assert len(said) == 1
    assert str(first.parent) in said[0] and "cannot be written" in said[0]
    assert first.parent == unwritable_cache / "tmp" / f"appell-jit-{__import__('os').getuid()}"


def test_no_shipped_sets_the_shipped_derivations_aside(monkeypatch):
    key = shipped_key(model_class("unicycle"))
    assert shipped.load(key, "sym") is not None
    monkeypatch.setenv("APPELL_NO_SHIPPED", "1")
    assert shipped.load(key, "sym") is None


@pytest.mark.slow
def test_build_shipped_writes_what_the_package_ships(tmp_path):
    """The build script derives every built-in model afresh and lists the same entries."""
    from appell.cli.build_shipped import build_shipped

    path = build_shipped(tmp_path / "shipped")
    written = json.loads(path.read_text())["entries"]
    assert set(written) == set(shipped.manifest()["entries"])
    for name, listed in written.items():
        assert hashlib.sha256((tmp_path / "shipped" / name).read_bytes()).hexdigest() == listed["sha256"]
