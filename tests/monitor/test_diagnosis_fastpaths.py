"""The cheaper forms of `explain_families` and `check_signal` give what the previous forms gave, exactly."""
from __future__ import annotations

import math

import numpy as np
import pytest

from monitor.diagnosis import DiagnosisConfig, FamilyEvidence, _excess, explain_families, gated_structure
from monitor.dsp.peaks import FamilyMatch, Line
from monitor.dsp.quality import check_signal


def _explain_reference(matches, shaft_hz, resolution_hz, cfg):
    """`explain_families` as it was: one numpy comparison per line and rival, the evidence of a family
    whose fundamental misses the gate as min(full sum, the fundamental's term)."""
    line_db = 20.0 * math.log10(cfg.line_snr)
    gate, structure = gated_structure(matches, shaft_hz, cfg)  # unchanged: shared, not restated
    explain_tol = 2.0 * resolution_hz
    out = {}
    for fault, m in matches.items():
        own = m.harmonics[0].snr
        rivals = [structure[k] for k, snr in gate.items() if k != fault and snr > own]
        explained = []

        def free(ln):
            hit = any(np.any(np.abs(r - ln.found_hz) <= explain_tol) for r in rivals)
            if hit:
                explained.append(ln.name)
            return not hit

        if rivals and not free(m.harmonics[0]):
            harmonics, sidebands = (), ()
        else:
            harmonics = m.harmonics[:1] + tuple(ln for ln in m.harmonics[1:] if free(ln))
            sidebands = tuple(ln for ln in m.sidebands if free(ln))
        gated = bool(harmonics) and harmonics[0].snr >= cfg.gate_snr
        e_db = _excess(harmonics, line_db) + cfg.sideband_weight * _excess(sidebands, line_db)
        if not gated:
            e_db = min(e_db, _excess(harmonics[:1], line_db))
        out[fault] = FamilyEvidence(FamilyMatch(m.name, m.expected_hz, harmonics, sidebands), tuple(explained),
                                    gated, float(e_db))
    return out


def _random_matches(rng, shaft_hz, res):
    """Four families whose lines often sit on another family's h·f ± j·fr structure (within 2 bins or
    just outside), with SNRs around the gate and now and then an infinite or zero one."""
    f0s = rng.uniform(0.3, 6.0, 4) * shaft_hz
    snrs = rng.choice([0.5, 2.0, 3.5, 4.0, 6.0, 30.0, 300.0, np.inf, 0.0], size=(4, 9))
    out = {}
    for i, name in enumerate(("outer_race", "inner_race", "ball", "cage")):
        lines = []
        for h in range(1, 4):
            for tag, off in (("", 0.0), ("-fr", -shaft_hz), ("+fr", shaft_hz)):
                if tag and i in (0, 3):
                    continue
                if rng.random() < 0.4:  # put the line on a rival's structure, up to ~3 bins away
                    k = rng.integers(4)
                    f = rng.integers(1, 5) * f0s[k] + rng.integers(-2, 3) * shaft_hz + rng.uniform(-3, 3) * res
                else:
                    f = h * f0s[i] + off + rng.uniform(-1, 1) * res
                snr = float(snrs[i, len(lines)])
                lines.append(Line(f"{name}*{h}{tag}", h * f0s[i] + off, float(f), snr * 1e-3, 1e-3, snr))
        harm = tuple(ln for ln in lines if "+" not in ln.name and "-" not in ln.name)
        side = tuple(ln for ln in lines if ln not in harm)
        out[name] = FamilyMatch(name, float(f0s[i]), harm, side)
    return out


@pytest.mark.parametrize("seed", range(6))
def test_explain_families_as_before(seed):
    rng = np.random.default_rng(seed)
    cfg = DiagnosisConfig()
    n_explained = n_dropped = 0
    for _ in range(150):
        shaft_hz, res = rng.uniform(10, 90), rng.uniform(0.2, 2.0)
        matches = _random_matches(rng, shaft_hz, res)
        new, ref = explain_families(matches, shaft_hz, res, cfg), _explain_reference(matches, shaft_hz, res, cfg)
        assert new == ref  # dataclass equality: the same lines, names, flags and evidence (==, not approx)
        n_explained += sum(bool(fe.explained_away) for fe in new.values())
        n_dropped += sum(not fe.match.harmonics for fe in new.values())
    assert n_explained > 50 and n_dropped > 20  # the explaining-away paths were exercised


@pytest.mark.parametrize("dtype", [np.float64, np.float32, np.float16])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("where", [0, 517, -1])
def test_check_signal_finds_every_nonfinite_sample(dtype, bad, where):
    x = np.random.default_rng(3).normal(size=1000).astype(dtype)
    assert check_signal(x).ok
    x[where] = bad
    c = check_signal(x)
    assert (c.problem, c.reason) == ("nonfinite", "1 of 1000 samples are NaN or inf")
    x[[3, 4]] = [np.nan, -np.inf]
    assert check_signal(x).reason == ("3" if where not in (3, 4) else "2") + " of 1000 samples are NaN or inf"


def test_check_signal_other_dtypes_as_before():
    x = np.random.default_rng(4).integers(-2000, 2000, 5000)
    c = check_signal(x)
    assert c.ok and c.stuck_fraction == np.count_nonzero(x[1:] == x[:-1]) / 4999
    assert check_signal(np.full(100, 7, dtype=np.int16)).problem == "flat"
    with pytest.raises(TypeError):  # np.isfinite refuses object arrays, as it did before
        check_signal(np.array([1.0, 2.0, 3.0], dtype=object))
