"""Order-domain analysis: resampling from uniform time to uniform shaft angle (computed order tracking).

Method (Fyfe & Munck, MSSP 11 (1997) 187; Randall & Antoni, MSSP 25 (2011) 485 §4.1): low-pass the signal
below the angle-domain Nyquist order at the *lowest* speed of the record (anti-aliasing), find the time of
each uniformly spaced shaft angle from the angle-vs-time curve, and interpolate the signal there with a cubic
spline. Every step is linear in the record length: no N×N matrix (FIELD_NOTES: one peer's order tracking
builds ~42 GB for 1 s at 51.2 kHz).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import interpolate, signal

from simulator.errors import InputError


@dataclass(frozen=True)
class AngleSignal:
    """A signal sampled uniformly in shaft angle.

    Attributes
    ----------
    samples : ndarray, shape (m,)
        Samples at angles ``k / samples_per_rev`` revolutions (same units as the time signal).
    samples_per_rev : float
        Angular sample rate in samples per revolution (the order-domain "fs"; orders up to half of it).
    mean_shaft_hz : float
        Mean shaft speed over the record, to convert orders back to Hz for people.
    """

    samples: np.ndarray
    samples_per_rev: float
    mean_shaft_hz: float

    @property
    def revolutions(self) -> float:
        return self.samples.size / self.samples_per_rev


def angle_resample(
    x: np.ndarray,
    fs: float,
    angle_rad: np.ndarray,
    *,
    samples_per_rev: float | None = None,
    max_order: float | None = None,
) -> AngleSignal:
    """Resample ``x`` (uniform in time) to uniform shaft angle.

    Parameters
    ----------
    x : ndarray, shape (n,)
        Signal sampled at ``fs``.
    fs : float
        Sample rate in Hz.
    angle_rad : ndarray, shape (n,)
        Shaft angle in rad at each sample, non-decreasing (from `speed.shaft_angle_from_tacho` or
        `SpeedProfile.angle`).
    samples_per_rev : float, optional
        Angular sample rate. By default the largest power of two not above ``fs / max speed`` so that no
        revolution is sampled more finely than the time signal.
    max_order : float, optional
        Highest order kept (anti-alias cut-off); by default 0.4·samples_per_rev.
    """
    x = np.asarray(x, dtype=float)
    angle_rad = np.asarray(angle_rad, dtype=float)
    if x.ndim != 1 or angle_rad.shape != x.shape:
        raise InputError("signal and angle must be 1-D arrays of the same length")
    if np.any(np.diff(angle_rad) < 0):
        raise InputError("shaft angle must be non-decreasing (a speed source that reverses is not supported)")
    revs = angle_rad / (2 * np.pi)
    speed_hz = np.gradient(revs) * fs
    f_max = float(np.max(speed_hz))
    f_min = float(np.percentile(speed_hz, 1))
    if f_min <= 0:
        raise InputError("shaft speed drops to zero within the record: order tracking needs a turning shaft")
    if samples_per_rev is None:
        samples_per_rev = float(2 ** int(np.floor(np.log2(fs / f_max))))
    if max_order is None:
        max_order = 0.4 * samples_per_rev
    # Anti-aliasing in time: the highest order kept, at the lowest speed, must stay below the cut-off, and
    # at the highest speed the kept band must stay below the time-domain Nyquist frequency.
    cutoff_hz = max_order * f_min
    if max_order * f_max >= fs / 2:
        raise InputError(
            f"orders up to {max_order:g} at {f_max:.4g} Hz exceed the Nyquist frequency {fs / 2:g} Hz: "
            "lower max_order or samples_per_rev"
        )
    if cutoff_hz < 0.45 * fs:
        sos = signal.butter(8, cutoff_hz, btype="low", fs=fs, output="sos")
        x = signal.sosfiltfilt(sos, x)
    n_out = int(np.floor((revs[-1] - revs[0]) * samples_per_rev))
    if n_out < 16:
        raise InputError("record covers too few revolutions for order analysis")
    target_revs = revs[0] + np.arange(n_out) / samples_per_rev
    # Time (in samples) of each target angle: invert the monotone angle curve by linear interpolation.
    t_idx = np.interp(target_revs, revs, np.arange(x.size, dtype=float))
    spline = interpolate.CubicSpline(np.arange(x.size, dtype=float), x)
    return AngleSignal(spline(t_idx), samples_per_rev, float((revs[-1] - revs[0]) * fs / (x.size - 1)))


def order_spectrum(a: AngleSignal) -> tuple[np.ndarray, np.ndarray]:
    """One-sided amplitude spectrum in orders, Hann window, calibrated so a sinusoid of amplitude A at an
    order shows as A (window coherent gain corrected).

    Returns
    -------
    orders : ndarray, shape (m//2 + 1,)
    amplitude : ndarray, shape (m//2 + 1,)
    """
    m = a.samples.size
    w = np.hanning(m)
    spec = np.abs(np.fft.rfft((a.samples - a.samples.mean()) * w)) * 2.0 / w.sum()
    spec[0] /= 2.0
    if m % 2 == 0:
        spec[-1] /= 2.0
    return np.fft.rfftfreq(m, d=1.0 / a.samples_per_rev), spec
