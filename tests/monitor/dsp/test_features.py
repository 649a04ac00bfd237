"""Features: analytic truth for the time statistics, the envelope lines of synthetic impulse trains,
invariance to gain, and refusals of windows that cannot give the features."""
from __future__ import annotations

import math

import numpy as np
import pytest

from monitor.dsp.features import (
    FEATURE_VERSION,
    FeatureVector,
    extract_features,
    feature_names,
    time_features,
)
from simulator.errors import InputError
from simulator.geometry import lookup_bearing
from simulator.kinematics import defect_frequencies

FS = 12_000.0
SHAFT_HZ = 29.5
GEOM = lookup_bearing("6205")


def impulse_train(rate_hz: float, *, fs: float = FS, duration_s: float = 1.0, resonance_hz: float = 3000.0,
                  noise: float = 0.05, seed: int = 0, mod_hz: float | None = None) -> np.ndarray:
    """Decaying resonance excited at ``rate_hz`` (optionally amplitude-modulated at ``mod_hz``), plus noise.

    The textbook model of a localised defect (McFadden & Smith, JSV 96 (1984) 69).
    """
    rng = np.random.default_rng(seed)
    n = int(fs * duration_s)
    t = np.arange(n) / fs
    x = np.zeros(n)
    # Impulses at exact (not sample-rounded) times: rounding to samples would jitter the period in a
    # repeating pattern whose own envelope lines land on other families.
    support = int(0.004 * fs)
    for tk in np.arange(0.0, duration_s, 1.0 / rate_hz):
        a = 1.0 if mod_hz is None else 1.0 + 0.8 * np.cos(2 * np.pi * mod_hz * tk)
        i0 = int(math.ceil(tk * fs))
        seg = t[i0 : i0 + support] - tk
        x[i0 : i0 + support] += a * np.exp(-seg * 800.0) * np.sin(2 * np.pi * resonance_hz * seg)
    return x / np.std(x) + noise * rng.standard_normal(n)


def test_names_and_version_match_vector():
    x = impulse_train(100.0)
    fv = extract_features(x, FS, GEOM, SHAFT_HZ)
    assert isinstance(fv, FeatureVector)
    assert fv.names == feature_names()
    assert fv.values.shape == (len(feature_names()),)
    assert len(set(fv.names)) == len(fv.names)
    assert fv.version == FEATURE_VERSION
    assert np.all(np.isfinite(fv.values))


def test_time_features_of_a_sine():
    # A sine's statistics are known in closed form: crest √2, kurtosis 1.5, skewness 0,
    # shape factor π/(2√2), impulse factor π/2. 1e-3: a 1000-cycle integer-period record is exact to
    # rounding, except the sampled peak (a bin may miss the crest by cos(π f/fs) ≈ 1 − 3e-5).
    t = np.arange(120_000) / FS
    x = 2.0 * np.sin(2 * np.pi * 100.0 * t)
    rms, peak, crest, kurt, skew, shape, impulse = time_features(x)
    assert rms == pytest.approx(2 / math.sqrt(2), rel=1e-3)
    assert peak == pytest.approx(2.0, rel=1e-3)
    assert crest == pytest.approx(math.sqrt(2), rel=1e-3)
    assert kurt == pytest.approx(1.5, rel=1e-3)
    assert abs(skew) < 1e-3
    assert shape == pytest.approx(math.pi / (2 * math.sqrt(2)), rel=1e-3)
    assert impulse == pytest.approx(math.pi / 2, rel=1e-3)


@pytest.mark.parametrize("family", ["bpfo", "bpfi", "two_bsf"])
def test_impulse_train_lights_its_own_family(family):
    f = defect_frequencies(GEOM, SHAFT_HZ)
    rate = {"bpfo": f.bpfo, "bpfi": f.bpfi, "two_bsf": f.two_bsf}[family]
    fv = extract_features(impulse_train(rate), FS, GEOM, SHAFT_HZ)
    own = fv[f"env_{family}_h1_snr_db"]
    others = [fv[f"env_{o}_h1_snr_db"] for o in ("bpfo", "bpfi", "two_bsf") if o != family]
    # A periodic impulse train puts its envelope at its rate and harmonics: ~60 dB over the floor of this
    # nearly noiseless record. The other families read noise: the maximum of ~13 bins over a median,
    # measured at up to ~19 dB here (a tiny, smooth floor). A 30 dB gap separates the two without
    # depending on that scatter.
    assert own > 40.0
    assert own - max(others) > 30.0
    assert fv[f"env_{family}_h2_snr_db"] > 40.0


def test_inner_race_sidebands_at_shaft_speed():
    f = defect_frequencies(GEOM, SHAFT_HZ)
    with_mod = extract_features(impulse_train(f.bpfi, mod_hz=SHAFT_HZ), FS, GEOM, SHAFT_HZ)
    without = extract_features(impulse_train(f.bpfi), FS, GEOM, SHAFT_HZ)
    # Load-zone modulation at fr puts lines at BPFI ± fr; an unmodulated train has none there.
    # 10 dB is far above the few-dB scatter of a noise-floor reading.
    assert with_mod["env_bpfi_sb_shaft_snr_db"] > without["env_bpfi_sb_shaft_snr_db"] + 10.0


def test_dimensionless_features_ignore_gain():
    x = impulse_train(107.0, seed=3)
    a = extract_features(x, FS, GEOM, SHAFT_HZ)
    b = extract_features(1000.0 * x, FS, GEOM, SHAFT_HZ)
    for name in a.names:
        if name in ("rms", "peak"):
            assert b[name] == pytest.approx(1000.0 * a[name], rel=1e-9)
        else:
            # Everything else is a ratio: equal to rounding (1e-6 allows the log of tiny floors).
            assert b[name] == pytest.approx(a[name], rel=1e-6, abs=1e-6)


def test_refuses_bad_windows():
    x = impulse_train(100.0)
    with pytest.raises(InputError, match="too short"):
        extract_features(x[:2000], FS, GEOM, SHAFT_HZ)
    with pytest.raises(InputError, match="NaN"):
        extract_features(np.where(np.arange(x.size) == 5, np.nan, x), FS, GEOM, SHAFT_HZ)
    with pytest.raises(InputError, match="flat"):
        extract_features(np.ones(x.size), FS, GEOM, SHAFT_HZ)
    with pytest.raises(InputError, match="below the feature analysis rate"):
        extract_features(x, 1000.0, GEOM, SHAFT_HZ)


def test_moments_agree_with_scipy_stats():
    # time_features and the envelope kurtosis use their own central moments (scipy.stats' argument
    # handling cost ~1 ms a window); the same sums, so equal to scipy's to rounding (1e-12 relative).
    from scipy import stats

    from monitor.dsp.features import pearson_kurtosis, time_features

    rng = np.random.default_rng(3)
    for x in (rng.standard_normal(12000), rng.exponential(size=5000) ** 2, np.sin(np.arange(4000) * 0.01)):
        tf = time_features(x)
        assert tf[3] == pytest.approx(stats.kurtosis(x, fisher=False, bias=True), rel=1e-12)
        assert tf[4] == pytest.approx(stats.skew(x, bias=True), rel=1e-12, abs=1e-12)
        assert pearson_kurtosis(x) == pytest.approx(stats.kurtosis(x, fisher=False), rel=1e-12)


def test_spectral_resampling_is_band_limited_interpolation():
    # Tones below 6 kHz, periodic in the window, sampled at 51.2 kHz: the 12 kHz samples are the same
    # tones sampled at 12 kHz (exact for band-limited periodic signals, to rounding: 1e-9 of the amplitude);
    # a tone above 6 kHz is removed, not aliased.
    from scipy import fft as sfft

    from monitor.dsp.features import to_analysis_rate

    def tones(fs, n, with_high):
        t = np.arange(n) / fs
        x = 1.0 + np.sin(2 * np.pi * 1000 * t) + 0.5 * np.cos(2 * np.pi * 5000 * t + 0.3)
        return x + (0.7 * np.sin(2 * np.pi * 9000 * t) if with_high else 0.0)

    y, spec, fa = to_analysis_rate(tones(51200.0, 51200, True), 51200.0)
    assert fa == 12000.0 and y.size == 12000 and spec.shape == (6001,)
    np.testing.assert_allclose(y, tones(12000.0, 12000, False) - 1.0, atol=1e-9)
    # The caller's spectrum gives the same result bit for bit; a wrong one is refused.
    x = np.random.default_rng(4).standard_normal(51200)
    y1, s1, _ = to_analysis_rate(x, 51200.0)
    y2, s2, _ = to_analysis_rate(x, 51200.0, sfft.rfft(x - x.mean()))
    np.testing.assert_array_equal(y1, y2)
    np.testing.assert_array_equal(s1, s2)
    with pytest.raises(InputError, match="not the rfft"):
        to_analysis_rate(x, 51200.0, s1[:-1])
    # At the analysis rate the window is used as it is.
    z = np.random.default_rng(5).standard_normal(12000)
    assert to_analysis_rate(z, 12000.0)[0] is not None and np.array_equal(to_analysis_rate(z, 12000.0)[0], z)
    with pytest.raises(InputError, match="below"):
        to_analysis_rate(z, 8000.0)


def test_groups_left_out_are_nan_and_the_rest_unchanged():
    """``groups=`` computes only the groups asked for, bit-identical to the full vector there, NaN
    elsewhere; the window's own checks still run; an unknown group or name is refused."""
    from monitor.dsp.features import FEATURE_GROUPS, group_names, groups_of

    x = impulse_train(defect_frequencies(GEOM, SHAFT_HZ).bpfo)
    full = extract_features(x, FS, GEOM, SHAFT_HZ)
    assert full.groups == FEATURE_GROUPS
    assert sum(len(group_names(g)) for g in FEATURE_GROUPS) == len(feature_names())
    for groups in (("envelope",), ("time", "octave"), ("kurtogram",)):
        part = extract_features(x, FS, GEOM, SHAFT_HZ, groups=groups)
        assert part.groups == groups
        inside = np.array([groups_of([n])[0] in groups for n in feature_names()])
        assert np.array_equal(part.values[inside], full.values[inside])
        assert np.isnan(part.values[~inside]).all()
    assert groups_of(["rms", "env_bpfo_h1_snr_db"]) == ("time", "envelope")
    with pytest.raises(InputError):
        extract_features(x, FS, GEOM, SHAFT_HZ, groups=("spectrum",))
    with pytest.raises(InputError):
        extract_features(np.ones(x.size), FS, GEOM, SHAFT_HZ, groups=("envelope",))
    with pytest.raises(InputError):
        groups_of(["no_such_feature"])
