"""The EKF + PD loop exported as C (issue #26): strict compile, the C filter step equals the numba one, SIL."""

from __future__ import annotations

import ctypes
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from appell.errors import InvalidInputError
from appell.estimation.kernel import block_offsets, workspace_length
from appell.export import HEADER, SOURCE, SimulatedReadings, export_c, load_c, simulated_readings
from appell.scenario import load_scenario
from appell.simulate import simulate

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None or shutil.which("nm") is None, reason="needs gcc and nm")

STRICT = ["gcc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-c"]

#: A harness compiled with the export (the same translation unit): the static filter step callable.
HARNESS = """#include <stdint.h>
#include "appell_controller.c"
int64_t h_state_size(void);
void h_set(appell_control_state *s, const double *z, const double *P, const double *x0);
double h_filter(appell_control_state *s, int64_t k, const double *y, const double *u, double *xs, double *z,
                double *P);
int64_t h_state_size(void) { return (int64_t)sizeof(appell_control_state); }
void h_set(appell_control_state *s, const double *z, const double *P, const double *x0)
{
    int64_t i;
    appell_control_init(s);
    appell_control_set_initial_state(s, x0);
    for (i = 0; i < EKF_NX; ++i) s->z[i] = z[i];
    for (i = 0; i < EKF_NZ * EKF_NZ; ++i) s->P[i] = P[i];
}
double h_filter(appell_control_state *s, int64_t k, const double *y, const double *u, double *xs, double *z,
                double *P)
{
    int64_t i;
    double nis = appell_ekf_filter(s, k, y, u, xs);
    for (i = 0; i < EKF_NX; ++i) z[i] = s->z[i];
    for (i = 0; i < EKF_NZ * EKF_NZ; ++i) P[i] = s->P[i];
    return nis;
}
"""


@pytest.fixture(scope="module")
def loop(tmp_path_factory):
    """Table 3 set 2 at 500 Hz, one sample of delay, IMU + encoders, EKF: exported once."""
    sc = load_scenario("table3-set2-ekf")
    model, x0, law = sc.build()
    folder = tmp_path_factory.mktemp("ekf")
    done = export_c(model, law, out=folder, x0=x0, origin="scenario table3-set2-ekf")
    return model, x0, law, done


def test_the_ekf_export_compiles_strictly_without_allocation_and_documents_y(loop):
    done = loop[3]
    for name in (HEADER, SOURCE):
        includes = re.findall(r"#include\s*[<\"]([^>\"]+)", (done.folder / name).read_text())
        assert set(includes) <= {"math.h", "stdint.h", HEADER}, includes
    obj = done.folder / "ekf.o"
    run = subprocess.run([*STRICT, SOURCE, "-o", str(obj)], cwd=done.folder, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    symbols = subprocess.run(["nm", str(obj)], capture_output=True, text=True, check=True).stdout.split()
    assert not {"malloc", "calloc", "realloc", "free"} & set(symbols)
    kinds = [
        ln.split()[-2] for ln in subprocess.run(["nm", str(obj)], capture_output=True, text=True).stdout.splitlines()
    ]
    assert not set(kinds) & set("bBdDCG")  # no writable file-scope data
    header = (done.folder / HEADER).read_text()
    assert "#define APPELL_N_Y 9" in header and "#define APPELL_N_STATES 14" in header
    assert "y[0] gyro_x (rad/s)" in header and "y[3] accel_x (m/s^2)" in header and "y[8] enc_steer (rad)" in header
    assert "Sample rate: 500 Hz" in header and "delay 1 sample(s)" in header
    assert done.n_y == 9 and done.n_u == 3 and done.stateful


def _filter_pair(model, law, done, tmp_path: Path):
    """The C filter step (through a harness) and the numba ``_ekf_filter`` of the same loop."""
    (tmp_path / "h.c").write_text(HARNESS)
    for name in (HEADER, SOURCE):
        shutil.copy(done.folder / name, tmp_path / name)
    lib_path = tmp_path / "h.so"
    flags = ["-std=c99", "-O2", "-fPIC", "-shared", "-ffp-contract=off"]
    subprocess.run(["gcc", *flags, "-o", str(lib_path), str(tmp_path / "h.c"), "-lm"], check=True, cwd=tmp_path)
    lib = ctypes.CDLL(str(lib_path))
    lib.h_state_size.restype = ctypes.c_int64
    lib.h_set.argtypes = [ctypes.c_void_p] * 4
    lib.h_filter.argtypes = [ctypes.c_void_p, ctypes.c_int64] + [ctypes.c_void_p] * 5
    lib.h_filter.restype = ctypes.c_double
    readings = simulated_readings(model, law)
    return lib, readings


def test_the_c_filter_step_equals_the_numba_filter_step_on_random_inputs(loop, tmp_path):
    model, x0, law, done = loop
    lib, readings = _filter_pair(model, law, done, tmp_path)
    bound = law.bind(model)
    ekf = bound.estimator
    sensors = ekf.bound_sensors(model)
    n, nb, ny, nc = model.n_states, sensors.n_bias, len(sensors.names), len(sensors.constants())
    nf = len(ekf.filter_states(model))
    nz, nx = nf + nb, n + nb
    off, _ = block_offsets(nc, ny, nb, nz, nx)
    rng = np.random.default_rng(2026)
    state = ctypes.create_string_buffer(int(lib.h_state_size()))
    worst = 0.0
    for trial in range(300):
        x = np.array(x0, dtype=float) + rng.normal(0.0, 0.1, n)
        z = np.concatenate([x + rng.normal(0.0, 0.01, n), rng.normal(0.0, 1e-3, nb)])
        L = rng.normal(0.0, 0.03, (nz, nz))
        P = L @ L.T + np.diag(rng.uniform(1e-6, 1e-3, nz))
        u = rng.normal(0.0, 2.0, model.n_inputs)
        k = 0 if trial % 10 == 0 else int(rng.integers(1, 10_000))
        y = readings.fresh().read(0.0, 0, x, u)  # realistic readings (noise, quantization) of a nearby state
        g = readings.block.copy()
        g[off["z"] : off["z"] + nx] = z
        g[off["P"] : off["P"] + nz * nz] = P.ravel()
        xs_py = np.zeros(n)
        nis_py = readings.module._ekf_filter(0.0, k, y, readings.p, g, 0, u, xs_py, x)
        xs_c, z_c, P_c = np.zeros(n), np.zeros(nx), np.zeros(nz * nz)
        lib.h_set(state, z.ctypes.data, P.ctypes.data, x.ctypes.data)
        nis_c = lib.h_filter(state, k, y.ctypes.data, u.ctypes.data, xs_c.ctypes.data, z_c.ctypes.data, P_c.ctypes.data)
        pairs = [
            (xs_c, xs_py),
            (z_c, g[off["z"] : off["z"] + nx]),
            (P_c, g[off["P"] : off["P"] + nz * nz]),
            (np.array([nis_c]), np.array([nis_py])),
        ]
        for c_val, py_val in pairs:
            err = np.abs(c_val - py_val) / np.maximum(1.0, np.abs(py_val))
            worst = max(worst, float(err.max()))
    assert worst <= 1e-12, worst


def test_software_in_the_loop_of_the_ekf_loop_matches_the_compiled_run(loop):
    model, x0, law, done = loop
    c = load_c(done.folder, readings=simulated_readings(model, law))
    t_final = 1.5
    ref = simulate(model, x0, t_final, 1e-3, controller=law, method="rk4")
    sil = simulate(model, x0, t_final, 1e-3, controller=c, method="rk4")
    names = list(model.state_names) + list(model.input_names)
    X_ref = np.column_stack([np.asarray(ref[s]) for s in names])
    X_sil = np.column_stack([np.asarray(sil[s]) for s in names])
    assert X_ref.shape == X_sil.shape == (1501, len(names))
    np.testing.assert_allclose(X_sil, X_ref, rtol=0.0, atol=1e-9)
    assert np.abs(X_ref[:, model.state_names.index("theta")]).max() > 0.1  # a real run: it leans and recovers
    # a second run of the same controller starts afresh (the sensors' seed, the filter, the loop)
    again = simulate(model, x0, 0.2, 1e-3, controller=c, method="rk4")
    np.testing.assert_array_equal(np.asarray(again["theta"]), np.asarray(sil["theta"])[:201])


def _sil_and_twin(loop, t_final):
    from appell.export import python_twin

    model, x0, law, done = loop
    c = load_c(done.folder, readings=simulated_readings(model, law))
    twin = simulate(model, x0, t_final, 1e-3, controller=python_twin(model, law), method="rk4")
    sil = simulate(model, x0, t_final, 1e-3, controller=c, method="rk4")
    return model, twin, sil


def test_the_ekf_loop_in_c_equals_its_ieee_twin_step_for_step(loop):
    """The C and the compiled law rounded as the C (the twin), on the same loop: the same run, to the bit."""
    _, twin, sil = _sil_and_twin(loop, 2.0)
    assert twin.status == sil.status == "finished"
    np.testing.assert_array_equal(sil.x, twin.x)
    np.testing.assert_array_equal(sil.u, twin.u)


@pytest.mark.slow
def test_software_in_the_loop_of_table3_set2_with_the_ekf_matches_the_python_run_over_20_s(loop):
    """Issue #26: the EKF + PD loop in C against the Python run (its IEEE twin) over Table 3 set 2."""
    model, twin, sil = _sil_and_twin(loop, 20.0)
    assert twin.status == sil.status == "finished"
    assert np.abs(sil.x - twin.x).max() <= 1e-9
    assert np.abs(sil.u - twin.u).max() <= 1e-9
    theta = np.abs(sil.x[:, model.state_names.index("theta")])
    assert theta[-1] < np.radians(0.5) < theta.max()  # leans from set 2's start and recovers


def test_an_estimator_export_needs_the_readings_and_a_state_export_refuses_them(loop, tmp_path):
    model, _, law, done = loop
    with pytest.raises(InvalidInputError, match="has an estimator: it reads the sensors") as info:
        load_c(done.folder)
    assert "\n" not in str(info.value)
    from appell.control import PD

    plain = export_c(model, PD(), out=tmp_path / "pd")
    with pytest.raises(InvalidInputError, match="has no estimator"):
        load_c(plain.folder, readings=simulated_readings(model, law))
    with pytest.raises(InvalidInputError, match="has no estimator: its C reads the state"):
        simulated_readings(model, PD())
    assert isinstance(simulated_readings(model, law), SimulatedReadings)
    c = load_c(done.folder, readings=simulated_readings(model, law)).bind(model)
    with pytest.raises(InvalidInputError, match="has no value at a state alone"):
        c(np.zeros(model.n_states))


def test_export_c_with_estimator_samples_the_law_at_the_ekf_rate(loop, tmp_path):
    model, x0, law, _ = loop
    bound = law.bind(model)
    from appell.control.sampled import Sampled

    plain = Sampled(bound.inner, bound.rate_hz, bound.delay_samples)
    a = export_c(model, plain, estimator=bound.estimator, out=tmp_path / "a", x0=x0)
    b = export_c(model, law, out=tmp_path / "b", x0=x0)
    assert (a.folder / SOURCE).read_text() == (b.folder / SOURCE).read_text()
    with pytest.raises(InvalidInputError, match="already has an estimator"):
        export_c(model, law, estimator=bound.estimator, out=tmp_path / "c")


def test_estimate_is_measure_then_filter_bit_for_bit(loop):
    """The seam the export stands on: ``estimate`` = ``_ekf_measure`` (truth -> y) then ``_ekf_filter``."""
    model, x0, law, _ = loop
    sensors = simulated_readings(model, law)
    mod, p, block = sensors.module, sensors.p, sensors.block
    n_log = sensors.n_y + 1
    rng = np.random.default_rng(7)
    xs_seq = [np.array(x0, dtype=float) + rng.normal(0.0, 0.05, model.n_states) for _ in range(40)]
    us = [rng.normal(0.0, 1.0, model.n_inputs) for _ in range(40)]
    ekf = law.bind(model).estimator
    bound = ekf.bound_sensors(model)
    nb, ny, nf = bound.n_bias, len(bound.names), len(ekf.filter_states(model))
    _, nw = workspace_length(model.n_states, len(type(model).sigma_names), nb, ny, len(bound.constants()), nf)
    memory = len(block) - nw  # the settings and the memory (the workspace, the last entry, is scratch)
    g1 = np.concatenate([block, np.zeros(n_log)])
    one = []
    for k, (x, u) in enumerate(zip(xs_seq, us)):
        xs = np.zeros(model.n_states)
        mod.estimate(k / 500.0, k, x, p, g1, 0, u, xs, len(block))
        one.append((xs, g1.copy()))
    g2 = block.copy()
    for k, (x, u) in enumerate(zip(xs_seq, us)):
        ym, xs = np.zeros(sensors.n_y), np.zeros(model.n_states)
        mod._ekf_measure(k / 500.0, k, x, p, g2, 0, u, ym)
        nis = mod._ekf_filter(k / 500.0, k, ym, p, g2, 0, u, xs, xs_seq[0])
        xs1, g1k = one[k]
        np.testing.assert_array_equal(xs, xs1)
        np.testing.assert_array_equal(g2[:memory], g1k[:memory])
        np.testing.assert_array_equal(ym, g1k[len(block) : len(block) + sensors.n_y])
        assert nis == g1k[-1] and nis > 0.0
