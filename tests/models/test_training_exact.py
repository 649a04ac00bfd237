"""recording_verdicts is bit-identical to its previous form (np.clip, np.mean, float())."""
import numpy as np

from models.training import recording_verdicts


def _previous(proba, classes, recordings):
    out = {}
    logp = np.log(np.clip(proba, 1e-6, 1.0))
    for name in dict.fromkeys(recordings):
        m = recordings == name
        mean_logp = logp[m].mean(axis=0)
        p = np.exp(mean_logp - mean_logp.max())
        p /= p.sum()
        out[str(name)] = {"predicted": str(classes[int(np.argmax(mean_logp))]),
                          "probabilities": {str(c): float(v) for c, v in zip(classes, p)},
                          "windows": int(m.sum())}
    return out


def test_matches_previous_form():
    rng = np.random.default_rng(0)
    classes = ["ball", "healthy", "inner_race", "outer_race"]
    for _ in range(500):
        n = int(rng.integers(1, 40))
        proba = rng.dirichlet(np.full(4, rng.uniform(0.05, 3.0)), size=n)
        proba[rng.random(proba.shape) < 0.05] = 0.0  # below the 1e-6 clip
        recs = np.array([f"r{int(k)}" for k in rng.integers(0, int(rng.integers(1, 6)), n)])
        new, old = recording_verdicts(proba, classes, recs), _previous(proba, classes, recs)
        assert list(new) == list(old)
        for k in old:
            assert new[k] == old[k]
            assert all(type(v) is float for v in new[k]["probabilities"].values()) and type(new[k]["windows"]) is int
