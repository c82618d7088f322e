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

import math as _m
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from appell.report import (
    ReportPart,
    ReportProgress,
    Section,
    check_mark,
    data_links,
    embed_figure,
    embed_page,
    equation,
    format_complex,
    format_number,
    html_table,
    math,
    matrix_of_entries,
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


# LaTeX of the formulas in the text (module constants: no backslash in f-string fields on 3.11)
_T0 = r"\cos\theta"
_T1 = r"\sigma_1, \dots, \sigma_6"
_T2 = r"\dot q"
_T3 = r"\dot q = W(q)\,\sigma"
_T4 = r"\partial S / \partial \dot\sigma_i = \Pi_i"
_T5 = r"M(q)\,\dot\sigma = F(q, \sigma, u)"
_T6 = r"\dot\sigma_5 = \frac{2 M_b}{m_b r_b^2}"
_T7 = r"\dot\sigma_6 = \frac{2 M_s}{m_s r_s^2}"
_T8 = r"F(q, \sigma, u)"
_T9 = r"\operatorname{tr} A"
_TF = r"F(q, \sigma, u)"
_RATES = r"\omega_b^* = \omega_s^* = {w:g}"


def _poly_latex(coeffs: Any, var: str = "s") -> str:
    """A polynomial with coefficients ``coeffs`` (highest power first) as LaTeX, 4 significant digits."""
    c = [float(x) for x in np.atleast_1d(np.asarray(coeffs, dtype=float))]
    deg = len(c) - 1
    terms: list[str] = []
    for k, a in enumerate(c):
        if abs(a) < 1e-12 * max(1.0, max(abs(x) for x in c)):
            continue
        p = deg - k
        mag = abs(a)
        num = "" if (p > 0 and abs(mag - 1) < 1e-12) else f"{mag:.4g}".replace("e+0", "e").replace("e-0", "e-")
        if "e" in num:
            m, e = num.split("e")
            num = rf"{m} \cdot 10^{{{int(e)}}}"
        power = "" if p == 0 else (var if p == 1 else f"{var}^{{{p}}}")
        sign = ("-" if a < 0 else "+") if terms else ("-" if a < 0 else "")
        terms.append(f"{sign} {num}{power}".strip())
    return " ".join(terms) or "0"


def _tf_math(info: Any) -> str:
    """The transfer function of ``info`` as MathML: ``G(s) = num(s) / den(s)``."""
    num, den = info.tf.num[0][0], info.tf.den[0][0]
    return math(rf"\frac{{{_poly_latex(num)}}}{{{_poly_latex(den)}}}")


_NAMES_TEX = {"M_w": "M_w", "M_b": "M_b", "M_s": "M_s", "theta": r"\theta", "gamma": r"\gamma", "psi": r"\psi"}


def _io(inp: str, out: str) -> str:
    return math(rf"{_NAMES_TEX.get(inp, inp)} \to {_NAMES_TEX.get(out, out)}")


def _state_tex(name: str) -> str:
    r"""LaTeX of a state name of eq. 54 (``sigma1`` → ``\\sigma_{1}``, ``x_G`` → ``x_{G}``)."""
    import sympy as sm

    return sm.latex(sm.Symbol(name))


def _direction_tex(line: str) -> str:
    r"""``"+1 sigma5 -0.5 alpha"`` (:meth:`describe_directions`) as LaTeX ``\\sigma_{5} - 0.5\\,\\alpha``."""
    tokens = line.split()
    terms = []
    for k, (c, name) in enumerate(zip(tokens[::2], tokens[1::2], strict=True)):
        value = float(c)
        coef = "" if abs(abs(value) - 1) < 1e-12 else f"{abs(value):.3g}\\,"
        sign = "-" if value < 0 else ("+" if k else "")
        terms.append(f"{sign} {coef}{_state_tex(name)}".strip())
    return " ".join(terms)


def sections(out: Path, progress: ReportProgress | None = None, *, animations: bool = True) -> Iterator[Section]:
    """Compute every result of the paper, write its figures and data into ``out``, yield the sections.

    Parameters
    ----------
    out : Path
        Folder for the figures (``fig3_root_locus.png`` ... ``fig7_flywheels.svg``), the
        root-locus CSVs, the Table 3 runs (CSV, NPZ) and their animations (HTML); the
        report links to them and embeds the figures and animations.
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
    par = parameters_section(model, "Parameters (section 2.1, Table 2)")
    yield Section(
        par.id,
        par.title,
        par.html.replace("<table>", "<table><caption>Table 2 of the paper: the values used throughout.</caption>", 1),
    )

    # ---- equations
    progress.describe("equations of motion")
    # the paper orders eq. 18 as rows (x, y constraints, sigma1..6), columns (x', y', psi',
    # theta', phi', gamma', alpha', beta'); our rows/columns follow q and sigma
    ks = sym.extras["kinematic_system"]
    order = [sym.q.index(sym.symbol(n)) for n in ("x_G", "y_G", "psi", "theta", "phi", "gamma", "alpha", "beta")]
    rows_p = [6, 7, 0, 1, 2, 3, 4, 5]
    det = sm.trigsimp(ks.extract(rows_p, order).det(method="berkowitz"))
    kin = "".join(equation(rf"\dot{{{sm.latex(q)}}}", e) for q, e in zip(sym.q, sym.qdot, strict=True))
    pis = "".join(equation(rf"\Pi_{{{i + 1}}}", e) for i, e in enumerate(sym.pseudo_forces))
    forcing = "".join(equation(rf"F_{{{i + 1}}}", e) for i, e in enumerate(sym.forcing))
    f56 = [sm.simplify(sym.mass_matrix[k, k]) for k in (4, 5)]
    eq_cmd = "appell equations --latex"
    children = [
        Section(
            "kinematics",
            "Kinematic equations (eqs. 17–19)",
            f"<p>Determinant of the kinematic system (eq. 18) in the paper's row and column order: "
            f"{math(sm.latex(det))} (paper: {math(_T0)}). "
            f"The pseudo-velocities {math(_T1)} are linear in "
            f"{math(_T2)} (eq. 17); solving gives {math(_T3)} (eq. 19):</p>"
            f'<div class="eqlist">{kin}</div>',
        ),
        Section(
            "pseudo-forces",
            "Pseudo-forces (eq. 49)",
            f"<p>From the virtual power of the torques {math('M_w, M_b, M_s')} and gravity:</p>"
            f'<div class="eqlist">{pis}</div>',
        ),
        Section(
            "appell-equations",
            "Appell equations (eqs. 50–52)",
            f"<p>{math(_T4)} (eq. 50) is linear in the "
            f"pseudo-accelerations: {math(_T5)} (eq. 51) with</p>"
            + matrix_of_entries("M(q)", sym.mass_matrix)
            + f"<p>The flywheel rows decouple (eq. 52): {math('M_{55} = ' + sm.latex(f56[0]))}, "
            f"{math('M_{66} = ' + sm.latex(f56[1]))}, so "
            f"{math(_T6)} and "
            f"{math(_T7)} (paper: the same).</p>"
            f"<details><summary>{math(_T8)} entry by entry</summary>"
            f'<div class="eqlist">{forcing}</div></details>'
            f'<p class="reproduce">Reproduce this: <code>{eq_cmd}</code> (LaTeX), '
            "<code>appell equations --text</code>, <code>appell equations --c</code> (C code).</p>",
        ),
    ]
    yield Section(
        "equations",
        "Equations of motion (section 3, eqs. 17–52)",
        "<p>Derived by the Gibbs–Appell engine from the acceleration energy and the virtual power "
        "(sympy.physics.mechanics); the state is ordered as in eq. 54.</p>",
        children=children,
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
                math(f"A_{{{i}{j}}}"),
                format_number(A[i - 1, j - 1], 6, significant=True),
                format_number(ref, 6, significant=True),
                check_mark(_m.isclose(A[i - 1, j - 1], ref, rel_tol=1e-10, abs_tol=1e-12)),
            ]
        )
    for i, j in APPENDIX_B_B:
        ref = float(closed[f"B{i}{j}"])
        rows.append(
            [
                math(f"B_{{{i}{j}}}"),
                format_number(B[i - 1, j - 1], 6, significant=True),
                format_number(ref, 6, significant=True),
                check_mark(_m.isclose(B[i - 1, j - 1], ref, rel_tol=1e-10)),
            ]
        )
    nz = [(f"A_{{{i + 1},{j + 1}}}", A[i, j]) for i in range(14) for j in range(14) if abs(A[i, j]) > 0]
    nz += [(f"B_{{{i + 1},{j + 1}}}", B[i, j]) for i in range(14) for j in range(3) if B[i, j]]
    full = ", ".join(math(f"{name} = {format_number(v, 8, significant=True)}") for name, v in nz)
    yield Section(
        "linearization",
        "Linearization at v* = 5 m/s, ω* = 0 (section 4.1, eqs. 60–61, Appendix B)",
        html_table(
            ["entry", "ours (engine)", "Appendix B closed form", ""],
            rows,
            caption="Eq. 61 / Appendix B: the entries of A and B at v* = 5 m/s, Table 2 parameters, "
            "against the paper's closed forms evaluated at the same point.",
            command="appell analyze --speed 5",
        )
        + "<p class='note'>Every nonzero entry (including those eq. 61 omits: flywheel rows of B, "
        f"kinematic rows such as {math('A_{11,9} = v^*')}): {full}.</p>",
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
        "Open-loop eigenvalues at v* = 5 m/s (section 4.1, eqs. 62–63, Appendix C)",
        html_table(
            ["mode", "ours [1/s]", "paper [1/s]", ""],
            rows,
            caption="Eqs. 62–63: pitch pair ±7.2494 and tilt/yaw pair ±14.5776i printed by the paper.",
            command="appell analyze --speed 5",
        )
        + f"<p>{math(_T9)} = {ea.trace:.2e}; sum of the nonzero eigenvalues = "
        f"{abs(sum(ea.nonzero_eigenvalues)):.2e}; plus 10 zero eigenvalues.</p>",
    )
    rows = []
    for w, ref in PAPER["critical_speeds"].items():
        vcr = critical_speed(model, w, w)
        rows.append(
            [
                math(rf"\omega_b^* = \omega_s^* = {w:g}") + " rad/s",
                format_number(vcr),
                f"{ref:g}",
                check_mark(abs(vcr - ref) < 0.005),
            ]
        )
    f10 = abs(tilt_eigenvalues(model, 10.0)[0].imag) / (2 * _m.pi)
    rows.append(["tilt frequency at 10 m/s, ω* = 0 [Hz]", f"{f10:.3f}", "≈ 4.8", check_mark(abs(f10 - 4.8) < 0.05)])
    yield Section(
        "critical-speeds",
        "Critical speeds (section 4.1, eq. 64, Figs. 3–5)",
        html_table(
            ["flywheel rates", "v*<sub>cr</sub> ours [m/s]", "paper [m/s]", ""],
            rows,
            caption="Eq. 64 and Figs. 3–5: the paper prints 1.51, 1.34 and 0 m/s, and ≈ 4.8 Hz at 10 m/s.",
            command="appell analyze --omega-b 30 --omega-s 30",
        ),
    )
    progress.advance()

    # ---- root loci
    progress.describe("root loci (Figs. 3-5)")
    figs, files = [], []
    for fig_no, w in ((3, 0.0), (4, 30.0), (5, 100.0)):
        rl = root_locus(model, w, w, v_max=10.0, n=401)
        csv = out / f"fig{fig_no}_locus.csv"
        rl.to_csv(csv)
        paths = save_figure(root_locus_figure(rl, figure_number=fig_no), out / f"fig{fig_no}_root_locus", svg=True)
        files += [*paths, csv]
        ref = PAPER["critical_speeds"][w]
        figs.append(
            embed_figure(
                paths[1],
                f"<b>Fig. {fig_no}</b> — open-loop eigenvalues against v* for "
                f"{math(_RATES.format(w=w))} rad/s: (a) the root locus, (b) real and "
                f"(c) imaginary parts; v*<sub>cr</sub> = {format_number(rl.critical_speed, 3)} m/s "
                f"(paper: {ref:g} m/s).",
                files=[*paths, csv],
                command=f"appell locus --omega-b {w:g} --omega-s {w:g} --vmax 10",
            )
        )
    yield Section("root-loci", "Root loci (section 4.1, Figs. 3–5)", "".join(figs), figures=files)
    progress.advance()

    # ---- transfer functions
    progress.describe("transfer functions (Appendix D)")
    tfs = transfer_functions(model, 5.0)
    rows = []
    for (inp, outp), info in tfs.items():
        if info.is_zero:
            rows.append([_io(inp, outp), math("0"), "—", "—", "—", "0"])
            continue
        rows.append(
            [
                _io(inp, outp),
                _tf_math(info),
                ", ".join(format_complex(p) for p in np.sort_complex(info.poles)),
                ", ".join(format_complex(z) for z in np.sort_complex(info.zeros)) or "—",
                '<span class="bad">non-minimum phase</span>' if info.non_minimum_phase else "minimum phase",
                "NMP (only M<sub>s</sub> → ψ)" if info.non_minimum_phase else "minimum phase",
            ]
        )
    yield Section(
        "transfer-functions",
        "Transfer functions at v* = 5 m/s (Appendix D)",
        html_table(
            ["input → output", "G(s)", "poles [1/s]", "zeros [1/s]", "phase", "paper (Appendix D)"],
            rows,
            caption="Appendix D: the paper finds the zero transfers and a non-minimum-phase zero only "
            "from the steering torque to the yaw angle.",
            command="appell report",
        ),
    )
    ctr = controllability(A, B, model.state_names)
    dirs = "".join(f"<li>{math(_direction_tex(line))}</li>" for line in ctr.describe_directions(model.state_names))
    yield Section(
        "controllability",
        "Controllability (section 4.2)",
        f"<p>Rank of the controllability matrix: <b>{ctr.rank}</b> of {ctr.n_states} — the linearization "
        "is not controllable, as the paper remarks. Uncontrollable directions (eigenvalue 0):</p>"
        f"<ul>{dirs}</ul>",
    )
    progress.advance()

    # ---- closed loop
    progress.describe("closed loop with gains (72)")
    lam = closed_loop_eigenvalues(closed_loop_matrix(model, PD(), 5.0), model)
    ref_cl = sorted(PAPER["closed_loop"])
    rows = [
        [math(f"\\lambda_{{{k + 1}}}"), format_complex(z), f"{r:g}", check_mark(abs(z - r) < 0.005)]
        for k, (z, r) in enumerate(zip(sorted(lam, key=lambda z: z.real), ref_cl, strict=True))
    ]
    yield Section(
        "closed-loop",
        "Closed loop with PD gains (72) = (15, 15, 30, 15, 15, 15) at v* = 5 m/s (section 4.2, eqs. 67–71)",
        html_table(
            ["eigenvalue", "ours [1/s]", "paper [1/s]", ""],
            rows,
            caption="Eq. 71: the roots of the closed-loop characteristic polynomial for the gains (72); "
            "the paper prints −0.35, −0.57, −0.93, −13.09, −119.97, −405.18.",
            command="appell analyze --speed 5 --gains 15,15,30,15,15,15",
        ),
    )
    progress.advance()

    # ---- simulations
    progress.describe("Table 3 simulations (Figs. 6-7)")
    sols, names, scenarios, data = [], [], [], []
    for k in (1, 2, 3):
        sc = load_scenario(f"table3-set{k}")
        sol = sc.run()
        sol.to_csv(out / f"table3-set{k}.csv")
        sol.to_npz(out / f"table3-set{k}.npz")
        data += [out / f"table3-set{k}.csv", out / f"table3-set{k}.npz"]
        sols.append(sol)
        scenarios.append(sc)
        names.append(f"set {k}")
    p6 = save_figure(simulation_figure(sols, names), out / "fig6_simulation", svg=True)
    p7 = save_figure(flywheel_figure(sols, names), out / "fig7_flywheels", svg=True)
    paper_t3 = {1: 1.0, 2: 8.0, 3: 15.0}
    init_rows = [
        [
            f"set {k}",
            *(f"{getattr(sc.initial, a):g}°" for a in ("theta_deg", "gamma_deg", "psi_deg")),
            f"{paper_t3[k]:g}°, {paper_t3[k]:g}°, {paper_t3[k]:g}°",
        ]
        for k, sc in enumerate(scenarios, start=1)
    ]
    rows = []
    for name, sol in zip(names, sols, strict=True):
        fs = sol.x[-1]
        rows.append(
            [
                name,
                sol.status,
                format_number(_m.degrees(fs[6])),
                format_number(_m.degrees(fs[7])),
                format_number(_m.degrees(fs[8])),
                format_number(sol["speed"][-1]),
                ", ".join(format_number(v, 3) for v in np.max(np.abs(sol.u), axis=0)),
            ]
        )
    yield Section(
        "table3",
        "Nonlinear closed-loop simulations of Table 3 (section 4.3, Figs. 6–7)",
        "<p>RK4, dt = 1 ms, 20 s, v* = 5 m/s, gains (72), initial state of eq. 73. The paper: the body "
        "returns upright, heads along +x<sub>0</sub>, and the speed Rφ′ settles at a level different "
        "from 5 m/s.</p>"
        + html_table(
            [
                "run",
                math(r"\theta_0"),
                math(r"\gamma_0"),
                math(r"\psi_0"),
                math(r"\theta_0, \gamma_0, \psi_0") + " in the paper",
            ],
            init_rows,
            caption="Table 3: initial conditions of the three runs (paper: 1°, 8°, 15°).",
            command="appell simulate table3-set1   # and table3-set2, table3-set3",
        )
        + html_table(
            [
                "run",
                "status",
                "θ(20 s) [deg]",
                "γ(20 s) [deg]",
                "ψ(20 s) [deg]",
                "Rφ′(20 s) [m/s]",
                "peak |M<sub>w</sub>|, |M<sub>b</sub>|, |M<sub>s</sub>| [N m]",
            ],
            rows,
            caption="Section 4.3: the state after 20 s (paper: upright, heading along +x<sub>0</sub>).",
        )
        + data_links(data, "Data of the runs (time histories)")
        + embed_figure(
            p6[1],
            "<b>Fig. 6</b> — tilt, balancing torque, pitch, driving torque, yaw, steering torque, "
            "trajectory of G and speed Rφ′ of the three Table 3 runs (paper: every run returns upright; "
            "larger initial angles overshoot more and need larger torques).",
            files=p6,
            command="appell simulate table3-set2",
        )
        + embed_figure(
            p7[1],
            "<b>Fig. 7</b> — flywheel rates α′ and β′ of the Table 3 runs.",
            files=p7,
            command="appell simulate table3-set2",
        ),
        figures=[*p6, *p7],
    )
    progress.advance()

    if animations:
        from appell.viz import write_html

        anims = []
        for k, sol in enumerate(sols, start=1):
            progress.describe(f"animation of set {k}")
            page = write_html(sol, out / f"table3-set{k}.html", params=model.params, fps=30)
            anims.append(
                Section(
                    f"animation-set{k}",
                    f"Set {k} ({paper_t3[k]:g}°)",
                    embed_page(page, f"animation of Table 3 set {k}")
                    + data_links([page], "The viewer on its own")
                    + f'<p class="reproduce">Reproduce this: <code>appell simulate table3-set{k} --animate</code></p>',
                )
            )
            progress.advance()
        yield Section("animations", "3D animations of the Table 3 runs", children=anims)

    # ---- beyond the paper: path following with the actuators as they are (issue #13)
    from appell.papers.cao2024.maneuvering import maneuvering_section

    yield maneuvering_section(out, progress, animations=animations)
