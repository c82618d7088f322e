"""Issue #26: an NMPC exports its generated interval functions (the QP solve stays on the host)."""

from __future__ import annotations

import shutil
import subprocess

import numpy as np
import pytest

from appell.cli import main
from appell.control.nmpc import NMPC, _interval_jacobians
from appell.export import export_c
from appell.export.nmpc import INTERVALS_HEADER, INTERVALS_SOURCE, ExportedIntervals
from appell.models.unicycle import Unicycle

pytestmark = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")

_SCENARIO = """[model]
name = "unicycle"
[operating_point]
speed = 5.0
[controller]
type = "nmpc"
horizon_s = 1.0
intervals = 50
rate_hz = 50.0
[limits]
torque_Nm = 5.0
"""


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    model = Unicycle()
    nmpc = NMPC(model, horizon_s=1.0, intervals=50, rate_hz=50.0, limits={"torque": 5.0})
    done = export_c(model, nmpc, out=tmp_path_factory.mktemp("nmpc"))
    return model, nmpc.bind(model), done


def test_an_nmpc_exports_its_interval_functions_as_c_without_allocation(exported):
    _, bound, done = exported
    assert isinstance(done, ExportedIntervals)
    assert done.states == tuple(bound._d_kept)
    text = done.source.read_text()
    assert "x_next" in done.header.read_text() or "nmpc_fj" in done.header.read_text()
    assert "QP solve" in text and "sigma1" in text  # the header comment: what is and is not exported
    cc = shutil.which("gcc") or shutil.which("cc")
    obj = done.folder / "intervals.o"
    run = subprocess.run([cc, "-std=c99", "-Wall", "-c", INTERVALS_SOURCE, "-o", str(obj)], cwd=done.folder,
                         capture_output=True, text=True)  # fmt: skip
    assert run.returncode == 0, run.stderr
    symbols = subprocess.run(["nm", str(obj)], capture_output=True, text=True, check=True).stdout
    for name in ("malloc", "calloc", "realloc", "free"):
        assert f" U {name}\n" not in symbols


def test_the_exported_intervals_are_the_controllers_own_to_round_off(exported):
    import casadi as ca

    model, bound, done = exported
    cc = shutil.which("gcc") or shutil.which("cc")
    lib = done.folder / "intervals.so"
    subprocess.run([cc, "-std=c99", "-O1", "-fPIC", "-shared", INTERVALS_SOURCE, "-o", str(lib), "-lm"],
                   cwd=done.folder, check=True)  # fmt: skip
    c_fj = ca.external("nmpc_fj", str(lib))
    fj = _interval_jacobians(model, bound._d_keep, bound._d_xfill, bound._d_h, bound.substeps, False)
    rng = np.random.default_rng(26)
    worst = 0.0
    for _ in range(50):
        x = bound._d_xref + rng.normal(scale=0.1, size=len(bound._d_keep))
        u = rng.normal(scale=2.0, size=model.n_inputs)
        for a, b in zip(c_fj(x, u, model.p), fj(x, u, model.p), strict=True):
            a, b = np.asarray(a), np.asarray(b)
            worst = max(worst, float(np.max(np.abs(a - b) / np.maximum(1.0, np.abs(b)))))
    assert worst <= 1e-12, worst


def test_appell_export_c_of_an_nmpc_scenario_says_what_it_wrote(tmp_path, capsys):
    scenario = tmp_path / "nmpc.toml"
    scenario.write_text(_SCENARIO)
    out = tmp_path / "board"
    try:
        main(["export", "c", str(scenario), "--out", str(out)])
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    io = capsys.readouterr()
    assert code == 0, io.err
    assert (out / INTERVALS_SOURCE).is_file() and (out / INTERVALS_HEADER).is_file()
    assert "the QP solve is not exported" in io.out
