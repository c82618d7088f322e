"""The compiled law stepped from Python, rounded as its exported C: the twin of software in the loop.

A loop with quantized sensors and an estimator is sensitive to the last bit: a reading that
moves by one rounding can cross a quantization step, and two runs part (the compiled run
against itself with the start moved by 1e-15 rad does so within 2 s). To compare the exported
C with appell over a whole run, both must round alike and be integrated by the same loop:

* :func:`ieee_source` — a controller kernel's source with IEEE rounding everywhere (no fused
  multiply-adds, no reassociation: what the C's ``-ffp-contract=off`` build does) and the
  filter's model a strict copy of the model's rhs (``_ekf_frhs``);
* :class:`PythonTwin` — that kernel compiled and called once per step from Python, as
  :class:`~appell.export.build.CController` calls the C: ``simulate`` runs both on the same
  reference loop, so the plant is integrated by the same code and only the laws are compared.

:class:`~appell.export._ekf.SimulatedReadings` reads the sensors with the same IEEE source, so
the C and the twin read the same readings.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from appell.errors import InvalidInputError
from appell.simulate.controller import Controller, as_controller
from appell.simulate.jit.module import call, run_module

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = ["PythonTwin", "ieee_source", "python_twin"]

#: The estimator's options line (reassociation speeds its covariance algebra) and the
#: filter's model line of :mod:`appell.estimation.kernel`, replaced in the IEEE source.
_EKF_OPTIONS = '_EKF_JIT = dict(_JIT, fastmath={"contract", "reassoc"})'
_FILTER_MODEL = "_ekf_frhs = rhs\n"


def ieee_source(model: Model, source: str) -> str:
    """``source`` (a controller kernel) with IEEE rounding and a strict copy of the filter's rhs.

    Parameters
    ----------
    model : Model
        The model whose rhs the filter (if any) predicts with.
    source : str
        The kernel's numba source (``Controller.kernel().source``).
    """
    out = "_JIT = dict(_JIT, fastmath=False)  # IEEE rounding, as the exported C's build\n" + source
    if _FILTER_MODEL in out:
        if _EKF_OPTIONS not in out:  # pragma: no cover - the estimator's kernel changed its options line
            raise InvalidInputError("the estimator kernel's options line is not the one appell.export knows.")
        strict = type(model).rhs_kernel_source().replace("def rhs(", "def _ekf_frhs(", 1)
        out = out.replace(_EKF_OPTIONS, "_EKF_JIT = _JIT").replace(_FILTER_MODEL, strict + "\n")
    return out


class PythonTwin(Controller):
    """A compiled controller's kernel, IEEE-rounded, called once per step from Python (input held).

    Parameters
    ----------
    model : Model
        The model the controller is bound to.
    controller : Controller
        A controller with a compiled kernel (e.g. a ``Sampled`` law with an ``EKF``).
    """

    name = "PythonTwin"
    hold_input = True

    def __init__(self, model: Model, controller: Any) -> None:
        bound = as_controller(controller, model)
        kernel = bound.kernel()
        if kernel is None:
            raise InvalidInputError(f"controller {bound.describe()} has no compiled kernel to step.")
        self.model = model
        self.controller = bound
        self.gains = np.ascontiguousarray(kernel.gains, dtype=float)
        self.module = run_module(model, "", "twin", ieee_source(model, kernel.source), f"twin_{kernel.tag}")
        self.p = np.ascontiguousarray(model.p, dtype=float)
        self._g = self.gains.copy()
        self._log: dict[float, np.ndarray] = {}

    def bind(self, model: Model) -> PythonTwin:
        """A fresh twin (its own memory) for ``model``."""
        return PythonTwin(model, self.controller)

    def law(self, t: float, x: np.ndarray) -> np.ndarray:
        """The command at time ``t`` (s) and state ``x``: one kernel call, or the one already made at ``t``.

        Parameters
        ----------
        t : float
            Time (s).
        x : ndarray
            State, shape ``(n_states,)``, in the model's units.
        """
        known = self._log.get(float(t))
        if known is not None:
            return known.copy()
        if t == 0.0:  # a run starts: the kernel's memory from its initial row
            self._g = self.gains.copy()
            self._log.clear()
        u = np.zeros(self.model.n_inputs)
        call(self.module, "control", float(t), np.ascontiguousarray(x, dtype=float), self.p, self._g, u)
        self._log[float(t)] = u
        return u.copy()

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Inputs at ``t = 0`` for the state ``x`` (a fresh memory)."""
        self._log.clear()
        return self.law(0.0, np.asarray(x, dtype=float))

    def describe(self) -> str:
        """One-line description."""
        return f"PythonTwin({self.controller.describe()})"


def python_twin(model: Model, controller: Any) -> PythonTwin:
    """The twin of an exported controller: its kernel with the C's rounding, stepped from Python.

    Parameters
    ----------
    model : Model
        The model.
    controller : Controller
        The controller that was exported.
    """
    return PythonTwin(model, controller)
