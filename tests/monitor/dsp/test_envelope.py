"""Squared envelope spectrum: calibrated amplitude (analytic AM truth), fault lines, reference, purity."""
import numpy as np
import pytest
from scipy import signal

from monitor.dsp.envelope import ses_from_rfft, squared_envelope, squared_envelope_spectrum
from simulator.errors import InputError


def am_tone(fs, seconds, a=2.0, m=0.3, fm=107.3, fc=3000.0):
    t = np.arange(int(round(fs * seconds))) / fs
    return a * (1 + m * np.cos(2 * np.pi * fm * t)) * np.cos(2 * np.pi * fc * t)


def line_amp(ses, f_hz, tol_hz):
    sel = np.abs(ses.freqs_hz - f_hz) <= tol_hz
    return ses.amplitude[sel].max()


@pytest.mark.parametrize("fs,seconds", [(12000.0, 1.0), (12000.0, 2.37), (51200.0, 1.0), (51200.0, 0.77)])
def test_am_tone_line_amplitude_is_calibrated(fs, seconds):
    # x = A(1 + m cos 2π fm t) cos 2π fc t  →  e = |x_a|² has 2·m·A² at fm, m²A²/2 at 2fm, A²(1 + m²/2) at DC.
    a, m, fm = 2.0, 0.3, 107.3
    ses = squared_envelope_spectrum(am_tone(fs, seconds, a, m, fm), fs, (2000.0, 4000.0), f_max_hz=500.0)
    # 5 %: Hann scalloping with ×2 zero padding is at most ~4 % for a line between bins (Harris 1978);
    # fm = 107.3 Hz falls between bins at every one of these record lengths.
    assert line_amp(ses, fm, 2 * ses.resolution_hz) == pytest.approx(2 * m * a * a, rel=0.05)
    assert line_amp(ses, 2 * fm, 2 * ses.resolution_hz) == pytest.approx(m * m * a * a / 2, rel=0.05)
    # The mean needs no window: 1 % covers the leakage of the carrier sidebands at the band edges.
    assert ses.dc == pytest.approx(a * a * (1 + m * m / 2), rel=0.01)


def test_same_amplitude_across_lengths_and_rates():
    vals = []
    for fs, seconds in [(12000.0, 1.3), (12000.0, 3.1), (48000.0, 1.3), (48000.0, 3.1)]:
        ses = squared_envelope_spectrum(am_tone(fs, seconds), fs, (2000.0, 4000.0), f_max_hz=400.0)
        vals.append(line_amp(ses, 107.3, 2 * ses.resolution_hz))
    # The spread is bounded by the scalloping (≤ 4 %) of each: a peer's length-dependent scaling would
    # differ by the ratio of lengths (×2.4) or rates (×4).
    assert max(vals) / min(vals) < 1.05


def test_impulse_train_at_bpfo_gives_lines_at_bpfo_and_harmonics():
    fs, seconds, bpfo, fres = 12000.0, 2.0, 107.0, 3500.0
    n = int(fs * seconds)
    rng = np.random.default_rng(1)
    x = np.zeros(n)
    x[(np.arange(0, seconds, 1 / bpfo) * fs).astype(int)] = 1.0
    t = np.arange(200) / fs
    x = np.convolve(x, np.exp(-800 * t) * np.sin(2 * np.pi * fres * t))[:n] + 0.02 * rng.standard_normal(n)
    ses = squared_envelope_spectrum(x, fs, (2500.0, 4500.0), f_max_hz=600.0)
    floor = np.median(ses.amplitude)
    for h in (1, 2, 3, 4):
        sel = np.abs(ses.freqs_hz - h * bpfo) <= 1.0
        peak = ses.amplitude[sel].max()
        # A periodic impulse train: every harmonic stands far (>20×) above the broadband floor.
        assert peak > 20 * floor, h
        # and the largest bin within ±BPFO/2 is the harmonic (not a spurious line).
        around = np.abs(ses.freqs_hz - h * bpfo) <= bpfo / 2
        assert abs(ses.freqs_hz[around][np.argmax(ses.amplitude[around])] - h * bpfo) <= ses.resolution_hz


def test_full_band_envelope_matches_scipy_hilbert():
    # Independent reference: |hilbert(x)|² over the whole band. Metric: max abs difference relative to
    # the envelope's peak; 1e-9 is rounding (both are exact FFT implementations of the analytic signal).
    rng = np.random.default_rng(2)
    x = rng.standard_normal(4001)
    x -= x.mean()
    ours = squared_envelope(x, 1000.0)
    ref = np.abs(signal.hilbert(x)) ** 2
    assert np.max(np.abs(ours - ref)) / ref.max() < 1e-9


def test_band_above_nyquist_raises():
    x = am_tone(12000.0, 0.5)
    with pytest.raises(InputError, match="Nyquist"):
        squared_envelope_spectrum(x, 12000.0, (4000.0, 7000.0))
    with pytest.raises(InputError):
        squared_envelope_spectrum(x, 12000.0, (3000.0, 2000.0))


def test_input_not_mutated():
    x = am_tone(12000.0, 0.5)
    ro = x.copy()
    ro.flags.writeable = False  # any in-place write would raise
    squared_envelope_spectrum(ro, 12000.0, (2000.0, 4000.0))
    squared_envelope(ro, 12000.0, (2000.0, 4000.0))
    np.testing.assert_array_equal(ro, x)


@pytest.mark.parametrize("fs, band, f_max", [(25_600.0, (6400.0, 12_800.0), 2175.0),  # the rig's kurtogram band
                                             (25_600.0, (2500.0, 5500.0), 404.0),  # the rig surfaces' band
                                             (12_000.0, (1542.0, 6000.0), 1402.0),  # the classifier's, CWRU rate
                                             (51_200.0, (3000.0, 25_000.0), 1000.0)])
def test_a_grid_cut_at_f_max_lets_the_squared_envelope_fold_above_it(fs, band, f_max):
    """With f_max below the band width, the squared envelope is sampled at only ~(band + f_max) instead of
    2·band: its content above f_max folds, but lands above f_max + the guard. Against the unfolded
    transform (every bin of the envelope kept, then cut), the kept amplitudes agree to 1e-7 of their
    maximum, on an impulsive rig window and on white noise."""
    from simulator.defects import Defect
    from simulator.rig import Rig

    n = int(fs)
    rig = Rig(defects=[Defect(kind="outer")], rpm=5000, fs=fs, sensor=True)
    rig.read(n)
    for x in (rig.read(n).accel_ms2[:, 0], np.random.default_rng(1).normal(size=n)):
        spectrum = np.fft.rfft(x)
        cut = ses_from_rfft(spectrum, n, fs, band, f_max_hz=f_max)
        full = ses_from_rfft(spectrum, n, fs, band)  # f_max = band width: no fold
        assert cut.freqs_hz[-1] >= f_max and cut.dc == pytest.approx(full.dc, rel=1e-12)
        assert np.array_equal(cut.freqs_hz, full.freqs_hz[:cut.freqs_hz.size])
        diff = np.abs(cut.amplitude - full.amplitude[:cut.amplitude.size])
        assert diff.max() < 1e-7 * full.amplitude[:cut.amplitude.size].max()
