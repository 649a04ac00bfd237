"""The live page's snapshot of a running daemon (`monitor.gateway.livepage` documents its shape).

Each bearing's latest envelope spectrum is computed here, on request, from the last window the daemon
analysed (kept by reference, no copy), and cached until the next window: the page costs one envelope
analysis per bearing per window at most, and nothing at all while nobody looks.
"""
from __future__ import annotations

import threading
from typing import Any

import numpy as np

# Points of the spectrum sent to the browser: enough for a sharp line at 1 px on a phone or a laptop.
MAX_POINTS = 1500


class LiveState:
    """Builds snapshots of a `monitor.gateway.daemon.Daemon` for `monitor.gateway.livepage.LivePage`."""

    def __init__(self, daemon) -> None:
        self.daemon = daemon
        self._lock = threading.Lock()
        self._cache: dict[str, tuple[int, dict]] = {}

    def _spectrum(self, bearing_path: str, window, shaft_hz: float) -> dict:
        from monitor.analysis.diagnosis import DiagnosisConfig, analyse

        with self._lock:
            hit = self._cache.get(bearing_path)
            if hit and hit[0] == window.t_end_ns:
                return hit[1]
        ctx = analyse(window.samples, window.fs, window.bearing.bearing_geometry, shaft_hz, DiagnosisConfig())
        f, a = ctx.ses.freqs_hz, ctx.ses.amplitude
        fr = ctx.freqs
        f_max = min(float(f[-1]), 4.5 * max(fr.bpfo, fr.bpfi, fr.two_bsf))
        keep = f <= f_max
        f, a = f[keep], a[keep]
        step = max(1, int(np.ceil(f.size / MAX_POINTS)))
        if step > 1:  # max per group: decimating a line spectrum must not drop its lines
            m = f.size // step * step
            f = f[:m:step]
            a = a[:m].reshape(-1, step).max(axis=1)
        out = {"spectrum": {"freq_hz": f.round(3).tolist(), "amplitude": a.tolist()},
               "frequencies": {"bpfo": fr.bpfo, "bpfi": fr.bpfi, "two_bsf": fr.two_bsf, "ftf": fr.ftf},
               "shaft_hz": ctx.shaft_hz}
        with self._lock:
            self._cache[bearing_path] = (window.t_end_ns, out)
        return out

    def snapshot(self) -> dict[str, Any]:
        d = self.daemon
        status = d.status()
        states = {f"{s.site}/{s.machine}/{s.bearing}": s for s in d.engine.snapshot()}
        bearings = []
        for path, (window, shaft_hz) in sorted(d.last_windows.items()):
            _, site, machine, bearing = path.split("/")[:4]
            st = states.get(f"{site}/{machine}/{bearing}")
            last = d.last_diagnosis.get(f"{path}/{window.axis}", {})
            entry = {"id": f"{machine}/{bearing}", "state": st.state if st else "unknown",
                     "fault": last.get("fault", "unknown"), "confidence": last.get("confidence") or 0.0,
                     "severity": last.get("severity", "unknown"), "time_ns": window.t_end_ns}
            try:
                if shaft_hz:
                    entry.update(self._spectrum(path, window, float(shaft_hz)))
            except Exception as exc:  # a window the analysis refused (sensor fault): show the verdict only
                entry["spectrum_error"] = str(exc)
            bearings.append(entry)
        keep = ("state", "uptime_s", "transport", "blocks_in", "blocks_dropped", "sequence_gaps")
        return {"gateway": status["gateway"], "site": status["site"], "uptime_s": status["uptime_s"],
                "status": {k: status[k] for k in keep if k in status}
                | {"windows_analysed": status["counters"]["windows_analysed"],
                   "recording": (status.get("recording") or {}).get("path") or "off"},
                "bearings": bearings, "alerts": list(d.recent_alerts)}
