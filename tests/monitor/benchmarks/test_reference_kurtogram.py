"""The benchmark's reference (`monitor.benchmarks.reference`, Antoni's classic filter-bank fast kurtogram)
is a real kurtogram: on the bench window (outer-race impulses ringing a 6 kHz resonance in white noise) it
picks a band on the resonance, as our `fast_kurtogram` does; on white noise nothing is impulsive."""
import math

import numpy as np
import pytest

from monitor.analysis.diagnosis import DiagnosisConfig
from monitor.benchmarks.diagnosis import FS, plain_envelope, window
from monitor.benchmarks.reference import band_envelope, classic_fast_kurtogram, plain_kurtogram_envelope
from monitor.dsp.kurtogram import fast_kurtogram

RESONANCE_HZ = 6000.0
# The ring of `window()` decays as exp(−2000 t): its −3 dB half-bandwidth is 2000/(2π) ≈ 318 Hz.
HALF_BANDWIDTH_HZ = 2000.0 / (2.0 * math.pi)
NLEVEL = DiagnosisConfig().max_level


def _on_resonance(band):
    lo, hi = band
    return lo - HALF_BANDWIDTH_HZ <= RESONANCE_HZ <= hi + HALF_BANDWIDTH_HZ


def test_reference_kurtogram_tree_layout():
    kg = classic_fast_kurtogram(window(), FS, NLEVEL)
    want = [0.0] + [v for k in range(1, NLEVEL + 1) for v in ((float(k), k + 0.6) if k < NLEVEL else (float(k),))]
    assert list(kg.levels) == pytest.approx(want)
    for level, sk, width in zip(kg.levels, kg.sk, kg.bandwidths_hz):
        frac = level - math.floor(level)
        bands = 2 ** int(level) if frac == 0 else 3 * 2 ** (int(level) - 1)
        assert sk.shape == (bands,)
        assert width == pytest.approx(0.5 * FS / bands)


def test_reference_picks_the_resonance_band_as_our_kurtogram_does():
    x = window()
    ref = classic_fast_kurtogram(x, FS, NLEVEL)
    ours = fast_kurtogram(x, FS, max_level=NLEVEL)
    for band in (ref.band_hz, ours.band_hz):
        assert _on_resonance(band), band
        assert band[1] - band[0] <= FS / 8  # a real selection, not the whole band
    assert ref.max_sk > 5.0  # strongly impulsive
    assert ref.level == ours.level  # here the two trees agree on the band itself
    assert ref.band_index == ours.band_index


def test_reference_kurtosis_of_white_noise_is_small():
    x = np.random.default_rng(7).standard_normal(int(FS))
    kg = classic_fast_kurtogram(x, FS, NLEVEL)
    for level, sk in zip(kg.levels, kg.sk):
        m = x.size / (2 ** int(level) if level == int(level) else 3 * 2 ** (int(level) - 1))
        assert m >= 500  # every level of the bench depth has enough samples
        assert np.all(np.abs(sk) < 0.5), (level, sk)
    assert kg.max_sk < 0.5


def test_plain_kurtogram_envelope_shows_the_outer_race_line():
    """The full reference path demodulates the chosen band: its envelope spectrum peaks at BPFO."""
    from simulator import defect_frequencies, lookup_bearing

    from monitor.benchmarks.diagnosis import SHAFT_HZ

    x = window()
    ses = plain_kurtogram_envelope(x, FS, NLEVEL)
    assert ses.shape == plain_envelope(x, FS).shape
    bpfo = defect_frequencies(lookup_bearing("6205"), SHAFT_HZ).bpfo
    f = np.arange(ses.size) * FS / x.size
    search = (f > 10.0) & (f < 500.0)
    peak = f[search][np.argmax(ses[search])]
    k = round(peak / bpfo)
    assert 1 <= k <= 3 and abs(peak - k * bpfo) < 0.03 * k * bpfo  # the strongest line is a BPFO harmonic
    near = search & (np.abs(f - bpfo) < 0.03 * bpfo)
    assert ses[near].max() > 10.0 * np.median(ses[search])  # and the fundamental stands out
    # Bands that reach 0 Hz or Nyquist are demodulated too (low- / high-pass).
    assert np.all(np.isfinite(band_envelope(x, FS, (0.0, 3200.0))))
    assert np.all(np.isfinite(band_envelope(x, FS, (19200.0, 25600.0))))
