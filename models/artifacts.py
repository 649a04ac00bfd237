"""Classifier artifacts that load without executing code, each with a model card.

An artifact is two files side by side:

* ``NAME.skops`` — the fitted estimator in the skops format (a zip of a JSON schema and ``.npy`` arrays;
  https://skops.readthedocs.io/en/stable/persistence.html). Loading rebuilds objects from the schema
  and refuses any type not on a trusted list: no pickle, no code from the file runs.
* ``NAME.card.json`` — the model card (Mitchell et al., "Model Cards for Model Reporting", FAT* 2019):
  what data trained it, which features and `FEATURE_VERSION`, its metrics, the package versions, and
  the SHA-256 of ``NAME.skops``.

`load_classifier` refuses, with an `InputError` that says why: a card of another format, a model file
whose hash differs from the card's (a tampered or swapped file), a model file holding any type outside
`TRUSTED_TYPES` (checked before anything is built), and a feature version other than the running one.
"""
from __future__ import annotations

import datetime as _dt
import hashlib
import json
import platform
import zipfile
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
from scipy.special import expit

from monitor.dsp.features import FEATURE_VERSION
from monitor.dsp.jit import LazyKernel
from simulator.errors import InputError

CARD_FORMAT = "bearing-monitor.classifier-card"
CARD_FORMAT_VERSION = 1

#: Types beyond skops' own default-trusted set (scikit-learn's public estimators, numpy, builtins) that
#: our artifacts legitimately contain. Anything else in a file is refused before loading.
TRUSTED_TYPES = (
    "models.classifiers.EnsembleClassifier",
    "models.classifiers.FaultClassifier",
    "sklearn.calibration._CalibratedClassifier",
    "sklearn.calibration._SigmoidCalibration",
    "sklearn.tree._tree.Tree",
)

#: Directory of the shipped artifacts.
SHIPPED_DIR = Path(__file__).resolve().parent / "artifacts"

#: Name of the shipped default classifier (``models/artifacts/<name>.card.json``).
DEFAULT_NAME = "fault_classifier"

# Attributes an MLP only needs while training (optimizer state, loss history). Dropped before saving:
# skops writes every list element as a JSON node, so a 1000-epoch loss curve costs ~200 kB.
_TRAINING_ONLY = ("_optimizer", "loss_curve_", "validation_scores_", "_no_improvement_count",
                  "best_validation_score_")


def package_versions() -> dict[str, str]:
    """Versions of Python and of the packages a model depends on."""
    out = {"python": platform.python_version()}
    for dist in ("bearing-monitor", "numpy", "scipy", "scikit-learn", "skops"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


def sha256_of(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _slim(model: Any) -> None:
    """Drop training-only state from every MLP inside ``model`` (in place)."""
    from sklearn.neural_network import MLPClassifier

    seen: set[int] = set()

    def walk(obj: Any) -> None:
        if id(obj) in seen:
            return
        seen.add(id(obj))
        if isinstance(obj, MLPClassifier):
            for attr in _TRAINING_ONLY:
                if hasattr(obj, attr):
                    delattr(obj, attr)
            return
        if isinstance(obj, (list, tuple)):
            for o in obj:
                walk(o)
        elif isinstance(obj, dict):
            for o in obj.values():
                walk(o)
        elif hasattr(obj, "__dict__") and type(obj).__module__.split(".")[0] in ("sklearn", "models"):
            for o in vars(obj).values():
                walk(o)

    walk(model)


def card_path(path: str | Path) -> Path:
    """The card of an artifact given as ``NAME``, ``NAME.card.json`` or ``NAME.skops``."""
    p = Path(path)
    if p.name.endswith(".card.json"):
        return p
    if p.suffix == ".skops":
        return p.with_name(p.name[: -len(".skops")] + ".card.json")
    return p.with_name(p.name + ".card.json")


def save_classifier(model: Any, path: str | Path, *, data: dict, metrics: dict, notes: str = "") -> Path:
    """Write ``model`` as ``NAME.skops`` + ``NAME.card.json``; returns the card's path.

    Parameters
    ----------
    model : FaultClassifier or EnsembleClassifier
        Fitted.
    path : str or Path
        ``NAME`` (with directory), or either file name of the pair.
    data : dict
        What trained it (sources, number of recordings and windows per class, the split).
    metrics : dict
        Evaluation figures (JSON-serialisable).
    """
    import skops.io as sio

    card_file = card_path(path)
    stem = card_file.name[: -len(".card.json")]
    model_file = card_file.with_name(stem + ".skops")
    card_file.parent.mkdir(parents=True, exist_ok=True)
    _drop_fast_paths(model)
    _slim(model)
    # Deflate: the skops schema is verbose JSON that compresses ~25×.
    sio.dump(model, model_file, compression=zipfile.ZIP_DEFLATED, compresslevel=9)
    untrusted = sorted(set(sio.get_untrusted_types(file=model_file)) - set(TRUSTED_TYPES))
    if untrusted:
        model_file.unlink()
        raise InputError(f"model holds types outside the trusted list, not saved: {', '.join(untrusted)}")
    members = getattr(model, "members_", [model])
    card = {
        "format": CARD_FORMAT,
        "format_version": CARD_FORMAT_VERSION,
        "model_file": model_file.name,
        "sha256": sha256_of(model_file),
        "model": {
            "type": type(model).__name__,
            "kinds": [m.kind for m in members],
            "best_params": {m.kind: {k: repr(v) for k, v in m.best_params_.items()} for m in members},
            "cv_macro_f1": {m.kind: m.cv_score_ for m in members},
            "calibration": getattr(model, "calibration", None),
            "classes": [str(c) for c in model.classes_],
        },
        "features": {"version": model.feature_version_,
                     "names": list(members[0].feature_names_in_use_)},
        "data": data,
        "metrics": metrics,
        "versions": package_versions(),
        "created_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "notes": notes,
    }
    card_file.write_text(json.dumps(card, indent=2, sort_keys=False, default=_json_default) + "\n")
    return card_file


def _json_default(obj: Any) -> Any:
    if hasattr(obj, "tolist"):
        return obj.tolist()
    if hasattr(obj, "item"):
        return obj.item()
    return str(obj)


def read_card(path: str | Path) -> dict:
    """The model card of an artifact (checked for format), without loading the model."""
    card_file = card_path(path)
    try:
        card = json.loads(card_file.read_text())
    except FileNotFoundError:
        raise InputError(f"no model card at {card_file}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"model card {card_file} is not valid JSON: {exc}") from None
    if not isinstance(card, dict) or card.get("format") != CARD_FORMAT:
        raise InputError(f"{card_file} is not a bearing-monitor classifier card")
    if card.get("format_version") != CARD_FORMAT_VERSION:
        raise InputError(
            f"{card_file}: card format version {card.get('format_version')!r}, this code reads "
            f"{CARD_FORMAT_VERSION}"
        )
    return card


def load_classifier(path: str | Path | None = None) -> tuple[Any, dict]:
    """Load a classifier artifact safely; returns ``(model, card)``.

    ``path`` is the card, the model file or the common stem; None is the shipped default
    (`SHIPPED_DIR` / `DEFAULT_NAME`).

    Raises
    ------
    InputError
        Missing files, a card of another format, a SHA-256 mismatch (tampered file), untrusted types in
        the model file, or a feature version other than `FEATURE_VERSION`.
    """
    import skops.io as sio

    card_file = card_path(SHIPPED_DIR / DEFAULT_NAME if path is None else path)
    card = read_card(card_file)
    name = str(card.get("model_file", ""))
    # A plain file name beside the card: a card must not point the loader anywhere else on disk.
    if not name or Path(name).name != name or name in (".", ".."):
        raise InputError(f"model file {name!r} named by {card_file} is not a file name beside it")
    model_file = card_file.with_name(name)
    if not model_file.is_file():
        raise InputError(f"model file {name!r} named by {card_file} not found beside it")
    digest = sha256_of(model_file)
    if digest != card.get("sha256"):
        raise InputError(
            f"refusing {model_file}: its SHA-256 {digest[:12]}… differs from the card's "
            f"{str(card.get('sha256'))[:12]}… (the file was modified or swapped)"
        )
    try:
        untrusted = sio.get_untrusted_types(file=model_file)
    except Exception as exc:  # a corrupt zip or schema: skops raises assorted types
        raise InputError(f"refusing {model_file}: not a readable skops file ({exc})") from None
    bad = sorted(set(untrusted) - set(TRUSTED_TYPES))
    if bad:
        raise InputError(f"refusing {model_file}: it holds untrusted types {', '.join(bad)}")
    version = card.get("features", {}).get("version")
    if version != FEATURE_VERSION:
        raise InputError(
            f"{card_file} was trained on feature version {version!r}; this code computes version "
            f"{FEATURE_VERSION!r}: retrain (`bearing-monitor train`)"
        )
    try:
        model = sio.load(model_file, trusted=list(untrusted))
    except Exception as exc:
        raise InputError(f"refusing {model_file}: skops could not load it ({exc})") from None
    if getattr(model, "feature_version_", None) != FEATURE_VERSION:
        raise InputError(f"{model_file}: the model's feature version disagrees with its card")
    predict_forests_sequentially(model)
    predict_without_validation(model)
    return model, card


def _forest_proba(forest, X):
    """`RandomForestClassifier.predict_proba` for a single output, the trees summed in order, no joblib.

    The same sum in the same order as scikit-learn's sequential path (`_accumulate_prediction`), hence
    bit-identical; scikit-learn dispatches each tree through joblib with a configuration context, ~45 µs
    a tree, which for one window is most of a 100-tree forest's cost (~5 ms of the fused verdict).
    """
    X = forest._validate_X_predict(X)
    proba = forest.estimators_[0].predict_proba(X, check_input=False)
    for tree in forest.estimators_[1:]:
        proba += tree.predict_proba(X, check_input=False)
    return proba / len(forest.estimators_)


def predict_forests_sequentially(model: Any) -> int:
    """Give every single-output random forest inside ``model`` the sequential `_forest_proba`; returns how
    many. Applied to loaded artifacts only (the live path scores one window at a time)."""
    import types

    from sklearn.ensemble import RandomForestClassifier

    done = 0
    for member in getattr(model, "members_", [model]):
        calibrated = getattr(getattr(member, "model_", None), "calibrated_classifiers_", [])
        for cc in calibrated:
            est = cc.estimator
            for _, step in getattr(est, "steps", [(None, est)]):
                if isinstance(step, RandomForestClassifier) and step.n_outputs_ == 1:
                    step.predict_proba = types.MethodType(_forest_proba, step)
                    done += 1
    return done


class _Unsupported(Exception):
    """A model structure `FastPredictor` does not reproduce: the scikit-learn path stays in use."""


def warm_up() -> None:
    """Load (or compile, cached on disk) the kernels now, with the argument types of the live calls, so that
    the first window does not pay it (~0.5 s from the cache, ~2 s to compile). `FastPredictor` calls it:
    loading the shipped classifier (`monitor.analysis.pipeline.warm_up`) warms them."""
    kernels = _KERNELS.get()
    if kernels is False:
        return
    i = np.zeros(1, dtype=np.intp)
    try:  # a one-leaf forest, 3 classes' votes, a row to normalise
        kernels.forest(np.zeros((1, 1), dtype=np.float32), i, np.full(1, -1, dtype=np.intp), i, i,
                       np.zeros(1), np.ones((1, 2)), np.empty((1, 2)))
        kernels.ovr(np.zeros((1, 3)), np.empty((1, 3)))
        kernels.normalise(np.ones((1, 3)), np.full(1, 3.0))
    except Exception:  # numba compiles on the first call: if it cannot here, the numpy forms
        _KERNELS.value = False


def _compile_kernels():
    # Plain nested functions without closure cells, as in monitor.dsp.peaks: numba's disk cache then
    # serves every later process.
    import types

    from numba import njit

    # error_model="numpy": no Python ZeroDivisionError checks (no divisor here can be zero anyway).
    @njit(cache=True, nogil=True, error_model="numpy")
    def forest(x32, roots, left, right, feature, threshold, value, out):
        """`_FastForest._predict_proba_numpy` sample by sample: each tree walked from its root (``x <=
        threshold`` in float64 on the float32 input, as ``Tree.apply``; ``left == -1`` marks a leaf), the
        leaf rows of ``value`` summed tree after tree in the forest's order (what the cumulative sum
        gives: ((v0 + v1) + v2) + ...), divided by the number of trees. ``out``: (samples, classes)."""
        n_trees = roots.shape[0]
        n_classes = value.shape[1]
        for s in range(x32.shape[0]):
            for t in range(n_trees):
                node = roots[t]
                while left[node] != -1:
                    if np.float64(x32[s, feature[node]]) <= threshold[node]:
                        node = left[node]
                    else:
                        node = right[node]
                if t == 0:
                    for c in range(n_classes):
                        out[s, c] = value[node, c]
                else:
                    for c in range(n_classes):
                        out[s, c] += value[node, c]
            for c in range(n_classes):
                out[s, c] /= n_trees
        return out

    @njit(cache=True, nogil=True, error_model="numpy")
    def ovr(dec, out):
        """`sklearn.utils.multiclass._ovr_decision_function(dec < 0, -dec, n_classes)` for the one-vs-one
        decision values ``dec`` (samples, pairs (i, j) with i < j in libsvm's order): the same votes and
        confidence sums, accumulated pair after pair in the same order, and the same transform
        votes + s / (3 (|s| + 1)). ``out``: (samples, n_classes)."""
        n_classes = out.shape[1]
        votes = np.empty(n_classes)
        conf = np.empty(n_classes)
        for s in range(dec.shape[0]):
            votes[:] = 0.0
            conf[:] = 0.0
            k = 0
            for i in range(n_classes):
                for j in range(i + 1, n_classes):
                    c = -dec[s, k]  # the confidence of pair k
                    conf[i] -= c
                    conf[j] += c
                    if dec[s, k] < 0:  # the pair predicts its second class (NaN: the first, as there)
                        votes[j] += 1
                    else:
                        votes[i] += 1
                    k += 1
            for i in range(n_classes):
                out[s, i] = votes[i] + conf[i] / (3 * (abs(conf[i]) + 1))
        return out

    @njit(cache=True, nogil=True, error_model="numpy")
    def normalise(proba, denominator):
        """The end of `_CalibratedClassifier.predict_proba`, in place on ``proba`` (samples, classes): each
        row divided by its sum ``denominator`` (uniform 1/n_classes where that is 0), values in (1, 1 +
        1e-5] set to 1. Elementwise, so bit for bit numpy's divide and mask."""
        n_classes = proba.shape[1]
        for s in range(proba.shape[0]):
            d = denominator[s]
            for c in range(n_classes):
                v = proba[s, c] / d if d != 0 else 1 / n_classes
                if 1.0 < v and v <= 1.0 + 1e-5:
                    v = 1.0
                proba[s, c] = v
        return proba

    return types.SimpleNamespace(forest=forest, ovr=ovr, normalise=normalise)


# The compiled kernels of `FastPredictor` (attributes ``forest``, ``ovr``, ``normalise``), or False if numba
# cannot compile them (`monitor.dsp.jit`): the callers then take their numpy forms, which give the same
# numbers, only slower. Each kernel does the operations of the numpy/scikit-learn code it replaces, in the
# same order, in float64 without fast-math (no reassociation, no fused multiply-add): bit for bit the same
# results (tests/models/test_fast_predictor_kernels.py); for one window ~240 µs → ~70 µs for the shipped
# ensemble's three members.
_KERNELS = LazyKernel(_compile_kernels)


class _FastForest:
    """A single-output random forest's ``predict_proba`` with all trees walked in one call (no joblib).

    The same arithmetic as `_forest_proba` (hence as scikit-learn's): X cast to float32 as the trees
    were fitted on, ``x <= threshold`` compared in float64 at every split (Cython ``Tree.apply``), each
    tree's leaf row of ``tree_.value`` taken, the rows summed tree after tree in the forest's order (a
    cumulative sum is sequential by definition, unlike ``sum``'s pairwise reduction), divided by the
    number of trees. Non-finite inputs never get here (`FastPredictor` rejects them first), so the NaN
    branch of ``apply`` (``missing_go_to_left``) is not needed.

    The walk runs in the compiled ``forest`` kernel (`_KERNELS`; ~45 µs → ~5 µs for 100 trees and one
    window): the same float32 cast, float64 comparisons and sequential sum. `_predict_proba_numpy`, all
    trees a level at a time by fancy indexing, is the form without numba.
    """

    def __init__(self, forest) -> None:
        if getattr(forest, "n_outputs_", None) != 1:
            raise _Unsupported("multi-output forest")
        self.n_features = int(forest.n_features_in_)
        self.n_classes = int(forest.n_classes_)
        trees = [t.tree_ for t in forest.estimators_]
        sizes = np.array([t.node_count for t in trees])
        self.roots = np.concatenate([[0], np.cumsum(sizes)[:-1]])
        left, right, feat, thr, val = [], [], [], [], []
        for off, t in zip(self.roots, trees):
            leaf = t.children_left == -1
            left.append(np.where(leaf, -1, t.children_left + off))
            right.append(np.where(leaf, -1, t.children_right + off))
            feat.append(np.where(leaf, 0, t.feature))
            thr.append(t.threshold)
            val.append(t.value[:, 0, : self.n_classes])
        # Contiguous, of fixed dtypes: the kernel's compiled signature (one, loaded by `warm_up`).
        self.roots = np.ascontiguousarray(self.roots, dtype=np.intp)
        self.left = np.ascontiguousarray(np.concatenate(left), dtype=np.intp)
        self.right = np.ascontiguousarray(np.concatenate(right), dtype=np.intp)
        self.leaf = self.left == -1
        self.feature = np.ascontiguousarray(np.concatenate(feat), dtype=np.intp)
        self.threshold = np.ascontiguousarray(np.concatenate(thr), dtype=np.float64)
        self.value = np.ascontiguousarray(np.concatenate(val), dtype=np.float64)
        self.n_trees = len(trees)
        if self.n_trees == 0:
            raise _Unsupported("forest without trees")

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        if X.shape[1] != self.n_features:
            raise ValueError(f"X has {X.shape[1]} features, the forest expects {self.n_features}")
        kernels = _KERNELS.get()
        if kernels is False:
            return self._predict_proba_numpy(X)
        x32 = np.ascontiguousarray(X, dtype=np.float32)
        out = np.empty((x32.shape[0], self.n_classes))
        kernels.forest(x32, self.roots, self.left, self.right, self.feature, self.threshold, self.value, out)
        return out

    def _predict_proba_numpy(self, X: np.ndarray) -> np.ndarray:
        """`predict_proba` without numba: all trees a level at a time, by fancy indexing."""
        x32 = np.asarray(X, dtype=np.float32)
        n = x32.shape[0]
        node = np.repeat(self.roots[:, None], n, axis=1)  # (trees, samples)
        rows = np.broadcast_to(np.arange(n)[None, :], node.shape)
        while True:
            inner = ~self.leaf[node]
            if not inner.any():
                break
            go_left = x32[rows, self.feature[node]].astype(np.float64) <= self.threshold[node]
            node = np.where(inner, np.where(go_left, self.left[node], self.right[node]), node)
        proba = np.cumsum(self.value[node], axis=0)[-1]
        return proba / self.n_trees


class _FastCalibrated:
    """One `sklearn.calibration._CalibratedClassifier` (Pipeline of StandardScalers + SVC, MLP or random
    forest; per-class sigmoid calibrators) predicting without input validation, step for step as
    scikit-learn computes it (`FastPredictor` says why and what is checked instead). The SVM's vote
    transform and the final normalisation run in compiled kernels (`_KERNELS`) when numba is there."""

    def __init__(self, cc) -> None:
        from sklearn.ensemble import RandomForestClassifier
        from sklearn.neural_network import MLPClassifier
        from sklearn.preprocessing import LabelEncoder, StandardScaler
        from sklearn.svm import SVC

        if cc.method != "sigmoid":
            raise _Unsupported(f"calibration {cc.method}")
        steps = [s for _, s in getattr(cc.estimator, "steps", [(None, cc.estimator)])]
        self.scalers = []
        for s in steps[:-1]:
            if type(s) is not StandardScaler:
                raise _Unsupported(f"pipeline step {type(s).__name__}")
            # As float64 once: `transform` casts them to X's dtype per call, and X is float64 here
            # (`FastPredictor._check`).
            self.scalers.append((np.asarray(s.mean_, dtype=np.float64) if s.with_mean else None,
                                 np.asarray(s.scale_, dtype=np.float64) if s.with_std else None))
        est = steps[-1]
        self.classes = np.asarray(cc.classes)
        if self.classes.shape[0] <= 2 or len(est.classes_) != self.classes.shape[0]:
            raise _Unsupported("binary or partial-class calibration")
        self.pos_class_indices = LabelEncoder().fit(self.classes).transform(est.classes_)
        # The usual case: the estimator's classes are the calibrated ones in the same order.
        self.in_order = bool(np.array_equal(self.pos_class_indices, np.arange(self.classes.shape[0])))
        for cal in cc.calibrators:
            if type(cal).__name__ != "_SigmoidCalibration":
                raise _Unsupported(f"calibrator {type(cal).__name__}")
        if len(cc.calibrators) != len(self.pos_class_indices):
            raise _Unsupported("not one calibrator per class")
        # The sigmoids' slopes and offsets, the k-th that of the k-th response column (float64 as `a_`, `b_`).
        self.cal_a = np.array([cal.a_ for cal in cc.calibrators], dtype=np.float64)
        self.cal_b = np.array([cal.b_ for cal in cc.calibrators], dtype=np.float64)
        self.est = est
        if type(est) is SVC:
            if est._sparse or callable(est.kernel) or est._impl not in ("c_svc", "nu_svc"):
                raise _Unsupported("sparse, precomputed or non-classifier SVM")
            from sklearn.svm import _libsvm
            from sklearn.svm._base import LIBSVM_IMPL

            self._libsvm_decision = _libsvm.decision_function  # looked up once, not per window
            self._svm_type = LIBSVM_IMPL.index(est._impl)
            self.response = self._svc_decision
        elif type(est) is MLPClassifier:
            self.response = self._mlp_proba
        elif type(est) is RandomForestClassifier:
            self.forest = _FastForest(est)
            self.response = self.forest.predict_proba
        else:
            raise _Unsupported(f"estimator {type(est).__name__}")

    def _svc_decision(self, X: np.ndarray) -> np.ndarray:
        # SVC.decision_function: libsvm's dense decision values, then the one-vs-rest vote transform.
        e = self.est
        dec = self._libsvm_decision(
            np.ascontiguousarray(X, dtype=np.float64), e.support_, e.support_vectors_, e._n_support,
            e._dual_coef_, e._intercept_, e._probA, e._probB, svm_type=self._svm_type,
            kernel=e.kernel, degree=e.degree, cache_size=e.cache_size, coef0=e.coef0, gamma=e._gamma)
        if e.decision_function_shape == "ovr":
            n_classes = len(e.classes_)
            kernels = _KERNELS.get()
            if kernels is False or dec.dtype != np.float64 or dec.shape[1] != n_classes * (n_classes - 1) // 2:
                from sklearn.utils.multiclass import _ovr_decision_function

                return _ovr_decision_function(dec < 0, -dec, n_classes)
            out = np.empty((dec.shape[0], n_classes))
            kernels.ovr(np.ascontiguousarray(dec), out)
            return out
        return dec

    def _mlp_proba(self, X: np.ndarray) -> np.ndarray:
        y = self.est._forward_pass_fast(X, check_input=False)
        if self.est.n_outputs_ == 1:
            y = y.ravel()
        return np.vstack([1 - y, y]).T if y.ndim == 1 else y

    def predict_proba(self, X: np.ndarray) -> np.ndarray:
        Xt = X
        for mean, scale in self.scalers:  # StandardScaler.transform: (X − mean) / scale, elementwise
            if mean is not None:
                Xt = Xt - mean
            if scale is not None:
                Xt = Xt / scale
        predictions = self.response(Xt)
        if predictions.ndim == 1:
            predictions = predictions.reshape(-1, 1)
        n_classes = self.classes.shape[0]
        # scikit-learn's loop over (class, response column, calibrator) as one elementwise expression over
        # the classes, the same float64 operations per element; its zip stops at the shortest: k columns.
        k = min(predictions.shape[1], self.cal_a.shape[0])
        calibrated = expit(-(self.cal_a[:k] * predictions[:, :k] + self.cal_b[:k]))
        if self.in_order and k == n_classes:
            proba = calibrated  # column j is class j already
        else:
            proba = np.zeros((X.shape[0], n_classes))
            proba[:, self.pos_class_indices[:k]] = calibrated
        denominator = proba.sum(axis=1)  # np.sum's reduction (its order of additions), without its wrapper
        kernels = _KERNELS.get()
        if kernels is not False and proba.dtype == np.float64 and proba.flags.c_contiguous:
            return kernels.normalise(proba, denominator)
        denominator = denominator[:, np.newaxis]
        uniform_proba = np.full(proba.shape, 1 / n_classes)
        proba = np.divide(proba, denominator, out=uniform_proba, where=denominator != 0)
        proba[(1.0 < proba) & (proba <= 1.0 + 1e-5)] = 1.0
        return proba


class FastPredictor:
    """Probabilities of a loaded `FaultClassifier` / `EnsembleClassifier` without scikit-learn's per-call
    overhead, bit-identical to its own ``predict_proba`` (tested).

    For one window, scikit-learn spends most of a prediction validating: every ``check_array`` of the
    scaler, the SVM, each tree, the calibrators (dataframe detection, tags, fitted checks), plus a
    LabelEncoder per call — ~4 ms of the fused verdict for 3 members, for microseconds of arithmetic.
    Here the structure is read once at load; per call the input is checked once (2-D, the fitted width,
    finite in the columns the model reads — its own path raises ``ValueError`` for NaN/inf there, so does
    this) and the same numpy/libsvm
    operations run in the same order. Structures it does not reproduce (isotonic calibration, a binary
    problem, other estimators or pipeline steps) raise `_Unsupported` at construction, and the model
    keeps scikit-learn's path.
    """

    def __init__(self, model: Any) -> None:
        self.model = model
        self.members = []
        for m in getattr(model, "members_", [model]):
            calibrated = getattr(getattr(m, "model_", None), "calibrated_classifiers_", None)
            if not calibrated:
                raise _Unsupported("not a calibrated FaultClassifier")
            self.members.append((m, np.asarray(m.columns_), [_FastCalibrated(cc) for cc in calibrated]))
        self.n_features = int(model.n_features_in_)
        from models.classifiers import columns_read

        self.columns = columns_read(model)
        warm_up()

    def _check(self, X) -> np.ndarray:
        X = np.asarray(X, dtype=np.float64)
        if X.ndim != 2 or X.shape[1] != self.n_features:
            raise ValueError(f"X has shape {X.shape}; the model expects (n_samples, {self.n_features})")
        # Only the columns the model reads, as `models.classifiers` checks: the others may be uncomputed (NaN).
        if not np.isfinite(X[:, self.columns]).all():
            raise ValueError("Input X contains NaN or infinity in the features the model reads.")
        return X

    @staticmethod
    def _member(X: np.ndarray, columns: np.ndarray, calibrated: list) -> np.ndarray:
        Xm = X[:, columns]
        mean_proba = np.zeros((X.shape[0], calibrated[0].classes.shape[0]))
        for cc in calibrated:  # CalibratedClassifierCV.predict_proba: the mean over its classifiers
            mean_proba += cc.predict_proba(Xm)
        mean_proba /= len(calibrated)
        return mean_proba

    def member_proba(self, X) -> dict[str, np.ndarray]:
        """`EnsembleClassifier.member_proba`: each member's calibrated probabilities, by kind."""
        X = self._check(X)
        return {m.kind: self._member(X, cols, cal) for m, cols, cal in self.members}

    def predict_proba(self, X) -> np.ndarray:
        """``predict_proba`` of the model (the members' mean for an ensemble)."""
        if hasattr(self.model, "members_"):
            return np.mean(list(self.member_proba(X).values()), axis=0)
        X = self._check(X)
        _, cols, cal = self.members[0]
        return self._member(X, cols, cal)

    def out_of_range_fraction(self, X, sigma: float = 8.0) -> float:
        """`FaultClassifier.out_of_range_fraction` (of the first member for an ensemble)."""
        X = self._check(X)
        m, cols, _ = self.members[0]
        z = np.abs(np.median(X[:, cols], axis=0) - m.train_median_) / m.train_scale_
        return float(np.mean(z > sigma))


_FAST_ATTRIBUTES = ("predict_proba", "member_proba", "out_of_range_fraction", "fast_predictor_")


def _drop_fast_paths(model: Any) -> None:
    """Remove what `load_classifier` attached to a model (instance-level fast methods, not estimator
    state), so that a loaded model saves as what was trained: skops would refuse the bound methods."""
    objs = [model, *getattr(model, "members_", [])]
    for member in getattr(model, "members_", [model]):
        for cc in getattr(getattr(member, "model_", None), "calibrated_classifiers_", []):
            objs += [step for _, step in getattr(cc.estimator, "steps", [(None, cc.estimator)])]
    for obj in objs:
        for attr in _FAST_ATTRIBUTES:
            vars(obj).pop(attr, None)


def predict_without_validation(model: Any) -> bool:
    """Route a loaded model's ``predict_proba`` (and ``member_proba``, ``out_of_range_fraction``) through a
    `FastPredictor` (instance attributes; the class methods stay the reference). Returns whether it did:
    a structure the fast path does not reproduce keeps scikit-learn's path."""
    try:
        fast = FastPredictor(model)
    except (_Unsupported, AttributeError):
        return False
    model.predict_proba = fast.predict_proba
    model.out_of_range_fraction = fast.out_of_range_fraction
    if hasattr(model, "members_"):
        model.member_proba = fast.member_proba
    model.fast_predictor_ = fast
    return True
