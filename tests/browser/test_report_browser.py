"""`bearing-monitor report` on a real CWRU excerpt, opened in headless Chromium: no console errors, every
figure decodes, and in the envelope spectrum the BPFI marker is drawn at the BPFI frequency."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from monitor.report.plots import FAMILY_COLOURS

SAMPLE = Path(__file__).resolve().parents[2] / "monitor" / "samples" / "cwru_ir007_1hp.npz"
EXE = Path(sys.executable).with_name("bearing-monitor")


@pytest.fixture(scope="module")
def report_file(tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "ir007.html"
    run = subprocess.run([str(EXE), "report", str(SAMPLE), "--bearing", "6205", "-o", str(out)],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert "inner_race" in run.stdout
    return out


def test_report_is_self_contained(report_file):
    text = report_file.read_text()
    # No network fetches: every image is inline and nothing references http(s) resources.
    assert "src=\"http" not in text and "href=\"http" not in text and "<link" not in text
    # SES, kurtogram, band scan, raw spectrum, waveform, spectrogram.
    assert text.count("data:image/png;base64,") >= 6
    assert 'id="bandscan-0"' in text


def test_report_renders_in_chromium(page, report_file, screenshot_dir):
    page.goto(report_file.as_uri())
    page.wait_for_load_state("load")
    sizes = page.eval_on_selector_all("img", "els => els.map(e => [e.naturalWidth, e.naturalHeight, e.complete])")
    assert len(sizes) >= 5 and all(w > 100 and h > 100 and ok for w, h, ok in sizes)
    assert "Defect on inner race" in page.inner_text(".verdict")
    # Marker check: the SES figure says how data x maps to pixels; read the PNG's pixel column at BPFI.
    pm = json.loads(page.get_attribute("#ses-0 img", "data-pixel-map"))
    bpfi = next(m["hz"] for m in pm["markers"] if m["name"] == "BPFI×1")
    (lo, hi), x0, x1 = pm["xlim"], pm["x0_px"], pm["x1_px"]
    x_px = x0 + (bpfi - lo) / (hi - lo) * (x1 - x0)
    column = page.evaluate(
        """([x, y0, y1]) => { const img = document.querySelector('#ses-0 img'); const c = document.createElement('canvas');
             c.width = img.naturalWidth; c.height = img.naturalHeight; const g = c.getContext('2d'); g.drawImage(img, 0, 0);
             const out = []; for (let dx = -1; dx <= 1; dx++) { const d = g.getImageData(Math.round(x) + dx, y0, 1, y1 - y0).data;
             for (let i = 0; i < d.length; i += 4) out.push([d[i], d[i+1], d[i+2]]); } return out; }""",
        [x_px, int(pm["y0_px"]), int(pm["y1_px"])],
    )
    want = np.array([int(FAMILY_COLOURS["bpfi"][i:i + 2], 16) for i in (1, 3, 5)])
    hits = int(np.sum(np.abs(np.array(column) - want).sum(axis=1) < 40))
    # A dashed full-height line: several dozen pixels of the marker colour in that column.
    assert hits > 20, hits
    # And 30 px away from any BPFI harmonic the colour is absent (the check can fail).
    away = page.evaluate(
        """([x, y0, y1]) => { const img = document.querySelector('#ses-0 img'); const c = document.createElement('canvas');
             c.width = img.naturalWidth; c.height = img.naturalHeight; const g = c.getContext('2d'); g.drawImage(img, 0, 0);
             const d = g.getImageData(Math.round(x), y0, 1, y1 - y0).data; const out = [];
             for (let i = 0; i < d.length; i += 4) out.push([d[i], d[i+1], d[i+2]]); return out; }""",
        [x_px - 30, int(pm["y0_px"]), int(pm["y1_px"])],
    )
    assert int(np.sum(np.abs(np.array(away) - want).sum(axis=1) < 40)) < hits / 4
    page.screenshot(path=str(screenshot_dir / "report_cwru_ir007.png"), full_page=True)
    assert page.errors == []
