"""Steady turns: equilibria of the reduced system of the non-cyclic states.

The coordinates ``psi, x_G, y_G, phi, alpha, beta`` of the unicycle (seed paper, eq. 54)
are cyclic: the Appell equations (51) and the non-cyclic kinematic rows of eq. 19
do not depend on them, so the non-cyclic states ``sigma1..sigma6, theta, gamma`` form
an exact reduced system. A *steady turn* (constant lean, pitch, speed and yaw rate,
the reference point G on a circle) is an equilibrium of that reduced system; it is
solved here by a Gauss–Newton iteration on the model's own right-hand side with its
exact Jacobian (:meth:`appell.models.base.Model.jacobian`), for any model that
declares its cyclic coordinates.

Conventions
-----------
* The trim state is the model's full state at ``t = 0``: every cyclic coordinate is
  zero, so G is at the origin and the heading is along ``x0``.
* ``radius`` is the signed radius of the circle of the reference point (G, the wheel
  centre, for the unicycle and the disc): positive for a left turn (yaw rate
  ``Omega = speed / radius > 0``, centre of the circle at ``(0, radius)``), negative for
  a right turn, ``inf`` for the straight run. ``curvature = 1 / radius``.
* ``speed`` is the velocity of the reference point along the heading, read from the
  kinematic rows of the position coordinates (eq. 19: ``x_G' = R sigma2`` at
  ``psi = sigma1 = 0``, i.e. the speed of G is ``R sigma2``, *not* ``R phi'``, since
  ``phi' = sigma2 - sigma3 tan(theta)`` includes the spin caused by the yaw).
* ``lean`` is the model's lean state in the paper's sign convention (rotation about
  ``x1``, eq. 1): a left turn of the unicycle has ``theta* < 0``.
* Spin rates of flywheels are rates of cyclic coordinates relative to the body
  (``alpha'``, ``beta'`` of eq. 19), fixed by keywords (``omega_b``, ``omega_s``).

What is model-specific is declared by a :class:`TurnSpec`: as a ``turn_spec`` class
attribute of the model (the hook), else from this module's table for the shipped
models, else a generic default read from the protocol (:func:`turn_spec`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from appell.errors import InvalidInputError

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.figure import Figure

    from appell.models.base import Model

from appell.motion.reduced import reduced_linearization, reduced_state_names, turn_stability

__all__ = [
    "Trim",
    "TrimFamily",
    "TurnSpec",
    "contact_point",
    "lean_figure",
    "reduced_linearization",
    "reduced_state_names",
    "steady_turn",
    "trim_family",
    "turn_spec",
    "turn_stability",
]

#: Residual (max-norm, SI units of the rates) below which a trim counts as converged.
TOLERANCE = 1e-9
#: The iteration stops early below this residual (round-off level).
_TARGET = 1e-13
#: Tries of the damped Gauss–Newton step: the full step and 14 halvings (to 2^-14 of it).
_MAX_HALVINGS = 15


@dataclass(frozen=True)
class TurnSpec:
    """What a model declares so that its steady turns can be solved generically.

    Parameters
    ----------
    lean : str
        Non-cyclic state that is the lean angle (``"theta"``).
    heading : str
        Cyclic coordinate whose rate is the yaw rate (``"psi"``).
    position : tuple of str
        The two cyclic coordinates of the reference point in ``F0`` (``("x_G", "y_G")``).
    pitch : str or None
        Non-cyclic state reported as the pitch (``"gamma"``), if any.
    rates : dict
        Keyword -> cyclic coordinate whose rate the keyword fixes (default 0), e.g.
        ``{"omega_b": "alpha", "omega_s": "beta"}`` for the flywheel spins.
    free_inputs : tuple of str or None
        Inputs left as unknowns of the trim (``None``: all inputs); the others are 0.
    wheel_radius : str or None
        Parameter that is the radius of the wheel whose centre is the reference point
        (the contact point is then ``G - R z2``, eq. 8); ``None`` when there is none.
    """

    lean: str
    heading: str
    position: tuple[str, str]
    pitch: str | None = None
    rates: Mapping[str, str] = field(default_factory=dict)
    free_inputs: tuple[str, ...] | None = None
    wheel_radius: str | None = "R"


_KNOWN_SPECS: dict[str, TurnSpec] = {
    "unicycle": TurnSpec(
        lean="theta",
        heading="psi",
        position=("x_G", "y_G"),
        pitch="gamma",
        rates={"omega_b": "alpha", "omega_s": "beta"},
    ),
    "rolling_disc": TurnSpec(lean="theta", heading="psi", position=("x", "y")),
}


def turn_spec(model: Model) -> TurnSpec:
    """The :class:`TurnSpec` of a model.

    Looked up as the model's ``turn_spec`` attribute (the hook a model may declare),
    then in the table of the shipped models (by :attr:`Model.name`), else derived from
    the protocol: the lean is the non-cyclic angle state ``theta`` (or the first
    non-cyclic angle), the heading the cyclic angle ``psi`` (or the first cyclic angle),
    the position the first two cyclic coordinates that are not angles, no fixed rates.

    Raises
    ------
    InvalidInputError
        When the model declares no cyclic coordinates or the default cannot be formed.
    """
    spec = getattr(model, "turn_spec", None)
    if isinstance(spec, TurnSpec):
        return spec
    if model.name in _KNOWN_SPECS and set(_KNOWN_SPECS[model.name].position) <= set(model.state_names):
        return _KNOWN_SPECS[model.name]
    cyclic = tuple(model.cyclic_coordinates)
    if not cyclic:
        raise InvalidInputError(
            f"model {model.name!r} declares no cyclic coordinates; steady turns need the heading and "
            "position as cyclic_coordinates (declare them, or a turn_spec)."
        )
    non_cyclic_angles = [s for s in model.angle_states if s not in cyclic]
    cyclic_angles = [s for s in cyclic if s in model.angle_states]
    positions = [s for s in cyclic if s not in model.angle_states]
    if not non_cyclic_angles or not cyclic_angles or len(positions) < 2:
        raise InvalidInputError(
            f"model {model.name!r} has no default steady-turn description (a non-cyclic lean angle, a "
            "cyclic heading angle and two cyclic position coordinates); declare a turn_spec."
        )
    lean = "theta" if "theta" in non_cyclic_angles else non_cyclic_angles[0]
    heading = "psi" if "psi" in cyclic_angles else cyclic_angles[0]
    return TurnSpec(lean=lean, heading=heading, position=(positions[0], positions[1]))


@dataclass(frozen=True)
class Trim:
    """A steady turn: an equilibrium of the reduced (non-cyclic) system.

    Attributes
    ----------
    state : ndarray, shape (n,)
        The model's full state at ``t = 0`` (cyclic coordinates zero: G at the origin,
        heading along ``x0``).
    inputs : ndarray, shape (m,)
        Constant inputs that hold the turn (N m).
    lean : float
        Lean state (rad), paper's sign: ``< 0`` in a left turn of the unicycle.
    pitch : float
        Pitch state (rad); ``nan`` for a model without one.
    yaw_rate : float
        ``Omega = psi'`` (rad/s), positive to the left.
    speed : float
        Speed of the reference point along the heading (m/s).
    radius : float
        Signed radius of the circle of the reference point (m), ``speed / yaw_rate``;
        ``inf`` for the straight run.
    residual : float
        Max-norm of the trim conditions at the solution (reduced state derivatives in
        their SI units, speed and rate conditions).
    centre : tuple of float
        Centre of the circle of the reference point in ``F0`` (m); ``(nan, nan)`` straight.
    rates : ndarray, shape (n,)
        Full state derivative at the trim (zero in the non-cyclic entries).
    contact_radius : float
        Signed radius of the circle of the wheel's contact point (m), the radius of the
        path a Frenet reference should have (``radius - R sin(theta*)``); ``nan`` when
        the model has no wheel radius.
    model_name : str
        :attr:`Model.name` of the model it belongs to.
    position, heading : int
        Indices of the position coordinates and of the heading in the state.
    """

    state: np.ndarray
    inputs: np.ndarray
    lean: float
    pitch: float
    yaw_rate: float
    speed: float
    radius: float
    residual: float
    centre: tuple[float, float]
    rates: np.ndarray
    contact_radius: float = math.nan
    model_name: str = ""
    position: tuple[int, int] = (0, 0)
    heading: int = 0

    @property
    def curvature(self) -> float:
        """``1 / radius`` (1/m), 0 for the straight run."""
        return 0.0 if not math.isfinite(self.radius) else 1.0 / self.radius

    def state_at(self, t: Any) -> np.ndarray:
        """The full state of the steady motion at time(s) ``t`` (s).

        Cyclic angles advance at their constant rates; the reference point moves on its
        circle (a straight line for the straight run); the non-cyclic states are constant.

        Returns
        -------
        ndarray, shape (n,) or (N, n)
        """
        tt = np.asarray(t, dtype=float)
        x = np.broadcast_to(self.state, tt.shape + self.state.shape).copy()
        x += tt[..., None] * self.rates  # angles (and, straight, the position) advance linearly
        ix, iy = self.position
        if math.isfinite(self.radius) and self.yaw_rate != 0.0:
            cx, cy = self.centre
            a = self.yaw_rate * tt
            dx, dy = self.state[ix] - cx, self.state[iy] - cy
            x[..., ix] = cx + np.cos(a) * dx - np.sin(a) * dy
            x[..., iy] = cy + np.sin(a) * dx + np.cos(a) * dy
        return x


@dataclass(frozen=True)
class TrimFamily:
    """A branch of steady turns at one speed, continued in curvature ``1 / radius``.

    Attributes
    ----------
    speed : float
        m/s.
    curvature : ndarray, shape (K,)
        ``1 / radius`` (1/m) at the continuation points, starting at 0 (straight run).
    lean : ndarray, shape (K,)
        Lean (rad) at those points.
    unknowns : ndarray, shape (K, p)
        The solved unknowns (non-cyclic states, then the free inputs) at those points.
    trims : list of Trim
        Converged trims at the requested radii (in the order given).
    """

    speed: float
    curvature: np.ndarray
    lean: np.ndarray
    unknowns: np.ndarray
    trims: list[Trim]

    @property
    def radius(self) -> np.ndarray:
        """``1 / curvature`` (m); ``inf`` at the straight run."""
        with np.errstate(divide="ignore"):
            return 1.0 / self.curvature


# ----------------------------------------------------------------------------- the problem
class _TurnProblem:
    """Unknowns, conditions and their exact Jacobian for one model, speed and fixed rates."""

    def __init__(self, model: Model, speed: float, rates: Mapping[str, float]) -> None:
        from appell._validate import finite

        self.model = model
        self.spec = spec = turn_spec(model)
        self.speed = finite("speed", speed)
        if self.speed == 0.0:
            raise InvalidInputError("speed=0 m/s has no steady turn of finite radius; give a nonzero speed.")
        names = model.state_names
        cyclic = set(model.cyclic_coordinates)
        for s in (spec.heading, *spec.position, *spec.rates.values()):
            if s not in cyclic:
                raise InvalidInputError(
                    f"turn_spec of {model.name!r} names {s!r}, which is not a cyclic coordinate "
                    f"({', '.join(model.cyclic_coordinates)}); fix the turn_spec."
                )
        self.nc = np.array([i for i, s in enumerate(names) if s not in cyclic], dtype=int)
        free = spec.free_inputs if spec.free_inputs is not None else model.input_names
        self.free = np.array([model.input_names.index(s) for s in free], dtype=int)
        unknown = [k for k in rates if k not in spec.rates]
        if unknown:
            valid = ", ".join(spec.rates) or "none"
            raise InvalidInputError(
                f"unknown rate keyword {unknown[0]!r} for a steady turn of {model.name!r}; valid keywords: {valid}."
            )
        self.fixed = [(names.index(c), finite(k, rates.get(k, 0.0))) for k, c in spec.rates.items()]
        self.i_heading = names.index(spec.heading)
        self.i_pos = (names.index(spec.position[0]), names.index(spec.position[1]))
        self.i_lean = names.index(spec.lean)
        self.i_pitch = names.index(spec.pitch) if spec.pitch else None
        self.n_y = len(self.nc) + len(self.free)

    # y = (non-cyclic states, free inputs)
    def unpack(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x = np.zeros(self.model.n_states)
        x[self.nc] = y[: len(self.nc)]
        u = np.zeros(self.model.n_inputs)
        u[self.free] = y[len(self.nc) :]
        return x, u

    def initial(self) -> np.ndarray:
        try:
            x0 = self.model.operating_point(speed=self.speed)
        except (InvalidInputError, TypeError):  # no speed keyword: the model's default steady motion
            x0 = self.model.operating_point()
        return np.concatenate([x0[self.nc], np.zeros(len(self.free))])

    def residual(self, y: np.ndarray, kappa: float) -> np.ndarray:
        x, u = self.unpack(y)
        f = self.model.rhs(x, u)
        cond = [f[self.i_pos[0]] - self.speed, f[self.i_heading] - self.speed * kappa]
        cond += [f[i] - value for i, value in self.fixed]
        return np.concatenate([f[self.nc], cond])

    def jacobian(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(dG/dy, dG/dkappa)`` from the model's exact Jacobian."""
        x, u = self.unpack(y)
        A, B = self.model.jacobian(x, u)
        rows = np.concatenate([self.nc, [self.i_pos[0], self.i_heading], [i for i, _ in self.fixed]]).astype(int)
        J = np.hstack([A[np.ix_(rows, self.nc)], B[np.ix_(rows, self.free)]])
        dk = np.zeros(len(rows))
        dk[len(self.nc) + 1] = -self.speed
        return J, dk

    def solve(self, y0: np.ndarray, kappa: float, max_iter: int = 50) -> tuple[np.ndarray, float]:
        """Gauss–Newton (least-squares steps: the conditions are consistent but redundant)."""
        y = np.array(y0, dtype=float)
        r = self.residual(y, kappa)
        for _ in range(max_iter):
            if np.max(np.abs(r)) < _TARGET:
                break
            J, _ = self.jacobian(y)
            step = np.linalg.lstsq(J, -r, rcond=None)[0]
            # damped: accept the first step that reduces the residual, halving at most
            # _MAX_HALVINGS - 1 times (to 2^-14 < 1e-4 of the step), then take the last try
            for halving in range(_MAX_HALVINGS):
                y_new = y + 0.5**halving * step
                try:
                    r_new = self.residual(y_new, kappa)
                except (ValueError, np.linalg.LinAlgError):
                    r_new = np.full_like(r, np.inf)
                if np.linalg.norm(r_new) < np.linalg.norm(r):
                    break
            if not np.all(np.isfinite(r_new)) or not np.linalg.norm(r_new) < np.linalg.norm(r):
                break  # no further progress (round-off level or a failed step)
            y, r = y_new, r_new
        return y, float(np.max(np.abs(r)))

    def check_isolated(self, y: np.ndarray) -> None:
        """The declared cyclic coordinates drop out at the trim, and the trim is isolated."""
        x, u = self.unpack(y)
        A, _ = self.model.jacobian(x, u)
        cyc = [i for i in range(self.model.n_states) if i not in set(self.nc.tolist())]
        coupling = np.abs(A[np.ix_(self.nc, np.asarray(cyc, dtype=np.int64))])
        if coupling.size and np.max(coupling) > 1e-9 * max(1.0, float(np.max(np.abs(A)))):
            i, j = np.unravel_index(int(np.argmax(coupling)), coupling.shape)
            raise InvalidInputError(
                f"{self.model.name!r} declares {self.model.state_names[cyc[j]]!r} cyclic but the rate of "
                f"{self.model.state_names[self.nc[i]]!r} depends on it; fix cyclic_coordinates."
            )
        J, _ = self.jacobian(y)
        s = np.linalg.svd(J, compute_uv=False)
        if len(s) < self.n_y or s[-1] < 1e-9 * max(1.0, s[0]):
            raise InvalidInputError(
                f"the steady turns of {self.model.name!r} are not isolated (the trim conditions have rank "
                f"{int(np.sum(s > 1e-9 * max(1.0, s[0])))} < {self.n_y} unknowns); declare the fixed rates "
                "(e.g. flywheel spins) or the free inputs in a turn_spec."
            )

    def trim(self, y: np.ndarray, kappa: float, residual: float) -> Trim:
        x, u = self.unpack(y)
        f = self.model.rhs(x, u)
        omega = float(f[self.i_heading])
        vx, vy = float(f[self.i_pos[0]]), float(f[self.i_pos[1]])
        if kappa == 0.0:
            radius, centre = math.inf, (math.nan, math.nan)
        else:
            radius = math.copysign(math.hypot(vx, vy), self.speed) / omega
            centre = (-vy / omega, vx / omega)  # C = G + z x v / Omega with G at the origin
        rates = np.array(f, dtype=float)
        rates[self.nc] = 0.0
        if kappa != 0.0:
            rates[list(self.i_pos)] = 0.0  # the position follows the circle (Trim.state_at)
        contact = math.nan
        if kappa == 0.0:
            contact = math.inf
        elif self.spec.wheel_radius is not None and self.spec.wheel_radius in self.model.params:
            xp, yp = contact_point(self.model, x)
            contact = math.copysign(math.hypot(float(xp) - centre[0], float(yp) - centre[1]), radius)
        return Trim(
            state=x,
            contact_radius=contact,
            inputs=u,
            lean=float(x[self.i_lean]),
            pitch=float(x[self.i_pitch]) if self.i_pitch is not None else math.nan,
            yaw_rate=omega,
            speed=vx,
            radius=radius,
            residual=residual,
            centre=centre,
            rates=rates,
            model_name=self.model.name,
            position=self.i_pos,
            heading=self.i_heading,
        )


def _curvature(radius: float) -> float:
    from appell._validate import finite

    if isinstance(radius, int | float) and math.isinf(radius):
        return 0.0
    r = finite("radius", radius)
    if r == 0.0:
        raise InvalidInputError(
            "radius=0 m is not a steady turn (infinite yaw rate); give a nonzero radius, positive to the left."
        )
    return 1.0 / r


def _rates(model: Model, omega_s: float, rates: Mapping[str, float]) -> dict[str, float]:
    out = dict(rates)
    spec = turn_spec(model)
    if "omega_s" in spec.rates:
        out["omega_s"] = omega_s
    elif omega_s != 0.0:
        raise InvalidInputError(
            f"omega_s={omega_s} rad/s but {model.name!r} has no steering flywheel; leave omega_s at 0."
        )
    return out


def steady_turn(
    model: Model,
    speed: float,
    radius: float,
    omega_s: float = 0.0,
    *,
    guess: Trim | None = None,
    **rates: float,
) -> Trim:
    """The steady turn of ``model`` at ``speed`` on a circle of ``radius``.

    Unknowns are the non-cyclic states and the free inputs; conditions are zero
    time-derivatives of the non-cyclic states (eqs. 51 and the non-cyclic rows of
    eq. 19), the speed of the reference point along the heading, the yaw rate
    ``speed / radius`` and the fixed rates of cyclic coordinates (flywheel spins).
    They are redundant but consistent (e.g. the energy balance), and are solved by
    Gauss–Newton with the model's exact Jacobian from the straight run of eq. 57 (or
    ``guess``); a step that does not converge falls back to continuation in curvature.

    For the unicycle the result holds ``M_w* = M_b* = M_s* = 0`` and the pitch
    ``gamma* = 0``: by eq. 52 ``sigma5'`` and ``sigma6'`` are proportional to ``M_b`` and
    ``M_s``, so the turn is held by the lean alone. With the flywheels at rest relative
    to the body, ``sigma4* = Omega sin(theta*)``, ``sigma3* = Omega cos(theta*)``,
    ``sigma2* = speed / R`` and ``sigma1* = sigma5* = 0``.

    Parameters
    ----------
    model : Model
        Any model with cyclic coordinates (see :func:`turn_spec`).
    speed : float
        Speed of the reference point (G) along the heading (m/s), nonzero.
    radius : float
        Signed radius of the circle of G (m): ``> 0`` left, ``< 0`` right, ``inf`` straight.
    omega_s : float
        Spin rate of the steering flywheel relative to the body, ``beta'`` (rad/s);
        only for models that have one.
    guess : Trim, optional
        Starting point (e.g. a neighbouring trim).
    **rates : float
        Other fixed rates declared by the model's :class:`TurnSpec` (the unicycle:
        ``omega_b``, the balancing flywheel's ``alpha'``, default 0: at rest).

    Returns
    -------
    Trim

    Raises
    ------
    InvalidInputError
        For a zero speed or radius, an unknown rate keyword, or no convergence.
    """
    kappa = _curvature(radius)
    problem = _TurnProblem(model, speed, _rates(model, omega_s, rates))
    y0 = problem.initial() if guess is None else np.concatenate([guess.state[problem.nc], guess.inputs[problem.free]])
    y, res = problem.solve(y0, kappa)
    if not res < TOLERANCE:
        fam = _continue(problem, [kappa], kappa_max=abs(kappa), direction=math.copysign(1.0, kappa or 1.0))
        y, res = fam[1][0]
    if not res < TOLERANCE:
        fixed = ", ".join(f"{k}={v:g}" for k, v in _rates(model, omega_s, rates).items()) or "none"
        raise InvalidInputError(
            f"no steady turn of {model.name!r} at speed={speed} m/s, radius={radius} m (least-squares residual "
            f"{res:.2e} of the trim conditions): the turn may be too tight for this speed, or the fixed rates "
            f"({fixed}) admit none; try a larger radius or other rates."
        )
    problem.check_isolated(y)
    return problem.trim(y, kappa, res)


def _continue(
    problem: _TurnProblem,
    targets: Sequence[float],
    *,
    kappa_max: float,
    direction: float,
    step: float = 0.05,
    max_steps: int = 2000,
) -> tuple[list[tuple[float, np.ndarray]], list[tuple[np.ndarray, float]]]:
    """Pseudo-arclength continuation in ``kappa`` from the straight run.

    Returns the branch points ``(kappa, y)`` and, for each target curvature, the
    solution ``(y, residual)`` refined at exactly that curvature.
    """
    y, res = problem.solve(problem.initial(), 0.0)
    if not res < TOLERANCE:
        raise InvalidInputError(
            f"the straight run of {problem.model.name!r} at speed={problem.speed} m/s is not an equilibrium of "
            f"the reduced system (residual {res:.2e}); check the model's operating point."
        )
    z = np.concatenate([y, [0.0]])
    branch = [(0.0, y.copy())]
    # tangent: null vector of [dG/dy, dG/dkappa]
    J, dk = problem.jacobian(y)
    t = np.linalg.svd(np.hstack([J, dk[:, None]]))[2][-1]
    if t[-1] * direction < 0:
        t = -t
    h = step
    for _ in range(max_steps):
        if abs(z[-1]) >= kappa_max:
            break
        zp = z + h * t
        zc = zp.copy()
        ok = False
        for _it in range(30):
            r = np.concatenate([problem.residual(zc[:-1], zc[-1]), [t @ (zc - zp)]])
            if np.max(np.abs(r)) < 1e-12:
                ok = True
                break
            J, dk = problem.jacobian(zc[:-1])
            Jz = np.vstack([np.hstack([J, dk[:, None]]), t])
            zc = zc + np.linalg.lstsq(Jz, -r, rcond=None)[0]
            if not np.all(np.isfinite(zc)):
                break
        if not ok:
            h *= 0.5
            if h < 1e-8:
                break
            continue
        J, dk = problem.jacobian(zc[:-1])
        t_new = np.linalg.svd(np.hstack([J, dk[:, None]]))[2][-1]
        if t_new @ t < 0:
            t_new = -t_new
        z, t = zc, t_new
        branch.append((float(z[-1]), z[:-1].copy()))
        h = min(h * 1.3, 4 * step)
    # refine at the targets from the nearest branch point
    kap = np.array([k for k, _ in branch])
    solved = []
    for target in targets:
        j = int(np.argmin(np.abs(kap - target)))
        solved.append(problem.solve(branch[j][1], target))
    return branch, solved


def trim_family(
    model: Model,
    speed: float,
    radii: Sequence[float] | None = None,
    *,
    min_radius: float | None = None,
    omega_s: float = 0.0,
    step: float = 0.05,
    **rates: float,
) -> TrimFamily:
    """Continue the steady turns at ``speed`` in curvature from the straight run.

    Pseudo-arclength continuation in ``kappa = 1 / radius`` (unknowns and ``kappa``
    together, tangent from the null vector of the exact Jacobian of the trim
    conditions), starting at the straight run ``kappa = 0`` of eq. 57 and marching to
    ``1 / min_radius`` (or the tightest requested radius); each requested radius is then
    refined by Newton from the nearest branch point.

    Parameters
    ----------
    model : Model
    speed : float
        m/s, nonzero.
    radii : sequence of float, optional
        Radii (m) at which :class:`Trim` objects are returned; all of one sign.
    min_radius : float, optional
        Smallest |radius| the branch reaches (m), signed like the turn (default: the
        smallest requested radius).
    omega_s : float
        Steering flywheel spin relative to the body (rad/s).
    step : float
        Initial arclength step in the scaled (unknowns, kappa) space.
    **rates : float
        Other fixed rates (see :func:`steady_turn`).

    Returns
    -------
    TrimFamily
    """
    radii = [] if radii is None else list(radii)
    kappas = [_curvature(r) for r in radii]
    if min_radius is None and not kappas:
        raise InvalidInputError("trim_family needs radii or min_radius; give the radii (m) of the turns to solve.")
    bounds = [abs(k) for k in kappas]
    if min_radius is not None:
        bounds.append(abs(_curvature(min_radius)))
    kappa_max = max(bounds)
    signs = {math.copysign(1.0, k) for k in kappas if k != 0.0}
    if min_radius is not None:
        signs.add(math.copysign(1.0, _curvature(min_radius)))
    if len(signs) > 1:
        raise InvalidInputError(
            f"radii {radii} mix left (> 0) and right (< 0) turns; continue each direction separately."
        )
    direction = signs.pop() if signs else 1.0
    problem = _TurnProblem(model, speed, _rates(model, omega_s, rates))
    branch, solved = _continue(problem, kappas, kappa_max=kappa_max, direction=direction, step=step)
    trims = []
    for r, k, (y, res) in zip(radii, kappas, solved):
        if not res < TOLERANCE:
            raise InvalidInputError(
                f"the continuation did not reach radius={r} m at speed={speed} m/s (residual {res:.2e}); "
                "try a smaller step or a larger radius."
            )
        trims.append(problem.trim(y, k, res))
    kap = np.array([k for k, _ in branch])
    Y = np.array([y for _, y in branch])
    lean_col = int(np.flatnonzero(problem.nc == problem.i_lean)[0])
    return TrimFamily(speed=problem.speed, curvature=kap, lean=Y[:, lean_col], unknowns=Y, trims=trims)


def contact_point(model: Model, x: Any) -> tuple[np.ndarray, np.ndarray]:
    """Ground-plane coordinates of the wheel's contact point P for state(s) ``x`` (m).

    ``P = G - R z2`` (eq. 8) with ``z2 = -sin(theta) y1 + cos(theta) z1`` (eqs. 1-2), so
    ``x_P = x_G - R sin(theta) sin(psi)`` and ``y_P = y_G + R sin(theta) cos(psi)``: in a
    left turn (``theta < 0``) P runs outside G's circle. The lean, heading, position and
    wheel radius are those of the model's :class:`TurnSpec`.

    Parameters
    ----------
    model : Model
    x : array_like, shape (n,) or (N, n)

    Returns
    -------
    x_P, y_P : ndarray
    """
    spec = turn_spec(model)
    if spec.wheel_radius is None or spec.wheel_radius not in model.params:
        raise InvalidInputError(
            f"model {model.name!r} declares no wheel radius parameter for the contact point "
            f"(turn_spec.wheel_radius = {spec.wheel_radius!r}); set it to the parameter's name."
        )
    X = np.asarray(x, dtype=float)
    R = model.params[spec.wheel_radius]
    names = model.state_names
    lean, psi = X[..., names.index(spec.lean)], X[..., names.index(spec.heading)]
    xg, yg = X[..., names.index(spec.position[0])], X[..., names.index(spec.position[1])]
    return xg - R * np.sin(lean) * np.sin(psi), yg + R * np.sin(lean) * np.cos(psi)


# ----------------------------------------------------------------------------- figure
def lean_figure(
    model: Model,
    speeds: Sequence[float],
    radii: Sequence[float],
    *,
    omega_s: float = 0.0,
    point_mass: bool = True,
    ax: Any = None,
) -> Figure:
    """Lean of the steady turn against speed for several radii.

    Plots ``-theta*`` (lean into a left turn, degrees) against the speed (m/s), one
    curve per radius, each computed by continuation in speed from the lowest; with
    ``point_mass`` the estimate ``atan(v^2 / (g rho))`` is drawn dashed for comparison.

    Parameters
    ----------
    model : Model
    speeds : sequence of float
        Speeds (m/s), increasing.
    radii : sequence of float
        Radii of the circle of G (m), positive (left turns).
    omega_s : float
        Steering flywheel spin (rad/s).
    point_mass : bool
        Draw the point-mass estimate (needs the parameter ``g``).
    ax : matplotlib Axes, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt

    if ax is None:
        fig, ax = plt.subplots(figsize=(6.0, 4.0), layout="constrained")
    else:
        fig = ax.figure
    v = np.asarray(speeds, dtype=float)
    g = model.params.get("g")
    for rho in radii:
        lean = []
        guess = None
        for speed in v:
            trim = steady_turn(model, float(speed), float(rho), omega_s, guess=guess)
            guess = trim
            lean.append(-math.degrees(trim.lean))
        (line,) = ax.plot(v, lean, label=rf"$\rho = {rho:g}$ m")
        if point_mass and g is not None:
            ax.plot(v, np.degrees(np.arctan(v**2 / (g * rho))), "--", color=line.get_color(), lw=0.8)
    ax.set_xlabel(r"speed $v$ (m/s)")
    ax.set_ylabel(r"lean into the turn $-\theta^*$ (deg)")
    title = f"steady turns of the {model.name}"
    if point_mass and g is not None:
        title += r" (dashed: $\arctan(v^2/g\rho)$)"
    ax.set_title(title, fontsize="medium")
    ax.legend()
    ax.grid(True, alpha=0.3)
    return fig
