"""Peak matching with slip, the speed comb, and the sensor checks."""
import numpy as np
import pytest

from monitor.dsp.peaks import floor_curve, match_family, refine_frequency
from monitor.dsp.quality import check_signal


def comb_spectrum(f0, harmonics, slip=0.0, step=0.05, f_top=1000.0, sideband=None, seed=0):
    rng = np.random.default_rng(seed)
    f = np.arange(0, f_top, step)
    a = rng.rayleigh(1.0, f.size)  # envelope noise: Rayleigh amplitudes, median 1.177
    for h in range(1, harmonics + 1):
        fh = h * f0 * (1 + slip)
        a[int(round(fh / step))] += 30.0 / h
        if sideband:
            for s in (-1, 1):
                a[int(round((fh + s * sideband) / step))] += 20.0 / h
    return f, a


def test_family_found_with_slip_and_sidebands():
    f, a = comb_spectrum(160.0, 3, slip=0.015, sideband=29.5)
    m = match_family(f, a, "bpfi", 160.0, harmonics=3, tolerance=0.03, sideband_hz=29.5, resolution_hz=0.1)
    assert m.slip == pytest.approx(0.015, abs=0.001)
    assert [ln.name for ln in m.harmonics] == ["bpfi*1", "bpfi*2", "bpfi*3"]
    # The weakest line is a 3rd-harmonic sideband, 20/3 = 6.7 on top of noise over a floor of ~1.2: > 5.
    assert all(ln.snr > 4 for ln in m.lines)
    assert len(m.sidebands) == 6


def test_slip_outside_tolerance_is_not_matched():
    f, a = comb_spectrum(160.0, 3, slip=0.06)
    m = match_family(f, a, "bpfi", 160.0, tolerance=0.03, resolution_hz=0.1)
    # The search stops at ±3 %: only noise there (a Rayleigh bin over its median rarely exceeds 4×).
    assert m.harmonics[0].snr < 4.0


def test_floor_curve_is_robust_to_lines():
    f, a = comb_spectrum(50.0, 15)
    fl = floor_curve(a, 80)
    # Rayleigh(1) median = sqrt(2 ln 2) = 1.177; block medians of 80 bins scatter by ~±15 %.
    assert np.median(fl) == pytest.approx(1.177, rel=0.15)


def test_refine_frequency_recovers_a_speed_offset():
    f, a = comb_spectrum(29.5 * 1.012, 8, step=0.1, f_top=400.0)
    fr, snr = refine_frequency(f, a, 29.5, tolerance=0.02, harmonics=8)
    assert fr == pytest.approx(29.5 * 1.012, abs=0.03)  # half a grid step at the 8th harmonic: 0.05/8·... < 0.03
    assert snr > 4
    f2, a2 = comb_spectrum(29.5, 0, step=0.1, f_top=400.0)  # no comb at all: the given speed stands
    assert refine_frequency(f2, a2, 29.5)[0] == 29.5


def test_sensor_checks():
    rng = np.random.default_rng(0)
    x = rng.standard_normal(20000)
    assert check_signal(x).ok
    tone = np.sin(2 * np.pi * np.arange(12000) / 120.0)  # exact period of 120 samples: peaks repeat, not clipped
    assert check_signal(tone).ok
    assert check_signal(np.zeros(1000)).problem == "flat"
    stuck = x.copy()
    stuck[5000:] = stuck[5000]
    assert check_signal(stuck).problem == "flat"
    clipped = np.clip(x, -1.5, 1.5)  # ~13 % of Gaussian samples beyond ±1.5σ
    c = check_signal(clipped)
    assert c.problem == "clipped" and "rail" in c.reason
    bad = x.copy()
    bad[3] = np.nan
    assert check_signal(bad).problem == "nonfinite"
