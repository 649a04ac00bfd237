"""Studies behind docs/rig.md (here, above simulator, because they draw figures): the step-size convergence study and the 8-trial table.

    python -m monitor.report.rig_studies convergence DIR     figures + JSON of the convergence study
    python -m monitor.report.rig_studies trials DIR          the trial table (JSON) and each trial's PNGs

Both run their cases on a process pool (both cores).
"""
from __future__ import annotations

import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from simulator.dynamics import amplitude_spectrum, analyse, line_level, summarise
from simulator.kinematics import defect_frequencies
from simulator.params import G, RigParameters
from simulator.rig import simulate
from simulator.trials import TRIALS, run_trials, trial

# fs = 12.5 kHz: the output interval 80 µs is a whole number of every step below (k = 2 ... 128).
STUDY_FS = 12_500.0
STUDY_DTS = (4e-5, 2e-5, 1e-5, 5e-6, 2.5e-6, 1.25e-6)
REFERENCE_DT = 6.25e-7
LINE_KEY = {"VC": "VC", "BPFO": "BPFO", "BPFI": "BPFI", "BSF": "2BSF"}


def _case(args):
    number, dt, duration_s = args
    t = trial(number)
    p = RigParameters(dt_max_s=dt)
    sim = simulate(p, t.defects, rpm=t.rpm, duration_s=duration_s, fs=STUDY_FS, settle_s=0.05)
    fr = t.rpm / 60.0
    k = defect_frequencies(p.bearing, fr)
    f_line = {"VC": k.vc, "BPFO": k.bpfo, "BPFI": k.bpfi, "BSF": k.two_bsf}[t.paper_line]
    acc = sim.rotor_accel_ms2 / G
    levels = []
    for col in (0, 1):
        f, a = amplitude_spectrum(acc[:, col], sim.fs)
        levels.append(line_level(f, a, f_line)[1])
    return {"trial": number, "dt": sim.dt, "x": sim.displacement_m, "levels": levels,
            "rms": acc.std(axis=0).tolist(), "iters": sim.newton_iterations_per_step}


def convergence_study(out_dir: Path, *, numbers=(3, 5, 6, 7, 8), duration_s: float = 1.0) -> dict:
    """Errors of waveform, characteristic-line level and RMS vs dt, against dt = 6.25e-7 s."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    jobs = [(n, dt, duration_s) for n in numbers for dt in STUDY_DTS + (REFERENCE_DT,)]
    with ProcessPoolExecutor(max_workers=2) as pool:
        results = list(pool.map(_case, jobs))
    rows = []
    for n in numbers:
        ref = next(r for r in results if r["trial"] == n and r["dt"] == REFERENCE_DT)
        span = np.ptp(ref["x"], axis=0).max()
        for r in results:
            if r["trial"] != n or r["dt"] == REFERENCE_DT:
                continue
            n_cmp = int(0.05 * STUDY_FS)  # waveform over the first 50 ms (before chaotic divergence)
            rows.append({
                "trial": n, "dt": r["dt"],
                "waveform_rel": float(np.abs(r["x"][:n_cmp] - ref["x"][:n_cmp]).max() / span),
                "line_rel": float(max(abs(a - b) / b for a, b in zip(r["levels"], ref["levels"]))),
                "rms_rel": float(max(abs(a - b) / b for a, b in zip(r["rms"], ref["rms"]))),
                "newton_iterations_per_step": r["iters"],
            })
    from monitor.report.plots import convergence_plot

    for metric, name in (("waveform_rel", "waveform"), ("line_rel", "line")):
        convergence_plot([{"case": f"trial {r['trial']}", "dt": r["dt"], "error": max(r[metric], 1e-16)}
                          for r in rows], out_dir / f"convergence_{name}.png")
    (out_dir / "convergence.json").write_text(json.dumps(rows, indent=1))
    return {"rows": rows}


def trial_table(out_dir: Path, *, duration_s: float = 20.0, fs: float = 25600.0) -> list[dict]:
    """Summaries of the 8 trials (rotor acceleration, no sensor path) and their PNG figures."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    summaries = run_trials(duration_s=duration_s, fs=fs, reduce=summarise)
    (out_dir / "trials.json").write_text(json.dumps(summaries, indent=1))
    return summaries


def trial_plots(out_dir: Path, *, duration_s: float = 20.0, fs: float = 25600.0) -> None:
    from monitor.report.plots import rig_plots

    for n in TRIALS:
        sim = run_trials([n], duration_s=duration_s, fs=fs, workers=1)[0]
        rig_plots(sim, analyse(sim), Path(out_dir), stem=f"trial{n}", f_max_hz=1500.0)


if __name__ == "__main__":
    what, where = sys.argv[1], Path(sys.argv[2])
    if what == "convergence":
        for row in convergence_study(where)["rows"]:
            print(json.dumps(row))
    elif what == "trials":
        for s in trial_table(where):
            print(json.dumps({k: s[k] for k in ("label", "rms_g", "dominant", "dominant_low", "motion")}))
        trial_plots(where)
    else:
        raise SystemExit("usage: python -m monitor.report.rig_studies convergence|trials DIR")
