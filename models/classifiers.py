"""Fault classifiers on `monitor.dsp.features` vectors: scaling + SVM, MLP or a tree ensemble.

The paper's literature (Kankar et al. 2011, refs. 1–13; Samanta & Al-Balushi 2003 for ANNs; Yang et al.
2007 and Widodo & Yang, MSSP 21 (2007) 2560, for SVMs) classifies bearing faults from statistical and
envelope features. Here each estimator is a scikit-learn `Pipeline` (StandardScaler → estimator) whose
hyper-parameters are chosen by a small grid search with group-aware cross-validation (folds never split
one recording: FIELD_NOTES.md, window-level splits give accuracies that mean nothing), and whose
probabilities are calibrated (Platt's sigmoid, Platt 1999; `CalibratedClassifierCV`) on the same
group folds, so "0.8" means right about 80 % of the time on recordings like the training ones.

Estimators follow scikit-learn's conventions (CONVENTIONS.md): ``__init__`` stores parameters only,
``fit`` returns ``self``, learned attributes end in ``_``.

Classes are the `LABELS` present in the training data; `predict_proba` columns follow ``classes_``.
"""
from __future__ import annotations

import warnings

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin, clone
from sklearn.calibration import CalibratedClassifierCV
from sklearn.ensemble import RandomForestClassifier
from sklearn.exceptions import ConvergenceWarning
from sklearn.model_selection import GridSearchCV, GroupKFold, StratifiedKFold
from sklearn.neural_network import MLPClassifier
from sklearn.pipeline import Pipeline
from sklearn.preprocessing import StandardScaler
from sklearn.svm import SVC
from sklearn.utils.multiclass import unique_labels
from sklearn.utils.validation import check_is_fitted, validate_data

from monitor.dsp.features import FEATURE_VERSION, feature_names
from simulator.errors import InputError

#: Diagnosis labels (DESIGN.md): exactly these strings.
LABELS = ("healthy", "outer_race", "inner_race", "ball")

#: The estimator kinds and their (small) hyper-parameter grids. Small on purpose: a few hundred
#: recordings cannot support a finer search without over-fitting the folds.
KINDS = ("svm", "mlp", "forest")

GRIDS: dict[str, dict[str, list]] = {
    "svm": {"clf__C": [1.0, 10.0, 100.0], "clf__gamma": ["scale", 0.01]},
    "mlp": {"clf__hidden_layer_sizes": [(16,), (32, 16)], "clf__alpha": [1e-3, 1e-1]},
    "forest": {"clf__max_depth": [6, 12], "clf__min_samples_leaf": [1, 4]},
}

#: Features that carry the sensor's units or gain; left out by default so that a model transfers
#: between machines and between the rig (m/s²) and recordings in g or volts.
GAIN_DEPENDENT = ("rms", "peak")


def default_features() -> tuple[str, ...]:
    """The dimensionless subset of `feature_names()` (every feature but RMS and peak)."""
    return tuple(n for n in feature_names() if n not in GAIN_DEPENDENT)


def feature_set(name: str) -> tuple[str, ...]:
    """Named feature subsets of `feature_names()`.

    ``envelope``: the envelope-domain features only (line SNRs, modulation indices, envelope kurtosis) —
    normalised by construction, they transfer best between machines (docs/classifiers.md);
    ``envelope+time``: plus the dimensionless time statistics; ``dimensionless``: everything but RMS
    and peak (adds the kurtogram and octave-band features, which describe the machine's structure as
    much as the bearing); ``all``: every feature.
    """
    names = feature_names()
    env = tuple(n for n in names if n.startswith("env_"))
    sets = {
        "envelope": env,
        "envelope+time": env + tuple(n for n in ("crest", "kurtosis", "skewness", "shape_factor",
                                                 "impulse_factor")),
        "dimensionless": default_features(),
        "all": names,
    }
    if name not in sets:
        raise InputError(f"unknown feature set {name!r}: one of {', '.join(sets)}")
    return sets[name]


FEATURE_SETS = ("envelope", "envelope+time", "dimensionless", "all")


def make_pipeline(kind: str, random_state: int = 0) -> Pipeline:
    """StandardScaler → estimator of ``kind`` (one of `KINDS`), un-tuned.

    The SVM is an RBF SVC (probabilities come from the calibration, not libsvm's internal Platt CV);
    the MLP is Adam with early stopping off (datasets are small) and 1000 epochs at most; the forest is a
    random forest of 100 trees (Breiman 2001), balanced class weights.
    """
    if kind == "svm":
        est = SVC(kernel="rbf", class_weight="balanced", random_state=random_state)
    elif kind == "mlp":
        est = MLPClassifier(max_iter=1000, random_state=random_state)
    elif kind == "forest":
        est = RandomForestClassifier(n_estimators=100, class_weight="balanced", random_state=random_state,
                                     n_jobs=1)
    else:
        raise InputError(f"unknown classifier kind {kind!r}: one of {', '.join(KINDS)}")
    return Pipeline([("scale", StandardScaler()), ("clf", est)])


def _folds(y: np.ndarray, groups: np.ndarray | None, n_splits: int, random_state: int) -> list:
    """Cross-validation folds as explicit (train, test) index pairs: by group when groups are given."""
    if groups is None:
        counts = np.unique(y, return_counts=True)[1]
        k = int(min(n_splits, counts.min()))
        if k < 2:
            raise InputError("each class needs at least 2 samples for cross-validation")
        return list(StratifiedKFold(k, shuffle=True, random_state=random_state).split(np.zeros(len(y)), y))
    n_groups = np.unique(groups).size
    k = int(min(n_splits, n_groups))
    if k < 2:
        raise InputError("cross-validation by group needs at least 2 groups (recordings)")
    folds = list(GroupKFold(k).split(np.zeros(len(y)), y, groups))
    return folds


def columns_read(model) -> np.ndarray:
    """Sorted column indices of X a fitted `FaultClassifier` or `EnsembleClassifier` reads."""
    return np.unique(np.concatenate([m.columns_ for m in getattr(model, "members_", [model])]))


def feature_names_read(model) -> tuple[str, ...] | None:
    """Names (of `feature_names()`, in vector order) of the features a fitted model reads; None for a
    model fitted without names (``features=None``: it reads columns, whatever they hold)."""
    members = getattr(model, "members_", [model])
    if any(m.features is None for m in members):
        return None
    names = feature_names()
    return tuple(names[i] for i in columns_read(model))


def _validated(est, X, columns: np.ndarray) -> np.ndarray:
    """X checked as scikit-learn checks it (array, the fitted width), with NaN or inf refused in the
    ``columns`` the model reads only: the live path leaves the feature groups no model reads uncomputed,
    as NaN (`monitor.dsp.features.extract_features` ``groups``)."""
    X = validate_data(est, X, reset=False, ensure_all_finite=False)
    if not np.isfinite(X[:, columns]).all():
        raise ValueError("Input X contains NaN or infinity in the features the model reads.")
    return X


class FaultClassifier(ClassifierMixin, BaseEstimator):
    """One calibrated, cross-validated fault classifier.

    Parameters
    ----------
    kind : {"svm", "mlp", "forest"}
        The estimator after scaling.
    features : tuple of str or None
        Names (of `feature_names()`) to use; X must then have exactly ``len(feature_names())`` columns
        in that order. None uses every column of X as given (any width: for generic use and sklearn's
        estimator checks).
    grid : dict or None
        Parameter grid for `GridSearchCV` (keys ``clf__...``); None is `GRIDS[kind]`; ``{}`` skips the
        search.
    cv : int
        Number of folds for the search and for the calibration.
    calibration : {"sigmoid", "isotonic"}
        `CalibratedClassifierCV` method (sigmoid is the safer choice with few recordings per class).
    random_state : int

    Attributes
    ----------
    classes_ : ndarray of str
    best_params_ : dict
        The grid point chosen.
    cv_score_ : float
        Its mean macro-F1 over the search folds (NaN when the search was skipped).
    model_ : CalibratedClassifierCV
    columns_ : ndarray of int
        Column indices of X used.
    feature_names_in_use_ : tuple of str
    feature_version_ : str
    train_median_, train_scale_ : ndarray, shape (n_used,)
        Median and robust standard deviation (IQR/1.349) of each used feature over the training rows.
    """

    def __init__(self, kind: str = "svm", features: tuple[str, ...] | None = None, grid: dict | None = None,
                 cv: int = 3, calibration: str = "sigmoid", random_state: int = 0):
        self.kind = kind
        self.features = features
        self.grid = grid
        self.cv = cv
        self.calibration = calibration
        self.random_state = random_state

    def _columns(self, n_features: int) -> tuple[np.ndarray, tuple[str, ...]]:
        if self.features is None:
            return np.arange(n_features), tuple(f"x{i}" for i in range(n_features))
        names = feature_names()
        if n_features != len(names):
            raise InputError(
                f"X has {n_features} columns; feature version {FEATURE_VERSION} has {len(names)}"
            )
        unknown = [f for f in self.features if f not in names]
        if unknown:
            raise InputError(f"unknown feature names: {', '.join(unknown)}")
        return np.array([names.index(f) for f in self.features]), tuple(self.features)

    def fit(self, X, y, groups=None):
        """Search the grid, then fit the calibrated model on all of X.

        Parameters
        ----------
        X : array, shape (n_samples, n_features)
        y : array of str, shape (n_samples,)
        groups : array, shape (n_samples,), optional
            Recording (or operating-condition) id of each row; folds never split a group.
        """
        X, y = validate_data(self, X, y)
        if groups is not None:
            groups = np.asarray(groups)
            if groups.shape != (X.shape[0],):
                raise InputError(f"groups must have shape ({X.shape[0]},), got {groups.shape}")
        self.classes_ = unique_labels(y)
        if self.classes_.size < 2:
            raise InputError("training data holds 1 class: a classifier needs at least 2")
        self.columns_, self.feature_names_in_use_ = self._columns(X.shape[1])
        self.feature_version_ = FEATURE_VERSION
        Xs = X[:, self.columns_]
        # The training distribution of the features used, for out-of-range checks at run time.
        # Robust scale: IQR/1.349 is the s.d. of a Gaussian, but ignores the heavy tails the SNR features
        # have (a few very clean records), which would otherwise make everything look "in range".
        self.train_median_ = np.median(Xs, axis=0)
        q75, q25 = np.percentile(Xs, [75, 25], axis=0)
        self.train_scale_ = np.maximum((q75 - q25) / 1.349, 1e-9)
        self.novelty_reference_, self.novelty_threshold_ = _novelty_reference(
            (Xs - self.train_median_) / self.train_scale_, groups, self.random_state)
        folds = _folds(y, groups, self.cv, self.random_state)
        base = make_pipeline(self.kind, self.random_state)
        grid = GRIDS[self.kind] if self.grid is None else self.grid
        with warnings.catch_warnings():
            # Small grids of small MLPs do not always converge in 1000 epochs; the search judges them
            # on held-out folds anyway, so a not-quite-converged point simply loses.
            warnings.simplefilter("ignore", ConvergenceWarning)
            if grid:
                search = GridSearchCV(base, grid, scoring="f1_macro", cv=folds, n_jobs=1, error_score=0.0)
                search.fit(Xs, y)
                self.best_params_ = dict(search.best_params_)
                self.cv_score_ = float(search.best_score_)
                tuned = clone(base).set_params(**self.best_params_)
            else:
                self.best_params_ = {}
                self.cv_score_ = float("nan")
                tuned = base
            # Calibration on the same group folds: the sigmoid is fitted on out-of-fold decisions, i.e. on
            # recordings the scoring classifier never saw; ensemble=False then refits one model on all
            # of X (a third of the size of keeping the fold models).
            self.model_ = CalibratedClassifierCV(tuned, method=self.calibration, cv=folds, ensemble=False)
            self.model_.fit(Xs, y)
        return self

    def out_of_range_fraction(self, X, sigma: float = 8.0) -> float:
        """Fraction of the used features whose median over the rows of X lies more than ``sigma``
        robust training standard deviations from the training median (0 = inside the training data)."""
        check_is_fitted(self)
        X = _validated(self, X, self.columns_)
        z = np.abs(np.median(X[:, self.columns_], axis=0) - self.train_median_) / self.train_scale_
        return float(np.mean(z > sigma))

    def novelty(self, X) -> float:
        """How far a record's windows lie from the training data (`novelty_ratio`); > 1: out of domain."""
        check_is_fitted(self)
        return novelty_ratio(self, X)

    def predict_proba(self, X) -> np.ndarray:
        """Calibrated class probabilities, shape (n_samples, n_classes), columns in ``classes_`` order."""
        check_is_fitted(self)
        X = _validated(self, X, self.columns_)
        return self.model_.predict_proba(X[:, self.columns_])

    def predict(self, X) -> np.ndarray:
        proba = self.predict_proba(X)
        return self.classes_[np.argmax(proba, axis=1)]


class EnsembleClassifier(ClassifierMixin, BaseEstimator):
    """Soft vote of several `FaultClassifier` kinds: the mean of their calibrated probabilities.

    Parameters
    ----------
    kinds : tuple of str
        Members, each one of `KINDS`.
    features, cv, calibration, random_state :
        Passed to every member (see `FaultClassifier`).
    grids : dict or None
        Optional ``{kind: grid}`` overriding `GRIDS` per member.

    Attributes
    ----------
    classes_ : ndarray of str
    members_ : list of FaultClassifier
    """

    def __init__(self, kinds: tuple[str, ...] = KINDS, features: tuple[str, ...] | None = None,
                 grids: dict | None = None, cv: int = 3, calibration: str = "sigmoid", random_state: int = 0):
        self.kinds = kinds
        self.features = features
        self.grids = grids
        self.cv = cv
        self.calibration = calibration
        self.random_state = random_state

    def fit(self, X, y, groups=None, progress=None):
        """Fit every member; ``progress(kind)`` is called before each (for the CLI's stderr)."""
        X, y = validate_data(self, X, y)
        self.classes_ = unique_labels(y)
        self.members_ = []
        for kind in self.kinds:
            if progress is not None:
                progress(kind)
            grid = None if self.grids is None else self.grids.get(kind)
            m = FaultClassifier(kind=kind, features=self.features, grid=grid, cv=self.cv,
                                calibration=self.calibration, random_state=self.random_state)
            self.members_.append(m.fit(X, y, groups))
        self.feature_version_ = FEATURE_VERSION
        return self

    def out_of_range_fraction(self, X, sigma: float = 8.0) -> float:
        """`FaultClassifier.out_of_range_fraction` of the first member (all share the training rows)."""
        check_is_fitted(self)
        return self.members_[0].out_of_range_fraction(X, sigma)

    def novelty(self, X) -> float:
        """`FaultClassifier.novelty` of the first member (all share the training rows)."""
        check_is_fitted(self)
        return novelty_ratio(self.members_[0], X)

    def member_proba(self, X) -> dict[str, np.ndarray]:
        """Each member's probabilities (columns in ``classes_`` order), by kind."""
        check_is_fitted(self)
        X = _validated(self, X, columns_read(self))
        return {m.kind: m.predict_proba(X) for m in self.members_}

    def predict_proba(self, X) -> np.ndarray:
        """Mean of the members' calibrated probabilities, shape (n_samples, n_classes)."""
        probs = list(self.member_proba(X).values())
        return np.mean(probs, axis=0)

    def predict(self, X) -> np.ndarray:
        check_is_fitted(self)
        return self.classes_[np.argmax(self.predict_proba(X), axis=1)]


#: Neighbours of the novelty test, and the reference set's size.
NOVELTY_K = 5
NOVELTY_REFERENCE = 1500
#: A record is out of domain when its windows' median distance to their k-th nearest training window
#: exceeds this quantile of the training windows' own distances to *other recordings'* windows.
NOVELTY_QUANTILE = 0.99


def _novelty_reference(Z: np.ndarray, groups: np.ndarray | None, random_state: int) -> tuple[np.ndarray, float]:
    """A subsample of the (robustly scaled) training windows and the novelty threshold (`novelty_ratio`).

    The threshold is the ``NOVELTY_QUANTILE`` of each reference window's distance to its ``NOVELTY_K``-th
    nearest window *of another recording* (its own recording's overlapping windows would make every
    training window look typical): the distance at which a window of a recording never seen is still
    like the training data.
    """
    rng = np.random.default_rng(random_state)
    idx = rng.choice(Z.shape[0], size=min(NOVELTY_REFERENCE, Z.shape[0]), replace=False)
    ref = np.asarray(Z[idx], dtype=np.float32)
    g = None if groups is None else np.asarray(groups)[idx]
    d = _pairwise(ref, ref)
    if g is not None:
        d[g[:, None] == g[None, :]] = np.inf
    else:
        np.fill_diagonal(d, np.inf)
    k = min(NOVELTY_K, max(1, ref.shape[0] - 1))
    kth = np.partition(d, k - 1, axis=1)[:, k - 1]
    kth = kth[np.isfinite(kth)]
    threshold = float(np.quantile(kth, NOVELTY_QUANTILE)) if kth.size else float("inf")
    return ref, max(threshold, 1e-6)


def _pairwise(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distances between the rows of a and b, shape (len(a), len(b))."""
    aa = np.einsum("ij,ij->i", a, a)[:, None]
    bb = np.einsum("ij,ij->i", b, b)[None, :]
    return np.sqrt(np.maximum(aa + bb - 2.0 * (a @ b.T), 0.0))


def novelty_ratio(model, X) -> float:
    """Median over a record's windows of the distance to the ``NOVELTY_K``-th nearest training window (in
    the training features' robust scale), over the training threshold (`_novelty_reference`): 1 is the
    edge of the training data; a machine unlike any trained on lies well above it (k-NN novelty: Breunig
    et al. 2000; the distance-to-training-set test of Angiulli & Pizzuti 2002). NaN features count as the
    training median. ``model``: a fitted `FaultClassifier` (or a loaded copy of one)."""
    ref = getattr(model, "novelty_reference_", None)
    if ref is None:
        return 0.0  # an artifact from before the novelty test: no opinion
    X = np.asarray(X, dtype=float)
    Z = (X[:, model.columns_] - model.train_median_) / model.train_scale_
    Z = np.where(np.isfinite(Z), Z, 0.0).astype(np.float32)
    d = _pairwise(Z, ref)
    k = min(NOVELTY_K, ref.shape[0])
    kth = np.partition(d, k - 1, axis=1)[:, k - 1]
    return float(np.median(kth) / model.novelty_threshold_)
