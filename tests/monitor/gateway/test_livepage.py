"""The live page over real HTTP on loopback: serves the page and snapshot, refuses every write."""
import json
import urllib.error
import urllib.request

import pytest

from monitor.gateway.livepage import LivePage


def snapshot():
    return {"gateway": "gw1", "site": "north", "uptime_s": 12.0, "status": {"blocks_in": 10},
            "bearings": [{"id": "pump1.de", "state": "alarm", "fault": "outer_race", "confidence": 0.9,
                          "severity": "high", "time_ns": 0, "shaft_hz": 83.3,
                          "frequencies": {"bpfo": 265.8, "bpfi": 400.9, "two_bsf": 394.4, "ftf": 33.2},
                          "spectrum": {"freq_hz": [0.0, 1.0], "amplitude": [0.0, float("nan")]}}],
            "alerts": []}


def test_serves_page_and_snapshot():
    with LivePage(snapshot, port=0) as page:
        html = urllib.request.urlopen(page.url, timeout=5).read().decode()
        assert "<canvas" in html or "canvas" in html
        data = json.loads(urllib.request.urlopen(page.url + "api/snapshot", timeout=5).read())
        assert data["bearings"][0]["fault"] == "outer_race"
        assert data["bearings"][0]["spectrum"]["amplitude"][1] is None  # NaN made JSON-safe


@pytest.mark.parametrize("method", ["POST", "PUT", "DELETE", "PATCH"])
def test_read_only(method):
    calls = []
    with LivePage(lambda: calls.append(1) or snapshot(), port=0) as page:
        req = urllib.request.Request(page.url + "api/snapshot", data=b"{}", method=method)
        with pytest.raises(urllib.error.HTTPError) as err:
            urllib.request.urlopen(req, timeout=5)
        assert err.value.code == 405
    assert calls == []  # a write attempt never even reads the daemon's state


def test_broken_snapshot_is_a_500_not_a_dead_server():
    def bad():
        raise RuntimeError("boom")

    with LivePage(bad, port=0) as page:
        with pytest.raises(urllib.error.HTTPError) as err:
            urllib.request.urlopen(page.url + "api/snapshot", timeout=5)
        assert err.value.code == 500
        assert urllib.request.urlopen(page.url, timeout=5).status == 200


def test_binds_localhost_by_default():
    assert LivePage(snapshot).host == "127.0.0.1"
