"""The feature vector's Python-level shortcuts give the floats of the numpy calls they replace."""
import numpy as np

from monitor.dsp import features as F
from simulator import lookup_bearing


def test_central_moments_as_sum_over_size():
    rng = np.random.default_rng(1)
    for _ in range(500):
        x = rng.standard_t(3, size=int(rng.integers(1, 30000))) * 10.0 ** rng.uniform(-50, 50)
        d = x - x.mean()
        d2 = d * d
        assert F._central_moments(x) == (float(d2.mean()), float((d2 * d).mean()), float((d2 * d2).mean()))


def test_names_and_vector_layout():
    assert F.feature_names() == tuple(n for g in F.FEATURE_GROUPS for n in F.group_names(g))
    x = np.random.default_rng(2).normal(size=12000)
    g = lookup_bearing("6205")
    full = F.extract_features(x, 12000.0, g, 29.5)
    parts = {grp: F.extract_features(x, 12000.0, g, 29.5, groups=(grp,)) for grp in F.FEATURE_GROUPS}
    # Each group's slice holds what the full vector holds, the rest NaN, as the concatenation did.
    expected = {grp: np.concatenate([full.values[F._GROUP_SLICES[h]] if h == grp else np.full(len(F.group_names(h)), np.nan)
                                     for h in F.FEATURE_GROUPS]) for grp in F.FEATURE_GROUPS}
    for grp, fv in parts.items():
        assert fv.values.dtype == np.float64 and np.array_equal(fv.values, expected[grp], equal_nan=True)
        assert fv.names == full.names and fv.groups == (grp,)


def test_window_checks_from_the_extremes():
    # Finite and flat checks read min/max: the same errors as np.isfinite / np.ptp gave.
    import pytest

    from simulator.errors import InputError

    g = lookup_bearing("6205")
    cases = [("too short", np.array([])), ("NaN or inf", np.full(12000, np.nan)),
             ("NaN or inf", np.r_[np.zeros(11999), np.inf]), ("NaN or inf", np.r_[np.zeros(100), -np.inf, np.ones(11899)]),
             ("flat window", np.full(12000, 3.0))]
    for msg, x in cases:
        for groups in (("envelope",), ("time",), F.FEATURE_GROUPS):
            with pytest.raises(InputError, match=msg):
                F.extract_features(x, 12000.0, g, 29.5, groups=groups)
