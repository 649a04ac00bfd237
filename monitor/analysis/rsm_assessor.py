"""The response-surface assessor: the rig's fitted surfaces as evidence in `monitor.analysis.diagnosis`.

Use: ``diagnose_signal(x, fs, geometry, shaft_hz, assessors=[RsmAssessor()])``. For the window at its
refined speed, each hypothesis (healthy, outer race, inner race, ball) predicts the responses of the DOE
(``models.rigdoe``: the spectrum peak of the channel and, on the load direction, the squared-envelope lines
at BPFO, BPFI, 2·BSF); ``models.rigsurface.rsm_evidence`` turns the residuals into χ²_h.

Score (log-odds against healthy, nats, as `monitor.analysis.diagnosis.Assessment` wants):
−(χ²_f − χ²_healthy)/(2·T) with T = max(1, χ²_min/k), k the number of responses: the Gaussian log-likelihood ratio, tempered by the
best hypothesis's reduced χ² so that a window no surface explains well (a different machine, an unmodelled
fault) carries proportionally less weight; then clipped to ±``max_score`` nats, because the surfaces'
residual s.d. is that of the rig's DOE, not of the field. ``cage`` gets no opinion (0).

A window that *no* hypothesis explains — reduced χ² of the best one, χ²_min/k, above ``max_reduced_chi2``
(10: the best hypothesis misses every response by √10 ≈ 3 residual s.d. on average) — is not a machine the
surfaces describe, and the assessor abstains. Measured: the paper's eight trials on the rig's own
configuration give 1.0–4.7 (1 s and 2 s windows; 7.9 and 26 for the ball trials at 2 s, twice the DOE's
window), held-out recordings of the randomised training design (other loads, sensor gains and resonances,
machine background) 16–590; without the rule the RSM turned 8 of 9 such healthy bearings into faults
(`bearing-monitor evaluate`, section 5).

When it applies (else ``scores`` is empty, i.e. no opinion, and ``notes`` says why): the speed inside the
surfaces' range (1000–5000 rpm for the shipped bundle), the bundle's bearing (``kankar2011``), a sample
rate above twice the top of the envelope band, the signal in g (``scale_to_g`` converts) and the sensor
chain the bundle was fitted for (the rig's sensor path). Outside them the amplitudes mean something else.
"""
from __future__ import annotations

import math

from monitor.analysis.diagnosis import AnalysisContext, Assessment

VERSION = "2"


class RsmAssessor:
    """Assessor (monitor.analysis.diagnosis protocol) comparing a window's response amplitudes with the surfaces.

    Parameters
    ----------
    surfaces : models.rigsurface.RigSurfaces, optional (default: the shipped bundle)
    axis : ``"vertical"`` if the channel is the load direction (x; envelope lines available) or
        ``"horizontal"`` (y; spectrum peak only).
    scale_to_g : factor from the signal's units to g (9.80665 m/s² = 1 g: use 1/9.80665 for m/s²).
    sensor : whether the channel went through a sensor path like the bundle's (checked against it).
    weight : multiplier of the scores in the fusion.
    max_score : clip of each score, nats.
    max_reduced_chi2 : above this reduced χ² of the best hypothesis the assessor abstains (module docstring).
    """

    name = "rsm"
    #: The response surface may take a fault the envelope detected down to healthy
    #: (`monitor.analysis.diagnosis.fuse`).
    clears = True

    def __init__(self, surfaces=None, *, axis: str = "vertical", scale_to_g: float = 1.0, sensor: bool = True,
                 weight: float = 1.0, max_score: float = 20.0, max_reduced_chi2: float = 10.0):
        from models.rigsurface import load_bundle

        self.surfaces = surfaces if surfaces is not None else load_bundle()
        self.axis = axis
        self.scale_to_g = float(scale_to_g)
        self.sensor = bool(sensor)
        self.weight = float(weight)
        self.max_score = float(max_score)
        self.max_reduced_chi2 = float(max_reduced_chi2)
        created = self.surfaces.model_card.get("package_versions", {}).get("bearing-monitor", "?")
        self.version = f"{VERSION}/bundle-{created}"

    def __call__(self, ctx: AnalysisContext) -> Assessment:
        from models.rigdoe import responses_from_rfft
        from models.rigsurface import applicability, rsm_evidence
        from simulator.errors import InputError

        rpm = ctx.shaft_hz * 60.0
        reasons = applicability(self.surfaces, rpm=rpm, fs=ctx.fs, sensor=self.sensor, bearing=ctx.geometry.name)
        if reasons:
            return Assessment(assessor=self.name, version=self.version, scores={},
                              notes={"applicable": False, "reasons": reasons})
        try:
            # From the window's own spectrum (rfft of the mean-free record): the same code the DOE measured
            # its responses with (`models.rigdoe.measure_channel`), no second transform.
            measured = responses_from_rfft(ctx.spectrum, ctx.x.size, ctx.fs, rpm, ctx.geometry, sensor=self.sensor,
                                           axis=self.axis, scale=self.scale_to_g)
        except InputError as exc:
            return Assessment(assessor=self.name, version=self.version, scores={},
                              notes={"applicable": False, "reasons": [str(exc)]})
        ev = rsm_evidence(self.surfaces, measured, rpm=rpm, fs=ctx.fs, sensor=self.sensor, bearing=ctx.geometry.name)
        if not ev["applicable"]:
            return Assessment(assessor=self.name, version=self.version, scores={},
                              notes={"applicable": False, "reasons": ev["reasons"]})
        hyp = ev["hypotheses"]
        k = len(ev["responses_used"])
        chi_min = min(h["chi2"] for h in hyp.values())
        temper = max(1.0, chi_min / k)
        scores = {}
        for fault in ("outer_race", "inner_race", "ball"):
            s = -(hyp[fault]["chi2"] - hyp["healthy"]["chi2"]) / (2.0 * temper)
            scores[fault] = float(max(-self.max_score, min(self.max_score, s)))
        notes = {
            "applicable": True, "best": ev["best"], "temper": temper, "responses_used": ev["responses_used"],
            "chi2": {h: round(v["chi2"], 3) for h, v in hyp.items()},
            "support": {h: v["support"] for h, v in hyp.items()},
            "width_mm": {h: v["width_mm"] for h, v in hyp.items() if "width_mm" in v},
            "responses": {h: v["responses"] for h, v in hyp.items()},
        }
        if temper > self.max_reduced_chi2:
            return Assessment(assessor=self.name, version=self.version, scores={}, notes={
                **notes, "applicable": False, "reasons": [
                    f"no hypothesis explains the window (reduced chi2 of the best, {ev['best']}, is {temper:.1f} > "
                    f"{self.max_reduced_chi2:g}): not the machine the surfaces were fitted on"]})
        if not all(math.isfinite(v) for v in scores.values()):  # a surface without residual s.d.
            return Assessment(assessor=self.name, version=self.version, scores={},
                              notes={"applicable": False, "reasons": ["non-finite RSM score"], **notes})
        return Assessment(assessor=self.name, version=self.version, scores=scores, notes=notes)
