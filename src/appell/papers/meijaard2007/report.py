"""The bicycle benchmark's report part: Meijaard, Papadopoulos, Ruina & Schwab (2007) reproduced.

:func:`report_part` is this package's contribution to :func:`appell.report.write_report`
(``appell report --model whipple``): one section "The Whipple bicycle (Meijaard et al. 2007)"
with the parameters (Table 1), the canonical matrices ``M, C1, K0, K2`` of eq. 5.3 from the
engine's linearization beside the printed eq. A1, the lean/steer eigenvalues at several
speeds beside those of eq. 5.3 with the printed matrices, the weave and capsize speeds
beside section 6's printed 4.29238 and 6.02426 m/s, Fig. 3 (eigenvalues against speed), the
uncontrolled nonlinear runs of the shipped scenarios and, optionally, a 3D animation. Built
only on appell's public API.
"""

from __future__ import annotations

import html
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from appell.report import (
    ReportPart,
    ReportProgress,
    Section,
    check_mark,
    data_links,
    embed_image,
    embed_page,
    format_complex,
    html_table,
    parameters_section,
)

__all__ = ["EQ_A1", "HEADING", "INTRO", "PRINTED_SPEEDS", "SCENARIOS", "TITLE", "report_part", "sections"]

#: The canonical matrices printed in Meijaard 2007, eq. A1 (Table 1's benchmark bicycle).
EQ_A1: dict[str, np.ndarray] = {
    "M": np.array([[80.81722, 2.31941332208709], [2.31941332208709, 0.29784188199686]]),
    "C1": np.array([[0.0, 33.86641391492494], [-0.85035641456978, 1.68540397397560]]),
    "K0": np.array([[-80.95, -2.59951685249872], [-2.59951685249872, -0.80329488458618]]),
    "K2": np.array([[0.0, 76.59734589573222], [0.0, 2.65431523794604]]),
}
#: Section 6 of Meijaard 2007: weave and capsize speeds (m/s), as printed.
PRINTED_SPEEDS = {"weave": 4.29238, "capsize": 6.02426}
#: The shipped scenarios run for the report (Fig. 3's three regimes).
SCENARIOS = ("whipple-weave", "whipple-self-stable", "whipple-capsize")

TITLE = "appell — The Whipple bicycle: the benchmark reproduced"
HEADING = "The Whipple bicycle — Meijaard et al. (2007) reproduced with appell"
INTRO = (
    "Meijaard, Papadopoulos, Ruina, Schwab: <i>Linearized dynamics equations for the balance and steer of a "
    "bicycle: a benchmark and review</i>, Proc. R. Soc. A 463 (2007) 1955–1982. The nonlinear Whipple bicycle "
    "is derived in the implicit Gibbs–Appell form (sympy.physics.mechanics), linearized exactly (complex step) "
    "and simulated; each section names the equation, table or figure it reproduces and shows the printed value "
    "beside ours."
)


def _eig_from_canonical(mats: dict[str, np.ndarray], v: float, g: float) -> np.ndarray:
    """Eigenvalues of eq. 5.3, ``M q'' + v C1 q' + (g K0 + v^2 K2) q = 0``, by decreasing real part."""
    Minv = np.linalg.inv(mats["M"])
    A = np.block(
        [[np.zeros((2, 2)), np.eye(2)], [-Minv @ (g * mats["K0"] + v**2 * mats["K2"]), -v * Minv @ mats["C1"]]]
    )
    ev = np.linalg.eigvals(A)
    return ev[np.lexsort((-ev.imag, -ev.real))]


def report_part(*, model: str = "whipple", animations: bool = True) -> ReportPart:
    """This paper's part of the report on the Whipple bicycle.

    Parameters
    ----------
    model : str
        Registry name of the model reported on (this paper reports on ``"whipple"``).
    animations : bool
        Write and embed the 3D animation of the self-stable run.

    Returns
    -------
    ReportPart
        Title, heading, introduction and the builder of :func:`sections`.

    Raises
    ------
    InvalidInputError
        For a model other than ``"whipple"``.
    """
    if model != "whipple":
        from appell.errors import InvalidInputError

        raise InvalidInputError(f"the bicycle benchmark (meijaard2007) reports on the whipple model, not {model!r}.")
    return ReportPart(
        title=TITLE,
        heading=HEADING,
        intro=INTRO,
        steps=5 + (1 if animations else 0),
        build=lambda out, progress: sections(out, progress, animations=animations),
    )


def sections(out: Path, progress: ReportProgress | None = None, *, animations: bool = True) -> Iterator[Section]:
    """Compute the benchmark's results, write figures and runs into ``out``, yield one section.

    Parameters
    ----------
    out : Path
        Folder for ``meijaard2007_fig3.png/.svg``, ``meijaard2007_fig3.csv``, the runs
        (``whipple-*.csv``/``.npz``), ``meijaard2007_runs.png/.svg`` and the animation.
    progress : ReportProgress, optional
        Told about each of the 5 steps (6 with the animation).
    animations : bool
        Write and embed the 3D animation of the self-stable run.

    Yields
    ------
    Section
        "The Whipple bicycle (Meijaard et al. 2007)" with its sub-sections.
    """
    from appell.analysis.bicycle import bicycle_eigen_analysis
    from appell.models.bicycle import WhippleBicycle, canonical_matrices
    from appell.papers.meijaard2007.figures import run_figure
    from appell.papers.meijaard2007.plugins import speed_locus
    from appell.scenario import load_scenario
    from appell.viz.figures import save_figure

    progress = progress or ReportProgress()
    out = Path(out)
    progress.describe("deriving the Whipple bicycle (or loading the cache)")
    model = WhippleBicycle()
    g = model.params["g"]
    children: list[Section] = [parameters_section(model, "Parameters (Table 1)", id="bicycle-parameters")]
    progress.advance()

    # ---- canonical matrices, eq. A1
    progress.describe("canonical matrices (eq. A1)")
    ours = canonical_matrices(model)
    rows = []
    worst = 0.0
    for key in ("M", "C1", "K0", "K2"):
        for i in range(2):
            for j in range(2):
                a, b = float(ours[key][i, j]), float(EQ_A1[key][i, j])
                worst = max(worst, abs(a - b))
                rows.append(
                    [
                        f"{key}<sub>{i + 1}{j + 1}</sub>",
                        f"{b:.14g}",
                        f"{a:.14g}",
                        f"{abs(a - b):.1e}",
                        check_mark(abs(a - b) < 1e-10 * max(1.0, abs(b))),
                    ]
                )
    children.append(
        Section(
            "canonical-matrices",
            "Canonical matrices M, C<sub>1</sub>, K<sub>0</sub>, K<sub>2</sub> (eq. 5.3 against eq. A1)",
            "<p>From the engine's exact linearization of the nonlinear model at 0 and 1 m/s "
            "(<code>appell.models.bicycle.canonical_matrices</code>), against the values printed in eq. A1 "
            f"(14 digits). Largest difference: {worst:.1e}.</p>"
            + html_table(["entry", "eq. A1 (printed)", "ours (engine)", "|difference|", ""], rows),
        )
    )
    progress.advance()

    # ---- eigenvalues at several speeds, weave and capsize speeds, Fig. 3
    progress.describe("eigenvalues against speed (Fig. 3)")
    locus = speed_locus(model, 10.0, 201)
    locus.to_csv(out / "meijaard2007_fig3.csv")
    fig3 = save_figure(locus.figure(), out / "meijaard2007_fig3", svg=True)
    rows = []
    for v in (0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0):
        ea = bicycle_eigen_analysis(model, v)
        ref = _eig_from_canonical(EQ_A1, v, g)
        diff = float(np.max(np.abs(ea.eigenvalues - ref)))
        rows.append(
            [
                f"{v:g}",
                ", ".join(f"{m}: {format_complex(complex(z))}" for m, z in zip(ea.modes, ea.eigenvalues)),
                f"{diff:.1e}",
                check_mark(diff < 1e-8),
                "yes" if ea.stable else "no",
            ]
        )
    children.append(
        Section(
            "bicycle-eigenvalues",
            "Lean/steer eigenvalues at several speeds (eq. 5.3, section 6)",
            "<p>The four eigenvalues of the lean and steer dynamics with their mode names (weave: the complex "
            "pair; capsize: the real one nearest zero; castering: the large negative one), compared with "
            "the eigenvalues of eq. 5.3 computed from the printed eq. A1 matrices.</p>"
            + html_table(["v [m/s]", "ours: mode: λ [1/s]", "|ours − eq. A1|", "", "self-stable"], rows),
        )
    )
    speed_rows = []
    for name, ours_v in (("weave", locus.weave), ("capsize", locus.capsize)):
        printed = PRINTED_SPEEDS[name]
        speed_rows.append(
            [f"{name} speed", f"{printed:.5f}", f"{ours_v:.8f}", check_mark(bool(abs(ours_v - printed) < 5e-6))]
        )
    children.append(
        Section(
            "self-stable-speeds",
            "Weave and capsize speeds: the self-stable range (section 6)",
            html_table(["", "printed [m/s]", "ours [m/s]", ""], speed_rows)
            + f"<p>The benchmark bicycle is self-stable for v in ({locus.weave:.4f}, {locus.capsize:.4f}) m/s "
            "(<code>appell analyze --model whipple --speed 5</code>; over rider mass and trail: "
            "<code>appell study self-stable-range</code>).</p>",
        )
    )
    children.append(
        Section(
            "bicycle-fig3",
            "Eigenvalues against speed (Fig. 3)",
            embed_image(
                fig3[0],
                "Fig. 3 — real parts (black) and |imaginary parts| (grey) of the lean/steer "
                "eigenvalues against the forward speed; the self-stable range shaded",
            )
            + "<p class='note'>Data: <code>meijaard2007_fig3.csv</code> (also <code>appell locus --model "
            "whipple</code>).</p>",
            figures=fig3,
        )
    )
    progress.advance()

    # ---- nonlinear runs
    progress.describe("nonlinear runs of the shipped scenarios")
    sols, labels, rows = [], [], []
    for name in SCENARIOS:
        sc = load_scenario(name)
        sol = sc.run()
        sol.to_csv(out / f"{name}.csv")
        sol.to_npz(out / f"{name}.npz")
        summary = sol.summary()
        final = summary["final_state"]
        speed = float(sc.operating_point.values().get("speed", 5.0))
        sols.append(sol)
        labels.append(f"{name} ({speed:g} m/s)")
        rows.append(
            [
                f"<code>{html.escape(name)}</code>",
                f"{speed:g}",
                html.escape(str(summary["status"])),
                f"{summary['t_final']:.3g}",
                f"{np.degrees(final['phi']):.3f}",
                f"{np.degrees(final['delta']):.3f}",
            ]
        )
    runs = save_figure(run_figure(sols, labels), out / "meijaard2007_runs", svg=True)
    children.append(
        Section(
            "bicycle-runs",
            "Uncontrolled nonlinear runs (weave, self-stable, capsize)",
            "<p>The nonlinear model from a lean-rate kick of 0.5 rad/s, no control (<code>appell simulate "
            "whipple-self-stable</code> etc.): below the weave speed the oscillation grows and the bicycle "
            "falls; in the self-stable range it recovers; above the capsize speed it slowly leans over.</p>"
            + html_table(["scenario", "v [m/s]", "status", "t end [s]", "φ(end) [deg]", "δ(end) [deg]"], rows)
            + embed_image(runs[0], "Lean φ, steer δ and forward speed of the three runs"),
            figures=runs,
        )
    )
    progress.advance()

    if animations:
        from appell.viz import write_html

        progress.describe("animation of the self-stable run")
        page = write_html(sols[1], out / "whipple-self-stable.html", params=model.params, fps=30)
        # embedded (srcdoc), not referenced: the report alone, moved or mailed, still plays it
        children.append(
            Section(
                "bicycle-animation",
                "3D animation of the self-stable run",
                embed_page(page, "animation of the self-stable Whipple bicycle run")
                + data_links([page], "The viewer on its own")
                + '<p class="reproduce">Reproduce this: <code>appell simulate whipple-self-stable --animate</code></p>',
            )
        )
        progress.advance()

    yield Section("whipple", "The Whipple bicycle (Meijaard et al. 2007)", children=children)
