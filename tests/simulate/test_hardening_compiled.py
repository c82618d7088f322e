"""Issue 16 inside simulate/: private jit fallback, damaged numba caches, Ctrl-C, budgets, divergence.

Each test fails on the code before the fix: the fallback directory was used and imported
whoever owned it; a truncated numba index broke every later run; a compiled run ignored
SIGINT; a state that blew up was reported as a fall; rtol = 1e-300 was accepted.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest

from appell.errors import CacheError, InvalidInputError
from appell.models.rolling_disc import RollingDisc
from appell.simulate import simulate, simulate_batch
from appell.simulate.jit import module as jit

SRC = Path(__file__).resolve().parents[2] / "src"


@pytest.fixture
def unwritable_cache(tmp_path, monkeypatch):
    """A cache directory that cannot be created (a path below a regular file), as root too."""
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    monkeypatch.setenv("APPELL_CACHE_DIR", str(blocker / "cache"))
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    jit.clear_memory_cache()
    yield tmp_path / "tmp"
    jit.clear_memory_cache()


def test_planted_module_in_the_fallback_directory_is_never_imported(unwritable_cache):
    """Another user creates appell-jit-<uid> first and plants a module with a valid header."""
    model = RollingDisc()
    fallback = unwritable_cache / f"appell-jit-{os.getuid()}"
    fallback.mkdir(mode=0o777)
    os.chmod(fallback, 0o777)  # open to everyone, as an attacker's directory would be
    marker = unwritable_cache / "pwned"
    key = jit.module_key(model)
    body = f"open({str(marker)!r}, 'w').write('ran')\n"
    import hashlib
    import json

    header = json.dumps({"format": 1, "key": key, "sha256": hashlib.sha256(body.encode()).hexdigest(), "model": "x"})
    (fallback / jit.module_path(model).name).write_text("# appell-jit " + header + "\n" + body)
    with pytest.raises(CacheError, match="open to other users"):
        simulate(model, model.initial_state(speed=2.0, theta=0.05), 0.01, 1e-3, method="rk4-compiled")
    assert not marker.exists()
    # owned by another user (root can create one): refused as well
    if os.getuid() == 0:
        os.chmod(fallback, 0o700)
        os.chown(fallback, 65534, 65534)
        with pytest.raises(CacheError, match="belongs to user id 65534"):
            jit.private_fallback_dir()
        assert not marker.exists()


def test_private_fallback_directory_is_created_0700_and_used(unwritable_cache):
    model = RollingDisc()
    sol = simulate(model, model.initial_state(speed=2.0, theta=0.05), 0.01, 1e-3, method="rk4-compiled")
    assert sol.status == "finished" and sol.meta["backend"] == "compiled"
    d = unwritable_cache / f"appell-jit-{os.getuid()}"
    assert d.is_dir() and (d.stat().st_mode & 0o777) == 0o700
    assert any(p.suffix == ".py" for p in d.iterdir())


@pytest.mark.slow
def test_a_damaged_numba_cache_is_purged_and_rebuilt_once(tmp_path, caplog):
    """Truncating the numba index of a compiled module heals itself on the next process."""
    # numba's tier (a single run's loop goes to C, which writes no numba cache)
    env = dict(os.environ, APPELL_CACHE_DIR=str(tmp_path / "cache"), PYTHONPATH=str(SRC), APPELL_C_TIER="0")
    env.pop("NUMBA_CACHE_DIR", None)  # numba's cache beside the generated modules, where appell heals it
    script = (
        "from appell.models.rolling_disc import RollingDisc\n"
        "from appell.simulate import simulate\n"
        "m = RollingDisc()\n"
        "s = simulate(m, m.initial_state(speed=2.0, theta=0.05), 0.05, 1e-3, method='rk4-compiled')\n"
        "print(s.status, float(s.x[-1, 3]))\n"
    )
    first = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=600)
    assert first.returncode == 0, first.stderr
    caches = list((tmp_path / "cache" / "jit").rglob("*.nbi")) + list((tmp_path / "cache" / "jit").rglob("*.nbc"))
    assert caches, "numba wrote no cache files"
    for p in caches:
        data = p.read_bytes()
        p.write_bytes(data[: max(1, len(data) // 3)])  # truncated
    second = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=600)
    assert second.returncode == 0, second.stderr
    assert second.stdout == first.stdout  # the same run, recomputed
    assert "Traceback" not in second.stderr
    third = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=600)
    assert third.returncode == 0 and third.stdout == first.stdout and "damaged" not in third.stderr


def _wait_for_the_run(proc: subprocess.Popen, stage_parent: Path, timeout: float = 120.0) -> None:
    """Wait until the run is in its kernel, not in imports (a fixed sleep is not enough on a
    loaded machine): the CLI creates its staging folder just before the run, then 2 s more."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        if list(stage_parent.glob(".out-*")):
            time.sleep(2.0)  # model and kernels load from the caches warmed above
            return
        time.sleep(0.05)
    raise AssertionError("the run did not create its staging folder")


@pytest.mark.slow
def test_sigint_stops_a_compiled_run_within_a_second(tmp_path):
    """Ctrl-C during a long compiled run: exit within 1 s, no staging folder, nothing written."""
    scenario = tmp_path / "long.toml"
    scenario.write_text(
        '[model]\nname = "rolling_disc"\n[operating_point]\nspeed = 2.0\n[initial]\ntheta_deg = 3.0\n'
        '[controller]\ntype = "none"\n[solver]\nmethod = "rk4"\ndt = 1e-4\nt_final = 20000.0\nsave_every = 100000\n'
        '[output]\nname = "long"\ncsv = false\nnpz = false\nfigures = false\n'
    )
    out = tmp_path / "out"
    # its own cache: no lock or file shared with tests compiling in other processes
    env = dict(os.environ, PYTHONPATH=str(SRC), APPELL_CACHE_DIR=str(tmp_path / "cache"))
    env.pop("NUMBA_CACHE_DIR", None)
    # warm the kernels first so that the interrupt lands in the integration, not in numba's compiler
    warm = tmp_path / "warm.toml"
    warm.write_text(scenario.read_text().replace("t_final = 20000.0", "t_final = 0.01"))
    subprocess.run([sys.executable, "-m", "appell.cli", "simulate", str(warm), "--out", str(tmp_path / "w")],
                   env=env, capture_output=True, timeout=600, check=True)  # fmt: skip
    err = (tmp_path / "stderr.txt").open("w")
    # SIGINT as a terminal leaves it: a test process may have inherited it ignored (SIG_IGN
    # survives exec, and then no Python child sees Ctrl-C), so the child installs Python's
    # own handler first. Not a preexec_fn: forking a process that has imported JAX warns.
    launcher = (
        "import runpy, signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
        "sys.argv = ['appell'] + sys.argv[1:]; runpy.run_module('appell.cli', run_name='__main__')"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", launcher, "simulate", str(scenario), "--out", str(out)],
        env=env, stdout=subprocess.DEVNULL, stderr=err,
    )  # fmt: skip
    try:
        _wait_for_the_run(proc, tmp_path)
        assert proc.poll() is None, "the long run ended before the interrupt"
        sent = time.monotonic()
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=5)
        except subprocess.TimeoutExpired:
            raise AssertionError(
                "no exit 5 s after SIGINT; stderr: " + (tmp_path / "stderr.txt").read_text()[-2000:]
            ) from None
        elapsed = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        err.close()
    assert elapsed < 1.0, elapsed
    assert proc.returncode in (1, 130), proc.returncode
    assert not out.exists() or not any(out.iterdir())
    assert not list(tmp_path.glob(".out-*"))


def test_a_state_that_blew_up_is_non_finite_not_fell():
    """Huge gains make RK4 blow up: the run ends non-finite (diverged), not 'fell'."""
    disc = RollingDisc()
    x0 = disc.initial_state(speed=2.0, theta=0.05)
    # a huge step on a fast lean oscillation: RK4 is unstable and the state explodes
    for method in ("rk4", "rk4-python"):
        sol = simulate(disc, x0, 200.0, 0.5, method=method)
        assert sol.status == "non-finite", (method, sol.status, sol.message)
        assert "diverged" in sol.message or "non-finite" in sol.message
    batch = simulate_batch(disc, np.stack([x0, disc.initial_state(speed=0.1, theta=0.1)]), 200.0, 0.5)
    assert batch.status[0] == "non-finite"


def test_tolerances_below_machine_precision_are_refused(unicycle):
    x0 = unicycle.initial_state(5.0, 0.01)
    with pytest.raises(InvalidInputError, match="rtol=1e-300 is below"):
        simulate(unicycle, x0, 0.1, 1e-3, method="dop853", rtol=1e-300)
    assert simulate(unicycle, x0, 0.01, 1e-3, method="dop853", rtol=1e-13).status == "finished"


def test_damaged_solution_files_give_one_error(tmp_path):
    from appell.simulate import Solution

    disc = RollingDisc()
    sol = simulate(disc, disc.initial_state(speed=2.0, theta=0.05), 0.01, 1e-3)
    good = sol.to_npz(tmp_path / "run.npz")
    data = good.read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    (tmp_path / "bin.csv").write_bytes(bytes(range(256)) * 4)
    for name in ("cut.npz", "bin.csv"):
        with pytest.raises(InvalidInputError):
            Solution.load(tmp_path / name)
    with pytest.raises(InvalidInputError, match="not a file"):
        Solution.load(tmp_path)
    assert Solution.load(good).status == "finished"


def test_run_length_is_bounded(unicycle):
    """t_final = 1e9 s at dt = 1e-3 s (1e12 steps) is refused up front, also with save='final'."""
    x0 = unicycle.initial_state(5.0, 0.01)
    for call in (
        lambda: simulate_batch(unicycle, x0[None], 1e9, 1e-3, save="final"),
        lambda: simulate(unicycle, x0, 1e9, 1e-3, save_every=10**9),
    ):
        with pytest.raises(InvalidInputError, match="more than 1e\\+10 per run"):
            call()
