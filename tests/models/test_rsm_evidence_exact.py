"""The per-window shortcuts of the RSM evidence and the rig responses give the very numbers of the plain
computations (bit for bit), on many speeds, measured values, response subsets and records.

- `rsm_evidence` prepares per hypothesis what no window changes (width grid, coefficients, the design
  matrix's speed-free columns; `RigSurfaces.evidence_plan`). Reference: the design matrix built whole by
  `FittedSurface.design_matrix` at {S: widths, D: rpm} times the coefficient columns, then z and χ² as
  the module docstring defines them. Against each surface's own `predict_model_scale` (one product per
  response instead of one for all) the predictions agree to 1e-12 relative, not bit for bit.
- `peak_from_rfft` and `envelope_lines_from_rfft` against the expressions they replaced (an extended copy
  of the spectrum; the line test over the whole grid).
"""
import math

import numpy as np
import pytest
from scipy import fft as sfft

from models import rigdoe
from models.rigsurface import HYPOTHESES, load_bundle, rsm_evidence
from monitor.dsp.envelope import ses_from_rfft
from simulator.errors import InputError


def reference_hypotheses(b, measured, rpm, n_width=61):
    """rsm_evidence's "hypotheses" from the whole design matrix at the points (see the module docstring)."""
    used = [r for r in b.responses if r in measured]
    out = {}
    for hyp, col in HYPOTHESES.items():
        widths = None if col is None else np.linspace(*b.width_range_mm(hyp), n_width)
        pts = {"D": np.array([rpm])} if col is None else {"S": widths, "D": np.full(n_width, float(rpm))}
        surfs = [b.surface(hyp, r) for r in used]
        pred = surfs[0].design_matrix(pts) @ np.column_stack([s.coefficients for s in surfs])
        z = {r: (math.log10(measured[r]) - pred[:, j]) / s.std_dev for j, (r, s) in enumerate(zip(used, surfs))}
        chi2 = sum(v ** 2 for v in z.values())
        k = int(np.argmin(chi2))
        out[hyp] = {"chi2": float(chi2[k]), "responses": {
            r: {"measured": float(measured[r]), "predicted": float(s.inverse_transform(pred[k, j])),
                "z": float(z[r][k])} for j, (r, s) in enumerate(zip(used, surfs))}}
        if widths is not None:
            out[hyp]["width_mm"] = float(widths[k])
        # Each surface on its own (the general path): the same to rounding, 1e-12 of the size of the
        # polynomial's terms (relative to the value itself it can be more where the terms cancel near 0).
        X = surfs[0].design_matrix(pts)
        for j, s in enumerate(surfs):
            scale = np.abs(X) @ np.abs(s.coefficients)
            assert np.all(np.abs(pred[:, j] - s.predict_model_scale(pts)) <= 1e-12 * scale)
    chis = np.array([out[h]["chi2"] for h in out])
    w = np.exp(-(chis - chis.min()) / 2)
    for h, v in zip(out, w / w.sum()):
        out[h]["support"] = float(v)
    return out


def test_rsm_evidence_is_bit_identical_to_the_whole_design_matrix():
    b = load_bundle()  # one bundle: its prepared plans serve every speed below
    lo, hi = b.speed_range_rpm
    rng = np.random.default_rng(20261217)
    rpms = [lo, hi, 5000.0, 3000.0, 2999.999, 5000 / 60 * 60]
    rpms += list(np.linspace(lo, hi, 97)) + list(rng.uniform(lo, hi, 200))
    subsets = [b.responses, [r for r in b.responses if r != "horizontal"], ["horizontal"], ["vertical", "env_bpfo"]]
    n = 0
    for i, rpm in enumerate(rpms):
        used = subsets[i % len(subsets)]
        # Around a hypothesis's own prediction (small χ²) or anywhere over five decades (large χ²).
        if i % 3:
            measured = {r: float(10 ** rng.uniform(-4, 2)) for r in used}
        else:
            hyp = list(HYPOTHESES)[i % 4]
            pts = {"D": float(rpm), "S": float(rng.uniform(*b.width_range_mm("ball")))}
            measured = {r: float(b.surface(hyp, r).predict(pts)[0] * 10 ** rng.normal(0, 0.05)) for r in used}
        for n_width in ((61, 17) if i % 10 == 0 else (61,)):
            ev = rsm_evidence(b, measured, rpm=float(rpm), fs=25600.0, sensor=True, bearing="kankar2011",
                              n_width=n_width)
            assert ev["applicable"] and ev["responses_used"] == used
            want = reference_hypotheses(b, measured, float(rpm), n_width)
            assert ev["hypotheses"] == want, (rpm, used, n_width)  # exact: == on every float
            assert ev["best"] == min(want, key=lambda h: want[h]["chi2"])
            n += 1
    assert n > 300


def test_evidence_refuses_surfaces_over_other_factors():
    # A healthy hypothesis (no width grid) whose surfaces need the width S: refused, not a KeyError.
    import json

    from models.rigsurface import SHIPPED, RigSurfaces

    data = json.loads(SHIPPED.read_text(encoding="utf-8"))
    data["surfaces"]["healthy"] = data["surfaces"]["outer_race"]
    b = RigSurfaces(data)
    with pytest.raises(InputError, match="evidence gives values of"):
        rsm_evidence(b, {r: 1.0 for r in b.responses}, rpm=3000.0)


def reference_peak(spectrum, n):
    X = np.asarray(spectrum)
    h = X.size - 1
    ext = np.empty(X.size + 2, dtype=complex)
    ext[1:-1] = X
    ext[0] = np.conj(X[1])
    ext[-1] = np.conj(X[n - h - 1])
    w = 0.5 * ext[2:-1] - 0.25 * (ext[1:-2] + ext[3:])
    return float(np.abs(w).max() * (2.0 / (0.5 * n)) / math.sqrt(2.0))


def reference_lines(spectrum, n, fs, band, lines_hz):
    df = fs / n
    ses = ses_from_rfft(spectrum, n, fs, band, f_max_hz=max(lines_hz.values()) + 3.0 * df)
    a = ses.amplitude[::2]
    f = np.arange(a.size) * df
    return {k: float(a[np.abs(f - f0) <= 2.0 * df].max()) for k, f0 in lines_hz.items()}


@pytest.mark.parametrize("n", [25600, 25599, 51200, 64, 65, 1000])
def test_peak_and_envelope_lines_are_bit_identical_to_the_plain_expressions(n):
    rng = np.random.default_rng(n)
    fs = 25600.0
    df = fs / n
    for i in range(40):
        x = rng.standard_normal(n) * 10 ** rng.uniform(-6, 6)
        if i % 2:  # a tone, so that the peak is a line (on or between bins), at the top bins too
            f0 = rng.uniform(0, fs / 2) if i % 4 == 1 else fs / 2 - rng.uniform(0, 3) * df
            x += 50 * np.abs(x).max() * np.sin(2 * np.pi * f0 * np.arange(n) / fs)
        X = sfft.rfft(x - x.mean())
        assert rigdoe.peak_from_rfft(X, n) == reference_peak(X, n)
        if n >= 1000:
            band = (2500.0, 5500.0)
            # Lines on bins, between them, near 0 and at ±2 bins exactly.
            lines = {"a": rng.uniform(1, 600), "b": round(rng.uniform(10, 600) / df) * df + 2 * df,
                     "c": 0.3 * df, "d": rng.uniform(1, 600) + 0.5 * df}
            assert rigdoe.envelope_lines_from_rfft(X, n, fs, band, lines) == reference_lines(X, n, fs, band, lines)
