"""Alarm limits per operating state: set in config, or learned from a baseline period.

Commercial monitoring systems alarm on overall values and on fault-line amplitudes with limits that
depend on the machine's operating state (a pump at 60 % flow vibrates differently from one at 100 %).
An `OperatingState` is a band of shaft speed and, optionally, load; each state carries its own `Limit`
per measured quantity (``overall_rms``, ``envelope_rms``, ``bpfo_snr``, ``confidence``, ...).

Learned limits follow ISO 13373-1 / ISO 20816-1 practice of alarm thresholds relative to a baseline:
``warning = median + k_warn·σ`` and ``alarm = median + k_alarm·σ``, with σ estimated robustly as
1.4826·MAD (the MAD of a normal sample times 1.4826 estimates its standard deviation; Rousseeuw & Croux,
JASA 88 (1993) 1273), so a few outliers in the baseline do not inflate the limits.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable, Literal, Mapping

import numpy as np

from simulator.errors import InputError

Level = Literal["ok", "warning", "alarm"]


@dataclass(frozen=True)
class Limit:
    """Warning and alarm thresholds of one quantity (upper limits: exceeding them is bad)."""

    warning: float
    alarm: float
    source: str = "config"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.warning) and math.isfinite(self.alarm)) or self.alarm < self.warning:
            raise InputError(f"limit needs finite warning ≤ alarm, got warning={self.warning}, alarm={self.alarm}")

    def level(self, value: float) -> Level:
        if not math.isfinite(value):
            return "ok"  # a missing value is reported by the sensor checks, not as an exceedance
        return "alarm" if value >= self.alarm else "warning" if value >= self.warning else "ok"


@dataclass(frozen=True)
class OperatingState:
    """A band of operating conditions: shaft speed in Hz, optionally load (any unit, e.g. % or kW)."""

    name: str
    speed_hz: tuple[float, float]
    load: tuple[float, float] | None = None
    limits: Mapping[str, Limit] = field(default_factory=dict)

    def contains(self, shaft_hz: float, load: float | None = None) -> bool:
        lo, hi = self.speed_hz
        if not (lo <= shaft_hz < hi):
            return False
        if self.load is not None:
            return load is not None and self.load[0] <= load < self.load[1]
        return True


def baseline_statistics(baseline: Iterable[float]) -> dict[str, float | int]:
    """What a learned limit is learned from: ``windows`` (the finite values), ``median``, ``sigma`` (the σ
    of `learn_limit`), ``sigma_mad`` (1.4826·MAD, before the floor), ``min`` and ``max``, in the
    quantity's units.

    σ is 1.4826·MAD floored at 5 % of the median: the floor keeps limits meaningful for a very steady
    baseline (a σ of nearly zero would alarm on the first change of the last digit).
    """
    x = np.asarray([v for v in baseline if math.isfinite(v)], dtype=float)
    if x.size == 0:
        return {"windows": 0}
    med = float(np.median(x))
    mad_sigma = 1.4826 * float(np.median(np.abs(x - med)))
    return {"windows": int(x.size), "median": med, "sigma": max(mad_sigma, 0.05 * abs(med), 1e-12),
            "sigma_mad": mad_sigma, "min": float(x.min()), "max": float(x.max())}


def learn_limit(baseline: Iterable[float], *, k_warning: float = 3.0, k_alarm: float = 6.0, min_points: int = 20) -> Limit:
    """Limits from a baseline period of healthy values: median + k·σ (`baseline_statistics`)."""
    stats = baseline_statistics(baseline)
    if stats["windows"] < min_points:
        raise InputError(f"a learned limit needs at least {min_points} baseline values, got {stats['windows']}")
    med, sigma = stats["median"], stats["sigma"]
    return Limit(med + k_warning * sigma, med + k_alarm * sigma, source=f"learned from {stats['windows']} baseline values")


@dataclass
class LimitSet:
    """Operating states with their limits; picks the state of each window and checks its values."""

    states: list[OperatingState]

    def state_for(self, shaft_hz: float, load: float | None = None) -> OperatingState | None:
        for s in self.states:
            if s.contains(shaft_hz, load):
                return s
        return None

    def check(self, values: Mapping[str, float], shaft_hz: float, load: float | None = None) -> tuple[str | None, dict[str, Level]]:
        """The operating state's name and the level of each value that has a limit in that state.

        Outside every state nothing is judged (returns ``None, {}``): limits learned at one speed say
        nothing about another.
        """
        state = self.state_for(shaft_hz, load)
        if state is None:
            return None, {}
        return state.name, {k: lim.level(values[k]) for k, lim in state.limits.items() if k in values}

    @staticmethod
    def worst(levels: Mapping[str, Level]) -> Level:
        order = {"ok": 0, "warning": 1, "alarm": 2}
        return max(levels.values(), key=order.__getitem__, default="ok")
