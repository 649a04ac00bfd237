"""The analysis every entry point runs: `diagnose`, `replay` and the daemon call `analyse_window`.

One window of one channel → the fused `Diagnosis` of DESIGN.md: envelope matching, the response-surface
residuals and the classifiers (`monitor.fusion`). The shipped model artifacts are loaded once per process
(the daemon's worker processes each load them on their first window, or at warm-up) and never per window:
loading the classifier artifact costs ~0.2 s, analysing a window a few ms.
"""
from __future__ import annotations

from functools import lru_cache
from typing import Any, Sequence

import numpy as np

from monitor.fusion import PARTS

# Units the channels may carry, and the factor to g the response surfaces need.
_TO_G = {"g": 1.0, "m/s^2": 1.0 / 9.80665, "m/s²": 1.0 / 9.80665}


@lru_cache(maxsize=1)
def classifier():
    """The shipped classifier ensemble as a fusion assessor (loaded once per process)."""
    from monitor.fusion import ClassifierAssessor

    return ClassifierAssessor()


@lru_cache(maxsize=4)
def rsm(units: str = "m/s^2"):
    """The shipped response surfaces as a fusion assessor for a channel in ``units``."""
    from monitor.rsm_assessor import RsmAssessor
    from simulator.errors import InputError

    if units not in _TO_G:
        raise InputError(f"units {units!r}: the models know {', '.join(sorted(_TO_G))}")
    return RsmAssessor(scale_to_g=_TO_G[units])


def warm_up() -> None:
    """Load every model and compiled kernel now (worker start-up), so that the first window is not the slow
    one."""
    from monitor.dsp import kurtogram

    classifier()
    rsm()
    kurtogram.warm_up()


def analyse_window(samples: np.ndarray, fs: float, geometry, shaft_hz: float, *, units: str = "m/s^2",
                   parts: Sequence[str] = PARTS, provenance: dict[str, Any] | None = None):
    """The fused diagnosis of one window (see the module docstring); ``parts`` for ablations."""
    from monitor.fusion import fused_diagnosis

    return fused_diagnosis(samples, fs, geometry, shaft_hz, parts=parts,
                           classifier=classifier() if "classifier" in parts else None,
                           rsm=rsm(units) if "rsm" in parts else None, provenance=provenance)
