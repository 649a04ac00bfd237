"""The DOE on the virtual rig, the shipped per-type surfaces, and their evidence for a diagnosis.

Analytic truth for the responses (a tone's RMS at its bin, an AM tone's squared-envelope line), the cache,
the shipped artifact against a refit of the shipped table and against fresh rig runs, and the separation the
issue asks for: healthy vs outer-race spall at 5000 rpm, where BPFO equals the healthy VC line.
"""
import json
import math

import numpy as np
import pytest

from models import rigdoe
from models.doe import kankar2011_design
from models.rigsurface import SHIPPED, fit_bundle, load_bundle, rsm_evidence
from models.rsm import PACKAGED_TABLES, read_table
from simulator.defects import Defect
from simulator.kinematics import defect_frequencies
from simulator.params import RigParameters, SensorPath
from simulator.rig import simulate

FS = 25600.0
SHIPPED_TABLE = PACKAGED_TABLES["table4"].with_name("rig_doe.csv")


def test_peak_response_is_the_rms_of_a_tone():
    t = np.arange(int(FS)) / FS                      # 1 s: 1 Hz bins, 300 Hz exactly on a bin
    x = np.column_stack([0.01 * np.sin(2 * np.pi * 120 * t), 0.2 * np.sin(2 * np.pi * 300 * t)])
    r = rigdoe.measure_responses(x, FS, 3000, RigParameters().bearing, sensor=True)
    assert r["horizontal"] == pytest.approx(0.2 / math.sqrt(2), rel=1e-9)  # on-bin Hann: exact
    assert r["vertical"] == pytest.approx(0.01 / math.sqrt(2), rel=1e-9)


def test_envelope_line_of_an_am_tone():
    g = RigParameters().bearing
    bpfo_per_hz = defect_frequencies(g, 1.0).bpfo
    rpm = 60 * 250.0 / bpfo_per_hz                   # BPFO = 250 Hz, on a bin of the 1 s record
    t = np.arange(int(FS)) / FS
    a, m = 0.5, 0.3
    x = a * (1 + m * np.cos(2 * np.pi * 250 * t)) * np.cos(2 * np.pi * 4000 * t)  # carrier in the band
    r = rigdoe.measure_responses(np.column_stack([x, x]), FS, rpm, g, sensor=True)
    # |x_a|² = a²(1 + m cos)², its line at fm has peak amplitude 2·m·a²
    assert r["env_bpfo"] == pytest.approx(2 * m * a * a, rel=1e-6)
    assert r["env_bpfi"] < 1e-6 * r["env_bpfo"]


def test_run_design_on_rig_caches(tmp_path, monkeypatch):
    d = kankar2011_design()
    tab = rigdoe.run_design_on_rig(d, duration_s=0.2, cache_dir=tmp_path, workers=1)
    assert list(tab["D"]) == [1000] * 4 + [5000] * 4 and len(tab["horizontal"]) == 8
    for r in rigdoe.RESPONSES:
        assert np.all(tab[r] > 0)
    assert len(list(tmp_path.glob("*.json"))) == 8

    def boom(job):
        raise AssertionError("simulated although cached")

    monkeypatch.setattr(rigdoe, "_simulate_one", boom)
    again = rigdoe.run_design_on_rig(d, duration_s=0.2, cache_dir=tmp_path, workers=1)
    for r in rigdoe.RESPONSES:
        assert np.array_equal(again[r], tab[r])
    with pytest.raises(AssertionError):  # a different record length is a different run: not cached
        rigdoe.run_design_on_rig(d, duration_s=0.3, cache_dir=tmp_path, workers=1)


def test_shipped_bundle_is_the_fit_of_the_shipped_table():
    shipped = json.loads(SHIPPED.read_text())
    table = read_table(SHIPPED_TABLE)
    refit = fit_bundle(table, shipped["responses"], conditions=shipped["conditions"])
    for h in shipped["hypotheses"]:
        for r in shipped["responses"]:
            a, b = shipped["surfaces"][h][r]["coefficients_coded"], refit["surfaces"][h][r]["coefficients_coded"]
            assert a.keys() == b.keys()
            for k in a:
                assert a[k] == pytest.approx(b[k], rel=1e-9, abs=1e-12)
    card = shipped["model_card"]
    assert {"design", "terms", "factor_ranges", "anova_summary", "package_versions", "conditions"} <= set(card)


@pytest.mark.parametrize("run", [1, 2 * 52 + 1, 2 * 60 + 2])  # healthy 1000 rpm; outer 0.5 mm and ball 2 mm at 5000
def test_shipped_table_matches_the_rig(run):
    # If this fails the rig changed: regenerate with
    #   bearing-monitor rsm run-doe --design type-size-speed --replicates 2 -o models/data/rig_doe.csv \
    #       --artifact models/data/rig_rsm.json
    t = read_table(SHIPPED_TABLE)
    i = run - 1
    rep = int(t["replicate"][i]) - 1
    defects = tuple(Defect(kind=k, width_m=t[c][i] * 1e-3) for c, k in rigdoe.KINDS.items() if t[c][i] > 0)
    p = RigParameters(sensor=SensorPath(seed=rep))
    sim = simulate(p, defects, rpm=float(t["D"][i]), duration_s=1.0, fs=FS, sensor=True)
    got = rigdoe.measure_responses(sim.accel_g, FS, float(t["D"][i]), p.bearing, sensor=True)
    for r in rigdoe.RESPONSES:
        # The table stores 9 significant figures, but re-associated floating point in the compiled rig
        # (e.g. rotation recurrences instead of cos/sin calls) moves responses by ~1e-7 relative. A change
        # of the rig's physics or parameters moves them by far more than 1e-5 (dt alone: 6e-4).
        assert got[r] == pytest.approx(t[r][i], rel=1e-5), (r, got[r], t[r][i])


def _window(defects, rpm, seed=11):
    p = RigParameters(sensor=SensorPath(seed=seed))  # a noise realisation none of the DOE runs used
    sim = simulate(p, defects, rpm=rpm, duration_s=1.0, fs=FS, sensor=True)
    return rigdoe.measure_responses(sim.accel_g, FS, rpm, p.bearing, sensor=True)


def test_rsm_evidence_separates_healthy_from_outer_race_at_5000_rpm():
    b = load_bundle()
    healthy = rsm_evidence(b, _window((), 5000), rpm=5000, fs=FS, sensor=True)
    # 1.25 mm: a width between the design's levels
    outer = rsm_evidence(b, _window((Defect(kind="outer", width_m=1.25e-3),), 5000), rpm=5000, fs=FS, sensor=True)
    assert healthy["applicable"] and outer["applicable"]
    assert healthy["best"] == "healthy" and outer["best"] == "outer_race"
    # Decisive, not marginal: the runner-up's χ² is over 50 times the winner's (measured ~180× and ~340×)
    for e in (healthy, outer):
        chis = sorted(v["chi2"] for v in e["hypotheses"].values())
        assert chis[1] > 50 * max(chis[0], 1.0)
    assert healthy["hypotheses"]["healthy"]["support"] > 0.99


def test_rsm_evidence_other_types_off_design():
    b = load_bundle()
    e = rsm_evidence(b, _window((Defect(kind="inner", width_m=1.25e-3),), 3500), rpm=3500)
    assert e["best"] == "inner_race"
    e = rsm_evidence(b, _window((Defect(kind="ball", width_m=1.75e-3),), 2500), rpm=2500)
    assert e["best"] == "ball"


def test_rsm_evidence_says_when_it_does_not_apply():
    b = load_bundle()
    m = {r: 0.1 for r in rigdoe.RESPONSES}
    e = rsm_evidence(b, m, rpm=6000, fs=8000, sensor=False, bearing="6205")
    assert not e["applicable"] and e["best"] is None
    text = " ".join(e["reasons"])
    assert "6000 rpm is outside" in text and "sample rate" in text and "sensor" in text and "6205" in text
    assert not rsm_evidence(b, {"horizontal": -1.0}, rpm=3000)["applicable"]


def _full_rate_responses(x, fs, rpm, g, band):
    """The response definitions written out the long way: periodic Hann, the band's analytic signal at the
    full rate, its squared envelope's Hann spectrum, the largest bin within ±2 bins of each line."""
    n = x.size
    w = 0.5 - 0.5 * np.cos(2 * np.pi * np.arange(n) / n)
    xm = x - x.mean()
    peak = np.abs(np.fft.rfft(xm * w))[1:].max() * 2 / w.sum() / math.sqrt(2)
    spec = np.fft.fft(xm)
    f = np.fft.fftfreq(n, 1 / fs)
    analytic = np.zeros(n, dtype=complex)
    sel = (f >= band[0]) & (f <= band[1])
    analytic[sel] = 2 * spec[sel]
    e = np.abs(np.fft.ifft(analytic)) ** 2
    amp = np.abs(np.fft.rfft((e - e.mean()) * w)) * 2 / w.sum()
    fa = np.arange(amp.size) * fs / n
    fr = defect_frequencies(g, rpm / 60)
    line = {k: amp[np.abs(fa - f0) <= 2 * fs / n].max() for k, f0 in
            (("env_bpfo", fr.bpfo), ("env_bpfi", fr.bpfi), ("env_2bsf", 2 * fr.bsf))}
    return {"vertical": peak, **line}


@pytest.mark.parametrize("n", [25600, 25599])  # even and odd record lengths
def test_rfft_responses_equal_the_full_rate_definition(n):
    """`measure_channel` (one rfft, three-term Hann kernel, SES at a decimated rate) gives the numbers of
    the definition computed at the full rate: equal up to rounding (1e-9 relative: FFTs of 25600 points
    accumulate ~1e-13, the decimated and full-rate envelopes differ only by rounding)."""
    p = RigParameters(sensor=SensorPath(seed=5))
    sim = simulate(p, (Defect(kind="inner", width_m=1e-3),), rpm=3000, duration_s=1.0, fs=FS, sensor=True)
    x = sim.accel_g[:n, 0]
    got = rigdoe.measure_channel(x, FS, 3000, p.bearing, sensor=True)
    want = _full_rate_responses(x, FS, 3000, p.bearing, rigdoe.ENVELOPE_BAND_HZ[True])
    for k in want:
        assert got[k] == pytest.approx(want[k], rel=1e-9), k


def test_rsm_assessor_measures_from_the_diagnosis_spectrum():
    """The assessor reads the responses off the shared AnalysisContext's spectrum of a channel in m/s²:
    the same numbers as the DOE's `measure_channel` on the record in g (1e-12 relative: a scale applied
    before or after the transform differs by rounding only)."""
    from models.rigdoe import responses_from_rfft
    from monitor.analysis.diagnosis import DiagnosisConfig, analyse
    from simulator.params import G

    p = RigParameters(sensor=SensorPath(seed=5))
    sim = simulate(p, (Defect(kind="outer", width_m=1e-3),), rpm=4000, duration_s=1.0, fs=FS, sensor=True)
    x_ms2 = sim.accel_g[:, 0] * G
    ctx = analyse(x_ms2, FS, p.bearing, 4000 / 60, DiagnosisConfig())
    got = responses_from_rfft(ctx.spectrum, x_ms2.size, FS, 4000, p.bearing, sensor=True, scale=1 / G)
    want = rigdoe.measure_channel(x_ms2 / G, FS, 4000, p.bearing, sensor=True)
    assert got.keys() == want.keys()
    for k in want:
        assert got[k] == pytest.approx(want[k], rel=1e-12), k


def test_surfaces_of_one_hypothesis_predict_together_as_one_by_one():
    # rsm_evidence evaluates all responses of a hypothesis with one design matrix (they share terms and
    # coding), prepared once per bundle; the same numbers as each surface's own predict_model_scale, to
    # rounding (1e-12 relative: one matrix product instead of one per response).
    import json

    from models.rigsurface import HYPOTHESES, SHIPPED, RigSurfaces, _shared_coefficients

    b = load_bundle()
    for hyp in HYPOTHESES:
        surfs = [b.surface(hyp, r) for r in b.responses]
        assert len({s.design_key for s in surfs}) == 1
        plan = b.evidence_plan(hyp, b.responses, 7)
        assert b.evidence_plan(hyp, b.responses, 7) is plan  # prepared once
        for rpm in (3210.0, 1000.0, 3210.0):  # the plan holds nothing of an earlier speed
            p = {"D": np.full(7 if plan.widths is not None else 1, rpm)}
            if plan.widths is not None:
                p["S"] = plan.widths
            alone = np.column_stack([s.predict_model_scale(p) for s in surfs])
            np.testing.assert_allclose(plan.predict(rpm), alone, rtol=1e-12, atol=0)
    # Surfaces with different designs (a hypothesis whose last response has the healthy surface's D-only
    # design, the others S and D) are evaluated one by one.
    data = json.loads(SHIPPED.read_text(encoding="utf-8"))
    r_last = data["responses"][-1]
    data["surfaces"]["outer_race"][r_last] = data["surfaces"]["healthy"][r_last]
    mixed_bundle = RigSurfaces(data)
    mixed = [mixed_bundle.surface("outer_race", r) for r in mixed_bundle.responses]
    assert _shared_coefficients(mixed) is None
    widths = np.linspace(*b.width_range_mm("outer_race"), 7)
    pts = {"S": widths, "D": np.full(7, 3210.0)}
    plan = mixed_bundle.evidence_plan("outer_race", mixed_bundle.responses, 7)
    np.testing.assert_array_equal(plan.widths, widths)
    np.testing.assert_array_equal(plan.predict(3210.0), np.column_stack([s.predict_model_scale(pts) for s in mixed]))
