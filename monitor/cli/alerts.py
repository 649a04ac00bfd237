"""`bearing-monitor alerts`: subscribe to fault alerts (default every site: ``plant/**/alert``)."""
from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> None:
    from monitor.cli._stream import add_zenoh_flags

    p = sub.add_parser("alerts", help="subscribe to fault alerts")
    p.add_argument("--json", action="store_true", help="one JSON object per line (bearing, fault, severity, state, time, ...)")
    p.add_argument("--key-expr", default="plant/**/alert", help="zenoh key expression (default plant/**/alert)")
    p.add_argument("--current", action="store_true",
                   help="first print the current state of every bearing (asked of the daemons' alerts queryables)")
    p.add_argument("--count", type=int, default=None, help="exit after this many alerts")
    p.add_argument("--duration", type=float, default=None, help="exit after this many seconds")
    add_zenoh_flags(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import json
    import signal
    import sys
    import time

    from monitor.cli._output import print_json
    from monitor.cli._stream import print_event, zenoh_options
    from monitor.keys import validate_key_expr
    from monitor.transports import make_transport

    validate_key_expr(args.key_expr)
    stop = []
    for s in (signal.SIGTERM, signal.SIGINT):
        signal.signal(s, lambda *_: stop.append(1))
    deadline = None if args.duration is None else time.monotonic() + args.duration
    n = 0
    with make_transport("zenoh", zenoh_options(args)) as t:
        t.subscribe(args.key_expr)
        print(f"bearing-monitor alerts: subscribed to {args.key_expr}", file=sys.stderr, flush=True)
        if args.current:
            for key, payload in t.query("plant/**/bearing-monitor/alerts", timeout=2.0):
                for state in json.loads(payload):
                    if args.json:
                        print_json({"type": "state", **state})
                    else:
                        print(f"{state.get('machine')}/{state.get('bearing')}: {state.get('state')} "
                              f"({state.get('fault')}) since {state.get('since') or '-'}", flush=True)
        while not stop and (deadline is None or time.monotonic() < deadline):
            remaining = 0.2 if deadline is None else max(0.0, min(0.2, deadline - time.monotonic()))
            msg = t.recv(timeout=remaining)
            if msg is None:
                continue
            try:
                alert = json.loads(msg.payload)
            except ValueError:
                continue  # not an alert of ours: ignored, like any foreign payload
            print_event("alert", alert, as_json=args.json)
            n += 1
            if args.count is not None and n >= args.count:
                break
    return 0
