"""`bearing-monitor trend` on a recording written in the daemon's message shapes.

The recording holds what `monitor.gateway.daemon` records: raw blocks on ``plant/<site>/<machine>/<bearing>/accel/x``,
a diagnosis per window on ``.../diagnosis`` (the `Diagnosis` JSON plus bearing, machine, site, axis, key,
time, window_start_ns, window_end_ns) and an alert on ``.../alert``. The windows are a synthetic outer-race
signal (BPFO impacts on a 3 kHz resonance) whose impact amplitude grows by 8 % a window; a second bearing
stays healthy.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from monitor import keys, wire
from monitor.analysis.diagnosis import diagnose_signal
from monitor.cli import main
from monitor.condition.alerts import iso_time
from monitor.dsp.block import Block
from monitor.io.recording import Recorder
from simulator.geometry import lookup_bearing
from simulator.kinematics import defect_frequencies

FS = 12000.0
SHAFT_HZ = 29.5
T0_NS = 1_800_000_000 * 10**9
WINDOW_S = 1.0


def _window(rng, impact: float) -> np.ndarray:
    """1 s of outer-race impacts (BPFO of a 6205 at 29.5 Hz) ringing a 3 kHz mode, plus unit noise."""
    n = int(FS * WINDOW_S)
    t = np.arange(n) / FS
    bpfo = defect_frequencies(lookup_bearing("6205"), SHAFT_HZ).bpfo
    x = rng.standard_normal(n)
    if impact > 0:
        ring = np.exp(-t[:120] * 900.0) * np.sin(2 * np.pi * 3000.0 * t[:120])
        for t_k in np.arange(0.0, WINDOW_S - 0.011, 1.0 / bpfo):
            i = int(round(t_k * FS))
            x[i:i + 120] += impact * ring
    return x


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """The recording, and the RMS of each window of bearing de as recorded (float32 samples)."""
    rng = np.random.default_rng(7)
    g = lookup_bearing("6205")
    directory = tmp_path_factory.mktemp("rec")
    de_rms = []
    with Recorder(directory, metadata={"site": "s1"}) as rec:
        for k in range(12):
            t0 = T0_NS + int(k * 60 * 1e9)  # a window a minute
            for bearing, impact in (("de", 1.5 * 1.08**k), ("fe", 0.0)):
                x = _window(rng, impact)
                if bearing == "de":
                    de_rms.append(float(np.sqrt(np.mean(x.astype(np.float32).astype(float) ** 2))))
                raw = keys.raw_key("s1", "pump", bearing, "x")
                rec.write_raw(raw, wire.encode(Block(x, FS, t0, "pump.de.accel_x", seq=k), dtype="float32"))
                d = diagnose_signal(x, FS, g, SHAFT_HZ, provenance={"key": raw})
                t1 = t0 + int(WINDOW_S * 1e9)
                msg = {"bearing": bearing, "machine": "pump", "site": "s1", "axis": "x", "key": raw,
                       "time": iso_time(t1), "window_start_ns": t0, "window_end_ns": t1,
                       **d.model_dump(mode="json")}
                rec.write_json(keys.diagnosis_key("s1", "pump", bearing), msg, log_time_ns=t1,
                               schema_name="bearing_monitor.Diagnosis")
            if k == 9:
                rec.write_json(keys.alert_key("s1", "pump", "de"), {
                    "bearing": "de", "machine": "pump", "site": "s1", "fault": "outer_race", "severity": "high",
                    "severity_index": 0.5, "confidence": 0.99, "state": "alarm", "previous_state": "ok",
                    "time": iso_time(t1), "time_ns": t1, "windows": 3}, log_time_ns=t1)
    files = sorted(directory.glob("*.mcap"))
    assert len(files) == 1
    return files[0], de_rms


@pytest.fixture(scope="module")
def recording(recorded):
    return recorded[0]


def _json(capsys, argv):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_trend_of_a_growing_defect(recorded, capsys):
    recording, de_rms = recorded
    out = _json(capsys, ["trend", str(recording), "--json"])
    de = out["bearings"]["pump/de/x"]
    assert de["windows"] == 12 and de["last_fault"] == "outer_race"
    q = de["quantities"]
    # Overall RMS from the raw blocks: unit noise plus impacts growing 8 %/window; it rises monotonically
    # enough (t > 3 over 12 points) to be flagged.
    assert q["overall_rms"]["last"] > q["overall_rms"]["first"] > 1.0
    assert q["overall_rms"]["significant"]
    # Its growth is the least-squares line through each window's RMS against the window's end (a minute
    # apart), per day: scipy's linregress gives the same line (to rounding: 1e-9).
    from scipy.stats import linregress

    fit = linregress([(k * 60 + WINDOW_S) / 86_400 for k in range(12)], de_rms)
    assert q["overall_rms"]["slope_per_day"] == pytest.approx(fit.slope, rel=1e-9)
    assert q["overall_rms"]["t_stat"] == pytest.approx(fit.slope / fit.stderr, rel=1e-9)
    # The BPFO family's evidence and line amplitude grow; the inner-race family's does not.
    assert "bpfo_evidence_db" in de["rising"] and "bpfo_amplitude" in de["rising"]
    assert q["bpfo_amplitude"]["last"] > 2.0 * q["bpfo_amplitude"]["first"]  # 1.08^11 ≈ 2.3 in impact
    assert "bpfi_evidence_db" not in de["rising"]
    assert de["first_alert"]["state"] == "alarm" and de["first_alert"]["fault"] == "outer_race"
    fe = out["bearings"]["pump/fe/x"]
    assert fe["verdicts"].get("healthy", 0) >= 10 and fe["first_alert"] is None
    assert "overall_rms" not in fe["rising"]


def test_trend_filter_text_and_plot(recording, capsys, tmp_path):
    png = tmp_path / "trend.png"
    assert main(["trend", str(recording), "--bearing", "pump/de", "--plot", str(png)]) == 0
    text = capsys.readouterr().out
    assert "pump/de/x: 12 windows" in text and "pump/fe" not in text
    assert "bpfo_evidence_db" in text and "rising" in text
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    out = _json(capsys, ["trend", str(recording), "--bearing", "fe", "--json"])
    assert list(out["bearings"]) == ["pump/fe/x"]


def test_trend_without_diagnoses_is_a_clear_error(recording, capsys, tmp_path):
    assert main(["trend", str(recording), "--bearing", "nope"]) == 2
    assert "no recorded diagnoses for bearing 'nope'" in capsys.readouterr().err
    assert main(["trend", str(tmp_path / "missing.mcap")]) == 2
