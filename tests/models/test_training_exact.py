"""`recording_verdicts`, the rule that turns a recording's window probabilities into its verdict: the class
of the largest mean log-probability, probabilities ∝ exp(mean log p), each clipped at 1e-6 — on cases whose
answer is worked out by hand."""
import math

import numpy as np
import pytest

from models.training import recording_verdicts

CLASSES = ["ball", "healthy", "inner_race", "outer_race"]


def test_a_recording_is_the_normalised_geometric_mean_of_its_windows():
    # Two windows of one recording. The log rule punishes the window that rules ball out (its 0 clipped
    # at 1e-6): ball's mean log is (ln 0.5 + ln 1e-6)/2, where an arithmetic mean would give it 0.25.
    proba = np.array([[0.5, 0.3, 0.1, 0.1],
                      [0.0, 0.2, 0.1, 0.7]])
    v = recording_verdicts(proba, CLASSES, np.array(["r", "r"]))["r"]
    g = {"ball": math.sqrt(0.5 * 1e-6), "healthy": math.sqrt(0.3 * 0.2), "inner_race": math.sqrt(0.1 * 0.1),
         "outer_race": math.sqrt(0.1 * 0.7)}
    total = sum(g.values())
    assert v["windows"] == 2
    assert v["predicted"] == "outer_race"  # sqrt(0.07) = 0.265 > sqrt(0.06) = 0.245
    for c in CLASSES:
        assert v["probabilities"][c] == pytest.approx(g[c] / total, rel=1e-12)


def test_recordings_are_kept_apart_and_in_first_seen_order():
    proba = np.array([[0.7, 0.1, 0.1, 0.1], [0.1, 0.7, 0.1, 0.1], [0.6, 0.2, 0.1, 0.1]])
    out = recording_verdicts(proba, CLASSES, np.array(["b", "a", "b"]))
    assert list(out) == ["b", "a"]
    assert out["a"]["predicted"] == "healthy" and out["a"]["windows"] == 1
    # One window: its own probabilities, renormalised (they already sum to 1).
    assert out["a"]["probabilities"] == pytest.approx(dict(zip(CLASSES, proba[1])), rel=1e-12)
    assert out["b"]["predicted"] == "ball" and out["b"]["windows"] == 2
    assert all(type(x) is float for x in out["b"]["probabilities"].values())
