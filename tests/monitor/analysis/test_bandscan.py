"""The band scan (`monitor.analysis.bandscan`): the diagnosis's band search shown per family, against its decoys."""
import json

import numpy as np
import pytest

from monitor.analysis.bandscan import band_scan
from monitor.cli import main
from monitor.cli.demo import sample_paths
from monitor.dsp.families import decoy_specs
from simulator import lookup_bearing
from simulator.errors import InputError
from simulator.kinematics import defect_frequencies

FS = 12000.0
FR = 29.5
G = lookup_bearing("6205")


def _outer_race_rings(seconds: float = 2.0, resonance_hz: float = 3300.0, seed: int = 1) -> np.ndarray:
    """Decaying rings of a 3.3 kHz resonance at BPFO, 2 × the amplitude of unit white noise."""
    n = int(seconds * FS)
    t = np.arange(n) / FS
    x = np.zeros(n)
    for t0 in np.arange(0.0, seconds, 1.0 / defect_frequencies(G, FR).bpfo):
        m = t >= t0
        x[m] += np.exp(-(t[m] - t0) * 800.0) * np.sin(2 * np.pi * resonance_hz * (t[m] - t0))
    return 2.0 * x + np.random.default_rng(seed).standard_normal(n)


@pytest.mark.parametrize("seed", range(3))
def test_white_noise_shows_no_family(seed):
    s = band_scan(np.random.default_rng(seed).standard_normal(int(2 * FS)), FS, G, FR)
    # Evidence counts dB above 3x the floor; for Rayleigh envelope noise a bin beyond 10x its median
    # (19.5 dB, i.e. 10 dB of evidence from one line) has probability ~1e-30: 10 dB is out of reach.
    assert max(b.evidence_db for b in s.best) < 10.0
    assert max(b.null_db for b in s.best) < 10.0
    assert all(b.strongest_in == 0 for b in s.best)  # nothing reaches the detection level (12 dB)


def test_outer_race_rings_are_found_in_their_resonance_band():
    s = band_scan(_outer_race_rings(), FS, G, FR)
    best = {b.family: b for b in s.best}
    outer = best["outer_race"]
    assert outer.band_hz[0] <= 3300.0 <= outer.band_hz[1]
    assert outer.evidence_db == max(b.evidence_db for b in s.best)
    # Far above what its decoys reach: one harmonic alone clears the decoy reference by 20 dB.
    assert outer.evidence_db > outer.null_db + 20.0
    # Strongest (above its decoys) in the bands of the tree that hold the resonance with its ring's spread
    # (±200 Hz: a ring decaying at 800/s is ~250 Hz wide) and are wide enough for its second harmonic
    # (the band search reads lines below half a band's width), and no other family is strongest anywhere.
    holding = sum(lo + 200.0 <= 3300.0 <= hi - 200.0 and (hi - lo) / 2 >= 2 * defect_frequencies(G, FR).bpfo * 1.03
                  for lo, hi in s.bands_hz)
    assert holding >= 3 and outer.strongest_in >= holding
    assert sum(b.strongest_in for b in s.best) == outer.strongest_in
    assert s.evidence_db.shape == (len(s.bands_hz), len(s.families))


def test_decoys_avoid_every_defect_line():
    # Each decoy's search window (±3 % slip, widened by 2 %) stays clear of every defect fundamental, its
    # harmonics and its own sidebands (BPFI ± fr, 2·BSF ± FTF): what a decoy finds is nothing's.
    f = defect_frequencies(G, 1.0)
    orders = sorted({d.order for d in decoy_specs(G, 0.03)})
    assert len(orders) >= 8
    avoid = [h * o for o in (f.bpfo, f.bpfi, f.bsf, f.two_bsf) for h in (1, 2, 3)]
    avoid += [h * f.bpfi + s for h in (1, 2, 3) for s in (-1, 1)] + [h * f.two_bsf + s * f.ftf for h in (1, 2, 3) for s in (-1, 1)]
    for o in orders:
        assert all(abs(o - a) > 0.05 * o for a in avoid), o


def test_bad_input_is_refused():
    with pytest.raises(InputError, match="finite"):
        band_scan(np.full(24000, np.nan), FS, G, FR)


def test_cli_band_scan_on_the_real_inner_race_excerpt(capsys):
    path = next(p for p in sample_paths() if p.name == "cwru_ir007_1hp.npz")
    assert main(["diagnose", str(path), "--bearing", "6205", "--band-scan", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    best = {b["family"]: b for b in out["band_scan"]["best"]}
    assert out["fault"] == "inner_race"
    assert max(best, key=lambda k: best[k]["evidence_db"]) == "inner_race" and best["inner_race"]["above_null"]
    assert best["inner_race"]["strongest_in_bands"] == max(b["strongest_in_bands"] for b in best.values())
    assert main(["diagnose", str(path), "--bearing", "6205", "--band-scan"]) == 0
    assert "band scan (" in capsys.readouterr().out
