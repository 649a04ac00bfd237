"""The response-surface fit against independent computations: coefficients by a natural-unit lstsq built here,
partial SS by explicit reduced-model refits, PRESS by brute-force leave-one-out, lack of fit from the
replicates by hand, intervals by the textbook formula; plus refusal, warnings, elimination, JSON round trip.
"""
import json
import math

import numpy as np
import pytest
from scipy import stats

from models.doe import Factor, central_composite, full_factorial
from models.rsm import AliasError, FittedSurface, fit_surface, fit_table, load_surface
from simulator.errors import InputError

FACTORS = [Factor("size_mm", 0.5, 2.0, "mm"), Factor("speed", 1000, 5000, "rpm"), Factor("load", 10, 50, "N")]


def ccd_data(seed=1, noise=0.05):
    """A 3-factor CCD (natural units) with a known quadratic response plus Gaussian noise; 5 centre runs."""
    d = central_composite(FACTORS, "rotatable", centre_points=5)
    nat = d.natural_columns()
    s, v, w = nat["size_mm"], nat["speed"], nat["load"]
    y = 1.0 + 0.8 * s + 4e-4 * v - 0.01 * w + 2e-4 * s * v + 0.3 * s ** 2 - 3e-8 * v ** 2
    y = y + np.random.default_rng(seed).normal(0, noise, len(y))
    return {**nat, "y": y}


def natural_columns(data, names):
    cols = []
    for n in names:
        c = np.ones(len(data["y"]))
        for part in n.split("*"):
            f, _, e = part.partition("^")
            c = c * data[f] ** (int(e) if e else 1)
        cols.append(c)
    return np.column_stack([np.ones(len(data["y"]))] + cols)


def lstsq_equilibrated(X, y):
    """Least squares with each column scaled to unit max first: natural-unit columns span 1 … 2.5e7, and
    unscaled lstsq would lose ~8 digits to that alone (the reference must be better than the tolerance)."""
    scale = np.max(np.abs(X), axis=0)
    b, *_ = np.linalg.lstsq(X / scale, y, rcond=None)
    return b / scale


QUAD = ["size_mm", "speed", "load", "size_mm*speed", "size_mm*load", "speed*load", "size_mm^2", "speed^2", "load^2"]


def test_coefficients_and_predictions_match_a_natural_unit_lstsq():
    data = ccd_data()
    s = fit_surface(data, "y", "quadratic", FACTORS)
    X = natural_columns(data, QUAD)
    b = lstsq_equilibrated(X, data["y"])
    for name, ref in zip(["Intercept"] + QUAD, b):
        # The natural equation comes from the coded fit by polynomial expansion; speed² coefficients are
        # ~1e-8 with columns ~2.5e7, so compare relative to each coefficient's contribution scale.
        scale = np.max(np.abs(natural_columns(data, [name] if name != "Intercept" else [])[:, -1]))
        assert abs(s.coef_natural[name] - ref) * scale <= 1e-9 * np.ptp(data["y"]), name
    assert np.allclose(s.fitted_values, X @ b, rtol=0, atol=1e-10)
    assert np.allclose(s.predict({k: data[k][:3] for k in ("size_mm", "speed", "load")}), (X @ b)[:3], atol=1e-10)


def test_anova_matches_reduced_model_refits_and_scipy():
    data = ccd_data()
    s = fit_surface(data, "y", "quadratic", FACTORS)
    y = data["y"]
    n = len(y)
    # Coded columns built here, independently of the library.
    coded = {f.name: (data[f.name] - f.centre) / f.half_range for f in FACTORS}
    full = natural_columns({**coded, "y": y}, QUAD)

    def sse(X):
        b, *_ = np.linalg.lstsq(X, y, rcond=None)
        return float(np.sum((y - X @ b) ** 2))

    sse_full = sse(full)
    dfe = n - full.shape[1]
    assert s.anova["Residual"]["SS"] == pytest.approx(sse_full, rel=1e-10)
    assert s.anova["Residual"]["df"] == dfe == 19 - 10  # 8 cube + 6 axial + 5 centre runs, 10 coefficients
    for j, name in enumerate(QUAD, start=1):
        partial = sse(np.delete(full, j, axis=1)) - sse_full
        assert s.anova[name]["SS"] == pytest.approx(partial, rel=1e-8, abs=1e-14)
        f = partial / (sse_full / dfe)
        assert s.anova[name]["F"] == pytest.approx(f, rel=1e-8, abs=1e-10)
        assert s.anova[name]["p"] == pytest.approx(stats.f.sf(f, 1, dfe), rel=1e-6, abs=1e-12)
    sst = float(np.sum((y - y.mean()) ** 2))
    assert s.anova["Model"]["SS"] == pytest.approx(sst - sse_full, rel=1e-10)
    fm = ((sst - sse_full) / 9) / (sse_full / dfe)
    assert s.anova["Model"]["F"] == pytest.approx(fm, rel=1e-9)
    assert s.r2 == pytest.approx(1 - sse_full / sst, rel=1e-12)
    assert s.adj_r2 == pytest.approx(1 - (sse_full / dfe) / (sst / (n - 1)), rel=1e-12)


def test_press_equals_brute_force_leave_one_out():
    data = ccd_data()
    s = fit_surface(data, "y", "quadratic", FACTORS)
    X = natural_columns(data, QUAD)
    y = data["y"]
    press = 0.0
    for i in range(len(y)):
        keep = np.arange(len(y)) != i
        b = lstsq_equilibrated(X[keep], y[keep])
        press += float(y[i] - X[i] @ b) ** 2
    assert s.press == pytest.approx(press, rel=1e-8)  # hat-matrix shortcut vs 19 refits: round-off only
    sst = float(np.sum((y - y.mean()) ** 2))
    assert s.pred_r2 == pytest.approx(1 - press / sst, rel=1e-8)


def test_pred_r2_undefined_on_table4_because_leave_one_out_is_impossible():
    s = fit_table("table4", "horizontal", "A,B,D,A*D,B*D")
    assert s.pred_r2 is None and s.press is None
    # Brute force agrees: without run 3 the B and B*D columns (coded) no longer have full rank.
    A = np.array([0, 1, 0, 0, 0, 1, 0, 0.]) * 2 - 1
    B = np.array([0, 0, 1, 0, 0, 0, 1, 0.]) * 2 - 1
    D = np.array([-1.] * 4 + [1.] * 4)
    X = np.column_stack([np.ones(8), A, B, D, A * D, B * D])
    assert np.linalg.matrix_rank(X) == 6 and np.linalg.matrix_rank(np.delete(X, 2, axis=0)) == 5
    assert any("leverage 1" in w for w in s.warnings)


def test_lack_of_fit_from_centre_replicates():
    data = ccd_data(noise=0.02)
    s = fit_surface(data, "y", "size_mm,speed,load", FACTORS)  # linear model on curved data: lacks fit
    centre = data["y"][-5:]  # the 5 centre runs are the only replicates
    ss_pe = float(np.sum((centre - centre.mean()) ** 2))
    assert s.anova["Pure error"]["SS"] == pytest.approx(ss_pe, rel=1e-10)
    assert s.anova["Pure error"]["df"] == 4
    assert s.anova["Lack of fit"]["df"] == s.df_residual - 4
    assert s.anova["Lack of fit"]["SS"] + ss_pe == pytest.approx(s.anova["Residual"]["SS"], rel=1e-10)
    assert s.anova["Lack of fit"]["p"] < 0.01     # the curvature is 10x the noise: detected
    q = fit_surface(data, "y", "quadratic", FACTORS)
    assert q.anova["Lack of fit"]["p"] > 0.01     # the true model's lack of fit is noise


def test_rank_deficient_request_refused_with_aliases():
    with pytest.raises(AliasError) as e:
        fit_table("table4", "vertical", "A,B,C,D,A*B")
    msg = str(e.value)
    assert "A*B" in msg and "-1·Intercept - 1·A - 1·B" in msg
    with pytest.raises(AliasError, match="D\\^2"):
        fit_table("table4", "vertical", "A,D,D^2")
    assert isinstance(e.value, InputError)


def test_saturated_and_single_df_warnings():
    sat = fit_table("table4", "vertical", "A,B,C,D,A*D,B*D,C*D")
    assert sat.df_residual == 0
    assert sat.anova["A"]["F"] is None and sat.anova["Model"]["p"] is None
    assert any("saturated" in w for w in sat.warnings)
    one = fit_table("table4", "vertical", "A,B,C,D,B*D,C*D")
    assert any("only 1 residual degree of freedom" in w for w in one.warnings)
    two = fit_table("table4", "horizontal", "A,B,D,A*D,B*D")
    assert not any("residual degree" in w for w in two.warnings)


def test_backward_elimination_keeps_true_terms_and_hierarchy():
    fs = [Factor(n, -1, 1) for n in "ABC"]
    d = full_factorial(fs, levels=3)  # 27 runs, quadratic estimable
    c = d.coded_columns()
    y = 5 + 3 * c["A"] - 2 * c["B"] + 1.5 * c["A"] * c["B"] + np.random.default_rng(3).normal(0, 0.2, 27)
    s = fit_surface({**c, "y": y}, "y", "quadratic", fs, backward_alpha=0.05)
    names = [t.name for t in s.terms]
    assert {"A", "B", "A*B"} <= set(names)
    assert len(s.eliminated) >= 3
    for e in s.eliminated:
        assert e["p"] > 0.05
    for t in s.terms:  # every remaining term is significant or a parent of a remaining term
        parent = any(u.contains(t) for u in s.terms)
        assert s.anova[t.name]["p"] <= 0.05 or parent
        for f, _ in t.powers:  # hierarchy: the factors of an interaction keep their main effects
            assert any(u.name == f for u in s.terms)


def test_non_hierarchical_model_natural_equation_is_the_same_surface():
    fs = [Factor("x", 2, 6), Factor("z", 10, 30)]
    d = full_factorial(fs, levels=3)
    nat = d.natural_columns()
    y = 1 + 0.5 * (nat["x"] - 4) * (nat["z"] - 20) / 20
    s = fit_surface({**nat, "y": y}, "y", "x*z", fs)
    assert [t.name for t in s.terms] == ["x*z"]
    assert set(s.coef_natural) == {"Intercept", "x*z", "x", "z"}
    assert any("not hierarchical" in w for w in s.warnings)
    direct = (s.coef_natural["Intercept"] + s.coef_natural["x"] * nat["x"] + s.coef_natural["z"] * nat["z"]
              + s.coef_natural["x*z"] * nat["x"] * nat["z"])
    assert np.allclose(direct, s.fitted_values, atol=1e-12)
    assert np.allclose(s.fitted_values, y, atol=1e-12)  # exact model


def test_prediction_interval_formula():
    data = ccd_data()
    s = fit_surface(data, "y", "quadratic", FACTORS)
    X = natural_columns(data, QUAD)
    x0 = {"size_mm": 1.1, "speed": 2500.0, "load": 40.0}
    r = s.predict_interval(x0, 0.9)
    row = natural_columns({**{k: np.array([v]) for k, v in x0.items()}, "y": np.zeros(1)}, QUAD)[0]
    mse = s.anova["Residual"]["MS"]
    se = math.sqrt(mse * row @ np.linalg.inv(X.T @ X) @ row)
    t = stats.t.ppf(0.95, s.df_residual)
    assert r["se_mean"][0] == pytest.approx(se, rel=1e-6)  # natural-unit inverse of a badly scaled XᵀX
    assert r["pi"][1][0] - r["prediction"][0] == pytest.approx(t * math.sqrt(mse + se ** 2), rel=1e-6)
    assert s.outside_range(x0) == []
    assert "speed = 9000" in s.outside_range({**x0, "speed": 9000})[0]


def test_json_round_trip(tmp_path):
    s = fit_table("table4", "vertical", "A,B,C,D,B*D,C*D")
    path = tmp_path / "m.json"
    s.save(path)
    d = json.loads(path.read_text())
    assert d["schema"] == "bearing-monitor.rsm/1"
    assert {"design", "data_source", "factor_ranges", "package_versions", "anova_summary"} <= set(d["model_card"])
    assert d["model_card"]["data_sha256"]
    t = load_surface(path)
    pts = {"A": [0, 1], "B": [0, 0], "C": [1, 0], "D": [1000, 4000]}
    assert np.array_equal(t.predict(pts), s.predict(pts))
    assert t.anova == json.loads(json.dumps(s.to_dict()["anova"]))
    assert t.to_dict()["coefficients"] == s.to_dict()["coefficients"]


@pytest.mark.parametrize("mutate", [lambda d: d.pop("terms"), lambda d: d.update(schema="x"),
                                    lambda d: d["coefficients_coded"].pop("A"), lambda d: d.update(xtx_inv_coded=[[1]])])
def test_malformed_artifact_refused(mutate):
    d = fit_table("table4", "vertical", "A,B,C,D,B*D,C*D").to_dict()
    mutate(d)
    with pytest.raises(InputError):
        FittedSurface.from_dict(d)


@pytest.mark.parametrize("data,terms,match", [
    ({"A": [0, 1, 0, 1], "y": [1, 2, 3, 4]}, "B", "no column 'B'"),
    ({"A": [0, 1, 0, 1], "y": [1, 2, float("nan"), 4]}, "A", "non-finite"),
    ({"A": [1, 1, 1, 1], "y": [1, 2, 3, 4]}, "A", "constant"),
    ({"A": ["a", "b", "c", "d"], "y": [1, 2, 3, 4]}, "A", "not numeric"),
    ({"A": [0, 1, 0], "y": [1, 2, 3, 4]}, "A", "3 values"),
])
def test_bad_data(data, terms, match):
    with pytest.raises(InputError, match=match):
        fit_surface(data, "y", terms)


def test_predict_needs_every_model_factor():
    s = fit_table("table4", "horizontal", "A,B,D,A*D,B*D")
    with pytest.raises(InputError, match="missing D"):
        s.predict({"A": 1, "B": 0})


def test_log10_transform():
    fs = [Factor("x", 0, 4)]
    x = np.linspace(0, 4, 9)
    y = 10 ** (0.5 - 0.3 * x + 0.05 * x ** 2) * (1 + 0.01 * np.cos(7 * x))  # decades, small wiggle
    s = fit_surface({"x": x, "y": y}, "y", "x,x^2", fs, transform="log10")
    b = np.polyfit(x, np.log10(y), 2)  # independent: numpy's polynomial fit of log10(y)
    assert s.coef_natural["x^2"] == pytest.approx(b[0], rel=1e-9)
    assert s.coef_natural["x"] == pytest.approx(b[1], rel=1e-9)
    assert s.coef_natural["Intercept"] == pytest.approx(b[2], rel=1e-9)
    assert np.allclose(s.predict({"x": x}), 10 ** np.polyval(b, x), rtol=1e-9)
    r = s.predict_interval({"x": [1.0]})
    assert r["ci"][0][0] < r["prediction"][0] < r["ci"][1][0]
    t = FittedSurface.from_dict(json.loads(s.to_json()))
    assert t.transform == "log10" and np.allclose(t.predict({"x": x}), s.predict({"x": x}))
    with pytest.raises(InputError, match="positive"):
        fit_surface({"x": x, "y": y - y.max()}, "y", "x", fs, transform="log10")
