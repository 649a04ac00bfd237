"""Operating-state limits (set and learned) and trend growth detection."""
import numpy as np
import pytest

from monitor.condition.limits import Limit, LimitSet, OperatingState, learn_limit
from monitor.condition.trends import NS_PER_DAY, TrendStore
from simulator.errors import InputError


def test_limit_levels_at_edges():
    lim = Limit(1.0, 2.0)
    assert lim.level(0.999) == "ok" and lim.level(1.0) == "warning" and lim.level(2.0) == "alarm"
    assert lim.level(float("nan")) == "ok"
    with pytest.raises(InputError):
        Limit(2.0, 1.0)


def test_same_value_alarms_in_one_state_and_not_another():
    # A pump: at low speed 3 mm/s is alarming, at full speed it is normal.
    states = LimitSet([
        OperatingState("low", (5.0, 20.0), limits={"velocity_rms": Limit(1.5, 2.5)}),
        OperatingState("full", (20.0, 40.0), limits={"velocity_rms": Limit(4.0, 6.0)}),
    ])
    name, levels = states.check({"velocity_rms": 3.0}, shaft_hz=12.0)
    assert (name, levels) == ("low", {"velocity_rms": "alarm"})
    name, levels = states.check({"velocity_rms": 3.0}, shaft_hz=29.6)
    assert (name, levels) == ("full", {"velocity_rms": "ok"})
    assert states.check({"velocity_rms": 3.0}, shaft_hz=60.0) == (None, {})


def test_load_band():
    s = OperatingState("loaded", (10, 40), load=(50, 100))
    assert s.contains(20, 75) and not s.contains(20, 10) and not s.contains(20, None)


def test_learned_limits_are_robust_to_outliers():
    rng = np.random.default_rng(0)
    base = 1.0 + 0.1 * rng.standard_normal(500)
    clean = learn_limit(base)
    dirty = learn_limit(np.concatenate([base, [50.0] * 10]))  # 2 % wild readings in the baseline
    # σ = 0.1: warning ≈ 1.3, alarm ≈ 1.6; the outliers move the MAD-based limits by a few per cent only.
    assert clean.warning == pytest.approx(1.3, abs=0.03) and clean.alarm == pytest.approx(1.6, abs=0.06)
    assert dirty.alarm == pytest.approx(clean.alarm, rel=0.05)
    with pytest.raises(InputError):
        learn_limit([1.0, 2.0])


def test_trend_growth_detects_a_slow_defect_before_it_alarms():
    from scipy.stats import linregress

    rng = np.random.default_rng(1)
    store = TrendStore(max_points=1000)
    limit = Limit(2.0, 3.0)
    t0 = 1_700_000_000 * 10**9
    days = np.arange(30)
    for day in days:
        # Line amplitude grows 1 %/day from 1.0 with 3 % noise: still below the warning limit on day 30.
        value = 1.0 * (1.01**day) * (1 + 0.03 * rng.standard_normal())
        store.add("pump1.de", t0 + int(day) * NS_PER_DAY, {"bpfo_amp": value, "steady": 1 + 0.03 * rng.standard_normal()})
    t, v = store.series("pump1.de", "bpfo_amp")
    assert limit.level(float(v[-1])) == "ok"
    g = store.growth("pump1.de", "bpfo_amp")
    # The least-squares line over the mean level, and its t-statistic: scipy's linregress of the same
    # points gives them (to rounding: 1e-9).
    fit = linregress(days, v)
    assert g.significant and g.points == 30
    assert g.relative_per_day == pytest.approx(fit.slope / v.mean(), rel=1e-9)
    assert g.t_stat == pytest.approx(fit.slope / fit.stderr, rel=1e-9)
    # And it estimates the growth: the same fit of the noise-free 1.01^day is 0.99 %/day (a line through an
    # exponential); the 3 % noise leaves the estimate a standard error of ~0.06 %/day (fit.stderr over the
    # mean): within 3 of them.
    clean = 1.01 ** days
    true_rate = np.polyfit(days, clean, 1)[0] / clean.mean()
    assert abs(g.relative_per_day - true_rate) < 3 * fit.stderr / v.mean()
    assert not store.growth("pump1.de", "steady").significant


def test_trend_store_is_bounded():
    store = TrendStore(max_points=5)
    for i in range(20):
        store.add("b", i, {"x": i})
    t, v = store.series("b", "x")
    assert list(v) == [15, 16, 17, 18, 19]
