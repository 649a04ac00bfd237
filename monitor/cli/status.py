"""`bearing-monitor status`: ask running daemons for their status (the ``.../status`` queryable)."""
from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> None:
    from monitor.cli._stream import add_zenoh_flags

    p = sub.add_parser("status", help="query running daemons")
    p.add_argument("--json", action="store_true", help="print one JSON object: {key: status}")
    p.add_argument("--key-expr", default="plant/**/bearing-monitor/status", help="status key expression")
    p.add_argument("--timeout", type=float, default=2.0, help="seconds to wait for replies")
    add_zenoh_flags(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import json

    from monitor.cli._output import print_json, table
    from monitor.cli._stream import zenoh_options
    from monitor.transports import make_transport
    from simulator.errors import BearingMonitorError

    with make_transport("zenoh", zenoh_options(args)) as t:
        replies = t.query(args.key_expr, timeout=args.timeout)
    if not replies:
        raise BearingMonitorError(f"no daemon answered on {args.key_expr} within {args.timeout:g} s")
    statuses = {k: json.loads(p) for k, p in replies}
    if args.json:
        print_json(statuses)
        return 0
    for key, s in statuses.items():
        rec = s.get("recording", {})
        print(f"{key}: {s['state']}, up {s['uptime_s']:.0f} s, transport {s['transport']}, "
              f"blocks in {s['blocks_in']}, dropped {s['blocks_dropped']}, gaps {s['sequence_gaps']}, "
              f"windows {s['counters']['windows_analysed']} (dropped {s['counters']['windows_dropped']}), "
              f"recording {'to ' + str(rec.get('path')) if rec.get('enabled') else 'off'}")
        rows = [(a["machine"] + "/" + a["bearing"], a["state"], a["fault"], a.get("since") or "-", a["windows"])
                for a in s.get("alerts", [])]
        if rows:
            print(table(rows, ["bearing", "state", "fault", "since", "windows"]))
        rows = [(path.split("/", 2)[-1], name, lim["warning"], lim["alarm"], limit_origin(lim))
                for path, bearing in (s.get("operating_limits") or {}).items()
                for name, lim in bearing.get("limits", {}).items()]
        rows += [(path.split("/", 2)[-1], name, "-", "-", f"learning: {n} baseline windows so far")
                 for path, bearing in (s.get("operating_limits") or {}).items()
                 for name, n in bearing.get("learning", {}).items()]
        if rows:
            print(table(rows, ["bearing", "state/quantity", "warning", "alarm", "limit from"]))
        fx = s.get("foxglove") or {}
        if fx.get("enabled"):
            print(f"Foxglove live view {fx['url']}: {fx['clients']} viewers, {fx['subscriptions']} subscriptions, "
                  f"{fx['messages_sent']} messages sent, {fx['messages_dropped']} dropped (queue full), "
                  f"{fx['waveforms_thinned']} waveforms thinned (at most {fx['waveform_max_hz']:g}/s a channel)")
        st = s.get("state_file") or {}
        if st.get("path"):
            print(f"state kept in {st['path']}" + (f", resumed from its copy of {st['resumed_from']}"
                                                   if st.get("resumed_from") else "") +
                  f"; last written {st.get('last_saved') or 'not yet'}")
    return 0


def limit_origin(lim: dict) -> str:
    """Where a limit in force came from: set in the config, learned now, or resumed (and when learned)."""
    origin = lim.get("origin", "set")
    if origin == "set":
        return "set in the configuration"
    base = lim.get("baseline") or {}
    learned = f"learned {lim.get('learned') or '?'} from {base.get('windows', '?')} windows"
    if isinstance(base.get("median"), (int, float)) and isinstance(base.get("sigma"), (int, float)):
        learned += f" (median {base['median']:.4g}, sigma {base['sigma']:.4g})"
    if origin == "resumed":
        written = (lim.get("resumed_from") or {}).get("written") or "?"
        return f"resumed at start-up (state of {written}): {learned}"
    return learned
