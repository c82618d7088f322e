"""A user-written law compiled into the solver loops: :class:`CompiledFunction`.

The function ``law(t, x, params) -> u`` must be numba-compilable (``nopython``) and
self-contained: its source is copied into the generated kernel module, where ``np`` and the
math functions (``sin``, ``cos``, ``sqrt``, ...) are available. It returns an array of the
model's inputs. ``params`` is a run-time float array (another parameter set compiles
nothing; a batch may vary it as ``gains=``). The Python reference calls the same function
(its ``py_func`` when it is already a numba dispatcher).
"""

from __future__ import annotations

import inspect
import re
import textwrap
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from appell.control.base import Controller, ControllerKernel, check_gain
from appell.errors import InvalidInputError

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = ["CompiledFunction"]

_CALL = """

@njit(**_JIT)
def control(t, x, p, g, u):
    r = _user_law(t, x, g)
    for i in range(N_INPUTS):
        u[i] = r[i]
"""


class CompiledFunction(Controller):
    """A numba-compilable law ``function(t, x, params) -> u``.

    Parameters
    ----------
    function : callable
        A plain function (or a numba dispatcher) defined in a source file.
    params : sequence of float
        The run-time array passed as ``params``.
    names : sequence of str, optional
        Names of the entries of ``params`` (to vary them in a batch with ``gains=``).

    Examples
    --------
    >>> def balance(t, x, params):
    ...     return np.array([0.0, params[0] * x[6] + params[1] * x[0], 0.0])
    >>> law = CompiledFunction(balance, [30.0, 15.0])  # doctest: +SKIP
    """

    name = "CompiledFunction"

    def __init__(self, function: Callable[..., Any], params: Sequence[float] = (), names: Sequence[str] = ()):
        self.function = function
        self.py_func = getattr(function, "py_func", function)
        labels = tuple(names) or tuple(f"params[{i}]" for i in range(len(params)))
        if len(labels) != len(params):
            raise InvalidInputError(f"names has {len(labels)} entries for {len(params)} params; give one each.")
        self.params = np.array([check_gain(n, v) for n, v in zip(labels, params)], dtype=float)
        self.gain_names = labels
        self.n_inputs: int | None = None
        self._source = self._kernel_source()

    def _kernel_source(self) -> str:
        try:
            src = textwrap.dedent(inspect.getsource(self.py_func))
        except (OSError, TypeError):
            raise InvalidInputError(
                f"the source of {self.py_func!r} is not available; define the law in a file "
                "(or use SymbolicController)."
            ) from None
        lines = src.splitlines()
        while lines and lines[0].lstrip().startswith("@"):
            lines.pop(0)
        head = re.match(r"def (\w+)\(", lines[0]) if lines else None
        if head is None:
            raise InvalidInputError(f"{self.py_func!r} is not a plain function definition (def name(t, x, params)).")
        body = "\n".join(lines)
        body = re.sub(rf"\b{head.group(1)}\(", "_user_law(", body)
        return "@njit(**_JIT)\n" + body + "\n" + _CALL

    def bind(self, model: Model) -> CompiledFunction:
        """Check the law's output size at the model's operating point."""
        try:
            x = np.zeros(model.n_states)
            u = np.asarray(self.py_func(0.0, x, self.params), dtype=float).reshape(-1)
        except Exception as exc:
            raise InvalidInputError(f"{self.describe()} failed at the zero state: {exc}") from None
        if u.shape != (model.n_inputs,):
            raise InvalidInputError(
                f"{self.describe()} returns {u.shape[0]} inputs; {type(model).__name__} has {model.n_inputs}."
            )
        self.n_inputs = model.n_inputs
        return self

    def law(self, t: float, x: np.ndarray) -> np.ndarray:
        """Inputs at time ``t`` and state ``x``, the form the solvers evaluate.

        Parameters
        ----------
        t : float
            Time (s).
        x : ndarray
            State, shape ``(n_states,)``, in the model's units (m, rad, m/s, rad/s).
        """
        return np.asarray(self.py_func(t, np.asarray(x, dtype=float), self.params), dtype=float)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Inputs ``u = k(x)`` for the state(s) ``x``."""
        x = np.asarray(x, dtype=float)
        if x.ndim == 1:
            return self.law(0.0, x)
        return np.stack([self.law(0.0, row) for row in x])

    def kernel(self) -> ControllerKernel:
        """The compiled form of the law, which the solvers inline (:class:`ControllerKernel`)."""
        return ControllerKernel(self._source, self.params, f"fn_{self.py_func.__name__}")

    def describe(self) -> str:
        """One-line description of the law."""
        return f"CompiledFunction({self.py_func.__name__})"
