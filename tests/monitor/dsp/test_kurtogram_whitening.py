"""Kurtogram finds the band of an impulsive signal; pre-whitening and shaft-line editing do what they say."""
import numpy as np
import pytest
from scipy import fft as sfft

from monitor.dsp.kurtogram import fast_kurtogram, tree_levels
from monitor.dsp.whitening import cepstral_prewhiten, remove_shaft_harmonics_rfft
from simulator.errors import InputError

FS = 12000.0


def impulsive(fres=4200.0, rate=97.0, seconds=1.0, noise=0.2, seed=0):
    rng = np.random.default_rng(seed)
    n = int(FS * seconds)
    x = np.zeros(n)
    x[(np.arange(0, seconds, 1 / rate) * FS).astype(int)] = 1.0
    t = np.arange(300) / FS
    return np.convolve(x, np.exp(-600 * t) * np.sin(2 * np.pi * fres * t))[:n] + noise * rng.standard_normal(n)


def test_tree_levels_follow_antoni():
    # Antoni (2007) Fig. 3: levels 0, 1, 1.6, 2, 2.6, ...; level k has 2^k bands, level k+0.6 3·2^(k−1).
    assert tree_levels(3) == [(0.0, 1), (1.0, 2), (1.6, 3), (2.0, 4), (2.6, 6), (3.0, 8)]


def test_kurtogram_finds_the_resonance_band():
    x = impulsive(fres=4200.0)
    kg = fast_kurtogram(x, FS, max_level=5)
    lo, hi = kg.band_hz
    assert lo <= 4200.0 <= hi
    assert kg.max_sk > 1.0  # impulses ringing at 4.2 kHz: strongly non-Gaussian there


def test_gaussian_noise_has_no_kurtosis():
    x = np.random.default_rng(3).standard_normal(60000)
    kg = fast_kurtogram(x, FS, max_level=4)
    # SK of complex Gaussian noise is 0; the estimator's std is ~2/sqrt(m) with m ≥ 1875 samples per band
    # here, so the largest of 23 bands stays below 0.25 (> 5 standard deviations of the narrowest).
    assert kg.max_sk < 0.25


def test_min_bandwidth_is_respected_and_input_kept():
    x = impulsive()
    ro = x.copy()
    ro.flags.writeable = False
    kg = fast_kurtogram(ro, FS, max_level=6, min_bandwidth_hz=1000.0)
    assert kg.band_hz[1] - kg.band_hz[0] >= 1000.0 - FS / x.size
    assert min(kg.bandwidths_hz) >= 1000.0
    with pytest.raises(InputError):
        fast_kurtogram(x, FS, min_bandwidth_hz=FS)


def test_cepstral_prewhitening_flattens_the_spectrum():
    x = impulsive() + 5.0 * np.sin(2 * np.pi * 50.0 * np.arange(12000) / FS)
    ro = x.copy()
    ro.flags.writeable = False
    w = cepstral_prewhiten(ro)
    mag = np.abs(sfft.rfft(w))[1:-1]
    # |X/|X|| is 1 in every bin (scaled): flat to rounding.
    assert mag.std() / mag.mean() < 1e-9
    # RMS is kept (convention of the module).
    assert np.sqrt(np.mean(w ** 2)) == pytest.approx(np.std(x), rel=1e-6)


def test_shaft_line_editing_removes_harmonics_only():
    n, fr = 24000, 29.5
    t = np.arange(n) / FS
    rng = np.random.default_rng(4)
    bearing_line = 0.3 * np.sin(2 * np.pi * 5.4152 * fr * t)  # a non-integer order: must survive
    shaft = sum(2.0 / h * np.sin(2 * np.pi * h * fr * t + h) for h in range(1, 6))
    x = shaft + bearing_line + 0.05 * rng.standard_normal(n)
    spec = sfft.rfft(x)
    before = spec.copy()
    edited = remove_shaft_harmonics_rfft(spec, n, FS, fr)
    np.testing.assert_array_equal(spec, before)  # input untouched
    df = FS / n
    for h in range(1, 6):
        k = int(round(h * fr / df))
        # Each harmonic is brought down to the noise floor: from ~40 dB above it to below 3× (threshold).
        assert np.abs(edited[k - 2:k + 3]).max() < 3.0 * np.median(np.abs(spec[k + 5:k + 30]))
    k = int(round(5.4152 * fr / df))
    assert np.abs(edited[k]) == pytest.approx(np.abs(spec[k]))
