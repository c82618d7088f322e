"""The compiled kernel of :class:`~appell.control.pathfollow.PathFollower`: its source, generated per model.

:func:`_kernel_source` writes the model's sizes and state indices as constants ahead of the
kernel template (the O(1) projection with its window-search fallback, the Frenet errors,
the speed command and the cell lookup), :func:`_law_source` generates the gain law
straight-line for the model's sizes and :func:`_with_frenet` adds ``frenet(t, x, p, g, out)``,
the same code up to the Frenet errors (for the tests). The law and its cost are described
in :mod:`appell.control.pathfollow`.
"""

from __future__ import annotations

import ast
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model


#: The kernel's decorator: the module's options with reassociation (its ``K e`` loop then vectorizes).
_PF_DECORATOR = '@njit(**{**_JIT, "fastmath": {"contract", "reassoc"}})\n'

#: Segment steps of the O(1) projection before it falls back to the window search.
_STEPS = 8

#: Most nodes of the schedule's speed grid (0, the lateral speed and six up to the top speed)
#: and its curvature grid: the kernel's cell search counts the interior nodes over these
#: constant ranges (rows padded with +inf).
V_NODES = 8
K_NODES = 7


def _kernel_source(model: Model, spec: Any, nc: Sequence[int], i_R: int) -> str:
    """The kernel's source for ``model``: its sizes and state indices as constants, the law generated.

    They depend on the model only (one source, hence one compiled module, for every path and
    speed profile of a model); as compile-time constants they let numba unroll the gain loops.
    """
    from appell.control.limits import _motor_rates_law, motor_coordinates

    names = tuple(model.state_names)
    m = model.n_inputs
    nr = len(nc) + 2
    coords = motor_coordinates(model)
    motors = [i for i, n in enumerate(model.input_names) if coords.get(n)]
    rates = (_motor_rates_law(model), _motor_rates_law(model, bounds=True)) if motors else None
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
        f"PF_NV = {V_NODES}\n"
        f"PF_NK = {K_NODES}\n"
    ) + _with_schedule(
        _with_frenet(_KERNEL.replace("    #: LAW\n", _law_source(nc, m, motors, rates))), m * nr + nr + m
    )


def _with_frenet(src: str) -> str:
    """The kernel source and ``frenet(t, x, p, g, out)``: the same code up to the Frenet errors.

    ``out = (s, e_y, e_psi, s_ref)``; the tests compare it with a brute-force projection.
    """
    start = src.index(_PF_DECORATOR + "def control(")
    head = src[start : src.index("    # speed command with the along-track error\n")]
    head = head.replace("def control(t, x, p, g, u):", "def frenet(t, x, p, g, out):", 1)
    doc = head.splitlines()[2]
    head = head.replace(doc, '    """Frenet errors of the kernel: out = (s, e_y, e_psi, s_ref)."""', 1)
    return src + "\n\n" + head + "    out[0] = s\n    out[1] = e_y\n    out[2] = e_psi\n    out[3] = s_ref\n"


def _with_schedule(src: str, blk: int) -> str:
    """The kernel source and ``schedule(v_c, kap, g, out)``: the kernel's cell lookup at ``(v_c, kap)``.

    ``out[q]`` is the interpolated entry ``q`` of the gain block (``K`` row by row, ``x*``,
    ``u*``), by the kernel's own lines; the tests compare it with the bilinear formula.
    """
    start = src.index(_PF_DECORATOR + "def control(")
    offsets = src[src.index("    n_s = int(g[0])\n", start) : src.index("    # contact point P", start)]
    offsets = offsets.replace("    R = p[PF_IR]\n", "", 1)
    lookup = src[src.index("    # the cell in (v, kappa)", start) : src.index("    # u = u* - K e", start)]
    body = "".join(f"    out[{q}] = {_lerp(q)}\n" for q in range(blk))
    return (
        src
        + "\n\n@njit(**_JIT)\ndef schedule(v_c, kap, g, out):\n"
        + '    """The gain schedule at (v_c, kap): out[q] = entry q of the gain block, interpolated."""\n'
        + offsets
        + lookup
        + body
    )


def _lerp(q: int | str) -> str:
    """Entry ``q`` of the gain block in the kernel's cell: ``A + dv (B + dk D) + dk C``.

    Three multiply-adds, no weights; ``q`` an entry or an unsigned index expression (numba
    then skips its negative-index wraparound on each of these reads).
    """
    u = f"np.uint64({q})" if isinstance(q, int) else q
    return f"(g[bA + {u}] + dv * (g[bB + {u}] + dk * g[bD + {u}]) + dk * g[bC + {u}])"


def _law_source(nc: Sequence[int], m: int, motors: Sequence[int], rates: tuple[str | None, str | None] | None) -> str:
    """Kernel lines of ``u = u* - K e`` with ``(x*, u*, K)`` bilinear in the cell, then the limits.

    Generated for the model's sizes (``nc``: the non-cyclic states, ``m`` inputs,
    ``motors``: the inputs with a flywheel) into the kernel's body (a function taking the
    arrays would cost their reference counting on every call). ``K e`` over the non-cyclic
    states is one loop over a constant range with an accumulator per input (the kernel is
    compiled with reassociation, so LLVM vectorizes it across the states: a fifth of the
    call's time), then the heading and lateral terms; every product stays in a register (a
    loop that updates ``u[i]`` in place must go through memory, as ``u`` might alias ``g``),
    then the torque clip to ``[-M_max, M_max]`` and, for a flywheel at its top speed, no torque
    that spins it further. ``rates``: the straight-line laws of the flywheel rates and of
    their trig-free bounds (:func:`~appell.control.limits._motor_rates_law`), inlined
    (:func:`_inlined`): the rates, side by side (their sines and cosines of eq. 19 once), only
    where a bound reaches its limit; below every limit no rate can reach it, and the limits'
    tests come out as they would with the rates (a lane change never evaluates them: a fifth
    of its call).
    """
    n_nc = len(nc)
    nr = n_nc + 2
    nK = m * nr

    lerp = _lerp
    lines: list[str] = [f"    acc{i} = 0.0" for i in range(m)]
    lines += [
        "    for j in range(PF_NNC):",
        "        q = np.uint64(j)",
        f"        e = x[PF_NC[j]] - {lerp(f'np.uint64({nK}) + q')}",
    ]
    lines += [f"        acc{i} += {lerp(f'np.uint64({i * nr}) + q')} * e" for i in range(m)]
    for i in range(m):
        psi, y = lerp(i * nr + n_nc), lerp(i * nr + n_nc + 1)
        lines.append(f"    u{i} = {lerp(nK + nr + i)} - (acc{i} + {psi} * e_psi + {y} * e_y)")
    lines += [f"    r{k} = 0.0" for k in motors]
    if motors:
        if rates is None or rates[0] is None or rates[1] is None:
            raise ValueError("the follower's law needs the flywheel rates and their bounds of the model's motors")
        bound_lines, bounds = _inlined(rates[1], "_mb_")
        rate_lines, rate = _inlined(rates[0], "_mr_")
        lines += [f"    {line}" for line in bound_lines]
        # branch-free: away from every limit the sines and cosines take 0 (libm's fast path) and
        # the rates are 0 (a branch would keep numba from pruning the arrays' reference counts)
        lines += [f"    b{k} = {bounds[k]}" for k in motors]
        # a bound of -1: the rate has none (always evaluated)
        near = " | ".join(f"(b{k} < 0.0) | (b{k} >= g[o_lim + {m + k}])" for k in motors)
        lines.append(f"    near = {near}")
        lines += [f"    {_at_zero_unless(line, 'near')}" for line in rate_lines]
        lines += [f"    r{k} = ({rate[k]}) if near else 0.0" for k in motors]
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


def _at_zero_unless(line: str, flag: str) -> str:
    """``line`` with the argument of each ``sin(...)``/``cos(...)`` call replaced by 0 unless ``flag``."""
    tree = ast.parse(line)

    class _Zero(ast.NodeTransformer):
        def visit_Call(self, node: ast.Call) -> ast.Call:
            self.generic_visit(node)
            if isinstance(node.func, ast.Name) and node.func.id in ("sin", "cos") and len(node.args) == 1:
                node.args = [ast.IfExp(ast.Name(flag, ast.Load()), node.args[0], ast.Constant(0.0))]
            return node

    return ast.unparse(_Zero().visit(tree))


def _inlined(law: str, prefix: str) -> tuple[list[str], dict[int, str]]:
    """A straight-line law ``control(t, x, p, g, u)`` as kernel lines: ``(lines, {k: u[k]'s expression})``.

    Its local names get ``prefix`` (no clash with the kernel's); the lines assign them, the
    expressions use them; a line whose name nothing reads is left out.
    """
    fn = ast.parse(law).body[0]
    assert isinstance(fn, ast.FunctionDef)
    local = {t.id for st in fn.body if isinstance(st, ast.Assign) for t in st.targets if isinstance(t, ast.Name)}

    class _Prefix(ast.NodeTransformer):
        def visit_Name(self, node: ast.Name) -> ast.Name:
            return ast.Name(prefix + node.id, node.ctx) if node.id in local else node

    kept: list[ast.Assign] = []
    outputs: dict[int, str] = {}
    used: set[str] = set()
    if any(not isinstance(st, ast.Assign) or len(st.targets) != 1 for st in fn.body):
        raise ValueError(f"{fn.name} is not a straight-line law (one assignment a line): it cannot be inlined")
    for st in reversed([_Prefix().visit(st) for st in fn.body if isinstance(st, ast.Assign)]):
        target = st.targets[0]
        if isinstance(target, ast.Subscript) and isinstance(target.value, ast.Name) and target.value.id == "u":
            k = int(ast.literal_eval(target.slice))
            if k in outputs:
                raise ValueError(f"{fn.name} writes u[{k}] twice: it cannot be inlined")
            outputs[k] = ast.unparse(st.value)
        elif not (isinstance(target, ast.Name) and target.id not in used):
            kept.append(st)
        else:
            continue  # a name nothing after it reads (the law's unused state and parameter reads)
        used |= {n.id for n in ast.walk(st.value) if isinstance(n, ast.Name)}
    return [ast.unparse(st) for st in reversed(kept)], outputs


_KERNEL = '''
@njit(**_JIT)
def _pf_seg(xp, yp, ax, ay, ex, ey, inv):
    """Projection of P on the segment from (ax, ay) to (ex, ey): (squared distance, clamped tau, raw tau).

    ``inv`` is the tabulated ``1 / |e - a|^2`` (0 for a segment of length 0): no division per call.
    """
    bx = ex - ax
    by = ey - ay
    tr = ((xp - ax) * bx + (yp - ay) * by) * inv
    tau = tr
    if tau < 0.0:
        tau = 0.0
    if tau > 1.0:
        tau = 1.0
    dx = xp - ax - tau * bx
    dy = yp - ay - tau * by
    return dx * dx + dy * dy, tau, tr


# the law compiles with reassociation (its K e loop vectorizes); the helpers keep the module's options
@njit(**{**_JIT, "fastmath": {"contract", "reassoc"}})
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
    # the reads of g at computed offsets below are unsigned (never negative): numba then skips its
    # negative-index wraparound, a compare and a select ahead of each dependent load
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
    n_ck = n_k - 1 if n_k > 1 else 1
    # after the cell tables: 1 / |segment|^2 of the path, the padded interior nodes of the grids
    o_pi = o_tab + (n_v - 1 if n_v > 1 else 1) * n_ck * 4 * PF_BLK
    o_vi = o_pi + n_s
    o_ki = o_vi + PF_NV - 2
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
    s_ref = g[np.uint64(o_ts + it)] * (1.0 - wt) + g[np.uint64(o_ts + it + 1)] * wt
    v_ref = g[np.uint64(o_tv + it)] * (1.0 - wt) + g[np.uint64(o_tv + it + 1)] * wt
    # nearest point of the sampled path on the segments j0 .. j1 - 1 of the window around s_ref
    j0 = int((s_ref - win) * g[22])
    j1 = int((s_ref + win) * g[22]) + 1
    if j0 < 0:
        j0 = 0
    if j1 > n_s - 1:
        j1 = n_s - 1
    if j0 > j1 - 1:
        j0 = j1 - 1
    ja = j0
    wa = 0.0
    ok = False
    if g[16] <= 0.5:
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
            ax = g[np.uint64(o_px + j)]
            ay = g[np.uint64(o_py + j)]
            tq = ((xp - ax) * (g[np.uint64(o_px + j + 1)] - ax) + (yp - ay) * (g[np.uint64(o_py + j + 1)] - ay)) * g[23]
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
        d, wa, tr = _pf_seg(
            xp,
            yp,
            g[np.uint64(o_px + j)],
            g[np.uint64(o_py + j)],
            g[np.uint64(o_px + j + 1)],
            g[np.uint64(o_py + j + 1)],
            g[np.uint64(o_pi + j)],
        )
        ja = j
        jb = j - 1 if wa < 0.5 else j + 1
        if jb >= j0 and jb <= j1 - 1:
            db, wb, tb = _pf_seg(
                xp,
                yp,
                g[np.uint64(o_px + jb)],
                g[np.uint64(o_py + jb)],
                g[np.uint64(o_px + jb + 1)],
                g[np.uint64(o_py + jb + 1)],
                g[np.uint64(o_pi + jb)],
            )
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
        # the brute-force search of the window (projection="window", and the O(1) steps' fallback),
        # inline: a call that takes g would cost its reference counts (atomic operations) on every call
        best = 1e300
        ja = j0
        wa = 0.0
        for jj in range(j0, j1):
            d, tau, tr = _pf_seg(
                xp,
                yp,
                g[np.uint64(o_px + jj)],
                g[np.uint64(o_py + jj)],
                g[np.uint64(o_px + jj + 1)],
                g[np.uint64(o_py + jj + 1)],
                g[np.uint64(o_pi + jj)],
            )
            if d < best:
                best = d
                ja = jj
                wa = tau
    j2 = ja + 1
    s = (ja + wa) * ds
    hx = g[np.uint64(o_px + ja)] * (1.0 - wa) + g[np.uint64(o_px + j2)] * wa
    hy = g[np.uint64(o_py + ja)] * (1.0 - wa) + g[np.uint64(o_py + j2)] * wa
    h0 = g[np.uint64(o_ph + ja)]
    hh = h0 * (1.0 - wa) + g[np.uint64(o_ph + j2)] * wa
    # sin, cos of the heading: the sample's tabulated values turned by a = hh - h0 (Taylor series,
    # exact to rounding for |a| < 0.05: a sample spacing times the curvature)
    a = hh - h0
    if a < 0.05 and a > -0.05:
        a2 = a * a
        sa = a * (1.0 - a2 * (1.0 / 6.0) * (1.0 - a2 * (1.0 / 20.0) * (1.0 - a2 * (1.0 / 42.0))))
        ca = 1.0 - a2 * 0.5 * (1.0 - a2 * (1.0 / 12.0) * (1.0 - a2 * (1.0 / 30.0) * (1.0 - a2 * (1.0 / 56.0))))
        c0 = g[np.uint64(o_pc + ja)]
        s0 = g[np.uint64(o_pn + ja)]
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
    kap = g[np.uint64(o_pk + jp)] * (1.0 - wp) + g[np.uint64(o_pk + jp + 1)] * wp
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
    # the cell in (v, kappa): the interior grid nodes below the point, counted over rows padded
    # with +inf to the most nodes a grid has (a constant range, no search, no branch)
    iv = 0
    for k in range(PF_NV - 2):
        iv += 1 if v_c > g[np.uint64(o_vi + k)] else 0
    ik = 0
    for k in range(PF_NK - 2):
        ik += 1 if kap > g[np.uint64(o_ki + k)] else 0
    # the offsets in the cell, clamped to it (the bilinear weights times the cell's sides)
    v0 = g[np.uint64(o_vg + iv)]
    hv = g[np.uint64(o_vg + iv + 1)] - v0 if n_v > 1 else 0.0
    dv = v_c - v0
    if dv < 0.0:
        dv = 0.0
    if dv > hv:
        dv = hv
    k0 = g[np.uint64(o_kg + ik)]
    hk = g[np.uint64(o_kg + ik + 1)] - k0 if n_k > 1 else 0.0
    dk = kap - k0
    if dk < 0.0:
        dk = 0.0
    if dk > hk:
        dk = hk
    # the cell's bilinear polynomials f = A + dv B + dk C + dv dk D, their four coefficient blocks
    # side by side (see _cell_polynomials): one contiguous read
    bA = np.uint64(o_tab + (iv * n_ck + ik) * 4 * PF_BLK)
    bB = bA + np.uint64(PF_BLK)
    bC = bA + np.uint64(2 * PF_BLK)
    bD = bA + np.uint64(3 * PF_BLK)
    # u = u* - K e, then the actuator limits: generated for the model's sizes (see _law_source)
    #: LAW
'''
