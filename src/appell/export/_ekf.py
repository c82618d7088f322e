"""The EKF of a sampled loop as C: the filter reads the sensors' readings ``y``, the law its estimate.

:func:`render_ekf_c` writes the C of ``Sampled(law, rate, delay, estimator=EKF(...))``:
``appell_control_step(s, t, y, u)`` takes the measurement vector ``y`` (the channels of the
sensor set, in order) and, at each new sample, runs the filter step of
:mod:`appell.estimation.kernel` (``_ekf_filter``: predict over the sample interval with the
applied command, update on the readings) and then the law on the estimate; the command goes
through the delay line as in :class:`appell.control.Sampled`. The model's rhs, the readings'
exact Jacobians (``_ekf_h``) and the rhs's Jacobian pieces (``_ekf_fjac_pieces``) are the
generated numba functions translated by :mod:`appell.export._translate` (their 2-D indices
``A[i, j]`` flattened to ``A[i * cols + j]`` first); the filter's algebra is written here in C
in the order the numba kernel evaluates. The filter's memory (estimate, covariance, held
command, delay line) is in ``appell_control_state``; its settings (noise, ``Q``, ``R``, ``P0``,
ranges) are ``static const``.

:class:`SimulatedReadings` is the other half of software in the loop: the sensors of the same
seed (``_ekf_measure`` of the compiled estimator, from the true state), so a C run reads
exactly what the compiled Python run read.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from appell.errors import InvalidInputError
from appell.estimation.kernel import flatten_indices
from appell.export._ckinds import Arr
from appell.export._translate import _HELPERS, _Module, translate

if TYPE_CHECKING:  # pragma: no cover
    from appell.models.base import Model

__all__ = ["SimulatedReadings", "channel_unit", "render_ekf_parts", "simulated_readings"]


def channel_unit(name: str) -> str:
    """The SI unit of a reading by its channel name (gyro, accelerometer, encoder, NIS)."""
    if name.startswith("gyro"):
        return "rad/s"
    if name.startswith("accel"):
        return "m/s^2"
    if name.startswith("enc"):
        return "rad"
    return "-"


def _generated_c(model: Model, ekf: Any) -> tuple[list[str], list[str]]:
    """C of the model's rhs, ``_ekf_h`` and ``_ekf_fjac_pieces`` (constants, functions)."""
    cls = type(model)
    n, ns = model.n_states, len(cls.sigma_names)
    src = ekf.bound_sensors(model).sources
    if not src.kernel or not src.rhs_jacobian:
        raise InvalidInputError(
            f"cannot export the EKF of {cls.__name__}: its readings or rhs Jacobian are not generated "
            "(an implicit model); export the law without [estimator]."
        )
    text = "\n\n".join([src.kernel, src.rhs_jacobian, cls.rhs_kernel_source()])
    text = flatten_indices(text, {"Hx": n, "Hs": ns, "M": ns, "dr": n, "dqd": n})
    keep = [ln for ln in text.splitlines() if not ln.startswith(("@njit", "from ", "import "))]
    module = _Module("\n".join(keep), {})
    for name, nargs in (("rhs", 4), ("_ekf_h", 7), ("_ekf_fjac_pieces", 7)):
        module.function(name, [Arr()] * nargs, module.functions[name])
    body = "\n".join(f.text for f in module.order)
    helpers = [c for c in _HELPERS.strip().split("\n\n") if c.split("(")[0].split()[-1] + "(" in body]
    return list(module.used_constants.values()), helpers + [f.text for f in module.order]


def _array(name: str, values: Any, kind: str = "double") -> str:
    items = [repr(float(v)) if kind == "double" else str(int(v)) for v in np.asarray(values).ravel()]
    rows = [", ".join(items[i : i + 4]) for i in range(0, len(items), 4)] or ["0"]
    return f"static const {kind} {name}[{max(len(items), 1)}] = {{\n    " + ",\n    ".join(rows) + "\n};"


_FILTER = """
static double appell_ekf_tree(const double *h, const double *p, int64_t n)
{
    /* sum of h[f] p[f] as a balanced tree split at n / 2: the kernel's innovation_tree */
    if (n == 1) {
        return h[0] * p[0];
    }
    return appell_ekf_tree(h, p, n / 2) + appell_ekf_tree(h + n / 2, p + n / 2, n - n / 2);
}

static void appell_ekf_solve(double *A, double *B, int64_t n, int64_t m)
{
    /* A X = B in place: the one LU of appell's kernels (mechanics.linsolve), the same operations;
     * on the columns appell_ekf_jc of B (the others are zero, and so are their solutions) */
    int64_t k, i, j, c, q, col;
    int64_t piv[EKF_NS];
    double best, v, tmp, inv, fac, s;
    double b[EKF_NS];
    for (k = 0; k < n; ++k) {
        q = k;
        best = fabs(A[k * n + k]);
        for (i = k + 1; i < n; ++i) {
            v = fabs(A[i * n + k]);
            if (v > best) {
                best = v;
                q = i;
            }
        }
        piv[k] = q;
        if (q != k) {
            for (j = 0; j < n; ++j) {
                tmp = A[k * n + j];
                A[k * n + j] = A[q * n + j];
                A[q * n + j] = tmp;
            }
        }
        if (best != 0.0) {
            inv = 1.0 / A[k * n + k];
            for (i = k + 1; i < n; ++i) {
                fac = A[i * n + k] * inv;
                A[i * n + k] = fac;
                if (fac != 0.0) {
                    for (j = k + 1; j < n; ++j) {
                        A[i * n + j] -= fac * A[k * n + j];
                    }
                }
            }
        }
    }
    for (c = 0; c < EKF_NJC; ++c) {
        col = appell_ekf_jc[c];
        for (i = 0; i < n; ++i) {
            b[i] = B[i * m + col];
        }
        for (k = 0; k < n; ++k) {
            q = piv[k];
            if (q != k) {
                tmp = b[k];
                b[k] = b[q];
                b[q] = tmp;
            }
        }
        for (i = 0; i < n; ++i) {
            s = b[i];
            for (j = 0; j < i; ++j) {
                fac = A[i * n + j];
                if (fac != 0.0) {
                    s -= fac * b[j];
                }
            }
            b[i] = s;
        }
        for (i = n - 1; i >= 0; --i) {
            s = b[i];
            for (j = i + 1; j < n; ++j) {
                s -= A[i * n + j] * b[j];
            }
            b[i] = s / A[i * n + i];
        }
        for (i = 0; i < n; ++i) {
            B[i * m + col] = b[i];
        }
    }
}

static void appell_ekf_jacobian(const double *x, const double *u, double *A, double *sd, double *W)
{
    /* A = df/dx (exact) at (x, u); sd gets sigma'; W scratch */
    int64_t i, j;
    double *xd = W;
    double *M = W + EKF_N;
    double *dr = W + EKF_N + EKF_NS * EKF_NS;
    double *dqd = A + EKF_NS * EKF_N;
    appell_k_rhs(x, EKF_N, u, EKF_NU, appell_k_p, EKF_NP, xd, EKF_N);
    for (i = 0; i < EKF_NS; ++i) {
        sd[i] = xd[i];
    }
    (void)appell_k__ekf_fjac_pieces(x, EKF_N, u, EKF_NU, sd, EKF_NS, appell_k_p, EKF_NP, M, EKF_NS * EKF_NS,
                                    dr, EKF_NS * EKF_N, dqd, (EKF_N - EKF_NS) * EKF_N);
    appell_ekf_solve(M, dr, EKF_NS, EKF_N);
    for (i = 0; i < EKF_NS; ++i) {
        for (j = 0; j < EKF_N; ++j) {
            A[i * EKF_N + j] = dr[i * EKF_N + j];
        }
    }
}

static void appell_ekf_propagate(double *y, const double *u, double T, double *W)
{
    /* y carried over T by EKF_NSUB RK4 substeps of the rhs with the input held */
    int64_t s, i;
    double h = T / EKF_NSUB;
    double *k1 = W;
    double *k2 = W + EKF_N;
    double *k3 = W + 2 * EKF_N;
    double *k4 = W + 3 * EKF_N;
    double *w = W + 4 * EKF_N;
    for (s = 0; s < EKF_NSUB; ++s) {
        appell_k_rhs(y, EKF_N, u, EKF_NU, appell_k_p, EKF_NP, k1, EKF_N);
        for (i = 0; i < EKF_N; ++i) {
            w[i] = y[i] + 0.5 * h * k1[i];
        }
        appell_k_rhs(w, EKF_N, u, EKF_NU, appell_k_p, EKF_NP, k2, EKF_N);
        for (i = 0; i < EKF_N; ++i) {
            w[i] = y[i] + 0.5 * h * k2[i];
        }
        appell_k_rhs(w, EKF_N, u, EKF_NU, appell_k_p, EKF_NP, k3, EKF_N);
        for (i = 0; i < EKF_N; ++i) {
            w[i] = y[i] + h * k3[i];
        }
        appell_k_rhs(w, EKF_N, u, EKF_NU, appell_k_p, EKF_NP, k4, EKF_N);
        for (i = 0; i < EKF_N; ++i) {
            y[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
        }
    }
}

static void appell_ekf_transition(const double *A, double T, double *Af, double *Phi)
{
    /* Phi = I + Af T + (Af T)^2 / 2 over the filter states */
    int64_t i, j, l;
    double a;
    for (i = 0; i < EKF_NF; ++i) {
        for (j = 0; j < EKF_NF; ++j) {
            Af[i * EKF_NF + j] = A[appell_ekf_fi[i] * EKF_N + appell_ekf_fi[j]] * T;
            Phi[i * EKF_NF + j] = Af[i * EKF_NF + j];
        }
        Phi[i * EKF_NF + i] += 1.0;
    }
    for (i = 0; i < EKF_NF; ++i) {
        for (l = 0; l < EKF_NF; ++l) {
            a = 0.5 * Af[i * EKF_NF + l];
            if (a != 0.0) {
                for (j = 0; j < EKF_NF; ++j) {
                    Phi[i * EKF_NF + j] += a * Af[l * EKF_NF + j];
                }
            }
        }
    }
}

/* The filter at sample k on the readings ym: predict with u_prev, update; the estimate into
 * xs (EKF_N); returns the normalized innovation squared. */
static double appell_ekf_filter(appell_control_state *s, int64_t k, const double *ym, const double *u_prev,
                                double *xs)
{
    int64_t i, j, jj, l, f, a, b;
    double v, nis, nu, sv, inv, ka, av, lim;
    double z[EKF_NX], zx[EKF_NX], tmp[EKF_NF * EKF_NZ];
    double *P = s->P; /* the covariance, updated in place */
    double dz[EKF_NZ], ph[EKF_NZ], yh[EKF_NY], use[EKF_NY], sd[EKF_NS];
    double scratch[8 * EKF_N + EKF_NS * EKF_NS + EKF_NS * EKF_N];
    double A[EKF_N * EKF_N], Af[EKF_NF * EKF_NF], Phi[EKF_NF * EKF_NF];
    double Hx[EKF_NY * EKF_N], Hs[EKF_NY * EKF_NS], H[EKF_NY * EKF_NZ];
    const double T = EKF_T;
    if (k == 0) {
        for (i = 0; i < EKF_N; ++i) {
            z[i] = s->x0[i];
        }
        for (i = EKF_N; i < EKF_NX; ++i) {
            z[i] = appell_ekf_bias_est0[i - EKF_N];
        }
        for (i = 0; i < EKF_NZ; ++i) {
            for (j = 0; j < EKF_NZ; ++j) {
                P[i * EKF_NZ + j] = 0.0;
            }
            P[i * EKF_NZ + i] = appell_ekf_P0[i];
        }
    } else {
        for (i = 0; i < EKF_NX; ++i) {
            z[i] = s->z[i];
        }
    }
    for (j = 0; j < EKF_NY; ++j) { /* a reading at its range (clipped by the sensor) is not used */
        lim = appell_ekf_range[j];
        use[j] = 1.0;
        if (ym[j] >= lim || ym[j] <= -lim) {
            use[j] = 0.0;
        }
    }
    /* predict: the mean over all states, the covariance over the filter states and biases */
    for (i = 0; i < EKF_NX; ++i) {
        zx[i] = z[i];
    }
    if (k > 0) {
        appell_ekf_propagate(zx, u_prev, T, scratch);
    }
    appell_ekf_jacobian(zx, u_prev, A, sd, scratch);
    if (k > 0) {
        appell_ekf_transition(A, T, Af, Phi);
        /* Phi_aug = [[Phi, 0], [0, I]]: only the filter states' rows of P change */
        for (i = 0; i < EKF_NF; ++i) { /* tmp = Phi P on them */
            for (j = 0; j < EKF_NZ; ++j) {
                tmp[i * EKF_NZ + j] = 0.0;
            }
            for (l = 0; l < EKF_NF; ++l) {
                av = Phi[i * EKF_NF + l];
                if (av != 0.0) {
                    for (j = 0; j < EKF_NZ; ++j) {
                        tmp[i * EKF_NZ + j] += av * P[l * EKF_NZ + j];
                    }
                }
            }
        }
        for (i = 0; i < EKF_NF; ++i) { /* P = tmp Phi_aug^T + Q, the upper triangle */
            for (jj = i; jj < EKF_NF; ++jj) {
                v = 0.0;
                for (l = 0; l < EKF_NF; ++l) {
                    v += tmp[i * EKF_NZ + l] * Phi[jj * EKF_NF + l];
                }
                P[i * EKF_NZ + jj] = v;
            }
            for (jj = EKF_NF; jj < EKF_NZ; ++jj) {
                P[i * EKF_NZ + jj] = tmp[i * EKF_NZ + jj];
            }
        }
        for (i = 0; i < EKF_NZ; ++i) {
            P[i * EKF_NZ + i] += appell_ekf_Q[i];
        }
    }
    /* predicted readings and their exact Jacobian over the filter states */
    (void)appell_k__ekf_h(zx, EKF_NX, sd, EKF_NS, appell_k_p, EKF_NP, appell_ekf_c, EKF_NC, yh, EKF_NY, Hx,
                          EKF_NY * EKF_N, Hs, EKF_NY * EKF_NS);
    for (i = 0; i < EKF_NY; ++i) {
        for (f = 0; f < EKF_NZ; ++f) {
            H[i * EKF_NZ + f] = 0.0;
        }
        if (use[i] > 0.5) {
            for (f = 0; f < EKF_NF; ++f) {
                int64_t col = appell_ekf_fi[f];
                v = Hx[i * EKF_N + col];
                for (l = 0; l < EKF_NS; ++l) {
                    v += Hs[i * EKF_NS + l] * A[l * EKF_N + col];
                }
                H[i * EKF_NZ + f] = v;
            }
            if (i < EKF_NB) {
                H[i * EKF_NZ + EKF_NF + i] = 1.0;
            }
        }
        if (i < EKF_NB) {
            yh[i] += z[EKF_N + i];
        }
    }
    /* the channels one at a time (R is diagonal): the batch update without the solve */
    for (f = 0; f < EKF_NZ; ++f) {
        dz[f] = 0.0;
    }
    nis = 0.0;
    for (i = 0; i < EKF_NY; ++i) {
        if (use[i] < 0.5) {
            continue;
        }
        for (f = 0; f < EKF_NZ; ++f) {
            ph[f] = 0.0;
        }
        nu = ym[i] - yh[i];
        for (l = 0; l < EKF_NZ; ++l) { /* (P h)_f from the upper triangle of the symmetric P */
            av = H[i * EKF_NZ + l];
            if (av != 0.0) {
                nu -= av * dz[l];
                for (f = 0; f < l; ++f) {
                    ph[f] += av * P[f * EKF_NZ + l];
                }
                for (f = l; f < EKF_NZ; ++f) {
                    ph[f] += av * P[l * EKF_NZ + f];
                }
            }
        }
        sv = appell_ekf_R[i] + appell_ekf_tree(H + i * EKF_NZ, ph, EKF_NZ);
        inv = 1.0 / sv;
        nis += nu * nu * inv;
        for (f = 0; f < EKF_NZ; ++f) {
            dz[f] += ph[f] * (nu * inv);
        }
        for (a = 0; a < EKF_NZ; ++a) { /* the upper triangle only; mirrored after the last channel */
            ka = ph[a] * inv;
            for (b = a; b < EKF_NZ; ++b) {
                P[a * EKF_NZ + b] -= ka * ph[b];
            }
        }
    }
    for (f = 0; f < EKF_NZ; ++f) {
        if (f < EKF_NF) {
            zx[appell_ekf_fi[f]] += dz[f];
        } else {
            zx[EKF_N + f - EKF_NF] += dz[f];
        }
    }
    for (i = 0; i < EKF_NX; ++i) {
        s->z[i] = zx[i];
    }
    for (i = 0; i < EKF_N; ++i) {
        xs[i] = zx[i];
    }
    for (i = 0; i < EKF_NZ; ++i) { /* the update wrote the upper triangle: mirrored */
        for (j = i + 1; j < EKF_NZ; ++j) {
            P[j * EKF_NZ + i] = P[i * EKF_NZ + j];
        }
    }
    return nis;
}
"""

_STEP = """
static void appell_sampled_reset(appell_control_state *s)
{
    int64_t i;
    s->last = -1;
    for (i = 0; i < EKF_NU; ++i) {
        s->held[i] = 0.0;
    }
    for (i = 0; i < EKF_DELAY * EKF_NU + 1; ++i) {
        s->ring[i] = 0.0;
    }
}

void appell_control_init(appell_control_state *s)
{
    int64_t i;
    for (i = 0; i < EKF_N; ++i) {
        s->x0[i] = appell_ekf_x0[i];
    }
    for (i = 0; i < EKF_NX; ++i) {
        s->z[i] = 0.0;
    }
    for (i = 0; i < EKF_NZ * EKF_NZ; ++i) {
        s->P[i] = 0.0;
    }
    s->nis = 0.0;
    appell_sampled_reset(s);
    s->steps = 0;
}

void appell_control_set_initial_state(appell_control_state *s, const double *x0)
{
    int64_t i;
    for (i = 0; i < EKF_N; ++i) {
        s->x0[i] = x0[i];
    }
}

void appell_control_step(appell_control_state *s, double t, const double *y, double *u)
{
    int64_t i, k;
    if (t == 0.0) { /* the first call of a run: its memory starts afresh */
        appell_sampled_reset(s);
    }
    k = (int64_t)floor(t * EKF_RATE + 1e-6);
    if (k > s->last) {
        double tk = (double)k / EKF_RATE;
        double xs[EKF_N];
        double cmd[EKF_NU];
        s->nis = appell_ekf_filter(s, k, y, s->held, xs);
        @LAW_CALL@
        if (EKF_DELAY == 0) {
            for (i = 0; i < EKF_NU; ++i) {
                s->held[i] = cmd[i];
            }
        } else {
            double *slot = s->ring + (k % (EKF_DELAY > 0 ? EKF_DELAY : 1)) * EKF_NU;
            for (i = 0; i < EKF_NU; ++i) { /* the command of sample k - delay (zero before it) */
                s->held[i] = slot[i];
                slot[i] = cmd[i];
            }
        }
        s->last = k;
    }
    for (i = 0; i < EKF_NU; ++i) {
        u[i] = s->held[i];
    }
    s->steps += 1;
}
"""


def render_ekf_parts(model: Model, sampled: Any, x0: Any) -> dict[str, Any]:
    """The pieces of the C of a sampled loop with an EKF (see :mod:`appell.export._ekf`).

    Parameters
    ----------
    model : Model
        The model.
    sampled : Sampled
        A bound ``Sampled`` law with an ``EKF`` estimator.
    x0 : array_like
        The initial estimate baked in (the loop's initial state).

    Returns
    -------
    dict
        ``source`` (the C after the parameter table), ``state_fields`` (the struct's members),
        ``names`` (the channels), ``defines`` and the inner law's description.
    """
    from appell.estimation.kernel import block_offsets, jacobian_columns

    ekf = sampled.estimator
    if not all(hasattr(ekf, a) for a in ("bound_sensors", "filter_states", "substeps")):
        raise InvalidInputError(
            f"cannot export controller {sampled.describe()}: its estimator {type(ekf).__name__} does not export to C "
            "(appell.estimation.EKF does); export the loop without it and run your estimator before "
            "appell_control_step."
        )
    cls = type(model)
    n, m, ns = model.n_states, model.n_inputs, len(cls.sigma_names)
    rate = float(sampled.rate_hz)
    delay = int(sampled.delay_samples)
    bound = ekf.bound_sensors(model)
    names = tuple(bound.names)
    nb, ny, nc = bound.n_bias, len(names), len(bound.constants())
    fi = tuple(ekf.filter_states(model))
    nf = len(fi)
    nz, nx = nf + nb, n + nb
    jc = jacobian_columns(bound.sources.rhs_jacobian, n)
    block = np.asarray(ekf.kernel(model, rate).block, dtype=float).ravel()
    off, _ = block_offsets(nc, ny, nb, nz, nx)

    def part(name: str, size: int) -> np.ndarray:
        return block[off[name] : off[name] + size]

    x0v = np.asarray(x0, dtype=float).ravel()
    if x0v.shape != (n,):
        raise InvalidInputError(f"x0 has shape {x0v.shape}; the EKF export needs the initial state ({n},).")
    inner = sampled.inner
    kernel = inner.kernel()
    if kernel is None:
        raise InvalidInputError(f"cannot export {inner.describe()}: the sampled law has no compiled kernel.")
    constants = {"N_STATES": n, "N_SIGMA": ns, "N_INPUTS": m, "N_PARAMS": len(cls.parameters), "HOLD_INPUT": False}
    unit = translate(kernel.source, constants)
    g = np.ascontiguousarray(kernel.gains, dtype=float).ravel()
    law_stateful = bool(unit.writes.get("g"))
    g_arg = "s->law_g" if law_stateful else "appell_k_g"
    law_call = f"{unit.entry}(tk, xs, {n}, appell_k_p, {len(cls.parameters)}, {g_arg}, {len(g)}, cmd, {m});"
    cons, funcs = _generated_c(model, ekf)
    defines = {
        "EKF_N": n,
        "EKF_NS": ns,
        "EKF_NU": m,
        "EKF_NP": len(cls.parameters),
        "EKF_NB": nb,
        "EKF_NY": ny,
        "EKF_NC": nc,
        "EKF_NF": nf,
        "EKF_NJC": len(jc),
        "EKF_NZ": nz,
        "EKF_NX": nx,
        "EKF_NSUB": int(ekf.substeps),
        "EKF_DELAY": delay,
        "EKF_RATE": repr(rate),
        "EKF_T": repr(float(block[off["dt"]])),
    }
    tables = [
        _array("appell_ekf_fi", fi, "int64_t"),
        _array("appell_ekf_jc", jc, "int64_t"),
        _array("appell_ekf_c", part("c", nc)),
        _array("appell_ekf_range", part("range", ny)),
        _array("appell_ekf_R", part("R", ny)),
        _array("appell_ekf_Q", part("Q", nz)),
        _array("appell_ekf_P0", part("P0", nz)),
        _array("appell_ekf_bias_est0", part("bias_est0", nb)),
        _array("appell_ekf_x0", x0v),
        _array("appell_k_g", g),
    ]
    # the law's and the generated functions' helpers may overlap: each one once
    seen: set[str] = set()
    functions: list[str] = []
    for fn in [*unit.functions, *funcs]:
        if fn not in seen:
            seen.add(fn)
            functions.append(fn)
    source = "\n".join(
        [
            *[f"#define {k} {v}" for k, v in defines.items()],
            "",
            "/* the filter's settings (noise, covariances, ranges) and the law's gains */",
            *[t + "\n" for t in tables],
            *[c + "\n" for c in dict.fromkeys([*unit.constants, *cons])],
            *[f + "\n" for f in functions],
            _FILTER,
            _STEP.replace("@LAW_CALL@", law_call),
        ]
    )
    if law_stateful:
        source = source.replace(
            "    appell_sampled_reset(s);\n    s->steps = 0;",
            f"    for (i = 0; i < {len(g)}; ++i) {{\n        s->law_g[i] = appell_k_g[i];\n    }}\n"
            "    appell_sampled_reset(s);\n    s->steps = 0;",
        )
    fields = [
        f"    double z[{nx}];  /* the estimate: the states, then the {nb} sensor biases */",
        f"    double P[{nz * nz}];  /* its covariance over the {nf} filter states and the biases, row-major */",
        f"    double x0[{n}];  /* the initial estimate (appell_control_set_initial_state) */",
        f"    double held[{m}];  /* the command applied now */",
        f"    double ring[{delay * m + 1}];  /* the delay line of {delay} sample(s) */",
        "    double nis;  /* the last sample's normalized innovation squared */",
    ]
    if law_stateful:
        fields.append(f"    double law_g[{len(g)}];  /* the law's array (it keeps memory in it) */")
    fields.append("    int64_t last;  /* the last sample index taken (-1: none) */")
    return {"source": source, "state_fields": fields, "names": names, "n_y": ny, "rate": rate, "delay": delay}


class SimulatedReadings:
    """The sensors of a sampled EKF loop in Python: the readings its compiled run reads.

    The compiled estimator's ``_ekf_measure`` (bias walk, white noise, quantization, range,
    numba's generator seeded at sample 0 from the sensor set's seed) from the true state and
    the command applied over the last interval; one object per run (:meth:`fresh`).

    Parameters
    ----------
    model : Model
        The model.
    sampled : Sampled
        The bound ``Sampled`` law with its ``EKF``.
    """

    def __init__(self, model: Model, sampled: Any) -> None:
        from appell.simulate.jit.module import run_module

        self.model = model
        self.sampled = sampled
        self.rate_hz = float(sampled.rate_hz)
        ker = sampled.estimator.kernel(model, self.rate_hz)
        self.block = np.ascontiguousarray(ker.block, dtype=float)
        self.n_y = len(ker.log_names) - 1  # the readings (the NIS is the filter's)
        from appell.export.twin import ieee_source

        # the readings as the IEEE twin reads them (appell.export.twin): the C and the twin read alike
        self.module = run_module(model, "", "sensors", ieee_source(model, ker.source), f"sil_{ker.tag}")
        self._g = self.block.copy()
        self.p = np.ascontiguousarray(model.p, dtype=float)

    def fresh(self) -> SimulatedReadings:
        """A copy with the sensors at their start (its own bias state)."""
        out = object.__new__(SimulatedReadings)
        out.__dict__.update(self.__dict__)
        out._g = self.block.copy()
        return out

    def read(self, t: float, k: int, x: Any, u_prev: Any) -> np.ndarray:
        """The readings of sample ``k`` at ``t`` (s) of the true state ``x`` after the command ``u_prev``.

        Parameters
        ----------
        t : float
            The sample's time (s).
        k : int
            The sample index (0 seeds the noise and starts the biases).
        x : array_like
            The true state.
        u_prev : array_like
            The command applied over the last sample interval.
        """
        from appell.simulate.jit.module import call

        y = np.zeros(self.n_y)
        xv = np.ascontiguousarray(x, dtype=float)
        uv = np.ascontiguousarray(u_prev, dtype=float)
        call(self.module, "_ekf_measure", float(t), int(k), xv, self.p, self._g, 0, uv, y)
        return y


def simulated_readings(model: Model, controller: Any) -> SimulatedReadings:
    """The sensors of a sampled EKF loop for software in the loop (:func:`appell.export.load_c`).

    Parameters
    ----------
    model : Model
        The model.
    controller : Controller
        The loop that was exported: a ``Sampled`` law with an ``EKF`` (bound to ``model`` here).

    Returns
    -------
    SimulatedReadings
        The readings the compiled Python run of ``controller`` reads (same seed, same noise).
    """
    from appell.simulate.controller import as_controller

    bound = as_controller(controller, model)
    layer: Any = bound
    while layer is not None and getattr(layer, "estimator", None) is None:
        layer = getattr(layer, "inner", None)
    if layer is None:
        raise InvalidInputError(
            f"controller {bound.describe()} has no estimator: its C reads the state, no readings are needed; "
            "call load_c(folder) alone."
        )
    return SimulatedReadings(model, layer)
