"""Diagnosis on the bundled real CWRU excerpts (Case Western Reserve University Bearing Data Center)."""
import pytest

from monitor.analysis.diagnosis import diagnose_signal
from monitor.cli.demo import sample_paths
from monitor.io.readers import read_recording
from simulator import lookup_bearing

EXPECTED = {
    "cwru_ir007_1hp.npz": "inner_race",
    "cwru_or007at6_1hp.npz": "outer_race",
    "cwru_normal_0hp.npz": "healthy",  # 48 kHz
}


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_bundled_sample_verdicts(name):
    path = {p.name: p for p in sample_paths()}[name]
    rec = read_recording(path)
    d = diagnose_signal(rec.samples, rec.fs, lookup_bearing("6205"), rec.rpm / 60.0)
    assert d.fault == EXPECTED[name], d.reason
    assert d.confidence > 0.75
    # The speed refined from the spectrum stays within the 2 % tolerance of the file's rpm.
    assert abs(d.shaft_hz / (rec.rpm / 60.0) - 1) <= 0.02


def test_ball_sample_is_not_called_a_race_fault():
    # The envelope method does not find this ball fault (docs/diagnosis.md); what it must not do is call
    # it a race fault.
    path = {p.name: p for p in sample_paths()}["cwru_b021_1hp.npz"]
    rec = read_recording(path)
    d = diagnose_signal(rec.samples, rec.fs, lookup_bearing("6205"), rec.rpm / 60.0)
    assert d.fault not in ("outer_race", "inner_race")
