"""Where each defect family is strongest: the band search of the diagnosis, shown family by family.

The diagnosis (`monitor.analysis.diagnosis.analyse`) scores every defect family and every decoy family in every
band of the kurtogram's tree (`monitor.analysis.diagnosis.BandSearch`, the targeted band selection of the
IESFOgram kind: Mauricio, Smith, Randall, Antoni & Gryllias, MSSP 144 (2020) 106891 — choose the band by
the cyclic frequencies sought, not by kurtosis) and decides on each family's best band against the best
decoy of its structure. ``bearing-monitor diagnose FILE --band-scan`` shows that search to the engineer:
per family its best band, its evidence there, the null its decoys reach, and in how many bands it is the
family with the most evidence while clearing its null by the margin and the detection level.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from monitor.analysis.diagnosis import DiagnosisConfig, analyse
from simulator.errors import InputError
from simulator.geometry import BearingGeometry


@dataclass(frozen=True)
class FamilyBand:
    """The best band of one family, its null, and in how many bands it is the strongest family (above its
    null by the margin and at the detection level)."""

    family: str
    band_hz: tuple[float, float]
    evidence_db: float
    fundamental_snr_db: float
    null_db: float
    strongest_in: int


@dataclass(frozen=True)
class BandScan:
    """Evidence of every family in every band of the search.

    Attributes
    ----------
    bands_hz : tuple of (low, high)
    families : tuple of str
        Family names, the columns of ``evidence_db``.
    evidence_db : ndarray, shape (n_bands, n_families)
    best : tuple of FamilyBand
        Each family's best band, in ``families`` order.
    decoy_orders : tuple of float
        The decoy fundamentals, in shaft orders.
    shaft_hz : float
        The shaft speed used, Hz.
    """

    bands_hz: tuple[tuple[float, float], ...]
    families: tuple[str, ...]
    evidence_db: np.ndarray
    best: tuple[FamilyBand, ...]
    decoy_orders: tuple[float, ...]
    shaft_hz: float

    def to_json(self) -> dict:
        return {"shaft_hz": self.shaft_hz, "decoy_orders": [round(o, 4) for o in self.decoy_orders],
                "best": [{"family": b.family, "band_hz": [round(b.band_hz[0], 1), round(b.band_hz[1], 1)],
                          "evidence_db": round(b.evidence_db, 2), "fundamental_snr_db": round(b.fundamental_snr_db, 2),
                          "null_db": round(b.null_db, 2), "above_null": b.evidence_db > b.null_db,
                          "strongest_in_bands": b.strongest_in}
                         for b in self.best],
                "bands_hz": [[round(lo, 1), round(hi, 1)] for lo, hi in self.bands_hz],
                "evidence_db": np.round(self.evidence_db, 2).tolist(), "families": list(self.families)}


def band_scan(x: np.ndarray, fs: float, geometry: BearingGeometry, shaft_hz: float, *,
              config: DiagnosisConfig | None = None) -> BandScan:
    """The diagnosis's band search of a record, per family (module docstring).

    Parameters
    ----------
    x : ndarray, shape (n,)
        Acceleration samples (any units). Not modified.
    fs : float
        Sample rate in Hz.
    geometry : BearingGeometry
    shaft_hz : float
        Shaft speed in Hz as given; searched as the diagnosis searches it.
    config : DiagnosisConfig, optional
    """
    cfg = config or DiagnosisConfig()
    x = np.asarray(x, dtype=float)
    if x.ndim != 1 or x.size < 16 or not np.all(np.isfinite(x)):
        raise InputError("band scan needs one channel of finite samples")
    ctx = analyse(x, fs, geometry, float(shaft_hz), cfg)
    s = ctx.search
    ev = s.evidence_db
    names = tuple(f.name for f in s.families)
    top = np.argmax(ev, axis=1)
    top_ev = ev[np.arange(ev.shape[0]), top]
    clear = (top_ev - s.null_db[top] >= cfg.margin_db) & (top_ev >= cfg.detect_db)
    # The fundamental's SNR in each family's best band, from the search's own evidence matrix.
    best = tuple(FamilyBand(name, (float(s.bands_hz[s.best_row[j], 0]), float(s.bands_hz[s.best_row[j], 1])),
                            float(ev[s.best_row[j], j]), float(s.fundamental_db[s.best_row[j], j]),
                            float(s.null_db[j]), int(np.sum(clear & (top == j))))
                 for j, name in enumerate(names))
    orders = tuple(sorted({d.order for d in s.decoys}))
    return BandScan(tuple((float(a), float(b)) for a, b in s.bands_hz), names, ev, best, orders, float(ctx.shaft_hz))
