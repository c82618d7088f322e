"""Headless Chromium for the real-browser tests (``@pytest.mark.browser``).

Debian's ``chromium`` is driven by Python Playwright (Playwright's own browser download
does not work here; CI installs the Debian package in ``.ci/run``). WebGL runs on
SwiftShader, the software rasterizer, because the GPU is disabled.

If chromium or Playwright is missing or chromium cannot start, the calling test FAILS
with a message that says what to install; it is never skipped.

Examples
--------
>>> from browser import launch
>>> with launch() as session:                            # doctest: +SKIP
...     session.page.goto(path.as_uri())
...     assert not session.console_errors()
...     assert not session.external_requests()
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

__all__ = ["CHROMIUM_ARGS", "BrowserSession", "chromium_path", "launch"]

#: Flags for a headless, offline, software-rendered chromium (WebGL via SwiftShader).
CHROMIUM_ARGS: tuple[str, ...] = (
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--enable-unsafe-swiftshader",
    "--use-angle=swiftshader",
)

#: URL schemes a self-contained page may load (the page itself and inline blobs/data).
LOCAL_SCHEMES: tuple[str, ...] = ("file:", "blob:", "data:", "about:")


def chromium_path() -> Path:
    """The chromium executable: ``$APPELL_CHROMIUM``, else ``/usr/bin/chromium``, else PATH.

    Fails the calling test (not a skip) when none is found.
    """
    candidates = [os.environ.get("APPELL_CHROMIUM"), "/usr/bin/chromium", shutil.which("chromium")]
    for c in candidates:
        if c and Path(c).is_file() and os.access(c, os.X_OK):
            return Path(c)
    pytest.fail(
        "browser test: Debian's chromium was not found at /usr/bin/chromium (nor on PATH or in "
        "$APPELL_CHROMIUM). Install it with `apt-get update && apt-get install -y chromium` "
        "(.ci/run does this in CI).",
        pytrace=False,
    )


@dataclass
class BrowserSession:
    """A page plus everything it reported.

    Attributes
    ----------
    page : playwright.sync_api.Page
    console : list of (type, text)
        Console messages (``"error"``, ``"warning"``, ``"log"``, ...).
    page_errors : list of str
        Uncaught exceptions in the page.
    requests : list of str
        URL of every request the page made.
    """

    page: Any
    console: list[tuple[str, str]] = field(default_factory=list)
    page_errors: list[str] = field(default_factory=list)
    requests: list[str] = field(default_factory=list)

    def console_errors(self) -> list[str]:
        """Console errors and uncaught exceptions."""
        return [text for kind, text in self.console if kind == "error"] + self.page_errors

    def external_requests(self, allowed: Sequence[str] = LOCAL_SCHEMES) -> list[str]:
        """Requests whose URL is not a local scheme (network fetches)."""
        return [u for u in self.requests if not u.startswith(tuple(allowed))]


@contextmanager
def launch(*, extra_args: Sequence[str] = (), viewport: tuple[int, int] = (1280, 720)) -> Iterator[BrowserSession]:
    """Start headless chromium and open one page that records console, errors and requests.

    Parameters
    ----------
    extra_args : sequence of str
        More chromium flags (e.g. ``--disable-webgl``).
    viewport : (int, int)
        Page size in CSS pixels.

    Yields
    ------
    BrowserSession
    """
    exe = chromium_path()
    try:
        from playwright.sync_api import Error as PlaywrightError
        from playwright.sync_api import sync_playwright
    except ImportError as exc:
        pytest.fail(
            f"browser test: Python Playwright is not importable ({exc}); "
            "`pip install playwright` (the browser download is not needed).",
            pytrace=False,
        )
    with sync_playwright() as pw:
        try:
            browser = pw.chromium.launch(executable_path=str(exe), headless=True, args=[*CHROMIUM_ARGS, *extra_args])
        except PlaywrightError as exc:
            pytest.fail(f"browser test: chromium at {exe} could not be launched: {exc}", pytrace=False)
        try:
            context = browser.new_context(viewport={"width": viewport[0], "height": viewport[1]}, device_scale_factor=1)
            page = context.new_page()
            session = BrowserSession(page)
            page.on("console", lambda m: session.console.append((m.type, m.text)))
            page.on("pageerror", lambda e: session.page_errors.append(str(e)))
            page.on("request", lambda r: session.requests.append(r.url))
            yield session
        finally:
            browser.close()
