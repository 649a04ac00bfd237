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

from monitor.dsp.features import FEATURE_VERSION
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
