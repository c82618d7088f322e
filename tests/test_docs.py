"""The documentation site builds offline with ``mkdocs build --strict`` (API reference from the docstrings)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_mkdocs_builds_strict_offline(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "NO_PROXY": "*", "no_proxy": "*"}
    # no network: a proxy that does not exist makes any download attempt fail loudly
    env.update({"HTTP_PROXY": "http://127.0.0.1:9", "HTTPS_PROXY": "http://127.0.0.1:9"})
    site = tmp_path / "site"
    res = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-f", str(ROOT / "mkdocs.yml"), "-d", str(site)],
        capture_output=True,
        text=True,
        check=False,
        env=env,
        cwd=ROOT,
    )
    assert res.returncode == 0, res.stdout + res.stderr
    api = (site / "api" / "report" / "index.html").read_text()
    assert 'id="appell.report.write_report"' in api and 'id="appell.report.matrix_of_entries"' in api
    for page in ("howto/add-a-model", "howto/reproduce-the-paper", "report", "sweeps", "viewer"):
        assert (site / page / "index.html").exists(), page
    assert (site / "report.png").exists()


def test_every_docs_page_is_in_the_nav():
    text = (ROOT / "mkdocs.yml").read_text()
    pages = sorted(str(p.relative_to(ROOT / "docs")) for p in (ROOT / "docs").rglob("*.md"))
    assert pages and all(p in text for p in pages), [p for p in pages if p not in text]
