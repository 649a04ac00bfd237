"""diagnose_signal: synthetic faults with known answers, sensor problems, the fusion hook, purity."""
import json
import re

import numpy as np
import pytest

from monitor.analysis.diagnosis import Assessment, Diagnosis, DiagnosisConfig, diagnose_signal
from simulator import defect_frequencies, lookup_bearing
from simulator.errors import InputError

FS = 12000.0
FR = 29.5
G = lookup_bearing("6205")
F = defect_frequencies(G, FR)


def fault_signal(rate_hz, seconds=1.5, fres=3300.0, am_hz=None, noise=0.15, seed=0, decay=900.0, fr=FR):
    """Impulses at ``rate_hz`` (with 0.5 % random jitter, as slip does) ringing a resonance; for an inner
    race, amplitude-modulated at ``am_hz`` (the spall passes through the load zone once per turn)."""
    rng = np.random.default_rng(seed)
    n = int(FS * seconds)
    times = np.arange(0, seconds, 1 / rate_hz) + 0.005 / rate_hz * rng.standard_normal(int(np.ceil(seconds * rate_hz)))
    times = times[(times >= 0) & (times < seconds)]
    x = np.zeros(n)
    amp = 1.0 if am_hz is None else 1.0 + 0.8 * np.cos(2 * np.pi * am_hz * times)
    x[(times * FS).astype(int)] = amp
    t = np.arange(int(FS * 8 / decay)) / FS
    x = np.convolve(x, np.exp(-decay * t) * np.sin(2 * np.pi * fres * t))[:n]
    x += 0.2 * np.sin(2 * np.pi * fr * np.arange(n) / FS)  # unbalance: a shaft line, not a fault
    return x + noise * rng.standard_normal(n)


@pytest.mark.parametrize("fault,rate,am", [
    ("outer_race", F.bpfo, None),
    ("inner_race", F.bpfi, FR),
    ("ball", F.two_bsf, F.ftf),
])
def test_synthetic_faults_are_recognised(fault, rate, am):
    d = diagnose_signal(fault_signal(rate, am_hz=am), FS, G, FR)
    assert d.fault == fault, d.reason
    assert d.confidence > 0.9
    assert d.deciding_line and d.evidence[0].fault == fault
    # Every harmonic in the evidence lies within the 3 % slip tolerance of h × the kinematic rate.
    harmonics = [e for e in d.evidence if re.fullmatch(r"\w+\*\d+", e.name)]
    assert harmonics
    for e in harmonics:
        h = int(e.name.split("*")[1])
        assert abs(e.found_hz / (h * rate) - 1) < 0.03, e
    assert d.severity in ("low", "medium", "high") and d.severity_index > 0


def test_noise_and_shaft_lines_are_healthy():
    rng = np.random.default_rng(5)
    n = int(FS * 2)
    t = np.arange(n) / FS
    x = rng.standard_normal(n) + sum(0.5 / h * np.sin(2 * np.pi * h * FR * t) for h in range(1, 8))
    d = diagnose_signal(x, FS, G, FR)
    assert d.fault == "healthy" and d.confidence > 0.7 and d.severity == "none"


def test_flat_and_clipped_are_unknown_not_faults():
    d = diagnose_signal(np.full(24000, 0.01), FS, G, FR)
    assert d.fault == "unknown" and "flat" in d.reason
    x = fault_signal(F.bpfo)
    d = diagnose_signal(np.clip(x, -0.3, 0.3), FS, G, FR)
    assert d.fault == "unknown" and "clipped" in d.reason and d.provenance["sensor_problem"] == "clipped"


def test_bad_input_raises():
    x = fault_signal(F.bpfo)
    bad = x.copy()
    bad[10] = np.inf
    with pytest.raises(InputError, match="NaN or inf"):
        diagnose_signal(bad, FS, G, FR)
    with pytest.raises(InputError, match="too short"):
        diagnose_signal(x[:2000], FS, G, FR)  # 0.17 s < 4/FTF = 0.34 s
    with pytest.raises(InputError):
        diagnose_signal(x, FS, G, 0.0)
    with pytest.raises(InputError):
        diagnose_signal(x, -1.0, G, FR)
    with pytest.raises(InputError, match="too low"):
        diagnose_signal(x, 1000.0, G, FR)


def test_input_not_mutated():
    x = fault_signal(F.bpfi, am_hz=FR)
    ro = x.copy()
    ro.flags.writeable = False
    diagnose_signal(ro, FS, G, FR)
    np.testing.assert_array_equal(ro, x)


def test_shaft_speed_is_refined_within_tolerance():
    x = fault_signal(F.bpfo)
    t = np.arange(x.size) / FS
    x = x + sum(0.3 / h * np.sin(2 * np.pi * h * FR * t + h) for h in range(2, 9))  # shaft harmonics 1..8
    d = diagnose_signal(x, FS, G, FR * 1.01)  # given speed 1 % high
    assert d.shaft_hz == pytest.approx(FR, rel=0.002)  # 0.2 %: two grid steps of the comb at 8·fr
    assert d.shaft_hz_given == pytest.approx(FR * 1.01)
    assert d.fault == "outer_race"


class Opinion:
    """A stand-in for a learned part with a fixed opinion (log-odds against healthy, nats)."""

    name, version, weight = "test-classifier", "0.1", 1.0

    def __init__(self, scores):
        self.scores = scores

    def __call__(self, ctx):
        assert ctx.ses.amplitude.size > 0 and ctx.freqs.bpfo > 0  # the shared context is available
        return Assessment(assessor=self.name, version=self.version, scores=self.scores)


def test_fusion_hook_adds_log_odds_of_the_faults_the_envelope_supports():
    x = fault_signal(F.bpfo)
    alone = diagnose_signal(x, FS, G, FR)
    assert alone.fault == "outer_race"
    assert alone.provenance["assessor_notes"]["envelope"]["supported"] == ["outer_race"]
    # A part sure of a ball fault, of which there is no line family: its log-odds do not count.
    fused = diagnose_signal(x, FS, G, FR, assessors=[Opinion({"ball": 50.0})])
    assert fused.model_versions["test-classifier"] == "0.1"
    assert set(fused.probabilities) == {"healthy", "outer_race", "inner_race", "ball", "cage"}
    assert abs(sum(fused.probabilities.values()) - 1) < 1e-9
    assert fused.fault == "outer_race" and fused.probabilities == pytest.approx(alone.probabilities, rel=1e-9)
    # For the supported fault, log-odds add: the fused outer/healthy odds are the envelope's times e^2.
    more = diagnose_signal(x, FS, G, FR, assessors=[Opinion({"outer_race": 2.0})])
    ratio = np.log(more.probabilities["outer_race"] / more.probabilities["healthy"]) - np.log(
        alone.probabilities["outer_race"] / alone.probabilities["healthy"])
    assert ratio == pytest.approx(2.0, abs=1e-9)
    # Evidence against a fault counts: it lowers the confidence; a part that may clear a detected fault
    # (the response surface, where the healthy varying-compliance line sits at BPFO) takes it to healthy,
    # one that may not (a classifier) leaves the detected fault the verdict.
    less = diagnose_signal(x, FS, G, FR, assessors=[Opinion({"outer_race": -60.0})])
    assert less.fault == "outer_race" and less.confidence == pytest.approx(alone.confidence)
    mild = diagnose_signal(x, FS, G, FR, assessors=[Opinion({"outer_race": -1.0})])
    assert mild.fault == "outer_race" and mild.probabilities["outer_race"] < alone.probabilities["outer_race"]
    clearing = Opinion({"outer_race": -60.0})
    clearing.clears = True
    assert diagnose_signal(x, FS, G, FR, assessors=[clearing]).fault == "healthy"


def test_json_round_trip():
    d = diagnose_signal(fault_signal(F.bpfo), FS, G, FR)
    blob = json.dumps(d.model_dump(mode="json"))
    back = Diagnosis.model_validate_json(blob)
    assert back == d
    keys = json.loads(blob)
    assert {"fault", "confidence", "shaft_hz", "frequencies", "evidence", "severity", "model_versions",
            "provenance"} <= set(keys)
    assert set(keys["frequencies"]) == {"ftf", "bpfo", "bpfi", "bsf", "two_bsf", "vc"}
    assert {"name", "expected_hz", "found_hz", "amplitude", "snr"} <= set(keys["evidence"][0])


def test_config_is_validated():
    with pytest.raises(ValueError):
        DiagnosisConfig(slip_tolerance=0.5)
    with pytest.raises(ValueError):
        DiagnosisConfig(unknown_key=1)


def test_diagnose_block_carries_the_block_metadata():
    from monitor.analysis.diagnosis import diagnose_block
    from monitor.dsp.block import Block

    b = Block(fault_signal(F.bpfo), FS, t0_ns=1_700_000_000_000_000_000, channel="pump3.de.accel_x", seq=7)
    d = diagnose_block(b, G, FR)
    assert d.fault == "outer_race"
    assert d.provenance["channel"] == "pump3.de.accel_x" and d.provenance["seq"] == 7
    assert d.provenance["t0_ns"] == 1_700_000_000_000_000_000


def test_fast_fault_without_impulsiveness_uses_the_wide_band():
    # At 3600 rpm BPFO = 215 Hz: rings decaying at 375 1/s overlap into a periodic signal whose spectral
    # kurtosis is ≤ 0 everywhere, so the largest-SK band is noise; the diagnosis must notice and
    # demodulate the whole band above the lines.
    fr = 60.0
    f = defect_frequencies(G, fr)
    x = fault_signal(f.bpfo, seconds=1.0, fres=3000.0, decay=375.0, noise=0.3, fr=fr)
    d = diagnose_signal(x, FS, G, fr)
    assert d.provenance["band_rule"].startswith("wide")
    assert d.fault == "outer_race", d.reason
