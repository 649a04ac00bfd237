"""remove_shaft_harmonics_rfft against its docstring, bin by bin, bit for bit.

The function takes |X| of the bins it reads only (not of the whole spectrum); the reference below reads
|X| of the whole spectrum, as the docstring states the rule, so the two agree only if |X| of an element
does not depend on the array it sits in (numpy's complex abs has a SIMD loop and a scalar tail)."""
import numpy as np
import pytest

from monitor.dsp.peaks import floor_curve
from monitor.dsp.whitening import remove_shaft_harmonics_rfft


def _edited_by_the_rule(spectrum, n, fs, shaft_hz, *, half_width_bins=2, floor_bins=24, threshold=3.0, floor=None):
    """The docstring's rule, one harmonic and one bin at a time: at each harmonic h·fr below Nyquist (less
    the half width and a bin), the bins within ``half_width_bins`` of its nearest bin that stand more than
    ``threshold`` times above the local level (the median |X| of the ``floor_bins`` bins either side beyond
    the half width, repeating the first/last non-DC bin past the ends; or ``floor`` at the harmonic's bin)
    are brought down to that level, phase kept. Returns the edited copy and the number of bins edited."""
    mag = np.abs(spectrum)
    out = spectrum.copy()
    df, top = fs / n, (n - 1) // 2
    edited = 0
    h = 1
    while h * shaft_hz <= 0.5 * fs - (half_width_bins + 1) * df:
        c = round(h * shaft_hz / df)
        if floor is None:
            ring = [min(max(c + o, 1), top) for o in range(-floor_bins, floor_bins + 1) if abs(o) > half_width_bins]
            level = np.median(mag[ring])
        else:
            level = floor[min(c, top)]
        for k in range(c - half_width_bins, c + half_width_bins + 1):
            if 1 <= k <= top and mag[k] > threshold * level:
                out[k] = spectrum[k] * (level / mag[k])
                edited += 1
        h += 1
    return out, edited


@pytest.mark.parametrize("scale", [1e-300, 1e-3, 1.0, 1e200])
def test_shaft_lines_edited_as_the_docstring_says(scale):
    rng = np.random.default_rng(int(np.log10(scale)) + 400)
    fs = 12_000.0
    for _ in range(40):
        n = int(rng.integers(3000, 24_001))  # odd and even lengths: the top bin is or is not Nyquist
        df = fs / n
        shaft_hz = df * rng.uniform(7.0, 60.0)  # harmonic windows (±2 bins) apart, rings overlapping them
        spectrum = rng.normal(size=n // 2 + 1) + 1j * rng.normal(size=n // 2 + 1)
        spectrum[::7] = spectrum[::7].real  # real-valued bins: another branch of the complex abs
        for h in range(1, int(fs / 2 / shaft_hz) + 1):  # shaft lines 10-100x the noise, smeared over 2 bins
            k = round(h * shaft_hz / df)
            spectrum[k - 1:k + 1] *= rng.uniform(10.0, 100.0)
        spectrum *= scale
        for floor in (None, floor_curve(np.abs(spectrum), 48)):  # the diagnosis passes the floor curve
            want, edited = _edited_by_the_rule(spectrum, n, fs, shaft_hz, floor=floor)
            got = remove_shaft_harmonics_rfft(spectrum, n, fs, shaft_hz, floor=floor)
            assert edited > 0 and np.array_equal(got, want), (n, shaft_hz, floor is None)
