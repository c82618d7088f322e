"""The kernels' streaming store writes exactly what an ordinary store writes."""

from __future__ import annotations

import platform

import numpy as np
import pytest
from numba import njit

from appell.simulate.jit.intrinsics import store_fence, stream_store


@njit(cache=False)
def _streamed(values: np.ndarray, out: np.ndarray) -> None:
    for i in range(values.shape[0]):
        stream_store(out, i, values[i])
    store_fence()


@njit(cache=False)
def _streamed_rows(values: np.ndarray, out: np.ndarray) -> None:
    for j in range(values.shape[0]):
        row = out[j]
        for i in range(values.shape[1]):
            stream_store(row, i, values[j, i])
    store_fence()


def test_stream_store_writes_the_same_bits_as_an_ordinary_store() -> None:
    rng = np.random.default_rng(7)
    specials = np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 5e-324, np.finfo(float).max, -1.5])
    values = np.concatenate([specials, rng.standard_normal(1000) * 10.0 ** rng.integers(-300, 300, 1000)])
    out = np.full(values.shape, 7.0)
    _streamed(values, out)
    assert out.view(np.uint64).tolist() == values.view(np.uint64).tolist()


def test_stream_store_into_the_rows_of_a_two_dimensional_array() -> None:
    values = np.arange(20_001 * 14, dtype=float).reshape(20_001, 14) * np.pi
    out = np.zeros_like(values)
    _streamed_rows(values, out)
    np.testing.assert_array_equal(out, values)


def test_stream_store_of_a_strided_view_writes_only_its_elements() -> None:
    base = np.zeros(12)
    _streamed(np.array([1.0, 2.0, 3.0]), base[1::4])
    assert base.tolist() == [0, 1, 0, 0, 0, 2, 0, 0, 0, 3, 0, 0]


@pytest.mark.skipif(platform.machine() not in ("x86_64", "AMD64"), reason="movnti is x86-64's streaming store")
def test_stream_store_is_a_non_temporal_instruction_on_x86_64() -> None:
    _streamed(np.zeros(2), np.zeros(2))
    asm = next(iter(_streamed.inspect_asm().values()))
    assert "movnti" in asm
    assert "sfence" in asm


def test_stream_store_refuses_what_it_cannot_store() -> None:
    from numba.core.errors import TypingError

    @njit(cache=False)
    def into_ints(out: np.ndarray) -> None:
        stream_store(out, 0, 1.0)

    with pytest.raises(TypingError):
        into_ints(np.zeros(2, dtype=np.int64))

    @njit(cache=False)
    def complex_value(out: np.ndarray) -> None:
        stream_store(out, 0, 1.0 + 2.0j)

    with pytest.raises(TypingError):
        complex_value(np.zeros(2))
    frozen = np.zeros(2)
    frozen.flags.writeable = False
    with pytest.raises(TypingError):
        _streamed(np.ones(2), frozen)
