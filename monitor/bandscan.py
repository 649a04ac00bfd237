"""Where each defect family is strongest: the envelope evidence of every family in every band.

The diagnosis demodulates one band, the kurtogram's (`monitor.diagnosis.analyse`): the most impulsive
one, which need not be where a given fault shows best — a ball fault's weak impacts can sit in another
resonance than the one the strongest impulses excite. The band scan answers the engineer's next question,
"is there any band where this family stands out?", in the manner of the targeted band selections
(Mauricio, Smith, Randall, Antoni & Gryllias, "Improved envelope spectrum via feature optimisation-gram
(IESFOgram)", MSSP 144 (2020) 106891: choose the band by the cyclic frequencies sought, not by kurtosis).

Every band of a fixed tree (widths fs/4, fs/8, fs/16, each sliding by half its width, from above the
highest line matched to Nyquist) is demodulated from the record's shaft-line-edited FFT (the same
pre-whitening as the diagnosis), and every family is scored in it with the envelope assessor's own
evidence, lines shared between families explained away as there (`monitor.diagnosis.explain_families`).

Searching ~25 bands for the best one raises every family's score, a family that is not there included.
The scan therefore scores **decoy families** too — fundamentals at shaft orders that are no defect order
and no shaft harmonic, nor are their second harmonics (`decoy_orders`), matched at their exact frequency
(no slip search, no sidebands) — and reports the largest decoy evidence in any band: what the search
reaches on lines of nothing in particular. A family whose best evidence does not clear that reference is
not shown by any band.

This is a diagnostic view (``bearing-monitor diagnose --band-scan``); the verdict stays the diagnosis's.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from monitor.diagnosis import ENVELOPE_FAMILIES, DiagnosisConfig, analyse, envelope_top_hz, explain_families
from monitor.dsp.envelope import ses_from_rfft
from monitor.dsp.peaks import floor_curve, match_family
from simulator.errors import InputError
from simulator.geometry import BearingGeometry
from simulator.kinematics import defect_frequencies

#: Band widths as fractions of fs: the kurtogram's levels 2–4 of the binary tree.
WIDTH_FRACTIONS = (1 / 4, 1 / 8, 1 / 16)

#: Families scanned: the envelope assessor's (label, defect-frequency key, sideband key), and the ball
#: family also at BSF itself (its odd harmonics carry ball faults whose spall strikes one race only).
_ENVELOPE = {label: (label, key, sb) for label, key, sb, _ in ENVELOPE_FAMILIES}
FAMILIES = (_ENVELOPE["outer_race"], _ENVELOPE["inner_race"], _ENVELOPE["ball"], ("ball (bsf)", "bsf", "ftf"),
            _ENVELOPE["cage"])

#: Decoy fundamentals are shaft orders in this range, at least this relative distance from every defect
#: order, its 2nd and 3rd harmonics, and every shaft harmonic (their second harmonics half as far).
DECOY_ORDERS = (1.6, 6.4)
DECOY_CLEARANCE = 0.05
DECOY_COUNT = 12


@dataclass(frozen=True)
class FamilyBand:
    """The best band of one family, and in how many bands it is the strongest family (above the decoys and
    the detection level)."""

    family: str
    band_hz: tuple[float, float]
    evidence_db: float
    fundamental_snr_db: float
    strongest_in: int


@dataclass(frozen=True)
class BandScan:
    """Evidence of every family in every band.

    Attributes
    ----------
    bands_hz : tuple of (low, high)
        The bands scanned, Hz.
    families : tuple of str
        Family names, the columns of ``evidence_db``.
    evidence_db : ndarray, shape (n_bands, n_families)
        Envelope evidence (dB) of each family in each band.
    best : tuple of FamilyBand
        Each family's best band, in ``families`` order, with the number of bands in which it is the
        family with the most evidence, clears ``decoy_db`` and reaches the diagnosis's ``detect_db``.
    decoy_db : float
        The largest evidence of any decoy family in any band (module docstring).
    decoy_orders : tuple of float
        The decoy fundamentals, in shaft orders.
    shaft_hz : float
        The refined shaft speed used, Hz.
    """

    bands_hz: tuple[tuple[float, float], ...]
    families: tuple[str, ...]
    evidence_db: np.ndarray
    best: tuple[FamilyBand, ...]
    decoy_db: float
    decoy_orders: tuple[float, ...]
    shaft_hz: float

    def to_json(self) -> dict:
        return {"shaft_hz": self.shaft_hz, "decoy_db": round(self.decoy_db, 2),
                "decoy_orders": [round(o, 4) for o in self.decoy_orders],
                "best": [{"family": b.family, "band_hz": [round(b.band_hz[0], 1), round(b.band_hz[1], 1)],
                          "evidence_db": round(b.evidence_db, 2), "fundamental_snr_db": round(b.fundamental_snr_db, 2),
                          "above_decoys": b.evidence_db > self.decoy_db, "strongest_in_bands": b.strongest_in}
                         for b in self.best],
                "bands_hz": [[round(lo, 1), round(hi, 1)] for lo, hi in self.bands_hz],
                "evidence_db": np.round(self.evidence_db, 2).tolist(), "families": list(self.families)}


def decoy_orders(geometry: BearingGeometry, count: int = DECOY_COUNT) -> tuple[float, ...]:
    """Shaft orders of the decoy families (module docstring): evenly spread over the allowed ones."""
    f = defect_frequencies(geometry, 1.0)
    defect = [f.bpfo, f.bpfi, f.bsf, f.two_bsf, f.ftf]
    avoid = [h * o for o in defect for h in (1, 2, 3)] + list(range(1, 10))
    grid = np.linspace(*DECOY_ORDERS, 2001)
    ok = [o for o in grid if all(abs(o - a) > DECOY_CLEARANCE * a for a in avoid)
          and all(abs(2 * o - a) > 0.5 * DECOY_CLEARANCE * a for a in avoid)]
    if len(ok) < count:
        raise InputError(f"{geometry.name}: too few shaft orders free of defect lines for {count} decoys")
    pick = np.linspace(0, len(ok) - 1, count).round().astype(int)
    return tuple(float(ok[i]) for i in pick)


def scan_bands(fs: float, low_hz: float) -> tuple[tuple[float, float], ...]:
    """The band tree: widths `WIDTH_FRACTIONS`·fs sliding by half a width, from ``low_hz`` to Nyquist."""
    out = []
    for frac in WIDTH_FRACTIONS:
        w = frac * fs
        lo = low_hz
        while lo + w <= 0.5 * fs + 1e-9:
            out.append((lo, min(lo + w, 0.5 * fs)))
            lo += 0.5 * w
    if not out:
        raise InputError(f"fs = {fs:g} Hz leaves no band above {low_hz:.4g} Hz for the scan")
    return tuple(out)


def band_scan(x: np.ndarray, fs: float, geometry: BearingGeometry, shaft_hz: float, *,
              config: DiagnosisConfig | None = None) -> BandScan:
    """Scan the envelope evidence of every family over the band tree (module docstring).

    Parameters
    ----------
    x : ndarray, shape (n,)
        Acceleration samples (any units). Not modified.
    fs : float
        Sample rate in Hz.
    geometry : BearingGeometry
    shaft_hz : float
        Shaft speed in Hz; refined as the diagnosis refines it.
    config : DiagnosisConfig, optional
        The diagnosis's parameters (harmonics, slip, line threshold, sideband weight).
    """
    cfg = config or DiagnosisConfig()
    x = np.asarray(x, dtype=float)
    if x.ndim != 1 or x.size < 16 or not np.all(np.isfinite(x)):
        raise InputError("band scan needs one channel of finite samples")
    # The diagnosis's own steps: speed refinement and pre-whitening (its demodulation is not used here).
    ctx = analyse(x, fs, geometry, float(shaft_hz), cfg)
    n, fr, f, work = x.size, ctx.shaft_hz, ctx.freqs, ctx.whitened
    decoys = decoy_orders(geometry)
    base = {"bpfo": f.bpfo, "bpfi": f.bpfi, "two_bsf": f.two_bsf, "bsf": f.bsf, "ftf": f.ftf, "shaft_hz": fr}
    f_hi = max(f.bpfo, f.bpfi + fr, f.two_bsf + f.ftf, max(decoys) * fr)
    low = (cfg.harmonics + 1) * f_hi
    f_max = envelope_top_hz(f_hi, cfg, fs / n, fr)
    bands = scan_bands(fs, low)
    ev = np.zeros((len(bands), len(FAMILIES)))
    fund = np.zeros_like(ev)
    decoy_best = 0.0
    for i, band in enumerate(bands):
        ses = ses_from_rfft(work, n, fs, band, f_max_hz=f_max)
        floor = floor_curve(ses.amplitude, 80)

        def match(name: str, f0: float, sb: float | None, slip: float = cfg.slip_tolerance):
            return match_family(ses.freqs_hz, ses.amplitude, name, f0, harmonics=cfg.harmonics, tolerance=slip,
                                sideband_hz=sb, resolution_hz=ses.resolution_hz, floor=floor)

        families = {name: match(key, base[key], base[sb] if sb else None) for name, key, sb in FAMILIES}
        scored = explain_families(families, fr, ses.resolution_hz, cfg)
        for j, (name, _, _) in enumerate(FAMILIES):
            ev[i, j], fund[i, j] = scored[name].evidence_db, families[name].harmonics[0].snr_db
        # Each decoy against the real families: its lines that are theirs are explained away too.
        for k, o in enumerate(decoys):
            d = f"decoy{k}"
            decoy_best = max(decoy_best, explain_families({**families, d: match(d, o * fr, None, 0.0)}, fr,
                                                          ses.resolution_hz, cfg)[d].evidence_db)
    # Per band, the family with the most evidence, if it clears what the decoys reach anywhere and the
    # diagnosis's own detection level (``detect_db``: where a fault becomes as likely as healthy).
    top = np.argmax(ev, axis=1)
    top_ev = ev[np.arange(len(bands)), top]
    clear = (top_ev > decoy_best) & (top_ev >= cfg.detect_db)
    best = []
    for j, (name, _, _) in enumerate(FAMILIES):
        i = int(np.argmax(ev[:, j]))
        best.append(FamilyBand(name, bands[i], float(ev[i, j]), float(fund[i, j]),
                               int(np.sum(clear & (top == j)))))
    return BandScan(bands, tuple(n for n, _, _ in FAMILIES), ev, tuple(best), float(decoy_best), decoys, float(fr))
