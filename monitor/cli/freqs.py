"""`bearing-monitor freqs`: characteristic defect frequencies of a bearing at a shaft speed."""
from __future__ import annotations

import argparse

from monitor.cli._output import print_json, table


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("freqs", help="defect frequencies (FTF, BPFO, BPFI, BSF, VC) of a bearing")
    p.add_argument("--bearing", default=None, help="catalogue name, e.g. 6205, 'SKF 6205-2RS JEM', kankar2011")
    p.add_argument("--geometry", default=None, help="balls=9,ball_mm=7.94,pitch_mm=39.04,angle_deg=0")
    speed = p.add_mutually_exclusive_group(required=True)
    speed.add_argument("--rpm", type=float, help="shaft speed in rev/min")
    speed.add_argument("--shaft-hz", type=float, help="shaft speed in Hz")
    p.add_argument(
        "--bsf-convention", choices=["standard", "kankar2011"], default="standard",
        help="'kankar2011' reproduces the paper's printed BSF = D/(2d)·fr (an erratum; see PAPER.md §2)",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object (frequencies in Hz)")
    p.set_defaults(func=run)


def resolve_geometry(bearing: str | None, geometry: str | None):
    """The bearing from ``--bearing NAME`` or ``--geometry G`` (exactly one of them)."""
    from simulator import InputError, lookup_bearing, parse_geometry

    if bearing and geometry:
        raise InputError("give --bearing or --geometry, not both")
    if geometry:
        return parse_geometry(geometry)
    if bearing:
        return lookup_bearing(bearing)
    raise InputError("give the bearing: --bearing NAME or --geometry balls=..,ball_mm=..,pitch_mm=..")


def shaft_hz_from(rpm: float | None, shaft_hz: float | None) -> float:
    """Shaft frequency in Hz from ``--rpm`` or ``--shaft-hz``, validated."""
    import math

    from simulator import InputError

    value = shaft_hz if shaft_hz is not None else (rpm / 60.0 if rpm is not None else None)
    if value is None or not math.isfinite(value) or value <= 0:
        raise InputError(f"shaft speed must be positive: got {'--rpm ' + repr(rpm) if rpm is not None else '--shaft-hz ' + repr(shaft_hz)}")
    return value


def run(args: argparse.Namespace) -> int:
    from simulator import defect_frequencies

    geometry = resolve_geometry(args.bearing, args.geometry)
    f = defect_frequencies(geometry, shaft_hz_from(args.rpm, args.shaft_hz), bsf_convention=args.bsf_convention)
    if args.json:
        print_json({
            "bearing": geometry.name, "shaft_hz": f.shaft_hz, "ftf": f.ftf, "bpfo": f.bpfo,
            "bpfi": f.bpfi, "bsf": f.bsf, "two_bsf": f.two_bsf, "vc": f.vc,
            "bsf_convention": f.bsf_convention,
        })
        return 0
    print(geometry.describe())
    print(f"shaft {f.shaft_hz:.4g} Hz ({f.shaft_hz * 60:.6g} rpm), BSF convention: {f.bsf_convention}\n")
    rows = [(name, getattr(f, key), getattr(f, key) / f.shaft_hz, what) for name, key, what in [
        ("FTF", "ftf", "cage"),
        ("BPFO", "bpfo", "outer-race defect"),
        ("BPFI", "bpfi", "inner-race defect"),
        ("BSF", "bsf", "ball spin"),
        ("2xBSF", "two_bsf", "ball defect"),
        ("VC", "vc", "varying compliance"),
    ]]
    print(table(rows, ["line", "Hz", "order", "meaning"]))
    return 0
