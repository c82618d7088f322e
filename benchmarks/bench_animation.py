"""Benchmark: GIF export time and HTML size of a 20 s unicycle run.

The issue's budgets: a 20 s run exported as a GIF at 20 fps in < 60 s (2-core machine), and
the offline HTML viewer at 60 fps under 20 MB. The run is the paper's closed-loop test
(eq. 73 initial condition, v* = 5 m/s, PD gains of eq. 72), simulated with RK4 at dt = 1 ms.

Usage::

    PYTHONPATH=src python3 benchmarks/bench_animation.py [--out benchmarks/results/animation.json]

Results (JSON) are written to ``benchmarks/results/animation.json`` by default.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

GIF_BUDGET_S = 60.0
HTML_BUDGET_BYTES = 20_000_000


def run(out: Path, t_final: float = 20.0, gif_fps: float = 20.0, html_fps: float = 60.0) -> dict:
    """Simulate, export, time; write and return the results.

    Parameters
    ----------
    out : Path
        JSON file for the results (its folder is created).
    t_final : float
        Simulated duration (s).
    gif_fps, html_fps : float
        Frame rates of the GIF and of the HTML viewer.

    Returns
    -------
    dict
        The results written to ``out``.
    """
    import matplotlib
    import numpy as np
    import PIL
    from PIL import Image

    from appell.control import PD
    from appell.models.unicycle import Unicycle
    from appell.simulate import simulate
    from appell.viz import write_html, write_video

    model = Unicycle()
    t0 = time.perf_counter()
    sol = simulate(model, model.initial_state(5.0, 0.14, 0.14, 0.14), t_final, 1e-3, controller=PD())
    t_sim = time.perf_counter() - t0

    with tempfile.TemporaryDirectory() as tmp:
        gif = Path(tmp) / "run.gif"
        t0 = time.perf_counter()
        write_video(sol, gif, fps=gif_fps)
        t_gif = time.perf_counter() - t0
        with Image.open(gif) as im:
            gif_frames = im.n_frames
            gif_size = list(im.size)
        gif_bytes = gif.stat().st_size

        html = Path(tmp) / "run.html"
        t0 = time.perf_counter()
        write_html(sol, html, fps=html_fps)
        t_html = time.perf_counter() - t0
        html_bytes = html.stat().st_size

    results: dict[str, Any] = {
        "benchmark": "animation",
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": {
            "platform": platform.platform(),
            "python": platform.python_version(),
            "cpu_count": os.cpu_count(),
            "numpy": np.__version__,
            "matplotlib": matplotlib.__version__,
            "pillow": PIL.__version__,
        },
        "run": {"t_final_s": t_final, "status": sol.status, "samples": len(sol.t), "simulate_s": round(t_sim, 3)},
        "gif": {
            "fps": gif_fps,
            "frames": gif_frames,
            "size_px": gif_size,
            "seconds": round(t_gif, 3),
            "ms_per_frame": round(1000 * t_gif / gif_frames, 2),
            "bytes": gif_bytes,
            "budget_s": GIF_BUDGET_S,
            "within_budget": t_gif < GIF_BUDGET_S,
        },
        "html": {
            "fps": html_fps,
            "seconds": round(t_html, 3),
            "bytes": html_bytes,
            "megabytes": round(html_bytes / 1e6, 3),
            "budget_bytes": HTML_BUDGET_BYTES,
            "within_budget": html_bytes < HTML_BUDGET_BYTES,
        },
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n", encoding="utf-8")
    return results


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns 0 when both budgets are met."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "animation.json")
    args = parser.parse_args(argv)
    res = run(args.out)
    print(json.dumps({"gif": res["gif"], "html": res["html"]}, indent=2))
    print(f"written to {args.out}")
    return 0 if res["gif"]["within_budget"] and res["html"]["within_budget"] else 1


if __name__ == "__main__":
    sys.exit(main())
