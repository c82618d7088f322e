"""State estimation for the sampled loop (issue #24): the extended Kalman filter.

:class:`EKF` estimates a model's states and its IMU biases from the sensors of
:mod:`appell.sensors` with the exact Jacobians of the symbolic model; its compiled step
(:class:`EstimatorKernel`, the numba ``estimate(...)`` of :mod:`appell.estimation.kernel`)
runs inside the sampled controller's kernel, and :func:`consistency` reads the normalized
innovation squared it logs.
"""

from appell.estimation.ekf import (
    EKF,
    EKFReference,
    EstimatorKernel,
    consistency,
    estimable_reason,
    estimator_summary,
    estimator_summary_line,
)

__all__ = [
    "EKF",
    "EKFReference",
    "EstimatorKernel",
    "consistency",
    "estimable_reason",
    "estimator_summary",
    "estimator_summary_line",
]
