"""The fused verdict: envelope matching + response-surface residuals + classifier probabilities → one `Diagnosis`.

Built on the assessor hook of `monitor.analysis.diagnosis` (read its docstring): every part returns per-fault
log-odds against healthy (nats), `monitor.analysis.diagnosis.fuse` adds them and takes a softmax. The parts:

* ``envelope`` — `monitor.analysis.diagnosis.EnvelopeAssessor` (always on): line families in the squared
  envelope spectrum;
* ``rsm`` — `monitor.analysis.rsm_assessor.RsmAssessor`: residuals of the measured responses against the rig's
  fitted response surfaces per hypothesis; it abstains (no scores) outside the surfaces' range (another
  bearing, speed or sensor chain);
* ``classifier`` — `ClassifierAssessor`: the calibrated probabilities of the shipped (or given)
  classifier ensemble on `monitor.dsp.features` vectors of the record, as ``log(p_fault / p_healthy)``.

Adding log-odds is the naive-Bayes combination: exact if each part's log-odds are calibrated and the
parts are conditionally independent given the fault. Neither holds exactly (all parts read one signal),
so the fused probability is reported with the evidence of each part, and two guards make it honest:

* **disagreement** — if two parts each put ≥ `DISAGREE_P` on *different faults*, the verdict is
  ``unknown`` (reason names both): a confident contradiction means one part is outside what it knows.
  Healthy against a fault is not treated as a contradiction but left to the summed evidence: the
  envelope cannot tell an outer-race spall from the healthy varying-compliance line (BPFO = VC), and
  the response surface exists to overrule it there;
* **a third fault** — if the summed fault is the first choice of no part (the envelope ranks one fault
  first, the classifier another, the sum lands on a third), the verdict is ``unknown``: no part's
  evidence says it;
* **out of range** — the classifier abstains when the record's features lie outside its training data
  (`ClassifierAssessor.out_of_range`); if the parts that remain are not decisive (top probability below
  `DECISIVE_P`), the verdict is ``unknown`` with that reason.

For an ``unknown`` from these guards, ``confidence`` is 1 − the top fused probability (how likely the
fused top label would have been wrong) and ``probabilities`` keep the fused distribution.

The result's ``model_versions`` name every part used (the classifier by its card's SHA-256 prefix and
feature version), ``provenance["assessor_notes"]`` keep each part's evidence and probabilities.
"""
from __future__ import annotations

import math
from functools import lru_cache
from typing import Any, Callable, Sequence

import numpy as np

from monitor.analysis.diagnosis import FAULTS, AnalysisContext, Assessment, Diagnosis, diagnose_signal
from simulator.geometry import BearingGeometry

#: Two parts each this sure of different labels → ``unknown``.
DISAGREE_P = 0.9
#: Without the classifier (out of range), the rest must be this sure, else ``unknown``.
DECISIVE_P = 0.9
#: Log-odds of one part are clipped to ±this many nats: a calibrated probability of 1e-4 is already
#: beyond what a few hundred training recordings can support.
MAX_NATS = math.log(1e4)
#: A feature counts as out of range beyond this many training standard deviations from the training
#: mean; a record is out of range if more than `OOR_FRACTION` of the features are (a few outliers are
#: normal for a heavy-tailed SNR; a quarter means another kind of signal).
OOR_SIGMA = 8.0
OOR_FRACTION = 0.25

PARTS = ("envelope", "rsm", "classifier")

#: Cage log-odds (nats, negative) the classifier gives when it sees a race or ball fault: the envelope
#: assessor's cap on cage when a race/ball family is detected, detect_db / db_per_nat = 12 dB / 4 = 3.
CAGE_EXPLAINED_NATS = 3.0


def _part_probabilities(scores: dict[str, float]) -> dict[str, float]:
    """One part's own probabilities: softmax over healthy (logit 0) and the labels it scored — a label
    it did not score (e.g. cage for a classifier trained without cage data) is not its opinion."""
    logits = {"healthy": 0.0, **scores}
    top = max(logits.values())
    ex = {k: math.exp(v - top) for k, v in logits.items()}
    total = sum(ex.values())
    return {k: v / total for k, v in ex.items()}


class ClassifierAssessor:
    """Assessor wrapping a fitted `models.classifiers.EnsembleClassifier` (or `FaultClassifier`).

    The record in ``ctx.x`` is cut into windows of the model's training length (``window_s``, else the
    card's, else `models.training.window_length_s`: ≥ 1 s and 4/FTF; the whole record if shorter but
    long enough) every half window; features at the refined shaft speed, only the groups the model reads
    (``feature_groups``);
    the window probabilities are combined as the mean log-probability (`models.training.recording_verdicts`).

    Parameters
    ----------
    model : fitted classifier, or None for the shipped artifact (`models.artifacts.load_classifier`).
    card : its model card (from `load_classifier`), for the version string.
    weight : multiplier of the scores in the fusion.
    """

    name = "classifier"

    def __init__(self, model: Any = None, card: dict | None = None, *, weight: float = 1.0,
                 window_s: float | None = None):
        if model is None:
            from models.artifacts import load_classifier

            model, card = load_classifier()
        self.model = model
        self.card = card or {}
        self.weight = float(weight)
        # The window length the model was trained on (features depend on the resolution): given, else
        # from the card, else the training default.
        if window_s is None:
            w = self.card.get("data", {}).get("windows", {}).get("window_s")
            window_s = float(w) if isinstance(w, (int, float)) else None
        self.window_s = window_s
        sha = str(self.card.get("sha256", "unsaved"))[:12]
        self.version = f"{sha}/features-{getattr(model, 'feature_version_', '?')}"
        # Only the feature groups the model reads are computed (the shipped one reads the envelope group).
        from models.classifiers import feature_names_read
        from monitor.dsp.features import FEATURE_GROUPS, groups_of

        names = feature_names_read(model) if hasattr(model, "columns_") or hasattr(model, "members_") else None
        self.feature_groups = groups_of(names) if names else FEATURE_GROUPS

    def out_of_range(self, X: np.ndarray) -> tuple[bool, float, float]:
        """(out of domain?, fraction of features beyond `OOR_SIGMA` training s.d., novelty ratio) of a
        record's windows. Out of domain: more than `OOR_FRACTION` of the features out of range, or the
        windows farther from the training windows than training windows of other recordings are from
        each other (`models.classifiers.novelty_ratio` > 1): a machine the classifier has not seen."""
        frac = float(self.model.out_of_range_fraction(X, OOR_SIGMA))
        nov = float(self.model.novelty(X)) if hasattr(self.model, "novelty") else 0.0
        return frac > OOR_FRACTION or nov > 1.0, frac, nov

    def __call__(self, ctx: AnalysisContext) -> Assessment:
        from models.training import Recording, recording_verdicts, window_length_s, windows_of
        from monitor.dsp.features import extract_features, min_window_s
        from simulator.errors import InputError

        notes: dict[str, Any] = {}
        try:
            rec = Recording(x=np.asarray(ctx.x, dtype=float), fs=ctx.fs, shaft_hz=ctx.shaft_hz,
                            geometry=ctx.geometry, label="healthy", name="record")
            want = window_length_s(rec, self.window_s)
            dur = ctx.x.size / ctx.fs
            # A record shorter than the training window (but long enough for the features) is one window.
            w_s = want if dur >= want else max(dur, min_window_s(ctx.geometry, ctx.shaft_hz))
            windows = windows_of(rec, w_s, 0.5 * w_s)
            # One window that is the whole record (the daemon's case): the diagnosis's rfft of it is the
            # features' rfft too.
            whole = len(windows) == 1 and windows[0].size == ctx.x.size
            X = np.vstack([extract_features(w, ctx.fs, ctx.geometry, ctx.shaft_hz, groups=self.feature_groups,
                                            spectrum=ctx.spectrum if whole else None).values for w in windows])
        except InputError as exc:
            return Assessment(assessor=self.name, version=self.version, scores={},
                              notes={"applicable": False, "reasons": [str(exc)]})
        oor, frac, nov = self.out_of_range(X)
        notes["out_of_range_fraction"] = round(frac, 3)
        notes["novelty"] = round(nov, 3)
        # Features of a window shorter than the training one have a coarser resolution than the model saw.
        notes["window_s"] = round(w_s, 3)
        notes["window_s_trained"] = want
        if oor:
            why = (f"{frac:.0%} of the features lie > {OOR_SIGMA:g} s.d. outside the training data" if frac > OOR_FRACTION
                   else f"its windows lie {nov:.1f}x farther from the training windows than those do from each other")
            notes.update(applicable=False, out_of_range=True, reasons=[why])
            return Assessment(assessor=self.name, version=self.version, scores={}, notes=notes)
        classes = [str(c) for c in self.model.classes_]
        members = self.model.member_proba(X) if hasattr(self.model, "member_proba") else None
        # The ensemble's probabilities are the mean of its members' (computed once: the forest dominates).
        # Means here are written as sum / count: what np.mean computes (the members added one after the
        # other, a window mean by the reduction np.mean uses, then one division), without its ~4 µs wrapper
        # per call (tests/monitor/analysis/test_fusion_exact.py checks the scores against the rule in plain numpy).
        proba = sum(members.values()) / len(members) if members else self.model.predict_proba(X)
        v = recording_verdicts(proba, classes, np.array(["record"] * X.shape[0]))["record"]
        p = v["probabilities"]
        floor = math.exp(-MAX_NATS)
        p_h = max(p.get("healthy", floor), floor)
        scores = {}
        for fault in FAULTS:
            if fault in p:
                # min/max, not np.clip: the same float (NaN too), without numpy's ~2.5 µs per scalar call
                scores[fault] = float(min(max(math.log(max(p[fault], floor) / p_h), -MAX_NATS), MAX_NATS))
        # Explaining away across parts, as the envelope assessor does within itself: FTF (cage) lines are
        # also the cage-rate modulation of race and ball faults. When the classifier sees such a fault, it
        # says cage is less likely than healthy by the envelope's own cap (detect_db / db_per_nat).
        if "cage" not in p and v["predicted"] != "healthy" and p[v["predicted"]] >= 0.5:
            scores["cage"] = -CAGE_EXPLAINED_NATS
        notes.update(applicable=True, windows=int(X.shape[0]), probabilities=dict(p),
                     predicted=v["predicted"])
        if members:
            notes["members"] = {kind: {c: round(x, 4) for c, x in zip(classes, (pm.sum(axis=0) / len(pm)).tolist())}
                                for kind, pm in members.items()}
        return Assessment(assessor=self.name, version=self.version, scores=scores, notes=notes)


# Units the channels may carry, and the factor to g the response surfaces need.
_TO_G = {"g": 1.0, "m/s^2": 1.0 / 9.80665, "m/s²": 1.0 / 9.80665}


@lru_cache(maxsize=1)
def shipped_classifier() -> ClassifierAssessor:
    """The shipped classifier ensemble as an assessor, loaded once per process (~0.2 s), never per window."""
    return ClassifierAssessor()


@lru_cache(maxsize=4)
def shipped_rsm(units: str = "m/s^2"):
    """The shipped response surfaces as an assessor for a channel in ``units``, loaded once per process."""
    from monitor.analysis.rsm_assessor import RsmAssessor
    from simulator.errors import InputError

    if units not in _TO_G:
        raise InputError(f"units {units!r}: the models know {', '.join(sorted(_TO_G))}")
    return RsmAssessor(scale_to_g=_TO_G[units])


def fused_diagnosis(
    x: np.ndarray, fs: float, geometry: BearingGeometry, shaft_hz: float, *,
    parts: Sequence[str] = PARTS, classifier: ClassifierAssessor | None = None, rsm: Any = None,
    provenance: dict | None = None, config=None, spectrum: np.ndarray | None = None,
    on_context: Callable[[AnalysisContext], None] | None = None,
) -> Diagnosis:
    """`diagnose_signal` with the chosen parts fused, and the disagreement / out-of-range guards.

    Parameters
    ----------
    x, fs, geometry, shaft_hz : as `monitor.analysis.diagnosis.diagnose_signal`.
    parts : subset of `PARTS` (``envelope`` is always on): e.g. ``("envelope",)`` for the ablation.
    classifier : a `ClassifierAssessor` (default: `shipped_classifier`) when ``"classifier"`` in parts.
    rsm : an `monitor.analysis.rsm_assessor.RsmAssessor` (default: `shipped_rsm`, a channel in m/s²) when ``"rsm"``
        in parts.
    spectrum : the window's rfft of x − mean(x), if the caller has it (`diagnose_signal`).
    on_context : as `monitor.analysis.diagnosis.diagnose_signal` (the window's `AnalysisContext`: its
        envelope spectra, what the Foxglove view shows).
    """
    from simulator.errors import InputError

    unknown_parts = [p for p in parts if p not in PARTS]
    if unknown_parts:
        raise InputError(f"unknown fusion part(s) {unknown_parts}: choose from {', '.join(PARTS)}")
    assessors = []
    if "rsm" in parts:
        assessors.append(rsm if rsm is not None else shipped_rsm())
    if "classifier" in parts:
        assessors.append(classifier if classifier is not None else shipped_classifier())
    d = diagnose_signal(x, fs, geometry, shaft_hz, assessors=assessors, provenance=provenance, config=config,
                        spectrum=spectrum, on_context=on_context)
    if d.fault == "unknown":  # a sensor problem: nothing to fuse
        return d
    notes = d.provenance.get("assessor_notes", {})
    env_notes = notes.get("envelope", {})
    supported = set(env_notes.get("supported", [])) if env_notes.get("detected") else set()
    per_part = {name: _part_probabilities(sc) for name, sc in d.provenance.get("assessor_scores", {}).items() if sc}
    firsts = {name: max(p, key=p.get) for name, p in per_part.items()}
    confident = {name: lab for name, lab in firsts.items() if per_part[name][lab] >= DISAGREE_P}
    # A contradiction is between faults the physics supports: two parts each sure of a different one.
    # Healthy against a fault is the detection question the summed evidence answers (the envelope cannot
    # tell an outer-race spall from the healthy varying-compliance line: BPFO = VC, PAPER.md §2 — the
    # response surface overrules it there), and a learned part sure of a fault with no line of its own
    # has no say (`monitor.analysis.diagnosis.fuse`).
    labels = {lab for lab in confident.values() if lab in supported}
    # A learned part sure of a fault the physics gives no line of, on a record where the physics found
    # another fault: neither can be trusted to name the fault (the envelope may read the lines of another
    # part: CWRU's ball records show race lines; the classifier may be outside what it knows).
    unsupported = {n: lab for n, lab in confident.items()
                   if n != "envelope" and lab not in supported and lab != "healthy" and lab != d.fault}
    confident = {n: lab for n, lab in confident.items() if lab in labels}
    reason = None
    if env_notes.get("speed_ambiguous") and d.fault != "healthy":
        reason = f"speed ambiguous: {env_notes['speed_ambiguous']} (no shaft comb fixed the speed)"
    elif len(labels) > 1:
        reason = "parts disagree: " + ", ".join(f"{n} says {lab} ({per_part[n][lab]:.2f})"
                                              for n, lab in confident.items())
    elif unsupported and d.fault != "healthy":
        n, lab = next(iter(unsupported.items()))
        lines = ", ".join(f"{e.name} {e.snr_db:.1f} dB" for e in d.evidence[:3])
        reason = (f"parts disagree: the envelope finds {d.fault.replace('_', ' ')} lines ({lines}), the {n} says "
                  f"{lab.replace('_', ' ')} ({per_part[n][lab]:.2f}) and no {lab.replace('_', ' ')} line family "
                  f"stands above its decoys")
    elif d.fault != "healthy" and len(per_part) > 1 and d.fault not in firsts.values():
        reason = ("parts disagree: " + ", ".join(f"{n} says {lab.replace('_', ' ')} ({per_part[n][lab]:.2f})"
                                                for n, lab in firsts.items())
                  + f"; {d.fault.replace('_', ' ')}, their sum, is no part's first choice")
    clf_notes = notes.get("classifier", {})
    if (reason is None and "classifier" in parts and clf_notes.get("out_of_range") and d.fault != "healthy"
            and d.confidence < DECISIVE_P):
        reason = "out of the classifier's range (" + "; ".join(clf_notes.get("reasons", [])) + \
                 f") and the other parts are not decisive ({d.fault} at {d.confidence:.2f})"
    update: dict[str, Any] = {"provenance": {**d.provenance, "fusion": {
        "parts": list(parts), "part_probabilities": per_part, "physics_supports": sorted(supported),
        "disagree_p": DISAGREE_P, "decisive_p": DECISIVE_P}}}
    env = per_part.get("envelope")
    if reason is None and env and max(env, key=env.get) != d.fault:
        # The envelope's own words describe its own verdict: say who overruled it, and with what.
        others = ", ".join(f"{n} {max(p, key=p.get)} ({max(p.values()):.2f})" for n, p in per_part.items() if n != "envelope")
        update["reason"] = (f"{d.fault} by the summed evidence of the parts, although the envelope alone says "
                            f"{max(env, key=env.get)} ({max(env.values()):.2f}); the others: {others}")
    if reason is not None:
        update.update(fault="unknown", confidence=1.0 - max(d.probabilities.values()) if d.probabilities else 0.0,
                      reason=reason, severity="unknown")
    return d.model_copy(update=update)
