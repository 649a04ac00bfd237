"""`bearing-monitor trend FILE.mcap`: the trend of each bearing's diagnoses in a recording.

The daemon records every window's diagnosis as JSON on ``plant/<site>/<machine>/<bearing>/diagnosis``
(`monitor.gateway.daemon`: the `Diagnosis` fields plus ``bearing``, ``machine``, ``site``, ``axis``,
``window_start_ns``, ``window_end_ns``) and its alerts on ``.../alert``. This command reads them back
(`monitor.io.recording.RecordingReader`), builds one trend per bearing and axis
(`monitor.condition.trends.TrendStore`) of:

- ``overall_rms``: RMS of the window's raw samples, from the recorded raw blocks of the window's key
  (or the diagnosis provenance's ``overall_rms`` when the raw blocks were not recorded; the daemon's own
  ``overall_rms`` and ISO ``velocity_rms_mm_s`` message keys when present, `monitor.condition.condition`);
- ``severity_index``: the enveloped value, Σ fault-line amplitudes / envelope mean (`monitor.analysis.diagnosis`);
- per fault family (bpfo, bpfi, two_bsf, ftf): ``<family>_evidence_db`` (the envelope assessor's family
  evidence, in every window whatever the verdict), and ``<family>_amplitude`` / ``<family>_snr_db`` of the
  family's fundamental when it is part of the verdict's evidence;
- ``confidence`` of the verdict and ``p_<fault>``, the fused probability of each fault;
- ``shaft_hz``;

and reports each quantity's first/last/max and its growth (least-squares slope per day and t-statistic,
`TrendStore.growth`; significant = ≥ 8 points and t > 3), with the first non-ok alert if any. ``--plot``
draws the trend panels (`monitor.report.plots.trend_panels`).

``--live`` asks running daemons instead: each bearing's ``plant/<site>/<machine>/<bearing>/trend``
queryable (`monitor.condition.condition.ConditionMonitor.trend`: the last windows' quantities and their growth).
"""
from __future__ import annotations

import argparse
import math
from typing import Any

from monitor.cli._output import print_json, table

FAMILIES = {"outer_race": "bpfo", "inner_race": "bpfi", "ball": "two_bsf", "cage": "ftf"}


def add_parser(sub: argparse._SubParsersAction) -> None:
    from monitor.cli._stream import add_zenoh_flags

    p = sub.add_parser("trend", help="trends of the recorded diagnoses per bearing (overall, envelope, families)")
    p.add_argument("path", metavar="FILE.mcap", nargs="?", help="recording (a .mcap file or a directory of segments)")
    p.add_argument("--live", action="store_true", help="ask running daemons instead (.../<bearing>/trend queryables)")
    p.add_argument("--timeout", type=float, default=2.0, help="--live: seconds to wait for replies")
    p.add_argument("--bearing", default=None, help="only this bearing (id, or machine/bearing)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", default=None, metavar="OUT.png", help="write the trend panels as a PNG")
    add_zenoh_flags(p)
    p.set_defaults(func=run)


def points_from_diagnosis(msg: dict[str, Any]) -> dict[str, float]:
    """The trended values of one recorded diagnosis message (module docstring)."""
    out: dict[str, float] = {}
    for k in ("confidence", "severity_index", "shaft_hz"):
        v = msg.get(k)
        if isinstance(v, (int, float)) and math.isfinite(v):
            out[k] = float(v)
    for k, v in (msg.get("probabilities") or {}).items():
        out[f"p_{k}"] = float(v)
    prov = msg.get("provenance") or {}
    if isinstance(prov.get("overall_rms"), (int, float)):
        out["overall_rms"] = float(prov["overall_rms"])
    for k in ("overall_rms", "velocity_rms_mm_s"):  # the daemon's condition values (monitor.condition.condition)
        if isinstance(msg.get(k), (int, float)) and math.isfinite(msg[k]):
            out[k] = float(msg[k])
    env = (prov.get("assessor_notes") or {}).get("envelope") or {}
    notes = env.get("families", env)  # envelope assessor version 2 keeps the families under "families"
    for fault, fam in FAMILIES.items():
        if isinstance((notes.get(fault) or {}).get("evidence_db"), (int, float)):
            out[f"{fam}_evidence_db"] = float(notes[fault]["evidence_db"])
    for e in msg.get("evidence") or []:
        fam = FAMILIES.get(e.get("fault", ""))
        if fam and e.get("name") == f"{fam}*1":
            out[f"{fam}_amplitude"] = float(e["amplitude"])
            out[f"{fam}_snr_db"] = float(e["snr_db"])
    return out


def _block_energy(reader) -> dict[str, list[tuple[int, int, float, int]]]:
    """Per raw topic: (t0_ns, t_end_ns, Σx², n) of each recorded block (the window's overall RMS)."""
    import numpy as np

    from monitor import wire
    from monitor.io.recording import KIND_RAW

    out: dict[str, list[tuple[int, int, float, int]]] = {}
    for m in reader.iter_messages(kinds=[KIND_RAW]):
        try:
            b = wire.decode(m.data)
        except Exception:  # a malformed block is the recorder's problem, not the trend's
            continue
        x = np.asarray(b.samples, dtype=float)
        out.setdefault(m.topic, []).append((b.t0_ns, b.t0_ns + round(x.size / b.fs * 1e9), float(np.dot(x, x)), x.size))
    return out


def window_rms(blocks: list[tuple[int, int, float, int]], t0_ns: int, t1_ns: int) -> float | None:
    """RMS over the blocks that lie within [t0, t1] (a block straddling an edge is counted by its middle)."""
    s, n = 0.0, 0
    for b0, b1, e, k in blocks:
        mid = (b0 + b1) // 2
        if t0_ns <= mid < t1_ns:
            s, n = s + e, n + k
    return math.sqrt(s / n) if n else None


def collect(path: str, bearing: str | None = None) -> dict[str, Any]:
    """Read a recording: per trend id (``machine/bearing/axis``) the TrendStore points and the alerts."""
    import json

    from monitor.condition.trends import TrendStore
    from monitor.io.recording import KIND_JSON, RecordingReader

    reader = RecordingReader(path)
    topics = reader.topics()
    diag_topics = sorted(t for t, k in topics.items() if k == KIND_JSON and t.endswith("/diagnosis"))
    store = TrendStore(max_points=1_000_000)
    info: dict[str, dict[str, Any]] = {}
    alerts: dict[tuple[str, str], list[dict]] = {}
    energy = None
    for m in reader.iter_messages(kinds=[KIND_JSON]):
        is_alert = m.topic.endswith("/alert")
        if m.topic not in diag_topics and not is_alert:
            continue
        try:
            msg = json.loads(m.data)
        except ValueError:
            continue
        bid, machine = str(msg.get("bearing", "")), str(msg.get("machine", ""))
        if bearing is not None and bearing not in (bid, f"{machine}/{bid}"):
            continue
        if is_alert:
            alerts.setdefault((machine, bid), []).append(msg)
            continue
        axis = str(msg.get("axis", ""))
        tid = f"{machine}/{bid}/{axis}"
        meta = info.setdefault(tid, {"bearing": bid, "machine": machine, "axis": axis, "faults": {}})
        t_ns = int(msg.get("window_end_ns") or m.log_time_ns)
        values = points_from_diagnosis(msg)
        if "overall_rms" not in values and msg.get("key") in topics:
            if energy is None:
                energy = _block_energy(reader)
            rms = window_rms(energy.get(msg["key"], []), int(msg.get("window_start_ns") or 0), t_ns)
            if rms is not None:
                values["overall_rms"] = rms
        store.add(tid, t_ns, values)
        fault = str(msg.get("fault", "unknown"))
        meta["faults"][fault] = meta["faults"].get(fault, 0) + 1
        meta["last_fault"] = fault
    for meta in info.values():
        meta["alerts"] = alerts.get((meta["machine"], meta["bearing"]), [])
    return {"store": store, "info": info, "diagnosis_topics": diag_topics}


def summarise(store, info: dict[str, Any]) -> dict[str, Any]:
    """JSON-able summary: per trend id the points, quantities (first/last/max, growth) and first alert."""
    out: dict[str, Any] = {}
    for tid in store.bearings():
        meta = info.get(tid, {})
        quantities = {}
        t_all = None
        for q in store.quantities(tid):
            t, v = store.series(tid, q)
            if t_all is None or t.size > t_all.size:
                t_all = t
            g = store.growth(tid, q)
            quantities[q] = {
                "points": int(v.size), "first": float(v[0]), "last": float(v[-1]), "max": float(v.max()),
                "slope_per_day": g.slope_per_day if g else None,
                "relative_per_day": g.relative_per_day if g else None,
                "t_stat": g.t_stat if g else None, "significant": bool(g.significant) if g else False,
            }
        alerts = sorted(meta.get("alerts", []), key=lambda a: a.get("time_ns", 0))
        first_bad = next((a for a in alerts if a.get("state") not in (None, "ok")), None)
        out[tid] = {
            "bearing": meta.get("bearing"), "machine": meta.get("machine"), "axis": meta.get("axis"),
            "windows": int(t_all.size) if t_all is not None else 0,
            "start_ns": int(t_all[0]) if t_all is not None and t_all.size else None,
            "end_ns": int(t_all[-1]) if t_all is not None and t_all.size else None,
            "verdicts": meta.get("faults", {}), "last_fault": meta.get("last_fault"),
            "rising": sorted(q for q, s in quantities.items() if s["significant"]),
            "first_alert": ({k: first_bad.get(k) for k in ("state", "fault", "time", "time_ns", "confidence")}
                            if first_bad else None),
            "quantities": quantities,
        }
    return out


# Panels of the plot: (title, y label, quantity names or a suffix every family shares).
_PANELS = (
    ("overall and enveloped value", "", ("overall_rms", "severity_index")),
    ("family evidence", "dB over the line threshold", tuple(f"{f}_evidence_db" for f in FAMILIES.values())),
    ("verdict", "probability", ("confidence",) + tuple(f"p_{k}" for k in FAMILIES)),
)


def plot(store, summary: dict[str, Any], path: str) -> None:
    from monitor.report import plots

    panels = []
    span_s = max(((s["end_ns"] or 0) - (s["start_ns"] or 0)) / 1e9 for s in summary.values())
    unit, per = next((u, d) for u, d in (("days", 86400.0), ("h", 3600.0), ("min", 60.0), ("s", 1.0))
                     if span_s >= 2 * d or d == 1.0)
    for tid in store.bearings():
        t0 = summary[tid]["start_ns"] or 0
        for title, ylabel, names in _PANELS:
            series = {}
            for q in names:
                t, v = store.series(tid, q)
                if v.size:
                    series[q] = ((t - t0) / 1e9 / per, v)
            if series:
                panels.append((f"{tid}: {title}", series, ylabel))
    if not panels:
        from simulator import InputError

        raise InputError("nothing to plot: no diagnoses in the recording")
    fig, _ = plots.trend_panels(panels, xlabel=f"time since the first window, {unit}")
    plots.to_png(fig, path)


def _fmt(v: float | None) -> str:
    if v is None:
        return "-"
    return f"{v:.4g}"


def run_live(args: argparse.Namespace) -> int:
    """Print the daemons' live trends: per bearing each quantity's points, last value and growth."""
    import json

    from monitor import keys
    from monitor.cli._stream import zenoh_options
    from monitor.transports import make_transport
    from simulator.errors import BearingMonitorError

    with make_transport("zenoh", zenoh_options(args)) as t:
        replies = t.query(keys.ALL_TRENDS, timeout=args.timeout)
    if not replies:
        raise BearingMonitorError(f"no daemon answered on {keys.ALL_TRENDS} within {args.timeout:g} s")
    trends = {}
    for key, payload in sorted(replies):
        tr = json.loads(payload)
        if args.bearing is None or args.bearing in (tr.get("bearing"), f"{tr.get('machine')}/{tr.get('bearing')}"):
            trends[key] = tr
    if args.json:
        print_json(trends)
        return 0
    for key, tr in trends.items():
        print(f"{key}: {tr['machine']}/{tr['bearing']} (last {tr['max_points']} windows kept)")
        rows = []
        for q, s in tr["quantities"].items():
            g = s.get("growth") or {}
            rows.append((q, len(s["values"]), _fmt(s["values"][-1] if s["values"] else None),
                         _fmt(g.get("slope_per_day")), _fmt(g.get("t_stat")), "rising" if g.get("significant") else ""))
        print(table(rows, ["quantity", "n", "last", "slope/day", "t", "trend"]))
        print()
    return 0


def run(args: argparse.Namespace) -> int:
    from simulator import InputError

    if args.live:
        return run_live(args)
    if args.path is None:
        raise InputError("trend needs a recording FILE.mcap, or --live to ask running daemons")
    data = collect(args.path, args.bearing)
    store = data["store"]
    if not store.bearings():
        what = f" for bearing {args.bearing!r}" if args.bearing else ""
        raise InputError(f"{args.path}: no recorded diagnoses{what} (topics .../diagnosis)")
    summary = summarise(store, data["info"])
    if args.plot:
        plot(store, summary, args.plot)
    if args.json:
        print_json({"file": str(args.path), "bearings": summary, "plot": args.plot})
        return 0
    for tid, s in summary.items():
        span_s = ((s["end_ns"] or 0) - (s["start_ns"] or 0)) / 1e9
        verdicts = ", ".join(f"{k} {v}" for k, v in sorted(s["verdicts"].items(), key=lambda kv: -kv[1]))
        print(f"{tid}: {s['windows']} windows over {span_s:.4g} s; verdicts {verdicts}; last {s['last_fault']}")
        if s["first_alert"]:
            a = s["first_alert"]
            print(f"  first alert: {a['state']} {a['fault']} at {a['time']}")
        rows = []
        for q, v in s["quantities"].items():
            slope = v["slope_per_day"]
            rows.append((q, v["points"], _fmt(v["first"]), _fmt(v["last"]), _fmt(v["max"]), _fmt(slope),
                         _fmt(v["t_stat"]), "rising" if v["significant"] else ""))
        print(table(rows, ["quantity", "n", "first", "last", "max", "slope/day", "t", "trend"]))
        print()
    if args.plot:
        print(f"plot: {args.plot}")
    return 0
