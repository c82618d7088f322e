"""A law designed on the no-slip unicycle runs compiled on the tyre model (issue #14)."""

from __future__ import annotations

import numpy as np
import pytest

from appell.control import PD
from appell.control.base import Controller, ControllerKernel
from appell.control.no_slip_design import NoSlipDesign, shared_state_indices
from appell.models.tyre import MagicFormulaTyre
from appell.models.tyre_unicycle import TyreUnicycle
from appell.scenario import load_scenario
from appell.simulate import simulate


def test_path_follower_kernel_reads_only_the_shared_states():
    sc = load_scenario("tyre-lane-change")
    model, _, controller = sc.build()
    assert controller.kernel() is None and "not bound" in controller.compiled_reason()
    controller.bind(model)
    inner = controller.inner.kernel()
    used = shared_state_indices(controller.inner, inner.source, inner.gains)
    assert used and max(used) < 14
    # the inner kernel is reused as it is: same source, same run-time array
    k = controller.kernel()
    assert k is not None and controller.compiled_reason() is None
    assert k.source == inner.source and np.array_equal(k.gains, inner.gains)


@pytest.mark.slow
def test_compiled_path_follower_on_the_tyre_lane_change_matches_the_reference():
    sc = load_scenario("tyre-lane-change")
    model, x0, controller = sc.build()
    fall = sc.fall_angle()
    fast = simulate(model, x0, 1.5, 1e-3, controller=controller, method="rk4", fall_angle=fall)
    ref = simulate(model, x0, 1.5, 1e-3, controller=controller, method="rk4-python", fall_angle=fall)
    assert fast.meta["backend"] == "compiled" and ref.meta["backend"] == "python"
    assert fast.status == ref.status == "finished"
    scale = np.maximum(1.0, np.max(np.abs(ref.x), axis=0))
    assert np.max(np.abs(fast.x - ref.x) / scale) < 1e-9
    assert np.max(np.abs(fast.u - ref.u)) < 1e-9
    # the tyre did work in this window (the slip states are not trivially zero)
    assert np.max(np.abs(fast.x[:, 14:])) > 1e-6


@pytest.mark.slow
def test_a_kernel_with_literal_state_reads_is_reused():
    """The PD kernel reads x[0..13] literally: used as it is, it gives PD on the tyre model.

    The PD law (72) reads theta, gamma, psi and their rates, which the tyre model keeps at
    the same places, so PD bound to the tyre model directly is an independent reference.
    """
    model = TyreUnicycle(tyre=MagicFormulaTyre(mu=0.3))
    plain = model.no_slip_model()
    gains = (72.0,) * 6
    inner = PD(*gains).bind(plain)
    design = NoSlipDesign(inner, tuple(plain.state_names)).bind(model)
    assert design.kernel().source == inner.kernel().source
    x0 = model.initial_state(speed=5.0, theta=0.2, gamma=0.2, psi=0.2)
    a = simulate(model, x0, 1.0, 2e-3, controller=design, method="rk4")
    b = simulate(model, x0, 1.0, 2e-3, controller=PD(*gains), method="rk4")
    assert a.meta["backend"] == b.meta["backend"] == "compiled"
    assert np.max(np.abs(a.x - b.x)) < 1e-12 and np.max(np.abs(a.u - b.u)) < 1e-12


class _Indexed(Controller):
    """``u = -k x[i]`` on every input, the state index in the run-time array (``x[int(g[0])]``)."""

    def __init__(self, index: int, gain: float) -> None:
        self.g = np.array([float(index), gain])

    def __call__(self, x):
        x = np.asarray(x, dtype=float)
        return np.repeat(-self.g[1] * x[..., int(self.g[0])][..., None], 3, axis=-1)

    def kernel(self):
        src = (
            "@njit(**_JIT)\n"
            "def control(t, x, p, g, u):\n"
            "    v = -g[1] * x[int(g[0])]\n"
            "    for i in range(N_INPUTS):\n"
            "        u[i] = v\n"
        )
        return ControllerKernel(src, self.g, "indexed")


def test_a_kernel_that_indexes_through_its_gains_is_wrapped():
    """A kernel that reads x[int(g[0])] cannot be checked: it gets a copy of the 14 shared states."""
    model = TyreUnicycle(tyre=MagicFormulaTyre(mu=0.3))
    plain = model.no_slip_model()
    inner = _Indexed(plain.state_names.index("gamma"), 5.0)
    design = NoSlipDesign(inner, tuple(plain.state_names)).bind(model)
    k = design.kernel()
    assert k is not None and k.tag == "noslip14-indexed" and "_inner_control" in k.source
    x0 = model.initial_state(speed=3.0, gamma=0.05)
    a = simulate(model, x0, 0.5, 2e-3, controller=design, method="rk4")
    b = simulate(model, x0, 0.5, 2e-3, controller=design, method="rk4-python")
    assert a.meta["backend"] == "compiled" and b.meta["backend"] == "python"
    assert np.max(np.abs(a.x - b.x)) < 1e-9 and np.max(np.abs(a.u)) > 0.0
    # an index past the shared states would read the slip: the wrapper's copy has 14 entries only
    assert shared_state_indices(inner, inner.kernel().source, inner.g) is None


@pytest.mark.parametrize("tyre", [MagicFormulaTyre(mu=0.8), MagicFormulaTyre(mu=0.8, relaxation_length=0.05)])
def test_parameters_of_the_design_model_lead_the_tyre_models(tyre):
    model = TyreUnicycle(tyre=tyre)
    names = tuple(model.no_slip_model().params)
    assert tuple(model.params)[: len(names)] == names
