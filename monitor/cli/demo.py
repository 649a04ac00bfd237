"""`bearing-monitor demo`: diagnose the bundled sample recordings and print the verdicts (`make run`).

Until the streaming daemon exists this is the embedded default: real CWRU excerpts shipped in
`monitor/samples/` (Case Western Reserve University Bearing Data Center), each diagnosed with its bearing
and speed from the sample's own metadata; the label is printed beside the verdict, never used by it.
"""
from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="diagnose the bundled sample recordings (CWRU excerpts)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--verbose", "-v", action="store_true", help="print the evidence of each verdict")
    p.set_defaults(func=run)


def sample_paths() -> list:
    """The bundled sample files, sorted by name."""
    from importlib import resources

    root = resources.files("monitor.samples")
    return sorted((p for p in root.iterdir() if p.name.endswith(".npz")), key=lambda p: p.name)


def run(args: argparse.Namespace) -> int:
    from monitor.analysis.diagnosis import diagnose_signal
    from monitor.cli._output import print_json, table
    from monitor.cli.diagnose import summary
    from monitor.io.readers import read_recording
    from simulator import lookup_bearing

    rows, out = [], []
    for path in sample_paths():
        rec = read_recording(path)
        bearing = lookup_bearing(str(rec.metadata.get("bearing", "6205")))
        d = diagnose_signal(rec.samples, rec.fs, bearing, rec.rpm / 60.0,
                            provenance={"source": path.name, "channel": rec.channel})
        label = str(rec.metadata.get("label", "?"))
        top = d.evidence[0] if d.evidence else None
        rows.append((path.name, f"{rec.fs / 1e3:g} kHz", f"{rec.samples.size / rec.fs:g} s", label, d.fault,
                     f"{d.confidence:.2f}", d.severity, f"{top.name} {top.snr_db:.1f} dB" if top else "-"))
        out.append({"sample": path.name, "label": label, **d.model_dump(mode="json")})
        if args.verbose and not args.json:
            print(summary(d, f"{path.name} ({rec.metadata.get('source_file', '')}, label {label})") + "\n")
    if args.json:
        print_json({"samples": out})
        return 0
    print("Bundled CWRU excerpts (Case Western Reserve University Bearing Data Center), bearing 6205:\n")
    print(table(rows, ["sample", "fs", "length", "label", "verdict", "confidence", "severity", "deciding line"]))
    print("\nlabels are shown for comparison only; `bearing-monitor diagnose FILE` analyses your own recordings")
    return 0
