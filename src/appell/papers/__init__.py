"""Paper packages: what is specific to one publication, built only on appell's public API.

Each paper package (``appell.papers.<key>``) holds the scenario files
(``scenarios/*.toml``) and sweep files (``sweeps/*.toml``) of the paper, the studies
built on them, the figure styles of its figures, and the sections the report
(:func:`appell.report.write_report`) shows for the models it reports on. The index, which
names the packages and the models they report on without importing them, is
:mod:`appell.registry` (re-exported here); a package is imported only when it is asked for.

A paper package provides, at module level:

``MODELS`` : tuple of str
    Registry names (:mod:`appell.models.registry`) of the models it reports on.
``report_part(*, model, animations)`` : callable
    Its contribution to the report, an :class:`appell.report.ReportPart`.
``STUDIES`` : dict of str to callable, optional
    Named studies (``appell study NAME``).

Examples
--------
>>> from appell.papers import papers_for
>>> [p.__name__ for p in papers_for("unicycle")]
['appell.papers.cao2024']
"""

from __future__ import annotations

# the index lives low in the stack (appell.registry), so that the layers below the paper
# packages find them without importing this package; its names stay importable from here
from appell.registry import PAPERS, PaperEntry, all_studies, load_plugins, paper, papers_for, shipped_files

__all__ = ["PAPERS", "PaperEntry", "all_studies", "load_plugins", "paper", "papers_for", "shipped_files"]
