"""Shared pieces of the streaming sub-commands (run, rig, alerts, replay, status): zenoh options from flags,
and one-line printing of diagnoses and alerts."""
from __future__ import annotations

import argparse
import sys

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"


def add_zenoh_flags(p: argparse.ArgumentParser, *, default_connect: bool = True) -> None:
    p.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help=f"zenoh endpoint to connect to (repeatable; default {DEFAULT_ENDPOINT})" if default_connect
                   else "zenoh endpoint to connect to (repeatable)")
    p.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   help="zenoh endpoint to listen on (repeatable)")
    p.add_argument("--mode", choices=["peer", "client"], default="peer", help="zenoh session mode (default peer)")
    p.add_argument("--tls-ca", metavar="PEM", help="TLS: CA certificate (for tls/ endpoints; docs/operations.md)")
    p.add_argument("--tls-cert", metavar="PEM", help="TLS: this client's certificate (mutual TLS)")
    p.add_argument("--tls-key", metavar="PEM", help="TLS: this client's private key")


def zenoh_options(args: argparse.Namespace, *, default_connect: bool = True) -> dict:
    connect = args.connect if args.connect is not None else ([DEFAULT_ENDPOINT] if default_connect else [])
    out = {"mode": args.mode, "connect": connect, "listen": args.listen or []}
    if getattr(args, "tls_ca", None):
        # Mutual TLS when a certificate is given (a reader behind router-tls.sh), else server auth only.
        out["tls"] = {"ca": args.tls_ca, "cert": args.tls_cert, "key": args.tls_key, "mutual": bool(args.tls_cert)}
    return out


def print_event(kind: str, msg: dict, *, as_json: bool, file=None) -> None:
    """A diagnosis or an alert: one JSON object per line, or one line of text for people."""
    from monitor.cli._output import print_json

    out = file or sys.stdout
    if as_json:
        print_json({"type": kind, **msg}, file=out)
        return
    who = f"{msg.get('machine', '')}/{msg.get('bearing', '')}"
    conf = msg.get("confidence")
    conf_s = f"{conf:.2f}" if isinstance(conf, (int, float)) else "-"
    if kind == "alert":
        line = (f"{msg.get('time', '')}  ALERT {who:<16} {msg.get('previous_state', '?')} -> {msg.get('state', '?').upper():<7}"
                f" {msg.get('fault', '?'):<11} confidence {conf_s}  severity {msg.get('severity', '?')}  {msg.get('evidence', '')}")
    else:
        line = (f"{msg.get('time', '')}  {who + ' ' + str(msg.get('axis', '')):<18} {msg.get('fault', '?'):<11}"
                f" confidence {conf_s}  severity {msg.get('severity', '?'):<6} {msg.get('deciding_line') or ''}")
    print(line, file=out, flush=True)
