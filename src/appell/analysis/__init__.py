"""Linear analysis of steady motions (paper section 4, Appendices B–D).

Linearization, eigenvalues and modes, critical speed, root loci, transfer functions,
controllability and the closed loop, its exact discretization with a hold and a delay
(:mod:`.sampled`: :func:`sampled_stability`, :func:`minimum_sample_rate`); generic summaries
for any model in :mod:`.summary`;
the Whipple bicycle's eigenvalues against speed and self-stable speeds (Meijaard 2007).
"""

from __future__ import annotations

from appell.analysis.bicycle import (
    BicycleEigenAnalysis,
    bicycle_eigen_analysis,
    bicycle_eigenvalues,
    plot_bicycle_eigenvalues,
    self_stable_speeds,
)
from appell.analysis.linear import (
    Controllability,
    EigenAnalysis,
    Mode,
    closed_loop_eigenvalues,
    closed_loop_matrix,
    closed_loop_polynomial,
    controllability,
    eigen_analysis,
    open_loop_polynomial,
)
from appell.analysis.metrics import linear_metrics
from appell.analysis.sampled import minimum_sample_rate, sampled_stability
from appell.analysis.stability import (
    RootLocus,
    critical_speed,
    critical_speed_closed_form,
    pitch_tilt_pairs,
    root_locus,
    tilt_eigenvalues,
    tilt_unstable,
)
from appell.analysis.transfer import (
    TransferFunctionInfo,
    transfer_functions,
    transfer_functions_closed_form,
)

__all__ = [
    "BicycleEigenAnalysis",
    "Controllability",
    "EigenAnalysis",
    "Mode",
    "RootLocus",
    "TransferFunctionInfo",
    "bicycle_eigen_analysis",
    "bicycle_eigenvalues",
    "closed_loop_eigenvalues",
    "closed_loop_matrix",
    "closed_loop_polynomial",
    "controllability",
    "critical_speed",
    "critical_speed_closed_form",
    "eigen_analysis",
    "linear_metrics",
    "minimum_sample_rate",
    "open_loop_polynomial",
    "pitch_tilt_pairs",
    "plot_bicycle_eigenvalues",
    "root_locus",
    "sampled_stability",
    "self_stable_speeds",
    "tilt_eigenvalues",
    "tilt_unstable",
    "transfer_functions",
    "transfer_functions_closed_form",
]
