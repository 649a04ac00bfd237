"""Headless Chromium for the browser tests (Debian's `chromium`, driven by Playwright's Python API).

`.ci/run` installs Debian's chromium where it is missing; elsewhere these tests skip with the reason.
Screenshots for people land in ``build/screenshots/`` (or ``$BM_SCREENSHOT_DIR``).
"""
import os
import shutil
from pathlib import Path

import pytest

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
SHOTS = Path(os.environ.get("BM_SCREENSHOT_DIR", Path(__file__).resolve().parents[2] / "build" / "screenshots"))


@pytest.fixture(scope="session")
def browser():
    if CHROMIUM is None:
        pytest.skip("Debian's chromium is not installed (apt-get install chromium); .ci/run installs it")
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright (test extra) is not installed")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(
            executable_path=CHROMIUM,
            # The machine has no network: background fetches would only produce refused connections.
            args=["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                  "--disable-sync", "--no-first-run", "--disable-quic"],
        )
        yield b
        b.close()


@pytest.fixture()
def page(browser):
    """A page that records console errors and uncaught exceptions in ``page.errors``."""
    ctx = browser.new_context(viewport={"width": 1100, "height": 900})
    pg = ctx.new_page()
    pg.errors = []
    pg.on("console", lambda m: pg.errors.append(m.text) if m.type == "error" else None)
    pg.on("pageerror", lambda e: pg.errors.append(str(e)))
    yield pg
    ctx.close()


@pytest.fixture()
def screenshot_dir():
    SHOTS.mkdir(parents=True, exist_ok=True)
    return SHOTS


@pytest.fixture()
def canvas_column():
    """``canvas_column(page, selector, x_css)``: RGB of the drawn pixels in one column of a canvas."""
    return _canvas_column_colours


def _canvas_column_colours(page, selector: str, x_css: float) -> list[tuple[int, int, int]]:
    return page.evaluate(
        """([sel, x]) => { const c = document.querySelector(sel); const dpr = c.width / c.clientWidth;
             const d = c.getContext('2d').getImageData(Math.round(x*dpr), 0, 1, c.height).data; const out = [];
             for (let i = 0; i < d.length; i += 4) if (d[i+3] > 0) out.push([d[i], d[i+1], d[i+2]]); return out; }""",
        [selector, x_css],
    )
