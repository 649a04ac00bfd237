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
from typing import Any, Callable, Literal, Protocol, Sequence

import numpy as np
from pydantic import BaseModel, ConfigDict, Field
from scipy import fft as sfft

from monitor.dsp.block import Block
from monitor.dsp.envelope import EnvelopeSpectrum, ses_from_rfft
from monitor.dsp.families import (FamilySpec, block_floor, decoy_specs, family_evidence, family_specs,
                                  fundamental_window, line_excess, shaft_line_mask, shaft_lines_present,
                                  cage_confirmed_harmonics)
from monitor.dsp.kurtogram import Kurtogram, kurtogram_from_rfft
from monitor.dsp.peaks import FamilyMatch, Line, floor_curve, match_family
from monitor.dsp.speed import CombSpeed, shaft_comb_speed
from monitor.dsp.quality import check_signal
from monitor.dsp.whitening import cepstral_prewhiten_rfft, remove_discrete_lines_rfft, remove_shaft_harmonics_rfft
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
    # A nameplate speed or a drive's set point is often a few per cent off the true one (UESTC's nominal
    # speeds up to ~6 %): the comb of shaft harmonics is searched this far; without a clear comb, each
    # family searches its fundamental this much wider.
    speed_tolerance: float = Field(0.08, ge=0, le=0.2, description="±relative search of the true shaft speed")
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
    # A family must also beat the best decoy family of its structure, searched over the same bands and
    # windows, by this much: 6 dB is twice its amplitude excess (monitor.dsp.families, point 2).
    margin_db: float = Field(6.0, ge=0)
    # dB of evidence per nat of log-odds: 20·log10(e) ≈ 8.7 would treat amplitudes as likelihood ratios;
    # 4 dB/nat is sharper, because lines that clear the gate already carry most of the surprise.
    db_per_nat: float = Field(4.0, gt=0)
    sideband_weight: float = Field(0.5, ge=0, le=1, description="weight of a sideband relative to a harmonic")
    # Kurtogram maximum below this many standard deviations of the Gaussian-noise SK estimate → no band
    # is impulsive; the whole band above the lines is demodulated instead.
    sk_sigmas: float = Field(4.0, ge=0)
    # Demodulation bands start above this many times the highest fundamental (with its sideband): above
    # the fault and shaft lines themselves (Randall & Antoni 2011 §3.2), whose harmonics there are edited
    # out first (shaft lines and other discrete lines, monitor.dsp.whitening); a fast machine's resonance
    # may lie only a few times above BPFI.
    band_low_factor: float = Field(4.0, ge=1.0, le=10.0)
    # The shaft harmonics are masked within ±(1.5 bins + this × k·fr): the comb-refined speed's error and
    # its drift over a record (monitor.dsp.families.shaft_mask_bins).
    shaft_mask_accuracy: float = Field(0.002, ge=0, le=0.02)


@dataclass(frozen=True)
class BandSearch:
    """Every family and decoy family scored in every band of the kurtogram's tree (`search_bands`).

    Attributes
    ----------
    families, decoys : tuple of FamilySpec
    bands_hz : ndarray, shape (rows, 2)
    evidence_db : ndarray, shape (rows, families)
    fundamental_db : ndarray, shape (rows, families)
        SNR (dB) of each family's fundamental in each band.
    decoy_db : ndarray, shape (rows, decoys)
    null_db : ndarray, shape (families,)
        The best decoy of each family's structure over all bands: what the search reaches on nothing.
    best_row : ndarray of int, shape (families,)
        Each family's best band.
    """

    families: tuple[FamilySpec, ...]
    decoys: tuple[FamilySpec, ...]
    bands_hz: np.ndarray
    evidence_db: np.ndarray
    fundamental_db: np.ndarray
    decoy_db: np.ndarray
    null_db: np.ndarray
    best_row: np.ndarray

    @property
    def best_db(self) -> np.ndarray:
        return self.evidence_db[self.best_row, np.arange(len(self.families))]

    @property
    def significance_db(self) -> np.ndarray:
        """Each family's best evidence minus its null (dB)."""
        return self.best_db - self.null_db

    def to_json(self) -> dict:
        return {"bands": int(self.bands_hz.shape[0]), "decoys": len(self.decoys) // 3, "families": {
            f.name: {"evidence_db": round(float(self.best_db[j]), 2), "null_db": round(float(self.null_db[j]), 2),
                     "band_hz": [round(float(b), 1) for b in self.bands_hz[self.best_row[j]]]}
            for j, f in enumerate(self.families)}}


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
    ses: EnvelopeSpectrum  # the verdict's band: the best band of the most significant family, else the kurtogram's
    config: DiagnosisConfig
    extras: dict[str, Any] = field(default_factory=dict)
    speed: CombSpeed | None = None
    search: BandSearch | None = None
    #: the squared envelope spectra of the candidate bands (the kurtogram's and each significant family's best)
    candidates: tuple[EnvelopeSpectrum, ...] = ()
    #: relative search of each fundamental: the slip, plus the speed search when no shaft comb fixed the speed
    tolerance: float = 0.03

    def spectrum_of(self, band_hz: Sequence[float] | None) -> EnvelopeSpectrum:
        """The candidate spectrum of ``band_hz`` (Hz, as a `Diagnosis` or the envelope's notes give it,
        to 0.1 Hz), else the verdict's band `ses`."""
        band = tuple(round(float(b), 1) for b in (band_hz or ()))
        return next((c for c in self.candidates if tuple(round(b, 1) for b in c.band_hz) == band), self.ses)


class Assessor(Protocol):
    name: str
    version: str
    weight: float

    def __call__(self, ctx: AnalysisContext) -> Assessment: ...


#: The labels the envelope reports, and which family specs carry each (`monitor.dsp.families`).
LABEL_FAMILIES = {"outer_race": ("outer_race",), "inner_race": ("inner_race",), "ball": ("ball", "ball_bsf"),
                  "cage": ("cage",)}


class EnvelopeAssessor:
    """Scores each fault from its line family in the squared envelope spectra of the candidate bands.

    For every candidate band (`AnalysisContext.candidates`) the shaft harmonics are masked, every family is
    matched (`monitor.dsp.peaks.match_family`) and lines shared between families are explained away
    (`explain_families`); a family's evidence E is its best over the bands. Two conditions make a fault:
    E ≥ ``detect_db`` in the exact spectrum, and, over the band search, its evidence beats the best decoy
    family of its structure by ``margin_db`` (twice that without a shaft comb: significance S, `BandSearch`). Log-odds against healthy:
    min(E − detect_db, S − margin_db) / db_per_nat — positive only when both hold. A cage verdict needs the
    FTF family alone: FTF lines also appear as modulation of race and ball faults, so cage is scored only
    when no race or ball family is detected. Without a shaft comb (the speed not fixed), two families
    detected at speeds that disagree make the record ambiguous (``notes["speed_ambiguous"]``).
    """

    name = "envelope"
    version = "2"
    weight = 1.0

    def __call__(self, ctx: AnalysisContext) -> Assessment:
        cfg = ctx.config
        search = ctx.search
        names = [f.name for f in search.families]
        sig = dict(zip(names, search.significance_db.tolist()))
        null = dict(zip(names, search.null_db.tolist()))
        pinned = ctx.speed is None or ctx.speed.found or cfg.speed_tolerance == 0
        best: dict[str, tuple[FamilyEvidence, EnvelopeSpectrum]] = {}
        for ses in ctx.candidates:
            scored = score_band(ses, ctx.shaft_hz, search.families, cfg, ctx.tolerance, pinned)
            for name, fe in scored.items():
                if name not in best or fe.evidence_db > best[name][0].evidence_db:
                    best[name] = (fe, ses)
        scores: dict[str, float] = {}
        evidence: list[Evidence] = []
        notes: dict[str, Any] = {"families": {}}
        # Without a shaft comb the search is wider and only a few decoys fit beside the families' windows:
        # their best estimates the search's reach less well, so the margin over it doubles.
        margin = cfg.margin_db if pinned else 2.0 * cfg.margin_db
        notes["margin_db"] = margin
        detected: dict[str, float] = {}
        chosen: dict[str, str] = {}
        for label, fams in LABEL_FAMILIES.items():
            z_best, pick = -math.inf, fams[0]
            for fam in fams:
                fe = best[fam][0]
                evidence_db = fe.evidence_db
                lone = not pinned and sum(ln.snr >= cfg.line_snr for ln in fe.match.harmonics) < 2
                if lone:
                    # Without a fixed speed the fundamental is the largest bin of a ±11 % window and its
                    # sidebands are placed by it: a line there with two lines beside it is a modulated
                    # tone as often as a fault. A fault is a train of impacts, whose envelope spectrum is
                    # a comb of harmonics: with no second harmonic standing, only the fundamental counts.
                    fundamental_db = _excess(fe.match.harmonics[:1], 20.0 * math.log10(cfg.line_snr))
                    evidence_db = min(evidence_db, fundamental_db)
                z = min(evidence_db - cfg.detect_db, sig[fam] - margin) / cfg.db_per_nat
                # Slip: with the speed known, a fundamental's offset from its kinematic frequency is the
                # fault's slip plus the error of the nominal geometry, a Gaussian prior: −½(offset/σ)² nats.
                # The rolling elements slip behind the kinematic cage speed, never ahead of it, so slip
                # lowers FTF, BPFO = Z·FTF and the ball's spin and raises BPFI = Z·(fr − FTF) (Randall &
                # Antoni 2011 §2.1: 1–2 %): on that side σ is half the slip tolerance (−2 nats at the
                # window's edge). On the other side only the geometry's error moves the line (a contact
                # angle under axial load, a pitch or ball diameter a few tenths of a mm off: ~1 %), σ a
                # third of it: a comb 2.9 % below BPFI (−4.2 nats) is not an inner race, while an outer
                # race with 30 dB of lines 2.6 % above BPFO (a deep-groove bearing under a heavy axial
                # load) still is. Without a fixed speed each family carries its own: no prior.
                offset = (fe.match.harmonics[0].found_hz / fe.match.expected_hz - 1.0
                          if pinned and fe.match.harmonics and fe.match.expected_hz > 0 else 0.0)
                sigma = cfg.slip_tolerance * (0.5 if offset * SLIP_SIGN[fam] >= 0 else 1.0 / 3.0)
                slip_nats = 0.5 * (offset / sigma) ** 2
                z -= slip_nats
                notes["families"][fam] = {
                    "evidence_db": round(evidence_db, 2), "significance_db": round(sig[fam], 2),
                    "null_db": round(null[fam], 2), "slip": round(abs(offset), 4), "offset": round(offset, 4),
                    "slip_nats": round(slip_nats, 2), "lone_fundamental": lone, "gated": fe.gated,
                    "explained_away": list(fe.explained_away),
                    "band_hz": [round(b, 1) for b in best[fam][1].band_hz],
                    "found_hz": round(fe.match.harmonics[0].found_hz, 4) if fe.match.harmonics else None}
                if z > z_best:
                    z_best, pick = z, fam
            if label == "cage" and detected:
                z_best = min(z_best, -cfg.detect_db / cfg.db_per_nat)
            scores[label] = float(z_best)
            chosen[label] = pick
            if z_best > 0:
                detected[label] = z_best
            fe = best[pick][0]
            evidence.extend(_as_evidence(fe.match, label, cfg.line_snr) if fe.match.harmonics else [])
        if "cage" in detected:
            # Cage-rate lines with no race or ball family: the rolling-element set. A ball's defect carried
            # through the load zone by the cage puts the FTF comb in the envelope (Randall & Antoni 2011
            # §2.1), often more plainly than its own 2·BSF lines; a damaged cage puts the same comb there,
            # and nothing in the envelope tells the two apart. Reported as `ball` on the FTF lines
            # (notes["cage_lines"]): the part to inspect is the ball set and its cage, the action the same.
            scores["ball"], chosen["ball"] = scores["cage"], chosen["cage"]
            detected["ball"] = detected.pop("cage")
            scores["cage"] = -cfg.detect_db / cfg.db_per_nat
            evidence = [e.model_copy(update={"fault": "ball"}) if e.fault == "cage" else e
                        for e in evidence if e.fault != "ball"]
            notes["cage_lines"] = True
        # A family detected in another band than the strongest one, on whose lattice its fundamental lies
        # (h·f1 ± j·fr, at the speed the strongest family implies), is that family's lines seen again.
        if len(detected) > 1:
            top = max(detected, key=detected.get)
            top_spec = next(f for f in search.families if f.name == chosen[top])
            top_match = best[chosen[top]][0].match
            fr_top = ctx.shaft_hz if pinned else top_match.harmonics[0].found_hz / top_spec.order
            lattice = family_structure(top_match, top_spec, fr_top, cfg.harmonics)
            res = max(s.resolution_hz for s in ctx.candidates)
            for label in [k for k in detected if k != top]:
                m = best[chosen[label]][0].match
                if m.harmonics and np.any(np.abs(lattice - m.harmonics[0].found_hz) <= 2.0 * res):
                    scores[label] = min(scores[label], 0.0)
                    notes["families"][chosen[label]]["on_lattice_of"] = top
                    del detected[label]
        notes["chosen"] = chosen
        notes["detected"] = sorted(detected, key=lambda k: -detected[k])
        # Faults with a line family of their own, if weaker than a detection: a gated fundamental, half the
        # detection level of evidence (in an exact spectrum or in the band search) and above the decoys. A learned part may re-rank a detected fault
        # towards one of these (fusion: `fuse`), never towards a fault with no line at all.
        gate_db = 20.0 * math.log10(cfg.gate_snr)
        search_gated = {f.name: float(search.fundamental_db[search.best_row[j], j]) >= gate_db
                        for j, f in enumerate(search.families)}
        search_db = dict(zip(names, search.best_db.tolist()))
        notes["supported"] = sorted(label for label, fams in LABEL_FAMILIES.items() if label in detected or any(
            sig[f] >= 0 and ((best[f][0].gated and best[f][0].evidence_db >= 0.5 * cfg.detect_db)
                             or (search_gated[f] and search_db[f] >= 0.5 * cfg.detect_db)) for f in fams))
        if not pinned and len(detected) > 1:
            # Without a shaft comb each family found its own speed; two that disagree leave the fault open.
            speeds = {}
            for label in detected:
                spec = next(f for f in search.families if f.name == chosen[label])
                m = best[chosen[label]][0].match
                speeds[label] = m.harmonics[0].found_hz / spec.order
            ref = speeds[notes["detected"][0]]
            off = {k: v for k, v in speeds.items() if abs(v / ref - 1) > cfg.slip_tolerance}
            if off:
                notes["speed_ambiguous"] = "the lines fit " + " or ".join(
                    f"{k.replace('_', ' ')} at {60 * v:.0f} rpm" for k, v in speeds.items())
        bands = {label: tuple(best[chosen[label]][1].band_hz) for label in LABEL_FAMILIES}
        notes["bands_hz"] = {k: [round(b, 1) for b in v] for k, v in bands.items()}
        return Assessment(assessor=self.name, version=self.version, scores=scores, evidence=evidence, notes=notes)


@dataclass(frozen=True)
class FamilyEvidence:
    """One family's lines after explaining away (`explain_families`) and its evidence in dB."""

    match: FamilyMatch  # the lines that count (no harmonics if the fundamental itself was explained away)
    explained_away: tuple[str, ...]
    gated: bool  # the fundamental cleared ``gate_snr``
    evidence_db: float


def family_structure(match: FamilyMatch, spec: FamilySpec, shaft_hz: float, harmonics: int,
                     with_weights: bool = False):
    """Frequencies (Hz) a family found at ``match`` accounts for: h·f1 ± j·fr (h ≤ harmonics + 1, |j| ≤ 3,
    the shaft modulation a race's fault lines carry, Randall & Antoni 2011 §2.2: an inner race turning
    through the load zone has sidebands to the third and beyond) and h·f1 ± its own sideband spacing; for
    a family with FTF sidebands (a ball, carried by the cage), h·f1 ± j·FTF instead.
    With ``with_weights``, also each point's weight 2^−|j| (½ for its own sidebands): the lines of a real
    fault's lattice weaken away from its harmonics, so a lattice is judged by the lines near its centre."""
    f1 = match.harmonics[0].found_hz
    sb = spec.sideband_order * f1 / spec.order if spec.sideband_order else 0.0
    if spec.kind == "ftf":
        # A ball's lines are modulated by the cage carrying it through the load zone, not by the shaft:
        # its lattice is h·f1 ± j·FTF. With ±j·fr it would copy an inner race's (a 6205's BSF window
        # holds BPFI − 3·fr, whose ±j·fr reach BPFI itself) and take the inner race's lines.
        pts = [(h * f1 + j * sb, 2.0 ** -abs(j)) for h in range(1, harmonics + 2) for j in range(-3, 4)]
    else:
        pts = [(h * f1 + j * shaft_hz, 2.0 ** -abs(j)) for h in range(1, harmonics + 2) for j in range(-3, 4)]
        if sb:
            pts += [(h * f1 + s * sb, 0.5) for h in range(1, harmonics + 2) for s in (-1.0, 1.0)]
    freq = np.array([p[0] for p in pts])
    return (freq, np.array([p[1] for p in pts])) if with_weights else freq


def explain_families(matches: dict[str, FamilyMatch], specs: Sequence[FamilySpec], shaft_hz: float,
                     resolution_hz: float, cfg: DiagnosisConfig,
                     peaks: tuple[np.ndarray, np.ndarray] | None = None,
                     tolerance: float | None = None) -> dict[str, FamilyEvidence]:
    """Each family's evidence (dB) from its matched lines, with lines shared between families explained away.

    Evidence E = Σ max(0, SNR_dB − line_dB) over the harmonics + ``sideband_weight`` · the same over the
    sidebands; a family whose fundamental does not clear ``gate_snr`` counts its fundamental only.

    Explaining away, greedy: each family keeps only the lines that do not coincide (within 2 resolution
    bins) with the structure (`family_structure`) of a family taken before it whose fundamental cleared
    the gate, and is dropped if its fundamental is one of them. The families are taken in the order of how
    much of the spectrum their structure explains — the dB excess of the lines in ``peaks`` (frequencies,
    SNR dB) that lie on it, each weighted 2^−|j| by its distance j (in shaft sidebands) from the lattice's
    harmonics, and by up to half less as its fundamental's slip from the kinematic frequency approaches the
    search ``tolerance`` (default the slip tolerance) — else of the evidence of their harmonic series. Fault lines
    form a lattice h·f ± j·fr; a line of it picked as another family's fundamental (a 6204's 2·BSF window
    holds BPFI − fr; a 6205's 2·BSF window holds BPFO + fr) makes that family's own lattice a shifted
    copy, which explains less of what is there than the lattice centred on the true fault.
    """
    line_db = 20.0 * math.log10(cfg.line_snr)
    spec_of = {s.name: s for s in specs}
    # Ranked by the evidence of the harmonic series alone (gated), then by all lines: a family whose
    # sidebands happen to fall on another family's harmonics must not outrank it by their number.
    explain_tol = 2.0 * resolution_hz
    tolerance = cfg.slip_tolerance if tolerance is None else tolerance

    def rank(k: str) -> tuple[float, float]:
        m = matches[k]
        harm_db, gated = _family_db(m.harmonics, (), line_db, cfg)
        if not gated or k not in spec_of:
            return (0.0, 0.0)
        if peaks is None or peaks[0].size == 0:
            return (harm_db, _family_db(m.harmonics, m.sidebands, line_db, cfg)[0])
        st, w = family_structure(m, spec_of[k], shaft_hz, cfg.harmonics, with_weights=True)
        near = np.abs(peaks[0][:, None] - st[None, :]) <= explain_tol
        weight = np.where(near, w[None, :], 0.0).max(axis=1)
        # A lattice found at the edge of its slip window is the less likely one (slip is 1–2 %): up to
        # half its weight off at the edge.
        slip = abs(m.harmonics[0].found_hz / m.expected_hz - 1.0) if m.expected_hz > 0 else 0.0
        prior = 1.0 - 0.5 * min(1.0, slip / max(tolerance, 1e-9))
        return (prior * float(np.sum(weight * np.maximum(peaks[1] - line_db, 0.0))), harm_db)

    ranks = {k: rank(k) for k in matches}
    order = sorted(matches, key=lambda k: (-ranks[k][0], -ranks[k][1]))
    taken: list[np.ndarray] = []
    out: dict[str, FamilyEvidence] = {}
    for fault in order:
        m = matches[fault]
        harmonics, sidebands, explained = m.harmonics, m.sidebands, []
        if taken:
            lines = m.harmonics + m.sidebands
            found = np.array([ln.found_hz for ln in lines])
            hit = (np.abs(np.concatenate(taken)[:, None] - found) <= explain_tol).any(axis=0).tolist()
            if hit[0]:  # the fundamental is explained away: the family is dropped
                harmonics, sidebands, explained = (), (), [m.harmonics[0].name]
            else:
                nh = len(m.harmonics)
                harmonics = tuple(ln for ln, h in zip(m.harmonics, hit) if not h)
                sidebands = tuple(ln for ln, h in zip(m.sidebands, hit[nh:]) if not h)
                explained = [ln.name for ln, h in zip(lines, hit) if h]
        e_db, gated = _family_db(harmonics, sidebands, line_db, cfg)
        fm = FamilyMatch(m.name, m.expected_hz, harmonics, sidebands)
        if gated and fault in spec_of and spec_of[fault].label != "cage":
            taken.append(family_structure(fm, spec_of[fault], shaft_hz, cfg.harmonics))
        out[fault] = FamilyEvidence(fm, tuple(explained), gated, float(e_db))
    return out


def _family_db(harmonics: Sequence[Line], sidebands: Sequence[Line], line_db: float,
               cfg: DiagnosisConfig) -> tuple[float, bool]:
    """(evidence dB, gated) of a family's lines (the rule of `explain_families`)."""
    gated = bool(harmonics) and harmonics[0].snr >= cfg.gate_snr
    if gated:
        return _excess(harmonics, line_db) + cfg.sideband_weight * _excess(sidebands, line_db), True
    return _excess(harmonics[:1], line_db), False


def score_band(ses: EnvelopeSpectrum, shaft_hz: float, specs: Sequence[FamilySpec], cfg: DiagnosisConfig,
               tolerance: float, pinned: bool) -> dict[str, FamilyEvidence]:
    """Every family matched in one band's envelope spectrum, shaft harmonics masked, lines explained away.

    With the speed fixed (``pinned``) each fundamental is searched within ±``tolerance`` of the kinematic
    frequency and its sidebands sit at the known fr or FTF. Without it, the fundamental is searched in the
    wide window and the sidebands are placed at the spacing its own fundamental implies (fr = f1/order):
    a family then carries its own speed, and an inner race (±fr) and a ball (±FTF) found on the same line
    differ in their sidebands.
    """
    floor = floor_curve(ses.amplitude, 80)
    amp = ses.amplitude
    present: dict[int, bool] = {}
    if pinned:
        with np.errstate(divide="ignore", invalid="ignore"):
            snr_db = 20.0 * np.log10(np.maximum(amp, 1e-300) / np.maximum(floor, 1e-300))
        near = tuple(sorted({round(sp.order) for sp in specs if round(sp.order) >= 1}))
        present = {n: bool(v[0]) for n, v in shaft_lines_present(
            snr_db, ses.bin_hz, shaft_hz, ses.resolution_hz, near, line_db=20.0 * math.log10(cfg.line_snr),
            accuracy=cfg.shaft_mask_accuracy).items()}
        mask = shaft_line_mask(snr_db, ses.bin_hz, shaft_hz, ses.resolution_hz,
                               line_db=20.0 * math.log10(cfg.line_snr), accuracy=cfg.shaft_mask_accuracy)[0]
        for n, lo, hi, _ in cage_confirmed_harmonics(
                snr_db, ses.bin_hz, shaft_hz, ses.resolution_hz, tuple(specs), tolerance=tolerance,
                harmonics=cfg.harmonics, gate_db=20.0 * math.log10(cfg.gate_snr), accuracy=cfg.shaft_mask_accuracy):
            mask[lo:hi] = False  # a ball's line with its cage sidebands, not the shaft's
            present[n] = False
        amp = np.where(mask, np.minimum(amp, floor), amp)
    matches: dict[str, FamilyMatch] = {}
    for spec in specs:
        f0 = spec.order * shaft_hz
        line = LINE_NAME.get(spec.name, spec.name)
        # The fundamental's window (monitor.dsp.families.fundamental_window), as a centre and half-width.
        # The nearest-hypothesis clip only where the shaft harmonic it guards against shows a line here.
        o_lo, o_hi = fundamental_window(spec.order, tolerance,
                                        shaft_known=pinned and present.get(round(spec.order), False))
        centre, half = 0.5 * (o_lo + o_hi) * shaft_hz, 0.5 * (o_hi - o_lo) / (0.5 * (o_lo + o_hi))
        if pinned:
            sb = spec.sideband_order * shaft_hz if spec.sideband_order else None
            m = match_family(ses.freqs_hz, amp, line, centre, harmonics=cfg.harmonics, tolerance=half,
                             sideband_hz=sb, sideband_name=_SB_NAME[spec.kind], resolution_hz=ses.resolution_hz,
                             floor=floor)
        else:
            m = match_family(ses.freqs_hz, amp, line, centre, harmonics=cfg.harmonics, tolerance=half,
                             resolution_hz=ses.resolution_hz, floor=floor)
            if spec.sideband_order:
                f1 = m.harmonics[0].found_hz
                m = match_family(ses.freqs_hz, amp, line, f1, harmonics=cfg.harmonics, tolerance=1e-9,
                                 sideband_hz=spec.sideband_order * f1 / spec.order,
                                 sideband_name=_SB_NAME[spec.kind], resolution_hz=ses.resolution_hz, floor=floor)
        # The fundamental is expected at the kinematic frequency, whatever window it was searched in.
        first = m.harmonics[0]
        fund = Line(first.name, f0, first.found_hz, first.amplitude, first.floor, first.snr)
        matches[spec.name] = FamilyMatch(m.name, f0, (fund, *m.harmonics[1:]), m.sidebands)
    return explain_families(matches, specs, shaft_hz, ses.resolution_hz, cfg, spectrum_peaks(ses, amp, floor, cfg),
                            tolerance)


def spectrum_peaks(ses: EnvelopeSpectrum, amplitude: np.ndarray, floor: np.ndarray,
                   cfg: DiagnosisConfig) -> tuple[np.ndarray, np.ndarray]:
    """(frequencies Hz, SNR dB) of the local maxima of an envelope spectrum above ``line_snr`` × floor."""
    with np.errstate(divide="ignore", invalid="ignore"):
        snr = amplitude / floor
    core = snr[1:-1]
    i = np.flatnonzero((core >= cfg.line_snr) & (core >= snr[:-2]) & (core > snr[2:])) + 1
    return ses.freqs_hz[i], 20.0 * np.log10(snr[i])


_SB_NAME = {"plain": "fr", "fr": "fr", "ftf": "ftf"}
# The direction slip moves each family's fundamental from its kinematic frequency (`EnvelopeAssessor`).
SLIP_SIGN = {"outer_race": -1.0, "inner_race": 1.0, "ball": -1.0, "ball_bsf": -1.0, "cage": -1.0}
#: Line names of each family in the evidence (``bpfo*2``, ``bpfi*1-fr``, ``two_bsf*1+ftf``, ...).
LINE_NAME = {"outer_race": "bpfo", "inner_race": "bpfi", "ball": "two_bsf", "ball_bsf": "bsf", "cage": "ftf"}


def _excess(lines: Sequence[Line], line_db: float) -> float:
    return float(sum(max(0.0, ln.snr_db - line_db) for ln in lines if math.isfinite(ln.snr)))


def _as_evidence(m: FamilyMatch, fault: str, line_snr: float) -> list[Evidence]:
    return [
        Evidence(name=ln.name, fault=fault, expected_hz=ln.expected_hz, found_hz=ln.found_hz,
                 amplitude=ln.amplitude, snr=ln.snr, snr_db=ln.snr_db)
        for ln in m.lines if ln.snr >= line_snr
    ]


def fuse(assessments: Sequence[Assessment], weights: Sequence[float],
         candidates: Sequence[str] | None = None, clears: Sequence[bool] | None = None) -> dict[str, float]:
    """Softmax of the weighted sum of per-fault log-odds, with healthy as the 0 reference.

    ``candidates``: the faults the first assessment (the envelope: physics) detects (`EnvelopeAssessor`
    notes ``detected``). Every other assessment may add to a candidate's log-odds either way, but to any
    other fault only a negative amount: a learned part can re-rank the faults the physics detects, or make
    a fault less likely, never make a fault out of a record with no line of it, nor move a detected fault
    to one the physics only supports (judged by machine, that lost CWRU OR014 to `ball` and won nothing:
    docs/classifiers.md). None: no such rule (a plain sum).

    ``clears`` (per assessment): whether it may also take a fault the envelope detected down to healthy —
    the response surface may (it exists to tell the healthy varying-compliance line from an outer-race
    spall at BPFO, PAPER.md §2); a classifier may not (judged by machine, it lowered real faults on a bench
    it had not seen: docs/classifiers.md). Where the sum says healthy only because of such a part, its
    negative log-odds on the supported faults are left out — unless a part that may clear speaks against
    the same fault (then they agree, and both count).
    """
    def total_of(skip_negative: bool) -> dict[str, float]:
        # Faults a clearing part speaks against: there the other parts' negative votes count as well.
        cleared = {k for i, a in enumerate(assessments) if i > 0 and clears is not None and clears[i]
                   for k, v in a.scores.items() if v < 0}
        total = {k: 0.0 for k in FAULTS}
        for i, (a, w) in enumerate(zip(assessments, weights)):
            for k, v in a.scores.items():
                if k not in total:
                    raise InputError(f"assessor {a.assessor} scored unknown fault {k!r}")
                c = w * v
                if i > 0 and allowed is not None and k not in allowed:
                    c = min(c, 0.0)
                if (skip_negative and i > 0 and clears is not None and not clears[i] and k in allowed
                        and k not in cleared):
                    c = max(c, 0.0)
                total[k] += c
        return total

    allowed = None if candidates is None else set(candidates)
    total = total_of(False)
    if allowed and max(total.values()) <= 0.0:
        held = total_of(True)
        if max(held.values()) > 0.0:
            total = held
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
    on_context: Callable[[AnalysisContext], None] | None = None,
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
        ``scipy.fft.rfft(x − mean(x))`` if the caller has it (`monitor.analysis.pipeline` shares it with the
        window's condition values); computed otherwise.
    on_context : callable, optional
        Called with the window's `AnalysisContext` once it is analysed, before the assessors (its envelope
        spectra are what the Foxglove view shows, `monitor.io.foxglove`); not called for a window refused
        before its analysis (a sensor problem).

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
    if on_context is not None:
        on_context(ctx)
    env = EnvelopeAssessor()
    all_assessors: list[Assessor] = [env, *assessors]
    results = [a(ctx) for a in all_assessors]
    env_notes = results[0].notes
    candidates = env_notes.get("detected", [])
    probs = fuse(results, [getattr(a, "weight", 1.0) for a in all_assessors], candidates,
                 [True] + [bool(getattr(a, "clears", False)) for a in all_assessors[1:]])
    fault = max(probs, key=probs.get)
    for a in all_assessors[1:]:
        versions[a.name] = a.version
    evidence = sorted((e for r in results for e in r.evidence if e.fault == fault), key=lambda e: -e.snr)
    best = max((e for r in results for e in r.evidence), key=lambda e: e.snr, default=None)
    if best is not None:
        prov["strongest_line"] = f"{best.name} {best.found_hz:.1f} Hz {best.snr_db:.1f} dB"
    # The speed: the shaft comb's, or (no comb) the one the verdict's own lines imply.
    fr, speed_source = ctx.shaft_hz, _speed_source(ctx)
    if ctx.speed is not None and not ctx.speed.found and fault in LABEL_FAMILIES and evidence:
        fam = env_notes["chosen"][fault]
        spec = next(sp for sp in ctx.search.families if sp.name == fam)
        f1 = env_notes["families"][fam]["found_hz"]
        if f1:
            fr, speed_source = f1 / spec.order, f"from the {fault.replace('_', ' ')} lines (no shaft comb)"
    f = defect_frequencies(geometry, fr) if fr != ctx.shaft_hz else ctx.freqs
    band_hz = tuple(env_notes["bands_hz"][fault]) if fault in env_notes.get("bands_hz", {}) else ctx.ses.band_hz
    if fault == "healthy":
        reason = healthy_reason(env_notes, cfg)
        severity, sev_index = "none", 0.0
    else:
        dc = ctx.spectrum_of(band_hz).dc
        sev_index = sum(e.amplitude for e in evidence if "+" not in e.name and "-" not in e.name) / dc
        severity = _severity(sev_index)
        what = ("ball (cage-rate lines: a ball carried by the cage, or the cage)"
                if fault == "ball" and env_notes.get("cage_lines") else fault.replace("_", " "))
        reason = f"{what}: " + ", ".join(f"{e.name} {e.snr_db:.1f} dB" for e in evidence[:4])
    return Diagnosis(
        fault=fault, confidence=float(probs[fault]), shaft_hz=fr, shaft_hz_given=float(shaft_hz),
        frequencies=Frequencies(ftf=f.ftf, bpfo=f.bpfo, bpfi=f.bpfi, bsf=f.bsf, two_bsf=f.two_bsf, vc=f.vc),
        evidence=evidence, deciding_line=evidence[0].name if evidence else None, severity=severity,
        severity_index=float(sev_index), probabilities={k: float(v) for k, v in probs.items()}, reason=reason,
        band_hz=tuple(float(b) for b in band_hz), model_versions=versions,
        provenance={**prov, "prewhiten": cfg.prewhiten, "band_rule": ctx.extras["band_rule"],
                    "kurtogram_level": ctx.kurtogram.level,
                    "kurtogram_sk": ctx.kurtogram.max_sk,
                    "speed": {"source": speed_source, "search": cfg.speed_tolerance,
                              **({"comb": ctx.speed.to_json()} if ctx.speed is not None else {})},
                    "band_search": ctx.search.to_json(),
                    "assessor_notes": {r.assessor: r.notes for r in results},
                    "assessor_scores": {r.assessor: dict(r.scores) for r in results}},
    )


def _speed_source(ctx: AnalysisContext) -> str:
    """How the shaft speed used was found, in words."""
    if ctx.speed is None:
        return "given"
    if ctx.speed.found:
        return (f"shaft comb ({ctx.speed.present}/{ctx.speed.harmonics} harmonics, {ctx.speed.mean_db:.1f} dB) "
                f"within ±{ctx.speed.search:.0%} of the given speed")
    return f"given (no shaft comb within ±{ctx.speed.search:.0%}; each family searched ±{ctx.tolerance:.0%})"


def healthy_reason(notes: dict[str, Any], cfg: DiagnosisConfig) -> str:
    """Why a record is called healthy: the family that came closest, against both of its bars."""
    fams = notes.get("families", {})
    if not fams:
        return "no defect family stands out of the envelope noise floor"
    margin = notes.get("margin_db", cfg.margin_db)
    name, top = max(fams.items(), key=lambda kv: min(kv[1]["evidence_db"] - cfg.detect_db,
                                                      kv[1]["significance_db"] - margin))
    label = {"ball_bsf": "ball (BSF)"}.get(name, name.replace("_", " "))
    lone = ("; its fundamental's alone: no second harmonic stands and no comb fixed the speed"
            if top.get("lone_fundamental") else "")
    reason = (f"no defect family stands out: the closest, {label}, has {top['evidence_db']:.1f} dB of line "
              f"evidence (needs {cfg.detect_db:g}{lone}) and {top['significance_db']:+.1f} dB over the best "
              f"decoy family (needs {margin:+g})")
    if top["evidence_db"] >= cfg.detect_db and top["significance_db"] >= margin and top.get("slip_nats", 0) > 0:
        # Both bars cleared: the slip prior is what held it back (EnvelopeAssessor), and the reason says so.
        side = "above" if top["offset"] > 0 else "below"
        why = ("the side slip moves a fault to" if top["offset"] * SLIP_SIGN[name] >= 0
               else "where slip never moves a fault")
        reason += (f", but its fundamental lies {100 * abs(top['offset']):.1f} % {side} its kinematic frequency, "
                   f"{why} ({top['slip_nats']:.1f} nats against it)")
    return reason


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
    speed = None
    fr = float(shaft_hz)
    tolerance = cfg.slip_tolerance
    if cfg.speed_tolerance > 0:
        speed = shaft_comb_speed(spectrum, mag_floor, df, shaft_hz, search=cfg.speed_tolerance)
        fr = speed.hz
        if not speed.found:
            tolerance = cfg.slip_tolerance + cfg.speed_tolerance
    pinned = speed is None or speed.found
    freqs = defect_frequencies(geometry, fr)
    widen = tolerance - cfg.slip_tolerance  # the speed's own uncertainty, when no comb fixed it
    f_hi = max(freqs.bpfo, freqs.bpfi + fr, freqs.two_bsf + freqs.ftf) * (1 + widen)
    if cfg.prewhiten == "shaft":
        work = remove_shaft_harmonics_rfft(spectrum, n, fs, fr, floor=mag_floor) if pinned else spectrum
        # Discrete lines in the bands the envelope is taken from (an inverter's carrier, gear mesh), except
        # combs spaced like a defect family (a fault without slip).
        windows = {f.name: tuple(o * fr for o in fundamental_window(f.order, tolerance, shaft_known=pinned))
                   for f in family_specs(geometry)}
        work = remove_discrete_lines_rfft(work, n, fs, low_hz=cfg.band_low_factor * f_hi, floor=mag_floor,
                                          keep_spacings_hz=tuple(windows.values()),
                                          shaft_spacing_hz=(fr * (1 - cfg.speed_tolerance), fr * (1 + cfg.speed_tolerance)))
    elif cfg.prewhiten == "cepstral":
        work = cepstral_prewhiten_rfft(spectrum, n)
    else:
        work = spectrum
    # The band must lie above the envelope lines it is to carry (Randall & Antoni 2011 §3.2: demodulate a
    # resonance excited by the impacts, not the low-frequency region where the fault and shaft lines
    # themselves sit): its lower edge above them, band_low_factor·f_hi.
    f_max = envelope_top_hz(f_hi, cfg, df, fr, tolerance)
    kg = kurtogram_from_rfft(work, n, fs, max_level=cfg.max_level,
                             min_bandwidth_hz=cfg.min_band_factor * (freqs.bpfi + fr),
                             min_low_hz=cfg.band_low_factor * f_hi, envelope_hz=f_max,
                             envelope_min_hz=2.0 * f_hi)
    # For complex Gaussian noise the SK estimate of a band of m samples has a standard deviation of about
    # 2/sqrt(m) (Antoni, MSSP 20 (2006) 282, §4.1). Below sk_sigmas of them nothing is impulsive — e.g.
    # a fast fault whose rings overlap into a periodic signal (negative SK) — and the "best" band is only
    # the noisiest one; demodulate the whole band above the lines instead.
    m_best = (kg.band_hz[1] - kg.band_hz[0]) / df
    band, band_rule = kg.band_hz, "kurtogram"
    if kg.max_sk < cfg.sk_sigmas * 2.0 / math.sqrt(max(m_best, 1.0)):
        band, band_rule = (cfg.band_low_factor * f_hi, 0.5 * fs), "wide (no significant spectral kurtosis)"
    first = ses_from_rfft(work, n, fs, band, f_max_hz=f_max)
    search = search_bands(kg, geometry, fr, cfg, tolerance, pinned)
    # Candidate bands for the exact spectra: the kurtogram's (or the wide band), and the best band of each
    # of the (at most two) families that stand highest above their decoys in the search.
    cand = [tuple(band)]
    order = np.argsort(-search.significance_db)
    for j in order[:2]:
        if search.significance_db[j] <= 0:
            break
        b = tuple(float(v) for v in search.bands_hz[search.best_row[j]])
        if b not in cand:
            cand.append(b)
    spectra = (first, *(ses_from_rfft(work, n, fs, b, f_max_hz=f_max) for b in cand[1:]))
    # The verdict's band: the most significant family's, if any family stands above its decoys.
    ses = spectra[1] if len(spectra) > 1 else spectra[0]
    ses_floor = floor_curve(ses.amplitude, 80)
    return AnalysisContext(np.asarray(x), fs, geometry, shaft_hz, fr, freqs, spectrum, work, kg, ses, cfg,
                           {"ses_floor": ses_floor, "band_rule": band_rule}, speed, search, spectra, tolerance)


def search_bands(kg: Kurtogram, geometry: BearingGeometry, shaft_hz: float, cfg: DiagnosisConfig,
                 tolerance: float, pinned: bool) -> BandSearch:
    """Every family and decoy family scored in every band of the kurtogram's tree (`BandSearch`).

    The bands' squared envelope spectra come with the kurtogram (`monitor.dsp.kurtogram.BandEnvelopes`);
    each row's floor is the median of blocks of 40 bins, the shaft harmonics are masked when the speed is
    fixed, and `monitor.dsp.families.family_evidence` scores every family and decoy. A family's null is the
    best decoy of its own structure in any band: the search's reach on lines of nothing.
    """
    env = kg.envelopes
    families = family_specs(geometry)
    decoys = decoy_specs(geometry, tolerance, harmonics=cfg.harmonics)
    amp = env.amplitude
    floor = block_floor(amp, 40)
    with np.errstate(divide="ignore", invalid="ignore"):
        snr_db = np.maximum(amp, np.float32(1e-30))
        snr_db /= np.maximum(floor, np.float32(1e-30))
        np.log10(snr_db, out=snr_db)
        snr_db *= 20.0
    # Past a narrow band's half width the spectrum is 0 (monitor.dsp.kurtogram.BandEnvelopes), and a block
    # straddling that edge has a floor of 0: no line can be judged there.
    snr_db[floor <= 0] = 0.0
    present = None
    if pinned:
        near = tuple(sorted({round(f.order) for f in (*families, *decoys) if round(f.order) >= 1}))
        present = shaft_lines_present(snr_db, env.step_hz, shaft_hz, env.step_hz, near,
                                      line_db=20.0 * math.log10(cfg.line_snr), accuracy=cfg.shaft_mask_accuracy)
        mask = shaft_line_mask(snr_db, env.step_hz, shaft_hz, env.step_hz,
                               line_db=20.0 * math.log10(cfg.line_snr), accuracy=cfg.shaft_mask_accuracy)
        claimed = cage_confirmed_harmonics(snr_db, env.step_hz, shaft_hz, env.step_hz, families,
                                           tolerance=tolerance, harmonics=cfg.harmonics,
                                           gate_db=20.0 * math.log10(cfg.gate_snr), accuracy=cfg.shaft_mask_accuracy)
        saved = [snr_db[rows, lo:hi].copy() for _, lo, hi, rows in claimed]
        snr_db[mask] = 0.0
        for (n, lo, hi, rows), values in zip(claimed, saved):
            snr_db[rows, lo:hi] = values  # a ball's line with its cage sidebands, not the shaft's
            if n in present:
                present[n] = present[n] & ~rows
    kw = dict(harmonics=cfg.harmonics, tolerance=tolerance, line_db=20.0 * math.log10(cfg.line_snr),
              gate_db=20.0 * math.log10(cfg.gate_snr), sideband_weight=cfg.sideband_weight,
              sidebands_from_fundamental=not pinned)
    kw["excess"] = line_excess(snr_db, 2, kw["line_db"])  # ±1.5 resolution bins on the record's own grid
    kw["shaft_present"] = present
    fam = family_evidence(snr_db, env.step_hz, env.step_hz, shaft_hz, families, **kw)
    dec = family_evidence(snr_db, env.step_hz, env.step_hz, shaft_hz, decoys, **kw)
    kinds = np.array([d.kind for d in decoys])
    best_row = np.argmax(fam.evidence_db, axis=0)
    # Each family's null: its decoys' best, except where a decoy's fundamental or harmonics landed on the
    # family's own lattice h·f1 ± j·fr (|j| ≤ 4: a strongly modulated fault has many), found in its best
    # band: such a decoy measures the family.
    null = np.zeros(len(families))
    tol_hz = 2.0 * env.step_hz
    # The family's own harmonics are followed as high as the decoys' harmonics reach: a strongly periodic
    # fault has lines far past its third (a CWRU outer race's 7·BPFO is a decoy's third harmonic). Only
    # the harmonics themselves that far, not their ±fr sidebands, and not the cage's (0.4 orders apart):
    # a lattice that dense would excuse every decoy.
    reach = cfg.harmonics * max(d.order for d in decoys) * (1.0 + tolerance + 0.02)
    for j, f in enumerate(families):
        f1 = fam.fundamental_hz[best_row[j], j]
        sb = f.sideband_order * f1 / f.order if f.sideband_order else 0.0
        top = cfg.harmonics + 1 if f.label == "cage" else max(cfg.harmonics + 1, math.ceil(reach / f.order))
        # ±4·fr about the fundamental, ±4h·fr about harmonic h for a shaft-modulated (inner race) family:
        # the squared envelope mixes its lines, so (BPFI − 3fr) + (BPFI − 4fr) = 2·BPFI − 7fr is one.
        spread = {h: 4 * h if f.kind == "fr" else 4 for h in range(1, cfg.harmonics + 2)}
        lattice = np.array([h * f1 + k * shaft_hz for h, kk in spread.items() for k in range(-kk, kk + 1)]
                           + [h * f1 for h in range(cfg.harmonics + 2, top + 1)]
                           + ([h * f1 + s * sb for h in range(1, cfg.harmonics + 2) for s in (-1, 1)] if sb else []))
        mine = kinds == f.kind
        ev = dec.evidence_db[:, mine]
        if fam.fundamental_db[best_row[j], j] >= kw["gate_db"]:
            # The decoy's fundamental or one of its harmonics on the lattice (a decoy at BPFO/2 collects
            # BPFO as its 2nd harmonic).
            fd = dec.fundamental_hz[:, mine, None]
            on = np.zeros(fd.shape[:2], dtype=bool)
            for h in range(1, cfg.harmonics + 1):
                on |= (np.abs(h * fd - lattice) <= h * tol_hz).any(axis=-1)
            ev = np.where(on, 0.0, ev)
        null[j] = float(ev.max())
    return BandSearch(families, decoys, env.bands_hz, fam.evidence_db, fam.fundamental_db, dec.evidence_db, null,
                      best_row)


def envelope_top_hz(f_hi: float, cfg: DiagnosisConfig, resolution_hz: float, shaft_hz: float,
                    tolerance: float | None = None) -> float:
    """Highest envelope frequency the matching reads, Hz: the (harmonics + 1)-th multiple of the highest
    fundamental ``f_hi`` at the search limit (``tolerance``, default the slip), plus the floor window above
    it (`match_family`: max(40 resolution bins, 0.2·f0)) and a shaft sideband."""
    tol = cfg.slip_tolerance if tolerance is None else tolerance
    return (cfg.harmonics + 1) * f_hi * (1 + tol) + max(40 * resolution_hz, 0.2 * f_hi) + shaft_hz
