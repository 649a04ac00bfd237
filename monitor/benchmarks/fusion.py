"""Benchmark: features and the fused verdict (envelope + RSM + classifier) on a 1 s window at 51.2 kHz.

The same window as the diagnosis suite (`monitor.benchmarks.diagnosis.window`), interleaved, median of
repeats. Figures: ``features_ms_51k2`` (`monitor.dsp.features.extract_features`, resampling to 12 kHz
included), ``fused_diagnosis_ms_51k2`` (`monitor.analysis.fusion.fused_diagnosis` with the shipped classifier
artifact and RSM bundle loaded once, as `monitor.analysis.pipeline` does; DESIGN.md's ≤ 5 ms target is for this
full path; on this 6205 window the RSM abstains: another bearing), and ``fusion_vs_envelope``,
its ratio to the envelope-only verdict in the same run; ``fused_diagnosis_ms_rig_25k6``, the same on a
rig window where the response surfaces apply too (the replay benchmark's window).
"""
from __future__ import annotations

import time

import numpy as np

NAME = "fusion"


def run(progress) -> dict[str, float]:
    from monitor.analysis import pipeline
    from monitor.analysis.fusion import shipped_classifier, shipped_rsm
    from monitor.analysis.fusion import fused_diagnosis
    from monitor.benchmarks.diagnosis import FS, SHAFT_HZ, window
    from monitor.dsp.features import extract_features
    from simulator import lookup_bearing

    x = window()
    g = lookup_bearing("6205")
    # The shipped classifier artifact and RSM bundle, loaded once per process as the daemon's workers do
    # (fused_diagnosis's defaults), before any timing.
    pipeline.warm_up()
    clf, rsm = shipped_classifier(), shipped_rsm()
    d = fused_diagnosis(x, FS, g, SHAFT_HZ, classifier=clf, rsm=rsm)  # warm-up
    fused_diagnosis(x, FS, g, SHAFT_HZ, parts=("envelope",))
    extract_features(x, FS, g, SHAFT_HZ)
    progress(f"fused verdict on the bench window: {d.fault} ({d.confidence:.2f})")
    feat, full, env = [], [], []
    for _ in range(20):
        t0 = time.perf_counter()
        extract_features(x, FS, g, SHAFT_HZ)
        t1 = time.perf_counter()
        fused_diagnosis(x, FS, g, SHAFT_HZ, classifier=clf, rsm=rsm)
        t2 = time.perf_counter()
        fused_diagnosis(x, FS, g, SHAFT_HZ, parts=("envelope",))
        t3 = time.perf_counter()
        feat.append(t1 - t0)
        full.append(t2 - t1)
        env.append(t3 - t2)
    f_ms, u_ms, e_ms = (1e3 * float(np.median(v)) for v in (feat, full, env))
    progress(f"features {f_ms:.2f} ms, fused {u_ms:.2f} ms, envelope only {e_ms:.2f} ms (median of 20)")
    r_ms = _rig_window(progress, clf, rsm)
    return {"features_ms_51k2": f_ms, "fused_diagnosis_ms_51k2": u_ms, "fusion_vs_envelope": u_ms / e_ms,
            "fused_diagnosis_ms_rig_25k6": r_ms}


def _rig_window(progress, clf, rsm) -> float:
    """``fused_diagnosis_ms_rig_25k6``: the fused verdict of 1 s of the virtual rig's kankar2011 bearing
    (outer-race spall, 5000 rpm, 25.6 kHz, sensor path; in m/s² as the daemon gets it), where the response
    surfaces apply as well: the window of the replay benchmark (`monitor.benchmarks.streaming`)."""
    from monitor.analysis.fusion import fused_diagnosis
    from simulator.defects import Defect
    from simulator.geometry import lookup_bearing
    from simulator.rig import Rig

    fs = 25_600.0
    rig = Rig(defects=[Defect(kind="outer")], rpm=5000, fs=fs, sensor=True)
    rig.read(int(fs))  # past the start-up transient
    x = rig.read(int(fs)).accel_ms2[:, 0].copy()
    g = lookup_bearing("kankar2011")
    d = fused_diagnosis(x, fs, g, 5000 / 60, classifier=clf, rsm=rsm)
    times = []
    for _ in range(20):
        t0 = time.perf_counter()
        fused_diagnosis(x, fs, g, 5000 / 60, classifier=clf, rsm=rsm)
        times.append(time.perf_counter() - t0)
    r_ms = 1e3 * float(np.median(times))
    rsm_on = d.provenance["assessor_notes"]["rsm"].get("applicable")
    progress(f"fused verdict on a rig window (RSM {'applies' if rsm_on else 'abstains'}): {d.fault} "
             f"({d.confidence:.2f}), {r_ms:.2f} ms (median of 20)")
    return r_ms
