"""Stream faults: sequence gaps, duplicated and out-of-order blocks, a publisher restarting, the transport
lost and regained, the router restarting. Each is counted and reported in status, and the daemon recovers
without a restart. A stand-in analysis (RMS) keeps these tests about the stream, not the diagnosis."""
from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from pydantic import BaseModel

from monitor.gateway.daemon import Daemon
from monitor.transports import make_transport

from reliability_helpers import BLOCK, FS, KEY, T0, Events, gateway, noise_block, wait_for

REPO = Path(__file__).resolve().parents[2]


class Verdict(BaseModel):
    fault: str = "healthy"
    confidence: float = 0.9
    severity: str = "none"
    severity_index: float = 0.0
    evidence: list = []
    reason: str = ""


def rms(samples, fs, geometry, shaft_hz, *, provenance=None):
    return Verdict(reason=f"rms {float(np.sqrt(np.mean(samples ** 2))):.3f}")


def test_gaps_duplicates_reordering_and_a_publisher_restart_are_counted(tmp_path):
    ev = Events()
    d = Daemon(gateway(tmp_path, "stream-seq"), analyse=rms, on_event=ev).start()
    try:
        assert d.wait_ready()
        with make_transport("virtual", channel="stream-seq") as tx:
            order = list(range(0, 10)) + [12, 13]           # 10, 11 lost: a gap of 2
            order += [13, 13]                                # block 13 twice more: duplicates
            order += [15, 14, 16]                            # 14 late: one out of order (15 leaves a gap of 1)
            order += list(range(17, 40))
            for s in order:
                tx.send(KEY, noise_block(s))
            # The publisher restarts: sequence from 0 again, time 1 s after its last block.
            t_restart = T0 + round(41 * BLOCK * 1e9 / FS)
            for s in range(20):
                tx.send(KEY, _with_seq(noise_block(100 + s, t0_ns=t_restart + round(s * BLOCK * 1e9 / FS)), s))
            assert wait_for(lambda: d.status()["channels"][KEY]["blocks"] == len(order) - 3 + 20)
            d.drain(10)
            s = d.status()
    finally:
        d.stop()
    ch = s["channels"][KEY]
    assert s["sequence_gaps"] == ch["gaps"] == 3           # 10, 11 and 14 were missing when due
    assert ch["out_of_order"] == 3                         # two repeats of 13 and the late 14, not windowed
    assert ch["restarts"] == 1 and ch["last_seq"] == 19
    assert s["state"] == "running" and s["counters"]["ingest_errors"] == 0
    # Windows never straddle a discontinuity: every window is 0.5 s of contiguous blocks.
    assert {m["window_end_ns"] - m["window_start_ns"] for m in ev.diagnoses()} == {500_000_000}
    assert ev.diagnoses()[-1]["window_end_ns"] > t_restart  # analysis resumed after the restart


def _with_seq(payload: bytes, seq: int) -> bytes:
    """The same block under another sequence number (the header's uint64 at offset 8)."""
    return payload[:8] + int(seq).to_bytes(8, "little") + payload[16:]


def test_transport_lost_mid_run_is_reopened_and_counted(tmp_path):
    """The ingest transport dies under the daemon (closed from outside): the failure is counted, the
    daemon reports degraded, reopens it with back-off and ingests again."""
    d = Daemon(gateway(tmp_path, "stream-lost"), analyse=rms).start()
    try:
        assert d.wait_ready()
        with make_transport("virtual", channel="stream-lost") as tx:
            for s in range(10):
                tx.send(KEY, noise_block(s))
            assert wait_for(lambda: d.status()["blocks_in"] == 10)
            d.transport.shutdown()  # what a CAN adapter unplugged or a closed session looks like
            assert wait_for(lambda: d.counters["transport_failures"] == 1, 5)
            assert wait_for(lambda: d.state == "running", 5)
            assert tx.wait_ready(KEY)
            for s in range(10, 30):
                tx.send(KEY, noise_block(s))
            assert wait_for(lambda: d.status()["blocks_in"] == 30)
            s = d.status()
    finally:
        d.stop()
    assert s["state"] == "running" and "shut down" in s["last_error"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_router(ep: str, tmp: Path) -> subprocess.Popen:
    err = tmp / f"router-{time.monotonic_ns()}.err"
    p = subprocess.Popen([sys.executable, "-c", "import sys; from monitor.cli import main; sys.exit(main(sys.argv[1:]))",
                          "router", "--listen", ep], cwd=REPO, stderr=open(err, "w"),
                         env={**os.environ, "PYTHONUNBUFFERED": "1"})
    assert wait_for(lambda: "listening" in err.read_text(), 20), err.read_text()
    return p


def test_router_restart_is_reported_and_recovered_without_restarting_the_daemon(tmp_path):
    """Daemon and publisher are zenoh clients of a router process; the router is killed and started
    again on the same port. The daemon reports the loss (degraded, transport_disconnects), does not
    blame the sensor, and ingests again once zenoh has reconnected by itself."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    router = start_router(ep, tmp_path)
    cfg = gateway(tmp_path, "unused", transport={"kind": "zenoh", "zenoh": {"mode": "client", "connect": [ep]}},
                  limits={"silent_after_s": 1.0})
    ev = Events()
    d = Daemon(cfg, analyse=rms, on_event=ev).start()
    try:
        assert d.wait_ready()
        with make_transport("zenoh", mode="client", connect=[ep]) as tx:
            assert tx.wait_ready(KEY, 10)
            for s in range(20):
                tx.send(KEY, noise_block(s))
            assert wait_for(lambda: d.status()["blocks_in"] == 20)
            router.send_signal(signal.SIGKILL)
            router.wait(5)
            assert wait_for(lambda: d.counters["transport_disconnects"] == 1, 5)
            assert d.status()["state"] == "degraded" and "no router" in d.status()["last_error"]
            router = start_router(ep, tmp_path)
            assert wait_for(lambda: d.state == "running", 20)  # zenoh reconnects (~2 s here)
            assert wait_for(lambda: tx.wait_ready(KEY, 1.0), 20)
            t_back = T0 + round(60 * BLOCK * 1e9 / FS)  # 1 s of signal missed while the router was away
            for s in range(60, 80):
                tx.send(KEY, noise_block(s, t0_ns=t_back + round((s - 60) * BLOCK * 1e9 / FS)))
            assert wait_for(lambda: d.status()["blocks_in"] == 40, 10)
            d.drain(10)
            s = d.status()
    finally:
        d.stop()
        router.kill()
        router.wait()
    assert s["state"] == "running" and s["counters"]["transport_disconnects"] == 1
    assert s["sequence_gaps"] == 40  # blocks 20-59 never came: counted
    assert [a for a in ev.alerts() if a["fault"] == "sensor_fault"] == []  # the network, not the sensor
    assert ev.diagnoses()[-1]["window_end_ns"] > t_back


_PUBLISHER = r"""
import sys, time
from monitor.transports import make_transport
with make_transport("zenoh", mode="peer", connect=[sys.argv[1]], shared_memory=sys.argv[2] == "1") as t:
    t.wait_ready("plant/site1/pump3/de/accel/x", 5.0)
    for i in range(100):
        t.send("plant/site1/pump3/de/accel/x", bytes(10240))
        time.sleep(0.005)
"""


def _rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise AssertionError("no VmRSS")


SHM = False  # set True to see the leak this test guards against


def test_publisher_restarts_do_not_grow_the_subscribers_memory():
    """Each restart of a publisher process is a new zenoh connection. With zenoh's shared-memory transport
    (on by default in zenoh 1.10) every one of them left ~19 MB mapped in the subscriber; our sessions turn
    it off, so three reconnects (of publishers that ask for shared memory) add almost nothing."""
    if not Path("/proc/self/status").exists():
        import pytest

        pytest.skip("needs /proc")
    ep = f"tcp/127.0.0.1:{free_port()}"
    with make_transport("zenoh", mode="peer", listen=[ep], queue_size=10_000, shared_memory=SHM) as rx:
        rx.subscribe("plant/**")
        got, rss = 0, []
        for k in range(4):
            subprocess.run([sys.executable, "-c", _PUBLISHER, ep, "1"], cwd=REPO, timeout=60, check=True,
                           env={**os.environ, "PYTHONPATH": str(REPO)})
            while rx.recv(0.2) is not None:
                got += 1
            rss.append(_rss_mb())
    assert got == 400
    # 19 MB per reconnect with shared memory; the bound leaves room for allocator noise, not for that.
    assert rss[-1] - rss[0] < 8.0, rss
