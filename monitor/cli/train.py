"""`bearing-monitor train`: fit the fault classifiers on rig data and/or labelled recordings; write an artifact.

    bearing-monitor train [--rig N] [--seed S] [--data DIR ...] [--bearing NAME] [--kinds svm,mlp,forest]
                          [--features SET] [--window-s S] [--hop-s S] [-o PATH] [--json]

``--rig N`` simulates N recordings of the randomised rig design (`models.training.rig_design`; 0 for
none); ``--data DIR`` adds the recordings of ``DIR/manifest.csv`` (columns ``file, fs_hz, rpm, label``,
optional ``channel_var``; CWRU's layout). The artifact (``PATH.skops`` + ``PATH.card.json``, default the
shipped ``models/artifacts/fault_classifier``) records the data, features and cross-validated scores.
Progress goes to stderr.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from monitor.cli._output import print_json

#: Manifest labels → diagnosis labels.
def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train the fault classifiers and write a safe artifact with a model card")
    add_data_arguments(p)
    p.add_argument("-o", "--output", default=None,
                   help="artifact path stem (default: the shipped models/artifacts/fault_classifier)")
    p.add_argument("--evaluation", default=None, metavar="EVAL.json",
                   help="the `bearing-monitor evaluate --json` output of this configuration: its "
                        "leave-one-machine-out figures go into the model card")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def lomo_figures(evaluation: dict) -> dict:
    """The leave-one-machine-out figures of an `evaluate --json` output, for a model card: per held-out
    machine, what it was trained on and, for the classifier alone and each fused configuration, the
    false alarms on healthy recordings, the recordings right, per class and the missed faults."""
    out = {}
    for held, res in evaluation.get("leave_one_machine_out", {}).items():
        def fig(v: dict) -> dict:
            return {k: v[k] for k in ("false_alarms", "healthy_n", "correct", "n", "per_class", "missed", "faulty_n",
                                      "macro_f1")}

        out[held] = {"trained_on": res["trained_on"], "classifier": fig(res["classifier"]),
                     "fused": {k: fig(v) for k, v in res["fused"].items()}}
    return out


def add_data_arguments(p: argparse.ArgumentParser, *, data_default: list[str] | None = None) -> None:
    """Arguments shared with `evaluate`: the training design and the model."""
    p.add_argument("--rig", type=int, default=400, metavar="N",
                   help="rig recordings of the randomised design (default 400; 0 for none)")
    p.add_argument("--seed", type=int, default=0, help="seed of the rig design (default 0)")
    p.add_argument("--data", action="append", default=data_default, metavar="DIR[:BEARING]",
                   help="labelled recordings: DIR/manifest.csv, of the bearing after the colon (default "
                        "--bearing); repeatable, e.g. --data ../shared/data/cwru --data ../shared/data/uestc:6204")
    p.add_argument("--bearing", default="6205", help="bearing of the --data recordings that name none (default 6205)")
    p.add_argument("--kinds", default="svm,mlp,forest", help="classifiers of the ensemble (default all three)")
    p.add_argument("--features", default="envelope",
                   help="feature set: envelope, envelope+time, dimensionless, all (default envelope)")
    p.add_argument("--window-s", type=float, default=1.0,
                   help="window length in s (default 1: the daemon's analysis window, so the shipped model "
                        "sees what it was trained on; docs/classifiers.md compares 2 s)")
    p.add_argument("--hop-s", type=float, default=0.25,
                   help="hop between windows of a --data recording in s (default 0.25: overlapping windows "
                        "of one recording stay in one split group)")


def progress(msg: str) -> None:
    print(f"[train] {msg}", file=sys.stderr, flush=True)


def data_spec(spec: str, default_bearing: str) -> tuple[Path, str]:
    """``DIR`` or ``DIR:BEARING`` → (the folder, the bearing of its recordings)."""
    root, sep, bearing = str(spec).rpartition(":")
    if not sep or not root or "/" in bearing:
        return Path(spec), default_bearing
    return Path(root), bearing


def load_manifest(root: Path, bearing: str, *, prog=progress) -> list:
    """The recordings of ``root/manifest.csv`` as `models.training.Recording` (one per file, group = file)."""
    from models.training import Recording
    from monitor.io.readers import read_manifest, read_recording
    from simulator import lookup_bearing

    geometry = lookup_bearing(bearing)
    entries = read_manifest(root)
    out = []
    for i, e in enumerate(entries, 1):
        prog(f"read {i}/{len(entries)} {e.path.name}")
        rec = read_recording(e.path, e.channel, e.fs)
        out.append(Recording(x=rec.samples, fs=rec.fs, shaft_hz=e.rpm / 60.0, geometry=geometry,
                             label=e.label, name=e.path.name, source=Path(root).name,
                             condition={k: v for k, v in e.row.items() if k not in ("sha256",)}))
    return out


def build_datasets(args: argparse.Namespace, prog=progress):
    """(rig dataset or None, [per-DIR datasets]) for the arguments of `add_data_arguments`."""
    from models.training import dataset_from_recordings, rig_design, rig_recordings
    from simulator import InputError

    if args.rig < 0:
        raise InputError("--rig must be ≥ 0")
    rig = None
    if args.rig:
        t0 = time.perf_counter()
        cases = rig_design(args.rig, seed=args.seed)
        recs = rig_recordings(cases, progress=prog)
        rig = dataset_from_recordings(recs, window_s=args.window_s, progress=None)
        prog(f"rig: {len(recs)} recordings, {len(rig)} windows in {time.perf_counter() - t0:.1f} s")
    real = []
    for d in args.data or []:
        recs = load_manifest(*data_spec(d, args.bearing), prog=prog)
        real.append(dataset_from_recordings(recs, window_s=args.window_s, hop_s=args.hop_s, progress=prog))
    return rig, real


def make_model(args: argparse.Namespace):
    from models.classifiers import KINDS, EnsembleClassifier, feature_set
    from simulator import InputError

    kinds = tuple(k.strip() for k in args.kinds.split(",") if k.strip())
    bad = [k for k in kinds if k not in KINDS]
    if not kinds or bad:
        raise InputError(f"--kinds: unknown {bad or 'empty list'}; choose from {', '.join(KINDS)}")
    feats = feature_set(args.features)
    return lambda: EnsembleClassifier(kinds=kinds, features=feats)


def run(args: argparse.Namespace) -> int:
    from models.artifacts import DEFAULT_NAME, SHIPPED_DIR, save_classifier
    from models.training import concat
    from simulator import InputError

    factory = make_model(args)
    rig, real = build_datasets(args)
    parts = ([rig] if rig is not None else []) + real
    if not parts:
        raise InputError("no training data: give --rig N > 0 and/or --data DIR")
    train = concat(parts)
    if len(set(train.y)) < 2:
        raise InputError("training data holds 1 class: a classifier needs at least 2")
    t0 = time.perf_counter()
    model = factory()
    model.fit(train.X, train.y, train.groups, progress=lambda k: progress(f"fit {k} (grid search + calibration)"))
    fit_s = time.perf_counter() - t0
    out = Path(args.output) if args.output else SHIPPED_DIR / DEFAULT_NAME
    data = {
        "rig": None if rig is None else {"cases": args.rig, "seed": args.seed, "design": "models.training.rig_design",
                                         **rig.summary()},
        "recordings": [{"dir": d, **ds.summary()} for d, ds in zip(args.data or [], real)],
        "windows": {"window_s": args.window_s if args.window_s else "max(1 s, 4/FTF)",
                    "hop_s_recordings": args.hop_s},
        "split": "cross-validation folds by recording (GroupKFold); calibration on the same folds",
        "acknowledgement": ("Case Western Reserve University Bearing Data Center; UESTC bearing dataset (C. Liu et "
                            "al., IEEE Sensors J., doi:10.1109/JSEN.2025.3635217)") if args.data else None,
    }
    metrics = {"cv_macro_f1_by_recording_folds": {m.kind: m.cv_score_ for m in model.members_},
               "fit_seconds": round(fit_s, 1)}
    if args.evaluation:
        import json

        try:
            evaluation = json.loads(Path(args.evaluation).read_text())
        except (OSError, ValueError) as exc:
            raise InputError(f"--evaluation {args.evaluation}: {exc}") from None
        metrics["leave_one_machine_out"] = lomo_figures(evaluation)
        metrics["evaluation_command"] = ("bearing-monitor evaluate " + " ".join(evaluation.get("data_dirs", []))).strip()
    card = save_classifier(model, out, data=data, metrics=metrics,
                           notes="Judged by machine: see metrics.leave_one_machine_out and docs/classifiers.md. "
                                 "In the fused verdict the classifier re-ranks faults the envelope supports; it "
                                 "never makes a fault of a record with no line family "
                                 "(monitor.analysis.diagnosis.fuse).")
    summary = {"artifact": str(card), "windows": len(train), "classes": [str(c) for c in model.classes_],
               "features": args.features, "kinds": [m.kind for m in model.members_],
               "cv_macro_f1": metrics["cv_macro_f1_by_recording_folds"], "fit_s": round(fit_s, 1)}
    if args.json:
        print_json(summary)
    else:
        print(f"wrote {card} (+ {card.name.replace('.card.json', '.skops')})")
        print(f"trained on {len(train)} windows of {summary['classes']} with features '{args.features}'")
        for k, v in summary["cv_macro_f1"].items():
            print(f"  {k:7s} cross-validated macro-F1 (folds by recording) {v:.3f}")
    return 0
