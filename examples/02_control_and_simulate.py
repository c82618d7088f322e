"""PD control with pole placement and the nonlinear closed loop (paper sections 4.2–4.3).

Run: ``python examples/02_control_and_simulate.py [--out DIR]``. Prints the closed-loop
eigenvalues for the gains (72), places a new set of poles, simulates Table 3 set 2 with
both gain sets and writes a Fig. 6 style comparison. (Not every placement that is stable at
the linear level survives an 8 degree perturbation: try the smallest-norm solution of
``place_pd`` without ``near=`` and watch it fall.)
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from appell.analysis import closed_loop_eigenvalues, closed_loop_matrix
from appell.control import PD, place_pd
from appell.models.unicycle import Unicycle
from appell.papers.cao2024.figures import save_figure, simulation_figure
from appell.simulate import simulate

parser = argparse.ArgumentParser(description=__doc__)
parser.add_argument("--out", type=Path, default=Path("out"))
parser.add_argument("--t-final", type=float, default=20.0)
args = parser.parse_args()

model = Unicycle()
paper = PD()  # gains (72)
lam = closed_loop_eigenvalues(closed_loop_matrix(model, paper, speed=5.0), model)
print("closed-loop eigenvalues, gains (72):", ", ".join(f"{z.real:.2f}" for z in lam))  # paper eq. 72

# keep the fast poles of (72) and make the three slow ones about three times faster; among the
# gain sets that place them, take the one closest to (72)
poles = [-1.0, -1.5, -2.0, -13.09, -119.97, -405.18]
faster = place_pd(model, poles, speed=5.0, near=paper)
print("placed gains:", faster.describe())

deg = math.radians(8.0)
x0 = model.initial_state(speed=5.0, theta=deg, gamma=deg, psi=deg)  # Table 3, set 2
runs = [simulate(model, x0, args.t_final, 1e-3, controller=c) for c in (paper, faster)]
for name, sol in zip(("gains (72)", "placed"), runs, strict=True):
    print(
        f"{name:10s}: {sol.status}, theta(T) = {math.degrees(sol['theta'][-1]):+.4f} deg, "
        f"speed(T) = {sol['speed'][-1]:.3f} m/s, peak |M_b| = {abs(sol['M_b']).max():.2f} N m"
    )
args.out.mkdir(parents=True, exist_ok=True)
paths = save_figure(simulation_figure(runs, ["gains (72)", "placed poles"]), args.out / "compare_gains")
print("written", paths[0])
