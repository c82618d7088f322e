"""Your own nonholonomic model through the same engine: the rolling disc.

Run: ``python examples/03_custom_model.py``. Shows how a model is described with
sympy.physics.mechanics objects (frames, points, a rigid body, gravity), handed to
``AppellMethod`` with pseudo-velocities and rolling constraints, and then used numerically:
upright rolling of a thin disc is self-stable above sqrt(g R / 3).
"""

from __future__ import annotations

import numpy as np
import sympy as sm
import sympy.physics.mechanics as me

from appell.mechanics import AppellMethod
from appell.models.rolling_disc import RollingDisc

# --- the symbolic engine on plain sympy objects ------------------------------------------
theta, psi, x, y, phi, z = me.dynamicsymbols("theta psi x y phi z")
sigma = me.dynamicsymbols("sigma1:4")
m, R, g = sm.symbols("m R g", positive=True)
N = me.ReferenceFrame("N")
F1 = N.orientnew("F1", "Axis", (psi, N.z))  # yaw
F2 = F1.orientnew("F2", "Axis", (theta, F1.x))  # lean
D = F2.orientnew("D", "Axis", (phi, F2.y))  # spin
O = me.Point("O")
O.set_vel(N, 0)
G = O.locatenew("G", x * N.x + y * N.y + z * N.z)
G.set_vel(N, G.pos_from(O).dt(N))
P = G.locatenew("P", -R * F2.z)
P.v2pt_theory(G, N, D)
disc = me.RigidBody("disc", G, D, m, (me.inertia(F2, m * R**2 / 4, m * R**2 / 2, m * R**2 / 4), G))
w = D.ang_vel_in(N)
method = AppellMethod(
    N,
    [theta, psi, x, y, phi],
    sigma,
    [w.dot(F2.x), w.dot(F2.y), w.dot(F2.z)],  # pseudo-velocities (as eq. 17)
    [disc],
    [(G, -m * g * N.z)],
    q_dependent=[z],
    holonomic=[z - R * sm.cos(theta)],  # eq. 13
    nonholonomic=[P.vel(N).dot(N.x), P.vel(N).dot(N.y)],  # rolling without slip
)
print("det of the kinematic system:", method.kinematic_determinant)
print("q' = W(q) sigma:", list(method.qdot))
print("mass matrix:", method.mass_matrix)

# --- the packaged numeric model built the same way ---------------------------------------
model = RollingDisc()
v_cr = model.critical_speed
for v in (0.5 * v_cr, 2.0 * v_cr):
    A, _ = model.linearize(speed=v)
    growth = np.max(np.linalg.eigvals(A).real)
    print(f"v = {v:.3f} m/s: max Re(lambda) = {growth:+.3e} -> {'stable' if growth < 1e-9 else 'unstable'}")
print(f"critical speed sqrt(gR/3) = {v_cr:.4f} m/s")
