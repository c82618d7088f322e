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
* **the gain law generated straight-line** for the model's sizes (:func:`_law_source`):
  the interpolated products stay in registers (a loop updating ``u[i]`` goes through
  memory), the flywheel rates share their trigonometric terms, the gain tables are regrouped
  by cell (the four corner blocks side by side) and indexed unsigned (no wraparound
  checks), the cells are found by index arithmetic, and divisions by constants are
  multiplications by header reciprocals;
* **no reference counting per call**: the limits are branch-free (``min``/``max``), which
  lets numba prune the increments and decrements of the arrays' reference counts (two
  atomic operations per array and call otherwise).

A sampled-data law (a zero-order hold at, e.g., 1 kHz) would cut the calls further, but it
needs the held input as solver state: the kernel protocol ``control(t, x, p, g, u)`` is a
pure function of the stage's state, which cannot know the state at the last sample
instant, so it is not offered here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from appell.control.base import HOLD_INPUT_SOURCE, Controller, ControllerKernel
from appell.control.limits import PyJit, limits_arrays, motor_rates_source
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

#: Segment steps of the O(1) projection before it falls back to the window search.
_STEPS = 8


def _kernel_source(model: Model, spec: Any, nc: Sequence[int], i_R: int) -> str:
    """The kernel's source for ``model``: its sizes and state indices as constants, the law generated.

    They depend on the model only (one source, hence one compiled module, for every path and
    speed profile of a model); as compile-time constants they let numba unroll the gain loops.
    """
    from appell.control.limits import motor_coordinates

    names = tuple(model.state_names)
    m = model.n_inputs
    nr = len(nc) + 2
    coords = motor_coordinates(model)
    motors = [i for i, n in enumerate(model.input_names) if coords.get(n)]
    return (
        "\n"
        f"PF_NC = {tuple(int(i) for i in nc)!r}\n"
        f"PF_NNC = {len(nc)}\n"
        f"PF_NR = {nr}\n"
        f"PF_BLK = {m * nr + nr + m}\n"
        f"PF_LEAN = {names.index(spec.lean)}\n"
        f"PF_HEAD = {names.index(spec.heading)}\n"
        f"PF_X = {names.index(spec.position[0])}\n"
        f"PF_Y = {names.index(spec.position[1])}\n"
        f"PF_IR = {int(i_R)}\n"
        f"PF_STEPS = {_STEPS}\n"
    ) + _with_frenet(_KERNEL.replace("    #: LAW\n", _law_source(nc, m, motors)))


def _with_frenet(src: str) -> str:
    """The kernel source and ``frenet(t, x, p, g, out)``: the same code up to the Frenet errors.

    ``out = (s, e_y, e_psi, s_ref)``; the tests compare it with a brute-force projection.
    """
    start = src.index("@njit(**_JIT)\ndef control(")
    head = src[start : src.index("    # speed command with the along-track error\n")]
    head = head.replace("def control(t, x, p, g, u):", "def frenet(t, x, p, g, out):", 1)
    doc = head.splitlines()[2]
    head = head.replace(doc, '    """Frenet errors of the kernel: out = (s, e_y, e_psi, s_ref)."""', 1)
    return src + "\n\n" + head + "    out[0] = s\n    out[1] = e_y\n    out[2] = e_psi\n    out[3] = s_ref\n"


def _law_source(nc: Sequence[int], m: int, motors: Sequence[int]) -> str:
    """Kernel lines of ``u = u* - K e`` with ``(x*, u*, K)`` bilinear in the cell, then the limits.

    Generated straight-line for the model's sizes (``nc``: the non-cyclic states, ``m``
    inputs, ``motors``: the inputs with a flywheel) into the kernel's body (a function
    taking the arrays would cost their reference counting on every call): every product
    stays in a register (a loop that updates ``u[i]`` in place must go through memory, as
    ``u`` might alias ``g``),
    and the flywheel rates are evaluated side by side so that their common terms (the
    trigonometric functions of eq. 19) are computed once. The operations are those of the
    loop ``u_i = u*_i; u_i -= K_ij e_j (j = 0, 1, ...)``, in that order, then the torque
    clip to ``[-M_max, M_max]`` and, for a flywheel at its top speed, no torque that spins
    it further.
    """
    n_nc = len(nc)
    nr = n_nc + 2
    nK = m * nr

    def lerp(q: int) -> str:
        # unsigned indices: numba then skips its negative-index wraparound on each of these reads
        u = f"np.uint64({q})"
        return f"(c00 * g[b00 + {u}] + c01 * g[b01 + {u}] + c10 * g[b10 + {u}] + c11 * g[b11 + {u}])"

    lines: list[str] = []
    lines += [f"    e{j} = x[{int(nc[j])}] - {lerp(nK + j)}" for j in range(n_nc)]
    lines += [f"    e{n_nc} = e_psi", f"    e{n_nc + 1} = e_y"]
    for i in range(m):
        lines.append(f"    u{i} = {lerp(nK + nr + i)}")
        lines += [f"    u{i} -= {lerp(i * nr + j)} * e{j}" for j in range(nr)]
    lines += [f"    r{k} = _motor_rate(t, x, p, {k})" for k in motors]
    # branch-free (min, max, non-short-circuit & |): the branches keep numba from pruning the
    # reference counts of the kernel's arrays, which then cost two atomic operations each per call
    for i in range(m):
        lines.append(f"    u{i} = min(max(u{i}, -g[o_lim + {i}]), g[o_lim + {i}])")
        if i in motors:
            rl = f"g[o_lim + {m + i}]"
            pushes = f"((r{i} >= {rl}) & (u{i} > 0.0)) | ((r{i} <= -{rl}) & (u{i} < 0.0))"
            lines += [
                f"    top{i} = (g[o_lim + {2 * m + i}] > 0.5) & ({pushes})",
                f"    u{i} = 0.0 if top{i} else u{i}",
            ]
    lines += [f"    u[{i}] = u{i}" for i in range(m)]
    return "\n".join(lines) + "\n"


_KERNEL = '''
@njit(**_JIT)
def _pf_seg(xp, yp, ax, ay, ex, ey):
    """Projection of P on the segment from (ax, ay) to (ex, ey): (squared distance, clamped tau, raw tau)."""
    bx = ex - ax
    by = ey - ay
    L2 = bx * bx + by * by
    tr = ((xp - ax) * bx + (yp - ay) * by) / L2 if L2 > 0.0 else 0.0
    tau = tr
    if tau < 0.0:
        tau = 0.0
    if tau > 1.0:
        tau = 1.0
    dx = xp - ax - tau * bx
    dy = yp - ay - tau * by
    return dx * dx + dy * dy, tau, tr


@njit(**_JIT)
def _pf_window(xp, yp, g, o_px, o_py, j0, j1):
    """Nearest point of P on the segments j0 .. j1 - 1 (the brute-force reference): (j, tau)."""
    ja = j0
    wa = 0.0
    best = 1e300
    for jj in range(j0, j1):
        d, tau, tr = _pf_seg(xp, yp, g[o_px + jj], g[o_py + jj], g[o_px + jj + 1], g[o_py + jj + 1])
        if d < best:
            best = d
            ja = jj
            wa = tau
    return ja, wa


@njit(**_JIT)
def control(t, x, p, g, u):
    """Gain-scheduled LQR path following; g = header, limits, path, time table, gain tables."""
    n_s = int(g[0])
    ds = g[1]
    n_t = int(g[2])
    n_v = int(g[4])
    n_k = int(g[5])
    win = g[7]
    k_s = g[8]
    R = p[PF_IR]
    o_lim = 24 + PF_NNC
    o_px = o_lim + 3 * N_INPUTS
    o_py = o_px + n_s
    o_ph = o_py + n_s
    o_pk = o_ph + n_s
    o_pc = o_pk + n_s
    o_pn = o_pc + n_s
    o_ts = o_pn + n_s
    o_tv = o_ts + n_t
    o_vg = o_tv + n_t
    o_kg = o_vg + n_v
    o_tab = o_kg + n_k
    # contact point P = G - R z2 (eq. 8)
    rs = R * np.sin(x[PF_LEAN])
    ps = x[PF_HEAD]
    xp = x[PF_X] - rs * np.sin(ps)
    yp = x[PF_Y] + rs * np.cos(ps)
    # reference arc length and speed at t (uniform time table)
    ft = t * g[21]  # 1 / dt_t: multiplications by header reciprocals, not divisions
    if ft < 0.0:
        ft = 0.0
    it = int(ft)
    if it >= n_t - 1:
        it = n_t - 2
        ft = n_t - 1.0
    wt = ft - it
    s_ref = g[o_ts + it] * (1.0 - wt) + g[o_ts + it + 1] * wt
    v_ref = g[o_tv + it] * (1.0 - wt) + g[o_tv + it + 1] * wt
    # nearest point of the sampled path on the segments j0 .. j1 - 1 of the window around s_ref
    j0 = int((s_ref - win) * g[22])
    j1 = int((s_ref + win) * g[22]) + 1
    if j0 < 0:
        j0 = 0
    if j1 > n_s - 1:
        j1 = n_s - 1
    if j0 > j1 - 1:
        j0 = j1 - 1
    if g[16] > 0.5:
        ja, wa = _pf_window(xp, yp, g, o_px, o_py, j0, j1)
    else:
        # O(1): segment steps from the segment at s_ref (on a straight one the first step lands),
        # then the neighbour on the near side; the window search where that gives no local
        # minimum within the uniqueness radius g[17]
        j = int(s_ref * g[22])
        if j < j0:
            j = j0
        if j > j1 - 1:
            j = j1 - 1
        jprev = -1
        ok = False
        for _it in range(PF_STEPS):
            # the step needs tau only roughly: the chord length is ds (to 1e-5), no division
            ax = g[o_px + j]
            ay = g[o_py + j]
            tq = ((xp - ax) * (g[o_px + j + 1] - ax) + (yp - ay) * (g[o_py + j + 1] - ay)) * g[23]
            if tq < 0.0 and j > j0:
                jn = j + int(np.floor(tq))
                if jn < j0:
                    jn = j0
            elif tq >= 1.0 and j < j1 - 1:
                jn = j + int(np.floor(tq))
                if jn > j1 - 1:
                    jn = j1 - 1
            else:
                ok = True
                break
            if jn == jprev:
                ok = True
                break  # back and forth over one vertex: that vertex is the nearest point
            jprev = j
            j = jn
        d, wa, tr = _pf_seg(xp, yp, g[o_px + j], g[o_py + j], g[o_px + j + 1], g[o_py + j + 1])
        ja = j
        jb = j - 1 if wa < 0.5 else j + 1
        if jb >= j0 and jb <= j1 - 1:
            db, wb, tb = _pf_seg(xp, yp, g[o_px + jb], g[o_py + jb], g[o_px + jb + 1], g[o_py + jb + 1])
            if db < d or (db == d and jb < j):
                d = db
                ja = jb
                wa = wb
        # a local minimum (not at an open end of the segments looked at), near enough to be the only one
        lo = jb if (jb < j and jb >= j0) else j
        hi = jb if (jb > j and jb <= j1 - 1) else j
        ok = ok and d <= g[17]
        if wa == 0.0 and ja == lo and lo > j0:
            ok = False
        if wa == 1.0 and ja == hi and hi < j1 - 1:
            ok = False
        if not ok:
            ja, wa = _pf_window(xp, yp, g, o_px, o_py, j0, j1)
    j2 = ja + 1
    s = (ja + wa) * ds
    hx = g[o_px + ja] * (1.0 - wa) + g[o_px + j2] * wa
    hy = g[o_py + ja] * (1.0 - wa) + g[o_py + j2] * wa
    h0 = g[o_ph + ja]
    hh = h0 * (1.0 - wa) + g[o_ph + j2] * wa
    # sin, cos of the heading: the sample's tabulated values turned by a = hh - h0 (Taylor series,
    # exact to rounding for |a| < 0.05: a sample spacing times the curvature)
    a = hh - h0
    if a < 0.05 and a > -0.05:
        a2 = a * a
        sa = a * (1.0 - a2 * (1.0 / 6.0) * (1.0 - a2 * (1.0 / 20.0) * (1.0 - a2 * (1.0 / 42.0))))
        ca = 1.0 - a2 * 0.5 * (1.0 - a2 * (1.0 / 12.0) * (1.0 - a2 * (1.0 / 30.0) * (1.0 - a2 * (1.0 / 56.0))))
        c0 = g[o_pc + ja]
        s0 = g[o_pn + ja]
        sh = s0 * ca + c0 * sa
        ch = c0 * ca - s0 * sa
    else:
        sh = np.sin(hh)
        ch = np.cos(hh)
    # curvature of the schedule: previewed ahead by v_ref * t_preview (the lean must lead the turn)
    sp = s + g[14] * v_ref
    fp = sp * g[22]
    jp = int(fp)
    if jp > n_s - 2:
        jp = n_s - 2
    if jp < 0:
        jp = 0
    wp = fp - jp
    if wp > 1.0:
        wp = 1.0
    if wp < 0.0:
        wp = 0.0
    kap = g[o_pk + jp] * (1.0 - wp) + g[o_pk + jp + 1] * wp
    e_y = -(xp - hx) * sh + (yp - hy) * ch
    e_psi = ps - hh
    e_psi = e_psi - 2.0 * np.pi * np.floor((e_psi + np.pi) * (0.5 / np.pi))
    # speed command with the along-track error
    dv = -k_s * (s - s_ref)
    if dv > g[15]:
        dv = g[15]
    if dv < -g[15]:
        dv = -g[15]
    v_c = v_ref + dv
    # bilinear weights in (v, kappa): the cells guessed by index arithmetic, then exact
    iv = 0
    if v_c > g[18]:  # the uniform part of the speed grid
        iv = int(g[20]) + int((v_c - g[18]) * g[19])
        if iv > n_v - 2:
            iv = n_v - 2
        if iv < 0:
            iv = 0
    # the index walks move one way each, at most n_v - 2 (n_k - 2) steps (a NaN stops at once)
    while iv > 0 and v_c <= g[o_vg + iv]:
        iv -= 1
    while iv < n_v - 2 and v_c > g[o_vg + iv + 1]:
        iv += 1
    wv = (v_c - g[o_vg + iv]) / (g[o_vg + iv + 1] - g[o_vg + iv]) if n_v > 1 else 0.0
    if wv < 0.0:
        wv = 0.0
    if wv > 1.0:
        wv = 1.0
    ik = 0
    if n_k > 2:  # the uniform curvature grid
        ik = int((kap - g[o_kg]) / (g[o_kg + 1] - g[o_kg]))
        if ik < 0:
            ik = 0
        if ik > n_k - 2:
            ik = n_k - 2
    while ik > 0 and kap <= g[o_kg + ik]:
        ik -= 1
    while ik < n_k - 2 and kap > g[o_kg + ik + 1]:
        ik += 1
    wk = (kap - g[o_kg + ik]) / (g[o_kg + ik + 1] - g[o_kg + ik]) if n_k > 1 else 0.0
    if wk < 0.0:
        wk = 0.0
    if wk > 1.0:
        wk = 1.0
    # the cell's four corner blocks lie side by side (see _cell_tables): one contiguous read
    n_ck = n_k - 1 if n_k > 1 else 1
    b00 = np.uint64(o_tab + (iv * n_ck + ik) * 4 * PF_BLK)
    b01 = b00 + np.uint64(PF_BLK)
    b10 = b00 + np.uint64(2 * PF_BLK)
    b11 = b00 + np.uint64(3 * PF_BLK)
    c00 = (1.0 - wv) * (1.0 - wk)
    c01 = (1.0 - wv) * wk
    c10 = wv * (1.0 - wk)
    c11 = wv * wk
    # u = u* - K e, then the actuator limits: generated for the model's sizes (see _law_source)
    #: LAW
'''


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
                _cell_tables(tables).ravel(),
            ]
        )
        self._g = np.ascontiguousarray(g)
        self._limit_offset = HEADER + len(nc)
        self.gain_names = tuple(f"torque_max_{n}" for n in model.input_names)
        self._source = motor_rates_source(model) + _kernel_source(model, spec, nc, i_R)
        self.model = model
        self._py = None
        self._frenet = None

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
        """Inputs at time ``t`` and state ``x`` (the kernel's source run as Python)."""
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
        """
        g, src = self._bound()
        assert self.model is not None
        if self._frenet is None:
            from numba import njit

            from appell.mechanics._runtime import namespace_source
            from appell.simulate.jit.module import JIT_OPTIONS

            ns: dict[str, Any] = {
                "np": np,
                "njit": njit,
                "_JIT": {k: v for k, v in JIT_OPTIONS.items() if k != "cache"},  # as the kernel
                "N_STATES": self.model.n_states,
                "N_INPUTS": self.model.n_inputs,
            }
            exec(compile(namespace_source(True) + src, "<PathFollower.frenet>", "exec"), ns)
            self._frenet = ns["frenet"]
        X = np.asarray(x, dtype=float)
        if X.ndim == 2:
            return np.stack([self.frenet(t, xi) for xi in X])
        out = np.zeros(4)
        self._frenet(float(t), np.ascontiguousarray(X), self.model.p, g, out)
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
        return ControllerKernel(src, g, "path-held" if self.hold_input else "path")

    def describe(self) -> str:
        """One-line description."""
        return f"PathFollower(length={self.path.length:.2f} m, duration={self.speed.duration:.2f} s)"


def _cell_tables(tables: np.ndarray) -> np.ndarray:
    """The node tables ``(n_v, n_k, blk)`` regrouped by cell: ``(cells_v, cells_k, 4, blk)``.

    Cell ``(i, k)`` holds the blocks of its corners ``(i, k), (i, k+1), (i+1, k), (i+1, k+1)``
    side by side, so that the kernel's bilinear interpolation reads one contiguous stretch
    (a single grid line keeps one cell of repeated nodes).
    """
    n_v, n_k = tables.shape[:2]
    iv = np.arange(max(n_v - 1, 1))
    ik = np.arange(max(n_k - 1, 1))
    iv2 = np.minimum(iv + 1, n_v - 1)
    ik2 = np.minimum(ik + 1, n_k - 1)
    corners = [tables[np.ix_(a, b)] for a, b in ((iv, ik), (iv, ik2), (iv2, ik), (iv2, ik2))]
    return np.ascontiguousarray(np.stack(corners, axis=2))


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
