"""Named, versioned feature vectors of one vibration window: the ONE path shared by training and the live pipeline.

Every window is first brought to the analysis rate `ANALYSIS_FS` (12 kHz) so that every feature means
the same at any recording rate: a kurtosis or an octave-band fraction of a 48 kHz record would otherwise
see 4× the bandwidth of a 12 kHz one. The resampling is spectral (`to_analysis_rate`: the window's rfft
cut at 6 kHz, an ideal anti-alias low-pass), so the live pipeline hands in the rfft the diagnosis has
already taken of the same window instead of filtering the signal again. Rates below `ANALYSIS_FS` are
refused.

Groups (issue 5):

* **Time domain** (Samanta & Al-Balushi, MSSP 17 (2003) 317; Lei, He & Zi, MSSP 22 (2008) 419 — the
  statistics the paper's refs. 1–13 feed their ANNs/SVMs): RMS, peak, crest factor, kurtosis, skewness,
  shape and impulse factors. RMS and peak carry the signal's units and gain; the others are dimensionless.
* **Envelope domain**, normalised so they transfer across bearings, speeds and sensor gains. The squared
  envelope spectrum (`monitor.dsp.envelope`) of a wide band above the highest line read is matched by
  `monitor.dsp.peaks.match_family` for each family — BPFO, BPFI (±fr sidebands), 2·BSF (±FTF sidebands),
  FTF, BSF, and the shaft harmonics — at harmonics of the family's *order* of the shaft speed; each line is
  its SNR in dB over the robust local floor. Plus the lines' modulation index (amplitude / envelope
  mean, gain free) and the envelope spectrum's kurtosis.
* **Kurtogram** (`monitor.dsp.kurtogram`, Antoni 2007): maximum spectral kurtosis and its band's centre
  and width relative to fs.
* **Band energies**: fractions of the power in octave bands below the analysis Nyquist frequency.

Rules that keep training and inference identical: every value is a float in a fixed order given by
`feature_names()`; a model records `FEATURE_VERSION` and the names it was trained on and refuses a vector
of another version. Any change to a computation or to the list bumps `FEATURE_VERSION`.

The live path computes only the groups its model reads (``extract_features(groups=...)``, `groups_of`):
the shipped classifier reads the envelope group alone, and the other three (the kurtogram above all) were
a quarter of every window's feature time. A group left out is NaN in the vector, never a made-up value;
the groups computed are bit-identical either way.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import fft as sfft

from monitor.dsp.envelope import ses_from_rfft
from monitor.dsp.kurtogram import kurtogram_from_rfft
from monitor.dsp.peaks import match_family
from monitor.dsp.quality import finite_range
from simulator.errors import InputError
from simulator.geometry import BearingGeometry
from simulator.kinematics import defect_frequencies

#: 3: spectral resampling to the analysis rate (was polyphase FIR): values change only for windows
#: recorded at another rate than `ANALYSIS_FS`.
FEATURE_VERSION = "3"

#: Every window is analysed at this rate (Hz); see the module docstring.
ANALYSIS_FS = 12_000.0

#: Time-domain statistics, in this order.
TIME_FEATURES = ("rms", "peak", "crest", "kurtosis", "skewness", "shape_factor", "impulse_factor")

#: Envelope line families: name -> (harmonics read, sideband family or None).
FAMILIES = {
    "bpfo": (3, None),
    "bpfi": (3, "shaft"),
    "two_bsf": (3, "ftf"),
    "ftf": (3, None),
    "bsf": (2, None),
    "shaft": (3, None),
}

#: Families whose fundamental's modulation index is a feature.
MOD_INDEX_FAMILIES = ("bpfo", "bpfi", "two_bsf", "ftf")

#: Octave bands of the power spectrum: band k spans ANALYSIS_FS/2 · [2^-(k+1), 2^-k] (k = 0: 3–6 kHz).
N_OCTAVES = 6

#: Slip tolerance of a fundamental (relative): Randall & Antoni 2011 §2 quote 1–2 % slip; 3 % as the
#: diagnosis uses (`monitor.analysis.diagnosis.DiagnosisConfig.slip_tolerance`).
SLIP = 0.03

#: Range of an SNR feature in dB: below −10 dB a reading is a hole in the spectrum, not information; the
#: ceiling keeps a clean simulated line (hardly any noise) from values no real record has.
SNR_RANGE_DB = (-10.0, 60.0)

#: Kurtogram: deepest level (bandwidth fs/2^7 = 94 Hz at 12 kHz) and the narrowest band in units of
#: (BPFI + fr) — the same as the diagnosis (`DiagnosisConfig.max_level`, ``min_band_factor``).
KURTOGRAM_LEVEL = 6
KURTOGRAM_BAND_FACTOR = 3.0


#: The groups of the module docstring, in vector order.
FEATURE_GROUPS = ("time", "envelope", "kurtogram", "octave")


def group_names(group: str) -> tuple[str, ...]:
    """Names of one group's features, in vector order."""
    if group == "time":
        return TIME_FEATURES
    if group == "envelope":
        names = []
        for fam, (nh, sb) in FAMILIES.items():
            names += [f"env_{fam}_h{h}_snr_db" for h in range(1, nh + 1)]
            if sb is not None:
                names.append(f"env_{fam}_sb_{sb}_snr_db")
        names += [f"env_{fam}_h1_log_mod" for fam in MOD_INDEX_FAMILIES]
        names.append("env_log_kurtosis")
        return tuple(names)
    if group == "kurtogram":
        return ("kurtogram_log_sk", "kurtogram_center_rel", "kurtogram_width_rel")
    if group == "octave":
        return tuple(f"octave_{k}_power_frac" for k in range(N_OCTAVES))
    raise InputError(f"unknown feature group {group!r}: choose from {', '.join(FEATURE_GROUPS)}")


def feature_names() -> tuple[str, ...]:
    """Names of the features in vector order (for `FEATURE_VERSION`)."""
    return _FEATURE_NAMES


# The names follow from the module's constants alone: built once at import instead of per window (~7 µs).
_FEATURE_NAMES = tuple(n for g in FEATURE_GROUPS for n in group_names(g))
#: Each group's slice of the vector, for `extract_features` to fill.
_GROUP_SLICES: dict[str, slice] = {}
_start = 0
for _g in FEATURE_GROUPS:
    _GROUP_SLICES[_g] = slice(_start, _start + len(group_names(_g)))
    _start = _GROUP_SLICES[_g].stop
del _start, _g


def groups_of(names) -> tuple[str, ...]:
    """The groups (in vector order) that hold the features ``names``: what a model reading them needs
    computed. A name of no group raises `InputError`."""
    names = set(names)
    unknown = names - set(feature_names())
    if unknown:
        raise InputError(f"unknown feature names: {', '.join(sorted(unknown))}")
    return tuple(g for g in FEATURE_GROUPS if names & set(group_names(g)))


@dataclass(frozen=True)
class FeatureVector:
    """One window's features.

    Attributes
    ----------
    values : ndarray, shape (n_features,)
        float64, in the order of ``names``; finite in the ``groups`` computed, NaN in the others.
    names : tuple of str
        `feature_names()` of ``version``.
    version : str
        `FEATURE_VERSION` of the code that computed them.
    groups : tuple of str
        The `FEATURE_GROUPS` computed (all of them unless the caller asked for fewer).
    """

    values: np.ndarray
    names: tuple[str, ...]
    version: str = FEATURE_VERSION
    groups: tuple[str, ...] = FEATURE_GROUPS

    def as_dict(self) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.names, self.values)}

    def __getitem__(self, name: str) -> float:
        return float(self.values[self.names.index(name)])


def to_analysis_rate(x: np.ndarray, fs: float, spectrum: np.ndarray | None = None, *, samples: bool = True
                     ) -> tuple[np.ndarray | None, np.ndarray, float]:
    """The window at the analysis rate: ``(y, Y, fa)`` — samples, their rfft, and the rate in Hz.

    Spectral resampling: Y is the rfft of ``x − mean(x)`` (``spectrum`` if given: the caller's, e.g.
    `monitor.analysis.diagnosis.AnalysisContext.spectrum` of the same window) cut to its first m//2 + 1 bins and
    scaled by m/n, with m = round(n·`ANALYSIS_FS`/fs); y = irfft(Y, m). That is band-limited
    interpolation with an ideal low-pass at the new Nyquist frequency (no aliasing, no pass-band ripple).
    ``fa = m·fs/n`` is the exact rate of y (`ANALYSIS_FS` when n·ANALYSIS_FS/fs is an integer); y has
    zero mean. At ``fs == ANALYSIS_FS`` the window is returned as it is (its mean kept: every feature
    removes it), Y its rfft. ``fs`` below the
    analysis rate raises `InputError` (upsampling adds no information and fakes the top octaves).
    ``samples=False`` skips the inverse transform (y is None) for a caller that needs only Y.
    """
    if fs < ANALYSIS_FS * (1 - 1e-9):
        raise InputError(
            f"sample rate {fs:g} Hz is below the feature analysis rate {ANALYSIS_FS:g} Hz"
        )
    x = np.asarray(x, dtype=float)
    n = x.size
    if spectrum is None:
        spectrum = sfft.rfft(x - x.mean())
    elif spectrum.shape != (n // 2 + 1,):
        raise InputError(f"spectrum of shape {spectrum.shape} is not the rfft of a {n}-sample window")
    m = int(round(n * ANALYSIS_FS / fs))
    if m == n:
        return x, spectrum, float(fs)
    y_spec = spectrum[: m // 2 + 1] * (m / n)
    return (sfft.irfft(y_spec, m) if samples else None), y_spec, m * fs / n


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
    if rms <= 1e-12 * max(peak, 1e-300) or mean_abs <= 0:
        raise InputError("flat window: zero variance, no features can be computed")
    m2, m3, m4 = _central_moments(y)
    return np.array([rms, peak, peak / rms, m4 / (m2 * m2), m3 / m2**1.5, rms / mean_abs, peak / mean_abs])


def _central_moments(x: np.ndarray) -> tuple[float, float, float]:
    """Biased 2nd, 3rd and 4th central moments of ``x`` (what ``scipy.stats.kurtosis(bias=True)`` and
    ``skew`` divide): the same sums, without scipy.stats' per-call argument handling (~0.3 ms a call).
    Means as sum / size: what ndarray.mean computes (the same pairwise sum, one division), without its
    Python wrapper (~1.5 µs a call, four a call here)."""
    n = x.size
    d = x - x.sum() / n
    d2 = d * d
    return float(d2.sum() / n), float((d2 * d).sum() / n), float((d2 * d2).sum() / n)


def pearson_kurtosis(x: np.ndarray) -> float:
    """m4 / m2² of ``x`` (3 for a Gaussian; ``scipy.stats.kurtosis(x, fisher=False)``)."""
    m2, _, m4 = _central_moments(np.asarray(x, dtype=float))
    return m4 / (m2 * m2) if m2 > 0 else float("nan")


def octave_power_fractions(spectrum: np.ndarray) -> np.ndarray:
    """Fractions of the power of an `ANALYSIS_FS` window in octave bands, shape (`N_OCTAVES`,), from its
    rfft (of the mean-removed window: the one the features compute once).

    Band k spans ``ANALYSIS_FS/2 · [2^-(k+1), 2^-k]`` (k = 0 is the top octave, 3–6 kHz). Parseval on the
    rfft; the residue below the last band is left out, so the fractions sum to ≤ 1.
    """
    p = np.abs(spectrum) ** 2
    total = p[1:].sum()
    n_bins = p.size - 1
    out = np.empty(N_OCTAVES)
    for k in range(N_OCTAVES):
        hi = n_bins / 2**k
        lo = n_bins / 2 ** (k + 1)
        out[k] = p[int(lo) + 1 : int(hi) + 1].sum() / total
    return out


def min_window_s(geometry: BearingGeometry, shaft_hz: float) -> float:
    """Shortest window in s for the envelope features: the resolution fs/n must be ≤ FTF/4.

    The same bound as the diagnosis (`monitor.analysis.diagnosis.required_duration_s`): the ±FTF sidebands of
    2·BSF then fall ≥ 4 resolution bins from their carrier.
    """
    return 4.0 / defect_frequencies(geometry, shaft_hz).ftf


def _snr_db(snr: float) -> float:
    # min/max, not np.clip: the same value for a float, without numpy's ~5 µs per scalar call (29 a window)
    db = 20.0 * math.log10(snr) if snr > 0 else -math.inf
    return float(min(max(db, SNR_RANGE_DB[0]), SNR_RANGE_DB[1]))


def extract_features(x: np.ndarray, fs: float, geometry: BearingGeometry, shaft_hz: float, *,
                     spectrum: np.ndarray | None = None, groups: tuple[str, ...] = FEATURE_GROUPS) -> FeatureVector:
    """Feature vector of one window of one channel.

    Parameters
    ----------
    x : ndarray, shape (n,)
        Acceleration samples (any units; only ``rms`` and ``peak`` depend on them). Not modified.
    fs : float
        Sample rate in Hz, ≥ `ANALYSIS_FS`.
    geometry : BearingGeometry
        The monitored bearing (defect orders).
    shaft_hz : float
        Shaft speed in Hz (as refined by the diagnosis where one runs).
    spectrum : ndarray, shape (n//2 + 1,), optional
        ``scipy.fft.rfft(x − mean(x))`` if the caller has it (the diagnosis's); computed otherwise.
    groups : tuple of str
        The `FEATURE_GROUPS` to compute (default all; a model's are `groups_of` its feature names). The
        others are NaN; the window's checks (finite, not flat, long enough) apply whatever is asked.

    Returns
    -------
    FeatureVector
        ``feature_names()`` of `FEATURE_VERSION`.

    Raises
    ------
    InputError
        Non-finite or flat samples, fs below `ANALYSIS_FS`, a window shorter than `min_window_s`, lines
        above what the analysis band can hold.
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 1:
        raise InputError(f"expected a 1-D window, got shape {x.shape}")
    # The extremes also give the flat-window check below (np.ptp is max − min).
    extremes = finite_range(x) if x.size else (0.0, 0.0)  # empty: "too short" below
    if extremes is None:
        raise InputError("window holds NaN or inf samples")
    lo, hi = extremes
    if not (math.isfinite(fs) and fs > 0):
        raise InputError(f"sample rate must be positive and finite, got {fs!r}")
    freqs = defect_frequencies(geometry, shaft_hz)
    need_s = min_window_s(geometry, shaft_hz)
    if x.size / fs < need_s:
        raise InputError(
            f"window of {x.size / fs:.3g} s is too short for the envelope features at {shaft_hz:.4g} Hz "
            f"shaft speed: need at least {need_s:.3g} s"
        )
    unknown = [g for g in groups if g not in FEATURE_GROUPS]
    if unknown or not groups:
        raise InputError(f"feature groups {list(groups)}: choose one or more of {', '.join(FEATURE_GROUPS)}")
    y, spec, fa = to_analysis_rate(x, fs, spectrum, samples="time" in groups)
    n = int(round(x.size * fa / fs))  # samples at the analysis rate (y.size)
    values = {}
    if "time" in groups:
        values["time"] = time_features(y)
    elif hi - lo <= 0.0:  # the flat-window check of time_features, which did not run
        raise InputError("flat window: zero variance, no features can be computed")
    if "envelope" in groups:
        values["envelope"] = _envelope_features(spec, n, fa, freqs, shaft_hz)
    if "kurtogram" in groups:
        kg = kurtogram_from_rfft(spec, n, fa, max_level=KURTOGRAM_LEVEL,
                                 min_bandwidth_hz=KURTOGRAM_BAND_FACTOR * (freqs.bpfi + shaft_hz))
        values["kurtogram"] = np.array([math.log10(1.0 + max(kg.max_sk, 0.0)), kg.center_hz / fa,
                                        (kg.band_hz[1] - kg.band_hz[0]) / fa])
    if "octave" in groups:
        values["octave"] = octave_power_fractions(spec)
    for g, v in values.items():
        if not np.all(np.isfinite(v)):
            raise InputError(f"{g} features are not finite (degenerate window)")
    # NaN where a group was not computed; the computed groups copied into their slices (the same floats
    # as concatenating the groups, without building a NaN array per group left out).
    vec = np.full(len(_FEATURE_NAMES), np.nan)
    for g, v in values.items():
        vec[_GROUP_SLICES[g]] = v
    return FeatureVector(values=vec, names=_FEATURE_NAMES, groups=tuple(g for g in FEATURE_GROUPS if g in groups))


def _envelope_features(spec: np.ndarray, n: int, fa: float, freqs, shaft_hz: float) -> np.ndarray:
    """The envelope group (module docstring) from the window's rfft at the analysis rate."""
    res = fa / n
    base = {"ftf": freqs.ftf, "shaft": shaft_hz, "bpfo": freqs.bpfo, "bpfi": freqs.bpfi,
            "bsf": freqs.bsf, "two_bsf": freqs.two_bsf}
    # Highest line read (harmonic + sideband, at the slip limit) plus the floor window above it
    # (`match_family`: max(40 resolution bins, 0.2·f0)).
    f_top = max(nh * base[f] * (1 + SLIP) + (base[sb] if sb else 0.0) + max(40 * res, 0.2 * base[f])
                for f, (nh, sb) in FAMILIES.items())
    # Demodulation band: from above the highest line (so the band holds the resonances the impacts
    # excite, not the discrete lines themselves) to Nyquist. Wide on purpose: on CWRU records the
    # kurtogram's pick is often an edge band near Nyquist, and a wide band keeps the fault lines.
    low = 1.1 * f_top
    if low >= 0.5 * fa * 0.8:
        raise InputError(
            f"shaft speed {shaft_hz:.4g} Hz puts the envelope lines (to {f_top:.4g} Hz) too close to the "
            f"analysis Nyquist frequency {fa / 2:g} Hz"
        )
    ses = ses_from_rfft(spec, n, fa, (low, 0.5 * fa), f_max_hz=f_top)
    env: list[float] = []
    mods: dict[str, float] = {}
    dc = max(ses.dc, 1e-300)
    for fam, (nh, sb) in FAMILIES.items():
        m = match_family(ses.freqs_hz, ses.amplitude, fam, base[fam], harmonics=nh, tolerance=SLIP,
                         sideband_hz=base[sb] if sb else None, sideband_name=sb or "fr",
                         resolution_hz=ses.resolution_hz)
        if len(m.harmonics) != nh:
            raise InputError(f"envelope spectrum does not reach {nh} harmonics of {fam}")  # f_top guards
        env += [_snr_db(ln.snr) for ln in m.harmonics]
        if sb is not None:
            h1_sb = [ln for ln in m.sidebands if ln.name.startswith(f"{fam}*1")]
            # sum/len, not np.mean (~4 µs a call): np.mean adds the ≤ 7 values of a short list one after
            # the other from 0 (numpy's pairwise_sum, numpy/_core/src/umath/loops_utils.h.src: blocks of
            # fewer than 8 values) and divides by the count, so the same float.
            # No sideband in range (not reachable: f_top guards) is NaN, as np.mean of none is.
            db = [_snr_db(ln.snr) for ln in h1_sb]
            env.append(sum(db) / len(db) if db else math.nan)
        mods[fam] = m.harmonics[0].amplitude / dc
    env += [math.log10(max(mods[f], 1e-12)) for f in MOD_INDEX_FAMILIES]
    # Peakiness of the envelope spectrum as a whole: many strong lines of any family raise it.
    env.append(math.log10(max(pearson_kurtosis(ses.amplitude), 1e-12)))
    return np.asarray(env)
