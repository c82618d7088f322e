"""A controller designed on the no-slip unicycle, applied to its tyre-contact variant (issue #14).

The seed paper's controllers (the PD law (72), eqs. 67-68, and the path follower of issue
#13) are designed on the rolling-without-slipping model of eqs. 10-11. The tyre-contact
unicycle (:class:`appell.models.tyre_unicycle.TyreUnicycle`) keeps eq. 54's fourteen
states first and appends the slip velocities (and lag states), so a law designed on the
no-slip model acts on the tyre model through that state map
(:meth:`~appell.models.tyre_unicycle.TyreUnicycle.to_no_slip`): the controller only sees
what it would measure on the no-slip model, and the slip is what it has not been told of.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from appell.control.base import Controller
from appell.errors import InvalidInputError

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = ["NoSlipDesign"]


class NoSlipDesign(Controller):
    """``u = k(t, x[:n])``: a law bound to the no-slip model, run on a model with more states.

    Parameters
    ----------
    inner : Controller
        A controller already bound to the no-slip model (e.g.
        ``PathFollower(...).bind(tyre_model.no_slip_model())``).
    state_names : tuple of str
        The states of the model ``inner`` was designed on; the target model must start
        with the same states in the same order.

    Notes
    -----
    Runs on the Python reference solvers (no compiled kernel): the inner kernel is
    generated for the no-slip model's state layout and motor rates.
    """

    name = "no-slip design"

    def __init__(self, inner: Controller, state_names: tuple[str, ...]) -> None:
        if not isinstance(inner, Controller):
            raise InvalidInputError(f"inner={inner!r} is not an appell Controller; bind one to the no-slip model.")
        self.inner = inner
        self.state_names = tuple(state_names)
        self.n_shared = len(self.state_names)

    def bind(self, model: Model) -> NoSlipDesign:
        """Check that ``model``'s states start with the design model's; the design is kept."""
        head = tuple(model.state_names[: self.n_shared])
        if head != self.state_names:
            raise InvalidInputError(
                f"{model.name!r} does not start with the states the controller was designed for "
                f"({', '.join(self.state_names)}); it starts with {', '.join(head)}."
            )
        return self

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Inputs at ``t = 0`` for the state(s) ``x``."""
        return self.law(0.0, x)

    def law(self, t: float, x: np.ndarray) -> np.ndarray:
        """The inner law at time ``t`` on the shared states of ``x``."""
        return np.asarray(self.inner.law(t, np.asarray(x, dtype=float)[..., : self.n_shared]), dtype=float)

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """``du/dx``: the inner law's Jacobian, zero for the states it does not see."""
        x = np.asarray(x, dtype=float)
        inner = np.asarray(self.inner.jacobian(x[: self.n_shared]), dtype=float)
        out = np.zeros((inner.shape[0], x.shape[-1]))
        out[:, : self.n_shared] = inner
        return out

    def compiled_reason(self) -> str:
        """Why it runs on the reference solver."""
        return f"{self.describe()} runs in Python (its kernel is generated for the no-slip model)"

    def describe(self) -> str:
        """One-line description."""
        return f"{self.inner.describe()} designed on the no-slip model"

    def __getattr__(self, item: str) -> Any:
        # path metrics and reports read attributes of the path follower (path, speed, ...)
        if item in ("inner", "state_names", "n_shared") or item.startswith("__"):
            raise AttributeError(item)
        return getattr(self.inner, item)
