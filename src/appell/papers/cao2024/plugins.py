"""The seed paper's linear analysis as printed by ``appell analyze`` and ``appell locus``.

For the unicycle (section 4.1, Appendices B–D): the open-loop eigenvalues labelled as the
pitch pair lambda_{1,2} and the tilt/yaw pair lambda_{3,4} (eqs. 62–66), the critical speed
(eq. 64; counted from the quartic when the flywheels spin), the controllability rank
(section 4.2) and, for PD gains, the six roots of p(lambda) of eq. 71. The root locus is that
of Figs. 3–5. Registered with :func:`appell.analysis.summary.register_analysis`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from appell.analysis import (
    RootLocus,
    closed_loop_eigenvalues,
    closed_loop_matrix,
    controllability,
    critical_speed,
    eigen_analysis,
    root_locus,
)
from appell.analysis.linear import MIXED_LABEL, MODE_MIX_THRESHOLD
from appell.analysis.summary import LinearSummary, register_analysis
from appell.models.base import Model
from appell.viz.figures import register_run_figures

__all__ = ["PaperLocus", "linear_summary", "run_figures", "speed_locus"]

MODEL = "unicycle"


def linear_summary(model: Model, controller: Any = None, **op: float) -> LinearSummary:
    """Eigenvalues and modes (eqs. 62–66), critical speed (eq. 64), controllability, p(lambda) (eq. 71).

    Parameters
    ----------
    model : Model
        The unicycle.
    controller : PD, optional
        PD law whose closed loop is summarised too (eq. 71).
    **op : float
        Operating-point keywords ``speed`` (m/s), ``omega_b``, ``omega_s`` (rad/s).
    """
    values = model.operating_point_values(**op)
    speed, omega_b, omega_s = values["speed"], values["omega_b"], values["omega_s"]
    ea = eigen_analysis(model, speed, omega_b, omega_s)
    vcr = critical_speed(model, omega_b, omega_s)
    A, B = model.linearize(speed=speed, omega_b=omega_b, omega_s=omega_s)
    ctr = controllability(A, B, model.state_names)
    closed: tuple[complex, ...] = ()
    if controller is not None:
        lam = closed_loop_eigenvalues(closed_loop_matrix(model, controller, speed, omega_b, omega_s), model)
        closed = tuple(complex(z) for z in lam)
    return LinearSummary(
        title=(
            f"Open-loop eigenvalues at v* = {speed:g} m/s, ω_b* = {omega_b:g}, ω_s* = {omega_s:g} rad/s "
            "(eqs. 62-66; 10 zero eigenvalues not listed)"
        ),
        eigenvalues=tuple((m.label, complex(m.eigenvalue)) for m in ea.modes),
        quantities=(
            ("critical speed v*_cr (tilt stabilizes above it, eq. 64)", float(vcr), "m/s"),
            ("controllability rank", float(ctr.rank), f"of {ctr.n_states}"),
        ),
        notes=(
            f"trace(A) = {ea.trace:.3e} 1/s; sum of nonzero eigenvalues = "
            f"{complex(sum(ea.nonzero_eigenvalues)).real:.3e} 1/s (Liouville, section 4.1)",
            *(
                (
                    f"{MIXED_LABEL}: the spinning flywheels mix the modes; pitch share |gamma| / "
                    f"(|gamma| + |theta|) of the eigenvector between {MODE_MIX_THRESHOLD:g} and "
                    f"{1 - MODE_MIX_THRESHOLD:g}",
                )
                if any(m.label == MIXED_LABEL for m in ea.modes)
                else ()
            ),
        ),
        closed_loop=closed,
    )


@dataclass
class PaperLocus:
    """Figs. 3–5 for ``appell locus``: the paper's :class:`~appell.analysis.RootLocus` with its figure."""

    locus: RootLocus

    @property
    def stem(self) -> str:
        """File name stem ``locus_wb<omega_b>_ws<omega_s>``."""
        return f"locus_wb{self.locus.omega_b:g}_ws{self.locus.omega_s:g}"

    def headline(self) -> str:
        """The critical speed."""
        return f"critical speed: {self.locus.critical_speed:.4f} m/s"

    def to_csv(self, path: str | Path) -> Any:
        """v, Re/Im of lambda_1..4."""
        return self.locus.to_csv(path)

    def figure(self) -> Any:
        """Figs. 3–5 style: (a) complex plane, (b) real and (c) imaginary parts against v*."""
        from appell.papers.cao2024.figures import root_locus_figure

        return root_locus_figure(self.locus)


def speed_locus(model: Model, v_max: float, n: int, **op: float) -> PaperLocus:
    """The root locus of Figs. 3–5 over ``[0, v_max]``.

    Parameters
    ----------
    model : Model
        The unicycle.
    v_max : float
        Highest speed (m/s).
    n : int
        Number of speeds.
    **op : float
        Operating-point keywords ``omega_b``, ``omega_s`` (rad/s).
    """
    values = model.operating_point_values(**op)
    return PaperLocus(root_locus(model, values["omega_b"], values["omega_s"], v_max=v_max, n=n))


def run_figures(solutions: Any, labels: Any = None) -> dict[str, Any]:
    """Figs. 6 and 7 (section 4.3) of a run of the unicycle: ``{"fig6": ..., "fig7": ...}``.

    Parameters
    ----------
    solutions : sequence of Solution
        Runs of the unicycle.
    labels : sequence of str, optional
        Legend entry of each run.
    """
    from appell.papers.cao2024.figures import flywheel_figure, simulation_figure

    return {"fig6": simulation_figure(solutions, labels), "fig7": flywheel_figure(solutions, labels)}


register_analysis(MODEL, summary=linear_summary, locus=speed_locus)
register_run_figures(MODEL, run_figures)
