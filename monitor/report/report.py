"""`bearing-monitor report`: one self-contained HTML page a reliability engineer reads at a glance.

For each bearing: the verdict, confidence, severity and evidence in words first; then the squared
envelope spectrum with the BPFO, BPFI, 2·BSF and FTF families and their sidebands marked, the matched
lines circled; the raw spectrum; a waveform excerpt; a spectrogram; the kurtogram with the chosen band;
for a recording, the trend of the diagnosis over time and the alert timeline; and the bearing, speed,
sensor and model versions used. Images are inline PNG (data URIs), styles inline: no network fetch, so the
file can be mailed or opened on a phone at the machine.
"""
from __future__ import annotations

import datetime as _dt
import html
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from monitor.report import plots

CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:0;color:#1b1f24;background:#f6f7f9}
header{background:#1b1f24;color:#fff;padding:.8rem 1rem} header h1{margin:0;font-size:1.2rem}
header p{margin:.2rem 0 0;opacity:.8;font-size:.9rem}
main{max-width:960px;margin:0 auto;padding:.8rem}
section{background:#fff;border-radius:.5rem;padding:.8rem 1rem;margin:0 0 1rem;box-shadow:0 1px 3px rgba(0,0,0,.12)}
h2{font-size:1.1rem;margin:.2rem 0 .6rem} h3{font-size:.95rem;margin:1rem 0 .3rem}
.verdict{font-size:1.15rem;margin:.3rem 0 .6rem} .badge{border-radius:1rem;padding:.1rem .6rem;color:#fff;font-weight:600}
.healthy{background:#2e7d32} .fault{background:#c62828} .unknown{background:#616161}
figure{margin:.4rem 0} figure img{width:100%;height:auto;display:block} figcaption{font-size:.8rem;color:#555}
table{border-collapse:collapse;width:100%;font-size:.85rem} td,th{text-align:left;padding:.2rem .4rem;border-bottom:1px solid #eee}
.small{font-size:.8rem;color:#555} .scroll{overflow-x:auto}
"""


@dataclass
class BearingSection:
    """What the report shows for one bearing (one channel)."""

    title: str
    diagnosis: Any  # monitor.analysis.diagnosis.Diagnosis
    x: np.ndarray
    fs: float
    context: Any | None  # monitor.analysis.diagnosis.AnalysisContext (None for an unknown/sensor-fault verdict)
    details: dict[str, Any] = field(default_factory=dict)
    trend: dict[str, Any] | None = None  # {"t_s": [...], "series": {name: [...]}} for a recording
    alerts: list[dict] = field(default_factory=list)


def _img(png: bytes, caption: str, *, figure_id: str = "", pixel_map: dict | None = None) -> str:
    attrs = f' id="{html.escape(figure_id)}"' if figure_id else ""
    data = f" data-pixel-map='{html.escape(json.dumps(pixel_map))}'" if pixel_map else ""
    return (f'<figure{attrs}><img alt="{html.escape(caption)}" src="{plots.png_data_uri(png)}"{data}>'
            f"<figcaption>{html.escape(caption)}</figcaption></figure>")


def _words(d) -> str:
    """The verdict as a sentence a person reads first."""
    if d.fault == "unknown":
        return f"Not diagnosed: {d.reason}"
    if d.fault == "healthy":
        return f"No bearing defect found ({100 * d.confidence:.0f} % confident): {d.reason}."
    part = {"outer_race": "outer race", "inner_race": "inner race", "ball": "a ball", "cage": "the cage"}[d.fault]
    line = f" The deciding line is {d.deciding_line}." if d.deciding_line else ""
    return (f"Defect on {part}, {100 * d.confidence:.0f} % confident, severity {d.severity}.{line} "
            f"Evidence: {d.reason}.")


def bearing_html(sec: BearingSection, index: int) -> str:
    d = sec.diagnosis
    badge = "healthy" if d.fault == "healthy" else "unknown" if d.fault == "unknown" else "fault"
    parts = [f'<section class="bearing" id="bearing-{index}"><h2>{html.escape(sec.title)}</h2>',
             f'<p class="verdict"><span class="badge {badge}">{html.escape(d.fault)}</span> '
             f"{html.escape(_words(d))}</p>"]
    if d.evidence:
        rows = "".join(
            f"<tr><td>{html.escape(e.name)}</td><td>{html.escape(e.fault)}</td><td>{e.expected_hz:.2f}</td>"
            f"<td>{e.found_hz:.2f}</td><td>{e.amplitude:.3g}</td><td>{e.snr_db:.1f}</td></tr>" for e in d.evidence[:12])
        parts.append('<h3>Evidence</h3><div class="scroll"><table><thead><tr><th>line</th><th>fault</th>'
                     "<th>expected Hz</th><th>found Hz</th><th>amplitude</th><th>SNR dB</th></tr></thead>"
                     f"<tbody>{rows}</tbody></table></div>")
    ctx = sec.context
    if ctx is not None and d.frequencies is not None:
        fr = d.frequencies.model_dump()
        ses = ctx.ses
        f_max = min(float(ses.freqs_hz[-1]), 4.5 * max(fr["bpfi"], fr["two_bsf"], fr["bpfo"]))
        fig, ax, markers = plots.envelope_spectrum(
            ses.freqs_hz, ses.amplitude, frequencies=fr, shaft_hz=d.shaft_hz,
            evidence=[e.model_dump() for e in d.evidence], f_max=f_max,
            title=f"Squared envelope spectrum, band {ses.band_hz[0]:.0f}–{ses.band_hz[1]:.0f} Hz",
            units=f"({sec.details.get('units', 'm/s²')})²")
        pixel_map = {**plots.axes_pixel_map(fig, ax), "markers": [m for m in markers if m["kind"] == "harmonic"]}
        parts.append(_img(plots.to_png(fig), "Squared envelope spectrum: dashed lines are the defect families' "
                          "harmonics, dotted their sidebands (BPFI ± fr, 2·BSF ± FTF); circles the matched lines.",
                          figure_id=f"ses-{index}", pixel_map=pixel_map))
        fig, _ = plots.kurtogram(ctx.kurtogram, sec.fs)
        parts.append(_img(plots.to_png(fig), "Fast kurtogram (Antoni 2007): the outlined band was demodulated."))
        from monitor.analysis.bandscan import band_scan

        fig, _ = plots.band_scan(band_scan(sec.x, sec.fs, ctx.geometry, ctx.shaft_hz_given))
        parts.append(_img(plots.to_png(fig), "Band scan (monitor.analysis.bandscan): each family's envelope "
                          "evidence in every band of a fixed tree; a family below the dashed line shows in no band more "
                          "than lines of nothing in particular do.", figure_id=f"bandscan-{index}"))
    units = sec.details.get("units", "m/s²")
    fig, _ = plots.amplitude_spectrum(sec.x, sec.fs, units=units, title="Spectrum of the raw signal")
    parts.append(_img(plots.to_png(fig), "Raw amplitude spectrum (Hann window, amplitude-calibrated)."))
    fig, _ = plots.waveform(sec.x, sec.fs, units=units)
    parts.append(_img(plots.to_png(fig), "Waveform excerpt."))
    fig, _ = plots.spectrogram(sec.x, sec.fs, band_hz=d.band_hz)
    parts.append(_img(plots.to_png(fig), "Spectrogram."))
    if sec.trend and sec.trend.get("t_s"):
        t = np.asarray(sec.trend["t_s"])
        series = {k: np.asarray(v, dtype=float) for k, v in sec.trend["series"].items()}
        fig, _ = plots.trend(t, {k: v for k, v in series.items() if k == "confidence"}, title="Confidence over time",
                             ylabel="confidence", ylim=(0.0, 1.05))
        parts.append(_img(plots.to_png(fig), "Trend of the verdict's confidence, window by window."))
        rest = {k: v for k, v in series.items() if k != "confidence"}
        if rest:
            fig, _ = plots.trend(t, rest, title="Severity index and fault-line SNRs over time", ylabel="value")
            parts.append(_img(plots.to_png(fig), "Trend of the severity index and each family's strongest line SNR."))
    if sec.alerts or sec.trend:
        t0 = sec.details.get("t0_ns", sec.alerts[0]["time_ns"] if sec.alerts else 0)
        span = None
        if sec.trend and sec.trend.get("t_s"):
            span = (min(sec.trend["t_s"]) - 0.5, max(sec.trend["t_s"]) + 0.5)
        fig, _ = plots.alert_timeline(sec.alerts, t0, span_s=span)
        parts.append(_img(plots.to_png(fig), "Alert timeline (state changes of the alert engine)."))
    facts = {"bearing": sec.details.get("bearing", ""), "geometry": sec.details.get("geometry", ""),
             "shaft speed": f"{d.shaft_hz:.3f} Hz ({d.shaft_hz * 60:.1f} rpm), given {d.shaft_hz_given:.3f} Hz"
             if d.shaft_hz else "", "sample rate": f"{sec.fs:g} Hz", "record": f"{sec.x.size / sec.fs:.2f} s",
             "sensor": sec.details.get("sensor", ""), "source": sec.details.get("source", ""),
             "models": ", ".join(f"{k} {v}" for k, v in d.model_versions.items())}
    rows = "".join(f"<tr><th>{html.escape(k)}</th><td>{html.escape(str(v))}</td></tr>" for k, v in facts.items() if v)
    parts.append(f'<h3>Configuration</h3><table class="facts">{rows}</table></section>')
    return "".join(parts)


def render(sections: list[BearingSection], *, title: str, subtitle: str = "", extra_html: str = "") -> str:
    made = _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    summary = "".join(
        f"<tr><td><a href='#bearing-{i}'>{html.escape(s.title)}</a></td><td>{html.escape(s.diagnosis.fault)}</td>"
        f"<td>{100 * s.diagnosis.confidence:.0f} %</td><td>{html.escape(s.diagnosis.severity)}</td></tr>"
        for i, s in enumerate(sections))
    body = "".join(bearing_html(s, i) for i, s in enumerate(sections))
    return (f'<!doctype html><html lang="en"><head><meta charset="utf-8">'
            f'<meta name="viewport" content="width=device-width, initial-scale=1">'
            f"<title>{html.escape(title)}</title><style>{CSS}</style></head><body>"
            f"<header><h1>{html.escape(title)}</h1><p>{html.escape(subtitle)} · made {made} by bearing-monitor</p></header>"
            f'<main><section><h2>Summary</h2><table><thead><tr><th>bearing</th><th>verdict</th><th>confidence</th>'
            f"<th>severity</th></tr></thead><tbody>{summary}</tbody></table></section>{body}{extra_html}</main></body></html>")


def file_section(path: str | Path, *, geometry, shaft_hz: float | None, fs: float | None, channel=None,
                 title: str | None = None) -> BearingSection:
    """Diagnose one channel of a file `diagnose` reads and gather what the report shows."""
    from monitor.analysis.diagnosis import DiagnosisConfig, analyse
    from monitor.analysis.pipeline import analyse_window
    from monitor.io.readers import read_recording
    from simulator.errors import InputError

    rec = read_recording(path, channel=channel, fs=fs)
    if shaft_hz is None:
        if rec.rpm is None:
            raise InputError(f"{path}: no speed in the file; give --rpm or --shaft-hz")
        shaft_hz = rec.rpm / 60.0
    # The verdict `diagnose` gives for the same file: the fused pipeline (envelope + RSM + classifiers).
    d = analyse_window(rec.samples, rec.fs, geometry, shaft_hz, units=rec.metadata.get("units", "m/s^2"),
                       provenance={"source": str(path), "channel": rec.channel})
    ctx = analyse(rec.samples, rec.fs, geometry, float(shaft_hz), DiagnosisConfig()) if d.fault != "unknown" else None
    return BearingSection(
        title=title or f"{Path(path).name} · {rec.channel}", diagnosis=d, x=np.asarray(rec.samples, dtype=float),
        fs=rec.fs, context=ctx,
        details={"bearing": geometry.name, "geometry": geometry.describe(), "source": str(path),
                 "sensor": rec.metadata.get("sensor", ""), "units": rec.metadata.get("units", "m/s²")})


def write_report(out: str | Path, sections: list[BearingSection], *, title: str, subtitle: str = "") -> Path:
    out = Path(out)
    out.write_text(render(sections, title=title, subtitle=subtitle), encoding="utf-8")
    return out


def finite(v: float) -> float | None:
    return v if isinstance(v, (int, float)) and math.isfinite(v) else None
