"""Per-body Gibbs quantities of :class:`~appell.mechanics.AppellMethod` and symbolic helpers."""

from __future__ import annotations

import random
from typing import Any

import numpy as np
import sympy as sm
import sympy.physics.mechanics as me

__all__ = ["BodyGibbs"]

_t = me.dynamicsymbols._t


def _tan_form(expr: sm.Expr) -> sm.Expr:
    """Write ``sin(a)/cos(a)`` as ``tan(a)`` where ``1/cos(a)`` occurs (the paper's eq. 19)."""
    angles = {p.base.args[0] for p in expr.atoms(sm.Pow) if isinstance(p.base, sm.cos) and p.exp.is_negative}
    for a in angles:
        expr = expr.subs(sm.sin(a), sm.tan(a) * sm.cos(a))
    return expr


def _constant_rotated(D: sm.Matrix, J: sm.Matrix, trials: int = 3) -> bool:
    """Whether ``D J D^T`` is free of the time-dependent symbols (checked at random values).

    A numeric test is much cheaper than simplifying the product and decides whether an
    inertia matrix stays constant under a rotation (e.g. a disc about its axis).
    """
    dyn = sorted(me.find_dynamicsymbols(D) | me.find_dynamicsymbols(J), key=str)
    if not dyn:
        return True
    free = sorted((D.free_symbols | J.free_symbols) - {_t}, key=str)
    rng = random.Random(12345)
    base = {s: sm.Float(rng.uniform(0.5, 1.5)) for s in free}
    first = None
    for _ in range(trials):
        point = dict(base)
        point.update({d: sm.Float(rng.uniform(-3, 3)) for d in dyn})
        Dn = np.array(D.xreplace(point).evalf(), dtype=float)
        Jn = np.array(J.xreplace(point).evalf(), dtype=float)
        value = Dn @ Jn @ Dn.T
        if first is None:
            first = value
        elif np.max(np.abs(value - first)) > 1e-9 * (1 + np.max(np.abs(first))):
            return False
    return True


class BodyGibbs:
    """Kinematic quantities and acceleration energy of one body (each kept as an attribute).

    Parameters
    ----------
    name : str
        Name of the sympy body.
    frame : ReferenceFrame or None
        Frame in which the vectors below are resolved (one in which the body's
        inertia is constant, e.g. F2 for the wheel as in eq. 21).
    velocity, angular_velocity, acceleration, angular_acceleration : Matrix
        Column matrices (3x1) resolved in ``frame``, in terms of q, sigma and sigma'
        (eqs. 22–25, 28–32, 35–36).
    gibbs : Expr
        The full acceleration energy of the body.
    kinetic_energy : Expr
        The body's kinetic energy ``T`` (for the energy balance).
    """

    def __init__(
        self,
        name: str,
        frame: Any,
        velocity: sm.Matrix,
        angular_velocity: sm.Matrix,
        acceleration: sm.Matrix,
        angular_acceleration: sm.Matrix,
        gibbs: sm.Expr,
        kinetic_energy: sm.Expr,
    ) -> None:
        self.name = name
        self.frame = frame
        self.velocity = velocity
        self.angular_velocity = angular_velocity
        self.acceleration = acceleration
        self.angular_acceleration = angular_acceleration
        self.gibbs = gibbs
        self.kinetic_energy = kinetic_energy
