"""The report of a recording: one section per bearing from the recording's own metadata, its recorded
diagnoses (the trend) and alerts (the timeline), and a re-analysis of its last window for the spectra.

A recording is self-describing (DESIGN.md): the metadata record names each bearing's geometry, raw keys,
sample rate and units, so no flags are needed.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Callable

import numpy as np

from monitor.report.report import BearingSection


def recording_sections(path: str | Path, progress: Callable[[str], None] = lambda m: None) -> tuple[list[BearingSection], str]:
    from monitor.analysis.diagnosis import Diagnosis, DiagnosisConfig, analyse
    from monitor.io.recording import RecordingError, RecordingReader, load_signal
    from simulator import lookup_bearing, parse_geometry
    from simulator.errors import InputError

    reader = RecordingReader(path)
    meta = reader.metadata()
    bearings = meta.get("bearings") or []
    if not bearings:
        raise InputError(f"{path}: the recording has no bearing metadata (not written by bearing-monitor run?)")
    window_s = float((meta.get("windows") or {}).get("length_s", 1.0))
    diagnoses: dict[str, list[dict]] = {}
    alerts: dict[str, list[dict]] = {}
    for msg in reader.iter_messages(kinds=["json"]):
        leaf = msg.topic.rsplit("/", 1)[-1]
        if leaf not in ("diagnosis", "alert"):
            continue
        try:
            body = json.loads(msg.data)
        except ValueError:
            continue
        prefix = msg.topic.rsplit("/", 1)[0]
        (diagnoses if leaf == "diagnosis" else alerts).setdefault(prefix, []).append({**body, "_t_ns": msg.log_time_ns})
    sections: list[BearingSection] = []
    t_first = min((d["_t_ns"] for ds in diagnoses.values() for d in ds), default=0)
    for b in bearings:
        prefix = "/".join(b["keys"][0].split("/")[:4]) if b.get("keys") else ""
        ds = diagnoses.get(prefix, [])
        raw_key = b["keys"][0]
        progress(f"[report] {b['id']}: {len(ds)} diagnoses, {len(alerts.get(prefix, []))} alerts")
        try:
            block, _ = load_signal(path, channel=raw_key)
        except RecordingError as exc:
            progress(f"[report] {b['id']}: no raw data ({exc})")
            continue
        x_all = np.asarray(block.samples, dtype=float)
        n = min(x_all.size, int(round(window_s * block.fs)))
        x = x_all[-n:]
        geo_text = b.get("geometry", "")
        geometry = parse_geometry(geo_text) if "=" in geo_text else lookup_bearing(geo_text)
        last = next((d for d in reversed(ds) if d.get("axis", "") == raw_key.rsplit("/", 1)[-1] or "axis" not in d), ds[-1] if ds else None)
        if last is None:
            continue
        diag = Diagnosis.model_validate({k: v for k, v in last.items() if k in Diagnosis.model_fields})
        ctx = None
        if diag.fault != "unknown" and diag.shaft_hz_given:
            ctx = analyse(x, block.fs, geometry, float(diag.shaft_hz_given), DiagnosisConfig())
        own = [d for d in ds if d.get("axis") == last.get("axis")]
        t_s = [(d["_t_ns"] - t_first) / 1e9 for d in own]
        series = {"confidence": [d.get("confidence") for d in own],
                  "severity index": [d.get("severity_index") for d in own]}
        for fam in ("bpfo", "bpfi", "two_bsf"):
            series[f"{fam} best SNR (dB)"] = [max((e["snr_db"] for e in d.get("evidence", []) if e["name"].startswith(fam + "*")), default=np.nan)
                                              for d in own]
        al = [{"time_ns": a.get("time_ns", a["_t_ns"]), "bearing": b["id"], "state": a.get("state", "?"),
               "fault": a.get("fault", "?")} for a in alerts.get(prefix, [])]
        sections.append(BearingSection(
            title=f"{b.get('machine', '')}/{b['id']} · {raw_key.rsplit('/', 1)[-1]}", diagnosis=diag, x=x, fs=block.fs,
            context=ctx, trend={"t_s": t_s, "series": series}, alerts=al,
            details={"bearing": geometry.name, "geometry": geometry.describe(), "source": f"{path} ({raw_key})",
                     "units": b.get("units", "m/s²"), "sensor": f"{b.get('fs_hz', block.fs)} Hz, speed {b.get('speed')}",
                     "t0_ns": t_first}))
    if not sections:
        raise InputError(f"{path}: no bearing with both raw data and recorded diagnoses")
    return sections, f"{path}: {len(sections)} bearing(s), {sum(len(v) for v in diagnoses.values())} diagnoses"
