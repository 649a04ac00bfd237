"""`bearing-monitor evaluate DATA [DATA ...]`: the classifiers and the fused verdict judged by machine.

    bearing-monitor evaluate DIR[:BEARING] [DIR[:BEARING] ...] [--rig N] [--seed S] [--kinds ...]
                             [--features SET] [--no-trials] [--json]

Each DATA is a folder with ``manifest.csv`` (e.g. ../shared/data/cwru, ../shared/data/uestc:6204): one
machine. A model or a rule is judged on machines it never saw — trained on one bench, tested on another —
and the first figure is the false-alarm rate on healthy recordings. Printed, per machine M:

1. **sim-to-real** — the classifier ensemble trained on the rig design only, tested on M's recordings;
2. **leave one machine out** — trained on the rig design plus every *other* machine, tested on M: the
   classifier alone, and the fused verdict of each recording (`monitor.analysis.fusion`, that fold's classifier)
   with the envelope alone, envelope + classifier, and all parts: per class, and the false alarms
   (a fault or ``unknown`` on a healthy recording) and missed faults;
3. **rig trials** (unless ``--no-trials``) — the 8 DOE trials of PAPER.md Table 4 simulated (2 s,
   25.6 kHz, sensor path, channel 0), diagnosed with each set of parts, the classifier trained on the rig
   design plus all DATA.

Labels are used only to score. Nothing is tuned per file or per machine. Progress goes to stderr.
"""
from __future__ import annotations

import argparse
import sys
import time

from monitor.cli._output import print_json, table
from monitor.cli.train import add_data_arguments

ABLATION = {
    "envelope": ("envelope",),
    "+classifier": ("envelope", "classifier"),
    "all": ("envelope", "rsm", "classifier"),
}
LABELS = ["healthy", "outer_race", "inner_race", "ball"]


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("evaluate", help="evaluate the classifiers and the fused verdict by machine "
                                        "(sim-to-real, leave one machine out)")
    p.add_argument("data_dirs", nargs="+", metavar="DATA",
                   help="one machine's folder with manifest.csv, DIR or DIR:BEARING (e.g. ../shared/data/uestc:6204)")
    add_data_arguments(p)
    p.add_argument("--no-trials", action="store_true", help="skip the rig trials")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def progress(msg: str) -> None:
    print(f"[evaluate] {msg}", file=sys.stderr, flush=True)


def confusion_text(conf: list[list[int]], labels: list[str]) -> str:
    short = {"healthy": "healthy", "outer_race": "outer", "inner_race": "inner", "ball": "ball",
             "cage": "cage", "unknown": "unknown"}
    return table([[f"true {short[lab]}"] + row for lab, row in zip(labels, conf)],
                 ["", *[short[lab] for lab in labels]])


def verdict_summary(per: dict) -> dict:
    """Figures of a set of per-recording verdicts {name: {"true", "fault"}}: right, per class, false
    alarms (a fault or unknown on a healthy recording), missed faults (healthy on a faulty one)."""
    from models.training import confusion_matrix, macro_f1

    cols = LABELS + ["cage", "unknown"]
    y_true = [v["true"] for v in per.values()]
    y_pred = [v["fault"] for v in per.values()]
    healthy = [p for t, p in zip(y_true, y_pred) if t == "healthy"]
    faulty = [p for t, p in zip(y_true, y_pred) if t != "healthy"]
    return {
        "n": len(per), "correct": int(sum(t == p for t, p in zip(y_true, y_pred))),
        "per_class": {lab: f"{sum(t == p == lab for t, p in zip(y_true, y_pred))}/{y_true.count(lab)}"
                      for lab in LABELS if lab in y_true},
        "healthy_n": len(healthy), "false_alarms": int(sum(p != "healthy" for p in healthy)),
        "false_alarm_rate": (sum(p != "healthy" for p in healthy) / len(healthy)) if healthy else None,
        "missed": int(sum(p == "healthy" for p in faulty)), "faulty_n": len(faulty),
        "macro_f1": macro_f1(y_true, y_pred), "labels": cols,
        "confusion": confusion_matrix(y_true, y_pred, cols).tolist()[: len(LABELS)],
        "per_recording": per,
    }


def run(args: argparse.Namespace) -> int:
    from models.training import concat, dataset_from_recordings, evaluate, recording_verdicts
    from monitor.analysis.fusion import ClassifierAssessor, fused_diagnosis
    from monitor.cli.train import build_datasets, data_spec, load_manifest, make_model
    from simulator import InputError

    t_start = time.perf_counter()
    factory = make_model(args)
    if args.rig <= 0:
        raise InputError("evaluate needs rig data: --rig N > 0")
    machines = {}
    for spec in args.data_dirs:
        root, bearing = data_spec(spec, args.bearing)
        name = root.name or str(root)
        if name in machines:
            raise InputError(f"machine {name!r} given twice")
        recs = load_manifest(root, bearing, prog=progress)
        machines[name] = {"bearing": bearing, "recs": recs,
                          "test": dataset_from_recordings(recs, window_s=args.window_s, hop_s=None),
                          "train": dataset_from_recordings(recs, window_s=args.window_s, hop_s=args.hop_s)}
    rig, _ = build_datasets(argparse.Namespace(**{**vars(args), "data": []}), prog=progress)
    out: dict = {"data_dirs": list(args.data_dirs), "machines": {k: {"bearing": v["bearing"], "recordings": len(v["recs"])} for k, v in machines.items()},
                 "features": args.features, "kinds": args.kinds, "rig": {"cases": args.rig, "seed": args.seed},
                 "acknowledgement": "Case Western Reserve University Bearing Data Center; UESTC bearing "
                                    "dataset (C. Liu et al., IEEE Sensors J., doi:10.1109/JSEN.2025.3635217)"}

    progress("sim-to-real: fitting on the rig design only")
    m_rig = factory().fit(rig.X, rig.y, rig.groups)
    out["sim_to_real"] = {k: evaluate(m_rig, v["test"])["recordings"] for k, v in machines.items()}

    out["leave_one_machine_out"] = {}
    for held, mach in machines.items():
        t0 = time.perf_counter()
        others = [v["train"] for k, v in machines.items() if k != held]
        train = concat([rig, *others])
        trained_on = ["rig", *[k for k in machines if k != held]]
        progress(f"leave out {held}: fitting on {' + '.join(trained_on)}")
        m = factory().fit(train.X, train.y, train.groups)
        test = mach["test"]
        clf = evaluate(m, test)["recordings"]
        ca = ClassifierAssessor(m, {"sha256": f"without-{held}"}, window_s=args.window_s)
        fused: dict[str, dict] = {k: {} for k in ABLATION}
        for rec in mach["recs"]:
            for key, parts in ABLATION.items():
                d = fused_diagnosis(rec.x, rec.fs, rec.geometry, rec.shaft_hz, parts=parts, classifier=ca,
                                    provenance={"source": rec.name})
                fused[key][rec.name] = {"true": rec.label, "fault": d.fault, "confidence": round(d.confidence, 3),
                                        "reason": d.reason,
                                        "novelty": (d.provenance.get("assessor_notes", {}).get("classifier") or {})
                                        .get("novelty")}
            progress(f"  {rec.name}: {rec.label} -> {fused['all'][rec.name]['fault']}")
        clf_per = {r: {"true": v["true"], "fault": v["predicted"]} for r, v in clf["per_recording"].items()}
        out["leave_one_machine_out"][held] = {
            "trained_on": trained_on, "classifier": verdict_summary(clf_per),
            "fused": {k: verdict_summary(v) for k, v in fused.items()},
            "seconds": round(time.perf_counter() - t0, 1)}
    if not args.no_trials:
        out["rig_trials"] = _trials(args, factory, rig, concat([v["train"] for v in machines.values()]))
    out["seconds"] = round(time.perf_counter() - t_start, 1)
    if args.json:
        print_json(out)
        return 0
    _print_text(out)
    return 0


def _trials(args, factory, rig, train_windows) -> dict:
    from models.training import concat
    from simulator.params import RigParameters
    from simulator.rig import simulate
    from simulator.trials import TRIALS

    progress("rig trials: fitting on the rig design + all DATA files")
    train = concat([rig, train_windows])
    m = factory().fit(train.X, train.y, train.groups)
    params = RigParameters()
    rows = {}
    from monitor.analysis.fusion import ClassifierAssessor, fused_diagnosis

    ca = ClassifierAssessor(m, {"sha256": "rig+data"}, window_s=args.window_s)
    from monitor.analysis.diagnosis import DiagnosisConfig

    exact = DiagnosisConfig(speed_tolerance=0.02)  # the rig runs at its set speed: known, as a tacho knows it
    for n, trial in TRIALS.items():
        sim = simulate(params, trial.defects, rpm=trial.rpm, duration_s=2.0, fs=25_600.0, sensor=True)
        x = sim.accel_ms2[:, 0]
        row = {"trial": n, "rpm": trial.rpm, "true": trial.expected_fault}
        for key, parts in ABLATION.items():
            d = fused_diagnosis(x, sim.fs, params.bearing, trial.rpm / 60.0, parts=parts, classifier=ca,
                                provenance={"source": f"trial {n}"}, config=exact)
            row[key] = d.fault
            row[key + "_confidence"] = round(d.confidence, 3)
        rows[str(n)] = row
        progress(f"trial {n}: {trial.expected_fault} → {row['all']}")
    summary = {key: {"correct_5_8": sum(rows[str(n)][key] == rows[str(n)]["true"] for n in (5, 6, 7, 8)),
                     "correct_1_4": sum(rows[str(n)][key] == rows[str(n)]["true"] for n in (1, 2, 3, 4))}
               for key in ABLATION}
    return {"per_trial": rows, "summary": summary}


def _print_text(out: dict) -> None:
    print("1. sim-to-real: the classifier trained on the rig only")
    rows = [(k, f"{v['accuracy']:.2f}", f"{v['macro_f1']:.3f}") for k, v in out["sim_to_real"].items()]
    print("  " + table(rows, ["machine", "accuracy by recording", "macro-F1"]).replace("\n", "\n  "))
    print("\n2. leave one machine out: trained on the rig + the other machines, tested on this one")
    for held, res in out["leave_one_machine_out"].items():
        print(f"\n  {held} (trained on {' + '.join(res['trained_on'])}):")
        rows = []
        for name, v in [("classifier alone", res["classifier"])] + [(f"fused: {k}", v) for k, v in res["fused"].items()]:
            fa = f"{v['false_alarms']}/{v['healthy_n']}" if v["healthy_n"] else "-"
            rows.append((name, fa, f"{v['correct']}/{v['n']}", ", ".join(f"{c} {r}" for c, r in v["per_class"].items()),
                         f"{v['missed']}/{v['faulty_n']}", f"{v['macro_f1']:.3f}"))
        print("  " + table(rows, ["verdict", "false alarms", "right", "per class", "missed", "macro-F1"])
              .replace("\n", "\n  "))
        per = res["fused"]["all"]["per_recording"]
        rows = [(r, v["true"], res["classifier"]["per_recording"][r]["fault"],
                 res["fused"]["envelope"]["per_recording"][r]["fault"], v["fault"], f"{v['confidence']:.2f}")
                for r, v in per.items()]
        print("  " + table(rows, ["recording", "true", "classifier", "envelope", "fused", "conf"]).replace("\n", "\n  "))
    if out.get("rig_trials"):
        tr = out["rig_trials"]
        print("\n3. rig trials (PAPER.md Table 4; 2 s at 25.6 kHz, sensor path, channel 0)")
        rows = [[n, v["rpm"], v["true"]] + [v[k] for k in ABLATION] for n, v in tr["per_trial"].items()]
        print("  " + table(rows, ["trial", "rpm", "true", *ABLATION]).replace("\n", "\n  "))
    print(f"\n({out['seconds']:.0f} s; data: {out['acknowledgement']})")
