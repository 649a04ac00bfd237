"""Spectrum scaling, Poincaré sections and the motion classification on signals of known type."""
from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from simulator.dynamics import (amplitude_spectrum, analyse, classify_motion, line_level, poincare_section,
                                zero_one_test)
from simulator.rig import simulate


def test_spectrum_reads_rms_of_a_sinusoid():
    fs, n = 1000.0, 4000
    t = np.arange(n) / fs
    f, a = amplitude_spectrum(0.3 * np.sin(2 * np.pi * 50 * t) + 2.0, fs)  # on-bin line plus an offset
    hz, level = line_level(f, a, 50.0)
    # rel 1e-6: np.hanning is the symmetric window, not the periodic one, which leaks ~1e-9 off the bin.
    assert hz == 50.0 and level == pytest.approx(0.3 / np.sqrt(2), rel=1e-6)
    assert a[0] < 1e-8 * 2.0  # the mean (2.0) is removed before windowing


def section_of(x_at_periods: np.ndarray) -> np.ndarray:
    pts = np.zeros((len(x_at_periods), 4))
    pts[:, 0] = x_at_periods
    pts[:, 2] = 0.5 * x_at_periods
    return pts


ORBIT = np.column_stack([np.cos(np.linspace(0, 200, 20000)), 0.5 * np.sin(np.linspace(0, 200, 20000))])


def test_period_n_is_the_smallest_return():
    one = classify_motion(section_of(np.full(200, 0.3)), ORBIT)
    two = classify_motion(section_of(np.tile([0.3, -0.2], 100)), ORBIT)
    three = classify_motion(section_of(np.tile([0.3, -0.2, 0.1], 70)), ORBIT)
    assert (one.label, one.period) == ("periodic", 1)
    assert (two.label, two.period) == ("periodic", 2)
    assert (three.label, three.period) == ("periodic", 3)


def test_quasi_periodic_and_chaotic_by_the_zero_one_test():
    k = np.arange(600)
    quasi = classify_motion(section_of(np.cos(2 * np.pi * k * (np.sqrt(5) - 1) / 2)), ORBIT)
    assert quasi.label == "quasi-periodic" and quasi.k < 0.2
    x = np.empty(600)
    x[0] = 0.3
    for i in range(599):  # logistic map at r = 3.97: chaotic (Gottwald & Melbourne's test case)
        x[i + 1] = 3.97 * x[i] * (1 - x[i])
    chaos = classify_motion(section_of(x), ORBIT)
    assert chaos.label == "chaotic" and chaos.k > 0.8
    assert zero_one_test(x[120:]) == pytest.approx(chaos.k)  # the first 20 % are dropped as transient
    few = classify_motion(section_of(x[:30]), ORBIT)
    assert few.label == "undetermined"


def test_section_interpolates_the_angle_wrap():
    fs = 100.0
    t = np.arange(1000) / fs
    angle = (2 * np.pi * 1.3 * t) % (2 * np.pi)  # 1.3 turns per second
    sim = SimpleNamespace(cage_angle=angle, shaft_angle=angle, displacement_m=np.column_stack([t, -t]),
                          velocity_ms=np.column_stack([np.ones_like(t), -np.ones_like(t)]))
    pts = poincare_section(sim)
    # Crossings at t = k / 1.3: x = t is linear, so interpolation is exact.
    assert np.allclose(pts[:, 0], np.arange(1, len(pts) + 1) / 1.3, atol=1e-9)
    assert np.allclose(pts[:, 3], -1.0)


def test_analyse_a_rig_run_finds_the_outer_race_line():
    sim = simulate(None, (), rpm=5000, duration_s=0.5, fs=10240)
    rep = analyse(sim)
    # The healthy bearing's dominant low-frequency line in y is the varying compliance (Table 5: VC).
    assert rep.dominant_low[1]["hz"] == pytest.approx(rep.lines["VC"]["hz"], abs=2.0)
    assert rep.section.shape[1] == 4 and len(rep.section) >= 15
