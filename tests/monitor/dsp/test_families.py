"""Line families in envelope spectra (`monitor.dsp.families`): windows, masks, decoys, evidence, combs."""
from __future__ import annotations

import math

import numpy as np
import pytest

from monitor.dsp.families import (FamilySpec, block_floor, decoy_specs, family_evidence, family_specs,
                                  fundamental_window, line_excess, shaft_line_mask, shaft_mask_bins)
from simulator import lookup_bearing
from simulator.kinematics import defect_frequencies

LINE_DB, GATE_DB = 20 * math.log10(3.0), 20 * math.log10(4.0)


def test_the_fundamental_window_stops_half_way_to_the_nearest_shaft_harmonic():
    # 6204: BPFO 3.052 orders. ±3 % would reach 2.96..3.14, i.e. the 3rd shaft harmonic itself; a line
    # nearer 3.000 than 3.052 is the shaft's: the window starts at their midpoint 3.026.
    bpfo = defect_frequencies(lookup_bearing("6204"), 1.0).bpfo
    lo, hi = fundamental_window(bpfo, 0.03)
    assert lo == pytest.approx(0.5 * (bpfo + 3.0)) and hi == pytest.approx(bpfo * 1.03)
    # Below an integer (BPFI 4.948 < 5) the top is cut instead; far from one (6205 BPFO 3.585) nothing is.
    bpfi = defect_frequencies(lookup_bearing("6204"), 1.0).bpfi
    assert fundamental_window(bpfi, 0.03) == pytest.approx((bpfi * 0.97, 0.5 * (bpfi + 5.0)))
    o = defect_frequencies(lookup_bearing("6205"), 1.0).bpfo
    assert fundamental_window(o, 0.03) == pytest.approx((o * 0.97, o * 1.03))
    # With the speed unknown there is no shaft harmonic to stop at.
    assert fundamental_window(bpfo, 0.11, shaft_known=False) == pytest.approx((bpfo * 0.89, bpfo * 1.11))


def test_shaft_mask_covers_every_harmonic_and_other_combs():
    step, fr = 0.5, 25.0
    mask = shaft_mask_bins(2000, step, fr, 1.0, accuracy=0.002, combs_hz=(27.7,))
    f = np.arange(2000) * step
    for k in range(1, 36):
        assert mask[int(round(k * fr / step))] and mask[int(round(k * 27.7 / step))]
    # Half-width 1.5 resolution bins + 0.2 % of the harmonic: at 100 Hz ±1.7 Hz, not ±3.
    near = np.abs(f - 100.0) <= 1.7
    assert mask[near].all() and not mask[(np.abs(f - 100.0) > 3.0) & (np.abs(f - 100.0) < 5.0)].any()


def test_the_shaft_mask_covers_a_comb_but_not_a_line_beside_a_harmonic_where_none_stands():
    # Rows of 0.25 Hz bins at 0.5 Hz resolution (a 2 s record, zero-padded), fr = 12.5 Hz: 3·fr = 37.5 Hz
    # is bin 150, its region ±(1.5 resolution bins + 0.2 %) = ±0.825 Hz, bins 146..154 (those it touches).
    fr, step, res = 12.5, 0.25, 0.5
    rows = np.zeros((3, 800))
    rows[0, [int(round(h * fr / step)) for h in range(1, 9)]] = 20.0  # the shaft's comb
    rows[0, 153] = 20.0                                              # and a line 1.5 bins from 3·fr
    rows[1, 153] = 20.0                                              # that line alone: a fault's
    rows[2, 150] = 20.0                                              # a line standing at 3·fr alone
    mask = shaft_line_mask(rows, step, fr, res, line_db=LINE_DB)
    region = slice(146, 155)
    assert mask[0, region].all() and mask[0, 50 - 3:50 + 4].all()  # a comb: every harmonic's region
    assert not mask[1].any()                                        # nothing stands at any n·fr
    assert mask[2, region].all() and not mask[2, :146].any() and not mask[2, 155:].any()


@pytest.mark.parametrize("bearing", ["6205", "6204", "kankar2011", "6305"])
@pytest.mark.parametrize("tolerance", [0.03, 0.11])
def test_decoys_keep_clear_of_every_defect_line(bearing, tolerance):
    g = lookup_bearing(bearing)
    decoys = decoy_specs(g, tolerance)
    f = defect_frequencies(g, 1.0)
    avoid = [h * o for o in (f.bpfo, f.bpfi, f.bsf, f.two_bsf) for h in (1, 2, 3)]
    avoid += [h * f.bpfi + s for h in (1, 2, 3) for s in (-1.0, 1.0)]
    avoid += [h * f.two_bsf + s * f.ftf for h in (1, 2, 3) for s in (-1.0, 1.0)]
    avoid += [h * f.bsf + s * f.ftf for h in (1, 2, 3) for s in (-1.0, 1.0)]
    orders = sorted({d.order for d in decoys})
    assert orders
    for o in orders:
        assert all(abs(o - a) > (tolerance + 0.02) * o - 1e-9 for a in avoid), (o, bearing)
    # Each decoy comes in the three structures the families have.
    assert {d.kind for d in decoys} == {"plain", "fr", "ftf"} and len(decoys) == 3 * len(orders)
    assert decoy_specs(g, tolerance) is decoys  # computed once per bearing and width


def _stack(rows: int, k: int, seed: int = 0) -> np.ndarray:
    """Line-to-floor ratios in dB of Rayleigh noise normalised by its median (what a floor makes of it)."""
    rng = np.random.default_rng(seed)
    a = rng.rayleigh(size=(rows, k))
    return 20 * np.log10(a / np.median(a))


def test_family_evidence_is_the_sum_of_the_line_excesses():
    step, fr = 0.5, 20.0
    s = np.zeros((2, 1200))
    spec = FamilySpec("outer_race", "outer_race", 3.5)
    # Row 0: lines of 30, 25, 20 dB at 70, 140, 210 Hz; row 1: only a 10 dB fundamental (below the gate).
    for h, db in zip((1, 2, 3), (30.0, 25.0, 20.0)):
        s[0, int(70 * h / step)] = db
    s[1, int(70 / step)] = 10.0
    ev = family_evidence(s, step, step, fr, (spec,), harmonics=3, tolerance=0.03, line_db=LINE_DB, gate_db=GATE_DB,
                         sideband_weight=0.5)
    assert ev.evidence_db[0, 0] == pytest.approx((30 + 25 + 20) - 3 * LINE_DB)
    assert ev.fundamental_hz[0, 0] == pytest.approx(70.0) and ev.fundamental_db[0, 0] == 30.0
    # Not gated: the fundamental's own excess only.
    assert ev.evidence_db[1, 0] == pytest.approx(10.0 - LINE_DB)
    # Sidebands count at half weight, anchored on the fundamental found (here slipped by 1 %).
    s2 = np.zeros((1, 1200))
    f1 = 70.7
    for pos, db in ((f1, 30.0), (f1 - fr, 20.0), (f1 + fr, 18.0)):
        s2[0, int(round(pos / step))] = db
    inner = FamilySpec("inner_race", "inner_race", 3.5, 1.0, "fr")
    ev = family_evidence(s2, step, step, fr, (inner,), harmonics=1, tolerance=0.03, line_db=LINE_DB,
                         gate_db=GATE_DB, sideband_weight=0.5)
    assert ev.evidence_db[0, 0] == pytest.approx((30 - LINE_DB) + 0.5 * ((20 - LINE_DB) + (18 - LINE_DB)))
    # The precomputed excess gives the same numbers.
    again = family_evidence(s2, step, step, fr, (inner,), harmonics=1, tolerance=0.03, line_db=LINE_DB,
                            gate_db=GATE_DB, sideband_weight=0.5, excess=line_excess(s2, 3, LINE_DB))
    np.testing.assert_array_equal(again.evidence_db, ev.evidence_db)


def test_decoys_and_families_score_alike_on_noise():
    # On Rayleigh noise the best family and the best decoy of the same search reach similar levels (both
    # are maxima of the same kind of search), so a family must beat its decoys to count.
    g = lookup_bearing("6205")
    s = _stack(60, 4000, seed=3)
    fam = family_evidence(s, 0.25, 0.5, 29.5, family_specs(g), harmonics=3, tolerance=0.03, line_db=LINE_DB,
                          gate_db=GATE_DB, sideband_weight=0.5)
    dec = family_evidence(s, 0.25, 0.5, 29.5, decoy_specs(g, 0.03), harmonics=3, tolerance=0.03, line_db=LINE_DB,
                          gate_db=GATE_DB, sideband_weight=0.5)
    assert fam.evidence_db.max() < dec.evidence_db.max() + 10.0


def test_block_floor_is_the_median_of_each_block():
    rng = np.random.default_rng(1)
    a = rng.rayleigh(size=(3, 200))
    a[:, 50] = 100.0  # a line does not move its block's median much
    fl = block_floor(a, 40)
    for r in range(3):
        for b in range(5):
            assert np.all(fl[r, 40 * b: 40 * (b + 1)] == np.median(a[r, 40 * b: 40 * (b + 1)]))


def test_the_shaft_rule_stands_only_where_the_shaft_line_shows():
    # 6204 BPFO (3.052 orders) slipped to 3.02: nearer 3·fr than BPFO. With a line at 3·fr in the row the
    # fault's window stops half-way and the slipped line is the shaft's; with none, the whole slip window
    # is searched and it is the fault's.
    step, fr = 0.1, 20.0
    bpfo = FamilySpec("outer_race", "outer_race", 3.052)
    s = np.zeros((2, 4000))
    for r in (0, 1):
        for h in (1, 2, 3):
            s[r, int(round(h * 3.02 * fr / step))] = 30.0
    s[0, int(round(3 * fr / step))] = 25.0  # row 0: the shaft's 3rd harmonic is there too
    present = {3: np.array([True, False])}
    kw = dict(harmonics=3, tolerance=0.03, line_db=LINE_DB, gate_db=GATE_DB, sideband_weight=0.5)
    ev = family_evidence(s, step, step, fr, (bpfo,), shaft_present=present, **kw)
    assert ev.fundamental_hz[1, 0] == pytest.approx(3.02 * fr, abs=step)  # no shaft line: the fault's
    assert ev.evidence_db[1, 0] == pytest.approx(3 * (30.0 - LINE_DB))
    assert ev.fundamental_hz[0, 0] >= 0.5 * (3.052 + 3.0) * fr - step  # shaft line there: not this one
    assert ev.evidence_db[0, 0] < 1.0
