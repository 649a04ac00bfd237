"""Sensor and record checks that come before any diagnosis (DESIGN.md, "Bad input and faults").

A flat-lined or clipped accelerometer produces spectra that look like anything — a clipped signal has
flat-topped bursts whose envelope is full of harmonics — so it must be reported as a sensor problem,
never diagnosed as a bearing fault.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SignalCheck:
    """Outcome of `check_signal`: ``problem`` is None for a usable record, else a short code + reason."""

    problem: str | None
    reason: str = ""
    stuck_fraction: float = 0.0
    clipped_fraction: float = 0.0

    @property
    def ok(self) -> bool:
        return self.problem is None


def finite_range(x: np.ndarray) -> tuple[float, float] | None:
    """(min, max) of a non-empty array, or None if any sample is NaN or inf.

    For floats the extremes decide: min and max propagate NaN and an inf sample is an extreme, so this
    takes two passes over the samples where np.isfinite and then min/max take three (~6 µs a 25.6 kHz
    window). Other dtypes take the elementwise test (and its errors).
    """
    if x.dtype.kind == "f":
        lo, hi = float(x.min()), float(x.max())
        return (lo, hi) if math.isfinite(lo) and math.isfinite(hi) else None
    if not np.all(np.isfinite(x)):
        return None
    return float(x.min()), float(x.max())


def check_signal(
    x: np.ndarray, *, max_stuck_fraction: float = 0.5, max_clipped_fraction: float = 1e-3,
    min_clipped_samples: int = 8,
) -> SignalCheck:
    """Check a record for non-finite, flat (stuck) and clipped samples. ``x`` (shape (n,)) is not modified.

    * ``nonfinite``: any NaN or inf.
    * ``flat``: zero spread, or more than ``max_stuck_fraction`` of the samples equal to their
      predecessor (a dead or stuck sensor, or long drop-outs; a live 16-bit accelerometer repeats a
      value far less often, even at a few LSB of noise).
    * ``clipped``: more than ``max_clipped_fraction`` of the samples (and at least ``min_clipped_samples``)
      sit exactly at either extreme (within 1e-9 of the range, i.e. rounding) right after a sample at the
      same extreme. A live signal — even a pure tone — touches its extreme value at isolated samples; a
      saturated front end or ADC holds the rail value for runs of samples.
    """
    x = np.asarray(x)
    n = x.size
    if n == 0:
        return SignalCheck("empty", "the record holds no samples")
    extremes = finite_range(x)
    if extremes is None:
        bad = int(n - np.count_nonzero(np.isfinite(x)))
        return SignalCheck("nonfinite", f"{bad} of {n} samples are NaN or inf")
    lo, hi = extremes
    span = hi - lo
    if span == 0.0 or span <= 1e-12 * max(abs(lo), abs(hi)):
        return SignalCheck("flat", f"flat signal: every sample is {lo:g} (dead or disconnected sensor)", 1.0)
    stuck = float(np.count_nonzero(x[1:] == x[:-1])) / max(n - 1, 1)
    if stuck > max_stuck_fraction:
        return SignalCheck(
            "flat", f"flat-lined signal: {stuck:.0%} of samples repeat their predecessor (stuck sensor or drop-outs)",
            stuck,
        )
    eps = 1e-9 * span
    # Count rail samples whose predecessor is at the same rail: saturation holds the rail for runs of
    # samples, a tone whose period is a whole number of samples only touches its peak once per cycle.
    top = x >= hi - eps
    bottom = x <= lo + eps
    at_top = int(np.count_nonzero(top[1:] & top[:-1]))
    at_bottom = int(np.count_nonzero(bottom[1:] & bottom[:-1]))
    worst = max(at_top, at_bottom)
    frac = worst / n
    if worst >= min_clipped_samples and frac > max_clipped_fraction:
        rail = hi if at_top >= at_bottom else lo
        return SignalCheck(
            "clipped", f"clipped signal: {worst} samples ({frac:.2%}) at the rail {rail:g} (sensor or ADC saturated)",
            stuck, frac,
        )
    return SignalCheck(None, "", stuck, frac)
