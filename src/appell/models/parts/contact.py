"""What a contact contributes to a model's derivation: constraints, loads, speeds, closing steps.

A wheeled model describes its bodies once and hands the wheel-ground interface
(:class:`WheelGround`) to its contact component (:mod:`appell.models.components`); the
contact answers with :class:`ContactTerms` — the constraints it imposes or the slip speeds
and loads it adds — which the model passes to its :class:`~appell.mechanics.AppellMethod`.
The derivation part (:mod:`appell.models.parts.derivation`) then asks the contact for its
symbolic extras, its closing step (a tyre law inserted, the normal force eliminated), its
residual for the Jacobians and the extra functions it generates.

The functions here are the tyre contact's steps (issue #14; Pacejka 2012): rolling
without slipping needs none of them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.parts.derivation import SymbolicResult
    from appell.models.tyre import TyreLaw

__all__ = [
    "CONTACT_OUTPUTS",
    "LAG_STATE_NAMES",
    "ContactTerms",
    "WheelGround",
    "close_tyre_derivation",
    "factored_residual",
    "no_slip_terms",
    "tyre_contact_source",
    "tyre_extras",
    "tyre_terms",
]

#: the lag states of a tyre with relaxation length (Pacejka 2012, ch. 7)
LAG_STATE_NAMES = ("kappa_lag", "s_y_lag")
#: outputs of the generated ``contact(x, u, s, p)`` function, in order
CONTACT_OUTPUTS = ("N", "F_x", "F_y", "kappa", "s_y", "V_cx", "M_roll", "P_slip", "P_roll")


@dataclass(frozen=True)
class WheelGround:
    """The wheel-ground interface of a model's mechanics (sympy.physics.mechanics objects).

    Attributes
    ----------
    ground : ReferenceFrame
        The inertial frame (``F0``), ``z`` up.
    origin : Point
        A fixed point of the ground.
    heading : ReferenceFrame
        The frame of the wheel's heading in the ground plane (``F1``: ``x`` forward, ``y`` left).
    wheel_plane : ReferenceFrame
        The frame of the wheel's plane (``F2``: ``z`` from the contact to the centre).
    wheel : ReferenceFrame
        The frame fixed in the wheel.
    centre : Point
        The wheel's centre (``G``).
    contact_point : Point
        The wheel's material point at the contact (``P``), its velocity set.
    radius : Symbol
        The wheel's radius.
    no_slip : sequence of Expr
        The velocity constraints of rolling without slipping (eqs. 10-11).
    """

    ground: Any
    origin: Any
    heading: Any
    wheel_plane: Any
    wheel: Any
    centre: Any
    contact_point: Any
    radius: Any
    no_slip: Sequence[Any]


@dataclass(frozen=True)
class ContactTerms:
    """What a contact adds to the model's :class:`~appell.mechanics.AppellMethod`.

    Attributes
    ----------
    speeds : list
        Extra pseudo-velocities (dynamicsymbols), appended to the model's state.
    definitions : list
        Their definitions (one expression per speed).
    loads : list
        Extra applied loads ``(point or frame, vector)``.
    nonholonomic : list
        The velocity constraints the contact imposes.
    wheel : WheelGround
        The interface the terms were made for (for the contact's symbolic extras).
    """

    speeds: list[Any] = field(default_factory=list)
    definitions: list[Any] = field(default_factory=list)
    loads: list[Any] = field(default_factory=list)
    nonholonomic: list[Any] = field(default_factory=list)
    wheel: WheelGround | None = None


def no_slip_terms(wheel: WheelGround) -> ContactTerms:
    """Rolling without slipping: the interface's own constraints, nothing else."""
    return ContactTerms(nonholonomic=list(wheel.no_slip), wheel=wheel)


def tyre_terms(wheel: WheelGround) -> ContactTerms:
    """Slip velocities instead of the no-slip constraints, and the tyre's loads.

    The longitudinal and lateral velocities of the material contact point along the heading,
    ``v_sx``, ``v_sy``, become pseudo-velocities; the contact force ``F_x_c x1 + F_y_c y1`` at
    the contact point and the rolling-resistance moment ``M_roll_c y1`` on the wheel carry
    plain symbols, replaced by the tyre law in :func:`close_tyre_derivation`.
    """
    import sympy as sm
    import sympy.physics.mechanics as me

    v_sx, v_sy = me.dynamicsymbols("v_sx v_sy")
    F_x, F_y, M_roll = sm.symbols("F_x_c F_y_c M_roll_c")
    v_P = wheel.contact_point.vel(wheel.ground)
    h = wheel.heading
    return ContactTerms(
        speeds=[v_sx, v_sy],
        definitions=[v_P.dot(h.x), v_P.dot(h.y)],
        loads=[
            (wheel.contact_point, F_x * h.x + F_y * h.y),  # tyre force at the material contact point
            (wheel.wheel, M_roll * h.y),  # rolling resistance (normal force ahead of P)
        ],
        wheel=wheel,
    )


def tyre_extras(method: Any, wheel: WheelGround, to_plain: Any) -> dict[str, Any]:
    """Symbolic quantities the tyre law and the energy balance need (plain symbols).

    The vertical momentum rate of all bodies (the normal force), the ``sigma'`` symbols, the
    forward speed of the geometric contact centre ``V_cx``, the wheel's rolling rate, the
    input-power matrix and the coordinate order.

    Parameters
    ----------
    method : AppellMethod
        The derived method (explicit form).
    wheel : WheelGround
        The interface its tyre terms were made for.
    to_plain : callable
        Dynamicsymbols to the model's plain symbols.
    """
    import sympy as sm

    g = wheel.ground
    # geometric contact point: moves with the wheel-plane frame, not with the wheel
    C = wheel.centre.locatenew("C", -wheel.radius * wheel.wheel_plane.z)
    v_C = C.pos_from(wheel.origin).dt(g)
    V_cx = method._trig_linear(method._to_sigma(v_C.dot(wheel.heading.x)))
    omega_roll = method._trig_linear(method._to_sigma(wheel.wheel.ang_vel_in(g).dot(wheel.heading.y)))
    z0 = method.frame.z
    vertical = sm.S.Zero
    for bg, body in zip(method.body_gibbs, method.bodies):
        z_ef = sm.Matrix([z0.dot(bg.frame.x), z0.dot(bg.frame.y), z0.dot(bg.frame.z)])
        vertical += body.mass * (bg.acceleration.T * z_ef)[0]
    return {
        "vertical_momentum_rate": to_plain(vertical),
        "sigmadot_symbols": list(method._sd),
        "V_cx": to_plain(V_cx),
        "omega_roll": to_plain(omega_roll),
        "input_power_matrix": to_plain(method.pseudo_forces.jacobian(method.inputs)),
        "qdot_order": [str(s.func) for s in method.q],
    }


def close_tyre_derivation(sym: SymbolicResult, law_class: type[TyreLaw], lagged: bool, names: Sequence[str]) -> None:
    """Insert the tyre law into the derivation, add the lag states, eliminate the normal force.

    The law's coefficients are the model parameters (symbols), so a changed law value
    changes only the parameter vector of the generated code. All laws give forces
    proportional to the normal force, ``Pi = Pi0 + N pi``, and N is linear in ``sigma'``
    (``N = n0 + n . sigma'``), so ``(M - pi n^T) sigma' = F0 + pi n0`` (same size). ``sym`` is
    changed in place.

    Parameters
    ----------
    sym : SymbolicResult
        The derivation with the contact loads as plain symbols (:func:`tyre_terms`).
    law_class : type of TyreLaw
        The law family (its :meth:`~appell.models.tyre.TyreLaw.coefficients`).
    lagged : bool
        Whether the slips reach the law through relaxation-length lags.
    names : sequence of str
        The model's parameter names, in the order of ``sym.params``.
    """
    import sympy as sm

    ex = sym.extras
    P = {name: sym.params[i] for i, name in enumerate(names)}
    st = {s.name: s for s in sym.state}
    F_x, F_y, M_roll = sm.symbols("F_x_c F_y_c M_roll_c")
    N = sm.Symbol("N_c")
    sd = ex.pop("sigmadot_symbols")

    V_cx = ex["V_cx"]
    V_ref = sm.sqrt(V_cx**2 + P["low_speed"] ** 2)
    kappa = -st["v_sx"] / V_ref
    s_y = -st["v_sy"] / V_ref
    camber = -st["theta"]
    if lagged:
        # first-order lags sigma s_lag' + V_ref s_lag = V_ref s (Pacejka 2012, ch. 7)
        lag = [sm.Symbol(n) for n in LAG_STATE_NAMES]
        sym.state = [*sym.state, *lag]
        sigma_r = P["relaxation_length"]
        rates = [(-st["v_sx"] - V_ref * lag[0]) / sigma_r, (-st["v_sy"] - V_ref * lag[1]) / sigma_r]
        sym.qdot = sm.Matrix([*sym.qdot, *rates])
        fx, fy = law_class.coefficients(lag[0], lag[1], camber, P, lib=sm)
    else:
        fx, fy = law_class.coefficients(kappa, s_y, camber, P, lib=sm)
    m_roll = -P["rolling_resistance"] * P["R"] * sm.tanh(P["R"] * st["sigma2"] / P["low_speed"])
    load = {F_x: N * fx, F_y: N * fy, M_roll: N * m_roll}
    forcing = sym.forcing.xreplace(load)
    pi = forcing.diff(N)
    f0 = forcing.xreplace({N: 0})
    m_tot = P["m_w"] + P["m"] + P["m_b"] + P["m_s"]
    vert = ex.pop("vertical_momentum_rate")
    n_row = sm.Matrix([[vert.diff(d) for d in sd]])
    n0 = m_tot * P["g"] + vert.xreplace({d: 0 for d in sd})
    # kept factored for the Jacobian: F - M s = F0 - M0 s + pi N(s)
    ex["factored"] = {"M0": sym.mass_matrix, "F0": f0, "pi": pi, "n_row": n_row, "n0": n0}
    sym.mass_matrix = sym.mass_matrix - pi * n_row
    sym.forcing = f0 + pi * n0
    sym.pseudo_forces = sym.pseudo_forces.xreplace(load)
    s = sm.Matrix(sm.symbols(f"_sd0:{len(sd)}"))
    N_expr = n0 + (n_row * s)[0]
    F_x_e, F_y_e, M_roll_e = N_expr * fx, N_expr * fy, N_expr * m_roll
    ex["contact"] = {
        "N": N_expr,
        "F_x": F_x_e,
        "F_y": F_y_e,
        "kappa": kappa,
        "s_y": s_y,
        "V_cx": V_cx,
        "M_roll": M_roll_e,
        "P_slip": F_x_e * st["v_sx"] + F_y_e * st["v_sy"],
        "P_roll": M_roll_e * ex["omega_roll"],
    }
    ex["contact_args"] = list(s)


def factored_residual(sym: SymbolicResult, sdot: Any) -> Any:
    """``F - M s`` in factored form, shorter to differentiate than with the eliminated ``M - pi n^T``.

    ``F0 - M0 s + pi (n0 + n.s)`` equals ``F - M s`` (the normal force eliminated).

    Parameters
    ----------
    sym : SymbolicResult
        A derivation closed by :func:`close_tyre_derivation`.
    sdot : Matrix
        The ``sigma'`` symbols of the residual.
    """
    fac = sym.extras["factored"]
    normal = fac["n0"] + (fac["n_row"] * sdot)[0]
    return fac["F0"] - fac["M0"] * sdot + fac["pi"] * normal


def tyre_contact_source(sym: SymbolicResult) -> str:
    """Source of ``contact(x, u, s, p)``: the :data:`CONTACT_OUTPUTS` at ``sigma' = s``."""
    import sympy as sm

    from appell.mechanics.codegen import generate_source

    c = sym.extras["contact"]
    gen = generate_source(
        "contact",
        {k: sm.Matrix([c[k]]) for k in CONTACT_OUTPUTS},
        {"x": sym.state, "u": sym.inputs, "s": sym.extras["contact_args"], "p": sym.params},
    )
    return gen.source
