"""`Block`: a run of consecutive samples of one channel with its metadata (the unit every stage passes on).

Modelled on ObsPy's Trace (CONVENTIONS.md): an array plus fs, start time, channel and units, validated on
construction, immutable. Times are integer nanoseconds since the Unix epoch end to end.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from simulator.errors import InputError


@dataclass(frozen=True)
class Block:
    """Consecutive samples of one channel.

    Attributes
    ----------
    samples : ndarray, shape (n,)
        Samples in ``units`` (float64 or float32), read-only, finite unless ``allow_nonfinite``.
    fs : float
        Sample rate in Hz.
    t0_ns : int
        Time of the first sample, integer ns since the Unix epoch.
    channel : str
        Dotted channel id, e.g. ``pump3.de.accel_x``.
    units : str
        Physical units of the samples (``m/s^2`` or ``g``).
    seq : int
        Sequence number of the block on its stream (gaps reveal lost blocks).
    processing : tuple of str
        Provenance: what was done to the samples, oldest first.
    """

    samples: np.ndarray
    fs: float
    t0_ns: int = 0
    channel: str = "ch0"
    units: str = "m/s^2"
    seq: int = 0
    processing: tuple[str, ...] = field(default_factory=tuple)
    allow_nonfinite: bool = False

    def __post_init__(self) -> None:
        x = np.asarray(self.samples)
        if x.ndim != 1:
            raise InputError(f"block samples must be 1-D, got shape {x.shape}")
        if x.dtype.kind not in "fiu":
            raise InputError(f"block samples must be numeric, got dtype {x.dtype}")
        if x.dtype.kind != "f":
            x = x.astype(np.float64)
        if not (np.isfinite(self.fs) and self.fs > 0):
            raise InputError(f"sample rate must be positive and finite, got {self.fs!r}")
        if not self.allow_nonfinite and not np.all(np.isfinite(x)):
            raise InputError(f"block of {self.channel} holds NaN or inf samples")
        if x.flags.writeable:  # copy so that the caller's array cannot change the block afterwards
            x = x.copy() if x is self.samples else x
            x.flags.writeable = False
        object.__setattr__(self, "samples", x)
        object.__setattr__(self, "t0_ns", int(self.t0_ns))
        object.__setattr__(self, "seq", int(self.seq))

    @property
    def n(self) -> int:
        """Number of samples."""
        return int(self.samples.shape[0])

    @property
    def duration_s(self) -> float:
        """Length in seconds (n / fs)."""
        return self.n / self.fs

    @property
    def t_end_ns(self) -> int:
        """Time just after the last sample (t0 + n/fs), integer ns."""
        return self.t0_ns + round(self.n * 1e9 / self.fs)

    def with_samples(self, samples: np.ndarray, step: str) -> "Block":
        """A new block with the same metadata, other samples, and ``step`` appended to the provenance."""
        return Block(samples, self.fs, self.t0_ns, self.channel, self.units, self.seq, self.processing + (step,))
