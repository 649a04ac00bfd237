"""Demodulation band by spectral kurtosis: a frequency-domain fast kurtogram.

Antoni's fast kurtogram (J. Antoni, "Fast computation of the kurtogram for the detection of transient
faults", MSSP 21 (2007) 108) estimates the spectral kurtosis of the complex envelope in a 1/3-binary tree
of bands: level k splits [0, fs/2] into 2^k bands of width fs/2^(k+1), and the intermediate levels
k + 0.6 into 3·2^(k−1) bands of width fs/(3·2^k). The band with the largest kurtosis is where the
impulsive (fault) signal dominates the noise; demodulating there gives the clearest envelope spectrum.

Here each band's complex envelope is taken from the record's single FFT (the band's bins, inverse
transformed at the band's own rate — a brick-wall filter and decimation in one step), all bands of a level
in one batched inverse FFT. This replaces Antoni's quasi-analytic FIR filter tree with ideal filters on the
same tree: equivalent bands, O(N log N) per level, and no filter transients. Spectral kurtosis of the
complex envelope c (Antoni 2006, MSSP 20 282, Eq. 9 for a complex signal):

    SK = <|c|⁴> / <|c|²>² − 2          (0 for stationary Gaussian noise)
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import fft as sfft

from monitor.dsp.jit import LazyKernel
from simulator.errors import InputError


@dataclass(frozen=True)
class Kurtogram:
    """Spectral kurtosis over the 1/3-binary tree of bands.

    Attributes
    ----------
    levels : tuple of float
        Tree levels computed (0, 1, 1.6, 2, 2.6, ...); level ``k`` has bandwidth fs/2^(k+1).
    sk : tuple of ndarray
        ``sk[i][j]`` is the spectral kurtosis of band j of level ``levels[i]`` (NaN where excluded).
    bandwidths_hz : tuple of float
        Bandwidth of each level in Hz.
    level, band_index : float, int
        The chosen (largest-SK) band.
    band_hz : (float, float)
        Its edges in Hz.
    max_sk : float
        Its spectral kurtosis.
    """

    levels: tuple[float, ...]
    sk: tuple[np.ndarray, ...]
    bandwidths_hz: tuple[float, ...]
    level: float
    band_index: int
    band_hz: tuple[float, float]
    max_sk: float
    envelopes: "BandEnvelopes | None" = None

    @property
    def center_hz(self) -> float:
        return 0.5 * (self.band_hz[0] + self.band_hz[1])


@dataclass(frozen=True)
class BandEnvelopes:
    """The squared envelope spectrum of every band of the kurtogram's tree (``kurtogram_from_rfft(...,
    envelope_hz=F)``), from the complex envelopes the spectral kurtosis is computed from.

    Attributes
    ----------
    bands_hz : ndarray, shape (rows, 2)
        Each band's edges in Hz.
    levels : ndarray, shape (rows,)
        Its tree level.
    sk : ndarray, shape (rows,)
        Its spectral kurtosis.
    amplitude : ndarray, shape (rows, k)
        |DFT| of the Hann-windowed squared envelope |c|² on the record's grid (``step_hz`` = fs/n) from
        0 Hz: relative amplitudes (not calibrated to units: for line-to-floor ratios).
    valid_bins : ndarray of int, shape (rows,)
        ``amplitude`` is 0 at and above this bin: a band B wide has envelope lines below B/2 only (its |c|²
        is sampled at ~B; what lies between B/2 and B folds back onto the noise floor below B/2, which it
        raises by at most 3 dB at B/2 and not at all at 0 Hz).
    step_hz : float
        Bin spacing, fs/n.
    """

    bands_hz: np.ndarray
    levels: np.ndarray
    sk: np.ndarray
    amplitude: np.ndarray
    valid_bins: np.ndarray
    step_hz: float


_SIMD_ROWS = 4


def _spectral_kurtosis_numpy(c: np.ndarray, rows: int) -> np.ndarray:
    """SK = <|c|⁴>/<|c|²>² − 2 of the first ``rows`` rows of c (complex64, shape (≥rows, L)), shape (rows,).
    |c|² in float32 as the transform, the moments accumulated in float64."""
    c = c[:rows]
    p = c.real * c.real + c.imag * c.imag
    mean_p = p.mean(axis=1, dtype=np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.einsum("ij,ij->i", p, p, dtype=np.float64) / p.shape[1] / (mean_p * mean_p) - 2.0


def _spectral_kurtosis(c: np.ndarray, rows: int) -> np.ndarray:
    """`_spectral_kurtosis_numpy` in one pass over c (numba; the numpy form makes 5 passes and 3 temporaries,
    ~3x slower). The same float32 |c|² and float64 moments; only the order of the float64 sums differs
    (sequential instead of pairwise): ~1e-13 relative (tested against the numpy form)."""
    kernel = _SK_KERNEL.get()
    if kernel is False:  # numba unavailable (`monitor.dsp.jit`): the same numbers to ~1e-13, slower
        return _spectral_kurtosis_numpy(c, rows)
    return kernel(c, rows)


def warm_up() -> None:
    """Load (or compile) the spectral-kurtosis kernel now: a worker process calls this at start-up so
    that its first window does not pay numba's import and cache load (~0.5 s)."""
    _spectral_kurtosis(np.zeros((1, 16), dtype=np.complex64), 1)


def _compile_sk_kernel():
    from numba import njit

    @njit(cache=True, nogil=True, error_model="numpy")
    def kernel(c, rows):
        length = c.shape[1]
        out = np.empty(rows)
        for i in range(rows):
            s2 = 0.0
            s4 = 0.0
            for j in range(length):
                v = c[i, j]
                p = np.float64(np.float32(v.real * v.real) + np.float32(v.imag * v.imag))
                s2 += p
                s4 += p * p
            mean_p = s2 / length
            out[i] = s4 / length / (mean_p * mean_p) - 2.0
        return out

    return kernel


_SK_KERNEL = LazyKernel(_compile_sk_kernel)


def tree_levels(max_level: int) -> list[tuple[float, int]]:
    """(level, number of bands) of the fast kurtogram's 1/3-binary tree up to ``max_level``."""
    out = [(0.0, 1)]
    for k in range(1, max_level + 1):
        out.append((float(k), 2**k))
        if k < max_level:
            out.append((k + 0.6, 3 * 2 ** (k - 1)))  # 3·2^(k−1) bands of width fs/(3·2^k)
    return out


def kurtogram_from_rfft(
    spectrum: np.ndarray, n: int, fs: float, *, max_level: int = 7, min_bandwidth_hz: float = 0.0,
    min_low_hz: float = 0.0, envelope_hz: float | None = None, envelope_min_hz: float = 0.0,
) -> Kurtogram:
    """Fast kurtogram from the rfft of the record (see `fast_kurtogram`); ``spectrum`` is not modified.

    With ``envelope_hz``, the result also carries every band's squared envelope spectrum up to that
    frequency (`BandEnvelopes`): the band's complex envelope is already at hand for its kurtosis, one real
    FFT of its squared magnitude more gives the spectrum in which to look for defect lines, for every band
    at once (the targeted band selections, e.g. Smith, Borghesani, Ni & Randall, MSSP 2016, and the
    IESFOgram, Mauricio et al., MSSP 144 (2020) 106891, choose the band by such spectra). Levels whose
    bands hold envelope lines only below ``envelope_min_hz`` (half their width) are left out of it.
    """
    if not (isinstance(max_level, (int, np.integer)) and 0 <= max_level <= 12):
        raise InputError(f"max_level must be an integer in 0..12, got {max_level!r}")
    half = (n - 1) // 2 + 1  # bins 0 .. below Nyquist
    levels, sks, widths = [], [], []
    best = (-math.inf, 0.0, 0, (0.0, 0.0))
    df = fs / n
    spec32 = np.asarray(spectrum, dtype=np.complex64)
    k_env = None if envelope_hz is None else max(8, int(math.ceil(envelope_hz / df)) + 1)
    env_rows: list[np.ndarray] = []
    env_bands: list[np.ndarray] = []
    env_levels: list[np.ndarray] = []
    env_sk: list[np.ndarray] = []
    env_valid: list[np.ndarray] = []
    for level, nb in tree_levels(int(max_level)):
        width_hz = 0.5 * fs / nb
        m = half // nb
        # Fewer than 16 samples per band makes the kurtosis estimate meaningless (its standard deviation
        # for Gaussian noise is ~2/sqrt(m)); the band must also be wide enough to carry the fault sidebands.
        if m < 16 or width_hz < min_bandwidth_hz:
            continue
        # complex64 halves the cost; the kurtosis needs ~3 significant digits. The inverse FFT runs at a
        # fast length ≥ m (zero padding only interpolates the envelope, it leaves the band unchanged).
        # Bands starting below min_low_hz are excluded anyway: transform only the rest of the level.
        j0 = min(nb, int(math.ceil(min_low_hz / (m * df) - 1e-9))) if min_low_hz > 0 else 0
        if j0 >= nb:
            continue
        rows = nb - j0
        length = sfft.next_fast_len(m)
        # pocketfft transforms complex64 rows 4 at a time in SIMD lanes and the rows left over one by one
        # (~3x slower each): zero rows up to a multiple of 4 make levels with 2-3, 7, 11, 15, 23 ... bands
        # 1.2-2x faster and leave each row's transform bit-identical (tested). The buffer holds the zero
        # padding to the fast length too, so the transform runs in place.
        padded = -(-rows // _SIMD_ROWS) * _SIMD_ROWS if rows >= 2 and _SIMD_ROWS else rows
        buf = np.zeros((padded, length), dtype=np.complex64)
        buf[:rows, :m] = spec32[j0 * m: nb * m].reshape(rows, m)
        c = sfft.ifft(buf, axis=1, overwrite_x=True)
        sk_rows = _spectral_kurtosis(c, rows)
        if k_env is not None and 0.5 * width_hz >= envelope_min_hz:
            # |c|² of each band, Hann-windowed, one real FFT: its spectrum on the record's own grid (c spans
            # the record, so bin j is j·fs/n whatever the band's rate). Only lines below B/2 are the band's.
            p = c[:rows].real ** 2 + c[:rows].imag ** 2
            p -= p.mean(axis=1, keepdims=True)
            p *= _hann32(length)
            e = np.abs(sfft.rfft(p, axis=1))
            # Bins past the band's half width hold folded content only: left at 0 (no line there).
            kk = min(k_env, e.shape[1], m // 2)
            rows_env = np.zeros((rows, k_env), dtype=np.float32)
            rows_env[:, :kk] = e[:, :kk]
            env_rows.append(rows_env)
            j = np.arange(j0, nb)
            env_bands.append(np.column_stack([j * m * df, np.minimum((j + 1) * m * df, 0.5 * fs)]))
            env_levels.append(np.full(rows, level))
            env_sk.append(sk_rows.astype(float))
            env_valid.append(np.full(rows, kk, dtype=int))
        # NaN for the bands left out and any non-finite estimate; the largest finite one, the first if
        # tied, as np.nanargmax would pick it (np.nanargmax and np.concatenate cost ~25 µs a level here).
        ok = np.isfinite(sk_rows)
        sk = np.full(nb, np.nan)
        sk[j0:][ok] = sk_rows[ok]
        levels.append(level)
        sks.append(sk)
        widths.append(width_hz)
        if ok.any():
            j = j0 + int(np.argmax(np.where(ok, sk_rows, -np.inf)))
            if sk[j] > best[0]:
                # For an odd n the last band's bins end half a bin above fs/2: its edge is Nyquist.
                best = (float(sk[j]), level, j, (j * m * df, min((j + 1) * m * df, 0.5 * fs)))
    if not levels or not math.isfinite(best[0]):
        raise InputError(
            f"no kurtogram band of at least {min_bandwidth_hz:g} Hz fits a {n}-sample record at {fs:g} Hz"
        )
    envelopes = None
    if k_env is not None and env_rows:
        envelopes = BandEnvelopes(np.vstack(env_bands), np.concatenate(env_levels), np.concatenate(env_sk),
                                  np.vstack(env_rows), np.concatenate(env_valid), df)
    return Kurtogram(tuple(levels), tuple(sks), tuple(widths), best[1], best[2], best[3], best[0], envelopes)


_HANN32: dict[int, np.ndarray] = {}


def _hann32(length: int) -> np.ndarray:
    """Periodic Hann window in float32, cached per length (one per level and record length)."""
    w = _HANN32.get(length)
    if w is None:
        if len(_HANN32) > 64:
            _HANN32.clear()
        w = _HANN32[length] = (0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(length) / length)).astype(np.float32)
    return w


def fast_kurtogram(
    x: np.ndarray, fs: float, *, max_level: int = 7, min_bandwidth_hz: float = 0.0, min_low_hz: float = 0.0
) -> Kurtogram:
    """Spectral kurtosis of ``x`` over the fast kurtogram's band tree; the best band for demodulation.

    Parameters
    ----------
    x : ndarray, shape (n,)
        Real samples, any units (not modified). Pre-whiten first (`cepstral_prewhiten`) so discrete
        components do not dominate (Randall & Antoni 2011, §3.3).
    fs : float
        Sample rate in Hz.
    max_level : int
        Deepest level; bandwidth fs/2^(max_level+1).
    min_bandwidth_hz : float
        Skip levels narrower than this (a band must hold the fault line's sidebands: ≳ 3× the highest
        defect frequency of interest).
    min_low_hz : float
        Skip bands whose lower edge is below this.

    Returns
    -------
    Kurtogram
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 1 or x.size < 32:
        raise InputError(f"expected a 1-D signal of at least 32 samples, got shape {x.shape}")
    if not (np.isfinite(fs) and fs > 0):
        raise InputError(f"sample rate must be positive and finite, got {fs!r}")
    return kurtogram_from_rfft(
        sfft.rfft(x - x.mean()), x.size, fs, max_level=max_level, min_bandwidth_hz=min_bandwidth_hz,
        min_low_hz=min_low_hz,
    )
