"""Ctrl-C stops a Dask command at once, keeps the finished chunks, and a rerun resumes them.

Issue #22 item 8: ``appell study lane-change --grid 100`` ran on to completion after a
SIGINT, and a Ctrl-C made every worker process print a ``KeyboardInterrupt`` traceback while
its nanny restarted it. Each test sends SIGINT to the command's whole process group (as a
terminal's Ctrl-C does) once its first chunk file is written; before the fix the workers'
tracebacks reached stderr and closing the cluster waited seconds for the chunks in flight.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[2] / "src"

# SIGINT as a terminal leaves it: a test process may have inherited it ignored (SIG_IGN
# survives exec, and then no Python child sees Ctrl-C), so the child installs Python's own
# handler first. Not a preexec_fn: forking a process that has imported JAX warns.
LAUNCHER = (
    "import runpy, signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
    "sys.argv = ['appell'] + sys.argv[1:]; runpy.run_module('appell.cli', run_name='__main__')"
)

#: A hang guard, not a timing: the command must be gone this long after SIGINT.
EXIT_WITHIN_S = 15.0

COMMANDS = {
    # 200 tasks of 50 lane changes: minutes of work on one worker
    "lane-change": (["study", "lane-change", "--grid", "100"], "chunks", "*.json"),
    # 2,260 chunks of 50 closed-loop runs
    "sweep": (["sweep", "basin-theta-psi", "--chunk-size", "50"], "runs", "chunk-*.parquet"),
}


def _chunk_files(folder: Path, pattern: str) -> dict[str, int]:
    return {p.name: p.stat().st_mtime_ns for p in folder.glob(pattern)} if folder.is_dir() else {}


def _interrupt_after_new_chunk(args: list[str], folder: Path, pattern: str, tmp_path: Path, tag: str):
    """Start the command, SIGINT its process group once a chunk not in ``folder`` before is written."""
    before = set(_chunk_files(folder, pattern))
    env = dict(os.environ, PYTHONPATH=str(SRC))
    stderr_path = tmp_path / f"stderr-{tag}.txt"
    with stderr_path.open("w") as err:
        # its own session: the SIGINT below reaches it and its workers, not pytest
        proc = subprocess.Popen(
            [sys.executable, "-c", LAUNCHER, *args],
            env=env, stdout=subprocess.DEVNULL, stderr=err, start_new_session=True,
        )  # fmt: skip
        try:
            deadline = time.monotonic() + 600
            while not set(_chunk_files(folder, pattern)) - before:
                assert proc.poll() is None, f"ended before its first chunk: {stderr_path.read_text()[-2000:]}"
                assert time.monotonic() < deadline, "no chunk written in 600 s"
                time.sleep(0.05)
            os.killpg(proc.pid, signal.SIGINT)
            try:
                proc.wait(timeout=EXIT_WITHIN_S)
            except subprocess.TimeoutExpired:
                raise AssertionError(
                    f"no exit {EXIT_WITHIN_S} s after SIGINT; stderr: {stderr_path.read_text()[-2000:]}"
                ) from None
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
                proc.wait()
    return proc.returncode, stderr_path.read_text()


@pytest.mark.slow
@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_sigint_stops_keeps_the_chunks_and_a_rerun_resumes(command, tmp_path):
    args, sub, pattern = COMMANDS[command]
    out = tmp_path / "out"
    argv = [*args, "--out", str(out), "--workers", "1", "--no-progress"]
    folder = out / sub

    rc, err = _interrupt_after_new_chunk(argv, folder, pattern, tmp_path, "first")
    assert rc == 130, err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("interrupted: ") and "run again to resume" in lines[0], err
    kept = _chunk_files(folder, pattern)
    assert kept, "the finished chunks were not kept"
    if command == "sweep":
        assert lines[0].startswith(f"interrupted: {len(kept)} of "), err

    # the rerun skips the kept chunks (their files untouched) and computes others
    rc, err = _interrupt_after_new_chunk(argv, folder, pattern, tmp_path, "rerun")
    assert rc == 130, err
    assert "Traceback" not in err, err
    now = _chunk_files(folder, pattern)
    assert {name: now.get(name) for name in kept} == kept, "a kept chunk was recomputed"
    assert set(now) - set(kept), "the rerun computed nothing new"
