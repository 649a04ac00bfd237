"""End to end with real processes on loopback: rig process → zenoh or CAN → daemon process → a separate
``alerts`` subscriber process; the recording it leaves replays to the same diagnoses; SIGKILL and restart
salvage the recording. The real analysis (monitor.analysis.diagnosis) runs in the daemon.
"""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from monitor.io.recording import RecordingReader
from testkit import wait_file, wait_for

BIN = [sys.executable, "-c", "import sys; from monitor.cli import main; sys.exit(main(sys.argv[1:]))"]
REPO = Path(__file__).resolve().parents[3]


def free_port(kind=socket.SOCK_STREAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def gateway_toml(tmp: Path, ingest: str, zport: int, cport: int | None = None) -> Path:
    can = ingest == "can"
    text = f"""
[gateway]
site = "e2e"
id = "gw1"

[transport]
kind = "{ingest}"
[transport.zenoh]
mode = "peer"
listen = ["tcp/127.0.0.1:{zport}"]
"""
    if can:
        text += f"""[transport.can]
interface = "udp_multicast"
port = {cport}
multicast_interface = "127.0.0.1"
[transport.publish]
mode = "peer"
listen = ["tcp/127.0.0.1:{zport}"]
"""
    for i, b in enumerate(("spalled", "healthy")):
        text += f"""
[[bearings]]
id = "{b}"
machine = "rig"
geometry = "kankar2011"
axes = ["x"]
fs_hz = 25600
speed = {{ source = "fixed", rpm = 5000 }}
{f'can_ids = {{ x = {0x100 + i} }}' if can else ''}
"""
    # 0.5 s windows every 0.25 s: the third window (the alarm, 3 windows of persistence) ends 1 s in.
    text += f"""
[windows]
length_s = 0.5
overlap = 0.5

[recording]
directory = "{tmp / 'rec'}"
flush_interval_s = 1.0

# The rig stops after its 3 s while the scenario goes on (status, CLI processes): on a loaded machine past
# the default 10 s, and the daemon would rightly report both channels silent (tested in test_daemon.py).
[limits]
silent_after_s = 600
"""
    p = tmp / "gateway.toml"
    p.write_text(text)
    return p


# The rig's sensor noise on seeds no shipped model has seen: the response surfaces were fitted on seeds 0
# and 1 (models/data/rig_rsm.json: 2 replicates, seed 0 + replicate) at 1000-5000 rpm, healthy at 5000 rpm
# included, so the default seed 0 at 5000 rpm would test the healthy bearing on a run it was fitted on.
RIG_SEEDS = {"spalled": 11, "healthy": 12}
RIG_SECONDS, RIG_BLOCK_S = 3, 0.1


def rig_toml(tmp: Path, can: bool) -> Path:
    p = tmp / "rig.toml"
    p.write_text(f"""
site = "e2e"
block_s = {RIG_BLOCK_S}
[[bearings]]
id = "spalled"
machine = "rig"
defects = "outer"
rpm = 5000
axes = ["x"]
seed = {RIG_SEEDS["spalled"]}
{'can_ids = { x = 0x100 }' if can else ''}
[[bearings]]
id = "healthy"
machine = "rig"
defects = "none"
rpm = 5000
axes = ["x"]
seed = {RIG_SEEDS["healthy"]}
{'can_ids = { x = 0x101 }' if can else ''}
""")
    return p


# What the rig sends in RIG_SECONDS (2 bearings, one axis each, 10 blocks/s) and the windows the daemon cuts
# from it: 0.5 s windows every 0.25 s of each 3 s stream (gateway_toml) -> 11 per bearing.
BLOCKS_SENT = 2 * round(RIG_SECONDS / RIG_BLOCK_S)
WINDOWS_CUT = 2 * (int((RIG_SECONDS - 0.5) / 0.25) + 1)


def spawn(args, tmp: Path, name: str, env_extra: dict | None = None, **kw):
    out = open(tmp / f"{name}.out", "w")
    err = open(tmp / f"{name}.err", "w")
    env = {**os.environ, "PYTHONUNBUFFERED": "1", **(env_extra or {})}
    return subprocess.Popen(BIN + args, stdout=out, stderr=err, cwd=REPO, env=env, **kw)


def query_status(zport: int, timeout: float = 60.0) -> dict:
    """The daemon's status, asked over zenoh; retried while the daemon is still starting (its imports and
    warm-up take a few seconds alone, 15 s and more on a loaded machine)."""
    from monitor.transports import TransportInitError, make_transport

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            with make_transport("zenoh", mode="client", connect=[f"tcp/127.0.0.1:{zport}"]) as t:
                replies = t.query("plant/e2e/gw1/bearing-monitor/status", timeout=1.0)
                if replies:
                    return json.loads(replies[0][1])
        except TransportInitError:  # not listening yet
            pass
        time.sleep(0.1)
    raise AssertionError("daemon status never answered")


def wait_status(zport: int, done, timeout: float = 30.0) -> dict:
    """The daemon's status once ``done(status)`` holds (asked again until then, or the deadline)."""
    deadline = time.monotonic() + timeout
    while True:
        status = query_status(zport)
        if done(status) or time.monotonic() > deadline:
            return status
        time.sleep(0.1)


def lines(path: Path) -> list[dict]:
    return [json.loads(x) for x in path.read_text().splitlines() if x.startswith("{")]


def run_scenario(tmp: Path, ingest: str) -> dict:
    zport = free_port()
    cport = free_port(socket.SOCK_DGRAM) if ingest == "can" else None
    cfg = gateway_toml(tmp, ingest, zport, cport)
    # systemd Type=notify stand-in: a datagram socket the daemon reports READY/WATCHDOG/STOPPING to
    notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    notify.bind(str(tmp / "notify.sock"))
    notify.settimeout(0.2)
    notes: list[str] = []
    reading = [True]

    def read_notes():  # read as systemd does: a full datagram queue would block the sender
        while reading[0]:
            try:
                notes.append(notify.recv(4096).decode())
            except (socket.timeout, OSError):
                pass

    import threading

    reader = threading.Thread(target=read_notes, daemon=True)
    reader.start()
    daemon = spawn(["run", "--config", str(cfg), "--json"], tmp, "daemon",
                   {"NOTIFY_SOCKET": str(tmp / "notify.sock"), "WATCHDOG_USEC": "600000"})
    procs = [daemon]
    extra = {}
    try:
        status0 = query_status(zport)  # the daemon is up and its status queryable answers
        alerts = spawn(["alerts", "--json", "--connect", f"tcp/127.0.0.1:{zport}", "--duration", "300"], tmp, "alerts")
        procs.append(alerts)
        assert wait_file(tmp / "alerts.err", "subscribed", 60), (tmp / "alerts.err").read_text()
        rig_args = ["rig", "--config", str(rig_toml(tmp, ingest == "can")), "--duration", str(RIG_SECONDS)]
        if ingest == "can":
            rig_args += ["--transport", "can", "--can-port", str(cport), "--can-multicast-interface", "127.0.0.1"]
        else:
            rig_args += ["--connect", f"tcp/127.0.0.1:{zport}"]
        rig = spawn(rig_args, tmp, "rig")
        procs.append(rig)
        assert rig.wait(120) == 0, (tmp / "rig.err").read_text()
        assert f"sent {BLOCKS_SENT} blocks" in (tmp / "rig.err").read_text()
        # every block in and every window analysed (then published, before the SIGTERM below)
        status = wait_status(zport, lambda s: s["blocks_in"] >= BLOCKS_SENT
                             and s["counters"]["windows_analysed"] >= WINDOWS_CUT)
        ep = f"tcp/127.0.0.1:{zport}"
        extra["status_cli"] = subprocess.run(BIN + ["status", "--json", "--connect", ep], capture_output=True,
                                             text=True, cwd=REPO, timeout=120)
        extra["current"] = subprocess.run(BIN + ["alerts", "--current", "--json", "--connect", ep, "--duration", "0.2"],
                                          capture_output=True, text=True, cwd=REPO, timeout=120)
        daemon.send_signal(signal.SIGTERM)
        assert daemon.wait(30) == 0, (tmp / "daemon.err").read_text()
        alerts.send_signal(signal.SIGTERM)
        alerts.wait(30)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    reading[0] = False
    reader.join(2)
    notify.setblocking(False)  # the daemon has exited: what it sent is in the socket, read it all
    while True:
        try:
            notes.append(notify.recv(4096).decode())
        except (BlockingIOError, OSError):
            break
    notify.close()
    return {"status0": status0, "status": status, "alerts": lines(tmp / "alerts.out"),
            "live": lines(tmp / "daemon.out"), "tmp": tmp, "notify": notes, **extra}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The zenoh and the CAN scenario side by side (separate ports and processes): half the wall time."""
    from concurrent.futures import ThreadPoolExecutor

    with ThreadPoolExecutor(2) as pool:
        z = pool.submit(run_scenario, tmp_path_factory.mktemp("e2e-zenoh"), "zenoh")
        c = pool.submit(run_scenario, tmp_path_factory.mktemp("e2e-can"), "can")
        return {"zenoh": z.result(), "can": c.result()}


@pytest.fixture(scope="module")
def zenoh_run(runs):
    return runs["zenoh"]


@pytest.fixture(scope="module")
def can_run(runs):
    return runs["can"]


def _alarms(run, bearing):
    return [a for a in run["alerts"] if a["bearing"] == bearing and a["state"] == "alarm"]


def test_zenoh_alarm_reaches_a_separate_subscriber(zenoh_run):
    (alarm,) = _alarms(zenoh_run, "spalled")
    assert alarm["fault"] == "outer_race" and alarm["severity"] in ("low", "medium", "high")
    assert {"bearing", "fault", "severity", "state", "time"} <= alarm.keys()


def test_zenoh_no_alert_for_the_healthy_bearing(zenoh_run):
    # The healthy rig's varying-compliance lines sit at Nb*FTF = BPFO: the envelope alone calls them
    # outer_race; the fused verdict (response-surface residuals, classifiers) must not alarm.
    assert [a for a in zenoh_run["alerts"] if a["bearing"] == "healthy"] == []


def test_status_and_clean_shutdown(zenoh_run):
    s = zenoh_run["status"]
    assert s["state"] == "running" and s["sequence_gaps"] == 0 and s["blocks_dropped"] == 0
    assert s["blocks_in"] == BLOCKS_SENT and s["counters"]["windows_analysed"] == WINDOWS_CUT
    assert s["counters"]["windows_dropped"] == 0 and s["counters"]["malformed"] == 0
    # SIGTERM: a clean stop (exit 0, run_scenario) that finished the segment and holds every block sent
    assert list((zenoh_run["tmp"] / "rec").glob("*.part")) == []
    raw = list(RecordingReader(zenoh_run["tmp"] / "rec").iter_messages(kinds=["raw"]))
    assert len(raw) == BLOCKS_SENT


def test_status_command_current_alerts_and_systemd_notify(zenoh_run):
    out = zenoh_run["status_cli"]
    assert out.returncode == 0, out.stderr
    (status,) = json.loads(out.stdout).values()
    assert status["gateway"] == "gw1" and status["blocks_in"] > 0 and status["recording"]["enabled"]
    assert set(status["last_diagnosis"]) == {"plant/e2e/rig/spalled/x", "plant/e2e/rig/healthy/x"}
    cur = [json.loads(x) for x in zenoh_run["current"].stdout.splitlines()]
    assert {(c["bearing"], c["type"]) for c in cur} >= {("spalled", "state"), ("healthy", "state")}
    assert next(c for c in cur if c["bearing"] == "spalled")["state"] == "alarm"  # for a late joiner
    notes = zenoh_run["notify"]
    assert notes[0].startswith("READY=1") and "STOPPING=1" in notes and "WATCHDOG=1" in notes


def test_recording_holds_raw_diagnoses_alerts_and_replays_the_same(zenoh_run):
    rec = zenoh_run["tmp"] / "rec"
    topics = RecordingReader(rec).topics()
    assert topics["plant/e2e/rig/spalled/accel/x"] == "raw"
    assert topics["plant/e2e/rig/spalled/diagnosis"] == "json" and topics["plant/e2e/rig/spalled/alert"] == "json"
    out = subprocess.run(BIN + ["replay", str(rec), "--json"], capture_output=True, text=True, cwd=REPO, timeout=180)
    assert out.returncode == 0, out.stderr
    replayed = [json.loads(x) for x in out.stdout.splitlines()]

    def diag(msgs):
        return [(m["key"], m["window_start_ns"], m["fault"], round(m["confidence"], 9))
                for m in msgs if m["type"] == "diagnosis"]

    live = diag(zenoh_run["live"])
    assert len(live) == WINDOWS_CUT and sorted(diag(replayed)) == sorted(live)
    assert [(a["bearing"], a["state"]) for a in replayed if a["type"] == "alert"] == \
        [(a["bearing"], a["state"]) for a in zenoh_run["live"] if a["type"] == "alert"]


def test_can_alarm_reaches_a_separate_subscriber(can_run):
    (alarm,) = _alarms(can_run, "spalled")
    assert alarm["fault"] == "outer_race"
    s = can_run["status"]
    assert s["transport"] == "can" and s["sequence_gaps"] == 0 and s["blocks_in"] == BLOCKS_SENT
    assert s["counters"]["windows_analysed"] == WINDOWS_CUT


def test_sigkill_during_recording_is_salvaged_on_restart(tmp_path):
    """SIGKILL mid-stream, then a restart: the interrupted segment is salvaged and holds the stream, without
    a hole, up to at most the last flush interval before the kill, in signal time: the last sample recorded
    against the last sample sent. The sender is this test, so that nothing is in flight at the kill: each
    block leaves once the daemon has counted the one before and one block's time has passed since (a sensor
    never delivers faster than real time), so the daemon receives the blocks at least a block apart."""
    import numpy as np

    from monitor import wire
    from monitor.transports import make_transport

    fs, flush_s, n_blocks = 25600.0, 1.0, 40  # gateway_toml's rate and flush interval; 4 flush intervals
    n = round(RIG_BLOCK_S * fs)
    zport = free_port()
    cfg = gateway_toml(tmp_path, "zenoh", zport)
    daemon = spawn(["run", "--config", str(cfg), "--quiet"], tmp_path, "daemon")
    keys = [f"plant/e2e/rig/{b}/accel/x" for b in ("spalled", "healthy")]
    sent_end_ns = {}
    try:
        query_status(zport)
        with make_transport("zenoh", mode="client", connect=[f"tcp/127.0.0.1:{zport}"]) as t:
            assert t.wait_ready(keys[0], timeout=10.0)

            def blocks_in() -> int:
                replies = t.query("plant/e2e/gw1/bearing-monitor/status", timeout=1.0)
                return json.loads(replies[0][1])["blocks_in"] if replies else -1

            rng = np.random.default_rng(5)
            t0_ns = time.time_ns()
            for k in range(n_blocks):
                for key in keys:
                    start_ns = t0_ns + round(k * n * 1e9 / fs)
                    t.send(key, wire.encode_array(rng.normal(size=n), fs, start_ns, k))
                    sent_end_ns[key] = start_ns + round(n * 1e9 / fs)
                assert wait_for(lambda: blocks_in() == 2 * (k + 1), 30)  # received: nothing in flight
                time.sleep(RIG_BLOCK_S)  # the pace of the stream (the next block's samples), not a wait
            daemon.send_signal(signal.SIGKILL)
            daemon.wait(30)
    finally:
        if daemon.poll() is None:
            daemon.kill()
            daemon.wait()
    assert len(list((tmp_path / "rec").glob("*.mcap.part"))) == 1
    restarted = spawn(["run", "--config", str(cfg), "--duration", "0.5"], tmp_path, "daemon2")
    assert restarted.wait(120) == 0, (tmp_path / "daemon2.err").read_text()
    assert "salvaged" in (tmp_path / "daemon2.err").read_text()
    assert list((tmp_path / "rec").glob("*.part")) == []
    first = sorted((tmp_path / "rec").glob("*.mcap"))[0]  # the salvaged segment (names sort by start time)
    for key in keys:
        blocks = [wire.decode_header(m.data) for m in RecordingReader(first).iter_messages(key)]
        assert [h.seq for h in blocks] == list(range(len(blocks)))  # what is there is the stream's start, whole
        last_end_ns = blocks[-1].t0_ns + round(blocks[-1].n * 1e9 / blocks[-1].fs)
        lost_s = (sent_end_ns[key] - last_end_ns) / 1e9
        print(f"SIGKILL: {key}: {lost_s:.1f} s of the {n_blocks * RIG_BLOCK_S:g} s sent lost")
        # The recorder flushes at the first write at least flush_s after its last flush (its flusher thread
        # may flush sooner): unflushed at the kill are blocks received less than flush_s after the last
        # flush, at most flush_s / block_s of them at the pace above, plus one for the rounding of the pace.
        assert 0 <= lost_s <= flush_s + RIG_BLOCK_S + 1e-9


def test_replay_publish_republishes_raw_streams_and_diagnoses(zenoh_run):
    from monitor.transports import make_transport

    rec = zenoh_run["tmp"] / "rec"
    raw_recorded = list(RecordingReader(rec).iter_messages(kinds=["raw"]))
    port = free_port()
    with make_transport("zenoh", mode="peer", listen=[f"tcp/127.0.0.1:{port}"], queue_size=100_000) as sub:
        sub.subscribe("plant/e2e/**")
        out = subprocess.run(BIN + ["replay", str(rec), "--publish", "--connect", f"tcp/127.0.0.1:{port}", "--quiet"],
                             capture_output=True, text=True, cwd=REPO, timeout=180)
        assert out.returncode == 0, out.stderr
        n_diag = len([m for m in zenoh_run["live"] if m["type"] == "diagnosis"])
        got = []

        def arrived():  # everything expected received, or a message more that says what went wrong
            while (m := sub.recv(0.1)) is not None:
                got.append(m)
            return len([m for m in got if "/accel/" in m.key]) >= len(raw_recorded) and \
                len([m for m in got if m.key.endswith("/diagnosis")]) >= n_diag

        assert wait_for(arrived, 60)
        while (m := sub.recv(0.2)) is not None:  # and nothing more
            got.append(m)
    raw = [m.payload for m in got if "/accel/" in m.key]
    assert raw == [m.data for m in raw_recorded]  # the recorded wire bytes, in order
    assert len([m for m in got if m.key.endswith("/diagnosis")]) == n_diag
