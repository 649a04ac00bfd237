"""The fast kurtogram's speed-ups change no result beyond float64 summation order: the one-pass spectral
kurtosis kernel against the numpy form, and zero rows padding a batch to pocketfft's SIMD width."""
import numpy as np
import pytest
from scipy import fft as sfft

from monitor.dsp import kurtogram as kg


@pytest.mark.parametrize("rows,length", [(1, 800), (3, 539), (8, 100)])
def test_one_pass_spectral_kurtosis_equals_the_numpy_form(rows, length):
    rng = np.random.default_rng(rows)
    c = (rng.normal(size=(rows + 1, length)) + 1j * rng.standard_t(3, size=(rows + 1, length))).astype(np.complex64)
    want = kg._spectral_kurtosis_numpy(c, rows)
    got = kg._spectral_kurtosis(c, rows)
    assert got.shape == (rows,)
    # Same float32 |c|², float64 moments summed sequentially instead of pairwise: ~1e-13 relative; 1e-10
    # leaves room for longer rows, and is far below what decides a band (SK differences of ~1e-2).
    np.testing.assert_allclose(got, want, rtol=1e-10)


def test_zero_rows_leave_each_row_of_the_batched_transform_unchanged():
    rng = np.random.default_rng(0)
    for rows, m in [(2, 8533), (3, 6400), (7, 3200), (23, 1066)]:
        a = (rng.normal(size=(rows, m)) + 1j * rng.normal(size=(rows, m))).astype(np.complex64)
        n = sfft.next_fast_len(m)
        padded = np.zeros((-(-rows // kg._SIMD_ROWS) * kg._SIMD_ROWS, n), dtype=np.complex64)
        padded[:rows, :m] = a
        assert np.array_equal(sfft.ifft(padded, axis=1, overwrite_x=True)[:rows], sfft.ifft(a, n=n, axis=1))


def test_kurtogram_of_an_impulsive_band_is_unchanged_by_the_kernels(monkeypatch):
    """The whole kurtogram with the kernels and with the plain numpy path: the same band, SK to 1e-10."""
    from monitor.benchmarks.diagnosis import FS, window

    x = window()
    X = sfft.rfft(x - x.mean())
    fast = kg.kurtogram_from_rfft(X, x.size, FS, max_level=6, min_bandwidth_hz=480.0, min_low_hz=640.0)
    monkeypatch.setattr(kg._SK_KERNEL, "value", False)
    monkeypatch.setattr(kg, "_SIMD_ROWS", 0)
    plain = kg.kurtogram_from_rfft(X, x.size, FS, max_level=6, min_bandwidth_hz=480.0, min_low_hz=640.0)
    assert (fast.level, fast.band_index, fast.band_hz) == (plain.level, plain.band_index, plain.band_hz)
    for a, b in zip(fast.sk, plain.sk):
        np.testing.assert_allclose(a, b, rtol=1e-10)
