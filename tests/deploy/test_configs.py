"""The example gateway configurations in deploy/configs: each one loads and says what its comments say.

- gateway-single.toml / rig-single.toml are exactly the embedded default of ``run --embedded``;
- gateway-canfd.toml fits its CAN-FD bus (can0.network's bit rates) and 80-can.link's transmit queue;
- the routed gateways are distinct sites behind the router that router.sh starts; the TLS variant opens a
  mutual-TLS session to a router built from router-tls.sh's command line (certificates made here).
"""
from __future__ import annotations

import configparser
import json
import math
import re
import shlex
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from monitor.gateway.config import ConfigError, load_config
from testkit import make_pki, wait_for

CONFIGS = Path(__file__).resolve().parents[2] / "deploy" / "configs"
ROUTED = ["gateway-routed.toml", "gateway-routed-south.toml", "gateway-routed-east.toml"]
PKI_DIR = "/etc/bearing-monitor/pki"


def ini(path: Path) -> configparser.ConfigParser:
    cp = configparser.ConfigParser(interpolation=None, delimiters=("=",))
    cp.optionxform = str
    cp.read_string(path.read_text())
    return cp


def script_args(path: Path) -> list[str]:
    """The arguments after ``exec bearing-monitor`` in a shell script (line continuations joined)."""
    text = path.read_text().replace("\\\n", " ")
    (line,) = [ln for ln in text.splitlines() if ln.strip().startswith("exec bearing-monitor ")]
    args = shlex.split(line)[2:]
    return [a for a in args if a != "$@"]


def test_every_example_gateway_config_loads():
    names = sorted(p.name for p in CONFIGS.glob("gateway-*.toml"))
    assert {"gateway-single.toml", "gateway-canfd.toml", *ROUTED, "gateway-routed-tls.toml"} <= set(names)
    for name in names:
        if name == "gateway-routed-tls.toml":
            continue  # its certificates do not exist here: test_tls_gateway_config_* below
        cfg = load_config(CONFIGS / name, environ={})
        assert cfg.bearings and cfg.gateway.site


def test_single_gateway_is_the_embedded_default():
    from monitor.cli.run import EMBEDDED_RIG, embedded_config
    from monitor.gateway.rigsource import load_rig_config

    cfg = load_config(CONFIGS / "gateway-single.toml", environ={})
    assert cfg == load_config(data=embedded_config("tcp/127.0.0.1:7447", "recordings"), environ={})
    assert load_rig_config(CONFIGS / "rig-single.toml") == load_rig_config(data=EMBEDDED_RIG)


def canfd_frame_time_s(nominal_bps: float, data_bps: float) -> float:
    """Time on the bus of one 64-byte CAN-FD data frame with bit-rate switching (ISO 11898-1:2015).

    Nominal phase: SOF, 11-bit id, RRS, IDE, FDF, res, BRS (17 bits) + CRC delimiter, ACK slot and
    delimiter, EOF (7), IFS (3): 29 bits. Data phase: ESI, DLC (5 bits) + 512 data bits + stuff count (4)
    + CRC-21 (+ 6 fixed stuff bits) = 548 bits, plus ~10 % dynamic stuff bits on the data: ~600 bits.
    """
    return 29 / nominal_bps + 600 / data_bps


def test_canfd_gateway_fits_its_bus_and_networkd_files():
    from monitor import wire

    cfg = load_config(CONFIGS / "gateway-canfd.toml", environ={})
    assert cfg.transport.kind == "can" and cfg.transport.can["interface"] == "socketcan"
    assert cfg.transport.publish["mode"] == "client"  # alerts/status go to the router over zenoh
    net = ini(CONFIGS / "can0.network")
    assert net["Match"]["Name"] == cfg.transport.can["channel"] == "can0"
    assert net["CAN"]["FDMode"] == "yes"
    rate = {"K": 1e3, "M": 1e6}
    nominal, data = (float(net["CAN"][k][:-1]) * rate[net["CAN"][k][-1]] for k in ("BitRate", "DataBitRate"))
    frame_s = canfd_frame_time_s(nominal, data)
    load = 0.0
    for b in cfg.bearings:
        frames_per_s = b.fs_hz / wire.CAN_SAMPLES_PER_FRAME + 10  # + one block-info frame per 0.1 s block
        load += len(b.axes) * frames_per_s * frame_s
        # FIELD_NOTES measured 12-14 % of a 1M/5M bus per 25.6 kHz axis: the estimate must agree.
        assert 0.12 <= frames_per_s * frame_s <= 0.14
    assert len(cfg.can_ids()) == 4 and load < 0.8, f"bus load {load:.0%}"  # headroom for retries, other traffic
    link = ini(CONFIGS / "80-can.link")
    assert link["Match"]["OriginalName"] == "can*"
    # The queue must hold a whole block's frames (0.1 s at 25.6 kHz: 86 data + 1 info frame) several times over.
    per_block = math.ceil(2560 / wire.CAN_SAMPLES_PER_FRAME) + 1
    assert int(link["Link"]["TransmitQueueLength"]) >= 4 * per_block


def test_routed_gateways_are_distinct_sites_behind_the_router_of_router_sh():
    from monitor.cli import build_parser
    from monitor.cli.router import router_config

    cfgs = [load_config(CONFIGS / n, environ={}) for n in ROUTED]
    assert len({(c.gateway.site, c.gateway.id) for c in cfgs}) == 3
    keys = [k for c in cfgs for k in c.raw_keys()]
    assert len(set(keys)) == len(keys)  # no two gateways ingest the same sensor
    endpoints = {tuple(c.transport.zenoh["connect"]) for c in cfgs}
    assert len(endpoints) == 1 and all(c.transport.zenoh["mode"] == "client" for c in cfgs)
    args = build_parser().parse_args(script_args(CONFIGS / "router.sh"))
    cfg, listen = router_config(args)
    port = int(listen[0].rsplit(":", 1)[1])
    assert all(int(ep.rsplit(":", 1)[1]) == port for ep in next(iter(endpoints)))
    # The compose file mounts the north gateway's config.
    assert "../configs/gateway-routed.toml" in (CONFIGS.parent / "container" / "compose.yaml").read_text()


def test_tls_gateway_config_fails_fast_without_its_certificates():
    with pytest.raises(ConfigError, match="transport.zenoh.*tls.*does not exist"):
        load_config(CONFIGS / "gateway-routed-tls.toml", environ={})


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    if shutil.which("openssl") is None:
        pytest.skip("openssl command not available")
    return make_pki(tmp_path_factory.mktemp("pki"), ("router1", "gw-north-1", "control-room"), ca_cn="plant-ca",
                    san="DNS:localhost")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_tls_gateway_config_talks_to_the_router_of_router_tls_sh(pki, tmp_path):
    """The daemon's own transport options (from the TOML) open a mutual-TLS session to the router that
    router-tls.sh describes; the router's access control lets the gateway write its own site only."""
    import zenoh

    from monitor.cli import build_parser
    from monitor.cli.router import router_config
    from monitor.transports import make_transport

    port = _free_port()
    args = [a.replace(PKI_DIR, str(pki)) for a in script_args(CONFIGS / "router-tls.sh")]
    args[args.index("--listen") + 1] = f"tls/localhost:{port}"
    rcfg, _ = router_config(build_parser().parse_args(args))
    toml = (CONFIGS / "gateway-routed-tls.toml").read_text().replace(PKI_DIR, str(pki))
    toml = re.sub(r'connect = \["tls/[^"]+"\]', f'connect = ["tls/localhost:{port}"]', toml)
    (tmp_path / "gw.toml").write_text(toml)
    cfg = load_config(tmp_path / "gw.toml", environ={})
    got = []
    reader_tls = {"ca": str(pki / "ca.pem"), "cert": str(pki / "control-room.pem"), "key": str(pki / "control-room.key")}
    with zenoh.open(rcfg):
        with make_transport("zenoh", mode="client", connect=[f"tls/localhost:{port}"], tls=reader_tls) as reader, \
                make_transport("zenoh", cfg.transport_options()) as gw:
            reader.subscribe("plant/**/alert")
            assert gw.wait_ready("plant/north/pump1/de/alert", timeout=30.0)  # the subscription reached it
            gw.send("plant/north/pump1/de/alert", b"own site")
            gw.send("plant/south/pump1/de/alert", b"another site: denied by the router")
            deadline = time.monotonic() + 30
            while time.monotonic() < deadline and not got:
                m = reader.recv(0.1)
                if m is not None:
                    got.append((m.key, m.payload))
            while (m := reader.recv(0.3)) is not None:  # the denied put must not follow
                got.append((m.key, m.payload))
            # A reader's wildcard status query reaches the gateway's queryable through the router.
            gw.declare_queryable("plant/north/gw1/bearing-monitor/status", lambda: b'{"state": "running"}')
            # asked again until the queryable's declaration has reached the router (a deadline, not a sleep)
            assert wait_for(lambda: reader.query("plant/**/bearing-monitor/status", timeout=3.0) == [
                ("plant/north/gw1/bearing-monitor/status", b'{"state": "running"}')], 30)
        # The command-line subscriber behind the same router, with the reader's certificate.
        alerts = subprocess.Popen(
            [sys.executable, "-c", "import sys; from monitor.cli import main; sys.exit(main(sys.argv[1:]))",
             "alerts", "--json", "--count", "1", "--duration", "120", "--mode", "client",
             "--connect", f"tls/localhost:{port}", "--tls-ca", str(pki / "ca.pem"),
             "--tls-cert", str(pki / "control-room.pem"), "--tls-key", str(pki / "control-room.key")],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=CONFIGS.parents[1])
        with make_transport("zenoh", cfg.transport_options()) as gw:
            deadline = time.monotonic() + 120  # the subscriber process's start (imports, TLS session)
            while alerts.poll() is None and time.monotonic() < deadline:
                gw.send("plant/north/pump1/de/alert", json.dumps(
                    {"bearing": "de", "machine": "pump1", "site": "north", "state": "alarm", "fault": "outer_race"}).encode())
                time.sleep(0.2)  # until the subscriber has declared itself and got one
        out, err = alerts.communicate(timeout=60)
        assert alerts.returncode == 0 and out, err
        assert json.loads(out.splitlines()[0])["fault"] == "outer_race"
        # Without a client certificate the same router refuses the session at open.
        with pytest.raises(Exception, match="cannot open"):
            make_transport("zenoh", mode="client", connect=[f"tls/localhost:{port}"],
                           tls={"ca": str(pki / "ca.pem"), "mutual": False}).shutdown()
    assert got == [("plant/north/pump1/de/alert", b"own site")]
    assert json.loads(json.dumps(cfg.transport.zenoh))["tls"]["mutual"] is True
