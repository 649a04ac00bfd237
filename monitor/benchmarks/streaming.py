"""Streaming service figures (issue 6), each measured in this run on this machine.

- ``wire_decode_mb_per_s`` / ``wire_encode_mb_per_s``: raw-block codec on 0.1 s blocks at 51.2 kHz (int16).
- ``zenoh_msgs_per_s_10kb``: 10 KiB raw blocks from a publisher *process* to a subscriber session of this
  process over loopback TCP (publisher congestion control BLOCK: nothing dropped).
- ``ingest_channels_51k2``: how many 51.2 kHz channels (0.1 s blocks, 10 per second) the daemon's ingest
  path sustains — wire validation, sequence checks, MCAP recording (the default lz4 chunks), windowing —
  measured as the unpaced rate of `Daemon.handle` in its single ingest thread combined with the zenoh
  receive rate above as if both ran serially on one interpreter (they share the GIL):
  ``1 / (1/handle + 1/zenoh) / 10``. Analysis is not part of it (its windows are queued and,
  under overload, dropped and counted: ingest never waits for analysis). With the recording's Foxglove
  waveform channel as the blocks' only copy (the default); ``ingest_channels_51k2_no_foxglove`` with the
  raw channel instead (``recording.foxglove = false``), measured in the same run, alternately, and
  ``ingest_foxglove_ratio`` the ratio of the two handle rates (issue 18: what recording each block as its
  waveform, float32 protobuf, costs the ingest against its raw wire bytes; docs/streaming.md "One copy").
  ``ingest_live_view_ratio``: the handle rate with the live view on and a Foxglove viewer (a websockets
  client in a process of its own, as Foxglove is on another machine) subscribed to every channel, at the
  default thinning (``foxglove.waveform_max_hz``, 1 a second per channel), over the rate without (the
  recorded copy off in both). The three kinds of run in turn, three rounds, the best of three each.
- ``ingest_64ch_blocks_lost``: the target load run for real: 64 channels at 51.2 kHz for 4 s, paced in
  real time by another process, into a daemon that records and runs the real analysis; blocks sent minus
  blocks recorded (0 = none lost). ``ingest_64ch_windows_dropped``: analysis windows shed (counted) meanwhile.
- ``alert_latency_p99_ms``: 16 channels published in real time by another process; for every window,
  the time from the window's end (the wall clock of its last sample) to the arrival of its diagnosis in a
  third process (the alert of a window takes the same path one state-machine step later).
- ``replay_realtime_factor``: `bearing-monitor replay` code path (MCAP reader → daemon → full diagnosis,
  1 s windows, 50 % overlap) on 60 s of one 25.6 kHz rig channel: signal seconds per wall second, with the
  CLI's default analysis processes (one per core), their one-off start-up excluded (printed);
  ``replay_realtime_factor_in_thread``: the same with ``--workers 0`` (analysis in the replay's thread).
- ``*_envelope_only``: the same two with the analysis reduced to the envelope part of the pipeline, so that
  one run shows what the response surface and the classifiers cost on the way to an alert.
"""
from __future__ import annotations

import json
import socket
import subprocess
import sys
import tempfile
import time

NAME = "streaming service (wire, zenoh, daemon ingest, alert latency, replay)"

FS = 51_200.0
BLOCK = 5_120  # 0.1 s


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


_PUBLISHER = r"""
import sys, time, numpy as np
from monitor import wire
from monitor.transports import make_transport
ep, n, channels, realtime, fs, block = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4] == "1", float(sys.argv[5]), int(sys.argv[6])
rng = np.random.default_rng(0)
keys = [f"plant/bench/m{c // 4}/b{c % 4}/accel/x" for c in range(channels)]
with make_transport("zenoh", mode="peer", connect=[ep]) as t:
    t.wait_ready(keys[0], 10.0)
    t.wait_ready(keys[-1], 10.0)
    start_ns = time.time_ns()
    start = time.monotonic()
    for seq in range(n):
        t0 = start_ns + round(seq * block * 1e9 / fs)
        # fresh noise per block: a repeated block would be a periodic signal with lines at 1/block_s
        payload = wire.encode_array(rng.normal(size=block), fs, t0, seq, scale=1e-3)
        if realtime:  # a sensor sends a block once its last sample exists
            delay = start + (seq + 1) * block / fs - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        for k in keys:
            t.send(k, payload)
    time.sleep(0.5)
"""

_SUBSCRIBER = r"""
import json, sys, time
from monitor.transports import make_transport
ep, expect = sys.argv[1], int(sys.argv[2])
lat = []
with make_transport("zenoh", mode="client", connect=[ep]) as t:
    t.subscribe("plant/**/diagnosis")
    print("ready", flush=True)
    deadline = time.monotonic() + 60
    while len(lat) < expect and time.monotonic() < deadline:
        m = t.recv(1.0)
        if m is not None:
            lat.append((m.recv_ns - json.loads(m.payload)["window_end_ns"]) / 1e6)
print(json.dumps(lat), flush=True)
"""


def _codec(progress) -> dict[str, float]:
    import numpy as np

    from monitor import wire

    x = np.random.default_rng(0).normal(size=BLOCK)
    p = wire.encode_array(x, FS, 0, 0)
    n = 3000
    t = time.perf_counter()
    for i in range(n):
        wire.encode_array(x, FS, 0, i)
    enc = time.perf_counter() - t
    t = time.perf_counter()
    for _ in range(n):
        wire.decode(p)
    dec = time.perf_counter() - t
    progress(f"wire: encode {n / enc:.0f} blocks/s, decode {n / dec:.0f} blocks/s ({len(p)} B)")
    return {"wire_encode_mb_per_s": n * len(p) / enc / 1e6, "wire_decode_mb_per_s": n * len(p) / dec / 1e6}


def _zenoh_rate(progress) -> float:
    from monitor.transports import make_transport

    ep = f"tcp/127.0.0.1:{_free_port()}"
    n, channels = 1000, 4
    with make_transport("zenoh", mode="peer", listen=[ep], queue_size=100_000) as rx:
        rx.subscribe("plant/**")
        proc = subprocess.Popen([sys.executable, "-c", _PUBLISHER, ep, str(n), str(channels), "0", str(FS), str(BLOCK)])
        got, t_first = 0, None
        while got < n * channels:
            m = rx.recv(10.0)
            if m is None:
                break
            if t_first is None:
                t_first = time.perf_counter()
            got += 1
        dt = time.perf_counter() - t_first
        proc.wait(30)
        dropped = rx.stats.dropped
    rate = (got - 1) / dt
    progress(f"zenoh: {got} messages of {2 * BLOCK + 48} B from another process at {rate:.0f}/s, {dropped} dropped")
    return rate


_VIEWER = r"""
import asyncio, json, sys
import websockets
async def main(url, expect):
    async with websockets.connect(url, subprotocols=["foxglove.sdk.v1"], max_size=None) as ws:
        channels = {}
        while len(channels) < expect:  # advertised on connection, in messages of at most 100 channels
            msg = await asyncio.wait_for(ws.recv(), 30)
            if isinstance(msg, str) and json.loads(msg).get("op") == "advertise":
                channels.update({c["id"]: c["topic"] for c in json.loads(msg)["channels"]})
        await ws.send(json.dumps({"op": "subscribe", "subscriptions": [
            {"id": i, "channelId": c} for i, c in enumerate(channels)]}))
        print("subscribed", flush=True)
        stop = asyncio.get_running_loop().run_in_executor(None, sys.stdin.readline)
        got = 0
        while not stop.done():
            try:
                msg = await asyncio.wait_for(ws.recv(), 0.2)
            except asyncio.TimeoutError:
                continue
            if isinstance(msg, bytes) and msg[:1] == b"\x01":
                got += 1
        print(got, flush=True)
asyncio.run(main(sys.argv[1], int(sys.argv[2])))
"""


class _Viewer:
    """A Foxglove viewer in a process of its own (as a real one is: Foxglove on the engineer's machine, not in
    the gateway's interpreter): connects to ``url`` (the live view), subscribes to all ``channels`` it
    advertises and reads until `close`, which returns how many messages it got."""

    def __init__(self, url: str, channels: int) -> None:
        self._proc = subprocess.Popen([sys.executable, "-c", _VIEWER, url, str(channels)], stdin=subprocess.PIPE,
                                      stdout=subprocess.PIPE, text=True)
        if self._proc.stdout.readline().strip() != "subscribed":
            self._proc.kill()
            raise RuntimeError(f"no Foxglove viewer could subscribe at {url}")

    def close(self) -> int:
        out = self._proc.communicate("stop\n", timeout=30)[0]
        return int(out.split()[-1])


def _ingest_rate(progress, waveforms: bool = True, viewer: bool = False) -> float:
    """Blocks per second through `Daemon.handle` (module docstring); ``viewer``: with the live view on and a
    Foxglove viewer subscribed to every channel (issue 18: what a connected viewer costs the ingest)."""
    import numpy as np

    from monitor import wire
    from monitor.gateway.config import load_config
    from monitor.gateway.daemon import Daemon

    channels = 64
    with tempfile.TemporaryDirectory() as tmp:
        cfg = load_config(data={
            "gateway": {"site": "bench"}, "transport": {"kind": "virtual", "virtual": {"channel": "bench-ingest"}},
            "bearings": [{"id": f"b{c % 4}", "machine": f"m{c // 4}", "geometry": "6205", "fs_hz": FS,
                          "speed": {"source": "fixed", "rpm": 1800}} for c in range(channels)],
            "limits": {"analysis_queue_windows": 1}, "recording": {"directory": tmp}}, environ={})
        d = Daemon(cfg, analyse=lambda *a, **k: None)  # windows are cut and queued, not analysed
        d.recorder = None
        from monitor.io.recording import Recorder

        d.recorder = Recorder(tmp, metadata=cfg.recording_metadata(), waveforms=waveforms,
                              compression=cfg.recording.compression)  # the default: lz4
        watcher = None
        if viewer:
            from monitor.gateway.foxglove import FoxgloveLive

            # the configured thinning (foxglove.waveform_max_hz): what a viewer of every channel costs as deployed
            d.foxglove_live = FoxgloveLive("127.0.0.1", 0, d.by_key,
                                           waveform_max_hz=cfg.foxglove.waveform_max_hz).start()
            watcher = _Viewer(d.foxglove_live.url, 2 * channels)  # a waveform and a spectrum per channel
            # the SDK applies a subscription after the viewer sent it: timed from when all of them hold
            deadline = time.monotonic() + 30
            while d.foxglove_live.stats()["subscriptions"] < 2 * channels:
                if time.monotonic() > deadline:
                    raise RuntimeError(f"the viewer holds {d.foxglove_live.stats()['subscriptions']} of "
                                       f"{2 * channels} subscriptions after 30 s")
                time.sleep(0.01)
        rng = np.random.default_rng(1)
        keys = list(d.by_key)
        seconds = 3
        # distinct noise for every block of every channel: identical blocks would let zstd cheat
        payloads = [[wire.encode_array(rng.normal(size=BLOCK), FS, 10**18 + round(s * BLOCK * 1e9 / FS), s,
                                       scale=1e-3) for _ in keys] for s in range(seconds * 10)]
        t = time.perf_counter()
        n = 0
        for s in range(seconds * 10):
            for k, p in zip(keys, payloads[s]):
                d.handle(k, p)
                n += 1
        dt = time.perf_counter() - t
        d.recorder.close()
        if watcher is not None:
            live = d.foxglove_live
            received = watcher.close()  # the viewer leaves first: a server stopped under it is an error of its own
            live.stop()
            progress(f"ingest with a Foxglove viewer on every channel: {live.sent} waveforms sent to it "
                     f"({live.thinned} thinned, at most {live.waveform_max_hz:g}/s a channel), "
                     f"{live.dropped} dropped at the hand-off queue, {received} received")
        size = sum(f.stat().st_size for f in __import__("pathlib").Path(tmp).glob("*.mcap"))
    rate = n / dt
    what = (" (the blocks as Foxglove waveforms)" if waveforms else " (the raw channel)") + (" (a Foxglove viewer subscribed)" if viewer else "")
    progress(f"ingest{what}: {n} blocks ({channels} ch x {seconds} s) "
             f"handled + recorded at {rate:.0f} blocks/s, {size / 1e6:.1f} MB written")
    return rate


def _ingest_live(progress) -> dict[str, float]:
    """64 channels at 51.2 kHz for 4 s, paced in real time by another process, into a recording daemon
    running the real analysis: every block must arrive and be recorded (analysis windows may be dropped
    under overload, and are counted)."""
    from monitor.gateway.daemon import Daemon

    channels, seconds = 64, 4
    ep = f"tcp/127.0.0.1:{_free_port()}"
    with tempfile.TemporaryDirectory() as tmp:
        cfg = _zenoh_gateway(ep, channels, tmp)
        d = Daemon(cfg).start()
        d.wait_ready()
        pub = subprocess.Popen([sys.executable, "-c", _PUBLISHER, ep, str(seconds * 10), str(channels), "1", str(FS),
                                str(BLOCK)])
        pub.wait(120)
        time.sleep(0.5)
        s = d.status()
        d.stop()
        recorded = sum(1 for _ in __import__("monitor.io.recording", fromlist=["x"]).RecordingReader(tmp)
                       .iter_messages(kinds=["raw"]))
    sent = channels * seconds * 10
    progress(f"live ingest: {channels} ch x 51.2 kHz for {seconds} s: {s['blocks_in']}/{sent} blocks in, "
             f"{recorded} recorded, {s['blocks_dropped']} dropped, {s['sequence_gaps']} gaps; analysis "
             f"{s['counters']['windows_analysed']} windows, {s['counters']['windows_dropped']} dropped")
    return {"ingest_64ch_blocks_lost": float(sent - recorded),
            "ingest_64ch_windows_dropped": float(s["counters"]["windows_dropped"])}


def _zenoh_gateway(endpoint: str, channels: int, recordings: str, **sections):
    """A gateway listening on ``endpoint`` for ``channels`` 6205 bearings at 51.2 kHz, 1800 rpm."""
    from monitor.gateway.config import load_config

    return load_config(data={
        "gateway": {"site": "bench"}, "transport": {"kind": "zenoh", "zenoh": {"mode": "peer", "listen": [endpoint]}},
        "bearings": [{"id": f"b{c % 4}", "machine": f"m{c // 4}", "geometry": "6205", "fs_hz": FS,
                      "speed": {"source": "fixed", "rpm": 1800}} for c in range(channels)],
        "recording": {"directory": recordings}, **sections}, environ={})


def _envelope_only(samples, fs, geometry, shaft_hz, *, provenance=None):
    """The envelope part of the pipeline alone (module-level: worker processes must import it)."""
    from monitor.analysis.pipeline import analyse_window

    return analyse_window(samples, fs, geometry, shaft_hz, parts=("envelope",), provenance=provenance)


def _latency(progress, analyse=None, label="fused") -> float:
    import numpy as np

    from monitor.gateway.daemon import Daemon

    channels, seconds = 16, 6
    ep = f"tcp/127.0.0.1:{_free_port()}"
    with tempfile.TemporaryDirectory() as tmp:
        cfg = _zenoh_gateway(ep, channels, tmp, windows={"length_s": 1.0, "overlap": 0.0},
                             limits={"analysis_processes": 2})
        d = Daemon(cfg, analyse=analyse).start()
        d.wait_ready()
        expect = channels * (seconds - 1)
        sub = subprocess.Popen([sys.executable, "-c", _SUBSCRIBER, ep, str(expect)], stdout=subprocess.PIPE, text=True)
        sub.stdout.readline()
        time.sleep(0.5)
        pub = subprocess.Popen([sys.executable, "-c", _PUBLISHER, ep, str(seconds * 10), str(channels), "1", str(FS), str(BLOCK)])
        pub.wait(60)
        out = sub.communicate(timeout=60)[0]
        d.stop()
    lat = np.array(json.loads(out.strip().splitlines()[-1]))
    p99 = float(np.percentile(lat, 99)) if lat.size else float("nan")
    progress(f"latency ({label}): {lat.size} windows of {channels} channels, p50 {np.median(lat):.1f} ms, p99 {p99:.1f} ms, "
             f"windows dropped {d.counters['windows_dropped']}")
    return p99


def _replay(progress, analyse=None, label="fused", workers: int | None = None) -> float:
    """Replay speed of `bearing-monitor replay` (``workers`` analysis processes, default as the CLI: one per
    core). Timed from the started daemon (its worker processes spawned and their models loaded: a one-off
    cost of ~1-2 s per replay, reported apart) to the last window analysed."""
    from monitor import wire
    from monitor.cli.replay import default_workers, replay_config
    from monitor.gateway.config import load_config
    from monitor.gateway.daemon import Daemon
    from monitor.io.recording import Recorder
    from simulator.defects import Defect
    from simulator.rig import Rig

    workers = default_workers() if workers is None else workers
    seconds, fs = 60, 25_600.0
    rig = Rig(defects=[Defect(kind="outer")], rpm=5000, fs=fs, sensor=True)
    with tempfile.TemporaryDirectory() as tmp:
        meta = load_config(data={"gateway": {"site": "bench"}, "transport": {"kind": "virtual"},
                                 "bearings": [{"id": "b", "machine": "m", "geometry": "kankar2011", "axes": ["x"],
                                               "fs_hz": fs, "speed": {"source": "fixed", "rpm": 5000}}]},
                           environ={}).recording_metadata()
        with Recorder(tmp, metadata=meta) as rec:
            for s in range(seconds * 10):
                b = rig.read(2560)
                rec.write_raw("plant/bench/m/b/accel/x", wire.encode_array(b.accel_ms2[:, 0], fs, 10**18 + s * 10**8, s))
        data = replay_config(tmp, "max")
        if workers:
            data["limits"] = {"analysis_processes": workers}
        d = Daemon(load_config(data=data, environ={}), backpressure=True, analyse=analyse)
        t_start = time.perf_counter()
        d.start()
        t = time.perf_counter()
        d.finished.wait(120)
        d.drain()
        dt = time.perf_counter() - t
        d.stop()
    factor = seconds / dt
    progress(f"replay ({label}, {workers or 'no'} worker processes): {seconds} s of one 25.6 kHz channel, "
             f"{d.counters['windows_analysed']} windows in {dt:.2f} s ({factor:.0f}x real time) after a start-up "
             f"of {t - t_start:.2f} s")
    return factor


def run(progress) -> dict[str, float]:
    import logging

    logging.getLogger("bearing_monitor.daemon").setLevel(logging.ERROR)  # alerts of the load are not news
    out = _codec(progress)
    zrate = _zenoh_rate(progress)
    # The raw channel (no Foxglove waveform), the waveform as the only copy, and (raw) with a viewer of the live view, in
    # turn, three rounds (the machine drifts, and another job's burst can halve one ~0.2 s run): the best
    # of three each.
    try:
        import websockets  # noqa: F401  (the viewer's client: a test extra)
        kinds = [(False, False), (True, False), (False, True)]
    except ImportError:
        progress("ingest with a Foxglove viewer: skipped (the websockets package is not installed)")
        kinds = [(False, False), (True, False)]
    rates: dict[tuple[bool, bool], list[float]] = {k: [] for k in kinds}
    for _ in range(3):
        for waveforms, viewer in kinds:
            rates[waveforms, viewer].append(_ingest_rate(progress, waveforms, viewer))
    irate, plain = max(rates[True, False]), max(rates[False, False])
    if (False, True) in rates:
        out["ingest_live_view_ratio"] = max(rates[False, True]) / plain
    out["zenoh_msgs_per_s_10kb"] = zrate
    out["ingest_blocks_per_s_51k2"] = irate
    out["ingest_channels_51k2"] = 1.0 / (1.0 / zrate + 1.0 / irate) / 10.0
    out["ingest_channels_51k2_no_foxglove"] = 1.0 / (1.0 / zrate + 1.0 / plain) / 10.0
    out["ingest_foxglove_ratio"] = irate / plain
    out.update(_ingest_live(progress))
    out["alert_latency_p99_ms"] = _latency(progress)
    out["replay_realtime_factor"] = _replay(progress)
    out["replay_realtime_factor_in_thread"] = _replay(progress, workers=0)
    # The same two with the envelope part alone, in the same run: what the models cost.
    out["alert_latency_p99_ms_envelope_only"] = _latency(progress, _envelope_only, "envelope only")
    out["replay_realtime_factor_envelope_only"] = _replay(progress, _envelope_only, "envelope only")
    return out
