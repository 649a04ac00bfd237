"""floor_curve's interpolation is np.interp's, bit for bit; refine_frequency's comb score skips harmonics
without a floor, as np.nansum would."""
import numpy as np
import pytest

from monitor.dsp import peaks as P
from monitor.dsp.peaks import refine_frequency


def _same(a, b):
    return a.shape == b.shape and np.array_equal(a, b, equal_nan=True) and np.array_equal(np.signbit(a), np.signbit(b))


@pytest.mark.parametrize("kind", ["rayleigh", "signed", "nan", "inf", "ties"])
def test_floor_curve_interpolates_as_np_interp(kind):
    """floor_curve's own interpolation between its uniform block centres c_j = j·b + (b − 1)/2 gives what
    np.interp gives for those centres, bit for bit (NaN/inf medians go through np.interp itself)."""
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
        bb = max(4, b)
        nb = n // bb
        if nb < 2:
            assert _same(P.floor_curve(a, b), np.full(n, float(np.median(a))))
            continue
        srt = np.sort(a[: nb * bb].reshape(nb, bb), axis=1)  # the block medians, as np.median takes them
        med = 0.5 * (srt[:, (bb - 1) // 2] + srt[:, bb // 2])
        want = np.interp(np.arange(n, dtype=float), (np.arange(nb) + 0.5) * bb - 0.5, med)
        assert _same(P.floor_curve(a, b), want), (n, b)


def test_refine_frequency_counts_a_harmonic_without_a_floor_as_nothing():
    """refine_frequency scores a comb by the sum over its harmonics of log(amplitude / floor); a harmonic
    without a floor (NaN, zero or negative there) adds 0, as np.nansum would, and still counts in the mean
    SNR's denominator. On an exact comb (lines A_h on a unit background and a unit floor) the comb that
    hits every line is the best, so the mean SNR is the product of the A_h that have a floor, to the power
    1/hmax, and the speed found lies within the comb's tolerance of the true one."""
    step, f0, true_hz = 0.1, 29.5, 29.5 * 1.012
    f = np.arange(0.0, 400.0, step)
    amplitude = np.ones(f.size)
    heights = {1: 30.0, 2: 20.0, 3: 15.0, 4: 12.0, 5: 10.0, 6: 8.0, 7: 7.0, 8: 6.0}  # hmax 8 below 0.9·400 Hz
    for h, a in heights.items():
        amplitude[round(h * true_hz / step)] = a
    floor = np.ones(f.size)
    floor[round(3 * f0 / step)] = np.nan  # the floor is read at the nominal harmonics h·f0
    floor[round(5 * f0 / step)] = 0.0
    floor[round(7 * f0 / step)] = -1.0
    with_floor = [a for h, a in heights.items() if h not in (3, 5, 7)]
    want_snr = float(np.prod(with_floor)) ** (1 / 8)
    refined, snr = refine_frequency(f, amplitude, f0, tolerance=0.02, harmonics=8, floor=floor)
    assert snr == pytest.approx(want_snr, rel=1e-12)  # exp of a sum of logs: rounding only
    # every line within the ±1 bin the comb reads around its (rounded) position, at the 8th harmonic the
    # tightest: 8·refined within 1 + ½ + ½ (the line's own rounding to a bin) steps of 8·true
    assert abs(refined - true_hz) <= 2 * step / 8
    # the same comb under a higher bar: the given speed stands, with the mean SNR it reached
    assert refine_frequency(f, amplitude, f0, tolerance=0.02, harmonics=8, floor=floor, min_snr=want_snr * 1.01) \
        == (f0, pytest.approx(want_snr, rel=1e-12))


def test_odd_blocks_take_the_median_itself_at_their_centres():
    """With odd blocks the centre c_j is a sample, where np.interp returns med[j] itself rather than
    slope·0 + med[j]: they differ when the slope overflows (medians of opposite sign near the float
    limit: inf·0 is NaN)."""
    med = np.array([1.5e308, -1.5e308, 1.5e308, 2.0, -1.0e308])
    for b in (5, 7, 48, 49):
        size = med.size * b + b // 3
        want = np.interp(np.arange(size, dtype=float), (np.arange(med.size) + 0.5) * b - 0.5, med)
        with np.errstate(over="ignore", invalid="ignore"):
            got = P._interp_block_centres(med, b, size)
        assert _same(got, want), b
