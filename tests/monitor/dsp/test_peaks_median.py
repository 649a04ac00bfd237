"""The floors of `monitor.dsp.peaks`: `_median` (every matched line) is np.median and `_interp_blocks`
(`floor_curve`) is np.interp, bit for bit."""
import numpy as np

from monitor.dsp.peaks import _median


def test_median_is_numpys_bit_for_bit():
    rng = np.random.default_rng(0)
    for n in range(4, 300, 7):
        for x in (rng.normal(size=n) ** 2, rng.integers(0, 5, size=n).astype(float)):  # ties too
            assert _median(x.copy()) == float(np.median(x))
    x = np.array([1.0, np.nan, 2.0, 3.0])
    assert np.isnan(_median(x.copy())) and np.isnan(np.median(x))


def test_block_floor_interpolation_is_numpys_bit_for_bit():
    from monitor.dsp.peaks import _interp_blocks

    rng = np.random.default_rng(1)
    for size, b in [(25601, 48), (1480, 80), (12801, 48), (200, 7), (97, 48)]:
        nb = size // b
        for med in (np.abs(rng.normal(size=nb)) + 1e-3, np.repeat(rng.normal(size=(nb + 1) // 2), 2)[:nb]):
            centres = (np.arange(nb) + 0.5) * b - 0.5
            want = np.interp(np.arange(size, dtype=float), centres, med)
            assert np.array_equal(_interp_blocks(med, size, b), want)
            assert np.array_equal(_interp_blocks(med, size, b), want)  # from the cache
