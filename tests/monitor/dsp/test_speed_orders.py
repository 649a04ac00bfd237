"""Speed tracking (tacho and tacholess) and angle-domain resampling on run-ups with analytic truth."""
import numpy as np
import pytest

from monitor.dsp.orders import angle_resample, order_spectrum
from monitor.dsp.speed import estimate_speed, shaft_angle_from_tacho, speed_from_tacho, tacho_pulse_times
from simulator.errors import InputError

FS = 12_000.0


def run_up(f0=20.0, f1=30.0, duration=4.0):
    """Shaft phase of a linear run-up f0 → f1 Hz: φ(t) = 2π(f0·t + ½·a·t²)."""
    t = np.arange(int(FS * duration)) / FS
    a = (f1 - f0) / duration
    return t, 2 * np.pi * (f0 * t + 0.5 * a * t**2), lambda tt: f0 + a * tt


def test_tacho_speed_on_run_up():
    t, phi, truth = run_up()
    tacho = ((phi / (2 * np.pi)) % 1.0 < 0.1).astype(float)  # once-per-rev square pulse, 10 % duty
    sp = speed_from_tacho(tacho, FS)
    # A square pulse's edge is known to ±½ sample, so each interval to ±1 sample: 30 Hz / 12 kHz = 0.25 %.
    assert np.max(np.abs(sp.shaft_hz / truth(sp.t_s) - 1)) < 0.0026
    assert sp.confidence.min() == 1.0


def test_tacho_negative_going_pulses_and_multiple_per_rev():
    t, phi, truth = run_up()
    tacho = 5.0 - 5.0 * ((phi * 4 / (2 * np.pi)) % 1.0 < 0.1)  # 4 pulses/rev, pulses go low
    sp = speed_from_tacho(tacho, FS, pulses_per_rev=4)
    # Four times shorter intervals: the ±1-sample bound is 4 × 0.25 %.
    assert np.max(np.abs(sp.shaft_hz / truth(sp.t_s) - 1)) < 0.0105


def test_tacho_missed_pulse_is_flagged_not_spiked():
    t, phi, truth = run_up()
    tacho = ((phi / (2 * np.pi)) % 1.0 < 0.1).astype(float)
    rev = np.floor(phi / (2 * np.pi))
    tacho[rev == 50] = 0.0  # the 50th pulse is lost
    sp = speed_from_tacho(tacho, FS)
    assert sp.confidence.min() == 0.0
    assert np.max(np.abs(sp.shaft_hz / truth(sp.t_s) - 1)) < 0.05


def test_shaft_angle_from_tacho_matches_phase():
    t, phi, _ = run_up()
    tacho = ((phi / (2 * np.pi)) % 1.0 < 0.1).astype(float)
    pulses = tacho_pulse_times(tacho, FS)
    ang = shaft_angle_from_tacho(t, pulses)
    inner = (t > pulses[1]) & (t < pulses[-2])
    ref = phi - phi[np.searchsorted(t, pulses[0])]
    # Pulse times carry ±½-sample error: at 30 Hz that is 2π·30/24000 ≈ 8 mrad of angle, plus PCHIP error.
    assert np.max(np.abs(ang[inner] - ref[inner])) < 0.03


def test_flat_tacho_is_a_clear_error():
    with pytest.raises(InputError, match="flat"):
        speed_from_tacho(np.ones(1000), FS)


def test_tacholess_run_up_within_one_percent():
    t, phi, truth = run_up()
    rng = np.random.default_rng(0)
    harmonics = [(1, 1.0), (2, 0.6), (3, 0.4), (4, 0.3), (5, 0.2)]
    x = sum(amp * np.sin(k * phi + k) for k, amp in harmonics) + rng.standard_normal(t.size)
    est = estimate_speed(x, FS, nominal_hz=25.0, tolerance=0.4)
    err = np.abs(est.shaft_hz / truth(est.t_s) - 1)
    # A 0.25 s frame averages a 2.5 Hz/s ramp over ±0.3 Hz (1 % at 30 Hz): the stated tolerance.
    assert np.median(err) < 0.005
    assert err.max() < 0.015
    assert est.confidence.mean() > 0.5


def test_tacholess_confidence_low_on_noise():
    rng = np.random.default_rng(1)
    est = estimate_speed(rng.standard_normal(int(4 * FS)), FS, nominal_hz=25.0, tolerance=0.4)
    t, phi, _ = run_up()
    x = np.sin(phi) + np.sin(2 * phi) + 0.3 * rng.standard_normal(t.size)
    good = estimate_speed(x, FS, nominal_hz=25.0, tolerance=0.4)
    assert est.confidence.mean() < good.confidence.mean() - 0.2


def test_angle_resampling_keeps_an_order_sharp_through_a_run_up():
    t, phi, truth = run_up()
    order, amp = 3.585, 1.0
    x = amp * np.sin(order * phi)
    a = angle_resample(x, FS, phi, samples_per_rev=128)
    orders, spec = order_spectrum(a)
    peak = orders[np.argmax(spec)]
    assert peak == pytest.approx(order, abs=1.0 / a.revolutions)
    # Hann scalloping loss is at most 15 % (1.42 dB) between bins.
    assert 0.85 * amp <= spec.max() <= 1.01 * amp
    # The same signal in a fixed-frequency spectrum smears over 71.7–107.6 Hz: its peak falls far lower.
    w = np.hanning(x.size)
    fixed = np.abs(np.fft.rfft(x * w)) * 2 / w.sum()
    assert fixed.max() < 0.35 * amp


def test_angle_resampling_removes_aliasing_components():
    t, phi, _ = run_up()
    # Order 70 is above the 0.4·128 = 51.2 kept orders: it must be filtered out, not folded back.
    x = np.sin(3 * phi) + np.sin(70 * phi)
    a = angle_resample(x, FS, phi, samples_per_rev=128)
    orders, spec = order_spectrum(a)
    away = (orders > 5) & (orders < 64)
    assert spec[away].max() < 0.01


def test_angle_resampling_validates():
    t, phi, _ = run_up()
    with pytest.raises(InputError):
        angle_resample(np.ones(10), FS, phi)
    with pytest.raises(InputError, match="non-decreasing"):
        angle_resample(np.sin(phi), FS, -phi)
