"""PNG figures of a run (the paper's Figs. 7–14: spectrum, Poincaré map, orbit). matplotlib, Agg, lazy."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from simulator.dynamics import DynamicsReport
from simulator.rig import Simulation


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_all(sim: Simulation, report: DynamicsReport, directory: Path, *, stem: str = "run",
             f_max_hz: float | None = None) -> list[Path]:
    """Write ``<stem>_spectrum.png``, ``<stem>_poincare.png``, ``<stem>_orbit.png``; return the paths."""
    plt = _pyplot()
    directory = Path(directory)
    paths = []
    title = sim.label or f"{sim.rpm:g} rpm"
    f_max = f_max_hz or min(sim.fs / 2, max(10 * report.lines["BPFI"]["hz"], 1000.0))

    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    sel = report.f <= f_max
    for ax, col, name in zip(axes, (0, 1), ("x (load direction)", "y")):
        ax.plot(report.f[sel], report.spectrum_g[sel, col], lw=0.7)
        for key, colour in (("VC", "C1"), ("BPFI", "C2"), ("2BSF", "C3")):
            ax.axvline(report.lines[key]["hz"], color=colour, lw=0.6, ls="--", label=key)
        ax.set_ylabel(f"{name}, g RMS")
        ax.legend(loc="upper right", fontsize=7)
    axes[0].set_title(f"{title}: spectrum of the rotor acceleration")
    axes[1].set_xlabel("frequency, Hz")
    fig.tight_layout()
    paths.append(directory / f"{stem}_spectrum.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5, 5))
    pts = report.section
    ax.plot(pts[:, 0] * 1e6, pts[:, 1] * 1e3, ".", ms=3)
    ax.set_xlabel("x, µm")
    ax.set_ylabel("dx/dt, mm/s")
    ax.set_title(f"Poincaré map (once per cage turn)\n{report.motion.describe()}", fontsize=9)
    fig.tight_layout()
    paths.append(directory / f"{stem}_poincare.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(5, 5))
    n0 = int(0.2 * sim.displacement_m.shape[0])
    ax.plot(sim.displacement_m[n0:, 0] * 1e6, sim.displacement_m[n0:, 1] * 1e6, lw=0.3)
    ax.set_xlabel("x, µm")
    ax.set_ylabel("y, µm")
    ax.set_title(f"orbit of the rotor centre\n{title}", fontsize=9)
    ax.set_aspect("equal", adjustable="datalim")
    fig.tight_layout()
    paths.append(directory / f"{stem}_orbit.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths


def plot_convergence(rows: list[dict], path: Path) -> Path:
    """Log-log error vs dt per case (rows: {"case", "dt", "error"}), with a dt² guide."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for case in dict.fromkeys(r["case"] for r in rows):
        sel = [r for r in rows if r["case"] == case]
        ax.loglog([r["dt"] for r in sel], [r["error"] for r in sel], "o-", label=case)
    dts = np.array(sorted({r["dt"] for r in rows}))
    ref = max(r["error"] for r in rows)
    ax.loglog(dts, ref * (dts / dts.max()) ** 2, "k--", lw=0.8, label="∝ dt²")
    ax.set_xlabel("dt, s")
    ax.set_ylabel("relative error")
    ax.legend(fontsize=7)
    ax.grid(True, which="both", lw=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
