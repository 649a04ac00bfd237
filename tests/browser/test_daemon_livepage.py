"""The daemon's live page with the real analysis: a virtual-rig outer-race spall (6205 at 1800 rpm) fed to
a daemon, the page served by the daemon itself, opened in headless Chromium."""
import json
import time
import urllib.error
import urllib.request

import numpy as np
import pytest

from monitor import wire
from monitor.gateway.config import load_config
from monitor.gateway.daemon import Daemon
from monitor.report.plots import FAMILY_COLOURS

FS = 12_000.0
BLOCK = 1200
T0 = 1_765_000_000_000_000_000
KEY = "plant/lab/pump/de/accel/x"


def impacts(seconds, rng):
    """Outer-race impacts at BPFO (6205: 3.5848 × 30 Hz) ringing a 3 kHz resonance, in noise."""
    t = np.arange(int(seconds * FS)) / FS
    x = 0.05 * rng.standard_normal(t.size)
    ring = np.exp(-t[:240] * 800) * np.sin(2 * np.pi * 3000 * t[:240])
    for t_hit in np.arange(0.0, seconds - 0.03, 1 / (3.5848 * 30.0)):
        i = int(t_hit * FS)
        x[i:i + 240] += ring[: x.size - i]
    return x


@pytest.fixture()
def daemon(tmp_path):
    cfg = load_config(data={
        "gateway": {"site": "lab", "id": "gw1"}, "transport": {"kind": "virtual", "virtual": {"channel": "live-page"}},
        "bearings": [{"id": "de", "machine": "pump", "geometry": "6205", "fs_hz": FS, "axes": ["x"],
                      "speed": {"source": "fixed", "rpm": 1800}}],
        "windows": {"length_s": 1.0, "overlap": 0.0}, "recording": {"enabled": False},
        "live": {"enabled": True, "port": 0, "refresh_s": 0.5}}, environ={})
    d = Daemon(cfg).start()
    assert d.wait_ready()
    x = impacts(4.0, np.random.default_rng(3))
    for seq in range(x.size // BLOCK):
        d.handle(KEY, wire.encode_array(x[seq * BLOCK:(seq + 1) * BLOCK], FS, T0 + round(seq * BLOCK / FS * 1e9), seq))
    deadline = time.monotonic() + 30
    while d.counters["windows_analysed"] < 4 and time.monotonic() < deadline:
        time.sleep(0.05)
    yield d
    d.stop()


def test_snapshot_carries_the_spectrum_and_verdict(daemon):
    snap = json.loads(urllib.request.urlopen(daemon.live_page.url + "api/snapshot", timeout=10).read())
    (b,) = snap["bearings"]
    assert b["id"] == "pump/de" and b["fault"] == "outer_race"
    f, a = np.array(b["spectrum"]["freq_hz"]), np.array(b["spectrum"]["amplitude"])
    assert f.size <= 1500
    peak = f[np.argmax(a[f > 20]) + np.sum(f <= 20)]
    assert peak == pytest.approx(b["frequencies"]["bpfo"], rel=0.03)  # the strongest line is BPFO (or 2×/3×)
    with pytest.raises(urllib.error.HTTPError):
        urllib.request.urlopen(urllib.request.Request(daemon.live_page.url, data=b"x", method="POST"), timeout=5)


def test_daemon_live_page_in_chromium(daemon, page, screenshot_dir, canvas_column):
    page.goto(daemon.live_page.url)
    page.wait_for_selector("body[data-loaded='1']", timeout=15_000)
    page.wait_for_selector("section.bearing canvas")
    assert "outer_race" in page.inner_text("section.bearing .verdict")
    snap = json.loads(urllib.request.urlopen(daemon.live_page.url + "api/snapshot", timeout=10).read())
    b = snap["bearings"][0]
    width = page.evaluate("document.querySelector('section.bearing canvas').clientWidth")
    f_max = b["spectrum"]["freq_hz"][-1]
    x = 44 + (width - 52) * b["frequencies"]["bpfo"] / f_max
    want = np.array([int(FAMILY_COLOURS["bpfo"][i:i + 2], 16) for i in (1, 3, 5)])
    cols = np.array(canvas_column(page, "section.bearing canvas", x) or [[255, 255, 255]])
    assert np.min(np.abs(cols - want).sum(axis=1)) < 60
    page.screenshot(path=str(screenshot_dir / "daemon_livepage.png"), full_page=True)
    assert page.errors == []
