"""One-sided amplitude spectrum with a stated calibration.

Convention: a sinusoid ``a·cos(2π f t + φ)`` reads ``a`` (peak amplitude, the signal's units) at its bin,
whatever the record length or sample rate; the DC bin reads the mean; the Nyquist bin (even n) is kept and
not doubled. With a window ``w`` the spectrum is divided by ``sum(w)`` (coherent gain), so a tone centred in
a bin still reads ``a`` (Harris, "On the use of windows...", Proc. IEEE 66 (1978) 51, §III).
"""
from __future__ import annotations

import numpy as np
from scipy import fft as sfft
from scipy import signal

from simulator.errors import InputError


def amplitude_spectrum(
    x: np.ndarray, fs: float, *, window: str | None = "hann", nfft: int | None = None, detrend: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """Calibrated one-sided amplitude spectrum of a real signal.

    Parameters
    ----------
    x : ndarray, shape (n,)
        Real samples, any units.
    fs : float
        Sample rate in Hz.
    window : str or None
        A `scipy.signal.get_window` name, or None for rectangular.
    nfft : int, optional
        FFT length ≥ n (zero padding interpolates the spectrum; it adds no resolution).
    detrend : bool
        Remove the mean before windowing (so the DC leakage does not mask low lines).

    Returns
    -------
    freqs_hz : ndarray, shape (nfft//2 + 1,)
    amplitude : ndarray, shape (nfft//2 + 1,)
        Peak amplitude per bin in the units of ``x`` (see the module docstring).
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 1 or x.size < 2:
        raise InputError(f"expected a 1-D signal of at least 2 samples, got shape {x.shape}")
    if not (np.isfinite(fs) and fs > 0):
        raise InputError(f"sample rate must be positive and finite, got {fs!r}")
    n = x.size
    nfft = n if nfft is None else int(nfft)
    if nfft < n:
        raise InputError(f"nfft {nfft} is shorter than the signal ({n})")
    y = x - x.mean() if detrend else x
    w = np.ones(n) if window is None else signal.get_window(window, n, fftbins=True)
    spec = np.abs(sfft.rfft(y * w, nfft)) / w.sum()
    spec[1:] *= 2.0
    if nfft % 2 == 0:
        spec[-1] *= 0.5  # the Nyquist bin has no negative-frequency twin
    return sfft.rfftfreq(nfft, 1.0 / fs), spec
