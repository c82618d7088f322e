"""Generated C of CasADi functions: built once, cached on disk, integrity-checked (issue #25, item 3)."""

from __future__ import annotations

import json

import numpy as np
import pytest

casadi = pytest.importorskip("casadi")

from appell.optimal import compiled  # noqa: E402


@pytest.fixture
def fresh_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("APPELL_CACHE_DIR", str(tmp_path))
    monkeypatch.setattr(compiled, "_loaded", {})
    monkeypatch.setattr(compiled, "_builds", {})
    return tmp_path


def _function(scale=2.0):
    x = casadi.SX.sym("x", 2)
    return casadi.Function("twice_sin", [x], [scale * casadi.sin(x)])


def _library(folder):
    (lib,) = sorted((folder / "casadi").glob("*.so"))
    return lib


def test_built_once_then_loaded_from_disk(fresh_cache):
    f = compiled.compiled_functions([_function()], "tiny")["twice_sin"]
    assert np.allclose(np.asarray(f([0.3, -1.0])).ravel(), 2 * np.sin([0.3, -1.0]), rtol=1e-15)
    assert compiled.build_count("tiny") == 1
    compiled._loaded.clear()  # a new process: only the disk cache
    compiled.compiled_functions([_function()], "tiny")
    assert compiled.build_count("tiny") == 1
    lib = _library(fresh_cache)
    record = json.loads(lib.with_suffix(".json").read_text())
    assert compiled.verify_library(lib, record["key"])
    # another function (other C source): another key, another library
    compiled.compiled_functions([_function(3.0)], "tiny")
    assert compiled.build_count("tiny") == 2


@pytest.mark.parametrize("damage", ["bytes", "record-key", "record-missing"])
def test_a_damaged_library_is_rebuilt_before_it_is_loaded(fresh_cache, damage):
    compiled.compiled_functions([_function()], "tiny")
    lib = _library(fresh_cache)
    record_path = lib.with_suffix(".json")
    record = json.loads(record_path.read_text())
    if damage == "bytes":
        data = bytearray(lib.read_bytes())
        data[len(data) // 2] ^= 0xFF
        lib.unlink()  # a new file (the loaded library stays mapped as it was)
        lib.write_bytes(bytes(data))
    elif damage == "record-key":
        record_path.write_text(json.dumps(dict(record, key="0" * 64)))
    else:
        record_path.unlink()
    assert not compiled.verify_library(lib, record["key"])
    compiled._loaded.clear()
    f = compiled.compiled_functions([_function()], "tiny")["twice_sin"]
    assert compiled.build_count("tiny") == 2
    assert compiled.verify_library(lib, record["key"])
    assert np.allclose(np.asarray(f([0.5, 0.25])).ravel(), 2 * np.sin([0.5, 0.25]), rtol=1e-15)


def test_no_compiler_is_a_clear_error(fresh_cache, monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    from appell.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match="could not be run"):
        compiled.compiled_functions([_function()], "tiny")
