"""The Newmark integrator against analytic truths and an independent solver (issue 3 acceptance)."""
from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from simulator import newmark as nm
from simulator.defects import Defect, pack_defects
from simulator.model import NumpyModel, initial_state, pack_parameters, static_equilibrium
from simulator.params import RigParameters
from simulator.rig import Rig

RPM = 5000.0
OMEGA = RPM * 2 * math.pi / 60
T_S = 0.02  # 20 ms: ~5 BPFO periods at 5000 rpm, ~25 periods of the ~1.2 kHz contact resonance
FS = 10_000.0


def newmark_run(params: RigParameters, defects, dt_max: float, duration: float = T_S) -> np.ndarray:
    """Displacement (n, 2) at FS from a run starting at the static equilibrium (no settling)."""
    rig = Rig(params.model_copy(update={"dt_max_s": dt_max}), defects, rpm=RPM, fs=FS, settle_s=0.0)
    return rig.read(int(round(duration * FS))).displacement_m


@pytest.mark.parametrize("kind, dts", [
    ("none", (1e-5, 5e-6, 2.5e-6)),
    ("outer", (1e-5, 5e-6, 2.5e-6)),
    ("ball", (1e-5, 5e-6, 2.5e-6)),
    # The 1 mm inner spall passes a ball in 0.17 ms at 5000 rpm; its smoothed edges last 34 µs, only
    # ~3 steps at 1e-5 s, so the asymptotic (second-order) regime starts at 5e-6 s (docs/rig.md).
    ("inner", (5e-6, 2.5e-6, 1.25e-6)),
])
def test_second_order_convergence_on_halving_dt(kind, dts):
    defects = () if kind == "none" else (Defect(kind=kind),)
    p = RigParameters()
    ref = newmark_run(p, defects, dts[-1] / 8, 0.01)
    err = np.array([np.abs(newmark_run(p, defects, dt, 0.01) - ref).max() for dt in dts])
    order = np.polyfit(np.log(dts), np.log(err), 1)[0]
    # Second order: error ∝ dt². Contact-loss instants (the Hertz force has an unbounded second
    # derivative there) make single halvings scatter (ratios 3.2–5.1 measured on the outer case), so
    # the order is fitted over two halvings; first order would give ~1.
    assert 1.8 < order < 2.4, (err, order)


@pytest.mark.parametrize("defects", [
    (Defect(kind="outer"), Defect(kind="inner"), Defect(kind="ball")),
    (Defect(kind="outer", shape="pit", depth_m=20e-6), Defect(kind="ball", shape="pit", ball_index=3)),
], ids=["bumps-all-three", "pits"])
def test_agrees_with_solve_ivp_dop853(defects):
    p = RigParameters()
    table = pack_defects(defects, p.bearing)
    z0 = initial_state(p, sensor=False, defects=table, omega=OMEGA)
    model = NumpyModel(p, table, OMEGA)
    t_eval = np.arange(1, int(round(T_S * FS)) + 1) / FS
    sol = solve_ivp(model.rhs, (0.0, T_S), z0[:4], method="DOP853", rtol=1e-10,
                    atol=[1e-15, 1e-15, 1e-12, 1e-12], t_eval=t_eval, vectorized=True)
    assert sol.status == 0
    ref = sol.y[:2].T
    coarse = newmark_run(p, defects, 1e-5)
    fine = newmark_run(p, defects, 5e-6)
    # The difference must be the Newmark truncation error: for a second-order method the error at dt
    # is ≈ 4/3·|x(dt) − x(dt/2)| (Richardson). Allow twice that, plus 1e-12 m for DOP853's tolerance
    # (rtol 1e-10 on ~1e-5 m). A wrong force, defect profile or angle would miss this by orders of magnitude.
    richardson = 4.0 / 3.0 * np.abs(coarse - fine).max()
    err = np.abs(coarse - ref).max()
    assert err <= 2.0 * richardson + 1e-12, (err, richardson)
    # And in absolute terms: within 0.1 % of the displacement's peak-to-peak swing at dt = 1e-5 s.
    assert err <= 1e-3 * np.ptp(ref, axis=0).max()


@pytest.mark.parametrize("cage", [0.0, 0.3])
def test_static_equilibrium_under_load_alone(cage):
    p = RigParameters(unbalance_kgm=0.0)
    pk = pack_parameters(p, sensor=False)
    z = nm.new_state(cage=cage)  # from rest at the centre: free flight across the clearance, then it settles
    z[nm.S_AX] = p.load_n / p.mass_kg
    out = np.empty((2000, nm.N_OUT))
    nm.integrate(z, pk, np.zeros((0, 9)), 2000, 10, 1e-5, 0.0, 0.0, out)  # 0.2 s, cage at rest
    k = p.contact_stiffness
    theta = cage + 2 * np.pi * np.arange(p.bearing.balls) / p.bearing.balls
    if cage == 0.0:
        # Balls symmetric about x: y = 0 and x solves one scalar equation, by an independent root finder.
        x_eq = brentq(lambda x: np.sum(k * np.maximum(x * np.cos(theta) - p.clearance_m, 0) ** 1.5
                                       * np.cos(theta)) - p.load_n, p.clearance_m, 1e-3, xtol=1e-18)
        expected = np.array([x_eq, 0.0])
    else:
        expected = static_equilibrium(p, cage=cage)
    # Transients decay as exp(−ζ ω t) with ζ ≈ 0.2 at ~1.2 kHz: gone by 0.2 s. 1e-16 m absolute is
    # the Newton tolerance scale; 1e-9 relative leaves room for rounding in the force sums.
    assert np.allclose(out[-1, :2], expected, rtol=1e-9, atol=1e-16), (out[-1, :2], expected)
    assert abs(out[-1, nm.O_VX]) < 1e-12
    # The load is carried by compressed balls: force balance at the final state.
    d = np.maximum(out[-1, 0] * np.cos(theta) + out[-1, 1] * np.sin(theta) - p.clearance_m, 0)
    assert np.sum(k * d ** 1.5 * np.cos(theta)) == pytest.approx(p.load_n, rel=1e-9)


def test_energy_conserved_undamped_unforced_linearised():
    # Linear springs (exponent 1) with a 5 µm preload keep every ball in contact: an isotropic linear
    # system (Σ cos² θ_i = Nb/2 for equally spaced balls), so energy is invariant although the cage turns.
    p = RigParameters(damping_ns_per_m=0.0, load_n=0.0, unbalance_kgm=0.0, clearance_m=-5e-6)
    pk = pack_parameters(p, sensor=False, contact_exponent=1.0, newton_tol_m=1e-20)
    pk[nm.P_K] = 1e7  # N/m per ball: a ~1.3 kHz mode with 0.3 kg
    z = nm.new_state()
    z[nm.S_X], z[nm.S_Y], z[nm.S_VX], z[nm.S_VY] = 1e-6, -0.4e-6, 2e-3, 5e-3
    k_total = pk[nm.P_K] * p.bearing.balls / 2
    z[nm.S_AX], z[nm.S_AY] = -k_total * z[nm.S_X] / p.mass_kg, -k_total * z[nm.S_Y] / p.mass_kg
    out = np.empty((2000, nm.N_OUT))
    nm.integrate(z, pk, np.zeros((0, 9)), 2000, 5, 1e-5, 2 * np.pi * 50, 0.0, out)  # 0.1 s, ~130 periods

    def energy(x, y, vx, vy, cage):
        theta = cage[:, None] + 2 * np.pi * np.arange(p.bearing.balls) / p.bearing.balls
        d = x[:, None] * np.cos(theta) + y[:, None] * np.sin(theta) - p.clearance_m
        assert (d > 0).all()  # the linearisation holds only with every ball in contact
        return 0.5 * p.mass_kg * (vx ** 2 + vy ** 2) + 0.5 * pk[nm.P_K] * (d ** 2).sum(1)

    e = energy(out[:, 0], out[:, 1], out[:, 2], out[:, 3], out[:, nm.O_CAGE])
    e0 = energy(np.array([1e-6]), np.array([-0.4e-6]), np.array([2e-3]), np.array([5e-3]), np.array([0.0]))[0]
    # Average-acceleration Newmark conserves the energy of a linear undamped system exactly; what is
    # left is rounding over 10⁴ steps (~1e-12 relative). The oscillating part of the energy is ~50 %.
    assert np.abs(e / e0 - 1).max() < 1e-9


def test_newton_stopping_rule_bounds_the_error():
    # The default tolerance (1e-14 m) accepts most steps after one Newton update, on the Hertz remainder
    # bound; a 1e-20 m tolerance forces full convergence. The two runs must agree to ~the tolerance
    # (errors of 1e-14 m per step, damped by the dynamics, stay below 1e-12 m over 2000 steps).
    p = RigParameters()
    defects = (Defect(kind="outer"), Defect(kind="ball"))
    table = pack_defects(defects, p.bearing)
    runs = []
    for tol in (None, 1e-20):
        pk = pack_parameters(p, sensor=False, newton_tol_m=tol)
        z = initial_state(p, sensor=False, defects=table, omega=OMEGA)
        out = np.empty((500, nm.N_OUT))
        nm.integrate(z, pk, table, 500, 4, 1e-5, OMEGA, 0.0, out)
        runs.append((out[:, :2], z[nm.S_ITER] / z[nm.S_STEPS]))
    assert np.abs(runs[0][0] - runs[1][0]).max() < 1e-12
    assert runs[0][1] < 1.2 < runs[1][1]  # the rule does save the second iteration
