"""Regression: for an odd record length the kurtogram's top band ended half a bin above Nyquist, and the
envelope stage then refused it (seen on order-tracked records, whose length is whatever the angle gives)."""
import numpy as np

from monitor.dsp.kurtogram import fast_kurtogram


def test_top_band_never_exceeds_nyquist_for_odd_lengths():
    fs = 12_000.0
    for n in (24_001, 24_000, 4_097):
        kg = fast_kurtogram(np.random.default_rng(n).standard_normal(n), fs, max_level=0)
        assert kg.band_hz[1] <= fs / 2
