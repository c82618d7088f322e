"""Linear-stability metrics of a model's linearization (the columns of a linear sweep).

:meth:`appell.models.base.Model.linear_metrics` delegates here; the built-in vehicles' own
columns are computed by :func:`appell.analysis.linear_metrics`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = ["linear_metrics"]


def linear_metrics(
    model: Model, speeds: Any, controllers: Sequence[Any] | None = None, **operating_point: float
) -> dict[str, np.ndarray]:
    """``open_max_re``, ``n_unstable`` and ``closed_max_re`` of ``model`` at ``speeds``.

    Parameters
    ----------
    model : Model
        The model, linearized at ``model.operating_point(speed=v, **operating_point)``.
    speeds : array_like, shape (K,)
        Speeds of the operating points.
    controllers : sequence, optional
        One controller (with ``jacobian(x)``) or ``None`` per speed.
    **operating_point : float
        The other operating-point keywords.
    """
    v = np.atleast_1d(np.asarray(speeds, dtype=float))
    out = {k: np.full(len(v), np.nan) for k in ("open_max_re", "n_unstable", "closed_max_re")}
    cyclic = [model.state_names.index(c) for c in type(model).cyclic_coordinates if c in model.state_names]
    for k, speed in enumerate(v):
        x = model.operating_point(speed=float(speed), **operating_point)
        A, B = model.jacobian(x, np.zeros(model.n_inputs))
        ctrl = controllers[k] if controllers is not None else None
        K = None
        if ctrl is not None:
            # a law such as PD reads the model it is bound to (Controller.bind; the protocol
            # lives in appell.simulate, above the models, so it is recognised by its method)
            if callable(getattr(ctrl, "bind", None)):
                ctrl = ctrl.bind(model)
            K = np.asarray(ctrl.jacobian(x), dtype=float)
        keep, zero_tol = _reduced_rows(A, None if K is None else B @ K, cyclic)
        w = _nonzero_roots(A[np.ix_(keep, keep)], zero_tol)
        scale = max(1.0, float(np.max(np.abs(w)))) if len(w) else 1.0
        out["open_max_re"][k] = float(np.max(w.real)) if len(w) else 0.0
        out["n_unstable"][k] = float(np.sum(w.real > 1e-9 * scale))
        if K is not None:
            Acl = A + B @ K
            wc = _nonzero_roots(Acl[np.ix_(keep, keep)], zero_tol)
            out["closed_max_re"][k] = float(np.max(wc.real)) if len(wc) else 0.0
    return out


def _reduced_rows(A: np.ndarray, BK: np.ndarray | None, cyclic: list[int]) -> tuple[list[int], float]:
    """States of the reduced system and the tolerance of its structural zero roots.

    A cyclic coordinate whose column of ``A`` (and of ``B K``) is zero contributes a zero root
    and nothing else, so it is left out before the eigenvalues are taken: its Jordan chains
    (a wheel angle integrating a neutral speed) would otherwise scatter roots by
    ~sqrt(eps) ||A||, which for a stiff model (tyre forces) reaches slow physical roots. The
    reduced system's remaining zeros are simple (to ~eps ||A||); without declared cyclic
    coordinates the former relative tolerance 1e-6 stays.
    """
    n = A.shape[0]
    scale = max(1.0, float(np.max(np.abs(A))))
    cols = [i for i in cyclic if np.max(np.abs(A[:, i])) <= 1e-12 * scale]
    if BK is not None:
        cols = [i for i in cols if np.max(np.abs(BK[:, i])) <= 1e-12 * scale]
    if not cols:
        return list(range(n)), 1e-6
    return [i for i in range(n) if i not in cols], 1e-9


def _nonzero_roots(A: np.ndarray, tol: float) -> np.ndarray:
    w = np.linalg.eigvals(A)
    if not len(w):
        return w
    scale = max(1.0, float(np.max(np.abs(w))))
    return w[np.abs(w) > tol * scale]
