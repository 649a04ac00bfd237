"""Zenoh key expressions of DESIGN.md, built and parsed in one place; ids validated (zenoh accepts spaces).

    plant/<site>/<machine>/<bearing>/accel/<axis>     raw blocks (wire.py payloads)
    plant/<site>/<machine>/<bearing>/diagnosis        Diagnosis JSON
    plant/<site>/<machine>/<bearing>/alert            Alert JSON
    plant/<site>/<machine>/<bearing>/limits           learned alarm limit JSON
    plant/<site>/<machine>/<bearing>/trend            queryable (recent trend of the bearing)
    plant/<site>/<machine>/<bearing>/waveform/<axis>  MCAP and Foxglove live only: the raw block as protobuf
    plant/<site>/<machine>/<bearing>/envelope_spectrum/<axis>   ... each window's squared envelope spectrum
    plant/<site>/<gateway>/bearing-monitor/status     queryable (daemon status JSON)
    plant/<site>/<gateway>/bearing-monitor/alive      liveliness token
    plant/<site>/<gateway>/bearing-monitor/alerts     queryable (current state of every bearing)

Channel ids (CONVENTIONS.md: dotted) map one-to-one onto raw keys: ``<machine>.<bearing>.accel_<axis>``.
`key_matches` implements the two zenoh wildcards (``*`` one chunk, ``**`` any number of chunks) so the
in-process transports filter exactly as zenoh does.
"""
from __future__ import annotations

import re
from functools import lru_cache
from typing import NamedTuple

from simulator.errors import InputError

ID_PATTERN = re.compile(r"^[a-z0-9_-]{1,64}$")
ROOT = "plant"
SERVICE = "bearing-monitor"
ALL_ALERTS = "plant/**/alert"
ALL_DIAGNOSES = "plant/**/diagnosis"
ALL_RAW = "plant/**/accel/*"
ALL_TRENDS = "plant/*/*/*/trend"


class KeyExprError(InputError):
    """An id or key expression that does not fit DESIGN.md's scheme."""


def validate_id(value: str, what: str = "id") -> str:
    """Return ``value`` if it is a valid id (1-64 chars of ``[a-z0-9_-]``), else raise naming ``what``."""
    if not isinstance(value, str) or not ID_PATTERN.match(value):
        raise KeyExprError(f"{what} {value!r} is not a valid id: use 1-64 characters of [a-z0-9_-]")
    return value


def raw_key(site: str, machine: str, bearing: str, axis: str) -> str:
    return "/".join((ROOT, validate_id(site, "site"), validate_id(machine, "machine"),
                     validate_id(bearing, "bearing"), "accel", validate_id(axis, "axis")))


def bearing_prefix(site: str, machine: str, bearing: str) -> str:
    return "/".join((ROOT, validate_id(site, "site"), validate_id(machine, "machine"), validate_id(bearing, "bearing")))


def diagnosis_key(site: str, machine: str, bearing: str) -> str:
    return bearing_prefix(site, machine, bearing) + "/diagnosis"


def alert_key(site: str, machine: str, bearing: str) -> str:
    return bearing_prefix(site, machine, bearing) + "/alert"


def trend_key(site: str, machine: str, bearing: str) -> str:
    """Queryable answering the bearing's recent trend (monitor.condition.condition)."""
    return bearing_prefix(site, machine, bearing) + "/trend"


def limits_key(site: str, machine: str, bearing: str) -> str:
    """Learned alarm limits of the bearing, one JSON message each when learned."""
    return bearing_prefix(site, machine, bearing) + "/limits"


def waveform_key(raw: str) -> str:
    """The Foxglove-native copy of raw key ``raw``'s blocks (`monitor.io.foxglove`): ``.../waveform/<axis>``.
    A recording and the live view only; nothing is published on zenoh under it."""
    r = parse_raw_key(raw)
    return f"{r.bearing_path}/waveform/{r.axis}"


def raw_key_of_waveform(topic: str) -> str | None:
    """The raw key whose blocks ``topic`` (a `waveform_key`) carries, or None if it is not one."""
    parts = str(topic).split("/")
    if len(parts) != 6 or parts[4] != "waveform":
        return None
    parts[4] = "accel"
    try:
        return parse_raw_key("/".join(parts)).key
    except KeyExprError:
        return None


def spectrum_key(raw: str) -> str:
    """The squared envelope spectrum of each window of raw key ``raw`` (`monitor.io.foxglove`):
    ``.../envelope_spectrum/<axis>``. A recording and the live view only."""
    r = parse_raw_key(raw)
    return f"{r.bearing_path}/envelope_spectrum/{r.axis}"


def service_prefix(site: str, gateway: str) -> str:
    return "/".join((ROOT, validate_id(site, "site"), validate_id(gateway, "gateway"), SERVICE))


def status_key(site: str, gateway: str) -> str:
    return service_prefix(site, gateway) + "/status"


def alive_key(site: str, gateway: str) -> str:
    return service_prefix(site, gateway) + "/alive"


def alerts_state_key(site: str, gateway: str) -> str:
    """Queryable answering the current alert state of every bearing, for late joiners."""
    return service_prefix(site, gateway) + "/alerts"


class RawKey(NamedTuple):
    site: str
    machine: str
    bearing: str
    axis: str

    @property
    def key(self) -> str:
        return raw_key(*self)

    @property
    def channel(self) -> str:
        return f"{self.machine}.{self.bearing}.accel_{self.axis}"

    @property
    def bearing_path(self) -> str:
        return bearing_prefix(self.site, self.machine, self.bearing)


def parse_raw_key(key: str) -> RawKey:
    """Split ``plant/<site>/<machine>/<bearing>/accel/<axis>``; raise `KeyExprError` if it is not one."""
    parts = str(key).split("/")
    if len(parts) != 6 or parts[0] != ROOT or parts[4] != "accel":
        raise KeyExprError(f"{key!r} is not a raw-block key plant/<site>/<machine>/<bearing>/accel/<axis>")
    for what, value in zip(("site", "machine", "bearing", "axis"), (parts[1], parts[2], parts[3], parts[5])):
        validate_id(value, what)
    return RawKey(parts[1], parts[2], parts[3], parts[5])


def parse_bearing_key(key: str) -> tuple[str, str, str, str]:
    """``plant/<site>/<machine>/<bearing>/<leaf>`` -> (site, machine, bearing, leaf)."""
    parts = str(key).split("/")
    if len(parts) != 5 or parts[0] != ROOT:
        raise KeyExprError(f"{key!r} is not a bearing key plant/<site>/<machine>/<bearing>/<leaf>")
    for what, value in zip(("site", "machine", "bearing"), parts[1:4]):
        validate_id(value, what)
    return parts[1], parts[2], parts[3], parts[4]


def validate_key_expr(expr: str) -> str:
    """A key expression for subscribing: chunks of ``[a-z0-9_-]`` or the wildcards ``*`` / ``**``."""
    if not isinstance(expr, str) or not expr:
        raise KeyExprError(f"key expression {expr!r} is empty")
    for chunk in expr.split("/"):
        if chunk not in ("*", "**") and not re.match(r"^[A-Za-z0-9_.-]+$", chunk):
            raise KeyExprError(f"key expression {expr!r}: chunk {chunk!r} is not an id, '*' or '**'")
    return expr


@lru_cache(maxsize=4096)
def key_matches(expr: str, key: str) -> bool:
    """True if the concrete ``key`` is matched by ``expr`` (zenoh semantics for ``*`` and ``**``)."""
    return _match(tuple(expr.split("/")), tuple(key.split("/")))


def _match(e: tuple[str, ...], k: tuple[str, ...]) -> bool:
    if not e:
        return not k
    head = e[0]
    if head == "**":
        return any(_match(e[1:], k[i:]) for i in range(len(k) + 1))
    if not k:
        return False
    return (head == "*" or head == k[0]) and _match(e[1:], k[1:])
