"""ISO 20816-3 zones at their edges, and velocity from acceleration against the analytic integral."""
import math

import numpy as np
import pytest

from monitor.dsp.severity import ZONE_BOUNDARIES_MM_S, iso20816_zone, measurement_band, velocity_rms
from simulator.errors import InputError


@pytest.mark.parametrize("key", sorted(ZONE_BOUNDARIES_MM_S))
def test_zone_edges(key):
    group, support = key
    ab, bc, cd = ZONE_BOUNDARIES_MM_S[key]
    assert iso20816_zone(0.0, group, support).zone == "A"
    for edge, below, at in [(ab, "A", "B"), (bc, "B", "C"), (cd, "C", "D")]:
        assert iso20816_zone(math.nextafter(edge, 0), group, support).zone == below
        assert iso20816_zone(edge, group, support).zone == at  # a boundary value belongs to the zone above
    assert iso20816_zone(1e3, group, support).zone == "D"


def test_published_values():
    # ISO 20816-3 Table A.2, group 2 rigid: 1.4 / 2.8 / 4.5 mm/s; Table A.1, group 1 flexible: 3.5 / 7.1 / 11.
    assert ZONE_BOUNDARIES_MM_S[("group2", "rigid")] == (1.4, 2.8, 4.5)
    assert ZONE_BOUNDARIES_MM_S[("group1", "flexible")] == (3.5, 7.1, 11.0)


def test_bad_zone_input():
    with pytest.raises(InputError):
        iso20816_zone(-1.0)
    with pytest.raises(InputError):
        iso20816_zone(1.0, "group9", "rigid")


def test_velocity_rms_of_a_tone():
    fs, f, a = 10_000.0, 100.0, 5.0  # 5 m/s² peak at 100 Hz
    t = np.arange(int(fs * 2)) / fs
    v = velocity_rms(a * np.sin(2 * np.pi * f * t), fs)
    expect = a / (2 * np.pi * f) / math.sqrt(2) * 1e3  # mm/s r.m.s.
    assert v == pytest.approx(expect, rel=1e-6)  # an integer number of periods: exact up to rounding


def test_velocity_band_excludes_out_of_band_lines():
    fs = 10_000.0
    t = np.arange(int(fs * 2)) / fs
    x = np.sin(2 * np.pi * 3.0 * t) + np.sin(2 * np.pi * 3000.0 * t)  # both outside 10–1000 Hz
    assert velocity_rms(x, fs) < 1e-9
    assert measurement_band(5.0) == (2.0, 1000.0) and measurement_band(25.0) == (10.0, 1000.0)
    with pytest.raises(InputError, match="Nyquist"):
        velocity_rms(x, 1000.0)


def test_velocity_band_edges_and_the_nyquist_bin():
    # Tones exactly on the band edges count (lo <= f <= hi); a band up to Nyquist on an even-length
    # record counts the Nyquist bin once (Parseval's one-sided sum).
    fs = 2000.0
    t = np.arange(2000) / fs
    edge = velocity_rms(np.sin(2 * np.pi * 10.0 * t), fs, band_hz=(10.0, 1000.0))
    assert edge == pytest.approx(1 / (2 * np.pi * 10.0) / math.sqrt(2) * 1e3, rel=1e-9)
    nyq = np.cos(np.pi * np.arange(2000))  # +1, -1, ...: the Nyquist tone, r.m.s. 1
    assert velocity_rms(nyq, fs, band_hz=(10.0, 1000.0)) == pytest.approx(1 / (2 * np.pi * 1000.0) * 1e3, rel=1e-9)
