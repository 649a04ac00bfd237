"""`bearing-monitor diagnose`: which part of the bearing is faulty in a recording, how sure, and why.

Exit status: 0 when the file was read and a verdict printed — ``healthy``, a fault, or ``unknown`` with its
reason (a flat or clipped sensor, parts that disagree, a speed the lines cannot settle); 2 for bad input
(a file that cannot be read, a missing or wrong argument), with a one-line error on stderr.
"""
from __future__ import annotations

import argparse

from monitor.cli._output import print_json, table


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("diagnose", help="diagnose a recording (.wav .csv .npy .npz .mat .mcap)")
    p.add_argument("path", metavar="PATH", help="recording file")
    p.add_argument("--fs", type=float, default=None, help="sample rate in Hz (for files that do not carry it)")
    speed = p.add_mutually_exclusive_group()
    speed.add_argument("--rpm", type=float, default=None, help="shaft speed in rev/min (default: from the file)")
    speed.add_argument("--shaft-hz", type=float, default=None, help="shaft speed in Hz")
    p.add_argument("--bearing", default=None, help="catalogue name, e.g. 6205 or 'SKF 6205-2RS JEM'")
    p.add_argument("--geometry", default=None, help="balls=9,ball_mm=7.94,pitch_mm=39.04,angle_deg=0")
    p.add_argument("--channel", default=None, help="channel name or 0-based index (default: the first)")
    p.add_argument("--tacho", default=None, metavar="CHANNEL",
                   help="tachometer channel of the same file (name or index): the speed profile; a varying "
                        "speed is then analysed in the order domain (monitor.analysis.order_diagnosis)")
    p.add_argument("--ppr", type=int, default=1, help="tacho pulses per revolution (default 1)")
    p.add_argument("--band-scan", action="store_true",
                   help="also show where each defect family is strongest: its evidence in every band of a "
                        "fixed tree against decoy families (monitor.analysis.bandscan; constant speed only)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from monitor.analysis.order_diagnosis import diagnose_auto
    from monitor.analysis.pipeline import analyse_window
    from monitor.cli.freqs import resolve_geometry, shaft_hz_from
    from monitor.io.readers import read_recording
    from simulator import InputError

    rec = read_recording(args.path, args.channel, args.fs)
    # A recording of `bearing-monitor run` names its bearing in its metadata: no flag needed.
    named = rec.metadata.get("bearing") if not (args.bearing or args.geometry) else None
    geometry = resolve_geometry(args.bearing, args.geometry) if named is None else (
        resolve_geometry(None, named) if "=" in named else resolve_geometry(named, None))
    tacho = read_recording(args.path, args.tacho, args.fs) if args.tacho is not None else None
    rpm, shaft_hz = args.rpm, args.shaft_hz
    units = rec.metadata.get("units", "m/s^2")
    if rpm is None and shaft_hz is None:
        if rec.rpm is None and tacho is None:
            raise InputError(f"{args.path}: the file does not give the shaft speed; give --rpm or --shaft-hz")
        rpm = rec.rpm
    # Constant speed: exactly diagnose_signal; a speed that varies (tacho, or a confident tacholess
    # ridge) is analysed in the order domain (docs/variable_speed.md).
    d = diagnose_auto(rec.samples, rec.fs, geometry,
                      shaft_hz_from(rpm, shaft_hz) if (rpm, shaft_hz) != (None, None) else None,
                      tacho=None if tacho is None else tacho.samples, tacho_fs=None if tacho is None else tacho.fs,
                      pulses_per_rev=args.ppr, provenance={"source": rec.source, "channel": rec.channel},
                      constant_path=lambda *a, **kw: analyse_window(*a, units=units, **kw))
    scan = None
    if args.band_scan:
        from monitor.analysis.bandscan import band_scan

        if d.fault == "unknown" and d.shaft_hz is None:
            raise InputError(f"--band-scan: {args.path} [{rec.channel}]: {d.reason}")
        if "order_domain" in d.provenance:
            raise InputError("--band-scan needs a constant speed; this record was analysed in the order domain")
        scan = band_scan(rec.samples, rec.fs, geometry, d.shaft_hz_given)
    if args.json:
        print_json({**d.model_dump(mode="json"), **({"band_scan": scan.to_json()} if scan else {})})
        return 0
    print(summary(d, f"{rec.source} [{rec.channel}], {rec.fs:g} Hz, {rec.samples.size / rec.fs:.3g} s, {geometry.name}"))
    if scan is not None:
        print("\n" + scan_text(scan))
    return 0


def scan_text(scan) -> str:
    """The band scan for people: each family's best band against the decoys' best."""
    rows = [(b.family, f"{b.band_hz[0]:.0f}-{b.band_hz[1]:.0f}", f"{b.evidence_db:.1f}", f"{b.fundamental_snr_db:.1f}",
             f"{b.null_db:.1f}", f"{b.strongest_in}/{len(scan.bands_hz)}")
            for b in scan.best]
    return (f"band scan ({len(scan.bands_hz)} bands of the kurtogram's tree; {len(scan.decoy_orders)} decoy families):\n"
            + table(rows, ["family", "best band Hz", "evidence dB", "fundamental dB", "decoys reach dB",
                           "strongest in"]))


def summary(d, header: str) -> str:
    """Short text for people: verdict, speed and how it was found, band, the evidence table."""
    if d.shaft_hz is None:  # a sensor problem: nothing was analysed
        return "\n".join([header, f"verdict: {d.fault}", d.reason])
    speed = (d.provenance.get("speed") or {}).get("source", "")
    lines = [header, f"verdict: {d.fault} (confidence {d.confidence:.2f}, severity {d.severity})",
             f"shaft {d.shaft_hz:.4g} Hz (given {d.shaft_hz_given:.4g} Hz{'; ' + speed if speed else ''})",
             f"demodulated {d.band_hz[0]:.0f}-{d.band_hz[1]:.0f} Hz", d.reason]
    parts = (d.provenance.get("fusion") or {}).get("part_probabilities") or {}
    if parts:
        said = []
        for name, p in parts.items():
            top = max(p, key=p.get)
            extra = ""
            chi2 = (d.provenance.get("assessor_notes", {}).get(name) or {}).get("chi2")
            if name == "rsm" and chi2:
                runner = min((h for h in chi2 if h != top), key=chi2.get, default=None)
                extra = f", chi2 {chi2[top]:.3g} vs {runner} {chi2[runner]:.3g}" if runner else ""
            said.append(f"{name} {top} {p[top]:.2f}{extra}")
        lines.append("parts: " + "; ".join(said))
    if d.evidence:
        rows = [(e.name, round(e.expected_hz, 2), round(e.found_hz, 2), f"{e.snr_db:.1f}", f"{e.amplitude:.3g}")
                for e in d.evidence[:10]]
        lines += ["", table(rows, ["line", "expected Hz", "found Hz", "SNR dB", "amplitude"])]
    return "\n".join(lines)
