"""Options are validated at start-up: a wrong key or value raises TransportInitError naming it."""
from __future__ import annotations

import pytest

from monitor.transports import TransportInitError, make_transport, transport_class

KEY = "plant/site1/pump3/de/accel/x"


@pytest.mark.parametrize("kind, options, named", [
    ("zenoh", {"mode": "peer", "listen": ["tcp/127.0.0.1:1"], "bogus": 1}, "bogus"),
    ("zenoh", {"mode": "brokers", "listen": ["tcp/127.0.0.1:1"]}, "mode"),
    ("zenoh", {"mode": "peer", "listen": ["127.0.0.1:7447"]}, "listen"),
    ("zenoh", {"mode": "client"}, "connect"),
    ("zenoh", {"mode": "peer"}, "reaches nobody"),
    ("zenoh", {"mode": "peer", "listen": ["tcp/127.0.0.1:1"], "queue_size": 0}, "queue_size"),
    ("can", {"ids": {KEY: 0x100}, "interface": "pcan"}, "interface"),
    ("can", {"ids": {}}, "ids"),
    ("can", {"ids": {"plant/s/m/b/diagnosis": 0x100}}, "raw-block key"),
    ("can", {"ids": {KEY: 0x100, "plant/site1/pump3/de/accel/y": 0x100}}, "share one CAN id"),
    ("can", {"ids": {KEY: 0x400}}, "11-bit"),
    ("can", {"ids": {KEY: 0x100}, "multicast_interface": "127.0.0.1"}, "multicast_interface applies"),
    ("can", {"ids": {KEY: 0x100}, "interface": "udp_multicast", "multicast_interface": "lo"}, "IPv4"),
    ("mcap", {}, "path"),
    ("mcap", {"path": "x.mcap", "speed": -1}, "speed"),
    ("virtual", {"queue_size": -1}, "queue_size"),
    ("carrier-pigeon", {}, "unknown transport"),
])
def test_bad_options_fail_at_start_up_naming_the_option(kind, options, named):
    with pytest.raises(TransportInitError, match=named):
        make_transport(kind, options)


def test_client_with_nobody_to_connect_to_fails_at_open():
    from transport_helpers import free_port

    with pytest.raises(TransportInitError, match="cannot open"):
        make_transport("zenoh", mode="client", connect=[f"tcp/127.0.0.1:{free_port()}"])


def test_missing_recording_fails_at_open(tmp_path):
    with pytest.raises(TransportInitError, match="no such recording"):
        make_transport("mcap", path=str(tmp_path / "nope.mcap"))


def test_backends_are_imported_lazily():
    import subprocess
    import sys

    code = ("import sys; from monitor.transports import make_transport; "
            "make_transport('virtual').shutdown(); "
            "print('zenoh' in sys.modules, 'can' in sys.modules, 'mcap' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False", "False"]
    assert transport_class("zenoh").kind == "zenoh"


def test_can_send_on_unconfigured_key_is_an_operation_error():
    from monitor.transports import TransportOperationError
    from transport_helpers import payload

    with make_transport("can", channel="opt-test", ids={KEY: 0x100}) as t:
        with pytest.raises(TransportOperationError, match="no CAN id"):
            t.send("plant/site1/pump3/de/accel/z", payload(0))
        with pytest.raises(TransportOperationError, match="wildcard"):
            t.send("plant/*/x", b"")
