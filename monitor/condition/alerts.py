"""Fault alerts: a state machine per bearing (ok → warning → alarm, and back) with persistence and hysteresis.

One noisy window neither raises nor clears an alarm (issue 6): a bearing moves *up* only after
``raise_windows`` consecutive windows all vote at least the new level with the *raise* thresholds, and moves
*down* only after ``clear_windows`` consecutive windows all vote below the current level with the lower
*clear* thresholds (raise threshold − ``hysteresis``). A window's vote:

* fault ``healthy`` → ok;
* a bearing fault with confidence ≥ ``alarm_confidence`` and severity ≥ ``alarm_min_severity`` → alarm,
  else with confidence ≥ ``warning_confidence`` → warning, else ok;
* fault ``unknown`` (flat or clipped sensor, ...) → no vote: it neither raises nor clears, and the
  bearing's snapshot reports it (``unknown_windows``) so that a dead sensor is visible.

Every change of state, and a change of fault while warning or alarm, produces one `Alert` (pydantic, JSON
on ``.../alert``): bearing, fault, severity, confidence, state, previous state, time, evidence summary.
The inputs are `WindowVerdict` s; `verdict_from_diagnosis` adapts a ``monitor.analysis.diagnosis.Diagnosis``.
"""
from __future__ import annotations

import datetime as _dt
from collections import Counter, deque
from dataclasses import asdict, dataclass
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

State = Literal["ok", "warning", "alarm"]
_RANK = {"ok": 0, "warning": 1, "alarm": 2}
_STATES = ("ok", "warning", "alarm")
_SEVERITY_RANK = {"none": 0, "low": 1, "medium": 2, "high": 3}
SCHEMA_VERSION = "1"


class AlertPolicy(BaseModel):
    """Thresholds and persistence of the per-bearing state machine (the ``[alerting]`` config section)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    warning_confidence: float = Field(0.6, gt=0, le=1, description="confidence that votes warning")
    alarm_confidence: float = Field(0.9, gt=0, le=1, description="confidence that votes alarm")
    hysteresis: float = Field(0.15, ge=0, lt=1, description="clear thresholds = raise thresholds minus this")
    alarm_min_severity: Literal["none", "low", "medium", "high"] = Field(
        "low", description="an alarm vote also needs at least this diagnosis severity")
    raise_windows: int = Field(3, ge=1, le=1000, description="consecutive windows to go up")
    clear_windows: int = Field(5, ge=1, le=1000, description="consecutive windows to come down")

    @model_validator(mode="after")
    def _ordered(self) -> "AlertPolicy":
        if self.alarm_confidence < self.warning_confidence:
            raise ValueError("alarm_confidence must be >= warning_confidence")
        return self


@dataclass(frozen=True)
class WindowVerdict:
    """What the state machine needs from one window's diagnosis."""

    fault: str                 # healthy | outer_race | inner_race | ball | cage | unknown
    confidence: float          # probability of that fault, 0..1
    time_ns: int               # end of the window, ns since the epoch
    severity: str = "none"     # none | low | medium | high | unknown
    severity_index: float = 0.0
    evidence: str = ""         # a short summary of the lines behind the verdict


def verdict_from_diagnosis(diagnosis: Any, time_ns: int) -> WindowVerdict:
    """Adapt a `monitor.analysis.diagnosis.Diagnosis` (fault, confidence, severity, evidence, reason)."""
    lines = getattr(diagnosis, "evidence", None) or []
    summary = ", ".join(f"{e.name} {e.snr_db:.1f} dB" for e in lines[:4]) or getattr(diagnosis, "reason", "")
    return WindowVerdict(fault=str(diagnosis.fault), confidence=float(diagnosis.confidence), time_ns=int(time_ns),
                         severity=str(getattr(diagnosis, "severity", "none")),
                         severity_index=float(getattr(diagnosis, "severity_index", 0.0) or 0.0),
                         evidence=summary)


_NS_MAX = 2**63 - 1  # int64 ns: year 2262


def time_ns_of(value: Any, what: str = "time") -> int:
    """``value`` as a time in integer ns since the epoch (0 ≤ t < 2⁶³), or ValueError: what a saved state
    may hold before `iso_time` or an int64 array sees it."""
    t = int(value)
    if not 0 <= t <= _NS_MAX:
        raise ValueError(f"{what} {value!r} is not a time in ns since the epoch")
    return t


def iso_time(time_ns: int) -> str:
    """UTC ISO-8601 with microseconds, e.g. ``2026-12-14T03:12:02.123456Z``."""
    t = _dt.datetime.fromtimestamp(time_ns // 1000 / 1e6, tz=_dt.timezone.utc)
    return t.strftime("%Y-%m-%dT%H:%M:%S.%fZ")


class Alert(BaseModel):
    """One alert: a bearing changed state (or fault). JSON on ``plant/<site>/<machine>/<bearing>/alert``."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    bearing: str = Field(description="bearing id")
    machine: str = ""
    site: str = ""
    fault: str = Field(description="the fault raised, or the one cleared when state is 'ok'")
    severity: str = Field(description="most severe diagnosis severity over the deciding windows")
    severity_index: float = Field(0.0, description="mean modulation index over the deciding windows")
    confidence: float = Field(ge=0, le=1, description="mean confidence over the deciding windows")
    state: State
    previous_state: State
    time: str = Field(description="end of the deciding window, UTC ISO-8601")
    time_ns: int = Field(description="end of the deciding window, ns since the epoch")
    windows: int = Field(description="how many consecutive windows decided the change")
    evidence: str = Field("", description="summary of the lines behind the last deciding window")
    reason: str = ""
    schema_version: str = SCHEMA_VERSION


class BearingAlertState(BaseModel):
    """Current state of one bearing (what the alerts queryable answers late joiners)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    bearing: str
    machine: str = ""
    site: str = ""
    state: State
    fault: str
    since: str | None = None
    since_ns: int | None = None
    last_window_ns: int | None = None
    windows: int = 0
    unknown_windows: int = 0
    last_alert: Alert | None = None


_SEV_BY_RANK = {v: k for k, v in _SEVERITY_RANK.items()}


class BearingAlertMachine:
    """The state machine of one bearing; `update` returns an `Alert` when something changed."""

    def __init__(self, bearing: str, policy: AlertPolicy | None = None, *, machine: str = "", site: str = ""):
        self.bearing, self.machine, self.site = bearing, machine, site
        self.policy = policy or AlertPolicy()
        self.state: State = "ok"
        self.fault = "healthy"
        self.since_ns: int | None = None
        self.last_window_ns: int | None = None
        self.windows = 0
        self.unknown_windows = 0
        self.last_alert: Alert | None = None
        self._recent: deque[tuple[int, int, WindowVerdict]] = deque(
            maxlen=max(self.policy.raise_windows, self.policy.clear_windows))

    def _level(self, v: WindowVerdict, offset: float) -> int:
        p = self.policy
        if v.fault == "healthy":
            return 0
        severe = _SEVERITY_RANK.get(v.severity, 0) >= _SEVERITY_RANK[p.alarm_min_severity]
        if v.confidence >= p.alarm_confidence - offset and severe:
            return 2
        if v.confidence >= p.warning_confidence - offset:
            return 1
        return 0

    def update(self, v: WindowVerdict) -> Alert | None:
        p = self.policy
        self.windows += 1
        self.last_window_ns = v.time_ns
        if v.fault == "unknown":  # no vote: a dead sensor neither raises nor clears (visible in the snapshot)
            self.unknown_windows += 1
            return None
        self._recent.append((self._level(v, 0.0), self._level(v, p.hysteresis), v))
        rank = _RANK[self.state]
        up = list(self._recent)[-p.raise_windows:]
        down = list(self._recent)[-p.clear_windows:]
        if len(up) == p.raise_windows and all(r > rank for r, _, _ in up):
            return self._change(_STATES[min(r for r, _, _ in up)], up, self._dominant(up))
        if rank > 0 and len(down) == p.clear_windows and all(h < rank for _, h, _ in down):
            new = _STATES[max(h for _, h, _ in down)]
            fault = self.fault if new == "ok" else self._dominant(down)
            return self._change(new, down, fault)
        if rank > 0 and len(up) == p.raise_windows and all(r >= rank for r, _, _ in up):
            fault = self._dominant(up)
            if fault != self.fault and all(w.fault == fault for _, _, w in up):
                return self._change(self.state, up, fault, reason=f"fault changed from {self.fault} to {fault}")
        return None

    @staticmethod
    def _dominant(windows) -> str:
        faults = Counter(w.fault for _, _, w in windows if w.fault not in ("healthy", "unknown"))
        return faults.most_common(1)[0][0] if faults else "healthy"

    def _change(self, new: State, windows, fault: str, reason: str = "") -> Alert:
        verdicts = [w for _, _, w in windows]
        last = verdicts[-1]
        old = self.state
        sev_rank = max(_SEVERITY_RANK.get(w.severity, 0) for w in verdicts)
        if new == "ok":
            # Cleared: report how sure the clearing windows were that the fault is gone.
            conf = sum(1.0 - w.confidence if w.fault == fault else w.confidence for w in verdicts) / len(verdicts)
            reason = reason or f"{fault.replace('_', ' ')} cleared for {len(verdicts)} windows"
        else:
            same = [w for w in verdicts if w.fault == fault] or verdicts
            conf = sum(w.confidence for w in same) / len(same)
            reason = reason or f"{fault.replace('_', ' ')} for {len(verdicts)} consecutive windows"
        alert = Alert(
            bearing=self.bearing, machine=self.machine, site=self.site, fault=fault,
            severity=_SEV_BY_RANK[sev_rank] if new != "ok" else "none",
            severity_index=sum(w.severity_index for w in verdicts) / len(verdicts),
            confidence=min(1.0, max(0.0, conf)), state=new, previous_state=old, time=iso_time(last.time_ns),
            time_ns=last.time_ns, windows=len(verdicts), evidence=last.evidence, reason=reason,
        )
        if new != old:
            self.since_ns = last.time_ns
        self.state = new
        self.fault = fault if new != "ok" else "healthy"
        self.last_alert = alert
        return alert

    def export_state(self) -> dict[str, Any]:
        """Everything `restore_state` needs to go on where this machine is (the daemon's state file,
        `monitor.gateway.statefile`), as JSON types: state, fault, since when, counters, the last alert and the
        window votes of the persistence rule."""
        return {"state": self.state, "fault": self.fault, "since_ns": self.since_ns,
                "last_window_ns": self.last_window_ns, "windows": self.windows,
                "unknown_windows": self.unknown_windows,
                "last_alert": self.last_alert.model_dump(mode="json") if self.last_alert is not None else None,
                "recent": [[r, h, asdict(v)] for r, h, v in self._recent]}

    def restore_state(self, saved: dict[str, Any]) -> None:
        """Go on from `export_state` output. Raises ValueError (and changes nothing) when it does not fit."""
        try:
            state, fault = saved["state"], str(saved["fault"])
            if state not in _STATES:
                raise ValueError(f"unknown alert state {state!r}")
            since = None if saved["since_ns"] is None else time_ns_of(saved["since_ns"], "since_ns")
            last_w = None if saved["last_window_ns"] is None else time_ns_of(saved["last_window_ns"], "last_window_ns")
            windows, unknown = int(saved["windows"]), int(saved["unknown_windows"])
            if windows < 0 or unknown < 0:
                raise ValueError("negative window counters")
            last_alert = None if saved["last_alert"] is None else Alert.model_validate(saved["last_alert"])
            if last_alert is not None:
                time_ns_of(last_alert.time_ns, "last alert time_ns")
            recent = []
            for r, h, v in saved["recent"]:
                if not (r in (0, 1, 2) and h in (0, 1, 2)):
                    raise ValueError(f"window vote {r!r}/{h!r} is not a level")
                recent.append((int(r), int(h), WindowVerdict(
                    fault=str(v["fault"]), confidence=float(v["confidence"]), time_ns=time_ns_of(v["time_ns"]),
                    severity=str(v["severity"]), severity_index=float(v["severity_index"]),
                    evidence=str(v["evidence"]))))
        except (KeyError, TypeError, ValueError, OverflowError) as exc:  # pydantic's ValidationError is a ValueError
            raise ValueError(f"alert state: {type(exc).__name__}: {exc}") from None
        self.state, self.fault, self.since_ns, self.last_window_ns = state, fault, since, last_w
        self.windows, self.unknown_windows, self.last_alert = windows, unknown, last_alert
        self._recent.clear()
        self._recent.extend(recent)  # the deque's maxlen keeps the newest if the policy now needs fewer

    def snapshot(self) -> BearingAlertState:
        return BearingAlertState(
            bearing=self.bearing, machine=self.machine, site=self.site, state=self.state, fault=self.fault,
            since=iso_time(self.since_ns) if self.since_ns is not None else None, since_ns=self.since_ns,
            last_window_ns=self.last_window_ns, windows=self.windows, unknown_windows=self.unknown_windows,
            last_alert=self.last_alert,
        )


class AlertEngine:
    """State machines of every bearing, keyed by an id you choose (e.g. the bearing key prefix)."""

    def __init__(self, policy: AlertPolicy | None = None) -> None:
        self.policy = policy or AlertPolicy()
        self.machines: dict[str, BearingAlertMachine] = {}

    def machine(self, key: str, *, bearing: str | None = None, machine: str = "", site: str = "") -> BearingAlertMachine:
        m = self.machines.get(key)
        if m is None:
            m = self.machines[key] = BearingAlertMachine(bearing or key, self.policy, machine=machine, site=site)
        return m

    def update(self, key: str, verdict: WindowVerdict) -> Alert | None:
        return self.machine(key).update(verdict)

    def snapshot(self) -> list[BearingAlertState]:
        return [m.snapshot() for _, m in sorted(self.machines.items())]
