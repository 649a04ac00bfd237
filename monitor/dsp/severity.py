"""Vibration severity zones A–D of ISO 20816-3 from broadband velocity r.m.s.

ISO 20816-3:2022 *Mechanical vibration — Measurement and evaluation of machine vibration — Part 3:
Industrial machinery with a power rating above 15 kW and operating speeds between 120 r/min and 30 000 r/min*
(successor of ISO 10816-3:2009), Annex A, Tables A.1 and A.2: zone boundaries of the r.m.s. vibration
velocity measured on bearing housings, by machine group and support flexibility. The standard's zones:
A newly commissioned; B acceptable for unrestricted long-term operation; C unsatisfactory for long-term
operation; D severe enough to cause damage. A value equal to a boundary belongs to the zone above it.

Velocity is integrated from acceleration in the frequency domain over the standard's measurement band:
10–1000 Hz for machines running above 600 r/min, 2–1000 Hz for 120–600 r/min (ISO 20816-3 §4.3).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy import fft as sfft

from simulator.errors import InputError

MachineGroup = Literal["group1", "group2"]
Support = Literal["rigid", "flexible"]

# Zone boundaries A/B, B/C, C/D in mm/s r.m.s. (ISO 20816-3:2022 Table A.1 group 1: large machines,
# 300 kW–50 MW, shaft height ≥ 315 mm; Table A.2 group 2: medium machines, 15–300 kW, 160–315 mm).
ZONE_BOUNDARIES_MM_S: dict[tuple[str, str], tuple[float, float, float]] = {
    ("group1", "rigid"): (2.3, 4.5, 7.1),
    ("group1", "flexible"): (3.5, 7.1, 11.0),
    ("group2", "rigid"): (1.4, 2.8, 4.5),
    ("group2", "flexible"): (2.3, 4.5, 7.1),
}


@dataclass(frozen=True)
class SeverityZone:
    """Where a velocity r.m.s. falls among the zones of ISO 20816-3."""

    zone: Literal["A", "B", "C", "D"]
    velocity_rms_mm_s: float
    boundaries_mm_s: tuple[float, float, float]
    group: str
    support: str

    @property
    def meaning(self) -> str:
        return {
            "A": "newly commissioned condition",
            "B": "acceptable for unrestricted long-term operation",
            "C": "unsatisfactory for long-term continuous operation",
            "D": "severe enough to cause damage",
        }[self.zone]


def iso20816_zone(velocity_rms_mm_s: float, group: MachineGroup = "group2", support: Support = "rigid") -> SeverityZone:
    """Zone (A–D) of a velocity r.m.s. in mm/s for a machine group and support (ISO 20816-3 Annex A)."""
    try:
        ab, bc, cd = ZONE_BOUNDARIES_MM_S[(group, support)]
    except KeyError:
        raise InputError(f"unknown machine group/support {group!r}/{support!r}: group1|group2, rigid|flexible") from None
    v = float(velocity_rms_mm_s)
    if not (np.isfinite(v) and v >= 0):
        raise InputError(f"velocity r.m.s. must be finite and ≥ 0, got {velocity_rms_mm_s!r}")
    zone = "A" if v < ab else "B" if v < bc else "C" if v < cd else "D"
    return SeverityZone(zone, v, (ab, bc, cd), group, support)


def velocity_rms(accel_m_s2: np.ndarray, fs: float, *, band_hz: tuple[float, float] = (10.0, 1000.0),
                 spectrum: np.ndarray | None = None) -> float:
    """Velocity r.m.s. in mm/s over ``band_hz`` from acceleration in m/s².

    Integration in the frequency domain, V(f) = A(f) / (j·2πf) for f inside the band and 0 outside (an
    ideal band-pass), with the r.m.s. by Parseval's theorem over the one-sided spectrum. ``spectrum``:
    ``rfft(a − mean(a))`` in m/s² if the caller has it (the diagnosis's, `monitor.analysis.pipeline`).
    """
    a = np.asarray(accel_m_s2, dtype=float)
    if a.ndim != 1 or a.size < 16:
        raise InputError("acceleration must be 1-D with at least 16 samples")
    lo, hi = band_hz
    if not (0 < lo < hi):
        raise InputError(f"bad band {band_hz!r}")
    if hi > fs / 2:
        raise InputError(f"band top {hi:g} Hz is above the Nyquist frequency {fs / 2:g} Hz")
    n = a.size
    if spectrum is None:
        spec = sfft.rfft(a - a.mean())
    elif np.shape(spectrum) != (n // 2 + 1,):
        raise InputError(f"spectrum of shape {np.shape(spectrum)} is not the rfft of a {n}-sample window")
    else:
        spec = spectrum
    df = fs / n
    # The bins with lo <= f <= hi (1e-9 of a bin of slack for band edges that fall on a bin).
    i0 = max(1, math.ceil(lo / df - 1e-9))
    i1 = min(spec.size, math.floor(hi / df + 1e-9) + 1)
    if i1 <= i0:
        return 0.0
    p = np.abs(spec[i0:i1] / (2j * np.pi * df * np.arange(i0, i1))) ** 2
    # Parseval: sum |x|^2 = (1/n) (|X0|^2 + 2 sum |Xk|^2 (+ |X_{n/2}|^2)); the band never holds DC.
    power = 2.0 * p.sum()
    if n % 2 == 0 and i1 == spec.size:
        power -= p[-1]
    return float(np.sqrt(power / n**2) * 1e3)


def measurement_band(shaft_hz: float) -> tuple[float, float]:
    """The ISO 20816-3 measurement band for a machine's speed: (2, 1000) Hz below 600 r/min, else (10, 1000)."""
    return (2.0, 1000.0) if shaft_hz * 60 < 600 else (10.0, 1000.0)
