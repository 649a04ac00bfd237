"""Diagnosis at varying speed: the same envelope diagnosis, run in the shaft-angle (order) domain.

At constant speed a defect line sits at a fixed frequency; through a run-up it smears over the speed range
and `monitor.analysis.diagnosis.diagnose_signal` goes blind. Resampled to uniform shaft angle, a "frequency" is an
order (events per revolution), the shaft runs at order 1, and BPFO, BPFI, 2·BSF, FTF are their fixed
multipliers: ``diagnose_signal(angle_signal, fs=samples_per_rev, geometry, shaft_hz=1.0)`` matches them
as it would at a constant 1 Hz, and the verdict is converted back to Hz at the mean speed.

Two ways to get there (``method``):

``"envelope"`` (default) — demodulate in time first (Randall & Antoni, MSSP 25 (2011) 485, §4.1: for
    strong speed variation the structural resonances the impacts excite stay fixed in Hz while they smear
    in orders, so choose the band and demodulate in time, then order-track the envelope). The band comes
    from the fast kurtogram of the *time* signal (`monitor.dsp.kurtogram`), restricted to bands above the
    defect lines at the highest speed and narrow enough that their envelope survives the angle resampling
    (below). Its complex envelope c(t) (the band's one-sided spectrum shifted to baseband — the analytic
    signal of Randall & Antoni §3.2) is resampled to angle (`monitor.dsp.orders.angle_resample`, real and
    imaginary parts), and re-modulated onto a fixed carrier order K: y(θ) = Re{c(θ)·e^{j2πKθ}}. Its
    squared envelope is |c(θ)|², exactly the time-domain squared envelope at each angle, so the unchanged
    `diagnose_signal` on y computes the calibrated squared envelope spectrum in orders, matches the
    families and fuses the assessors. (Speed refinement and shaft-line editing are switched off there: y
    carries no shaft harmonics, the band above the lines excluded them in time.)
``"angle"`` — resample the raw signal to angle and run `diagnose_signal` on it as is (the band chosen by
    the kurtogram in orders). Simple and fine for mild speed changes; through a big run-up the resonance
    spreads over orders f_res/f(t) and the angle-domain anti-alias filter (at the *lowest* speed) cuts it
    off at the low-speed end. docs/variable_speed.md compares the two on rig run-ups.

Speed sources (`shaft_speed`): a tachometer (pulse detection and PCHIP angle, `monitor.dsp.speed`), a
given `SpeedProfile`, or tacholess: a ridge followed through the short-time spectrum
(`monitor.dsp.speed.estimate_speed`) either of the shaft harmonics or of the bearing's varying-compliance
order VC = Nb·FTF/fr (the strongest low-frequency line of the virtual rig, and = BPFO, so present on a
healthy or an outer-race bearing); the reference with the higher mean ridge confidence wins.
`diagnose_auto` checks the variation and picks the path.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Callable, Literal, Sequence

import numpy as np
from scipy import fft as sfft
from scipy import ndimage

from monitor.analysis.diagnosis import Assessor, Diagnosis, DiagnosisConfig, Evidence, Frequencies, diagnose_signal
from monitor.dsp.envelope import band_bins
from monitor.dsp.kurtogram import kurtogram_from_rfft, tree_levels
from monitor.dsp.orders import angle_resample
from monitor.dsp.speed import SpeedProfile, estimate_speed, shaft_angle_from_tacho, speed_from_tacho, tacho_pulse_times
from simulator.errors import InputError
from simulator.geometry import BearingGeometry
from simulator.kinematics import defect_frequencies

Method = Literal["envelope", "angle"]
# The angle-resampling low-pass (8th-order Butterworth) is set 15 % above the complex envelope's half
# bandwidth: at 1/1.15 of the cut-off it attenuates by 10·log10(1 + 0.87^16) = 0.44 dB.
_LOWPASS_MARGIN = 1.15


@dataclass(frozen=True)
class ShaftSpeed:
    """The shaft speed of one record and where it came from.

    Attributes
    ----------
    profile : SpeedProfile
        Instantaneous speed in Hz with its confidence.
    angle_rad : ndarray, shape (n,)
        Shaft angle at each sample of the vibration record, non-decreasing.
    source : str
        ``"tacho"``, ``"profile"`` or ``"tacholess"``.
    reference : str
        For tacholess: the ridge followed (``"shaft"`` harmonics or the bearing's ``"vc"`` order).
    """

    profile: SpeedProfile
    angle_rad: np.ndarray
    source: str
    reference: str = ""
    details: dict[str, Any] = field(default_factory=dict)

    @property
    def confidence(self) -> float:
        return float(np.mean(self.profile.confidence)) if self.profile.confidence.size else 0.0

    @property
    def mean_hz(self) -> float:
        """Mean speed over the record (revolutions / duration, from the angle), Hz."""
        a = self.angle_rad
        return float((a[-1] - a[0]) / (2 * math.pi) * self.details["fs"] / (a.size - 1))

    def range_hz(self) -> tuple[float, float]:
        """Lowest (1st percentile) and highest instantaneous speed over the record, Hz (from the angle)."""
        inst = np.gradient(self.angle_rad) * self.details["fs"] / (2 * math.pi)
        return float(np.percentile(inst, 1)), float(np.max(inst))

    def summary(self) -> dict[str, Any]:
        lo, hi = self.range_hz()
        return {"source": self.source, "reference": self.reference, "mean_hz": round(self.mean_hz, 6),
                "min_hz": round(lo, 6), "max_hz": round(hi, 6), "variation": round(speed_variation(self.profile), 6),
                "confidence": round(self.confidence, 4),
                **{k: v for k, v in self.details.items() if k != "fs"}}


def speed_variation(profile: SpeedProfile, *, smooth_s: float = 0.5) -> float:
    """Robust relative speed variation: (95th − 5th percentile) / median of the speeds whose confidence is
    > 0 (a tacho glitch or a frame without a ridge does not count); a run-up keeps 90 % of its range.

    A tacholess profile is first smoothed by a running median over ``smooth_s``: its frame-to-frame
    jitter (the ridge moves by whole grid steps, ~0.3 % of the speed each, between neighbouring lines) is
    not a speed change. On the CWRU constant-speed records this takes the shaft ridge's apparent
    variation from 1–3 % down (docs/variable_speed.md); a real run-up or a fluctuation slower than
    ``smooth_s`` survives the median.
    """
    ok = profile.confidence > 0
    t, v = (profile.t_s[ok], profile.shaft_hz[ok]) if np.any(ok) else (profile.t_s, profile.shaft_hz)
    if v.size < 2:
        return 0.0
    if profile.method == "tacholess" and v.size >= 3:
        step = float(np.median(np.diff(t)))
        k = max(3, int(round(smooth_s / step)) | 1) if step > 0 else 3
        v = ndimage.median_filter(v, size=min(k, v.size - (1 - v.size % 2)), mode="nearest")
    lo, hi = np.percentile(v, [5, 95])
    return float((hi - lo) / np.median(v))


def speed_varies(profile: SpeedProfile, tolerance: float = 0.02) -> bool:
    """True if the speed varies by more than ``tolerance`` (relative, `speed_variation`) over the record.

    2 % default: at constant speed the envelope matcher's slip tolerance is ±3 % of each fundamental
    (`DiagnosisConfig.slip_tolerance`) and its third harmonic smears by 3× the variation, so beyond ~2 % a
    fixed-frequency spectrum starts losing the lines.
    """
    if not (0 < tolerance < 1):
        raise InputError(f"speed tolerance must be in (0, 1), got {tolerance!r}")
    return speed_variation(profile) > tolerance


def vc_order(geometry: BearingGeometry) -> float:
    """Varying-compliance frequency per shaft revolution, Nb·FTF/fr (= BPFO/fr)."""
    return defect_frequencies(geometry, 1.0).vc


Reference = Literal["shaft", "vc", "auto"]


def tacholess_speed(x: np.ndarray, fs: float, geometry: BearingGeometry, nominal_hz: float, *,
                    tolerance: float = 0.5, frame_s: float = 0.25,
                    reference: Reference = "shaft") -> tuple[SpeedProfile, str]:
    """Tacholess speed from a ridge followed by `estimate_speed` within ``nominal·(1 ± tolerance)``.

    ``reference``: ``"shaft"`` follows the shaft harmonics (5 of them; what a real machine shows, e.g. the
    CWRU rig); ``"vc"`` the bearing's varying-compliance order Nb·FTF/fr and its harmonics (3; the
    strongest low-frequency line of the virtual rig, whose shaft harmonics are weak: there the shaft
    ridge locks 7 % off, on a comb through VC); ``"auto"`` runs both and keeps the one with the higher
    mean ridge confidence. Returns the profile (shaft speed, Hz) and the reference used.
    """
    vc = vc_order(geometry)
    refs = {"shaft": (("shaft", 1.0, 5),), "vc": (("vc", vc, 3),), "auto": (("shaft", 1.0, 5), ("vc", vc, 3))}
    if reference not in refs:
        raise InputError(f"tacholess reference must be shaft, vc or auto, got {reference!r}")
    best: tuple[float, SpeedProfile, str] | None = None
    errors = []
    for ref, order, harmonics in refs[reference]:
        try:
            p = estimate_speed(x, fs, nominal_hz=nominal_hz * order, tolerance=tolerance, harmonics=harmonics,
                               frame_s=frame_s)
        except InputError as exc:
            errors.append(str(exc))
            continue
        p = SpeedProfile(p.t_s, p.shaft_hz / order, p.confidence, "tacholess")
        score = float(np.mean(p.confidence))
        if best is None or score > best[0]:
            best = (score, p, ref)
    if best is None:
        raise InputError("tacholess speed: " + "; ".join(errors))
    return best[1], best[2]


def shaft_speed(x: np.ndarray, fs: float, geometry: BearingGeometry, *, tacho: np.ndarray | None = None,
                tacho_fs: float | None = None, pulses_per_rev: int = 1, profile: SpeedProfile | None = None,
                nominal_hz: float | None = None, tolerance: float = 0.5,
                reference: Reference = "shaft") -> ShaftSpeed:
    """The shaft speed and angle of a record: from ``tacho`` if given, else ``profile``, else tacholess
    around ``nominal_hz`` (search ±``tolerance``, ridge ``reference``: see `tacholess_speed`).

    Parameters
    ----------
    x : ndarray, shape (n,)
        Vibration samples at ``fs`` Hz.
    tacho : ndarray, optional
        Tachometer samples at ``tacho_fs`` (default ``fs``), starting at the same instant as ``x``.
    pulses_per_rev : int
        Tacho pulses per revolution.
    profile : SpeedProfile, optional
        A known speed (time from the record's start).
    """
    x = np.asarray(x, dtype=float)
    n = x.size
    t = np.arange(n) / fs
    if tacho is not None:
        tfs = float(tacho_fs or fs)
        prof = speed_from_tacho(np.asarray(tacho, dtype=float), tfs, pulses_per_rev=pulses_per_rev)
        pulses = tacho_pulse_times(np.asarray(tacho, dtype=float), tfs)
        angle = shaft_angle_from_tacho(t, pulses, pulses_per_rev)
        details = {"pulses": int(pulses.size), "pulses_per_rev": int(pulses_per_rev)}
        src, ref = "tacho", ""
    elif profile is not None:
        prof, angle, details, src, ref = profile, profile.angle(t), {}, "profile", ""
    else:
        if nominal_hz is None:
            raise InputError("a speed source is needed: a tacho signal, a speed profile or a nominal speed")
        prof, ref = tacholess_speed(x, fs, geometry, nominal_hz, tolerance=tolerance, reference=reference)
        angle = prof.angle(t)
        details, src = {"search_tolerance": tolerance, "nominal_hz": nominal_hz}, "tacholess"
    if np.any(np.diff(angle) <= 0):
        raise InputError("the shaft angle does not advance through the record (a stopped or reversing shaft)")
    return ShaftSpeed(prof, np.asarray(angle, dtype=float), src, ref, {"fs": float(fs), **details})


def _band_from_kurtogram(x: np.ndarray, fs: float, geometry: BearingGeometry, f_min: float, f_max: float,
                         cfg: DiagnosisConfig) -> tuple[tuple[float, float], float, float]:
    """The time-domain demodulation band for the envelope-first path: the largest-SK band of the fast
    kurtogram whose lower edge is above (harmonics + 1)× the highest line at the top speed, at least
    ``min_band_factor``·(BPFI + fr) wide there, and at most ``fs / (margin · f_max/f_min)`` wide so that
    its complex envelope, resampled to angle, stays below the angle-domain Nyquist order at the top
    speed (`angle_resample` keeps orders ≤ max_order with max_order·f_max < fs/2). Returns band, SK, level.
    """
    n = x.size
    fq = defect_frequencies(geometry, f_max)
    f_hi = max(fq.bpfo, fq.bpfi + f_max, fq.two_bsf + fq.ftf)
    spectrum = sfft.rfft(x - x.mean())
    kg = kurtogram_from_rfft(spectrum, n, fs, max_level=cfg.max_level,
                             min_bandwidth_hz=cfg.min_band_factor * (fq.bpfi + f_max),
                             min_low_hz=(cfg.harmonics + 1) * f_hi)
    b_max = fs / (_LOWPASS_MARGIN * f_max / f_min) * 0.999
    half = (n - 1) // 2 + 1
    df = fs / n
    count = dict(tree_levels(cfg.max_level))
    best: tuple[float, float, tuple[float, float]] | None = None
    for level, sk, width in zip(kg.levels, kg.sk, kg.bandwidths_hz):
        if width > b_max or not np.any(np.isfinite(sk)):
            continue
        m = half // count[level]
        j = int(np.nanargmax(sk))
        if best is None or sk[j] > best[0]:
            best = (float(sk[j]), level, (j * m * df, min((j + 1) * m * df, 0.5 * fs)))
    if best is None:
        raise InputError(
            f"speed varies {f_max / f_min:.3g}:1 over the record: no demodulation band of at least "
            f"{cfg.min_band_factor * (fq.bpfi + f_max):.4g} Hz is narrow enough to order-track its envelope "
            f"at fs = {fs:g} Hz; analyse shorter windows")
    return best[2], best[0], best[1]


def _complex_envelope(x: np.ndarray, fs: float, band_hz: tuple[float, float]) -> tuple[np.ndarray, float]:
    """Complex envelope of a band at the full rate, shape (n,), and its half bandwidth in Hz.

    The band's bins of the one-sided spectrum ×2, centred on 0 Hz: |c|² is the squared envelope |x_a|² of
    the band (the convention of `monitor.dsp.envelope.squared_envelope`), c varies within ±B/2.
    """
    n = x.size
    spec = sfft.rfft(x - x.mean())
    i0, i1 = band_bins(n, fs, *band_hz)
    m = i1 - i0
    h = m // 2
    base = np.zeros(n, dtype=complex)
    base[: m - h] = 2.0 * spec[i0 + h: i1]
    base[n - h:] = 2.0 * spec[i0: i0 + h]
    return sfft.ifft(base), 0.5 * m * fs / n


def _remodulate(c: np.ndarray, spr_c: float, cut: float, carrier: float, spr: float) -> tuple[np.ndarray, float]:
    """y(θ) = Re{c_cut(θ)·e^{j2πKθ}} at ``spr`` samples/rev, built in the frequency domain.

    ``c`` (complex, ``spr_c`` samples/rev) is band-limited to ±``cut`` orders by a brick-wall on its DFT
    (the envelope's own convention, `monitor.dsp.envelope`), and its bins are placed around the carrier's
    bin of a record of the same number of revolutions at ``spr``: |y_a|² = |c_cut|², so the squared
    envelope, and its calibrated amplitude, are unchanged. Returns y (even length) and the carrier order
    as realised on the grid.
    """
    n = c.size
    revs = n / spr_c
    m = int(round(revs * spr)) // 2 * 2
    k_cut = int(math.floor(cut * revs))
    k_car = int(round(carrier * revs))
    if k_car + k_cut >= m // 2 or k_car - k_cut <= 0:
        raise InputError("order-domain envelope band does not fit the angular sample rate")
    spec = sfft.fft(c)
    z = np.zeros(m, dtype=complex)
    z[k_car: k_car + k_cut + 1] = spec[: k_cut + 1]
    z[k_car - k_cut: k_car] = spec[n - k_cut:]
    # Same samples per revolution ratio of lengths: ifft of length m needs the bins scaled by m/n.
    y = np.real(sfft.ifft(z * (m / n)))
    return y, k_car / revs


def _even(a: np.ndarray) -> np.ndarray:
    # An odd-length record lets the kurtogram's last band end half a bin above Nyquist, which the SES
    # rejects (monitor.dsp.kurtogram: half = (n-1)//2 + 1 bins for odd n): keep the angle record even.
    return a[: a.size - (a.size % 2)]


def diagnose_orders(x: np.ndarray, fs: float, geometry: BearingGeometry, speed: ShaftSpeed, *,
                    method: Method = "envelope", config: DiagnosisConfig | None = None,
                    assessors: Sequence[Assessor] = (), provenance: dict[str, Any] | None = None,
                    shaft_hz_given: float | None = None) -> Diagnosis:
    """Diagnose one record in the order domain (module docstring); the verdict in Hz at the mean speed.

    Parameters
    ----------
    x : ndarray, shape (n,)
        Acceleration samples at ``fs`` Hz.
    speed : ShaftSpeed
        From `shaft_speed`.
    method : ``"envelope"`` (time-domain demodulation, then angle) or ``"angle"`` (raw signal to angle).
    shaft_hz_given : float, optional
        The speed the caller gave (kept as ``shaft_hz_given``; default the mean speed).

    Returns
    -------
    Diagnosis
        ``shaft_hz``, ``frequencies`` and every evidence line in Hz at the mean speed (their order times
        the mean speed); ``band_hz`` the time-domain band (``"envelope"``) or the order band × the mean
        speed (``"angle"``); ``provenance["order_domain"]`` says which path, the speed source, range,
        variation and confidence, the angular sample rate and the band in orders.
    """
    cfg = config or DiagnosisConfig()
    x = np.asarray(x, dtype=float)
    if x.ndim != 1 or x.shape != speed.angle_rad.shape:
        raise InputError("the vibration record and the shaft angle must be 1-D and of the same length")
    f_min, f_max = speed.range_hz()
    mean_hz = speed.mean_hz
    fq1 = defect_frequencies(geometry, 1.0)
    f_hi_order = max(fq1.bpfo, fq1.bpfi + 1.0, fq1.two_bsf + fq1.ftf)
    info: dict[str, Any] = {"method": method, "speed": speed.summary()}
    if method == "envelope":
        band, sk, level = _band_from_kurtogram(x, fs, geometry, f_min, f_max, cfg)
        c, half_bw_hz = _complex_envelope(x, fs, band)
        # Resample c to angle keeping all of it: ±B/2 Hz is ±B/(2·f_min) orders at the lowest speed.
        max_order = _LOWPASS_MARGIN * half_bw_hz / f_min
        spr_c = 2.2 * max_order
        re = angle_resample(c.real, fs, speed.angle_rad, samples_per_rev=spr_c, max_order=max_order)
        im = angle_resample(c.imag, fs, speed.angle_rad, samples_per_rev=spr_c, max_order=max_order)
        # In orders the band is ±B/(2·f) wide, wider at low speed: its outer orders are occupied only while
        # the shaft is slow, which the kurtogram in orders reads as (very) impulsive and picks. Keep the
        # orders present at every speed, ±B/(2·f_max): a band uniformly occupied through the record.
        cut = half_bw_hz / f_max
        # Carrier above the envelope lines diagnose_signal looks for ((harmonics+1)·the highest line, the
        # lower edge its kurtogram allows) by 10 %; the band's top 2 % under the angle-domain Nyquist order
        # (an empty band above it would hold only interpolation noise, for the kurtogram to pick).
        carrier = 1.1 * (cfg.harmonics + 1) * f_hi_order + cut
        # diagnose_signal also needs (harmonics+1)·BPFI below spr/(2·min_band_factor) (its band rule).
        spr = max(2.0 * (carrier + cut) * 1.02, 1.02 * 2.0 * cfg.min_band_factor * (cfg.harmonics + 1) * fq1.bpfi)
        y, carrier = _remodulate(re.samples + 1j * im.samples, spr_c, cut, carrier, spr)
        inner_cfg = cfg.model_copy(update={"speed_tolerance": 0.0, "prewhiten": "none"})
        info.update({"band_hz": [float(band[0]), float(band[1])], "kurtogram_sk": sk, "kurtogram_level": level,
                     "carrier_order": carrier, "envelope_half_band_orders": cut, "samples_per_rev": spr})
        angle_signal = y
    elif method == "angle":
        max_order = 0.95 * 0.5 * fs / f_max
        spr = float(2 ** math.ceil(math.log2(max_order / 0.45)))
        a = angle_resample(x, fs, speed.angle_rad, samples_per_rev=spr, max_order=max_order)
        angle_signal = _even(a.samples)
        inner_cfg = cfg
        info.update({"samples_per_rev": spr, "max_order": max_order})
    else:
        raise InputError(f"order-domain method must be 'envelope' or 'angle', got {method!r}")
    info["revolutions"] = round(angle_signal.size / spr, 3)
    d = diagnose_signal(angle_signal, spr, geometry, 1.0, config=inner_cfg, assessors=assessors,
                        provenance=provenance)
    return _to_hz(d, mean_hz, shaft_hz_given, info, band if method == "envelope" else None, x, fs)


def _to_hz(d: Diagnosis, mean_hz: float, given: float | None, info: dict[str, Any],
           band_hz: tuple[float, float] | None, x: np.ndarray, fs: float) -> Diagnosis:
    """A Diagnosis made in orders (shaft at 1) converted to Hz at the mean speed."""
    def ev(e: Evidence) -> Evidence:
        return e.model_copy(update={"expected_hz": e.expected_hz * mean_hz, "found_hz": e.found_hz * mean_hz})

    prov = dict(d.provenance)
    info["band_orders"] = list(d.band_hz) if d.band_hz else None
    info["shaft_order_refined"] = d.shaft_hz
    prov["order_domain"] = info
    prov["overall_rms"] = float(np.sqrt(np.mean((x - x.mean()) ** 2)))
    # diagnose_signal saw an angle signal: its sample count/duration/fs are in revolutions, say so.
    for k_old, k_new in (("n_samples", "angle_samples"), ("fs_hz", "samples_per_rev"), ("duration_s", "revolutions")):
        if k_old in prov:
            prov[k_new] = prov.pop(k_old)
    prov.update({"n_samples": int(x.size), "fs_hz": fs, "duration_s": x.size / fs})
    if "strongest_line" in prov:
        best = max((e for e in d.evidence), key=lambda e: e.snr, default=None)
        prov["strongest_line"] = (f"{prov['strongest_line']} (orders)" if best is None else
                                  f"{best.name} {best.found_hz * mean_hz:.1f} Hz {best.snr_db:.1f} dB")
    freqs = d.frequencies
    if freqs is not None:
        freqs = Frequencies(**{k: v * mean_hz for k, v in freqs.model_dump().items()})
    band = band_hz if band_hz is not None else (tuple(b * mean_hz for b in d.band_hz) if d.band_hz else None)
    reason = d.reason + (f" [order domain ({info['method']}), speed {info['speed']['min_hz']:.4g}–"
                         f"{info['speed']['max_hz']:.4g} Hz from {info['speed']['source']}]")
    return d.model_copy(update={
        "shaft_hz": d.shaft_hz * mean_hz if d.shaft_hz is not None else None,
        "shaft_hz_given": float(given) if given is not None else mean_hz,
        "frequencies": freqs, "evidence": [ev(e) for e in d.evidence], "band_hz": band,
        "reason": reason, "provenance": prov,
    })


def diagnose_auto(x: np.ndarray, fs: float, geometry: BearingGeometry, shaft_hz: float | None = None, *,
                  tacho: np.ndarray | None = None, tacho_fs: float | None = None, pulses_per_rev: int = 1,
                  profile: SpeedProfile | None = None, tolerance: float = 0.02, search: float = 0.5,
                  min_confidence: float = 0.7, reference: Reference = "shaft", method: Method = "envelope",
                  config: DiagnosisConfig | None = None,
                  assessors: Sequence[Assessor] = (), provenance: dict[str, Any] | None = None,
                  constant_path: Callable[..., Diagnosis] | None = None) -> Diagnosis:
    """Diagnose one record, in the order domain if its speed varies by more than ``tolerance``.

    The speed comes from ``tacho`` (or ``profile``) if given, else from a tacholess ridge searched within
    ``shaft_hz·(1 ± search)``. A tacholess estimate switches to the order domain only if its mean ridge
    confidence reaches ``min_confidence`` (a wrong ridge would resample by a wrong angle: the constant-
    speed verdict at the given speed is the safer one, and the provenance says why it was kept). Otherwise
    `monitor.analysis.diagnosis.diagnose_signal` runs exactly as it would without this function, at ``shaft_hz``
    (or the tacho's mean speed when no speed is given); ``provenance["speed_check"]`` records the check.
    ``constant_path(x, fs, geometry, shaft_hz, provenance=...)`` replaces `diagnose_signal` there (the CLI
    passes the fused analysis of `monitor.analysis.pipeline`; its models know constant-speed records only).
    """
    x = np.asarray(x, dtype=float)
    prov = dict(provenance or {})
    if tacho is None and profile is None and shaft_hz is None:
        raise InputError("give the shaft speed, a tacho signal or a speed profile")
    check: dict[str, Any] = {"tolerance": tolerance}
    speed: ShaftSpeed | None = None
    try:
        speed = shaft_speed(x, fs, geometry, tacho=tacho, tacho_fs=tacho_fs, pulses_per_rev=pulses_per_rev,
                            profile=profile, nominal_hz=shaft_hz, tolerance=search, reference=reference)
    except (InputError, ValueError) as exc:
        if tacho is not None or profile is not None:
            raise
        # Tacholess is only a check here: a record too short for its STFT frames (or any numerical
        # refusal of the tracker) leaves the constant path, as without this function.
        check["tacholess_error"] = str(exc)
    path = "constant"
    if speed is not None:
        var = speed_variation(speed.profile)
        check.update({"source": speed.source, "reference": speed.reference, "variation": round(var, 5),
                      "confidence": round(speed.confidence, 4), "mean_hz": round(speed.mean_hz, 6)})
        if var > tolerance:
            if speed.source == "tacholess" and speed.confidence < min_confidence:
                check["kept_constant"] = (f"tacholess ridge confidence {speed.confidence:.2f} < "
                                          f"{min_confidence:.2f}: the estimated variation is not trusted")
            else:
                path = "order"
    check["path"] = path
    if path == "order":
        d = diagnose_orders(x, fs, geometry, speed, method=method, config=config, assessors=assessors,
                            provenance=prov, shaft_hz_given=shaft_hz)
        return d.model_copy(update={"provenance": {**d.provenance, "speed_check": check}})
    hz = shaft_hz if shaft_hz is not None else speed.mean_hz
    if constant_path is not None:
        d = constant_path(x, fs, geometry, hz, provenance=prov)
    else:
        d = diagnose_signal(x, fs, geometry, hz, config=config, assessors=assessors, provenance=prov)
    return d.model_copy(update={"provenance": {**d.provenance, "speed_check": check,
                                               "overall_rms": float(np.sqrt(np.mean((x - x.mean()) ** 2)))}})
