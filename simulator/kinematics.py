"""Characteristic defect frequencies of a rolling-element bearing with a stationary outer race.

Standard kinematics (Harris & Kotzalas, *Rolling Bearing Analysis*, 5th ed., §8; Randall & Antoni,
MSSP 25 (2011) 485, Eq. 1–4), with ``fr`` the shaft frequency and ``r = (d/D)·cos(alpha)``:

    FTF  = fr/2 · (1 − r)                 cage (fundamental train)
    BPFO = Nb · fr/2 · (1 − r)            ball pass, outer race
    BPFI = Nb · fr/2 · (1 + r)            ball pass, inner race
    BSF  = D/(2d) · fr · (1 − r²)         ball spin; a ball spall strikes both races: 2·BSF
    VC   = Nb · FTF                       varying compliance (healthy bearing; equals BPFO)
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Literal

from simulator.errors import InputError
from simulator.geometry import BearingGeometry

BsfConvention = Literal["standard", "kankar2011"]


@dataclass(frozen=True)
class DefectFrequencies:
    """Defect frequencies in Hz for one shaft speed.

    ``bsf`` is the ball spin frequency by the convention named in ``bsf_convention``: ``"standard"``
    is D/(2d)·fr·(1 − r²); ``"kankar2011"`` is the paper's printed D/(2d)·fr, which drops the
    (1 − r²) factor (PAPER.md §2 erratum, +4.3 % for its bearing). A ball defect shows at ``two_bsf``.
    """

    shaft_hz: float
    ftf: float
    bpfo: float
    bpfi: float
    bsf: float
    vc: float
    bsf_convention: BsfConvention = "standard"

    @property
    def two_bsf(self) -> float:
        """Twice the ball spin frequency: the rate at which a ball spall strikes the races."""
        return 2.0 * self.bsf

    def orders(self) -> dict[str, float]:
        """The frequencies as multiples of the shaft speed (orders)."""
        return {k: getattr(self, k) / self.shaft_hz for k in ("ftf", "bpfo", "bpfi", "bsf", "vc")}

    def as_dict(self) -> dict[str, float | str]:
        d = asdict(self)
        d["two_bsf"] = self.two_bsf
        return d


def defect_frequencies(
    geometry: BearingGeometry, shaft_hz: float, *, bsf_convention: BsfConvention = "standard"
) -> DefectFrequencies:
    """Defect frequencies of ``geometry`` at shaft frequency ``shaft_hz`` (Hz), outer race stationary."""
    if not (math.isfinite(shaft_hz) and shaft_hz > 0):
        raise InputError(f"shaft speed must be positive and finite, got {shaft_hz!r} Hz")
    r = geometry.diameter_ratio
    nb = geometry.balls
    ftf = 0.5 * shaft_hz * (1.0 - r)
    if bsf_convention == "standard":
        bsf = geometry.pitch_diameter / (2.0 * geometry.ball_diameter) * shaft_hz * (1.0 - r * r)
    elif bsf_convention == "kankar2011":
        bsf = geometry.pitch_diameter / (2.0 * geometry.ball_diameter) * shaft_hz
    else:
        raise InputError(f"unknown BSF convention {bsf_convention!r}: 'standard' or 'kankar2011'")
    return DefectFrequencies(
        shaft_hz=shaft_hz,
        ftf=ftf,
        bpfo=nb * ftf,
        bpfi=0.5 * nb * shaft_hz * (1.0 + r),
        bsf=bsf,
        vc=nb * ftf,
        bsf_convention=bsf_convention,
    )
