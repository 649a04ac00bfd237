"""`bearing-monitor evaluate DATA`: honest evaluation of the classifiers and of the fused verdict.

    bearing-monitor evaluate DATA [--rig N] [--seed S] [--kinds ...] [--features SET] [--no-fusion]
                             [--no-trials] [--no-calibration] [--json]

DATA is a folder with ``manifest.csv`` (CWRU layout, e.g. ../shared/data/cwru). Printed, each as confusion
matrices (rows true, columns predicted) and macro-F1, by window and by recording:

1. **sim-to-real** — the ensemble trained on the rig design only, tested on every DATA recording;
2. **leave-one-file-out** on DATA — for each file, trained on the rig design plus the *other* files
   (overlapping windows of the training files; the held-out file never), tested on that file;
3. **fusion ablation** (unless ``--no-fusion``) — on each held-out file, with that fold's classifier:
   the verdict of the envelope alone, + RSM, + classifier, and all three (`monitor.fusion`);
4. **rig trials** (unless ``--no-trials``) — the 8 DOE trials of PAPER.md Table 4 simulated (2 s,
   25.6 kHz, sensor path, channel 0), diagnosed with the same four configurations, the classifier
   trained on the rig design plus all DATA files;
5. **calibration** (unless ``--no-fusion`` or ``--no-calibration``) — is the fused confidence a
   probability? Accuracy against mean confidence and the expected calibration error
   (`models.training.calibration_table`) on rig recordings of another seed of the design (the rig-only
   classifier of 1; in-distribution, so the best case) and on the DATA files of 3.

Labels are used only to score. Nothing is tuned per file. Progress goes to stderr.
"""
from __future__ import annotations

import argparse
import sys
import time

from monitor.cli._output import print_json, table
from monitor.cli.train import add_data_arguments

ABLATION = {
    "envelope": ("envelope",),
    "+rsm": ("envelope", "rsm"),
    "+classifier": ("envelope", "classifier"),
    "all": ("envelope", "rsm", "classifier"),
}


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help="evaluate classifiers (sim-to-real, leave-one-file-out) and the fusion")
    p.add_argument("data_dir", metavar="DATA", help="folder with manifest.csv (e.g. ../shared/data/cwru)")
    add_data_arguments(p)
    p.add_argument("--no-fusion", action="store_true", help="skip the fusion ablation")
    p.add_argument("--no-trials", action="store_true", help="skip the rig trials")
    p.add_argument("--no-calibration", action="store_true",
                   help="skip the calibration of the fused confidence on held-out rig recordings")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def progress(msg: str) -> None:
    print(f"[evaluate] {msg}", file=sys.stderr, flush=True)


def confusion_text(conf: list[list[int]], labels: list[str]) -> str:
    short = {"healthy": "healthy", "outer_race": "outer", "inner_race": "inner", "ball": "ball",
             "cage": "cage", "unknown": "unknown"}
    return table([[f"true {short[lab]}"] + row for lab, row in zip(labels, conf)],
                 ["", *[short[lab] for lab in labels]])


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    import numpy as np

    from models.training import (
        concat,
        confusion_matrix,
        dataset_from_recordings,
        evaluate,
        macro_f1,
        recording_verdicts,
    )
    from monitor.cli.train import build_datasets, load_manifest, make_model
    from simulator import InputError

    t_start = time.perf_counter()
    factory = make_model(args)
    if args.rig <= 0:
        raise InputError("evaluate needs rig data for the sim-to-real test: --rig N > 0")
    recs = load_manifest(Path(args.data_dir), args.bearing, prog=progress)
    rig, _ = build_datasets(argparse.Namespace(**{**vars(args), "data": []}), prog=progress)
    test = dataset_from_recordings(recs, window_s=args.window_s, hop_s=None)
    train_windows = dataset_from_recordings(recs, window_s=args.window_s, hop_s=args.hop_s)
    out: dict = {"data": args.data_dir, "features": args.features, "kinds": args.kinds,
                 "rig": {"cases": args.rig, "seed": args.seed}, "acknowledgement":
                 "Case Western Reserve University Bearing Data Center"}

    # 1. sim-to-real
    progress("sim-to-real: fitting on the rig design only")
    m_rig = factory().fit(rig.X, rig.y, rig.groups)
    out["sim_to_real"] = evaluate(m_rig, test)

    # 2 + 3. leave-one-file-out, and the fusion on each held-out file with that fold's model
    fold_proba = np.zeros((len(test), 4))
    labels = ["healthy", "outer_race", "inner_race", "ball"]
    fused: dict[str, dict[str, dict]] = {k: {} for k in ABLATION}
    if not args.no_fusion:
        from monitor.fusion import ClassifierAssessor, fused_diagnosis
    by_name = {r.name: r for r in recs}
    names = list(dict.fromkeys(test.recordings))
    for i, name in enumerate(names, 1):
        t0 = time.perf_counter()
        fold_train = concat([train_windows.subset(train_windows.groups != name), rig])
        m = factory().fit(fold_train.X, fold_train.y, fold_train.groups)
        sel = test.recordings == name
        p = m.predict_proba(test.X[sel])
        for j, c in enumerate(m.classes_):
            fold_proba[sel, labels.index(str(c))] = p[:, j]
        msg = f"fold {i}/{len(names)} {name}: classifier {recording_verdicts(p, list(m.classes_), test.recordings[sel])[name]['predicted']}"
        if not args.no_fusion:
            rec = by_name[name]
            ca = ClassifierAssessor(m, {"sha256": f"fold-{i}"}, window_s=args.window_s)
            for key, parts in ABLATION.items():
                d = fused_diagnosis(rec.x, rec.fs, rec.geometry, rec.shaft_hz, parts=parts, classifier=ca,
                                    provenance={"source": name})
                fused[key][name] = {"true": rec.label, "fault": d.fault, "confidence": round(d.confidence, 3),
                                    "reason": d.reason}
            msg += f", fused {fused['all'][name]['fault']}"
        progress(msg + f" ({time.perf_counter() - t0:.0f} s)")

    class _Fixed:
        classes_ = np.array(labels)

        def predict_proba(self, X):
            return fold_proba

    out["leave_one_file_out"] = evaluate(_Fixed(), test)
    if not args.no_fusion:
        out["fusion_cwru"] = _ablation_summary(fused, confusion_matrix, macro_f1)

    # 4. rig trials
    if not args.no_trials:
        out["rig_trials"] = _trials(args, factory, rig, train_windows, no_fusion=args.no_fusion)

    # 5. is the fused confidence calibrated? Held-out rig recordings (another seed of the design) with the
    # rig-only classifier, and the CWRU files of the ablation (each with its fold's classifier).
    if not args.no_fusion and not args.no_calibration:
        out["calibration"] = {"rig_held_out": _calibration_rig(args, m_rig),
                              "cwru": {k: _calibration_of(per) for k, per in fused.items()}}
    out["seconds"] = round(time.perf_counter() - t_start, 1)

    if args.json:
        print_json(out)
        return 0
    _print_text(out, labels)
    return 0


def _ablation_summary(fused: dict, confusion_matrix, macro_f1) -> dict:
    labels = ["healthy", "outer_race", "inner_race", "ball", "unknown"]
    summary = {}
    for key, per in fused.items():
        y_true = [v["true"] for v in per.values()]
        y_pred = [v["fault"] for v in per.values()]
        summary[key] = {
            "correct": int(sum(t == p for t, p in zip(y_true, y_pred))), "n": len(per),
            "ball_correct": int(sum(t == p for t, p in zip(y_true, y_pred) if t == "ball")),
            "ball_n": int(sum(t == "ball" for t in y_true)),
            "normal_flagged": int(sum(t == "healthy" and p != "healthy" for t, p in zip(y_true, y_pred))),
            "macro_f1": macro_f1(y_true, y_pred), "labels": labels,
            "confusion": confusion_matrix(y_true, y_pred, labels).tolist(), "per_file": per,
        }
    return summary


def _trials(args, factory, rig, train_windows, *, no_fusion: bool) -> dict:
    from models.training import concat
    from simulator.params import RigParameters
    from simulator.rig import simulate
    from simulator.trials import TRIALS

    progress("rig trials: fitting on the rig design + all DATA files")
    train = concat([rig, train_windows])
    m = factory().fit(train.X, train.y, train.groups)
    params = RigParameters()
    rows = {}
    if no_fusion:
        return {}
    from monitor.fusion import ClassifierAssessor, fused_diagnosis

    ca = ClassifierAssessor(m, {"sha256": "rig+data"}, window_s=args.window_s)
    for n, trial in TRIALS.items():
        sim = simulate(params, trial.defects, rpm=trial.rpm, duration_s=2.0, fs=25_600.0, sensor=True)
        x = sim.accel_ms2[:, 0]
        row = {"trial": n, "rpm": trial.rpm, "true": trial.expected_fault}
        for key, parts in ABLATION.items():
            d = fused_diagnosis(x, sim.fs, params.bearing, trial.rpm / 60.0, parts=parts, classifier=ca,
                                provenance={"source": f"trial {n}"})
            row[key] = d.fault
            row[key + "_confidence"] = round(d.confidence, 3)
        rows[str(n)] = row
        progress(f"trial {n}: {trial.expected_fault} → {row['all']}")
    summary = {key: {"correct_5_8": sum(rows[str(n)][key] == rows[str(n)]["true"] for n in (5, 6, 7, 8)),
                     "correct_1_4": sum(rows[str(n)][key] == rows[str(n)]["true"] for n in (1, 2, 3, 4))}
               for key in ABLATION}
    return {"per_trial": rows, "summary": summary}


def _calibration_of(per_file: dict) -> dict:
    from models.training import calibration_table

    return calibration_table([v["confidence"] for v in per_file.values()],
                             [v["fault"] == v["true"] for v in per_file.values()])


def _calibration_rig(args, model) -> dict:
    """Fused confidence against accuracy on rig recordings of another seed of the design (never trained
    on: the classifier is the rig-only one of section 1), per set of parts."""
    from models.training import rig_design, rig_recordings
    from monitor.fusion import ClassifierAssessor, fused_diagnosis

    n = max(20, args.rig // 4)
    progress(f"calibration: {n} held-out rig recordings (design seed {args.seed + 1})")
    recs = rig_recordings(rig_design(n, seed=args.seed + 1))
    ca = ClassifierAssessor(model, {"sha256": "rig"}, window_s=args.window_s)
    per: dict[str, dict] = {k: {} for k in ABLATION}
    for rec in recs:
        for key, parts in ABLATION.items():
            d = fused_diagnosis(rec.x, rec.fs, rec.geometry, rec.shaft_hz, parts=parts, classifier=ca)
            per[key][rec.name] = {"true": rec.label, "fault": d.fault, "confidence": d.confidence}
    return {"cases": n, "seed": args.seed + 1, **{k: _calibration_of(v) for k, v in per.items()}}


def _print_text(out: dict, labels: list[str]) -> None:
    for key, title in (("sim_to_real", "1. sim-to-real: trained on the rig only, tested on DATA"),
                       ("leave_one_file_out", "2. leave-one-file-out on DATA (+ rig in training)")):
        ev = out[key]
        print(f"\n{title}")
        for level in ("recordings", "windows"):
            e = ev[level]
            print(f"\n  by {level[:-1]} (n={e['n']}): macro-F1 {e['macro_f1']:.3f}, accuracy {e['accuracy']:.3f}")
            print("  " + confusion_text(e["confusion"], labels).replace("\n", "\n  "))
        rows = [(r, v["true"], v["predicted"], f"{v['probabilities'][v['predicted']]:.2f}")
                for r, v in ev["recordings"]["per_recording"].items()]
        print("\n  " + table(rows, ["file", "true", "classifier", "p"]).replace("\n", "\n  "))
    if "fusion_cwru" in out:
        print("\n3. fusion ablation on DATA (each file held out of the classifier's training)")
        fu = out["fusion_cwru"]
        files = list(next(iter(fu.values()))["per_file"])
        rows = [[f, fu["envelope"]["per_file"][f]["true"]] + [fu[k]["per_file"][f]["fault"] for k in ABLATION]
                for f in files]
        print("  " + table(rows, ["file", "true", *ABLATION]).replace("\n", "\n  "))
        print("\n  " + table([(k, f"{v['correct']}/{v['n']}", f"{v['ball_correct']}/{v['ball_n']}",
                               v["normal_flagged"], f"{v['macro_f1']:.3f}") for k, v in fu.items()],
                              ["parts", "right", "ball right", "healthy flagged", "macro-F1"]).replace("\n", "\n  "))
    if out.get("rig_trials"):
        tr = out["rig_trials"]
        print("\n4. rig trials (PAPER.md Table 4; 2 s at 25.6 kHz, sensor path, channel 0)")
        rows = [[n, v["rpm"], v["true"]] + [v[k] for k in ABLATION] for n, v in tr["per_trial"].items()]
        print("  " + table(rows, ["trial", "rpm", "true", *ABLATION]).replace("\n", "\n  "))
        print("\n  " + table([(k, f"{v['correct_5_8']}/4", f"{v['correct_1_4']}/4") for k, v in tr["summary"].items()],
                              ["parts", "trials 5-8", "trials 1-4"]).replace("\n", "\n  "))
    if out.get("calibration"):
        cal = out["calibration"]
        rig = cal["rig_held_out"]
        print("\n5. calibration of the fused confidence (ECE: mean |accuracy - confidence| over 5 bins)")
        rows = [(k, f"{rig[k]['accuracy']:.3f}", f"{rig[k]['mean_confidence']:.3f}", f"{rig[k]['ece']:.3f}",
                 f"{cal['cwru'][k]['accuracy']:.3f}", f"{cal['cwru'][k]['mean_confidence']:.3f}",
                 f"{cal['cwru'][k]['ece']:.3f}") for k in ABLATION]
        print(f"  rig: {rig['cases']} held-out recordings (design seed {rig['seed']}); DATA: the files of section 3")
        print("  " + table(rows, ["parts", "rig accuracy", "rig confidence", "rig ECE", "DATA accuracy",
                                  "DATA confidence", "DATA ECE"]).replace("\n", "\n  "))
        b = rig["all"]["bins"]
        print("\n  rig, all parts: " + "; ".join(f"{r['lo']:.1f}-{r['hi']:.1f}: n {r['n']}, confidence "
                                              f"{r['mean_confidence']:.2f}, right {r['accuracy']:.2f}" for r in b))
    print(f"\n({out['seconds']:.0f} s; data: Case Western Reserve University Bearing Data Center)")
