"""The seed paper's closed forms for the unicycle: Appendix B, eq. 64, Appendix D.

These are transcriptions used as *checks* of the engine (which derives every entry
itself); they are also what a reader compares against in the report.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import sympy as sm

__all__ = [
    "APPENDIX_B_A",
    "APPENDIX_B_B",
    "appendix_b",
    "appendix_b_closed_loop",
    "critical_speed_formula",
]

#: (row, column) of the entries of A listed in Appendix B (1-based, as printed).
APPENDIX_B_A = (
    (1, 3),
    (1, 4),
    (1, 7),
    (2, 1),
    (2, 3),
    (2, 8),
    (3, 1),
    (3, 4),
    (4, 1),
    (4, 3),
    (4, 8),
)
#: (row, column) of the entries of B listed in Appendix B.
APPENDIX_B_B = ((1, 2), (2, 1), (3, 3), (4, 1))


def _symbols(params: Mapping[str, Any] | None) -> dict[str, Any]:
    names = "m_w R m h J_x J_y J_z m_b r_b m_s r_s g".split()
    if params is None:
        return {n: sm.Symbol(n, positive=True) for n in names}
    return {n: sm.sympify(params[n]) for n in names}


def appendix_b(
    params: Mapping[str, Any] | None = None,
    speed: Any = None,
    omega_b: Any = None,
    omega_s: Any = None,
) -> dict[str, Any]:
    """Entries A_ij, B_ij and Q1–Q3 of Appendix B (eqs. B5, B6, B8).

    Parameters
    ----------
    params : mapping, optional
        Parameter values (or symbols); symbols named as in Table 1 when omitted.
    speed, omega_b, omega_s : optional
        v*, omega_b*, omega_s*; symbols ``v``, ``omega_b``, ``omega_s`` by default.

    Returns
    -------
    dict
        Keys ``"A13"``, ..., ``"B41"``, ``"Q1"``, ``"Q2"``, ``"Q3"``, ``"m_hat"``.
    """
    p = _symbols(params)
    v = sm.Symbol("v", real=True) if speed is None else sm.sympify(speed)
    wb = sm.Symbol("omega_b", real=True) if omega_b is None else sm.sympify(omega_b)
    ws = sm.Symbol("omega_s", real=True) if omega_s is None else sm.sympify(omega_s)
    m_w, R, m, h = p["m_w"], p["R"], p["m"], p["h"]
    J_x, J_y, J_z = p["J_x"], p["J_y"], p["J_z"]
    m_b, r_b, m_s, r_s, g = p["m_b"], p["r_b"], p["m_s"], p["r_s"], p["g"]
    mh = m + m_b + m_s  # eq. 65
    Q1 = 5 * m_w * R**2 + 4 * mh * (R + h) ** 2 + m_s * r_s**2 + 4 * J_x
    Q2 = (3 * m_w + 2 * mh) * (m_b * r_b**2 + m_s * r_s**2 + 4 * J_y) + 12 * mh * m_w * h**2
    Q3 = m_w * R**2 + m_b * r_b**2 + 4 * J_z
    out = {
        "m_hat": mh,
        "Q1": Q1,
        "Q2": Q2,
        "Q3": Q3,
        "A13": 2 * (3 * m_w * R + 2 * mh * (R + h)) * v / Q1,
        "A14": -2 * m_s * r_s**2 * ws / Q1,
        "A17": 4 * (m_w * R + mh * (R + h)) * g / Q1,
        "A21": -4 * mh * m_s * h * r_s**2 * ws / (R * Q2),
        "A23": 4 * mh * m_b * h * r_b**2 * wb / (R * Q2),
        "A28": -8 * mh**2 * h**2 * g / (R * Q2),
        "A31": -2 * m_w * R * v / Q3,
        "A34": 2 * m_b * r_b**2 * wb / Q3,
        "A41": 2 * (3 * m_w + 2 * mh) * m_s * r_s**2 * ws / Q2,
        "A43": -2 * (3 * m_w + 2 * mh) * m_b * r_b**2 * wb / Q2,
        "A48": 4 * (3 * m_w + 2 * mh) * mh * h * g / Q2,
        "B12": -4 / Q1,
        "B21": 2 * (4 * mh * (R + h) * h + m_b * r_b**2 + m_s * r_s**2 + 4 * J_y) / (R**2 * Q2),
        "B33": -4 / Q3,
        "B41": -4 * (3 * m_w * R + 2 * mh * (R + h)) / (R * Q2),
    }
    return out


def appendix_b_closed_loop(
    gains: Mapping[str, Any], params: Mapping[str, Any] | None = None, **op: Any
) -> dict[str, Any]:
    """Closed-loop entries of Appendix B (eq. B7) for the PD gains of eq. 67.

    ``gains`` has keys p_w, d_w, p_b, d_b, p_s, d_s.

    Parameters
    ----------
    gains : mapping
        PD gains ``p_w, d_w, p_b, d_b, p_s, d_s`` of eq. 67 (N m/rad, N m s/rad), numbers or
        sympy expressions.
    params : mapping, optional
        Parameter values by name (SI units); ``None`` keeps them symbolic.
    **op
        Operating-point keywords of :func:`appendix_b` (``speed`` in m/s, ``omega_b``,
        ``omega_s`` in rad/s).
    """
    b = appendix_b(params, **op)
    p = _symbols(params)
    R, h, g = p["R"], p["h"], p["g"]
    mh, Q1, Q2, Q3 = b["m_hat"], b["Q1"], b["Q2"], b["Q3"]
    m_w, J_y = p["m_w"], p["J_y"]
    m_b, r_b, m_s, r_s = p["m_b"], p["r_b"], p["m_s"], p["r_s"]
    pw, dw, pb, db, ps, ds = (sm.sympify(gains[k]) for k in ("p_w", "d_w", "p_b", "d_b", "p_s", "d_s"))
    k2 = 4 * mh * (R + h) * h + m_b * r_b**2 + m_s * r_s**2 + 4 * J_y
    return {
        "A11": -4 * db / Q1,
        "A17": (4 * (m_w * R + mh * (R + h)) * g - 4 * pb) / Q1,
        "A24": 2 * k2 * dw / (R**2 * Q2),
        "A28": -(8 * mh**2 * R * h**2 * g - 2 * k2 * pw) / (R**2 * Q2),
        "A33": -4 * ds / Q3,
        "A39": -4 * ps / Q3,
        "A44": -4 * (3 * m_w * R + 2 * mh * (R + h)) * dw / (R * Q2),
        "A48": (4 * mh * (3 * m_w + 2 * mh) * R * h * g - 4 * (3 * m_w * R + 2 * mh * (R + h)) * pw) / (R * Q2),
    }


def critical_speed_formula(params: Mapping[str, Any] | None = None) -> Any:
    """Eq. 64: critical speed of the tilt pair for non-spinning flywheels."""
    p = _symbols(params)
    m_w, R, h, g, J_z = p["m_w"], p["R"], p["h"], p["g"], p["J_z"]
    m_b, r_b = p["m_b"], p["r_b"]
    mh = p["m"] + m_b + p["m_s"]
    return sm.sqrt(
        (m_w * R**2 + m_b * r_b**2 + 4 * J_z)
        * (m_w * R + mh * (R + h))
        * g
        / ((3 * m_w * R + 2 * mh * (R + h)) * m_w * R)
    )
