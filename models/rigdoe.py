"""Designs of experiments run on the virtual rig: runs → rig simulations → responses → a table to fit.

Factors of a rig design have fixed meanings (the paper's letters, PAPER.md §4):

- ``A``, ``B``, ``C``: the outer-race, inner-race and ball spall. With units ``present`` (the paper's
  design) 0 is absent and 1 a spall of the paper's width (2, 1, 2 mm); with units ``mm`` the value is the
  spall width in mm, 0 absent. Depth/height stays the rig's calibrated default (simulator.defects);
- ``D``: rotor speed in rpm.

Responses per run (``RESPONSES``):

- ``horizontal``, ``vertical``: the peak of the amplitude spectrum of the y and x (load direction)
  acceleration, in g RMS — the paper's R1 and R2 (Table 4); periodic Hann window, a sinusoid of amplitude a
  reads a/√2 at its bin;
- ``env_bpfo``, ``env_bpfi``, ``env_2bsf``: the squared-envelope-spectrum line of the load-direction
  acceleration at BPFO, BPFI and 2·BSF (largest bin within ±2 bins), g², demodulated in ``ENVELOPE_BAND_HZ``
  (Randall & Antoni, MSSP 25 (2011) 485, §3: squared envelope of the resonance band the impacts excite).

Each run is cached by a hash of everything that determines it (rig parameters, defects, speed, record
length, sample rate, response definitions), so re-running a design only simulates what changed. Runs go
to a process pool (both cores by default); progress is reported through a callback.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from models.doe import Design, Factor
from simulator.errors import InputError

RESPONSES = ("horizontal", "vertical", "env_bpfo", "env_bpfi", "env_2bsf")
# The band the impacts ring: the 4 kHz housing mode of the sensor path (simulator.params.SensorPath), or
# without it the rotor's contact resonance (~1 kHz for the default 0.3 kg rotor, simulator.params).
ENVELOPE_BAND_HZ = {True: (2500.0, 5500.0), False: (600.0, 3000.0)}
PAPER_WIDTH_MM = {"A": 2.0, "B": 1.0, "C": 2.0}  # PAPER.md Table 1
KINDS = {"A": "outer", "B": "inner", "C": "ball"}
RESPONSE_VERSION = "rigdoe-responses/2"  # bump when a response definition changes: invalidates caches
# /2: periodic Hann (a 3-term kernel on the rfft) instead of the symmetric np.hanning, and the SES at a decimated
# rate: both computed from one rfft, as the RSM assessor does from a diagnosis's spectrum (relative change ~1/n).


def rig_factors(max_width_mm: float = 2.0, rpm: tuple[float, float] = (1000.0, 5000.0)) -> tuple[Factor, ...]:
    """A, B, C spall widths 0 … max_width_mm (mm) and D speed (rpm), for the richer rig designs."""
    return (Factor("A", 0.0, max_width_mm, "mm", "outer race spall width"),
            Factor("B", 0.0, max_width_mm, "mm", "inner race spall width"),
            Factor("C", 0.0, max_width_mm, "mm", "ball spall width"),
            Factor("D", rpm[0], rpm[1], "rpm", "rotor speed"))


def type_size_speed_design(widths_mm: Sequence[float] = (1.0, 2.0),
                           speeds_rpm: Sequence[float] = (1000.0, 3000.0, 5000.0)) -> Design:
    """Defect type × spall width × speed, one defect at a time (as the paper) but at several widths and
    speeds: a healthy run and each (type, width) at every speed.

    With two widths and three speeds: 3 + 3·2·3 = 21 runs; every factor has three levels, so the squares
    A², B², C², D² and the interactions A·D, B·D, C·D are estimable (A·B, A·C, B·C are not: no run has
    two defects; their columns are zero).
    """
    widths = sorted(float(w) for w in widths_mm)
    speeds = sorted(float(s) for s in speeds_rpm)
    if not widths or widths[0] <= 0:
        raise InputError("widths must be positive (0, no defect, is added as the healthy runs)")
    if len(speeds) < 1 or speeds[0] <= 0:
        raise InputError("speeds must be positive rpm")
    rows = []
    for rpm in speeds:
        rows.append([0.0, 0.0, 0.0, rpm])
        for j in range(3):
            for w in widths:
                r = [0.0, 0.0, 0.0, rpm]
                r[j] = w
                rows.append(r)
    return Design.from_natural("type_size_speed", rig_factors(widths[-1], (speeds[0], speeds[-1])), rows,
                               f"defect type × width {widths} mm × speed {speeds} rpm, one defect at a time "
                               f"({len(rows)} runs)")


def run_defects(run: Mapping[str, float], factors: Sequence[Factor]):
    """The rig's defects for one run (natural values of A, B, C); see the module docstring."""
    from simulator.defects import Defect

    units = {f.name: f.units for f in factors}
    out = []
    for name, kind in KINDS.items():
        if name not in run:
            continue
        v = float(run[name])
        if units.get(name) == "present":
            if v not in (0.0, 1.0):
                raise InputError(f"factor {name} (present/absent) must be 0 or 1, got {v:g}")
            if v == 1.0:
                out.append(Defect(kind=kind))
        else:
            if v < 0:
                raise InputError(f"factor {name}: spall width {v:g} mm is negative (a CCD axial point "
                                 "beyond 0? use alpha=face or a larger low level)")
            if v > 0:
                out.append(Defect(kind=kind, width_m=v * 1e-3))
    return tuple(out)


def peak_from_rfft(spectrum: np.ndarray, n: int) -> float:
    """Peak of the periodic-Hann amplitude spectrum in RMS units (a/√2 for a tone of amplitude a on a
    bin), from the rfft of the mean-free n-sample record.

    A periodic Hann window is the three-term kernel (−¼, ½, −¼) in frequency (Harris, Proc. IEEE 66 (1978)
    51, §V), so the windowed spectrum is ½·X[k] − ¼·(X[k−1] + X[k+1]) with X[−k] = conj(X[k]) beyond the
    rfft's ends; the window's sum is n/2. Bins 1 … n//2.
    """
    X = np.asarray(spectrum)
    h = X.size - 1  # n//2
    # Into one buffer of bins 1 … h, without an extended copy of the spectrum and with one temporary of
    # its size instead of four (56 → 49 µs at 25.6 kHz): the neighbours' sum, ×¼, then ½·X[k] minus it.
    # The same additions and exact power-of-two scalings as ½·X[k] − ¼·(X[k−1] + X[k+1]): the same numbers.
    w = np.empty(h, dtype=complex)
    np.add(X[:h - 1], X[2:], out=w[:h - 1])
    # The bin after the last: X[h+1] = conj(X[n−h−1]) (n even: X[h−1]; n odd: X[h]).
    w[h - 1] = X[h - 1] + np.conj(X[n - h - 1])
    w *= 0.25
    np.subtract(0.5 * X[1:], w, out=w)
    return float(np.abs(w).max() * (2.0 / (0.5 * n)) / math.sqrt(2.0))


def envelope_lines_from_rfft(spectrum: np.ndarray, n: int, fs: float, band: tuple[float, float],
                             lines_hz: Mapping[str, float]) -> dict[str, float]:
    """Squared-envelope-spectrum lines (peak amplitude, units of x²) of the band: the largest bin within
    ±2 bins (fs/n) of each frequency, from the rfft of the mean-free record.

    The SES is `monitor.dsp.envelope.ses_from_rfft` (one-sided band → complex envelope at a decimated
    rate, periodic Hann); its grid is zero-padded ×2, whose even bins are the unpadded spectrum's bins k·fs/n
    exactly, so the lines are read on those. Equal, up to rounding, to squaring the full-rate analytic
    signal of the band and taking its Hann-windowed spectrum (Randall & Antoni, MSSP 25 (2011) 485, §3).
    """
    from monitor.dsp.envelope import ses_from_rfft

    df = fs / n
    f_top = max(lines_hz.values()) + 3.0 * df
    ses = ses_from_rfft(spectrum, n, fs, band, f_max_hz=f_top)
    a = ses.amplitude[::2]  # bin k at k·df
    out = {}
    for name, f0 in lines_hz.items():
        # The bins k with |k·df − f0| ≤ 2·df, tested only near f0/df (±3 bins hold every one): a few
        # Python floats instead of array operations over the whole grid, the same test on the same numbers.
        k0 = int(f0 / df)
        sel = [a[k] for k in range(max(0, k0 - 3), min(a.size, k0 + 4)) if abs(k * df - f0) <= 2.0 * df]
        out[name] = float(np.max(sel)) if sel else 0.0
    return out


def responses_from_rfft(spectrum: np.ndarray, n: int, fs: float, rpm: float, geometry, *, sensor: bool,
                        axis: str = "vertical", scale: float = 1.0) -> dict[str, float]:
    """The responses of one channel (see `measure_channel`) from the rfft of its mean-free record.

    ``scale`` converts the spectrum's units to g (the spectrum peak scales with it, the squared-envelope
    lines with its square), so a diagnosis can pass its own spectrum (`monitor.analysis.diagnosis.AnalysisContext`)
    of a channel in m/s² without a second transform.
    """
    from simulator.kinematics import defect_frequencies

    if n < 64:
        raise InputError(f"need a record of at least 64 samples, got {n}")
    if axis not in ("vertical", "horizontal"):
        raise InputError(f"axis must be 'vertical' (load direction) or 'horizontal', got {axis!r}")
    out = {axis: peak_from_rfft(spectrum, n) * scale}
    if axis == "vertical":
        band = ENVELOPE_BAND_HZ[bool(sensor)]
        if band[1] >= fs / 2:
            raise InputError(f"envelope band {band} Hz needs fs > {2 * band[1]:g} Hz, got {fs:g}")
        fr = defect_frequencies(geometry, rpm / 60.0)
        lines = envelope_lines_from_rfft(spectrum, n, fs, band,
                                         {"env_bpfo": fr.bpfo, "env_bpfi": fr.bpfi, "env_2bsf": 2 * fr.bsf})
        out.update({k: v * scale * scale for k, v in lines.items()})
    return out


def measure_channel(x_g: np.ndarray, fs: float, rpm: float, geometry, *, sensor: bool,
                    axis: str = "vertical") -> dict[str, float]:
    """The responses one channel gives: its spectrum peak (named ``axis``: ``vertical`` for the load
    direction x, ``horizontal`` for y) and, for the load direction only, the three envelope lines.

    x_g : (n,) acceleration in g. The envelope lines of the DOE are taken on the load direction, so a
    horizontal channel yields only ``horizontal``. Computed from one rfft of the mean-free record
    (`responses_from_rfft`), the same code the RSM assessor runs on a diagnosis's spectrum.
    """
    from scipy import fft as sfft

    x = np.asarray(x_g, dtype=float)
    if x.ndim != 1 or x.size < 64 or not np.all(np.isfinite(x)):
        raise InputError(f"need a finite 1-D record of at least 64 samples, got shape {x.shape}")
    return responses_from_rfft(sfft.rfft(x - x.mean()), x.size, fs, rpm, geometry, sensor=sensor, axis=axis)


def measure_responses(accel_g: np.ndarray, fs: float, rpm: float, geometry, *, sensor: bool) -> dict[str, float]:
    """The responses of ``RESPONSES`` from one record. accel_g: (n, 2), column 0 the load direction x."""
    accel_g = np.asarray(accel_g, dtype=float)
    if accel_g.ndim != 2 or accel_g.shape[1] != 2 or accel_g.shape[0] < 64:
        raise InputError(f"need an (n ≥ 64, 2) acceleration record, got {accel_g.shape}")
    out = measure_channel(accel_g[:, 0], fs, rpm, geometry, sensor=sensor, axis="vertical")
    out.update(measure_channel(accel_g[:, 1], fs, rpm, geometry, sensor=sensor, axis="horizontal"))
    return {r: out[r] for r in RESPONSES}


def _run_key(params_json: str, defects, rpm: float, duration_s: float, fs: float, sensor: bool) -> str:
    blob = json.dumps({"params": json.loads(params_json), "defects": [json.loads(d.model_dump_json()) for d in defects],
                       "rpm": rpm, "duration_s": duration_s, "fs": fs, "sensor": sensor,
                       "responses": RESPONSE_VERSION, "band": ENVELOPE_BAND_HZ[bool(sensor)]}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:24]


def _simulate_one(job: tuple) -> dict[str, float]:
    params_json, defects_json, rpm, duration_s, fs, sensor = job
    from simulator.defects import Defect
    from simulator.params import RigParameters
    from simulator.rig import simulate

    params = RigParameters.model_validate_json(params_json) if params_json else RigParameters()
    defects = tuple(Defect.model_validate_json(d) for d in defects_json)
    sim = simulate(params, defects, rpm=rpm, duration_s=duration_s, fs=fs, sensor=sensor)
    return measure_responses(sim.accel_g, sim.fs, rpm, params.bearing, sensor=sensor)


def default_cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "bearing-monitor" / "rigdoe"


def run_design_on_rig(design: Design, *, duration_s: float = 1.0, fs: float = 25600.0, sensor: bool = True,
                      params=None, replicates: int = 1, cache_dir: Path | str | None = None,
                      workers: int | None = None,
                      progress: Callable[[int, int, str], None] | None = None) -> dict[str, np.ndarray]:
    """Simulate every run of ``design`` and measure its responses.

    Parameters
    ----------
    design : a design over factors named A, B, C (spalls) and D (rpm); see the module docstring.
    duration_s, fs : record length (s) and sample rate (Hz) of each run (after the rig's settling time).
    sensor : record through the housing/accelerometer path (what a gateway measures) or the rotor itself.
    params : simulator.params.RigParameters, default the calibrated defaults.
    replicates : each run this many times, replicate r with sensor-noise seed ``params.sensor.seed + r``:
        the replicates differ by the accelerometer noise only (the rig is otherwise deterministic), so the
        ANOVA's pure error is the measurement noise and lack of fit is the polynomial's inadequacy.
    cache_dir : per-run result cache (JSON files); None: ``default_cache_dir()``; "" disables it.
    workers : processes (default: min(2, CPUs) — the machine's two cores); 1 runs in this process.
    progress : called as progress(done, total, label) after each run.

    Returns the table: ``run`` and each factor (natural units) and each of ``RESPONSES``, arrays (n_runs,).
    """
    from simulator.params import RigParameters

    names = design.factor_names
    if "D" not in names:
        raise InputError(f"a rig design needs factor D (rotor speed, rpm); factors are {names}")
    unknown = [n for n in names if n not in ("A", "B", "C", "D")]
    if unknown:
        raise InputError(f"rig factors are A, B, C (spalls) and D (rpm); unknown {unknown}")
    params = params or RigParameters()
    if not isinstance(replicates, int) or replicates < 1:
        raise InputError(f"replicates must be a positive integer, got {replicates!r}")
    if replicates > 1 and not sensor:
        raise InputError("replicates differ only by sensor noise: use sensor=True (without it they are identical)")
    nat = np.repeat(design.natural, replicates, axis=0)
    reps = np.tile(np.arange(replicates), design.n_runs)
    jobs, keys, labels = [], [], []
    for i, row in enumerate(nat):
        run = dict(zip(names, row))
        rep_params = params.model_copy(update={"sensor": params.sensor.model_copy(
            update={"seed": params.sensor.seed + int(reps[i])})}) if replicates > 1 else params
        params_json = rep_params.model_dump_json()
        defects = run_defects(run, design.factors)
        rpm = float(run["D"])
        if rpm <= 0:
            raise InputError(f"run {i + 1}: speed {rpm:g} rpm must be positive")
        jobs.append((params_json, [d.model_dump_json() for d in defects], rpm, float(duration_s), float(fs), bool(sensor)))
        keys.append(_run_key(params_json, defects, rpm, duration_s, fs, sensor))
        labels.append(f"run {i + 1}: {'+'.join(f'{d.kind} {d.width * 1e3:g} mm' for d in defects) or 'healthy'} at {rpm:g} rpm")
    cache = None if cache_dir == "" else Path(cache_dir) if cache_dir is not None else default_cache_dir()
    results: list[dict | None] = [None] * len(jobs)
    if cache is not None:
        for i, k in enumerate(keys):
            p = cache / f"{k}.json"
            if p.is_file():
                try:
                    results[i] = json.loads(p.read_text())
                except (OSError, json.JSONDecodeError):
                    results[i] = None  # a torn cache file is recomputed, not trusted
    todo = [i for i, r in enumerate(results) if r is None]
    done = len(jobs) - len(todo)
    if progress is not None and done:
        progress(done, len(jobs), f"{done} run(s) from the cache")

    def store(i: int, r: dict) -> None:
        results[i] = r
        if cache is not None:
            cache.mkdir(parents=True, exist_ok=True)
            tmp = cache / f"{keys[i]}.json.tmp{os.getpid()}"
            tmp.write_text(json.dumps(r))
            os.replace(tmp, cache / f"{keys[i]}.json")  # atomic: no half-written cache entry

    n_workers = workers or min(2, os.cpu_count() or 1)
    if todo and (n_workers <= 1 or len(todo) == 1):
        for i in todo:
            store(i, _simulate_one(jobs[i]))
            done += 1
            if progress is not None:
                progress(done, len(jobs), labels[i])
    elif todo:
        with ProcessPoolExecutor(max_workers=n_workers) as pool:
            futures = {i: pool.submit(_simulate_one, jobs[i]) for i in todo}
            for i in todo:
                store(i, futures[i].result())
                done += 1
                if progress is not None:
                    progress(done, len(jobs), labels[i])
    table = {"run": np.arange(1, len(jobs) + 1, dtype=float)}
    if replicates > 1:
        table["replicate"] = reps.astype(float) + 1
    for j, n in enumerate(names):
        table[n] = nat[:, j].copy()
    for r in RESPONSES:
        table[r] = np.array([res[r] for res in results])
    return table


def write_table(table: Mapping[str, np.ndarray], path) -> None:
    """The DOE table as CSV (header row; run numbers as integers)."""
    cols = list(table)
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(",".join(cols) + "\n")
        for i in range(len(table[cols[0]])):
            fh.write(",".join(f"{int(table[c][i])}" if c in ("run", "replicate") else f"{table[c][i]:.9g}" for c in cols) + "\n")
