"""Benchmark: features and the fused verdict (envelope + RSM + classifier) on a 1 s window at 51.2 kHz.

The same window as the diagnosis suite (`monitor.benchmarks.diagnosis.window`), interleaved, median of
repeats. Figures: ``features_ms_51k2`` (`monitor.dsp.features.extract_features`, resampling to 12 kHz
included), ``fused_diagnosis_ms_51k2`` (`monitor.fusion.fused_diagnosis` with the shipped classifier
artifact and RSM bundle; DESIGN.md's ≤ 5 ms target is for this full path), and ``fusion_vs_envelope``,
its ratio to the envelope-only verdict in the same run.
"""
from __future__ import annotations

import time

import numpy as np

NAME = "fusion"


def run(progress) -> dict[str, float]:
    from monitor.benchmarks.diagnosis import FS, SHAFT_HZ, window
    from monitor.dsp.features import extract_features
    from monitor.fusion import ClassifierAssessor, fused_diagnosis
    from simulator import lookup_bearing

    x = window()
    g = lookup_bearing("6205")
    clf = ClassifierAssessor()  # the shipped artifact, loaded once as the daemon does
    d = fused_diagnosis(x, FS, g, SHAFT_HZ, classifier=clf)  # warm-up
    fused_diagnosis(x, FS, g, SHAFT_HZ, parts=("envelope",))
    extract_features(x, FS, g, SHAFT_HZ)
    progress(f"fused verdict on the bench window: {d.fault} ({d.confidence:.2f})")
    feat, full, env = [], [], []
    for _ in range(20):
        t0 = time.perf_counter()
        extract_features(x, FS, g, SHAFT_HZ)
        t1 = time.perf_counter()
        fused_diagnosis(x, FS, g, SHAFT_HZ, classifier=clf)
        t2 = time.perf_counter()
        fused_diagnosis(x, FS, g, SHAFT_HZ, parts=("envelope",))
        t3 = time.perf_counter()
        feat.append(t1 - t0)
        full.append(t2 - t1)
        env.append(t3 - t2)
    f_ms, u_ms, e_ms = (1e3 * float(np.median(v)) for v in (feat, full, env))
    progress(f"features {f_ms:.2f} ms, fused {u_ms:.2f} ms, envelope only {e_ms:.2f} ms (median of 20)")
    return {"features_ms_51k2": f_ms, "fused_diagnosis_ms_51k2": u_ms, "fusion_vs_envelope": u_ms / e_ms}
