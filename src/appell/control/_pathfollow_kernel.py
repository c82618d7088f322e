"""The compiled kernel of :class:`~appell.control.pathfollow.PathFollower`: its source, generated per model.

:func:`_kernel_source` writes the model's sizes and state indices as constants ahead of the
kernel template (the O(1) projection with its window-search fallback, the Frenet errors,
the speed command and the cell lookup), :func:`_law_source` generates the gain law
straight-line for the model's sizes and :func:`_with_frenet` adds ``frenet(t, x, p, g, out)``,
the same code up to the Frenet errors (for the tests). The law and its cost are described
in :mod:`appell.control.pathfollow`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model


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
