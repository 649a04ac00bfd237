"""Gateway configuration: TOML + environment overrides, every wrong key or value named at start-up."""
from __future__ import annotations

import pytest

from monitor.gateway.config import ConfigError, load_config

TOML = """
[gateway]
site = "site1"
id = "gw1"

[transport]
kind = "zenoh"
[transport.zenoh]
mode = "peer"
listen = ["tcp/127.0.0.1:7447"]

[[bearings]]
id = "de"
machine = "pump3"
geometry = "6205"
axes = ["x", "y"]
fs_hz = 51200
can_ids = { x = 0x100, y = 0x101 }
speed = { source = "fixed", rpm = 1797 }

[[bearings]]
id = "nde"
machine = "pump3"
geometry = "balls=8,ball_mm=6.746,pitch_mm=28.5,angle_deg=0"
speed = { source = "estimated", rpm = 1800, rpm_min = 1500, rpm_max = 1900 }

[windows]
length_s = 1.0
overlap = 0.5

[recording]
directory = "recordings"
retention_max_mb = 100

[alerting]
raise_windows = 3
clear_windows = 5
"""


@pytest.fixture
def path(tmp_path):
    p = tmp_path / "gateway.toml"
    p.write_text(TOML)
    return p


def test_loads_a_full_config(path):
    c = load_config(path, environ={})
    assert c.gateway.site == "site1" and len(c.bearings) == 2
    assert list(c.raw_keys()) == ["plant/site1/pump3/de/accel/x", "plant/site1/pump3/de/accel/y",
                                  "plant/site1/pump3/nde/accel/x"]
    assert c.bearings[0].bearing_geometry.balls == 9
    assert c.windows.hop_s == 0.5
    assert c.can_ids() == {"plant/site1/pump3/de/accel/x": 0x100, "plant/site1/pump3/de/accel/y": 0x101}
    assert c.transport_options()["listen"] == ["tcp/127.0.0.1:7447"]
    meta = c.recording_metadata()
    assert meta["bearings"][0]["geometry_params"]["balls"] == 9 and meta["bearings"][1]["speed"]["rpm"] == 1800


def test_environment_overrides_the_file(path):
    c = load_config(path, environ={"BEARING_MONITOR_WINDOWS__LENGTH_S": "2.5",
                                   "BEARING_MONITOR_TRANSPORT__ZENOH": '{"mode": "client", "connect": ["tcp/10.0.0.1:7447"]}',
                                   "BEARING_MONITOR_GATEWAY__ID": "gw7"})
    assert c.windows.length_s == 2.5 and c.windows.overlap == 0.5  # nested merge keeps the file's other keys
    assert c.transport.zenoh["mode"] == "client" and c.gateway.id == "gw7" and c.gateway.site == "site1"


@pytest.mark.parametrize("old, new, named", [
    ('length_s = 1.0', 'lenght_s = 1.0', "windows.lenght_s: Extra inputs are not permitted"),
    ('geometry = "6205"', 'geometry = "62O5"', "bearings.0.geometry: unknown bearing '62O5'"),
    ('site = "site1"', 'site = "Site 1"', "gateway.site: site 'Site 1' is not a valid id"),
    ('axes = ["x", "y"]', 'axes = ["x", "x"]', "bearings.0.axes: axes repeat"),
    ('overlap = 0.5', 'overlap = 1.5', "windows.overlap"),
    ('speed = { source = "fixed", rpm = 1797 }', 'speed = { source = "fixed" }', "needs 'rpm'"),
    ('speed = { source = "fixed", rpm = 1797 }', 'speed = { source = "tacho", rpm = 1797 }', "needs 'tacho_key'"),
    ('speed = { source = "fixed", rpm = 1797 }', 'speed = { source = "spinning", rpm = 1797 }', "bearings.0.speed.source"),
    ('mode = "peer"', 'mode = "client"', "transport.zenoh: a client needs at least one 'connect'"),
    ('listen = ["tcp/127.0.0.1:7447"]', 'listen = ["localhost:7447"]', "transport.zenoh.listen"),
    ('kind = "zenoh"', 'kind = "serial"', "transport.kind"),
    ('can_ids = { x = 0x100, y = 0x101 }', 'can_ids = { x = 0x100, z = 0x101 }', "not in 'axes'"),
    ('raise_windows = 3', 'raise_windows = "three"', "alerting.raise_windows"),
    ('retention_max_mb = 100', 'retention_max_mb = -1', "recording.retention_max_mb"),
])
def test_wrong_key_or_value_stops_start_up_naming_it(tmp_path, old, new, named):
    assert old in TOML
    p = tmp_path / "gateway.toml"
    p.write_text(TOML.replace(old, new, 1))
    with pytest.raises(ConfigError, match=f"gateway.toml: .*{__import__('re').escape(named)}"):
        load_config(p, environ={})


def test_can_transport_takes_ids_from_the_bearings(path):
    c = load_config(path, environ={"BEARING_MONITOR_TRANSPORT__KIND": "can"})
    assert c.transport_options()["ids"]["plant/site1/pump3/de/accel/y"] == 0x101


def test_bad_environment_is_named(path):
    with pytest.raises(ConfigError, match="BEARING_MONITOR_WINDOW__LENGTH_S: unknown section 'window'"):
        load_config(path, environ={"BEARING_MONITOR_WINDOW__LENGTH_S": "2"})
    with pytest.raises(ConfigError, match="windows.length_s"):
        load_config(path, environ={"BEARING_MONITOR_WINDOWS__LENGTH_S": "long"})


def test_missing_file_and_bad_toml(tmp_path):
    with pytest.raises(ConfigError, match="no such file"):
        load_config(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[gateway\nsite=1")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(bad)


def test_missing_sections_are_named(tmp_path):
    p = tmp_path / "gateway.toml"
    p.write_text('[gateway]\nsite = "s"\n')
    with pytest.raises(ConfigError, match="bearings: Field required"):
        load_config(p, environ={})
