"""A controller designed on the no-slip unicycle, applied to its tyre-contact variant (issue #14).

The seed paper's controllers (the PD law (72), eqs. 67-68, and the path follower of issue
#13) are designed on the rolling-without-slipping model of eqs. 10-11. The tyre-contact
unicycle (:class:`appell.models.tyre_unicycle.TyreUnicycle`) keeps eq. 54's fourteen
states first and appends the slip velocities (and lag states), so a law designed on the
no-slip model acts on the tyre model through that state map
(:meth:`~appell.models.tyre_unicycle.TyreUnicycle.to_no_slip`): the controller only sees
what it would measure on the no-slip model, and the slip is what it has not been told of.

The law keeps its compiled kernel (:meth:`NoSlipDesign.kernel`), so the solvers stay
compiled on the tyre model: a kernel that reads only the shared states (literal indices
``x[i]`` below the shared count, or, for the path follower, the state indices stored in
its run-time array ``g``) and the shared leading model parameters is used as it is; any
other kernel is wrapped in one that hands it a copy of the shared states.
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING, Any

import numpy as np

from appell.control.base import Controller, ControllerKernel
from appell.errors import InvalidInputError

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = ["NoSlipDesign", "shared_state_indices"]

#: Literal state reads ``x[3]`` in a kernel's source.
_LITERAL_X = re.compile(r"(?<![A-Za-z0-9_])x\[(\d+)\]")
#: Literal parameter reads ``p[3]`` in a kernel's source.
_LITERAL_P = re.compile(r"(?<![A-Za-z0-9_])p\[(\d+)\]")

_WRAPPER = """
@njit(**_JIT)
def control(t, x, p, g, u):
    \"\"\"The law designed on the first {n} states, given a copy of them.\"\"\"
    xs = np.empty({n})
    for i in range({n}):
        xs[i] = x[i]
    _inner_control(t, xs, p, g, u)
"""


def shared_state_indices(inner: Controller, source: str, gains: np.ndarray) -> list[int] | None:
    """The state indices a kernel reads, or ``None`` when they cannot be read off.

    The literal ``x[i]`` of the source, and, for a
    :class:`~appell.control.pathfollow.PathFollower`, the lean, heading and position
    indices of its header (``g[9:13]``) and its non-cyclic states (``g[24:24 + nr - 2]``),
    through which its kernel reads every other state (``x[int(g[...])]``). A kernel that
    indexes ``x`` any other way, or loops over ``N_STATES``, gives ``None``.

    Parameters
    ----------
    inner : Controller
        The controller designed on the no-slip model.
    source : str
        The source of its compiled kernel (``control(t, x, p, g, u)``).
    gains : ndarray
        Its run-time array ``g`` (for a path follower: the header with the state indices).
    """
    from appell.control.pathfollow import HEADER, PathFollower

    literal = [int(i) for i in _LITERAL_X.findall(source)]
    if "N_STATES" in source:
        return None
    dynamic = re.findall(r"(?<![A-Za-z0-9_])x\[(?!\d+\])", source)
    if not dynamic:
        return literal
    if not isinstance(inner, PathFollower):
        return None
    g = np.asarray(gains, dtype=float)
    nr = int(g[6])
    via_g = [int(v) for v in g[9:13]] + [int(v) for v in g[HEADER : HEADER + nr - 2]]
    return literal + via_g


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
    :meth:`kernel` is the inner kernel itself when it reads only the shared states and
    the model's leading parameters are the design model's (as for the tyre unicycle,
    whose Table 2 parameters come first and whose tyre fields are appended), so the
    solvers inline it unchanged; otherwise a wrapper copies the shared states first.
    """

    name = "no-slip design"

    def __init__(self, inner: Controller, state_names: tuple[str, ...]) -> None:
        if not isinstance(inner, Controller):
            raise InvalidInputError(f"inner={inner!r} is not an appell Controller; bind one to the no-slip model.")
        self.inner = inner
        # a held input (zero-order hold) stays held: the kernel is the inner one
        self.hold_input = bool(getattr(inner, "hold_input", False))
        self.state_names = tuple(state_names)
        self.n_shared = len(self.state_names)
        self.target: Model | None = None

    def bind(self, model: Model) -> NoSlipDesign:
        """Check that ``model``'s states start with the design model's; the design is kept."""
        head = tuple(model.state_names[: self.n_shared])
        if head != self.state_names:
            raise InvalidInputError(
                f"{model.name!r} does not start with the states the controller was designed for "
                f"({', '.join(self.state_names)}); it starts with {', '.join(head)}."
            )
        self.target = model
        return self

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Inputs at ``t = 0`` for the state(s) ``x``."""
        return self.law(0.0, x)

    def law(self, t: float, x: np.ndarray) -> np.ndarray:
        """The inner law at time ``t`` on the shared states of ``x``.

        Parameters
        ----------
        t : float
            Time (s).
        x : ndarray
            State of the model it drives, shape ``(..., n_states)``; the inner law reads its first
            ``n_shared`` entries, the states shared with the no-slip model.
        """
        return np.asarray(self.inner.law(t, np.asarray(x, dtype=float)[..., : self.n_shared]), dtype=float)

    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """``du/dx``: the inner law's Jacobian, zero for the states it does not see."""
        x = np.asarray(x, dtype=float)
        inner = np.asarray(self.inner.jacobian(x[: self.n_shared]), dtype=float)
        out = np.zeros((inner.shape[0], x.shape[-1]))
        out[:, : self.n_shared] = inner
        return out

    def kernel(self) -> ControllerKernel | None:
        """The inner kernel on the shared states: as it is, or wrapped (see the class notes).

        ``None`` (the reference solver) when the inner law has no kernel, when the
        controller is not bound to a model yet, or when the target model's parameters do
        not start with the design model's (the kernel reads ``p`` by the design's indices).
        """
        return self._kernel()[0]

    def _kernel(self) -> tuple[ControllerKernel | None, str | None]:
        inner = self.inner.kernel()
        if inner is None:
            return None, f"{self.describe()} runs in Python (the inner law has no compiled form)"
        design = getattr(self.inner, "model", None)
        if self.target is None:
            return None, f"{self.describe()} is not bound to a model; bind it first"
        used_p = [int(i) for i in _LITERAL_P.findall(inner.source)]
        if design is not None:
            names = tuple(design.params)
            if tuple(self.target.params)[: len(names)] != names:
                return None, (
                    f"{self.describe()} runs in Python ({self.target.name}'s parameters do not start with "
                    f"{design.name}'s, which its kernel reads by index)"
                )
        elif any(i >= len(self.target.params) for i in used_p):  # pragma: no cover - defensive
            return None, f"{self.describe()} runs in Python (its kernel reads parameters the model lacks)"
        used = shared_state_indices(self.inner, inner.source, inner.gains)
        if used is not None and all(0 <= i < self.n_shared for i in used):
            return inner, None
        if "N_STATES" in inner.source:
            return None, f"{self.describe()} runs in Python (its kernel loops over N_STATES of the design model)"
        src = inner.source.replace("def control(", "def _inner_control(", 1)
        wrapped = src + "\n" + _WRAPPER.format(n=self.n_shared)
        tag = f"noslip{self.n_shared}-{inner.tag}"
        return ControllerKernel(wrapped, inner.gains, tag, inner.allocation_free, inner.calls_rhs), None

    def compiled_reason(self) -> str | None:
        """Why it runs on the reference solver (``None`` when it has a kernel)."""
        return self._kernel()[1]

    def describe(self) -> str:
        """One-line description."""
        return f"{self.inner.describe()} designed on the no-slip model"

    def __getattr__(self, item: str) -> Any:
        # path metrics and reports read attributes of the path follower (path, speed, ...)
        if item in ("inner", "state_names", "n_shared", "target") or item.startswith("__"):
            raise AttributeError(item)
        return getattr(self.inner, item)
