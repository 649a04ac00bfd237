"""`bearing-monitor replay FILE.mcap`: re-run the analysis on a recording through the live code path.

The recording's metadata record (bearings, geometry, speed source, windows, alerting) configures a daemon
whose transport is the MCAP replay: the same ingest, windowing, analysis and alert state machine as live,
so the diagnoses are the same. ``--publish`` republishes the raw streams, diagnoses and alerts on zenoh.
"""
from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> None:
    from monitor.cli._stream import add_zenoh_flags

    p = sub.add_parser("replay", help="re-run the analysis on an MCAP recording (same code path as live)")
    p.add_argument("path", help="a .mcap file or a directory of segments")
    p.add_argument("--speed", default="max", help="'max' (default) or a real-time factor, e.g. 1.0")
    p.add_argument("--json", action="store_true", help="JSON lines: diagnoses and alerts")
    p.add_argument("--quiet", action="store_true", help="alerts only")
    p.add_argument("--publish", action="store_true", help="republish raw streams, diagnoses and alerts on zenoh")
    p.add_argument("--workers", type=int, default=None,
                   help="analysis worker processes (default: one per core; 0: in this process). Diagnoses and "
                        "alerts come out in the same order whatever the number")
    add_zenoh_flags(p, default_connect=False)
    p.set_defaults(func=run)


def default_workers() -> int:
    """Analysis processes of a replay by default: one per core (``os.sched_getaffinity``: the cores this
    process may use), capped at 64; 0 (in this process) on one core, where a worker only adds the copying."""
    import os

    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        cores = os.cpu_count() or 1
    return 0 if cores <= 1 else min(cores, 64)


def replay_config(path: str, speed) -> dict:
    """Gateway configuration from a recording's metadata record."""
    from monitor.io.recording import RecordingReader
    from simulator.errors import InputError

    meta = RecordingReader(path).metadata()
    if not meta.get("bearings"):
        raise InputError(f"{path}: no bearing-monitor metadata record (not recorded by bearing-monitor run?)")
    keep = ("id", "machine", "geometry", "axes", "fs_hz", "units", "speed", "can_ids")
    bearings = [{k: b[k] for k in keep if k in b and b[k] is not None} for b in meta["bearings"]]
    cfg = {
        "gateway": meta.get("gateway") or {"site": meta["bearings"][0]["site"]},
        "transport": {"kind": "mcap", "mcap": {"path": str(path), "speed": speed}},
        "bearings": bearings,
        "recording": {"enabled": False},
    }
    for section in ("windows", "alerting"):
        if section in meta:
            cfg[section] = meta[section]
    return cfg


def run(args: argparse.Namespace) -> int:
    import sys

    from monitor.cli._stream import print_event, zenoh_options
    from monitor.gateway.config import load_config
    from monitor.gateway.daemon import Daemon
    from simulator.errors import InputError

    speed = args.speed
    if speed != "max":
        try:
            speed = float(speed)
        except ValueError:
            raise InputError(f"--speed must be 'max' or a number, got {args.speed!r}") from None
    data = replay_config(args.path, speed)
    if args.publish:
        data["transport"]["publish"] = zenoh_options(args, default_connect=False)
        if not (args.connect or args.listen):
            raise InputError("--publish needs --connect ENDPOINT or --listen ENDPOINT")
    workers = default_workers() if args.workers is None else args.workers
    if not 0 <= workers <= 64:
        raise InputError(f"--workers must be in [0, 64], got {workers}")
    if workers:
        data["limits"] = {"analysis_processes": workers}
    cfg = load_config(data=data, environ={})

    def on_event(kind: str, msg: dict) -> None:
        if kind == "alert" or not args.quiet:
            print_event(kind, msg, as_json=args.json)

    def on_raw(key: str, payload: bytes) -> None:
        if daemon.publisher is not None:
            daemon.publisher.send(key, payload)

    daemon = Daemon(cfg, on_event=on_event, on_raw=on_raw if args.publish else None, backpressure=True)
    daemon.start()
    damaged = ""
    try:
        while not daemon.finished.wait(0.2):
            if daemon.state == "degraded":
                raise InputError(f"cannot replay {args.path}: {daemon.last_error}")
        damaged = getattr(daemon.transport, "error", "")
        daemon.drain()
    except KeyboardInterrupt:
        pass
    finally:
        daemon.stop()
    c = daemon.counters
    print(f"replayed {sum(ch.blocks for ch in daemon.channels.values())} blocks, {c['windows_analysed']} windows, "
          f"{c['alerts']} alerts", file=sys.stderr)
    if damaged:  # everything before the damage was replayed (and printed); say where it stopped
        raise InputError(f"replay stopped early, the recording is damaged: {damaged}")
    return 0
