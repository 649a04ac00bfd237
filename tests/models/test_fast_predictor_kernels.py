"""The compiled kernels of `models.artifacts.FastPredictor` (the forest walk, the SVM's one-vs-rest vote
transform) give scikit-learn's probabilities bit for bit, as does their numpy fallback (numba unavailable).

The reference throughout is scikit-learn's own path: the class method `EnsembleClassifier.member_proba`
(a loaded model's instance attribute is the fast path), and at kernel level `_FastForest`'s numpy form and
`sklearn.utils.multiclass._ovr_decision_function`. Equality is `np.array_equal`, not closeness.
"""
import numpy as np
import pytest

from models import artifacts
from models.artifacts import FastPredictor, _FastForest, load_classifier
from models.classifiers import EnsembleClassifier


@pytest.fixture(scope="module")
def shipped():
    model, _ = load_classifier()
    return model


@pytest.fixture(scope="module")
def rows(shipped):
    """Feature rows (n, n_features): real ones from simulated windows (benchmark outer-race windows at
    51.2 kHz, rig windows of each defect kind at 25.6 kHz), those perturbed around the training
    distribution of the columns the model reads, and far outliers."""
    from monitor.benchmarks.diagnosis import FS, SHAFT_HZ, window
    from monitor.dsp.features import extract_features
    from simulator import lookup_bearing
    from simulator.defects import Defect
    from simulator.rig import Rig

    real = [extract_features(window(seed), FS, lookup_bearing("6205"), SHAFT_HZ).values for seed in range(3)]
    g = lookup_bearing("kankar2011")
    for kinds, rpm in (((), 3000), (("outer",), 5000), (("inner",), 4000), (("ball",), 2500)):
        rig = Rig(defects=[Defect(kind=k) for k in kinds], rpm=rpm, fs=25600.0, sensor=True)
        rig.read(25600)
        for _ in range(2):
            x = rig.read(25600).accel_ms2[:, 0].copy()
            real.append(extract_features(x, 25600.0, g, rpm / 60).values)
    real = np.vstack(real)
    rng = np.random.default_rng(2026)
    member = shipped.members_[0]
    cols = np.asarray(member.columns_)
    perturbed = real[rng.integers(0, len(real), 300)].copy()
    perturbed[:, cols] += member.train_scale_ * rng.normal(size=(300, cols.size)) * rng.choice([0.1, 1.0, 5.0], (300, 1))
    around = np.tile(real[:1], (200, 1))
    around[:, cols] = member.train_median_ + member.train_scale_ * rng.normal(size=(200, cols.size)) * 3.0
    far = real[:1] + 1e3 * rng.normal(size=(20, real.shape[1]))
    return np.vstack([real, perturbed, around, far])


def _assert_same(got: dict, ref: dict):
    assert list(got) == list(ref)
    for kind in ref:
        assert got[kind].dtype == ref[kind].dtype and np.array_equal(got[kind], ref[kind]), kind


@pytest.mark.parametrize("compiled", [True, False])
def test_shipped_model_bit_identical_row_by_row(shipped, rows, compiled, monkeypatch):
    """One row at a time (the live daemon's call) and as one batch, through the kernels (and then never
    through their numpy forms) or, numba unavailable, through the numpy forms."""
    calls = {"forest": 0, "ovr": 0, "normalise": 0}
    if compiled:
        kernels = artifacts._KERNELS.get()
        assert kernels is not False
        for name in calls:  # count the kernels' calls
            def counted(*args, _name=name, _kernel=getattr(kernels, name)):
                calls[_name] += 1
                return _kernel(*args)
            monkeypatch.setattr(kernels, name, counted)
        monkeypatch.setattr(_FastForest, "_predict_proba_numpy", lambda *a: pytest.fail("numpy forest used"))
        import sklearn.utils.multiclass as mc

        monkeypatch.setattr(mc, "_ovr_decision_function", lambda *a: pytest.fail("numpy ovr used"))
    else:
        monkeypatch.setattr(artifacts._KERNELS, "value", False)
    fast = FastPredictor(shipped)
    calls = dict.fromkeys(calls, 0)  # not FastPredictor's warm-up calls
    ref_all = EnsembleClassifier.member_proba(shipped, rows)
    _assert_same(fast.member_proba(rows), ref_all)
    for i in range(len(rows)):
        # (not compared with the batch's row i: BLAS may multiply one row and many rows differently)
        X = rows[i:i + 1]
        _assert_same(fast.member_proba(X), EnsembleClassifier.member_proba(shipped, X))
    # (EnsembleClassifier.predict_proba would call the loaded model's fast member_proba: the mean by hand)
    assert np.array_equal(fast.predict_proba(rows), np.mean(list(ref_all.values()), axis=0))
    n = len(rows) + 2  # row by row, and two batches
    assert calls == ({"forest": n, "ovr": n, "normalise": 3 * n} if compiled else dict.fromkeys(calls, 0))


def test_the_loaded_model_runs_the_warmed_kernels(shipped, rows):
    """Loading warms the kernels (`monitor.analysis.pipeline.warm_up` loads the shipped classifier): the first
    window compiles nothing (no new signature), and the model's member_proba is the fast path's."""
    kernels = artifacts._KERNELS.get()
    assert kernels is not False
    def signatures():
        return [len(k.signatures) for k in (kernels.forest, kernels.ovr, kernels.normalise)]

    assert signatures() == [1, 1, 1]
    shipped.member_proba(rows[:1])
    shipped.member_proba(rows)
    assert signatures() == [1, 1, 1]
    assert shipped.member_proba.__self__ is shipped.fast_predictor_


@pytest.mark.filterwarnings("ignore:invalid value encountered in reduce:RuntimeWarning")  # sklearn's check of ±3e38
def test_forest_kernel_matches_numpy_form_and_sklearn():
    """Deep and shallow forests, rows exactly on split thresholds and next to them, near the float32 limit:
    the kernel gives the numpy form's and scikit-learn's probabilities bit for bit."""
    from sklearn.ensemble import RandomForestClassifier

    rng = np.random.default_rng(5)
    X = rng.normal(size=(400, 7))
    y = (X[:, 0] + 0.5 * rng.normal(size=400) > 0).astype(int) + (X[:, 1] > 0.7)
    for depth, n_trees in ((None, 60), (3, 7), (1, 1)):
        rf = RandomForestClassifier(n_estimators=n_trees, max_depth=depth, random_state=0).fit(X, y)
        ff = _FastForest(rf)
        thr = ff.threshold[~ff.leaf]
        Xt = np.vstack([rng.normal(size=(300, 7)), 10.0 * rng.normal(size=(50, 7)),
                        np.tile(thr[:50, None], (1, 7)),  # on the thresholds (float64 vs float32 cast)
                        np.nextafter(np.tile(thr[:50, None], (1, 7)), np.inf),
                        np.full((2, 7), 3e38), np.full((2, 7), -3e38)])
        got = ff.predict_proba(Xt)
        assert np.array_equal(got, ff._predict_proba_numpy(Xt))
        assert np.array_equal(got, rf.predict_proba(Xt))
        for i in range(0, len(Xt), 37):
            assert np.array_equal(ff.predict_proba(Xt[i:i + 1]), got[i:i + 1])


def test_ovr_kernel_matches_sklearn():
    """Random decision values with exact zeros, signed zeros, ties and huge values, 3 to 6 classes."""
    from sklearn.utils.multiclass import _ovr_decision_function

    kernels = artifacts._KERNELS.get()
    assert kernels is not False
    rng = np.random.default_rng(11)
    for n_classes in (3, 4, 5, 6):
        pairs = n_classes * (n_classes - 1) // 2
        dec = rng.normal(size=(500, pairs)) * rng.choice([1e-3, 1.0, 1e3, 1e200], (500, 1))
        dec[rng.random(dec.shape) < 0.1] = 0.0
        dec[rng.random(dec.shape) < 0.05] = -0.0
        dec[::7] = np.round(dec[::7])
        out = np.empty((dec.shape[0], n_classes))
        kernels.ovr(dec, out)
        assert np.array_equal(out, _ovr_decision_function(dec < 0, -dec, n_classes))
