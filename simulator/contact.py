"""Hertzian point-contact stiffness of a ball bearing, from the geometry (Harris).

A ball pressed against a raceway with force Q deflects (approaches) by δ, and Hertz theory gives
Q = K·δ^{3/2}. Harris & Kotzalas, *Rolling Bearing Analysis*, 5th ed., vol. 1 ch. 6 (§6.2–6.4) write the
point contact through the curvature sum Σρ and the curvature difference F(ρ):

    ρ_I1 = ρ_I2 = 2/d                        the ball, in both planes
    inner race:  ρ_II1 = 2/Di (convex),  ρ_II2 = −1/(f_i·d)  (groove radius f_i·d, concave)
    outer race:  ρ_II1 = −2/Do (concave), ρ_II2 = −1/(f_o·d)
    Σρ = ρ_I1 + ρ_I2 + ρ_II1 + ρ_II2,        F(ρ) = [(ρ_I1 − ρ_I2) + (ρ_II1 − ρ_II2)] / Σρ

The ellipticity κ = a/b of the contact ellipse solves F(ρ) = [(κ²+1)·ℰ − 2ℱ] / [(κ²−1)·ℰ], with ℱ, ℰ the
complete elliptic integrals of the first and second kind of modulus e² = 1 − 1/κ² (Harris Eq. 6.22–6.27).
With R = 1/Σρ and E' = 2 / [(1−ν₁²)/E₁ + (1−ν₂²)/E₂] (Hamrock & Anderson's convention) the approach is
δ = ℱ·[(9/(2ℰR))·(Q/(π κ E'))²]^{1/3}, hence

    K = π κ E' · sqrt(2 ℰ R / (9 ℱ³))       in N/m^{3/2}.

A ball loaded between both races is two Hertz springs in series carrying the same Q, so the deflections
add and the combined constant is K = [K_i^{−2/3} + K_o^{−2/3}]^{−3/2} (Harris Eq. 7.9). For steel on steel
and the kankar2011 bearing with groove conformity 0.52 this gives 7.2e9 N/m^{3/2}; the paper prints
K = 7.481e5 N/mm^{3/2} = 2.366e10 N/m^{3/2}, about 3.3× more (PAPER.md §3), offered as a named alternative.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from scipy.optimize import brentq
from scipy.special import ellipe, ellipk

from simulator.errors import InputError
from simulator.geometry import BearingGeometry

# The paper's effective contact constant: 7.481e5 N/mm^1.5 (Kankar et al. 2011, Eq. 11) in N/m^1.5.
KANKAR2011_STIFFNESS = 7.481e5 * (1e3) ** 1.5


@dataclass(frozen=True)
class HertzContact:
    """One ball–race point contact: constant K (N/m^1.5) and the ellipse shape (κ = a/b, ℱ, ℰ, R in m)."""

    stiffness: float
    kappa: float
    first_kind: float
    second_kind: float
    curvature_radius: float


def _ellipticity(f_rho: float) -> float:
    """κ = a/b solving Harris Eq. 6.22 for the curvature difference ``f_rho`` (0 ≤ F(ρ) < 1)."""
    if not 0.0 <= f_rho < 1.0:
        raise InputError(f"curvature difference F(rho) must lie in [0, 1), got {f_rho:g}")
    if f_rho < 1e-12:
        return 1.0  # two spheres: circular contact

    def residual(kappa: float) -> float:
        m = 1.0 - 1.0 / (kappa * kappa)
        e_k, k_k = ellipe(m), ellipk(m)
        return ((kappa * kappa + 1.0) * e_k - 2.0 * k_k) / ((kappa * kappa - 1.0) * e_k) - f_rho

    # The residual rises monotonically from −F(ρ) at κ → 1 to 1 − F(ρ) as κ → ∞.
    return brentq(residual, 1.0 + 1e-9, 1e4, xtol=1e-14, rtol=1e-14)


def point_contact(
    ball_diameter: float,
    race_diameter: float,
    groove_radius: float,
    *,
    concave_race: bool,
    youngs_modulus: float = 208e9,
    poisson_ratio: float = 0.3,
) -> HertzContact:
    """Hertz constant of one ball–race contact (Harris & Kotzalas 5th ed. §6.2–6.4), SI units.

    Parameters
    ----------
    ball_diameter : m.  race_diameter : contact diameter of the raceway in the rolling plane, m.
    groove_radius : raceway groove radius across the rolling direction, m (f·d).
    concave_race : True for the outer race (its rolling-plane curvature is concave).
    youngs_modulus, poisson_ratio : of both bodies (bearing steel by default: 208 GPa, 0.3).
    """
    if min(ball_diameter, race_diameter, groove_radius) <= 0:
        raise InputError("ball, race and groove dimensions must be positive")
    if groove_radius <= ball_diameter / 2:
        raise InputError("the groove radius must exceed the ball radius (conformity f > 0.5)")
    rho_ball = 2.0 / ball_diameter
    rho_race_roll = (-2.0 if concave_race else 2.0) / race_diameter
    rho_race_groove = -1.0 / groove_radius
    sum_rho = 2.0 * rho_ball + rho_race_roll + rho_race_groove
    f_rho = ((rho_ball - rho_ball) + (rho_race_roll - rho_race_groove)) / sum_rho
    kappa = _ellipticity(f_rho)
    m = 1.0 - 1.0 / (kappa * kappa)
    first, second = float(ellipk(m)), float(ellipe(m))
    radius = 1.0 / sum_rho
    e_prime = 2.0 / (2.0 * (1.0 - poisson_ratio ** 2) / youngs_modulus)
    stiffness = math.pi * kappa * e_prime * math.sqrt(2.0 * second * radius / (9.0 * first ** 3))
    return HertzContact(stiffness, kappa, first, second, radius)


def bearing_stiffness(
    geometry: BearingGeometry,
    *,
    inner_conformity: float = 0.52,
    outer_conformity: float = 0.52,
    youngs_modulus: float = 208e9,
    poisson_ratio: float = 0.3,
) -> float:
    """Combined inner + outer Hertz constant K of one ball, N/m^{3/2} (Harris Eq. 7.9: springs in series).

    Groove conformity f = groove radius / ball diameter (0.52 is a typical deep-groove value; the paper
    does not give it); the race diameters are the geometry's Di = D − d·cos α and Do = D + d·cos α.
    """
    d = geometry.ball_diameter
    inner = point_contact(d, geometry.inner_race_diameter, inner_conformity * d, concave_race=False,
                          youngs_modulus=youngs_modulus, poisson_ratio=poisson_ratio)
    outer = point_contact(d, geometry.outer_race_diameter, outer_conformity * d, concave_race=True,
                          youngs_modulus=youngs_modulus, poisson_ratio=poisson_ratio)
    return (inner.stiffness ** (-2.0 / 3.0) + outer.stiffness ** (-2.0 / 3.0)) ** (-1.5)
