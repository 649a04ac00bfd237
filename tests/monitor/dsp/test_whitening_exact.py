"""remove_shaft_harmonics_rfft is bit-identical to its previous form (|X| of the whole spectrum, np.clip)."""
import numpy as np
import pytest

from monitor.dsp.peaks import floor_curve
from monitor.dsp.whitening import remove_shaft_harmonics_rfft


def _previous(spectrum, n, fs, shaft_hz, *, max_order=None, half_width_bins=2, floor_bins=24, threshold=3.0, floor=None):
    out = spectrum.copy()
    mag = np.abs(spectrum)
    df = fs / n
    top = (n - 1) // 2
    orders = int((0.5 * fs - (half_width_bins + 1) * df) // shaft_hz)
    if max_order is not None:
        orders = min(orders, int(max_order))
    if orders < 1:
        return out
    centres = np.rint(np.arange(1, orders + 1) * shaft_hz / df).astype(int)
    offsets = np.arange(-half_width_bins, half_width_bins + 1)
    idx = centres[:, None] + offsets[None, :]
    if floor is None:
        ring = np.concatenate([np.arange(-floor_bins, -half_width_bins), np.arange(half_width_bins + 1, floor_bins + 1)])
        level = np.median(mag[np.clip(centres[:, None] + ring[None, :], 1, top)], axis=1)
    else:
        level = np.asarray(floor)[np.clip(centres, 0, top)]
    valid = (idx >= 1) & (idx <= top)
    idx = np.clip(idx, 1, top)
    m = mag[idx]
    edit = valid & (m > threshold * level[:, None])
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(edit, level[:, None] / np.maximum(m, np.finfo(float).tiny), 1.0)
    out[idx[edit]] = spectrum[idx[edit]] * scale[edit]
    return out


def test_abs_of_an_element_does_not_depend_on_its_array():
    # What computing |X| of the bins read only relies on (numpy's complex abs has a SIMD loop and a tail).
    rng = np.random.default_rng(0)
    for scale in (1e-300, 1e-3, 1.0, 1e200):
        z = (rng.normal(size=100_003) + 1j * rng.normal(size=100_003)) * scale
        z[::7] = z[::7].real
        full = np.abs(z)
        idx = rng.integers(0, z.size, 50_000)
        assert np.array_equal(full[idx], np.abs(z[idx]))
        assert all(np.abs(z[i : i + 1])[0] == full[i] for i in idx[:500])


@pytest.mark.filterwarnings("ignore:overflow:RuntimeWarning")  # zeroed bins: level / tiny, as before
def test_matches_previous_form():
    rng = np.random.default_rng(3)
    for i in range(60):
        n = int(rng.integers(4000, 30000))
        fs = float(rng.choice([12000.0, 25600.0, 51200.0]))
        fr = float(rng.uniform(5, 120))
        t = np.arange(n) / fs
        x = rng.normal(size=n) + sum(rng.uniform(0, 5) * np.sin(2 * np.pi * k * fr * t + k) for k in range(1, 12))
        spec = np.fft.rfft(x - x.mean())
        if i % 5 == 0:
            spec[rng.integers(0, spec.size, 40)] = 0.0
        fl = floor_curve(np.abs(spec), 48)
        for kw in ({}, {"floor": fl}, {"max_order": 7, "floor": fl}, {"half_width_bins": 3, "floor_bins": 10}):
            a, b = remove_shaft_harmonics_rfft(spec, n, fs, fr, **kw), _previous(spec, n, fs, fr, **kw)
            assert a.dtype == b.dtype and np.array_equal(a, b), (i, kw)
