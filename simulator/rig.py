"""The virtual test rig: a continuous simulation delivered as consecutive blocks, and whole runs.

`Rig` holds the state of one continuous run of the Newmark integrator; each `Rig.read` continues it by
a block of samples (state, angles and the noise generator carried across), so one long read equals the
same run read in pieces (tested bit for bit). The speed may change between blocks, or ramp linearly
within one. `Rig.blocks` yields blocks paced at real time or as fast as possible. `simulate` is a whole
run (optionally with a speed ramp) as a `Simulation` result.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from typing import Callable, Iterator, Sequence

import numpy as np

from simulator import newmark as nm
from simulator.defects import Defect, pack_defects
from simulator.errors import InputError
from simulator.model import initial_state, pack_parameters
from simulator.params import G, RigParameters, step_for

MAX_RPM = 60_000.0
MAX_FS = 1_000_000.0


def _check_rpm(rpm: float, what: str = "rpm") -> float:
    if not (isinstance(rpm, (int, float)) and math.isfinite(rpm) and 0 < rpm <= MAX_RPM):
        raise InputError(f"{what} must be in (0, {MAX_RPM:g}] rev/min, got {rpm!r}")
    return float(rpm)


@dataclass(frozen=True)
class RigBlock:
    """One block of the rig's output: ``n`` consecutive samples at ``fs`` Hz from ``t0_s``.

    ``accel_ms2`` (n, 2) is what the sensor records, m/s² (column 0 the load direction x, 1 the other):
    the sensor-path output if the rig has one, else the rotor acceleration. ``rotor_accel_ms2``,
    ``displacement_m`` and ``velocity_ms`` (n, 2) are the rotor's; ``shaft_angle``/``cage_angle`` (n,) rad
    in [0, 2π). ``rpm`` and ``rpm_end`` are the speed at the block's start and end.
    """

    seq: int
    t0_s: float
    fs: float
    rpm: float
    rpm_end: float
    accel_ms2: np.ndarray
    rotor_accel_ms2: np.ndarray
    displacement_m: np.ndarray
    velocity_ms: np.ndarray
    shaft_angle: np.ndarray
    cage_angle: np.ndarray

    @property
    def accel_g(self) -> np.ndarray:
        """``accel_ms2`` in g (9.80665 m/s²)."""
        return self.accel_ms2 / G

    def __len__(self) -> int:
        return self.accel_ms2.shape[0]


class Rig:
    """A continuous run of the virtual rig (the block source).

    Parameters
    ----------
    params : the model's parameters (default: the documented `RigParameters`).
    defects : any combination of `Defect` (empty: a healthy bearing).
    rpm : shaft speed at the start, rev/min.   fs : output sample rate, Hz.
    sensor : add the housing/accelerometer path of ``params.sensor`` (resonance, gain, noise).
    settle_s : simulated time run and discarded first, so blocks start past the start-up transient.
    """

    def __init__(self, params: RigParameters | None = None, defects: Sequence[Defect] = (), *, rpm: float,
                 fs: float = 25600.0, sensor: bool = False, settle_s: float = 0.05):
        self.params = params or RigParameters()
        self.defects = tuple(defects)
        if not (math.isfinite(fs) and 100.0 <= fs <= MAX_FS):
            raise InputError(f"fs must be in [100, {MAX_FS:g}] Hz, got {fs!r}")
        if not (math.isfinite(settle_s) and settle_s >= 0):
            raise InputError(f"settle time must be ≥ 0 s, got {settle_s!r}")
        self.fs = float(fs)
        self.sensor = bool(sensor)
        self.rpm = _check_rpm(rpm)
        self.dt, self.k_sub = step_for(self.fs, self.params.dt_max_s)
        self._table = pack_defects(self.defects, self.params.bearing)
        self._p = pack_parameters(self.params, sensor=self.sensor)
        self._z = initial_state(self.params, sensor=self.sensor, defects=self._table,
                                omega=self.rpm * 2.0 * math.pi / 60.0)
        self._rng = np.random.default_rng(self.params.sensor.seed)
        self.samples = 0
        self.seq = 0
        if settle_s > 0:
            n = int(round(settle_s * self.fs))
            self._advance(n, self.rpm, self.rpm)

    @property
    def newton_iterations_per_step(self) -> float:
        """Mean Newton iterations per step so far (a diagnostic of the integrator)."""
        return self._z[nm.S_ITER] / max(self._z[nm.S_STEPS], 1.0)

    def _advance(self, n: int, rpm0: float, rpm1: float) -> np.ndarray:
        out = np.empty((n, nm.N_OUT))
        omega0 = rpm0 * 2.0 * math.pi / 60.0
        omega1 = rpm1 * 2.0 * math.pi / 60.0
        alpha = (omega1 - omega0) / (n / self.fs) if n else 0.0
        nm.integrate(self._z, self._p, self._table, n, self.k_sub, self.dt, omega0, alpha, out)
        return out

    def read(self, n: int, *, rpm: float | None = None, rpm_end: float | None = None) -> RigBlock:
        """The next ``n`` samples. ``rpm`` sets a new speed from this block on; ``rpm_end`` ramps to it
        linearly over the block (and stays there). Without either the speed is unchanged."""
        if not (isinstance(n, (int, np.integer)) and n > 0):
            raise InputError(f"block length must be a positive number of samples, got {n!r}")
        rpm0 = self.rpm if rpm is None else _check_rpm(rpm)
        rpm1 = rpm0 if rpm_end is None else _check_rpm(rpm_end, "rpm_end")
        out = self._advance(int(n), rpm0, rpm1)
        rotor = out[:, nm.O_AX:nm.O_AY + 1].copy()
        if self.sensor:
            s = self.params.sensor
            accel = s.gain * (rotor + out[:, nm.O_HAX:nm.O_HAY + 1])
            if s.noise_ms2_rms > 0:
                accel += s.noise_ms2_rms * self._rng.standard_normal((int(n), 2))
        else:
            accel = rotor
        block = RigBlock(
            seq=self.seq, t0_s=self.samples / self.fs, fs=self.fs, rpm=rpm0, rpm_end=rpm1,
            accel_ms2=accel, rotor_accel_ms2=rotor,
            displacement_m=out[:, nm.O_X:nm.O_Y + 1].copy(), velocity_ms=out[:, nm.O_VX:nm.O_VY + 1].copy(),
            shaft_angle=out[:, nm.O_SHAFT].copy(), cage_angle=out[:, nm.O_CAGE].copy(),
        )
        self.samples += int(n)
        self.seq += 1
        self.rpm = rpm1
        return block

    def blocks(self, block_size: int, *, n_blocks: int | None = None, realtime: bool = False,
               speed: Callable[[float], float] | None = None) -> Iterator[RigBlock]:
        """Yield consecutive blocks of ``block_size`` samples (forever if ``n_blocks`` is None).

        ``realtime`` paces them so block k is yielded no earlier than (k+1)·block duration after the
        first call (the wall clock of a real sensor); otherwise as fast as the integrator runs.
        ``speed(t_s) -> rpm``, if given, is asked for the speed at each block's start time.
        """
        start = time.monotonic()
        k = 0
        while n_blocks is None or k < n_blocks:
            rpm = None if speed is None else speed(self.samples / self.fs)
            block = self.read(block_size, rpm=rpm)
            k += 1
            if realtime:
                delay = start + k * block_size / self.fs - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            yield block


@dataclass
class Simulation:
    """A whole run: the concatenated blocks of a `Rig`, plus what produced them."""

    fs: float
    rpm: float
    rpm_end: float
    params: RigParameters
    defects: tuple[Defect, ...]
    sensor: bool
    dt: float
    accel_ms2: np.ndarray
    rotor_accel_ms2: np.ndarray
    displacement_m: np.ndarray
    velocity_ms: np.ndarray
    shaft_angle: np.ndarray
    cage_angle: np.ndarray
    newton_iterations_per_step: float = 0.0
    label: str = ""
    extra: dict = field(default_factory=dict)

    @property
    def accel_g(self) -> np.ndarray:
        return self.accel_ms2 / G

    @property
    def t(self) -> np.ndarray:
        """Sample times, s, shape (n,)."""
        return np.arange(self.accel_ms2.shape[0]) / self.fs

    @property
    def shaft_hz(self) -> float:
        return self.rpm / 60.0

    def metadata(self) -> dict:
        """What a recording stores beside the samples: fs, speeds, bearing, defects, parameters."""
        return {
            "fs": self.fs, "rpm": self.rpm, "rpm_end": self.rpm_end, "bearing": self.params.bearing.name,
            "sensor": self.sensor, "dt_s": self.dt, "label": self.label,
            "defects": [json.loads(d.model_dump_json()) for d in self.defects],
            "parameters": json.loads(self.params.to_json()),
            "channels": ["accel_x (load direction)", "accel_y"], "units": "m/s^2",
        }


def simulate(params: RigParameters | None = None, defects: Sequence[Defect] = (), *, rpm: float,
             duration_s: float = 1.0, fs: float = 25600.0, sensor: bool = False, rpm_end: float | None = None,
             settle_s: float = 0.05, label: str = "",
             progress: Callable[[float], None] | None = None) -> Simulation:
    """Run the rig for ``duration_s`` s at ``fs`` Hz (a linear ramp to ``rpm_end`` if given).

    ``progress(fraction)`` is called after each chunk of at most 0.25 s of simulated time.
    Returns a `Simulation` with (n, 2) arrays, n = round(duration_s·fs).
    """
    if not (math.isfinite(duration_s) and 0 < duration_s <= 3600):
        raise InputError(f"duration must be in (0, 3600] s, got {duration_s!r}")
    rig = Rig(params, defects, rpm=rpm, fs=fs, sensor=sensor, settle_s=settle_s)
    rpm_end = rig.rpm if rpm_end is None else _check_rpm(rpm_end, "rpm_end")
    n_total = int(round(duration_s * rig.fs))
    if n_total < 1:
        raise InputError("duration shorter than one sample")
    chunk = max(1, int(0.25 * rig.fs))
    parts: list[RigBlock] = []
    done = 0
    rpm0 = rig.rpm
    while done < n_total:
        n = min(chunk, n_total - done)
        end = rpm0 + (rpm_end - rpm0) * (done + n) / n_total
        parts.append(rig.read(n, rpm_end=end))
        done += n
        if progress is not None:
            progress(done / n_total)

    def cat(name: str) -> np.ndarray:
        return np.concatenate([getattr(b, name) for b in parts])

    return Simulation(
        fs=rig.fs, rpm=rpm0, rpm_end=rpm_end, params=rig.params, defects=rig.defects, sensor=rig.sensor,
        dt=rig.dt, accel_ms2=cat("accel_ms2"), rotor_accel_ms2=cat("rotor_accel_ms2"),
        displacement_m=cat("displacement_m"), velocity_ms=cat("velocity_ms"),
        shaft_angle=cat("shaft_angle"), cage_angle=cat("cage_angle"),
        newton_iterations_per_step=rig.newton_iterations_per_step, label=label,
    )
