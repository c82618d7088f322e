"""The example scripts run top to bottom (short durations) and print the paper's numbers."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _run(name: str, *args: str) -> str:
    proc = subprocess.run(
        [sys.executable, str(EXAMPLES / name), *args], capture_output=True, text=True, timeout=600, check=False
    )
    assert proc.returncode == 0, proc.stderr
    return proc.stdout


@pytest.mark.slow
def test_derive_and_analyze_example():
    out = _run("01_derive_and_analyze.py")
    assert "7.2494" in out and "14.5776" in out and "1.509 m/s" in out and "1.341 m/s" in out
    assert "non-minimum phase = True" in out


@pytest.mark.slow
def test_control_and_simulate_example(tmp_path):
    out = _run("02_control_and_simulate.py", "--out", str(tmp_path), "--t-final", "5")
    for value in ("-405.18", "-119.97", "-13.09", "-0.93", "-0.57", "-0.35"):
        assert value in out
    assert out.count(": finished") == 2
    assert (tmp_path / "compare_gains.png").exists()


def test_custom_model_example():
    out = _run("03_custom_model.py")
    assert "det of the kinematic system: -cos(theta(t))" in out
    assert "-> unstable" in out and "-> stable" in out and "0.9905 m/s" in out


@pytest.mark.slow
def test_chaplygin_sleigh_example(tmp_path):
    """A model defined in a script runs through every layer, with its known behaviour."""
    out = _run("04_chaplygin_sleigh.py", "--out", str(tmp_path))
    # both compiled solvers: the yaw rate decays, the speed tends to sqrt(v0^2 + k^2 omega0^2) = 0.9 m/s
    for method in ("rk4", "dop853"):
        line = next(ln for ln in out.splitlines() if ln.startswith(f"{method}: finished (compiled)"))
        omega = float(line.split("omega(10 s) = ")[1].split(" rad/s")[0])
        drift = float(line.split("max relative energy drift ")[1])
        assert abs(omega) < 1e-6 and drift < 1e-9, line
        slip = next(ln for ln in out.splitlines() if ln.startswith(f"{method}: angle between"))
        assert abs(float(slip.split("-> ")[1].split(" rad")[0])) < 1e-6  # the velocity aligns with the blade
        assert f"{method}: final speed 0.900000 m/s vs sqrt(v0^2 + k^2 omega0^2) = 0.900000 m/s" in out
    assert "batch of 7: statuses {'finished': 7" in out
    # linearization: the (v, omega) block has the eigenvalue -m a v / (I_G + m a^2) = -2.1429 at v = 1 m/s
    assert "[-2.14285714  0.        ]" in out
    # the sweep over a on the local Dask cluster: every run finished, the yaw rate decayed
    rows = [ln.split() for ln in out.split("sweep over a (local Dask cluster):")[1].splitlines()[2:6]]
    assert [r[1] for r in rows] == ["finished"] * 4 and all(float(r[2]) < 0.05 for r in rows)
    page = tmp_path / "sleigh.html"
    assert page.exists() and "sleigh" in page.read_text()
