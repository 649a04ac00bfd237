"""The per-bearing alert state machine: persistence, hysteresis, no-vote windows, alert content."""
from __future__ import annotations

import json

import pytest
from pydantic import ValidationError

from monitor.condition.alerts import (Alert, AlertEngine, AlertPolicy, BearingAlertMachine, WindowVerdict,
                                      verdict_from_diagnosis)

T0 = 1_700_000_000_000_000_000
POLICY = AlertPolicy(warning_confidence=0.6, alarm_confidence=0.9, hysteresis=0.15, raise_windows=3,
                     clear_windows=5, alarm_min_severity="low")


def run(machine, votes):
    """Feed (fault, confidence, severity) triples, one window per second; the state after each, and alerts."""
    states, alerts = [], []
    for i, (fault, conf, sev) in enumerate(votes):
        a = machine.update(WindowVerdict(fault, conf, T0 + (i + 1) * 10**9, sev, 0.2, f"bpfo*1 {20 + i} dB"))
        states.append(machine.state)
        if a is not None:
            alerts.append(a)
    return states, alerts


OR = ("outer_race", 0.97, "medium")
WEAK = ("outer_race", 0.7, "low")
OK = ("healthy", 0.95, "none")


def test_one_noisy_window_neither_raises_nor_clears():
    m = BearingAlertMachine("de", POLICY)
    states, alerts = run(m, [OK, OR, OK, OR, OR, OK, OK])
    assert states == ["ok"] * 7 and alerts == []
    states, alerts = run(m, [OR, OR, OR, OK, OR, OK, OK, OK, OK])
    assert states == ["ok", "ok", "alarm", "alarm", "alarm", "alarm", "alarm", "alarm", "alarm"]
    assert len(alerts) == 1 and alerts[0].state == "alarm"


def test_raise_after_persistence_and_clear_after_more():
    m = BearingAlertMachine("de", POLICY, machine="pump3", site="site1")
    states, alerts = run(m, [OR] * 3 + [OK] * 5)
    assert states == ["ok", "ok", "alarm", "alarm", "alarm", "alarm", "alarm", "ok"]
    up, down = alerts
    assert (up.previous_state, up.state, up.fault, up.windows) == ("ok", "alarm", "outer_race", 3)
    assert up.confidence == pytest.approx(0.97) and up.severity == "medium"
    assert up.time_ns == T0 + 3 * 10**9 and up.time.startswith("2023-11-14T22:13:23")
    assert (down.previous_state, down.state, down.fault, down.windows) == ("alarm", "ok", "outer_race", 5)
    assert m.snapshot().state == "ok" and m.snapshot().fault == "healthy"


def test_warning_then_alarm_then_down_through_warning():
    m = BearingAlertMachine("de", POLICY)
    hold_alarm = ("outer_race", 0.8, "low")    # below the alarm raise (0.9), above its clear (0.75)
    hold_warning = ("outer_race", 0.5, "low")  # below the warning raise (0.6), above its clear (0.45)
    states, alerts = run(m, [WEAK] * 3 + [OR] * 3 + [hold_alarm] * 5 + [hold_warning] * 5 + [OK] * 5)
    assert [a.state for a in alerts] == ["warning", "alarm", "warning", "ok"]
    assert states[10] == "alarm" and states[11:15] == ["alarm"] * 4 and states[15] == "warning"
    assert states[-2] == "warning" and states[-1] == "ok"


def test_hysteresis_band_holds_the_state():
    m = BearingAlertMachine("de", POLICY)
    run(m, [OR] * 3)
    states, alerts = run(m, [("outer_race", 0.8, "low")] * 20)  # between alarm clear (0.75) and raise (0.9)
    assert set(states) == {"alarm"} and alerts == []
    states, alerts = run(m, [("outer_race", 0.7, "low")] * 5)  # below 0.75: down to warning (0.7 >= 0.45)
    assert states[-1] == "warning" and [a.state for a in alerts] == ["warning"]
    states, alerts = run(m, [("outer_race", 0.5, "low")] * 10)  # 0.5 >= warning clear 0.45: warning holds
    assert set(states) == {"warning"} and alerts == []


def test_alarm_needs_severity():
    m = BearingAlertMachine("de", POLICY)
    states, alerts = run(m, [("outer_race", 0.99, "none")] * 4)
    assert states[-1] == "warning" and [a.state for a in alerts] == ["warning"]


def test_unknown_windows_do_not_vote():
    m = BearingAlertMachine("de", POLICY)
    run(m, [OR] * 3)
    states, alerts = run(m, [("unknown", 1.0, "unknown")] * 10)
    assert set(states) == {"alarm"} and alerts == []
    assert m.snapshot().unknown_windows == 10
    # an unknown between faulty windows does not break the persistence count either
    m2 = BearingAlertMachine("de", POLICY)
    states, _ = run(m2, [OR, ("unknown", 1.0, "unknown"), OR, OR])
    assert states[-1] == "alarm"


def test_fault_change_while_alarmed_is_reported():
    m = BearingAlertMachine("de", POLICY)
    run(m, [OR] * 3)
    _, alerts = run(m, [("inner_race", 0.95, "high")] * 3)
    assert len(alerts) == 1 and alerts[0].fault == "inner_race" and alerts[0].state == "alarm"
    assert "changed" in alerts[0].reason


def test_alert_json_has_the_fields_subscribers_rely_on():
    m = BearingAlertMachine("de", POLICY, machine="pump3", site="site1")
    _, (a,) = run(m, [OR] * 3)
    d = json.loads(a.model_dump_json())
    assert {"bearing", "fault", "severity", "confidence", "state", "time", "evidence"} <= d.keys()
    assert d["evidence"] == "bpfo*1 22 dB"
    assert Alert.model_validate_json(a.model_dump_json()) == a


def test_engine_tracks_bearings_separately():
    e = AlertEngine(POLICY)
    for i in range(3):
        e.update("a", WindowVerdict(*OR[:2], T0 + i, OR[2]))
        e.update("b", WindowVerdict(*OK[:2], T0 + i, OK[2]))
    assert [(s.bearing, s.state) for s in e.snapshot()] == [("a", "alarm"), ("b", "ok")]


def test_policy_validation():
    with pytest.raises(ValidationError, match="alarm_confidence"):
        AlertPolicy(warning_confidence=0.9, alarm_confidence=0.8)
    with pytest.raises(ValidationError, match="extra"):
        AlertPolicy(raise_window=3)


def test_verdict_from_a_diagnosis_like_object():
    class Ev:
        name, snr_db = "bpfo*1", 21.04

    class D:
        fault, confidence, severity, severity_index, evidence, reason = "outer_race", 0.93, "low", 0.05, [Ev()], "x"

    v = verdict_from_diagnosis(D(), T0)
    assert (v.fault, v.confidence, v.severity, v.evidence) == ("outer_race", 0.93, "low", "bpfo*1 21.0 dB")
