"""Condition values of each window in the daemon: operating states, alarm limits, ISO 20816-3 zone, trends.

Per window (one code path, `measure` + `ConditionMonitor.window`), from the window's samples and the
diagnosis already computed for it:

* ``overall_rms``: RMS of the window's samples, in the channel's units (m/s² or g), as
  ``bearing-monitor trend`` computes it from recorded raw blocks;
* ``velocity_rms_mm_s``: velocity r.m.s. in mm/s over the ISO 20816-3 measurement band of the shaft speed
  (`monitor.dsp.severity.measurement_band`: 10–1000 Hz above 600 r/min, 2–1000 Hz below; the top is
  clipped to Nyquist for fs < 2 kHz), integrated from acceleration (g converted with 9.80665 m/s²);
* ``severity_index`` (the diagnosis' enveloped value), ``fault_probability`` = 1 − p(healthy), and
  ``bpfo_snr_db`` / ``bpfi_snr_db`` / ``two_bsf_snr_db``: the SNR of the family's fundamental when it is part
  of the verdict's evidence (the diagnosis keeps only the lines of its verdict; otherwise absent);
* the ISO 20816-3 zone A–D of the velocity for the bearing's machine group and support (if configured).

Limits: each bearing has operating states (shaft-speed bands); each state has upper limits on named
quantities, set (``warning``, ``alarm``) or learned from the first ``baseline_windows`` windows seen in that
state (`monitor.condition.limits.learn_limit`: median + k·1.4826·MAD). A per-quantity state machine gives them the
persistence and hysteresis of the alert policy (``raise_windows`` consecutive windows to go up,
``clear_windows`` below the lowered clear thresholds to come down) and produces `Alert` s with fault
``limit:<quantity>``. Outside every operating state, and in a window the diagnosis calls ``unknown``
(flat/clipped sensor), nothing is judged: no vote.

Trends: a bounded `monitor.condition.trends.TrendStore` per bearing (its first axis, the last `TREND_POINTS`
windows), answered on ``plant/<site>/<machine>/<bearing>/trend`` with the last `TREND_ANSWER_POINTS` of each
quantity and its growth over all kept points.
"""
from __future__ import annotations

import logging
import math
import threading
from collections import deque
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from monitor import keys
from monitor.condition.alerts import Alert, AlertPolicy, iso_time, time_ns_of
from monitor.condition.limits import Limit, baseline_statistics, learn_limit
from monitor.condition.trends import TrendStore
from monitor.dsp.severity import iso20816_zone, measurement_band, velocity_rms

log = logging.getLogger("bearing_monitor.condition")

G_M_S2 = 9.80665  # standard gravity (ISO 80000-3), for channels in g
QUANTITIES = ("overall_rms", "velocity_rms_mm_s", "severity_index", "fault_probability",
              "bpfo_snr_db", "bpfi_snr_db", "two_bsf_snr_db")
Quantity = Literal["overall_rms", "velocity_rms_mm_s", "severity_index", "fault_probability",
                   "bpfo_snr_db", "bpfi_snr_db", "two_bsf_snr_db"]
_FAMILY_OF_FAULT = {"outer_race": "bpfo", "inner_race": "bpfi", "ball": "two_bsf"}
LIMIT_FAULT_PREFIX = "limit:"
TREND_POINTS = 1000  # per bearing: ~8 min of 1 s windows at 50 % overlap; the recording keeps the rest
# Points per quantity in a trend answer (growth uses all kept points): ~55 kB of JSON per bearing instead
# of ~280 kB, built in ~7 ms on zenoh's thread; 6 significant digits are far below the window-to-window noise.
TREND_ANSWER_POINTS = 250
_RANK = {"ok": 0, "warning": 1, "alarm": 2}
_STATES = ("ok", "warning", "alarm")


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


# ---------------------------------------------------------------------------------------------- config
class LimitSpec(_Model):
    """One quantity's upper limits in one operating state: set, or learned from a baseline."""

    warning: float | None = Field(None, description="set limit: warning at or above this value")
    alarm: float | None = Field(None, description="set limit: alarm at or above this value (≥ warning)")
    learn: bool = Field(False, description="learn warning/alarm from the first windows seen in the state")
    baseline_windows: int = Field(30, ge=5, le=100_000, description="learn: windows of the baseline")
    k_warning: float = Field(3.0, gt=0, le=100, description="learn: warning = median + k_warning·σ")
    k_alarm: float = Field(6.0, gt=0, le=100, description="learn: alarm = median + k_alarm·σ")
    hysteresis: float = Field(0.1, ge=0, lt=1, description="a level clears below threshold − hysteresis·|threshold|")

    @model_validator(mode="after")
    def _complete(self) -> "LimitSpec":
        if self.learn:
            if self.warning is not None or self.alarm is not None:
                raise ValueError("a learned limit (learn = true) takes no 'warning'/'alarm'")
            if self.k_alarm < self.k_warning:
                raise ValueError("k_alarm must be >= k_warning")
            return self
        if self.warning is None or self.alarm is None:
            raise ValueError("a set limit needs both 'warning' and 'alarm' (or learn = true)")
        if not (math.isfinite(self.warning) and math.isfinite(self.alarm)):
            raise ValueError("warning and alarm must be finite")
        if self.alarm < self.warning:
            raise ValueError(f"alarm ({self.alarm:g}) must be >= warning ({self.warning:g})")
        return self


class OperatingStateSpec(_Model):
    """A shaft-speed band [rpm_min, rpm_max) with its limits. (No load band: the daemon has no load input.)"""

    name: str
    rpm_min: float = Field(0.0, ge=0, description="lowest speed of the state, inclusive")
    rpm_max: float | None = Field(None, gt=0, description="top speed, exclusive (none: no upper bound)")
    limits: dict[Quantity, LimitSpec] = Field(default_factory=dict)

    @field_validator("name")
    @classmethod
    def _name(cls, v: str) -> str:
        return keys.validate_id(v, "operating state name")

    @model_validator(mode="after")
    def _band(self) -> "OperatingStateSpec":
        if self.rpm_max is not None and self.rpm_max <= self.rpm_min:
            raise ValueError(f"rpm_max ({self.rpm_max:g}) must be > rpm_min ({self.rpm_min:g})")
        return self

    def contains(self, rpm: float) -> bool:
        return self.rpm_min <= rpm and (self.rpm_max is None or rpm < self.rpm_max)


class Iso20816Spec(_Model):
    """Machine group and support of ISO 20816-3 Annex A: the zone A–D of each window's velocity r.m.s."""

    group: Literal["group1", "group2"] = Field(..., description="group1: 300 kW–50 MW; group2: 15–300 kW")
    support: Literal["rigid", "flexible"] = Field(..., description="support flexibility in the measuring direction")


def check_operating_states(states: list[OperatingStateSpec]) -> list[OperatingStateSpec]:
    """Unique names and no overlapping speed bands (a window must belong to at most one state)."""
    names = [s.name for s in states]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise ValueError(f"operating state names repeat: {dup}")
    ordered = sorted(states, key=lambda s: s.rpm_min)
    for a, b in zip(ordered, ordered[1:]):
        if a.rpm_max is None or a.rpm_max > b.rpm_min:
            raise ValueError(f"operating states {a.name!r} and {b.name!r} overlap in speed")
    return states


# ---------------------------------------------------------------------------------------------- measure
def measure(samples: np.ndarray, fs: float, units: str, shaft_hz: float, iso: Iso20816Spec | None = None, *,
            spectrum: np.ndarray | None = None) -> dict[str, Any]:
    """The sample-based values of one window: overall RMS, ISO velocity r.m.s. and zone.

    Parameters
    ----------
    samples : ndarray, shape (n,), acceleration in ``units`` ("m/s^2" or "g")
    fs : sample rate in Hz
    shaft_hz : the window's shaft speed (selects the ISO 20816-3 §4.3 measurement band)
    iso : machine group and support, or None (no zone)
    spectrum : ``rfft(samples − mean(samples))`` if the caller has it (the diagnosis's: `monitor.analysis.pipeline`)

    Returns ``{"overall_rms", "velocity_rms_mm_s", "velocity_band_hz", "iso20816"?}``; the velocity is NaN
    (and no zone) when the window is too short or the band lies above Nyquist.
    """
    x = np.asarray(samples, dtype=float)
    out: dict[str, Any] = {"overall_rms": float(np.sqrt(np.mean(x * x)))}
    lo, hi = measurement_band(shaft_hz)
    hi = min(hi, fs / 2.0)  # a slow channel (fs < 2 kHz) measures up to its Nyquist frequency
    out["velocity_band_hz"] = [lo, hi]
    if hi <= lo or x.size < 16:
        out["velocity_rms_mm_s"] = math.nan
        return out
    scale = G_M_S2 if units == "g" else 1.0
    if spectrum is not None and scale != 1.0:
        spectrum = spectrum * scale  # the transform is linear: it scales to m/s² as the samples do (to rounding)
    v = velocity_rms(x * scale, fs, band_hz=(lo, hi), spectrum=spectrum)
    out["velocity_rms_mm_s"] = v
    if iso is not None:
        z = iso20816_zone(v, iso.group, iso.support)
        out["iso20816"] = {"zone": z.zone, "meaning": z.meaning, "group": z.group, "support": z.support,
                           "boundaries_mm_s": list(z.boundaries_mm_s), "velocity_rms_mm_s": v}
    return out


def diagnosis_values(body: dict[str, Any]) -> dict[str, float]:
    """The diagnosis-based quantities of a window (a diagnosis as JSON: ``model_dump(mode="json")``)."""
    out: dict[str, float] = {}
    si = body.get("severity_index")
    if isinstance(si, (int, float)) and math.isfinite(si):
        out["severity_index"] = float(si)
    probs = body.get("probabilities") or {}
    if isinstance(probs.get("healthy"), (int, float)):
        out["fault_probability"] = 1.0 - float(probs["healthy"])
    for e in body.get("evidence") or []:
        fam = _FAMILY_OF_FAULT.get(e.get("fault", ""))
        if fam and e.get("name") == f"{fam}*1" and isinstance(e.get("snr_db"), (int, float)):
            out[f"{fam}_snr_db"] = float(e["snr_db"])
    return out


# ---------------------------------------------------------------------------------------------- limits
def _origin_fields(origin: dict[str, Any]) -> dict[str, Any]:
    """Where a limit came from, for status: ``origin`` set | learned | resumed, ``learned`` (UTC, the end
    of the window that completed its baseline), ``baseline`` statistics, ``resumed_from`` (state file)."""
    t = origin.get("learned_ns")
    return {"origin": origin.get("origin", "set"), "learned": iso_time(t) if isinstance(t, int) else None,
            "baseline": origin.get("baseline"), "resumed_from": origin.get("resumed_from")}


class _LimitMachine:
    """ok → warning → alarm of one quantity of one bearing, the persistence rule of `monitor.condition.alerts`."""

    def __init__(self, policy: AlertPolicy) -> None:
        self.policy = policy
        self.state = "ok"
        self.recent: deque[tuple[int, int, dict]] = deque(maxlen=max(policy.raise_windows, policy.clear_windows))

    def update(self, raise_level: int, clear_level: int, info: dict) -> tuple[str, str, int] | None:
        """Feed one window's votes; (new state, old state, deciding windows) on a change."""
        p = self.policy
        self.recent.append((raise_level, clear_level, info))
        rank = _RANK[self.state]
        up = list(self.recent)[-p.raise_windows:]
        down = list(self.recent)[-p.clear_windows:]
        if len(up) == p.raise_windows and all(r > rank for r, _, _ in up):
            return self._go(_STATES[min(r for r, _, _ in up)], len(up))
        if rank > 0 and len(down) == p.clear_windows and all(c < rank for _, c, _ in down):
            return self._go(_STATES[max(c for _, c, _ in down)], len(down))
        return None

    def _go(self, new: str, n: int) -> tuple[str, str, int]:
        old, self.state = self.state, new
        return new, old, n

    def export_state(self) -> dict[str, Any]:
        """State and recent votes, as JSON types (a value that is not finite, an absent line, as null)."""
        return {"state": self.state,
                "recent": [[r, c, {**info, "value": info["value"] if math.isfinite(info["value"]) else None}]
                           for r, c, info in self.recent]}

    def restore_state(self, saved: dict[str, Any]) -> None:
        """Go on from `export_state` output; ValueError (nothing changed) when it does not fit."""
        try:
            state = saved["state"]
            if state not in _STATES:
                raise ValueError(f"unknown limit state {state!r}")
            recent = []
            for r, c, info in saved["recent"]:
                if not (r in (0, 1, 2) and c in (0, 1, 2)):
                    raise ValueError(f"window vote {r!r}/{c!r} is not a level")
                v = info["value"]
                recent.append((int(r), int(c), {"value": -math.inf if v is None else float(v),
                                                "state": str(info["state"])}))
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            raise ValueError(f"limit state: {type(exc).__name__}: {exc}") from None
        self.state = state
        self.recent.clear()
        self.recent.extend(recent)


def _levels(value: float, lim: Limit, hysteresis: float) -> tuple[int, int]:
    """(raise level, clear level) of a value: clear thresholds lowered by hysteresis·|threshold|."""
    up = _RANK[lim.level(value)]
    w_c = lim.warning - hysteresis * abs(lim.warning)
    a_c = lim.alarm - hysteresis * abs(lim.alarm)
    down = 2 if value >= a_c else 1 if value >= w_c else 0
    return up, down


class _BearingCondition:
    def __init__(self, site: str, bearing, policy: AlertPolicy) -> None:
        self.site, self.bearing, self.policy = site, bearing, policy
        self.states: list[OperatingStateSpec] = list(getattr(bearing, "operating_states", None) or [])
        # Limits in force per (state, quantity): set ones now, learned ones once their baseline is complete.
        self.limits: dict[tuple[str, str], Limit] = {}
        self.baselines: dict[tuple[str, str], list[float]] = {}
        # Where each limit in force came from, for status: {"origin": "set" | "learned" | "resumed", and for
        # learned ones "learned_ns" (end of the window that completed the baseline), "baseline" (its
        # `baseline_statistics`) and, once resumed, "resumed_from" (state file and when it was written)}.
        self.origin: dict[tuple[str, str], dict[str, Any]] = {}
        for s in self.states:
            for q, spec in s.limits.items():
                if spec.learn:
                    self.baselines[(s.name, q)] = []
                else:
                    self.limits[(s.name, q)] = Limit(spec.warning, spec.alarm, source="config")
                    self.origin[(s.name, q)] = {"origin": "set"}
        self.machines: dict[str, _LimitMachine] = {}
        self.last_state: str | None = None

    def state_for(self, rpm: float) -> OperatingStateSpec | None:
        return next((s for s in self.states if s.contains(rpm)), None)


class ConditionMonitor:
    """Operating-state limits and trends of every bearing of a gateway (called in window order)."""

    def __init__(self, site: str, bearings, policy: AlertPolicy, *, trend_points: int = TREND_POINTS) -> None:
        self.site = site
        self.policy = policy
        self.bearings = {keys.bearing_prefix(site, b.machine, b.id): _BearingCondition(site, b, policy) for b in bearings}
        self.trends = TrendStore(max_points=trend_points)
        # window() runs on the daemon's analysis threads, trend()/snapshot() on zenoh's query thread.
        self._lock = threading.Lock()

    def window(self, bearing_path: str, values: dict[str, float], rpm: float, time_ns: int, *, judge: bool,
               zone: str | None = None, trend_extra: dict[str, float] | None = None) -> tuple[dict, list[Alert], list[dict]]:
        """Judge one window of a bearing's first axis against its operating state's limits.

        Parameters
        ----------
        values : quantity name -> value of this window (NaN or absent: not available)
        rpm : the window's shaft speed (selects the operating state)
        judge : False for a window the diagnosis calls ``unknown``: no vote, no learning
        zone : the window's ISO 20816-3 zone (goes into the alert text)
        trend_extra : more values to keep in the trend only (confidence, shaft_hz)

        Returns (fields for the diagnosis message, limit alerts, learned-limit messages).
        """
        with self._lock:
            return self._window(bearing_path, values, rpm, time_ns, judge, zone, trend_extra)

    def _window(self, bearing_path, values, rpm, time_ns, judge, zone, trend_extra):
        bc = self.bearings[bearing_path]
        b = bc.bearing
        finite = {k: float(v) for k, v in values.items() if isinstance(v, (int, float)) and math.isfinite(v)}
        self.trends.add(bearing_path, time_ns, {**finite, **(trend_extra or {})})
        state = bc.state_for(rpm)
        fields: dict[str, Any] = {"operating_state": state.name if state else None}
        alerts: list[Alert] = []
        learned: list[dict] = []
        if state is None or not judge:
            return fields, alerts, learned
        levels: dict[str, str] = {}
        for q, spec in state.limits.items():
            k = (state.name, q)
            lim = bc.limits.get(k)
            v = finite.get(q)
            if lim is None:  # still learning
                if v is not None:
                    base = bc.baselines[k]
                    base.append(v)
                    if len(base) >= spec.baseline_windows:
                        lim = bc.limits[k] = learn_limit(base, k_warning=spec.k_warning, k_alarm=spec.k_alarm,
                                                         min_points=spec.baseline_windows)
                        bc.origin[k] = {"origin": "learned", "learned_ns": int(time_ns),
                                        "baseline": baseline_statistics(base)}
                        learned.append(self._learned(b, state.name, q, lim, bc.origin[k]["baseline"], spec, time_ns))
                        bc.baselines[k] = []
                levels[q] = "learning"
                continue
            if v is None:
                # A fault line not among the verdict's evidence did not stand out of the envelope floor
                # (the diagnosis keeps only its verdict's lines): below its limit. Other quantities are
                # always present; NaN (a window too short for the velocity band) is no vote.
                if q.endswith("_snr_db"):
                    v = -math.inf
                else:
                    continue
            up, down = _levels(v, lim, spec.hysteresis) if math.isfinite(v) else (0, 0)
            levels[q] = _STATES[up]
            m = bc.machines.setdefault(q, _LimitMachine(self.policy))
            info = {"value": v, "state": state.name}
            change = m.update(up, down, info)
            if change is not None:
                alerts.append(self._alert(b, q, v, lim, change, state.name, zone, time_ns))
        fields["limit_levels"] = levels
        return fields, alerts, learned

    def _alert(self, b, q: str, v: float, lim: Limit, change, state_name: str, zone: str | None, time_ns: int) -> Alert:
        new, old, n = change
        zone_s = f", ISO 20816-3 zone {zone}" if zone else ""
        shown = f"{v:.4g}" if math.isfinite(v) else "absent"
        if new == "ok":
            reason = f"{q} back below its limits for {n} windows (operating state {state_name}{zone_s})"
        else:
            thr = lim.alarm if new == "alarm" else lim.warning
            reason = (f"{q} {shown} at or above its {new} limit {thr:.4g} for {n} consecutive windows "
                      f"(operating state {state_name}{zone_s})")
        evidence = (f"quantity={q} value={shown} warning={lim.warning:.6g} alarm={lim.alarm:.6g} "
                    f"limit_source={lim.source.replace(' ', '_')} operating_state={state_name}"
                    + (f" iso_zone={zone}" if zone else ""))
        return Alert(bearing=b.id, machine=b.machine, site=self.site, fault=LIMIT_FAULT_PREFIX + q,
                     severity={"ok": "none", "warning": "medium", "alarm": "high"}[new],
                     severity_index=0.0, confidence=1.0, state=new, previous_state=old, time=iso_time(time_ns),
                     time_ns=time_ns, windows=n, evidence=evidence, reason=reason)

    def _learned(self, b, state_name: str, q: str, lim: Limit, stats: dict, spec: LimitSpec, time_ns: int) -> dict:
        msg = {"bearing": b.id, "machine": b.machine, "site": self.site, "operating_state": state_name,
               "quantity": q, "warning": lim.warning, "alarm": lim.alarm, "source": lim.source,
               "baseline_windows": stats["windows"], "baseline_median": stats["median"], "baseline": stats,
               "k_warning": spec.k_warning, "k_alarm": spec.k_alarm, "time": iso_time(time_ns), "time_ns": time_ns}
        log.info("%s/%s: %s limits learned in operating state %s: warning %.4g, alarm %.4g (%s)",
                 b.machine, b.id, q, state_name, lim.warning, lim.alarm, lim.source)
        return msg

    def snapshot(self) -> dict[str, Any]:
        """Per bearing: the limits in force, baselines still learning, and each quantity's limit state."""
        out = {}
        with self._lock:
            return self._snapshot(out)

    def _snapshot(self, out: dict) -> dict:
        for path, bc in self.bearings.items():
            if not bc.states:
                continue
            out[path] = {
                "limits": {f"{s}/{q}": {"warning": lim.warning, "alarm": lim.alarm, "source": lim.source,
                                        **_origin_fields(bc.origin.get((s, q), {}))}
                           for (s, q), lim in bc.limits.items()},
                "learning": {f"{s}/{q}": len(v) for (s, q), v in bc.baselines.items() if (s, q) not in bc.limits},
                "states": {q: m.state for q, m in bc.machines.items()},
            }
        return out

    # ------------------------------------------------------------------ kept across restarts
    def export_bearing(self, bearing_path: str) -> dict[str, Any]:
        """A bearing's learned limits (with their baselines and when they were learned), baselines still
        being learned, limit state machines and trend, as JSON types (`monitor.gateway.statefile`)."""
        with self._lock:
            bc = self.bearings[bearing_path]
            learned = {f"{s}/{q}": {"warning": lim.warning, "alarm": lim.alarm, "source": lim.source,
                                    "learned_ns": bc.origin[(s, q)].get("learned_ns"),
                                    "baseline": bc.origin[(s, q)].get("baseline")}
                       for (s, q), lim in bc.limits.items() if bc.origin.get((s, q), {}).get("origin") != "set"}
            return {"limits": learned,
                    "learning": {f"{s}/{q}": list(v) for (s, q), v in bc.baselines.items() if v and (s, q) not in bc.limits},
                    "machines": {q: m.export_state() for q, m in bc.machines.items()},
                    "trend": self.trends.export(bearing_path)}

    def restore_bearing(self, bearing_path: str, saved: dict[str, Any], *, limits: set[str], machines: set[str],
                        trend: bool, resumed_from: dict[str, Any]) -> list[str]:
        """Take back the parts of `export_bearing` output that still fit the configuration: the learned
        limits and baselines named in ``limits`` ("state/quantity"), the limit state machines of the
        quantities in ``machines``, the trend if ``trend``. Returns what was resumed, for the log; raises
        ValueError (nothing changed) when a part is malformed."""
        with self._lock:
            bc = self.bearings[bearing_path]
            new_limits, new_origin, new_base, new_machines = {}, {}, {}, {}
            try:
                for name, d in (saved.get("limits") or {}).items():
                    if name in limits:
                        s, q = name.split("/")
                        new_limits[(s, q)] = Limit(float(d["warning"]), float(d["alarm"]), source=str(d["source"]))
                        learned = d.get("learned_ns")
                        base = d.get("baseline")
                        new_origin[(s, q)] = {
                            "origin": "resumed", "resumed_from": resumed_from,
                            "learned_ns": None if learned is None else time_ns_of(learned, "learned_ns"),
                            "baseline": None if base is None else {
                                str(k): int(v) if k == "windows" else float(v) for k, v in base.items()}}
                for name, values in (saved.get("learning") or {}).items():
                    if name in limits:
                        s, q = name.split("/")
                        new_base[(s, q)] = [float(v) for v in values]
                for q, d in (saved.get("machines") or {}).items():
                    if q in machines:
                        m = _LimitMachine(self.policy)
                        m.restore_state(d)
                        new_machines[q] = m
            except (KeyError, TypeError, ValueError, AttributeError, OverflowError) as exc:  # InputError: a ValueError
                raise ValueError(f"limits: {type(exc).__name__}: {exc}") from None
            if trend and saved.get("trend"):
                self.trends.restore(bearing_path, saved["trend"])  # raises before anything else changed
            for k, lim in new_limits.items():
                if k in bc.baselines:  # still a learned limit of this configuration
                    bc.limits[k], bc.origin[k] = lim, new_origin[k]
            for k, values in new_base.items():
                if k in bc.baselines and k not in bc.limits:
                    bc.baselines[k] = values
            bc.machines.update(new_machines)
            done = [f"limit {s}/{q}" for s, q in new_limits] + [f"{len(v)} baseline windows of {s}/{q}"
                                                              for (s, q), v in new_base.items()]
            if new_machines:
                done.append("limit states " + ", ".join(f"{q} {m.state}" for q, m in new_machines.items()))
            if trend and saved.get("trend"):
                done.append(f"trend of {len(saved['trend'])} windows")
            return done

    def trend(self, bearing_path: str) -> dict[str, Any]:
        """What ``.../trend`` answers: each quantity's recent series and its growth (`TrendStore.growth`)."""
        with self._lock:
            return self._trend(bearing_path)

    def _trend(self, bearing_path: str) -> dict[str, Any]:
        bc = self.bearings[bearing_path]
        out: dict[str, Any] = {}
        for q in self.trends.quantities(bearing_path):
            t, v = self.trends.series(bearing_path, q)
            g = self.trends.growth(bearing_path, q)
            t, v = t[-TREND_ANSWER_POINTS:], v[-TREND_ANSWER_POINTS:]
            out[q] = {"t_ns": [int(x) for x in t], "values": [float(f"{x:.6g}") for x in v], "kept_points": int(g.points) if g else int(v.size),
                      "growth": None if g is None else {
                          "points": g.points, "slope_per_day": g.slope_per_day,
                          "relative_per_day": g.relative_per_day if math.isfinite(g.relative_per_day) else None,
                          "t_stat": g.t_stat if math.isfinite(g.t_stat) else None, "significant": g.significant}}
        return {"bearing": bc.bearing.id, "machine": bc.bearing.machine, "site": self.site,
                "max_points": self.trends.max_points, "answer_points": TREND_ANSWER_POINTS, "quantities": out}
