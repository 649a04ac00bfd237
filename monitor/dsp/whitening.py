"""Removal of discrete components before the envelope: cepstrum pre-whitening (CPW) and shaft-line editing.

Shaft harmonics, gear mesh and other deterministic lines mask the weak, cyclostationary bearing signal.
Randall & Antoni's tutorial (MSSP 25 (2011) 485, §3.3) recommends separating them first; cepstrum
pre-whitening (Sawalhi & Randall 2011; Borghesani, Pennacchi, Randall, Sawalhi & Ricci, MSSP 36 (2013)
370) does it in one step by setting the real cepstrum to zero everywhere but quefrency 0, i.e.

    x_w = IFFT( X / |X| )

Every discrete line and the resonance colouring are levelled to the same magnitude; what survives is the
phase structure, and repetitive impulses (a bearing fault) keep their alignment, so their envelope stands
out. The result is scaled to the RMS of the (mean-free) input so amplitudes keep the input's units and
order of magnitude (a convention, not a physical amplitude: the spectrum shape is gone by design).
"""
from __future__ import annotations

import math

import numpy as np
from scipy import fft as sfft

from simulator.errors import InputError


def cepstral_prewhiten_rfft(spectrum: np.ndarray, n: int) -> np.ndarray:
    """CPW of an rfft: ``X/|X|`` scaled to the input's RMS; DC set to 0. Returns a new array.

    Parameters
    ----------
    spectrum : ndarray, shape (n//2 + 1,), complex
        ``scipy.fft.rfft(x)`` of an n-sample real record (not modified).
    n : int
        Record length in samples.
    """
    mag = np.abs(spectrum)
    # Zero bins (exact zeros, e.g. a band-limited synthetic signal) stay zero instead of dividing by 0.
    tiny = np.finfo(float).tiny
    out = np.where(mag > tiny, spectrum / np.maximum(mag, tiny), 0.0)
    out[0] = 0.0
    # Parseval: RMS² = (|X0|² + 2Σ|Xk|² (+|X_{n/2}|²)) / n²; match the input's mean-free RMS.
    power_in = 2.0 * np.sum(mag[1:] ** 2) - (mag[-1] ** 2 if n % 2 == 0 else 0.0)
    power_out = 2.0 * np.count_nonzero(mag[1:] > tiny) - (1.0 if n % 2 == 0 and mag[-1] > tiny else 0.0)
    if power_out > 0:
        out *= np.sqrt(power_in / power_out)
    return out


def cepstral_prewhiten(x: np.ndarray) -> np.ndarray:
    """Cepstrum pre-whitened copy of ``x`` (shape (n,), same units and mean-free RMS as x).

    Source: Borghesani et al., MSSP 36 (2013) 370, Eq. 3; Randall & Antoni (2011) §3.3.
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 1 or x.size < 4:
        raise InputError(f"expected a 1-D signal of at least 4 samples, got shape {x.shape}")
    return sfft.irfft(cepstral_prewhiten_rfft(sfft.rfft(x), x.size), x.size)


def remove_shaft_harmonics_rfft(
    spectrum: np.ndarray, n: int, fs: float, shaft_hz: float, *, max_order: int | None = None,
    half_width_bins: int = 2, floor_bins: int = 24, threshold: float = 3.0, floor: np.ndarray | None = None,
) -> np.ndarray:
    """Edit the shaft-harmonic lines out of an rfft: the frequency-domain form of TSA subtraction.

    The shaft-synchronous part of a vibration signal (unbalance, misalignment, gear mesh on that shaft) is
    deterministic and sits exactly at the shaft harmonics h·fr; subtracting the time-synchronous average
    removes it (Randall & Antoni 2011, §3.3, "discrete frequency noise removal"), as does liftering the
    shaft rahmonics from the cepstrum (cepstral editing, Randall & Sawalhi, MSSP 25 (2011) 3071). Here, at
    each harmonic, the bins within ``half_width_bins`` that stand more than ``threshold`` times above the
    local median magnitude (over ``floor_bins`` bins either side) are brought down to that median, phase
    kept. Bearing lines (non-integer orders, random slip) are untouched; the resonance shape is kept, so
    the band SNR of the fault signal is too (unlike full pre-whitening, `cepstral_prewhiten_rfft`).

    Parameters
    ----------
    spectrum : ndarray, shape (n//2 + 1,), complex
        rfft of the record (not modified).
    n, fs : int, float
        Record length (samples) and sample rate (Hz).
    shaft_hz : float
        Shaft frequency in Hz (refined from the spectrum: high harmonics need it to ~1e-4).
    max_order : int, optional
        Highest harmonic edited (default: all below Nyquist).
    floor : ndarray, shape (n//2 + 1,), optional
        Precomputed noise floor of ``|spectrum|`` (e.g. `monitor.dsp.peaks.floor_curve`); default the
        median of the ``floor_bins`` either side of each harmonic.
    """
    if not (np.isfinite(shaft_hz) and shaft_hz > 0):
        raise InputError(f"shaft speed must be positive, got {shaft_hz!r} Hz")
    out = spectrum.copy()
    df = fs / n
    top = (n - 1) // 2
    orders = int((0.5 * fs - (half_width_bins + 1) * df) // shaft_hz)
    if max_order is not None:
        orders = min(orders, int(max_order))
    if orders < 1:
        return out
    centres = np.rint(np.arange(1, orders + 1) * shaft_hz / df).astype(int)
    # Index arrays are clipped with np.minimum(np.maximum(...)), what np.clip computes for integers,
    # without its ~2 µs wrapper (two or three a call).
    offsets = np.arange(-half_width_bins, half_width_bins + 1)
    idx = centres[:, None] + offsets[None, :]
    if floor is None:
        ring = np.concatenate([np.arange(-floor_bins, -half_width_bins), np.arange(half_width_bins + 1, floor_bins + 1)])
        ridx = np.minimum(np.maximum(centres[:, None] + ring[None, :], 1), top)
        level = np.median(np.abs(spectrum[ridx]), axis=1)
    else:
        level = np.asarray(floor)[np.minimum(np.maximum(centres, 0), top)]
    valid = (idx >= 1) & (idx <= top)
    idx = np.minimum(np.maximum(idx, 1), top)
    # |X| of the bins read only, not of the whole spectrum (~20 µs at 12 801 bins): np.abs of an element
    # does not depend on the array it sits in (checked for numpy's SIMD loop, test_whitening_exact.py).
    m = np.abs(spectrum[idx])
    edit = valid & (m > threshold * level[:, None])
    with np.errstate(invalid="ignore", divide="ignore"):
        scale = np.where(edit, level[:, None] / np.maximum(m, np.finfo(float).tiny), 1.0)
    out[idx[edit]] = spectrum[idx[edit]] * scale[edit]
    return out


def remove_discrete_lines_rfft(
    spectrum: np.ndarray, n: int, fs: float, *, low_hz: float,
    keep_spacings_hz: tuple[tuple[float, float], ...] = (), shaft_spacing_hz: tuple[float, float] | None = None,
    threshold: float = 4.5, floor: np.ndarray | None = None,
) -> np.ndarray:
    """Edit the discrete lines above ``low_hz`` out of an rfft, except the combs a bearing fault makes.

    A bearing fault is cyclostationary: the impacts come at a rate that wanders by a per cent or two
    (slip), so around the resonance they excite — tens of harmonics up — its spectrum is continuous.
    Discrete lines there come from something else: an inverter's switching carrier and its sidebands
    (a VFD's ~8 kHz forest), gear-mesh harmonics and their shaft sidebands, electrical tones. Their
    sidebands beat in the squared envelope into lines at the sideband spacing, which is a shaft rate,
    and on a bearing whose defect orders are near integers those lines sit inside the defect families'
    windows. Removing them is the "discrete frequency noise removal" of Randall & Antoni (MSSP 25 (2011)
    485, §3.3), here by editing: each bin above ``low_hz`` that stands more than ``threshold`` times above
    the floor is brought down to the floor, phase kept.

    A strictly periodic fault (no slip: a simulation, or a very stable machine) is a comb of discrete
    lines spaced by its defect frequency: a line with another line at a spacing inside any of the windows
    ``keep_spacings_hz`` (the defect families' search windows, `monitor.dsp.families.fundamental_window`,
    which stop short of the shaft harmonics) is kept, so such a comb survives — unless it also has a
    neighbour at a shaft-like spacing (``shaft_spacing_hz``, the range the shaft speed was searched in):
    then it belongs to a forest of shaft sidebands (an inverter carrier's, a mesh's), whose every third or
    fifth line is spaced like a defect whose order is near an integer.

    Parameters
    ----------
    spectrum : ndarray, shape (n//2 + 1,), complex
        rfft of the record (not modified).
    floor : ndarray, shape (n//2 + 1,), optional
        Robust floor of ``|spectrum|`` (`monitor.dsp.peaks.floor_curve`); default blocks of 48 bins.
    """
    df = fs / n
    mag = np.abs(spectrum)
    if floor is None:
        from monitor.dsp.peaks import floor_curve

        floor = floor_curve(mag, 48)
    top = (n - 1) // 2
    i0 = max(1, int(math.ceil(low_hz / df)))
    if i0 >= top:
        return spectrum.copy()
    seg = mag[i0: top + 1]
    fl = np.asarray(floor)[i0: top + 1]
    # A line: above the threshold and the largest of its ±1 bins (its Hann-free leakage is edited with it).
    over = seg > threshold * fl
    if not over.any():
        return spectrum.copy()
    idx = np.flatnonzero(over) + i0
    peaks = idx[(mag[idx] >= mag[np.maximum(idx - 1, 0)]) & (mag[idx] >= mag[np.minimum(idx + 1, top)])]
    keep = np.zeros(peaks.size, dtype=bool)
    if peaks.size > 1 and keep_spacings_hz:
        f = peaks * df
        for s_lo, s_hi in keep_spacings_hz:
            if not 0 < s_lo < s_hi:
                continue
            for a, b in ((s_lo, s_hi), (-s_hi, -s_lo)):
                lo = np.searchsorted(f, f + a - 1.5 * df, side="left")
                hi = np.searchsorted(f, f + b + 1.5 * df, side="right")
                keep |= hi > lo
    def spaced(windows) -> np.ndarray:
        f = peaks * df
        out = np.zeros(peaks.size, dtype=bool)
        for s_lo, s_hi in windows:
            for a, b in ((s_lo, s_hi), (-s_hi, -s_lo)):
                out |= (np.searchsorted(f, f + b + 1.5 * df, side="right")
                        > np.searchsorted(f, f + a - 1.5 * df, side="left"))
        return out

    if peaks.size > 1 and shaft_spacing_hz is not None:
        keep &= ~spaced([shaft_spacing_hz])
    drop = peaks[~keep]
    out = spectrum.copy()
    # The line and the bins either side of it (a line between bins shares its energy with its neighbour).
    edit = np.unique(np.concatenate([drop - 1, drop, drop + 1]))
    edit = edit[(edit >= i0) & (edit <= top)]
    edit = edit[mag[edit] > np.asarray(floor)[edit]]
    out[edit] = spectrum[edit] * (np.asarray(floor)[edit] / mag[edit])
    return out
