"""``appell report``: one self-contained HTML page assembled from sections, for any model.

The machinery here knows no model and no paper. A report is a list of :class:`Section`
objects (id, title, HTML body, sub-sections, the figure files it wrote). Where they come
from:

* by default, from the paper packages that report on the model
  (:func:`appell.papers.papers_for`): each contributes a :class:`ReportPart` (page title,
  heading, introduction and a generator of sections, with progress steps). For the
  unicycle this is the seed paper, :mod:`appell.papers.cao2024.report` (every table and
  figure labelled with the equation/figure it reproduces, the paper's printed value
  beside ours);
* or given explicitly: ``write_report(out, sections=[...])``.

It also prints the equations of motion of any model (:func:`equations_text`,
:func:`equations_latex`, :func:`equations_c`: eq. 19, the pseudo-forces of eq. 49 and
``M(q) sigma' = F`` of eq. 51 from :meth:`appell.models.base.Model.symbolic`), and
offers the HTML helpers the sections use (:func:`html_table`, :func:`check_mark`,
:func:`embed_image`, :func:`format_complex`, :func:`parameters_section`).
"""

from __future__ import annotations

import base64
import html
import importlib
import re
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from appell.errors import InvalidInputError

__all__ = [
    "CSS",
    "ReportPart",
    "ReportProgress",
    "Section",
    "check_mark",
    "embed_image",
    "equations_c",
    "equations_latex",
    "equations_text",
    "format_complex",
    "html_table",
    "parameters_section",
    "render_page",
    "write_report",
]


# --------------------------------------------------------------------- sections
@dataclass
class Section:
    """One section of the report.

    Parameters
    ----------
    id : str
        Anchor of the section (``index.html#<id>``); letters, digits, ``-`` and ``_``.
    title : str
        Heading, as HTML (our own markup such as ``v*<sub>cr</sub>``, not user text).
    html : str
        Body, as HTML, placed after the heading.
    children : sequence of Section
        Sub-sections, rendered after the body one heading level lower.
    figures : sequence of Path
        The figure files the section wrote (embedded in ``html`` or linked from it).
    """

    id: str
    title: str
    html: str = ""
    children: Sequence[Section] = ()
    figures: Sequence[Path] = ()

    def __post_init__(self) -> None:
        if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_-]*", self.id):
            raise InvalidInputError(f"section id {self.id!r}: use letters, digits, '-' and '_' (a letter first).")

    def render(self, level: int = 2) -> str:
        """The section as HTML: ``<h{level} id=...>`` heading, body, then the sub-sections."""
        level = min(level, 6)
        head = f'<h{level} id="{self.id}">{self.title}</h{level}>'
        return head + self.html + "".join(c.render(level + 1) for c in self.children)

    def all_figures(self) -> list[Path]:
        """The figure files of this section and of its sub-sections."""
        return [*self.figures, *(f for c in self.children for f in c.all_figures())]


class ReportProgress:
    """Progress of a report shown on a rich console (or nowhere).

    Section builders call :meth:`describe` when a step starts and :meth:`advance` when it
    ends.
    """

    def __init__(self, progress: Any = None, task: Any = None) -> None:
        self._progress = progress
        self._task = task

    def describe(self, text: str) -> None:
        """Show ``text`` as the current step."""
        if self._progress is not None:
            self._progress.update(self._task, description=text)

    def advance(self, steps: int = 1) -> None:
        """Count ``steps`` steps as done."""
        if self._progress is not None:
            self._progress.advance(self._task, steps)


@dataclass(frozen=True)
class ReportPart:
    """What one source (a paper package) contributes to a report.

    Parameters
    ----------
    title : str
        Text of the page's ``<title>`` (when this part comes first).
    heading : str
        Text of the page's ``<h1>``.
    intro : str
        HTML of the introduction paragraph (the generation time is appended).
    steps : int
        Progress steps :attr:`build` reports.
    build : callable
        ``build(out, progress)`` writes the part's files into ``out`` and returns (or
        yields) its :class:`Section` objects; ``progress`` is a :class:`ReportProgress`.
    """

    title: str
    heading: str
    intro: str
    steps: int
    build: Callable[[Path, ReportProgress], Iterable[Section]]


# --------------------------------------------------------------------- html helpers
#: The page's style sheet.
CSS = """
body{font-family:system-ui,sans-serif;max-width:1150px;margin:2em auto;padding:0 1em;color:#222}
h1{font-size:1.7em} h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:2em}
table{border-collapse:collapse;margin:.6em 0} td,th{border:1px solid #bbb;padding:.25em .6em;
text-align:right} th{background:#f2f2f2} td:first-child,th:first-child{text-align:left}
.ok{color:#137333;font-weight:600} .bad{color:#b3261e;font-weight:600}
pre{background:#f7f7f7;padding:.7em;overflow-x:auto;font-size:.8em;max-height:28em}
img{max-width:100%;border:1px solid #ddd} figure{margin:1em 0} figcaption{font-size:.9em;color:#555}
.note{font-size:.9em;color:#555} iframe{width:100%;height:640px;border:1px solid #ccc}
"""


def html_table(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    """An HTML table; cells are inserted as given (our own markup, not user text)."""
    h = "".join(f"<th>{c}</th>" for c in header)
    body = "".join("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>" for r in rows)
    return f"<table><tr>{h}</tr>{body}</table>"


def check_mark(ok: bool) -> str:
    """``✓ matches`` (green) or ``✗ differs`` (red): our value against the reference."""
    return '<span class="ok">✓ matches</span>' if ok else '<span class="bad">✗ differs</span>'


def embed_image(path: Path, caption: str) -> str:
    """A ``<figure>`` embedding the PNG ``path`` as a data URL, with its caption and file name."""
    data = base64.b64encode(Path(path).read_bytes()).decode()
    return (
        f'<figure><img alt="{html.escape(caption)}" src="data:image/png;base64,{data}">'
        f"<figcaption>{html.escape(caption)} (file: {Path(path).name})</figcaption></figure>"
    )


def format_complex(z: complex) -> str:
    """``a`` for a real number, ``a ± bi`` otherwise, four decimals."""
    if abs(z.imag) < 1e-9 * max(1.0, abs(z)):
        return f"{z.real:.4f}"
    return f"{z.real:.4f} {'+' if z.imag >= 0 else '−'} {abs(z.imag):.4f}i"


def parameters_section(model: Any, title: str = "Parameters", id: str = "parameters") -> Section:
    """The table of a model's parameters (name, value, unit, description).

    Parameters
    ----------
    model : appell.models.base.Model
        The instance whose values are shown (:meth:`~appell.models.base.Model.describe_parameters`).
    title : str
        Heading, e.g. ``"Parameters (Table 2)"``.
    id : str
        Anchor.
    """
    rows = [[f"<code>{n}</code>", f"{v:g}", u, d] for n, v, u, d in model.describe_parameters()]
    return Section(id, title, html_table(["parameter", "value", "unit", "description"], rows))


def render_page(sections: Sequence[Section], *, title: str, heading: str, intro: str) -> str:
    """The whole HTML page: ``<title>``, style, ``<h1>``, introduction and the sections."""
    return (
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        f"<title>{html.escape(title)}</title>"
        f"<style>{CSS}</style></head><body>"
        f"<h1>{html.escape(heading)}</h1>"
        f"<p>{intro}</p>" + "".join(s.render() for s in sections) + "</body></html>"
    )


# --------------------------------------------------------------------- write_report
def _parts_for(model: str, animations: bool) -> list[ReportPart]:
    from appell.papers import PAPERS, papers_for

    packages = papers_for(model)
    if not packages:
        raise InvalidInputError(
            f"no paper package reports on model {model!r} (papers: "
            + ", ".join(f"{k} ({', '.join(e.models)})" for k, e in PAPERS.items())
            + "); pass the sections explicitly."
        )
    return [pkg.report_part(model=model, animations=animations) for pkg in packages]


def write_report(
    out: Path,
    *,
    model: str = "unicycle",
    sections: Sequence[Section | ReportPart] | None = None,
    console: Any = None,
    animations: bool = True,
    title: str | None = None,
    heading: str | None = None,
    intro: str | None = None,
) -> Path:
    """Assemble the report's sections and write ``out/index.html`` (plus their files).

    Parameters
    ----------
    out : Path
        Folder to write into (created).
    model : str
        Registry name of the model; without ``sections``, the sections of every paper
        package that reports on it (:func:`appell.papers.papers_for`): for the unicycle,
        the seed paper's sections (equations, Appendix B, eigenvalues, Figs. 3–7, ...).
    sections : sequence of Section or ReportPart, optional
        The report's content instead: finished sections, or parts to build into ``out``.
    console : rich.console.Console, optional
        Where progress is shown.
    animations : bool
        Passed to the paper packages (embed the 3D animations of their runs).
    title, heading, intro : str, optional
        Page title, ``<h1>`` and introduction; default: those of the first part, or
        generic ones naming the model.

    Returns
    -------
    Path
        The HTML file (``out/index.html``).

    Raises
    ------
    InvalidInputError
        When no sections are given and no paper package reports on ``model``.
    """
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    items: list[Section | ReportPart] = list(sections) if sections is not None else list(_parts_for(model, animations))
    for item in items:
        if not isinstance(item, Section | ReportPart):
            raise InvalidInputError(f"report sections must be Section or ReportPart objects, got {item!r}.")
    parts = [p for p in items if isinstance(p, ReportPart)]
    first = parts[0] if parts else None
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()
    built: list[Section] = []
    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TimeElapsedColumn(),
        console=console,
        disable=console is None,
    ) as progress:
        task = progress.add_task("report", total=max(1, sum(p.steps for p in parts)))
        reporter = ReportProgress(progress, task)
        for item in items:
            if isinstance(item, Section):
                built.append(item)
            else:
                built.extend(item.build(out, reporter))
    elapsed = time.perf_counter() - started
    text = intro if intro is not None else (first.intro if first else f"Results for the model <code>{model}</code>.")
    page = render_page(
        built,
        title=title or (first.title if first else f"appell — {model}"),
        heading=heading or (first.heading if first else f"appell report: {model}"),
        intro=f"{text} Generated in {elapsed:.1f} s.",
    )
    index = out / "index.html"
    index.write_text(page, encoding="utf-8")
    return index


# --------------------------------------------------------------------- equations
def _model_class(model: Any) -> Any:
    from appell.models.registry import DEFAULT_MODEL, model_class

    if model is None:
        return model_class(DEFAULT_MODEL)
    if isinstance(model, str):
        return model_class(model)
    return model if isinstance(model, type) else type(model)


def equations_text(model: Any = None) -> str:
    """Kinematic equations (eq. 19), pseudo-forces (eq. 49) and Appell equations (eqs. 50–51) as text.

    Parameters
    ----------
    model : Model class, instance or registry name, optional
        Whose equations (default: the default model, the unicycle).
    """
    import sympy as sm

    sym = _model_class(model).symbolic()
    n = len(sym.sigma)
    lines = [
        f"# det of the kinematic system (eq. 18), rows sigma1..{n} then the constraints: "
        f"{sm.sstr(sym.kinematic_determinant)}",
        "",
        "# Kinematic equations q' = W(q) sigma (eq. 19)",
    ]
    for q, e in zip(sym.q, sym.qdot, strict=True):
        lines.append(f"d{q}/dt = {sm.sstr(e)}")
    lines.append("")
    lines.append("# Pseudo-forces Pi (eq. 49)")
    for i, e in enumerate(sym.pseudo_forces):
        lines.append(f"Pi_{i + 1} = {sm.sstr(e)}")
    lines.append("")
    lines.append("# Appell equations M(q) sigma' = F(q, sigma, u) (eqs. 50-51)")
    for i in range(n):
        for j in range(n):
            if sym.mass_matrix[i, j] != 0:
                lines.append(f"M[{i + 1},{j + 1}] = {sm.sstr(sym.mass_matrix[i, j])}")
    for i in range(n):
        lines.append(f"F[{i + 1}] = {sm.sstr(sym.forcing[i])}")
    return "\n".join(lines) + "\n"


def equations_latex(model: Any = None) -> str:
    """The equations of :func:`equations_text` as LaTeX (``align`` environments)."""
    import sympy as sm

    sym = _model_class(model).symbolic()
    out = ["% Kinematic equations (eq. 19)", r"\begin{align}"]
    rows = [rf"\dot{{{sm.latex(q)}}} &= {sm.latex(e)}" for q, e in zip(sym.q, sym.qdot, strict=True)]
    out.append(" \\\\\n".join(rows))
    out += [r"\end{align}", "% Pseudo-forces (eq. 49)", r"\begin{align}"]
    out.append(" \\\\\n".join(rf"\Pi_{{{i + 1}}} &= {sm.latex(e)}" for i, e in enumerate(sym.pseudo_forces)))
    out += [r"\end{align}", "% Appell equations M(q) sigma' = F (eqs. 50-51)", r"\begin{equation}"]
    out.append(r"M(q) = " + sm.latex(sym.mass_matrix))
    out += [r"\end{equation}", r"\begin{align}"]
    out.append(" \\\\\n".join(rf"F_{{{i + 1}}} &= {sm.latex(e)}" for i, e in enumerate(sym.forcing)))
    out.append(r"\end{align}")
    return "\n".join(out) + "\n"


def equations_c(model: Any = None) -> str:
    """C code (sympy's C99 printer with CSE) of M(q), F(q, sigma, u) and q' = W(q) sigma.

    The function is ``void appell_<model name>(x, u, p, M, F, qd)`` with the state, the
    inputs and the parameters in the model's order.
    """
    import sympy as sm
    from sympy.printing.c import C99CodePrinter

    cls = _model_class(model)
    sym = cls.symbolic()
    printer = C99CodePrinter()
    exprs = list(sym.mass_matrix) + list(sym.forcing) + list(sym.qdot)
    reps, reduced = sm.cse(exprs, symbols=sm.numbered_symbols("c"))
    n, nq = len(sym.sigma), len(sym.q)
    fname = "appell_" + re.sub(r"\W", "_", cls.name)
    lines = [
        f"/* Generated by appell: the Appell equations M sigma' = F and q' = W sigma of {cls.name}.",
        " * x: state, u: inputs, p: parameters (the model's order:",
        f" *   x = ({', '.join(str(s) for s in sym.state)}),",
        f" *   u = ({', '.join(str(s) for s in sym.inputs)}),",
        f" *   p = ({', '.join(str(s) for s in sym.params)})).",
        f" * Outputs: M (row-major {n}x{n}), F ({n}), qd ({nq}). */",
        "#include <math.h>",
        f"void {fname}(const double *x, const double *u, const double *p,",
        " " * (len(fname) + 6) + "double *M, double *F, double *qd) {",
    ]
    for i, s in enumerate(sym.state):
        lines.append(f"    const double {s} = x[{i}];")
    for i, s in enumerate(sym.inputs):
        lines.append(f"    const double {s} = u[{i}];")
    for i, s in enumerate(sym.params):
        lines.append(f"    const double {s} = p[{i}];")
    for s, e in reps:
        lines.append(f"    const double {s} = {printer.doprint(e)};")
    for k, e in enumerate(reduced):
        if k < n * n:
            target = f"M[{k}]"
        elif k < n * n + n:
            target = f"F[{k - n * n}]"
        else:
            target = f"qd[{k - n * n - n}]"
        lines.append(f"    {target} = {printer.doprint(e)};")
    lines.append("}")
    return "\n".join(lines) + "\n"


def __getattr__(name: str) -> Any:
    # backward compatibility: the seed paper's printed values moved with its report sections
    if name == "PAPER":
        return importlib.import_module("appell.papers.cao2024.report").PAPER
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
