"""`bearing-monitor validate DATA_DIR`: diagnose every recording of a manifest and check the real-data bar.

DATA_DIR/manifest.csv has the columns ``file, channel_var, fs_hz, rpm, label`` (+ optional
``fault_size_in``). Each file is diagnosed with the 6205 drive-end bearing and the manifest's speed; the
label is used only to score the verdict afterwards. Nothing is tuned per file.

The bar (issue 2): every file must be right except the ball-fault files and the 0.014 in outer-race
files, which are hard for envelope methods (Smith & Randall, MSSP 64–65 (2015) 100) and are reported
without being required. The exit status is 1 if a required file is wrong.
"""
from __future__ import annotations

import argparse
import math
import sys

from monitor.cli._output import print_json, table

def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("validate", help="diagnose every file of DATA_DIR/manifest.csv (or a synthetic set) "
                                        "and score the verdicts")
    p.add_argument("data_dir", metavar="DATA_DIR", nargs="?", default=None,
                   help="folder with manifest.csv (e.g. ../shared/data/cwru)")
    p.add_argument("--bearing", default="6205", help="bearing of the recordings (default 6205, CWRU drive end)")
    p.add_argument("--fused", action="store_true",
                   help="the fused verdict of `diagnose` (envelope + RSM + the shipped classifier; the shipped "
                        "classifier has seen the CWRU and UESTC files) instead of the envelope alone")
    p.add_argument("--synthetic", type=int, default=None, metavar="N",
                   help="instead of DATA_DIR: N phenomenological records (simulator.signals; healthy, outer, "
                        "inner, ball in turn, SNR -20..0 dB, nominal speed up to 5 %% off, knocks)")
    p.add_argument("--seed", type=int, default=1000, help="first seed of the synthetic set (default 1000)")
    p.add_argument("--window", type=float, default=None, metavar="SECONDS",
                   help="cut every file into consecutive windows of SECONDS (as the daemon analyses a stream: "
                        "1 s by default there) and score each; counts the false alarms on healthy windows "
                        "first. Exit 0 whatever the score (the required-file bar is for whole files)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def verdict(args: argparse.Namespace):
    """The verdict scored: `diagnose`'s fused one with ``--fused``, else the envelope's alone."""
    from monitor.analysis.diagnosis import diagnose_signal
    from monitor.analysis.pipeline import analyse_window

    return analyse_window if args.fused else diagnose_signal


def run_synthetic(args: argparse.Namespace) -> int:
    """Score the verdict on a synthetic set: per class, false alarms, and by SNR (simulator.signals)."""
    from simulator import InputError
    from simulator.signals import FAULTS, synthetic_case

    if args.synthetic < 1:
        raise InputError("--synthetic needs N >= 1")
    rows = []
    for i in range(args.synthetic):
        r = synthetic_case(args.seed + i, label=FAULTS[i % len(FAULTS)])
        print(f"[validate] synthetic {i + 1}/{args.synthetic} {r.label} {r.geometry.name} {r.fs:g} Hz",
              file=sys.stderr, flush=True)
        d = verdict(args)(r.x, r.fs, r.geometry, r.nominal_hz)
        rows.append({"seed": args.seed + i, "label": r.label, "verdict": d.fault, "confidence": round(d.confidence, 3),
                     "snr_db": None if r.label == "healthy" else round(r.snr_db, 1), "bearing": r.geometry.name,
                     "fs_hz": r.fs, "speed_error": round(r.details["speed_error"], 4), "knocks": r.details["knocks"],
                     "correct": d.fault == r.label})
    faulty = [r for r in rows if r["label"] != "healthy"]
    healthy = [r for r in rows if r["label"] == "healthy"]
    bins = [(-20.0, -15.0), (-15.0, -10.0), (-10.0, -5.0), (-5.0, 0.01)]
    summary = {
        "records": len(rows), "correct": sum(r["correct"] for r in rows),
        "false_alarms": sum(r["verdict"] != "healthy" for r in healthy), "healthy": len(healthy),
        "wrong_fault": sum(r["verdict"] not in ("healthy", r["label"]) for r in faulty),
        "per_class": {lab: f"{sum(r['correct'] for r in rows if r['label'] == lab)}/"
                           f"{sum(r['label'] == lab for r in rows)}" for lab in FAULTS},
        "faults_by_snr_db": {f"{lo:g}..{min(hi, 0):g}": f"{sum(r['correct'] for r in faulty if lo <= r['snr_db'] < hi)}/"
                                                        f"{sum(lo <= r['snr_db'] < hi for r in faulty)}" for lo, hi in bins},
        "verdict": "fused" if args.fused else "envelope",
    }
    if args.json:
        print_json({**summary, "results": rows})
        return 0
    print(table([(r["seed"], r["label"], r["verdict"], f"{r['confidence']:.2f}",
                  "" if r["snr_db"] is None else f"{r['snr_db']:.1f}", r["bearing"], f"{r['fs_hz']:g}",
                  "ok" if r["correct"] else "WRONG") for r in rows],
                ["seed", "label", "verdict", "conf", "SNR dB", "bearing", "fs", "result"]))
    print(f"\n{summary['correct']}/{summary['records']} right ({summary['verdict']}); false alarms "
          f"{summary['false_alarms']}/{summary['healthy']}; a wrong fault named {summary['wrong_fault']}/{len(faulty)}")
    print("per class: " + ", ".join(f"{k} {v}" for k, v in summary["per_class"].items()))
    print("faults by SNR (dB): " + ", ".join(f"{k}: {v}" for k, v in summary["faults_by_snr_db"].items()))
    return 0


def run_windows(args: argparse.Namespace, entries, geometry) -> int:
    """Score the verdict on consecutive windows of every file (``--window``): healthy windows first."""
    from monitor.io.readers import read_recording
    from simulator import InputError

    if not (math.isfinite(args.window) and args.window > 0):
        raise InputError(f"--window must be a positive number of seconds, got {args.window!r}")
    rows, alarms = [], []
    for i, e in enumerate(entries, 1):
        rec = read_recording(e.path, e.channel, e.fs)
        n = int(round(args.window * rec.fs))
        if n < 32 or n > rec.samples.size:
            raise InputError(f"{e.path.name}: a {args.window:g} s window is {n} samples; the file has "
                             f"{rec.samples.size}")
        count = {"right": 0, "healthy": 0, "unknown": 0, "wrong": 0}
        for k in range(rec.samples.size // n):
            print(f"[validate] {i}/{len(entries)} {e.path.name} window {k + 1}/{rec.samples.size // n}",
                  file=sys.stderr, flush=True)
            x = rec.samples[k * n:(k + 1) * n]
            d = verdict(args)(x, rec.fs, geometry, e.rpm / 60.0)
            kind = ("right" if d.fault == e.label else d.fault if d.fault in ("healthy", "unknown") else "wrong")
            count[kind] += 1
            if e.label == "healthy" and d.fault != "healthy":
                alarms.append({"file": e.path.name, "window": k, "start_s": round(k * n / rec.fs, 3),
                               "verdict": d.fault, "reason": d.reason})
        rows.append({"file": e.path.name, "label": e.label, "windows": sum(count.values()), **count})
    healthy = [r for r in rows if r["label"] == "healthy"]
    faulty = [r for r in rows if r["label"] != "healthy"]
    summary = {
        "window_s": args.window, "verdict": "fused" if args.fused else "envelope",
        "healthy_windows": sum(r["windows"] for r in healthy), "false_alarms": len(alarms),
        "fault_windows": sum(r["windows"] for r in faulty), "fault_windows_right": sum(r["right"] for r in faulty),
        "fault_windows_wrong_fault": sum(r["wrong"] for r in faulty),
    }
    if args.json:
        print_json({**summary, "files": rows, "false_alarm_windows": alarms})
        return 0
    print(table([(r["file"], r["label"], r["windows"], r["right"], r["healthy"], r["unknown"], r["wrong"])
                 for r in rows], ["file", "label", "windows", "right", "healthy", "unknown", "wrong fault"]))
    print(f"\n{args.window:g} s windows ({summary['verdict']}): false alarms {summary['false_alarms']}/"
          f"{summary['healthy_windows']} healthy windows; faults right {summary['fault_windows_right']}/"
          f"{summary['fault_windows']}, a wrong fault named {summary['fault_windows_wrong_fault']}")
    for a in alarms:
        print(f"  false alarm: {a['file']} at {a['start_s']:g} s: {a['verdict']}: {a['reason']}")
    return 0


def required(label: str, fault_size_in: str) -> bool:
    """Whether the issue's bar requires this file to be right."""
    if label == "ball":
        return False
    if label == "outer_race" and fault_size_in.strip() in ("0.014", ".014"):
        return False
    return True


def run(args: argparse.Namespace) -> int:
    from monitor.io.readers import read_manifest, read_recording
    from simulator import InputError, lookup_bearing

    if args.synthetic is not None:
        return run_synthetic(args)
    if args.data_dir is None:
        raise InputError("give DATA_DIR (a folder with manifest.csv) or --synthetic N")
    geometry = lookup_bearing(args.bearing)
    entries = read_manifest(args.data_dir)
    if args.window is not None:
        return run_windows(args, entries, geometry)
    results = []
    for i, e in enumerate(entries, 1):
        label = e.label
        print(f"[validate] {i}/{len(entries)} {e.path.name}", file=sys.stderr, flush=True)
        rec = read_recording(e.path, e.channel, e.fs)
        prov = {"source": rec.source, "channel": rec.channel}
        d = verdict(args)(rec.samples, rec.fs, geometry, e.rpm / 60.0, provenance=prov)
        top = d.evidence[0] if d.evidence else None
        results.append({
            "file": e.path.name, "label": label, "verdict": d.fault, "confidence": round(d.confidence, 3),
            "deciding_line": f"{top.name} {top.found_hz:.1f} Hz {top.snr_db:.1f} dB" if top else
            "none above the floor" + (f" (strongest {d.provenance['strongest_line']})"
                                      if "strongest_line" in d.provenance else ""),
            "correct": d.fault == label, "required": required(label, e.row.get("fault_size_in", "")),
        })
    n_ok = sum(r["correct"] for r in results)
    req = [r for r in results if r["required"]]
    req_ok = sum(r["correct"] for r in req)
    passed = req_ok == len(req)
    summary = {"files": len(results), "correct": n_ok, "accuracy": n_ok / len(results) if results else 0.0,
               "required": len(req), "required_correct": req_ok, "bar_passed": passed}
    if args.json:
        print_json({**summary, "results": results})
    else:
        print(table([(r["file"], r["label"], r["verdict"], f"{r['confidence']:.2f}", r["deciding_line"],
                      ("ok" if r["correct"] else "WRONG") + ("" if r["required"] else " (not required)"))
                     for r in results], ["file", "label", "verdict", "conf", "deciding line", "result"]))
        print(f"\naccuracy {n_ok}/{len(results)} = {summary['accuracy']:.1%}; required {req_ok}/{len(req)}: "
              + ("bar passed" if passed else "BAR FAILED"))
    return 0 if passed else 1
