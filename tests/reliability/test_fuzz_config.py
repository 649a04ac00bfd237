"""Fuzzing (hypothesis) of the gateway config loader: arbitrary TOML text, valid configs with keys and values
mutated, and environment overrides. Every input either loads into a valid `GatewayConfig` or is refused
with a `ConfigError` (one line naming the key); nothing else escapes and nothing hangs."""
from __future__ import annotations

import copy
import json

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from monitor.gateway.config import ConfigError, GatewayConfig, load_config

FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])

VALID = {
    "gateway": {"site": "site1", "id": "gw1"},
    "transport": {"kind": "zenoh", "zenoh": {"mode": "peer", "listen": ["tcp/127.0.0.1:7447"]}},
    "bearings": [
        {"id": "de", "machine": "pump3", "geometry": "6205", "axes": ["x", "y"], "fs_hz": 51200,
         "can_ids": {"x": 256, "y": 257}, "speed": {"source": "fixed", "rpm": 1797}},
        {"id": "nde", "machine": "pump3", "geometry": "balls=8,ball_mm=6.746,pitch_mm=28.5,angle_deg=0",
         "speed": {"source": "estimated", "rpm": 1800, "rpm_min": 1500, "rpm_max": 1900}},
    ],
    "windows": {"length_s": 1.0, "overlap": 0.5},
    "recording": {"directory": "recordings", "retention_max_mb": 100},
    "alerting": {"raise_windows": 3, "clear_windows": 5},
    "limits": {"analysis_queue_windows": 64},
}

# Values of every JSON/TOML type, including the awkward ones (NaN, huge ints, deep nesting, odd strings).
scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-(2 ** 70), 2 ** 70),
    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=30),
    st.sampled_from(["", "6205", "62O5", "tcp/127.0.0.1:1", "zenoh", "can", "peer", "x", "fixed", "tacho",
                     "balls=0,ball_mm=1,pitch_mm=1,angle_deg=0", "plant/a/b/c/accel/x", "../../etc", "DEBUG"]),
)
values = st.recursive(scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                        st.dictionaries(st.text(max_size=10), inner, max_size=4)),
                      max_leaves=12)


def paths(obj, prefix=()):
    """Every (path, value) in a nested dict/list config."""
    out = [(prefix, obj)]
    if isinstance(obj, dict):
        for k, v in obj.items():
            out += paths(v, prefix + (k,))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            out += paths(v, prefix + (i,))
    return out


def set_path(obj, path, value):
    for p in path[:-1]:
        obj = obj[p]
    obj[path[-1]] = value


def check(load):
    try:
        cfg = load()
    except ConfigError as exc:
        msg = str(exc)
        assert msg and "\n" not in msg and "Traceback" not in msg
        return None
    assert isinstance(cfg, GatewayConfig) and cfg.bearings
    return cfg


def test_the_valid_config_loads():
    assert check(lambda: load_config(data=copy.deepcopy(VALID), environ={})) is not None


@FUZZ
@given(st.text(max_size=400))
def test_arbitrary_toml_text(tmp_path_factory, text):
    p = tmp_path_factory.mktemp("cfg") / "gateway.toml"
    p.write_text(text, encoding="utf-8")
    check(lambda: load_config(p, environ={}))


@FUZZ
@given(st.binary(max_size=300))
def test_arbitrary_bytes_as_a_config_file(tmp_path_factory, data):
    p = tmp_path_factory.mktemp("cfg") / "gateway.toml"
    p.write_bytes(data)
    check(lambda: load_config(p, environ={}))


@FUZZ
@given(st.data())
def test_mutated_valid_config(data):
    cfg = copy.deepcopy(VALID)
    for _ in range(data.draw(st.integers(1, 3))):
        where = data.draw(st.sampled_from([p for p, _ in paths(cfg) if p]))
        op = data.draw(st.sampled_from(["value", "delete", "extra key"]))
        try:
            if op == "value":
                set_path(cfg, where, data.draw(values))
            elif op == "delete":
                parent = cfg
                for p in where[:-1]:
                    parent = parent[p]
                del parent[where[-1]]
            else:
                parent = cfg
                for p in where[:-1]:
                    parent = parent[p]
                if isinstance(parent, dict):
                    parent[data.draw(st.text(min_size=1, max_size=8))] = data.draw(values)
        except (KeyError, IndexError, TypeError):
            continue  # the path vanished under an earlier mutation
    check(lambda: load_config(data=cfg, environ={}))


@FUZZ
@given(st.dictionaries(
    st.sampled_from(["BEARING_MONITOR_GATEWAY__SITE", "BEARING_MONITOR_WINDOWS__LENGTH_S",
                     "BEARING_MONITOR_LIMITS__MAX_CHANNELS", "BEARING_MONITOR_TRANSPORT__ZENOH",
                     "BEARING_MONITOR_BEARINGS", "BEARING_MONITOR_RECORDING__ENABLED", "BEARING_MONITOR_NOPE__X",
                     "BEARING_MONITOR_ALERTING__RAISE_WINDOWS", "BEARING_MONITOR_"]),
    # A real environment cannot hold NUL characters (execve strings): everything else goes.
    st.one_of(st.text(st.characters(blacklist_characters="\x00", blacklist_categories=("Cs",)), max_size=40),
              values.map(json.dumps)), max_size=3))
def test_environment_overrides(env):
    check(lambda: load_config(data=copy.deepcopy(VALID), environ=env))
