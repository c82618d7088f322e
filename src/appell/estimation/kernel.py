"""The numba source of the EKF step, ``estimate(t, k, x, p, g, o, u_prev, xs, lg)``.

It is pasted into the run module of a sampled controller (which imports the model's
``rhs(x, u, p, out)``); every helper carries the ``_ekf_`` prefix (controller wrappers nest).
One call per sample ``k``, ``estimate`` = ``_ekf_measure`` (the sensors, from the truth: step 1)
then ``_ekf_filter`` (the filter, from the readings alone: steps 2 and 3; what runs on a board,
:mod:`appell.export`):

1. the sensors (the truth): the biases walk, the exact readings ``h(x, sigma'(x, u_prev))``
   (``_ekf_h``, generated from the model) get bias, white noise, quantization and the range;
2. predict (``k > 0``): the estimate is carried over the sample interval ``T`` by ``NSUB`` RK4
   substeps of the model's rhs with ``u_prev``; the covariance by ``Phi P Phi^T + Q T`` with
   ``Phi = I + A T + (A T)^2 / 2`` (the matrix exponential to second order),
   ``A = df/dx`` exact (``_ekf_fjac_pieces``: ``M dsigma'/dx = d(F - M s)/dx``, eq. 51) at
   the predicted estimate; the bias states are constant (their walk enters ``Q``);
   only the columns of ``d(F - M s)/dx`` the generated Jacobian writes are solved for
   (:func:`jacobian_columns`; the others are zero, and so are their solutions);
3. update: ``H = [dh/dx + dh/ds dsigma'/dx, I_bias]``; with ``R`` diagonal the channels are
   taken one at a time (``s = h P h^T + r``, ``k = P h^T / s``, ``P = P - k s k^T``, each
   innovation against the estimate the earlier channels corrected), which is the batch update
   ``K = P H^T S^-1`` without the solve; a channel at its range is not used. The normalized
   innovation squared (the sum of ``nu^2 / s``, equal to ``nu^T S^-1 nu``) is logged after the
   readings.

The covariance is carried over the *filter states* and the biases: every state but the cyclic
coordinates that no reading depends on and the model does not monitor (the unicycle's ``x_G``,
``y_G``). Neither the rhs nor the readings depend on those, so their columns of ``Phi`` and
``H`` vanish and the other states' estimates are exactly the full filter's; they are predicted
and never corrected (nothing measures them).

Every matrix is a flat row-major slice of one workspace (``P[i * NZ + j]``, as the C of
:mod:`appell.export` writes it): numba's ``reshape`` of a slice costs more than this step's
arithmetic, and the generated pieces are flattened alike (:func:`flatten_indices`). The
workspace is the block's last entry: the step allocates nothing (numba's generator draws one
number at a time), so a sampled loop around it can be compiled without reference counting.

The block ``g[o:]`` holds the settings, the filter's memory and the workspace (:data:`BLOCK_LAYOUT`); the
memory is (re)initialised at ``k == 0``: the estimate starts at the true state with the bias
estimates ``bias_est0`` (zero, or a still-stand calibration's) and ``P0``, and numba's
generator is seeded from the block.
"""

from __future__ import annotations

import functools
import re
from collections.abc import Callable, Sequence
from typing import Any

from appell.mechanics.linsolve import lu_source

__all__ = [
    "BLOCK_LAYOUT",
    "block_offsets",
    "estimator_source",
    "flatten_indices",
    "jacobian_columns",
    "workspace_length",
]

#: The entries of the estimator's block in order: ``(name, length)`` with the lengths in terms
#: of NC (constants), NY (channels), NB (biases), NZ (covariance states: the filter states and
#: the biases), NX (the means: every state and the biases).
BLOCK_LAYOUT = (
    ("seed", "1"),
    ("dt", "1"),
    ("c", "NC"),
    ("noise", "NY"),
    ("range", "NY"),
    ("resolution", "NY"),
    ("bias0", "NB"),
    ("walk", "NB"),
    ("R", "NY"),
    ("Q", "NZ"),
    ("P0", "NZ"),
    ("bias_est0", "NB"),
    ("bias_true", "NB"),
    ("z", "NX"),
    ("P", "NZ * NZ"),
    ("work", "NW"),
)


def workspace_length(n: int, n_sigma: int, nb: int, ny: int, nc: int, nf: int) -> tuple[int, int]:
    """Floats of the step's workspace: ``(filter, all)`` (the filter's, then the sensors' and the readings).

    The workspace lives in the block (not allocated per call): the step then creates no array,
    and the sampled loop around it is compiled without reference counting.

    Parameters
    ----------
    n, n_sigma, nb, ny, nc, nf : int
        States, pseudo-velocities, bias states, channels, constants, filter states.
    """
    nz = nf + nb
    scratch = 8 * n + n_sigma * n_sigma + n_sigma * n + n_sigma
    filt = nc + 2 * (n + nb) + nz * nz + 2 * nz + 2 * ny + n_sigma + scratch + n * n + 2 * nf * nf
    filt += ny * (n + n_sigma + nz) + n_sigma  # the last: the LU's pivots
    sensors = nc + nb + n_sigma + n + 2 * nb
    return filt, filt + sensors + ny


def block_offsets(nc: int, ny: int, nb: int, nz: int, nx: int, nw: int = 0) -> tuple[dict[str, int], int]:
    """Offset of each entry of :data:`BLOCK_LAYOUT` in the block, and the block's length.

    Parameters
    ----------
    nc, ny, nb, nz, nx : int
        Numbers of constants, channels, bias states, covariance states (filter states and
        biases) and estimated means (all states and biases).
    nw : int
        Length of the workspace (the last entry; :func:`workspace_length`), 0 when only the
        offsets are wanted.
    """
    sizes = {"1": 1, "NC": nc, "NY": ny, "NB": nb, "NZ": nz, "NX": nx, "NZ * NZ": nz * nz, "NW": nw}
    out: dict[str, int] = {}
    pos = 0
    for name, size in BLOCK_LAYOUT:
        out[name] = pos
        pos += sizes[size]
    return out, pos


_TEMPLATE = '''
_EKF_N = @N@
_EKF_NS = @NS@
_EKF_NB = @NB@
_EKF_NZ = @NZ@
_EKF_NY = @NY@
_EKF_NC = @NC@
_EKF_NSUB = @NSUB@
_EKF_FI = np.array(@FI@, dtype=np.int64)  # the filter states (the others: the mean only)
_EKF_NF = @NF@
# the columns of d(F - M s)/dx the generated Jacobian can write (the others are zero: not solved)
_EKF_JC = np.array(@JC@, dtype=np.int64)
_EKF_NJC = @NJC@
# the span of those columns (a column between them is zero: solved, it stays zero)
_EKF_JLO = @JLO@
_EKF_JHI = @JHI@
# reassociation lets LLVM vectorize the dot products of the covariance algebra (rounding only)
_EKF_JIT = dict(_JIT, fastmath={"contract", "reassoc"})
# the filter's model (the plant's rhs; appell.export's bit-reproducible twin pastes a strict copy)
_ekf_frhs = rhs
# one flat workspace, matrices row-major (a reshape costs more than this step's arithmetic)
_EKF_NSCR = 8 * _EKF_N + _EKF_NS * _EKF_NS + _EKF_NS * _EKF_N + _EKF_NS
# the workspace is the block's last entry (workspace_length): the filter's, the sensors', the readings
_EKF_OW = @O_work@
_EKF_NW = @NWF@
_EKF_OM = _EKF_OW + _EKF_NW
_EKF_OY = _EKF_OM + _EKF_NC + 3 * _EKF_NB + _EKF_NS + _EKF_N


@njit(**_EKF_JIT)
def _ekf_solve(A, B, m, b, piv):
    """``A X = B`` in place (``A`` NS x NS, ``B`` NS x m, flat) on the columns ``_EKF_JLO:_EKF_JHI`` of ``B``.

    The one LU of the kernels; a column of ``B`` outside ``_EKF_JC`` is zero, and so is its
    solution (left as it is). The substitutions run over the rows of ``B``, every column at
    once in a register of its own (the columns' chains side by side, none through memory),
    each entry by the operations of ``_ekf_lu_solve_@NS@`` in its order.
    ``b``: unused; ``piv``: the pivots (NS floats).
    """
    n = _EKF_NS
    _ekf_lu_factor_@NS@(A, piv)
    for k in range(n):  # the pivoting's row swaps
        q = int(piv[k])
        if q != k:
            for c in range(_EKF_JLO, _EKF_JHI):
                v = B[k * m + c]
                B[k * m + c] = B[q * m + c]
                B[q * m + c] = v
    for i in range(n):  # L y = P b
@SOLVE_FORWARD@
    for i in range(n - 1, -1, -1):  # U x = y
@SOLVE_BACK@


@njit(**_EKF_JIT)
def _ekf_jacobian(x, u, p, A, sd, W, piv):
    """``A = df/dx`` (exact, eqs. 51 and 19; N x N flat) at ``(x, u)``; ``sd`` gets ``sigma'``."""
    n = _EKF_N
    ns = _EKF_NS
    xd = W[0:n]
    M = W[n : n + ns * ns]
    dr = W[n + ns * ns : n + ns * ns + ns * n]
    b = W[n + ns * ns + ns * n : n + ns * ns + ns * n + ns]
    dqd = A[ns * n : n * n]
    _ekf_frhs(x, u, p, xd)
    for i in range(ns):
        sd[i] = xd[i]
    _ekf_fjac_pieces(x, u, sd, p, M, dr, dqd)
    _ekf_solve(M, dr, n, b, piv)
    for i in range(ns * n):
        A[i] = dr[i]


@njit(**_EKF_JIT)
def _ekf_propagate(y, u, p, T, W):
    """``y`` carried over ``T`` by ``_EKF_NSUB`` RK4 substeps of the rhs with the input held."""
    n = _EKF_N
    h = T / _EKF_NSUB
    k1 = W[0:n]
    k2 = W[n : 2 * n]
    k3 = W[2 * n : 3 * n]
    k4 = W[3 * n : 4 * n]
    w = W[4 * n : 5 * n]
    for _ in range(_EKF_NSUB):
        _ekf_frhs(y, u, p, k1)
        for i in range(n):
            w[i] = y[i] + 0.5 * h * k1[i]
        _ekf_frhs(w, u, p, k2)
        for i in range(n):
            w[i] = y[i] + 0.5 * h * k2[i]
        _ekf_frhs(w, u, p, k3)
        for i in range(n):
            w[i] = y[i] + h * k3[i]
        _ekf_frhs(w, u, p, k4)
        for i in range(n):
            y[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


@njit(**_EKF_JIT)
def _ekf_transition(A, T, Af, Phi):
    """``Phi = I + Af T + (Af T)^2 / 2`` over the filter states (``Af``: ``A`` on them; flat).

    A row of ``Phi`` is summed in registers (one a column, each the products in ``l``'s order).
    """
    n = _EKF_NF
    N = _EKF_N
    for i in range(n):
        for j in range(n):
            Af[i * n + j] = A[_EKF_FI[i] * N + _EKF_FI[j]] * T
            Phi[i * n + j] = Af[i * n + j]
        Phi[i * n + i] += 1.0
    for i in range(n):
@TRANSITION_ROW@


@njit(**_EKF_JIT)
def _ekf_measure(t, k, x, p, g, o, u_prev, ym):
    """The sensors at sample ``k`` from the TRUE state ``x``: the readings into ``ym`` (``_EKF_NY``).

    The biases walk, the exact readings get bias, white noise, quantization and the range
    (a reading at its range is clipped to it); numba's generator is seeded at ``k == 0``.
    """
    N = _EKF_N
    NB = _EKF_NB
    NS = _EKF_NS
    NY = _EKF_NY
    W = g[o + _EKF_OM : o + _EKF_OY]
    c = W[0:_EKF_NC]
    bt = W[_EKF_NC : _EKF_NC + NB]
    sd = W[_EKF_NC + NB : _EKF_NC + NB + NS]
    xd = W[_EKF_NC + NB + NS : _EKF_NC + NB + NS + N]
    draw = W[_EKF_NC + NB + NS + N : _EKF_NC + 3 * NB + NS + N]
    for i in range(_EKF_NC):
        c[i] = g[o + @O_c@ + i]
    if k == 0:
        np.random.seed(int(g[o + @O_seed@]))
        for j in range(NB):
            bt[j] = g[o + @O_bias0@ + j]
        for j in range(NB):  # the white noise (scalar draws: numba's array draw is these, in order)
            draw[j] = np.random.standard_normal()
        ow = 0
    else:
        for j in range(2 * NB):  # the walk's draws and then the white noise's
            draw[j] = np.random.standard_normal()
        for j in range(NB):
            bt[j] = g[o + @O_bias_true@ + j] + g[o + @O_walk@ + j] * draw[j]
        ow = NB
    # the sensors read the true state (the input of the last interval acts at t_k-)
    rhs(x, u_prev, p, xd)
    for i in range(NS):
        sd[i] = xd[i]
    _ekf_y(x, sd, p, c, ym)
    for j in range(NY):
        v = ym[j]
        if j < NB:
            v += bt[j] + g[o + @O_noise@ + j] * draw[ow + j]
        res = g[o + @O_resolution@ + j]
        if res > 0.0:
            v = np.round(v / res) * res
        lim = g[o + @O_range@ + j]
        if v >= lim:
            v = lim
        if v <= -lim:
            v = -lim
        ym[j] = v
    for i in range(NB):
        g[o + @O_bias_true@ + i] = bt[i]


@njit(**_EKF_JIT)
def _ekf_filter(t, k, ym, p, g, o, u_prev, xs, x0):
    """The filter at sample ``k`` on the readings ``ym``: the estimate into ``xs``; returns the NIS.

    At ``k == 0`` the estimate starts at ``x0`` (the loop's initial state); a reading at its
    range (``|ym| >= range``) is not used. Matrices are flat, row-major (``P[i * NZ + j]``).
    """
    N = _EKF_N
    NB = _EKF_NB
    NS = _EKF_NS
    NZ = _EKF_NZ
    NF = _EKF_NF
    NY = _EKF_NY
    NX = N + NB
    T = g[o + @O_dt@]
    W = g[o + _EKF_OW : o + _EKF_OM]
    # the covariance is updated in place in the block (no copy in and out)
    P = g[o + @O_P@ : o + @O_P@ + NZ * NZ]
    q = 0
    c = W[q : q + _EKF_NC]
    q += _EKF_NC
    z = W[q : q + NX]
    q += NX
    zx = W[q : q + NX]
    q += NX
    tmp = W[q : q + NF * NZ]
    q += NZ * NZ
    dz = W[q : q + NZ]
    q += 2 * NZ  # (and the room of P h, now summed in registers)
    yh = W[q : q + NY]
    q += NY
    use = W[q : q + NY]
    q += NY
    sd = W[q : q + NS]
    q += NS
    scratch = W[q : q + _EKF_NSCR]
    q += _EKF_NSCR
    A = W[q : q + N * N]
    q += N * N
    Af = W[q : q + NF * NF]
    q += NF * NF
    Phi = W[q : q + NF * NF]
    q += NF * NF
    Hx = W[q : q + NY * N]
    q += NY * N
    Hs = W[q : q + NY * NS]
    q += NY * NS
    H = W[q : q + NY * NZ]
    q += NY * NZ
    piv = W[q : q + NS]
    for i in range(_EKF_NC):
        c[i] = g[o + @O_c@ + i]
    if k == 0:
        for i in range(N):
            z[i] = x0[i]
        for i in range(N, NX):
            z[i] = g[o + @O_bias_est0@ + i - N]
        for i in range(NZ):
            for j in range(NZ):
                P[i * NZ + j] = 0.0
            P[i * NZ + i] = g[o + @O_P0@ + i]
    else:
        for i in range(NX):
            z[i] = g[o + @O_z@ + i]
    for j in range(NY):  # a reading at its range (clipped by the sensor) is not used
        lim = g[o + @O_range@ + j]
        use[j] = 1.0
        if ym[j] >= lim or ym[j] <= -lim:
            use[j] = 0.0
    # predict: the mean over all states, the covariance over the filter states and biases
    for i in range(NX):
        zx[i] = z[i]
    if k > 0:
        _ekf_propagate(zx, u_prev, p, T, scratch)
    _ekf_jacobian(zx, u_prev, p, A, sd, scratch, piv)
    if k > 0:
        _ekf_transition(A, T, Af, Phi)
        # Phi_aug = [[Phi, 0], [0, I]] (the biases are constant): only the filter states' rows
        # of P change; tmp = Phi P on them, then P = tmp Phi_aug^T + Q (the upper triangle is
        # read). Each row is summed in registers, one per column (a sum through memory waits on
        # its own store at every term); Phi^T in Af (free after the transition) reads by rows
        for i in range(NF):
@COV_PHI_P@
        for l in range(NF):
            for j in range(NF):
                Af[l * NF + j] = Phi[j * NF + l]
        for i in range(NF):
@COV_P_PHIT@
            for j in range(NF, NZ):
                P[i * NZ + j] = tmp[i * NZ + j]
        for i in range(NZ):
            P[i * NZ + i] += g[o + @O_Q@ + i]
    # predicted readings and their exact Jacobian over the filter states
    _ekf_h(zx, sd, p, c, yh, Hx, Hs)
    # H = Hx + Hs dsigma'/dx on the filter states, a row in registers (each entry Hx's, then
    # the products in l's order)
    for i in range(NY):
        for f in range(NZ):
            H[i * NZ + f] = 0.0
        if use[i] > 0.5:
@H_ROW@
            if i < NB:
                H[i * NZ + NF + i] = 1.0
        if i < NB:
            yh[i] += z[N + i]
    # the channels one at a time (R is diagonal): the same update as the batch form, no solve;
    # each innovation against the estimate corrected by the channels before it
    for f in range(NZ):
        dz[f] = 0.0
    nis = 0.0
    for i in range(NY):
        if use[i] < 0.5:
            continue
        # P h in registers, from the upper triangle of the symmetric P (the only part kept),
        # then the gain, the correction and P - k s k^T on the upper triangle (rows from the
        # vector block of the diagonal: straight-line, no loop control; the rest is mirrored
        # once after the last channel)
        nu = ym[i] - yh[i]
@UPDATE@
    for f in range(NZ):
        if f < NF:
            zx[_EKF_FI[f]] += dz[f]
        else:
            zx[N + f - NF] += dz[f]
    for i in range(NX):
        g[o + @O_z@ + i] = zx[i]
    for i in range(N):
        xs[i] = zx[i]
    for i in range(NZ):  # the upper triangle is P (only it is read): mirrored
        for j in range(i + 1, NZ):
            P[j * NZ + i] = P[i * NZ + j]
    return nis


@njit(**_EKF_JIT)
def estimate(t, k, x, p, g, o, u_prev, xs, lg):
    """One EKF step at sample ``k`` (see appell.estimation.kernel); writes the estimate into ``xs``."""
    ym = g[o + _EKF_OY : o + _EKF_OY + _EKF_NY]
    _ekf_measure(t, k, x, p, g, o, u_prev, ym)
    nis = _ekf_filter(t, k, ym, p, g, o, u_prev, xs, x)
    if lg >= 0:
        for j in range(_EKF_NY):
            g[lg + j] = ym[j]
        g[lg + _EKF_NY] = nis
'''


def estimator_source(
    measurement_kernel: str,
    rhs_jacobian: str,
    n: int,
    n_sigma: int,
    nb: int,
    ny: int,
    nc: int,
    substeps: int,
    filter_states: Sequence[int],
) -> str:
    """The full estimator source: the generated pieces and the EKF step.

    Parameters
    ----------
    measurement_kernel, rhs_jacobian : str
        ``_ekf_y``, ``_ekf_h`` and ``_ekf_fjac_pieces``
        (:class:`appell.sensors.symbolic.MeasurementSources`).
    n, n_sigma, nb, ny, nc : int
        States, pseudo-velocities, bias states, channels, constants.
    substeps : int
        RK4 substeps per sample of the prediction.
    filter_states : sequence of int
        The states whose covariance the filter carries (the others are cyclic coordinates no
        reading depends on: the prediction carries them, nothing corrects them).
    """
    sizes = (int(n), int(n_sigma), int(nb), int(ny), int(nc), int(substeps))
    return _estimator_source((measurement_kernel, rhs_jacobian, *sizes, tuple(int(i) for i in filter_states)))


@functools.lru_cache(maxsize=32)  # a run binds its loop anew: the regex passes cost ~3 ms a run
def _estimator_source(arguments: tuple[Any, ...]) -> str:
    """:func:`estimator_source` of its arguments as one hashable tuple (filter states a tuple)."""
    measurement_kernel, rhs_jacobian, n, n_sigma, nb, ny, nc, substeps, filter_states = arguments
    nz = len(filter_states) + nb
    nw_filter, nw = workspace_length(n, n_sigma, nb, ny, nc, len(filter_states))
    offsets, _ = block_offsets(nc, ny, nb, nz, n + nb, nw)
    src = _TEMPLATE
    values: dict[str, object] = {"N": n, "NS": n_sigma, "NB": nb, "NZ": nz, "NY": ny, "NC": nc, "NSUB": substeps}
    values.update({"FI": list(filter_states), "NF": len(filter_states), "NWF": nw_filter})
    columns = jacobian_columns(rhs_jacobian, n)
    spans = (min(columns, default=0), max(columns, default=-1) + 1)
    values.update({"JC": list(columns), "NJC": len(columns), "JLO": spans[0], "JHI": spans[1]})
    values.update({f"O_{k}": v for k, v in offsets.items()})
    for key, text in _register_sums(len(filter_states), tuple(filter_states), nz, n_sigma, n, spans).items():
        src = src.replace(f"@{key}@", text)
    for key, value in values.items():
        src = src.replace(f"@{key}@", str(value))
    lu = flatten_indices(lu_source(n_sigma), {"A": n_sigma, "LU": n_sigma}).replace("def _lu_", "def _ekf_lu_")
    lu = lu.replace("q = piv[k]", "q = int(piv[k])")  # the pivots are floats of the block
    generated = flatten_indices(
        measurement_kernel + "\n\n" + rhs_jacobian, {"Hx": n, "Hs": n_sigma, "M": n_sigma, "dr": n, "dqd": n}
    )
    return lu + "\n\n" + generated + "\n\n" + src


def innovation_tree(n: int, term: Callable[[int], str], lo: int = 0) -> str:
    """The sum of ``term(lo) .. term(lo + n - 1)`` as a balanced tree, split at ``lo + n // 2``.

    The channel update's ``h P h^T`` (:func:`_register_sums`); the C of :mod:`appell.export`
    adds in the same tree (``appell_ekf_tree``), so the two round alike.

    Parameters
    ----------
    n : int
        Number of terms (at least 1).
    term : callable
        ``term(f)`` the source of term ``f``.
    lo : int
        The first term's index.
    """
    if n == 1:
        return term(lo)
    half = n // 2
    return f"({innovation_tree(half, term, lo)} + {innovation_tree(n - half, term, lo + half)})"


#: Doubles of a vector register the channel update's rows start on (AVX2); the entries left of the
#: diagonal it updates are never read (the upper triangle is P).
_VECTOR = 4


def _register_sums(
    n: int, fi: tuple[int, ...], nz: int, n_sigma: int, n_state: int, columns: tuple[int, int]
) -> dict[str, str]:
    """The step's row sums with one register per column, generated for the model's sizes.

    A row of ``Phi``, ``Phi P``, ``(Phi P) Phi^T``, ``H``, ``P h`` and of the substitutions is
    summed in named scalars (``r0, r1, ...``) instead of in the array: a sum in memory waits
    on its own store at every term, a sum in a register only on its multiply-add, and the
    columns' sums run side by side (the compiler packs them into vectors). Each entry keeps
    the terms and the order of the loops it replaces, so the numbers are the same.

    Parameters
    ----------
    n : int
        Filter states (``NF``).
    fi : tuple of int
        The filter states' indices among the states (``_EKF_FI``).
    nz : int
        Covariance states (``NZ``: the filter states and the biases).
    n_sigma, n_state : int
        Pseudo-velocities and states (the rows and columns of ``A = df/dx``).
    columns : tuple of int
        The span ``(lo, hi)`` of the solved columns of ``d(F - M s)/dx``.
    """

    def block(indent: int, lines: list[str]) -> str:
        return "\n".join(" " * indent + line for line in lines)

    def row_sum(
        indent: int,
        reg: str,
        pairs: Sequence[tuple[int, Any]],
        init: str,
        head: list[str],
        term: str,
        store: str,
        between: Sequence[str] = (),
    ) -> str:
        # ``reg{k} = init``; the loop ``head`` with ``reg{k} (op)= term`` inside; ``between``;
        # ``store``; ``{k}`` the register, ``{c}`` its column (str.format), the terms at the head's depth
        depth = " " * (4 * sum(line.rstrip().endswith(":") for line in head))
        lines = [f"{reg}{k} = " + init.format(k=k, c=c) for k, c in pairs] + head
        lines += [depth + f"{reg}{k} " + term.format(k=k, c=c) for k, c in pairs]
        return block(indent, lines + list(between) + [store.format(k=k, c=c, r=f"{reg}{k}") for k, c in pairs])

    lo, hi = columns
    cols = [(c, c) for c in range(lo, hi)]
    out: dict[str, str] = {}
    fwd = ["for j in range(i):", "    fac = A[i * n + j]", "    if fac != 0.0:"]
    out["SOLVE_FORWARD"] = row_sum(
        8, "s", cols, "B[i * m + {c}]", fwd, "-= fac * B[j * m + {c}]", "B[i * m + {c}] = {r}"
    )
    back = ["for j in range(i + 1, n):", "    fac = A[i * n + j]"]
    out["SOLVE_BACK"] = row_sum(
        8,
        "s",
        cols,
        "B[i * m + {c}]",
        back,
        "-= fac * B[j * m + {c}]",
        "B[i * m + {c}] = {r} / d",
        ["d = A[i * n + i]"],
    )
    if not cols:  # no solved column (no sigma row of the Jacobian written): nothing to substitute
        out["SOLVE_FORWARD"] = out["SOLVE_BACK"] = block(8, ["pass"])
    diag = [(j, j) for j in range(n)]
    head = ["for l in range(n):", "    a = 0.5 * Af[i * n + l]", "    if a != 0.0:"]
    out["TRANSITION_ROW"] = row_sum(
        8, "r", diag, "Phi[i * n + {c}]", head, "+= a * Af[l * n + {c}]", "Phi[i * n + {c}] = {r}"
    )
    head = ["for l in range(NF):", "    a = Phi[i * NF + l]", "    if a != 0.0:"]
    wide = [(j, j) for j in range(nz)]
    out["COV_PHI_P"] = row_sum(12, "r", wide, "0.0", head, "+= a * P[l * NZ + {c}]", "tmp[i * NZ + {c}] = {r}")
    head = ["for l in range(NF):", "    a = tmp[i * NZ + l]"]
    out["COV_P_PHIT"] = row_sum(12, "r", diag, "0.0", head, "+= a * Af[l * NF + {c}]", "P[i * NZ + {c}] = {r}")
    head = ["for l in range(NS):", "    a = Hs[i * NS + l]"]
    gathered = list(enumerate(fi))
    out["H_ROW"] = row_sum(12, "r", gathered, "Hx[i * N + {c}]", head, "+= a * A[l * N + {c}]", "H[i * NZ + {k}] = {r}")
    out["UPDATE"] = block(
        8,
        [f"r{f} = 0.0" for f in range(nz)]
        # over l unrolled too: every entry of the upper triangle at a constant offset
        + [
            line
            for l in range(nz)
            for line in [f"a = H[i * NZ + {l}]", "if a != 0.0:", f"    nu -= a * dz[{l}]"]
            + [f"    r{f} += a * P[{min(f, l) * nz + max(f, l)}]" for f in range(nz)]
        ]
        # s = r + h P h^T as a balanced tree of the products (depth 5, not a chain of 18 on the
        # channels' critical path; appell.export's C sums the same tree)
        + [f"sv = g[o + @O_R@ + i] + {innovation_tree(nz, lambda f: f'H[i * NZ + {f}] * r{f}')}"]
        + ["inv = 1.0 / sv", "nis += nu * nu * inv", "gain = nu * inv"]
        + [f"dz[{f}] += r{f} * gain" for f in range(nz)]
        + [
            line
            for a in range(nz)
            for line in [f"ka = r{a} * inv"]
            + [f"P[{a * nz + b}] -= ka * r{b}" for b in range(_VECTOR * (a // _VECTOR), nz)]
        ],
    )
    return out


def flatten_indices(source: str, columns: dict[str, int]) -> str:
    """``A[i, j]`` -> ``A[(i) * cols + (j)]`` for the 2-D arrays named in ``columns`` (row-major, flat).

    Parameters
    ----------
    source : str
        Numba (or C-bound) source indexing the arrays as ``name[i, j]`` (no nested brackets).
    columns : dict of str to int
        The arrays' names and their numbers of columns.
    """

    def one(m: re.Match[str]) -> str:
        name = m.group(1)
        if name not in columns:
            return m.group(0)
        return f"{name}[({m.group(2)}) * {columns[name]} + ({m.group(3)})]"

    return re.sub(r"\b(\w+)\[([^\[\],]+), ([^\[\],]+)\]", one, source)


def jacobian_columns(rhs_jacobian: str, n: int) -> tuple[int, ...]:
    """The columns of ``dr`` (``d(F - M s)/dx``) the generated ``_ekf_fjac_pieces`` writes.

    The others stay zero (the zeroing loop), and so do their solutions: the step solves only
    these. A store the pattern does not recognise (a loop index, an expression) gives all ``n``.

    Parameters
    ----------
    rhs_jacobian : str
        Source of ``_ekf_fjac_pieces``.
    n : int
        Number of states (the columns of ``dr``).
    """
    stores = re.findall(r"\bdr\[([^\[\]]+)\]\s*(?:[-+*/]?=)", rhs_jacobian)
    cols: set[int] = set()
    for index in stores:
        parts = [part.strip() for part in index.split(",")]
        if len(parts) == 2 and parts[0] == "_i" and parts[1] == "_j":
            continue  # the zeroing loop
        if len(parts) != 2 or not parts[1].isdigit():
            return tuple(range(n))
        cols.add(int(parts[1]))
    return tuple(sorted(cols))
