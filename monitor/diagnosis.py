"""One verdict per window: which part of the bearing is faulty, how sure, and why.

Pipeline of `diagnose_signal` (DESIGN.md "Data flow"; Randall & Antoni, MSSP 25 (2011) 485, §4 "semi-
automated procedure"):

1. sensor checks (`monitor.dsp.quality`): NaN/inf and a record too short for the resolution raise
   `InputError`; a flat or clipped sensor gives fault ``unknown`` with the reason, never a bearing fault;
2. shaft speed refined from the shaft-harmonic comb of the spectrum within ``speed_tolerance`` of the
   given one; defect frequencies from the geometry at that speed;
3. discrete components removed: the shaft-harmonic lines edited out of the spectrum (frequency-domain
   TSA subtraction; ``prewhiten="cepstral"`` for full cepstrum pre-whitening instead);
4. demodulation band by the fast kurtogram, bands at least ``min_band_factor``·(BPFI + fr) wide;
5. squared envelope spectrum of that band (calibrated, `monitor.dsp.envelope`);
6. the **assessors** score each fault, and the scores are fused into one verdict.

Fusion point (for the response-surface model and the classifiers of later issues)
--------------------------------------------------------------------------------
An assessor is any callable ``assessor(ctx: AnalysisContext) -> Assessment`` with attributes ``name`` and
``version``. ``ctx`` carries everything computed once per window (signal, fs, geometry, refined speed,
defect frequencies, rfft, kurtogram, envelope spectrum), so a classifier reuses the features rather than
recomputing them. An `Assessment` gives, per fault label, a **log-odds score against "healthy"** (nats; 0
= no opinion, negative = evidence for healthy) plus the evidence lines it used. `fuse` sums the scores of
all assessors (each multiplied by its ``weight``), adds the healthy reference 0, and takes a softmax: the
verdict is the most probable label and ``confidence`` its probability. The envelope assessor
(`EnvelopeAssessor`) is always first; pass more with ``diagnose_signal(..., assessors=[...])``, e.g. an RSM
assessor that compares the line amplitudes with the response surface's prediction, or a classifier
wrapper returning ``log(p_fault / p_healthy)``. Each assessor's ``name → version`` lands in
``model_versions``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol, Sequence

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from scipy import fft as sfft

from monitor.dsp.block import Block
from monitor.dsp.envelope import EnvelopeSpectrum, ses_from_rfft
from monitor.dsp.kurtogram import Kurtogram, kurtogram_from_rfft
from monitor.dsp.peaks import FamilyMatch, Line, floor_curve, match_family, refine_frequency
from monitor.dsp.quality import check_signal
from monitor.dsp.whitening import cepstral_prewhiten_rfft, remove_shaft_harmonics_rfft
from simulator.errors import InputError
from simulator.geometry import BearingGeometry
from simulator.kinematics import DefectFrequencies, defect_frequencies

SCHEMA_VERSION = "1"
FAULTS = ("outer_race", "inner_race", "ball", "cage")
Fault = Literal["healthy", "outer_race", "inner_race", "ball", "cage", "unknown"]
Severity = Literal["none", "low", "medium", "high", "unknown"]


class Evidence(BaseModel):
    """One matched spectral line behind a verdict."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field(description="line, e.g. 'bpfi*1' or 'bpfi*1-fr' (lower shaft sideband)")
    fault: str = Field(description="fault this line is evidence for")
    expected_hz: float
    found_hz: float
    amplitude: float = Field(description="squared-envelope-spectrum amplitude (units of the signal squared)")
    snr: float = Field(description="amplitude / robust local noise floor (linear)")
    snr_db: float


class Frequencies(BaseModel):
    """Defect frequencies in Hz at the refined shaft speed (standard BSF convention)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    ftf: float
    bpfo: float
    bpfi: float
    bsf: float
    two_bsf: float
    vc: float


class Assessment(BaseModel):
    """What one assessor says: per-fault log-odds against healthy (nats) and the lines it used."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    assessor: str
    version: str
    scores: dict[str, float]
    evidence: list[Evidence] = Field(default_factory=list)
    notes: dict[str, Any] = Field(default_factory=dict)


class Diagnosis(BaseModel):
    """The verdict for one window of one channel (JSON via ``model_dump(mode="json")``)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    fault: Fault
    confidence: float = Field(ge=0.0, le=1.0)
    shaft_hz: float | None = Field(description="refined shaft speed in Hz (None if not analysed)")
    shaft_hz_given: float | None = None
    frequencies: Frequencies | None = None
    evidence: list[Evidence] = Field(default_factory=list, description="lines of the verdict, strongest first")
    deciding_line: str | None = Field(default=None, description="the strongest line of the verdict")
    severity: Severity = "none"
    severity_index: float = Field(default=0.0, description="Σ fault-line amplitudes / envelope mean (modulation index)")
    probabilities: dict[str, float] = Field(default_factory=dict)
    reason: str = Field(default="", description="why, in words (always set for 'unknown')")
    band_hz: tuple[float, float] | None = Field(default=None, description="demodulation band")
    model_versions: dict[str, str] = Field(default_factory=dict)
    provenance: dict[str, Any] = Field(default_factory=dict)
    schema_version: str = SCHEMA_VERSION


class DiagnosisConfig(BaseModel):
    """Parameters of the analysis. Defaults are physical or statistical, not fitted to any data set."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    harmonics: int = Field(3, ge=1, le=10, description="harmonics matched per family")
    slip_tolerance: float = Field(0.03, gt=0, le=0.1, description="±relative search of each fundamental (slip 1–2 %)")
    speed_tolerance: float = Field(0.02, ge=0, le=0.1, description="±relative refinement of the given shaft speed")
    resolution_hz: float | None = Field(None, gt=0, description="required resolution; default FTF/4 (resolves ±FTF sidebands)")
    prewhiten: Literal["shaft", "cepstral", "none"] = "shaft"
    max_level: int = Field(6, ge=0, le=10, description="deepest kurtogram level")
    min_band_factor: float = Field(3.0, gt=0, description="demodulation band ≥ this × (BPFI + fr)")
    # A fundamental must clear 4× its floor: for Rayleigh noise P ≈ 1.5e-5 per bin, ≈ 1e-3 over a ±3 % search.
    gate_snr: float = Field(4.0, gt=1)
    # Lines count above 3× their floor (P ≈ 2e-3 per noise bin); evidence is the dB excess over that.
    line_snr: float = Field(3.0, gt=1)
    # Family evidence (dB excess summed over its lines) that makes a fault as likely as healthy.
    detect_db: float = Field(12.0, gt=0)
    # dB of evidence per nat of log-odds: 20·log10(e) ≈ 8.7 would treat amplitudes as likelihood ratios;
    # 4 dB/nat is sharper, because lines that clear the gate already carry most of the surprise.
    db_per_nat: float = Field(4.0, gt=0)
    sideband_weight: float = Field(0.5, ge=0, le=1, description="weight of a sideband relative to a harmonic")
    # Kurtogram maximum below this many standard deviations of the Gaussian-noise SK estimate → no band
    # is impulsive; the whole band above the lines is demodulated instead.
    sk_sigmas: float = Field(4.0, ge=0)


@dataclass(frozen=True)
class AnalysisContext:
    """Everything computed once per window, shared by all assessors (read-only)."""

    x: np.ndarray
    fs: float
    geometry: BearingGeometry
    shaft_hz_given: float
    shaft_hz: float
    freqs: DefectFrequencies
    spectrum: np.ndarray  # rfft of the mean-free record
    whitened: np.ndarray  # the same after pre-whitening (``config.prewhiten``): what the bands are cut from
    kurtogram: Kurtogram
    ses: EnvelopeSpectrum
    config: DiagnosisConfig
    extras: dict[str, Any] = field(default_factory=dict)


class Assessor(Protocol):
    name: str
    version: str
    weight: float

    def __call__(self, ctx: AnalysisContext) -> Assessment: ...


#: Families matched by the envelope assessor: label, defect-frequency key, sideband key and tag.
ENVELOPE_FAMILIES = (
    ("outer_race", "bpfo", None, ""),
    ("inner_race", "bpfi", "shaft_hz", "fr"),
    ("ball", "two_bsf", "ftf", "ftf"),
    ("cage", "ftf", None, ""),
)


class EnvelopeAssessor:
    """Scores each fault from its line family in the squared envelope spectrum.

    Family evidence E (dB) = Σ over harmonics of max(0, SNR_dB − line_dB) + sideband_weight · the same
    over sidebands, counted only if the fundamental clears ``gate_snr``. Log-odds against healthy:
    (E − detect_db) / db_per_nat. A cage verdict needs the FTF family alone: FTF lines also appear as
    modulation of race and ball faults, so cage is scored only when no race or ball family is detected.
    """

    name = "envelope"
    version = "1"
    weight = 1.0

    def __call__(self, ctx: AnalysisContext) -> Assessment:
        cfg = ctx.config
        f = ctx.freqs
        values = {"bpfo": f.bpfo, "bpfi": f.bpfi, "two_bsf": f.two_bsf, "ftf": f.ftf, "shaft_hz": ctx.shaft_hz}
        scores: dict[str, float] = {}
        evidence: list[Evidence] = []
        notes: dict[str, Any] = {}
        matches = {
            fault: match_family(
                ctx.ses.freqs_hz, ctx.ses.amplitude, key, values[key], harmonics=cfg.harmonics,
                tolerance=cfg.slip_tolerance, sideband_hz=values[sb_key] if sb_key else None,
                sideband_name=sb_tag, resolution_hz=ctx.ses.resolution_hz, floor=ctx.extras.get("ses_floor"),
            )
            for fault, key, sb_key, sb_tag in ENVELOPE_FAMILIES
        }
        detected: set[str] = set()
        explained = explain_families(matches, ctx.shaft_hz, ctx.ses.resolution_hz, cfg)
        for fault, *_ in ENVELOPE_FAMILIES:
            fe = explained[fault]
            notes[fault] = {"evidence_db": round(fe.evidence_db, 2), "slip": round(matches[fault].slip, 4),
                            "gated": fe.gated, "explained_away": list(fe.explained_away)}
            z = (fe.evidence_db - cfg.detect_db) / cfg.db_per_nat
            if fault == "cage" and detected:
                z = min(z, -cfg.detect_db / cfg.db_per_nat)
            scores[fault] = z
            if z > 0:
                detected.add(fault)
            evidence.extend(_as_evidence(fe.match, fault, cfg.line_snr) if fe.match.harmonics else [])
        return Assessment(assessor=self.name, version=self.version, scores=scores, evidence=evidence, notes=notes)


@dataclass(frozen=True)
class FamilyEvidence:
    """One family's lines after explaining away (`explain_families`) and its evidence in dB."""

    match: FamilyMatch  # the lines that count (no harmonics if the fundamental itself was explained away)
    explained_away: tuple[str, ...]
    gated: bool  # the fundamental cleared ``gate_snr``
    evidence_db: float


def gated_structure(matches: dict[str, FamilyMatch], shaft_hz: float, cfg: DiagnosisConfig
                    ) -> tuple[dict[str, float], dict[str, np.ndarray]]:
    """The families whose fundamental cleared the gate (name → its SNR) and the frequencies (Hz) of each
    one's structure h·f1 ± j·fr (h ≤ harmonics+1, |j| ≤ 2), against which `explain_families` tests the
    other families' lines."""
    gate = {k: m.harmonics[0].snr for k, m in matches.items() if m.harmonics[0].snr >= cfg.gate_snr}
    structure = {
        k: np.array([h * matches[k].harmonics[0].found_hz + j * shaft_hz
                     for h in range(1, cfg.harmonics + 2) for j in range(-2, 3)])
        for k in gate
    }
    return gate, structure


def explain_families(matches: dict[str, FamilyMatch], shaft_hz: float, resolution_hz: float,
                     cfg: DiagnosisConfig) -> dict[str, FamilyEvidence]:
    """Each family's evidence (dB) from its matched lines, with lines shared between families explained away.

    Evidence E = Σ max(0, SNR_dB − line_dB) over the harmonics + ``sideband_weight`` · the same over the
    sidebands; a family whose fundamental does not clear ``gate_snr`` counts its fundamental only.

    Explaining away: fault lines are modulated by the shaft (h·f ± j·fr, Randall & Antoni 2011 §2.2),
    and on a 6205 BPFO + fr = 4.58 fr lies within 3 % of 2·BSF = 4.71 fr, 3·BPFO = 10.75 fr within
    0.7 % of 2·BPFI = 10.83 fr. A line that coincides (within 2 resolution bins) with the structure
    h·f1 ± j·fr (h ≤ harmonics+1, |j| ≤ 2) of another family whose fundamental cleared the gate with a
    higher SNR is credited to that family only; a family whose fundamental is explained away is dropped.
    Used by `EnvelopeAssessor` and by `monitor.bandscan`.
    """
    line_db = 20.0 * math.log10(cfg.line_snr)
    gate, structure = gated_structure(matches, shaft_hz, cfg)
    explain_tol = 2.0 * resolution_hz
    out: dict[str, FamilyEvidence] = {}
    for fault, m in matches.items():
        own = m.harmonics[0].snr
        rivals = [structure[k] for k, snr in gate.items() if k != fault and snr > own]
        explained: list[str] = []
        harmonics, sidebands = m.harmonics, m.sidebands
        if rivals:
            # All the family's lines against all rival structure lines in one broadcast comparison (the
            # same float64 differences as one ``np.abs(r - found_hz)`` per line and rival, ~5 µs each).
            lines = m.harmonics + m.sidebands
            found = np.array([ln.found_hz for ln in lines])
            hit = (np.abs(np.concatenate(rivals)[:, None] - found) <= explain_tol).any(axis=0).tolist()
            if hit[0]:  # the fundamental is explained away: the family is dropped
                harmonics, sidebands, explained = (), (), [m.harmonics[0].name]
            else:
                nh = len(m.harmonics)
                harmonics = tuple(ln for ln, h in zip(m.harmonics, hit) if not h)
                sidebands = tuple(ln for ln, h in zip(m.sidebands, hit[nh:]) if not h)
                explained = [ln.name for ln, h in zip(lines, hit) if h]
        gated = bool(harmonics) and harmonics[0].snr >= cfg.gate_snr
        if gated:
            e_db = _excess(harmonics, line_db) + cfg.sideband_weight * _excess(sidebands, line_db)
        else:
            # Only the (weak) fundamental counts. (This was min(the full sum, the fundamental's term): the
            # full sum starts with that term and adds terms ≥ 0, so the minimum is always that term.)
            e_db = _excess(harmonics[:1], line_db)
        out[fault] = FamilyEvidence(FamilyMatch(m.name, m.expected_hz, harmonics, sidebands), tuple(explained),
                                    gated, float(e_db))
    return out


def _excess(lines: Sequence[Line], line_db: float) -> float:
    return float(sum(max(0.0, ln.snr_db - line_db) for ln in lines if math.isfinite(ln.snr)))


def _as_evidence(m: FamilyMatch, fault: str, line_snr: float) -> list[Evidence]:
    return [
        Evidence(name=ln.name, fault=fault, expected_hz=ln.expected_hz, found_hz=ln.found_hz,
                 amplitude=ln.amplitude, snr=ln.snr, snr_db=ln.snr_db)
        for ln in m.lines if ln.snr >= line_snr
    ]


def fuse(assessments: Sequence[Assessment], weights: Sequence[float]) -> dict[str, float]:
    """Softmax of the weighted sum of per-fault log-odds, with healthy as the 0 reference."""
    total = {k: 0.0 for k in FAULTS}
    for a, w in zip(assessments, weights):
        for k, v in a.scores.items():
            if k not in total:
                raise InputError(f"assessor {a.assessor} scored unknown fault {k!r}")
            total[k] += w * v
    logits = {"healthy": 0.0, **total}
    top = max(logits.values())
    ex = {k: math.exp(v - top) for k, v in logits.items()}
    s = sum(ex.values())
    return {k: v / s for k, v in ex.items()}


def required_duration_s(freqs: DefectFrequencies, resolution_hz: float | None) -> float:
    """Record length needed for the resolution: default FTF/4 so ±FTF sidebands fall ≥ 4 bins apart."""
    res = resolution_hz if resolution_hz is not None else freqs.ftf / 4.0
    return 1.0 / res


def diagnose_signal(
    x: np.ndarray, fs: float, geometry: BearingGeometry, shaft_hz: float, *,
    config: DiagnosisConfig | None = None, assessors: Sequence[Assessor] = (),
    provenance: dict[str, Any] | None = None, spectrum: np.ndarray | None = None,
) -> Diagnosis:
    """Diagnose one window of one channel.

    Parameters
    ----------
    x : ndarray, shape (n,)
        Acceleration samples (any units; not modified).
    fs : float
        Sample rate in Hz.
    geometry : BearingGeometry
        The monitored bearing.
    shaft_hz : float
        Shaft speed in Hz as given (tacho or nameplate); refined within ``config.speed_tolerance``.
    config : DiagnosisConfig, optional
    assessors : sequence of Assessor
        Extra assessors fused after the envelope assessor (see the module docstring).
    provenance : dict, optional
        Where the data came from (file, channel, ...), copied into the result.
    spectrum : ndarray, shape (n//2 + 1,), optional
        ``scipy.fft.rfft(x − mean(x))`` if the caller has it (`monitor.pipeline` shares it with the
        window's condition values); computed otherwise.

    Raises
    ------
    InputError
        Non-finite samples, bad fs or speed, or a record too short for the resolution.
    """
    cfg = config or DiagnosisConfig()
    x = np.asarray(x)
    if x.ndim != 1:
        raise InputError(f"expected one channel (1-D samples), got shape {x.shape}")
    if not (isinstance(fs, (int, float, np.floating, np.integer)) and math.isfinite(fs) and fs > 0):
        raise InputError(f"sample rate must be positive and finite, got {fs!r}")
    fs = float(fs)
    given = defect_frequencies(geometry, shaft_hz)  # validates the speed
    prov = {"n_samples": int(x.size), "fs_hz": fs, "duration_s": x.size / fs, "bearing": geometry.name,
            **(provenance or {})}
    versions = {"diagnosis": SCHEMA_VERSION, EnvelopeAssessor.name: EnvelopeAssessor.version}
    check = check_signal(x)
    if check.problem in ("nonfinite", "empty"):
        raise InputError(check.reason)
    need_s = required_duration_s(given, cfg.resolution_hz)
    if x.size / fs < need_s:
        raise InputError(
            f"record of {x.size / fs:.3g} s is too short: {need_s:.3g} s are needed for "
            f"{1 / need_s:.3g} Hz resolution at {shaft_hz * 60:.5g} rpm"
        )
    if given.bpfi * (cfg.harmonics + 1) >= 0.5 * fs / cfg.min_band_factor:
        raise InputError(
            f"fs = {fs:g} Hz is too low for BPFI {given.bpfi:.4g} Hz: the envelope band needs "
            f"> {2 * cfg.min_band_factor * given.bpfi * (cfg.harmonics + 1):.4g} Hz"
        )
    if not check.ok:
        return Diagnosis(fault="unknown", confidence=1.0, shaft_hz=None, shaft_hz_given=float(shaft_hz),
                         severity="unknown", reason=check.reason, model_versions=versions,
                         provenance={**prov, "sensor_problem": check.problem})
    if spectrum is not None and np.shape(spectrum) != (x.size // 2 + 1,):
        raise InputError(f"spectrum of shape {np.shape(spectrum)} is not the rfft of a {x.size}-sample window")
    ctx = analyse(x, fs, geometry, float(shaft_hz), cfg, spectrum)
    env = EnvelopeAssessor()
    all_assessors: list[Assessor] = [env, *assessors]
    results = [a(ctx) for a in all_assessors]
    probs = fuse(results, [getattr(a, "weight", 1.0) for a in all_assessors])
    fault = max(probs, key=probs.get)
    for a in all_assessors[1:]:
        versions[a.name] = a.version
    evidence = sorted((e for r in results for e in r.evidence if e.fault == fault), key=lambda e: -e.snr)
    f = ctx.freqs
    best = max((e for r in results for e in r.evidence), key=lambda e: e.snr, default=None)
    if best is not None:
        prov["strongest_line"] = f"{best.name} {best.found_hz:.1f} Hz {best.snr_db:.1f} dB"
    if fault == "healthy":
        reason = "no defect family stands out of the envelope noise floor" + (
            f" (strongest line {best.name} at {best.snr_db:.1f} dB)" if best else "")
        severity, sev_index = "none", 0.0
    else:
        sev_index = sum(e.amplitude for e in evidence if "+" not in e.name and "-" not in e.name) / ctx.ses.dc
        severity = _severity(sev_index)
        reason = f"{fault.replace('_', ' ')}: " + ", ".join(f"{e.name} {e.snr_db:.1f} dB" for e in evidence[:4])
    return Diagnosis(
        fault=fault, confidence=float(probs[fault]), shaft_hz=ctx.shaft_hz, shaft_hz_given=float(shaft_hz),
        frequencies=Frequencies(ftf=f.ftf, bpfo=f.bpfo, bpfi=f.bpfi, bsf=f.bsf, two_bsf=f.two_bsf, vc=f.vc),
        evidence=evidence, deciding_line=evidence[0].name if evidence else None, severity=severity,
        severity_index=float(sev_index), probabilities={k: float(v) for k, v in probs.items()}, reason=reason,
        band_hz=tuple(float(b) for b in ctx.ses.band_hz), model_versions=versions,
        provenance={**prov, "prewhiten": cfg.prewhiten, "band_rule": ctx.extras["band_rule"],
                    "kurtogram_level": ctx.kurtogram.level,
                    "kurtogram_sk": ctx.kurtogram.max_sk,
                    "assessor_notes": {r.assessor: r.notes for r in results},
                    "assessor_scores": {r.assessor: dict(r.scores) for r in results}},
    )


def diagnose_block(block: Block, geometry: BearingGeometry, shaft_hz: float, **kwargs: Any) -> Diagnosis:
    """`diagnose_signal` on a `monitor.dsp.block.Block`; its channel, t0, seq and processing go to provenance."""
    prov = {"channel": block.channel, "t0_ns": block.t0_ns, "t_end_ns": block.t_end_ns, "seq": block.seq,
            "units": block.units, "processing": list(block.processing), **kwargs.pop("provenance", {})}
    return diagnose_signal(block.samples, block.fs, geometry, shaft_hz, provenance=prov, **kwargs)


def _severity(index: float) -> Severity:
    """Severity from the modulation index (Σ fault lines / envelope mean). Provisional thresholds: an
    AM depth m gives 2m/(1 + m²/2), so 0.1 ≈ 5 % and 0.4 ≈ 20 % modulation of the band's envelope."""
    if index < 0.1:
        return "low"
    if index < 0.4:
        return "medium"
    return "high"


def analyse(x: np.ndarray, fs: float, geometry: BearingGeometry, shaft_hz: float,
            cfg: DiagnosisConfig, spectrum: np.ndarray | None = None) -> AnalysisContext:
    """Steps 2–5 of the pipeline (module docstring): the shared context every assessor reads;
    ``spectrum`` the rfft of x − mean(x) if the caller has it."""
    n = x.size
    if spectrum is None:
        xf = np.asarray(x, dtype=float)
        spectrum = sfft.rfft(xf - xf.mean())
    df = fs / n
    mag = np.abs(spectrum)
    # One robust floor of |X| (blocks of 48 bins) serves the speed comb and the shaft-line editing.
    mag_floor = floor_curve(mag, 48)
    fr = shaft_hz
    if cfg.speed_tolerance > 0:
        fr, _ = refine_frequency(np.arange(mag.size) * df, mag, shaft_hz, tolerance=cfg.speed_tolerance,
                                 harmonics=8, floor=mag_floor)
    freqs = defect_frequencies(geometry, fr)
    if cfg.prewhiten == "shaft":
        work = remove_shaft_harmonics_rfft(spectrum, n, fs, fr, floor=mag_floor)
    elif cfg.prewhiten == "cepstral":
        work = cepstral_prewhiten_rfft(spectrum, n)
    else:
        work = spectrum
    f_hi = max(freqs.bpfo, freqs.bpfi + fr, freqs.two_bsf + freqs.ftf)
    # The band must lie above the envelope lines it is to carry (Randall & Antoni 2011 §3.2: demodulate a
    # resonance excited by the impacts, not the low-frequency region where the fault and shaft lines
    # themselves sit): its lower edge above the highest line matched, (harmonics + 1)·f_hi.
    kg = kurtogram_from_rfft(work, n, fs, max_level=cfg.max_level,
                             min_bandwidth_hz=cfg.min_band_factor * (freqs.bpfi + fr),
                             min_low_hz=(cfg.harmonics + 1) * f_hi)
    f_max = envelope_top_hz(f_hi, cfg, df, fr)
    # For complex Gaussian noise the SK estimate of a band of m samples has a standard deviation of about
    # 2/sqrt(m) (Antoni, MSSP 20 (2006) 282, §4.1). Below sk_sigmas of them nothing is impulsive — e.g.
    # a fast fault whose rings overlap into a periodic signal (negative SK) — and the "best" band is only
    # the noisiest one; demodulate the whole band above the lines instead.
    m_best = (kg.band_hz[1] - kg.band_hz[0]) / df
    band, band_rule = kg.band_hz, "kurtogram"
    if kg.max_sk < cfg.sk_sigmas * 2.0 / math.sqrt(max(m_best, 1.0)):
        band, band_rule = ((cfg.harmonics + 1) * f_hi, 0.5 * fs), "wide (no significant spectral kurtosis)"
    ses = ses_from_rfft(work, n, fs, band, f_max_hz=f_max)
    # SES floor: blocks of 80 grid bins = 40 resolution bins (the grid is zero-padded ×2).
    ses_floor = floor_curve(ses.amplitude, 80)
    return AnalysisContext(np.asarray(x), fs, geometry, shaft_hz, fr, freqs, spectrum, work, kg, ses, cfg,
                           {"ses_floor": ses_floor, "band_rule": band_rule})


def envelope_top_hz(f_hi: float, cfg: DiagnosisConfig, resolution_hz: float, shaft_hz: float) -> float:
    """Highest envelope frequency the matching reads, Hz: the (harmonics + 1)-th multiple of the highest
    fundamental ``f_hi`` at the slip limit, plus the floor window above it (`match_family`: max(40
    resolution bins, 0.2·f0)) and a shaft sideband."""
    return ((cfg.harmonics + 1) * f_hi * (1 + cfg.slip_tolerance) + max(40 * resolution_hz, 0.2 * f_hi)
            + shaft_hz)
