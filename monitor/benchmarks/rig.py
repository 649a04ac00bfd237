"""Virtual rig speed (issue 3): trial 6 (outer race, 5000 rpm), 1 s simulated at dt = 1e-5 s.

- ``rig_realtime_factor``: simulated seconds per wall second of the compiled Newmark integrator on one
  core (the streaming path, `Rig.read`), best of 3 after a warm-up (compilation is cached, not timed).
- ``rig_vs_lsoda``: wall time of scipy ``solve_ivp(method="LSODA", rtol=1e-6)`` on the same equations with
  the vectorised numpy right-hand side (`simulator.model.NumpyModel`), over the same 1 s, divided by the
  integrator's. ``rig_lsoda_max_diff_rel`` is their largest displacement difference relative to the
  displacement's peak-to-peak, to show that both solved the same problem to comparable accuracy.
- ``rig_trials_pool_speedup``: the 8 DOE trials (10 s each at 25.6 kHz, each simulated and analysed:
  spectrum, Poincaré section, class) serially vs on a process pool of 2 workers.
"""
from __future__ import annotations

import math
import time

NAME = "virtual rig (trial 6, 1 s at dt = 1e-5 s)"

FS = 25_000.0  # k = 4 steps of exactly 1e-5 s per output sample


def run(progress) -> dict[str, float]:
    import numpy as np
    from scipy.integrate import solve_ivp

    from simulator import RigParameters, Rig, run_trials, trial
    from simulator.defects import pack_defects
    from simulator.dynamics import summarise
    from simulator.model import NumpyModel, initial_state

    params = RigParameters()
    t6 = trial(6)
    n = int(FS)
    Rig(params, t6.defects, rpm=t6.rpm, fs=FS, settle_s=0.0).read(100)  # load the cached compilation
    best = math.inf
    block = None
    for _ in range(3):
        rig = Rig(params, t6.defects, rpm=t6.rpm, fs=FS, settle_s=0.0)
        assert rig.dt == 1e-5
        t0 = time.perf_counter()
        block = rig.read(n)
        best = min(best, time.perf_counter() - t0)
    rtf = 1.0 / best
    progress(f"Newmark: {best * 1e3:.1f} ms for 1 s ({rtf:.0f}x real time, "
             f"{rig.newton_iterations_per_step:.2f} Newton iterations/step)")

    omega = t6.rpm * 2 * math.pi / 60
    table = pack_defects(t6.defects, params.bearing)
    z0 = initial_state(params, sensor=False, defects=table, omega=omega)
    model = NumpyModel(params, table, omega)
    t_eval = np.arange(1, n + 1) / FS
    t0 = time.perf_counter()
    # atol: 1e-12 m is ~1e-6 of the motion (µm), 1e-8 m/s the same for velocities (~mm/s).
    sol = solve_ivp(model.rhs, (0.0, 1.0), z0[:4], method="LSODA", rtol=1e-6,
                    atol=[1e-12, 1e-12, 1e-8, 1e-8], t_eval=t_eval, vectorized=True)
    lsoda_s = time.perf_counter() - t0
    diff = np.abs(sol.y[:2].T - block.displacement_m).max() / np.ptp(block.displacement_m, axis=0).max()
    progress(f"LSODA: {lsoda_s:.2f} s, {model.nfev} RHS evaluations; max difference {diff:.2e} of peak-to-peak")

    t0 = time.perf_counter()
    run_trials(duration_s=10.0, workers=1, reduce=summarise)
    serial = time.perf_counter() - t0
    t0 = time.perf_counter()
    run_trials(duration_s=10.0, workers=2, reduce=summarise)
    pooled = time.perf_counter() - t0
    progress(f"8 trials x 10 s: serial {serial:.2f} s, pool of 2 {pooled:.2f} s")
    return {
        "rig_realtime_factor": rtf,
        "rig_vs_lsoda": lsoda_s / best,
        "rig_lsoda_max_diff_rel": float(diff),
        "rig_newton_iterations_per_step": rig.newton_iterations_per_step,
        "rig_trials_pool_speedup": serial / pooled,
    }
