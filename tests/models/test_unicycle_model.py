"""The numeric unicycle model: physical invariants, input validation and the disk cache.

* Energy balance (section 3): with u = 0 the energy is conserved,
  ``dE/dt = grad E . rhs(x, 0) = 0``; with the motor torques it changes by their power
  ``M_w (phi' - gamma') + M_b alpha' + M_s beta'`` (rates from eq. 19), which is also
  :meth:`Unicycle.input_power`. ``grad E`` is sympy's exact gradient of
  ``SymbolicResult.energy``.
* Rolling without slipping: the contact point P is at rest (eqs. 5, 9).
* The kinematic rows of the rhs are eq. 19 and the flywheel rows are eq. 52.
* Bad states, inputs and parameters raise the domain errors of :mod:`appell.errors`
  with messages that name the value.
* The derivation cache: a fresh process loads ``Model.symbolic()`` and the numeric code
  without deriving, and a corrupted cache file is detected and rebuilt, never used.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import sympy as sm

from appell.errors import InvalidInputError, InvalidParameterError, InvalidStateError
from appell.mechanics import cache
from appell.models.base import Model, SymbolicResult
from appell.models.unicycle import TABLE_2, Unicycle

SRC = Path(__file__).resolve().parents[2] / "src"
N_STATES = 60


def _random_states(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """n random states (eq. 54 order) and torques (eq. 55)."""
    x = np.empty((n, 14))
    x[:, 0:4] = rng.uniform(-5.0, 5.0, (n, 4))
    x[:, 4:6] = rng.uniform(-40.0, 40.0, (n, 2))
    x[:, 6] = rng.uniform(-1.2, 1.2, n)  # theta, away from pi/2 (eq. 18 singular)
    x[:, 7] = rng.uniform(-3.0, 3.0, n)  # gamma
    x[:, 8:14] = rng.uniform(-10.0, 10.0, (n, 6))
    u = rng.uniform(-3.0, 3.0, (n, 3))
    return x, u


def _paper_rates(x: np.ndarray) -> dict[str, np.ndarray]:
    """Coordinate rates of eq. 19 from the state (numpy, independent of the engine)."""
    s1, s2, s3, s4, s5, s6 = x[:, :6].T
    theta, gamma, psi = x[:, 6], x[:, 7], x[:, 8]
    R = TABLE_2["R"]
    return {
        "theta": s1,
        "gamma": s4 - s3 * np.tan(theta),
        "psi": s3 / np.cos(theta),
        "x_G": s2 * R * np.cos(psi) + s1 * R * np.sin(psi) * np.cos(theta),
        "y_G": s2 * R * np.sin(psi) - s1 * R * np.cos(psi) * np.cos(theta),
        "phi": s2 - s3 * np.tan(theta),
        "alpha": s5 - s1 * np.cos(gamma) + s3 * np.sin(gamma),
        "beta": s6 - s1 * np.sin(gamma) - s3 * np.cos(gamma),
    }


@pytest.fixture(scope="module")
def model() -> Unicycle:
    """Table 2 unicycle (derived once per session or loaded from the cache)."""
    return Unicycle()


@pytest.fixture(scope="module")
def energy_gradient() -> Any:
    """grad E(x; p) from the symbolic energy, lambdified (exact derivative)."""
    sym = Unicycle.symbolic()
    grad = sm.Matrix([sym.energy]).jacobian(sm.Matrix(sym.state))
    fn = sm.lambdify([sym.state, sym.params], list(grad), modules="numpy")

    def gradient(x: np.ndarray, p: np.ndarray) -> np.ndarray:
        cols = fn(x.T, p)
        return np.stack([np.broadcast_to(np.asarray(c, dtype=float), (len(x),)) for c in cols], 1)

    return gradient


# --------------------------------------------------------------------- invariants
def test_energy_conserved_without_inputs(model: Unicycle, energy_gradient: Any) -> None:
    """dE/dt = grad E . rhs(x, 0) = 0 at 60 random states (relative <= 1e-10)."""
    x, _ = _random_states(np.random.default_rng(1), N_STATES)
    terms = energy_gradient(x, model.p) * model.rhs(x)
    rel = np.abs(terms.sum(axis=1)) / np.abs(terms).sum(axis=1)
    assert rel.max() <= 1e-10, f"worst relative dE/dt {rel.max():.2e} at x={x[rel.argmax()]}"


def test_energy_balance_with_motor_torques(model: Unicycle, energy_gradient: Any) -> None:
    """dE/dt = M_w (phi' - gamma') + M_b alpha' + M_s beta' = model.input_power."""
    x, u = _random_states(np.random.default_rng(2), N_STATES)
    terms = energy_gradient(x, model.p) * model.rhs(x, u)
    de_dt = terms.sum(axis=1)
    r = _paper_rates(x)
    power = u[:, 0] * (r["phi"] - r["gamma"]) + u[:, 1] * r["alpha"] + u[:, 2] * r["beta"]
    scale = np.abs(terms).sum(axis=1) + np.abs(power)
    assert (np.abs(de_dt - power) / scale).max() <= 1e-10
    np.testing.assert_allclose(model.input_power(x, u), power, rtol=1e-12, atol=1e-12)
    single = model.input_power(x[0], u[0])
    assert isinstance(single, float) and single == pytest.approx(power[0], rel=1e-12)


def test_energy_at_rest_is_potential(model: Unicycle) -> None:
    """Upright at rest: E = g (m_w R + (m + m_b + m_s)(R + h)) (eq. 13, eq. 30)."""
    p = TABLE_2
    expected = p["g"] * (p["m_w"] * p["R"] + (p["m"] + p["m_b"] + p["m_s"]) * (p["R"] + p["h"]))
    assert model.energy(np.zeros(14)) == pytest.approx(expected, rel=1e-14)


def test_contact_point_velocity_zero(model: Unicycle) -> None:
    """v_P = 0 (eq. 9) at random states, single and batched."""
    x, _ = _random_states(np.random.default_rng(3), N_STATES)
    v = model.contact_point_velocity(x)
    assert v.shape == (N_STATES, 3)
    speed = np.abs(x[:, :4]).max() * TABLE_2["R"]
    assert np.abs(v).max() <= 1e-12 * (1 + speed)
    assert np.abs(model.contact_point_velocity(x[0])).max() <= 1e-12 * (1 + speed)


def test_kinematic_rows_are_eq19(model: Unicycle) -> None:
    """The last eight rows of the rhs are eq. 19 (state order of eq. 54)."""
    x, u = _random_states(np.random.default_rng(4), N_STATES)
    xd = model.rhs(x, u)
    for i, name in enumerate(("theta", "gamma", "psi", "x_G", "y_G", "phi", "alpha", "beta")):
        np.testing.assert_allclose(xd[:, 6 + i], _paper_rates(x)[name], rtol=1e-12, atol=1e-12)


def test_flywheel_rows_are_eq52(model: Unicycle) -> None:
    """sigma5' = 2 M_b / (m_b r_b^2), sigma6' = 2 M_s / (m_s r_s^2) at any state."""
    x, u = _random_states(np.random.default_rng(5), N_STATES)
    xd = model.rhs(x, u)
    p = TABLE_2
    np.testing.assert_allclose(xd[:, 4], 2 * u[:, 1] / (p["m_b"] * p["r_b"] ** 2), rtol=1e-11)
    np.testing.assert_allclose(xd[:, 5], 2 * u[:, 2] / (p["m_s"] * p["r_s"] ** 2), rtol=1e-11)


def test_single_and_batched_rhs_agree(model: Unicycle) -> None:
    """The scalar kernel (one state) and the batched kernel give the same numbers."""
    x, u = _random_states(np.random.default_rng(6), 20)
    batch = model.rhs(x, u)
    single = np.array([model.rhs(xi, ui) for xi, ui in zip(x, u, strict=True)])
    np.testing.assert_allclose(single, batch, rtol=1e-12, atol=1e-12)
    # one state with many inputs broadcasts
    one_by_one = np.array([model.rhs(x[0], ui) for ui in u[:3]])
    np.testing.assert_allclose(model.rhs(x[0], u[:3]), one_by_one, rtol=1e-12, atol=1e-12)


# --------------------------------------------------------------------- bad input
@pytest.mark.parametrize("shape", [(13,), (15,), (3, 13), (2, 3, 14), (14, 1), ()])
def test_bad_state_shape(model: Unicycle, shape: tuple[int, ...]) -> None:
    """x of the wrong shape: InvalidStateError naming the shape."""
    with pytest.raises(InvalidStateError) as info:
        model.rhs(np.zeros(shape))
    assert str(shape) in str(info.value)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_state(model: Unicycle, bad: float) -> None:
    """A NaN/inf state entry: InvalidStateError naming the index and the variable."""
    x = np.zeros((4, 14))
    x[2, 7] = bad
    with pytest.raises(InvalidStateError) as info:
        model.rhs(x)
    assert "(2, 7)" in str(info.value) and "gamma" in str(info.value)
    with pytest.raises(InvalidStateError):
        model.energy(x)


@pytest.mark.parametrize("shape", [(2,), (4,), (3, 2), (2, 2, 3)])
def test_bad_input_shape(model: Unicycle, shape: tuple[int, ...]) -> None:
    """u of the wrong shape: InvalidInputError naming the shape."""
    with pytest.raises(InvalidInputError) as info:
        model.rhs(np.zeros(14), np.zeros(shape))
    assert str(shape) in str(info.value)


def test_input_rows_mismatch_and_nan(model: Unicycle) -> None:
    """u with another number of rows than x, or with NaN: InvalidInputError."""
    with pytest.raises(InvalidInputError, match="5 rows but x has 4"):
        model.rhs(np.zeros((4, 14)), np.zeros((5, 3)))
    with pytest.raises(InvalidInputError, match="non-finite"):
        model.rhs(np.zeros(14), [0.0, np.nan, 0.0])
    with pytest.raises(InvalidInputError, match="non-finite"):
        model.input_power(np.zeros(14), [np.inf, 0.0, 0.0])


def test_bad_operating_point_arguments(model: Unicycle) -> None:
    """Non-finite speeds and angles beyond the singularity of eq. 18."""
    with pytest.raises(InvalidInputError, match="speed=nan"):
        model.operating_point(float("nan"))
    with pytest.raises(InvalidInputError, match="omega_b=inf"):
        model.operating_point(1.0, omega_b=float("inf"))
    with pytest.raises(InvalidInputError, match=r"theta=1\.6"):
        model.initial_state(theta=1.6)
    with pytest.raises(InvalidStateError, match="'zeta'"):
        model.state_index("zeta")
    with pytest.raises(InvalidStateError, match="one state"):
        model.jacobian(np.zeros((2, 14)))


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"mass": 1.0}, "'mass'"),
        ({"m_w": 0.0}, "m_w=0.0"),
        ({"m": -3.0}, "m=-3.0"),
        ({"R": -0.15}, "R=-0.15"),
        ({"r_b": 0.0}, "r_b=0.0"),
        ({"J_x": -0.1}, "J_x=-0.1"),
        ({"J_z": 0.0}, "J_z=0.0"),
        ({"h": float("nan")}, "h=nan"),
        ({"g": float("inf")}, "g=inf"),
        ({"m_s": "one"}, "'one'"),
        ({"r_s": None}, "None"),
    ],
)
def test_bad_parameters(kwargs: dict[str, Any], fragment: str) -> None:
    """Unknown, non-positive, non-finite or non-numeric parameters: InvalidParameterError."""
    with pytest.raises(InvalidParameterError) as info:
        Unicycle(**kwargs)
    assert fragment in str(info.value), str(info.value)
    assert isinstance(info.value, ValueError)


# --------------------------------------------------------------------- disk cache
@pytest.fixture(scope="module")
def good_entries() -> tuple[SymbolicResult, dict[str, Any]]:
    """The valid symbolic result and generated code (from this session's memo/cache)."""
    sym = Unicycle.symbolic()
    code = {k: v for k, v in Unicycle.numeric_code().items() if k != "functions"}
    return sym, code


@pytest.fixture
def cache_dir(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    good_entries: tuple[SymbolicResult, dict[str, Any]],
) -> Path:
    """An APPELL_CACHE_DIR holding valid entries, with an empty in-process memo.

    The shipped derivations (issue #27) are set aside: these tests are about the user's cache.
    """
    monkeypatch.setenv("APPELL_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("APPELL_NO_SHIPPED", "1")
    monkeypatch.setattr(Model, "_loaded", {})
    sym, code = good_entries
    key = Unicycle.cache_key()
    cache.store_pickle(key, "sym", sym)
    cache.store_pickle(key, "num", code)
    return tmp_path


_FRESH_PROCESS = r"""
import json, sys, time
t0 = time.perf_counter()
from appell.models.unicycle import Unicycle
def refuse(cls):
    raise RuntimeError("derivation attempted although the cache is valid")
Unicycle.derive = classmethod(refuse)
Unicycle._generate = classmethod(refuse)
t1 = time.perf_counter()
sym = Unicycle.symbolic()
t2 = time.perf_counter()
model = Unicycle()
xd = model.rhs(model.operating_point(2.0), [0.1, 0.2, 0.3])
t3 = time.perf_counter()
print(json.dumps({"import": t1 - t0, "symbolic": t2 - t1, "numeric": t3 - t2,
                  "n_state": len(sym.state), "xd": xd.tolist()}))
"""


def test_fresh_process_loads_without_deriving(cache_dir: Path, model: Unicycle) -> None:
    """A second process finds symbolic() and the numeric code in the cache."""
    env = dict(os.environ, APPELL_CACHE_DIR=str(cache_dir))
    env["PYTHONPATH"] = os.pathsep.join([str(SRC), env.get("PYTHONPATH", "")])
    out = subprocess.run(
        [sys.executable, "-c", _FRESH_PROCESS],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout.strip().splitlines()[-1])
    assert report["n_state"] == 14
    expected = model.rhs(model.operating_point(2.0), [0.1, 0.2, 0.3])
    np.testing.assert_allclose(report["xd"], expected, rtol=1e-13, atol=1e-13)
    # a cached load is far faster than a derivation (generous bound; see benchmarks/)
    assert report["symbolic"] + report["numeric"] < 30.0, report


def _corrupt(path: Path, how: str) -> None:
    raw = path.read_bytes()
    newline = raw.index(b"\n")
    if how == "flip-payload":
        i = newline + 1 + (len(raw) - newline - 1) // 2
        raw = raw[:i] + bytes([raw[i] ^ 0xFF]) + raw[i + 1 :]
    elif how == "flip-header":
        raw = bytes([raw[0] ^ 0xFF]) + raw[1:]
    elif how == "truncate":
        raw = raw[: len(raw) * 2 // 3]
    elif how == "empty":
        raw = b""
    elif how == "wrong-key":  # a valid entry of another key under this file name
        header = json.loads(raw[:newline])
        header["key"] = "0" * 64
        raw = json.dumps(header).encode() + raw[newline:]
    elif how == "wrong-type":  # hash fine, but not what the model stored
        payload = __import__("pickle").dumps({"not": "a derivation"})
        header = json.loads(raw[:newline])
        header["sha256"] = __import__("hashlib").sha256(payload).hexdigest()
        raw = json.dumps(header).encode() + b"\n" + payload
    else:  # pragma: no cover
        raise ValueError(how)
    path.write_bytes(raw)


@pytest.mark.parametrize("kind", ["sym", "num"])
@pytest.mark.parametrize("how", ["flip-payload", "flip-header", "truncate", "empty", "wrong-key", "wrong-type"])
def test_corrupted_cache_is_rebuilt(
    cache_dir: Path,
    monkeypatch: pytest.MonkeyPatch,
    model: Unicycle,
    good_entries: tuple[SymbolicResult, dict[str, Any]],
    kind: str,
    how: str,
) -> None:
    """A damaged ``<key>.sym``/``.num`` is a miss: it is rebuilt and rewritten, never used."""
    sym, code = good_entries
    key = Unicycle.cache_key()
    path = cache_dir / f"{key}.{kind}"
    assert path.exists()
    _corrupt(path, how)
    damaged = path.read_bytes()
    assert cache.load(key, kind) is None or how == "wrong-type"

    calls: list[str] = []

    def derive(cls: type) -> SymbolicResult:  # stands in for the slow derivation
        calls.append("derive")
        return sym

    def generate(cls: type) -> dict[str, Any]:
        calls.append("generate")
        return dict(code)

    monkeypatch.setattr(Unicycle, "derive", classmethod(derive))
    monkeypatch.setattr(Unicycle, "_generate", classmethod(generate))

    if kind == "sym":
        result = Unicycle.symbolic()
        assert result is sym
        assert calls == ["derive"]
    else:
        result = Unicycle.numeric_code()
        assert calls == ["generate"]
        assert set(result["functions"]) >= {"core", "core_scalar", "energy", "jacobians"}
        x = model.operating_point(1.5)
        np.testing.assert_allclose(
            Unicycle().rhs(x, [0.3, 0.0, -0.2]),
            model.rhs(x, [0.3, 0.0, -0.2]),
            rtol=1e-13,
            atol=1e-13,
        )
    # the entry was rewritten and is valid now
    assert path.read_bytes() != damaged
    restored = cache.load_pickle(key, kind)
    assert isinstance(restored, SymbolicResult if kind == "sym" else dict)
    # and the next cold lookup (fresh memo) uses it without rebuilding
    monkeypatch.setattr(Model, "_loaded", {})
    calls.clear()
    Unicycle.symbolic() if kind == "sym" else Unicycle.numeric_code()
    assert calls == []


def test_stale_key_after_source_change(cache_dir: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The cache key covers the model and engine sources: an edited source is a new key."""
    key = Unicycle.cache_key()
    monkeypatch.setattr(Model, "_loaded", {})
    original = Unicycle._source_files

    def with_extra(cls: type) -> list[Path]:
        extra = cache_dir / "extra_source.py"
        extra.write_text("# an edited engine file\n")
        return [*original(), extra]

    monkeypatch.setattr(Unicycle, "_source_files", classmethod(with_extra))
    assert Unicycle.cache_key() != key
