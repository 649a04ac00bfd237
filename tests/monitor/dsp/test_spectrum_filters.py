"""Amplitude spectrum calibration and the SOS band-pass against the analytic Butterworth response."""
import numpy as np
import pytest

from monitor.dsp.filters import bandpass, bandpass_sos
from monitor.dsp.spectrum import amplitude_spectrum
from simulator.errors import InputError


def test_tone_peaks_in_its_bin_with_its_amplitude():
    fs, n, k = 1000.0, 1000, 37  # 37 Hz falls exactly on bin 37
    t = np.arange(n) / fs
    f, a = amplitude_spectrum(1.5 * np.cos(2 * np.pi * k * t + 0.3), fs, window="hann")
    assert int(np.argmax(a)) == k
    assert a[k] == pytest.approx(1.5, rel=1e-9)  # coherent-gain corrected, centred in its bin: exact


def test_nyquist_and_dc_bins():
    n = 16
    x = np.cos(np.pi * np.arange(n)) + 0.25  # a Nyquist tone of amplitude 1 plus a DC of 0.25
    f, a = amplitude_spectrum(x, 2.0, window=None, detrend=False)
    assert f[-1] == 1.0 and a.size == n // 2 + 1
    assert a[-1] == pytest.approx(1.0) and a[0] == pytest.approx(0.25)


def butterworth_bp_power(f, fs, lo, hi, order):
    """|H|² of the bilinear-transformed Butterworth band-pass, written from the textbook definition
    (Oppenheim & Schafer, 3rd ed., §7.1.2 and §7.4): Ω = (W² − W0²)/(W·B) with pre-warped W = tan(π f/fs)."""
    w = np.tan(np.pi * np.asarray(f) / fs)
    wl, wh = np.tan(np.pi * lo / fs), np.tan(np.pi * hi / fs)
    omega = (w * w - wl * wh) / (w * (wh - wl))
    return 1.0 / (1.0 + omega ** (2 * order))


@pytest.mark.parametrize("fs,lo,hi", [(12000.0, 2000.0, 4000.0), (51200.0, 10.0, 20.0), (51200.0, 5000.0, 9000.0)])
def test_bandpass_matches_analytic_butterworth(fs, lo, hi):
    # Metric: the zero-phase filter's gain on steady tones vs |H|² of the analytic response, in dB, over
    # tones from the stop bands through the pass band; 0.05 dB allows for the filtfilt edge transients
    # that the central third of the record, used here, keeps below that. (10–20 Hz at 51.2 kHz is the
    # case where transfer-function coefficients blow up; SOS must stay exact.)
    n = int(fs * (40.0 / lo if lo < 100 else 0.5))
    t = np.arange(n) / fs
    mid = slice(n // 3, 2 * n // 3)
    checked = 0
    for f in np.geomspace(lo * 0.6, min(hi * 1.5, 0.45 * fs), 9):
        y = bandpass(np.cos(2 * np.pi * f * t), fs, lo, hi, order=4)
        assert np.all(np.isfinite(y))
        gain = np.sqrt(np.mean(y[mid] ** 2) * 2)
        want_db = 20 * np.log10(butterworth_bp_power(f, fs, lo, hi, 4))  # filtfilt: |H|² in amplitude
        if want_db < -60:  # deeper than the measurement's own leakage: nothing to compare
            continue
        assert 20 * np.log10(gain) == pytest.approx(want_db, abs=0.05), f
        checked += 1
    assert checked >= 5


def test_band_reaching_nyquist_raises():
    with pytest.raises(InputError, match="Nyquist"):
        bandpass_sos(12000.0, 3000.0, 6000.0)
    with pytest.raises(InputError):
        bandpass_sos(12000.0, 3000.0, 2000.0)
    with pytest.raises(InputError):
        bandpass_sos(12000.0, 0.0, 2000.0)


def test_bandpass_does_not_mutate():
    x = np.random.default_rng(0).standard_normal(2000)
    x.flags.writeable = False
    bandpass(x, 12000.0, 1000.0, 2000.0)
