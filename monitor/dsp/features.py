"""Named, versioned feature vectors of one vibration window: the ONE path shared by training and the live pipeline.

Two groups (issue 5):

* **Time domain** (Lei et al., MSSP 2008; Samanta & Al-Balushi, MSSP 17 (2003) 317 — the statistics the
  paper's refs. 1–13 feed their ANNs/SVMs): RMS, peak, crest factor, kurtosis, skewness, shape and impulse
  factors. RMS and peak carry the signal's units and gain; the others are dimensionless.
* **Envelope domain**, normalised so they transfer across bearings, speeds and sensor gains: for each
  defect family (BPFO, BPFI, 2·BSF, FTF; plus BSF, the ±fr sidebands of BPFI and the ±FTF sidebands of
  2·BSF) the squared-envelope-spectrum line amplitude at harmonics of the family's *order* of the shaft
  speed, relative to a robust local noise floor (dB); the line's modulation index (amplitude / envelope
  mean, gain free); fractions of the signal power in octave bands relative to the sample rate.

Rules that keep training and inference identical: every value is a float in a fixed order given by
`feature_names()`; a model records `FEATURE_VERSION` and the names it was trained on and refuses a vector
of another version. Any change to a computation or to the list bumps `FEATURE_VERSION`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import fft as sfft
from scipy import stats

from monitor.dsp.envelope import EnvelopeSpectrum, squared_envelope_spectrum
from simulator.errors import InputError
from simulator.geometry import BearingGeometry
from simulator.kinematics import defect_frequencies

FEATURE_VERSION = "1"

#: Time-domain statistics, in this order.
TIME_FEATURES = ("rms", "peak", "crest", "kurtosis", "skewness", "shape_factor", "impulse_factor")

#: Envelope line families: name -> harmonics read. Orders come from the geometry at the given shaft speed.
FAMILY_HARMONICS = {"ftf": 3, "shaft": 3, "bpfo": 3, "bpfi": 3, "bsf": 2, "two_bsf": 3}

#: Sideband sets: (carrier family, modulating family) read at harmonic 1 of the carrier, ±1 modulation.
SIDEBANDS = (("bpfi", "shaft"), ("two_bsf", "ftf"))

#: Octave bands of the raw power spectrum, relative to Nyquist: band k spans fs/2 · [2^-(k+1), 2^-k].
N_OCTAVES = 6

#: Slip tolerance of a line, relative (a few per cent: Randall & Antoni 2011 §2 quote 1–2 % slip).
SLIP = 0.02

#: Floor and ceiling of an SNR feature in dB: below 0 dB a "line" is noise; the ceiling keeps a clean
#: simulated line (no noise at all) from producing values that no real record ever has.
SNR_RANGE_DB = (-10.0, 60.0)


def feature_names() -> tuple[str, ...]:
    """Names of the features in vector order (for `FEATURE_VERSION`)."""
    names = list(TIME_FEATURES)
    for fam, nh in FAMILY_HARMONICS.items():
        names += [f"env_{fam}_h{h}_snr_db" for h in range(1, nh + 1)]
    for carrier, mod in SIDEBANDS:
        names.append(f"env_{carrier}_sb_{mod}_snr_db")
    for fam in ("bpfo", "bpfi", "two_bsf", "ftf"):
        names.append(f"env_{fam}_h1_log_mod")
    names.append("env_log_kurtosis")
    names += [f"octave_{k}_power_frac" for k in range(N_OCTAVES)]
    return tuple(names)


@dataclass(frozen=True)
class FeatureVector:
    """One window's features.

    Attributes
    ----------
    values : ndarray, shape (n_features,)
        float64, in the order of ``names``; all finite.
    names : tuple of str
        `feature_names()` of ``version``.
    version : str
        `FEATURE_VERSION` of the code that computed them.
    """

    values: np.ndarray
    names: tuple[str, ...]
    version: str = FEATURE_VERSION

    def as_dict(self) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.names, self.values)}

    def __getitem__(self, name: str) -> float:
        return float(self.values[self.names.index(name)])


def time_features(x: np.ndarray) -> np.ndarray:
    """Time-domain statistics of a window, shape (7,) in the order of `TIME_FEATURES`.

    ``rms = sqrt(mean(y²))``, ``peak = max|y|``, ``crest = peak/rms``, ``kurtosis`` (Pearson, 3 for a
    Gaussian), ``skewness``, ``shape = rms/mean|y|``, ``impulse = peak/mean|y|``, with ``y = x − mean(x)``.
    """
    y = np.asarray(x, dtype=float)
    y = y - y.mean()
    rms = float(np.sqrt(np.mean(y * y)))
    a = np.abs(y)
    peak = float(a.max())
    mean_abs = float(a.mean())
    if rms <= 0 or mean_abs <= 0:
        raise InputError("flat window: zero variance, no features can be computed")
    kurt = float(stats.kurtosis(y, fisher=False, bias=True))
    skew = float(stats.skew(y, bias=True))
    return np.array([rms, peak, peak / rms, kurt, skew, rms / mean_abs, peak / mean_abs])


def line_snr_db(ses: EnvelopeSpectrum, f_hz: float, *, slip: float = SLIP) -> float:
    """Level of the envelope line near ``f_hz`` over the local noise floor, dB (20·log10 of amplitudes).

    The line is the maximum within ``f_hz·(1 ± slip)`` (at least ±1.5 grid bins, so a line between bins
    is caught); the floor is the median of the spectrum over ``f_hz·(1 ± 0.25)`` without that search
    region — a median ignores the few other lines inside the window (Randall & Antoni 2011 §3.3 judge
    envelope lines against the local level, not the global maximum).
    """
    df = ses.bin_hz
    tol = max(slip * f_hz, 1.5 * df)
    half = max(0.25 * f_hz, 12 * df)
    fr = ses.freqs_hz
    if f_hz + half >= fr[-1] or f_hz - tol <= 0:
        raise InputError(
            f"envelope spectrum (to {fr[-1]:.4g} Hz) does not cover the line at {f_hz:.4g} Hz and its floor"
        )
    i0, i1 = np.searchsorted(fr, [f_hz - tol, f_hz + tol])
    j0, j1 = np.searchsorted(fr, [max(f_hz - half, df), f_hz + half])
    line = float(ses.amplitude[i0 : i1 + 1].max())
    floor_bins = np.concatenate([ses.amplitude[j0:i0], ses.amplitude[i1 + 1 : j1]])
    floor = float(np.median(floor_bins))
    tiny = 1e-12 * max(ses.dc, 1e-300)  # guards log(0) on a noiseless simulated record
    snr = 20.0 * math.log10((line + tiny) / (floor + tiny))
    return float(np.clip(snr, *SNR_RANGE_DB))


def _line_amplitude(ses: EnvelopeSpectrum, f_hz: float, slip: float = SLIP) -> float:
    tol = max(slip * f_hz, 1.5 * ses.bin_hz)
    i0, i1 = np.searchsorted(ses.freqs_hz, [f_hz - tol, f_hz + tol])
    return float(ses.amplitude[i0 : i1 + 1].max())


def octave_power_fractions(x: np.ndarray, fs: float) -> np.ndarray:
    """Fractions of the (mean-removed) power in octave bands below Nyquist, shape (`N_OCTAVES`,).

    Band k spans ``fs/2 · [2^-(k+1), 2^-k]`` (k = 0 is the top octave); the bands are relative to fs so
    the feature is defined for any sample rate. Parseval on the rfft; the residue below the last band is
    left out, so the fractions sum to ≤ 1.
    """
    y = np.asarray(x, dtype=float)
    p = np.abs(sfft.rfft(y - y.mean())) ** 2
    total = p[1:].sum()
    n_bins = p.size - 1
    out = np.empty(N_OCTAVES)
    for k in range(N_OCTAVES):
        hi = n_bins / 2**k
        lo = n_bins / 2 ** (k + 1)
        out[k] = p[int(lo) + 1 : int(hi) + 1].sum() / total
    return out


def min_window_s(geometry: BearingGeometry, shaft_hz: float) -> float:
    """Shortest window in s whose resolution separates the lowest line (FTF) from DC and its floor.

    The FTF line must lie ≥ 4 resolution bins ``fs/n`` above 0 Hz, so that its ±slip search region and
    a floor window of ≥ 12 grid bins (`line_snr_db`; grid fs/(2n)) fit between DC and the line's 2nd
    harmonic: ``n/fs ≥ 4/FTF``.
    """
    ftf = defect_frequencies(geometry, shaft_hz).ftf
    return 4.0 / ftf


def extract_features(x: np.ndarray, fs: float, geometry: BearingGeometry, shaft_hz: float) -> FeatureVector:
    """Feature vector of one window of one channel.

    Parameters
    ----------
    x : ndarray, shape (n,)
        Acceleration samples (any units; only ``rms`` and ``peak`` depend on them).
    fs : float
        Sample rate in Hz.
    geometry : BearingGeometry
        The monitored bearing (defect orders).
    shaft_hz : float
        Shaft speed in Hz.

    Returns
    -------
    FeatureVector
        ``feature_names()`` of `FEATURE_VERSION`.

    Raises
    ------
    InputError
        Non-finite or flat samples, a window shorter than `min_window_s`, an envelope that cannot reach
        the highest line read.
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 1:
        raise InputError(f"expected a 1-D window, got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise InputError("window holds NaN or inf samples")
    if not (math.isfinite(fs) and fs > 0):
        raise InputError(f"sample rate must be positive and finite, got {fs!r}")
    freqs = defect_frequencies(geometry, shaft_hz)
    need_s = min_window_s(geometry, shaft_hz)
    if x.size / fs < need_s:
        raise InputError(
            f"window of {x.size / fs:.3g} s is too short for the envelope features at {shaft_hz:.4g} Hz "
            f"shaft speed: need at least {need_s:.3g} s"
        )
    tf = time_features(x)

    base = {
        "ftf": freqs.ftf, "shaft": shaft_hz, "bpfo": freqs.bpfo, "bpfi": freqs.bpfi,
        "bsf": freqs.bsf, "two_bsf": freqs.two_bsf,
    }
    f_top = max(base[f] * n for f, n in FAMILY_HARMONICS.items()) + shaft_hz
    f_need = 1.3 * f_top  # the floor window reaches 25 % above the highest line read
    if f_need >= fs / 2:
        raise InputError(
            f"sample rate {fs:g} Hz is too low: envelope lines up to {f_top:.4g} Hz need fs > {2 * f_need:.4g} Hz"
        )
    # Demodulation band: above the highest line read (so the band holds the resonance the impacts
    # excite, not the lines themselves) up to Nyquist.
    ses = squared_envelope_spectrum(x, fs, (f_need, fs / 2), f_max_hz=f_need)
    env = []
    for fam, nh in FAMILY_HARMONICS.items():
        env += [line_snr_db(ses, h * base[fam]) for h in range(1, nh + 1)]
    for carrier, mod in SIDEBANDS:
        lo = line_snr_db(ses, base[carrier] - base[mod])
        hi = line_snr_db(ses, base[carrier] + base[mod])
        env.append(0.5 * (lo + hi))
    dc = max(ses.dc, 1e-300)
    for fam in ("bpfo", "bpfi", "two_bsf", "ftf"):
        env.append(math.log10(max(_line_amplitude(ses, base[fam]) / dc, 1e-12)))
    # Peakiness of the envelope spectrum as a whole: many strong lines of any family raise it.
    env.append(math.log10(max(float(stats.kurtosis(ses.amplitude, fisher=False)), 1e-12)))
    values = np.concatenate([tf, np.asarray(env), octave_power_fractions(x, fs)])
    if not np.all(np.isfinite(values)):
        raise InputError("features are not finite (degenerate window)")
    return FeatureVector(values=values, names=feature_names())
