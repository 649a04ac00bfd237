"""The live page in headless Chromium: loads without console errors, the spectrum renders, and each fault
marker is drawn at its frequency."""
import numpy as np

from monitor.gateway.livepage import MARKER_COLOURS, LivePage

FREQS = {"bpfo": 265.8, "bpfi": 400.9, "two_bsf": 394.4, "ftf": 33.2}
F_MAX = 1000.0


def snapshot():
    f = np.linspace(0, F_MAX, 801)
    amp = 0.01 + 0.5 * np.exp(-0.5 * ((f - FREQS["bpfo"]) / 2.0) ** 2)
    return {"gateway": "gw1", "site": "north", "uptime_s": 42.0, "status": {"blocks_in": 1234, "dropped": 0},
            "bearings": [{"id": "pump1.de", "state": "alarm", "fault": "outer_race", "confidence": 0.93,
                          "severity": "high", "time_ns": 1_765_000_000_000_000_000, "shaft_hz": 83.33,
                          "frequencies": FREQS, "spectrum": {"freq_hz": f.tolist(), "amplitude": amp.tolist()}},
                         {"id": "pump2.de", "state": "ok", "fault": "healthy", "confidence": 0.8, "severity": "none",
                          "time_ns": 1_765_000_000_000_000_000, "shaft_hz": 83.33, "frequencies": FREQS,
                          "spectrum": {"freq_hz": f.tolist(), "amplitude": (0.01 + 0 * f).tolist()}}],
            "alerts": [{"time_ns": 1_765_000_000_000_000_000, "bearing": "pump1.de", "fault": "outer_race",
                        "state": "alarm", "severity": "high", "confidence": 0.93}]}


def hex_rgb(h):
    return tuple(int(h[i:i + 2], 16) for i in (1, 3, 5))


def test_live_page_renders_with_markers(page, screenshot_dir, canvas_column):
    with LivePage(snapshot, port=0, refresh_s=0.5) as live:
        page.goto(live.url)
        page.wait_for_selector("body[data-loaded='1']", timeout=10_000)
        page.wait_for_selector("#b-pump1_de canvas")
        assert page.locator("section.bearing").count() == 2
        assert page.locator("#b-pump1_de .state").inner_text() == "alarm"
        assert "outer_race" in page.locator("#b-pump1_de .verdict").inner_text()
        assert page.locator("#alerts tr").count() == 1
        sel = "#b-pump1_de canvas"
        width = page.evaluate(f"document.querySelector('{sel}').clientWidth")
        # Plot area: 44 px left pad, 8 px right pad (livepage.PAGE's drawSpectrum).
        for name in ("bpfo", "bpfi", "ftf"):
            x = 44 + (width - 52) * FREQS[name] / F_MAX
            want = np.array(hex_rgb(MARKER_COLOURS[name]))
            cols = np.array(canvas_column(page, sel, x) or [[255, 255, 255]])
            # Anti-aliasing blends a 1 px line with the background: look for a pixel close to the colour.
            assert np.min(np.abs(cols - want).sum(axis=1)) < 60, name
        # The spectrum trace itself: dark pixels exist in the plot.
        dark = page.evaluate(f"""(() => {{ const c = document.querySelector('{sel}');
            const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data; let n = 0;
            for (let i = 0; i < d.length; i += 4) if (d[i+3] > 0 && d[i] < 60 && d[i+1] < 60 && d[i+2] < 60) n++;
            return n; }})()""")
        assert dark > 200
        page.screenshot(path=str(screenshot_dir / "livepage.png"), full_page=True)
    assert page.errors == []


def test_live_page_shows_daemon_gone(page):
    live = LivePage(snapshot, port=0, refresh_s=0.3).start()
    page.goto(live.url)
    page.wait_for_selector("body[data-loaded='1']", timeout=10_000)
    live.stop()
    # A selector, not a JS string: the page's Content-Security-Policy forbids eval, as it should.
    page.wait_for_selector("#err:has-text('not answering')", timeout=10_000)
