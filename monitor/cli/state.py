"""`bearing-monitor state show|reset --config gateway.toml`: what the daemon keeps across restarts.

``show`` lists the saved state of each bearing (alert state, learned limits, trend length). ``reset
BEARING...`` forgets a bearing's learned limits, alert state and trend on purpose, after a bearing was
replaced or re-aligned: the next start learns its baseline again. The daemon must be stopped: while it
runs it holds the state file's lock and rewrites the file (`monitor.gateway.statefile`).
"""
from __future__ import annotations

import argparse


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("state", help="show or reset what the daemon keeps across restarts")
    actions = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    show = actions.add_parser("show", help="the saved state of each bearing (also while the daemon runs)")
    show.add_argument("--config", required=True, help="the gateway TOML the daemon runs with")
    show.add_argument("--json", action="store_true", help="one JSON object")
    reset = actions.add_parser("reset", help="forget bearings' learned limits, alert state and trend "
                                             "(the daemon must be stopped)")
    reset.add_argument("bearings", nargs="*", metavar="BEARING",
                       help="MACHINE/BEARING, or BEARING if the id is unique on this gateway")
    reset.add_argument("--config", required=True, help="the gateway TOML the daemon runs with")
    reset.add_argument("--all", action="store_true", help="every bearing")
    p.set_defaults(func=run, bearings=[], all=False, json=False)


def run(args: argparse.Namespace) -> int:
    from monitor.cli._output import print_json, table
    from monitor.gateway.config import load_config
    from monitor.gateway.statefile import StateFile, state_path
    from simulator.errors import InputError

    cfg = load_config(args.config)
    path = state_path(cfg)
    if path is None:
        raise InputError(f"{args.config}: no state is kept (state.enabled is false, or recording is off "
                         "and state.directory is not set)")
    if args.action == "reset" and not (args.bearings or args.all):
        raise InputError("reset needs BEARING... or --all")
    sf = StateFile(path)
    if args.action == "show":  # read-only, also while the daemon runs: the file is only ever replaced whole
        doc = sf.read(cfg.gateway.site, cfg.gateway.id, set_aside=False)
        saved = doc["bearings"] if doc is not None else {}
        summary = {bp: _summary(b) for bp, b in saved.items() if isinstance(b, dict)}
        if args.json:
            print_json({"path": str(path), "written": doc.get("written") if doc else None, "bearings": summary})
        elif not summary:
            print(f"{path}: nothing saved")
        else:
            print(f"{path}, written {doc.get('written')}")
            print(table([(bp.split("/", 2)[-1], s["alert"], s["limits"] or "-", s["learning"] or "-", s["trend"])
                         for bp, s in summary.items()],
                        ["bearing", "alert state", "learned limits", "learning", "trend windows"]))
        return 0
    sf.acquire(busy="stop the daemon first (systemctl stop bearing-monitor), reset, then start it")
    try:
        doc = sf.read(cfg.gateway.site, cfg.gateway.id)
        saved = doc["bearings"] if doc is not None else {}
        targets = sorted(saved) if args.all else [_resolve(name, cfg, saved) for name in args.bearings]
        gone = [bp for bp in dict.fromkeys(targets) if saved.pop(bp, None) is not None]
        for bp in targets:
            if bp not in gone:
                print(f"{bp.split('/', 2)[-1]}: nothing saved, nothing to forget")
        if gone:
            sf.write(doc)
            for bp in gone:
                print(f"{bp.split('/', 2)[-1]}: learned limits, alert state and trend forgotten; the daemon learns "
                      "them again from its next start")
    finally:
        sf.release()
    return 0


def _resolve(name: str, cfg, saved: dict) -> str:
    """The bearing key (``plant/<site>/<machine>/<bearing>``) of MACHINE/BEARING or of a unique BEARING id."""
    from simulator.errors import InputError

    site = cfg.gateway.site
    known = {f"plant/{site}/{b.machine}/{b.id}" for b in cfg.bearings} | set(saved)
    if "/" in name:
        key = f"plant/{site}/{name}"
        if key not in known:
            raise InputError(f"unknown bearing {name!r} (known: {', '.join(sorted(k.split('/', 2)[-1] for k in known))})")
        return key
    matches = sorted(k for k in known if k.rsplit("/", 1)[-1] == name)
    if len(matches) != 1:
        what = "is on several machines" if matches else "is not known"
        raise InputError(f"bearing {name!r} {what}: give MACHINE/BEARING "
                         f"(known: {', '.join(sorted(k.split('/', 2)[-1] for k in known))})")
    return matches[0]


def _summary(b: dict) -> dict:
    alert = b.get("alert") or {}
    state = alert.get("state", "-")
    if state != "ok" and alert.get("fault"):
        state += f" ({alert['fault']})"
    limits = b.get("limits") if isinstance(b.get("limits"), dict) else {}
    learning = b.get("learning") if isinstance(b.get("learning"), dict) else {}

    def levels(v) -> str:
        try:
            return f"{float(v['warning']):.4g}/{float(v['alarm']):.4g}"
        except (TypeError, KeyError, ValueError):
            return "?"

    return {"alert": state, "limits": ", ".join(f"{k} {levels(v)}" for k, v in limits.items()),
            "learning": ", ".join(f"{k} {len(v) if isinstance(v, list) else '?'} windows" for k, v in learning.items()),
            "trend": len(b["trend"]) if isinstance(b.get("trend"), list) else 0}
