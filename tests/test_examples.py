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
