"""ClassifierAssessor's means and clips written without numpy's wrappers give the same floats."""
import math

import numpy as np

from monitor.fusion import MAX_NATS


def test_member_mean_as_sum_over_count():
    rng = np.random.default_rng(0)
    for _ in range(3000):
        n_win, n_members = int(rng.integers(1, 12)), int(rng.integers(1, 5))
        members = {f"m{k}": rng.dirichlet(np.ones(4), size=n_win) for k in range(n_members)}
        assert np.array_equal(sum(members.values()) / len(members), np.mean(list(members.values()), axis=0))
        for pm in members.values():
            assert (pm.sum(axis=0) / len(pm)).tolist() == [float(x) for x in pm.mean(axis=0)]


def test_clip_as_min_max():
    rng = np.random.default_rng(1)
    for v in list(rng.normal(scale=20.0, size=5000)) + [math.nan, math.inf, -math.inf, MAX_NATS, -MAX_NATS, 0.0]:
        v = float(v)
        a, b = float(min(max(v, -MAX_NATS), MAX_NATS)), float(np.clip(v, -MAX_NATS, MAX_NATS))
        assert a == b or (math.isnan(a) and math.isnan(b))
