"""The cheaper form of `check_signal` gives what the elementwise test gives, exactly."""
from __future__ import annotations

import numpy as np
import pytest

from monitor.dsp.quality import check_signal


@pytest.mark.parametrize("dtype", [np.float64, np.float32, np.float16])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("where", [0, 517, -1])
def test_check_signal_finds_every_nonfinite_sample(dtype, bad, where):
    x = np.random.default_rng(3).normal(size=1000).astype(dtype)
    assert check_signal(x).ok
    x[where] = bad
    c = check_signal(x)
    assert (c.problem, c.reason) == ("nonfinite", "1 of 1000 samples are NaN or inf")
    x[[3, 4]] = [np.nan, -np.inf]
    assert check_signal(x).reason == ("3" if where not in (3, 4) else "2") + " of 1000 samples are NaN or inf"


def test_check_signal_other_dtypes_as_before():
    x = np.random.default_rng(4).integers(-2000, 2000, 5000)
    c = check_signal(x)
    assert c.ok and c.stuck_fraction == np.count_nonzero(x[1:] == x[:-1]) / 4999
    assert check_signal(np.full(100, 7, dtype=np.int16)).problem == "flat"
    with pytest.raises(TypeError):  # np.isfinite refuses object arrays, as it did before
        check_signal(np.array([1.0, 2.0, 3.0], dtype=object))
