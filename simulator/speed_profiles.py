"""Speed profiles for the virtual rig (ramps, fluctuations) with analytic truth, and a tachometer signal.

The rig (`simulator.rig.Rig`) already integrates the shaft, cage and ball angles from a speed that ramps
linearly within a block (``Rig.read(n, rpm_end=...)``). A `SpeedProfile` here is a piecewise-linear speed
``rpm(t)`` through breakpoints; `run_profile` feeds it to the rig one linear segment per block, so the
rig's own integration follows the profile exactly, and the truth (speed and unwrapped shaft angle as
functions of time) is known in closed form: the angle of a piecewise-linear speed is piecewise quadratic
(trapezoid rule exact). A fluctuation (sinusoidal speed) is approximated by short linear segments; its
truth is that piecewise-linear curve, i.e. exactly what the rig was driven with.

`tacho_signal` is what a once- (or N-) per-revolution optical/magnetic pickup delivers: a pulse per mark
with a finite rise (linear in shaft angle, as the mark's edge sweeps past the sensor), so the pulse edges
sit at known shaft angles.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from simulator.defects import Defect
from simulator.errors import InputError
from simulator.params import RigParameters
from simulator.rig import Rig, RigBlock, _check_rpm


@dataclass(frozen=True)
class SpeedProfile:
    """Piecewise-linear shaft speed: ``rpm[i]`` at ``t_s[i]`` (s from the start), held beyond the last.

    Attributes
    ----------
    t_s : ndarray, shape (m,)
        Breakpoint times, strictly increasing, starting at 0.
    rpm : ndarray, shape (m,)
        Shaft speed in rev/min at the breakpoints (each in (0, 60 000]).
    """

    t_s: np.ndarray
    rpm: np.ndarray

    def __post_init__(self) -> None:
        t, r = np.asarray(self.t_s, float), np.asarray(self.rpm, float)
        if t.ndim != 1 or t.shape != r.shape or t.size < 1:
            raise InputError("a speed profile needs matching 1-D breakpoint times and speeds")
        if t[0] != 0.0 or np.any(np.diff(t) <= 0):
            raise InputError("speed profile times must start at 0 and increase strictly")
        for v in r:
            _check_rpm(float(v))
        object.__setattr__(self, "t_s", t)
        object.__setattr__(self, "rpm", r)

    def shaft_hz(self, t_s: np.ndarray | float) -> np.ndarray:
        """Shaft speed in Hz at ``t_s`` (linear between breakpoints)."""
        return np.interp(t_s, self.t_s, self.rpm) / 60.0

    def angle(self, t_s: np.ndarray) -> np.ndarray:
        """Shaft angle in rad at ``t_s`` ≥ 0, 0 at t = 0: the exact integral of the piecewise-linear speed."""
        t_s = np.asarray(t_s, dtype=float)
        hz = self.rpm / 60.0
        # Revolutions at each breakpoint (trapezoid is exact for a linear segment).
        rev_bp = np.concatenate([[0.0], np.cumsum(np.diff(self.t_s) * 0.5 * (hz[1:] + hz[:-1]))])
        k = np.clip(np.searchsorted(self.t_s, t_s, side="right") - 1, 0, self.t_s.size - 1)
        dt = t_s - self.t_s[k]
        slope = np.zeros_like(hz)
        slope[:-1] = np.diff(hz) / np.diff(self.t_s)
        s = np.where(k < self.t_s.size - 1, slope[k], 0.0)
        return 2.0 * math.pi * (rev_bp[k] + hz[k] * dt + 0.5 * s * dt * dt)


def ramp(rpm_start: float, rpm_end: float, duration_s: float) -> SpeedProfile:
    """A linear run-up (or run-down) from ``rpm_start`` to ``rpm_end`` over ``duration_s``."""
    if not (math.isfinite(duration_s) and duration_s > 0):
        raise InputError(f"ramp duration must be > 0 s, got {duration_s!r}")
    return SpeedProfile(np.array([0.0, duration_s]), np.array([rpm_start, rpm_end], dtype=float))


def fluctuation(rpm_mean: float, relative_amplitude: float, period_s: float, duration_s: float,
                *, segments_per_period: int = 64) -> SpeedProfile:
    """A sinusoidal speed ``rpm_mean·(1 + a·sin 2πt/T)`` as short linear segments (64 per period: the
    chord of a sine over 1/64 of its period deviates from it by < 0.13 % of the amplitude)."""
    if not (0 <= relative_amplitude < 1 and period_s > 0 and duration_s > 0 and segments_per_period >= 4):
        raise InputError("fluctuation needs 0 ≤ amplitude < 1, period > 0, duration > 0, ≥ 4 segments/period")
    n = max(1, int(math.ceil(duration_s / period_s * segments_per_period)))
    t = np.linspace(0.0, duration_s, n + 1)
    return SpeedProfile(t, rpm_mean * (1.0 + relative_amplitude * np.sin(2 * math.pi * t / period_s)))


@dataclass(frozen=True)
class ProfileRun:
    """A rig run that followed a `SpeedProfile`, with its truth.

    ``accel_ms2`` (n, 2) as `simulator.rig.RigBlock`; ``shaft_angle_rad`` (n,) unwrapped, 0 at the first
    sample (from the rig's own integration); ``shaft_hz`` (n,) the true speed. The rig reports sample k at
    the end of its output interval, t = (k + 1)/fs, so the truth is ``profile.angle(t_k + 1/fs) −
    profile.angle(1/fs)`` and ``profile.shaft_hz(t_k + 1/fs)`` (tested to rounding).
    """

    fs: float
    profile: SpeedProfile
    accel_ms2: np.ndarray
    shaft_angle_rad: np.ndarray
    shaft_hz: np.ndarray

    @property
    def t(self) -> np.ndarray:
        return np.arange(self.accel_ms2.shape[0]) / self.fs


def run_profile(profile: SpeedProfile, duration_s: float, *, params: RigParameters | None = None,
                defects: Sequence[Defect] = (), fs: float = 25600.0, sensor: bool = True,
                settle_s: float = 0.05) -> ProfileRun:
    """Run the rig through ``profile`` for ``duration_s``: one `Rig.read` ramp per profile segment
    (segments longer than 0.25 s are split so a block stays small)."""
    if not (math.isfinite(duration_s) and 0 < duration_s <= 3600):
        raise InputError(f"duration must be in (0, 3600] s, got {duration_s!r}")
    rig = Rig(params, defects, rpm=float(profile.rpm[0]), fs=fs, sensor=sensor, settle_s=settle_s)
    n_total = int(round(duration_s * rig.fs))
    # Block boundaries: the profile's breakpoints (in samples), plus at most 0.25 s per block.
    edges = {0, n_total}
    edges.update(int(round(t * rig.fs)) for t in profile.t_s if 0 < t * rig.fs < n_total)
    chunk = max(1, int(0.25 * rig.fs))
    edges.update(range(0, n_total, chunk))
    bounds = sorted(edges)
    parts: list[RigBlock] = []
    for a, b in zip(bounds[:-1], bounds[1:]):
        r0 = float(np.interp(a / rig.fs, profile.t_s, profile.rpm))
        r1 = float(np.interp(b / rig.fs, profile.t_s, profile.rpm))
        parts.append(rig.read(b - a, rpm=r0, rpm_end=r1))
    accel = np.concatenate([p.accel_ms2 for p in parts])
    wrapped = np.concatenate([p.shaft_angle for p in parts])
    angle = np.unwrap(wrapped)
    # Sample k is the state at the end of its interval, (k + 1)/fs; the angle's offset is the settle run's.
    angle = angle - angle[0]
    return ProfileRun(rig.fs, profile, accel, angle, profile.shaft_hz((np.arange(n_total) + 1) / rig.fs))


def tacho_signal(shaft_angle_rad: np.ndarray, *, pulses_per_rev: int = 1, rise_rad: float = 0.05,
                 duty: float = 0.25, high: float = 5.0, noise_rms: float = 0.0, seed: int = 0) -> np.ndarray:
    """A tachometer pickup's output: ``pulses_per_rev`` pulses per revolution, in volts.

    Each pulse rises linearly over ``rise_rad`` of shaft angle starting at angles ``2π·k/ppr`` (the mark's
    leading edge), stays at ``high`` for ``duty`` of the pulse spacing and falls the same way; plus white
    noise of ``noise_rms`` V. The pulse's mid-level crossing is at angle ``2π·k/ppr + rise_rad/2``.
    """
    if pulses_per_rev < 1 or not (0 < rise_rad and 0 < duty < 1):
        raise InputError("tacho needs ≥ 1 pulse per rev, rise > 0 and 0 < duty < 1")
    spacing = 2.0 * math.pi / pulses_per_rev
    if 2 * rise_rad >= duty * spacing:
        raise InputError("tacho pulse rise too long for its width")
    ph = np.mod(np.asarray(shaft_angle_rad, dtype=float), spacing)
    width = duty * spacing
    up = np.clip(ph / rise_rad, 0.0, 1.0)
    down = np.clip((width - ph) / rise_rad, 0.0, 1.0)
    v = high * np.minimum(up, down)
    if noise_rms > 0:
        v = v + noise_rms * np.random.default_rng(seed).standard_normal(v.shape)
    return v
