"""Sensor faults through the daemon with the real analysis: NaN/inf samples, a flat line, clipping, a
disconnected channel, a sample-rate change mid-stream. Each ends in a ``sensor_fault`` alert (with the
reason) and/or ``unknown`` diagnoses with the reason; none ever raises a bearing-fault alert. Recovery
(good data again) clears the sensor fault."""
from __future__ import annotations

import numpy as np
import pytest

from monitor import wire
from monitor.gateway.daemon import Daemon
from monitor.transports import make_transport

from reliability_helpers import BLOCK, FS, KEY, T0, Events, gateway, noise_block, wait_for

BEARING_FAULTS = {"outer_race", "inner_race", "ball", "cage"}


def run(tmp_path, channel, blocks, *, settle=None, **cfg_extra):
    """Feed ``blocks`` (payloads, or a callable(tx) for timed scenarios) to a daemon; return events, status."""
    ev = Events()
    d = Daemon(gateway(tmp_path, channel, **cfg_extra), on_event=ev).start()
    try:
        assert d.wait_ready()
        with make_transport("virtual", channel=channel) as tx:
            if callable(blocks):
                blocks(tx, d, ev)
            else:
                for p in blocks:
                    tx.send(KEY, p)
            assert wait_for(lambda: d._queue.unfinished_tasks == 0 and d.status()["blocks_in"]
                            + sum(c["rejected"] for c in d.status()["channels"].values()) > 0)
            d.drain(10)
            status = d.status()
    finally:
        d.stop()
    assert not [a for a in ev.alerts() if a["fault"] in BEARING_FAULTS], ev.alerts()
    return ev, status


def sensor_alerts(ev, state=None):
    return [a for a in ev.alerts() if a["fault"] == "sensor_fault" and (state is None or a["state"] == state)]


def flat_block(seq):
    return wire.encode_array(np.full(BLOCK, 0.37), FS, T0 + round(seq * BLOCK * 1e9 / FS), seq)


def clipped_block(seq):
    x = np.clip(np.random.default_rng(seq).normal(size=BLOCK) * 6.0, -1.0, 1.0)  # rails held for runs
    return wire.encode_array(x, FS, T0 + round(seq * BLOCK * 1e9 / FS), seq)


@pytest.mark.parametrize("kind,make,reason", [("flat", flat_block, "flat"), ("clipped", clipped_block, "clipped")])
def test_flat_and_clipped_sensor_give_unknown_then_a_sensor_fault_then_recover(tmp_path, kind, make, reason):
    # 1 s good, 2 s faulty, 2 s good (20 blocks a second at 50 ms)
    blocks = [noise_block(s) for s in range(20)] + [make(s) for s in range(20, 60)] + \
             [noise_block(s) for s in range(60, 100)]
    ev, status = run(tmp_path, f"sensor-{kind}", blocks)
    diags = ev.diagnoses()
    unknown = [d for d in diags if d["fault"] == "unknown"]
    assert unknown and all(reason in d["reason"] for d in unknown)
    assert all(d["fault"] in ("healthy", "unknown") for d in diags)
    raised, cleared = sensor_alerts(ev, "warning"), sensor_alerts(ev, "ok")
    assert len(raised) == 1 and reason in raised[0]["reason"] and KEY in raised[0]["reason"]
    assert len(cleared) == 1 and cleared[0]["time_ns"] > raised[0]["time_ns"]
    assert status["counters"]["sensor_faults"] == 1 and status["sensor_faults"] == {}
    assert status["counters"]["windows_dropped"] == 0


def test_one_clipped_window_raises_nothing(tmp_path):
    """Persistence: one bad window (fewer than raise_windows) is reported in its diagnosis only."""
    blocks = [noise_block(s) for s in range(20)] + [clipped_block(s) for s in range(20, 25)] + \
             [noise_block(s) for s in range(25, 45)]
    ev, _ = run(tmp_path, "sensor-one", blocks)
    assert any(d["fault"] == "unknown" for d in ev.diagnoses())
    assert sensor_alerts(ev) == []


def test_nan_and_inf_samples_are_a_sensor_fault_not_a_crash(tmp_path):
    good = [noise_block(s, dtype="float32") for s in range(20)]
    bad = []
    for s in range(20, 24):
        p = bytearray(noise_block(s, dtype="float32"))
        val = np.array([np.nan if s % 2 else np.inf], dtype="<f4").tobytes()
        p[wire.HEADER_SIZE + 40: wire.HEADER_SIZE + 44] = val  # sample 10 of the block
        bad.append(bytes(p))
    after = [noise_block(s, dtype="float32") for s in range(24, 60)]
    ev, status = run(tmp_path, "sensor-nan", good + bad + after)
    (raised,) = sensor_alerts(ev, "warning")
    assert "NaN or inf" in raised["reason"]
    ch = status["channels"][KEY]
    assert ch["rejected"] == 4 and ch["blocks"] == 56  # the ingest thread survived every bad block
    assert status["counters"]["ingest_errors"] == 0 and status["state"] == "running"
    assert len(sensor_alerts(ev, "ok")) == 1  # good windows again after the rejected blocks


def test_sample_rate_change_mid_stream(tmp_path):
    """Configured 10 kHz, the sensor switches to 5 kHz: its blocks are rejected with a sensor fault that
    says so; nothing is diagnosed from them."""
    blocks = [noise_block(s) for s in range(20)]
    t_switch = T0 + round(20 * BLOCK * 1e9 / FS)
    blocks += [noise_block(s, fs=5000.0, n=250, t0_ns=t_switch + round((s - 20) * 250 * 1e9 / 5000)) for s in range(20, 60)]
    ev, status = run(tmp_path, "sensor-fs", blocks)
    (raised,) = sensor_alerts(ev, "warning")
    assert "5000 Hz, configured 10000 Hz" in raised["reason"]
    assert status["channels"][KEY]["rejected"] == 40 and KEY in status["sensor_faults"]
    assert status["state"] == "degraded"
    assert all(d["fault"] == "healthy" for d in ev.diagnoses())  # only the 10 kHz windows were analysed


def test_sample_rate_change_without_a_configured_rate_restarts_the_windows(tmp_path):
    """No fs_hz in the config: the window buffer restarts at the new rate (no window mixes rates) and the
    diagnoses go on at 5 kHz."""
    blocks = [noise_block(s) for s in range(20)]
    t_switch = T0 + round(20 * BLOCK * 1e9 / FS)
    blocks += [noise_block(s, fs=5000.0, n=250, t0_ns=t_switch + round((s - 20) * 250 * 1e9 / 5000)) for s in range(20, 60)]
    ev, status = run(tmp_path, "sensor-fs-free", blocks, fs_hz=None)
    rates = [d["window_end_ns"] - d["window_start_ns"] for d in ev.diagnoses()]
    assert set(rates) == {500_000_000}  # every window is 0.5 s long, at either rate
    assert {d["fault"] for d in ev.diagnoses()} == {"healthy"}
    assert len(ev.diagnoses()) == 3 + 7  # 1 s at 10 kHz, then 2 s at 5 kHz from a fresh buffer
    assert sensor_alerts(ev) == []


def test_disconnected_channel_raises_a_sensor_fault_and_clears_when_blocks_return(tmp_path):
    def scenario(tx, d, ev):
        for s in range(10):
            tx.send(KEY, noise_block(s))
        assert wait_for(lambda: d.status()["blocks_in"] == 10)
        assert wait_for(lambda: len(sensor_alerts(ev, "warning")) == 1, 5)  # 0.3 s silence, checked every 1 s
        assert KEY in d.status()["sensor_faults"] and d.status()["state"] == "degraded"
        for s in range(10, 30):
            tx.send(KEY, noise_block(s))
        assert wait_for(lambda: len(sensor_alerts(ev, "ok")) == 1, 5)

    ev, status = run(tmp_path, "sensor-gone", scenario, limits={"silent_after_s": 0.3})
    (raised,) = sensor_alerts(ev, "warning")
    assert "no blocks for" in raised["reason"] and "disconnected" in raised["reason"]
    assert status["sensor_faults"] == {} and status["state"] == "running"
