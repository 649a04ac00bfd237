"""The analysis of one window: the samples of one channel → one `Diagnosis` (fault, confidence, evidence).

* `diagnosis` — the envelope diagnosis (`diagnose_signal`, `analyse`) and the assessor hook the other parts
  plug into (`Assessment`, `fuse`); the `Diagnosis` result type;
* `fusion` — the fused verdict: envelope matching + response-surface residuals + classifier probabilities;
* `rsm_assessor` — the rig's fitted response surfaces as evidence (`RsmAssessor`);
* `order_diagnosis` — the same diagnosis in the shaft-angle (order) domain, for a varying speed;
* `bandscan` — the diagnosis's band search shown family by family (`diagnose --band-scan`, the report);
* `pipeline` — what every entry point runs: `analyse_window`; `analyse_and_measure` for the daemon's workers.

May import: `simulator`, `monitor.dsp`, `models` (the fitted artifacts, loaded on first use) and
`monitor.condition` (the window's condition values in `pipeline.analyse_and_measure`). Never the gateway,
the transports, io, report or cli: the analysis takes arrays and returns results; where the samples come
from and where a verdict goes is for the rooms above it. Checked by tests/test_architecture.py.
"""
from monitor import lazy_exports

#: The names the room exports, by the module that defines them; each module is imported on first use.
EXPORTS = {
    "diagnosis": ("FAULTS", "AnalysisContext", "Assessment", "Assessor", "Diagnosis", "DiagnosisConfig",
                  "EnvelopeAssessor", "Evidence", "Frequencies", "analyse", "diagnose_block", "diagnose_signal",
                  "fuse"),
    "fusion": ("PARTS", "ClassifierAssessor", "fused_diagnosis", "shipped_classifier", "shipped_rsm"),
    "rsm_assessor": ("RsmAssessor",),
    "order_diagnosis": ("ShaftSpeed", "diagnose_auto", "diagnose_orders", "shaft_speed"),
    "bandscan": ("BandScan", "band_scan"),
    "pipeline": ("analyse_and_measure", "analyse_window", "warm_up"),
}
__all__ = [name for names in EXPORTS.values() for name in names]
__getattr__, __dir__ = lazy_exports(__name__, EXPORTS)
