"""Localised defects (spalls) on the outer race, inner race or a ball, as an extra contact deflection s_i(t).

Kankar et al. (2011) §2.3 add a deflection s to the Hertz bracket of ball i while it is over a spall:
Q_i = K·(x cos θ_i + y sin θ_i − γ + s_i)_+^{3/2}. Which ball is over the spall follows the kinematics:

- outer race: the spall is fixed at angle ``position_rad`` (0 = the load-zone centre, +x);
- inner race: it turns with the shaft, at ``position_rad`` + shaft angle;
- ball: ball ``ball_index`` carries it; the ball spins at the (standard) ball spin speed relative to the
  cage and meets the outer race at spin angle ``position_rad`` and the inner race half a turn later, so
  the defect strikes twice per spin revolution (2·BSF), carried round the load zone by the cage (± FTF).

The angular width follows from the spall width w along the rolling direction and the radius of the
surface it lies on: w/(Do/2) for the outer race, w/(Di/2) for the inner race, w/(d/2) for a ball
(PAPER.md §3: 2 mm → 0.1415 rad on the outer race).

Two shapes:

- ``bump`` (the paper's): s = +depth over the spall, entry and exit smoothed over ``edge_fraction`` of the
  half width by a C² quintic smoothstep (with sharp edges fixed-step Newmark is only first order);
- ``pit`` (a physical spall): the ball drops into it, s = −min(depth, u²/(2 R)), u the distance from the
  nearer edge in m, R the effective radius of curvature of the two surfaces in the rolling plane
  (1/R = 2/d ∓ 2/D_race). A ball cannot reach the bottom of a spall narrower than 2·sqrt(2 R depth): it
  bridges it and drops at most (w/2)²/(2R); it unloads, then strikes the exit edge. The entry is
  naturally smooth (zero slope at the edge).
"""
from __future__ import annotations

from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from simulator.errors import InputError
from simulator.geometry import BearingGeometry

DefectKind = Literal["outer", "inner", "ball"]
KIND_CODE = {"outer": 0, "inner": 1, "ball": 2}
SHAPE_CODE = {"bump": 0, "pit": 1}

# Table 1 of the paper: spalls of 2 mm on the outer race and the ball, 1 mm on the inner race.
DEFAULT_WIDTH_M = {"outer": 2e-3, "inner": 1e-3, "ball": 2e-3}
# Bump heights from the calibration of PAPER.md §3 (the paper gives none); pit depth a typical spall.
DEFAULT_BUMP_M = {"outer": 1e-6, "inner": 3e-6, "ball": 3e-6}
DEFAULT_PIT_M = 100e-6

# Columns of the packed defect table the integrator reads (one row per defect).
# kind, position (rad), half width (rad), depth (m), edge fraction, shape, ball index, R (m), half width (m)
N_COLUMNS = 9


class Defect(BaseModel):
    """One spall. ``width_m``/``depth_m`` default to the paper's widths and the calibrated depths."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    kind: DefectKind
    width_m: float | None = Field(default=None, gt=0.0, lt=0.05)
    depth_m: float | None = Field(default=None, gt=0.0, lt=0.01)
    shape: Literal["bump", "pit"] = "bump"
    position_rad: float = 0.0
    edge_fraction: float = Field(default=0.2, gt=0.0, le=1.0)
    ball_index: int = Field(default=0, ge=0)

    @property
    def width(self) -> float:
        return self.width_m if self.width_m is not None else DEFAULT_WIDTH_M[self.kind]

    @property
    def depth(self) -> float:
        if self.depth_m is not None:
            return self.depth_m
        return DEFAULT_BUMP_M[self.kind] if self.shape == "bump" else DEFAULT_PIT_M

    def surface_radius(self, g: BearingGeometry) -> float:
        """Radius of the surface the spall lies on, m (Do/2, Di/2 or d/2)."""
        return {"outer": g.outer_race_diameter, "inner": g.inner_race_diameter,
                "ball": g.ball_diameter}[self.kind] / 2.0

    def angular_half_width(self, g: BearingGeometry) -> float:
        """Half the angular width, rad: (w/2) / surface radius."""
        half = 0.5 * self.width / self.surface_radius(g)
        if half >= np.pi / 2:
            raise InputError(f"a {self.width * 1e3:g} mm spall is wider than half the {self.kind} circumference")
        return half

    def contact_radius(self, g: BearingGeometry) -> float:
        """Effective radius R of ball and race in the rolling plane, m (1/R = 2/d + 2/Di or 2/d − 2/Do)."""
        inv_outer = 2.0 / g.ball_diameter - 2.0 / g.outer_race_diameter
        inv_inner = 2.0 / g.ball_diameter + 2.0 / g.inner_race_diameter
        inv = {"outer": inv_outer, "inner": inv_inner, "ball": 0.5 * (inv_outer + inv_inner)}[self.kind]
        return 1.0 / inv


def pack_defects(defects: tuple[Defect, ...] | list[Defect], g: BearingGeometry) -> np.ndarray:
    """The defect table, shape (n, N_COLUMNS) float64, that the integrator and the numpy model read."""
    rows = np.zeros((len(defects), N_COLUMNS))
    for i, d in enumerate(defects):
        if d.kind == "ball" and d.ball_index >= g.balls:
            raise InputError(f"ball_index {d.ball_index} but the bearing has {g.balls} balls")
        rows[i] = (KIND_CODE[d.kind], d.position_rad, d.angular_half_width(g), d.depth, d.edge_fraction,
                   SHAPE_CODE[d.shape], d.ball_index, d.contact_radius(g), 0.5 * d.width)
    return rows


def parse_defects(spec: str) -> tuple[Defect, ...]:
    """``"none"``, ``"outer"``, ``"inner,ball"``, ... → defects with the paper's defaults."""
    names = [s.strip().lower() for s in spec.split(",") if s.strip()]
    if not names:
        raise InputError("empty defect list: give none, outer, inner, ball or a comma-separated mix")
    if names == ["none"]:
        return ()
    bad = [n for n in names if n not in KIND_CODE]
    if bad or "none" in names:
        raise InputError(f"unknown defect {bad or ['none']}: use none, or outer, inner, ball (comma-separated)")
    if len(set(names)) != len(names):
        raise InputError(f"defect listed twice in {spec!r}")
    return tuple(Defect(kind=n) for n in names)


def smoothstep(g: np.ndarray) -> np.ndarray:
    """C² quintic 6g⁵ − 15g⁴ + 10g³ on [0, 1] (0 and 1 outside)."""
    g = np.clip(g, 0.0, 1.0)
    return g * g * g * (g * (6.0 * g - 15.0) + 10.0)


def profile(offset: np.ndarray, row: np.ndarray) -> np.ndarray:
    """Deflection s (m) added by one defect (a row of the table) at angular offsets ``offset`` (rad).

    Vectorised numpy twin of the integrator's scalar profile (simulator.newmark); the solve_ivp
    agreement test checks the two against each other through whole runs.
    """
    wrapped = (np.asarray(offset) + np.pi) % (2.0 * np.pi) - np.pi
    hw, depth, edge, shape, radius = row[2], row[3], row[4], row[5], row[7]
    u = np.abs(wrapped) / hw
    inside = u < 1.0
    if shape == 0:
        return np.where(inside, depth * smoothstep((1.0 - u) / edge), 0.0)
    # Pit: u·L is the distance from the nearer edge along the surface in m (arc ≈ chord here).
    dist = (1.0 - u) * row[8]
    return np.where(inside, -np.minimum(depth, dist * dist / (2.0 * radius)), 0.0)
