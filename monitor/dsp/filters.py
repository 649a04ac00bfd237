"""Band-pass filtering with second-order sections that refuses impossible bands.

Butterworth design in SOS form (``scipy.signal.butter(..., output="sos")``): transfer-function (``ba``)
coefficients of narrow, low bands at high sample rates lose all precision and blow up to inf/NaN
(FIELD_NOTES.md), SOS cascades do not. A band whose upper edge reaches Nyquist raises instead of quietly
becoming a high-pass (CONVENTIONS.md, "a stage never falls back silently").
"""
from __future__ import annotations

import math

import numpy as np
from scipy import signal

from simulator.errors import InputError


def check_band(fs: float, low_hz: float, high_hz: float) -> None:
    """Raise `InputError` unless ``0 < low_hz < high_hz < fs/2`` (all finite, Hz)."""
    if not (math.isfinite(fs) and fs > 0):
        raise InputError(f"sample rate must be positive and finite, got {fs!r} Hz")
    nyq = 0.5 * fs
    if not (math.isfinite(low_hz) and math.isfinite(high_hz)):
        raise InputError(f"band edges must be finite, got {low_hz!r}..{high_hz!r} Hz")
    if not 0.0 < low_hz < high_hz:
        raise InputError(f"band {low_hz:g}..{high_hz:g} Hz: need 0 < low < high")
    if high_hz >= nyq:
        raise InputError(
            f"band {low_hz:g}..{high_hz:g} Hz reaches the Nyquist frequency {nyq:g} Hz of fs = {fs:g} Hz"
        )


def bandpass_sos(fs: float, low_hz: float, high_hz: float, order: int = 4) -> np.ndarray:
    """Butterworth band-pass as second-order sections.

    Parameters
    ----------
    fs : float
        Sample rate in Hz.
    low_hz, high_hz : float
        -3 dB edges in Hz, ``0 < low_hz < high_hz < fs/2`` or `InputError`.
    order : int
        Order of the low-pass prototype; the band-pass has ``2·order`` poles (``order`` sections).

    Returns
    -------
    sos : ndarray, shape (order, 6)

    Source: S. Butterworth (1930); scipy.signal.butter with ``output="sos"``.
    """
    check_band(fs, low_hz, high_hz)
    if not (isinstance(order, (int, np.integer)) and 1 <= order <= 20):
        raise InputError(f"filter order must be an integer in 1..20, got {order!r}")
    return signal.butter(int(order), [low_hz, high_hz], btype="bandpass", fs=fs, output="sos")


def bandpass(
    x: np.ndarray, fs: float, low_hz: float, high_hz: float, *, order: int = 4, zero_phase: bool = True
) -> np.ndarray:
    """Band-pass ``x`` (shape (n,), any units) between ``low_hz`` and ``high_hz``; returns a new array.

    ``zero_phase=True`` filters forward and backward (``sosfiltfilt``): the magnitude response is the
    square of the Butterworth's (−6 dB at the edges) and the phase is zero, so impulses stay in place.
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 1:
        raise InputError(f"expected a 1-D signal, got shape {x.shape}")
    sos = bandpass_sos(fs, low_hz, high_hz, order)
    if zero_phase:
        # sosfiltfilt pads by 3·(2·sections+1) samples; shorter signals cannot be filtered meaningfully.
        if x.size <= 3 * (2 * sos.shape[0] + 1):
            raise InputError(f"signal of {x.size} samples is too short for a {order}-section band-pass")
        return signal.sosfiltfilt(sos, x)
    return signal.sosfilt(sos, x)
