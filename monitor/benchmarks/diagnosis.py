"""Benchmark: the full diagnosis of a 1 s window at 51.2 kHz against two plain scipy envelope paths.

All three run in the same process on the same window; the first two interleaved in one loop, the third in
a loop of its own after it (interleaved, its large arrays slowed what ran after it by evicting it from the
caches):

* full: `monitor.analysis.diagnosis.diagnose_signal` — sensor checks, speed refinement, shaft-line removal,
  fast kurtogram (band selection), squared envelope spectrum, matching of all families, fusion;
* plain: Butterworth band-pass (order 4, SOS) + ``sosfiltfilt`` + ``hilbert`` + ``rfft`` of the squared
  envelope, on a band fixed in advance (what most tutorials and peers do, with no band selection at all);
* plain with a kurtogram: the classic fast kurtogram (Antoni, MSSP 21 (2007) 108: quasi-analytic FIR
  filter-bank tree, ``lfilter`` + decimation, 1/3-binary levels; `monitor.benchmarks.reference`, the
  openconmo-style approach) at the depth of our diagnosis (``DiagnosisConfig().max_level``), then the same
  plain demodulation of the band it picks.

Figures (medians of 30 interleaved runs, the reference's of 10):

* ``diagnosis_ms_51k2`` — the full diagnosis (DESIGN.md target ≤ 5 ms);
* ``plain_envelope_ms_51k2`` and ``diagnosis_vs_plain_envelope`` = diagnosis / plain (issue 2 target ≤ 2.0);
* ``plain_kurtogram_envelope_ms_51k2`` — the plain path with the classic kurtogram, and
  ``diagnosis_speedup_vs_plain_kurtogram`` = plain_kurtogram_envelope_ms / diagnosis_ms (DESIGN.md target
  ≥ 4: "≥ 4× faster than the plain scipy path with a kurtogram");
* the same as best-of-30 (``*_best``: ``diagnosis_ms_51k2_best``, ``diagnosis_vs_plain_envelope_best``),
  which is steadier when other work shares the cores.
"""
from __future__ import annotations

import time

import numpy as np

NAME = "diagnosis"
FS = 51200.0
SHAFT_HZ = 25.0


def window(seed: int = 0) -> np.ndarray:
    """1 s at 51.2 kHz: an outer-race impulse train (BPFO of a 6205 at 25 Hz, 1 % jitter) ringing a
    6 kHz resonance, plus shaft harmonics and white noise."""
    from simulator import defect_frequencies, lookup_bearing

    rng = np.random.default_rng(seed)
    n = int(FS)
    t = np.arange(n) / FS
    bpfo = defect_frequencies(lookup_bearing("6205"), SHAFT_HZ).bpfo
    x = np.zeros(n)
    period = FS / bpfo
    k = np.arange(int(n / period) + 1)
    idx = np.round(k * period + 0.01 * period * rng.standard_normal(k.size)).astype(int)  # slip jitter
    idx = idx[(idx >= 0) & (idx < n)]
    x[idx] = 1.0
    ring = np.exp(-2000.0 * t[:400]) * np.sin(2 * np.pi * 6000.0 * t[:400])
    x = np.convolve(x, ring)[:n]
    x += 0.3 * np.sin(2 * np.pi * SHAFT_HZ * t) + 0.1 * np.sin(2 * np.pi * 2 * SHAFT_HZ * t)
    return x + 0.1 * rng.standard_normal(n)


def plain_envelope(x: np.ndarray, fs: float, band=(4000.0, 8000.0)) -> np.ndarray:
    """The reference path: SOS Butterworth band-pass, zero phase, Hilbert envelope², rfft."""
    from scipy import fft, signal

    sos = signal.butter(4, band, btype="bandpass", fs=fs, output="sos")
    y = signal.sosfiltfilt(sos, x)
    e = np.abs(signal.hilbert(y)) ** 2
    return np.abs(fft.rfft(e - e.mean())) * (2.0 / e.size)


def run(progress) -> dict[str, float]:
    from monitor.analysis.diagnosis import DiagnosisConfig, diagnose_signal
    from monitor.benchmarks.reference import plain_kurtogram_envelope
    from simulator import lookup_bearing

    x = window()
    geometry = lookup_bearing("6205")
    d = diagnose_signal(x, FS, geometry, SHAFT_HZ)  # warm-up (imports, FFT plans, caches)
    plain_envelope(x, FS)
    nlevel = DiagnosisConfig().max_level  # the reference kurtogram goes as deep as ours
    plain_kurtogram_envelope(x, FS, nlevel)
    progress(f"verdict on the bench window: {d.fault} ({d.confidence:.2f}), band {d.band_hz}")
    full, plain = [], []
    for _ in range(30):
        t0 = time.perf_counter()
        diagnose_signal(x, FS, geometry, SHAFT_HZ)
        t1 = time.perf_counter()
        plain_envelope(x, FS)
        t2 = time.perf_counter()
        full.append(t1 - t0)
        plain.append(t2 - t1)
    # The kurtogram reference in a loop of its own: interleaved, its ~50 ms of large arrays evicted the
    # others' data from the caches and slowed the diagnosis after it by ~0.7 ms (3.4 -> 4.1 ms).
    plain_kg = []
    for _ in range(10):
        t0 = time.perf_counter()
        plain_kurtogram_envelope(x, FS, nlevel)
        plain_kg.append(time.perf_counter() - t0)
    f_ms = 1e3 * float(np.median(full))
    p_ms = 1e3 * float(np.median(plain))
    k_ms = 1e3 * float(np.median(plain_kg))
    # Best-of figures too: on a shared machine the minimum is the reproducible one (timeit's advice).
    f_best, p_best = 1e3 * min(full), 1e3 * min(plain)
    progress(f"full diagnosis {f_ms:.2f} ms, plain envelope {p_ms:.2f} ms (median of 30); "
             f"best {f_best:.2f} / {p_best:.2f} ms")
    progress(f"plain path with the classic kurtogram (level {nlevel}) {k_ms:.2f} ms (median of 10): "
             f"diagnosis {k_ms / f_ms:.1f}x faster (DESIGN target >= 4x)")
    return {"diagnosis_ms_51k2": f_ms, "plain_envelope_ms_51k2": p_ms, "diagnosis_vs_plain_envelope": f_ms / p_ms,
            "diagnosis_ms_51k2_best": f_best, "diagnosis_vs_plain_envelope_best": f_best / p_best,
            "plain_kurtogram_envelope_ms_51k2": k_ms, "diagnosis_speedup_vs_plain_kurtogram": k_ms / f_ms}
