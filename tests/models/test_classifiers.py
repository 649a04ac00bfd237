"""Classifiers: scikit-learn conventions, calibrated probabilities, and better-than-chance fault
classification on held-out rig recordings (small, fast designs)."""
from __future__ import annotations

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.utils.estimator_checks import parametrize_with_checks

from models.classifiers import KINDS, LABELS, EnsembleClassifier, FaultClassifier, default_features
from models.training import (
    Recording,
    confusion_matrix,
    cross_validate_by_group,
    dataset_from_recordings,
    evaluate,
    macro_f1,
    rig_design,
    rig_recordings,
    windows_of,
)
from simulator.errors import InputError
from simulator.geometry import lookup_bearing


def _rig(n: int, seed: int):
    # One bearing, 1 s recordings at 1500–3000 rpm: ~20 ms of simulation + features per recording.
    cases = rig_design(n, seed=seed, bearings=("6205",), duration_s=1.0, rpm_range=(1500.0, 3000.0))
    return dataset_from_recordings(rig_recordings(cases))


@pytest.fixture(scope="module")
def rig_data():
    # Train and test designs from different seeds: every test recording is unseen (new defect sizes,
    # speeds, sensor resonances, noise), not another window of a training recording.
    return _rig(48, seed=11), _rig(24, seed=12)


def test_design_is_balanced_and_varied():
    cases = rig_design(40, seed=3)
    labels = [c.label for c in cases]
    assert {lab: labels.count(lab) for lab in LABELS} == {lab: 10 for lab in LABELS}
    assert len({c.params.bearing.name for c in cases}) >= 3
    assert len({c.rpm for c in cases}) == 40  # continuous draws, no repeats
    assert any(len(c.defects) == 2 for c in cases)  # secondary defects occur
    assert all(len(c.defects) == 0 for c in cases if c.label == "healthy")


#: Window accuracy and macro-F1 each kind measured on these seeds (24 unseen recordings, one window each:
#: one window is 0.042): svm 0.875 / 0.873, mlp 0.958 / 0.958, forest 1.0 / 1.0. The floors are one window
#: under them — a regression of more than one recording fails, the seeded run itself never does.
FLOORS = {"svm": (0.83, 0.82), "mlp": (0.91, 0.91), "forest": (0.95, 0.95)}


@pytest.mark.parametrize("kind", KINDS)
def test_each_kind_keeps_its_measured_accuracy_on_unseen_recordings(rig_data, kind):
    train, test = rig_data
    model = FaultClassifier(kind=kind, features=default_features(), grid={})
    assert model.fit(train.X, train.y, train.groups) is model
    ev = evaluate(model, test)
    acc_floor, f1_floor = FLOORS[kind]
    assert ev["windows"]["accuracy"] >= acc_floor
    assert ev["windows"]["macro_f1"] >= f1_floor
    assert np.array(ev["windows"]["confusion"]).sum() == len(test)


def test_probabilities_are_calibrated_distributions(rig_data):
    train, test = rig_data
    model = FaultClassifier(kind="forest", features=default_features(), grid={}).fit(train.X, train.y, train.groups)
    p = model.predict_proba(test.X)
    assert p.shape == (len(test), len(LABELS))
    assert np.allclose(p.sum(axis=1), 1.0)
    assert np.all((p >= 0) & (p <= 1))
    assert list(model.classes_) == sorted(LABELS)
    # Calibrated: the mean probability of the predicted class is within 0.2 of the accuracy on these
    # unseen recordings (24 recordings, 48 windows: the binomial s.d. of the accuracy alone is ~0.07).
    conf = p.max(axis=1).mean()
    acc = np.mean(model.predict(test.X) == test.y)
    assert abs(conf - acc) < 0.2


def test_grid_search_and_ensemble(rig_data):
    train, test = rig_data
    grids = {"svm": {"clf__C": [1.0, 10.0]}, "forest": {"clf__max_depth": [4, 8]}}
    ens = EnsembleClassifier(kinds=("svm", "forest"), features=default_features(), grids=grids)
    seen = []
    ens.fit(train.X, train.y, train.groups, progress=seen.append)
    assert seen == ["svm", "forest"]
    assert ens.members_[0].best_params_["clf__C"] in (1.0, 10.0)
    assert 0.0 <= ens.members_[1].cv_score_ <= 1.0
    members = ens.member_proba(test.X)
    assert np.allclose(ens.predict_proba(test.X), (members["svm"] + members["forest"]) / 2)
    assert np.mean(ens.predict(test.X) == test.y) >= 0.6  # as above: chance is 0.25


def test_sklearn_conventions():
    m = FaultClassifier(kind="svm", cv=4)
    assert m.get_params()["cv"] == 4
    c = clone(m)
    assert c.get_params() == m.get_params()
    assert not [k for k in vars(m) if k.endswith("_")]  # __init__ stores parameters only
    rng = np.random.default_rng(0)
    X = rng.normal(size=(60, 3))
    y = np.where(X[:, 0] > 0, "a", "b")
    m.fit(X, y)  # no groups: stratified folds
    learned = [k for k in vars(m) if k.endswith("_")]
    assert {"classes_", "model_", "best_params_", "feature_version_"} <= set(learned)
    assert np.mean(m.predict(X) == y) > 0.9  # a linearly separable toy problem


def test_refusals():
    with pytest.raises(InputError, match="unknown classifier kind"):
        FaultClassifier(kind="boosting").fit(np.zeros((8, 2)), np.array(["a", "b"] * 4))
    with pytest.raises(InputError, match="1 class"):
        FaultClassifier().fit(np.zeros((8, 2)), np.array(["a"] * 8))
    with pytest.raises(InputError, match="feature version"):
        FaultClassifier(features=default_features()).fit(np.zeros((8, 5)), np.array(["a", "b"] * 4))
    with pytest.raises(InputError, match="at least 2 groups"):
        FaultClassifier().fit(np.zeros((8, 2)), np.array(["a", "b"] * 4), groups=np.zeros(8))


def test_cross_validation_holds_out_whole_recordings(rig_data):
    train, _ = rig_data
    seen_train_groups = []

    class Spy(FaultClassifier):
        def fit(self, X, y, groups=None):
            seen_train_groups.append(set(groups))
            return super().fit(X, y, groups)

    sub = train.subset(np.isin(train.groups, np.unique(train.groups)[:12]))
    cv = cross_validate_by_group(lambda: Spy(kind="svm", grid={}), sub)
    held = list(dict.fromkeys(sub.groups))
    assert len(seen_train_groups) == len(held)
    for g, tr in zip(held, seen_train_groups):
        assert g not in tr
    assert cv["recordings"]["n"] == len(held)


def test_metrics_and_windows():
    assert confusion_matrix(["healthy", "ball"], ["ball", "ball"]).tolist() == [
        [0, 0, 0, 1], [0, 0, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1]]
    assert macro_f1(["a", "b"], ["a", "b"]) == 1.0
    assert macro_f1(["a", "a"], ["b", "b"]) == 0.0
    rec = Recording(x=np.zeros(30_000), fs=12_000.0, shaft_hz=29.5, geometry=lookup_bearing("6205"),
                    label="healthy", name="r")
    assert len(windows_of(rec)) == 2  # 2.5 s in 1 s windows, no overlap
    with pytest.raises(InputError, match="label"):
        Recording(x=np.zeros(10), fs=1.0, shaft_hz=1.0, geometry=lookup_bearing("6205"), label="broken", name="r")


# scikit-learn's own estimator checks (CONVENTIONS.md): cloning, fitted-state errors, input validation,
# dtype and shape handling, pickling in memory, ... on the cheap SVM path (no grid: ~1 s each).
@parametrize_with_checks([FaultClassifier(kind="svm", grid={}),
                          EnsembleClassifier(kinds=("svm",), grids={"svm": {}})])
def test_sklearn_estimator_checks(estimator, check):
    check(estimator)


def test_calibration_table_measures_over_confidence():
    from models.training import calibration_table

    rng = np.random.default_rng(0)
    conf = rng.uniform(0.2, 1.0, 4000)
    calibrated = calibration_table(conf, rng.uniform(size=conf.size) < conf)
    # A predictor right with exactly its stated probability: ECE only from sampling (±~0.02 per bin of ~800).
    assert calibrated["ece"] < 0.03
    over = calibration_table(conf, rng.uniform(size=conf.size) < conf - 0.2)
    assert over["ece"] == pytest.approx(0.2, abs=0.04) and over["mean_confidence"] > over["accuracy"]
    assert sum(b["n"] for b in calibrated["bins"]) == conf.size
    assert calibration_table([1.0, 1.0], [True, False])["bins"][-1]["n"] == 2  # 1.0 falls in the top bin
    with pytest.raises(InputError):
        calibration_table([1.2], [True])
