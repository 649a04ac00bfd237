"""Artifacts: round trip with identical probabilities, a model card that says what it is, and refusal of
tampered, swapped, untrusted or out-of-version files."""
from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest
import skops.io as sio

from models.artifacts import (
    DEFAULT_NAME,
    SHIPPED_DIR,
    TRUSTED_TYPES,
    load_classifier,
    read_card,
    save_classifier,
    sha256_of,
)
from models.classifiers import EnsembleClassifier
from monitor.dsp.features import FEATURE_VERSION
from simulator.errors import InputError


@pytest.fixture(scope="module")
def fitted():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(120, 5))
    y = np.array(["healthy", "outer_race", "ball"] * 40)
    X[:, 0] += 2.0 * (y == "healthy")
    X[:, 1] += 2.0 * (y == "ball")
    groups = np.repeat(np.arange(12), 10)
    grids = {"svm": {}, "mlp": {}, "forest": {}}
    return EnsembleClassifier(grids=grids).fit(X, y, groups), X


def test_round_trip(tmp_path, fitted):
    model, X = fitted
    before = model.predict_proba(X)
    card_file = save_classifier(model, tmp_path / "m", data={"source": "toy"}, metrics={"f1": 0.9})
    assert card_file.name == "m.card.json"
    loaded, card = load_classifier(tmp_path / "m")
    # Bit-identical: skops stores the arrays exactly (.npy), nothing is recomputed.
    assert np.array_equal(loaded.predict_proba(X), before)
    assert card["features"]["version"] == FEATURE_VERSION
    assert card["model"]["kinds"] == ["svm", "mlp", "forest"]
    assert card["data"] == {"source": "toy"} and card["metrics"] == {"f1": 0.9}
    assert {"python", "numpy", "scikit-learn", "skops"} <= set(card["versions"])
    assert card["sha256"] == sha256_of(tmp_path / "m.skops")
    # Any of the pair's names finds it.
    assert load_classifier(tmp_path / "m.skops")[1] == load_classifier(tmp_path / "m.card.json")[1]
    # Training-only MLP state is not shipped.
    assert not hasattr(loaded.members_[1].model_.calibrated_classifiers_[0].estimator[-1], "loss_curve_")


def test_tampered_model_file_is_refused(tmp_path, fitted):
    model, _ = fitted
    save_classifier(model, tmp_path / "m", data={}, metrics={})
    blob = bytearray((tmp_path / "m.skops").read_bytes())
    blob[len(blob) // 2] ^= 0x01
    (tmp_path / "m.skops").write_bytes(bytes(blob))
    with pytest.raises(InputError, match="SHA-256"):
        load_classifier(tmp_path / "m")


class Payload:
    """A type no artifact may contain (stands for anything an attacker would like constructed)."""

    def __init__(self):
        self.command = "rm -rf /"


def test_untrusted_type_is_refused_even_with_a_matching_hash(tmp_path, fitted):
    model, _ = fitted
    save_classifier(model, tmp_path / "m", data={}, metrics={})
    sio.dump({"model": Payload()}, tmp_path / "evil.skops", compression=zipfile.ZIP_DEFLATED)
    card = json.loads((tmp_path / "m.card.json").read_text())
    card["model_file"] = "evil.skops"
    card["sha256"] = sha256_of(tmp_path / "evil.skops")  # the attacker also rewrote the card
    (tmp_path / "m.card.json").write_text(json.dumps(card))
    with pytest.raises(InputError, match="untrusted types .*Payload"):
        load_classifier(tmp_path / "m")


def test_other_refusals(tmp_path, fitted):
    model, _ = fitted
    with pytest.raises(InputError, match="no model card"):
        load_classifier(tmp_path / "missing")
    (tmp_path / "junk.card.json").write_text("{not json")
    with pytest.raises(InputError, match="not valid JSON"):
        load_classifier(tmp_path / "junk")
    (tmp_path / "other.card.json").write_text(json.dumps({"format": "something-else"}))
    with pytest.raises(InputError, match="not a bearing-monitor classifier card"):
        load_classifier(tmp_path / "other")
    save_classifier(model, tmp_path / "m", data={}, metrics={})
    card = json.loads((tmp_path / "m.card.json").read_text())
    card["features"]["version"] = "0"
    (tmp_path / "m.card.json").write_text(json.dumps(card))
    with pytest.raises(InputError, match="feature version '0'.*retrain"):
        load_classifier(tmp_path / "m")
    card["features"]["version"] = FEATURE_VERSION
    card["model_file"] = "../elsewhere.skops"
    (tmp_path / "m.card.json").write_text(json.dumps(card))
    with pytest.raises(InputError, match="not a file name beside it"):
        load_classifier(tmp_path / "m")
    card["model_file"] = "gone.skops"
    (tmp_path / "m.card.json").write_text(json.dumps(card))
    with pytest.raises(InputError, match="not found beside it"):
        load_classifier(tmp_path / "m")


def test_trusted_list_is_explicit_and_minimal(tmp_path, fitted):
    model, _ = fitted
    save_classifier(model, tmp_path / "m", data={}, metrics={})
    needed = set(sio.get_untrusted_types(file=tmp_path / "m.skops"))
    # Everything the file needs beyond skops' defaults is on the list, and the list holds nothing the
    # ensemble does not need (isotonic calibration would add nothing here: sigmoid is the default).
    assert needed == set(TRUSTED_TYPES)


def test_shipped_artifact_loads_and_is_small():
    card_file = SHIPPED_DIR / f"{DEFAULT_NAME}.card.json"
    assert card_file.is_file(), "the daemon's default classifier is not shipped"  # it is: never skipped
    card = read_card(card_file)
    model, _ = load_classifier()
    assert (SHIPPED_DIR / card["model_file"]).stat().st_size < 2_000_000
    assert card["features"]["version"] == FEATURE_VERSION
    assert sorted(model.classes_) == sorted(card["model"]["classes"])


def test_sequential_forest_prediction_is_bit_identical():
    """The loaded artifact's forests predict through `_forest_proba`: the same numbers as scikit-learn's."""
    import numpy as np
    from sklearn.ensemble import RandomForestClassifier

    from models.artifacts import _forest_proba

    rng = np.random.default_rng(0)
    X, y = rng.normal(size=(200, 6)), rng.integers(0, 3, 200)
    forest = RandomForestClassifier(n_estimators=30, random_state=0).fit(X, y)
    Xt = rng.normal(size=(5, 6))
    assert np.array_equal(_forest_proba(forest, Xt), forest.predict_proba(Xt))


def test_shipped_artifact_has_its_forest_on_the_sequential_path():
    from models.artifacts import _forest_proba, load_classifier

    model, _ = load_classifier()
    patched = [step for m in model.members_ for cc in m.model_.calibrated_classifiers_
               for _, step in getattr(cc.estimator, "steps", [])
               if getattr(getattr(step, "predict_proba", None), "__func__", None) is _forest_proba]
    assert patched, "the shipped ensemble's random forest should predict through _forest_proba"


def _sklearn_member_proba(model, X):
    """The reference: scikit-learn's own path (the class methods, not a loaded model's fast attributes)."""
    return EnsembleClassifier.member_proba(model, X)


def test_fast_predictor_is_bit_identical(fitted):
    """`FastPredictor` reproduces scikit-learn's probabilities exactly (the bar: equal, not close),
    also for rows far outside the training data and a two-layer MLP / deeper forest."""
    from models.artifacts import FastPredictor

    model, X = fitted
    rng = np.random.default_rng(3)
    Xt = np.vstack([X[:20], 50.0 * rng.normal(size=(10, X.shape[1])), X[:1] + 1e-9])
    y = np.array(["healthy", "outer_race", "ball", "inner_race"] * 30)
    deep = EnsembleClassifier(kinds=("mlp", "forest"), grids={"mlp": {"clf__hidden_layer_sizes": [(8, 4)]},
                                                             "forest": {"clf__max_depth": [None]}})
    deep.fit(X, y, np.repeat(np.arange(12), 10))
    for m in (model, deep):
        fast = FastPredictor(m)
        ref, got = _sklearn_member_proba(m, Xt), fast.member_proba(Xt)
        assert list(got) == list(ref)
        for kind in ref:
            assert np.array_equal(got[kind], ref[kind]), kind
        assert np.array_equal(fast.predict_proba(Xt[:1]), EnsembleClassifier.predict_proba(m, Xt[:1]))
        assert fast.out_of_range_fraction(Xt, 8.0) == EnsembleClassifier.out_of_range_fraction(m, Xt, 8.0)
    bad = Xt[:2].copy()
    bad[0, 1] = np.nan
    with pytest.raises(ValueError):  # as scikit-learn: NaN is refused, not predicted
        fast.member_proba(bad)
    with pytest.raises(ValueError):
        fast.member_proba(Xt[:, :-1])


def test_shipped_artifact_predicts_on_the_fast_path_bit_identically():
    from models.artifacts import load_classifier
    from monitor.benchmarks.diagnosis import FS, SHAFT_HZ, window
    from monitor.dsp.features import extract_features
    from simulator import lookup_bearing

    model, _ = load_classifier()
    assert hasattr(model, "fast_predictor_"), "the shipped ensemble should predict through FastPredictor"
    g = lookup_bearing("6205")
    X = np.vstack([extract_features(window(seed), FS, g, SHAFT_HZ).values for seed in range(3)])
    ref, got = _sklearn_member_proba(model, X), model.member_proba(X)
    for kind in ref:
        assert np.array_equal(got[kind], ref[kind]), kind


def test_the_shipped_model_needs_only_the_features_it_reads():
    """The live path computes only the envelope group the shipped model reads (the rest NaN): the same
    probabilities, on the fast path and on scikit-learn's, as from the full vector; NaN in a column the
    model reads is still refused by both."""
    from models.artifacts import load_classifier
    from models.classifiers import EnsembleClassifier, feature_names_read
    from monitor.benchmarks.diagnosis import FS, SHAFT_HZ, window
    from monitor.dsp.features import extract_features, feature_names, groups_of
    from simulator import lookup_bearing

    model, _ = load_classifier()
    read = feature_names_read(model)
    assert groups_of(read) == ("envelope",)
    g = lookup_bearing("6205")
    full = np.vstack([extract_features(window(seed), FS, g, SHAFT_HZ).values for seed in range(3)])
    part = np.vstack([extract_features(window(seed), FS, g, SHAFT_HZ, groups=("envelope",)).values
                      for seed in range(3)])
    assert np.isnan(part).any() and not np.isnan(full).any()
    for fn in (model.member_proba, lambda X: EnsembleClassifier.member_proba(model, X)):
        a, b = fn(full), fn(part)
        for kind in a:
            assert np.array_equal(a[kind], b[kind]), kind
    assert model.out_of_range_fraction(part, 8.0) == model.out_of_range_fraction(full, 8.0)
    bad = part.copy()
    bad[0, feature_names().index(read[0])] = np.nan
    for fn in (model.member_proba, lambda X: EnsembleClassifier.member_proba(model, X),
               lambda X: model.out_of_range_fraction(X, 8.0)):
        with pytest.raises(ValueError, match="features the model reads"):
            fn(bad)


def test_a_loaded_model_saves_again_without_its_fast_paths(tmp_path, fitted):
    """load_classifier attaches fast methods to the instance; saving that model again stores the
    estimator as trained (skops would refuse bound methods) and it loads with the same probabilities."""
    model, X = fitted
    save_classifier(model, tmp_path / "a", data={}, metrics={})
    loaded, _ = load_classifier(tmp_path / "a")
    assert hasattr(loaded, "fast_predictor_")
    before = loaded.predict_proba(X)
    save_classifier(loaded, tmp_path / "b", data={}, metrics={})
    again, _ = load_classifier(tmp_path / "b")
    assert np.array_equal(again.predict_proba(X), before)
