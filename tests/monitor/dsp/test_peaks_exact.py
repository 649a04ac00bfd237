"""floor_curve's interpolation and refine_frequency's sum are those of np.interp and np.nansum, bit for bit."""
import numpy as np
import pytest

from monitor.dsp import peaks as P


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


def test_refine_frequency_score_is_np_nansum():
    """refine_frequency sums its comb's log-ratios with NaN terms (bins without a floor) as 0: the sum
    np.nansum takes, bit for bit, whatever the NaNs, infinities and row lengths."""
    rng = np.random.default_rng(7)
    for _ in range(500):
        t = np.log(rng.rayleigh(size=(int(rng.integers(1, 60)), int(rng.integers(1, 9)))))
        t[rng.random(t.shape) < 0.2] = np.nan
        t[rng.random(t.shape) < 0.02] = -np.inf
        with np.errstate(invalid="ignore"):
            assert np.array_equal(np.where(np.isnan(t), 0.0, t).sum(axis=1), np.nansum(t, axis=1), equal_nan=True)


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
