"""The RSM assessor inside `diagnose_signal`: the shipped rig surfaces as evidence, and when they stay out.

The case the issue names: at 5000 rpm the outer-race line BPFO coincides with the healthy bearing's
varying-compliance line (PAPER.md §2), so line frequencies alone cannot tell a healthy bearing from an
outer-race spall there; the amplitudes the surfaces predict can. Windows are fresh rig runs with a sensor
noise seed (11) that no DOE run used, and a spall width (1.25 mm) between the design's levels.
"""
import pytest

from monitor.analysis.diagnosis import diagnose_signal
from monitor.analysis.rsm_assessor import RsmAssessor
from simulator.defects import Defect
from simulator.geometry import lookup_bearing
from simulator.params import RigParameters, SensorPath
from simulator.rig import simulate

FS = 25600.0


@pytest.fixture(scope="module")
def assessor():
    return RsmAssessor()


def window(defects, rpm):
    p = RigParameters(sensor=SensorPath(seed=11))
    return simulate(p, defects, rpm=rpm, duration_s=1.0, fs=FS, sensor=True).accel_g[:, 0], p.bearing


@pytest.mark.parametrize("defects,truth", [((), "healthy"), ((Defect(kind="outer", width_m=1.25e-3),), "outer_race")])
def test_rsm_separates_healthy_and_outer_race_at_5000_rpm(assessor, defects, truth):
    x, g = window(defects, 5000)
    d = diagnose_signal(x, FS, g, 5000 / 60, assessors=[assessor])
    notes = d.provenance["assessor_notes"]["rsm"]
    assert notes["applicable"] and notes["best"] == truth
    assert d.fault == truth
    assert d.model_versions["rsm"] == assessor.version
    chi2 = notes["chi2"]
    other = "outer_race" if truth == "healthy" else "healthy"
    assert chi2[other] > 50 * max(chi2[truth], 1.0)  # measured: 421 vs 2.1 (healthy), 24425 vs 1.4 (outer)


def test_rsm_moves_the_healthy_verdict_towards_healthy(assessor):
    x, g = window((), 5000)
    alone = diagnose_signal(x, FS, g, 5000 / 60)
    fused = diagnose_signal(x, FS, g, 5000 / 60, assessors=[assessor])
    assert fused.probabilities["healthy"] > alone.probabilities["healthy"]


def test_rsm_stays_out_where_it_does_not_apply(assessor):
    x, g = window((), 6000)  # above the surfaces' 1000-5000 rpm
    d = diagnose_signal(x, FS, g, 6000 / 60, assessors=[assessor])
    notes = d.provenance["assessor_notes"]["rsm"]
    assert notes["applicable"] is False and "outside" in notes["reasons"][0]
    alone = diagnose_signal(x, FS, g, 6000 / 60)
    assert d.probabilities == pytest.approx(alone.probabilities)  # no opinion: the verdict is unchanged
    other = lookup_bearing("6205")
    d = diagnose_signal(window((), 3000)[0], FS, other, 50.0, assessors=[assessor])
    assert d.provenance["assessor_notes"]["rsm"]["applicable"] is False


def test_rsm_abstains_on_another_machine(assessor):
    # The same healthy kankar2011 bearing at 5000 rpm on another machine: heavier load, another housing
    # resonance. No hypothesis explains its responses (measured reduced chi2 far above 10), so the RSM gives
    # no opinion rather than a confident wrong one; on the rig's own machine it applies (test above).
    p = RigParameters(load_n=800.0, sensor=SensorPath(seed=11, resonance_hz=2200.0))
    x = simulate(p, (), rpm=5000, duration_s=1.0, fs=FS, sensor=True).accel_g[:, 0]
    d = diagnose_signal(x, FS, p.bearing, 5000 / 60, assessors=[assessor])
    notes = d.provenance["assessor_notes"]["rsm"]
    assert notes["applicable"] is False and "no hypothesis explains the window" in notes["reasons"][0]
    assert notes["temper"] > assessor.max_reduced_chi2
    assert d.provenance["assessor_scores"]["rsm"] == {}
