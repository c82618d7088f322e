"""The report section "Maneuvering" (issue #13): the shipped path scenarios, their metrics and figure."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["SCENARIOS", "maneuvering_section", "trajectory_figure"]

#: Shipped path scenarios the section runs.
SCENARIOS = ("lane-change", "figure-eight", "clothoid-entry", "delivery")


def trajectory_figure(runs: list[tuple[str, Any, Any, Any, Any]]) -> Any:
    """Contact traces (from the saved states, eq. 8) over the reference paths, cones marked.

    Parameters
    ----------
    runs : list of (name, model, solution, path, route or None)
    """
    from appell.motion.trim import contact_point
    from appell.viz.figures import pyplot

    plt = pyplot()
    fig, axes = plt.subplots(1, len(runs), figsize=(4.2 * len(runs), 4.0), constrained_layout=True, squeeze=False)
    for ax, (name, model, sol, path, rt) in zip(axes[0], runs):
        _, px, py = path.sample(0.05)
        ax.plot(px, py, "--", color="#2a7ab0", lw=1.0, label="reference")
        xp, yp = contact_point(model, np.asarray(sol.x))
        ax.plot(xp, yp, color="#d62728", lw=1.0, label="contact point")
        if rt is not None and rt.gates:
            c = rt.cones
            ax.plot(c[:, 0], c[:, 1], "^", color="#ff7f0e", ms=5, label="cones")
        ax.set_title(f"{name}: {sol.status}", fontsize=9)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.grid(True, alpha=0.3)
    axes[0][0].legend(fontsize=8)
    return fig


def maneuvering_section(out: Path, progress: Any = None, *, animations: bool = True) -> Any:
    """Run the shipped path scenarios, write their figure (and the lane change's animation).

    Parameters
    ----------
    out : Path
        Folder of the report: the figure and the animation are written there.
    progress : appell.report.ReportProgress, optional
        Progress of the report (one step per run).
    animations : bool, optional
        Write and embed the lane change's 3D animation.

    Returns
    -------
    appell.report.Section
        Id ``maneuvering``: a metrics table per run (status, cross-track, heading and speed
        errors, peak torques, saturation, peak flywheel speeds, lateral accelerations, gates, closure)
        and the figure.
    """
    from appell.maneuver.routes import route_decorations
    from appell.report import Section, embed_image, html_table
    from appell.scenario import load_scenario
    from appell.viz.figures import save_figure

    out = Path(out)
    rows = []
    runs = []
    files: list[Path] = []
    for name in SCENARIOS:
        if progress is not None:
            progress.describe(f"path following: {name}")
        sc = load_scenario(name)
        model, _, _ = sc.build()
        sol = sc.run()
        path, _, rt = sc.reference()
        pm = sol.meta["path_metrics"]
        act = sol.meta["actuators"]
        runs.append((name, model, sol, path, rt))
        gates = f"{sum(pm['gates_passed'])} of {len(pm['gates_passed'])}" if "gates_passed" in pm else ""
        closure = f"{pm['closure_error']:.3f}" if "closure_error" in pm else ""
        rows.append(
            [
                name,
                sol.status,
                f"{pm['max_cross_track']:.3f} / {pm['rms_cross_track']:.3f}",
                f"{pm['max_heading_error']:.3f}",
                f"{pm['max_speed_error']:.3f}",
                ", ".join(f"{v:.2f}" for v in pm["peak_torque"].values()),
                ", ".join(f"{100 * v:.1f}" for v in act["saturation_fraction"].values()),
                ", ".join(f"{v:.0f}" for v in act["peak_flywheel_rate"].values()),
                f"{pm['max_lateral_accel']:.2f} / {pm['max_path_lateral_accel']:.2f}",
                gates,
                closure,
            ]
        )
        if animations and name == "lane-change":
            from appell.viz.animation import write_html

            files.append(write_html(sol, out / "lane_change.html", decorations=route_decorations(path, rt)))
        if progress is not None:
            progress.advance()
    fig = trajectory_figure(runs)
    files += save_figure(fig, out / "maneuvering", svg=True)
    table = html_table(
        [
            "scenario",
            "status",
            "max / RMS e_y (m)",
            "max |e_psi| (rad)",
            "max speed error (m/s)",
            "peak torques (N m)",
            "at the limit (%)",
            "peak flywheel (rad/s)",
            "max lateral accel.: mass centre / path v^2 kappa (m/s^2)",
            "gates",
            "closure (m)",
        ],
        rows,
    )
    body = (
        "<p>The gain-scheduled LQR path follower (<code>appell.control.PathFollower</code>, issue #13): "
        "LQR on the reduced error model (lateral offset and heading of the contact point, the "
        "non-cyclic states of eq. 54) at the steady turns of a (speed, curvature) grid, feed-forward "
        "from the trims, compiled into the solver. Every motor is limited to 5 N m, the flywheels to "
        "300 rad/s. All numbers are computed from the saved trajectories. The lateral acceleration is "
        "that of the whole vehicle's mass centre (the component of its acceleration normal to its "
        "velocity: the lateral ground force over the total mass), beside the largest "
        "<i>v</i><sub>ref</sub><sup>2</sup> |&kappa;| the reference asks for; on the steady arcs the "
        "two agree, the peaks are the transients at curvature jumps.</p>"
        + table
        + embed_image(next(f for f in files if f.suffix == ".png"), "contact traces over the paths")
    )
    if animations and any(f.name == "lane_change.html" for f in files):
        body += '<p><a href="lane_change.html">3D animation of the lane change</a> (path and cones drawn)</p>'
    return Section("maneuvering", "Maneuvering", body, figures=tuple(files))
