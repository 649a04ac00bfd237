"""`bearing-monitor rig`: publish the virtual rig's blocks over zenoh or CAN, paced in real time.

One bearing from flags (``--bearing-id ID --trial N`` or ``--defect D --rpm RPM``) or several from
``--config rig.toml`` (`monitor.gateway.rigsource`). Keys: ``plant/<site>/<machine>/<bearing>/accel/<axis>``.
"""
from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> None:
    from monitor.cli._stream import add_zenoh_flags

    p = sub.add_parser("rig", help="publish the virtual rig over zenoh or CAN, paced in real time")
    p.add_argument("--transport", choices=["zenoh", "can"], default="zenoh")
    p.add_argument("--config", help="rig TOML with several [[bearings]] (site, block_s, bearings)")
    p.add_argument("--bearing-id", help="bearing id (with --trial or --defect/--rpm)")
    p.add_argument("--machine", default="rig", help="machine id (default rig)")
    p.add_argument("--site", default="site1", help="site id (default site1)")
    p.add_argument("--trial", type=int, help="DOE trial 1-8 (Kankar et al. 2011, Table 4)")
    p.add_argument("--defect", help="none | outer | inner | ball, or a comma-separated mix")
    p.add_argument("--rpm", type=float, help="shaft speed, rev/min (with --defect)")
    p.add_argument("--fs", type=float, default=25600.0, help="sample rate, Hz (default 25600)")
    p.add_argument("--axes", default="x,y", help="axes to publish (default x,y)")
    p.add_argument("--block-s", type=float, default=0.1, help="block length, s (default 0.1)")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds of signal")
    p.add_argument("--fast", action="store_true", help="as fast as the rig runs, not paced in real time")
    add_zenoh_flags(p)
    p.add_argument("--can-interface", choices=["virtual", "udp_multicast", "socketcan"], default="udp_multicast")
    p.add_argument("--can-channel", default=None, help="CAN bus/group/device (default per interface)")
    p.add_argument("--can-port", type=int, default=43113, help="udp_multicast port")
    p.add_argument("--can-multicast-interface", default=None, help="udp_multicast: IPv4 of the interface (e.g. 127.0.0.1)")
    p.add_argument("--can-id", type=lambda s: int(s, 0), default=0x100,
                   help="CAN data id of the first axis (axes take consecutive ids; default 0x100)")
    p.set_defaults(func=run)


def rig_config_from(args: argparse.Namespace):
    from monitor.gateway.rigsource import load_rig_config
    from simulator.errors import InputError

    if args.config:
        if args.bearing_id or args.trial or args.defect:
            raise InputError("give --config, or --bearing-id with --trial/--defect, not both")
        return load_rig_config(args.config)
    if not args.bearing_id:
        raise InputError("give --bearing-id ID with --trial N or --defect D --rpm RPM (or --config rig.toml)")
    if args.trial is not None and (args.defect or args.rpm):
        raise InputError("--trial sets its own defects and speed: drop --defect/--rpm")
    axes = [a.strip() for a in args.axes.split(",") if a.strip()]
    stream = {"id": args.bearing_id, "machine": args.machine, "fs_hz": args.fs, "axes": axes}
    if args.trial is not None:
        stream["trial"] = args.trial
    else:
        stream.update(defects=args.defect, rpm=args.rpm)
    if args.transport == "can":
        stream["can_ids"] = {a: args.can_id + i for i, a in enumerate(axes)}
    return load_rig_config(data={"site": args.site, "block_s": args.block_s, "bearings": [stream]})


def run(args: argparse.Namespace) -> int:
    import sys

    from monitor.cli._stream import zenoh_options
    from monitor.gateway.rigsource import publish_rig
    from monitor.gateway.service import StopSignal
    from monitor.transports import make_transport
    from simulator.errors import InputError

    cfg = rig_config_from(args)
    if args.duration is not None and not args.duration > 0:
        raise InputError(f"--duration must be > 0 s, got {args.duration}")
    if args.transport == "zenoh":
        options = zenoh_options(args)
    else:
        ids = cfg.can_ids()
        if not ids:
            raise InputError("CAN needs can_ids for every axis (flags: --can-id; config: can_ids = {x = 0x100})")
        options = {"interface": args.can_interface, "channel": args.can_channel, "ids": ids}
        if args.can_interface == "udp_multicast":
            options["port"] = args.can_port
            if args.can_multicast_interface:
                options["multicast_interface"] = args.can_multicast_interface
    stop = StopSignal().install()  # a threading.Event set by a signal handler can deadlock (StopSignal)
    with make_transport(args.transport, options) as t:
        first = cfg.keys_of(cfg.bearings[0])[0]
        if not t.wait_ready(first, timeout=10.0):
            print(f"bearing-monitor rig: nobody subscribes to {first} yet; publishing anyway", file=sys.stderr)
        print(f"bearing-monitor rig: publishing {sum(len(s.axes) for s in cfg.bearings)} axes of "
              f"{len(cfg.bearings)} bearing(s) on {args.transport}", file=sys.stderr)
        n = publish_rig(cfg, t, duration_s=args.duration, stop=stop, realtime=not args.fast)
    print(f"bearing-monitor rig: sent {n} blocks", file=sys.stderr)
    return 0
