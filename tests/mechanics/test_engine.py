"""The Gibbs–Appell engine against the seed paper's symbolic results (sections 2–3).

:class:`appell.mechanics.AppellMethod` is run once on the unicycle description of
:meth:`appell.models.unicycle.Unicycle.build`; its intermediate results must equal the
paper where the printed text is reliable:

* eq. 18 (the matrix as listed in Appendix E, rows and columns in that order) and its
  determinant ``cos(theta)``;
* the kinematic equations, eq. 19;
* the acceleration energies: eq. 26 (wheel) in full, eq. 33 (body) for the terms
  that are legible (sigma1'^2, sigma1', sigma2'^2, sigma2', sigma3'^2), eq. 37
  (balancing flywheel) in full and eq. 38 (steering flywheel) in full, its cut tail
  completed by analogy with eq. 37;
* the pseudo-forces, eq. 49, and the decoupled flywheel equations, eq. 52.

Each comparison is exact: ``simplify(engine - paper) == 0``. Engine-level input
validation (``ModelDefinitionError``) is checked on a small planar particle.
"""

from __future__ import annotations

from typing import Any

import pytest
import sympy as sm
import sympy.physics.mechanics as me
from sympy.combinatorics import Permutation

from appell.errors import ModelDefinitionError, SingularKinematicsError
from appell.mechanics import AppellMethod
from appell.models.unicycle import Unicycle

_t = me.dynamicsymbols._t
HALF = sm.Rational(1, 2)
QUARTER = sm.Rational(1, 4)


# --------------------------------------------------------------------- helpers
def _vanishes(expr: Any) -> bool:
    """``simplify(expr) == 0`` after writing tan as sin/cos."""
    expr = sm.sympify(expr).replace(sm.tan, lambda a: sm.sin(a) / sm.cos(a))
    return sm.simplify(expr) == 0


class Paper:
    """The unicycle's engine result with the paper's symbols unpacked."""

    def __init__(self, method: AppellMethod, params: dict[str, Any]) -> None:
        self.method = method
        self.theta, self.gamma, self.psi, self.x_G, self.y_G, self.phi, self.alpha, self.beta = method.q
        self.s = list(method.u)
        self.p = params
        self.sd = sm.symbols("sd1:7")  # plain stand-ins for the pseudo-accelerations
        self._sd_subs = {s.diff(_t): d for s, d in zip(self.s, self.sd, strict=True)}

    def gibbs_poly(self, body: str) -> dict[tuple[int, ...], sm.Expr]:
        """Coefficients of ``reduced_gibbs(body)`` by monomial in sigma'."""
        expr = self.method.reduced_gibbs(body).xreplace(self._sd_subs)
        poly = sm.Poly(expr, *self.sd)
        return dict(zip(poly.monoms(), poly.coeffs(), strict=True))


def _mono(**powers: int) -> tuple[int, ...]:
    """Monomial exponent tuple, e.g. ``_mono(d1=2)`` for sigma1'^2."""
    return tuple(powers.get(f"d{i}", 0) for i in range(1, 7))


def _compare_gibbs(paper: Paper, body: str, expected: dict[tuple[int, ...], sm.Expr], complete: bool) -> None:
    got = paper.gibbs_poly(body)
    for mono, coeff in expected.items():
        assert _vanishes(got.get(mono, 0) - coeff), (
            f"{body}: coefficient of sigma'^{mono} is {got.get(mono, 0)}, paper {coeff}"
        )
    if complete:  # every other sigma' monomial must vanish
        for mono, coeff in got.items():
            if mono not in expected:
                assert _vanishes(coeff), f"{body}: extra term sigma'^{mono} * {coeff}"


@pytest.fixture(scope="module")
def paper() -> Paper:
    """One symbolic derivation of the unicycle (AppellMethod object) for the module."""
    method, params = Unicycle.build()
    return Paper(method, params)


# --------------------------------------------------------------------- kinematics
def test_kinematic_matrix_eq18_appendix_e(paper: Paper) -> None:
    """Eq. 18 in Appendix E's order; its determinant is cos(theta)."""
    th, ga, ps = paper.theta, paper.gamma, paper.psi
    R = paper.p["R"]
    c, s = sm.cos, sm.sin
    # rows: x constraint, y constraint, sigma1..sigma6;
    # columns: x', y', psi', theta', phi', gamma', alpha', beta' (Appendix E, eqs. 10, 11, 17)
    appendix_e = sm.Matrix(
        [
            [1, 0, -R * c(ps) * s(th), -R * c(th) * s(ps), -R * c(ps), 0, 0, 0],
            [0, 1, -R * s(ps) * s(th), R * c(ps) * c(th), -R * s(ps), 0, 0, 0],
            [0, 0, 0, 1, 0, 0, 0, 0],
            [0, 0, s(th), 0, 1, 0, 0, 0],
            [0, 0, c(th), 0, 0, 0, 0, 0],
            [0, 0, s(th), 0, 0, 1, 0, 0],
            [0, 0, -c(th) * s(ga), c(ga), 0, 0, 1, 0],
            [0, 0, c(ga) * c(th), s(ga), 0, 0, 0, 1],
        ]
    )
    engine = paper.method.kinematic_system  # rows: sigma defs then constraints; cols: q order
    q = list(paper.method.q)
    cols = [q.index(v) for v in (paper.x_G, paper.y_G, ps, th, paper.phi, ga, paper.alpha, paper.beta)]
    rows = [6, 7, 0, 1, 2, 3, 4, 5]
    arranged = engine.extract(rows, cols)
    assert all(_vanishes(e) for e in arranged - appendix_e)
    assert _vanishes(arranged.det(method="berkowitz") - sm.cos(th))
    # the engine's order differs from Appendix E's by permutations of rows and columns
    sign = Permutation(rows).signature() * Permutation(cols).signature()
    assert _vanishes(paper.method.kinematic_determinant - sign * sm.cos(th))


def test_kinematic_equations_eq19(paper: Paper) -> None:
    """q' = W(q) sigma equals eq. 19 entry by entry."""
    s1, s2, s3, s4, s5, s6 = paper.s
    th, ga, ps = paper.theta, paper.gamma, paper.psi
    R = paper.p["R"]
    expected = {
        th: s1,
        ga: s4 - s3 * sm.tan(th),
        ps: s3 / sm.cos(th),
        paper.x_G: s2 * R * sm.cos(ps) + s1 * R * sm.sin(ps) * sm.cos(th),
        paper.y_G: s2 * R * sm.sin(ps) - s1 * R * sm.cos(ps) * sm.cos(th),
        paper.phi: s2 - s3 * sm.tan(th),
        paper.alpha: s5 - s1 * sm.cos(ga) + s3 * sm.sin(ga),
        paper.beta: s6 - s1 * sm.sin(ga) - s3 * sm.cos(ga),
    }
    for k, coord in enumerate(paper.method.q):
        got = paper.method.qdot[k]
        assert _vanishes(got - expected[coord]), f"{coord}': engine {got}, eq. 19 {expected[coord]}"
    assert paper.method.kinematic_matrix.shape == (8, 6)
    assert all(_vanishes(e) for e in paper.method.kinematic_matrix * sm.Matrix(paper.s) - paper.method.qdot)


# --------------------------------------------------------------------- Gibbs function
def test_wheel_acceleration_energy_eq26(paper: Paper) -> None:
    """reduced_gibbs('wheel') minus eq. 26 simplifies to zero."""
    s1, s2, s3 = paper.s[:3]
    d1, d2, d3 = (s.diff(_t) for s in paper.s[:3])
    m_w, R = paper.p["m_w"], paper.p["R"]
    tt = sm.tan(paper.theta)
    eq26 = (
        m_w
        * R**2
        * (
            sm.Rational(5, 8) * d1**2
            + (s3**2 * tt - 6 * s2 * s3) / 4 * d1
            + sm.Rational(3, 4) * d2**2
            + s1 * s3 * d2
            + sm.Rational(1, 8) * d3**2
            + (2 * s1 * s2 - s1 * s3 * tt) / 4 * d3
        )
    )
    assert _vanishes(paper.method.reduced_gibbs("wheel") - eq26)


def test_body_acceleration_energy_eq33(paper: Paper) -> None:
    """Legible terms of eq. 33: sigma1'^2 (first line), sigma1', sigma2'^2, sigma2', sigma3'^2."""
    s1, s2, s3, s4 = paper.s[:4]
    p = paper.p
    m, R, h, J_x, J_y, J_z = p["m"], p["R"], p["h"], p["J_x"], p["J_y"], p["J_z"]
    cg, sg, tt = sm.cos(paper.gamma), sm.sin(paper.gamma), sm.tan(paper.theta)
    Jxh = J_x + m * h**2
    expected = {
        _mono(d1=2): HALF * (m * R**2 + Jxh * cg**2 + J_z * sg**2 + 2 * m * R * h * cg),
        _mono(d1=1): (
            s3**2 * (Jxh * cg**2 + J_z * sg**2 + m * R * h * cg) * tt
            + s1 * s3 * ((Jxh - J_z) * cg + m * R * h) * tt * sg
            - 2 * s1 * s4 * ((Jxh - J_z) * cg + m * R * h) * sg
            - s2 * s3 * (m * R**2 + m * R * h * cg)
            + s3 * s4 * (J_x - J_y + J_z * (cg**2 - sg**2) - 2 * Jxh * cg**2 - 2 * m * R * h * cg)
        ),
        _mono(d2=2): HALF * m * R**2,
        _mono(d2=1): -(s3**2 + s4**2) * m * R * h * sg + s1 * s3 * (m * R**2 + m * R * h * cg),
        _mono(d3=2): HALF * (Jxh * sg**2 + J_z * cg**2),
    }
    _compare_gibbs(paper, "body", expected, complete=False)


def test_balance_flywheel_acceleration_energy_eq37(paper: Paper) -> None:
    """Eq. 37 in full (and its sigma1'^2 coefficient on its own)."""
    s1, s2, s3, s4, s5 = paper.s[:5]
    p = paper.p
    m_b, r_b, R, h = p["m_b"], p["r_b"], p["R"], p["h"]
    cg, sg, tt = sm.cos(paper.gamma), sm.sin(paper.gamma), sm.tan(paper.theta)
    k = h**2 - r_b**2 / 4
    a = h**2 * cg**2 + r_b**2 / 4 * sg**2 + R * h * cg
    b = h**2 * sg**2 + r_b**2 / 4 * cg**2
    c1 = HALF * m_b * ((R + h * cg) ** 2 + r_b**2 / 4 * sg**2)
    assert _vanishes(paper.gibbs_poly("balance")[_mono(d1=2)] - c1)
    expected = {
        _mono(d1=2): c1,
        _mono(d1=1): m_b
        * (
            s3**2 * a * tt
            + s1 * s3 * (k * cg + R * h) * tt * sg
            - 2 * s1 * s4 * (k * cg + R * h) * sg
            - s2 * s3 * (R**2 + R * h * cg)
            - 2 * s3 * s4 * a
            - HALF * s4 * s5 * r_b**2 * sg
        ),
        _mono(d2=2): HALF * m_b * R**2,
        _mono(d2=1): -m_b * ((s3**2 + s4**2) * R * h * sg - s1 * s3 * (R**2 + R * h * cg)),
        _mono(d3=2): HALF * m_b * b,
        _mono(d3=1): m_b
        * (
            -(s3**2) * k * tt * cg * sg
            - s1 * s3 * b * tt
            + 2 * s1 * s4 * b
            + s2 * s3 * R * h * sg
            + 2 * s3 * s4 * k * cg * sg
            - HALF * s4 * s5 * r_b**2 * cg
        ),
        _mono(d4=2): HALF * m_b * (h**2 + r_b**2 / 4),
        _mono(d4=1): m_b
        * (
            s1**2 * (k * cg + R * h) * sg
            - s3**2 * k * cg * sg
            + s1 * s3 * (k * (cg**2 - sg**2) + R * h * cg)
            + HALF * s1 * s5 * r_b**2 * sg
            + s2 * s3 * R * h * tt * sg
            + HALF * s3 * s5 * r_b**2 * cg
        ),
        _mono(d5=2): QUARTER * m_b * r_b**2,
        _mono(d1=1, d3=1): -m_b * (k * cg + R * h) * sg,
        _mono(d2=1, d4=1): m_b * R * h * cg,
    }
    _compare_gibbs(paper, "balance", expected, complete=True)


def test_steer_flywheel_acceleration_energy_eq38(paper: Paper) -> None:
    """Eq. 38 in full; the two cross terms cut off in the text follow eq. 37's pattern."""
    s1, s2, s3, s4 = paper.s[:4]
    s6 = paper.s[5]
    p = paper.p
    m_s, r_s, R, h = p["m_s"], p["r_s"], p["R"], p["h"]
    cg, sg, tt = sm.cos(paper.gamma), sm.sin(paper.gamma), sm.tan(paper.theta)
    k = h**2 + r_s**2 / 4
    a = h**2 * cg**2 + r_s**2 / 4 * cg**2 + R * h * cg
    c1 = HALF * m_s * ((R + h * cg) ** 2 + r_s**2 / 4 * cg**2)
    assert _vanishes(paper.gibbs_poly("steer")[_mono(d1=2)] - c1)
    expected = {
        _mono(d1=2): c1,
        _mono(d1=1): m_s
        * (
            s3**2 * a * tt
            + s1 * s3 * (k * cg + R * h) * tt * sg
            - 2 * s1 * s4 * (k * cg + R * h) * sg
            - s2 * s3 * (R**2 + R * h * cg)
            - 2 * s3 * s4 * a
            + HALF * s4 * s6 * r_s**2 * cg
        ),
        _mono(d2=2): HALF * m_s * R**2,
        _mono(d2=1): -m_s * ((s3**2 + s4**2) * R * h * sg - s1 * s3 * (R**2 + R * h * cg)),
        _mono(d3=2): HALF * m_s * k * sg**2,
        _mono(d3=1): m_s
        * (
            -(s3**2) * k * tt * cg * sg
            - s1 * s3 * k * sg**2 * tt
            + 2 * s1 * s4 * k * sg**2
            + s2 * s3 * R * h * sg
            + 2 * s3 * s4 * k * cg * sg
            - HALF * s4 * s6 * r_s**2 * sg
        ),
        _mono(d4=2): HALF * m_s * k,
        _mono(d4=1): m_s
        * (
            s1**2 * (k * cg + R * h) * sg
            - s3**2 * k * cg * sg
            + s1 * s3 * (k * (cg**2 - sg**2) + R * h * cg)
            - HALF * s1 * s6 * r_s**2 * cg
            + s2 * s3 * R * h * tt * sg
            + HALF * s3 * s6 * r_s**2 * sg
        ),
        _mono(d6=2): QUARTER * m_s * r_s**2,
        # cut off in the text ("-m_s((h^2 ..."); by analogy with eq. 37:
        _mono(d1=1, d3=1): -m_s * (k * cg + R * h) * sg,
        _mono(d2=1, d4=1): m_s * R * h * cg,
    }
    _compare_gibbs(paper, "steer", expected, complete=True)


def test_total_gibbs_is_sum_of_bodies(paper: Paper) -> None:
    """Eq. 20: S = S_wheel + S_body + S_balance + S_steer."""
    total = paper.method.reduced_gibbs()
    parts = sum((paper.method.reduced_gibbs(b) for b in ("wheel", "body", "balance", "steer")), sm.S.Zero)
    assert sm.expand(total - parts) == 0


# --------------------------------------------------------------------- pseudo-forces
def test_pseudo_forces_eq49(paper: Paper) -> None:
    """Pi_1..Pi_6 of eq. 49."""
    p = paper.p
    m_w, m, m_b, m_s, R, h, g = (p[k] for k in ("m_w", "m", "m_b", "m_s", "R", "h", "g"))
    M_w, M_b, M_s = paper.method.inputs
    st, ct = sm.sin(paper.theta), sm.cos(paper.theta)
    sg, cg = sm.sin(paper.gamma), sm.cos(paper.gamma)
    mt = m + m_b + m_s
    eq49 = [
        (m_w + mt) * g * R * st + mt * g * h * st * cg - M_b * cg - M_s * sg,
        M_w,
        -mt * g * h * st * sg + M_b * sg - M_s * cg,
        mt * g * h * ct * sg - M_w,
        M_b,
        M_s,
    ]
    for i, expected in enumerate(eq49):
        got = paper.method.pseudo_forces[i]
        assert _vanishes(got - expected), f"Pi_{i + 1}: engine {got}, eq. 49 {expected}"


def test_flywheel_equations_eq52(paper: Paper) -> None:
    """Eq. 52: rows 5-6 of M sigma' = F decouple, sigma5' = 2 M_b/(m_b r_b^2), sigma6' likewise."""
    M, F = paper.method.mass_matrix, paper.method.forcing
    _, M_b, M_s = paper.method.inputs
    p = paper.p
    for row, torque, mass, radius in ((4, M_b, p["m_b"], p["r_b"]), (5, M_s, p["m_s"], p["r_s"])):
        for col in range(6):
            if col != row:
                assert _vanishes(M[row, col]), f"M[{row},{col}] = {M[row, col]} != 0"
        # the decoupled row solves M sigma' = F for its own pseudo-acceleration
        sol = F[row] / M[row, row]
        assert _vanishes(sol - 2 * torque / (mass * radius**2))
    # f5, f6 depend only on the control torques (eq. 51)
    for row in (4, 5):
        free = (F[row] / M[row, row]).free_symbols | set(me.find_dynamicsymbols(F[row]))
        assert not free & (set(paper.s) | set(paper.method.q))


def test_appell_equations_linear_in_pseudo_accelerations(paper: Paper) -> None:
    """Eq. 50-51: dS/dsigma'_i = Pi_i is M sigma' = F with M symmetric, depending on gamma only."""
    M = paper.method.mass_matrix
    assert M.shape == (6, 6)
    assert all(_vanishes(e) for e in M - M.T)
    deps = set(me.find_dynamicsymbols(M))
    assert deps <= {paper.gamma, paper.theta}
    assert all(_vanishes(M[i, j].diff(paper.theta)) for i in range(6) for j in range(6))


# --------------------------------------------------------------------- bad input
def _particle(**overrides: Any) -> AppellMethod:
    """A particle in a vertical plane: q = (x, y), sigma = (x', y'), gravity -g y."""
    x, y = me.dynamicsymbols("x y")
    u1, u2 = me.dynamicsymbols("u1 u2")
    N = me.ReferenceFrame("N")
    O = me.Point("O")
    O.set_vel(N, 0)
    P = O.locatenew("P", x * N.x + y * N.y)
    P.set_vel(N, P.pos_from(O).dt(N))
    m, g = sm.symbols("m g", positive=True)
    kwargs: dict[str, Any] = {
        "frame": N,
        "q_ind": [x, y],
        "sigma": [u1, u2],
        "sigma_definitions": [x.diff(_t), y.diff(_t)],
        "bodies": [me.Particle("pa", P, m)],
        "loads": [(P, -m * g * N.y)],
    }
    kwargs.update({k: (v(x, y, u1, u2, N, P) if callable(v) else v) for k, v in overrides.items()})
    return AppellMethod(**kwargs)


def test_particle_reference_result() -> None:
    """The smallest system: M = m I, F = (0, -m g), energy m (u1^2+u2^2)/2 + 0."""
    method = _particle()
    m, g = sm.symbols("m g", positive=True)
    assert method.mass_matrix == sm.diag(m, m)
    assert sm.simplify(method.forcing - sm.Matrix([0, -m * g])) == sm.zeros(2, 1)
    u1, u2 = method.u
    assert sm.expand(method.kinetic_energy - m * (u1**2 + u2**2) / 2) == 0
    # sympy Force objects are accepted too
    other = _particle(loads=lambda x, y, u1, u2, N, P: [me.Force(P, -m * g * N.y)])
    assert other.forcing == method.forcing


@pytest.mark.parametrize(
    ("overrides", "fragment"),
    [
        (
            {"sigma_definitions": lambda x, y, u1, u2, N, P: [x.diff(_t)]},
            "1 sigma_definitions for 2",
        ),
        ({"nonholonomic": lambda x, y, u1, u2, N, P: [x.diff(_t) - y.diff(_t)]}, "must be square"),
        (
            {"q_dependent": lambda x, y, u1, u2, N, P: [me.dynamicsymbols("z")]},
            "0 holonomic constraints for 1",
        ),
        (
            {"sigma_definitions": lambda x, y, u1, u2, N, P: [x.diff(_t) ** 2, y.diff(_t)]},
            "not linear",
        ),
        (
            {"sigma_definitions": lambda x, y, u1, u2, N, P: [x.diff(_t) * y.diff(_t), y.diff(_t)]},
            "not linear",
        ),
        (
            {"sigma_definitions": lambda x, y, u1, u2, N, P: [x.diff(_t) + u1, y.diff(_t)]},
            "contains a pseudo-velocity",
        ),
        ({"q_ind": lambda x, y, u1, u2, N, P: [sm.Symbol("xs"), y]}, "xs"),
        ({"q_ind": lambda x, y, u1, u2, N, P: [sm.Function("xf")(sm.Symbol("s")), y]}, "xf"),
        ({"sigma": lambda x, y, u1, u2, N, P: [u1, sm.Symbol("w2")]}, "w2"),
        ({"sigma": lambda x, y, u1, u2, N, P: [u1, x]}, "twice"),
        ({"bodies": ["wheel"]}, "'wheel'"),
        ({"loads": lambda x, y, u1, u2, N, P: [(P,)]}, "load"),
        ({"loads": lambda x, y, u1, u2, N, P: [("P", N.x)]}, "Point"),
        ({"loads": lambda x, y, u1, u2, N, P: [(P, 5)]}, "Vector"),
        ({"frame": "N0"}, "'N0'"),
        ({"state": lambda x, y, u1, u2, N, P: [x, u1, u2]}, "exactly once"),
    ],
)
def test_bad_definitions_raise(overrides: dict[str, Any], fragment: str) -> None:
    """Each inconsistency is a ModelDefinitionError naming the offending object."""
    with pytest.raises(ModelDefinitionError) as info:
        _particle(**overrides)
    assert fragment in str(info.value), str(info.value)
    assert isinstance(info.value, ValueError)  # domain errors subclass the built-ins


def test_singular_kinematics() -> None:
    """Pseudo-velocities that do not determine q' (det of eq. 18 = 0) are rejected."""
    with pytest.raises(SingularKinematicsError, match="singular"):
        _particle(
            sigma_definitions=lambda x, y, u1, u2, N, P: [
                x.diff(_t) + y.diff(_t),
                2 * x.diff(_t) + 2 * y.diff(_t),
            ]
        )


def test_reduced_gibbs_unknown_body() -> None:
    """reduced_gibbs names the valid bodies when given an unknown one."""
    method = _particle()
    with pytest.raises(ModelDefinitionError, match=r"'nope'.*pa"):
        method.reduced_gibbs("nope")
