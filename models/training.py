"""Training and evaluation data for the fault classifiers, and honest evaluation by recording.

Two sources:

* **the virtual rig** (`simulator.rig.simulate` with the sensor path): a randomised design (`rig_design`)
  over bearings, speeds, loads, clearances, damping, defect kinds, sizes and depths, secondary defects,
  sensor resonances, gains and noise levels. Each case is one recording.
* **recordings** (e.g. CWRU) passed in as arrays by the caller: this layer may not import the readers
  (DESIGN.md import direction), so the CLI reads files and hands over `Recording` objects.

Every recording is cut into windows (`dataset_from_recordings`); every window of a recording carries the
recording's ``group``, and every split keeps groups whole (by file or by operating condition — never by
windows of one recording; FIELD_NOTES.md). A recording's verdict is the class with the largest mean
log-probability over its windows (independent windows: the product of their likelihoods).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable, Iterable, Sequence

import numpy as np

from models.classifiers import LABELS
from monitor.dsp.features import FEATURE_VERSION, extract_features, feature_names, min_window_s
from simulator.defects import DEFAULT_BUMP_M, DEFAULT_WIDTH_M, Defect
from simulator.errors import InputError
from simulator.geometry import BearingGeometry, lookup_bearing
from simulator.params import RigParameters, SensorPath
from simulator.rig import simulate

#: Label of a defect kind of the rig.
RIG_LABEL = {None: "healthy", "outer": "outer_race", "inner": "inner_race", "ball": "ball"}

#: CWRU manifest labels → diagnosis labels.
CWRU_LABEL = {"normal": "healthy", "outer": "outer_race", "inner": "inner_race", "ball": "ball"}

Progress = Callable[[str], None]


@dataclass(frozen=True)
class Recording:
    """One channel of one recording with what is known about it.

    Attributes
    ----------
    x : ndarray, shape (n,)
        Acceleration samples (any units).
    fs : float
        Sample rate in Hz.
    shaft_hz : float
        Shaft speed in Hz.
    geometry : BearingGeometry
    label : str
        One of `LABELS`.
    name : str
        Unique id (file name, or ``rig-0042``): the split group unless ``group`` is set.
    source : str
        ``"rig"``, ``"cwru"``, ...
    group : str
        Split group (default ``name``): recordings sharing a group are never on both sides of a split.
    condition : dict
        Operating condition and design factors (for model cards and condition splits).
    """

    x: np.ndarray
    fs: float
    shaft_hz: float
    geometry: BearingGeometry
    label: str
    name: str
    source: str = ""
    group: str = ""
    condition: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.label not in LABELS:
            raise InputError(f"recording {self.name}: label {self.label!r} is not one of {', '.join(LABELS)}")
        if not self.group:
            object.__setattr__(self, "group", self.name)


@dataclass(frozen=True)
class Dataset:
    """Feature matrix of windows with their labels and recording groups.

    Attributes
    ----------
    X : ndarray, shape (n_windows, n_features)
    y : ndarray of str, shape (n_windows,)
    groups : ndarray of str, shape (n_windows,)
        The recording's split group.
    recordings : ndarray of str, shape (n_windows,)
        The recording's name.
    sources : ndarray of str, shape (n_windows,)
    feature_names : tuple of str
    feature_version : str
    """

    X: np.ndarray
    y: np.ndarray
    groups: np.ndarray
    recordings: np.ndarray
    sources: np.ndarray
    feature_names: tuple[str, ...] = field(default_factory=feature_names)
    feature_version: str = FEATURE_VERSION

    def __len__(self) -> int:
        return int(self.y.size)

    def subset(self, mask: np.ndarray) -> "Dataset":
        return replace(self, X=self.X[mask], y=self.y[mask], groups=self.groups[mask],
                       recordings=self.recordings[mask], sources=self.sources[mask])

    def summary(self) -> dict:
        """Counts of windows and recordings per class and source (for model cards)."""
        out: dict = {"windows": len(self), "recordings": int(np.unique(self.recordings).size),
                     "feature_version": self.feature_version, "per_class": {}, "sources": {}}
        for lab in LABELS:
            m = self.y == lab
            if m.any():
                out["per_class"][lab] = {"windows": int(m.sum()),
                                         "recordings": int(np.unique(self.recordings[m]).size)}
        for src in np.unique(self.sources):
            m = self.sources == src
            out["sources"][str(src)] = {"windows": int(m.sum()),
                                        "recordings": int(np.unique(self.recordings[m]).size)}
        return out


def concat(datasets: Sequence[Dataset]) -> Dataset:
    """One dataset of several (same feature version)."""
    versions = {d.feature_version for d in datasets}
    if len(versions) != 1:
        raise InputError(f"cannot combine datasets of feature versions {sorted(versions)}")
    return Dataset(
        X=np.vstack([d.X for d in datasets]), y=np.concatenate([d.y for d in datasets]),
        groups=np.concatenate([d.groups for d in datasets]),
        recordings=np.concatenate([d.recordings for d in datasets]),
        sources=np.concatenate([d.sources for d in datasets]),
        feature_names=datasets[0].feature_names, feature_version=datasets[0].feature_version,
    )


def window_length_s(rec: Recording, window_s: float | None) -> float:
    """The window length used for ``rec``: ``window_s``, or the features' minimum rounded up to 0.5 s."""
    need = min_window_s(rec.geometry, rec.shaft_hz)
    if window_s is None:
        return max(1.0, math.ceil(need / 0.5) * 0.5)
    return float(window_s)


def windows_of(rec: Recording, window_s: float | None = None, hop_s: float | None = None) -> list[np.ndarray]:
    """Consecutive windows of ``rec`` (views), ``window_s`` long every ``hop_s`` (default: no overlap)."""
    w_s = window_length_s(rec, window_s)
    n = int(round(w_s * rec.fs))
    hop = n if hop_s is None else int(round(hop_s * rec.fs))
    if rec.x.size < n:
        raise InputError(f"recording {rec.name} ({rec.x.size / rec.fs:.3g} s) is shorter than one {w_s:g} s window")
    return [rec.x[i : i + n] for i in range(0, rec.x.size - n + 1, hop)]


def dataset_from_recordings(recordings: Iterable[Recording], *, window_s: float | None = None,
                            hop_s: float | None = None, progress: Progress | None = None) -> Dataset:
    """Features of every window of every recording."""
    rows, y, groups, names, sources = [], [], [], [], []
    recs = list(recordings)
    for i, rec in enumerate(recs):
        if progress is not None:
            progress(f"features {i + 1}/{len(recs)}: {rec.name}")
        for w in windows_of(rec, window_s, hop_s):
            rows.append(extract_features(w, rec.fs, rec.geometry, rec.shaft_hz).values)
            y.append(rec.label)
            groups.append(rec.group)
            names.append(rec.name)
            sources.append(rec.source)
    if not rows:
        raise InputError("no windows: the dataset is empty")
    return Dataset(X=np.vstack(rows), y=np.array(y), groups=np.array(groups), recordings=np.array(names),
                   sources=np.array(sources))


# --------------------------------------------------------------------------------------------------
# The rig's randomised design


@dataclass(frozen=True)
class RigCase:
    """One simulated recording of the design: parameters, defects, speed, background, and its label.

    ``reference`` is the defect set that fixes the background level (`background_level`): the case's own
    defects, or for a healthy case the defect a faulty case would have had (drawn the same way, never
    simulated into the signal).
    """

    name: str
    label: str
    params: RigParameters
    defects: tuple[Defect, ...]
    reference: tuple[Defect, ...]
    rpm: float
    fs: float
    duration_s: float
    fault_to_background_db: float
    background_seed: int
    factors: dict

    def simulate(self) -> Recording:
        """Run the rig (sensor path on), add the machine background, return channel 0 (load direction)."""
        sim = simulate(self.params, self.defects, rpm=self.rpm, duration_s=self.duration_s, fs=self.fs,
                       sensor=True)
        x = sim.accel_ms2[:, 0]
        if self.reference == self.defects:
            ref_rms = _rms(x)
        else:
            ref = simulate(self.params, self.reference, rpm=self.rpm, duration_s=min(self.duration_s, 0.5),
                           fs=self.fs, sensor=True)
            ref_rms = _rms(ref.accel_ms2[:, 0])
        level = ref_rms / 10.0 ** (self.fault_to_background_db / 20.0)
        bg = machine_background(x.size, self.fs, self.rpm / 60.0, level, np.random.default_rng(self.background_seed))
        return Recording(x=x + bg, fs=sim.fs, shaft_hz=self.rpm / 60.0, geometry=self.params.bearing,
                         label=self.label, name=self.name, source="rig", condition=self.factors)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean((x - x.mean()) ** 2)))


def machine_background(n: int, fs: float, shaft_hz: float, rms: float, rng: np.random.Generator) -> np.ndarray:
    """Vibration of the rest of the machine as a bearing accelerometer records it, shape (n,), RMS ``rms``.

    The rig models one bearing; a real housing also carries the motor's and the structure's vibration,
    which is what a healthy bearing's record mostly consists of (Randall & Antoni 2011 §1: the bearing
    signal is weak beside gears, shafts and other sources). Two parts:

    * coloured Gaussian noise: white noise shaped by a random smooth magnitude response (log-gains drawn
      per octave, s.d. 6 dB, interpolated over log-frequency) — 70–95 % of the power;
    * shaft harmonics 1–5 × fr with random amplitudes and phases (unbalance, misalignment,
      looseness) — the rest. A discrete component the diagnosis's pre-whitening exists to remove.
    """
    white = rng.standard_normal(n)
    spec = np.fft.rfft(white)
    f = np.fft.rfftfreq(n, 1.0 / fs)
    edges = fs / 2 / 2.0 ** np.arange(10, -1, -1)  # octave centres from fs/2048 to fs/2
    gains_db = rng.normal(0.0, 6.0, edges.size)
    shape_db = np.interp(np.log(np.maximum(f, edges[0])), np.log(edges), gains_db)
    noise = np.fft.irfft(spec * 10.0 ** (shape_db / 20.0), n)
    noise /= _rms(noise)
    t = np.arange(n) / fs
    tones = np.zeros(n)
    for h in range(1, 6):
        if h * shaft_hz < 0.45 * fs:
            tones += rng.lognormal(0.0, 1.0) / h * np.cos(2 * np.pi * h * shaft_hz * t + rng.uniform(0, 2 * np.pi))
    tone_share = rng.uniform(0.05, 0.3)  # of the power
    tones *= math.sqrt(tone_share) / max(_rms(tones), 1e-300)
    out = math.sqrt(1.0 - tone_share) * noise + tones
    return out * (rms / _rms(out))


#: Bearings of the design: the paper's, CWRU's drive and fan end, and two common sizes around them, so
#: that a model learns orders and ratios rather than one bearing's frequencies.
DESIGN_BEARINGS = ("kankar2011", "6205", "6203", "6206", "6305")


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def rig_design(n_cases: int, *, seed: int = 0, bearings: Sequence[str] = DESIGN_BEARINGS,
               rpm_range: tuple[float, float] = (900.0, 3600.0), fs: float = 12_000.0,
               duration_s: float = 2.0, secondary_fraction: float = 0.2,
               fault_to_background_db: tuple[float, float] = (-10.0, 20.0)) -> list[RigCase]:
    """A randomised (Monte Carlo) design of rig recordings, balanced over the four labels.

    Factors and their ranges (uniform, or log-uniform where a quantity spans decades):

    ============================  =====================================  ======================================
    factor                        range                                  why
    ============================  =====================================  ======================================
    bearing                       `DESIGN_BEARINGS`                      orders, not one bearing's Hz
    speed                         ``rpm_range`` (uniform)                CWRU runs at 1730–1797 rpm
    radial load                   20–1000 N (log)                        a light to a loaded rotor
    radial clearance              0–20 µm                                C2 to C3 deep-groove clearances
    damping                       500–3000 N·s/m (log)                   around the calibrated 1000
    unbalance m_e                 3e-6–3e-3 kg·m (log)                   rotating load: modulates the load
                                                                         zone at fr, so race faults get the
                                                                         ±fr sidebands real machines show
    defect width                  0.3–2× the paper's (log)               0.007–0.021 in CWRU spalls ≈ 0.2–0.5 mm
    defect depth (bump height)    0.05–3× the calibrated default (log)   shallow to deep
    defect shape                  bump or pit (equal odds)               the paper's and a physical spall
    secondary defect              ``secondary_fraction`` of faulty       a bump of another kind at 3–30 % of
                                  bumps                                  the primary's relative height
    sensor resonance              1.5–5.5 kHz (log)                      housing modes below 6 kHz (ANALYSIS_FS)
    resonance damping ratio       1–8 % (log)
    sensor gain                   0.1–10 (log)                           units and gains differ by machine
    fault-to-background ratio     ``fault_to_background_db`` (uniform)   from buried in the machine's
                                                                         vibration to dominating it
    ============================  =====================================  ======================================

    The background (`machine_background`) level is set from the RMS of the case's defect signal (for a
    healthy case: of the defect it would have had), so healthy and faulty cases share one distribution
    of background levels and a healthy record is what it is on a real machine: the background plus a
    bearing vibration far below it. The label is the primary defect's (a secondary defect is a much
    smaller one of another kind).
    """
    if n_cases < 4:
        raise InputError("a rig design needs at least 4 cases (one per label)")
    rng = np.random.default_rng(seed)
    geoms = [lookup_bearing(b) for b in bearings]
    kinds = [None, "outer", "inner", "ball"]
    cases = []
    for i in range(n_cases):
        kind = kinds[i % 4]
        g = geoms[int(rng.integers(len(geoms)))]
        rpm = float(rng.uniform(*rpm_range))
        gain = _log_uniform(rng, 0.1, 10.0)
        sensor = SensorPath(
            resonance_hz=_log_uniform(rng, 1500.0, 5500.0), damping_ratio=_log_uniform(rng, 0.01, 0.08),
            # The accelerometer's own noise floor (~3 mg over the band); the machine background on top.
            gain=gain, noise_ms2_rms=gain * 0.03, seed=int(rng.integers(2**31)),
        )
        params = RigParameters(
            bearing=g, load_n=_log_uniform(rng, 20.0, 1000.0), clearance_m=float(rng.uniform(0.0, 20e-6)),
            damping_ns_per_m=_log_uniform(rng, 500.0, 3000.0), sensor=sensor,
            unbalance_kgm=_log_uniform(rng, 3e-6, 3e-3),
        )
        ref_kind = kind or kinds[1 + int(rng.integers(3))]
        primary = _random_defect(rng, ref_kind, g, 1.0)
        reference = [primary]
        factors = {"bearing": g.name, "rpm": rpm, "load_n": params.load_n, "clearance_m": params.clearance_m,
                   "unbalance_kgm": params.unbalance_kgm,
                   "resonance_hz": sensor.resonance_hz, "gain": gain,
                   "reference_defect": ref_kind, "depth_m": primary.depth, "width_m": primary.width,
                   "shape": primary.shape}
        if kind is not None and primary.shape == "bump" and rng.uniform() < secondary_fraction:
            # A secondary bump of another kind, its height relative to that kind's calibrated default
            # at 3–30 % of the primary's: the default heights give comparable lines per kind, so the
            # secondary is the weaker defect and the label stays the primary's. (Pits are left out of
            # combinations: their strength follows the width the ball drops over, not the depth.)
            other = [k for k in ("outer", "inner", "ball") if k != kind][int(rng.integers(2))]
            rel = primary.depth / DEFAULT_BUMP_M[kind] * 0.3 * rng.uniform(0.1, 1.0)
            reference.append(Defect(kind=other, width_m=DEFAULT_WIDTH_M[other] * _log_uniform(rng, 0.3, 1.0)
                                    if other != "ball" else min(DEFAULT_WIDTH_M["ball"], 0.2 * g.ball_diameter),
                                    depth_m=DEFAULT_BUMP_M[other] * rel, shape="bump",
                                    ball_index=int(rng.integers(g.balls)) if other == "ball" else 0))
            factors["secondary"] = other
        fbr = float(rng.uniform(*fault_to_background_db))
        factors["fault_to_background_db"] = fbr
        defects = tuple(reference) if kind is not None else ()
        cases.append(RigCase(name=f"rig-{seed}-{i:04d}", label=RIG_LABEL[kind], params=params,
                             defects=defects, reference=tuple(reference), rpm=rpm, fs=fs,
                             duration_s=duration_s, fault_to_background_db=fbr,
                             background_seed=int(rng.integers(2**31)), factors=factors))
    return cases


def _random_defect(rng: np.random.Generator, kind: str, g: BearingGeometry, depth_scale: float) -> Defect:
    shape = "bump" if rng.uniform() < 0.5 else "pit"
    width = DEFAULT_WIDTH_M[kind] * _log_uniform(rng, 0.3, 2.0)
    # A spall must stay well under the surface's half circumference (`Defect.angular_half_width`).
    width = min(width, 0.2 * g.ball_diameter) if kind == "ball" else width
    if shape == "bump":
        depth = DEFAULT_BUMP_M[kind] * _log_uniform(rng, 0.05, 3.0) * depth_scale
    else:
        depth = 100e-6 * _log_uniform(rng, 0.1, 1.0) * max(depth_scale, 0.05)
    return Defect(kind=kind, width_m=width, depth_m=depth, shape=shape,
                  ball_index=int(rng.integers(g.balls)) if kind == "ball" else 0)


def rig_recordings(cases: Sequence[RigCase], progress: Progress | None = None) -> list[Recording]:
    """Simulate every case (one core; ~10–30 ms per simulated second with the compiled integrator)."""
    out = []
    for i, c in enumerate(cases):
        if progress is not None and (i % 10 == 0 or i == len(cases) - 1):
            progress(f"rig {i + 1}/{len(cases)}")
        out.append(c.simulate())
    return out


# --------------------------------------------------------------------------------------------------
# Evaluation


def confusion_matrix(y_true: Sequence[str], y_pred: Sequence[str], labels: Sequence[str] = LABELS) -> np.ndarray:
    """Counts, shape (n_labels, n_labels): row = true label, column = predicted, in ``labels`` order."""
    idx = {lab: i for i, lab in enumerate(labels)}
    m = np.zeros((len(labels), len(labels)), dtype=int)
    for t, p in zip(y_true, y_pred):
        if t in idx and p in idx:
            m[idx[t], idx[p]] += 1
    return m


def macro_f1(y_true: Sequence[str], y_pred: Sequence[str], labels: Sequence[str] | None = None) -> float:
    """Unweighted mean of the per-class F1 over the classes present in ``y_true`` (sklearn's macro-F1
    restricted to true classes, so a test set without, say, healthy recordings is not penalised for it)."""
    from sklearn.metrics import f1_score

    present = sorted(set(y_true)) if labels is None else list(labels)
    return float(f1_score(list(y_true), list(y_pred), labels=present, average="macro", zero_division=0))


def calibration_table(confidence: Sequence[float], correct: Sequence[bool], *, bins: int = 5) -> dict:
    """How well stated confidences match how often the verdicts are right.

    Verdicts are binned by confidence into ``bins`` equal-width bins over [0, 1] (the top bin closed);
    per bin the count, mean confidence and accuracy. The expected calibration error
    ECE = Σ_b (n_b / N) · |accuracy_b − mean confidence_b| (Guo, Pleiss, Sun & Weinberger, "On
    calibration of modern neural networks", ICML 2017, eq. 3): 0 for a calibrated predictor; positive
    mean confidence − accuracy is over-confidence.
    """
    conf = np.asarray(confidence, dtype=float)
    ok = np.asarray(correct, dtype=bool)
    if conf.size == 0 or conf.shape != ok.shape:
        raise InputError("calibration needs one confidence per verdict (and at least one verdict)")
    if np.any(~np.isfinite(conf)) or np.any((conf < 0) | (conf > 1)):
        raise InputError("confidences must lie in [0, 1]")
    which = np.minimum((conf * bins).astype(int), bins - 1)
    rows, ece = [], 0.0
    for b in range(bins):
        m = which == b
        if not m.any():
            continue
        mc, acc = float(conf[m].mean()), float(ok[m].mean())
        ece += m.sum() / conf.size * abs(acc - mc)
        rows.append({"lo": b / bins, "hi": (b + 1) / bins, "n": int(m.sum()), "mean_confidence": mc, "accuracy": acc})
    return {"n": int(conf.size), "accuracy": float(ok.mean()), "mean_confidence": float(conf.mean()),
            "ece": float(ece), "bins": rows}


def recording_verdicts(proba: np.ndarray, classes: Sequence[str], recordings: np.ndarray) -> dict[str, dict]:
    """Per recording: the class of the largest mean log-probability over its windows, and the mean probabilities."""
    # Called on every live window (`monitor.analysis.fusion.ClassifierAssessor`), so written without numpy's
    # Python-level wrappers: np.minimum/np.maximum are what np.clip computes, sum / count what np.mean
    # computes, .tolist() the floats float() gives — the same numbers (tests/models/test_training_exact.py).
    out = {}
    logp = np.log(np.minimum(np.maximum(proba, 1e-6), 1.0))
    for name in dict.fromkeys(recordings):  # first-seen order
        m = recordings == name
        k = int(np.count_nonzero(m))
        mean_logp = logp[m].sum(axis=0) / k
        p = np.exp(mean_logp - mean_logp.max())
        p /= p.sum()
        out[str(name)] = {"predicted": str(classes[int(mean_logp.argmax())]),
                          "probabilities": {str(c): v for c, v in zip(classes, p.tolist())},
                          "windows": k}
    return out


def evaluate(model, test: Dataset) -> dict:
    """Window- and recording-level confusion matrices and macro-F1 of a fitted model on ``test``."""
    proba = model.predict_proba(test.X)
    classes = list(model.classes_)
    y_win = np.array(classes)[np.argmax(proba, axis=1)]
    verdicts = recording_verdicts(proba, classes, test.recordings)
    truth = {str(r): str(test.y[test.recordings == r][0]) for r in verdicts}
    y_rec_true = [truth[r] for r in verdicts]
    y_rec_pred = [v["predicted"] for v in verdicts.values()]
    return {
        "labels": list(LABELS),
        "windows": {"n": len(test), "confusion": confusion_matrix(test.y, y_win).tolist(),
                    "macro_f1": macro_f1(test.y, y_win), "accuracy": float(np.mean(y_win == test.y))},
        "recordings": {"n": len(verdicts), "confusion": confusion_matrix(y_rec_true, y_rec_pred).tolist(),
                       "macro_f1": macro_f1(y_rec_true, y_rec_pred),
                       "accuracy": float(np.mean(np.array(y_rec_true) == np.array(y_rec_pred))),
                       "per_recording": {r: {"true": truth[r], **v} for r, v in verdicts.items()}},
    }


def cross_validate_by_group(make_model: Callable[[], object], data: Dataset, *,
                            extra_train: Dataset | None = None, train_data: Dataset | None = None,
                            progress: Progress | None = None) -> dict:
    """Leave-one-group-out: for each group of ``data``, fit on the other groups (plus ``extra_train``)
    and predict that group's windows. Returns `evaluate`'s dict over the out-of-group predictions.

    ``make_model()`` returns a fresh, unfitted estimator with ``fit(X, y, groups)``. ``train_data``
    (default ``data``) is where the training windows of the other groups come from — e.g. the same
    recordings cut into overlapping windows, while ``data`` holds the non-overlapping test windows.
    """
    source = data if train_data is None else train_data
    groups = list(dict.fromkeys(data.groups))
    if len(groups) < 2:
        raise InputError("cross-validation by group needs at least 2 groups")
    proba_all = None
    classes_ref = list(LABELS)
    for i, g in enumerate(groups):
        if progress is not None:
            progress(f"fold {i + 1}/{len(groups)}: hold out {g}")
        test_m = data.groups == g
        train = source.subset(source.groups != g)
        if extra_train is not None:
            train = concat([train, extra_train])
        model = make_model()
        model.fit(train.X, train.y, train.groups)
        p = model.predict_proba(data.X[test_m])
        # Align columns with LABELS (a fold may miss a class, e.g. the only healthy file held out).
        full = np.zeros((p.shape[0], len(classes_ref)))
        for j, c in enumerate(model.classes_):
            full[:, classes_ref.index(str(c))] = p[:, j]
        if proba_all is None:
            proba_all = np.zeros((len(data), len(classes_ref)))
        proba_all[test_m] = full

    class _Fixed:  # evaluate() on the stored out-of-group probabilities
        classes_ = np.array(classes_ref)

        def predict_proba(self, X):
            return proba_all

    return evaluate(_Fixed(), data)
