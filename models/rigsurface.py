"""The fitted response surfaces of the virtual rig, and their use as evidence in a diagnosis.

Defect type is a categorical factor (healthy, outer race, inner race, ball). It enters as one surface per
type: for a defect type, a full second-order surface in spall width S (mm) and speed D (rpm),
S, D, S·D, S², D²; for the healthy bearing, D and D². This is the model with the categorical factor
crossed with every numeric term (what a statistics package fits for a categorical factor at full
interaction), with a residual variance per type instead of a pooled one. Responses are modelled as
log10 (they span three to five decades across types; PAPER.md's R1/R2 scale is g RMS).

Evidence (``rsm_evidence``): for a measured window at a known speed, each hypothesis predicts every
response; the standardised residual z_r = (log10 measured − log10 predicted)/s_r, s_r the surface's residual
standard deviation, gives χ²_h = Σ_r z_r² (for a defect type, minimised over the spall width inside the
fitted range). The smallest χ² is the best-supported hypothesis; exp(−χ²/2), normalised, is reported as
a relative support. It applies only inside the surfaces' validity: the speed within the fitted range, the
same bearing, sample rate able to hold the envelope band, the same sensor chain; otherwise
``applicable`` is False with the reason, and the caller must leave the evidence out.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from models.doe import Factor
from models.rsm import FittedSurface, fit_surface
from models.terms import INTERCEPT
from simulator.errors import InputError

BUNDLE_SCHEMA = "bearing-monitor.rsm-bundle/1"
SHIPPED = Path(__file__).with_name("data") / "rig_rsm.json"
HYPOTHESES = {"healthy": None, "outer_race": "A", "inner_race": "B", "ball": "C"}
DEFECT_TERMS = "S,D,S*D,S^2,D^2"
HEALTHY_TERMS = "D,D^2"


def fit_bundle(table: Mapping[str, np.ndarray], responses: Sequence[str], *, conditions: Mapping,
               data_source: str = "", design: str = "") -> dict:
    """One log10 surface per (hypothesis, response) from a type × width × speed DOE table.

    ``table``: columns A, B, C (spall widths, mm, 0 absent; at most one non-zero per run), D (rpm) and the
    responses. Returns the bundle (a JSON-ready dict) with its model card; ``load_bundle`` reads it back.
    """
    A, B, C, D = (np.asarray(table[k], float) for k in "ABCD")
    if np.any((A > 0).astype(int) + (B > 0) + (C > 0) > 1):
        raise InputError("the per-type surfaces need one defect at a time per run")
    healthy = (A == 0) & (B == 0) & (C == 0)
    d_factor = Factor("D", float(D.min()), float(D.max()), "rpm", "rotor speed")
    surfaces: dict[str, dict] = {}
    summary: dict[str, dict] = {}
    for hyp, col in HYPOTHESES.items():
        if col is None:
            sel, terms = healthy, HEALTHY_TERMS
            cols = {"D": D[sel]}
            factors = [d_factor]
        else:
            w = np.asarray(table[col], float)
            sel, terms = w > 0, DEFECT_TERMS
            cols = {"S": w[sel], "D": D[sel]}
            factors = [Factor("S", float(w[sel].min()), float(w[sel].max()), "mm", f"{hyp} spall width"), d_factor]
        if not np.any(sel):
            raise InputError(f"no runs for hypothesis {hyp}")
        surfaces[hyp] = {}
        summary[hyp] = {}
        for r in responses:
            s = fit_surface({**cols, r: np.asarray(table[r], float)[sel]}, r, terms, factors, transform="log10",
                            data_source=data_source)
            surfaces[hyp][r] = s.to_dict()
            lof = s.anova.get("Lack of fit", {})
            summary[hyp][r] = {"r2": s.r2, "adj_r2": s.adj_r2, "pred_r2": s.pred_r2, "sd_log10": s.std_dev,
                               "model_F": s.anova["Model"]["F"], "model_p": s.anova["Model"]["p"],
                               "lack_of_fit_p": lof.get("p"), "n_runs": s.n_runs}
    from models.rsm import _versions

    card = {
        "model": "virtual-rig response surfaces: one log10 second-order surface per defect type and response",
        "design": design, "data_source": data_source, "responses": list(responses),
        "terms": {"healthy": HEALTHY_TERMS, "defect types": DEFECT_TERMS},
        "factor_ranges": {"S_mm": [float(min(x[x > 0].min() for x in (A, B, C) if np.any(x > 0))),
                                   float(max(A.max(), B.max(), C.max()))],
                          "D_rpm": [float(D.min()), float(D.max())]},
        "conditions": dict(conditions),
        "anova_summary": summary,
        "valid_inside": "the speed range and spall widths above, the rig's bearing, parameters and sensor chain "
                        "under 'conditions'; a real machine needs its own DOE (its housing and sensor differ)",
        "caveats": [
            "deterministic simulation: replicates differ only by the simulated sensor noise, so pure error is "
            "that noise and the lack-of-fit test measures how far a second-order polynomial is from the rig",
            "p-values of a computer experiment are descriptive: the runs are not a random sample",
        ],
        "package_versions": _versions(),
    }
    return {"schema": BUNDLE_SCHEMA, "hypotheses": list(HYPOTHESES), "responses": list(responses),
            "conditions": dict(conditions), "surfaces": surfaces, "model_card": card}


class RigSurfaces:
    """A loaded bundle: ``surface(hypothesis, response)`` → FittedSurface, and the conditions of validity."""

    def __init__(self, bundle: Mapping):
        if not isinstance(bundle, Mapping) or bundle.get("schema") != BUNDLE_SCHEMA:
            raise InputError(f"not a rig surface bundle (schema {BUNDLE_SCHEMA!r})")
        try:
            self.responses = list(bundle["responses"])
            self.conditions = dict(bundle["conditions"])
            self.model_card = dict(bundle.get("model_card", {}))
            self._s = {h: {r: FittedSurface.from_dict(bundle["surfaces"][h][r]) for r in self.responses}
                       for h in HYPOTHESES}
            # Asked twice a window (`applicability`): a min/max over the fitted runs, done once.
            self._speed_range = tuple(self._s["healthy"][self.responses[0]].factor_ranges["D"])
        except (KeyError, TypeError) as exc:
            raise InputError(f"malformed rig surface bundle: {exc}") from None
        self._plans: dict[tuple, _EvidencePlan] = {}

    def surface(self, hypothesis: str, response: str) -> FittedSurface:
        return self._s[hypothesis][response]

    def evidence_plan(self, hypothesis: str, responses: Sequence[str], n_width: int) -> "_EvidencePlan":
        """What `rsm_evidence` needs of the hypothesis's surfaces of ``responses`` that no window changes
        (its width grid of ``n_width`` points, the coefficients, the design matrix's speed-free columns),
        worked out on first use and kept: every window asks for the same ones."""
        key = (hypothesis, tuple(responses), int(n_width))
        plan = self._plans.get(key)
        if plan is None:  # a race between analysis threads only computes the same plan twice
            surfs = [self.surface(hypothesis, r) for r in responses]
            widths = None if HYPOTHESES[hypothesis] is None else np.linspace(*self.width_range_mm(hypothesis), n_width)
            plan = self._plans[key] = _EvidencePlan(surfs, widths)
        return plan

    @property
    def speed_range_rpm(self) -> tuple[float, float]:
        return self._speed_range

    def width_range_mm(self, hypothesis: str) -> tuple[float, float]:
        return tuple(self._s[hypothesis][self.responses[0]].factor_ranges["S"])


def load_bundle(path=None) -> RigSurfaces:
    """Load a bundle (default: the shipped ``models/data/rig_rsm.json``). Plain JSON; no code runs."""
    p = Path(path) if path is not None else SHIPPED
    try:
        return RigSurfaces(json.loads(p.read_text(encoding="utf-8")))
    except OSError as exc:
        raise InputError(f"cannot read rig surfaces {p}: {exc.strerror or exc}") from None
    except json.JSONDecodeError as exc:
        raise InputError(f"{p} is not JSON: {exc}") from None


def applicability(surfaces: RigSurfaces, *, rpm: float, fs: float | None = None, sensor: bool | None = None,
                  bearing: str | None = None) -> list[str]:
    """Reasons the surfaces do not apply to a window ([] if they do)."""
    reasons = []
    lo, hi = surfaces.speed_range_rpm
    if not (lo <= rpm <= hi):
        reasons.append(f"speed {rpm:g} rpm is outside the surfaces' range {lo:g} … {hi:g} rpm")
    c = surfaces.conditions
    if fs is not None and "envelope_band_hz" in c and fs <= 2 * c["envelope_band_hz"][1]:
        reasons.append(f"sample rate {fs:g} Hz cannot hold the envelope band {c['envelope_band_hz']} Hz")
    if sensor is not None and "sensor" in c and bool(sensor) != bool(c["sensor"]):
        reasons.append("fitted on the " + ("sensor-path" if c["sensor"] else "rotor") + " acceleration, "
                       "the window is the " + ("sensor-path" if sensor else "rotor") + " one")
    if bearing is not None and c.get("bearing") and bearing != c["bearing"]:
        reasons.append(f"fitted for bearing {c['bearing']}, not {bearing}")
    return reasons


class _EvidencePlan:
    """One hypothesis's surfaces of the responses used, prepared for evaluation at a window's speed.

    The prediction of every response at every grid width S (mm) and the window's speed D (rpm), log10
    scale, shape (n, k): ``FittedSurface.design_matrix`` of the points {S: widths, D: rpm} times the
    coefficient columns, as `predict_model_scale` computes it but for all k responses in one product when
    they share one design matrix (every response of a hypothesis does). Of that matrix, the intercept and
    the terms of S alone depend only on the fitted coding and the width grid and are computed here once;
    the terms with D (D, S·D, D²) are computed per window, by the same `Term.column` on the same coded
    values, so the matrix and its product are the same numbers (bit for bit) as building it whole.
    """

    def __init__(self, surfs: Sequence[FittedSurface], widths: np.ndarray | None):
        self.surfs = list(surfs)
        self.widths = widths  # mm, None for the healthy hypothesis (no width)
        self.n = 1 if widths is None else len(widths)
        self.sd = np.array([s.std_dev if s.std_dev else float("nan") for s in surfs])  # residual s.d., log10
        self.coefficients = _shared_coefficients(surfs)  # (p, k), or None: evaluated one surface at a time
        if self.coefficients is None:
            return
        s0 = surfs[0]
        given = ["D"] if widths is None else ["S", "D"]
        if "D" not in s0.model_factors or not set(s0.model_factors) <= set(given):
            raise InputError(f"rig surfaces over {s0.model_factors}; evidence gives values of {given}")
        self._speed = s0.factor_map["D"]
        self._coded = {} if widths is None else {"S": s0.factor_map["S"].to_coded(widths)}
        terms = (INTERCEPT, *s0.terms)
        self._template = np.empty((self.n, len(terms)))  # C order, as model_matrix's column_stack
        self._with_speed = []  # (column, term) filled per window
        for j, t in enumerate(terms):
            if "D" in t.factors:
                self._with_speed.append((j, t))
            else:
                self._template[:, j] = t.column(self._coded, self.n)

    def predict(self, rpm: float) -> np.ndarray:
        """Log10 predictions at the widths and ``rpm``, shape (n, k)."""
        if self.coefficients is None:
            pts = {"D": np.full(self.n, float(rpm))}
            if self.widths is not None:
                pts["S"] = self.widths
            return np.column_stack([s.predict_model_scale(pts) for s in self.surfs])
        # The speed coded as design_matrix codes it (a 1-element array: every grid point has it), and
        # each of its terms broadcast over the grid (S·D: the coded widths times it, in Term.column's order).
        coded = {**self._coded, "D": self._speed.to_coded(np.array([float(rpm)]))}
        X = self._template.copy()
        for j, t in self._with_speed:
            X[:, j] = t.column(coded, self.n)
        return X @ self.coefficients


def _shared_coefficients(surfs: Sequence[FittedSurface]) -> np.ndarray | None:
    """The coded coefficients of ``surfs`` as columns, shape (p, len(surfs)), if they share one design
    matrix (every response of one hypothesis does); None if they do not."""
    if all(s.design_key == surfs[0].design_key for s in surfs):
        return np.column_stack([s.coefficients for s in surfs])
    return None


def rsm_evidence(surfaces: RigSurfaces, measured: Mapping[str, float], *, rpm: float, fs: float | None = None,
                 sensor: bool | None = None, bearing: str | None = None, n_width: int = 61) -> dict:
    """How well each hypothesis's surfaces explain the measured responses at this speed.

    Parameters
    ----------
    measured : response name → measured value (same definitions as the DOE: models.rigdoe.measure_responses).
    rpm : shaft speed of the window.
    fs, sensor, bearing : the window's sample rate, sensor chain and bearing name, checked against the
        surfaces' conditions when given.
    n_width : grid points over each defect type's width range for the best-fitting width.

    Returns {"applicable": bool, "reasons": [...], "best": hypothesis or None, "hypotheses": {h: {"chi2",
    "support", "width_mm" (defects), "responses": {r: {"measured", "predicted", "z"}}}}}.
    """
    reasons = applicability(surfaces, rpm=rpm, fs=fs, sensor=sensor, bearing=bearing)
    used = [r for r in surfaces.responses if r in measured]
    if not used:
        reasons.append(f"none of the responses {surfaces.responses} was measured")
    bad = [r for r in used if not (np.isfinite(measured[r]) and measured[r] > 0)]
    if bad:
        reasons.append(f"responses {bad} are not positive finite numbers (log10 surfaces)")
    if reasons:
        return {"applicable": False, "reasons": reasons, "best": None, "hypotheses": {}}
    log_measured = np.array([math.log10(measured[r]) for r in used])
    out = {}
    for hyp in HYPOTHESES:
        plan = surfaces.evidence_plan(hyp, used, n_width)
        pred = plan.predict(rpm)  # (n points, n responses), log10 scale
        z = (log_measured - pred) / plan.sd  # standardised residuals, (n points, n responses)
        chi2 = sum(zr ** 2 for zr in z.T)  # a Python sum over the responses, in their order
        k = int(np.argmin(chi2))
        entry = {"chi2": float(chi2[k]), "responses": {
            r: {"measured": float(measured[r]), "predicted": float(s.inverse_transform(pred[k, j])),
                "z": float(z[k, j])} for j, (r, s) in enumerate(zip(used, plan.surfs))}}
        if plan.widths is not None:
            entry["width_mm"] = float(plan.widths[k])
        out[hyp] = entry
    chis = np.array([out[h]["chi2"] for h in out])
    w = np.exp(-(chis - chis.min()) / 2)
    for h, v in zip(out, w / w.sum()):
        out[h]["support"] = float(v)
    best = min(out, key=lambda h: out[h]["chi2"])
    return {"applicable": True, "reasons": [], "best": best, "hypotheses": out, "responses_used": used}
