"""The one validated parameter set of the virtual rig (the paper's 2-DOF model plus a sensor path).

Kankar, Sharma & Harsha (2011) give the bearing (Table 1: geometry, clearance 10 µm, spall widths) and a
contact constant, but never the rotor mass m, damping c, load W, unbalance Fu or spall depth s. The
values below are where each number comes from; PAPER.md §3's calibration table was the starting point.
"""
from __future__ import annotations

import json
import math
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from simulator.contact import KANKAR2011_STIFFNESS, bearing_stiffness
from simulator.errors import InputError
from simulator.geometry import BearingGeometry, lookup_bearing

G = 9.80665  # standard gravity, m/s² per g


class SensorPath(BaseModel):
    """Housing and accelerometer between the bearing and the recorded signal (``--sensor``).

    The paper's model outputs the acceleration of the rotor/inner-race centre. A real accelerometer sits
    on the housing, and what it records is dominated, above a few hundred Hz, by structural resonances
    that each impact rings (McFadden & Smith 1984; Randall & Antoni 2011 §2: the reason envelope analysis
    works). This path adds, per axis:

    - one housing mode (modal mass ``modal_mass_kg``, natural frequency ``resonance_hz``, damping ratio
      ``damping_ratio``) driven by the ball contact forces that the outer race passes to the housing;
    - the accelerometer output ``gain · (rotor acceleration + housing-mode acceleration) + noise``, with
      white Gaussian noise of ``noise_ms2_rms`` (m/s² RMS over the full band, at the output rate), drawn
      from a seeded generator so a run is reproducible.

    Defaults are calibrated, not from the paper: a 4 kHz mode with 3 % damping is typical of a small
    pedestal housing (Sawalhi & Randall, MSSP 22 (2008) 1924, model a pedestal resonance in the kHz
    range). The modal mass (0.2 kg, of the order of the housing's) sets how strongly the contact-force
    transients excite it: with it an outer-race spall at 5000 rpm reads ~2–3 g RMS on the housing, the
    healthy bearing ~0.2 g. The noise, 0.3 m/s² RMS (~30 mg over 12.8 kHz at fs = 25.6 kHz), stands for
    the broadband background of a running machine plus the sensor and DAQ, not the sensor alone (a
    general-purpose ICP accelerometer is ~1 mg): with it the healthy bearing's high band (above ~5 kHz,
    where its Hertz load-zone entries carry ~0.1 m/s²) is background-dominated, as on a real machine.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    resonance_hz: float = Field(default=4000.0, gt=10.0, lt=1e5)
    damping_ratio: float = Field(default=0.03, gt=0.0, lt=1.0)
    modal_mass_kg: float = Field(default=0.2, gt=0.0, lt=1e3)
    gain: float = Field(default=1.0, gt=0.0, lt=1e6)
    noise_ms2_rms: float = Field(default=0.3, ge=0.0, lt=1e4)
    seed: int = Field(default=0, ge=0)


class RigParameters(BaseModel):
    """Parameters of the 2-DOF Hertzian rotor–bearing model (PAPER.md §3), SI units.

    From the paper (Table 1): the bearing geometry (``kankar2011``: Nb 8, d 4.762 mm, D 23.5 mm, α 0) and
    ``clearance_m`` = 10 µm. The paper's contact constant is ``stiffness="kankar2011"`` (2.37e10 N/m^1.5).

    Computed: ``stiffness="hertz"`` (default) derives K from the geometry by Hertz theory (Harris; see
    `simulator.contact`) with groove conformity 0.52 and bearing steel, 7.2e9 N/m^1.5. The paper's value
    is 3.3× this; it is kept as a named alternative because it cannot be reproduced from Table 1.

    Calibrated (the paper does not give them; starting values from PAPER.md §3, checked against Tables 4–5
    with this code, see docs/rig.md):

    - ``mass_kg`` = 0.3 kg: the rotor share on this bearing; it sets the contact resonance (~1 kHz).
    - ``damping_ns_per_m`` = 1000 N·s/m: with c = 200 the same lines appear but the overall RMS is 5–10×
      Table 4's; 1000 keeps the healthy VC level near the paper's 0.015 g (1000 rpm) and 0.10 g (5000 rpm).
    - ``load_n`` = 6 N radial load in +x (the paper's "vertical" x). Light, so the clearance matters.
    - ``unbalance_kgm`` = 3e-6 kg·m: Fu = m_e·ω², 0.03 N at 1000 rpm, 0.8 N at 5000 rpm.

    Numerical: ``dt_max_s`` = 1e-5 s, the largest Newmark step the convergence study (docs/rig.md) showed
    keeps line amplitudes within 0.5 % of dt = 1e-6 s with smoothed defect edges. The step actually used
    is the largest ≤ ``dt_max_s`` that divides the output sample interval 1/fs exactly.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    bearing: BearingGeometry = Field(default_factory=lambda: lookup_bearing("kankar2011"))
    mass_kg: float = Field(default=0.3, gt=0.0, lt=1e4)
    damping_ns_per_m: float = Field(default=1000.0, ge=0.0, lt=1e8)
    load_n: float = Field(default=6.0, ge=0.0, lt=1e6)
    unbalance_kgm: float = Field(default=3e-6, ge=0.0, lt=1.0)
    clearance_m: float = Field(default=10e-6, ge=-1e-3, lt=1e-3)
    stiffness: Literal["hertz", "kankar2011"] = "hertz"
    inner_conformity: float = Field(default=0.52, gt=0.5, lt=1.0)
    outer_conformity: float = Field(default=0.52, gt=0.5, lt=1.0)
    youngs_modulus_pa: float = Field(default=208e9, gt=1e9, lt=1e13)
    poisson_ratio: float = Field(default=0.3, gt=0.0, lt=0.5)
    dt_max_s: float = Field(default=1e-5, gt=1e-9, le=1e-3)
    sensor: SensorPath = Field(default_factory=SensorPath)

    @property
    def contact_stiffness(self) -> float:
        """Hertz constant K of one ball (both races in series), N/m^{3/2}."""
        if self.stiffness == "kankar2011":
            return KANKAR2011_STIFFNESS
        return bearing_stiffness(
            self.bearing, inner_conformity=self.inner_conformity, outer_conformity=self.outer_conformity,
            youngs_modulus=self.youngs_modulus_pa, poisson_ratio=self.poisson_ratio,
        )

    @property
    def cage_ratio(self) -> float:
        """Cage speed / shaft speed, (1 − (d/D)·cos α)/2 (PAPER.md §3: ω_cage = ω(1 − d/D)/2 at α = 0)."""
        return 0.5 * (1.0 - self.bearing.diameter_ratio)

    @property
    def spin_ratio(self) -> float:
        """Ball spin speed (relative to the cage) / shaft speed, D/(2d)·(1 − r²) (the standard BSF)."""
        g = self.bearing
        r = g.diameter_ratio
        return g.pitch_diameter / (2.0 * g.ball_diameter) * (1.0 - r * r)

    def to_json(self) -> str:
        """All parameters as one JSON object (what .npz recordings store), plus the derived K."""
        d = json.loads(self.model_dump_json())
        d["contact_stiffness_n_per_m1_5"] = self.contact_stiffness
        return json.dumps(d, sort_keys=True)


def step_for(fs: float, dt_max_s: float) -> tuple[float, int]:
    """(dt, k): the largest step dt ≤ ``dt_max_s`` with k·dt = 1/fs exactly (k integer ≥ 1)."""
    if not (math.isfinite(fs) and fs > 0):
        raise InputError(f"fs must be positive, got {fs!r}")
    k = max(1, math.ceil((1.0 / fs) / dt_max_s - 1e-9))
    return 1.0 / (fs * k), k
