"""Operating states, alarm limits, ISO 20816-3 zone and trends in the running daemon (monitor.condition.condition).

In-process on the virtual transport (and zenoh on loopback for the trend queryable). The vibration is a
sinusoid at 100 Hz: windows of 0.2 s (and their 0.1 s hops) hold whole periods, so its RMS and velocity are
known exactly: a·sin → RMS a/√2, velocity r.m.s. a/(2π·100)/√2, up to the float32 samples of the wire
format (24-bit mantissa: ~6e-8 relative per sample; the tests allow 1e-6).
"""
from __future__ import annotations

import json
import logging
import math

import numpy as np
import pytest
from pydantic import BaseModel

from monitor import wire
from monitor.condition.condition import QUANTITIES
from monitor.condition.limits import learn_limit
from monitor.gateway.config import ConfigError, load_config
from monitor.gateway.daemon import Daemon
from monitor.io.recording import RecordingReader
from monitor.transports import make_transport
from testkit import wait_for

FS = 10_000.0
BLOCK = 500  # 50 ms
F_HZ = 100.0
T0 = 1_700_000_000_000_000_000
REL = 1e-6  # float32 wire samples (module docstring)


class Healthy(BaseModel):
    fault: str = "healthy"
    confidence: float = 0.95
    severity: str = "none"
    severity_index: float = 0.0
    shaft_hz: float = 0.0
    probabilities: dict = {"healthy": 0.95, "outer_race": 0.05}
    evidence: list = []
    reason: str = ""


def healthy_analyse(samples, fs, geometry, shaft_hz, *, provenance=None):
    return Healthy(shaft_hz=shaft_hz)


def cfg(tmp_path, bearings, *, channel="cond", windows=None, transport=None):
    data = {
        "gateway": {"site": "site1", "id": "gw1"},
        "transport": transport or {"kind": "virtual", "virtual": {"channel": channel}},
        "bearings": [{"machine": "pump3", "geometry": "6205", "fs_hz": FS, **b} for b in bearings],
        "windows": windows or {"length_s": 0.2, "overlap": 0.5},
        "recording": {"directory": str(tmp_path / "rec"), "flush_interval_s": 0.2},
        "alerting": {"raise_windows": 3, "clear_windows": 3},
    }
    return load_config(data=data, environ={})


def sine_block(seq, amplitude, n=BLOCK):
    t = (np.arange(n) + seq * n) / FS
    return wire.encode_array(amplitude * np.sin(2 * np.pi * F_HZ * t), FS, T0 + round(seq * n * 1e9 / FS), seq)


def v_rms_mm_s(a_m_s2):
    return a_m_s2 / (2 * np.pi * F_HZ) / math.sqrt(2) * 1e3


def run(config, blocks, n_windows, analyse=healthy_analyse):
    """Send (key, payload) blocks over the virtual transport; return diagnoses, alerts (bus), limits (bus)."""
    events = []
    d = Daemon(config, analyse=analyse, on_event=lambda k, m: events.append((k, m))).start()
    assert d.wait_ready()
    channel = config.transport.virtual["channel"]
    with make_transport("virtual", channel=channel) as tx, make_transport("virtual", channel=channel) as sub:
        sub.subscribe("plant/**/alert")
        sub.subscribe("plant/**/limits")
        for key, payload in blocks:
            tx.send(key, payload)
        assert wait_for(lambda: d.counters["windows_analysed"] == n_windows), (d.status()["counters"], d.last_error, d.status()["channels"])
        bus = []
        while (m := sub.recv(0.3)) is not None:
            bus.append((m.key, json.loads(m.payload)))
        status = d.status()
    d.stop()
    diags = [m for k, m in events if k == "diagnosis"]
    return d, diags, bus, status


STATES = [
    # A pump: at part speed 3 mm/s is alarming, at full speed it is normal (same vibration, two speeds).
    {"name": "part", "rpm_min": 600, "rpm_max": 1200,
     "limits": {"velocity_rms_mm_s": {"warning": 2.0, "alarm": 3.0}}},
    {"name": "full", "rpm_min": 1200, "rpm_max": 2400,
     "limits": {"velocity_rms_mm_s": {"warning": 5.0, "alarm": 8.0}}},
]


def test_same_vibration_alarms_in_one_operating_state_and_not_the_other(tmp_path):
    iso = {"group": "group2", "support": "rigid"}
    config = cfg(tmp_path, [
        {"id": "slow", "speed": {"source": "fixed", "rpm": 900}, "operating_states": STATES, "iso20816": iso},
        {"id": "fast", "speed": {"source": "fixed", "rpm": 1800}, "operating_states": STATES, "iso20816": iso},
    ])
    a = 3.0  # m/s² at 100 Hz: 3.376 mm/s, ISO 20816-3 group 2 rigid zone C (2.8-4.5)
    blocks = [(f"plant/site1/pump3/{b}/accel/x", sine_block(s, a)) for s in range(20) for b in ("slow", "fast")]
    d, diags, bus, status = run(config, blocks, n_windows=2 * 9)  # 1 s: 9 windows of 0.2 s every 0.1 s
    alerts = [(k, m) for k, m in bus if k.endswith("/alert")]
    assert [(k, m["fault"], m["state"]) for k, m in alerts] == [
        ("plant/site1/pump3/slow/alert", "limit:velocity_rms_mm_s", "alarm")]
    reason, evidence = alerts[0][1]["reason"], alerts[0][1]["evidence"]
    assert "operating state part" in reason and "zone C" in reason and "limit 3" in reason
    assert "operating_state=part" in evidence and "iso_zone=C" in evidence
    # the third window of the slow bearing decides (raise_windows = 3): window 3 ends 0.4 s in
    assert alerts[0][1]["time_ns"] == T0 + round(0.4e9)
    by = {b: [m for m in diags if m["bearing"] == b] for b in ("slow", "fast")}
    expected = v_rms_mm_s(a)
    for b, state, level in (("slow", "part", "alarm"), ("fast", "full", "ok")):
        m = by[b][-1]
        assert m["operating_state"] == state and m["limit_levels"] == {"velocity_rms_mm_s": level}
        # whole periods per window: the frequency-domain integral is exact up to float32 samples (REL)
        assert m["velocity_rms_mm_s"] == pytest.approx(expected, rel=REL)
        assert m["overall_rms"] == pytest.approx(a / math.sqrt(2), rel=REL)
        assert m["iso20816"]["zone"] == "C" and m["fault_probability"] == pytest.approx(0.05)
        assert m["speed"] == {"source": "fixed", "shaft_hz": pytest.approx(int(b == "fast") * 15 + 15),
                              "confidence": 1.0, "fallback": False}
        assert m["fault"] == "healthy"  # the existing keys stay
    assert status["counters"]["limit_alerts"] == 1
    assert status["operating_limits"]["plant/site1/pump3/slow"]["states"] == {"velocity_rms_mm_s": "alarm"}
    assert status["operating_limits"]["plant/site1/pump3/fast"]["states"] == {"velocity_rms_mm_s": "ok"}
    r = RecordingReader(tmp_path / "rec")
    recorded = [json.loads(m.data) for m in r.iter_messages("plant/site1/pump3/slow/alert")]
    assert [(a["fault"], a["state"]) for a in recorded] == [("limit:velocity_rms_mm_s", "alarm")]
    rec_diag = [json.loads(m.data) for m in r.iter_messages("plant/site1/pump3/fast/diagnosis")]
    assert len(rec_diag) == 9 and rec_diag[0]["iso20816"]["zone"] == "C"


def test_learned_limit_warns_then_alarms_with_persistence_and_clears_with_hysteresis(tmp_path, caplog):
    states = [{"name": "run", "rpm_min": 1000, "rpm_max": 3000,
               "limits": {"overall_rms": {"learn": True, "baseline_windows": 10, "k_warning": 3, "k_alarm": 6}}}]
    config = cfg(tmp_path, [{"id": "de", "speed": {"source": "fixed", "rpm": 1800}, "operating_states": states}],
                 windows={"length_s": 0.2, "overlap": 0.0})
    # Baseline RMS 1/√2, constant: σ takes learn_limit's 5 %-of-median floor, so warning = 1.15·median and
    # alarm = 1.3·median; the clear thresholds are 10 % lower (hysteresis 0.1).
    med = 1 / math.sqrt(2)
    warning, alarm = 1.15 * med, 1.30 * med
    between = 0.5 * (0.9 * alarm + alarm)  # below the alarm limit, above its clear threshold
    plan = ([1.0] * 10           # windows 0-9: the baseline (learned at window 9)
            + [1.5] + [1.0] * 2  # 10: one loud window, 11-12 normal: persistence, no alert
            + [1.2] * 3          # 13-15: RMS 0.85 >= warning: warning at 15
            + [1.5] * 3          # 16-18: RMS 1.06 >= alarm: alarm at 18
            + [between * math.sqrt(2)] * 3  # 19-21: under the alarm limit but not under its clear threshold
            + [1.0] * 3)         # 22-24: clear: ok at 24
    per_window = 4  # 0.2 s windows of 50 ms blocks, no overlap
    blocks = [("plant/site1/pump3/de/accel/x", sine_block(w * per_window + i, amp))
              for w, amp in enumerate(plan) for i in range(per_window)]
    with caplog.at_level(logging.INFO, logger="bearing_monitor.condition"):
        d, diags, bus, status = run(config, blocks, n_windows=len(plan))
    learned = [m for k, m in bus if k == "plant/site1/pump3/de/limits"]
    assert len(learned) == 1
    lim = learned[0]
    base = [m["overall_rms"] for m in diags[:10]]
    ref = learn_limit(base, k_warning=3, k_alarm=6, min_points=10)
    assert (lim["warning"], lim["alarm"]) == pytest.approx((ref.warning, ref.alarm), rel=1e-12)
    assert (lim["warning"], lim["alarm"]) == pytest.approx((warning, alarm), rel=REL)
    assert lim["operating_state"] == "run" and lim["quantity"] == "overall_rms" and lim["baseline_windows"] == 10
    assert sum("limits learned" in r.getMessage() for r in caplog.records) == 1
    alerts = [m for k, m in bus if k.endswith("/alert")]
    end_ns = lambda w: T0 + round((w + 1) * 0.2e9)  # noqa: E731
    assert [(a["previous_state"], a["state"], a["time_ns"]) for a in alerts] == [
        ("ok", "warning", end_ns(15)), ("warning", "alarm", end_ns(18)), ("alarm", "ok", end_ns(24))]
    assert all(a["fault"] == "limit:overall_rms" for a in alerts)
    assert [m["limit_levels"]["overall_rms"] for m in diags[8:11]] == ["learning", "learning", "alarm"]
    assert [m["limit_levels"]["overall_rms"] for m in diags[19:22]] == ["warning"] * 3  # the level; state stays
    r = RecordingReader(tmp_path / "rec")
    assert [json.loads(m.data)["quantity"] for m in r.iter_messages("plant/site1/pump3/de/limits")] == ["overall_rms"]
    assert [json.loads(m.data)["state"] for m in r.iter_messages("plant/site1/pump3/de/alert")] == [
        "warning", "alarm", "ok"]


def test_iso_zone_of_a_known_velocity_with_the_real_analysis(tmp_path):
    # 0.3 g at 100 Hz = 2.942 m/s²: velocity r.m.s. 3.311 mm/s -> group 2 rigid zone C (2.8-4.5),
    # group 1 flexible zone A (< 3.5). The real diagnose_signal runs on each 0.5 s window.
    config = cfg(tmp_path, [
        {"id": "g2", "units": "g", "speed": {"source": "fixed", "rpm": 1800},
         "iso20816": {"group": "group2", "support": "rigid"}},
        {"id": "g1", "units": "g", "speed": {"source": "fixed", "rpm": 1800},
         "iso20816": {"group": "group1", "support": "flexible"}},
    ], windows={"length_s": 0.5, "overlap": 0.0})
    a_g = 0.3
    blocks = [(f"plant/site1/pump3/{b}/accel/x", sine_block(s, a_g)) for s in range(20) for b in ("g2", "g1")]
    from monitor.gateway.daemon import default_analyse

    d, diags, bus, status = run(config, blocks, n_windows=4, analyse=default_analyse)
    expected = v_rms_mm_s(a_g * 9.80665)
    assert len(diags) == 4
    for m in diags:
        assert m["velocity_rms_mm_s"] == pytest.approx(expected, rel=REL)
        assert m["velocity_band_hz"] == [10.0, 1000.0]
        assert m["iso20816"]["zone"] == {"g2": "C", "g1": "A"}[m["bearing"]]
        assert m["overall_rms"] == pytest.approx(a_g / math.sqrt(2), rel=REL)  # in the channel's units
        assert m["operating_state"] is None and "limit_levels" not in m  # no states configured: no limits
        assert m["fault"] in ("healthy", "outer_race", "inner_race", "ball", "cage", "unknown")
        assert m["fault_probability"] is None or 0 <= m["fault_probability"] <= 1
    assert not [k for k, _ in bus if k.endswith("/alert") or k.endswith("/limits")]


def test_trend_queryable_answers_over_zenoh_on_loopback(tmp_path, capsys):
    import socket

    from monitor.cli import main

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    ep = f"tcp/127.0.0.1:{port}"
    config = cfg(tmp_path, [{"id": "de", "speed": {"source": "fixed", "rpm": 1800}}],
                 transport={"kind": "zenoh", "zenoh": {"mode": "peer", "listen": [ep]}},
                 windows={"length_s": 0.2, "overlap": 0.0})
    d = Daemon(config, analyse=healthy_analyse).start()
    try:
        assert d.wait_ready()
        rng = np.random.default_rng(3)
        key = "plant/site1/pump3/de/accel/x"
        sent = []  # each window's samples as the wire carries them (int16 with a scale)
        for w in range(12):  # a growing vibration: RMS ×1.1 per window, noise gives the fit its residual
            window = []
            for i in range(4):
                seq = 4 * w + i
                x = 1.1 ** w * rng.standard_normal(BLOCK)
                payload = wire.encode_array(x, FS, T0 + round(seq * BLOCK * 1e9 / FS), seq)
                window.append(wire.decode(payload).samples)
                d.handle(key, payload)
            sent.append(np.concatenate(window))
        assert wait_for(lambda: d.counters["windows_analysed"] == 12)
        with make_transport("zenoh", mode="client", connect=[ep]) as t:
            replies = t.query("plant/*/*/*/trend", timeout=2.0)
        assert [k for k, _ in replies] == ["plant/site1/pump3/de/trend"]
        tr = json.loads(replies[0][1])
        q = tr["quantities"]
        assert {"overall_rms", "velocity_rms_mm_s", "fault_probability", "confidence", "shaft_hz"} <= set(q)
        rms = np.asarray(q["overall_rms"]["values"])
        assert len(rms) == 12 and q["overall_rms"]["t_ns"][0] == T0 + round(0.2e9)
        # each window's RMS is 1.1^w within the noise of 2000 samples (relative s.d. 1.6 %, 5 σ)
        np.testing.assert_allclose(rms, 1.1 ** np.arange(12), rtol=0.08)
        g = q["overall_rms"]["growth"]
        # The growth is the least-squares line through the windows' RMS against their end times, in days:
        # the same line from scipy's linregress over the RMS of the samples sent (rounding apart: 1e-9).
        from scipy.stats import linregress

        ends_ns = [T0 + round((w + 1) * 0.2e9) for w in range(12)]  # windows of 0.2 s, no overlap
        assert q["overall_rms"]["t_ns"] == ends_ns
        fit = linregress((np.asarray(ends_ns) - T0) / 86_400e9, [np.sqrt(np.mean(x * x)) for x in sent])
        assert g["points"] == 12 and g["significant"]
        assert g["slope_per_day"] == pytest.approx(fit.slope, rel=1e-9)
        assert g["t_stat"] == pytest.approx(fit.slope / fit.stderr, rel=1e-9)
        # the CLI prints the same, as JSON
        assert main(["trend", "--live", "--connect", ep, "--mode", "client", "--json"]) == 0
        out = json.loads(capsys.readouterr().out)
        assert out["plant/site1/pump3/de/trend"]["quantities"]["overall_rms"]["values"] == q["overall_rms"]["values"]
        assert main(["trend", "--live", "--connect", ep, "--mode", "client"]) == 0
        text = capsys.readouterr().out
        assert "pump3/de" in text and "overall_rms" in text and "rising" in text
    finally:
        d.stop()


@pytest.mark.parametrize("states, needle", [
    ([{"name": "a", "limits": {"velocity_rms": {"warning": 1, "alarm": 2}}}],
     "bearings.0.operating_states.0.limits.velocity_rms"),
    ([{"name": "a", "limits": {"overall_rms": {"warning": 3, "alarm": 2}}}], "alarm (2) must be >= warning (3)"),
    ([{"name": "a", "limits": {"overall_rms": {"learn": True, "alarm": 2}}}], "takes no 'warning'/'alarm'"),
    ([{"name": "a", "limits": {"overall_rms": {"warning": 1}}}], "needs both 'warning' and 'alarm'"),
    ([{"name": "a", "rpm_max": 1200}, {"name": "b", "rpm_min": 1000}], "'a' and 'b' overlap in speed"),
    ([{"name": "a", "load_min": 10}], "bearings.0.operating_states.0.load_min: Extra inputs are not permitted"),
    ([{"name": "a", "limits": {"overall_rms": {"learn": True, "baseline_windows": 2}}}],
     "limits.overall_rms.baseline_windows"),
])
def test_bad_operating_states_fail_at_start_up_naming_the_key(tmp_path, states, needle):
    with pytest.raises(ConfigError, match=None) as exc:
        cfg(tmp_path, [{"id": "de", "speed": {"source": "fixed", "rpm": 1800}, "operating_states": states}])
    assert needle in str(exc.value)
    with pytest.raises(ConfigError, match=r"bearings\.0\.iso20816\.support"):
        cfg(tmp_path, [{"id": "de", "speed": {"source": "fixed", "rpm": 1800},
                        "iso20816": {"group": "group2", "support": "soft"}}])


def test_estimated_speed_and_its_confidence_are_published_and_recorded(tmp_path):
    config = cfg(tmp_path, [{"id": "de", "speed": {"source": "estimated", "rpm": 1800, "rpm_min": 1500, "rpm_max": 2100}}],
                 channel="cond-speed")
    key = "plant/site1/pump3/de/accel/x"
    blocks = []
    for seq in range(12):
        t = (np.arange(BLOCK) + seq * BLOCK) / FS
        x = sum(np.sin(2 * np.pi * k * 31.0 * t) / k for k in range(1, 6)) * 3.0  # shaft comb at 31 Hz
        blocks.append((key, wire.encode_array(x, FS, T0 + round(seq * BLOCK * 1e9 / FS), seq)))
    d, diags, bus, status = run(config, blocks, n_windows=5)  # 0.6 s: 5 windows of 0.2 s every 0.1 s
    for m in diags:
        sp = m["speed"]
        assert sp["source"] == "estimated" and not sp["fallback"]
        # nominal 30 Hz, true 31 Hz: within the tracker's resolution (test_daemon: well under 1 Hz)
        assert sp["shaft_hz"] == pytest.approx(31.0, abs=0.5)
        assert 0.0 < sp["confidence"] <= 1.0
    # the published confidence is the estimator's (mean over its frames) on the window's samples
    from monitor.dsp.speed import estimate_speed

    first = np.concatenate([wire.decode(p).samples for _, p in blocks[:4]])
    prof = estimate_speed(first, FS, nominal_hz=30.0, tolerance=5 / 30, frame_s=0.1)  # the daemon's settings
    assert diags[0]["speed"]["confidence"] == pytest.approx(float(np.mean(prof.confidence)), rel=1e-12)
    assert diags[0]["speed"]["shaft_hz"] == pytest.approx(prof.mean_hz, rel=1e-12)
    rec = [json.loads(m.data) for m in RecordingReader(tmp_path / "rec").iter_messages("plant/site1/pump3/de/diagnosis")]
    assert [m["speed"] for m in rec] == [m["speed"] for m in diags]


def test_operating_state_config_fuzz_gives_a_config_or_one_config_error(tmp_path):
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    scalar = st.one_of(st.none(), st.booleans(), st.integers(-10, 10 ** 6), st.floats(allow_nan=True),
                       st.text(max_size=8), st.sampled_from(["part", "overall_rms", "group2", "rigid"]))
    spec = st.dictionaries(st.sampled_from(["warning", "alarm", "learn", "baseline_windows", "k_warning",
                                            "k_alarm", "hysteresis", "bogus"]), scalar, max_size=5)
    state = st.fixed_dictionaries({"name": st.one_of(st.just("s"), scalar)}, optional={
        "rpm_min": scalar, "rpm_max": scalar,
        "limits": st.dictionaries(st.sampled_from(list(QUANTITIES) + ["x"]),
                                  st.one_of(spec, scalar), max_size=3)})

    @settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
    @given(st.lists(state, max_size=3), st.one_of(st.none(), st.dictionaries(
        st.sampled_from(["group", "support", "x"]), scalar, max_size=3)))
    def check(states, iso):
        b = {"id": "de", "speed": {"source": "fixed", "rpm": 1800}, "operating_states": states}
        if iso is not None:
            b["iso20816"] = iso
        try:
            cfg(tmp_path, [b])
        except ConfigError as exc:
            assert "\n" not in str(exc) and str(exc).startswith("config: ")

    check()


def test_one_bearing_changing_speed_moves_between_operating_states(tmp_path):
    """A tacho at 15 rev/s, then 30 rev/s, the same vibration: the alarm raised in 'part' clears in 'full'."""
    tacho = "plant/site1/pump3/de/accel/tacho"
    key = "plant/site1/pump3/de/accel/x"
    config = cfg(tmp_path, [{"id": "de", "speed": {"source": "tacho", "tacho_key": tacho, "rpm": 1350},
                             "operating_states": STATES}], channel="cond-tacho",
                 windows={"length_s": 0.4, "overlap": 0.0})  # 0.4 s: >= 3 tacho pulses at 15 rev/s
    events = []
    d = Daemon(config, analyse=healthy_analyse, on_event=lambda k, m: events.append((k, m))).start()
    try:
        assert d.wait_ready()
        for w in range(12):
            rev_hz = 15.0 if w < 6 else 30.0
            for i in range(8):  # the window's tacho first (the daemon keeps its last window length)...
                seq = 8 * w + i
                n = np.arange(BLOCK) + seq * BLOCK
                pulses = (np.mod(n / FS * rev_hz, 1.0) < 0.1).astype(float) * 5.0
                d.handle(tacho, wire.encode_array(pulses, FS, T0 + round(seq * BLOCK * 1e9 / FS), seq))
            for i in range(8):  # ...then its vibration, and wait for its analysis: speed and window match
                d.handle(key, sine_block(8 * w + i, 3.0))
            assert wait_for(lambda: d.counters["windows_analysed"] == w + 1)
        assert wait_for(lambda: len([1 for k, _ in events if k == "diagnosis"]) == 12)
    finally:
        d.stop()
    diags = [m for k, m in events if k == "diagnosis"]
    assert [m["operating_state"] for m in diags] == ["part"] * 6 + ["full"] * 6, [m["speed"] for m in diags]
    # pulse edges quantised to 0.1 ms (fs 10 kHz): the mean speed to well under 1 %
    assert [m["speed"]["shaft_hz"] for m in diags] == pytest.approx([15.0] * 6 + [30.0] * 6, rel=0.01)
    assert all(m["speed"]["source"] == "tacho" and m["speed"]["confidence"] == 1.0 for m in diags)
    alerts = [m for k, m in events if k == "alert"]
    end_ns = lambda w: T0 + round((w + 1) * 0.4e9)  # noqa: E731
    assert [(a["fault"], a["state"], a["time_ns"]) for a in alerts] == [
        ("limit:velocity_rms_mm_s", "alarm", end_ns(2)), ("limit:velocity_rms_mm_s", "ok", end_ns(8))]
    assert "operating state full" in alerts[1]["reason"]
