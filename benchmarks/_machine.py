"""What the benchmarks record about the machine they ran on (shared by the bench_* scripts)."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from pathlib import Path
from typing import Any

__all__ = ["RESULTS", "ROOT", "SRC", "cpu_name", "machine_info"]

#: The repository, its ``src`` (put on ``sys.path`` so that a script runs without installing
#: appell) and the folder the benchmarks write their results to.
ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
RESULTS = ROOT / "benchmarks" / "results"
if str(SRC) not in sys.path:
    sys.path.insert(0, str(SRC))


def cpu_name() -> str:
    """The CPU's model name from ``/proc/cpuinfo``, else what :mod:`platform` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_info(root: Path) -> dict[str, Any]:
    """Platform, Python version, usable cores and the git commit of the checkout at ``root``."""
    return {
        "machine": platform.platform(),
        "python": sys.version.split()[0],
        "cores": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        "commit": subprocess.run(
            ["git", "rev-parse", "HEAD"], capture_output=True, text=True, cwd=root, check=False
        ).stdout.strip(),
    }
