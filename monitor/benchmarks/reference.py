"""Reference for the benchmarks: the classic fast kurtogram and the plain scipy path built on it.

This is the approach of the open-source Python condition-monitoring tools (openconmo, the Python ports of
Antoni's Matlab ``Fast_Kurtogram``), written here in plain numpy/scipy from the paper:

    J. Antoni, "Fast computation of the kurtogram for the detection of transient faults",
    Mechanical Systems and Signal Processing 21 (2007) 108-124.

Algorithm (§3 of the paper, the 1/3-binary tree of Fig. 4):

* a short quasi-analytic low-pass prototype, ``firwin(N + 1, 0.4)`` with N = 16 (Matlab ``fir1(16, 0.4)``)
  modulated by exp(2jπ n/8): it passes [0, fs/4] of the positive frequencies only; the complementary
  high-pass is the same prototype shifted by a further fs/4 (exp(2jπ 3n/8)), passing [fs/4, fs/2];
* a binary tree: each node is filtered by both (``scipy.signal.lfilter``) and decimated by 2; the high
  branch is multiplied by (−1)^n so that its band [fs/4, fs/2] lands on [0, fs'/2] at the new rate fs'
  and the next split works on it as on the low branch (bands stay in natural order);
* the 1/3 levels: each node is also filtered by three filters splitting [0, fs/2] into thirds (prototype
  ``firwin(3N/2 + 1, 2/3·0.4)`` modulated to [0, fs/6], [fs/6, fs/3], [fs/3, fs/2]) and decimated by 3;
  a node at depth d gives level d + 1.6 (bandwidth fs/(3·2^(d+1)));
* the spectral kurtosis of each band's complex output c, after dropping the filter transient:
  SK = E|c|⁴ / (E|c|²)² − 2 (complex), the ordinary kurtosis − 3 for the real full-band signal (level 0);
* the band of largest SK is the demodulation band.

A property of the classic design, kept: the 17-tap prototype is wide (flat to ±fs/5, not ±fs/8), so the
bands touching 0 Hz or Nyquist also pass a little of the mirrored negative frequencies; their output is
then slightly non-circular and reads SK ≈ 0.2 on Gaussian noise instead of 0 (inner bands read ~0).

Where the classic code recurses node by node, this one runs a level at a time: all the nodes of a depth
are the rows of one array, filtered by one ``lfilter`` call per filter (``axis=-1``), and the kurtosis of
all bands of a level is one vectorised expression — the same arithmetic, fewer Python calls (faster than
the recursive ports, so the ratio the benchmark reports is not flattered).

`plain_kurtogram_envelope` is the "plain scipy path with a kurtogram" of DESIGN.md: this kurtogram, then
the chosen band demodulated as `monitor.benchmarks.diagnosis.plain_envelope` does (Butterworth order 4,
SOS, ``sosfiltfilt``, ``hilbert``, squared envelope, ``rfft``).
"""
from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy import fft, signal

from monitor.dsp.kurtogram import Kurtogram


@lru_cache(maxsize=None)
def _filters(n: int = 16, fc: float = 0.4):
    """The analysis filters: (low, high) of the binary split and the three of the 1/3 split."""
    k = np.arange(n + 1)
    proto = signal.firwin(n + 1, fc)  # = Matlab fir1(n, fc): cut-off fc × Nyquist, Hamming window
    low = proto * np.exp(2j * np.pi * k / 8)  # centred on fs/8: passes [0, fs/4]
    high = proto * np.exp(2j * np.pi * 3 * k / 8)  # centred on 3fs/8: passes [fs/4, fs/2]
    n3 = (3 * n) // 2
    k3 = np.arange(n3 + 1)
    proto3 = signal.firwin(n3 + 1, 2.0 / 3.0 * fc)
    # centred on fs/12, 3fs/12, 5fs/12: pass [0, fs/6], [fs/6, fs/3], [fs/3, fs/2]
    thirds = tuple(proto3 * np.exp(2j * np.pi * k3 * (1 + 2 * i) / 12) for i in range(3))
    return low, high, thirds


def _kurtosis(c: np.ndarray, skip: int) -> np.ndarray:
    """Kurtosis of each row of c (complex: E|c|⁴/E²|c|² − 2; real: − 3), the first ``skip`` samples dropped
    (filter transient); rows of no energy give 0, as in the classic code."""
    c = c[:, skip:]
    c = c - c.mean(axis=1, keepdims=True)
    p = c.real**2 + c.imag**2 if np.iscomplexobj(c) else c * c
    e2 = p.mean(axis=1)
    e4 = (p * p).mean(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        k = e4 / (e2 * e2) - (2.0 if np.iscomplexobj(c) else 3.0)
    return np.where(e2 > np.finfo(float).eps, k, 0.0)


def classic_fast_kurtogram(x: np.ndarray, fs: float, nlevel: int = 6) -> Kurtogram:
    """Antoni's fast kurtogram of ``x`` (1-D, real) down to level ``nlevel`` by the FIR filter-bank tree.

    Levels 0, 1, 1.6, 2, 2.6, ..., nlevel − 1 + 0.6, nlevel, as in the paper; level k has 2^k bands of
    width fs/2^(k+1), level k + 0.6 has 3·2^(k−1) bands of width fs/(3·2^k). The result is our
    `monitor.dsp.kurtogram.Kurtogram`, so that the two compare field by field.
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 1:
        raise ValueError(f"expected a 1-D signal, got shape {x.shape}")
    if not 1 <= nlevel <= int(math.log2(x.size)) - 7:  # the paper's advice: stay 1/128 above one sample
        raise ValueError(f"nlevel must be in 1..{int(math.log2(x.size)) - 7} for {x.size} samples, got {nlevel}")
    low, high, thirds = _filters()
    skip = low.size - 1
    x = x - x.mean()
    found: dict[float, np.ndarray] = {0.0: _kurtosis(x[None, :], 0)}
    nodes = x[None, :].astype(complex)  # depth 0: one node, the whole band [0, fs/2]
    for depth in range(nlevel):
        if depth <= nlevel - 2:  # the 1/3 split of this depth: level depth + 1.6
            parts = [signal.lfilter(h, 1.0, nodes, axis=-1)[:, 2::3] for h in thirds]
            third = np.stack(parts, axis=1).reshape(3 * nodes.shape[0], -1)  # node j → bands 3j, 3j+1, 3j+2
            found[depth + 1.6] = _kurtosis(third, skip)
        a = signal.lfilter(low, 1.0, nodes, axis=-1)[:, 1::2]
        d = signal.lfilter(high, 1.0, nodes, axis=-1)[:, 1::2]
        d[:, 1::2] *= -1.0  # × (−1)^n: [fs'/2, fs'] aliased at the new rate → [0, fs'/2]
        nodes = np.stack((a, d), axis=1).reshape(2 * nodes.shape[0], -1)  # node j → bands 2j, 2j+1
        found[float(depth + 1)] = _kurtosis(nodes, skip)
    levels = tuple(sorted(found))
    sk = tuple(found[lv] for lv in levels)
    widths = tuple(0.5 * fs / s.size for s in sk)
    i = int(np.argmax([s.max() for s in sk]))
    j = int(np.argmax(sk[i]))
    return Kurtogram(levels, sk, widths, levels[i], j, (j * widths[i], (j + 1) * widths[i]),
                              float(sk[i][j]))


def band_envelope(x: np.ndarray, fs: float, band: tuple[float, float]) -> np.ndarray:
    """The plain demodulation: Butterworth order 4 (SOS) band-pass, zero phase (``sosfiltfilt``),
    Hilbert envelope², rfft amplitude (as `monitor.benchmarks.diagnosis.plain_envelope`). A band that
    reaches 0 Hz or Nyquist becomes a low- or high-pass."""
    lo, hi = band
    if lo <= 0.0 and hi >= 0.5 * fs:
        y = np.asarray(x, dtype=float)
    elif lo <= 0.0:
        y = signal.sosfiltfilt(signal.butter(4, hi, btype="lowpass", fs=fs, output="sos"), x)
    elif hi >= 0.5 * fs:
        y = signal.sosfiltfilt(signal.butter(4, lo, btype="highpass", fs=fs, output="sos"), x)
    else:
        y = signal.sosfiltfilt(signal.butter(4, (lo, hi), btype="bandpass", fs=fs, output="sos"), x)
    e = np.abs(signal.hilbert(y)) ** 2
    return np.abs(fft.rfft(e - e.mean())) * (2.0 / e.size)


def plain_kurtogram_envelope(x: np.ndarray, fs: float, nlevel: int = 6) -> np.ndarray:
    """The plain scipy path with a kurtogram: classic fast kurtogram → its best band → squared envelope
    spectrum of that band."""
    kg = classic_fast_kurtogram(x, fs, nlevel)
    return band_envelope(x, fs, kg.band_hz)
