"""The evidence-first verdict (issue 15): the speed found from a nominal one, shaft-related lines that are
no fault, discrete lines removed, faint faults found by the band search, and the independent synthetic set.

Signals are the phenomenological ones of `simulator.signals` (not the rig the models were fitted on) or
built here from their definitions; every expected answer is the physics of the case, not a recorded run.
"""
from __future__ import annotations

import numpy as np
import pytest
from scipy import fft as sfft
from scipy import signal

from monitor.analysis.diagnosis import diagnose_signal
from monitor.dsp.peaks import floor_curve
from monitor.dsp.speed import shaft_comb_speed
from monitor.dsp.whitening import remove_discrete_lines_rfft
from simulator import InputError, lookup_bearing
from simulator.kinematics import defect_frequencies
from simulator.signals import impact_train, ring, synthetic_case

FS = 20000.0


def _comb(fs, seconds, fr, harmonics, rng, amp=0.3):
    t = np.arange(int(fs * seconds)) / fs
    return sum(amp / h * np.sin(2 * np.pi * h * fr * t + rng.uniform(0, 6)) for h in range(1, harmonics + 1))


def _modulated_noise(fs, seconds, fr, modulation, rng, comb_amp):
    """White noise amplitude-modulated by ``modulation(t)`` plus an 8-harmonic shaft comb: a healthy machine
    whose envelope carries shaft-related lines."""
    n = int(fs * seconds)
    t = np.arange(n) / fs
    return rng.standard_normal(n) * modulation(t) + _comb(fs, seconds, fr, 8, rng, amp=comb_amp)


def test_comb_speed_finds_the_true_speed_of_a_nominal_one():
    rng = np.random.default_rng(0)
    fr = 17.3
    x = _comb(FS, 4.0, fr, 8, rng) + rng.standard_normal(int(FS * 4))
    X = sfft.rfft(x)
    df = FS / x.size
    for nominal in (fr / 1.07, fr / 0.93, fr):  # the nominal 7 % off either way
        s = shaft_comb_speed(X, floor_curve(np.abs(X), 48), df, nominal, search=0.08)
        assert s.found and abs(s.hz - fr) <= 0.5 * df, (nominal, s)
    # 10 % off is outside a ±8 % search: not found, and the nominal speed stands.
    s = shaft_comb_speed(X, floor_curve(np.abs(X), 48), df, fr / 1.1, search=0.08)
    assert not s.found and s.hz == pytest.approx(fr / 1.1)


def test_comb_speed_is_fixed_by_the_lines_far_inside_a_bin():
    # Lines between bins (a 0.25 Hz grid), the nominal 5 % off: the grid alone leaves the speed 0.17–0.27 %
    # off on these (a plateau of scales within ±1 bin per harmonic); the interpolated lines fix it to
    # 0.025 % (Jacobsen's estimator: ~0.02 bin on the 14–32 dB lines here). Bound 0.04 %.
    rng = np.random.default_rng(3)
    for fr in (17.3, 17.37, 12.07):
        x = _comb(FS, 4.0, fr, 8, rng) + rng.standard_normal(int(FS * 4))
        X = sfft.rfft(x)
        s = shaft_comb_speed(X, floor_curve(np.abs(X), 48), FS / x.size, fr / 1.05, search=0.08)
        assert s.found and len(s.fitted) >= 4 and abs(s.hz / fr - 1) < 4e-4, (fr, s)


def test_a_fundamental_beside_its_place_does_not_spoil_the_fitted_speed():
    # Harmonics 2–5 clear, and at the fundamental only another tone 0.75 bin above fr (a belt, a
    # neighbour): started there the fit took no other harmonic and fell back to the grid (0.2–0.4 % off);
    # started on the next harmonic up it fixes the speed by 2–5: 1e-6 to 1.1e-4 off over seeds 6–15. Bound
    # 3e-4, a tenth of the grid's error.
    rng = np.random.default_rng(6)
    fr, seconds = 13.26, 2.74
    n = int(FS * seconds)
    t = np.arange(n) / FS
    df = FS / n
    x = sum(0.3 * np.sin(2 * np.pi * h * fr * t + rng.uniform(0, 6)) for h in range(2, 6))
    x = x + 0.05 * np.sin(2 * np.pi * (fr + 0.75 * df) * t) + rng.standard_normal(n)
    X = sfft.rfft(x)
    s = shaft_comb_speed(X, floor_curve(np.abs(X), 48), df, fr * 1.05, search=0.08)
    assert s.found and s.fitted[0] == 2 and abs(s.hz / fr - 1) < 3e-4, s


def test_an_inner_race_lattice_near_the_shaft_comb_does_not_move_the_speed():
    # A 6204's BPFI is 4.95 orders: BPFI + k·fr lies 1 % of fr below (5 + k)·fr, inside ±1 bin of a comb
    # 1 % slow. The lattice (strong) and a weak true comb: the speed must stay the shaft's.
    rng = np.random.default_rng(4)
    fr, n = 18.566, int(FS * 2.3)
    t = np.arange(n) / FS
    x = 0.3 * np.sin(2 * np.pi * fr * t) + 0.1 * np.sin(2 * np.pi * 2 * fr * t + 1.0)
    bpfi = 4.946 * fr
    for k in range(-3, 4):
        x += 0.2 * np.sin(2 * np.pi * (bpfi + k * fr) * t + rng.uniform(0, 6))
    x += 0.05 * rng.standard_normal(n)
    X = sfft.rfft(x)
    s = shaft_comb_speed(X, floor_curve(np.abs(X), 48), FS / n, fr * 0.98, search=0.08)
    # Grid alone: 0.84 % slow (the lattice's comb). Fitted: 0.09 % (BPFI − 4·fr, 2.3 bins from the
    # fundamental, leaks into its bins); bound 0.15 %, a sixth of the lattice's offset.
    assert s.found and abs(s.hz / fr - 1) < 1.5e-3, s
    assert s.fitted[:2] == (1, 2) and not set(s.fitted) & {3, 4, 5, 6, 7, 8}, s


def test_the_comb_search_refuses_a_magnitude_spectrum():
    X = np.abs(sfft.rfft(np.random.default_rng(5).standard_normal(4096)))
    with pytest.raises(InputError, match="complex"):
        shaft_comb_speed(X, floor_curve(X, 48), 1.0, 17.0)


def test_a_comb_of_other_lines_without_a_fundamental_is_no_shaft_speed():
    # Lines at 3·f and 6·f and 9·f only (a bearing's varying-compliance line and its multiples): the comb
    # at f has most harmonics missing and no fundamental; the speed is not taken from it.
    rng = np.random.default_rng(1)
    t = np.arange(int(FS * 4)) / FS
    x = sum(np.sin(2 * np.pi * k * 3 * 17.0 * t) for k in (1, 2)) + 0.05 * rng.standard_normal(t.size)
    X = sfft.rfft(x)
    s = shaft_comb_speed(X, floor_curve(np.abs(X), 48), FS / x.size, 17.5, search=0.08)
    assert not s.found


def test_discrete_line_removal_takes_a_carrier_forest_and_keeps_a_periodic_fault_comb():
    fr, n = 13.3, int(FS * 4)
    t = np.arange(n) / FS
    rng = np.random.default_rng(2)
    noise = 0.1 * rng.standard_normal(n)
    # An inverter's carrier and its sidebands, on the bins of this 4 s record (0.25 Hz) so that each line
    # is one bin (a line between bins leaks a little into the next few; those stay).
    fr = 13.25
    forest = sum(np.sin(2 * np.pi * (8000.0 + j * fr) * t) for j in range(-6, 7))
    X = sfft.rfft(noise + forest)
    df = FS / n
    bpfo = 3.585 * fr
    keep = ((bpfo * 0.97, bpfo * 1.03),)
    Y = remove_discrete_lines_rfft(X, n, FS, low_hz=500.0, keep_spacings_hz=keep, shaft_spacing_hz=(fr * 0.92, fr * 1.08))
    f = np.arange(X.size) * df
    band = (f > 7900) & (f < 8100)
    fl = floor_curve(np.abs(X), 48)
    assert np.max(np.abs(X[band]) / fl[band]) > 100 and np.max(np.abs(Y[band]) / fl[band]) < 4.5
    # A strictly periodic outer-race comb (no slip: every harmonic a discrete line) spaced by BPFO survives.
    periodic = sum(np.sin(2 * np.pi * k * bpfo * t) for k in range(40, 80))
    Z = sfft.rfft(noise + periodic)
    W = remove_discrete_lines_rfft(Z, n, FS, low_hz=500.0, keep_spacings_hz=keep, shaft_spacing_hz=(fr * 0.92, fr * 1.08))
    lines = np.rint(np.arange(40, 80) * bpfo / df).astype(int)
    assert np.allclose(np.abs(W[lines]), np.abs(Z[lines]))


def _impacts(rate_hz, fr, fs, seconds, snr_db, rng, *, resonance=3500.0, slip=0.01, modulation_hz=None,
             depth=0.0):
    """Impacts at ``rate_hz`` (`simulator.signals.impact_train`) ringing a resonance, in white noise with
    shaft harmonics, at a wideband SNR (the fault's power over the background's)."""
    n = int(fs * seconds)
    train = impact_train(n, fs, rate_hz, rng, slip=slip, modulation_hz=modulation_hz, depth=depth)
    fault = np.convolve(train, ring(fs, resonance, 0.05))[:n]
    background = rng.standard_normal(n) + _comb(fs, seconds, fr, 8, rng, amp=0.5)
    fault *= np.sqrt(np.mean(background**2) / np.mean(fault**2) * 10 ** (snr_db / 10))
    return fault + background


def _outer_race(g, fr, fs, seconds, snr_db, rng, resonance=3500.0):
    """Outer-race impacts (1 % slip): `_impacts` at BPFO."""
    return _impacts(defect_frequencies(g, fr).bpfo, fr, fs, seconds, snr_db, rng, resonance=resonance)


@pytest.mark.parametrize("factor", [0.94, 0.97, 1.03, 1.06])
def test_a_nominal_speed_a_few_per_cent_off_does_not_turn_one_fault_into_another(factor):
    g = lookup_bearing("6205")
    rng = np.random.default_rng(7)
    fr = 29.5
    x = _outer_race(g, fr, 12000.0, 6.0, -6.0, rng)
    d = diagnose_signal(x, 12000.0, g, fr * factor)
    assert d.fault == "outer_race", d.reason
    assert abs(d.shaft_hz / fr - 1) < 0.002  # the speed the comb says, not the one given
    assert d.provenance["speed"]["source"].startswith("shaft comb")


def test_shaft_harmonics_with_a_slipping_neighbour_are_no_fault_on_a_near_integer_bearing():
    # 6204: BPFO 3.05, BPFI 4.95, 2·BSF 3.98 orders. A healthy machine with a strong shaft comb and a
    # belt-driven neighbour 0.4 % faster modulating the vibration: every defect window holds shaft-like
    # lines (3.012, 4.016, 4.98 orders), nearer the shaft harmonics than the defect lines: none is a fault.
    # (A neighbour 0.8 % off puts its third harmonic at 3.024, past the half-way mark to BPFO: that one is
    # read as an outer race, docs/diagnosis.md "What it cannot tell".)
    g = lookup_bearing("6204")
    rng = np.random.default_rng(11)
    fs, seconds, fr = 20000.0, 8.0, 17.35
    x = _modulated_noise(fs, seconds, fr, lambda t: 1 + 0.3 * sum(np.cos(2 * np.pi * k * fr * t) / k for k in range(1, 8))
                         + 0.2 * sum(np.cos(2 * np.pi * k * fr * 1.004 * t) / k for k in range(1, 8)), rng, 1.0)
    d = diagnose_signal(x, fs, g, 1000 / 60)
    assert d.fault == "healthy", d.reason


@pytest.mark.parametrize("snr_db", [-12.0, -16.0])
def test_a_faint_fault_under_knocks_is_found_in_its_band_not_the_knocks(snr_db):
    # Knocks ringing a high resonance are the most impulsive thing in the record (the kurtogram's band);
    # the fault lives in another band. The band search finds it there.
    g = lookup_bearing("6205")
    rng = np.random.default_rng(5)
    fs, fr, seconds = 25600.0, 25.0, 6.0
    x = _outer_race(g, fr, fs, seconds, snr_db, rng, resonance=3000.0)
    n = x.size
    knocks = np.zeros(n)
    knocks[rng.integers(0, n, 5)] = 40.0
    x = x + np.convolve(knocks, ring(fs, 10000.0, 0.03))[:n]
    d = diagnose_signal(x, fs, g, fr)
    assert d.fault == "outer_race", d.reason
    assert d.band_hz[0] <= 3000.0 <= d.band_hz[1]
    assert d.provenance["kurtogram_sk"] > 1.0  # the knocks made the kurtogram's choice another band


def test_synthetic_records_are_what_they_say():
    kw = dict(bearing="6205", fs=25600.0, duration_s=3.0, knocks=False, speed_error=0.02)
    r = synthetic_case(3, label="inner_race", snr_db=-10.0, **kw)
    assert r.label == "inner_race" and r.fs == 25600.0 and r.geometry.name == "6205"
    assert r.nominal_hz / r.shaft_hz == pytest.approx(1.02)
    # The wideband SNR is the fault's power over the rest's: rebuild the fault by subtracting the
    # healthy record of the same seed (the background draws come first, in the same order).
    h = synthetic_case(3, label="healthy", **kw)
    fault = r.x - h.x
    assert 10 * np.log10(np.mean(fault**2) / np.mean(h.x**2)) == pytest.approx(-10.0, abs=1e-6)
    # Same seed, same record.
    assert np.array_equal(synthetic_case(3, label="inner_race", snr_db=-10.0, **kw).x, r.x)


@pytest.mark.parametrize("seed", range(8))
def test_no_false_alarm_on_healthy_synthetic_machines(seed):
    # Shaft harmonics, a mesh tone with sidebands, coloured noise, knocks and electrical bursts: healthy.
    r = synthetic_case(500 + seed, label="healthy", knocks=seed % 2 == 0)
    d = diagnose_signal(r.x, r.fs, r.geometry, r.nominal_hz)
    assert d.fault == "healthy", (r.details, d.reason)


def test_a_ball_fault_a_bin_from_a_shaft_harmonic_is_found_by_its_cage_sidebands():
    # A 6203's 2·BSF is 3.99 orders: in a 2 s record its line lies less than one bin from 4·fr, inside
    # the shaft mask. The cage's turn through the load zone puts lines at 2·BSF ± FTF, where no shaft
    # line can be: those claim the line back for the ball (monitor.dsp.families.cage_confirmed_harmonics).
    g = lookup_bearing("6203")
    rng = np.random.default_rng(21)
    fs, fr, seconds = 20000.0, 38.1, 2.0
    n = int(fs * seconds)
    f = defect_frequencies(g, fr)
    assert abs(f.two_bsf - 4 * fr) < fs / n  # the case: less than a bin apart
    x = _impacts(f.two_bsf, fr, fs, seconds, -4.0, rng, resonance=3900.0, slip=0.005, modulation_hz=f.ftf,
                 depth=0.8)
    d = diagnose_signal(x, fs, g, fr * 0.96)
    assert d.fault == "ball", d.reason
    names = {e.name for e in d.evidence if e.fault == "ball"}
    assert "two_bsf*1" in names and names & {"two_bsf*1-ftf", "two_bsf*1+ftf"}, names


def test_a_strong_shaft_harmonic_in_the_envelope_is_no_ball_fault_without_cage_sidebands():
    # The same machine healthy, its envelope modulated by the shaft (1x..8x, the 4x strongest, as a
    # three-jaw coupling or misalignment can make it): the line at 4·fr stays the shaft's.
    g = lookup_bearing("6203")
    rng = np.random.default_rng(22)
    fs, fr, seconds = 20000.0, 38.1, 2.0
    x = _modulated_noise(fs, seconds, fr, lambda t: 1 + 0.15 * sum(np.cos(2 * np.pi * k * fr * t) / k for k in range(1, 9))
                         + 0.4 * np.cos(2 * np.pi * 4 * fr * t), rng, 0.5)
    d = diagnose_signal(x, fs, g, fr * 0.96)
    assert d.fault == "healthy", d.reason


def test_an_outer_race_beside_a_shaft_harmonic_is_found_where_no_shaft_line_stands():
    # A 6305's BPFO is 3.05 orders: at 12.77 Hz in 2.2 s its line lies 1.5 bins from 3·fr, inside the
    # shaft mask's ±1.5 bins. The envelope of the resonance band carries no shaft line (the outer race
    # is not modulated), so the mask stands aside (monitor.dsp.families.shaft_line_mask) and the fault,
    # −4 dB wideband, is found on its fundamental.
    g = lookup_bearing("6305")
    rng = np.random.default_rng(23)
    fs, fr, seconds = 25600.0, 12.77, 2.2
    f = defect_frequencies(g, fr)
    assert 1.2 < abs(f.bpfo - 3 * fr) * seconds < 1.8  # the case: 1.2–1.8 bins apart
    x = _impacts(f.bpfo, fr, fs, seconds, -4.0, rng, resonance=9000.0, slip=0.01)
    d = diagnose_signal(x, fs, g, fr * 1.03)
    assert d.fault == "outer_race", d.reason
    assert "bpfo*1" in {e.name for e in d.evidence if e.fault == "outer_race"}


def test_a_line_standing_at_a_shaft_harmonic_near_a_defect_order_stays_the_shafts():
    # The same machine healthy, its envelope modulated at 3·fr alone (a three-lobed journal, a three-jaw
    # coupling): the line stands at 3·fr itself, 1.5 bins from BPFO, and is masked as the shaft's.
    g = lookup_bearing("6305")
    rng = np.random.default_rng(24)
    fs, fr, seconds = 25600.0, 12.77, 2.2
    x = _modulated_noise(fs, seconds, fr, lambda t: 1 + 0.5 * np.cos(2 * np.pi * 3 * fr * t), rng, 0.5)
    d = diagnose_signal(x, fs, g, fr * 1.03)
    assert d.fault == "healthy", d.reason


@pytest.mark.parametrize("fault, rate, sigma", [("outer_race", 1.0, 0.015), ("outer_race", 0.974, 0.015),
                                               ("outer_race", 1.026, 0.01), ("inner_race", 1.026, 0.015),
                                               ("inner_race", 0.974, 0.01)])
def test_a_family_off_its_kinematic_rate_pays_the_slip_prior_of_that_side(fault, rate, sigma):
    # The same race fault at its kinematic rate and 2.6 % off it (past a real fault's 1–2 %): the envelope's
    # log-odds is min(E − 12, S − 6)/4 − ½(offset/σ)², the offset read from the line found. Slip lowers
    # BPFO and raises BPFI: on that side σ = 1.5 %; on the other only the geometry's error moves a line,
    # σ = 1 %, so the same 2.6 % costs 2.25 times as much.
    g = lookup_bearing("6205")
    fs, fr, seconds = 12000.0, 29.5, 4.0
    f = defect_frequencies(g, fr)
    rng = np.random.default_rng(31)
    if fault == "outer_race":
        x = _impacts(f.bpfo * rate, fr, fs, seconds, -12.0, rng, slip=0.002)
    else:
        x = _impacts(f.bpfi * rate, fr, fs, seconds, -9.0, rng, slip=0.002, modulation_hz=fr, depth=0.5)
    d = diagnose_signal(x, fs, g, fr)
    note = d.provenance["assessor_notes"]["envelope"]["families"][fault]
    assert note["slip"] == pytest.approx(abs(rate - 1.0), abs=0.002)
    z = min(note["evidence_db"] - 12.0, note["significance_db"] - 6.0) / 4.0
    prior = 0.5 * (note["slip"] / sigma) ** 2
    assert d.provenance["assessor_scores"]["envelope"][fault] == pytest.approx(z - prior, abs=0.02)
    # The offsets read within ±0.2 %: the prior at most ½(0.2/1.5)² ≈ 0.009 nats at the kinematic rate, at
    # least ½(2.4/1.5)² ≈ 1.28 at 2.6 % on the slip's side and ½(2.4/1)² ≈ 2.88 on the other.
    assert prior < 0.009 if rate == 1.0 else prior > (1.28 if sigma == 0.015 else 2.88)
    assert note["slip_nats"] == pytest.approx(prior, abs=0.02) and note["offset"] * (rate - 1.0) >= 0


def test_a_healthy_verdict_held_back_by_the_slip_prior_says_so():
    # An inner-race lattice 2.8 % below BPFI (where slip never puts one) that clears both bars: the prior
    # (½(2.74/1)² ≈ 3.8 nats) makes it healthy, and the reason names the offset instead of the bars alone.
    g = lookup_bearing("6205")
    fs, fr = 12000.0, 29.5
    x = _impacts(defect_frequencies(g, fr).bpfi * 0.972, fr, fs, 4.0, -15.0, np.random.default_rng(31),
                 slip=0.002, modulation_hz=fr, depth=0.5)
    d = diagnose_signal(x, fs, g, fr)
    note = d.provenance["assessor_notes"]["envelope"]["families"]["inner_race"]
    assert note["evidence_db"] >= 12.0 and note["significance_db"] >= 6.0 and note["offset"] < -0.02
    assert d.fault == "healthy", d.reason
    assert d.reason.endswith("% below its kinematic frequency, where slip never moves a fault "
                             f"({note['slip_nats']:.1f} nats against it)"), d.reason


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_without_a_shaft_comb_a_lone_modulated_line_is_not_a_fault(seed):
    # Band noise whose squared envelope carries one tone near 2·BSF with its ±FTF sidebands and no
    # harmonic (a modulated tone, not a train of impacts), and no shaft comb, so the speed is not fixed.
    # The line and its sidebands gave `ball` (13–16 dB of evidence) before the rule that, without a fixed
    # speed, a family with no second harmonic standing counts its fundamental alone (~10 dB: healthy).
    g = lookup_bearing("6205")
    fs, fr, seconds = 12000.0, 29.5, 2.0
    f = defect_frequencies(g, fr)
    rng = np.random.default_rng(seed)
    n = int(fs * seconds)
    t = np.arange(n) / fs
    carrier = signal.sosfilt(signal.butter(4, [2500, 3500], "bandpass", fs=fs, output="sos"),
                             rng.standard_normal(n))
    f1 = 1.01 * f.two_bsf
    # sqrt: the squared envelope is then this sum of cosines (≥ 0), with no harmonic of f1.
    m = 1 + 0.5 * np.cos(2 * np.pi * f1 * t) + 0.25 * (np.cos(2 * np.pi * (f1 - f.ftf) * t)
                                                       + np.cos(2 * np.pi * (f1 + f.ftf) * t))
    x = carrier * np.sqrt(m) + 0.3 * rng.standard_normal(n)
    d = diagnose_signal(x, fs, g, fr)
    env = d.provenance["assessor_notes"]["envelope"]
    assert env["margin_db"] == 12.0  # no comb: the speed is free
    assert d.fault == "healthy", d.reason
    assert env["families"]["ball"]["lone_fundamental"] and env["families"]["ball"]["evidence_db"] < 12.0
    assert "its fundamental's alone: no second harmonic stands and no comb fixed the speed" in d.reason


def test_cage_rate_lines_alone_are_reported_as_the_ball_set_on_those_lines():
    # Impacts at the cage's rate (a ball defect seen once per cage turn as it crosses the load zone, or a
    # damaged cage): the FTF comb with no race or ball family. The verdict is `ball`, on the FTF lines,
    # and says so; the cage label keeps no probability of its own. A 6203: its BSF is 5.2 FTF, off the
    # comb (a 6205's 5.9 FTF puts BSF ± FTF on it, and the comb reads as a BSF family).
    g = lookup_bearing("6203")
    rng = np.random.default_rng(41)
    fs, fr, seconds = 12000.0, 29.5, 6.0
    x = _impacts(defect_frequencies(g, fr).ftf, fr, fs, seconds, -6.0, rng, resonance=3000.0, slip=0.005)
    d = diagnose_signal(x, fs, g, fr)
    assert d.fault == "ball", d.reason
    assert d.reason.startswith("ball (cage-rate lines")
    assert d.evidence and all(e.name.startswith("ftf") and e.fault == "ball" for e in d.evidence)
    # The cage's log-odds is the envelope's cap for FTF lines explained by another fault: −12 dB / 4 dB/nat.
    assert d.provenance["assessor_scores"]["envelope"]["cage"] == pytest.approx(-3.0)
