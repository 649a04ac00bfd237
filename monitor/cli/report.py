"""`bearing-monitor report INPUT -o report.html`: a self-contained HTML report of a recording or a file."""
from __future__ import annotations

import argparse
import sys


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="self-contained HTML report (verdict, envelope spectrum, kurtogram, trends)")
    p.add_argument("input", help="a recording (.mcap or a directory of segments) or any file `diagnose` reads")
    p.add_argument("-o", "--output", required=True, help="HTML file to write")
    p.add_argument("--bearing", help="catalogue name (a recording says it in its metadata)")
    p.add_argument("--geometry", help="balls=9,ball_mm=7.94,pitch_mm=39.04,angle_deg=0")
    speed = p.add_mutually_exclusive_group()
    speed.add_argument("--rpm", type=float)
    speed.add_argument("--shaft-hz", type=float)
    p.add_argument("--fs", type=float, help="sample rate in Hz when the file does not say")
    p.add_argument("--channel", action="append", default=None, help="channel(s) to report (repeatable); default the first")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from monitor.cli.freqs import resolve_geometry, shaft_hz_from
    from monitor.report.report import file_section, write_report

    src = Path(args.input)
    if src.suffix == ".mcap" or src.is_dir():
        from monitor.report.report_recording import recording_sections

        sections, subtitle = recording_sections(src, progress=lambda m: print(m, file=sys.stderr, flush=True))
    else:
        geometry = resolve_geometry(args.bearing, args.geometry)
        shaft = shaft_hz_from(args.rpm, args.shaft_hz) if (args.rpm is not None or args.shaft_hz is not None) else None
        sections = [file_section(src, geometry=geometry, shaft_hz=shaft, fs=args.fs, channel=ch)
                    for ch in (args.channel or [None])]
        subtitle = str(src)
    out = write_report(args.output, sections, title=f"bearing-monitor report: {src.name}", subtitle=subtitle)
    verdicts = ", ".join(f"{s.title}: {s.diagnosis.fault} ({100 * s.diagnosis.confidence:.0f} %)" for s in sections)
    print(f"wrote {out} ({out.stat().st_size / 1e3:.0f} kB): {verdicts}")
    return 0
