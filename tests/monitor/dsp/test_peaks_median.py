"""The floors of `monitor.dsp.peaks`: `_median` (every matched line) is np.median, bit for bit."""
import numpy as np

from monitor.dsp.peaks import _median


def test_median_is_numpys_bit_for_bit():
    rng = np.random.default_rng(0)
    for n in range(4, 300, 7):
        for x in (rng.normal(size=n) ** 2, rng.integers(0, 5, size=n).astype(float)):  # ties too
            assert _median(x.copy()) == float(np.median(x))
    x = np.array([1.0, np.nan, 2.0, 3.0])
    assert np.isnan(_median(x.copy())) and np.isnan(np.median(x))
