"""Soak test of the gateway daemon (`make soak`, not part of `make test`): 16 channels of sustained load for
``SOAK_MINUTES`` (default 10), with faults and bad inputs injected, and the figures an operator asks for.

Processes (real ones, loopback only):

* the daemon: ``bearing-monitor run`` on a generated config — 8 rig bearings x 2 axes at 25.6 kHz
  (16 load channels) plus one extra *fault channel*, 1 s windows with 50 % overlap, recording with
  20 MB segments and 200 MB retention (so rotation and retention run during the soak);
* the load: ``bearing-monitor rig`` publishing the 8 bearings in real time (outer-race, inner-race and
  ball defects and healthy ones); it is stopped and started again ``SOAK_RESTARTS`` times (default 3,
  evenly spread: publisher restarts; each shows up as a restart per channel, and RSS is sampled around it);
* this script: a zenoh session that injects bad inputs on the fault channel and the load keys, listens to
  every alert, and asks the daemon's status every ``SOAK_SAMPLE_S`` (5 s), reading its RSS from /proc.

Bad inputs (counted, never fatal): garbage bytes, truncated frames, wrong magic/version/dtype, absurd
sample counts, NaN and inf float32 blocks, a wrong sample rate, repeated and late blocks, unknown keys.
Sensor faults on the fault channel: a flat line and clipping (a ``sensor_fault`` alert each time), then
good data again (the fault clears).

Pass/fail (exit status 1 on any failure): no dropped block; data lost = 0 (every block the rig sent
arrived and was recorded); windows shed by the analysis (counted) at most 1 %; RSS flat after warm-up (growth below ``SOAK_RSS_BOUND_MB``,
default 20 MB); the daemon never died and ended ``running``; every expected alert raised (an alarm of the
right fault for each defective bearing, ``sensor_fault`` for each injected sensor fault).

    make soak                      # 10 minutes
    make soak SOAK_MINUTES=2       # a short check
"""
from __future__ import annotations

import json
import os
import re
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
BIN = [sys.executable, "-c", "import sys; from monitor.cli import main; sys.exit(main(sys.argv[1:]))"]
SITE, GATEWAY = "soak", "gw1"
FS = 25_600.0
BEARINGS = [  # (bearing id, rig defects, expected alarm fault or None)
    ("or1", "outer", "outer_race"), ("or2", "outer", "outer_race"),
    ("ir1", "inner", "inner_race"), ("ir2", "inner", "inner_race"),
    ("ba1", "ball", "ball"), ("ba2", "ball", "ball"),
    # Healthy rig bearings: the envelope diagnosis reads their varying-compliance lines (Nb*FTF = BPFO) as
    # outer race (the known limitation xfailed in tests/monitor/gateway/test_end_to_end.py): reported, not expected.
    ("ok1", "none", None), ("ok2", "none", None),
]
FAULT_KEY = f"plant/{SITE}/bench/probe/accel/x"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def configs(tmp: Path, endpoint: str) -> tuple[Path, Path]:
    gw = [f"""
[gateway]
site = "{SITE}"
id = "{GATEWAY}"
[transport]
kind = "zenoh"
[transport.zenoh]
mode = "peer"
listen = ["{endpoint}"]
[windows]
length_s = 1.0
overlap = 0.5
[recording]
directory = "{tmp / 'rec'}"
segment_max_mb = 20
retention_max_mb = 200
[limits]
silent_after_s = 5.0
# The fused analysis (envelope + RSM + classifiers) takes ~20 ms per 1 s window at 25.6 kHz: 17 channels
# at 2 windows/s need ~0.7 core, so it runs in two worker processes, off the ingest's interpreter.
analysis_processes = {os.environ.get("SOAK_ANALYSIS_PROCESSES", "2")}
"""]
    for b, _, _ in BEARINGS:
        gw.append(f"""
[[bearings]]
id = "{b}"
machine = "rig"
geometry = "kankar2011"
axes = ["x", "y"]
fs_hz = {FS:g}
speed = {{ source = "fixed", rpm = 5000 }}
""")
    gw.append(f"""
[[bearings]]
id = "probe"
machine = "bench"
geometry = "6205"
axes = ["x"]
fs_hz = {FS:g}
speed = {{ source = "fixed", rpm = 1800 }}
""")
    rig = [f'site = "{SITE}"\nblock_s = 0.1\n']
    for b, defects, _ in BEARINGS:
        rig.append(f'[[bearings]]\nid = "{b}"\nmachine = "rig"\ndefects = "{defects}"\nrpm = 5000\naxes = ["x", "y"]\n')
    (tmp / "gateway.toml").write_text("".join(gw))
    (tmp / "rig.toml").write_text("\n".join(rig))
    return tmp / "gateway.toml", tmp / "rig.toml"


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


class Injector:
    """Bad inputs and sensor faults, sent from this process's zenoh session."""

    def __init__(self, t):
        from monitor import wire

        self.t, self.wire = t, wire
        self.seq = 0
        self.t0_ns = time.time_ns()
        self.tried: dict[str, int] = {}
        self.rng = np.random.default_rng(7)
        self.last_good: bytes | None = None
        self.rounds = 0

    def _count(self, what: str) -> None:
        self.tried[what] = self.tried.get(what, 0) + 1

    def good(self, mode: str = "noise") -> None:
        """One 0.1 s block on the fault channel: noise, flat, or clipped; contiguous in time."""
        n = int(FS * 0.1)
        x = self.rng.normal(size=n) * 0.2
        if mode == "flat":
            x = np.full(n, 0.5)
        elif mode == "clipped":
            x = np.clip(self.rng.normal(size=n) * 6, -1, 1)
        p = self.wire.encode_array(x, FS, self.t0_ns + round(self.seq * n * 1e9 / FS), self.seq)
        self.seq += 1
        self.t.send(FAULT_KEY, p)
        self.last_good = p

    def bad_inputs(self) -> None:
        """One of each kind of bad input (load keys get only what cannot disturb their windows)."""
        w = self.wire
        load_key = f"plant/{SITE}/rig/{BEARINGS[0][0]}/accel/x"
        valid = self.last_good or w.encode_array(np.zeros(16) + 1.0, FS, self.t0_ns, 0)
        cases = {
            "garbage bytes": bytes(self.rng.integers(0, 256, 200, dtype=np.uint8)),
            "empty payload": b"",
            "truncated frame": valid[: len(valid) // 2],
            "oversized frame": valid + b"\0" * 10,
            "wrong magic": b"XXXX" + valid[4:],
            "unknown version": valid[:4] + bytes([9]) + valid[5:],
            "unknown dtype": valid[:5] + bytes([7]) + valid[6:],
            "absurd sample count": valid[:32] + (1 << 30).to_bytes(4, "little") + valid[36:],
            "non-json on an unknown key": b"{not json",
        }
        for what, payload in cases.items():
            key = load_key if what not in ("non-json on an unknown key",) else f"plant/{SITE}/rig/nobody/accel/x"
            self.t.send(key, payload)
            self._count(what)
        # Blocks whose header is valid but whose content the sensor chain should never send: fault channel.
        n = int(FS * 0.1)
        t0 = self.t0_ns + round(self.seq * n * 1e9 / FS)
        # Alternate rounds, so that each kind raises its own sensor_fault (the fault clears in between).
        if self.rounds % 2 == 0:
            f32 = bytearray(w.encode_array(self.rng.normal(size=n), FS, t0, self.seq, dtype="float32"))
            f32[w.HEADER_SIZE: w.HEADER_SIZE + 4] = np.array([np.nan], dtype="<f4").tobytes()
            self.t.send(FAULT_KEY, bytes(f32))
            self._count("NaN float32 block")
            f32[w.HEADER_SIZE: w.HEADER_SIZE + 4] = np.array([np.inf], dtype="<f4").tobytes()
            self.t.send(FAULT_KEY, bytes(f32))
            self._count("inf float32 block")
        else:
            self.t.send(FAULT_KEY, w.encode_array(self.rng.normal(size=n // 2), FS / 2, t0, self.seq))
            self._count("wrong sample rate")
        self.rounds += 1
        if self.last_good is not None:
            self.t.send(FAULT_KEY, self.last_good)  # the previous block again: a duplicate, then late
            self._count("repeated block")


def main() -> int:
    minutes = float(os.environ.get("SOAK_MINUTES", "10"))
    sample_s = float(os.environ.get("SOAK_SAMPLE_S", "5"))
    bound_mb = float(os.environ.get("SOAK_RSS_BOUND_MB", "20"))
    n_restarts = int(os.environ.get("SOAK_RESTARTS", "3"))
    duration_s = minutes * 60
    warmup_s = min(60.0, duration_s / 4)
    from monitor.transports import make_transport

    tmp = Path(tempfile.mkdtemp(prefix="bearing-monitor-soak-"))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    gw_toml, rig_toml = configs(tmp, endpoint)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    log = lambda msg: print(f"[soak {time.strftime('%H:%M:%S')}] {msg}", file=sys.stderr, flush=True)  # noqa: E731
    log(f"{minutes:g} min, {n_restarts} publisher restarts, 16 load channels at {FS / 1000:g} kHz + 1 fault channel; work dir {tmp}")
    daemon = subprocess.Popen(BIN + ["run", "--config", str(gw_toml), "--quiet", "--json"], cwd=REPO, env=env,
                              stdout=open(tmp / "daemon.out", "w"), stderr=open(tmp / "daemon.err", "w"))
    rigs: list[subprocess.Popen] = []
    samples: list[dict] = []
    alerts: list[dict] = []
    faults_survived: list[str] = []
    failures: list[str] = []

    def start_rig(name: str) -> subprocess.Popen:
        p = subprocess.Popen(BIN + ["rig", "--config", str(rig_toml), "--connect", endpoint], cwd=REPO, env=env,
                             stdout=subprocess.DEVNULL, stderr=open(tmp / f"{name}.err", "w"))
        rigs.append(p)
        return p

    def status(t) -> dict | None:
        r = t.query(f"plant/{SITE}/{GATEWAY}/bearing-monitor/status", timeout=2.0)
        return json.loads(r[0][1]) if r else None

    try:
        with make_transport("zenoh", mode="peer", connect=[endpoint], queue_size=100_000) as t:
            t.subscribe("plant/**/alert")
            deadline = time.monotonic() + 60
            while status(t) is None:
                if time.monotonic() > deadline or daemon.poll() is not None:
                    raise SystemExit(f"daemon did not come up: {(tmp / 'daemon.err').read_text()[-2000:]}")
                time.sleep(0.5)
            inj = Injector(t)
            rig = start_rig("rig1")
            t_start = time.monotonic()
            restart_at = [duration_s * (k + 1) / (n_restarts + 1) for k in range(n_restarts)]
            phase = "noise"
            next_sample = t_start
            next_block = t_start
            next_bad = t_start + 5.0
            while (now := time.monotonic()) < t_start + duration_s:
                if daemon.poll() is not None:
                    failures.append(f"daemon exited with {daemon.returncode}")
                    break
                elapsed = now - t_start
                # The fault channel: noise, then a flat line and clipping for 20 s each, around the middle.
                mid = duration_s / 2
                new_phase = ("flat" if mid - 45 <= elapsed < mid - 25 else
                             "clipped" if mid + 25 <= elapsed < mid + 45 else "noise")
                if new_phase != phase:
                    log(f"fault channel: {new_phase}")
                    if new_phase != "noise":
                        faults_survived.append(f"sensor {new_phase} for 20 s")
                    phase = new_phase
                if now >= next_block:
                    inj.good(phase)
                    next_block += 0.1
                if now >= next_bad:
                    if phase == "noise":
                        inj.bad_inputs()
                    next_bad += 10.0
                if restart_at and elapsed >= restart_at[0]:
                    restart_at.pop(0)
                    log("publisher restart: rig stopped and started again")
                    rig.send_signal(signal.SIGTERM)
                    rig.wait(10)
                    rig = start_rig(f"rig{len(rigs) + 1}")
                    faults_survived.append(f"publisher (rig) restarted at {elapsed / 60:.1f} min")
                while (m := t.recv(0)) is not None:
                    alerts.append(json.loads(m.payload))
                if now >= next_sample:
                    s = status(t)
                    if s is not None:
                        samples.append({"t_s": round(elapsed, 1), "rss_mb": round(rss_mb(daemon.pid), 1),
                                        "blocks_in": s["blocks_in"], "blocks_dropped": s["blocks_dropped"],
                                        "windows_analysed": s["counters"]["windows_analysed"],
                                        "windows_dropped": s["counters"]["windows_dropped"],
                                        "queue": s["analysis_queue"], "malformed": s["counters"]["malformed"],
                                        "state": s["state"], "segments": s["recording"].get("segments"),
                                        "deleted_segments": s["recording"].get("deleted_segments")})
                        if len(samples) % max(1, int(60 / sample_s)) == 0:
                            log(f"{elapsed / 60:.1f} min: RSS {samples[-1]['rss_mb']} MB, "
                                f"{s['blocks_in']} blocks, {s['counters']['windows_analysed']} windows, "
                                f"dropped {s['blocks_dropped']}/{s['counters']['windows_dropped']}, queue {s['analysis_queue']}")
                    next_sample += sample_s
                time.sleep(max(0.0, min(next_block, next_sample) - time.monotonic()))
            rig.send_signal(signal.SIGTERM)
            rig.wait(10)
            time.sleep(2.0)  # the last windows
            while (m := t.recv(0.2)) is not None:
                alerts.append(json.loads(m.payload))
            final = status(t)
    finally:
        for p in rigs:
            if p.poll() is None:
                p.kill()
        if daemon.poll() is None:
            daemon.send_signal(signal.SIGTERM)
            try:
                daemon.wait(10)
            except subprocess.TimeoutExpired:
                daemon.kill()
    # ------------------------------------------------------------------ figures
    sent = 0
    for i in range(len(rigs)):
        m = re.search(r"sent (\d+) blocks", (tmp / f"rig{i + 1}.err").read_text())
        if m is None:
            failures.append(f"rig{i + 1} did not report what it sent")
        else:
            sent += int(m.group(1))
    load = {k: c for k, c in final["channels"].items() if k != FAULT_KEY} if final else {}
    received = sum(c["blocks"] for c in load.values())
    lost = sent - received
    post = [s for s in samples if s["t_s"] >= warmup_s]
    rss = [s["rss_mb"] for s in post]
    q = max(1, len(rss) // 4)
    growth = statistics.median(rss[-q:]) - statistics.median(rss[:q]) if len(rss) >= 2 else float("nan")
    slope = float(np.polyfit([s["t_s"] / 60 for s in post], rss, 1)[0]) if len(post) >= 3 else float("nan")
    alarms = {(a["bearing"], a["fault"]) for a in alerts if a.get("state") == "alarm"}
    expected = {(b, f) for b, _, f in BEARINGS if f}
    missing = sorted(expected - alarms)
    sensor = [a for a in alerts if a.get("fault") == "sensor_fault"]
    sensor_raised = [a for a in sensor if a["state"] == "warning"]
    c = final["counters"] if final else {}
    report = {
        "minutes": minutes, "load_channels": len(load), "fs_hz": FS,
        "load_held": bool(final) and final["state"] == "running" and not final["transport_stats"].get("dropped"),
        "blocks_sent": sent, "blocks_in": received, "data_lost_blocks": lost,
        # Dropped = refused by a full inbox + rejected on the load channels (the fault channel's rejections
        # are the injected bad blocks, counted separately below).
        "load_blocks_dropped": (final["transport_stats"].get("dropped", 0) + sum(x["rejected"] for x in load.values())
                                if final else None),
        "load_sequence_gaps": sum(x["gaps"] for x in load.values()),
        "publisher_restarts_seen": sum(x["restarts"] for x in load.values()),
        "windows_analysed": c.get("windows_analysed"), "windows_dropped": c.get("windows_dropped"),
        "max_analysis_queue": max((s["queue"] for s in samples), default=None),
        "recorded_raw_blocks": final["recording"].get("raw_blocks") if final else None,
        "recording_dropped_messages": final["recording"].get("dropped_messages") if final else None,
        "segments": final["recording"].get("segments") if final else None,
        "segments_deleted_by_retention": final["recording"].get("deleted_segments") if final else None,
        "rss_mb_after_warmup": [min(rss, default=None), max(rss, default=None)],
        "rss_growth_mb": round(growth, 2), "rss_slope_mb_per_min": round(slope, 3), "rss_bound_mb": bound_mb,
        "alarms": sorted(alarms), "expected_alarms_missing": missing,
        "healthy_bearing_alarms": sorted(a for a in alarms if a[0].startswith("ok")),
        "sensor_fault_alerts": len(sensor_raised),
        "sensor_fault_reasons": sorted({re.sub(r"\d+", "N", a["reason"].split(": ", 1)[-1])[:90] for a in sensor_raised}),
        "faults_survived": faults_survived, "bad_inputs_tried": inj.tried,
        "malformed_counted": c.get("malformed"), "unknown_keys_counted": c.get("unknown_keys"),
        "fault_channel": final["channels"].get(FAULT_KEY) if final else None,
        "ingest_errors": c.get("ingest_errors"), "daemon_exit": daemon.returncode, "work_dir": str(tmp),
    }
    if not final:
        failures.append("no final status")
    else:
        if report["load_blocks_dropped"]:
            failures.append(f"{report['load_blocks_dropped']} load blocks dropped")
        # Windows shed by an analysis that falls behind are counted, never silent, and cost no data (the
        # blocks are recorded); on a machine shared with other jobs a burst can shed a few. Sustained
        # shedding (> 1 %) means the gateway is undersized: a failure.
        shed = c.get("windows_dropped", 0) / max(1, c.get("windows_dropped", 0) + c.get("windows_analysed", 0))
        if shed > 0.01:
            failures.append(f"{c['windows_dropped']} windows shed ({shed:.1%}): the analysis does not keep up")
        if lost:
            failures.append(f"data lost: {lost} blocks sent but not received")
        if report["load_sequence_gaps"]:
            failures.append(f"{report['load_sequence_gaps']} sequence gaps on the load channels")
        if final["recording"].get("dropped_messages"):
            failures.append(f"{final['recording']['dropped_messages']} messages not recorded")
        if c.get("ingest_errors"):
            failures.append(f"{c['ingest_errors']} ingest errors")
    if not growth < bound_mb:
        failures.append(f"RSS grew {growth:.1f} MB after warm-up (bound {bound_mb:g} MB)")
    if missing:
        failures.append(f"expected alarms not raised: {missing}")
    for what, needle in (("flat line", "flat"), ("clipping", "clipped"), ("NaN/inf samples", "NaN or inf"),
                         ("sample-rate change", "sample rate changed")):
        if not any(needle in a["reason"] for a in sensor_raised):
            failures.append(f"no sensor_fault alert for the injected {what}")
    bearing_faults_on_probe = [a for a in alerts if a.get("bearing") == "probe" and a.get("fault") != "sensor_fault"
                               and a.get("state") != "ok"]
    if bearing_faults_on_probe:
        failures.append(f"a sensor fault was called a bearing fault: {bearing_faults_on_probe[0]}")
    if daemon.returncode != 0:
        failures.append(f"daemon exit status {daemon.returncode} after SIGTERM")
    report["failures"] = failures
    (tmp / "soak-report.json").write_text(json.dumps({**report, "samples": samples}, indent=1, default=str))
    print(json.dumps(report, indent=1, default=str))
    log(("PASS" if not failures else "FAIL: " + "; ".join(failures)) + f" (report: {tmp / 'soak-report.json'})")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
