"""`ClassifierAssessor`'s scores from its members' probabilities, against the rule computed here with plain
numpy: the ensemble is the members' mean, a recording's probabilities the normalised geometric mean of its
windows' (`recording_verdicts`), the score of a fault log(p_fault / p_healthy), clipped at ±MAX_NATS."""
import math

import numpy as np
import pytest

from monitor.analysis.diagnosis import DiagnosisConfig, analyse
from monitor.analysis.fusion import MAX_NATS, ClassifierAssessor
from simulator.geometry import lookup_bearing

CLASSES = np.array(["ball", "healthy", "inner_race", "outer_race"])


class Members:
    """A model whose members give fixed probabilities per window (no feature matters): what
    `ClassifierAssessor` needs of a fitted ensemble."""

    classes_ = CLASSES

    def __init__(self, rows_by_member):
        self.rows = rows_by_member

    def out_of_range_fraction(self, X, sigma):
        return 0.0

    def novelty(self, X):
        return 0.0

    def member_proba(self, X):
        return {k: np.resize(v, (X.shape[0], 4)) for k, v in self.rows.items()}


@pytest.fixture(scope="module")
def ctx():
    rng = np.random.default_rng(0)
    g = lookup_bearing("6205")
    x = rng.standard_normal(24000)  # 2 s at 12 kHz: three 1 s windows every 0.5 s
    return analyse(x, 12000.0, g, 29.5, DiagnosisConfig())


def _expected(rows_by_member, n_windows):
    members = [np.resize(v, (n_windows, 4)) for v in rows_by_member.values()]
    proba = np.mean(members, axis=0)
    mean_log = np.log(np.clip(proba, 1e-6, 1.0)).mean(axis=0)
    p = np.exp(mean_log - mean_log.max())
    p /= p.sum()
    p = dict(zip(CLASSES, p))
    floor = math.exp(-MAX_NATS)
    return {c: float(np.clip(np.log(max(p[c], floor) / max(p["healthy"], floor)), -MAX_NATS, MAX_NATS))
            for c in CLASSES if c != "healthy"}


@pytest.mark.parametrize("rows", [
    {"svm": [[0.6, 0.2, 0.1, 0.1], [0.2, 0.2, 0.3, 0.3]], "forest": [[0.5, 0.3, 0.1, 0.1], [0.1, 0.5, 0.2, 0.2]]},
    {"mlp": [[1e-9, 0.999999, 1e-9, 1e-6]]},  # scores beyond the clip
    {"a": [[0.25, 0.25, 0.25, 0.25]], "b": [[0.0, 1.0, 0.0, 0.0]], "c": [[0.4, 0.1, 0.1, 0.4]]},
])
def test_scores_are_the_rule_applied_to_the_members(ctx, rows):
    a = ClassifierAssessor(Members({k: np.array(v) for k, v in rows.items()}), {})(ctx)
    n = a.notes["windows"]
    assert n == 3
    want = _expected({k: np.array(v) for k, v in rows.items()}, n)
    for fault in ("ball", "inner_race", "outer_race"):
        assert a.scores[fault] == pytest.approx(want[fault], abs=1e-12)
    # The per-member means it reports are each member's own mean over the windows.
    for k, v in rows.items():
        mean = np.resize(np.array(v), (n, 4)).mean(axis=0)
        assert a.notes["members"][k] == {c: round(float(m), 4) for c, m in zip(CLASSES, mean)}
