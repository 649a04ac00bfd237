"""The 8 DOE trials of Kankar et al. (2011) Table 4 as named presets, and running several in parallel.

Factors: A outer race spall, B inner race spall, C ball spall (0 absent, 1 present), D rotor speed
(1000 or 5000 rpm); one defect at a time at each speed. The paper's responses (Table 4: peak amplitude
of the horizontal and vertical acceleration spectrum, g RMS; Table 5: frequency and level of the
dominant line) are kept beside each preset so that docs/rig.md can set the rig's figures against them.
"""
from __future__ import annotations

import os
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any, Callable

from simulator.defects import Defect
from simulator.errors import InputError
from simulator.params import RigParameters
from simulator.rig import Simulation, simulate


@dataclass(frozen=True)
class Trial:
    """One DOE run: factor levels, and the paper's published results for it."""

    number: int
    outer: bool
    inner: bool
    ball: bool
    rpm: float
    paper_horizontal_grms: float  # Table 4, R1
    paper_vertical_grms: float  # Table 4, R2
    paper_line: str  # Table 5: which characteristic line peaks
    paper_line_hz: float  # Table 5, theoretical
    paper_line_grms: float  # Table 5, theoretical

    @property
    def defects(self) -> tuple[Defect, ...]:
        kinds = [k for k, on in (("outer", self.outer), ("inner", self.inner), ("ball", self.ball)) if on]
        return tuple(Defect(kind=k) for k in kinds)

    @property
    def label(self) -> str:
        kinds = [k for k, on in (("outer", self.outer), ("inner", self.inner), ("ball", self.ball)) if on]
        return f"trial {self.number}: {'+'.join(kinds) or 'healthy'} at {self.rpm:g} rpm"

    @property
    def expected_fault(self) -> str:
        """The diagnosis label the monitor should give (DESIGN.md labels)."""
        if self.outer:
            return "outer_race"
        if self.inner:
            return "inner_race"
        if self.ball:
            return "ball"
        return "healthy"


TRIALS: dict[int, Trial] = {t.number: t for t in (
    Trial(1, False, False, False, 1000, 0.013418, 0.007406, "VC", 53.16, 0.015),
    Trial(2, True, False, False, 1000, 0.024767, 0.011958, "BPFO", 53.16, 0.035),
    Trial(3, False, True, False, 1000, 0.015532, 0.010312, "BPFI", 80.18, 0.021),
    Trial(4, False, False, True, 1000, 0.015004, 0.011870, "BSF", 41.14, 0.015),
    Trial(5, False, False, False, 5000, 0.103042, 0.159953, "VC", 265.79, 0.102),
    Trial(6, True, False, False, 5000, 0.157276, 0.164743, "BPFO", 265.79, 0.157),
    Trial(7, False, True, False, 5000, 0.017408, 0.011608, "BPFI", 400.88, 0.24),
    Trial(8, False, False, True, 5000, 0.101925, 0.114851, "BSF", 205.7, 0.19),
)}


def trial(number: int) -> Trial:
    """The preset for DOE trial ``number`` (1–8)."""
    if number not in TRIALS:
        raise InputError(f"no trial {number!r}: the DOE has trials 1 to 8 (Kankar et al. 2011, Table 4)")
    return TRIALS[number]


def run_trial(number: int, *, duration_s: float = 1.0, fs: float = 25600.0, sensor: bool = False,
              params: RigParameters | None = None) -> Simulation:
    """Simulate one trial (its defects at its speed)."""
    t = trial(number)
    return simulate(params, t.defects, rpm=t.rpm, duration_s=duration_s, fs=fs, sensor=sensor, label=t.label)


def _run(args: tuple):
    number, duration_s, fs, sensor, params_json, reduce = args
    params = RigParameters.model_validate_json(params_json) if params_json else None
    sim = run_trial(number, duration_s=duration_s, fs=fs, sensor=sensor, params=params)
    return sim if reduce is None else reduce(sim)


def run_trials(numbers=tuple(TRIALS), *, duration_s: float = 1.0, fs: float = 25600.0, sensor: bool = False,
               params: RigParameters | None = None, workers: int | None = None,
               reduce: Callable[[Simulation], Any] | None = None) -> list:
    """Simulate several trials on a process pool (one per core by default), results in input order.

    ``reduce`` (a picklable module-level function, e.g. `simulator.dynamics.summarise`) runs in the
    worker and only its result travels back: a 10 s trial is ~20 MB of arrays, whose transfer would
    otherwise cost more than the pool saves.
    """
    numbers = [trial(n).number for n in numbers]
    workers = workers or min(len(numbers), os.cpu_count() or 1)
    jobs = [(n, duration_s, fs, sensor, params.model_dump_json() if params else None, reduce) for n in numbers]
    if workers <= 1:
        return [_run(j) for j in jobs]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(_run, jobs))
