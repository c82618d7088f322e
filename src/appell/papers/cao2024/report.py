"""The seed paper's report sections: every result of Cao, Bui, Takács, Orosz (2024) reproduced.

:func:`report_part` is this package's contribution to :func:`appell.report.write_report` (the
``appell report`` command): the parameters (Table 2), the equations of motion
(eqs. 17–52), the linearization against Appendix B (eqs. 60–61), the open-loop
eigenvalues (eqs. 62–63, Appendix C), the critical speeds (eq. 64) and root loci
(Figs. 3–5), the transfer functions (Appendix D), controllability (section 4.2), the
closed loop with the gains (72) (eqs. 67–71), the nonlinear runs of Table 3 (section 4.3,
Figs. 6–7) and their 3D animations. Every table shows the value the paper prints beside
ours. Built only on appell's public API.
"""

from __future__ import annotations

import html
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from appell.report import (
    ReportPart,
    ReportProgress,
    Section,
    check_mark,
    embed_image,
    format_complex,
    html_table,
    parameters_section,
)

__all__ = ["HEADING", "INTRO", "PAPER", "TITLE", "report_part", "sections"]

#: Values printed in the seed paper: eigenvalues of eqs. 62–63 at v* = 5 m/s, critical
#: speeds of Figs. 3–5 (eq. 64), the tilt frequency at 10 m/s, the closed-loop
#: eigenvalues for the gains (72) (eq. 71).
PAPER: dict[str, Any] = {
    "pitch": 7.2494,
    "tilt": 14.5776,
    "critical_speeds": {0.0: 1.51, 30.0: 1.34, 100.0: 0.0},
    "frequency_10": 4.8,
    "closed_loop": [-0.35, -0.57, -0.93, -13.09, -119.97, -405.18],
    "gains": (15.0, 15.0, 30.0, 15.0, 15.0, 15.0),
}

#: The report's page title, heading and introduction.
TITLE = "appell — Autonomous unicycle: the seed paper reproduced"
HEADING = "Autonomous unicycle — the seed paper reproduced with appell"
INTRO = (
    "Cao, Bui, Takács, Orosz: <i>Autonomous Unicycle: Modeling, Dynamics, and Control</i>. "
    "Equations of motion by the Gibbs–Appell method (sympy.physics.mechanics), linear analysis, "
    "PD control and nonlinear simulation. Each section names the equation or figure it reproduces "
    "and shows the paper's printed value beside ours."
)


def report_part(*, model: str = "unicycle", animations: bool = True) -> ReportPart:
    """This paper's part of the report on the unicycle.

    Parameters
    ----------
    model : str
        Registry name of the model reported on (this paper reports on ``"unicycle"``).
    animations : bool
        Write and embed the 3D animation of each Table 3 run.

    Returns
    -------
    ReportPart
        Title, heading, introduction and the builder of :func:`sections`.
    """
    if model != "unicycle":
        from appell.errors import InvalidInputError

        raise InvalidInputError(f"the seed paper (cao2024) reports on the unicycle, not {model!r}.")
    return ReportPart(
        title=TITLE,
        heading=HEADING,
        intro=INTRO,
        steps=12 + (3 if animations else 0),
        build=lambda out, progress: sections(out, progress, animations=animations),
    )


def sections(out: Path, progress: ReportProgress | None = None, *, animations: bool = True) -> Iterator[Section]:
    """Compute every result of the paper, write its figures and data into ``out``, yield the sections.

    Parameters
    ----------
    out : Path
        Folder for the figures (``fig3_root_locus.png`` ... ``fig7_flywheels.svg``), the
        root-locus CSVs, the Table 3 runs (CSV, NPZ) and their animations (HTML).
    progress : ReportProgress, optional
        Told about each of the 12 steps (15 with animations).
    animations : bool
        Write and embed the 3D animation of each Table 3 run.

    Yields
    ------
    Section
        In the paper's order.
    """
    import sympy as sm

    from appell.analysis import (
        closed_loop_eigenvalues,
        closed_loop_matrix,
        controllability,
        critical_speed,
        eigen_analysis,
        root_locus,
        tilt_eigenvalues,
        transfer_functions,
    )
    from appell.analysis.closed_forms import APPENDIX_B_A, APPENDIX_B_B, appendix_b
    from appell.control import PD
    from appell.models.unicycle import Unicycle
    from appell.papers.cao2024.figures import flywheel_figure, root_locus_figure, simulation_figure
    from appell.scenario import load_scenario
    from appell.viz.figures import save_figure

    progress = progress or ReportProgress()
    out = Path(out)
    progress.describe("deriving the unicycle (or loading the cache)")
    model = Unicycle()
    sym = Unicycle.symbolic()
    model.rhs(model.operating_point(5.0))
    progress.advance()

    # ---- parameters (Table 2)
    yield parameters_section(model, "Parameters (Table 2)")

    # ---- equations
    progress.describe("equations of motion")
    kin = "\n".join(rf"\dot{{{sm.latex(q)}}} = {sm.latex(e)}" for q, e in zip(sym.q, sym.qdot, strict=True))
    # the paper orders eq. 18 as rows (x, y constraints, sigma1..6), columns (x', y', psi',
    # theta', phi', gamma', alpha', beta'); our rows/columns follow q and sigma
    ks = sym.extras["kinematic_system"]
    order = [sym.q.index(sym.symbol(n)) for n in ("x_G", "y_G", "psi", "theta", "phi", "gamma", "alpha", "beta")]
    rows_p = [6, 7, 0, 1, 2, 3, 4, 5]
    det = sm.latex(sm.trigsimp(ks.extract(rows_p, order).det(method="berkowitz")))
    pis = "\n".join(rf"\Pi_{{{i + 1}}} = {sm.latex(e)}" for i, e in enumerate(sym.pseudo_forces))
    mass = sm.latex(sym.mass_matrix)
    forcing = "\n".join(rf"F_{{{i + 1}}} = {sm.latex(e)}" for i, e in enumerate(sym.forcing))
    f56 = [sm.simplify(sym.mass_matrix[k, k]) for k in (4, 5)]
    yield Section(
        "equations",
        "Equations of motion (eqs. 17–52)",
        "<p>Derived by the Gibbs–Appell engine from the acceleration energy and the virtual power; "
        "LaTeX source below (also <code>appell equations --latex</code>). "
        f"Determinant of the kinematic system (eq. 18): <code>{html.escape(det)}</code> "
        "in the paper's row and column order (paper: cos θ).</p>"
        f"<h3>Kinematic equations (eq. 19)</h3><pre>{html.escape(kin)}</pre>"
        f"<h3>Pseudo-forces (eq. 49)</h3><pre>{html.escape(pis)}</pre>"
        f"<h3>Appell equations M(q) σ′ = F(q, σ, u) (eqs. 50–51)</h3><pre>M(q) = {html.escape(mass)}</pre>"
        f"<p>Flywheel rows decouple (eq. 52): M<sub>55</sub> = <code>{html.escape(str(f56[0]))}</code>, "
        f"M<sub>66</sub> = <code>{html.escape(str(f56[1]))}</code>, "
        "so σ̇<sub>5</sub> = 2M<sub>b</sub>/(m<sub>b</sub>r<sub>b</sub>²), "
        "σ̇<sub>6</sub> = 2M<sub>s</sub>/(m<sub>s</sub>r<sub>s</sub>²).</p>"
        f"<details><summary>F(q, σ, u) in full</summary><pre>{html.escape(forcing)}</pre></details>",
    )
    progress.advance()

    # ---- linearization, Appendix B
    progress.describe("linearization at v* = 5 m/s (Appendix B)")
    A, B = model.linearize(5.0, 0.0, 0.0)
    closed = appendix_b(model.params, 5.0, 0.0, 0.0)
    rows = []
    for i, j in APPENDIX_B_A:
        ref = float(closed[f"A{i}{j}"])
        rows.append(
            [
                f"A<sub>{i}{j}</sub>",
                f"{A[i - 1, j - 1]:.6g}",
                f"{ref:.6g}",
                check_mark(math.isclose(A[i - 1, j - 1], ref, rel_tol=1e-10, abs_tol=1e-12)),
            ]
        )
    for i, j in APPENDIX_B_B:
        ref = float(closed[f"B{i}{j}"])
        rows.append(
            [
                f"B<sub>{i}{j}</sub>",
                f"{B[i - 1, j - 1]:.6g}",
                f"{ref:.6g}",
                check_mark(math.isclose(B[i - 1, j - 1], ref, rel_tol=1e-10)),
            ]
        )
    nz = [(i, j, A[i, j]) for i in range(14) for j in range(14) if abs(A[i, j]) > 0]
    full = "\n".join(f"A[{i + 1},{j + 1}] = {v:.8g}" for i, j, v in nz)
    nzb = "\n".join(f"B[{i + 1},{j + 1}] = {B[i, j]:.8g}" for i in range(14) for j in range(3) if B[i, j])
    yield Section(
        "linearization",
        "Linearization at v* = 5 m/s, ω* = 0 (eqs. 60–61, Appendix B)",
        html_table(["entry", "ours (engine)", "Appendix B closed form", ""], rows)
        + "<p class='note'>Every nonzero entry (including those eq. 61 omits: flywheel rows of B, "
        "kinematic rows such as A<sub>11,9</sub> = v*):</p>" + f"<pre>{full}\n{nzb}</pre>",
    )
    progress.advance()

    # ---- eigenvalues and critical speeds
    progress.describe("eigenvalues and critical speeds")
    ea = eigen_analysis(model, 5.0)
    rows = []
    for m in sorted(ea.modes, key=lambda m: (m.label, m.eigenvalue.real, m.eigenvalue.imag)):
        ref = PAPER["pitch"] if m.label == "pitch" else PAPER["tilt"]
        val = abs(m.eigenvalue.real) if m.label == "pitch" else abs(m.eigenvalue.imag)
        paper = ("±" if m.label == "pitch" else "±i·") + f"{ref}"
        rows.append([m.label, format_complex(m.eigenvalue), paper, check_mark(abs(val - ref) < 5e-5)])
    yield Section(
        "eigenvalues",
        "Open-loop eigenvalues at v* = 5 m/s (eqs. 62–63, Appendix C)",
        html_table(["mode", "ours", "paper", ""], rows)
        + f"<p>trace(A) = {ea.trace:.2e}; sum of the nonzero eigenvalues = "
        f"{abs(sum(ea.nonzero_eigenvalues)):.2e}; plus 10 zero eigenvalues.</p>",
    )
    rows = []
    for w, ref in PAPER["critical_speeds"].items():
        vcr = critical_speed(model, w, w)
        rows.append(
            [
                f"ω<sub>b</sub>* = ω<sub>s</sub>* = {w:g} rad/s",
                f"{vcr:.4f}",
                f"{ref:g}",
                check_mark(abs(vcr - ref) < 0.005),
            ]
        )
    f10 = abs(tilt_eigenvalues(model, 10.0)[0].imag) / (2 * math.pi)
    rows.append(["tilt frequency at 10 m/s, ω* = 0 [Hz]", f"{f10:.3f}", "≈ 4.8", check_mark(abs(f10 - 4.8) < 0.05)])
    yield Section(
        "critical-speeds",
        "Critical speeds (eq. 64, Figs. 3–5)",
        html_table(["flywheel rates", "v*<sub>cr</sub> ours [m/s]", "paper [m/s]", ""], rows),
    )
    progress.advance()

    # ---- root loci
    progress.describe("root loci (Figs. 3-5)")
    figs, files = [], []
    for fig_no, w in ((3, 0.0), (4, 30.0), (5, 100.0)):
        rl = root_locus(model, w, w, v_max=10.0, n=401)
        rl.to_csv(out / f"fig{fig_no}_locus.csv")
        paths = save_figure(
            root_locus_figure(rl, f"Fig. {fig_no}: ω_b* = ω_s* = {w:g} rad/s"),
            out / f"fig{fig_no}_root_locus",
            svg=True,
        )
        files += paths
        figs.append(
            embed_image(
                paths[0],
                f"Fig. {fig_no} — root locus and Re/Im vs v*, ω* = {w:g} rad/s, v*_cr = {rl.critical_speed:.3f} m/s",
            )
        )
    yield Section("root-loci", "Root loci (Figs. 3–5)", "".join(figs), figures=files)
    progress.advance()

    # ---- transfer functions
    progress.describe("transfer functions (Appendix D)")
    tfs = transfer_functions(model, 5.0)
    rows = []
    for (inp, outp), info in tfs.items():
        if info.is_zero:
            rows.append([f"{inp} → {outp}", "0", "", "", "0 (paper: 0)"])
            continue
        rows.append(
            [
                f"{inp} → {outp}",
                ", ".join(format_complex(p) for p in np.sort_complex(info.poles)),
                ", ".join(format_complex(z) for z in np.sort_complex(info.zeros)) or "—",
                '<span class="bad">non-minimum phase</span>' if info.non_minimum_phase else "minimum phase",
                "NMP (paper: only M<sub>s</sub>→ψ)" if info.non_minimum_phase else "",
            ]
        )
    yield Section(
        "transfer-functions",
        "Transfer functions at v* = 5 m/s (Appendix D)",
        html_table(["input → output", "poles", "zeros", "phase", "paper"], rows),
    )
    ctr = controllability(A, B, model.state_names)
    yield Section(
        "controllability",
        "Controllability (section 4.2)",
        f"<p>Rank of the controllability matrix: <b>{ctr.rank}</b> of {ctr.n_states} — the linearization "
        "is not controllable, as the paper remarks. Uncontrollable directions (eigenvalue 0):</p><pre>"
        + "\n".join(ctr.describe_directions(model.state_names))
        + "</pre>",
    )
    progress.advance()

    # ---- closed loop
    progress.describe("closed loop with gains (72)")
    lam = closed_loop_eigenvalues(closed_loop_matrix(model, PD(), 5.0), model)
    ref_cl = sorted(PAPER["closed_loop"])
    rows = [
        [f"λ<sub>{k + 1}</sub>", format_complex(z), f"{r:g}", check_mark(abs(z - r) < 0.005)]
        for k, (z, r) in enumerate(zip(sorted(lam, key=lambda z: z.real), ref_cl, strict=True))
    ]
    yield Section(
        "closed-loop",
        "Closed loop with PD gains (72) = (15, 15, 30, 15, 15, 15) at v* = 5 m/s (eqs. 67–71)",
        html_table(["eigenvalue", "ours", "paper", ""], rows),
    )
    progress.advance()

    # ---- simulations
    progress.describe("Table 3 simulations (Figs. 6-7)")
    sols, names = [], []
    for k in (1, 2, 3):
        sol = load_scenario(f"table3-set{k}").run()
        sol.to_csv(out / f"table3-set{k}.csv")
        sol.to_npz(out / f"table3-set{k}.npz")
        sols.append(sol)
        names.append(f"set {k}")
    p6 = save_figure(simulation_figure(sols, names), out / "fig6_simulation", svg=True)
    p7 = save_figure(flywheel_figure(sols, names), out / "fig7_flywheels", svg=True)
    rows = []
    for name, sol in zip(names, sols, strict=True):
        fs = sol.x[-1]
        rows.append(
            [
                name,
                sol.status,
                f"{math.degrees(fs[6]):.4f}",
                f"{math.degrees(fs[7]):.4f}",
                f"{math.degrees(fs[8]):.4f}",
                f"{sol['speed'][-1]:.4f}",
                ", ".join(f"{v:.3g}" for v in np.max(np.abs(sol.u), axis=0)),
            ]
        )
    yield Section(
        "table3",
        "Nonlinear closed-loop simulations of Table 3 (section 4.3, Figs. 6–7)",
        "<p>RK4, dt = 1 ms, 20 s, v* = 5 m/s, gains (72). The paper: the body returns upright, "
        "heads along +x<sub>0</sub>, and the speed Rφ′ settles at a level different from 5 m/s.</p>"
        + html_table(
            [
                "run",
                "status",
                "θ(20 s) [deg]",
                "γ(20 s) [deg]",
                "ψ(20 s) [deg]",
                "Rφ′(20 s) [m/s]",
                "peak |M_w|, |M_b|, |M_s| [N m]",
            ],
            rows,
        )
        + embed_image(p6[0], "Fig. 6 — tilt, pitch, yaw, torques, trajectory of G, speed Rφ′")
        + embed_image(p7[0], "Fig. 7 — flywheel rates α′ and β′"),
        figures=[*p6, *p7],
    )
    progress.advance()

    if animations:
        from appell.viz import write_html

        anims = []
        for k, sol in enumerate(sols, start=1):
            progress.describe(f"animation of set {k}")
            write_html(sol, out / f"table3-set{k}.html", params=model.params, fps=30)
            anims.append(
                Section(
                    f"animation-set{k}",
                    f"Set {k}",
                    f"<iframe title='animation of Table 3 set {k}' src='table3-set{k}.html' loading='lazy'></iframe>",
                )
            )
            progress.advance()
        yield Section("animations", "3D animations of the Table 3 runs", children=anims)

    # ---- beyond the paper: path following with the actuators as they are (issue #13)
    from appell.maneuver.report import maneuvering_section

    yield maneuvering_section(out, progress, animations=animations)
