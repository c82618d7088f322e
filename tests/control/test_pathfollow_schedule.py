"""The path follower's gain schedule after the kernel's speed-up (issue #27 item 4).

The kernel finds the cell of ``(v, kappa)`` by counting interior nodes and evaluates the
cell's bilinear polynomial ``A + dv B + dk C + dv dk D`` (coefficients built at bind time);
it must give what the bilinear interpolation of the node tables gave before (the cell by a
uniform guess and index walks, the weights, the four corners) to 1e-12 on random points,
on the nodes and outside the grid. And the compiled kernel takes no reference counts: a
call into a helper that took ``g`` made numba increment and decrement the counts of every
array on every call (atomic operations, a fifth of the call's time).
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from appell.control.pathfollow import PathFollower, _uniform_tail
from appell.maneuver import route
from appell.models.unicycle import Unicycle


@pytest.fixture(scope="module")
def ctrl() -> PathFollower:
    rt = route("iso_lane_change")
    return PathFollower(rt.path, rt.speed, torque_limit=5.0, flywheel_rate_limit=300.0).bind(Unicycle())


def _old_bilinear(tables: np.ndarray, v_grid: np.ndarray, k_grid: np.ndarray, v: float, kap: float) -> np.ndarray:
    """The former kernel's lookup, in NumPy: cell guess, index walks, clamped weights, four corners."""
    n_v, n_k = len(v_grid), len(k_grid)
    start, inv_h, i0 = _uniform_tail(v_grid)
    iv = 0
    if v > start:
        iv = min(max(i0 + int((v - start) * inv_h), 0), n_v - 2)
    while iv > 0 and v <= v_grid[iv]:
        iv -= 1
    while iv < n_v - 2 and v > v_grid[iv + 1]:
        iv += 1
    wv = min(max((v - v_grid[iv]) / (v_grid[iv + 1] - v_grid[iv]), 0.0), 1.0) if n_v > 1 else 0.0
    ik = 0
    if n_k > 2:
        ik = min(max(int((kap - k_grid[0]) / (k_grid[1] - k_grid[0])), 0), n_k - 2)
    while ik > 0 and kap <= k_grid[ik]:
        ik -= 1
    while ik < n_k - 2 and kap > k_grid[ik + 1]:
        ik += 1
    wk = min(max((kap - k_grid[ik]) / (k_grid[ik + 1] - k_grid[ik]), 0.0), 1.0) if n_k > 1 else 0.0
    iv2, ik2 = min(iv + 1, n_v - 1), min(ik + 1, n_k - 1)
    return (
        (1 - wv) * (1 - wk) * tables[iv, ik]
        + (1 - wv) * wk * tables[iv, ik2]
        + wv * (1 - wk) * tables[iv2, ik]
        + wv * wk * tables[iv2, ik2]
    )


def test_cell_polynomials_equal_the_bilinear_formula(ctrl: PathFollower) -> None:
    rng = np.random.default_rng(27)
    v_grid, k_grid, tables = ctrl.v_grid, ctrl.k_grid, ctrl.node_tables
    dv, dk = v_grid[-1] - v_grid[0], k_grid[-1] - k_grid[0]
    points = [
        (rng.uniform(v_grid[0] - 0.2 * dv, v_grid[-1] + 0.2 * dv), rng.uniform(-0.7 * dk, 0.7 * dk))
        for _ in range(3000)
    ]
    points += [(float(a), float(b)) for a in v_grid for b in k_grid]  # the nodes: the cell conventions
    points += [(float(a), float(rng.uniform(-0.5 * dk, 0.5 * dk))) for a in v_grid]  # on a speed line
    scale = np.maximum(1.0, np.max(np.abs(tables), axis=(0, 1)))
    worst = 0.0
    for v, kap in points:
        new = ctrl._schedule(v, kap)
        old = _old_bilinear(tables, v_grid, k_grid, v, kap)
        worst = max(worst, float(np.max(np.abs(new - old) / scale)))
    assert worst <= 1e-12, worst
    # and it is not trivially so: the schedule varies over the grid by far more than that
    spread = ctrl._schedule(v_grid[1], k_grid[0]) - ctrl._schedule(v_grid[-2], k_grid[-1])
    assert float(np.max(np.abs(spread) / scale)) > 1e-3


def test_schedule_is_nan_for_a_nan_speed(ctrl: PathFollower) -> None:
    out = ctrl._schedule(float("nan"), 0.05)
    assert np.isnan(out).any()  # as the former weights: a NaN state gives a NaN input, not a silent node


def _control_body_asm(src: str, model: Unicycle) -> str:
    """The machine code of the compiled ``control`` itself (not its Python wrapper)."""
    from numba import njit

    from appell.mechanics._runtime import namespace_source
    from appell.simulate.jit.module import JIT_OPTIONS

    ns = {
        "np": np,
        "njit": njit,
        "_JIT": {k: v for k, v in JIT_OPTIONS.items() if k != "cache"},
        "N_STATES": model.n_states,
        "N_INPUTS": model.n_inputs,
    }
    exec(compile(namespace_source(True) + src, "<kernel>", "exec"), ns)
    control = ns["control"]
    z = np.zeros(model.n_states)
    g = np.zeros(64)
    control.compile("(float64, float64[::1], float64[::1], float64[::1], float64[::1])")
    del z, g
    asm = next(iter(control.inspect_asm().values()))
    start = re.search(r"^_ZN\S*7control\S*:$", asm, re.M)
    assert start is not None
    return asm[start.end() : asm.index(".cfi_endproc", start.end())]


def test_kernel_takes_no_reference_counts(ctrl: PathFollower) -> None:
    body = _control_body_asm(ctrl.kernel().source, Unicycle())
    assert "sincos" in body or "sin" in body  # the kernel itself (its contact point)
    assert "NRT_incref" not in body and "NRT_decref" not in body
