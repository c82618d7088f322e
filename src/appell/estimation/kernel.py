"""The numba source of the EKF step, ``estimate(t, k, x, p, g, o, u_prev, xs, lg)``.

It is pasted into the run module of a sampled controller (which imports the model's
``rhs(x, u, p, out)``); every helper carries the ``_ekf_`` prefix (controller wrappers nest).
One call per sample ``k``:

1. the sensors (the truth): the biases walk, the exact readings ``h(x, sigma'(x, u_prev))``
   (``_ekf_h``, generated from the model) get bias, white noise, quantization and the range;
2. predict (``k > 0``): the estimate is carried over the sample interval ``T`` by ``NSUB`` RK4
   substeps of the model's rhs with ``u_prev``; the covariance by ``Phi P Phi^T + Q T`` with
   ``Phi = I + A T + (A T)^2 / 2`` (the matrix exponential to second order),
   ``A = df/dx`` exact (``_ekf_fjac_pieces``: ``M dsigma'/dx = d(F - M s)/dx``, eq. 51) at
   the predicted estimate; the bias states are constant (their walk enters ``Q``);
3. update: ``H = [dh/dx + dh/ds dsigma'/dx, I_bias]``, ``S = H P H^T + R`` (a channel at its
   range is not used), ``K = P H^T S^-1``, ``P = P - K H P`` (symmetrized); the normalized innovation
   squared ``nu^T S^-1 nu`` is logged after the readings.

The block ``g[o:]`` holds the settings and the filter's memory (:data:`BLOCK_LAYOUT`); the
memory is (re)initialised at ``k == 0``: the estimate starts at the true state with zero
biases and ``P0``, and numba's generator is seeded from the block.
"""

from __future__ import annotations

__all__ = ["BLOCK_LAYOUT", "block_offsets", "estimator_source"]

#: The entries of the estimator's block in order: ``(name, length)`` with the lengths in terms
#: of NC (constants), NY (channels), NB (biases), NZ (filter states).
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
    ("bias_true", "NB"),
    ("z", "NZ"),
    ("P", "NZ * NZ"),
)


def block_offsets(nc: int, ny: int, nb: int, nz: int) -> tuple[dict[str, int], int]:
    """Offset of each entry of :data:`BLOCK_LAYOUT` in the block, and the block's length.

    Parameters
    ----------
    nc, ny, nb, nz : int
        Numbers of constants, channels, bias states and filter states.
    """
    sizes = {"1": 1, "NC": nc, "NY": ny, "NB": nb, "NZ": nz, "NZ * NZ": nz * nz}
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


@njit(**_JIT)
def _ekf_solve(A, B, n, m):
    """Solve ``A X = B`` in place (partial pivoting; ``A`` n x n, ``B`` n x m overwritten by X)."""
    for k in range(n):
        piv = k
        best = abs(A[k, k])
        for i in range(k + 1, n):
            if abs(A[i, k]) > best:
                best = abs(A[i, k])
                piv = i
        if piv != k:
            for j in range(n):
                tmp = A[k, j]
                A[k, j] = A[piv, j]
                A[piv, j] = tmp
            for j in range(m):
                tmp = B[k, j]
                B[k, j] = B[piv, j]
                B[piv, j] = tmp
        inv = 1.0 / A[k, k]
        for i in range(k + 1, n):
            f = A[i, k] * inv
            if f != 0.0:
                for j in range(k + 1, n):
                    A[i, j] -= f * A[k, j]
                for j in range(m):
                    B[i, j] -= f * B[k, j]
    for i in range(n - 1, -1, -1):
        for j in range(m):
            v = B[i, j]
            for l in range(i + 1, n):
                v -= A[i, l] * B[l, j]
            B[i, j] = v / A[i, i]


@njit(**_JIT)
def _ekf_jacobian(x, u, p, A, sd):
    """``A = df/dx`` (exact, eqs. 51 and 19) at ``(x, u)``; ``sd`` gets ``sigma'``."""
    xd = np.empty(_EKF_N)
    rhs(x, u, p, xd)
    for i in range(_EKF_NS):
        sd[i] = xd[i]
    M = np.empty((_EKF_NS, _EKF_NS))
    dr = np.empty((_EKF_NS, _EKF_N))
    dqd = np.empty((_EKF_N - _EKF_NS, _EKF_N))
    _ekf_fjac_pieces(x, u, sd, p, M, dr, dqd)
    _ekf_solve(M, dr, _EKF_NS, _EKF_N)
    for i in range(_EKF_NS):
        for j in range(_EKF_N):
            A[i, j] = dr[i, j]
    for i in range(_EKF_N - _EKF_NS):
        for j in range(_EKF_N):
            A[_EKF_NS + i, j] = dqd[i, j]


@njit(**_JIT)
def _ekf_propagate(x, u, p, T):
    """The state after ``T`` by ``_EKF_NSUB`` RK4 substeps of the rhs with the input held."""
    h = T / _EKF_NSUB
    y = x.copy()
    k1 = np.empty(_EKF_N)
    k2 = np.empty(_EKF_N)
    k3 = np.empty(_EKF_N)
    k4 = np.empty(_EKF_N)
    w = np.empty(_EKF_N)
    for _ in range(_EKF_NSUB):
        rhs(y, u, p, k1)
        for i in range(_EKF_N):
            w[i] = y[i] + 0.5 * h * k1[i]
        rhs(w, u, p, k2)
        for i in range(_EKF_N):
            w[i] = y[i] + 0.5 * h * k2[i]
        rhs(w, u, p, k3)
        for i in range(_EKF_N):
            w[i] = y[i] + h * k3[i]
        rhs(w, u, p, k4)
        for i in range(_EKF_N):
            y[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
    return y


@njit(**_JIT)
def _ekf_transition(A, T):
    """``Phi = I + A T + (A T)^2 / 2`` over the model's states."""
    n = _EKF_N
    Phi = np.eye(n)
    term = np.eye(n)
    for order in range(1, 3):
        nxt = np.zeros((n, n))
        for i in range(n):
            for l in range(n):
                a = term[i, l]
                if a != 0.0:
                    for j in range(n):
                        nxt[i, j] += a * A[l, j]
        for i in range(n):
            for j in range(n):
                nxt[i, j] *= T / order
                Phi[i, j] += nxt[i, j]
        term = nxt
    return Phi


@njit(**_JIT)
def estimate(t, k, x, p, g, o, u_prev, xs, lg):
    """One EKF step at sample ``k`` (see appell.estimation.kernel); writes the estimate into ``xs``."""
    T = g[o + @O_dt@]
    c = np.empty(_EKF_NC)
    for i in range(_EKF_NC):
        c[i] = g[o + @O_c@ + i]
    bt = np.empty(_EKF_NB)
    z = np.empty(_EKF_NZ)
    P = np.empty((_EKF_NZ, _EKF_NZ))
    for i in range(_EKF_NB):
        bt[i] = g[o + @O_bias_true@ + i]
    for i in range(_EKF_NZ):
        z[i] = g[o + @O_z@ + i]
        for j in range(_EKF_NZ):
            P[i, j] = g[o + @O_P@ + i * _EKF_NZ + j]
    if k == 0:
        np.random.seed(int(g[o + @O_seed@]))
        for j in range(_EKF_NB):
            bt[j] = g[o + @O_bias0@ + j]
        for i in range(_EKF_N):
            z[i] = x[i]
        for i in range(_EKF_N, _EKF_NZ):
            z[i] = 0.0
        for i in range(_EKF_NZ):
            for j in range(_EKF_NZ):
                P[i, j] = 0.0
            P[i, i] = g[o + @O_P0@ + i]
    else:
        for j in range(_EKF_NB):
            bt[j] += g[o + @O_walk@ + j] * np.random.standard_normal()
    # the sensors read the true state (the input of the last interval acts at t_k-)
    sd = np.empty(_EKF_NS)
    xd = np.empty(_EKF_N)
    rhs(x, u_prev, p, xd)
    for i in range(_EKF_NS):
        sd[i] = xd[i]
    ym = np.empty(_EKF_NY)
    _ekf_y(x, sd, p, c, ym)
    use = np.ones(_EKF_NY)
    for j in range(_EKF_NY):
        v = ym[j]
        if j < _EKF_NB:
            v += bt[j] + g[o + @O_noise@ + j] * np.random.standard_normal()
        res = g[o + @O_resolution@ + j]
        if res > 0.0:
            v = np.round(v / res) * res
        lim = g[o + @O_range@ + j]
        if v >= lim:
            v = lim
            use[j] = 0.0
        if v <= -lim:
            v = -lim
            use[j] = 0.0
        ym[j] = v
    # predict
    zx = np.empty(_EKF_N)
    for i in range(_EKF_N):
        zx[i] = z[i]
    A = np.empty((_EKF_N, _EKF_N))
    if k > 0:
        zx = _ekf_propagate(zx, u_prev, p, T)
        _ekf_jacobian(zx, u_prev, p, A, sd)
        Phi = _ekf_transition(A, T)
        Pn = np.zeros((_EKF_NZ, _EKF_NZ))
        tmp = np.zeros((_EKF_NZ, _EKF_NZ))
        for i in range(_EKF_NZ):  # tmp = Phi_aug P (Phi_aug: Phi on the states, I on the biases)
            for j in range(_EKF_NZ):
                if i < _EKF_N:
                    v = 0.0
                    for l in range(_EKF_N):
                        a = Phi[i, l]
                        if a != 0.0:
                            v += a * P[l, j]
                    tmp[i, j] = v
                else:
                    tmp[i, j] = P[i, j]
        for i in range(_EKF_NZ):  # Pn = tmp Phi_aug^T + Q
            for j in range(_EKF_NZ):
                if j < _EKF_N:
                    v = 0.0
                    for l in range(_EKF_N):
                        a = Phi[j, l]
                        if a != 0.0:
                            v += tmp[i, l] * a
                    Pn[i, j] = v
                else:
                    Pn[i, j] = tmp[i, j]
            Pn[i, i] += g[o + @O_Q@ + i]
        for i in range(_EKF_NZ):
            for j in range(_EKF_NZ):
                P[i, j] = 0.5 * (Pn[i, j] + Pn[j, i])
    else:
        _ekf_jacobian(zx, u_prev, p, A, sd)
    # predicted readings and their exact Jacobian
    yh = np.empty(_EKF_NY)
    Hx = np.empty((_EKF_NY, _EKF_N))
    Hs = np.empty((_EKF_NY, _EKF_NS))
    _ekf_h(zx, sd, p, c, yh, Hx, Hs)
    H = np.zeros((_EKF_NY, _EKF_NZ))
    for i in range(_EKF_NY):
        for j in range(_EKF_N):
            v = Hx[i, j]
            for l in range(_EKF_NS):
                v += Hs[i, l] * A[l, j]
            H[i, j] = v
        if i < _EKF_NB:
            H[i, _EKF_N + i] = 1.0
            yh[i] += z[_EKF_N + i]
    PHt = np.zeros((_EKF_NZ, _EKF_NY))
    for i in range(_EKF_NZ):
        for j in range(_EKF_NY):
            v = 0.0
            for l in range(_EKF_NZ):
                v += P[i, l] * H[j, l]
            PHt[i, j] = v
    S = np.zeros((_EKF_NY, _EKF_NY))
    nu = np.zeros((_EKF_NY, 1))
    for i in range(_EKF_NY):
        for j in range(_EKF_NY):
            v = 0.0
            if use[i] > 0.5 and use[j] > 0.5:
                for l in range(_EKF_NZ):
                    v += H[i, l] * PHt[l, j]
            S[i, j] = v
        if use[i] > 0.5:
            S[i, i] += g[o + @O_R@ + i]
            nu[i, 0] = ym[i] - yh[i]
        else:
            S[i, i] = 1.0
    # K^T = S^-1 (P H^T)^T; nis = nu^T S^-1 nu
    KT = np.empty((_EKF_NY, _EKF_NZ + 1))
    for i in range(_EKF_NY):
        for j in range(_EKF_NZ):
            KT[i, j] = PHt[j, i] * use[i]
        KT[i, _EKF_NZ] = nu[i, 0]
    S2 = S.copy()
    _ekf_solve(S2, KT, _EKF_NY, _EKF_NZ + 1)
    nis = 0.0
    for i in range(_EKF_NY):
        nis += nu[i, 0] * KT[i, _EKF_NZ]
    for i in range(_EKF_NZ):
        v = zx[i] if i < _EKF_N else z[i]
        for j in range(_EKF_NY):
            v += KT[j, i] * nu[j, 0]
        z[i] = v
    # P = P - K (H P) = P - K (P H^T)^T, symmetrized
    Pn2 = P.copy()
    for i in range(_EKF_NZ):
        for j in range(_EKF_NZ):
            v = 0.0
            for l in range(_EKF_NY):
                v += KT[l, i] * PHt[j, l]
            Pn2[i, j] -= v
    for i in range(_EKF_NZ):
        for j in range(_EKF_NZ):
            P[i, j] = 0.5 * (Pn2[i, j] + Pn2[j, i])
    for i in range(_EKF_NB):
        g[o + @O_bias_true@ + i] = bt[i]
    for i in range(_EKF_NZ):
        g[o + @O_z@ + i] = z[i]
        for j in range(_EKF_NZ):
            g[o + @O_P@ + i * _EKF_NZ + j] = P[i, j]
    for i in range(_EKF_N):
        xs[i] = z[i]
    if lg >= 0:
        for j in range(_EKF_NY):
            g[lg + j] = ym[j]
        g[lg + _EKF_NY] = nis
'''


def estimator_source(
    measurement_kernel: str, rhs_jacobian: str, n: int, n_sigma: int, nb: int, ny: int, nc: int, substeps: int
) -> str:
    """The full estimator source: the generated pieces and the EKF step (:data:`_TEMPLATE`).

    Parameters
    ----------
    measurement_kernel, rhs_jacobian : str
        ``_ekf_h`` and ``_ekf_fjac_pieces`` (:class:`appell.sensors.symbolic.MeasurementSources`).
    n, n_sigma, nb, ny, nc : int
        States, pseudo-velocities, bias states, channels, constants.
    substeps : int
        RK4 substeps per sample of the prediction.
    """
    nz = n + nb
    offsets, _ = block_offsets(nc, ny, nb, nz)
    src = _TEMPLATE
    values = {"N": n, "NS": n_sigma, "NB": nb, "NZ": nz, "NY": ny, "NC": nc, "NSUB": substeps}
    values.update({f"O_{k}": v for k, v in offsets.items()})
    for key, value in values.items():
        src = src.replace(f"@{key}@", str(value))
    return measurement_kernel + "\n\n" + rhs_jacobian + "\n\n" + src
