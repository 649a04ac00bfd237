"""Defect line families in an envelope spectrum: which families to look for, what they are compared with,
and their evidence over many bands at once.

A bearing fault shows in the squared envelope spectrum (SES) as a *family*: a fundamental at the fault's
rate and its harmonics, with sidebands where the fault is modulated (inner race: ±fr, the spall turns
through the load zone; ball: ±FTF, the cage carries the spalled ball round) (Randall & Antoni, MSSP 25
(2011) 485, §2). Three questions decide whether such a family is *there*, and this module answers them
for any number of bands at once:

1. **What else makes lines.** Every rotating machine modulates its vibration at its shaft speed: the SES
   of a healthy machine carries shaft harmonics k·fr. Where a defect order lies near an integer (on a
   6204: BPFO 3.05, BPFI 4.95, 2·BSF 3.98, BSF 1.99 orders) a slip search around the defect frequency
   reaches the shaft harmonic itself. `shaft_mask` brings the bins around every k·fr down to the noise
   floor before a family is matched, so a shaft line never counts for a fault.
2. **What a search finds in nothing.** Searching a ±3 % window (±11 % when the speed is not known), over
   many bands, for the best of several families finds *something* in any record. **Decoy families**
   (`decoy_specs`) are families with the same structure (harmonics, sidebands, search window) at shaft
   orders that are no defect order, no shaft harmonic and none of their structure: what they reach in the
   same record and bands is what the search reaches on lines of nothing in particular. A fault family
   must beat them (the null is measured on the record itself, so it transfers to machines never seen).
   Where a defect order lies near an integer, the decoys include the same near-integer offset at other
   integers (`decoy_specs`, "comb decoys"), because there the lines a healthy machine makes close to its
   shaft harmonics (belt slip, a second shaft, sidebands of the harmonics) are the null to beat.
3. **How much.** `family_evidence` scores every family in every row of a stack of SES (one row per band)
   with the rule of `monitor.analysis.diagnosis`: Σ over harmonics of the dB excess over ``line_db``, plus
   ``sideband_weight`` × the same over the sidebands, all of it only if the fundamental clears
   ``gate_db`` (else the fundamental's own excess only).

The functions are pure: arrays in, arrays out, frequencies in Hz, orders in multiples of the shaft speed.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from simulator.errors import InputError
from simulator.geometry import BearingGeometry
from simulator.kinematics import defect_frequencies


@dataclass(frozen=True)
class FamilySpec:
    """A line family in shaft orders.

    Attributes
    ----------
    name : str
        ``outer_race``, ``inner_race``, ``ball``, ``ball_bsf``, ``cage`` or ``decoyN``.
    label : str
        The fault it is evidence for (``ball`` for both ball families), or ``decoy``.
    order : float
        Fundamental in shaft orders (BPFO/fr, ...).
    sideband_order : float
        Spacing of the ±1 sidebands in shaft orders (1 for inner race, FTF/fr for ball), 0 for none.
    kind : str
        The structure decoys must share to be compared with it: ``plain``, ``fr`` or ``ftf`` sidebands.
    """

    name: str
    label: str
    order: float
    sideband_order: float = 0.0
    kind: str = "plain"


def family_specs(geometry: BearingGeometry) -> tuple[FamilySpec, ...]:
    """The defect families of a bearing: BPFO; BPFI ± fr; 2·BSF ± FTF; BSF ± FTF (a ball spall that strikes
    one race more than the other shows the odd harmonics of BSF); FTF (cage)."""
    f = defect_frequencies(geometry, 1.0)
    return (
        FamilySpec("outer_race", "outer_race", f.bpfo),
        FamilySpec("inner_race", "inner_race", f.bpfi, 1.0, "fr"),
        FamilySpec("ball", "ball", f.two_bsf, f.ftf, "ftf"),
        FamilySpec("ball_bsf", "ball", f.bsf, f.ftf, "ftf"),
        FamilySpec("cage", "cage", f.ftf),
    )


#: Decoy fundamentals are drawn from this range of shaft orders.
DECOY_RANGE = (1.3, 10.0)


def _structure_orders(specs: tuple[FamilySpec, ...], harmonics: int) -> np.ndarray:
    """Orders a decoy fundamental must stay clear of: each defect family's harmonics h·o
    (h ≤ ``harmonics``) and its own sidebands h·o ± sideband_order (the lines a real fault puts in the
    spectrum besides the fundamental)."""
    out = []
    for s in specs:
        if s.label == "cage":
            continue  # FTF multiples are 0.4 orders apart: as structure they would exclude everything
        for h in range(1, harmonics + 1):
            out.append(h * s.order)
            if s.sideband_order:
                out += [h * s.order - s.sideband_order, h * s.order + s.sideband_order]
    return np.array([o for o in out if o > 0.5])


def decoy_specs(geometry: BearingGeometry, tolerance: float, *, harmonics: int = 3,
                count: int = 12) -> tuple[FamilySpec, ...]:
    """The decoys of `_decoy_specs` for a bearing and search width, computed once per process and key."""
    key = (geometry.balls, geometry.ball_diameter, geometry.pitch_diameter, geometry.contact_angle,
           round(float(tolerance), 9), int(harmonics), int(count))
    hit = _DECOYS.get(key)
    if hit is None:
        if len(_DECOYS) > 64:
            _DECOYS.clear()
        hit = _DECOYS[key] = _decoy_specs(geometry, tolerance, harmonics=harmonics, count=count)
    return hit


_DECOYS: dict[tuple, tuple[FamilySpec, ...]] = {}


def _decoy_specs(geometry: BearingGeometry, tolerance: float, *, harmonics: int = 3,
                 count: int = 12) -> tuple[FamilySpec, ...]:
    """Decoy families for a search of relative width ``tolerance`` (module docstring, point 2).

    Each decoy fundamental d (in shaft orders) keeps its search window, d·(1 ± tolerance) widened by 2 %,
    clear of the defect families' structure (`_structure_orders`); ``count`` such decoys, their windows
    overlapping by at most half, are spread evenly over `DECOY_RANGE`. Shaft harmonics are not avoided:
    the families' windows meet them as well (masked when the speed is known, present when it is not), and
    the null must meet what the families meet. Their harmonics are
    not checked: a decoy's harmonics count only when its fundamental clears the gate (`family_evidence`),
    which a line of a real fault at a decoy's harmonic does not make it do. Then **comb decoys**: for every defect family whose own window reaches an integer n
    (the family order o within tolerance of n), the orders m·o/n for the other integers m = 2..8 whose
    windows are clear of the defect structure — the same relative offset from a shaft harmonic, at
    harmonics where no fault lives. Each decoy is evaluated with each sideband kind (plain, ±fr, ±FTF),
    so a family is always compared with decoys of its own structure.
    """
    specs = family_specs(geometry)
    ftf = defect_frequencies(geometry, 1.0).ftf
    avoid = _structure_orders(specs, harmonics)
    width = tolerance + 0.02

    def clear_of(order: float, points: np.ndarray) -> bool:
        return bool(np.all(np.abs(points - order) > width * order + 1e-9))

    grid = np.linspace(*DECOY_RANGE, 2001)
    free = [o for o in grid if clear_of(o, avoid)]
    # Decoys whose windows overlap by at most half (else they catch the same lines), evenly spread.
    spread: list[float] = []
    for o in free:
        if not spread or o - spread[-1] > width * o:
            spread.append(float(o))
    picked = spread
    if len(spread) > count:
        picked = [spread[i] for i in np.unique(np.linspace(0, len(spread) - 1, count).round().astype(int))]
    comb: list[float] = []
    for s in specs:
        if s.label == "cage":
            continue
        n = round(s.order)
        if n < 1 or abs(s.order - n) > tolerance * s.order:
            continue
        rho = s.order / n
        for m in range(2, 9):
            o = m * rho
            if m != n and clear_of(o, avoid) and all(abs(o - p) > 0.01 * o for p in comb):
                comb.append(float(o))
    orders = picked + comb
    if not orders:
        raise InputError(f"{geometry.name}: no shaft order is free of defect lines for a decoy family")
    out = []
    for i, o in enumerate(orders):
        for kind, sb in (("plain", 0.0), ("fr", 1.0), ("ftf", ftf)):
            out.append(FamilySpec(f"decoy{i}", "decoy", o, sb, kind))
    return tuple(out)


def _harmonic_bins(c: float, half_hz: float, step_hz: float, n_bins: int) -> tuple[int, int]:
    """[first, end) of the bins within ±``half_hz`` of ``c`` Hz, widened to the bins straddling the edges."""
    return max(0, int(math.floor((c - half_hz) / step_hz))), min(n_bins, int(math.ceil((c + half_hz) / step_hz)) + 1)


def shaft_mask_bins(n_bins: int, step_hz: float, shaft_hz: float, resolution_hz: float, *,
                    accuracy: float = 0.002, f_max_hz: float | None = None,
                    combs_hz: tuple[float, ...] = ()) -> np.ndarray:
    """Boolean mask (n_bins,) of the bins within ±(1.5 resolution bins + ``accuracy``·k·f) of every
    harmonic k·f of the shaft speed (and of ``combs_hz``, other rotations' speeds): a line there is a
    rotation's, whatever family it falls in. ``accuracy`` covers the speed's error and drift over the
    record (a comb-refined speed is good to ~1e-3)."""
    if not (shaft_hz > 0 and step_hz > 0):
        raise InputError("shaft mask needs a positive shaft speed and bin spacing")
    top = n_bins * step_hz if f_max_hz is None else min(f_max_hz, n_bins * step_hz)
    mask = np.zeros(n_bins, dtype=bool)
    for f in (shaft_hz, *combs_hz):
        for k in range(1, int(top // f) + 1):
            lo, hi = _harmonic_bins(k * f, 1.5 * resolution_hz + accuracy * k * f, step_hz, n_bins)
            mask[lo:hi] = True
    return mask


#: A band's envelope carries the shaft's comb where at least this many of its first `COMB_HARMONICS`
#: harmonics stand (`shaft_line_mask`): looseness, rubs, misalignment modulate at several. One or two
#: alone are what a fault's own modulation makes (an inner race's turn through the load zone: fr, 2·fr).
COMB_LINES, COMB_HARMONICS = 3, 8


def shaft_line_mask(snr_db: np.ndarray, step_hz: float, shaft_hz: float, resolution_hz: float, *,
                    line_db: float, accuracy: float = 0.002, comb_lines: int = COMB_LINES) -> np.ndarray:
    """Boolean mask (rows, k) of a stack of spectra (taken before any mask): the `shaft_mask_bins` region
    of every shaft harmonic n·fr, in the rows where the shaft's comb is in the envelope (``comb_lines``
    of its first `COMB_HARMONICS` harmonics stand, `shaft_lines_standing`), and elsewhere only about the
    harmonics where a line stands.

    Where no comb is there and no line stands at n·fr itself, the region is left open: a line 1–2 bins
    beside it is not the shaft's (a comb-fixed speed is good to ~1e-4; a shaft line's peak lies within
    half a bin of n·fr), and it is what a fault whose order lies near an integer puts there (a 6305's
    BPFO is 3.05 orders, a 6204's BPFI 4.95: in a 2 s record of a 12 Hz shaft, 1.5–2 bins from 3·fr and
    5·fr). Masking regardless hid such faults at −3 dB. Where the comb is there, a real machine's shaft
    lines are smeared by its speed's wander and carry companions a few bins off (UESTC: 0.2–0.3 Hz from
    every harmonic), which are the shaft's too: all of every region is masked (docs/diagnosis.md, "Lines
    beside a shaft harmonic")."""
    s = np.atleast_2d(snr_db)
    rows, k = s.shape
    if not (shaft_hz > 0 and step_hz > 0):
        raise InputError("shaft mask needs a positive shaft speed and bin spacing")
    top = int((k * step_hz) // shaft_hz)
    present = shaft_lines_standing(s, step_hz, shaft_hz, resolution_hz, tuple(range(1, max(top, COMB_HARMONICS) + 1)),
                                   line_db=line_db, accuracy=accuracy)
    comb = sum(present[n].astype(int) for n in range(1, COMB_HARMONICS + 1)) >= comb_lines
    mask = np.zeros((rows, k), dtype=bool)
    for n in range(1, top + 1):
        rows_n = present[n] | comb
        if rows_n.any():
            lo, hi = _harmonic_bins(n * shaft_hz, 1.5 * resolution_hz + accuracy * n * shaft_hz, step_hz, k)
            mask[rows_n, lo:hi] = True
    return mask


def fundamental_window(order: float, tolerance: float, *, shaft_known: bool = True) -> tuple[float, float]:
    """The search window of a family's fundamental, in shaft orders: ``order·(1 ± tolerance)``, and, when
    the shaft speed is known, only the part nearer to the kinematic order than to the nearest shaft
    harmonic n (clipped at their midpoint). Slip moves a fault line by a per cent or two, but a line
    nearer to n·fr than to the kinematic frequency is the better explained by the shaft (its harmonic, a
    belt-driven neighbour, a sideband of one): a nearest-hypothesis rule. It matters only where a defect
    order lies near an integer (a 6204's BPFO 3.05: lines between 3.00 and 3.026 orders go to the shaft).
    The rule stands only where that shaft harmonic shows in the spectrum (`family_evidence`,
    ``shaft_present``; `monitor.diagnosis.score_band`): with no shaft line there, nothing competes for a
    fault line that slipped past the midpoint.
    """
    lo, hi = order * (1.0 - tolerance), order * (1.0 + tolerance)
    n = round(order)
    if shaft_known and n >= 1 and order != n:
        mid = 0.5 * (order + n)
        if order > n:
            lo = max(lo, mid)
        else:
            hi = min(hi, mid)
    return lo, hi


@dataclass(frozen=True)
class EvidenceMatrix:
    """Every family's evidence in every row of a stack of envelope spectra.

    Attributes
    ----------
    evidence_db : ndarray, shape (rows, families)
        Σ dB excess of the lines (module docstring, point 3).
    fundamental_hz : ndarray, shape (rows, families)
        Where each family's fundamental was found.
    fundamental_db : ndarray, shape (rows, families)
        Its SNR in dB.
    """

    evidence_db: np.ndarray
    fundamental_hz: np.ndarray
    fundamental_db: np.ndarray


def shaft_lines_present(snr_db: np.ndarray, step_hz: float, shaft_hz: float, resolution_hz: float,
                        harmonics: tuple[int, ...], *, line_db: float, accuracy: float = 0.002) -> dict[int, np.ndarray]:
    """Whether each shaft harmonic n·fr of ``harmonics`` shows a line (≥ ``line_db``) within ±(1.5
    resolution bins + ``accuracy``·n·fr) in each row of a stack of spectra (rows, k) — before any mask."""
    s = np.atleast_2d(snr_db)
    k = s.shape[1]
    out = {}
    for n in harmonics:
        lo, hi = _harmonic_bins(n * shaft_hz, 1.5 * resolution_hz + accuracy * n * shaft_hz, step_hz, k)
        out[int(n)] = (s[:, lo:hi].max(axis=1) >= line_db) if hi > lo else np.zeros(s.shape[0], dtype=bool)
    return out


def shaft_lines_standing(snr_db: np.ndarray, step_hz: float, shaft_hz: float, resolution_hz: float,
                        harmonics: tuple[int, ...], *, line_db: float, accuracy: float = 0.002) -> dict[int, np.ndarray]:
    """Whether a line stands at each shaft harmonic n·fr of ``harmonics`` itself in each row of a stack of
    spectra (rows, k) — before any mask: a local maximum ≥ ``line_db`` among the bins within ±(0.5
    resolution bin + ``accuracy``·n·fr) of n·fr (the nearest bin at least). Narrower than
    `shaft_lines_present`: a line whose peak lies further off is another line's (`shaft_line_mask`)."""
    s = np.atleast_2d(snr_db)
    rows, k = s.shape
    out = {}
    for n in harmonics:
        c = n * shaft_hz
        hw = 0.5 * resolution_hz + accuracy * c
        lo = max(1, int(math.ceil((c - hw) / step_hz)))
        hi = min(k - 1, int(math.floor((c + hw) / step_hz)) + 1)
        nearest = int(round(c / step_hz))
        lo, hi = min(lo, nearest), max(hi, nearest + 1)
        if lo < 1 or hi > k - 1 or hi <= lo:
            out[int(n)] = np.zeros(rows, dtype=bool)
            continue
        mid = s[:, lo:hi]
        peak = (mid >= line_db) & (mid >= s[:, lo - 1:hi - 1]) & (mid >= s[:, lo + 1:hi + 1])
        out[int(n)] = peak.any(axis=1)
    return out


def cage_confirmed_harmonics(snr_db: np.ndarray, step_hz: float, shaft_hz: float, resolution_hz: float,
                             specs: tuple[FamilySpec, ...], *, tolerance: float, harmonics: int, gate_db: float,
                             accuracy: float = 0.002) -> list[tuple[int, int, int, np.ndarray]]:
    """Shaft harmonics a ball family claims back from the shaft mask, row by row of a stack of spectra
    (rows, k) taken before any mask: [(n, first bin, end bin, rows)], the bins those of `shaft_mask_bins`.

    A family with FTF sidebands (a ball's, modulated by the cage's turn through the load zone) whose
    harmonic h·o lies within its search window of a shaft harmonic n (a 6203's 2·BSF is 3.99 orders: in a
    2 s record its line is less than a bin from 4·fr) claims n·fr in the rows where lines at n·fr ± FTF
    both clear ``gate_db``: the shaft's own comb and its modulations carry no lines at a cage offset, and
    two noise bins over the gate by chance, P ≈ (4·1.5e-5)², do not either. Sidebands at ±fr (the inner
    race's) cannot claim anything: n·fr ± fr are shaft harmonics themselves.
    """
    s = np.atleast_2d(snr_db)
    rows, k = s.shape
    out = []
    seen: set[int] = set()
    for spec in specs:
        if spec.kind != "ftf" or spec.sideband_order <= 0:
            continue
        for h in range(1, harmonics + 1):
            o = h * spec.order
            n = round(o)
            if n < 1 or n in seen or abs(o - n) > tolerance * o:
                continue
            seen.add(n)
            c = n * shaft_hz
            lo, hi = _harmonic_bins(c, 1.5 * resolution_hz + accuracy * c, step_hz, k)
            both = np.ones(rows, dtype=bool)
            for side in (-1.0, 1.0):
                w = 1.5 * resolution_hz + tolerance * spec.sideband_order * shaft_hz  # the cage slips too
                a, b = _harmonic_bins(c + side * spec.sideband_order * shaft_hz, w, step_hz, k)
                both &= (s[:, a:b].max(axis=1) >= gate_db) if b > a else False
            if hi > lo and both.any():
                out.append((n, lo, hi, both))
    return out


def line_excess(snr_db: np.ndarray, half: int, line_db: float) -> np.ndarray:
    """The dB excess over ``line_db`` of the largest bin within ±``half`` bins of every bin of a stack of
    spectra (rows, k): a maximum filter by shifted maxima, the same dtype as the input."""
    grown = np.array(snr_db, copy=True)
    for shift in range(1, half + 1):
        np.maximum(grown[:, shift:], snr_db[:, :-shift], out=grown[:, shift:])
        np.maximum(grown[:, :-shift], snr_db[:, shift:], out=grown[:, :-shift])
    grown -= line_db
    return np.maximum(grown, 0.0, out=grown)


def family_evidence(snr_db: np.ndarray, step_hz: float, resolution_hz: float, shaft_hz: float,
                    specs: tuple[FamilySpec, ...], *, harmonics: int, tolerance: float, line_db: float,
                    gate_db: float, sideband_weight: float, sidebands_from_fundamental: bool = False,
                    excess: np.ndarray | None = None, shaft_present: dict[int, np.ndarray] | None = None
                    ) -> EvidenceMatrix:
    """Score every family of ``specs`` in every row of ``snr_db``.

    Parameters
    ----------
    snr_db : ndarray, shape (rows, k)
        Line-to-floor ratio in dB of each row's envelope spectrum on a grid of ``step_hz`` from 0 Hz,
        shaft-masked already (`shaft_mask_bins`; masked bins at 0 dB).
    resolution_hz : float
        fs/n of the record; harmonics and sidebands are searched within ±1.5 of it around their position
        anchored on the fundamental found (a slip scales all harmonics alike).
    shaft_hz : float
        The shaft speed the orders are multiplied by.
    tolerance : float
        Relative search of each fundamental (slip; plus the speed search when the speed is not known).
    sidebands_from_fundamental : bool
        Place the sidebands at the spacing the fundamental found implies (f1·sideband_order/order) instead
        of at sideband_order·shaft_hz: when the speed is not known, each family carries its own.
    excess : ndarray, shape (rows, k), optional
        ``line_excess(snr_db, round(1.5·resolution_hz/step_hz), line_db)`` if the caller has it (one per
        stack serves the families and their decoys).
    shaft_present : dict int → ndarray of bool (rows,), optional
        Whether shaft harmonic n shows a line in each row (before masking): where it does not, the window
        of a family whose order lies near n is not clipped at the midpoint (`fundamental_window`).

    Returns
    -------
    EvidenceMatrix
    """
    s = np.asarray(snr_db)
    if s.ndim != 2 or s.shape[1] < 8:
        raise InputError(f"family evidence needs a (rows, bins) stack of spectra, got shape {s.shape}")
    rows, k = s.shape
    r = np.arange(rows)[:, None]
    # Specs that share a fundamental order (a decoy in its three sideband kinds) share its search and
    # harmonics: those are computed once per order.
    orders_u, inverse = np.unique(np.array([sp.order for sp in specs]), return_inverse=True)
    n_u = orders_u.size

    def search(shaft_known: bool) -> tuple[np.ndarray, np.ndarray]:
        """(fundamental bin, its dB) of every row and order, the windows with or without the shaft rule."""
        lo = np.empty(n_u, dtype=int)
        hi = np.empty(n_u, dtype=int)
        for j, o in enumerate(orders_u):
            o_lo, o_hi = fundamental_window(float(o), tolerance, shaft_known=shaft_known)
            lo[j] = max(1, int(math.floor(o_lo * shaft_hz / step_hz)))
            hi[j] = max(lo[j] + 1, min(k, int(math.ceil(o_hi * shaft_hz / step_hz)) + 1))
        width = int((hi - lo).max())
        cols = lo[:, None] + np.arange(width)[None, :]  # (orders, width)
        inside = cols < hi[:, None]
        win = np.where(inside[None], s[:, np.minimum(cols, k - 1)], -np.inf)  # (rows, orders, width)
        arg = np.argmax(win, axis=2)
        db = np.take_along_axis(win, arg[..., None], axis=2)[..., 0]
        return lo[None, :] + arg, np.where(np.isfinite(db), db, 0.0)

    i0_u, fund_u = search(not sidebands_from_fundamental)
    if shaft_present is not None and not sidebands_from_fundamental:
        # Where the nearest shaft harmonic shows no line in a row, the whole slip window is searched.
        nearest = np.array([round(float(o)) for o in orders_u])
        absent = np.zeros((rows, n_u), dtype=bool)
        for j, n_h in enumerate(nearest):
            if n_h >= 1 and n_h in shaft_present:
                absent[:, j] = ~np.asarray(shaft_present[n_h], dtype=bool)
        if absent.any():
            i0_w, fund_w = search(False)
            i0_u = np.where(absent, i0_w, i0_u)
            fund_u = np.where(absent, fund_w, fund_u)
    # Harmonics and sidebands: the largest bin within ±1.5 resolution bins of each anchored position.
    half = max(1, int(round(1.5 * resolution_hz / step_hz)))
    if excess is None:
        excess = line_excess(s, half, line_db)

    def near(pos: np.ndarray) -> np.ndarray:
        """dB excess over line_db of the largest bin near each position (0 outside the spectrum)."""
        p = np.rint(pos).astype(int)
        ok = (p >= 1) & (p < k)
        rr = r.reshape((rows,) + (1,) * (p.ndim - 1))
        return np.where(ok, excess[rr, np.clip(p, 0, k - 1)], 0.0)

    total_u = np.maximum(fund_u - line_db, 0.0)
    if harmonics >= 2:
        hs = np.arange(2, harmonics + 1)
        total_u = total_u + near(i0_u[..., None] * hs).sum(axis=-1)
    i0 = i0_u[:, inverse]
    fund = fund_u[:, inverse]
    total = total_u[:, inverse]
    sb_orders = np.array([sp.sideband_order for sp in specs])
    with_sb = np.flatnonzero(sb_orders > 0)
    if with_sb.size:
        orders = orders_u[inverse]
        if sidebands_from_fundamental:
            d = i0[:, with_sb] * (sb_orders[with_sb] / orders[with_sb])[None, :]
        else:
            d = np.broadcast_to((sb_orders[with_sb] * shaft_hz / step_hz)[None, :], (rows, with_sb.size))
        hs = np.arange(1, harmonics + 1)
        centre = i0[:, with_sb, None] * hs
        lines = near(np.concatenate([centre - d[..., None], centre + d[..., None]], axis=-1))
        total[:, with_sb] += sideband_weight * lines.sum(axis=-1)
    ev = np.where(fund >= gate_db, total, np.maximum(fund - line_db, 0.0))
    f0_hz = i0 * step_hz
    f0_db = fund
    return EvidenceMatrix(ev, f0_hz, f0_db)


def block_floor(amplitude: np.ndarray, block_bins: int) -> np.ndarray:
    """Robust noise floor of each row of a stack of spectra, shape like ``amplitude``: the median of each
    block of ``block_bins`` bins, held over the block (the bins past the last whole block take the last
    block's). A line filling less than half a block leaves its median alone; a step floor is enough for a
    line-to-floor ratio, and costs a tenth of the interpolated one of `monitor.dsp.peaks.floor_curve`."""
    a = np.asarray(amplitude)
    rows, k = a.shape
    b = max(4, int(block_bins))
    nb = max(1, k // b)
    if k < b:
        return np.repeat(np.median(a, axis=1, keepdims=True), k, axis=1)
    srt = np.sort(a[:, : nb * b].reshape(rows, nb, b), axis=2)
    med = 0.5 * (srt[:, :, (b - 1) // 2] + srt[:, :, b // 2])
    out = np.empty_like(a, dtype=med.dtype)
    out[:, : nb * b] = np.repeat(med, b, axis=1)
    out[:, nb * b:] = med[:, -1:]
    return out

