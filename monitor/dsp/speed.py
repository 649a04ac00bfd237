"""Shaft speed: from a tachometer channel, or estimated from the vibration itself (tacholess).

Tacho: a Schmitt trigger between robust low/high levels finds the rising edges; each crossing is located to
a fraction of a sample by linear interpolation, so the speed of a 12 kHz once-per-rev tacho is good to
better than 0.1 % at 30 Hz. Shaft angle is the piecewise-cubic (PCHIP, monotone) interpolant through
``2π·k/ppr`` at the pulse times (Fyfe & Munck, MSSP 11 (1997) 187: cubic beats linear interpolation of the
angle). Tacholess: a multi-harmonic ridge of the shaft speed followed through the short-time spectrum by
dynamic programming (the idea of MATLAB's ``rpmtrack`` and of Urbanek et al., MSSP 38 (2013) 96), scored by
summing the spectrum at ``k·f`` for ``k = 1..K`` so that a weak fundamental is carried by its harmonics.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import interpolate, signal

from simulator.errors import InputError


@dataclass(frozen=True)
class SpeedProfile:
    """Instantaneous shaft speed sampled at times ``t_s``.

    Attributes
    ----------
    t_s : ndarray, shape (m,)
        Times in s from the start of the record, increasing.
    shaft_hz : ndarray, shape (m,)
        Shaft speed in rev/s at ``t_s``.
    confidence : ndarray, shape (m,)
        In [0, 1]: 1 for tacho pulses that pass the consistency check; for tacholess estimates, the
        ridge's prominence over the spectrum around it (0 = indistinguishable from noise).
    method : str
        ``"tacho"`` or ``"tacholess"``.
    """

    t_s: np.ndarray
    shaft_hz: np.ndarray
    confidence: np.ndarray
    method: str

    def at(self, t_s: np.ndarray | float) -> np.ndarray:
        """Speed in Hz at arbitrary times (linear interpolation, held constant beyond the ends)."""
        return np.interp(t_s, self.t_s, self.shaft_hz)

    @property
    def mean_hz(self) -> float:
        return float(np.mean(self.shaft_hz))

    def variation(self) -> float:
        """Relative speed variation over the record: (max − min) / mean."""
        return float((self.shaft_hz.max() - self.shaft_hz.min()) / self.shaft_hz.mean())

    def angle(self, t_s: np.ndarray) -> np.ndarray:
        """Shaft angle in rad at ``t_s``, by integrating the speed (trapezoid on a fine grid), 0 at t = 0."""
        grid = np.union1d(self.t_s, [0.0, float(np.max(t_s))])
        rev = np.concatenate([[0.0], np.cumsum(np.diff(grid) * 0.5 * (self.at(grid[1:]) + self.at(grid[:-1])))])
        return 2 * np.pi * np.interp(t_s, grid, rev)


def tacho_pulse_times(x: np.ndarray, fs: float, *, hysteresis: float = 0.2) -> np.ndarray:
    """Times in s of the rising edges of a tachometer signal.

    Parameters
    ----------
    x : ndarray, shape (n,)
        Tacho signal (any units; pulses may be positive- or negative-going: the sense is taken from the
        signal's skew, a pulse being the rarer level).
    fs : float
        Sample rate in Hz.
    hysteresis : float
        Half-width of the Schmitt trigger's dead band, as a fraction of the low-to-high level span.
    """
    x = np.asarray(x, dtype=float)
    if x.ndim != 1 or x.size < 4:
        raise InputError("tacho signal must be 1-D with at least 4 samples")
    if not np.all(np.isfinite(x)):
        raise InputError("tacho signal holds NaN or inf")
    lo, hi = np.percentile(x, [2, 98])
    if hi - lo <= 1e-12 * max(1.0, abs(hi)):
        raise InputError("tacho signal is flat: no pulses")
    mid = 0.5 * (lo + hi)
    # Pulses are the rarer level: if the signal spends most of its time high, the pulses go low.
    if np.mean(x > mid) > 0.5:
        x = -x
        lo, hi = -hi, -lo
        mid = -mid
    up, down = mid + hysteresis * (hi - lo), mid - hysteresis * (hi - lo)
    # Schmitt trigger: a rising edge counts only after the signal has been below `down` since the last one.
    above = x > up
    below = x < down
    state = np.zeros(x.size, dtype=np.int8)  # +1 armed-high, -1 armed-low, 0 undecided
    state[above] = 1
    state[below] = -1
    idx = np.flatnonzero(state)
    if idx.size == 0:
        return np.empty(0)
    s = state[idx]
    rises = idx[1:][(s[1:] == 1) & (s[:-1] == -1)]
    times = []
    for i in rises:
        # The crossing of `mid` between the last low-armed sample and the first high one, interpolated.
        j = i
        while j > 0 and x[j - 1] >= mid:
            j -= 1
        if j == 0:
            continue
        a, b = x[j - 1], x[j]
        frac = (mid - a) / (b - a) if b != a else 0.0
        times.append((j - 1 + frac) / fs)
    return np.asarray(times)


def speed_from_tacho(x: np.ndarray, fs: float, *, pulses_per_rev: int = 1) -> SpeedProfile:
    """Instantaneous shaft speed from a tachometer channel.

    The speed of each interval between pulses is placed at the interval's midpoint. Intervals more than 30 %
    away from the running median of their neighbours (a missed or a spurious pulse) get confidence 0 and
    are replaced by the median, so one glitch does not spike the speed.
    """
    if pulses_per_rev < 1:
        raise InputError(f"pulses per revolution must be ≥ 1, got {pulses_per_rev}")
    times = tacho_pulse_times(x, fs)
    if times.size < 3:
        raise InputError(f"tacho signal has {times.size} pulses; at least 3 are needed for a speed")
    dt = np.diff(times)
    med = signal.medfilt(dt, kernel_size=min(7, dt.size if dt.size % 2 else dt.size - 1)) if dt.size >= 3 else dt
    ok = np.abs(dt / med - 1.0) < 0.3
    dt = np.where(ok, dt, med)
    return SpeedProfile(
        t_s=0.5 * (times[1:] + times[:-1]),
        shaft_hz=1.0 / (dt * pulses_per_rev),
        confidence=ok.astype(float),
        method="tacho",
    )


def shaft_angle_from_tacho(times_s: np.ndarray, pulse_times_s: np.ndarray, pulses_per_rev: int = 1) -> np.ndarray:
    """Shaft angle in rad at ``times_s`` from the pulse times (PCHIP through 2π·k/ppr; 0 at the first pulse).

    Extrapolates linearly beyond the first and last pulses at the end intervals' speeds.
    """
    k = np.arange(pulse_times_s.size, dtype=float)
    phase = 2 * np.pi * k / pulses_per_rev
    f = interpolate.PchipInterpolator(pulse_times_s, phase, extrapolate=False)
    out = f(times_s)
    w0 = (phase[1] - phase[0]) / (pulse_times_s[1] - pulse_times_s[0])
    w1 = (phase[-1] - phase[-2]) / (pulse_times_s[-1] - pulse_times_s[-2])
    before, after = times_s < pulse_times_s[0], times_s > pulse_times_s[-1]
    out[before] = phase[0] + w0 * (times_s[before] - pulse_times_s[0])
    out[after] = phase[-1] + w1 * (times_s[after] - pulse_times_s[-1])
    return out


def estimate_speed(
    x: np.ndarray,
    fs: float,
    *,
    nominal_hz: float,
    tolerance: float = 0.5,
    harmonics: int = 5,
    frame_s: float = 0.25,
    max_slew_hz_per_s: float | None = None,
) -> SpeedProfile:
    """Tacholess instantaneous shaft speed from a vibration signal.

    Parameters
    ----------
    x : ndarray, shape (n,)
        Vibration (acceleration) samples.
    fs : float
        Sample rate in Hz.
    nominal_hz : float
        A rough shaft speed (name-plate or set point); the search band is ``nominal·(1 ± tolerance)``.
    tolerance : float
        Relative half-width of the search band.
    harmonics : int
        Shaft harmonics summed into each candidate's score.
    frame_s : float
        STFT frame length in s (frequency resolution ≈ 1/frame_s before interpolation); frames overlap 75 %.
    max_slew_hz_per_s : float, optional
        Largest plausible speed change rate; by default 2·nominal per second (a fast run-up).

    Returns
    -------
    SpeedProfile
        Speed at each frame centre with a confidence: the ridge score's prominence over the median score of
        the band, mapped to [0, 1] by ``1 − 1/prominence``.
    """
    x = np.asarray(x, dtype=float)
    if not (nominal_hz > 0 and 0 < tolerance < 1):
        raise InputError("nominal speed must be > 0 and the tolerance in (0, 1)")
    nper = int(round(frame_s * fs))
    if x.size < 2 * nper:
        raise InputError(f"record of {x.size / fs:.3g} s is too short for tacholess tracking with {frame_s} s frames")
    f_hi = nominal_hz * (1 + tolerance)
    if harmonics * f_hi >= fs / 2:
        harmonics = max(1, int(fs / 2 / f_hi) - 1)
    # Zero-padding ×8 interpolates the spectrum so candidate speeds are resolved finer than 1/frame_s.
    nfft = 8 * nper
    f, t, z = signal.stft(x - x.mean(), fs=fs, nperseg=nper, noverlap=3 * nper // 4, nfft=nfft, boundary=None, padded=False)
    mag = np.abs(z)
    df = f[1] - f[0]
    # Whiten across frequency by the running median of the mean spectrum, over one shaft-harmonic spacing:
    # the narrow harmonics are a minority in each window, so broadband resonances do not win the score.
    kernel = max(5, int(nominal_hz / df) | 1)
    floor = signal.medfilt(mag.mean(axis=1), kernel_size=kernel)
    mag = mag / np.maximum(floor[:, None], 1e-30)
    cand = np.arange(nominal_hz * (1 - tolerance), f_hi, df / harmonics)
    score = np.zeros((cand.size, t.size))
    for k in range(1, harmonics + 1):
        score += np.vstack([np.interp(k * cand, f, mag[:, j]) for j in range(t.size)]).T
    # Dynamic programming: maximise the summed score along a path whose per-frame jump is bounded.
    slew = max_slew_hz_per_s if max_slew_hz_per_s is not None else 2.0 * nominal_hz
    max_jump = max(1, int(np.ceil(slew * (t[1] - t[0] if t.size > 1 else frame_s) / (cand[1] - cand[0]))))
    acc = score[:, 0].copy()
    back = np.zeros((cand.size, t.size), dtype=np.int64)
    med = np.median(score, axis=0)
    for j in range(1, t.size):
        # Best predecessor within ±max_jump, with a small penalty on jumps to prefer smooth ridges.
        penalty = 0.01 * med[j] / max_jump
        best = np.full(cand.size, -np.inf)
        arg = np.zeros(cand.size, dtype=np.int64)
        for d in range(-max_jump, max_jump + 1):
            shifted = np.full(cand.size, -np.inf)
            if d >= 0:
                shifted[d:] = acc[: cand.size - d] if d else acc
            else:
                shifted[:d] = acc[-d:]
            shifted = shifted - penalty * abs(d)
            better = shifted > best
            best[better] = shifted[better]
            arg[better] = (np.arange(cand.size) - d)[better]
        acc = best + score[:, j]
        back[:, j] = arg
    path = np.empty(t.size, dtype=np.int64)
    path[-1] = int(np.argmax(acc))
    for j in range(t.size - 1, 0, -1):
        path[j - 1] = back[path[j], j]
    speed = cand[path]
    prominence = score[path, np.arange(t.size)] / np.maximum(med, 1e-30)
    confidence = np.clip(1.0 - 1.0 / np.maximum(prominence, 1.0), 0.0, 1.0)
    return SpeedProfile(t_s=t, shaft_hz=speed, confidence=confidence, method="tacholess")


@dataclass(frozen=True)
class CombSpeed:
    """The shaft speed found from the comb of its harmonics in a spectrum (`shaft_comb_speed`).

    Attributes
    ----------
    hz : float
        The comb's fundamental if one was found, else the nominal speed.
    nominal_hz : float
        The speed the search was centred on (nameplate, set point).
    found : bool
        A clear comb: at least half of the harmonics, the fundamental among them, stand ``line_db`` above
        their floor, their mean (each clipped to [0, ``cap_db``]) reaches ``min_mean_db``, and the
        fundamental is within 10 dB of the strongest line of the search range.
    mean_db : float
        That mean at the best fundamental.
    present, harmonics : int
        Harmonics above ``line_db``, of how many scored.
    runner_up_hz, runner_up_db : float
        The best comb more than 1 % away from the best one, and its mean: how distinct the speed is.
    search : float
        Relative half-width of the search.
    fitted : tuple of int
        The harmonics whose interpolated frequencies fixed ``hz`` (`fit_harmonic_comb`); empty when the
        grid's value stands (no comb, or fewer than two consistent lines).
    """

    hz: float
    nominal_hz: float
    found: bool
    mean_db: float
    present: int
    harmonics: int
    runner_up_hz: float
    runner_up_db: float
    search: float
    fitted: tuple[int, ...] = ()

    def to_json(self) -> dict:
        return {"hz": self.hz, "nominal_hz": self.nominal_hz, "found": self.found,
                "mean_db": round(self.mean_db, 2), "present": self.present, "harmonics": self.harmonics,
                "runner_up_hz": round(self.runner_up_hz, 4), "runner_up_db": round(self.runner_up_db, 2),
                "search": self.search, "fitted": list(self.fitted)}


def line_frequency(spectrum: np.ndarray, k: int, df: float) -> float | None:
    """The frequency (Hz) of a line whose largest bin is ``k`` in an unwindowed rfft, by Jacobsen's
    three-bin estimator, δ = Re[(X[k−1] − X[k+1]) / (2X[k] − X[k−1] − X[k+1])] (Jacobsen & Kootsookos, IEEE
    Signal Processing Magazine 24 (2007) 123): nearly unbiased for a rectangular window, where a parabola
    through the magnitudes is not. None where |δ| > 1 (no single line there)."""
    a, b, c = spectrum[k - 1], spectrum[k], spectrum[k + 1]
    den = 2.0 * b - a - c
    if den == 0:
        return None
    d = float(np.real((a - c) / den))
    return (k + d) * df if abs(d) <= 1.0 else None


def fit_harmonic_comb(spectrum: np.ndarray, snr_db: np.ndarray, df: float, shaft_hz: float, harmonics: int, *,
                      line_db: float = 9.54, drift: float = 0.003) -> tuple[float, tuple[int, ...]]:
    """The shaft speed through the interpolated frequencies of its harmonics, from the fundamental up.

    The grid of `shaft_comb_speed` places the comb to ±1 bin per harmonic, a few tenths of a per cent of
    the speed; the lines themselves fix it far better. Harmonic h (its largest bin within ±1 bin of
    h·fr) joins the least-squares fit f_h = h·fr (through the origin) only if it stands ``line_db`` over
    its floor and lies within max(0.35 bin, ``drift``·h·fr) of h times the fit so far. Taken from the
    fundamental up, the fit is not pulled by lines that merely come near the comb: an inner-race fault on a
    bearing whose BPFI is near an integer order (4.95 on a 6204) puts BPFI ± k·fr a per cent off k'·fr,
    a comb of its own that the grid cannot tell from the shaft's (each within a bin) but the fit rejects.
    ``drift`` allows for the speed's wander over a record. If the fit from the fundamental up takes
    fewer than two lines, it is run again from the next harmonic up.

    Returns (speed Hz, harmonics fitted); the grid's ``shaft_hz`` and () with fewer than two lines.
    """
    top = snr_db.size - 2
    # From the fundamental up; where that leaves fewer than two lines, from the next harmonic up: a weak
    # fundamental's interpolated frequency can be most of a bin off (synthetic seed 3026: 10 dB, 0.74
    # bin), and a fit started there rejected every harmonic after it, leaving the grid's 0.36 % error.
    first = 1
    while first < harmonics:
        fr, num, den, used = float(shaft_hz), 0.0, 0.0, []
        for h in range(first, harmonics + 1):
            c = int(round(h * fr / df))
            if c + 1 > top or c < 2:
                break
            k = c - 1 + int(np.argmax(snr_db[c - 1:c + 2]))
            if snr_db[k] < line_db:
                continue
            f = line_frequency(spectrum, k, df)
            if f is None or (used and abs(f - h * fr) > max(0.35 * df, drift * h * fr)):
                continue
            num, den = num + h * f, den + h * h
            fr = num / den
            used.append(h)
        if len(used) >= 2:
            return fr, tuple(used)
        if not used:
            break  # no line stands from here up
        first = used[0] + 1  # the line that started it, alone: start after it
    return float(shaft_hz), ()


def shaft_comb_speed(spectrum: np.ndarray, floor: np.ndarray, df: float, nominal_hz: float, *,
                     search: float = 0.08, harmonics: int = 8, line_db: float = 9.54, cap_db: float = 20.0,
                     min_mean_db: float = 6.0) -> CombSpeed:
    """The shaft speed within ``nominal_hz·(1 ± search)`` from the comb of its harmonics in a spectrum.

    Every rotating machine shows lines at the harmonics of its shaft speed (unbalance, misalignment,
    looseness: Randall, *Vibration-based Condition Monitoring*, Wiley 2011, §2.2), and a comb of several
    of them fixes the speed far better than any one line: the scale s of ``nominal·s`` is scanned on a
    grid on which the highest harmonic moves by half a bin, and scored by the mean over the harmonics of
    each one's SNR in dB (the largest bin within ±1 bin of h·s·nominal against ``floor``), clipped to
    [0, ``cap_db``]. The clip keeps a few strong lines of something else (a bearing's varying-compliance
    line and its harmonics, mains hum) from making a comb of their own: a comb must be *broad* — at least
    half of the harmonics ``line_db`` (3× in amplitude) above their floor.

    Parameters
    ----------
    spectrum, floor : ndarray, shape (k,)
        The rfft of the record (complex; unwindowed) and the robust floor of its magnitude
        (`monitor.dsp.peaks.floor_curve`), bins of ``df`` Hz. The speed found on the grid is refined
        through the lines' interpolated frequencies (`fit_harmonic_comb`).
    nominal_hz : float
        The given (nominal) speed, Hz.
    search : float
        Relative half-width of the search (0.08: a nameplate or set point a few per cent off).

    Returns
    -------
    CombSpeed
        ``found`` False: no clear comb; ``hz`` is then the nominal speed.
    """
    if not (np.isfinite(nominal_hz) and nominal_hz > 0 and 0 <= search < 0.5 and df > 0):
        raise InputError(f"comb search needs a positive speed and 0 <= search < 0.5, got {nominal_hz!r}, {search!r}")
    X = np.asarray(spectrum)
    if not np.iscomplexobj(X):
        raise InputError("the comb search needs the complex rfft (its lines are interpolated), not |X|")
    top = X.size - 2
    hmax = int(min(harmonics, (top * df * 0.9) // (nominal_hz * (1 + search))))
    if hmax < 2:
        return CombSpeed(float(nominal_hz), float(nominal_hz), False, 0.0, 0, max(hmax, 0), float(nominal_hz),
                         0.0, float(search))
    # Only the low bins the comb can reach are needed.
    reach = min(X.size, int((hmax + 1) * nominal_hz * (1 + search) / df) + 3)
    mag = np.abs(X[:reach])
    fl = np.asarray(floor[:reach], dtype=float)
    top = reach - 2
    h = np.arange(1, hmax + 1, dtype=float)
    n_grid = max(3, int(2 * np.ceil(search * nominal_hz * hmax / (0.5 * df))) + 1)
    scales = np.linspace(1.0 - search, 1.0 + search, n_grid)
    pos = np.clip(np.rint(np.outer(scales, h) * nominal_hz / df).astype(int), 1, top)
    a3 = np.maximum(np.maximum(mag[pos], mag[pos - 1]), mag[pos + 1])
    with np.errstate(divide="ignore", invalid="ignore"):
        db = 20.0 * np.log10(np.maximum(a3 / fl[pos], 1e-12))
    db = np.where(np.isfinite(db), db, 0.0)
    clipped = np.clip(db, 0.0, cap_db)
    score = clipped.mean(axis=1)
    best_score = float(score.max())
    # The ±1-bin max makes the score flat over a plateau of scales: take its centre.
    plateau = np.flatnonzero(score >= best_score - 1e-9)
    b = int(plateau[plateau.size // 2])
    present = int(np.sum(db[b] >= line_db))
    far = np.abs(scales - scales[b]) > 0.01
    if far.any():
        r = int(np.argmax(np.where(far, score, -np.inf)))
        runner_hz, runner_db = float(scales[r] * nominal_hz), float(score[r])
    else:
        runner_hz, runner_db = float(nominal_hz), 0.0
    # The fundamental must be there, and near the strongest line of the search range: unbalance puts the
    # largest line near the nominal speed at 1×fr on every machine, while a comb made of other lines'
    # harmonics (the rig's varying-compliance line Nb·FTF ≈ 3.2 fr and its multiples, read as the 3rd,
    # 6th, ... harmonics of a speed 5 % off) has at most a weak line at its fundamental (12 dB below).
    lo_i = max(1, int(np.floor(nominal_hz * (1 - search) / df)))
    hi_i = min(top, int(np.ceil(nominal_hz * (1 + search) / df)) + 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = mag[lo_i:hi_i] / fl[lo_i:hi_i]
    strongest_db = 20.0 * np.log10(max(float(np.nanmax(np.where(np.isfinite(ratio), ratio, 0.0))), 1e-12))
    # Within 10 dB of the strongest: an inner-race fault's lattice puts lines near fr too (BPFI − 4·fr is
    # 0.95 fr on a 6204), which may outgrow it.
    near_strongest = bool(db[b, 0] >= strongest_db - 10.0)
    found = (present >= (hmax + 1) // 2 and best_score >= min_mean_db and bool(db[b, 0] >= line_db)
             and near_strongest)
    hz, fitted = float(nominal_hz), ()
    if found:
        with np.errstate(divide="ignore", invalid="ignore"):
            snr_db = 20.0 * np.log10(np.maximum(mag / fl, 1e-12))
        hz, fitted = fit_harmonic_comb(X, np.where(np.isfinite(snr_db), snr_db, 0.0), df,
                                       float(scales[b] * nominal_hz), hmax, line_db=line_db)
    return CombSpeed(hz, float(nominal_hz), bool(found), best_score, present, hmax, runner_hz, runner_db,
                     float(search), fitted)
