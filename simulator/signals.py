"""Phenomenological bearing signals: the test set that does not come from our own dynamic model.

The virtual rig (`simulator.rig`) integrates the paper's Hertzian model; a diagnosis tuned on it could
learn its quirks. This module makes records the way the bearing-diagnostics literature describes them
instead, so the validation has a second, independent source (`bearing-monitor validate --synthetic`):

* a localized fault is a train of impacts at the defect rate, each ringing a structural resonance; the
  rate wanders by a random slip of ~1 % (the rolling elements do not roll exactly: Randall & Antoni, MSSP
  25 (2011) 485, §2.2, and the cyclostationary model of Antoni & Randall, J. Vib. Acoust. 125 (2003) 282:
  each impact's time jittered about its nominal place, the period itself fluctuating slowly);
* an inner-race impact's strength is modulated once per revolution as the spall turns through the load
  zone, a ball's once per cage revolution (McFadden & Smith, JSV 96 (1984) 69);
* the machine adds what every healthy machine has: shaft harmonics, a gear-mesh or blade-pass tone with
  shaft sidebands, coloured broadband noise (its spectral shape random per record), and, in some records,
  sporadic knocks (loose parts, impacts of the process) and bursts of electrical interference that have
  nothing to do with the bearing;
* the fault-to-noise ratio is set as a wideband SNR: the power of the fault signal over the power of all
  the rest, in dB (−20 dB: the fault carries 1 % of the power).

`synthetic_case(seed, ...)` draws one record (geometry from the catalogue, speed, sample rate, resonance,
noise, the nominal speed given to the monitor off by a few per cent) reproducibly from a seed;
`synthetic_set` draws a whole set. Units are arbitrary (the diagnosis is gain-free).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from simulator.errors import InputError
from simulator.geometry import BearingGeometry, lookup_bearing
from simulator.kinematics import defect_frequencies

#: Catalogue bearings the set is drawn from.
BEARINGS = ("6205", "6203", "6204", "6206", "6305", "kankar2011")
FAULTS = ("healthy", "outer_race", "inner_race", "ball")
SAMPLE_RATES = (12000.0, 20000.0, 25600.0, 51200.0)


@dataclass(frozen=True)
class SyntheticRecord:
    """One synthetic record and what is true of it.

    Attributes
    ----------
    x : ndarray, shape (n,)
        Acceleration samples (arbitrary units).
    fs : float
        Sample rate, Hz.
    geometry : BearingGeometry
    shaft_hz : float
        The true shaft speed, Hz.
    nominal_hz : float
        The speed the monitor is told (off by ``speed_error``).
    label : str
        ``healthy``, ``outer_race``, ``inner_race`` or ``ball``.
    snr_db : float
        Wideband fault-to-background power ratio (NaN for healthy records).
    details : dict
        The drawn parameters (resonance, slip, knocks, ...).
    """

    x: np.ndarray
    fs: float
    geometry: BearingGeometry
    shaft_hz: float
    nominal_hz: float
    label: str
    snr_db: float
    details: dict = field(default_factory=dict)


def impact_train(n: int, fs: float, rate_hz: float, rng: np.random.Generator, *, slip: float = 0.01,
                 modulation_hz: float | None = None, depth: float = 0.0) -> np.ndarray:
    """Unit impacts at ``rate_hz`` with random slip, as a sample train (shape (n,)).

    Each inter-impact interval is the nominal period times (1 + a slowly wandering speed deviation of
    s.d. ``slip``/2) plus an independent jitter of s.d. ``slip``/2 of a period (Antoni & Randall 2003).
    With ``modulation_hz``, impact i is scaled by 1 + ``depth``·cos(2π·f_m·t_i + φ) (load-zone modulation).
    """
    period = 1.0 / rate_hz
    count = int(n / fs * rate_hz) + 4
    walk = np.cumsum(rng.standard_normal(count)) * (0.5 * slip / np.sqrt(max(count, 1)))
    walk -= walk.mean()
    intervals = period * (1.0 + walk + 0.5 * slip * rng.standard_normal(count))
    t = rng.uniform(0, period) + np.cumsum(np.maximum(intervals, 0.2 * period))
    t = t[t < n / fs]
    amp = np.ones(t.size)
    if modulation_hz:
        amp = 1.0 + depth * np.cos(2 * np.pi * modulation_hz * t + rng.uniform(0, 2 * np.pi))
    out = np.zeros(n)
    # Fractional positions by linear sharing between neighbouring samples (no impact lands on the grid).
    pos = t * fs
    i = np.floor(pos).astype(int)
    w = pos - i
    ok = i + 1 < n
    np.add.at(out, i[ok], amp[ok] * (1 - w[ok]))
    np.add.at(out, i[ok] + 1, amp[ok] * w[ok])
    return out


def ring(fs: float, centre_hz: float, damping: float) -> np.ndarray:
    """Impulse response of a structural resonance: e^{−ζωt}·sin(ω_d t), until it decays below 1e-4."""
    w = 2 * np.pi * centre_hz
    length = int(min(fs * 9.2 / (damping * w), fs * 0.05)) + 1
    t = np.arange(length) / fs
    return np.exp(-damping * w * t) * np.sin(w * np.sqrt(1 - damping**2) * t)


def coloured_noise(n: int, fs: float, rng: np.random.Generator) -> np.ndarray:
    """Gaussian noise with a random smooth spectral shape (±10 dB per octave band), unit variance."""
    spec = rng.standard_normal(n // 2 + 1) + 1j * rng.standard_normal(n // 2 + 1)
    f = np.arange(spec.size) * fs / n
    octaves = np.log2(np.maximum(f, 50.0) / 50.0)
    knots = np.arange(0, octaves.max() + 2)
    gains_db = rng.uniform(-10, 10, knots.size)
    spec *= 10 ** (np.interp(octaves, knots, gains_db) / 20)
    x = np.fft.irfft(spec, n)
    return x / x.std()


def synthetic_case(seed: int, *, label: str | None = None, snr_db: float | None = None,
                   duration_s: float | None = None, knocks: bool | None = None,
                   speed_error: float | None = None, bearing: str | None = None,
                   fs: float | None = None) -> SyntheticRecord:
    """One reproducible synthetic record (module docstring); any argument left None is drawn from ``seed``."""
    rng = np.random.default_rng(seed)
    label = label if label is not None else str(rng.choice(FAULTS))
    if label not in FAULTS:
        raise InputError(f"label must be one of {FAULTS}, got {label!r}")
    g = lookup_bearing(bearing if bearing is not None else str(rng.choice(BEARINGS)))
    fs = float(fs if fs is not None else rng.choice(SAMPLE_RATES))
    shaft_hz = float(rng.uniform(10.0, 60.0))
    f = defect_frequencies(g, shaft_hz)
    # Long enough for FTF/4 resolution (the diagnosis's requirement) and a few seconds of averaging.
    duration_s = float(duration_s if duration_s is not None else max(2.0, 6.0 / f.ftf) * rng.uniform(1.0, 1.5))
    n = int(duration_s * fs)
    n -= n % 2
    t = np.arange(n) / fs
    # Background: coloured noise, shaft harmonics, a mesh/blade-pass tone with shaft sidebands.
    background = coloured_noise(n, fs, rng)
    for h in range(1, 6):
        background += rng.uniform(0.0, 0.6) / h * np.sin(2 * np.pi * h * shaft_hz * t + rng.uniform(0, 6.3))
    teeth = int(rng.integers(17, 61))
    if teeth * shaft_hz < 0.4 * fs:
        for j in (-2, -1, 0, 1, 2):
            background += rng.uniform(0.0, 0.4) / (1 + abs(j)) * np.sin(
                2 * np.pi * (teeth + j) * shaft_hz * t + rng.uniform(0, 6.3))
    knocks = bool(rng.random() < 0.3) if knocks is None else knocks
    details: dict = {"bearing": g.name, "fs": fs, "teeth": teeth, "knocks": knocks}
    if knocks:
        kn = np.zeros(n)
        count = int(rng.integers(2, 8))
        at = rng.integers(0, n, count)
        kn[at] = rng.uniform(5, 30, count) * np.sqrt(fs / 12000.0)
        background += np.convolve(kn, ring(fs, rng.uniform(0.1, 0.4) * fs, 0.03))[:n]
        details["knock_count"] = count
    if rng.random() < 0.2:  # a burst of electrical interference
        start = int(rng.integers(0, n // 2))
        length = int(fs * rng.uniform(0.05, 0.2))
        background[start:start + length] += 3.0 * rng.standard_normal(min(length, n - start))
        details["burst"] = True
    if label == "healthy":
        x = background
        snr = float("nan")
    else:
        slip = float(rng.uniform(0.005, 0.02))
        resonance = float(rng.uniform(0.08, 0.4) * fs)
        damping = float(rng.uniform(0.02, 0.08))
        if label == "outer_race":
            train = impact_train(n, fs, f.bpfo, rng, slip=slip)
        elif label == "inner_race":
            train = impact_train(n, fs, f.bpfi, rng, slip=slip, modulation_hz=shaft_hz, depth=rng.uniform(0.3, 1.0))
        else:
            train = impact_train(n, fs, f.two_bsf, rng, slip=slip, modulation_hz=f.ftf, depth=rng.uniform(0.3, 1.0))
        fault = np.convolve(train, ring(fs, resonance, damping))[:n]
        snr = float(snr_db if snr_db is not None else rng.uniform(-20.0, 0.0))
        fault *= np.sqrt(np.mean(background**2) / np.mean(fault**2) * 10 ** (snr / 10))
        x = background + fault
        details.update(slip=slip, resonance_hz=resonance, damping=damping)
    err = float(speed_error if speed_error is not None else rng.uniform(-0.05, 0.05))
    return SyntheticRecord(x, fs, g, shaft_hz, shaft_hz * (1 + err), label, snr, {**details, "speed_error": err})


def synthetic_set(count: int, *, seed: int = 0, **kwargs) -> list[SyntheticRecord]:
    """``count`` records from seeds ``seed, seed + 1, ...`` (`synthetic_case`), the labels in turn."""
    fixed = kwargs.pop("label", None)
    return [synthetic_case(seed + i, label=fixed or FAULTS[i % len(FAULTS)], **kwargs) for i in range(count)]
