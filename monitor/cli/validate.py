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
import sys

from monitor.cli._output import print_json, table

def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("validate", help="diagnose every file of DATA_DIR/manifest.csv and score the verdicts")
    p.add_argument("data_dir", metavar="DATA_DIR", help="folder with manifest.csv (e.g. ../shared/data/cwru)")
    p.add_argument("--bearing", default="6205", help="bearing of the recordings (default 6205, CWRU drive end)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def required(label: str, fault_size_in: str) -> bool:
    """Whether the issue's bar requires this file to be right."""
    if label == "ball":
        return False
    if label == "outer_race" and fault_size_in.strip() in ("0.014", ".014"):
        return False
    return True


def run(args: argparse.Namespace) -> int:
    from monitor.diagnosis import diagnose_signal
    from monitor.readers import read_manifest, read_recording
    from simulator import lookup_bearing

    geometry = lookup_bearing(args.bearing)
    entries = read_manifest(args.data_dir)
    results = []
    for i, e in enumerate(entries, 1):
        label = e.label
        print(f"[validate] {i}/{len(entries)} {e.path.name}", file=sys.stderr, flush=True)
        rec = read_recording(e.path, e.channel, e.fs)
        d = diagnose_signal(rec.samples, rec.fs, geometry, e.rpm / 60.0,
                            provenance={"source": rec.source, "channel": rec.channel})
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
