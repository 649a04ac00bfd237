"""The raw-block wire format (DESIGN.md): the same bytes on zenoh, in MCAP, and rebuilt from CAN-FD frames.

Raw block payload, version 1: a fixed 48-byte little-endian header followed by the samples.

======  ====  =========  ===============================================================================
offset  size  type       field
======  ====  =========  ===============================================================================
0       4     bytes      magic ``b"BMRB"`` (bearing-monitor raw block)
4       1     uint8      format version (1)
5       1     uint8      dtype code: 1 = int16 (physical = raw * scale), 2 = float32 (physical = raw * scale)
6       2     uint16     header length in bytes (48): lets a reader skip a header it does not know
8       8     uint64     sequence number of the block on its stream (gaps reveal lost blocks)
16      8     int64      t0: time of the first sample, integer ns since the Unix epoch (>= 0)
24      8     float64    fs: sample rate in Hz (finite, 0 < fs <= 10 MHz)
32      4     uint32     n: number of samples (1 <= n <= MAX_SAMPLES)
36      1     uint8      units code: 0 = m/s^2, 1 = g
37      3     bytes      reserved, zero
40      8     float64    scale to physical units (finite, > 0)
48      n*s   int16/f32  samples, little-endian
======  ====  =========  ===============================================================================

The payload length must be exactly ``48 + n * itemsize``: a truncated or over-long frame is rejected, as is
every field out of range, so a malformed frame never reaches the analysis (the daemon counts and drops it).

CAN-FD framing (DESIGN.md: "one arbitration id per axis, 64-byte frames carrying a sequence number and 30
int16 samples"); the DBC file ``monitor/can/bearing_monitor.dbc`` describes the same layout for other tools:

* data frame, id ``data_id``: bytes 0-3 uint32 frame sequence number (per axis, wraps at 2**32), then
  30 int16 samples (bytes 4-63). The last frame of a block is zero-padded.
* block-info frame, id ``data_id + INFO_ID_OFFSET`` (0x400), sent before the data frames of each block: uint32
  block sequence, uint32 sequence of the block's first data frame, int64 t0_ns, float64 fs, float64 scale,
  uint32 n samples, uint8 format version, uint8 units code, zero padding to 64 bytes.

`CanReassembler` rebuilds blocks from the frames of one or several axes and checks the frame sequence: a
missing frame drops the block in progress (counted) instead of producing a block with a hole.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from monitor.dsp.block import Block
from simulator.errors import InputError

MAGIC = b"BMRB"
FORMAT_VERSION = 1
HEADER = struct.Struct("<4sBBHQqdIB3sd")
HEADER_SIZE = HEADER.size  # 48
assert HEADER_SIZE == 48

DTYPE_INT16 = 1
DTYPE_FLOAT32 = 2
_DTYPES = {DTYPE_INT16: np.dtype("<i2"), DTYPE_FLOAT32: np.dtype("<f4")}
DTYPE_CODES = {"int16": DTYPE_INT16, "float32": DTYPE_FLOAT32}

UNITS_CODES = {"m/s^2": 0, "g": 1}
_UNITS_BY_CODE = {v: k for k, v in UNITS_CODES.items()}

# 2**22 samples is 82 s at 51.2 kHz: far above any sensible block (the daemon uses ~0.05-1 s), low enough that
# a corrupt count cannot make a reader allocate gigabytes.
MAX_SAMPLES = 1 << 22
MAX_FS_HZ = 10e6  # 10 MHz: no accelerometer front end samples faster
INT16_FULL_SCALE = 32767


class WireError(InputError):
    """A payload or frame that does not fit the wire format; the message says which field and why."""


class Header(NamedTuple):
    """The decoded fixed header of a raw-block payload (all fields validated)."""

    version: int
    dtype_code: int
    seq: int
    t0_ns: int
    fs: float
    n: int
    units: str
    scale: float

    @property
    def dtype(self) -> np.dtype:
        return _DTYPES[self.dtype_code]

    @property
    def payload_size(self) -> int:
        """Exact length in bytes of the payload this header announces."""
        return HEADER_SIZE + self.n * self.dtype.itemsize


def _check_fs(fs: float) -> None:
    if not (math.isfinite(fs) and 0 < fs <= MAX_FS_HZ):
        raise WireError(f"sample rate must be finite and in (0, {MAX_FS_HZ:g}] Hz, got {fs!r}")


def _check_scale(scale: float) -> None:
    if not (math.isfinite(scale) and scale > 0):
        raise WireError(f"scale must be finite and > 0, got {scale!r}")


def _check_n(n: int) -> None:
    if not 1 <= n <= MAX_SAMPLES:
        raise WireError(f"sample count must be in [1, {MAX_SAMPLES}], got {n}")


def _check_t0(t0_ns: int) -> None:
    if not 0 <= t0_ns < 1 << 63:
        raise WireError(f"t0 must be a non-negative int64 of ns since the epoch, got {t0_ns}")


def decode_header(payload: bytes | bytearray | memoryview) -> Header:
    """Parse and validate the fixed header of a raw-block payload, including the total payload length.

    Raises `WireError` naming the field for: a payload shorter than the header, wrong magic, an unknown
    format version or dtype code, a header length other than 48, a count of 0 or above `MAX_SAMPLES`,
    a non-finite or out-of-range fs or scale, a negative t0, nonzero reserved bytes, an unknown units code,
    and a payload whose length differs from what the header announces (truncated or oversized).
    """
    size = len(payload)
    if size < HEADER_SIZE:
        raise WireError(f"truncated frame: {size} bytes, the header alone is {HEADER_SIZE}")
    magic, version, dtype_code, hlen, seq, t0_ns, fs, n, units_code, reserved, scale = HEADER.unpack_from(payload)
    if magic != MAGIC:
        raise WireError(f"not a raw block: magic {magic!r}, expected {MAGIC!r}")
    if version != FORMAT_VERSION:
        raise WireError(f"unsupported format version {version} (this reader knows {FORMAT_VERSION})")
    if hlen != HEADER_SIZE:
        raise WireError(f"header length {hlen} does not match version {version} ({HEADER_SIZE})")
    if dtype_code not in _DTYPES:
        raise WireError(f"unknown dtype code {dtype_code} (1 = int16, 2 = float32)")
    if units_code not in _UNITS_BY_CODE:
        raise WireError(f"unknown units code {units_code} (0 = m/s^2, 1 = g)")
    if reserved != b"\0\0\0":
        raise WireError("reserved header bytes are not zero")
    _check_n(n)
    _check_fs(fs)
    _check_scale(scale)
    _check_t0(t0_ns)
    header = Header(version, dtype_code, seq, t0_ns, fs, n, _UNITS_BY_CODE[units_code], scale)
    if size != header.payload_size:
        kind = "truncated" if size < header.payload_size else "oversized"
        raise WireError(f"{kind} frame: {size} bytes, the header announces {header.payload_size} ({n} samples)")
    return header


def decode(payload: bytes | bytearray | memoryview, channel: str = "ch0") -> Block:
    """Decode a raw-block payload into a `Block` (samples in physical units).

    int16 samples become float64 ``raw * scale``; float32 samples stay float32 (times scale when scale != 1).
    Non-finite float32 samples are rejected: the wire never carries NaN/inf.

    Parameters
    ----------
    payload : bytes-like
        One raw-block payload (header + samples).
    channel : str
        Channel id for the block (the wire carries it in the key, not in the payload).
    """
    h = decode_header(payload)
    return Block(decode_samples(payload, h), h.fs, h.t0_ns, channel, h.units, h.seq, ("wire.decode",))


def decode_samples(payload: bytes | bytearray | memoryview, header: Header) -> np.ndarray:
    """The samples of a payload whose ``header`` the caller has parsed with `decode_header`, in physical
    units: what `decode` puts in its Block, without a second header parse and the Block's checks and
    copy (the daemon's ingest: 5-10 blocks per window). Raises `WireError` as `decode` does."""
    h = header
    raw = np.frombuffer(payload, dtype=h.dtype, count=h.n, offset=HEADER_SIZE)
    if h.dtype_code == DTYPE_INT16:
        return raw * h.scale  # float64: int16 * scale exactly representable to ~1e-16 relative
    if not np.all(np.isfinite(raw)):
        raise WireError(f"float32 block seq {h.seq} holds NaN or inf samples")
    samples = raw if h.scale == 1.0 else raw * np.float32(h.scale)
    if not np.all(np.isfinite(samples)):
        raise WireError(f"float32 block seq {h.seq} overflows when scaled by {h.scale}")
    return samples


def auto_scale(samples: np.ndarray) -> float:
    """The int16 scale that maps the largest |sample| to full scale (1.0 for an all-zero block)."""
    peak = float(np.max(np.abs(samples))) if samples.size else 0.0
    return peak / INT16_FULL_SCALE if peak > 0 else 1.0


def encode_array(
    samples: np.ndarray,
    fs: float,
    t0_ns: int,
    seq: int,
    *,
    dtype: str = "int16",
    scale: float | None = None,
    units: str = "m/s^2",
) -> bytes:
    """Encode samples in physical units into a raw-block payload.

    Parameters
    ----------
    samples : ndarray, shape (n,)
        Physical values (finite). For ``dtype="int16"`` they are quantised to ``round(x / scale)``,
        clipped to +-32767; with ``scale=None`` the scale is chosen so the peak uses the full range
        (quantisation error <= scale / 2).
    fs, t0_ns, seq : sample rate in Hz, time of the first sample (int ns since the epoch), block sequence.
    dtype : {"int16", "float32"}
    scale : float or None
        Physical units per raw count; for float32, ``None`` means 1.0 (no scaling).
    units : {"m/s^2", "g"}
    """
    x = np.asarray(samples)
    if x.ndim != 1:
        raise WireError(f"samples must be 1-D, got shape {x.shape}")
    if dtype not in DTYPE_CODES:
        raise WireError(f"dtype must be one of {sorted(DTYPE_CODES)}, got {dtype!r}")
    if units not in UNITS_CODES:
        raise WireError(f"units must be one of {sorted(UNITS_CODES)}, got {units!r}")
    _check_n(x.shape[0])
    _check_fs(float(fs))
    _check_t0(int(t0_ns))
    if not 0 <= int(seq) < 1 << 64:
        raise WireError(f"sequence number must fit uint64, got {seq}")
    if not np.all(np.isfinite(x)):
        raise WireError("samples hold NaN or inf")
    code = DTYPE_CODES[dtype]
    if code == DTYPE_INT16:
        scale = auto_scale(x) if scale is None else float(scale)
        _check_scale(scale)
        raw = np.clip(np.rint(x / scale), -INT16_FULL_SCALE, INT16_FULL_SCALE).astype("<i2")
    else:
        scale = 1.0 if scale is None else float(scale)
        _check_scale(scale)
        raw = (x if scale == 1.0 else x / scale).astype("<f4")
        if not np.all(np.isfinite(raw)):
            raise WireError("samples overflow float32")
    head = HEADER.pack(MAGIC, FORMAT_VERSION, code, HEADER_SIZE, int(seq), int(t0_ns), float(fs), x.shape[0],
                       UNITS_CODES[units], b"\0\0\0", scale)
    return head + raw.tobytes()


def encode(block: Block, *, dtype: str = "int16", scale: float | None = None) -> bytes:
    """Encode a `Block` (its samples, fs, t0_ns, seq, units) into a raw-block payload; see `encode_array`."""
    return encode_array(block.samples, block.fs, block.t0_ns, block.seq, dtype=dtype, scale=scale,
                        units=block.units)


def encode_raw(raw: np.ndarray, fs: float, t0_ns: int, seq: int, scale: float, units: str = "m/s^2") -> bytes:
    """Encode raw counts as they are (int16 or float32: the dtype code follows the array's), without
    touching them: blocks reassembled from CAN, or rebuilt from a recording's waveform."""
    raw = np.asarray(raw)
    codes = {np.dtype(np.int16): DTYPE_INT16, np.dtype(np.float32): DTYPE_FLOAT32}
    if raw.ndim != 1 or raw.dtype.newbyteorder("=") not in codes:
        raise WireError(f"raw counts must be 1-D int16 or float32, got {raw.dtype} shape {raw.shape}")
    if units not in UNITS_CODES:
        raise WireError(f"units must be one of {sorted(UNITS_CODES)}, got {units!r}")
    _check_n(raw.shape[0])
    _check_fs(float(fs))
    _check_scale(float(scale))
    _check_t0(int(t0_ns))
    if not 0 <= int(seq) < 1 << 64:
        raise WireError(f"sequence number must fit uint64, got {seq}")
    code = codes[raw.dtype.newbyteorder("=")]
    head = HEADER.pack(MAGIC, FORMAT_VERSION, code, HEADER_SIZE, int(seq), int(t0_ns), float(fs),
                       raw.shape[0], UNITS_CODES[units], b"\0\0\0", float(scale))
    return head + raw.astype(_DTYPES[code], copy=False).tobytes()


def raw_samples(payload: bytes, header: Header | None = None) -> np.ndarray:
    """The raw counts (int16 or float32, read-only view) of a validated payload."""
    h = header or decode_header(payload)
    return np.frombuffer(payload, dtype=h.dtype, count=h.n, offset=HEADER_SIZE)


# ---------------------------------------------------------------------------------------------- CAN-FD

CAN_FRAME_BYTES = 64
CAN_SAMPLES_PER_FRAME = 30
CAN_DATA = struct.Struct("<I")  # frame sequence, then 30 int16
CAN_INFO = struct.Struct("<IIqddIBB")  # block seq, first frame seq, t0_ns, fs, scale, n, version, units
# Block-info id = data id + 0x400: the 11-bit id space splits in halves (data 0x000-0x3FF, info 0x400-0x7FF),
# so no data id can collide with another axis's info id, and data frames win arbitration over info frames.
INFO_ID_OFFSET = 0x400
MAX_STANDARD_ID = 0x7FF


@dataclass(frozen=True)
class CanFrame:
    """One CAN-FD frame to send: arbitration id (11-bit) and exactly 64 data bytes."""

    arbitration_id: int
    data: bytes


def info_id(data_id: int) -> int:
    """Arbitration id of the block-info frames of the axis whose data frames use ``data_id``."""
    return data_id + INFO_ID_OFFSET


def check_can_id(data_id: int) -> int:
    """Validate a data arbitration id (11-bit, leaving room for its info id)."""
    if not isinstance(data_id, int) or not 0 <= data_id <= MAX_STANDARD_ID - INFO_ID_OFFSET:
        raise WireError(f"CAN data id must be an 11-bit id in [0, {MAX_STANDARD_ID - INFO_ID_OFFSET:#x}], got {data_id!r}")
    return data_id


def can_frame_count(n: int) -> int:
    """Number of data frames for a block of ``n`` samples."""
    return -(-n // CAN_SAMPLES_PER_FRAME)


def block_to_can(payload: bytes, data_id: int, first_frame_seq: int) -> list[CanFrame]:
    """Split an int16 raw-block payload into one info frame and ceil(n/30) data frames.

    Only int16 payloads travel over CAN (the wire bytes are rebuilt exactly on the other side); quantise
    float32 blocks with `encode` first. ``first_frame_seq`` is the sender's running frame counter for this
    axis (uint32, wraps); the caller advances it by ``can_frame_count(n)``.
    """
    check_can_id(data_id)
    h = decode_header(payload)
    if h.dtype_code != DTYPE_INT16:
        raise WireError("only int16 blocks travel over CAN-FD (30 int16 samples per frame); quantise first")
    if h.seq >= 1 << 32:
        raise WireError(f"block sequence {h.seq} does not fit the 32-bit CAN field")
    raw = raw_samples(payload, h)
    nframes = can_frame_count(h.n)
    padded = np.zeros(nframes * CAN_SAMPLES_PER_FRAME, dtype="<i2")
    padded[: h.n] = raw
    info = CAN_INFO.pack(h.seq, first_frame_seq & 0xFFFFFFFF, h.t0_ns, h.fs, h.scale, h.n, FORMAT_VERSION,
                         UNITS_CODES[h.units])
    frames = [CanFrame(info_id(data_id), info.ljust(CAN_FRAME_BYTES, b"\0"))]
    rows = padded.reshape(nframes, CAN_SAMPLES_PER_FRAME)
    for i in range(nframes):
        frames.append(CanFrame(data_id, CAN_DATA.pack((first_frame_seq + i) & 0xFFFFFFFF) + rows[i].tobytes()))
    return frames


@dataclass
class _Pending:
    block_seq: int
    next_frame_seq: int
    t0_ns: int
    fs: float
    scale: float
    n: int
    units: str
    raw: np.ndarray
    filled: int = 0


@dataclass
class CanStats:
    """Counters of a `CanReassembler` (all monotonic)."""

    frames: int = 0
    blocks: int = 0
    frame_gaps: int = 0        # data frames missing according to the frame sequence
    blocks_dropped: int = 0    # blocks abandoned because a frame was missing or a new info frame cut them
    orphan_frames: int = 0     # data frames with no block in progress (e.g. joined mid-block)
    malformed: int = 0         # wrong length, bad info fields, unknown id


class CanReassembler:
    """Rebuild raw-block payloads from CAN-FD frames, per axis, checking the frame sequence.

    Parameters
    ----------
    data_ids : iterable of int
        Data arbitration ids to accept (their info ids are ``id + INFO_ID_OFFSET``).

    `feed(arbitration_id, data)` returns ``(data_id, payload)`` when a block completes, else None. Malformed
    frames are counted in `stats` and dropped (never raised): a bus carries whatever a broken node sends.
    """

    def __init__(self, data_ids):
        self._ids = {check_can_id(i) for i in data_ids}
        self._info_ids = {info_id(i): i for i in self._ids}
        self._pending: dict[int, _Pending | None] = {i: None for i in self._ids}
        self._last_frame_seq: dict[int, int | None] = {i: None for i in self._ids}
        self.stats = CanStats()

    def feed(self, arbitration_id: int, data: bytes) -> tuple[int, bytes] | None:
        self.stats.frames += 1
        if len(data) != CAN_FRAME_BYTES:
            self.stats.malformed += 1
            return None
        if arbitration_id in self._info_ids:
            return self._feed_info(self._info_ids[arbitration_id], data)
        if arbitration_id in self._ids:
            return self._feed_data(arbitration_id, data)
        self.stats.malformed += 1
        return None

    def _feed_info(self, data_id: int, data: bytes) -> None:
        bseq, fseq, t0_ns, fs, scale, n, version, units_code = CAN_INFO.unpack_from(data)
        try:
            if version != FORMAT_VERSION:
                raise WireError(f"info frame version {version}")
            if units_code not in _UNITS_BY_CODE:
                raise WireError(f"units code {units_code}")
            _check_n(n)
            _check_fs(fs)
            _check_scale(scale)
            _check_t0(t0_ns)
        except WireError:
            self.stats.malformed += 1
            return None
        if self._pending[data_id] is not None:  # the previous block never completed
            self.stats.blocks_dropped += 1
        self._pending[data_id] = _Pending(bseq, fseq, t0_ns, fs, scale, n, _UNITS_BY_CODE[units_code],
                                          np.empty(can_frame_count(n) * CAN_SAMPLES_PER_FRAME, dtype="<i2"))
        return None

    def _feed_data(self, data_id: int, data: bytes) -> tuple[int, bytes] | None:
        (fseq,) = CAN_DATA.unpack_from(data)
        last = self._last_frame_seq[data_id]
        self._last_frame_seq[data_id] = fseq
        if last is not None:
            missing = (fseq - last - 1) & 0xFFFFFFFF
            if missing and missing < 1 << 31:  # a huge "gap" is a restart of the sender, not a loss
                self.stats.frame_gaps += missing
        p = self._pending[data_id]
        if p is None:
            self.stats.orphan_frames += 1
            return None
        if fseq != p.next_frame_seq:
            self.stats.blocks_dropped += 1
            self._pending[data_id] = None
            self.stats.orphan_frames += 1
            return None
        k = p.filled
        p.raw[k: k + CAN_SAMPLES_PER_FRAME] = np.frombuffer(data, dtype="<i2", offset=CAN_DATA.size)
        p.filled += CAN_SAMPLES_PER_FRAME
        p.next_frame_seq = (p.next_frame_seq + 1) & 0xFFFFFFFF
        if p.filled < p.n:
            return None
        self._pending[data_id] = None
        self.stats.blocks += 1
        return data_id, encode_raw(p.raw[: p.n], p.fs, p.t0_ns, p.block_seq, p.scale, p.units)
