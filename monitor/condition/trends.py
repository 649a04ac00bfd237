"""Trends per bearing: a bounded history of each window's key values, and the growth of a slow defect.

Each point is (time in ns, values by name: overall RMS, envelope RMS, each fault family's line amplitude,
confidence, ...). Memory is bounded by ``max_points`` per bearing (a ring; oldest points go first).
`growth` fits a straight line by least squares over a recent span and reports the slope per day and its
t-statistic, so a slowly growing defect shows as a significant positive trend before any limit alarms
(ISO 13379-1 §5: trend analysis as the early stage of diagnosis).
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from simulator.errors import InputError

NS_PER_DAY = 86_400 * 10**9


@dataclass(frozen=True)
class Growth:
    """Least-squares line through a quantity's recent trend."""

    quantity: str
    points: int
    slope_per_day: float
    relative_per_day: float  # slope over the mean level
    t_stat: float  # slope / its standard error; |t| > ~3 is a trend, not noise

    @property
    def significant(self) -> bool:
        return self.points >= 8 and self.t_stat > 3.0


class TrendStore:
    """Bounded per-bearing history of named values."""

    def __init__(self, max_points: int = 10_000) -> None:
        if max_points < 2:
            raise InputError("a trend needs room for at least 2 points")
        self.max_points = max_points
        self._series: dict[str, deque[tuple[int, dict[str, float]]]] = {}

    def add(self, bearing: str, t_ns: int, values: dict[str, float]) -> None:
        series = self._series.setdefault(bearing, deque(maxlen=self.max_points))
        series.append((int(t_ns), {k: float(v) for k, v in values.items()}))

    def bearings(self) -> list[str]:
        return sorted(self._series)

    def export(self, bearing: str) -> list[tuple[int, dict[str, float]]]:
        """A bearing's points ``(t_ns, {name: value})``, oldest first, for the daemon's state file (JSON
        writes them as ``[t_ns, {...}]``). A shallow copy: a point's dict is never changed once added, so
        this is cheap enough to take under the daemon's result lock (~1 ms for 16 bearings x 1000 points)."""
        return list(self._series.get(bearing, ()))

    def restore(self, bearing: str, points: list) -> None:
        """Put back `export` output in place of the bearing's points (at start-up, before any new one); the
        newest ``max_points`` are kept. Raises ValueError (and changes nothing) on anything else."""
        try:
            pts = [(int(t), {str(k): float(x) for k, x in v.items()}) for t, v in points]
        except (TypeError, ValueError, AttributeError, OverflowError) as exc:
            raise ValueError(f"trend: {type(exc).__name__}: {exc}") from None
        if any(not 0 <= t < 2**63 for t, _ in pts):  # series() makes int64 arrays of them
            raise ValueError("trend: a time that is not ns since the epoch")
        if any(b[0] < a[0] for a, b in zip(pts, pts[1:])):
            raise ValueError("trend: times go backwards")
        self._series[bearing] = deque(pts, maxlen=self.max_points)

    def series(self, bearing: str, quantity: str, since_ns: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Times (ns) and values of one quantity; points without it are skipped."""
        pts = [(t, v[quantity]) for t, v in self._series.get(bearing, ()) if quantity in v and (since_ns is None or t >= since_ns)]
        if not pts:
            return np.empty(0, dtype=np.int64), np.empty(0)
        t, v = zip(*pts)
        return np.asarray(t, dtype=np.int64), np.asarray(v, dtype=float)

    def quantities(self, bearing: str) -> list[str]:
        names: set[str] = set()
        for _, v in self._series.get(bearing, ()):
            names.update(v)
        return sorted(names)

    def growth(self, bearing: str, quantity: str, since_ns: int | None = None) -> Growth | None:
        t, v = self.series(bearing, quantity, since_ns)
        ok = np.isfinite(v)
        t, v = t[ok], v[ok]
        if v.size < 3 or t[-1] == t[0]:
            return None
        days = (t - t[0]) / NS_PER_DAY
        x = days - days.mean()
        sxx = float(np.sum(x * x))
        slope = float(np.sum(x * (v - v.mean())) / sxx)
        resid = v - (v.mean() + slope * x)
        dof = v.size - 2
        se = math.sqrt(float(np.sum(resid**2)) / dof / sxx) if dof > 0 else math.inf
        t_stat = slope / se if se > 0 else (math.inf if slope > 0 else 0.0)
        mean = float(v.mean())
        return Growth(quantity, int(v.size), slope, slope / mean if mean else math.nan, t_stat)
