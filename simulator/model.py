"""The equations of the 2-DOF Hertzian rotor–bearing model (Kankar et al. 2011 Eq. 5; PAPER.md §3).

    m x'' + c x' + Σ_i K (x cos θ_i + y sin θ_i − γ + s_i(t))_+^{3/2} cos θ_i = W + Fu_x(t)
    m y'' + c y' + Σ_i K (x cos θ_i + y sin θ_i − γ + s_i(t))_+^{3/2} sin θ_i = Fu_y(t)
    θ_i = 2π(i − 1)/Nb + θ_cage(t)

x is the load direction (+x, the paper's "vertical"), y the other. The unbalance m_e at shaft angle φ
gives Fu = m_e·(ω² cos φ + ω' sin φ, ω² sin φ − ω' cos φ) (the ω' terms matter only on a speed ramp).

This module holds the parameter packing for the compiled integrator (simulator.newmark), the static
equilibrium, and a vectorised numpy right-hand side of the same equations for scipy's ``solve_ivp``
(the reference the integrator is tested against, and the baseline of the ``rig_vs_lsoda`` benchmark).
"""
from __future__ import annotations

import math

import numpy as np
from scipy.optimize import root

from simulator import newmark as nm
from simulator.defects import profile
from simulator.params import RigParameters


def pack_parameters(params: RigParameters, *, sensor: bool, contact_exponent: float = 1.5,
                    newton_tol_m: float | None = None) -> np.ndarray:
    """The integrator's parameter vector (see simulator.newmark.P_*).

    ``contact_exponent`` is 3/2 (Hertz) except in the linearised energy test (1: linear springs).
    Newton stops when |dx| + |dy| ≤ ``newton_tol_m`` (default 1e-9 of the clearance magnitude, or 1e-15 m),
    far below the O(dt²) truncation error.
    """
    p = np.zeros(nm.N_PARAMS)
    p[nm.P_M] = params.mass_kg
    p[nm.P_C] = params.damping_ns_per_m
    p[nm.P_W] = params.load_n
    p[nm.P_ME] = params.unbalance_kgm
    p[nm.P_GAMMA] = params.clearance_m
    p[nm.P_K] = params.contact_stiffness
    p[nm.P_EXPO] = contact_exponent
    p[nm.P_NB] = params.bearing.balls
    p[nm.P_CAGE] = params.cage_ratio
    p[nm.P_SPIN] = params.spin_ratio
    if sensor:
        s = params.sensor
        wn = 2.0 * math.pi * s.resonance_hz
        p[nm.P_MH] = s.modal_mass_kg
        p[nm.P_CH] = 2.0 * s.damping_ratio * wn * s.modal_mass_kg
        p[nm.P_KH] = wn * wn * s.modal_mass_kg
    p[nm.P_TOL] = newton_tol_m if newton_tol_m is not None else max(1e-9 * abs(params.clearance_m), 1e-15)
    return p


def ball_angles(cage: float, nb: int) -> np.ndarray:
    """θ_i = θ_cage + 2π i / Nb, shape (Nb,), rad."""
    return cage + 2.0 * np.pi * np.arange(nb) / nb


def defect_deflection(cage: float, shaft: float, spin: float, p: np.ndarray, defects: np.ndarray) -> np.ndarray:
    """s_i − γ for each ball, shape (Nb,), m: the defect deflections of simulator.defects at these angles."""
    nb = int(p[nm.P_NB])
    theta = ball_angles(cage, nb)
    s = np.full(nb, -p[nm.P_GAMMA])
    for row in defects:
        if row[0] == 2.0:
            b = int(row[6])
            s[b] += profile(spin - row[1], row) + profile(spin - row[1] - np.pi, row)
        else:
            ref = row[1] if row[0] == 0.0 else row[1] + shaft
            s += profile(theta - ref, row)
    return s


def contact_force(xy: np.ndarray, theta: np.ndarray, offset: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Σ_i K (x cos θ_i + y sin θ_i + offset_i)_+^n (cos θ_i, sin θ_i), N.

    xy : (2,) or (2, k) displacement (m); theta, offset : (Nb,). Returns (2,) or (2, k).
    """
    c, s = np.cos(theta), np.sin(theta)
    xy = np.asarray(xy, dtype=float)
    x, y = xy[0], xy[1]
    d = np.multiply.outer(c, x) + np.multiply.outer(s, y) + offset.reshape((-1,) + (1,) * np.ndim(x))
    f = p[nm.P_K] * np.maximum(d, 0.0) ** p[nm.P_EXPO]
    shape = (-1,) + (1,) * np.ndim(x)
    return np.stack([(f * c.reshape(shape)).sum(0), (f * s.reshape(shape)).sum(0)])


def static_equilibrium(params: RigParameters, *, cage: float = 0.0, shaft: float = 0.0, spin: float = 0.0,
                       defects: np.ndarray | None = None, force: tuple[float, float] | None = None) -> np.ndarray:
    """Displacement (x, y) in m where the ball forces balance ``force`` (default (W, 0)) at frozen angles."""
    p = pack_parameters(params, sensor=False)
    table = np.zeros((0, 9)) if defects is None else defects
    nb = params.bearing.balls
    theta = ball_angles(cage, nb)
    offset = defect_deflection(cage, shaft, spin, p, table)
    fx, fy = (params.load_n, 0.0) if force is None else force
    if fx == 0.0 and fy == 0.0 and params.clearance_m >= 0:
        return np.zeros(2)
    # A guess beyond the clearance in the load direction, where at least one ball is loaded.
    scale = (max(math.hypot(fx, fy), 1e-9) / p[nm.P_K]) ** (2.0 / 3.0)
    direction = np.array([fx, fy]) / max(math.hypot(fx, fy), 1e-300)
    guess = direction * (max(params.clearance_m, 0.0) + scale)
    sol = root(lambda xy: contact_force(xy, theta, offset, p) - np.array([fx, fy]), guess,
               method="hybr", options={"xtol": 1e-14})
    return sol.x


def initial_state(params: RigParameters, *, sensor: bool, defects: np.ndarray, omega: float = 0.0,
                  cage: float = 0.0, shaft: float = 0.0, spin: float = 0.0) -> np.ndarray:
    """Start at rest at the static equilibrium under W (and the housing at its static deflection).

    The initial accelerations satisfy the equations of motion at t = 0 with the unbalance of shaft speed
    ``omega`` (rad/s): Newmark is second order only from consistent initial accelerations (with a₀ = 0
    the error of the whole run is O(dt)).
    """
    z = nm.new_state(shaft=shaft, cage=cage, spin=spin)
    xy = static_equilibrium(params, cage=cage, shaft=shaft, spin=spin, defects=defects)
    z[nm.S_X], z[nm.S_Y] = xy
    p0 = pack_parameters(params, sensor=False)
    theta = ball_angles(cage, params.bearing.balls)
    fc = contact_force(xy, theta, defect_deflection(cage, shaft, spin, p0, defects), p0)
    fu = params.unbalance_kgm * omega ** 2 * np.array([math.cos(shaft), math.sin(shaft)])
    z[nm.S_AX], z[nm.S_AY] = (np.array([params.load_n, 0.0]) + fu - fc) / params.mass_kg
    z[nm.S_AXP], z[nm.S_AYP] = z[nm.S_AX], z[nm.S_AY]  # no jerk estimate before the first step
    if sensor:
        p = pack_parameters(params, sensor=True)
        z[nm.S_HX], z[nm.S_HY] = fc / p[nm.P_KH]
    return z


class NumpyModel:
    """First-order form of the same equations for ``solve_ivp``, state (x, y, vx, vy) at constant speed.

    ``rhs(t, z)`` accepts z of shape (4,) or (4, k) (``vectorized=True``); angles at time t are the
    initial angles plus ω·t times the cage / spin ratios, exactly what the integrator accumulates.
    """

    def __init__(self, params: RigParameters, defects: np.ndarray, omega: float, *,
                 shaft0: float = 0.0, cage0: float = 0.0, spin0: float = 0.0, contact_exponent: float = 1.5):
        self.p = pack_parameters(params, sensor=False, contact_exponent=contact_exponent)
        self.defects = defects
        self.omega = omega
        self.angles0 = (shaft0, cage0, spin0)
        self.nb = params.bearing.balls
        self.nfev = 0

    def forcing(self, t: float) -> tuple[np.ndarray, np.ndarray, float, float]:
        shaft0, cage0, spin0 = self.angles0
        phi = self.omega * t
        shaft, cage, spin = shaft0 + phi, cage0 + phi * self.p[nm.P_CAGE], spin0 + phi * self.p[nm.P_SPIN]
        theta = ball_angles(cage, self.nb)
        offset = defect_deflection(cage, shaft, spin, self.p, self.defects)
        w2me = self.p[nm.P_ME] * self.omega ** 2
        return theta, offset, self.p[nm.P_W] + w2me * math.cos(shaft), w2me * math.sin(shaft)

    def rhs(self, t: float, z: np.ndarray) -> np.ndarray:
        self.nfev += 1
        theta, offset, fx, fy = self.forcing(t)
        fc = contact_force(z[:2], theta, offset, self.p)
        m, c = self.p[nm.P_M], self.p[nm.P_C]
        ax = (fx - c * z[2] - fc[0]) / m
        ay = (fy - c * z[3] - fc[1]) / m
        return np.stack([z[2], z[3], ax, ay])
