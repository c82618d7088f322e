"""Linear analysis: linearization, eigenvalues and modes, critical speed, root loci,
transfer functions, controllability and the closed loop (paper section 4, App. B–D);
the Whipple bicycle's eigenvalues against speed and self-stable speeds (Meijaard 2007)."""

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
from appell.analysis.stability import (
    RootLocus,
    critical_speed,
    critical_speed_closed_form,
    root_locus,
    tilt_eigenvalues,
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
    "open_loop_polynomial",
    "plot_bicycle_eigenvalues",
    "root_locus",
    "self_stable_speeds",
    "tilt_eigenvalues",
    "transfer_functions",
    "transfer_functions_closed_form",
]
