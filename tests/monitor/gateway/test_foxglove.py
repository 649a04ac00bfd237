"""Foxglove (issue 18), with real processes and files on loopback.

* The live view: ``bearing-monitor run --embedded --foxglove 127.0.0.1:0`` (the rig and the daemon over
  zenoh), a plain WebSocket client (the `websockets` package, not foxglove-sdk) speaking the Foxglove
  WebSocket protocol (subprotocol foxglove.sdk.v1: JSON ``serverInfo``/``advertise``/``subscribe``; binary
  message data = opcode 0x01, uint32 subscription id, uint64 log time, payload), and a second viewer that
  subscribes to everything and then never reads. The daemon must go on serving the first viewer, count
  both in ``status``, and exit 0 on SIGTERM.
* The recordings, read with a second MCAP implementation: the TypeScript @mcap/core through node, the
  protobuf channels decoded by protobufjs from their FileDescriptorSet (tests/node/read_mcap.mjs, installed
  with ``npm ci`` into tests/node/node_modules by the fixture below on first use): the recording of that
  same ``run --embedded`` has a waveform channel per accel stream holding its blocks' samples, and an
  envelope spectrum per diagnosed window; a recording of known samples decodes to them within the int16
  quantisation.
"""
from __future__ import annotations

import asyncio
import json
import os
import re
import shutil
import signal
import struct
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor

from pathlib import Path

import numpy as np
import pytest

from monitor import keys, wire
from monitor.io import foxglove as fx
from monitor.io.recording import KIND_RAW, Recorder, RecordingReader
from testkit import BIN, free_port, wait_for

websockets = pytest.importorskip("websockets")

SUBPROTOCOL = "foxglove.sdk.v1"  # what foxglove-sdk 0.30 serves (the successor of foxglove.websocket.v1)
SPALLED = "plant/demo/rig/spalled"


def _start_daemon(tmp_path):
    zport = free_port()
    proc = subprocess.Popen(
        BIN + ["run", "--embedded", "--foxglove", "127.0.0.1:0", "--endpoint", f"tcp/127.0.0.1:{zport}",
               "--live-port", "-1", "--recordings", str(tmp_path / "rec"), "--quiet"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=tmp_path)
    url, lines = None, []
    found = threading.Event()

    def read():  # the log goes on after the URL: keep draining stderr so the daemon never blocks on it
        nonlocal url
        for line in proc.stderr:
            lines.append(line)
            m = re.search(r"Foxglove live view on (ws://\S+)", line)
            if m and url is None:
                url = m.group(1)
                found.set()
        found.set()

    threading.Thread(target=read, daemon=True).start()
    assert found.wait(60) and url, "no live view URL in the daemon's log:\n" + "".join(lines)
    return proc, url, zport, lines


async def _advertised(ws, wanted: set[str], deadline: float) -> dict[str, dict]:
    """Read until every topic in ``wanted`` has been advertised; topic -> channel."""
    channels: dict[str, dict] = {}
    while not wanted <= set(channels):
        msg = await asyncio.wait_for(ws.recv(), timeout=max(0.1, deadline - time.monotonic()))
        if isinstance(msg, str):
            body = json.loads(msg)
            if body.get("op") == "advertise":
                channels.update({c["topic"]: c for c in body["channels"]})
    return channels


def _foxglove_status(zport: int) -> dict:
    """The ``foxglove`` block of the daemon's status, through ``bearing-monitor status`` (zenoh query)."""
    out = subprocess.run(BIN + ["status", "--json", "--connect", f"tcp/127.0.0.1:{zport}", "--timeout", "10"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    return next(iter(json.loads(out.stdout).values()))["foxglove"]


async def _scenario(url: str, zport: int) -> dict:
    deadline = time.monotonic() + 90
    wave_topic, diag_topic = f"{SPALLED}/waveform/x", f"{SPALLED}/diagnosis"
    # The stuck viewer: subscribes to every channel advertised, then never reads (max_queue=1: the client
    # library stops reading its socket, so the server's send queue for it fills).
    stuck = await websockets.connect(url, subprotocols=[SUBPROTOCOL], max_queue=1)
    first = json.loads(await asyncio.wait_for(stuck.recv(), 30))
    chans = await _advertised(stuck, {wave_topic}, deadline)
    await stuck.send(json.dumps({"op": "subscribe", "subscriptions": [
        {"id": i, "channelId": c["id"]} for i, c in enumerate(chans.values())]}))

    async with websockets.connect(url, subprotocols=[SUBPROTOCOL]) as ws:
        # every channel is advertised at once on connection (FoxgloveLive.start)
        chans = await _advertised(ws, {wave_topic, diag_topic}, deadline)
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": 1, "channelId": chans[wave_topic]["id"]}, {"id": 2, "channelId": chans[diag_topic]["id"]}]}))
        got: dict[int, list[tuple[int, bytes]]] = {1: [], 2: []}
        while len(got[1]) < 3 or len(got[2]) < 3:  # three of each: the stream goes on despite the stuck one
            msg = await asyncio.wait_for(ws.recv(), timeout=max(0.1, deadline - time.monotonic()))
            if isinstance(msg, bytes) and msg[0] == 0x01:
                sub_id, log_time = struct.unpack_from("<IQ", msg, 1)
                got[sub_id].append((log_time, msg[13:]))
        both = await asyncio.to_thread(_foxglove_status, zport)
    await stuck.close()
    return {"server": first, "channels": chans, "waveforms": got[1], "diagnoses": got[2], "status": both}


@pytest.fixture(scope="module")
def embedded_run(tmp_path_factory):
    """One ``run --embedded --foxglove`` with both viewers (the live scenario), stopped by SIGTERM: what
    the viewers got, the exit status, the recording directory, the daemon's log."""
    tmp = tmp_path_factory.mktemp("embedded")
    proc, url, zport, lines = _start_daemon(tmp)
    try:
        # in a thread of its own: a test before this one (playwright's sync API) may leave its event loop
        # set in this thread, where asyncio.run refuses to start
        with ThreadPoolExecutor(1) as pool:
            out = pool.submit(asyncio.run, _scenario(url, zport)).result()
        # both viewers gone: none counted any more (a disconnect ends its subscriptions)
        out["left"] = wait_for(lambda: _foxglove_status(zport)["clients"] == 0, 60)
    finally:
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(60)
    return {**out, "url": url, "rc": rc, "recordings": tmp / "rec", "log": lines}


def test_live_view_serves_waveforms_and_diagnoses_to_a_plain_websocket_client(embedded_run):
    out, url, rc, lines = embedded_run, embedded_run["url"], embedded_run["rc"], embedded_run["log"]
    assert out["left"], "viewers still counted after both disconnected"
    assert out["server"]["op"] == "serverInfo"
    # read-only: no capability that lets a viewer publish, call services or set parameters
    assert not set(out["server"].get("capabilities", [])) & {"clientPublish", "services", "parameters"}
    wave = out["channels"][f"{SPALLED}/waveform/x"]
    assert (wave["encoding"], wave["schemaName"]) == ("protobuf", fx.WAVEFORM_NAME)
    assert out["channels"][f"{SPALLED}/diagnosis"]["encoding"] == "json"
    waveform = fx.message_class(fx.WAVEFORM_NAME)
    for log_time, payload in out["waveforms"]:
        m = waveform.FromString(payload)
        # 0.1 s blocks at 25.6 kHz, in m/s², timestamped with the block's first sample (= the log time)
        assert (len(m.samples), m.fs_hz, m.units) == (2560, 25600.0, "m/s^2")
        assert m.timestamp.ToNanoseconds() == log_time
        assert 0 < np.max(np.abs(m.samples)) < 1e4
    faults = {json.loads(p)["fault"] for _, p in out["diagnoses"]}
    assert faults <= {"outer_race", "healthy", "unknown"} and faults
    assert rc == 0, "".join(lines[-20:])
    fox = out["status"]  # taken while both viewers were subscribed
    assert fox["enabled"] and fox["clients"] == 2 and fox["subscriptions"] >= 3, fox
    assert fox["messages_sent"] >= 6 and fox["url"] == url, fox


def test_the_layout_plots_fields_the_recording_has(embedded_run):
    """deploy/foxglove/bearing-monitor.json (the embedded demo's layout) names only topics of that recording,
    and only fields their messages have (protobuf: the schema's fields; JSON: the recorded messages' keys)."""
    layout = (Path(__file__).resolve().parents[3] / "deploy" / "foxglove" / "bearing-monitor.json").read_text()
    paths = set(re.findall(r'\\"([^"\\]+)\\"\.(\w+)', layout))
    assert len(paths) >= 10, paths  # waveforms, spectrum + 5 line families, verdicts (alerts: a whole topic)
    reader = RecordingReader(embedded_run["recordings"])
    topics = reader.topics()
    alerts = set(re.findall(r'"topicPath": "\\"([^"\\]+)\\""', layout))
    assert alerts and alerts <= set(topics), alerts
    for topic, field in paths:
        assert topic in topics, f"{topic} is not in the recording"
        if topics[topic] == "protobuf":
            name = fx.WAVEFORM_NAME if "/waveform/" in topic else fx.SPECTRUM_NAME
            assert field in fx.message_class(name).DESCRIPTOR.fields_by_name, (topic, field)
        else:
            first = next(reader.iter_messages(topic))
            assert field in json.loads(first.data), (topic, field)


# --------------------------------------------------------------------------- a second MCAP implementation

NODE_DIR = Path(__file__).resolve().parents[2] / "node"


@pytest.fixture(scope="session")
def mcap_node():
    """``read(paths) -> dict``: tests/node/read_mcap.mjs on the given files. Installs its packages with
    ``npm ci`` (the committed package-lock.json) the first time, or when the lock file changed."""
    node, npm = shutil.which("node"), shutil.which("npm")
    if node is None or npm is None:
        pytest.skip("node and npm are needed for the second MCAP implementation (@mcap/core): not installed")
    stamp = NODE_DIR / "node_modules" / ".package-lock.json"  # npm writes it on every install
    if not stamp.exists() or stamp.stat().st_mtime < (NODE_DIR / "package-lock.json").stat().st_mtime:
        done = subprocess.run([npm, "ci", "--no-audit", "--no-fund"], cwd=NODE_DIR, capture_output=True,
                              text=True, timeout=600)
        assert done.returncode == 0, f"npm ci in {NODE_DIR} failed:\n{done.stdout}\n{done.stderr}"

    def read(paths) -> dict:
        done = subprocess.run([node, str(NODE_DIR / "read_mcap.mjs"), *map(str, paths)], capture_output=True,
                              text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        return json.loads(done.stdout)

    return read


def test_mcap_core_reads_the_embedded_recording_waveforms_and_spectra(embedded_run, mcap_node):
    files = sorted(embedded_run["recordings"].glob("*.mcap"))
    assert files, "the daemon left no finished recording"
    got = mcap_node(files)
    assert got["topics"] and all(t["errors"] == 0 for t in got["topics"].values()), got["topics"]
    ours = RecordingReader(embedded_run["recordings"])
    raw_topics = sorted(t for t, k in ours.topics().items() if k == KIND_RAW)
    assert len(raw_topics) == 2  # the embedded rig: spalled and healthy, axis x
    for raw in raw_topics:
        wave = keys.waveform_key(raw)
        assert got["topics"][wave]["encoding"] == "protobuf", wave
        assert raw not in got["topics"]  # one copy: the waveform (our reader rebuilds the raw blocks from it)
        blocks = [wire.decode(m.data) for m in ours.iter_messages(raw, kinds=[KIND_RAW])]
        decoded = got["waveforms"][wave]
        assert len(decoded) == len(blocks) == got["topics"][wave]["count"]
        for b, w in zip(blocks, decoded):  # the very samples of the raw block, as float32, and its time
            assert int(w["t0_ns"]) == int(w["log_time"]) == b.t0_ns and w["fs_hz"] == b.fs
            np.testing.assert_array_equal(np.float32(w["samples"]), b.samples.astype(np.float32))
        # one envelope spectrum per diagnosed window, at the diagnosis's time, with the fault lines
        bearing = keys.parse_raw_key(raw).bearing_path
        diag_times = [m.log_time_ns for m in ours.iter_messages(f"{bearing}/diagnosis")]
        spectra = got["spectra"][keys.spectrum_key(raw)]
        assert diag_times and [int(s["log_time"]) for s in spectra] == diag_times
        for s in spectra:
            assert 100 < s["points"] <= fx.MAX_SPECTRUM_POINTS and s["amplitude_max"] > 0
            assert s["bpfo_lines_hz"][0] == pytest.approx(s["bpfo_hz"], rel=1e-6) and s["shaft_hz"] > 0


@pytest.mark.parametrize("compression", ["lz4", "zstd"])  # the default and the other compressing choice
def test_mcap_core_decodes_waveforms_to_the_samples_that_went_in(tmp_path, mcap_node, compression):
    """Known samples, recorded by our writer: @mcap/core + protobufjs give them back within the int16
    quantisation (half a step, ``scale / 2``, plus float32's rounding of the product, 2**-24 relative)."""
    rng = np.random.default_rng(18)
    key, fs = keys.raw_key("t", "m", "b", "x"), 25_600.0
    sent = [rng.normal(scale=3.0, size=2560) for _ in range(5)]
    with Recorder(tmp_path, compression=compression) as rec:
        for seq, x in enumerate(sent):
            rec.write_raw(key, wire.encode_array(x, fs, 10**18 + seq * 10**8, seq))
    got = mcap_node(sorted(tmp_path.glob("*.mcap")))["waveforms"][keys.waveform_key(key)]
    assert [int(w["seq"]) for w in got] == list(range(5))
    for x, w in zip(sent, got):
        err = np.abs(np.float64(w["samples"]) - x)
        assert np.all(err <= w["scale"] / 2 + np.abs(x) * 2.0**-24), err.max()
        assert err.max() > 0  # quantised, so the check above is not vacuous


@pytest.mark.parametrize("text, expected", [("8765", ("127.0.0.1", 8765)), ("0.0.0.0:0", ("0.0.0.0", 0)),
                                            ("[::1]:9000", ("::1", 9000)), ("localhost:1", ("localhost", 1))])
def test_foxglove_address_parses(text, expected):
    from monitor.gateway.foxglove import parse_address

    assert parse_address(text) == expected


@pytest.mark.parametrize("text, says", [("127.0.0.1:abc", "port 'abc' is not a number"),
                                        ("70000", "not in 0-65535"), (":8765", "no host"),
                                        ("gateway.local:8765", "not an IP address")])
def test_a_malformed_foxglove_address_is_one_line_and_exit_2(text, says):
    out = subprocess.run(BIN + ["run", "--embedded", "--foxglove", text], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and says in out.stderr and len(out.stderr.strip().splitlines()) == 1, out.stderr


def test_live_waveforms_are_thinned_to_the_configured_rate_in_block_time():
    """FoxgloveLive sends a channel's block only if it starts 1 / waveform_max_hz after the last one sent
    (block time, t0), counts the others, and starts afresh when t0 goes back (a restarted publisher)."""
    from monitor.gateway.foxglove import FoxgloveLive

    key = keys.raw_key("s", "m", "b", "x")
    live = FoxgloveLive("127.0.0.1", 0, [key], waveform_max_hz=2.0).start()

    async def view() -> list[int]:
        async with websockets.connect(live.url, subprotocols=[SUBPROTOCOL]) as ws:
            chans = await _advertised(ws, {keys.waveform_key(key)}, time.monotonic() + 30)
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": 1, "channelId": chans[keys.waveform_key(key)]["id"]}]}))
            assert await asyncio.to_thread(wait_for, lambda: live._subs.counts() == (1, 1), 30)
            x = np.zeros(100)
            # 0.1 s blocks: t0 = 0.0 ... 1.1 s, then back to 0 (sent: 0.0, 0.5, 1.0 and the restart)
            for seq, t in enumerate([*range(12), 0]):
                p = wire.encode_array(x, 1000.0, 10**18 + t * 10**8, seq)
                live.offer_raw(key, p, wire.decode_header(p))
            times = []
            while len(times) < 4:
                msg = await asyncio.wait_for(ws.recv(), 30)
                if isinstance(msg, bytes) and msg[0] == 0x01:
                    times.append(struct.unpack_from("<IQ", msg, 1)[1])
            return times

    try:
        with ThreadPoolExecutor(1) as pool:  # see embedded_run: an event loop of its own
            times = pool.submit(asyncio.run, view()).result()
    finally:
        live.stop()
    assert [(t - 10**18) // 10**8 for t in times] == [0, 5, 10, 0]
    assert live.thinned == 9 and live.stats()["waveforms_thinned"] == 9
