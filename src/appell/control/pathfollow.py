"""Path following by gain-scheduled LQR on the reduced error model, compiled into the solvers.

:class:`PathFollower` drives the model's *contact point* along a planar
:class:`~appell.motion.paths.Path` at the speed of a
:class:`~appell.motion.paths.SpeedProfile`. It is generic: everything it needs from the
model comes from the protocol and the model's :class:`~appell.motion.trim.TurnSpec`
(lean, heading, position pair, wheel radius) and, for the flywheel speed limits, the
model's ``motor_coordinates`` (input -> cyclic coordinate whose rate is that motor's
flywheel speed relative to the body).

The law (per call of the kernel, a pure function of ``(t, x, p, g)``):

1. the contact point ``P = G - R z2`` (seed paper, eq. 8) from the lean, heading and
   position states;
2. the reference arc length ``s_ref(t)`` and speed ``v_ref(t)`` of the speed profile
   (tabulated in time, so stops with a dwell work), and the nearest point of the sampled
   path (its polyline) in a window ``|s - s_ref(t)| <= window`` (this also disambiguates
   self-crossing paths such as the figure-eight; found in O(1), see below); Frenet errors ``e_y`` (left positive) and
   ``e_psi = psi - heading(s)``;
3. a speed command ``v_c = v_ref - k_s (s - s_ref)`` (speed tracking with the along-track
   error);
4. bilinear interpolation in ``(v_c, kappa(s))`` of the tables of the steady turns
   (:func:`~appell.motion.trim.steady_turn`: the non-cyclic trim states ``x*`` — lean,
   pitch, the rates of eq. 54 — and the trim inputs ``u*``, the feed-forward) and of the
   LQR gains ``K``;
5. ``u = u* - K e`` with ``e = (x_nc - x*, e_psi, e_y)``, then the actuator limits: each
   torque clipped to ``[-M_max, M_max]`` and, for a motor whose flywheel is at its top
   speed (the rate of its coordinate at the limit), a torque that would spin it further is set to zero.

The gains: at every node ``(v, kappa)`` the model's exact Jacobian at the trim
(:meth:`~appell.models.base.Model.jacobian`; the reduced system of the non-cyclic states,
eq. 51 and the non-cyclic rows of eq. 19) is extended by the heading and the lateral
position (kept cyclic coordinates), the lateral position is changed to that of the
contact point (``delta y_P = delta y_G + R cos(lean*) delta lean``), the curvature
coupling ``e_psi' = psi' - kappa v (1 + kappa e_y)`` is added, and
:func:`control.lqr` gives ``K``. Below ``lateral_speed`` the lateral offset is not
controllable (a unicycle at rest cannot move sideways), so those nodes leave it out.

Cost (issue #13: a 20 s lane change should cost little more than a 20 s PD run; measured by
``benchmarks/bench_pathfollow.py``). Profiling the first kernel showed the time spread over
the nearest-point search, the gain interpolation and per-call overheads, so each was cut
without changing the law:

* **projection in O(1)**: instead of scanning the window (about 150 samples), the kernel
  starts on the segment at ``s_ref(t)`` and steps by the projection parameter
  ``tau`` (``j <- j + floor(tau)``: on a straight segment the first step lands, on a curve
  two or three do), then compares the neighbouring segment on the near side (the inner
  side of a bend, where the feet on two segments overlap). The result is the nearest point
  of the window's polyline whenever it is an interior local minimum closer than the
  uniqueness radius ``min(window, 0.5 / kappa_max)`` (within that distance of a path whose
  window turns by less than a half circle the nearest point is unique); otherwise (a
  point far off the path, a minimum at an open end, no convergence in 8 steps) the kernel
  falls back to the brute-force window search. Starting from ``s_ref`` (not from the
  previous call's answer) keeps the kernel a pure function of ``(t, x)`` and keeps the
  figure-eight's self-crossing on the branch of the reference, as the window did.
  ``projection="window"`` runs the brute-force search on every call (the reference the
  tests and the benchmark compare with: the same runs to rounding);
* **the heading's sine and cosine** from tabulated ``cos, sin`` of the samples turned by
  the small interpolated angle (Taylor series, exact to rounding below 0.05 rad);
* **the gain law generated** for the model's sizes
  (:func:`appell.control._pathfollow_kernel._law_source`): each cell's bilinear interpolant
  stored as a polynomial ``A + dv B + dk C + dv dk D`` (three multiply-adds per entry, no
  weights, no division; equal to the bilinear formula to 1e-12), the cell found by counting
  the interior grid nodes below the point over constant ranges (no search loop), ``K e`` one
  loop that LLVM vectorizes (the kernel compiles with reassociation), the flywheel rates
  sharing their trigonometric terms, the segments' ``1 / |L|^2`` tabulated, and the reads of
  ``g`` at computed offsets unsigned (no wraparound checks);
* **no reference counting per call**: no helper takes an array (the window search is inline)
  and the limits are branch-free (``min``/``max``), which lets numba prune the increments and
  decrements of the arrays' reference counts (two atomic operations per array and call
  otherwise: the window search as a helper cost a fifth of the call);
* **the flywheel rates only near their limits**: a rate's sines and cosines (eq. 19) are
  taken only where a bound of it without them
  (:func:`~appell.control.limits.rate_bound`) reaches the rate limit; below, the rate
  cannot reach the limit and the limit's test comes out as with the rate (elsewhere the
  sines and cosines take 0, libm's fast path: branch-free). A lane change never needs them.

Issue #27 measured the default law (every RK4 stage) at 3.2x a PD run; these cuts bring it
to about 1.75x (CPU time, ``benchmarks/results/pathfollow.md``), 130 -> 50 ns a call (the
flywheel rates' trigonometry was 13 ns of it). What is left is the contact point's
trigonometry, the projection, the interpolated law and the time table, lookup and limits:
a 1.5x run needs about 33 ns a call. Measured without a gain (the same law to rounding):
inline series for the sines and cosines, the cell by an early exit, ``K e`` expanded in
the curvature offset.

A sampled-data law cuts the calls further: ``hold_input=True`` evaluates the law once per
RK4 step and holds it over the step (1.2x PD), and :class:`appell.control.Sampled` samples
it at any rate with a delay.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from appell.control._pathfollow_kernel import K_NODES, V_NODES, _kernel_source
from appell.control.base import HOLD_INPUT_SOURCE, Controller, ControllerKernel
from appell.control.limits import PyJit, limits_arrays
from appell.errors import InvalidInputError

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model
    from appell.motion.paths import Path, SpeedProfile

__all__ = ["HEADER", "MAX_TABLE_SAMPLES", "PathFollower", "limits_arrays", "start_state"]  # limits_arrays re-exported

#: Length of the header of the run-time array ``g``.
HEADER = 24

#: Most samples of the path follower's path table and of its reference (time) table: 1e7
#: (six and four arrays of 80 MB, built in a few seconds).
MAX_TABLE_SAMPLES = 10_000_000

#: The nearest-point searches: the O(1) segment steps (with the window search as fallback), or
#: the brute-force window search on every call (the reference).
_PROJECTIONS = ("fast", "window")


#: The path follower's numeric options that must be > 0 (the others must be >= 0).
_POSITIVE_OPTIONS = ("input_weight", "window", "spacing", "lateral_speed")


def _check_options(*, weights: Mapping[str, float] | None, hold_input: Any, **options: Any) -> None:
    """Refuse a non-finite, non-numeric or negative option (``preview=inf``, ``input_weight=True``)."""
    if not isinstance(hold_input, (bool, np.bool_)):
        raise InvalidInputError(f"PathFollower hold_input={hold_input!r} is not a boolean; give True or False.")
    items = [(f"weights[{k!r}]", v) for k, v in (weights or {}).items()] + list(options.items())
    for name, value in items:
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise InvalidInputError(f"PathFollower {name}={value!r} is not a number; give a finite number.")
        if not math.isfinite(value):
            raise InvalidInputError(f"PathFollower {name}={value} is not finite; give a finite number.")
        if name in _POSITIVE_OPTIONS and value <= 0:
            raise InvalidInputError(f"PathFollower {name}={value:g} must be positive; give a value > 0.")
        if value < 0:
            raise InvalidInputError(f"PathFollower {name}={value:g} is negative; give a value >= 0.")


class PathFollower(Controller):
    """Gain-scheduled LQR path following of the contact point (see the module docstring).

    Parameters
    ----------
    path : Path
        Path of the contact point.
    speed : SpeedProfile
        Speed schedule along it.
    torque_limit : float, sequence or mapping, optional
        Torque saturation per motor (N m); see :func:`limits_arrays`.
    flywheel_rate_limit : float or mapping, optional
        Top flywheel speeds relative to the body (rad/s).
    weights : mapping, optional
        LQR state weights by reduced-state name (the model's non-cyclic states, ``"e_psi"``,
        ``"e_y"``): ``Q = diag(weights)``; missing entries take Bryson-rule defaults.
    input_weight : float
        ``R = input_weight * I`` of the LQR (1/(N m)^2).
    speed_gain : float
        ``k_s`` of the speed command (1/s).
    window : float
        Half-width of the nearest-point search around ``s_ref(t)`` (m).
    spacing : float
        Arc-length spacing of the sampled path (m).
    lateral_speed : float
        Below this speed (m/s) the gains leave the lateral offset out.
    t_pad : float
        Time after the speed profile's end the reference covers (s; the path continues straight).
    preview : float
        Curvature preview time of the schedule (s).
    max_speed_correction : float
        Largest change of the speed command by the along-track error (m/s).
    projection : {"fast", "window"}
        Nearest-point search: the O(1) segment steps with the window search as a fallback
        (the default), or the brute-force search of the window on every call (the reference;
        same results, several times slower).
    hold_input : bool
        Sampled-data control: the law is evaluated once per RK4 step, at its start, and its
        input held over the step (a zero-order hold at the solver's step, as a digital
        controller running at 1/dt, 1 kHz at dt = 1e-3). The law is then called once per
        step instead of once per stage (the run costs about half). The default ``False``
        evaluates it at every stage (a continuous-time law), as the adaptive solvers need;
        the hold is not free of cost in accuracy either: on the delivery route (stops, flywheels
        at their limits) it raises the largest cross-track error from 0.13 to 0.53 m, while
        on the lane change it changes nothing visible.
    """

    name = "PathFollower"

    def __init__(
        self,
        path: Path,
        speed: SpeedProfile,
        *,
        torque_limit: Any = None,
        flywheel_rate_limit: Any = None,
        weights: Mapping[str, float] | None = None,
        input_weight: float = 1.0,
        speed_gain: float = 0.5,
        window: float = 1.5,
        spacing: float = 0.02,
        lateral_speed: float = 0.3,
        t_pad: float = 15.0,
        preview: float = 0.3,
        max_speed_correction: float = 0.3,
        projection: str = "fast",
        hold_input: bool = False,
    ) -> None:
        if projection not in _PROJECTIONS:
            raise InvalidInputError(
                f"PathFollower projection={projection!r} is not one of {', '.join(map(repr, _PROJECTIONS))}; "
                "use 'fast' (the default) or 'window' (the brute-force reference)."
            )
        _check_options(
            weights=weights,
            input_weight=input_weight,
            speed_gain=speed_gain,
            window=window,
            spacing=spacing,
            lateral_speed=lateral_speed,
            t_pad=t_pad,
            preview=preview,
            max_speed_correction=max_speed_correction,
            hold_input=hold_input,
        )
        from appell.motion.paths import Path, SpeedProfile

        if not isinstance(path, Path):
            raise InvalidInputError(
                f"PathFollower path={path!r} is not a Path; build one from segments, e.g. "
                "Path([Line(50.0), Arc(10.0, 1.57)]), or take a shipped route's: route('iso_lane_change').path."
            )
        if not isinstance(speed, SpeedProfile):
            raise InvalidInputError(
                f"PathFollower speed={speed!r} is not a SpeedProfile; give one over the path's length, e.g. "
                "SpeedProfile(path.length, cruise=3.0, accel=1.0, decel=1.0), "
                "or a route's: route('iso_lane_change').speed."
            )
        # the curvature is previewed v_ref * preview ahead: past the profile's end it reads the run-out
        if preview > speed.duration:
            raise InvalidInputError(
                f"PathFollower preview={preview:g} s is longer than the speed profile ({speed.duration:.3g} s): the "
                "schedule would look past the end of the path for the whole run; give a preview of a fraction of a "
                "second (the default is 0.3 s)."
            )
        self.projection = projection
        self.hold_input = bool(hold_input)
        self.path = path
        self.speed = speed
        self.torque_limit = torque_limit
        self.flywheel_rate_limit = flywheel_rate_limit
        self.weights = dict(weights or {})
        self.input_weight = float(input_weight)
        self.speed_gain = float(speed_gain)
        self.window = float(window)
        self.spacing = float(spacing)
        self.lateral_speed = float(lateral_speed)
        self.t_pad = float(t_pad)
        self.preview = float(preview)
        self.max_speed_correction = float(max_speed_correction)
        self.model: Model | None = None
        self._g: np.ndarray | None = None
        self._source: str | None = None
        self._py: Any = None
        self._frenet: Any = None
        self._schedule_fn: Any = None
        self.node_tables = np.zeros((0, 0, 0))

    # ------------------------------------------------------------------ design
    def _check_tables(self) -> None:
        """Refuse path and time tables above :data:`MAX_TABLE_SAMPLES` before building them.

        The design samples the path every ``spacing`` metres (plus the straight run-out) and
        the reference every 0.02 s over the profile and ``t_pad``; both are arrays of the
        controller's parameter vector.
        """
        from appell._validate import check_budget

        # spacing, window and t_pad were checked finite and in range where they entered (__init__)
        run_out = self.t_pad * max(self.speed.v_end, 0.5) + 2 * self.window
        path_samples = (self.path.length + run_out) / self.spacing + 2
        time_samples = (self.speed.duration + self.t_pad) / 0.02 + 2
        check_budget(
            f"the path follower's path table (a {self.path.length:g} m path and {run_out:g} m of run-out "
            f"every spacing = {self.spacing:g} m)",
            path_samples,
            MAX_TABLE_SAMPLES,
            "samples",
            "raise spacing, shorten the path or t_pad",
            need=6 * 8.0 * path_samples,
        )
        check_budget(
            f"the path follower's reference table ({self.speed.duration:g} s of speed profile and "
            f"t_pad = {self.t_pad:g} s, every 0.02 s)",
            time_samples,
            MAX_TABLE_SAMPLES,
            "samples",
            "shorten the speed profile (higher accel, decel or cruise) or t_pad",
            need=4 * 8.0 * time_samples,
        )

    def bind(self, model: Model) -> PathFollower:
        """This controller designed for ``model``: trims, LQR gain tables and the sampled path."""
        if self.model is model and self._g is not None:
            return self
        out = PathFollower(
            self.path,
            self.speed,
            torque_limit=self.torque_limit,
            flywheel_rate_limit=self.flywheel_rate_limit,
            weights=self.weights,
            input_weight=self.input_weight,
            speed_gain=self.speed_gain,
            window=self.window,
            spacing=self.spacing,
            lateral_speed=self.lateral_speed,
            t_pad=self.t_pad,
            preview=self.preview,
            max_speed_correction=self.max_speed_correction,
            projection=self.projection,
            hold_input=self.hold_input,
        )
        out._design(model)
        return out

    def _design(self, model: Model) -> None:
        from appell.motion.trim import turn_spec

        if model.n_inputs == 0:
            raise InvalidInputError(
                f"PathFollower cannot steer {model.name!r}: the model has no inputs; follow a path with a model "
                "that has torques to command (e.g. 'unicycle')."
            )
        spec = turn_spec(model)
        names = tuple(model.state_names)
        if spec.wheel_radius is None or spec.wheel_radius not in model.params:
            raise InvalidInputError(
                f"PathFollower needs the wheel radius of {model.name!r} (turn_spec.wheel_radius) for the contact point."
            )
        cyclic = set(model.cyclic_coordinates)
        nc = [i for i, s in enumerate(names) if s not in cyclic]
        self.reduced_names = tuple(names[i] for i in nc) + ("e_psi", "e_y")
        unknown = [k for k in self.weights if k not in self.reduced_names]
        if unknown:
            raise InvalidInputError(
                f"PathFollower weight {unknown[0]!r} is not a reduced state; valid: {', '.join(self.reduced_names)}."
            )
        tl, rl, flag = limits_arrays(model, self.torque_limit, self.flywheel_rate_limit)
        self.torque_limits, self.rate_limits, self.rate_flags = tl, rl, flag
        self._check_tables()
        # sampled path
        L = self.path.length
        n_s = max(2, int(math.ceil(L / self.spacing)) + 1)
        ds = L / (n_s - 1)
        s = np.linspace(0.0, L, n_s)
        px, py, ph, pk = (np.asarray(a, dtype=float) for a in self.path.evaluate(s))
        ph = np.unwrap(ph)
        # run-out: the path continued straight along its end tangent, for the time after the profile
        n_ext = int(math.ceil((self.t_pad * max(self.speed.v_end, 0.5) + 2 * self.window) / ds))
        e = ds * np.arange(1, n_ext + 1)
        px = np.concatenate([px, px[-1] + e * math.cos(ph[-1])])
        py = np.concatenate([py, py[-1] + e * math.sin(ph[-1])])
        ph = np.concatenate([ph, np.full(n_ext, ph[-1])])
        pk = np.concatenate([pk[:n_s], np.zeros(n_ext)])
        n_s = len(px)
        # radius within which the nearest point on the window's polyline is unique (O(1) projection)
        turn = float(np.max(np.abs(np.diff(ph)))) / ds if n_s > 1 else 0.0
        k_all = max(float(np.max(np.abs(pk))), turn, 1e-9)
        self.unique_radius = min(self.window, 0.5 / k_all)
        # time table of the reference
        dt_t = 0.02
        T = self.speed.duration + self.t_pad
        tt = np.arange(0.0, T + dt_t, dt_t)
        s_ref = np.asarray(self.speed.s_at(tt), dtype=float)
        v_ref = np.asarray(self.speed.speed(s_ref), dtype=float)
        after = tt > self.speed.duration
        v_ref[after] = self.speed.v_end
        s_ref[after] = self.speed.length + self.speed.v_end * (tt[after] - self.speed.duration)
        # dwell: at rest
        dwell = np.r_[np.diff(s_ref) <= 0, False]
        v_ref[dwell & (v_ref < 1e-9)] = 0.0
        # grids
        vmax = float(np.max(self.speed.v))
        v_grid = np.unique(np.concatenate([[0.0, self.lateral_speed], np.linspace(0.5, vmax + 0.5, 6)]))
        v_grid = v_grid[v_grid <= vmax + 0.5 + 1e-9]
        kmax = max(0.01, 1.1 * float(np.max(np.abs(pk))))
        k_grid = np.linspace(-kmax, kmax, 7)
        self.v_grid, self.k_grid = v_grid, k_grid
        nr = len(nc) + 2
        tables = self._gain_tables(model, spec, nc, v_grid, k_grid)
        self.node_tables = tables  # (n_v, n_k, block): K row by row, x* (nr entries), u* at the nodes
        i_R = list(model.params).index(spec.wheel_radius)
        header = np.zeros(HEADER)
        header[:24] = [
            n_s,
            ds,
            len(tt),
            dt_t,
            len(v_grid),
            len(k_grid),
            nr,
            self.window,
            self.speed_gain,
            names.index(spec.lean),
            names.index(spec.heading),
            names.index(spec.position[0]),
            names.index(spec.position[1]),
            i_R,
            self.preview,
            self.max_speed_correction,
            1.0 if self.projection == "window" else 0.0,
            self.unique_radius**2,
            *_uniform_tail(v_grid),
            1.0 / dt_t,
            1.0 / ds,
            1.0 / ds**2,
        ]
        big = 1e300
        g = np.concatenate(
            [
                header,
                np.array(nc, dtype=float),
                np.where(np.isfinite(tl), tl, big),
                np.where(np.isfinite(rl), rl, big),
                flag,
                px,
                py,
                ph,
                pk,
                np.cos(ph),
                np.sin(ph),
                s_ref,
                v_ref,
                v_grid,
                k_grid,
                _cell_polynomials(tables, v_grid, k_grid).ravel(),
                _inverse_lengths(px, py),
                _interior_nodes(v_grid, V_NODES),
                _interior_nodes(k_grid, K_NODES),
            ]
        )
        self._g = np.ascontiguousarray(g)
        self._limit_offset = HEADER + len(nc)
        self.gain_names = tuple(f"torque_max_{n}" for n in model.input_names)
        self._source = _kernel_source(model, spec, nc, i_R)
        self.model = model
        self._py = None
        self._frenet = None
        self._schedule_fn = None

    def _weights(self, names: Sequence[str], spec: Any) -> np.ndarray:
        q = []
        for n in names:
            if n in self.weights:
                q.append(float(self.weights[n]))
            elif n == "e_y":
                q.append(1.0 / 0.02**2)
            elif n == "e_psi":
                q.append(1.0 / 0.1**2)
            elif n == spec.lean:
                q.append(1.0 / 0.2**2)
            elif n == spec.pitch:
                q.append(1.0 / 0.1**2)
            else:
                q.append(1.0 / 3.0**2)
        return np.diag(q)

    def _gain_tables(
        self, model: Model, spec: Any, nc: list[int], v_grid: np.ndarray, k_grid: np.ndarray
    ) -> np.ndarray:
        import control as ct

        from appell.motion.trim import steady_turn

        names = tuple(model.state_names)
        m = model.n_inputs
        nr = len(nc) + 2
        idx = [*nc, names.index(spec.heading), names.index(spec.position[1])]
        i_lean_r = nc.index(names.index(spec.lean))
        R = model.params[spec.wheel_radius]
        Q = self._weights(self.reduced_names, spec)
        Rm = self.input_weight * np.eye(m)
        out = np.zeros((len(v_grid), len(k_grid), m * nr + nr + m))
        for a, v in enumerate(v_grid):
            guess = None
            order = np.argsort(np.abs(k_grid))
            for b in order:
                kap = float(k_grid[b])
                if v < self.lateral_speed - 1e-12 or v == 0.0:
                    x = _rest_state(model, float(v))
                    u = np.zeros(m)
                    kap_eff = 0.0
                else:
                    radius = math.inf if kap == 0.0 else 1.0 / kap
                    trim = steady_turn(model, float(v), radius, guess=guess if kap != 0.0 else None)
                    guess = trim if kap != 0.0 else None
                    x, u = trim.state, trim.inputs
                    kap_eff = kap
                A_full, B_full = model.jacobian(x, u)
                A = A_full[np.ix_(idx, idx)].copy()
                B = B_full[idx].copy()
                A[:, -1] = 0.0
                # contact-point lateral offset: z_y = y_G + R cos(lean*) lean
                T = np.eye(nr)
                T[-1, i_lean_r] = R * math.cos(x[names.index(spec.lean)])
                Ti = np.linalg.inv(T)
                A = T @ A @ Ti
                B = T @ B
                A[-2, -1] += -(kap_eff**2) * float(v)
                keep = list(range(nr - 1)) if (v < self.lateral_speed - 1e-12 or v == 0.0) else list(range(nr))
                K = np.zeros((m, nr))
                K[:, keep] = _lqr_invariant_free(ct, A[np.ix_(keep, keep)], B[keep], Q[np.ix_(keep, keep)], Rm)
                out[a, b, : m * nr] = np.asarray(K).ravel()
                out[a, b, m * nr : m * nr + nr - 2] = x[nc]
                out[a, b, m * nr + nr :] = u
        return out

    # ------------------------------------------------------------------ the law
    def _bound(self) -> tuple[np.ndarray, str]:
        if self._g is None or self._source is None or self.model is None:
            raise InvalidInputError("this PathFollower is not bound to a model: use PathFollower(...).bind(model).")
        return self._g, self._source

    def law(self, t: float, x: np.ndarray) -> np.ndarray:
        """Inputs at time ``t`` and state ``x`` (the kernel's source run as Python).

        Parameters
        ----------
        t : float
            Time (s).
        x : ndarray
            State, shape ``(n_states,)``, in the model's units (m, rad, m/s, rad/s).
        """
        g, src = self._bound()
        assert self.model is not None
        if self._py is None:
            ns: dict[str, Any] = {
                "np": np,
                "math": math,
                "njit": PyJit(),
                "_JIT": {},
                "N_STATES": self.model.n_states,
                "N_INPUTS": self.model.n_inputs,
            }
            from appell.mechanics._runtime import namespace_source

            exec(compile(namespace_source(True) + src, "<PathFollower>", "exec"), ns)
            self._py = ns["control"]
        X = np.asarray(x, dtype=float)
        if X.ndim == 2:
            return np.stack([self.law(t, xi) for xi in X])
        u = np.zeros(self.model.n_inputs)
        self._py(float(t), X, self.model.p, g, u)
        return u

    def frenet(self, t: float, x: np.ndarray) -> np.ndarray:
        """``(s, e_y, e_psi, s_ref)`` of the compiled kernel at time ``t`` and state(s) ``x``.

        The arc length of the contact point's nearest point on the sampled path (m), its
        lateral offset (m, left positive), the heading error (rad) and the reference arc length
        ``s_ref(t)`` (m), by this controller's projection (``"fast"`` or ``"window"``).

        Parameters
        ----------
        t : float
            Time (s).
        x : ndarray
            State ``(n_states,)`` or states ``(n, n_states)``, in the model's units.
        """
        g, _ = self._bound()
        assert self.model is not None
        if self._frenet is None:
            self._frenet = self._kernel_function("frenet")
        X = np.asarray(x, dtype=float)
        if X.ndim == 2:
            return np.stack([self.frenet(t, xi) for xi in X])
        out = np.zeros(4)
        self._frenet(float(t), np.ascontiguousarray(X), self.model.p, g, out)
        return out

    def _kernel_function(self, name: str) -> Any:
        """``name`` of the controller's kernel source, compiled as the kernel is (not cached on disk)."""
        from numba import njit

        from appell.mechanics._runtime import namespace_source
        from appell.simulate.jit.module import JIT_OPTIONS

        _, src = self._bound()
        assert self.model is not None
        ns: dict[str, Any] = {
            "np": np,
            "njit": njit,
            "_JIT": {k: v for k, v in JIT_OPTIONS.items() if k != "cache"},  # as the kernel
            "N_STATES": self.model.n_states,
            "N_INPUTS": self.model.n_inputs,
        }
        exec(compile(namespace_source(True) + src, f"<PathFollower.{name}>", "exec"), ns)
        return ns[name]

    def _schedule(self, v: float, kappa: float) -> np.ndarray:
        """The compiled kernel's gain block at speed ``v`` and curvature ``kappa`` (its cell lookup)."""
        g, _ = self._bound()
        if self._schedule_fn is None:
            self._schedule_fn = self._kernel_function("schedule")
        out = np.zeros(self.node_tables.shape[-1])
        self._schedule_fn(float(v), float(kappa), g, out)
        return out

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Inputs at ``t = 0`` for the state(s) ``x``."""
        return self.law(0.0, x)

    def gain_rows(self, values: Any) -> np.ndarray:
        """Full ``g`` rows for a batch whose runs differ in their torque limits (N m per input).

        The run-time gains of this controller are the torque limits ``torque_max_<input>``
        (``inf`` for none); the path, the schedule and the gain tables are shared.
        """
        g, _ = self._bound()
        arr = np.asarray(values, dtype=float)
        if arr.ndim == 1:
            arr = arr[None, :]
        m = len(self.gain_names)
        if arr.ndim != 2 or arr.shape[1] != m or np.any(~(arr > 0)):
            raise InvalidInputError(
                f"gains for PathFollower are torque limits of shape (N, {m}) ({', '.join(self.gain_names)}), "
                f"all > 0; got shape {np.shape(values)}."
            )
        rows = np.repeat(g[None, :], arr.shape[0], axis=0)
        o = self._limit_offset
        rows[:, o : o + m] = np.where(np.isfinite(arr), arr, 1e300)
        return np.ascontiguousarray(rows)

    def kernel(self) -> ControllerKernel:
        """The compiled form, which the solvers inline (:class:`ControllerKernel`)."""
        g, src = self._bound()
        if self.hold_input:
            src = HOLD_INPUT_SOURCE + src
        return ControllerKernel(src, g, "path-held" if self.hold_input else "path", allocation_free=True)

    def describe(self) -> str:
        """One-line description."""
        return f"PathFollower(length={self.path.length:.2f} m, duration={self.speed.duration:.2f} s)"


def _cell_tables(tables: np.ndarray) -> np.ndarray:
    """The node tables ``(n_v, n_k, blk)`` regrouped by cell: ``(cells_v, cells_k, 4, blk)``.

    Cell ``(i, k)`` holds the blocks of its corners ``(i, k), (i, k+1), (i+1, k), (i+1, k+1)``
    side by side (a single grid line keeps one cell of repeated nodes).
    """
    n_v, n_k = tables.shape[:2]
    iv = np.arange(max(n_v - 1, 1))
    ik = np.arange(max(n_k - 1, 1))
    iv2 = np.minimum(iv + 1, n_v - 1)
    ik2 = np.minimum(ik + 1, n_k - 1)
    corners = [tables[np.ix_(a, b)] for a, b in ((iv, ik), (iv, ik2), (iv2, ik), (iv2, ik2))]
    return np.ascontiguousarray(np.stack(corners, axis=2))


def _cell_sides(grid: np.ndarray) -> np.ndarray:
    """Side of every cell of a grid as the kernel computes it (``grid[i + 1] - grid[i]``; 0 for one node)."""
    return np.diff(grid) if len(grid) > 1 else np.zeros(1)


def _cell_polynomials(tables: np.ndarray, v_grid: np.ndarray, k_grid: np.ndarray) -> np.ndarray:
    """The bilinear interpolant of every cell as a polynomial: ``(cells_v, cells_k, 4, blk)``.

    In cell ``(i, k)`` with offsets ``dv = v - v_i`` in ``[0, hv]`` and ``dk = kappa - kappa_k``
    in ``[0, hk]``, the bilinear interpolant of the corner values ``f00, f01, f10, f11`` is
    ``A + dv B + dk C + dv dk D`` with ``A = f00``, ``B = (f10 - f00) / hv``,
    ``C = (f01 - f00) / hk`` and ``D = (f11 - f10 - f01 + f00) / (hv hk)`` (``B``, ``D`` = 0 on
    a single speed line, ``C``, ``D`` = 0 on a single curvature line). The kernel evaluates it
    with three multiply-adds per entry: no weights, no division.
    """
    corners = _cell_tables(tables)
    f00, f01, f10, f11 = (corners[:, :, q, :] for q in range(4))
    hv = _cell_sides(v_grid)[:, None, None]
    hk = _cell_sides(k_grid)[None, :, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        inv_v = np.where(hv > 0, 1.0 / np.where(hv > 0, hv, 1.0), 0.0)
        inv_k = np.where(hk > 0, 1.0 / np.where(hk > 0, hk, 1.0), 0.0)
    B = (f10 - f00) * inv_v
    C = (f01 - f00) * inv_k
    D = ((f11 - f10) - (f01 - f00)) * inv_v * inv_k
    return np.ascontiguousarray(np.stack([f00, B, C, D], axis=2))


def _interior_nodes(grid: np.ndarray, most: int) -> np.ndarray:
    """The interior nodes ``grid[1:-1]`` padded with ``+inf`` to ``most - 2`` (the kernel's cell count)."""
    inner = np.asarray(grid[1:-1], dtype=float)
    if len(grid) > most:  # pragma: no cover - the design builds at most `most` nodes
        raise InvalidInputError(f"a PathFollower grid has {len(grid)} nodes, more than the kernel's {most}.")
    return np.concatenate([inner, np.full(most - 2 - len(inner), np.inf)])


def _inverse_lengths(px: np.ndarray, py: np.ndarray) -> np.ndarray:
    """``1 / |segment|^2`` of the sampled path's segments, 0 for a zero length (and a last pad entry)."""
    bx = np.diff(px)
    by = np.diff(py)
    L2 = bx * bx + by * by
    with np.errstate(divide="ignore"):
        inv = np.where(L2 > 0, 1.0 / np.where(L2 > 0, L2, 1.0), 0.0)
    return np.concatenate([inv, [0.0]])


def _uniform_tail(grid: np.ndarray) -> tuple[float, float, int]:
    """``(start, 1 / step, index)`` of the uniform tail of a sorted grid (the kernel's cell guess)."""
    if len(grid) < 3:
        return float(grid[0]), 0.0, 0
    h = np.diff(grid)
    i = len(h) - 1
    while i > 0 and abs(h[i - 1] - h[-1]) <= 1e-9 * abs(h[-1]):  # at most len(grid) - 2 steps
        i -= 1
    return float(grid[i]), 1.0 / float(h[-1]), int(i)


def _rest_state(model: Model, v: float) -> np.ndarray:
    try:
        return np.asarray(model.operating_point(speed=v), dtype=float)
    except (InvalidInputError, TypeError):
        return np.asarray(model.operating_point(), dtype=float)


def start_state(model: Model, path: Path, speed: float, *, lateral: float = 0.0, heading: float = 0.0) -> np.ndarray:
    """The steady motion at the path's start: its trim, with the contact point on the path.

    At ``speed > 0`` on a curved start the non-cyclic states are those of the steady turn
    (:func:`~appell.motion.trim.steady_turn`, leaning into it); on a straight start or at
    rest those of eq. 57 (upright). The heading is the path's start heading plus
    ``heading`` (rad); G is placed so that the contact point ``P = G - R z2`` (eq. 8) lies
    ``lateral`` (m, to the left) off the path's start.

    Parameters
    ----------
    model : Model
        The model to start (with a :class:`~appell.motion.trim.TurnSpec`).
    path : Path
        The reference path.
    speed : float
        Start speed (m/s), >= 0.
    lateral : float, optional
        Offset of the contact point from the path's start, to the left (m).
    heading : float, optional
        Heading relative to the path's start heading (rad).
    """
    from appell.motion.trim import steady_turn, turn_spec

    spec = turn_spec(model)
    names = tuple(model.state_names)
    x0, y0, h0, k0 = (float(np.asarray(a).reshape(-1)[0]) for a in path.evaluate(np.array([0.0])))
    if speed > 0 and abs(k0) > 1e-9:
        x = steady_turn(model, float(speed), 1.0 / k0).state.copy()
    else:
        x = _rest_state(model, float(speed)).copy()
    psi = h0 + heading
    th = x[names.index(spec.lean)]
    R = model.params[spec.wheel_radius] if spec.wheel_radius else 0.0
    xp, yp = x0 - lateral * math.sin(h0), y0 + lateral * math.cos(h0)
    x[names.index(spec.heading)] = psi
    x[names.index(spec.position[0])] = xp + R * math.sin(th) * math.sin(psi)
    x[names.index(spec.position[1])] = yp - R * math.sin(th) * math.cos(psi)
    return x


def _lqr_invariant_free(
    ct: Any, A: np.ndarray, B: np.ndarray, Q: np.ndarray, Rm: np.ndarray, rtol: float = 1e-6
) -> np.ndarray:
    """LQR gain with the linear invariants of ``[A B]`` absorbed by equilibrium directions.

    A left null vector ``w`` of ``[A B]`` (``w^T A = 0``, ``w^T B = 0``) is a conserved
    quantity no input can change (for the unicycle at the straight run: the vertical angular
    momentum, see :mod:`appell.motion.trim`); the Riccati equation has no stabilising
    solution with it, and a feedback that fights it leaves a steady offset. The design is made
    on the complement ``N`` (orthonormal basis of ``w^T x = 0``, invariant under ``A``), and
    the error is first moved along an equilibrium direction ``v`` (the projection of ``w`` on
    the null space of ``A``; for the unicycle the steering flywheel's rate, which stores the
    conserved momentum) onto that complement: ``K = K_N N^T (I - v w^T / (w^T v))``.
    """
    M = np.hstack([A, B])
    U, S, _ = np.linalg.svd(M)
    rank = int(np.sum(S > rtol * max(1.0, S[0])))
    n = A.shape[0]
    if rank == n:
        K, _, _ = ct.lqr(A, B, Q, Rm)
        return np.asarray(K)
    N = U[:, :rank]
    W = U[:, rank:]
    Qn = N.T @ Q @ N
    Kn, _, _ = ct.lqr(N.T @ A @ N, N.T @ B, 0.5 * (Qn + Qn.T), Rm)
    _, Sa, Vta = np.linalg.svd(A)
    null = Vta[int(np.sum(Sa > rtol * max(1.0, Sa[0]))) :].T
    V = null @ (null.T @ W)
    P = np.eye(n)
    WV = W.T @ V
    if null.shape[1] and abs(np.linalg.det(WV)) > 1e-12:
        P = P - V @ np.linalg.solve(WV, W.T)
    return np.asarray(Kn) @ N.T @ P
