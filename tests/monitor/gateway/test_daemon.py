"""The daemon in-process on the virtual transport, with an injected analysis (the real one is exercised by
the end-to-end tests): windows, recording, alerts, overload accounting, replay equivalence, back-off."""
from __future__ import annotations

import json
import time

import numpy as np
import pytest

from monitor import wire
from monitor.gateway.config import load_config
from monitor.gateway.daemon import Daemon, WindowBuffer
from monitor.io.recording import RecordingReader
from monitor.transports import make_transport
from testkit import wait_for
# The stand-in analysis lives in tests/worker_analyses.py: spawned worker processes import it by name.
from worker_analyses import rms_analyse

FS = 10_000.0
BLOCK = 500  # 50 ms
T0 = 1_700_000_000_000_000_000
SPALLED = "plant/site1/pump3/spalled/accel/x"
HEALTHY = "plant/site1/pump3/healthy/accel/x"


def config(tmp_path, channel, **extra):
    data = {
        "gateway": {"site": "site1", "id": "gw1"},
        "transport": {"kind": "virtual", "virtual": {"channel": channel}},
        "bearings": [{"id": b, "machine": "pump3", "geometry": "6205", "fs_hz": FS,
                      "speed": {"source": "fixed", "rpm": 1800}} for b in ("spalled", "healthy")],
        "windows": {"length_s": 0.2, "overlap": 0.5},
        "recording": {"directory": str(tmp_path / "rec"), "flush_interval_s": 0.2},
        "alerting": {"raise_windows": 3, "clear_windows": 3},
        **extra,
    }
    return load_config(data=data, environ={})


def block(seq, amplitude):
    x = amplitude * np.sin(2 * np.pi * 97 * (np.arange(BLOCK) + seq * BLOCK) / FS)
    return wire.encode_array(x, FS, T0 + round(seq * BLOCK * 1e9 / FS), seq)


def test_window_buffer_is_block_invariant():
    x = np.random.default_rng(0).normal(size=5000)
    whole = WindowBuffer(1000, 400).push(x, T0, FS)
    parts = []
    buf = WindowBuffer(1000, 400)
    for i in range(0, 5000, 333):
        parts += buf.push(x[i:i + 333], T0 + round(i * 1e9 / FS), FS)
    assert len(whole) == len(parts) == 11
    for (a, ta), (b, tb) in zip(whole, parts):
        np.testing.assert_array_equal(a, b)
        assert ta == tb


def test_window_buffer_restarts_after_a_gap():
    buf = WindowBuffer(1000, 1000)
    assert buf.push(np.ones(600), T0, FS) == []
    out = buf.push(np.ones(600), T0 + round(700 * 1e9 / FS), FS)  # 100 samples missing
    assert out == [] and buf.fill == 600 and buf.t0_ns == T0 + round(700 * 1e9 / FS)


def run_live(tmp_path, channel, n_blocks=40):
    cfg = config(tmp_path, channel)
    events = []
    d = Daemon(cfg, analyse=rms_analyse, on_event=lambda k, m: events.append((k, m))).start()
    assert d.wait_ready()
    with make_transport("virtual", channel=channel) as tx, make_transport("virtual", channel=channel) as sub:
        sub.subscribe("plant/**/alert")
        for seq in range(n_blocks):
            if seq == 20:
                tx.send(SPALLED, b"garbage that is no raw block")
            tx.send(SPALLED, block(seq, 5.0))
            tx.send(HEALTHY, block(seq, 1.0))
        # 40 blocks of 50 ms = 2 s; windows of 0.2 s every 0.1 s: 19 per channel
        assert wait_for(lambda: d.counters["windows_analysed"] == 38)
        alerts = []
        while (m := sub.recv(0.2)) is not None:
            alerts.append((m.key, json.loads(m.payload)))
        status = d.status()
    d.stop()
    return d, events, alerts, status


def test_live_pipeline_records_diagnoses_and_alerts(tmp_path):
    d, events, alerts, status = run_live(tmp_path, "daemon-live")
    assert [(k, a["state"], a["fault"]) for k, a in alerts] == [("plant/site1/pump3/spalled/alert", "alarm", "outer_race")]
    assert status["counters"]["malformed"] == 1 and status["blocks_in"] == 80 and status["sequence_gaps"] == 0
    assert status["state"] == "running"
    states = {(a["bearing"], a["state"]) for a in status["alerts"]}
    assert states == {("spalled", "alarm"), ("healthy", "ok")}
    assert status["last_diagnosis"]["plant/site1/pump3/spalled/x"]["fault"] == "outer_race"
    # the recording: raw blocks (the wire bytes), diagnoses, alerts, features, config metadata
    r = RecordingReader(tmp_path / "rec")
    topics = r.topics()
    assert topics[SPALLED] == "raw" and topics["plant/site1/pump3/spalled/diagnosis"] == "json"
    assert topics["plant/site1/pump3/spalled/alert"] == "json"
    raw = [m.data for m in r.iter_messages(SPALLED)]
    assert raw == [block(s, 5.0) for s in range(40)]
    assert r.metadata()["bearings"][0]["geometry"] == "6205"


def test_replay_gives_the_same_diagnoses_as_live(tmp_path):
    _, events, _, _ = run_live(tmp_path, "daemon-replay")
    live = sorted((m["key"], m["window_start_ns"], m["fault"], m["confidence"]) for k, m in events if k == "diagnosis")
    from monitor.cli.replay import replay_config

    cfg = load_config(data=replay_config(str(tmp_path / "rec"), "max"), environ={})
    replayed = []
    d = Daemon(cfg, analyse=rms_analyse, on_event=lambda k, m: replayed.append((k, m)), backpressure=True).start()
    assert d.finished.wait(60)
    d.drain()
    d.stop()
    again = sorted((m["key"], m["window_start_ns"], m["fault"], m["confidence"]) for k, m in replayed if k == "diagnosis")
    assert again == live and len(live) == 38
    assert [m["state"] for k, m in replayed if k == "alert"] == ["alarm"]


def test_replay_in_worker_processes_gives_the_in_thread_results_in_the_same_order(tmp_path):
    """`replay --workers N` (analysis in N processes): the same diagnoses and alerts, in the same order,
    as the analysis in the replay's own thread (results are released in the order the windows were cut)."""

    run_live(tmp_path, "daemon-replay-workers")
    from monitor.cli.replay import replay_config

    def replay(processes):
        data = replay_config(str(tmp_path / "rec"), "max")
        data["limits"] = {"analysis_processes": processes}
        out = []
        d = Daemon(load_config(data=data, environ={}), analyse=rms_analyse,
                   on_event=lambda k, m: out.append((k, m.get("key", m.get("bearing")), m.get("window_start_ns"),
                                                     m.get("fault"), m.get("confidence"), m.get("state"))),
                   backpressure=True).start()
        assert d.finished.wait(60)
        d.drain()
        d.stop()
        return out

    in_thread = replay(0)
    assert len([e for e in in_thread if e[0] == "diagnosis"]) == 38
    assert replay(2) == in_thread


def test_overload_drops_windows_counted_and_ingest_does_not_wait(tmp_path):
    """The analysis is stuck (an event it waits for): the ingest still takes every block, the 2-window queue
    fills, and every window beyond it is dropped and counted; released, the queued windows are analysed."""
    import threading

    release = threading.Event()
    started = []

    def stuck(*a, **k):
        started.append(1)
        release.wait(60)
        return rms_analyse(*a, **k)

    cfg = config(tmp_path, "daemon-slow", limits={"analysis_queue_windows": 2})
    d = Daemon(cfg, analyse=stuck).start()
    try:
        assert d.wait_ready()
        with make_transport("virtual", channel="daemon-slow") as tx:
            for seq in range(4):  # 0.2 s: the first window, which the one analysis thread takes
                tx.send(SPALLED, block(seq, 5.0))
            assert wait_for(lambda: len(started) == 1)
            for seq in range(4, 40):  # 1.8 s more: windows 2 to 19 (0.2 s every 0.1 s)
                tx.send(SPALLED, block(seq, 5.0))
            # 19 windows: 1 held by the stuck analysis, 2 queued, 16 dropped: all while it is still stuck
            assert wait_for(lambda: d.counters["windows_dropped"] == 16)
            s = d.status()
            assert s["blocks_in"] == 40 and s["analysis_queue"] == 2 and s["counters"]["windows_analysed"] == 0
            release.set()
            assert wait_for(lambda: d.counters["windows_analysed"] == 3)
            assert d.counters["windows_dropped"] == 16 and len(started) == 3
    finally:
        release.set()
        d.stop()


def test_unreachable_transport_is_retried_with_back_off_then_recovers(tmp_path):
    import socket

    with socket.socket() as s:  # a port nobody listens on (yet)
        s.bind(("127.0.0.1", 0))
        ep = f"tcp/127.0.0.1:{s.getsockname()[1]}"
    cfg = config(tmp_path, "unused", transport={"kind": "zenoh", "zenoh": {"mode": "client", "connect": [ep]}})
    d = Daemon(cfg, analyse=rms_analyse).start()
    try:
        assert wait_for(lambda: d.state == "degraded", 30)
        assert d.status()["state"] == "degraded" and d.counters["transport_failures"] >= 1
        with make_transport("zenoh", mode="router", listen=[ep]):
            assert wait_for(lambda: d.state == "running", 20)  # back-off 0.5, 1, 2, 4 s, and the session
    finally:
        d.stop()


def test_analysis_in_worker_processes(tmp_path):
    """limits.analysis_processes moves the analysis off the ingest's interpreter; results are the same."""
    cfg = config(tmp_path, "daemon-procs", limits={"analysis_processes": 1})
    events = []
    d = Daemon(cfg, analyse=rms_analyse, on_event=lambda k, m: events.append((k, m))).start()
    try:
        assert d.wait_ready()
        with make_transport("virtual", channel="daemon-procs") as tx:
            for seq in range(20):  # 1 s: windows of 0.2 s every 0.1 s -> 9
                tx.send(SPALLED, block(seq, 5.0))
            assert wait_for(lambda: d.counters["windows_analysed"] == 9, 120)
    finally:
        d.stop()
    diags = [m for k, m in events if k == "diagnosis"]
    assert {m["fault"] for m in diags} == {"outer_race"} and len(diags) == 9
    assert [m["state"] for k, m in events if k == "alert"] == ["alarm"]


def test_an_analysis_process_that_dies_is_replaced(tmp_path):
    """SIGKILL of the analysis process (the OOM killer, a crash in native code): a new process starts
    (``worker_restarts``) and the windows after it are analysed; every window cut is analysed or counted as
    failed, none vanishes (a window the dead process held is lost and counted; one sent after its death is
    analysed by the successor; which happens depends on timing)."""
    import os
    import signal

    cfg = config(tmp_path, "daemon-worker-dies", limits={"analysis_processes": 1})
    d = Daemon(cfg, analyse=rms_analyse).start()
    try:
        assert d.wait_ready()
        with make_transport("virtual", channel="daemon-worker-dies") as tx:
            for seq in range(6):  # 0.3 s: 2 windows
                tx.send(SPALLED, block(seq, 5.0))
            assert wait_for(lambda: d.counters["windows_analysed"] == 2, 120)
            (pid,) = d._pool.pids()
            os.kill(pid, signal.SIGKILL)
            for seq in range(6, 10):  # 0.2 s more: 2 more windows
                tx.send(SPALLED, block(seq, 5.0))
            assert wait_for(lambda: d.counters["worker_restarts"] == 1, 120)  # a new process warms up
            for seq in range(100, 120):  # 1 s more (after a gap): 9 windows
                tx.send(SPALLED, block(seq, 5.0))
            assert wait_for(lambda: d.counters["windows_analysed"] + d.counters["analysis_errors"] == 13, 120)
            assert d.counters["windows_analysed"] >= 2 + 9
        assert pid not in d._pool.pids()
        assert d.status()["counters"]["worker_restarts"] == 1
    finally:
        d.stop()


def test_a_channel_that_goes_quiet_is_reported(tmp_path):
    cfg = config(tmp_path, "daemon-silent", limits={"silent_after_s": 0.3})
    d = Daemon(cfg, analyse=rms_analyse).start()
    try:
        assert d.wait_ready()
        with make_transport("virtual", channel="daemon-silent") as tx:
            tx.send(SPALLED, block(0, 5.0))
            assert wait_for(lambda: d.status()["blocks_in"] == 1)
            assert d.status()["state"] == "running"
            assert wait_for(lambda: d.status()["silent_channels"] == [SPALLED], 30)
            assert d.status()["state"] == "degraded"
            tx.send(SPALLED, block(1, 5.0))
            assert wait_for(lambda: d.status()["state"] == "running", 30)
    finally:
        d.stop()


def test_results_are_released_in_window_order_with_several_workers(tmp_path):
    """Three analysis threads finishing out of order: diagnoses and the alert state machine still see each
    channel's windows in order (persistence counts consecutive windows)."""
    rng = np.random.default_rng(7)
    delays = iter(rng.uniform(0, 0.03, size=1000))

    def jittery(*a, **k):
        time.sleep(next(delays))
        return rms_analyse(*a, **k)

    cfg = config(tmp_path, "daemon-order", limits={"analysis_workers": 3})
    events = []
    d = Daemon(cfg, analyse=jittery, on_event=lambda k, m: events.append((k, m))).start()
    try:
        assert d.wait_ready()
        with make_transport("virtual", channel="daemon-order") as tx:
            for seq in range(40):
                tx.send(SPALLED, block(seq, 5.0 if seq < 20 else 1.0))  # faulty for 1 s, then healthy
                tx.send(HEALTHY, block(seq, 1.0))
            assert wait_for(lambda: d.counters["windows_analysed"] == 38, 60)
            assert wait_for(lambda: len([1 for k, _ in events if k == "diagnosis"]) == 38, 30)
    finally:
        d.stop()
    for key in (SPALLED, HEALTHY):
        starts = [m["window_start_ns"] for k, m in events if k == "diagnosis" and m["key"] == key]
        assert starts == sorted(starts) and len(starts) == 19
    assert [(m["bearing"], m["state"]) for k, m in events if k == "alert"] == [("spalled", "alarm"), ("spalled", "ok")]


def _speed_run(tmp_path, channel, speed, sender):
    seen = []

    def record_speed(samples, fs, geometry, shaft_hz, *, provenance=None):
        seen.append(shaft_hz)
        return rms_analyse(samples, fs, geometry, shaft_hz, provenance=provenance)

    cfg = config(tmp_path, channel)
    data = cfg.model_dump(mode="json")
    data["bearings"] = [{**data["bearings"][0], "speed": speed}]
    cfg = load_config(data=data, environ={})
    d = Daemon(cfg, analyse=record_speed).start()
    try:
        assert d.wait_ready()
        with make_transport("virtual", channel=channel) as tx:
            sender(tx)
            assert wait_for(lambda: len(seen) >= 5, 60)
    finally:
        d.stop()
    return seen


def test_speed_from_a_tacho_channel(tmp_path):
    tacho_key = "plant/site1/pump3/spalled/accel/tacho"

    def send(tx):
        for seq in range(12):
            n = np.arange(BLOCK) + seq * BLOCK
            pulses = (np.mod(n / FS * 29.0, 1.0) < 0.1).astype(float) * 5.0  # 29 rev/s, one pulse per rev
            tx.send(tacho_key, wire.encode_array(pulses, FS, T0 + round(seq * BLOCK * 1e9 / FS), seq))
            tx.send(SPALLED, block(seq, 5.0))

    seen = _speed_run(tmp_path, "daemon-tacho", {"source": "tacho", "tacho_key": tacho_key, "rpm": 1800}, send)
    # pulses every 1/29 s quantised to 0.1 ms (fs 10 kHz): the mean speed is 29 Hz to ~0.3 %
    assert seen[-1] == pytest.approx(29.0, rel=3e-3)


def test_speed_estimated_from_the_vibration(tmp_path):
    def send(tx):
        for seq in range(12):
            t = (np.arange(BLOCK) + seq * BLOCK) / FS
            x = sum(np.sin(2 * np.pi * k * 31.0 * t) / k for k in range(1, 6)) * 3.0  # shaft comb at 31 Hz
            tx.send(SPALLED, wire.encode_array(x, FS, T0 + round(seq * BLOCK * 1e9 / FS), seq))

    seen = _speed_run(tmp_path, "daemon-estimated",
                      {"source": "estimated", "rpm": 1800, "rpm_min": 1500, "rpm_max": 2100}, send)
    # nominal 30 Hz, true 31 Hz: the tacholess estimate must find 31 within its frequency resolution
    # (0.2 s windows with 0.05 s frames, interpolated: well under 1 Hz)
    assert seen[-1] == pytest.approx(31.0, abs=0.5)


def test_unusable_recording_directory_fails_at_start_up(tmp_path):
    from simulator.errors import InputError

    (tmp_path / "file").write_text("not a directory")
    cfg = config(tmp_path, "daemon-baddir", recording={"directory": str(tmp_path / "file" / "rec")})
    with pytest.raises(InputError, match="recording.directory"):
        Daemon(cfg, analyse=rms_analyse).start()
