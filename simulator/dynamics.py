"""Nonlinear-dynamics outputs of a run: spectrum and line levels, Poincaré map, orbit, motion class.

The paper (Kankar et al. 2011, Figs. 7–14) shows for each trial an FFT spectrum, a Poincaré map sampled
once per period, and an orbit plot, and calls the motion periodic, quasi-periodic or chaotic. Here:

- `amplitude_spectrum`: Hann-windowed one-sided spectrum scaled so that a sinusoid of amplitude A reads
  A/√2 (the "g RMS" of the paper's Tables 4–5) at its bin, whatever the record length.
- `poincare_section`: the state (x, ẋ, y, ẏ) each time the cage (or shaft) angle passes 0, linearly
  interpolated between samples (works through speed ramps, since it follows the integrated angle).
- `classify_motion`, the documented method:

  1. drop the first 20 % of the section points (transient);
  2. **period-n** if for some n ≤ 8 every point returns within ``tol`` (2 %) of the orbit's size after n
     sections: max_k |P_{k+n} − P_k| ≤ tol·size, size = the RMS radius of the (x, y) orbit about its
     mean, both in the coordinates (x, y) in m; the smallest such n is the period. The tolerance admits
     the tiny closed curve that the weak unbalance (shaft frequency, incommensurate with the cage's)
     draws on the map of a VC-dominated response, which the paper calls periodic;
  3. otherwise the **0–1 test for chaos** (Gottwald & Melbourne, SIAM J. Appl. Dyn. Syst. 8 (2009) 129,
     correlation method, median over 100 frequencies c ∈ (π/5, 4π/5)) on the section's x: K near 0 is
     regular (quasi-periodic), K near 1 chaotic; threshold 0.5. With fewer than 64 points the class is
     reported as ``undetermined`` rather than guessed.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from simulator.kinematics import defect_frequencies
from simulator.rig import Simulation


def amplitude_spectrum(x: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """(f in Hz, amplitude in RMS units of x) of a real signal ``x`` (n,) with a Hann window.

    Scaling: |X_k|·2/Σw/√2, so a sinusoid of amplitude A reads A/√2 at its bin (±0.5 % bin scalloping
    aside: Hann loses up to 15 % between bins, which `line_level` avoids by taking the local maximum
    of ±2 bins around the expected line — still a lower bound off-bin).
    """
    x = np.asarray(x, dtype=float)
    w = np.hanning(x.size)
    spec = np.abs(np.fft.rfft((x - x.mean()) * w)) * 2.0 / w.sum() / np.sqrt(2.0)
    return np.fft.rfftfreq(x.size, 1.0 / fs), spec


def line_level(f: np.ndarray, a: np.ndarray, f0: float, tol_hz: float | None = None) -> tuple[float, float]:
    """(frequency, level) of the largest bin within ±tol_hz of f0 (default ±2 bins)."""
    df = f[1] - f[0]
    tol = 2.0 * df if tol_hz is None else max(tol_hz, df)
    sel = np.flatnonzero(np.abs(f - f0) <= tol)
    if sel.size == 0:
        return f0, 0.0
    i = sel[np.argmax(a[sel])]
    return float(f[i]), float(a[i])


def poincare_section(sim: Simulation, *, phase: str = "cage") -> np.ndarray:
    """(k, 4) states (x, ẋ, y, ẏ) where the cage (or shaft) angle wraps through 0; m and m/s."""
    angle = sim.cage_angle if phase == "cage" else sim.shaft_angle
    wraps = np.flatnonzero(np.diff(angle) < -np.pi)  # angle goes from near 2π (i) to near 0 (i + 1)
    if wraps.size == 0:
        return np.zeros((0, 4))
    a0 = angle[wraps] - 2.0 * np.pi
    a1 = angle[wraps + 1]
    frac = (0.0 - a0) / (a1 - a0)
    state = np.column_stack([sim.displacement_m[:, 0], sim.velocity_ms[:, 0],
                             sim.displacement_m[:, 1], sim.velocity_ms[:, 1]])
    return state[wraps] + frac[:, None] * (state[wraps + 1] - state[wraps])


def zero_one_test(phi: np.ndarray, *, n_c: int = 100, seed: int = 0) -> float:
    """Median K of the 0–1 test (Gottwald & Melbourne 2009, correlation method) of the series ``phi``."""
    phi = np.asarray(phi, dtype=float)
    n = phi.size
    n_cut = max(n // 10, 2)
    rng = np.random.default_rng(seed)
    cs = rng.uniform(np.pi / 5, 4 * np.pi / 5, n_c)
    j = np.arange(1, n + 1)
    lags = np.arange(1, n_cut + 1)
    mean2 = phi.mean() ** 2
    ks = []
    for c in cs:
        p = np.cumsum(phi * np.cos(j * c))
        q = np.cumsum(phi * np.sin(j * c))
        m = np.array([np.mean((p[lag:] - p[:-lag]) ** 2 + (q[lag:] - q[:-lag]) ** 2) for lag in lags])
        d = m - mean2 * (1.0 - np.cos(lags * c)) / (1.0 - np.cos(c))
        if np.std(d) == 0:
            ks.append(0.0)
            continue
        ks.append(float(np.corrcoef(lags, d)[0, 1]))
    return float(np.median(ks))


@dataclass(frozen=True)
class MotionClass:
    """``label`` periodic | quasi-periodic | chaotic | undetermined; ``period`` n for period-n;
    ``k`` the 0–1 test statistic (None if not needed); ``points`` the section points used."""

    label: str
    period: int | None
    k: float | None
    points: int
    return_distance: float  # min over n ≤ 8 of max_k |P_{k+n} − P_k| / orbit size

    def describe(self) -> str:
        if self.label == "periodic":
            return f"periodic (period-{self.period})"
        if self.k is not None:
            return f"{self.label} (0-1 test K = {self.k:.2f})"
        return self.label


def classify_motion(section: np.ndarray, orbit_xy: np.ndarray, *, tol: float = 0.02,
                    max_period: int = 8, min_points: int = 64) -> MotionClass:
    """Class of the motion from its Poincaré section (k, 4) and orbit (n, 2), by the method above."""
    pts = section[int(0.2 * len(section)):, [0, 2]]
    size = float(np.sqrt(np.mean(np.sum((orbit_xy - orbit_xy.mean(0)) ** 2, axis=1))))
    best = np.inf
    for n in range(1, max_period + 1):
        if len(pts) < n + 4:
            break
        dist = float(np.max(np.linalg.norm(pts[n:] - pts[:-n], axis=1))) / max(size, 1e-300)
        best = min(best, dist)
        if dist <= tol:
            return MotionClass("periodic", n, None, len(pts), dist)
    if len(pts) < min_points:
        return MotionClass("undetermined", None, None, len(pts), best)
    k = zero_one_test(pts[:, 0])
    return MotionClass("chaotic" if k > 0.5 else "quasi-periodic", None, k, len(pts), best)


@dataclass
class DynamicsReport:
    """Spectra (per axis), characteristic line levels, the section and the class of one run."""

    f: np.ndarray
    spectrum_g: np.ndarray  # (n_f, 2), g RMS
    lines: dict[str, dict]  # name -> {"hz", "x_g", "y_g"}
    dominant: list[dict]  # per axis: {"hz", "g"} of the largest line (5 Hz–fs/2)
    dominant_low: list[dict]  # per axis, the largest line between 5 Hz and 1 kHz
    rms_g: list[float]
    section: np.ndarray
    motion: MotionClass
    extra: dict = field(default_factory=dict)


def analyse(sim: Simulation, *, phase: str = "cage", signal: str = "rotor") -> DynamicsReport:
    """Spectrum, line levels at VC/BPFO/BPFI (± fr)/BSF/2·BSF/fr/FTF, section and class of ``sim``.

    ``signal`` "rotor" analyses the rotor acceleration (the paper's model output); "sensor" what the
    sensor recorded.
    """
    acc = (sim.rotor_accel_ms2 if signal == "rotor" else sim.accel_ms2) / 9.80665
    f, ax = amplitude_spectrum(acc[:, 0], sim.fs)
    _, ay = amplitude_spectrum(acc[:, 1], sim.fs)
    spec = np.column_stack([ax, ay])
    fr = sim.rpm / 60.0
    k = defect_frequencies(sim.params.bearing, fr)
    targets = {"fr": fr, "FTF": k.ftf, "VC": k.vc, "BPFO": k.bpfo, "BPFI": k.bpfi, "BPFI-fr": k.bpfi - fr,
               "BPFI+fr": k.bpfi + fr, "BSF": k.bsf, "2BSF": k.two_bsf, "2BSF-FTF": k.two_bsf - k.ftf,
               "2BSF+FTF": k.two_bsf + k.ftf, "VC/2": k.vc / 2, "2VC": 2 * k.vc}
    lines = {}
    for name, hz in targets.items():
        fx, lx = line_level(f, ax, hz)
        _, ly = line_level(f, ay, hz)
        lines[name] = {"hz": hz, "found_hz": fx, "x_g": lx, "y_g": ly}
    band = f >= 5.0
    low = band & (f <= 1000.0)
    dominant = [{"hz": float(f[band][np.argmax(a[band])]), "g": float(a[band].max())} for a in (ax, ay)]
    dominant_low = [{"hz": float(f[low][np.argmax(a[low])]), "g": float(a[low].max())} for a in (ax, ay)]
    section = poincare_section(sim, phase=phase)
    motion = classify_motion(section, sim.displacement_m)
    return DynamicsReport(f, spec, lines, dominant, dominant_low, acc.std(axis=0).tolist(), section, motion)


def summarise(sim: Simulation) -> dict:
    """A JSON-able summary of `analyse` (for tables and process pools): RMS, dominant lines, line
    levels per axis in g RMS, the motion class and the run's label/speed/sensor flag."""
    rep = analyse(sim)
    return {
        "label": sim.label, "rpm": sim.rpm, "sensor": sim.sensor, "fs": sim.fs,
        "duration_s": sim.accel_ms2.shape[0] / sim.fs, "rms_g": rep.rms_g,
        "dominant": rep.dominant, "dominant_low": rep.dominant_low, "lines": rep.lines,
        "motion": {"label": rep.motion.label, "period": rep.motion.period, "k": rep.motion.k,
                   "points": rep.motion.points, "describe": rep.motion.describe()},
    }
