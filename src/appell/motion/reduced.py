"""The reduced system at a steady motion: its states, its linearization and its eigenvalues.

The reduced states are the non-cyclic states of a model (model order) followed by the
cyclic coordinates kept on request (the heading, for a feedback on the yaw error); the
linearization comes from the model's exact Jacobian at a :class:`~appell.motion.trim.Trim`.
Re-exported from :mod:`appell.motion.trim`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from appell.errors import InvalidInputError

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model
    from appell.motion.trim import Trim

__all__ = ["reduced_linearization", "reduced_state_names", "turn_stability"]


# ----------------------------------------------------------------------------- linearization
def reduced_state_names(model: Model, keep: Sequence[str] = ()) -> tuple[str, ...]:
    """Names of the reduced states: the non-cyclic states in model order, then ``keep``.

    Parameters
    ----------
    model : Model
        The model (its cyclic coordinates).
    keep : sequence of str, optional
        Cyclic coordinates to keep as states, appended in the given order.
    """
    cyclic = set(model.cyclic_coordinates)
    for k in keep:
        if k not in cyclic:
            raise InvalidInputError(
                f"keep={k!r} is not a cyclic coordinate of {model.name!r} "
                f"({', '.join(model.cyclic_coordinates)}); only cyclic coordinates can be kept."
            )
    return tuple(s for s in model.state_names if s not in cyclic) + tuple(keep)


def reduced_linearization(model: Model, trim: Trim, keep: Sequence[str] = ()) -> tuple[np.ndarray, np.ndarray]:
    """``(A, B)`` of the reduced system at a trim, from the model's exact Jacobian.

    The rows and columns are the non-cyclic states (model order) followed by the cyclic
    coordinates named in ``keep`` (their columns are zero; keeping the heading, with
    ``psi - Omega t`` as the state, lets a feedback on the yaw error close the loop).

    Parameters
    ----------
    model : Model
    trim : Trim
        From :func:`~appell.motion.trim.steady_turn`.
    keep : sequence of str
        Cyclic coordinates to keep as states (e.g. ``("psi",)``).

    Returns
    -------
    A : ndarray, shape (p, p)
    B : ndarray, shape (p, m)
    """
    names = reduced_state_names(model, keep)
    idx = [model.state_names.index(s) for s in names]
    A, B = model.jacobian(trim.state, trim.inputs)
    return A[np.ix_(idx, idx)], B[idx]


def turn_stability(model: Model, trim: Trim) -> np.ndarray:
    """Open-loop eigenvalues of the reduced system at a trim (1/s), largest real part first.

    Zero eigenvalues are structural (e.g. the flywheel rates ``sigma5, sigma6`` of the
    unicycle, whose rows are zero at zero input by eq. 52).

    Parameters
    ----------
    model : Model
        The model.
    trim : Trim
        A steady motion of it (:func:`~appell.motion.trim.steady_turn`).
    """
    A, _ = reduced_linearization(model, trim)
    w = np.linalg.eigvals(A)
    return w[np.lexsort((-w.imag, -w.real))]
