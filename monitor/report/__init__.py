"""Pictures and pages for people: every figure (matplotlib, PNG), the HTML reports, the rig's studies.

* `plots` — every figure of the project, with one look (colours, fonts, the fault-family colours);
* `report` — `bearing-monitor report` of files: one self-contained HTML page;
* `report_recording` — the report of a recording: its metadata, its recorded trend and alerts, and a
  re-analysis of its last window;
* `rig_studies` — the studies behind docs/rig.md
  (``python -m monitor.report.rig_studies convergence|trials DIR``).

May import: `simulator`, `monitor.dsp`, the shared vocabulary (`keys`, `wire`), `monitor.condition`,
`monitor.analysis` and `monitor.io`: a report is made from files and results, never from a running daemon,
so never the gateway or the transports, nor cli. Checked by tests/test_architecture.py.
"""
from monitor import lazy_exports

#: The names the room exports, by the module that defines them; each module is imported on first use.
EXPORTS = {
    "plots": ("FAMILY_COLOURS", "convergence_plot", "rig_plots", "surface_plots", "to_png", "trend_panels"),
    "report": ("BearingSection", "file_section", "write_report"),
    "report_recording": ("recording_sections",),
}
__all__ = [name for names in EXPORTS.values() for name in names]
__getattr__, __dir__ = lazy_exports(__name__, EXPORTS)
