"""``appell report``: one self-contained HTML page assembled from sections, for any model.

The machinery here knows no model and no paper. A report is a list of :class:`Section`
objects (id, title, HTML body, sub-sections, the figure files it wrote). Where they come
from:

* by default, from the paper packages that report on the model
  (:func:`appell.registry.papers_for`): each contributes a :class:`ReportPart` (page title,
  heading, introduction and a generator of sections, with progress steps). For the
  unicycle this is the seed paper, :mod:`appell.papers.cao2024.report` (every table and
  figure labelled with the equation/figure it reproduces, the paper's printed value
  beside ours);
* or given explicitly: ``write_report(out, sections=[...])``.

It re-exports the printed equations of motion of any model (:func:`equations_text`,
:func:`equations_latex`, :func:`equations_c` of :mod:`appell.equations`: eq. 19, the
pseudo-forces of eq. 49 and ``M(q) sigma' = F`` of eq. 51), and offers the HTML helpers
the sections use (:func:`html_table`, :func:`check_mark`, :func:`embed_image`,
:func:`format_complex`, :func:`parameters_section`).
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

from appell._atomic import atomic_write_text
from appell.equations import equations_c, equations_latex, equations_text
from appell.errors import InvalidInputError
from appell.registry import PAPERS, papers_for

__all__ = [
    "CSS",
    "REPORT_FILE",
    "ReportPart",
    "ReportProgress",
    "Section",
    "check_mark",
    "data_links",
    "embed_figure",
    "embed_image",
    "embed_page",
    "equation",
    "equations_c",
    "equations_latex",
    "equations_text",
    "format_complex",
    "format_number",
    "html_table",
    "math",
    "matrix_of_entries",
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
        Anchor of the section (``report.html#<id>``); letters, digits, ``-`` and ``_``.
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

    def render(self, level: int = 2, number: str = "") -> str:
        """The section as HTML: ``<h{level} id=...>`` heading, body, then the sub-sections.

        Parameters
        ----------
        level : int
            Heading level of this section (sub-sections one lower, at most 6).
        number : str
            Section number shown before the title (``"3"``, ``"3.1"``); none when empty.
            Sub-sections are numbered ``number.1``, ``number.2``, ...
        """
        level = min(level, 6)
        no = f'<span class="secno">{number}</span> ' if number else ""
        head = f'<h{level} id="{self.id}">{no}{self.title}</h{level}>'
        kids = "".join(
            c.render(level + 1, f"{number}.{k}" if number else "") for k, c in enumerate(self.children, start=1)
        )
        return head + self.html + kids

    def toc(self, number: str = "") -> str:
        """One entry of the table of contents (``<li><a href="#id">``), with the sub-sections."""
        no = f'<span class="secno">{number}</span> ' if number else ""
        kids = "".join(c.toc(f"{number}.{k}" if number else "") for k, c in enumerate(self.children, start=1))
        return f'<li><a href="#{self.id}">{no}{self.title}</a>' + (f"<ol>{kids}</ol>" if kids else "") + "</li>"

    def all_figures(self) -> list[Path]:
        """The figure files of this section and of its sub-sections."""
        return [*self.figures, *(f for c in self.children for f in c.all_figures())]


class ReportProgress:
    """Progress of a report shown on a rich console (or nowhere).

    Section builders call :meth:`describe` when a step starts and :meth:`advance` when it
    ends.

    Parameters
    ----------
    progress : rich.progress.Progress or appell.progress.PlainProgress, optional
        The progress display (:func:`appell.progress.make_progress`); ``None`` shows nothing.
    task : int, optional
        The task of ``progress`` that the steps advance (from its ``add_task``).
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
#: File name of the report (one self-contained page; its data files lie beside it).
REPORT_FILE = "report.html"

#: The page's style sheet.
CSS = """
body{font-family:system-ui,sans-serif;max-width:1150px;margin:2em auto;padding:0 1em;color:#222;line-height:1.45}
h1{font-size:1.7em} h2{border-bottom:1px solid #ccc;padding-bottom:.2em;margin-top:2em}
.secno{color:#666;margin-right:.3em}
nav.toc{background:#f7f7f7;border:1px solid #ddd;padding:.4em 1.2em;margin:1em 0}
nav.toc ol{margin:.2em 0;padding-left:1.4em;list-style:none} nav.toc li{margin:.1em 0} nav.toc a{text-decoration:none}
table{border-collapse:collapse;margin:.6em 0} td,th{border:1px solid #bbb;padding:.25em .6em;
text-align:right} th{background:#f2f2f2} td:first-child,th:first-child{text-align:left}
table caption{caption-side:top;text-align:left;font-size:.9em;color:#444;padding:.2em 0}
.ok{color:#137333;font-weight:600} .bad{color:#b3261e;font-weight:600}
pre{background:#f7f7f7;padding:.7em;overflow-x:auto;font-size:.8em;max-height:28em}
img,figure svg{max-width:100%;height:auto} figure{margin:1em 0}
figcaption{font-size:.9em;color:#444} .note{font-size:.9em;color:#555}
.reproduce{font-size:.85em;color:#444;margin:.2em 0 1.2em} .reproduce code{background:#f2f2f2;padding:.1em .3em}
.eq{overflow-x:auto;margin:.5em 0} .eqlist .eq{margin:.3em 0}
math[display=block]{margin:.4em 0} math{font-size:1.05em} td math,.eq mtd{math-style:normal}
mtable.matrix{border-left:1.5px solid #333;border-right:1.5px solid #333;border-radius:5px;padding:0 .35em}
iframe{width:100%;height:640px;border:1px solid #ccc}
"""


def math(latex: str, *, display: bool = False) -> str:
    """LaTeX rendered as MathML (``latex2mathml``), which browsers draw natively, offline.

    Parameters
    ----------
    latex : str
        The formula (no ``$``).
    display : bool
        A block (``display="block"``) or inline formula.

    Returns
    -------
    str
        A ``<math>`` element.
    """
    from latex2mathml.converter import convert

    return convert(latex, display="block" if display else "inline")


def _terms_latex(expr: Any) -> list[str]:
    """The terms of a sum as LaTeX, each with its sign (``+ a``, ``- b``), in printing order."""
    import sympy as sm

    expr = sm.sympify(expr)
    if not isinstance(expr, sm.Add):
        return [sm.latex(expr)]
    out = []
    for k, term in enumerate(expr.as_ordered_terms()):
        neg = term.could_extract_minus_sign()
        body = sm.latex(-term if neg else term)
        out.append(("- " if neg else ("+ " if k else "")) + body)
    return out


def equation(lhs: str, rhs: Any, *, width: int = 140, number: str | None = None) -> str:
    """A displayed equation ``lhs = rhs`` as MathML, a long right-hand side broken between terms.

    Parameters
    ----------
    lhs : str
        Left-hand side, as LaTeX.
    rhs : sympy expression or str
        Right-hand side: a sympy expression (broken after terms once a line holds about
        ``width`` characters of LaTeX) or a LaTeX string (kept on one line).
    width : int
        LaTeX characters per line, roughly.
    number : str, optional
        Equation tag shown at the right, e.g. ``"52"``.

    Returns
    -------
    str
        ``<div class="eq">`` holding one ``<math display="block">``.
    """
    terms = [rhs] if isinstance(rhs, str) else _terms_latex(rhs)
    lines: list[str] = []
    for t in terms:
        if lines and len(lines[-1]) + len(t) <= width:
            lines[-1] += " " + t
        else:
            lines.append(t)
    if len(lines) == 1:
        tex = f"{lhs} = {lines[0]}"
    else:
        rows = [f"{lhs} = & {lines[0]}"] + [f"& {line}" for line in lines[1:]]
        tex = r"\begin{array}{rl} " + r" \\ ".join(rows) + r" \end{array}"
    tag = f'<span class="note" style="float:right">({html.escape(number)})</span>' if number else ""
    return f'<div class="eq">{tag}{math(tex, display=True)}</div>'


def matrix_of_entries(name: str, matrix: Any, *, entry: str | None = None, width: int = 140) -> str:
    """A symbolic matrix the way a paper prints it: named entries, then each entry below.

    ``M = [[M_11, 0, M_13], ...]`` with a zero where the entry vanishes and ``M_ji`` shown
    for a symmetric matrix's lower triangle; then one displayed equation per distinct
    nonzero entry.

    Parameters
    ----------
    name : str
        LaTeX of the matrix's name, e.g. ``"M(q)"``.
    matrix : sympy.Matrix
    entry : str, optional
        LaTeX of the entries' letter (default: ``name`` up to its first ``(``).
    width : int
        Passed to :func:`equation`.

    Returns
    -------
    str
        HTML: the matrix, then the list of entries (``<div class="eqlist">``).
    """
    import sympy as sm

    letter = entry or name.split("(")[0]
    n, m = matrix.shape
    symmetric = n == m and sm.simplify(matrix - matrix.T) == sm.zeros(n, m)
    cells, listed = [], []
    for i in range(n):
        row = []
        for j in range(m):
            e = matrix[i, j]
            if e == 0:
                row.append("0")
            elif symmetric and j < i:
                row.append(f"{letter}_{{{j + 1}{i + 1}}}")
            else:
                row.append(f"{letter}_{{{i + 1}{j + 1}}}")
                listed.append((i, j, e))
        cells.append(" & ".join(row))
    tex = rf"{name} = \left[\begin{{matrix}} " + r" \\ ".join(cells) + r" \end{matrix}\right]"
    entries = "".join(equation(f"{letter}_{{{i + 1}{j + 1}}}", e, width=width) for i, j, e in listed)
    # the brackets as borders of the table: without a math font the browser cannot stretch "["
    shown = math(tex, display=True)
    shown = re.sub(r'<mo stretchy="true" fence="true" form="(prefix|postfix)">[\[\]]</mo>', "", shown)
    shown = shown.replace("<mtable>", '<mtable class="matrix">', 1)
    note = f" ({letter}<sub>ji</sub> = {letter}<sub>ij</sub>: symmetric)" if symmetric else ""
    return (
        f'<div class="eq">{shown}</div>'
        f'<p class="note">with the nonzero entries{note}:</p><div class="eqlist">{entries}</div>'
    )


def format_number(x: float, digits: int = 4, *, significant: bool = False) -> str:
    """``x`` with ``digits`` decimals (or significant digits), never ``-0`` or ``-0.0000``.

    Parameters
    ----------
    x : float
    digits : int
        Decimals (``f`` format), or significant digits when ``significant`` (``g`` format).
    significant : bool
        Use ``g`` formatting.

    Returns
    -------
    str
        The number; a value that rounds to zero shows without a sign.
    """
    text = f"{x:.{digits}{'g' if significant else 'f'}}"
    if text.startswith("-") and float(text) == 0.0:
        text = text[1:]
    return text


def data_links(paths: Iterable[Path], label: str = "data") -> str:
    """``<p>`` with links to data files written beside the report (CSV, NPZ, SVG, ...).

    Parameters
    ----------
    paths : iterable of Path
        The data files, beside the report (linked by file name).
    label : str, optional
        Text before the links.
    """
    links = ", ".join(f'<a href="{html.escape(Path(p).name)}" download>{html.escape(Path(p).name)}</a>' for p in paths)
    return f'<p class="note">{html.escape(label)}: {links}</p>'


def _reproduce(command: str | None) -> str:
    if not command:
        return ""
    return f'<p class="reproduce">Reproduce this: <code>{html.escape(command)}</code></p>'


def embed_figure(svg: Path, caption: str, *, files: Sequence[Path] = (), command: str | None = None) -> str:
    """A ``<figure>`` with the SVG ``svg`` inline, its caption, links to its files and a command.

    Parameters
    ----------
    svg : Path
        The SVG (as written by :func:`appell.viz.figures.save_figure`); inlined, so the
        page needs no other file to show it.
    caption : str
        Caption as HTML (our markup), e.g. naming the paper's figure and printed value.
    files : sequence of Path
        Files to link (the PNG, the SVG, the data behind the figure).
    command : str, optional
        The command that reproduces the figure (shown under it).
    """
    text = Path(svg).read_text(encoding="utf-8")
    start = text.find("<svg")
    body = text[start:]
    label = html.escape(re.sub(r"<[^>]+>", "", caption), quote=True)
    body = body.replace("<svg ", f'<svg role="img" aria-label="{label}" ', 1)
    links = ""
    if files:
        links = (
            " Files: "
            + ", ".join(f'<a href="{html.escape(Path(p).name)}">{html.escape(Path(p).name)}</a>' for p in files)
            + "."
        )
    return f"<figure>{body}<figcaption>{caption}{links}</figcaption></figure>" + _reproduce(command)


def embed_page(page: Path, title: str) -> str:
    """Another HTML page (e.g. a 3D viewer of :func:`appell.viz.write_html`) embedded as ``<iframe srcdoc>``.

    Parameters
    ----------
    page : Path
        The HTML page to embed.
    title : str
        The frame's title (for screen readers).
    """
    text = Path(page).read_text(encoding="utf-8")
    return (
        f'<iframe title="{html.escape(title, quote=True)}" srcdoc="{html.escape(text, quote=True)}" '
        'loading="lazy"></iframe>'
    )


def html_table(
    header: Sequence[str], rows: Iterable[Sequence[Any]], *, caption: str | None = None, command: str | None = None
) -> str:
    """An HTML table; cells are inserted as given (our own markup, not user text).

    Parameters
    ----------
    header : sequence of str
        Column headings.
    rows : iterable of sequences
        The cells; a row shorter than the header is an error (cells would land in the
        wrong column).
    caption : str, optional
        ``<caption>`` (HTML), e.g. naming the paper's table or equation.
    command : str, optional
        The command that reproduces the table (shown under it).
    """
    h = "".join(f"<th>{c}</th>" for c in header)
    body = []
    for r in rows:
        if len(r) != len(header):
            raise InvalidInputError(f"table row {list(r)!r} has {len(r)} cells for {len(header)} columns.")
        body.append("<tr>" + "".join(f"<td>{c}</td>" for c in r) + "</tr>")
    cap = f"<caption>{caption}</caption>" if caption else ""
    return f"<table>{cap}<tr>{h}</tr>{''.join(body)}</table>" + _reproduce(command)


def check_mark(ok: bool) -> str:
    """``✓ matches`` (green) or ``✗ differs`` (red): our value against the reference."""
    return '<span class="ok">✓ matches</span>' if ok else '<span class="bad">✗ differs</span>'


def embed_image(path: Path, caption: str) -> str:
    """A ``<figure>`` embedding the PNG ``path`` as a data URL, with its caption and file name.

    Parameters
    ----------
    path : Path
        The PNG file.
    caption : str
        The figure's caption (also its ``alt`` text).
    """
    data = base64.b64encode(Path(path).read_bytes()).decode()
    return (
        f'<figure><img alt="{html.escape(caption)}" src="data:image/png;base64,{data}">'
        f"<figcaption>{html.escape(caption)} (file: {Path(path).name})</figcaption></figure>"
    )


def format_complex(z: complex) -> str:
    """``a`` for a real number, ``a ± bi`` otherwise, four decimals, never ``-0.0000``."""
    if abs(z.imag) < 1e-9 * max(1.0, abs(z)):
        return format_number(z.real)
    return f"{format_number(z.real)} {'+' if z.imag >= 0 else '−'} {abs(z.imag):.4f}i"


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
    import sympy as sm

    def unit(u: str) -> str:
        return html.escape(u).replace("^2", "²").replace("^3", "³").replace("^-1", "⁻¹")

    rows = [
        [
            f"{math(sm.latex(sm.Symbol(n)))} <code>{html.escape(n)}</code>",
            f"{v:g}",
            unit(u),
            f'<span style="display:block;text-align:left">{html.escape(d)}</span>',
        ]
        for n, v, u, d in model.describe_parameters()
    ]
    return Section(id, title, html_table(["parameter", "value", "unit", "description"], rows))


def render_page(sections: Sequence[Section], *, title: str, heading: str, intro: str, numbered: bool = True) -> str:
    """The whole HTML page: ``<title>``, style, ``<h1>``, introduction, contents and the sections.

    Parameters
    ----------
    sections : sequence of Section
        In order; numbered 1, 2, ... (sub-sections 1.1, ...) when ``numbered``.
    title, heading, intro : str
        Page title (text), ``<h1>`` (text) and introduction (HTML).
    numbered : bool
        Number the sections and the table of contents.
    """
    nums = [str(k) if numbered else "" for k in range(1, len(sections) + 1)]
    toc = "".join(s.toc(n) for s, n in zip(sections, nums))
    return (
        "<!DOCTYPE html><html lang='en'><head><meta charset='utf-8'>"
        "<meta name='viewport' content='width=device-width, initial-scale=1'>"
        f"<title>{html.escape(title)}</title>"
        f"<style>{CSS}</style></head><body>"
        f"<h1>{html.escape(heading)}</h1>"
        f"<p>{intro}</p>"
        f'<nav class="toc" id="contents" aria-label="Contents"><b>Contents</b><ol>{toc}</ol></nav>'
        + "".join(s.render(2, n) for s, n in zip(sections, nums))
        + "</body></html>"
    )


# --------------------------------------------------------------------- write_report
def _parts_for(model: str, animations: bool) -> list[ReportPart]:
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
    """Assemble the report's sections and write ``out/report.html`` (its data files beside it).

    Parameters
    ----------
    out : Path
        Folder to write into (created).
    model : str
        Registry name of the model; without ``sections``, the sections of every paper
        package that reports on it (:func:`appell.registry.papers_for`): for the unicycle,
        the seed paper's sections (equations, Appendix B, eigenvalues, Figs. 3–7, ...).
    sections : sequence of Section or ReportPart, optional
        The report's content instead: finished sections, or parts to build into ``out``.
    console : rich.console.Console, optional
        Where progress is shown: a live bar on a terminal, one line per step otherwise
        (:func:`appell.progress.make_progress`).
    animations : bool
        Passed to the paper packages (embed the 3D animations of their runs).
    title, heading, intro : str, optional
        Page title, ``<h1>`` and introduction; default: those of the first part, or
        generic ones naming the model.

    Returns
    -------
    Path
        The HTML file (``out/report.html``): one self-contained page (figures, equations
        and animations embedded), linking to the data files in ``out``.

    Raises
    ------
    InvalidInputError
        When no sections are given and no paper package reports on ``model``.
    """
    from appell.progress import make_progress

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
    with make_progress(console) as progress:
        task = progress.add_task("report", total=max(1, sum(p.steps for p in parts)))
        reporter = ReportProgress(progress, task)
        for item in items:
            if isinstance(item, Section):
                built.append(item)
            else:
                built.extend(item.build(out, reporter))
        reporter.describe(f"writing {REPORT_FILE}")
    elapsed = time.perf_counter() - started
    text = intro if intro is not None else (first.intro if first else f"Results for the model <code>{model}</code>.")
    page = render_page(
        built,
        title=title or (first.title if first else f"appell — {model}"),
        heading=heading or (first.heading if first else f"appell report: {model}"),
        intro=f"{text} Generated in {elapsed:.1f} s.",
    )
    index = out / REPORT_FILE
    atomic_write_text(index, page)
    return index


def __getattr__(name: str) -> Any:
    # backward compatibility: the seed paper's printed values moved with its report sections
    if name == "PAPER":
        return importlib.import_module("appell.papers.cao2024.report").PAPER
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
