"""The numeric equations of motion: one interface, an explicit and an implicit implementation.

The derivation is crossed to numbers once (generated, compiled functions); what is then
evaluated — ``x' = f(x, u)``, its Jacobians, the energy, the mass matrix and the solves of
the holonomic constraints — is a :class:`NumericEquations`:

* :class:`ExplicitEquations` evaluates the generated ``M``, ``F``, ``q'`` (eqs. 51, 19) and
  solves ``M sigma' = F``; its Jacobians are the generated symbolic derivatives where the
  derivation wrote them, else exact by the complex step;
* :class:`ImplicitEquations` assembles the Appell equations from the generated per-body
  pieces (:mod:`appell.mechanics._implicit_runtime`), with Jacobians by the complex step and
  Newton's method on the configuration constraints.

:class:`appell.models.base.Model` and :class:`appell.mechanics.AppellMethod` both evaluate
their equations through this interface; :func:`numeric_equations` is the one place where the
form picks the implementation. No sympy is imported here (a warm process evaluates cached
code without it).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from appell.mechanics import _implicit_runtime as rt

__all__ = ["ExplicitEquations", "ImplicitEquations", "NumericEquations", "numeric_equations", "state_layout"]

#: ``assemble(sigma_dot, qd) -> x'``: the state layout of the owner (pseudo-velocities first
#: for a model, eq. 54, unless it overrides the layout).
Assembler = Callable[[np.ndarray, np.ndarray], np.ndarray]


def state_layout(state_names: Sequence[str], sigma_names: Sequence[str]) -> np.ndarray | None:
    """Where each state's rate sits in the solved order ``[sigma'; q']``, or None when in place.

    The explicit form solves for the pseudo-velocities' rates and appends the coordinates'
    (and any added states') rates in their state order; a model whose state lists some
    pseudo-velocities after coordinates (the tyre unicycle's slip velocities, appended so
    that index-based laws keep working) reads ``x'[k] = solved[layout[k]]``.

    Parameters
    ----------
    state_names : sequence of str
        The model's state order.
    sigma_names : sequence of str
        Its pseudo-velocities, in the order of the solved ``sigma'``.
    """
    solved = [*sigma_names, *(n for n in state_names if n not in sigma_names)]
    layout = np.array([solved.index(n) for n in state_names], dtype=np.intp)
    return None if np.array_equal(layout, np.arange(len(layout))) else layout


class NumericEquations(ABC):
    """Numeric ``x' = f(x, u)`` of one system for a parameter vector ``p``.

    States ``x`` have shape ``(n,)`` or ``(N, n)`` in the owner's state order, inputs ``u``
    ``(m,)`` or ``(N, m)``; nothing is validated here (the owner checks its arguments once).
    """

    #: ``"explicit"`` or ``"implicit"``.
    form: str

    @abstractmethod
    def rhs(self, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
        """``x' = f(x, u)`` at one state or a batch.

        Parameters
        ----------
        x : ndarray, shape (n,) or (N, n)
            State(s) in the owner's state order.
        u : ndarray, shape (m,) or (N, m)
            Inputs (N m), one row per state.
        p : ndarray, shape (n_p,)
            Parameter values in the owner's parameter order (SI units).
        """

    @abstractmethod
    def jacobian(self, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(df/dx, df/du)`` at one state, shapes ``(n, n)`` and ``(n, m)``.

        Parameters
        ----------
        x : ndarray, shape (n,) or (N, n)
            State(s) in the owner's state order.
        u : ndarray, shape (m,) or (N, m)
            Inputs (N m), one row per state.
        p : ndarray, shape (n_p,)
            Parameter values in the owner's parameter order (SI units).
        """

    @abstractmethod
    def jacobian_batch(self, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(df/dx, df/du)`` at states ``(N, n)`` with inputs ``(N, m)``.

        Parameters
        ----------
        x : ndarray, shape (n,) or (N, n)
            State(s) in the owner's state order.
        u : ndarray, shape (m,) or (N, m)
            Inputs (N m), one row per state.
        p : ndarray, shape (n_p,)
            Parameter values in the owner's parameter order (SI units).
        """

    @abstractmethod
    def energy(self, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Total mechanical energy ``T + V`` and the power of the inputs, shape ``x.shape[:-1]``.

        Parameters
        ----------
        x : ndarray, shape (n,) or (N, n)
            State(s) in the owner's state order.
        u : ndarray, shape (m,) or (N, m)
            Inputs (N m), one row per state.
        p : ndarray, shape (n_p,)
            Parameter values in the owner's parameter order (SI units).
        """

    @abstractmethod
    def mass_matrix(self, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The mass matrix ``M(q)`` of eq. 51.

        Parameters
        ----------
        x : ndarray, shape (n,) or (N, n)
            State(s) in the owner's state order.
        p : ndarray, shape (n_p,)
            Parameter values in the owner's parameter order (SI units).
        """

    # ----------------------------------------------------------- holonomic constraints
    @property
    def n_holonomic(self) -> int:
        """Number of configuration constraints ``f_h(q) = 0`` (none in the explicit form)."""
        return 0

    @property
    def dependent_coordinates(self) -> list[int]:
        """State indices of the dependent coordinates."""
        return []

    def complete_configuration(self, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The state(s) with the dependent coordinates solved from ``f_h(q) = 0``.

        Parameters
        ----------
        x : ndarray, shape (n,) or (N, n)
            State(s) in the owner's state order.
        p : ndarray, shape (n_p,)
            Parameter values in the owner's parameter order (SI units).
        """
        return np.array(x, copy=True)

    def configuration_residual(self, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Residuals ``f_h(q)``, shape ``(..., n_h)``.

        Parameters
        ----------
        x : ndarray, shape (n,) or (N, n)
            State(s) in the owner's state order.
        p : ndarray, shape (n_p,)
            Parameter values in the owner's parameter order (SI units).
        """
        return np.zeros(x.shape[:-1] + (0,))

    def dependent_speeds(self, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        """All speeds, independent then dependent.

        Parameters
        ----------
        x : ndarray, shape (n,) or (N, n)
            State(s) in the owner's state order.
        p : ndarray, shape (n_p,)
            Parameter values in the owner's parameter order (SI units).
        """
        raise NotImplementedError  # pragma: no cover - each form defines it

    def fold_dependent(self, A: np.ndarray, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        """``A`` on the constraint manifold (dependent-coordinate columns folded in).

        Parameters
        ----------
        A : ndarray, shape (n, n)
            A matrix over the states (e.g. the Jacobian ``df/dx``).
        x : ndarray, shape (n,) or (N, n)
            State(s) in the owner's state order.
        p : ndarray, shape (n_p,)
            Parameter values in the owner's parameter order (SI units).
        """
        return A


class ExplicitEquations(NumericEquations):
    """The explicit form: generated ``M``, ``F``, ``q'`` and ``M sigma' = F`` solved numerically.

    Parameters
    ----------
    core : callable
        ``core(x, u, p) -> (M, F, qd)`` on batches (the generated array code).
    assemble : callable
        ``assemble(sigma_dot, qd) -> x'`` in the owner's state order.
    n_sigma : int
        Number of pseudo-velocities (the first states of the default layout).
    n_inputs : int
        Number of inputs.
    core_scalar : callable, optional
        The same for one state (scalar ``math`` code, faster for one state).
    jacobians : callable, optional
        ``jacobians(x, u, s, p) -> (M, d(F - M s)/dx, dF/du, dqd/dx)``; without it the
        Jacobians are taken by the complex step of :meth:`rhs` (``core`` must be complex-safe).
    energy : callable, optional
        ``energy(x, u, p) -> (E, P)``.
    layout : ndarray of int, optional
        The owner's state order over the assembled ``[sigma'; q']`` (:func:`state_layout`):
        the rates and the Jacobians' rows are taken in that order; None keeps them.
    """

    form = "explicit"

    def __init__(
        self,
        core: Callable[..., Any],
        assemble: Assembler,
        n_sigma: int,
        n_inputs: int,
        *,
        core_scalar: Callable[..., Any] | None = None,
        jacobians: Callable[..., Any] | None = None,
        energy: Callable[..., Any] | None = None,
        layout: np.ndarray | None = None,
    ) -> None:
        self.layout = layout
        self.core = core
        self.core_scalar = core_scalar
        self.jacobians = jacobians
        self.energy_function = energy
        self.assemble = assemble
        self.n_sigma = n_sigma
        self.n_inputs = n_inputs

    def rhs(self, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
        """See :meth:`NumericEquations.rhs`."""
        if x.ndim == 1 and u.ndim == 1 and self.core_scalar is not None:
            M, F, qd = self.core_scalar(x, u, p)
            return self._in_state_order(self.assemble(np.linalg.solve(M, F), qd))
        if x.ndim == 1 and u.ndim == 2:
            x = np.broadcast_to(x, u.shape[:-1] + x.shape)
        M, F, qd = self.core(x, u, p)
        sigma_dot = np.linalg.solve(M, F[..., None])[..., 0]
        return self._in_state_order(self.assemble(sigma_dot, qd))

    def _in_state_order(self, xdot: np.ndarray) -> np.ndarray:
        return xdot if self.layout is None else xdot[..., self.layout]

    def jacobian(self, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The generated derivatives: ``dsigma'/dx = M^-1 d(F - M s)/dx`` at ``s = sigma'(x, u)``.

        Correct at operating points with nonzero pseudo-velocities and at states that are not
        equilibria; the rows are ``[sigma'; q']`` (the default layout).
        """
        if self.jacobians is None:
            return rt.complex_step_jacobian(lambda X, U: self.rhs(X, U, p), x, u)
        M, F, _qd = self.core(x, u, p)
        s = np.linalg.solve(M, F)
        M2, dr_dx, dF_du, dqd_dx = self.jacobians(x, u, s, p)
        A_s = np.linalg.solve(M2, dr_dx)
        B_s = np.linalg.solve(M2, dF_du)
        n, m, n_s = x.shape[-1], u.shape[-1], len(s)
        A = np.zeros((n, n))
        B = np.zeros((n, m))
        A[:n_s] = A_s
        A[n_s:] = dqd_dx
        B[:n_s] = B_s
        if self.layout is not None:
            return A[self.layout], B[self.layout]
        return A, B

    def jacobian_batch(self, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """See :meth:`NumericEquations.jacobian_batch`."""
        if self.jacobians is None:
            pairs = [self.jacobian(xi, ui, p) for xi, ui in zip(x, u)]
            return np.array([a for a, _ in pairs]), np.array([b for _, b in pairs])
        M, F, _qd = self.core(x, u, p)
        s = np.linalg.solve(M, F[..., None])[..., 0]
        M2, dr_dx, dF_du, dqd_dx = self.jacobians(x, u, s, p)
        n_s = s.shape[-1]
        n, m = x.shape[-1], u.shape[-1]
        A = np.zeros((len(x), n, n))
        B = np.zeros((len(x), n, m))
        A[:, :n_s] = np.linalg.solve(M2, dr_dx)
        A[:, n_s:] = dqd_dx
        B[:, :n_s] = np.linalg.solve(M2, dF_du)
        if self.layout is not None:
            return A[:, self.layout], B[:, self.layout]
        return A, B

    def energy(self, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """See :meth:`NumericEquations.energy`."""
        if self.energy_function is None:
            raise NotImplementedError("these explicit equations were generated without the energy.")
        E, P = self.energy_function(x, u, p)
        return E[..., 0], P[..., 0]

    def mass_matrix(self, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        """See :meth:`NumericEquations.mass_matrix`."""
        M, _, _ = self.core(x, np.zeros(x.shape[:-1] + (self.n_inputs,)), p)
        return M  # type: ignore[no-any-return]

    def dependent_speeds(self, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        """See :meth:`NumericEquations.dependent_speeds`."""
        return np.array(x[..., : self.n_sigma], copy=True)


class ImplicitEquations(NumericEquations):
    """The implicit form: the per-body pieces assembled numerically (complex-safe).

    Parameters
    ----------
    functions : ImplicitFunctions
        The compiled generated functions and their layout
        (:class:`appell.mechanics._implicit_runtime.ImplicitFunctions`).
    """

    form = "implicit"

    def __init__(self, functions: rt.ImplicitFunctions) -> None:
        self.functions = functions

    def rhs(self, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
        """See :meth:`NumericEquations.rhs`."""
        return rt.implicit_rhs(self.functions, x, u, p)

    def jacobian(self, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact to round-off by the complex step on the assembly."""
        return rt.complex_step_jacobian(lambda X, U: rt.implicit_rhs(self.functions, X, U, p), x, u)

    def jacobian_batch(self, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """See :meth:`NumericEquations.jacobian_batch`."""
        pairs = [self.jacobian(xi, ui, p) for xi, ui in zip(x, u)]
        n, m = x.shape[-1], u.shape[-1]
        A = np.array([a for a, _ in pairs]).reshape(len(x), n, n)
        B = np.array([b for _, b in pairs]).reshape(len(x), n, m)
        return A, B

    def energy(self, x: np.ndarray, u: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """See :meth:`NumericEquations.energy`."""
        return rt.implicit_energy(self.functions, x, u, p)

    def mass_matrix(self, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        """See :meth:`NumericEquations.mass_matrix`."""
        return rt.implicit_mass_matrix(self.functions, x, p)

    @property
    def n_holonomic(self) -> int:
        """See :meth:`NumericEquations.n_holonomic`."""
        return int(self.functions.layout["n_h"])

    @property
    def dependent_coordinates(self) -> list[int]:
        """See :meth:`NumericEquations.dependent_coordinates`."""
        return [int(i) for i in np.atleast_1d(self.functions.layout["q_dep_idx"])]

    def complete_configuration(self, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        """See :meth:`NumericEquations.complete_configuration`."""
        return rt.complete_configuration(self.functions, x, p)

    def configuration_residual(self, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        """See :meth:`NumericEquations.configuration_residual`."""
        return rt.configuration_residual(self.functions, x, p)

    def dependent_speeds(self, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        """See :meth:`NumericEquations.dependent_speeds`."""
        return rt.dependent_speeds(self.functions, x, p)

    def fold_dependent(self, A: np.ndarray, x: np.ndarray, p: np.ndarray) -> np.ndarray:
        """See :meth:`NumericEquations.fold_dependent`."""
        return rt.fold_dependent(self.functions, A, x, p)


def numeric_equations(
    functions: Mapping[str, Any],
    assemble: Assembler,
    n_sigma: int,
    n_inputs: int,
    layout: np.ndarray | None = None,
) -> NumericEquations:
    """The equations of a generated function set: the one choice between the two forms.

    Parameters
    ----------
    functions : mapping
        ``{"implicit": ImplicitFunctions}`` for the implicit form; the explicit form's
        ``core`` (and optionally ``core_scalar``, ``jacobians``, ``energy``) otherwise.
    assemble : callable
        The explicit form's state layout, ``assemble(sigma_dot, qd) -> x'``.
    n_sigma, n_inputs : int
        Numbers of pseudo-velocities and of inputs.
    layout : ndarray of int, optional
        The explicit form's state order over ``[sigma'; q']`` (:func:`state_layout`).
    """
    implicit = functions.get("implicit")
    if implicit is not None:
        return ImplicitEquations(implicit)
    return ExplicitEquations(
        functions["core"],
        assemble,
        n_sigma,
        n_inputs,
        core_scalar=functions.get("core_scalar"),
        jacobians=functions.get("jacobians"),
        energy=functions.get("energy"),
        layout=layout,
    )
