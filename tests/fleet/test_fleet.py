"""Fleet scale on loopback: a `bearing-monitor router` process, three gateway daemon processes of three
sites (zenoh clients of the router), each fed by its own `bearing-monitor rig` process through the router,
one `bearing-monitor alerts` process receiving every site's alerts through the router, and each gateway's
status asked by key with `bearing-monitor status`. The real analysis runs in every daemon.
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
from testkit import wait_file

BIN = [sys.executable, "-c", "import sys; from monitor.cli import main; sys.exit(main(sys.argv[1:]))"]
REPO = Path(__file__).resolve().parents[2]
SITES = [("north", "gw-a"), ("south", "gw-b"), ("east", "gw-c")]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def spawn(args, tmp: Path, name: str):
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.Popen(BIN + args, stdout=open(tmp / f"{name}.out", "w"), stderr=open(tmp / f"{name}.err", "w"),
                            cwd=REPO, env=env)


def gateway_toml(tmp: Path, site: str, gw: str, router: str) -> Path:
    p = tmp / f"{site}.toml"
    # 0.5 s windows every 0.25 s: three windows of persistence raise the alarm 1 s into the stream.
    p.write_text(f"""
[gateway]
site = "{site}"
id = "{gw}"
[transport]
kind = "zenoh"
[transport.zenoh]
mode = "client"
connect = ["{router}"]
[[bearings]]
id = "de"
machine = "pump1"
geometry = "kankar2011"
axes = ["x"]
fs_hz = 25600
speed = {{ source = "fixed", rpm = 5000 }}
[windows]
length_s = 0.5
overlap = 0.5
# The rig stops after 2.5 s while the scenario goes on until every site's alarm is in: under load that
# can be more than the default 10 s of silence, and a silent channel is rightly a sensor_fault warning.
# Silence has its own tests (test_daemon); here it would only be a slow machine's artefact.
[limits]
silent_after_s = 600
[recording]
directory = "{tmp / ('rec-' + site)}"
""")
    return p


def statuses_via_router(router: str, timeout: float = 30.0, want: int = 3) -> dict:
    from monitor.transports import TransportInitError, make_transport

    deadline = time.monotonic() + timeout
    got: dict = {}
    while time.monotonic() < deadline:
        try:
            with make_transport("zenoh", mode="client", connect=[router]) as t:
                while time.monotonic() < deadline:
                    got = {k: json.loads(p) for k, p in t.query("plant/**/bearing-monitor/status", timeout=1.0)}
                    if len(got) >= want:
                        return got
                    time.sleep(0.2)
        except TransportInitError:  # the router is not listening yet
            time.sleep(0.2)
    raise AssertionError(f"only {sorted(got)} answered through the router")


@pytest.fixture(scope="module")
def fleet(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fleet")
    router = f"tcp/127.0.0.1:{free_port()}"
    zc = ["--connect", router, "--mode", "client"]
    t_start = time.monotonic()
    procs = {"router": spawn(["router", "--listen", router], tmp, "router")}
    try:
        assert wait_file(tmp / "router.err", "listening", 60), (tmp / "router.err").read_text()
        for site, gw in SITES:
            procs[site] = spawn(["run", "--config", str(gateway_toml(tmp, site, gw, router)), "--quiet"], tmp, site)
        procs["alerts"] = spawn(["alerts", "--json", *zc, "--duration", "600"], tmp, "alerts")  # ends by SIGTERM
        assert wait_file(tmp / "alerts.err", "subscribed", 60), (tmp / "alerts.err").read_text()
        before = statuses_via_router(router, 120)  # every gateway is up and answers through the router
        t_ready = time.monotonic()
        rigs = [spawn(["rig", "--site", site, "--machine", "pump1", "--bearing-id", "de", "--defect", "outer",
                       "--rpm", "5000", "--axes", "x", "--duration", "2.5", *zc], tmp, f"rig-{site}")
                for site, _ in SITES]
        for (site, _), rig in zip(SITES, rigs):
            assert rig.wait(60) == 0, (tmp / f"rig-{site}.err").read_text()
        # The last windows' analysis and the alerts' way through the router.
        assert wait_for_alarms(tmp / "alerts.out", {s for s, _ in SITES}, 60)
        status = {}
        for site, gw in SITES:  # the status of each gateway, asked by its own key
            out = subprocess.run(BIN + ["status", "--json", *zc, "--key-expr", f"plant/{site}/{gw}/bearing-monitor/status"],
                                 capture_output=True, text=True, cwd=REPO, timeout=60)
            assert out.returncode == 0, out.stderr
            status[(site, gw)] = json.loads(out.stdout)
        # Gateways and subscriber first, the router last (as systemd orders them: the router unit is
        # After= nothing of ours, gateways are stopped before the network they need).
        clients = [s for s, _ in SITES] + ["alerts"]
        for name in clients:
            procs[name].send_signal(signal.SIGTERM)
        codes = {name: procs[name].wait(60) for name in clients}
        procs["router"].send_signal(signal.SIGTERM)
        codes["router"] = procs["router"].wait(60)
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.kill()
                p.wait()
    total_s = time.monotonic() - t_start
    print(f"fleet: {total_s:.1f} s in all, {t_ready - t_start:.1f} s to start router + 3 gateways + subscriber")
    return {"before": before, "status": status, "codes": codes, "tmp": tmp, "alerts": read_alerts(tmp / "alerts.out")}


def read_alerts(path: Path) -> list[dict]:
    return [json.loads(x) for x in path.read_text().splitlines() if x.startswith("{")]


def wait_for_alarms(path: Path, sites: set[str], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and sites <= {a["site"] for a in read_alerts(path) if a["state"] == "alarm"}:
            return True
        time.sleep(0.1)
    return False


def test_one_subscriber_receives_every_sites_alarm_through_the_router(fleet):
    alarms = [a for a in fleet["alerts"] if a["state"] == "alarm"]
    assert {(a["site"], a["machine"], a["bearing"], a["fault"]) for a in alarms} == {
        (site, "pump1", "de", "outer_race") for site, _ in SITES}
    assert all(a["fault"] != "sensor_fault" for a in fleet["alerts"])


def test_each_gateways_status_is_queryable_by_its_key(fleet):
    assert set(fleet["before"]) == {f"plant/{s}/{g}/bearing-monitor/status" for s, g in SITES}
    for (site, gw), by_key in fleet["status"].items():
        (key, s), = by_key.items()  # exactly the gateway asked for answered
        assert key == f"plant/{site}/{gw}/bearing-monitor/status"
        assert (s["site"], s["gateway"], s["state"]) == (site, gw, "running")
        # 2.5 s of 0.1 s blocks from this site's rig only (other sites' keys are not ingested here).
        assert 20 <= s["blocks_in"] <= 25 and s["blocks_dropped"] == 0 and s["sequence_gaps"] == 0
        assert list(s["channels"]) == [f"plant/{site}/pump1/de/accel/x"]
        assert s["counters"]["windows_dropped"] == 0 and s["counters"]["unknown_keys"] == 0
        assert {(a["bearing"], a["state"]) for a in s["alerts"]} == {("de", "alarm")}


def test_every_process_stopped_cleanly(fleet):
    assert fleet["codes"] == {name: 0 for name in [s for s, _ in SITES] + ["alerts", "router"]}
    for site, _ in SITES:
        assert list((fleet["tmp"] / f"rec-{site}").glob("*.part")) == []  # each recording was finished
