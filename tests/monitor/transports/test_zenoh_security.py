"""zenoh over TLS with mutual authentication and per-site access control, on loopback.

Certificates are generated in the test with the openssl command line (a CA, a router, a gateway of site
"north", a reader, and a rogue self-signed certificate claiming the gateway's name).
"""
import json
import shutil
import socket
import time

import pytest

zenoh = pytest.importorskip("zenoh")

from monitor.transports.zenoh_security import site_acl, tls_link_config  # noqa: E402
from testkit import make_pki  # noqa: E402
from simulator.errors import InputError  # noqa: E402

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl command not available")


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    return make_pki(tmp_path_factory.mktemp("pki"), ("router", "gw-north", "reader"), rogue_cn="gw-north")


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _config(mode, **items):
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(mode))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    for key, value in items.items():
        cfg.insert_json5(key.replace("__", "/"), json.dumps(value))
    return cfg


@pytest.fixture()
def router(pki):
    port = _free_port()
    tls = tls_link_config(ca=pki / "ca.pem", cert=pki / "router.pem", key=pki / "router.key", listen=True, mutual=True)
    acl = site_acl({"gw-north": "north"}, readers=["reader"])
    cfg = _config("router", listen__endpoints=[f"tls/localhost:{port}"], transport__link__tls=tls, access_control=acl)
    with zenoh.open(cfg):
        yield port


def _client(pki, port, name, ca="ca.pem"):
    tls = tls_link_config(ca=pki / ca, cert=pki / f"{name}.pem", key=pki / f"{name}.key", mutual=True)
    return zenoh.open(_config("client", connect__endpoints=[f"tls/localhost:{port}"], transport__link__tls=tls))


def _wait_for(pred, timeout=5.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end and not pred():
        time.sleep(0.02)
    return pred()


def test_gateway_writes_only_its_own_site_and_reader_only_reads(pki, router):
    got = []
    with _client(pki, router, "reader") as reader, _client(pki, router, "reader") as other_reader, \
            _client(pki, router, "gw-north") as gw:
        reader.declare_subscriber("plant/**", lambda s: got.append((str(s.key_expr), s.payload.to_bytes())))
        allowed = gw.declare_publisher("plant/north/pump1/de/alert")
        assert _wait_for(lambda: allowed.matching_status.matching, 30)  # the subscription reached the router
        allowed.put(b"allowed")
        gw.put("plant/south/pump1/de/alert", b"forbidden: another site's key")
        # From another session: a session's own puts reach its own subscribers without the router.
        other_reader.put("plant/north/pump1/de/alert", b"forbidden: readers cannot write")
        assert _wait_for(lambda: any(k == "plant/north/pump1/de/alert" for k, _ in got))
        # A bounded wait for what must not happen (no event to wait for): on a loaded machine it could
        # miss a late forbidden put, never fail a right router.
        time.sleep(0.3)
    assert got == [("plant/north/pump1/de/alert", b"allowed")]


def test_client_without_valid_certificate_is_refused(pki, router):
    with pytest.raises(zenoh.ZError):
        # Self-signed certificate claiming the gateway's name: not issued by the CA.
        _client(pki, router, "rogue", ca="ca.pem").close()
    cfg = _config("client", connect__endpoints=[f"tls/localhost:{router}"],
                  transport__link__tls={"root_ca_certificate": str(pki / "ca.pem")})
    with pytest.raises(zenoh.ZError):
        zenoh.open(cfg).close()  # no client certificate at all
    with _client(pki, router, "gw-north"):
        pass  # the legitimate gateway opens


def test_tls_config_validation(pki, tmp_path):
    with pytest.raises(InputError, match="does not exist"):
        tls_link_config(ca=tmp_path / "missing.pem")
    with pytest.raises(InputError, match="certificate and private key"):
        tls_link_config(ca=pki / "ca.pem", listen=True)
