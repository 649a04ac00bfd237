"""Each bearing's condition over time: the verdicts and values of successive windows → states, alerts, trends.

* `alerts` — the fault-alert state machine per bearing (ok → warning → alarm; persistence, hysteresis) and
  the `Alert` message;
* `condition` — a window's condition values (`measure`: overall RMS, ISO 20816-3 velocity and zone), the
  operating states with their limit state machines, and the trends of each bearing (`ConditionMonitor`);
* `limits` — alarm limits per operating state, set in config or learned from a baseline;
* `trends` — a bounded history per bearing and the growth of a slow defect (`TrendStore`);
* `sensorhealth` — sensor-fault alerts: a dead, stuck, clipping or disconnected sensor, never a bearing fault.

State machines over numbers and verdicts (a `Diagnosis` is read by its fields, never imported): the gateway
feeds them and publishes what they produce. May import: `simulator`, `monitor.dsp` and the shared
vocabulary at the top of `monitor` (`keys`). Never the analysis, the gateway, io, transports, report or cli.
Checked by tests/test_architecture.py.
"""
from monitor import lazy_exports

#: The names the room exports, by the module that defines them; each module is imported on first use.
EXPORTS = {
    "alerts": ("Alert", "AlertEngine", "AlertPolicy", "WindowVerdict", "iso_time", "time_ns_of",
               "verdict_from_diagnosis"),
    "condition": ("QUANTITIES", "ConditionMonitor", "Iso20816Spec", "LimitSpec", "OperatingStateSpec", "measure"),
    "limits": ("Limit", "LimitSet", "OperatingState", "learn_limit"),
    "trends": ("Growth", "TrendStore"),
    "sensorhealth": ("SENSOR_FAULT", "SensorHealth"),
}
__all__ = [name for names in EXPORTS.values() for name in names]
__getattr__, __dir__ = lazy_exports(__name__, EXPORTS)
