"""A vehicle of your own through every layer: the Chaplygin sleigh.

Run: ``python examples/04_chaplygin_sleigh.py [--out DIR]``.

The classic nonholonomic sleigh (Chaplygin 1911; Bloch, *Nonholonomic Mechanics and
Control*, section 1.7): a rigid body on a horizontal plane resting on a knife edge at the
point C, whose velocity may only point along the blade; the mass centre G lies a distance
``a`` ahead of C on the blade. With the forward speed ``v`` of C and the yaw rate ``omega``
as pseudo-velocities the Gibbs–Appell equations are

    v' = a omega^2,        omega' = -m a v omega / (I_G + m a^2),

so the angular velocity decays, the velocity turns into the blade's direction and the
kinetic energy ``(m v^2 + (I_G + m a^2) omega^2) / 2`` is conserved.

The model is defined here, in the script, through ``AppellMethod`` and the ``Model``
protocol, and then used by the generic layers without any change to appell: compiled
RK4 and DOP853, ``simulate_batch``, a sweep on a local Dask cluster, ``linearize`` and
the 3D viewer.
"""

from __future__ import annotations

import argparse
import math
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from appell.models import FallCondition, Model, Parameter, register
from appell.models.geometry import Body, Box, Scene, Sphere, TracedPoint, rotation_z


class ChaplyginSleigh(Model):
    """A rigid body on a knife edge (one nonholonomic constraint), no inputs.

    State ``(v, omega, x, y, theta)``: forward speed of the contact point C along the
    blade, yaw rate, position of C, heading.
    """

    name = "chaplygin_sleigh"
    parameters = (
        Parameter("m", 1.0, "kg", "mass of the sleigh"),
        Parameter("I_G", 0.05, "kg m^2", "moment of inertia about the vertical through G"),
        Parameter("a", 0.3, "m", "distance from the contact point C to the mass centre G"),
    )
    state_names = ("v", "omega", "x", "y", "theta")
    sigma_names = ("v", "omega")
    state_units = ("m/s", "rad/s", "m", "m", "rad")
    angle_states = ("theta",)
    cyclic_coordinates = ("x", "y", "theta")
    monitored_states = ("omega",)
    fall: FallCondition | None = None
    operating_point_parameters = (
        Parameter("speed", 1.0, "m/s", "forward speed of C along the blade", positive=False),
        Parameter("yaw_rate", 0.0, "rad/s", "yaw rate", positive=False),
    )
    final_outputs = {"final_omega": "omega_abs"}  # noqa: RUF012
    derived_units = {"omega_abs": "rad/s", "slip_angle": "rad"}  # noqa: RUF012
    citation = "S. A. Chaplygin (1911); A. M. Bloch, Nonholonomic Mechanics and Control, sec. 1.7."

    @classmethod
    def build(cls) -> tuple[Any, dict[str, Any]]:
        """Frames, points and the body of the sleigh handed to ``AppellMethod``."""
        import sympy as sm
        import sympy.physics.mechanics as me

        from appell.mechanics import AppellMethod

        x, y, theta = me.dynamicsymbols("x y theta")
        v, omega = me.dynamicsymbols("v omega")
        psyms = {p.name: sm.Symbol(p.name, positive=True) for p in cls.parameters}
        m, I_G, a = psyms["m"], psyms["I_G"], psyms["a"]
        N = me.ReferenceFrame("N")
        B = N.orientnew("B", "Axis", (theta, N.z))  # blade along B.x
        O = me.Point("O")
        O.set_vel(N, 0)
        C = O.locatenew("C", x * N.x + y * N.y)
        C.set_vel(N, C.pos_from(O).dt(N))
        G = C.locatenew("G", a * B.x)
        G.v2pt_theory(C, N, B)
        body = me.RigidBody("sleigh", G, B, m, (me.inertia(B, 0, 0, I_G), G))
        method = AppellMethod(
            N,
            [x, y, theta],
            [v, omega],
            [C.vel(N).dot(B.x), B.ang_vel_in(N).dot(B.z)],  # pseudo-velocities
            [body],
            [],
            nonholonomic=[C.vel(N).dot(B.y)],  # the knife edge: no sideways velocity at C
            state=[v, omega, x, y, theta],
        )
        return method, psyms

    def operating_point(self, speed: float = 1.0, yaw_rate: float = 0.0, t: float = 0.0) -> np.ndarray:
        """Motion along x0 at ``speed`` with yaw rate ``yaw_rate`` at t = 0 (an equilibrium when 0)."""
        op = self.operating_point_values(speed=speed, yaw_rate=yaw_rate)
        x = np.zeros(self.n_states)
        x[0], x[1] = op["speed"], op["yaw_rate"]
        return x

    def derived_columns(self, x: np.ndarray, u: np.ndarray) -> dict[str, np.ndarray]:
        """|omega| and the angle between the velocity of G and the blade."""
        out = super().derived_columns(x, u)
        x = np.asarray(x, dtype=float)
        out["omega_abs"] = np.abs(x[:, 1])
        # velocity of G in the blade frame: (v, a omega)
        out["slip_angle"] = np.arctan2(self.params["a"] * x[:, 1], x[:, 0])
        return out

    def geometry(self) -> Scene:
        """A box for the body, a thin plate for the blade at C, a ball at G; C is traced."""
        a = self.params["a"]
        body = Body(
            "sleigh",
            (
                Box("deck", size=(a + 0.3, 0.25, 0.04), center=(0.5 * a, 0.0, 0.08), color="#3b6ea5"),
                Box("blade", size=(0.3, 0.005, 0.06), center=(0.0, 0.0, 0.03), color="#333333"),
                Sphere("G", radius=0.03, center=(a, 0.0, 0.12), color="#d62728"),
            ),
        )

        def pose(s: dict[str, np.ndarray], p: dict[str, float]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
            position = np.column_stack([s["x"], s["y"], np.zeros(len(s["x"]))])
            return {"sleigh": (position, rotation_z(s["theta"]))}

        def contact(s: dict[str, np.ndarray], p: dict[str, float]) -> np.ndarray:
            return np.column_stack([s["x"], s["y"], np.zeros(len(s["x"]))])

        return Scene((body,), self.state_names, pose, traced=(TracedPoint("C", contact),))


register(ChaplyginSleigh.name, ChaplyginSleigh)


def main() -> None:
    """Every layer on the sleigh, with the checks of its known behaviour."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="output folder (default: a temporary one)")
    args = parser.parse_args()
    out = args.out or Path(tempfile.mkdtemp(prefix="sleigh-"))
    out.mkdir(parents=True, exist_ok=True)

    from appell.simulate import simulate, simulate_batch

    model = ChaplyginSleigh()
    p = model.params
    x0 = model.initial_state(speed=0.5, omega=2.0)
    E0 = float(model.energy(x0))
    print(f"energy at t = 0: {E0:.6f} J")

    for method in ("rk4", "dop853"):
        sol = simulate(model, x0, t_final=10.0, dt=1e-3, method=method)
        E = np.asarray(model.energy(sol.x))
        drift = float(np.max(np.abs(E - E0)) / E0)
        w_end, v_end = float(sol["omega"][-1]), float(sol["v"][-1])
        print(
            f"{method}: {sol.status} ({sol.meta.get('backend')}); omega(10 s) = {w_end:.3e} rad/s, "
            f"v(10 s) = {v_end:.6f} m/s, max relative energy drift {drift:.1e}"
        )
        # analytic invariant: v^2 + (I_G + m a^2)/m omega^2 is constant (kinetic energy)
        slip0, slip1 = float(sol["slip_angle"][0]), float(sol["slip_angle"][-1])
        print(f"{method}: angle between the velocity of G and the blade {slip0:.4f} rad -> {slip1:.2e} rad")
        v_inf = math.sqrt(0.5**2 + (p["I_G"] + p["m"] * p["a"] ** 2) / p["m"] * 2.0**2)
        print(f"{method}: final speed {v_end:.6f} m/s vs sqrt(v0^2 + k^2 omega0^2) = {v_inf:.6f} m/s")

    X0 = np.stack([model.initial_state(speed=0.5, omega=w) for w in np.linspace(-3.0, 3.0, 7)])
    batch = simulate_batch(model, X0, 10.0, 1e-3, method="rk4", save="final")
    w_final = float(np.max(np.abs(batch.x_final[:, 1])))
    print(f"batch of {batch.n_runs}: statuses {batch.counts()}; max |omega(10 s)| = {w_final:.3e}")

    A, _ = model.linearize(speed=1.0)
    lam = np.linalg.eigvals(A[:2, :2])
    print(f"linearization at v = 1 m/s: eigenvalues of the (v, omega) block {np.sort(lam.real)}")
    print(f"omega decays at rate m a v / (I_G + m a^2) = {p['m'] * p['a'] / (p['I_G'] + p['m'] * p['a'] ** 2):.4f} 1/s")

    from appell.scenario import Scenario
    from appell.sweep import SweepSpec, run_sweep

    base = Scenario.model_validate(
        {
            "model": {"name": ChaplyginSleigh.name},
            "operating_point": {"speed": 0.5},
            "initial": {"omega": 1.0},
            "controller": {"type": "none"},
            "solver": {"method": "rk4", "dt": 1e-3, "t_final": 5.0},
        }
    )
    spec = SweepSpec(name="sleigh-a", base=base, axes={"model.a": {"values": [0.1, 0.2, 0.3, 0.4]}}, chunk_size=2)
    result = run_sweep(spec, out / "sweep", n_workers=2, progress=False)
    df = result.load()
    print("sweep over a (local Dask cluster):")
    print(df[["model.a", "status", "final_omega"]].to_string(index=False))

    from appell.viz.animation import write_html

    sol = simulate(model, x0, t_final=10.0, dt=1e-2, method="rk4")
    page = write_html(sol, out / "sleigh.html", model=model)
    print(f"3D viewer: {page}")


if __name__ == "__main__":
    main()
