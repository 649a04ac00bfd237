"""floor_curve and refine_frequency are bit-identical to their previous numpy forms."""
import math

import numpy as np
import pytest

from monitor.dsp import peaks as P


def _floor_curve_interp(amplitude, block_bins):
    """floor_curve as it was: block medians through np.interp."""
    a = np.asarray(amplitude, dtype=float)
    b = max(4, int(block_bins))
    nb = a.size // b
    if nb < 2:
        return np.full(a.size, float(np.median(a)))
    srt = np.sort(a[: nb * b].reshape(nb, b), axis=1)
    med = 0.5 * (srt[:, (b - 1) // 2] + srt[:, b // 2])
    return np.interp(np.arange(a.size, dtype=float), (np.arange(nb) + 0.5) * b - 0.5, med)


def _same(a, b):
    return a.shape == b.shape and np.array_equal(a, b, equal_nan=True) and np.array_equal(np.signbit(a), np.signbit(b))


@pytest.mark.parametrize("kind", ["rayleigh", "signed", "nan", "inf", "ties"])
def test_floor_curve_matches_np_interp(kind):
    rng = np.random.default_rng(sum(map(ord, kind)))
    for _ in range(300):
        n = int(rng.integers(1, 15000))
        b = int(rng.integers(1, 130))  # odd and even blocks, and b < 4 (raised to 4)
        a = rng.rayleigh(size=n) * 10.0 ** rng.uniform(-300, 300)
        if kind == "signed":
            a = rng.normal(size=n) * 10.0 ** rng.uniform(-300, 307)
        elif kind == "nan":
            a[rng.integers(0, n, 3)] = np.nan
        elif kind == "inf":
            a[rng.integers(0, n, max(1, n // 3))] = np.inf
        elif kind == "ties":
            a = np.round(a / a.max() * 3)
        assert _same(P.floor_curve(a, b), _floor_curve_interp(a, b)), (n, b)


def _refine_previous(freqs_hz, amplitude, f0_hz, *, tolerance=0.02, harmonics=8, min_snr=4.0, floor=None):
    """refine_frequency as it was (np.clip, np.nansum)."""
    step = float(freqs_hz[1] - freqs_hz[0])
    hmax = int(min(harmonics, (freqs_hz[-1] * 0.9) // (f0_hz * (1 + tolerance))))
    h = np.arange(1, hmax + 1, dtype=float)
    n_grid = int(2 * math.ceil(tolerance * f0_hz * hmax / (0.5 * step))) + 1
    scales = np.linspace(1.0 - tolerance, 1.0 + tolerance, n_grid)
    if floor is None:
        floors = np.array([P.local_floor(freqs_hz, amplitude, k * f0_hz, max(20 * step, 0.3 * f0_hz),
                                         tolerance * k * f0_hz + 2 * step) for k in h])
    else:
        floors = floor[np.clip(np.rint(h * f0_hz / step).astype(int), 0, floor.size - 1)]
    floors = np.where(np.isfinite(floors) & (floors > 0), floors, np.nan)
    pos = np.clip(np.rint(np.outer(scales, h) * f0_hz / step).astype(int), 0, amplitude.size - 1)
    a = np.asarray(amplitude)
    amp3 = np.maximum(np.maximum(a[pos], a.take(pos - 1, mode="wrap")), a.take(pos + 1, mode="wrap"))
    with np.errstate(divide="ignore", invalid="ignore"):
        score = np.nansum(np.log(np.maximum(amp3 / floors[None, :], 1e-12)), axis=1)
    top = np.flatnonzero(score >= score.max() - 1e-9)
    best = int(top[top.size // 2])
    mean_snr = float(np.exp(score[best] / hmax))
    if not mean_snr >= min_snr:
        return float(f0_hz), mean_snr
    return float(scales[best] * f0_hz), mean_snr


def test_refine_frequency_matches_previous_form():
    rng = np.random.default_rng(7)
    for i in range(200):
        n = int(rng.integers(2000, 20000))
        fs = float(rng.choice([12000.0, 25600.0, 51200.0]))
        f = np.arange(n // 2 + 1) * fs / n
        f0 = float(rng.uniform(10, 100))
        amp = rng.rayleigh(size=f.size)
        for k in range(1, 9):  # a comb, slightly off the given speed
            j = int(round(k * f0 * 1.004 / (fs / n)))
            if j < amp.size:
                amp[j] += rng.uniform(0, 30)
        if i % 4 == 0:
            amp[rng.integers(0, amp.size, 50)] = 0.0  # zero floors → NaN terms
        fl = P.floor_curve(amp, 48) if i % 2 else None
        if i % 8 == 1:
            fl = fl.copy(); fl[::7] = 0.0
        assert P.refine_frequency(f, amp, f0, floor=fl) == _refine_previous(f, amp, f0, floor=fl)
