"""`bearing-monitor router`: a zenoh router from the eclipse-zenoh wheel, for fleets of gateways.

There is no zenohd binary to install on these machines (FIELD_NOTES.md); the wheel runs as a router with
``mode: "router"``. Gateways connect to it as clients or peers, subscribers anywhere see every site's
alerts through it, and routers connect to each other for larger plants.
"""
from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("router", help="run a zenoh router (fleet scale-out, TLS and access control)")
    p.add_argument("--listen", action="append", default=None,
                   help="endpoint to listen on (repeatable); default tcp/0.0.0.0:7447")
    p.add_argument("--connect", action="append", default=[], help="another router to connect to (repeatable)")
    p.add_argument("--tls-ca", help="CA certificate (PEM): listen with TLS, clients must present certificates")
    p.add_argument("--tls-cert", help="this router's certificate (PEM)")
    p.add_argument("--tls-key", help="this router's private key (PEM)")
    p.add_argument("--no-mtls", action="store_true", help="TLS without client certificates (server auth only)")
    p.add_argument("--gateway", action="append", default=[], metavar="CN=SITE",
                   help="access control: certificate CN allowed to write under plant/SITE/** (repeatable)")
    p.add_argument("--reader", action="append", default=[], metavar="CN",
                   help="access control: certificate CN allowed to read everything (repeatable)")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    p.set_defaults(func=run)


def router_config(args: argparse.Namespace):
    """The zenoh Config for the router described by ``args`` (validated)."""
    import json

    import zenoh

    from monitor.transports.zenoh_security import site_acl, tls_link_config
    from simulator.errors import InputError

    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps("router"))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    # Shared memory off: with zenoh 1.10's default every reconnecting client maps ~19 MB never released.
    cfg.insert_json5("transport/shared_memory/enabled", "false")
    listen = args.listen or ["tcp/0.0.0.0:7447"]
    cfg.insert_json5("listen/endpoints", json.dumps(listen))
    if args.connect:
        cfg.insert_json5("connect/endpoints", json.dumps(args.connect))
    if args.tls_ca:
        tls = tls_link_config(ca=args.tls_ca, cert=args.tls_cert, key=args.tls_key, listen=True, mutual=not args.no_mtls)
        cfg.insert_json5("transport/link/tls", json.dumps(tls))
    elif any(e.startswith("tls/") for e in listen):
        raise InputError("a tls/ endpoint needs --tls-ca, --tls-cert and --tls-key")
    if args.gateway or args.reader:
        if not args.tls_ca or args.no_mtls:
            raise InputError("access control by certificate name needs mutual TLS (--tls-ca/--tls-cert/--tls-key)")
        gateways = {}
        for item in args.gateway:
            cn, sep, site = item.partition("=")
            if not sep or not cn or not site:
                raise InputError(f"--gateway wants CN=SITE, got {item!r}")
            gateways[cn] = site
        cfg.insert_json5("access_control", json.dumps(site_acl(gateways, args.reader)))
    return cfg, listen


def run(args: argparse.Namespace) -> int:
    import sys

    import zenoh

    from monitor.gateway.service import StopSignal
    from simulator.errors import InputError

    cfg, listen = router_config(args)
    stop = StopSignal().install()  # a threading.Event set by a signal handler can deadlock (StopSignal)
    try:
        session = zenoh.open(cfg)
    except zenoh.ZError as exc:
        raise InputError(f"cannot start the router on {', '.join(listen)}: {exc}") from None
    with session:
        print(f"zenoh router {session.zid()} listening on {', '.join(listen)}", file=sys.stderr, flush=True)
        stop.wait(args.duration)
    return 0
