"""`bearing-monitor simulate`: run the virtual rig and write a recording (.wav, .npz; .mcap once registered).

Channel 0 is the load-direction axis x (the paper's "vertical", where W acts), channel 1 the other axis;
samples are accelerations in m/s² (float32 WAV; float64 in .npz, plus displacements and the metadata).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Callable

# Writers by file extension: ``writer(path, simulation) -> None``. Another module (MCAP recording)
# adds ``WRITERS[".mcap"] = ...``; `run` looks the extension up here and nowhere else.
WRITERS: dict[str, Callable] = {}


def register_writer(*extensions: str):
    def deco(fn):
        for ext in extensions:
            WRITERS[ext.lower()] = fn
        return fn
    return deco


@register_writer(".wav")
def write_wav(path: Path, sim) -> None:
    """2-channel float32 WAV in m/s² at the simulation's rate (integer Hz, as WAV headers require)."""
    import numpy as np
    from scipy.io import wavfile

    from simulator import InputError

    if abs(sim.fs - round(sim.fs)) > 1e-9:
        raise InputError(f"WAV needs an integer sample rate, got {sim.fs:g} Hz: use .npz")
    wavfile.write(path, int(round(sim.fs)), sim.accel_ms2.astype(np.float32))


@register_writer(".npz")
def write_npz(path: Path, sim) -> None:
    """accel_x, accel_y (m/s²) first (the channels readers list), then the rotor's displacements and
    accelerations, cage/shaft angles, and scalars/JSON strings: fs, rpm, rpm_end, bearing, parameters."""
    import numpy as np

    meta = sim.metadata()
    np.savez_compressed(
        path,
        accel_x=sim.accel_ms2[:, 0], accel_y=sim.accel_ms2[:, 1],
        rotor_accel_x=sim.rotor_accel_ms2[:, 0], rotor_accel_y=sim.rotor_accel_ms2[:, 1],
        displacement_x=sim.displacement_m[:, 0], displacement_y=sim.displacement_m[:, 1],
        shaft_angle=sim.shaft_angle, cage_angle=sim.cage_angle,
        fs=np.float64(sim.fs), rpm=np.float64(sim.rpm), rpm_end=np.float64(sim.rpm_end),
        bearing=np.str_(sim.params.bearing.name), sensor=np.bool_(sim.sensor), units=np.str_("m/s^2"),
        defects=np.str_(json.dumps(meta["defects"])), parameters=np.str_(json.dumps(meta["parameters"])),
        label=np.str_(sim.label),
    )


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="run the virtual test rig (the paper's Hertzian bearing model)")
    what = p.add_mutually_exclusive_group(required=True)
    what.add_argument("--trial", type=int, help="DOE trial 1-8 of the paper (Table 4)")
    what.add_argument("--defect", help="none | outer | inner | ball, or a comma-separated mix")
    p.add_argument("--rpm", type=float, help="shaft speed, rev/min (with --defect; a trial sets its own)")
    p.add_argument("--rpm-end", type=float, default=None, help="ramp linearly to this speed over the run")
    p.add_argument("--duration", type=float, default=1.0, help="simulated seconds (default 1)")
    p.add_argument("--fs", type=float, default=25600.0, help="output sample rate, Hz (default 25600)")
    p.add_argument("--sensor", action="store_true", help="add the housing resonance, sensor noise and gain")
    p.add_argument("--stiffness", choices=["hertz", "kankar2011"], default="hertz",
                   help="contact constant: Hertz from the geometry (default) or the paper's printed K")
    p.add_argument("-o", "--output", required=True, help=f"output file ({', '.join(sorted(WRITERS))})")
    p.add_argument("--plot", metavar="DIR", default=None, help="write spectrum, Poincaré map, orbit PNGs here")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from monitor.cli._output import print_json
    from simulator import InputError, RigParameters, parse_defects, simulate, trial

    out = Path(args.output)
    writer = WRITERS.get(out.suffix.lower())
    if writer is None:
        raise InputError(f"cannot write {out.suffix or 'a file without extension'!r}: use {', '.join(sorted(WRITERS))}")
    if not out.parent.exists():
        raise InputError(f"output directory {str(out.parent)!r} does not exist")
    params = RigParameters(stiffness=args.stiffness)
    if args.trial is not None:
        if args.rpm is not None:
            raise InputError("--trial sets its own speed: drop --rpm (or use --defect with --rpm)")
        t = trial(args.trial)
        defects, rpm, label = t.defects, t.rpm, t.label
    else:
        if args.rpm is None:
            raise InputError("--defect needs --rpm")
        defects, rpm = parse_defects(args.defect), args.rpm
        label = f"{args.defect} at {rpm:g} rpm"

    started = time.monotonic()
    long_run = args.duration >= 2.0
    last = [0.0]

    def progress(fraction: float) -> None:
        now = time.monotonic()
        if long_run and (now - last[0] > 0.5 or fraction >= 1.0):
            last[0] = now
            print(f"\rsimulate: {fraction * 100:5.1f} % of {args.duration:g} s", end="", file=sys.stderr, flush=True)

    sim = simulate(params, defects, rpm=rpm, rpm_end=args.rpm_end, duration_s=args.duration, fs=args.fs,
                   sensor=args.sensor, label=label, progress=progress)
    if long_run:
        print(file=sys.stderr)
    elapsed = time.monotonic() - started
    writer(out, sim)
    plots = []
    if args.plot:
        from simulator.dynamics import analyse
        from monitor.report.plots import rig_plots

        plot_dir = Path(args.plot)
        plot_dir.mkdir(parents=True, exist_ok=True)
        plots = [str(p) for p in rig_plots(sim, analyse(sim), plot_dir, stem=out.stem)]
    summary = {
        "output": str(out), "label": label, "fs": sim.fs, "rpm": sim.rpm, "rpm_end": sim.rpm_end,
        "duration_s": sim.accel_ms2.shape[0] / sim.fs, "sensor": sim.sensor, "dt_s": sim.dt,
        "bearing": sim.params.bearing.name, "rms_g": (sim.accel_g.std(axis=0)).tolist(),
        "wall_s": elapsed, "realtime_factor": (sim.accel_ms2.shape[0] / sim.fs) / max(elapsed, 1e-9),
        "plots": plots,
    }
    if args.json:
        print_json(summary)
    else:
        print(f"{label}: {summary['duration_s']:g} s at {sim.fs:g} Hz (dt {sim.dt:.3g} s) -> {out}")
        print(f"RMS x {summary['rms_g'][0]:.4g} g, y {summary['rms_g'][1]:.4g} g; "
              f"{summary['realtime_factor']:.0f}x real time including start-up")
        for p in plots:
            print(f"plot: {p}")
    return 0
