"""Foxglove-native messages (issue 18): the waveform of every raw block and the envelope spectrum of every
window, as protobuf with a FileDescriptorSet schema, which Foxglove (and Lichtblick) decode without any
code of ours, so that the Plot panel draws them. The recorder writes them, the waveform as the only copy
of each raw block (`monitor.io.recording.Recorder`; `wire_payload` gives the block's wire bytes back), the
live view serves them (`monitor.gateway.foxglove`).

Why protobuf, not JSON (measured on 60 s of the rig's 25.6 kHz channel, 0.1 s blocks, zstd chunks as the
recorder wrote them then; docs/streaming.md, "Foxglove"): the float32 copy adds ~354 MB per channel-hour to
the raw channel's 182 MB (with today's default lz4 chunks, stored as is: 370 to 186), JSON (six
significant digits) ~463 MB; encoding a block takes ~11 µs here against
~0.9 ms for JSON. float32 holds an int16 sample times its scale to 6e-8 relative, far inside the
quantisation step (the int16 count is recoverable exactly: ``round(sample / scale)``, below).

The messages are encoded here by hand, field by field, after the protobuf wire format
(https://protobuf.dev/programming-guides/encoding/): the protobuf library's own path (``samples.extend``
from a numpy array, then ``SerializeToString``) took ~500 µs per 2560-sample block, 45 times this one. The
schemas are built with the library's ``descriptor_pb2`` (no .proto compiler needed) and the tests decode
every message with the library and with protobufjs (what Foxglove itself uses), so an encoding mistake
cannot pass unseen.

Schemas (proto3, package ``bearing_monitor``)::

    message Waveform {                        // one raw block: what Foxglove plots, and its wire payload
      google.protobuf.Timestamp timestamp = 1; // its first sample (the wire's t0_ns)
      double fs_hz = 2;                        // sample rate, Hz
      uint64 seq = 3;                          // block sequence number of the stream
      string units = 4;                        // "m/s^2" or "g"
      double scale = 5;                        // the wire's scale: physical = raw * scale (int16 and float32)
      repeated float samples = 6;              // physical units
      uint32 wire_version = 7;                 // the wire format version of the block (1)
      uint32 dtype = 8;                        // the wire's dtype code: 1 int16, 2 float32
      uint32 n = 9;                            // samples in the block
      bytes wire_samples = 10;                 // the wire's sample bytes, only where samples cannot give
    }                                          //   them back exactly (see `wire_payload`)
    message EnvelopeSpectrum {                // one analysed window
      google.protobuf.Timestamp timestamp = 1; // the window's end (the diagnosis's log time)
      google.protobuf.Timestamp window_start = 2;
      string units = 3;                        // of the amplitude: the signal's units squared
      double band_low_hz = 4; double band_high_hz = 5;   // the demodulated band
      double resolution_hz = 6;                // fs / window length
      double bin_hz = 7;                       // spacing of frequency_hz (after decimation)
      repeated float frequency_hz = 8;         // <= 2048 points from 0 Hz
      repeated float amplitude = 9;            // squared-envelope-spectrum amplitude at each
      string fault = 10; double confidence = 11;
      double shaft_hz = 12; double ftf_hz = 13; double bpfo_hz = 14; double bpfi_hz = 15;
      double bsf_hz = 16; double two_bsf_hz = 17;        // at the shaft speed the diagnosis used
      repeated float shaft_lines_hz = 18; repeated float shaft_lines_amplitude = 19;
      repeated float ftf_lines_hz = 20;   repeated float ftf_lines_amplitude = 21;
      repeated float bpfo_lines_hz = 22;  repeated float bpfo_lines_amplitude = 23;
      repeated float bpfi_lines_hz = 24;  repeated float bpfi_lines_amplitude = 25;
      repeated float bsf_lines_hz = 26;   repeated float bsf_lines_amplitude = 27;
    }

Until the single-copy layout (issue 18, docs/streaming.md "One copy"), fields 7-10 were not written and
``scale`` was 0 for float32 blocks: such a waveform always had the raw channel beside it, which readers use.

**The waveform is the recording's only copy of a block** (`monitor.io.recording.Recorder`): `wire_payload`
rebuilds the very wire bytes from it. int16 blocks: ``samples`` hold ``float32(raw * scale)``, and
``rint(float64(sample) / scale)`` is ``raw`` exactly: float32 keeps 24 significant bits, so the sample is
``raw * scale * (1 + e)`` with ``|e| <= 2**-24``, and ``|raw| <= 32768`` makes the error of the quotient at
most ``2**-9``, far below the half step that rounding forgives (tests/monitor/io/test_waveform_replay.py:
all 65536 int16 values at several scales). That needs ``raw * scale`` to be a normal float32 for every
nonzero count: a scale outside [`INT16_EXACT_SCALES`] (not a real sensor's) takes ``wire_samples``.
float32 blocks with scale 1: ``samples`` are the wire's float32 values, bit for bit. float32 blocks with
another scale: ``raw * scale`` rounded to float32 loses what no division gets back, so the message carries
the wire's sample bytes in ``wire_samples`` as well (8 bytes a sample instead of 4).

The ``*_lines_*`` pairs are each family's harmonics k·f (k = 1 … `HARMONICS`, below the spectrum's top)
and the spectrum's largest value within one point of each: markers the Plot panel draws on the spectrum.
"""
from __future__ import annotations

import struct
from functools import lru_cache
from typing import Any, Mapping, NamedTuple

import numpy as np

from monitor import wire

PACKAGE = "bearing_monitor"
WAVEFORM_NAME = f"{PACKAGE}.Waveform"
SPECTRUM_NAME = f"{PACKAGE}.EnvelopeSpectrum"
ENCODING = "protobuf"
#: Points of a spectrum message at most (the issue: ≤ 2048 up to the highest line matched).
MAX_SPECTRUM_POINTS = 2048
#: Harmonics of each family marked on the spectrum (the matching's own: DiagnosisConfig.harmonics).
HARMONICS = 3
#: int16 scales whose counts the float32 samples give back exactly (module docstring): every nonzero count
#: times the scale is a normal float32 (>= 2**-126, and 32768 * scale < 2**128). Outside: ``wire_samples``.
INT16_EXACT_SCALES = (2.0 ** -126, 2.0 ** 112)
#: The families marked, in field order, and the `Frequencies` key of each.
LINE_FAMILIES = (("shaft", "shaft_hz"), ("ftf", "ftf"), ("bpfo", "bpfo"), ("bpfi", "bpfi"), ("bsf", "bsf"))


class Schema(NamedTuple):
    name: str
    encoding: str  # "protobuf": data is a serialized google.protobuf.FileDescriptorSet
    data: bytes


# -------------------------------------------------------------------------------------------- schemas

def _file_descriptor_set() -> bytes:
    from google.protobuf import descriptor_pb2, timestamp_pb2

    f = descriptor_pb2.FieldDescriptorProto
    proto = descriptor_pb2.FileDescriptorProto(name="bearing_monitor/foxglove.proto", package=PACKAGE,
                                               syntax="proto3", dependency=["google/protobuf/timestamp.proto"])

    floats = "repeated float"  # every repeated field is a packed float array

    def message(name: str, fields: list[tuple[str, Any]]) -> None:
        m = proto.message_type.add(name=name)
        for number, (field, kind) in enumerate(fields, start=1):
            if kind is floats:
                m.field.add(name=field, number=number, type=f.TYPE_FLOAT, label=f.LABEL_REPEATED)
            elif kind == f.TYPE_MESSAGE:
                m.field.add(name=field, number=number, type=kind, label=f.LABEL_OPTIONAL,
                            type_name=".google.protobuf.Timestamp")
            else:
                m.field.add(name=field, number=number, type=kind, label=f.LABEL_OPTIONAL)

    ts, dbl, u64, txt = f.TYPE_MESSAGE, f.TYPE_DOUBLE, f.TYPE_UINT64, f.TYPE_STRING
    u32, raw = f.TYPE_UINT32, f.TYPE_BYTES
    message("Waveform", [("timestamp", ts), ("fs_hz", dbl), ("seq", u64), ("units", txt), ("scale", dbl),
                         ("samples", floats), ("wire_version", u32), ("dtype", u32), ("n", u32),
                         ("wire_samples", raw)])
    lines = [(f"{name}_lines_{part}", floats) for name, _ in LINE_FAMILIES for part in ("hz", "amplitude")]
    message("EnvelopeSpectrum", [
        ("timestamp", ts), ("window_start", ts), ("units", txt), ("band_low_hz", dbl), ("band_high_hz", dbl),
        ("resolution_hz", dbl), ("bin_hz", dbl), ("frequency_hz", floats), ("amplitude", floats), ("fault", txt),
        ("confidence", dbl), ("shaft_hz", dbl), ("ftf_hz", dbl), ("bpfo_hz", dbl), ("bpfi_hz", dbl),
        ("bsf_hz", dbl), ("two_bsf_hz", dbl), *lines])
    # Foxglove resolves the Timestamp import from the set itself: its file goes in first.
    fds = descriptor_pb2.FileDescriptorSet()
    fds.file.add().ParseFromString(timestamp_pb2.DESCRIPTOR.serialized_pb)
    fds.file.append(proto)
    return fds.SerializeToString()


@lru_cache(maxsize=1)
def _descriptor_set() -> bytes:
    return _file_descriptor_set()


def waveform_schema() -> Schema:
    return Schema(WAVEFORM_NAME, ENCODING, _descriptor_set())


def spectrum_schema() -> Schema:
    return Schema(SPECTRUM_NAME, ENCODING, _descriptor_set())


def message_class(name: str):
    """The protobuf message class of ``name`` (`WAVEFORM_NAME`, `SPECTRUM_NAME`) built from the schema, for
    decoding (tests, tools): ``message_class(WAVEFORM_NAME).FromString(data)``."""
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(_descriptor_set()).file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(name))


# -------------------------------------------------------------------------------------------- encoding
# Wire types: 0 varint, 1 64-bit, 2 length-delimited; a key is (field number << 3) | wire type.

def _varint(v: int) -> bytes:
    out = bytearray()
    while v > 0x7F:
        out.append((v & 0x7F) | 0x80)
        v >>= 7
    out.append(v)
    return bytes(out)


def _key(field: int, wire_type: int) -> bytes:
    return _varint((field << 3) | wire_type)


def _bytes(field: int, data: bytes) -> bytes:
    return _key(field, 2) + _varint(len(data)) + data


def _double(field: int, value: float) -> bytes:
    return _key(field, 1) + struct.pack("<d", value) if value else b""  # proto3: a zero is left out


def _floats(field: int, values: np.ndarray) -> bytes:
    """A packed ``repeated float``: little-endian IEEE 754 single precision, as protobuf stores it."""
    return _bytes(field, np.ascontiguousarray(values, dtype="<f4").tobytes()) if len(values) else b""


def _text(field: int, value: str) -> bytes:
    return _bytes(field, value.encode()) if value else b""


def _timestamp(field: int, t_ns: int) -> bytes:
    """A google.protobuf.Timestamp (seconds = 1, nanos = 2) of integer ns since the Unix epoch."""
    s, ns = divmod(int(t_ns), 1_000_000_000)
    body = (_key(1, 0) + _varint(s) if s else b"") + (_key(2, 0) + _varint(ns) if ns else b"")
    return _bytes(field, body)


def _uint(field: int, value: int) -> bytes:
    return _key(field, 0) + _varint(value) if value else b""


def _samples_exact(h: wire.Header) -> bool:
    """Whether the float32 ``samples`` of a block with header ``h`` give its wire samples back exactly."""
    if h.dtype_code == wire.DTYPE_INT16:
        return INT16_EXACT_SCALES[0] <= h.scale <= INT16_EXACT_SCALES[1]
    return h.scale == 1.0


@lru_cache(maxsize=4096)
def _stream_parts(fs: float, units: str, scale: float, version: int, dtype_code: int, n: int) -> tuple[bytes, bytes, bytes]:
    """The fields of a `Waveform` that a stream's blocks share (all but the timestamp, seq and samples),
    encoded once: field 2; fields 4, 5 and the key and length of 6; fields 7-9."""
    return (_double(2, fs), b"".join((_text(4, units), _double(5, scale), _key(6, 2), _varint(4 * n))),
            b"".join((_uint(7, version), _uint(8, dtype_code), _uint(9, n))))


def waveform_message(payload: bytes | bytearray | memoryview, header: wire.Header | None = None) -> bytes:
    """The `Waveform` message of a raw-block payload (``header``: its `wire.decode_header`, if the caller has
    it): samples in physical units as float32, and the header fields `wire_payload` rebuilds the payload
    from (with the wire's sample bytes where the samples cannot give them back). Raises `wire.WireError` as
    the wire decoder does."""
    h = wire.decode_header(payload) if header is None else header
    fs_part, after_seq, tail = _stream_parts(h.fs, h.units, h.scale, h.version, h.dtype_code, h.n)
    if not _samples_exact(h):
        tail += _bytes(10, bytes(memoryview(payload)[wire.HEADER_SIZE:]))
    head = b"".join((_timestamp(1, h.t0_ns), fs_part, _uint(3, h.seq), after_seq))
    # The samples go straight into the message (one pass, no float64 array, no copies of it): this is in
    # the ingest thread, once per block (docs/streaming.md, "One copy").
    out = bytearray(len(head) + 4 * h.n + len(tail))
    out[:len(head)] = head
    out[len(head) + 4 * h.n:] = tail
    dst = np.frombuffer(out, dtype="<f4", count=h.n, offset=len(head))
    if h.dtype_code == wire.DTYPE_INT16:  # float32(raw * scale), the product in float64 as decode_samples'
        np.multiply(np.frombuffer(payload, dtype="<i2", count=h.n, offset=wire.HEADER_SIZE), h.scale, out=dst,
                    casting="unsafe")
    else:
        dst[:] = wire.decode_samples(payload, h)
    return bytes(out)


# -------------------------------------------------------------------------------------------- decoding

class NotAWirePayload(wire.WireError):
    """A `Waveform` message without the wire fields (written before the single-copy layout, beside the raw
    channel): the raw channel is the block's copy."""


def _read_varint(data: memoryview, i: int) -> tuple[int, int]:
    shift = v = 0
    while True:
        b = data[i]
        i += 1
        v |= (b & 0x7F) << shift
        if b < 0x80:
            return v, i
        shift += 7
        if shift > 63:
            raise wire.WireError("waveform message: varint longer than 64 bits")


def _fields(data: bytes | bytearray | memoryview) -> dict[int, Any]:
    """The fields of a protobuf message: number -> int (varint), bytes-like (64-bit: 8 bytes; length-
    delimited: its content). The last occurrence wins, as protobuf's own parser does for scalars."""
    m = memoryview(data)
    out: dict[int, Any] = {}
    i, size = 0, len(m)
    try:
        while i < size:
            k, i = _read_varint(m, i)
            field, wt = k >> 3, k & 7
            if wt == 0:
                out[field], i = _read_varint(m, i)
            elif wt == 1:
                out[field], i = m[i:i + 8], i + 8
            elif wt == 2:
                n, i = _read_varint(m, i)
                out[field], i = m[i:i + n], i + n
            elif wt == 5:
                out[field], i = m[i:i + 4], i + 4
            else:
                raise wire.WireError(f"waveform message: wire type {wt} of field {field} is not protobuf's")
            if i > size:
                raise wire.WireError("waveform message: truncated")
    except IndexError:
        raise wire.WireError("waveform message: truncated") from None
    return out


def wire_payload(data: bytes | bytearray | memoryview) -> bytes:
    """The raw-block payload a `Waveform` message was made from, byte for byte (module docstring).

    Raises `NotAWirePayload` for a waveform of the older layout (no wire fields) and `wire.WireError` for a
    message that does not make a valid payload (every header field is checked by `wire.encode_raw`)."""
    f = _fields(data)
    if 8 not in f or 7 not in f:
        raise NotAWirePayload("waveform message without the wire fields (the raw channel holds the block)")
    version, code, n = f[7], f[8], f.get(9, 0)
    if version != wire.FORMAT_VERSION or code not in (wire.DTYPE_INT16, wire.DTYPE_FLOAT32):
        raise wire.WireError(f"waveform message: wire version {version}, dtype code {code}: not this reader's")
    ts = _fields(f.get(1, b""))
    t0_ns = ts.get(1, 0) * 1_000_000_000 + ts.get(2, 0)
    fs = struct.unpack("<d", f[2])[0] if 2 in f else 0.0
    scale = struct.unpack("<d", f[5])[0] if 5 in f else 0.0
    units = bytes(f.get(4, b"")).decode("utf-8", "replace") or "m/s^2"
    dtype = np.dtype("<i2" if code == wire.DTYPE_INT16 else "<f4")
    if 10 in f:
        raw = np.frombuffer(f[10], dtype=dtype) if len(f[10]) % dtype.itemsize == 0 else None
    else:
        samples = np.frombuffer(f.get(6, b""), dtype="<f4")
        if code == wire.DTYPE_INT16:
            if not INT16_EXACT_SCALES[0] <= scale <= INT16_EXACT_SCALES[1]:
                raise wire.WireError(f"waveform message: int16 scale {scale!r} without its wire samples")
            counts = np.rint(samples.astype(np.float64) / scale)  # in float64: the proof's quotient
            if counts.size and (counts.max() > 32767 or counts.min() < -32768):
                raise wire.WireError("waveform message: samples beyond int16 at its scale")
            raw = counts.astype(dtype)
        else:
            raw = samples
    if raw is None or raw.size != n:
        raise wire.WireError(f"waveform message: {n} samples announced, the message holds others")
    # The wire's own encoder of raw counts checks every header field (fs, scale, t0, seq, units).
    return wire.encode_raw(raw, fs, t0_ns, f.get(3, 0), scale, units)


def decimate_peaks(freqs_hz: np.ndarray, amplitude: np.ndarray, f_top_hz: float,
                   max_points: int = MAX_SPECTRUM_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """The spectrum from 0 to ``f_top_hz`` in at most ``max_points`` points: each point the largest value of
    ``ceil(k / max_points)`` consecutive bins at the frequency of the first, so that no line is lost (a
    mean or a pick of every m-th bin would halve a one-bin line or miss it)."""
    f = np.asarray(freqs_hz, dtype=float)
    a = np.asarray(amplitude, dtype=float)
    k = int(np.searchsorted(f, f_top_hz, side="right"))
    f, a = f[:k], a[:k]
    step = -(-k // max_points)
    if step <= 1:
        return f, a
    out = a[::step].copy()
    for j in range(1, step):  # a few strided maxima: ~10x faster than reshape(-1, step).max(axis=1) here
        part = a[j::step]
        np.maximum(out[: part.size], part, out=out[: part.size])
    return f[::step], out


def spectrum_message(freqs_hz: np.ndarray, amplitude: np.ndarray, *, window_start_ns: int, window_end_ns: int,
                     units: str, band_hz: tuple[float, float], resolution_hz: float, fault: str, confidence: float,
                     frequencies: Mapping[str, Any]) -> bytes:
    """The `EnvelopeSpectrum` message of one window.

    Parameters
    ----------
    freqs_hz, amplitude : ndarray, shape (k,)
        The squared envelope spectrum (`monitor.dsp.envelope.EnvelopeSpectrum`), amplitude in ``units``².
        Decimated here to ≤ `MAX_SPECTRUM_POINTS` points up to its own top (the highest frequency the
        matching reads: `monitor.analysis.diagnosis.envelope_top_hz`).
    frequencies : mapping
        ``shaft_hz``, ``ftf``, ``bpfo``, ``bpfi``, ``bsf``, ``two_bsf`` in Hz, at the shaft speed the
        diagnosis used (its ``frequencies`` and ``shaft_hz``); missing ones are left out.
    """
    f, a = decimate_peaks(freqs_hz, amplitude, float(freqs_hz[-1]))
    bin_hz = float(f[1] - f[0]) if f.size > 1 else 0.0
    parts = [_timestamp(1, window_end_ns), _timestamp(2, window_start_ns), _text(3, f"({units})^2"),
             _double(4, band_hz[0]), _double(5, band_hz[1]), _double(6, resolution_hz), _double(7, bin_hz),
             _floats(8, f), _floats(9, a), _text(10, fault), _double(11, confidence)]
    for field, name in enumerate(("shaft_hz", "ftf", "bpfo", "bpfi", "bsf", "two_bsf"), start=12):
        parts.append(_double(field, float(frequencies.get(name) or 0.0)))
    top = f[-1] if f.size else 0.0
    for j, (_, name) in enumerate(LINE_FAMILIES):
        f0 = float(frequencies.get(name) or 0.0)
        lines = np.array([k * f0 for k in range(1, HARMONICS + 1) if f0 > 0 and k * f0 <= top])
        if lines.size:
            i = np.clip(np.searchsorted(f, lines), 1, f.size - 1)
            # the point on either side of each line's frequency, whichever is larger: the marker sits on the peak
            peaks = np.maximum(a[i - 1], a[i])
            parts += [_floats(18 + 2 * j, lines), _floats(19 + 2 * j, peaks)]
    return b"".join(parts)
