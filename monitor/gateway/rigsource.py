"""The virtual rig on the wire: several simulated bearings published as raw blocks, paced in real time.

Each bearing is one continuous `simulator.rig.Rig` run (its two output axes x, y become the raw keys
``plant/<site>/<machine>/<bearing>/accel/x|y``); every ``block_s`` all bearings advance one block, the blocks
are encoded with `monitor.wire` (int16, per-block scale) and sent on a `Transport`, and the loop sleeps to the
next block boundary of the wall clock. ``t0_ns`` is the wall clock at the start of the run plus the sample
count, so a receiver sees exactly contiguous blocks.

A rig configuration (TOML, ``bearing-monitor rig --config rig.toml``)::

    site = "site1"
    [[bearings]]
    id = "de"
    machine = "pump3"
    defects = "outer"        # none | outer | inner | ball | a comma-separated mix; or trial = 6
    rpm = 5000
    seed = 7                 # optional: the accelerometer noise's seed (default 0)
"""
from __future__ import annotations

import threading
import time
import tomllib
from pathlib import Path
from typing import Callable

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from monitor import keys, wire
from monitor.transports import Transport
from simulator.errors import InputError

AXES = ("x", "y")


class RigStream(BaseModel):
    """One simulated bearing."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    id: str
    machine: str = "rig"
    defects: str | None = Field(None, description="none | outer | inner | ball | comma-separated mix")
    trial: int | None = Field(None, ge=1, le=8, description="a DOE trial of Kankar et al. (2011) Table 4")
    rpm: float | None = Field(None, gt=0, le=60_000)
    fs_hz: float = Field(25_600.0, ge=1000, le=1e6)
    sensor: bool = Field(True, description="include the housing/accelerometer path (resonance, noise)")
    seed: int | None = Field(None, ge=0, description="the accelerometer noise's seed (default: the rig "
                             "parameters' own, 0, which the shipped response surfaces were fitted on)")
    axes: list[str] = Field(default_factory=lambda: list(AXES))
    can_ids: dict[str, int] = Field(default_factory=dict, description="axis -> CAN data id")

    @field_validator("id", "machine")
    @classmethod
    def _ids(cls, v: str) -> str:
        return keys.validate_id(v, "id")

    @field_validator("axes")
    @classmethod
    def _axes(cls, v: list[str]) -> list[str]:
        bad = [a for a in v if a not in AXES]
        if bad or not v:
            raise ValueError(f"the rig has axes x and y only, got {v}")
        return v

    @field_validator("defects")
    @classmethod
    def _defects(cls, v: str | None) -> str | None:
        if v is not None:
            from simulator import parse_defects

            parse_defects(v)  # an InputError (a ValueError): pydantic names the field
        return v

    @model_validator(mode="after")
    def _what(self) -> "RigStream":
        if self.trial is not None:
            if self.defects is not None or self.rpm is not None:
                raise ValueError("a trial sets its own defects and speed: give trial, or defects and rpm")
        elif self.defects is None or self.rpm is None:
            raise ValueError("give trial = N, or defects and rpm")
        return self

    def build(self):
        """The `Rig` for this stream (the numba integrator compiles on first use, cached afterwards)."""
        from simulator import parse_defects
        from simulator.rig import Rig
        from simulator.trials import trial

        if self.trial is not None:
            t = trial(self.trial)
            defects, rpm = t.defects, t.rpm
        else:
            defects, rpm = parse_defects(self.defects), self.rpm
        params = None
        if self.seed is not None:
            from simulator.params import RigParameters

            p = RigParameters()
            params = p.model_copy(update={"sensor": p.sensor.model_copy(update={"seed": self.seed})})
        return Rig(params, defects=defects, rpm=rpm, fs=self.fs_hz, sensor=self.sensor)

    @property
    def effective_rpm(self) -> float:
        from simulator.trials import trial

        return trial(self.trial).rpm if self.trial is not None else float(self.rpm)


class RigConfig(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    site: str = "site1"
    block_s: float = Field(0.1, gt=0, le=10, description="block length (0.1 s: 2560 samples at 25.6 kHz)")
    bearings: list[RigStream] = Field(..., min_length=1)

    @field_validator("site")
    @classmethod
    def _site(cls, v: str) -> str:
        return keys.validate_id(v, "site")

    def keys_of(self, s: RigStream) -> list[str]:
        return [keys.raw_key(self.site, s.machine, s.id, a) for a in s.axes]

    def can_ids(self) -> dict[str, int]:
        return {keys.raw_key(self.site, s.machine, s.id, a): i for s in self.bearings for a, i in s.can_ids.items()}


def load_rig_config(path: str | Path | None = None, data: dict | None = None) -> RigConfig:
    raw = {}
    if path is not None:
        try:
            raw = tomllib.loads(Path(path).read_text())
        except FileNotFoundError:
            raise InputError(f"{path}: no such file") from None
        except tomllib.TOMLDecodeError as exc:
            raise InputError(f"{path}: not valid TOML: {exc}") from None
    raw.update(data or {})
    try:
        return RigConfig.model_validate(raw)
    except ValidationError as exc:
        from monitor.gateway.config import format_errors

        raise InputError(format_errors(str(path or "rig config"), exc)) from None


def publish_rig(config: RigConfig, transport: Transport, *, duration_s: float | None = None,
                stop: threading.Event | None = None, realtime: bool = True,
                on_block: Callable[[str, bytes], None] | None = None) -> int:
    """Run every bearing of ``config`` and send its blocks on ``transport`` until ``duration_s`` or ``stop``.

    Returns the number of blocks sent. With ``realtime`` block k of every stream (samples k·block_s to
    (k+1)·block_s) leaves when its last sample is due, (k+1)·block_s after the start, as from a real sensor;
    otherwise as fast as the rig runs.
    """
    stop = stop or threading.Event()
    rigs = [(s, s.build(), self_keys) for s in config.bearings for self_keys in [config.keys_of(s)]]
    start_wall_ns = time.time_ns()
    start = time.monotonic()
    sent = 0
    k = 0
    while not stop.is_set():
        if duration_s is not None and k * config.block_s >= duration_s:
            break
        out = []
        for s, rig, ks in rigs:
            n = max(1, round(config.block_s * s.fs_hz))
            t0_ns = start_wall_ns + round(rig.samples * 1e9 / rig.fs)
            block = rig.read(n)
            for axis, key in zip(s.axes, ks):
                col = AXES.index(axis)
                out.append((key, wire.encode_array(block.accel_ms2[:, col], rig.fs, t0_ns, block.seq, dtype="int16")))
        k += 1
        if realtime:  # like a sensor: a block leaves once its last sample has been taken
            delay = start + k * config.block_s - time.monotonic()
            if delay > 0 and stop.wait(delay):
                break
        for key, payload in out:
            transport.send(key, payload)
            if on_block is not None:
                on_block(key, payload)
            sent += 1
    return sent
