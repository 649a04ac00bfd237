"""Sensor-fault alerts: a dead, stuck, clipping, lying or disconnected sensor is reported as such, never as a
bearing fault (DESIGN.md, "Bad input and faults").

The diagnosis already refuses to diagnose a flat or clipped window (fault ``unknown`` with the reason), and
the alert state machine gives such windows no vote. What a plant operator also needs is to be *told*: one
`Alert` with ``fault = "sensor_fault"`` (state ``warning``, the reason in words) when a channel's sensor goes
bad, and one back to ``ok`` when it has delivered good windows again. A channel goes bad on:

* ``raise_windows`` consecutive ``unknown`` windows (flat line, clipping, ...; persistence as for the
  bearing alerts, so one odd window raises nothing);
* a block the sensor chain should never send: NaN/inf samples, a sample rate other than the configured one,
  a block above the configured size (at once: such blocks are dropped, so no window will follow);
* silence: a channel that was streaming sends nothing for ``limits.silent_after_s`` (disconnected sensor).

It comes back to ``ok`` after ``clear_windows`` consecutive windows with a real diagnosis (a silent channel:
as soon as its blocks arrive again). These alerts are
published on the bearing's ``.../alert`` key next to the bearing's own alerts, but they never touch the
bearing's state machine: a subscriber tells them apart by ``fault``.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass

from monitor import keys
from monitor.condition.alerts import Alert, AlertPolicy, iso_time

SENSOR_FAULT = "sensor_fault"


@dataclass
class _Channel:
    bearing: str
    machine: str
    axis: str
    faulty: bool = False
    kind: str = ""          # "silent" (cleared by the next block) or "signal" (cleared by good windows)
    reason: str = ""
    since_ns: int | None = None
    unknown_run: int = 0
    good_run: int = 0
    faults: int = 0


class SensorHealth:
    """Per-channel sensor state; each method returns the `Alert` to publish when the state changes.

    Parameters
    ----------
    site : str
    channels : dict
        Raw key → (machine, bearing id); the axis is read from the key.
    policy : AlertPolicy
        ``raise_windows`` / ``clear_windows`` give the persistence of window-based faults and of recovery.
    """

    def __init__(self, site: str, channels: dict[str, tuple[str, str]], policy: AlertPolicy | None = None) -> None:
        self.site = site
        self.policy = policy or AlertPolicy()
        self._lock = threading.Lock()
        self._ch = {k: _Channel(bearing=b, machine=m, axis=keys.parse_raw_key(k).axis) for k, (m, b) in channels.items()}

    def _alert(self, c: _Channel, state: str, previous: str, reason: str, time_ns: int) -> Alert:
        return Alert(bearing=c.bearing, machine=c.machine, site=self.site, fault=SENSOR_FAULT,
                     severity="unknown" if state != "ok" else "none", confidence=1.0, state=state,
                     previous_state=previous, time=iso_time(time_ns), time_ns=time_ns, windows=0,
                     evidence=f"axis {c.axis}", reason=reason)

    def _raise(self, key: str, c: _Channel, reason: str, time_ns: int, kind: str = "signal") -> Alert | None:
        c.good_run = 0
        if c.faulty:
            c.reason, c.kind = reason, kind
            return None
        c.faulty, c.reason, c.since_ns, c.kind = True, reason, time_ns, kind
        c.faults += 1
        return self._alert(c, "warning", "ok", f"{key}: {reason}", time_ns)

    def bad_block(self, key: str, reason: str, time_ns: int | None = None) -> Alert | None:
        """A block dropped because the sensor chain sent something impossible (NaN, wrong fs, oversize)."""
        c = self._ch.get(key)
        if c is None:
            return None
        with self._lock:
            return self._raise(key, c, reason, time.time_ns() if time_ns is None else time_ns)

    def silent(self, key: str, seconds: float, time_ns: int | None = None) -> Alert | None:
        """A streaming channel that has sent nothing for ``seconds``."""
        c = self._ch.get(key)
        if c is None:
            return None
        with self._lock:
            return self._raise(key, c, f"no blocks for {seconds:.0f} s (sensor or its link disconnected)",
                               time.time_ns() if time_ns is None else time_ns, kind="silent")

    def block(self, key: str, time_ns: int) -> Alert | None:
        """A good block of ``key`` arrived: ends a silence."""
        c = self._ch.get(key)
        if c is None or not c.faulty or c.kind != "silent":
            return None
        with self._lock:
            old = c.reason
            c.faulty, c.reason, c.since_ns, c.good_run, c.kind = False, "", None, 0, ""
            return self._alert(c, "ok", "warning", f"{key}: blocks again after: {old}", time_ns)

    def window(self, key: str, fault: str, reason: str, time_ns: int) -> Alert | None:
        """One analysed window of ``key``: ``unknown`` windows count toward a fault, others toward recovery."""
        c = self._ch.get(key)
        if c is None:
            return None
        p = self.policy
        with self._lock:
            if fault == "unknown":
                c.unknown_run += 1
                c.good_run = 0
                if c.unknown_run >= p.raise_windows:
                    return self._raise(key, c, reason or "no diagnosis possible", time_ns)
                return None
            c.unknown_run = 0
            if not c.faulty or (c.since_ns is not None and time_ns <= c.since_ns):
                return None  # windows of data from before the fault (still queued) prove nothing
            c.good_run += 1
            if c.good_run < p.clear_windows:
                return None
            old = c.reason
            c.faulty, c.reason, c.since_ns, c.good_run, c.kind = False, "", None, 0, ""
            return self._alert(c, "ok", "warning", f"{key}: sensor recovered ({p.clear_windows} good windows) "
                               f"after: {old}", time_ns)

    def snapshot(self) -> dict[str, dict]:
        """Raw key → current sensor state of every channel in a fault (``reason``, ``since``)."""
        with self._lock:
            return {k: {"bearing": c.bearing, "machine": c.machine, "axis": c.axis, "reason": c.reason,
                        "since": iso_time(c.since_ns) if c.since_ns is not None else None}
                    for k, c in sorted(self._ch.items()) if c.faulty}

    @property
    def faults_raised(self) -> int:
        return sum(c.faults for c in self._ch.values())
