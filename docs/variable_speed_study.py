"""Regenerates the figures of docs/variable_speed.md (run: .venv/bin/python docs/variable_speed_study.py).

Sections: speed estimation on rig run-ups (tacho, tacholess), run-up verdicts (constant vs order paths),
CWRU unchanged by `diagnose_auto`, and the trend of a slowly growing defect. ~1 min on one core.
"""
from __future__ import annotations

import csv
import sys
from pathlib import Path

import numpy as np

from monitor.analysis.diagnosis import diagnose_signal
from monitor.analysis.order_diagnosis import (diagnose_auto, diagnose_orders, shaft_speed, speed_variation,
                                             tacholess_speed)
from monitor.condition.limits import learn_limit
from monitor.condition.trends import NS_PER_DAY, TrendStore
from simulator.defects import Defect
from simulator.geometry import lookup_bearing
from simulator.params import RigParameters, SensorPath
from simulator.rig import simulate
from simulator.speed_profiles import fluctuation, ramp, run_profile, tacho_signal

G = lookup_bearing("kankar2011")
FAULT = {"none": "healthy", "outer": "outer_race", "inner": "inner_race", "ball": "ball"}
PROFILES = {
    "run-up 1000→5000 rpm, 2 s": (ramp(1000, 5000, 2.0), 2.0, 50.0, 0.7),
    "run-up 2000→4000 rpm, 2 s": (ramp(2000, 4000, 2.0), 2.0, 50.0, 0.4),
    "run-down 5000→2000 rpm, 2 s": (ramp(5000, 2000, 2.0), 2.0, 58.33, 0.5),
    "3000 rpm ±5 % at 1 Hz, 3 s": (fluctuation(3000, 0.05, 1.0, 3.0), 3.0, 50.0, 0.2),
}


def rel_err(est, t, run):
    truth = run.profile.shaft_hz(np.asarray(t) + 1.0 / run.fs)
    e = est / truth - 1.0
    return float(np.max(np.abs(e))), float(np.sqrt(np.mean(e**2)))


def speed_and_runups():
    print("## speed estimation (relative error of the instantaneous speed: max / rms) and verdicts\n")
    print("| profile | defect | tacho | tacholess vc (conf) | tacholess shaft (conf) | constant path at mean |"
          " order, envelope (tacho) | order, angle (tacho) | auto, tacholess vc |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, (prof, dur, nominal, search) in PROFILES.items():
        for kind in ("none", "outer", "inner", "ball"):
            run = run_profile(prof, dur, defects=[Defect(kind=kind)] if kind != "none" else [], sensor=True)
            x, fs = run.accel_ms2[:, 0], run.fs
            tacho = tacho_signal(run.shaft_angle_rad)
            sp = shaft_speed(x, fs, G, tacho=tacho)
            tm, tr = rel_err(sp.profile.shaft_hz, sp.profile.t_s, run)
            cells = [name, kind, f"{tm:.1e} / {tr:.1e}"]
            for ref in ("vc", "shaft"):
                p, _ = tacholess_speed(x, fs, G, nominal, tolerance=search, reference=ref)
                m, r = rel_err(p.shaft_hz, p.t_s, run)
                cells.append(f"{100 * m:.1f} % / {100 * r:.1f} % ({np.mean(p.confidence):.2f})")

            def verdict(d):
                mark = "✓" if d.fault == FAULT[kind] else "✗"
                return f"{mark} {d.fault} {d.confidence:.2f}"

            cells.append(verdict(diagnose_signal(x, fs, G, sp.mean_hz)))
            cells.append(verdict(diagnose_orders(x, fs, G, sp, method="envelope")))
            cells.append(verdict(diagnose_orders(x, fs, G, sp, method="angle")))
            d = diagnose_auto(x, fs, G, nominal, search=search, reference="vc")
            cells.append(verdict(d) + f" ({d.provenance['speed_check']['path']})")
            print("| " + " | ".join(cells) + " |")
            sys.stdout.flush()
    print()


def cwru(root=Path("/work/shared/data/cwru")):
    from monitor.io.readers import read_recording

    if not (root / "manifest.csv").exists():
        return
    print("## CWRU through diagnose_auto (tacholess shaft ridge ±50 %, constant speed)\n")
    print("| file | diagnose_signal | diagnose_auto | identical | path | variation | ridge confidence |")
    print("|---|---|---|---|---|---|---|")
    g = lookup_bearing("6205")
    for row in csv.DictReader(open(root / "manifest.csv")):
        rec = read_recording(str(root / row["file"]), row["channel_var"], float(row["fs_hz"]))
        hz = float(row["rpm"]) / 60
        a = diagnose_signal(rec.samples, rec.fs, g, hz)
        b = diagnose_auto(rec.samples, rec.fs, g, hz)
        same = (a.fault, a.confidence, a.evidence) == (b.fault, b.confidence, b.evidence)
        c = b.provenance["speed_check"]
        print(f"| {row['file']} | {a.fault} | {b.fault} | {'yes' if same else 'NO'} | {c['path']} | "
              f"{100 * c['variation']:.2f} % | {c['confidence']:.2f} |")
    print()


def growing_defect(days=30, baseline=20, rpm=3000.0, noise=1.0, record_dir=None):
    """A bearing that starts healthy and grows an inner-race spall (depth ×1.2/day from day 5), one 1 s
    window a day at constant speed; limits learned from `baseline` healthy windows (other noise seeds)."""
    print(f"## trend of a growing inner-race spall ({rpm:g} rpm, 1 s/day, sensor noise {noise} m/s²)\n")
    quantities = ("overall_rms", "bpfi_evidence_db", "severity_index", "p_inner_race")

    recorder = None
    if record_dir is not None:
        from monitor.io.recording import Recorder

        recorder = Recorder(record_dir, metadata={"site": "lab", "study": "growing inner-race spall"})

    def window(depth, seed, day=None):
        p = RigParameters(sensor=SensorPath(seed=seed, noise_ms2_rms=noise))
        d = [Defect(kind="inner", depth_m=depth)] if depth > 0 else []
        x = simulate(p, d, rpm=rpm, duration_s=1.0, fs=25600.0, sensor=True).accel_ms2[:, 0]
        r = diagnose_signal(x, 25600.0, G, rpm / 60)
        notes = r.provenance["assessor_notes"]["envelope"]
        if recorder is not None and day is not None:
            _record(recorder, x, r, day)
        return r, {"overall_rms": float(np.std(x)), "bpfi_evidence_db": notes["inner_race"]["evidence_db"],
                   "severity_index": r.severity_index, "p_inner_race": r.probabilities["inner_race"]}

    base = [window(0.0, 1000 + s)[1] for s in range(baseline)]
    limits = {q: learn_limit([b[q] for b in base], min_points=baseline) for q in quantities}
    store = TrendStore()
    first = {"alarm": {}, "warning": {}, "trend": {}, "verdict": None}
    print("| day | depth nm | verdict | " + " | ".join(quantities) + " | limit levels | significant trends |")
    print("|---|---|---|" + "---|" * len(quantities) + "---|---|")
    for day in range(days):
        depth = 0.0 if day < 5 else 4e-9 * 1.2 ** (day - 5)
        r, v = window(depth, day, day)
        store.add("de", day * NS_PER_DAY, v)
        levels = {q: limits[q].level(v[q]) for q in quantities}
        for q, lv in levels.items():
            if lv in ("warning", "alarm"):
                first["warning"].setdefault(q, day)
            if lv == "alarm":
                first["alarm"].setdefault(q, day)
        # The trend over the last 10 days (a sliding span: a trend is about the recent past).
        since = max(0, day - 9) * NS_PER_DAY
        sig = []
        for q in quantities:
            g = store.growth("de", q, since_ns=since)
            if g is not None and g.significant:
                sig.append(f"{q} (t {g.t_stat:.1f})")
                first["trend"].setdefault(q, day)
        if r.fault == "inner_race" and first["verdict"] is None:
            first["verdict"] = day
        print(f"| {day} | {depth * 1e9:.1f} | {r.fault} {r.confidence:.2f} | "
              + " | ".join(f"{v[q]:.3g}" for q in quantities)
              + " | " + ", ".join(f"{q}:{lv}" for q, lv in levels.items() if lv != "ok") + " | " + ", ".join(sig) + " |")
    print()
    print("limits learned from the healthy baseline:",
          {q: (round(lim.warning, 4), round(lim.alarm, 4)) for q, lim in limits.items()})
    print("first day a 10-day trend is significant:", first["trend"])
    print("first day a limit warns:", first["warning"])
    print("first day a limit alarms:", first["alarm"])
    print("first inner_race verdict:", first["verdict"])
    if recorder is not None:
        print("recording:", recorder.close())


def _record(recorder, x, d, day):
    """One window as the daemon records it: raw block + diagnosis message (monitor.gateway.daemon)."""
    from monitor import keys, wire
    from monitor.condition.alerts import iso_time
    from monitor.dsp.block import Block

    t0 = 1_800_000_000 * 10**9 + day * NS_PER_DAY
    t1 = t0 + 10**9
    raw = keys.raw_key("lab", "rig", "de", "x")
    recorder.write_raw(raw, wire.encode(Block(x, 25600.0, t0, "rig.de.accel_x", seq=day), dtype="float32"))
    msg = {"bearing": "de", "machine": "rig", "site": "lab", "axis": "x", "key": raw, "time": iso_time(t1),
           "window_start_ns": t0, "window_end_ns": t1, **d.model_dump(mode="json")}
    recorder.write_json(keys.diagnosis_key("lab", "rig", "de"), msg, log_time_ns=t1, schema_name="bearing_monitor.Diagnosis")


if __name__ == "__main__":
    which = sys.argv[1:] or ["speed", "cwru", "trend"]
    if "speed" in which:
        speed_and_runups()
    if "cwru" in which:
        cwru()
    if "trend" in which:
        growing_defect(record_dir=next((a.split("=", 1)[1] for a in which if a.startswith("--record=")), None))
