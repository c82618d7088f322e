"""Derive the unicycle with the Gibbs–Appell engine and analyse straight running.

Run: ``python examples/01_derive_and_analyze.py``. Reproduces section 4.1 of the paper:
the open-loop eigenvalues at v* = 5 m/s, the critical speeds and the 4.8 Hz tilt frequency.
"""

from __future__ import annotations

import math

from appell.analysis import critical_speed, eigen_analysis, tilt_eigenvalues, transfer_functions
from appell.models.unicycle import Unicycle

model = Unicycle()  # Table 2 parameters; derives once, then loads from the disk cache
sym = Unicycle.symbolic()
print("kinematic equations (eq. 19):")
for q, rate in zip(sym.q, sym.qdot, strict=True):
    print(f"  d{q}/dt = {rate}")

ea = eigen_analysis(model, speed=5.0)
print("\nopen-loop eigenvalues at v* = 5 m/s (paper: +-7.2494, +-14.5776i):")
for mode in ea.modes:
    print(f"  {mode.label:9s} {mode.eigenvalue:.4f}")

for omega in (0.0, 30.0, 100.0):  # paper: 1.51, 1.34, 0 m/s
    print(f"critical speed at omega* = {omega:5.1f} rad/s: {critical_speed(model, omega, omega):.3f} m/s")
f10 = abs(tilt_eigenvalues(model, 10.0)[0].imag) / (2 * math.pi)
print(f"tilt frequency at 10 m/s: {f10:.2f} Hz (paper: about 4.8 Hz)")

tf = transfer_functions(model, 5.0)[("M_s", "psi")]
print(f"M_s -> psi zeros {tf.zeros.round(4)}: non-minimum phase = {tf.non_minimum_phase}")
