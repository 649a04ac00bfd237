"""Fusion: the classifier assessor's log-odds, the fused verdict on rig records, the disagreement and
out-of-range guards, and the versions recorded."""
from __future__ import annotations

import numpy as np
import pytest

from models.classifiers import EnsembleClassifier, feature_set
from models.training import dataset_from_recordings, rig_design, rig_recordings
from monitor.analysis.fusion import ClassifierAssessor, fused_diagnosis
from simulator.errors import InputError


@pytest.fixture(scope="module")
def rig():
    cases = rig_design(48, seed=21, bearings=("6205",), duration_s=1.0, rpm_range=(1500.0, 3000.0),
                       fault_to_background_db=(5.0, 20.0))
    recs = rig_recordings(cases)
    return recs, dataset_from_recordings(recs)


@pytest.fixture(scope="module")
def model(rig):
    _, data = rig
    return EnsembleClassifier(kinds=("svm",), features=feature_set("envelope"), grids={"svm": {}}).fit(
        data.X, data.y, data.groups)


def _fresh(label: str, seed: int):
    cases = [c for c in rig_design(8, seed=seed, bearings=("6205",), duration_s=2.0, rpm_range=(1500.0, 3000.0),
                                   fault_to_background_db=(15.0, 20.0)) if c.label == label]
    return cases[0].simulate()


@pytest.mark.parametrize("label", ["healthy", "outer_race", "inner_race", "ball"])
def test_fused_verdict_on_unseen_rig_records(model, label):
    # 15–20 dB fault-to-background: clear faults, so every part should agree and the fusion with it.
    rec = _fresh(label, seed=99)
    d = fused_diagnosis(rec.x, rec.fs, rec.geometry, rec.shaft_hz, parts=("envelope", "classifier"),
                        classifier=ClassifierAssessor(model, {"sha256": "abc123def4567"}))
    assert d.fault == label
    assert 0.5 < d.confidence <= 1.0
    assert d.model_versions["classifier"].startswith("abc123def456/features-")
    notes = d.provenance["assessor_notes"]["classifier"]
    assert notes["applicable"] and notes["predicted"] == label
    parts = d.provenance["fusion"]["part_probabilities"]
    assert set(parts) == {"envelope", "classifier"}
    assert abs(sum(parts["classifier"].values()) - 1.0) < 1e-9


def test_classifier_scores_are_log_odds_against_healthy(model):
    rec = _fresh("inner_race", seed=99)
    from monitor.analysis.diagnosis import analyse, DiagnosisConfig

    ctx = analyse(rec.x, rec.fs, rec.geometry, rec.shaft_hz, DiagnosisConfig())
    a = ClassifierAssessor(model, {})(ctx)
    p = a.notes["probabilities"]
    assert a.scores["inner_race"] == pytest.approx(np.log(p["inner_race"] / p["healthy"]), abs=1e-3)
    assert a.notes["windows"] == 3  # 2 s record, 1 s windows every 0.5 s (the training default)
    # The card's training window length is honoured: 2 s windows → the whole record is one window.
    two = ClassifierAssessor(model, {"data": {"windows": {"window_s": 2.0}}})
    assert two.window_s == 2.0 and two(ctx).notes["window_s"] == 2.0
    # No cage class in the training data: cage is only ever explained away (a race fault is seen here).
    assert a.scores["cage"] == -3.0


def test_a_whole_record_window_reuses_the_diagnosis_spectrum_with_identical_features(model):
    # The daemon's case, a record that is one classifier window: the features take the diagnosis's rfft
    # (at 25.6 kHz here, so the spectral resampling runs) and must equal the standalone features bit for bit.
    from monitor.analysis.diagnosis import DiagnosisConfig, analyse
    from monitor.dsp.features import extract_features

    rec = _fresh("outer_race", seed=99)
    x = np.interp(np.arange(25600) / 25600.0, np.arange(rec.x.size) / rec.fs, rec.x)  # 1 s at 25.6 kHz
    ctx = analyse(x, 25600.0, rec.geometry, rec.shaft_hz, DiagnosisConfig())
    seen = {}

    class Spy:
        classes_ = model.classes_

        def out_of_range_fraction(self, X, sigma):
            seen["X"] = X
            return 0.0

        def predict_proba(self, X):
            return model.predict_proba(X)

    a = ClassifierAssessor(Spy(), {"data": {"windows": {"window_s": 1.0}}})(ctx)
    assert a.notes["windows"] == 1
    alone = extract_features(x, 25600.0, rec.geometry, ctx.shaft_hz).values
    np.testing.assert_array_equal(seen["X"][0], alone)


class FixedOpinion:
    """An assessor with a fixed, confident opinion (stands for a part outside what it knows)."""

    name = "classifier"
    version = "test"
    weight = 1.0

    def __init__(self, scores):
        self.scores = scores

    def __call__(self, ctx):
        from monitor.analysis.diagnosis import Assessment

        return Assessment(assessor=self.name, version=self.version, scores=self.scores)


def test_strong_disagreement_gives_unknown():
    rec = _fresh("inner_race", seed=99)
    # The envelope finds inner-race lines; a part ~99 % sure of an outer race, of which there is no line
    # family, contradicts it: neither names the fault.
    liar = FixedOpinion({"outer_race": 5.0})
    d = fused_diagnosis(rec.x, rec.fs, rec.geometry, rec.shaft_hz, parts=("envelope", "classifier"), classifier=liar)
    assert d.fault == "unknown"
    assert "parts disagree" in d.reason and "envelope finds inner race lines" in d.reason
    assert "classifier says outer race (0.99)" in d.reason and "no outer race line family" in d.reason
    # Its 5 nats for the outer race did not count: the fused outer-race odds are the envelope's alone.
    alone = fused_diagnosis(rec.x, rec.fs, rec.geometry, rec.shaft_hz, parts=("envelope",))
    assert d.probabilities["outer_race"] / d.probabilities["healthy"] == pytest.approx(
        alone.probabilities["outer_race"] / alone.probabilities["healthy"], rel=1e-9)
    # A mild contrary opinion (p ≈ 0.73 < 0.9) is no contradiction.
    mild = FixedOpinion({"outer_race": 1.0})
    d = fused_diagnosis(rec.x, rec.fs, rec.geometry, rec.shaft_hz, parts=("envelope", "classifier"), classifier=mild)
    assert d.fault == "inner_race"


def test_a_sum_that_is_no_parts_first_choice_gives_unknown():
    # Inner-race and ball impacts in one record (simulator.signals, −3 dB each): the envelope detects
    # both and ranks the inner race first (0.56 against 0.44).
    from simulator.signals import synthetic_case

    healthy, inner, ball = (synthetic_case(42, label=lab, snr_db=-3.0, knocks=False)
                            for lab in ("healthy", "inner_race", "ball"))
    x = inner.x + (ball.x - healthy.x)  # the same background (seed) under both faults
    args = (x, inner.fs, inner.geometry, inner.nominal_hz)
    alone = fused_diagnosis(*args, parts=("envelope",))
    assert alone.fault == "inner_race" and set(alone.provenance["assessor_notes"]["envelope"]["detected"]) == {
        "inner_race", "ball"}
    # A part that ranks the ball first may re-rank the two the physics detects: ball.
    d = fused_diagnosis(*args, parts=("envelope", "classifier"), classifier=FixedOpinion({"ball": 1.5}))
    assert d.fault == "ball"
    # A part that ranks an outer race first (p 0.57: no confident contradiction) and the ball second
    # tips the sum to the ball, which neither part chose: unknown, and the reason says so.
    d = fused_diagnosis(*args, parts=("envelope", "classifier"),
                        classifier=FixedOpinion({"outer_race": 2.0, "ball": 1.5}))
    assert d.fault == "unknown", d.reason
    assert "envelope says inner race" in d.reason and "classifier says outer race" in d.reason
    assert "ball, their sum, is no part's first choice" in d.reason


def test_no_fault_out_of_no_evidence():
    # A healthy record: the envelope finds no family. A part sure of a ball fault (as the shipped model of
    # issue 15 was on other machines' healthy windows) must not make one: healthy, not unknown either.
    rec = _fresh("healthy", seed=99)
    alone = fused_diagnosis(rec.x, rec.fs, rec.geometry, rec.shaft_hz, parts=("envelope",))
    sure = FixedOpinion({"ball": 9.0, "outer_race": 3.0})
    d = fused_diagnosis(rec.x, rec.fs, rec.geometry, rec.shaft_hz, parts=("envelope", "classifier"), classifier=sure)
    assert alone.fault == d.fault == "healthy"
    assert d.probabilities == pytest.approx(alone.probabilities, rel=1e-9)
    assert d.provenance["fusion"]["physics_supports"] == []
    # Evidence for healthy does count: a part may make a fault less likely.
    calm = FixedOpinion({"ball": -3.0})
    d = fused_diagnosis(rec.x, rec.fs, rec.geometry, rec.shaft_hz, parts=("envelope", "classifier"), classifier=calm)
    assert d.probabilities["ball"] < alone.probabilities["ball"]


def test_out_of_range_classifier_abstains(model):
    ca = ClassifierAssessor(model, {})
    # Rows at the training median are in range; rows 100 robust s.d. away in every feature are not.
    oor, frac_in, nov_in = ca.out_of_range(_rows(model))
    assert not oor and frac_in == 0.0 and nov_in < 1.0
    far = _rows(model)
    far[:, model.members_[0].columns_] += 100.0 * model.members_[0].train_scale_
    oor, frac_out, nov_out = ca.out_of_range(far)
    assert oor and frac_out == 1.0 and nov_out > 1.0
    # And in a diagnosis: an out-of-range classifier abstains, the envelope decides if it is decisive.
    rec = _fresh("outer_race", seed=99)

    class Far(ClassifierAssessor):
        def out_of_range(self, X):
            return True, 1.0, 10.0

    d = fused_diagnosis(rec.x, rec.fs, rec.geometry, rec.shaft_hz, parts=("envelope", "classifier"),
                        classifier=Far(model, {}))
    notes = d.provenance["assessor_notes"]["classifier"]
    assert notes["applicable"] is False and notes["out_of_range"] is True
    assert "classifier" not in d.provenance["fusion"]["part_probabilities"]
    assert d.fault == "outer_race" and d.confidence >= 0.9


def _rows(model) -> np.ndarray:
    """Feature rows (full vector width) at the training median of the used columns."""
    m = model.members_[0]
    X = np.zeros((3, m.n_features_in_))
    X[:, m.columns_] = m.train_median_
    return X


def test_parts_are_checked(model):
    rec = _fresh("healthy", seed=99)
    with pytest.raises(InputError, match="unknown fusion part"):
        fused_diagnosis(rec.x, rec.fs, rec.geometry, rec.shaft_hz, parts=("envelope", "tea-leaves"))
    d = fused_diagnosis(rec.x, rec.fs, rec.geometry, rec.shaft_hz, parts=("envelope",))
    assert set(d.provenance["fusion"]["part_probabilities"]) == {"envelope"}


def test_shipped_artifacts_by_default_on_a_bundled_sample():
    # Smoke test of the shipped defaults (classifier artifact + RSM bundle) on a bundled CWRU excerpt
    # (Case Western Reserve University Bearing Data Center). Not a generalisation test: the shipped
    # classifier was trained on the full CWRU files; docs/classifiers.md has the held-out figures.
    from pathlib import Path

    from monitor.io.readers import read_recording
    from simulator.geometry import lookup_bearing

    path = Path(__file__).resolve().parents[3] / "monitor" / "samples" / "cwru_ir007_1hp.npz"
    rec = read_recording(path)
    d = fused_diagnosis(rec.samples, rec.fs, lookup_bearing("6205"), rec.rpm / 60.0)
    assert d.fault == "inner_race"
    assert {"envelope", "rsm", "classifier"} <= set(d.model_versions)
    from monitor.dsp.features import FEATURE_VERSION

    assert d.model_versions["classifier"].endswith(f"/features-{FEATURE_VERSION}")
    # The RSM surfaces are for the paper's bearing: on a 6205 the RSM abstains and says why.
    assert d.provenance["assessor_notes"]["rsm"]["applicable"] is False


def test_analyse_and_measure_shares_the_fft_and_changes_nothing():
    """The daemon workers' `analyse_and_measure` takes one FFT for the diagnosis and the condition values:
    the same diagnosis and values as `analyse_window` and `measure` called apart (bit for bit in m/s²; in
    g the spectrum is scaled instead of the samples, equal to rounding)."""
    from monitor.analysis.pipeline import analyse_and_measure, analyse_window
    from monitor.condition.condition import Iso20816Spec, measure
    from simulator.defects import Defect
    from simulator.geometry import lookup_bearing
    from simulator.rig import Rig

    fs = 25_600.0
    rig = Rig(defects=[Defect(kind="outer")], rpm=5000, fs=fs, sensor=True)
    rig.read(int(fs))
    x = rig.read(int(fs)).accel_ms2[:, 0].copy()
    g, shaft = lookup_bearing("kankar2011"), 5000 / 60
    iso = Iso20816Spec(group="group2", support="rigid")
    d, m = analyse_and_measure(x, fs, g, shaft, units="m/s^2", iso=iso, provenance={"key": "k"})
    assert d.model_dump() == analyse_window(x, fs, g, shaft, provenance={"key": "k"}).model_dump()
    assert m == measure(x, fs, "m/s^2", shaft, iso)
    assert d.fault == "outer_race" and m["velocity_rms_mm_s"] > 0
    xg = x / 9.80665
    _, mg = analyse_and_measure(xg, fs, g, shaft, units="g", iso=iso)
    assert mg["velocity_rms_mm_s"] == pytest.approx(measure(xg, fs, "g", shaft, iso)["velocity_rms_mm_s"], rel=1e-12)
    with pytest.raises(InputError):  # a bad window is refused as the diagnosis refuses it
        analyse_and_measure(np.full(x.size, np.nan), fs, g, shaft)


def test_the_shipped_classifier_knows_what_it_has_not_seen():
    # The novelty test (models.classifiers.novelty_ratio) on the shipped model: a bundled CWRU excerpt
    # (of a bench it was trained on) is in its domain; a gearbox — a 60-tooth mesh with its shaft
    # sidebands, the kind of machine it has never seen, and whose envelope is all shaft lines — is not,
    # and there the classifier abstains and says why, while the envelope still decides.
    from pathlib import Path

    from monitor.analysis.diagnosis import DiagnosisConfig, analyse
    from monitor.analysis.fusion import shipped_classifier
    from monitor.io.readers import read_recording
    from simulator.geometry import lookup_bearing

    ca = shipped_classifier()
    g = lookup_bearing("6205")
    path = Path(__file__).resolve().parents[3] / "monitor" / "samples" / "cwru_ir007_1hp.npz"
    rec = read_recording(path)
    seen = ca(analyse(rec.samples, rec.fs, g, rec.rpm / 60.0, DiagnosisConfig()))
    assert seen.notes["applicable"] and seen.notes["novelty"] < 1.0
    fs, fr = 25600.0, 25.0
    t = np.arange(int(2 * fs)) / fs
    gearbox = sum(np.sin(2 * np.pi * (60 + j) * fr * t) / (1 + abs(j)) for j in range(-3, 4))
    gearbox = gearbox + 0.1 * np.random.default_rng(0).standard_normal(t.size)
    other = ca(analyse(gearbox, fs, g, fr, DiagnosisConfig()))
    assert other.notes["out_of_range"] and other.notes["novelty"] > 1.0 and other.scores == {}
    assert "farther from the training windows" in other.notes["reasons"][0]
    d = fused_diagnosis(gearbox, fs, g, fr)
    assert "classifier" not in d.provenance["fusion"]["part_probabilities"] and d.fault == "healthy"


def test_a_learned_part_cannot_take_a_detected_fault_to_one_the_envelope_only_supports():
    # Judged by machine, a classifier's re-ranking of a detected fault towards a merely supported one
    # (a gated family at half the detection level) lost a right verdict on the bench it had not seen
    # (CWRU OR014: outer race → ball, docs/classifiers.md) and won none. The envelope detects the inner
    # race on this record and supports a ball family; a part that pushes ball by 8.5 nats cannot move it.
    from monitor.analysis.diagnosis import diagnose_signal
    from simulator.signals import synthetic_case

    r = synthetic_case(1018, label="inner_race")
    alone = diagnose_signal(r.x, r.fs, r.geometry, r.nominal_hz)
    notes = alone.provenance["assessor_notes"]["envelope"]
    assert notes["detected"] == ["inner_race"] and "ball" in notes["supported"]
    gap = (alone.provenance["assessor_scores"]["envelope"]["inner_race"]
           - alone.provenance["assessor_scores"]["envelope"]["ball"])
    push = FixedOpinion({"ball": gap + 0.3})  # enough to outrank the inner race if it counted
    d = diagnose_signal(r.x, r.fs, r.geometry, r.nominal_hz, assessors=[push])
    assert d.fault == "inner_race", d.reason
    assert d.probabilities["ball"] / d.probabilities["healthy"] == pytest.approx(
        alone.probabilities["ball"] / alone.probabilities["healthy"], rel=1e-9)
