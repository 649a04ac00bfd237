"""Speed profiles of the virtual rig: the rig follows them exactly, and the tacho marks sit at known angles."""
from __future__ import annotations

import math

import numpy as np
import pytest

from simulator.errors import InputError
from simulator.speed_profiles import SpeedProfile, fluctuation, ramp, run_profile, tacho_signal


def test_profile_angle_is_the_exact_integral():
    p = SpeedProfile(np.array([0.0, 1.0, 3.0]), np.array([600.0, 1200.0, 1200.0]))
    # 0–1 s: 10 → 20 Hz, 15 rev; 1–3 s: 20 Hz, 40 rev; beyond: held at 20 Hz.
    assert p.angle(np.array([1.0, 3.0, 4.0])) / (2 * math.pi) == pytest.approx([15.0, 55.0, 75.0], rel=1e-12)
    assert p.shaft_hz(0.5) == pytest.approx(15.0)


@pytest.mark.parametrize("profile", [ramp(1000.0, 5000.0, 0.5), fluctuation(3000.0, 0.1, 0.2, 0.5)])
def test_rig_follows_the_profile(profile):
    run = run_profile(profile, 0.5, fs=25600.0, sensor=False)
    t = run.t
    truth = profile.angle(t + 1.0 / run.fs) - profile.angle(np.array([1.0 / run.fs]))
    # The rig integrates ω(t) = ω0 + α·t exactly per step (a linear ramp per block): only rounding remains.
    assert np.max(np.abs(run.shaft_angle_rad - truth)) < 1e-9
    assert run.shaft_hz[-1] == pytest.approx(profile.shaft_hz(0.5), rel=1e-3)
    assert run.accel_ms2.shape == (12800, 2) and np.all(np.isfinite(run.accel_ms2))


def test_tacho_pulses_at_known_angles():
    angle = np.linspace(0.0, 10 * 2 * math.pi, 100_001)
    v = tacho_signal(angle, pulses_per_rev=2, rise_rad=0.1, high=5.0)
    rising = np.flatnonzero((v[1:] >= 2.5) & (v[:-1] < 2.5))
    # 2 pulses per revolution for 10 revolutions (the one at angle 0 starts high-going from 0 V).
    assert rising.size == 20
    # Mid-level crossing at 2πk/ppr + rise/2.
    marks = angle[rising + 1]
    expected = np.arange(20) * math.pi + 0.05
    assert np.max(np.abs(marks - expected)) < 2 * (angle[1] - angle[0])
    assert v.max() == pytest.approx(5.0) and v.min() == 0.0
    with pytest.raises(InputError):
        tacho_signal(angle, rise_rad=1.0, duty=0.1)
    with pytest.raises(InputError):
        SpeedProfile(np.array([0.0, 0.0]), np.array([1000.0, 1000.0]))
