"""Squared envelope spectrum (SES) with a calibrated amplitude, computed in the frequency domain.

The complex envelope of a band is taken straight from the record's FFT: the bins of the band, shifted
to baseband and zero-padded, inverse-transformed at a decimated rate (Randall & Antoni, "Rolling element
bearing diagnostics—A tutorial", MSSP 25 (2011) 485, §3.2: the analytic signal by one-sided spectrum;
Ho & Randall, MSSP 14 (2000) 763 for the *squared* envelope). This is a band-pass with a brick-wall
(rectangular) response and a Hilbert transform in one step, and costs one short inverse FFT instead of a
filter pass over the full-rate signal.

Amplitude convention (tested): the SES is the one-sided *peak* amplitude spectrum of the squared envelope
``e(t) = |x_a(t)|²`` (units of x squared), Hann-windowed with coherent-gain correction and zero-padded ×2
so a line between bins loses at most ~4 % (Harris 1978: Hann scalloping at a quarter bin). For the
amplitude-modulated tone ``x = A·(1 + m·cos 2π fm t)·cos 2π fc t`` (band containing fc ± fm):

    e = A²(1 + m²/2) + 2·m·A²·cos 2π fm t + (m²A²/2)·cos 4π fm t

so the SES reads ``2·m·A²`` at fm and ``m²A²/2`` at 2·fm, and ``dc = A²(1 + m²/2)`` — the same at any
record length or sample rate. ``amplitude / dc`` is a gain-free modulation index (used as severity).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import fft as sfft

from simulator.errors import InputError


@dataclass(frozen=True)
class EnvelopeSpectrum:
    """A squared envelope spectrum.

    Attributes
    ----------
    freqs_hz : ndarray, shape (k,)
        Frequency grid, spacing ``resolution_hz / 2`` (zero-padded ×2), from 0 to at least ``f_max``.
    amplitude : ndarray, shape (k,)
        One-sided peak amplitude of the squared envelope, units of x² (module docstring).
    dc : float
        Mean of the squared envelope (units of x²): the band's mean power ×2 for a real band signal.
    band_hz : tuple of float
        The demodulated band (low, high) in Hz, as realised on the FFT grid.
    resolution_hz : float
        fs / n of the record: the true frequency resolution (before zero padding).
    """

    freqs_hz: np.ndarray
    amplitude: np.ndarray
    dc: float
    band_hz: tuple[float, float]
    resolution_hz: float

    @property
    def bin_hz(self) -> float:
        """Spacing of the frequency grid in Hz."""
        return float(self.freqs_hz[1] - self.freqs_hz[0])


#: Bins of margin between f_max and the lowest folded component of the squared envelope (see ses_from_rfft).
_FOLD_GUARD = 64


def band_bins(n: int, fs: float, low_hz: float | None, high_hz: float | None) -> tuple[int, int]:
    """Half-open range [i0, i1) of rfft bins of an n-sample record inside the band (DC and Nyquist excluded)."""
    df = fs / n
    top = (n - 1) // 2  # highest bin below Nyquist
    i0 = 1 if low_hz is None else max(1, math.ceil(low_hz / df - 1e-9))
    i1 = top + 1 if high_hz is None else min(top + 1, math.floor(high_hz / df + 1e-9) + 1)
    if i1 - i0 < 2:
        raise InputError(
            f"band {low_hz}..{high_hz} Hz holds fewer than 2 frequency bins of a {n}-sample record at {fs:g} Hz"
        )
    return i0, i1


def ses_from_rfft(
    spectrum: np.ndarray, n: int, fs: float, band_hz: tuple[float, float] | None = None,
    *, f_max_hz: float | None = None,
) -> EnvelopeSpectrum:
    """Squared envelope spectrum of a band, from the rfft of the record (see `squared_envelope_spectrum`).

    Parameters
    ----------
    spectrum : ndarray, shape (n//2 + 1,), complex
        ``scipy.fft.rfft(x)`` of the n-sample record (not modified).
    n : int
        Record length in samples.
    fs : float
        Sample rate in Hz.
    band_hz : (low, high) or None
        Band to demodulate in Hz; None is the whole band (DC and Nyquist excluded). A band reaching
        Nyquist raises `InputError`.
    f_max_hz : float, optional
        Highest envelope frequency wanted; default the band width. The grid is cut above it.
    """
    if band_hz is not None:
        low, high = band_hz
        if not (0 <= low < high):
            raise InputError(f"band {low}..{high} Hz: need 0 <= low < high")
        # A brick-wall band may end at Nyquist (its last bin below it is used); beyond it nothing exists.
        if high > fs / 2:
            raise InputError(f"band {low:g}..{high:g} Hz lies above the Nyquist frequency {fs / 2:g} Hz")
        i0, i1 = band_bins(n, fs, low, high)
    else:
        i0, i1 = band_bins(n, fs, None, None)
    df = fs / n
    m = i1 - i0
    f_max = m * df if f_max_hz is None else float(f_max_hz)
    k_max = int(math.ceil(f_max / df))
    # |c|² has content up to the band width m·df. Sampled at L·df, content at f folds to L·df − f, so
    # L ≥ m + k_max keeps every fold above f_max, where the grid is cut; _FOLD_GUARD bins more keep the
    # Hann window's sidelobes of the folds (−31 dB, then −18 dB/octave) out of the kept bins: against
    # L = 2m (no fold at all) the kept amplitudes move by < 1e-7 of their maximum (tested: rig windows
    # and white noise, 12 to 51.2 kHz; the features of 85 CWRU windows by < 4e-7 relative, no verdict
    # changed), and L = 2m costs ~30 % more (0.33 → 0.25 ms for a 6.4 kHz band at 25.6 kHz).
    # L ≥ 2·k_max + 2 so the half-bin grid reaches f_max. 5-smooth L: the padded real FFT of 2L is the
    # largest transform here, and pocketfft's 7- and 11-factor lengths cost up to 1.5× as much.
    length = sfft.next_fast_len(max(min(2 * m, m + k_max + _FOLD_GUARD), 2 * k_max + 2), real=True)
    # In place where the numbers allow it (the same operations in the same order as the plain
    # expressions): a wide band makes these arrays ~1 MB, and two analyses at once on this machine's two
    # cores slow each other through memory traffic more than through arithmetic.
    c = sfft.ifft(spectrum[i0:i1], length)
    c *= 2.0 * length / n
    padded = np.zeros(2 * length)  # the squared envelope, zero-padded ×2 (half-bin grid)
    e = padded[:length]
    np.multiply(c.real, c.real, out=e)
    e += c.imag * c.imag
    dc = float(e.mean())
    w, w_sum = _hann(length)
    e -= dc
    e *= w
    spec = sfft.rfft(padded)
    # Only the bins up to f_max are kept: magnitudes and frequencies of those alone (elementwise, the same
    # numbers as computing all and cutting).
    keep = int(min(spec.size, math.floor(f_max / (df / 2.0)) + 2))
    amp = np.abs(spec[:keep]) * (2.0 / w_sum)
    freqs = np.arange(keep) * (df / 2.0)
    return EnvelopeSpectrum(freqs, amp, dc, (i0 * df, (i1 - 1) * df), df)


def squared_envelope_spectrum(
    x: np.ndarray, fs: float, band_hz: tuple[float, float] | None = None, *, f_max_hz: float | None = None
) -> EnvelopeSpectrum:
    """Calibrated squared envelope spectrum of ``x`` demodulated in ``band_hz``.

    Parameters
    ----------
    x : ndarray, shape (n,)
        Real samples, any units (not modified).
    fs : float
        Sample rate in Hz.
    band_hz : (low, high) or None
        Demodulation band in Hz (brick-wall); None demodulates the whole band.
    f_max_hz : float, optional
        Highest envelope frequency of the returned grid (default: the band width).

    Returns
    -------
    EnvelopeSpectrum
        Amplitudes in units of x² by the convention of the module docstring.
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 1 or x.size < 8:
        raise InputError(f"expected a 1-D signal of at least 8 samples, got shape {x.shape}")
    if not (np.isfinite(fs) and fs > 0):
        raise InputError(f"sample rate must be positive and finite, got {fs!r}")
    return ses_from_rfft(sfft.rfft(x), x.size, fs, band_hz, f_max_hz=f_max_hz)


def squared_envelope(x: np.ndarray, fs: float, band_hz: tuple[float, float] | None = None) -> np.ndarray:
    """Squared envelope ``|x_a|²`` of the band at the full rate, shape (n,), units of x² (for plots)."""
    x = np.asarray(x, dtype=float)
    n = x.size
    spec = sfft.rfft(x)
    i0, i1 = band_bins(n, fs, *(band_hz or (None, None)))
    one_sided = np.zeros(n, dtype=complex)
    one_sided[i0:i1] = 2.0 * spec[i0:i1]
    c = sfft.ifft(one_sided)
    return c.real * c.real + c.imag * c.imag


_HANN: dict[int, tuple[np.ndarray, float]] = {}


def _hann(length: int) -> tuple[np.ndarray, float]:
    """Periodic Hann window and its sum, cached (a few sizes recur: one per window length and band width)."""
    hit = _HANN.get(length)
    if hit is None:
        w = 0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(length) / length)
        w.flags.writeable = False
        if len(_HANN) > 64:
            _HANN.clear()
        hit = _HANN[length] = (w, float(w.sum()))
    return hit
