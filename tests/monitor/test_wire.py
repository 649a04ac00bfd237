"""The raw-block codec and CAN-FD framing of monitor/wire.py (DESIGN.md wire format)."""
from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from monitor import wire
from monitor.dsp.block import Block
from monitor.wire import WireError

FS = 51_200.0


def _block(n=2560, seed=0, **kw):
    x = np.random.default_rng(seed).normal(scale=2.0, size=n)
    return Block(x, FS, kw.pop("t0_ns", 1_700_000_000_123_456_789), "pump3.de.accel_x", seq=kw.pop("seq", 42), **kw)


def test_header_layout_is_48_bytes_little_endian():
    p = wire.encode(_block(n=3), dtype="float32")
    assert len(p) == 48 + 3 * 4
    assert p[:4] == b"BMRB" and p[4] == 1 and p[5] == wire.DTYPE_FLOAT32
    assert struct.unpack_from("<H", p, 6)[0] == 48
    assert struct.unpack_from("<Q", p, 8)[0] == 42
    assert struct.unpack_from("<q", p, 16)[0] == 1_700_000_000_123_456_789  # ns survive (no 32-bit truncation)
    assert struct.unpack_from("<d", p, 24)[0] == FS
    assert struct.unpack_from("<I", p, 32)[0] == 3


def test_int16_round_trip_within_half_a_count():
    b = _block()
    p = wire.encode(b)
    h = wire.decode_header(p)
    out = wire.decode(p, channel=b.channel)
    assert (out.seq, out.t0_ns, out.fs, out.channel, out.units) == (b.seq, b.t0_ns, b.fs, b.channel, b.units)
    # quantisation: round-to-nearest, so the error is at most half a count (plus float rounding, 1e-12)
    assert np.max(np.abs(out.samples - b.samples)) <= h.scale / 2 + 1e-12
    assert wire.encode(out, scale=h.scale) == p  # re-encoding the decoded block gives the same bytes


def test_float32_round_trip_exact_to_float32():
    b = _block(seed=3)
    out = wire.decode(wire.encode(b, dtype="float32"))
    np.testing.assert_array_equal(out.samples, b.samples.astype(np.float32))


@settings(max_examples=60, deadline=None)
@given(n=st.integers(1, 700), seq=st.integers(0, 2**64 - 1), t0=st.integers(0, 2**63 - 1),
       fs=st.floats(1.0, 1e6), dtype=st.sampled_from(["int16", "float32"]))
def test_any_valid_header_round_trips(n, seq, t0, fs, dtype):
    x = np.linspace(-1, 1, n)
    p = wire.encode_array(x, fs, t0, seq, dtype=dtype)
    h = wire.decode_header(p)
    assert (h.n, h.seq, h.t0_ns, h.fs) == (n, seq, t0, fs)


def _set(p: bytes, fmt: str, offset: int, value) -> bytes:
    b = bytearray(p)
    struct.pack_into(fmt, b, offset, value)
    return bytes(b)


GOOD = wire.encode(_block(n=100))


@pytest.mark.parametrize("bad, message", [
    (GOOD[:47], "truncated frame"),                               # not even a header
    (GOOD[:-2], "truncated frame"),                               # one sample short
    (GOOD + b"\0\0", "oversized frame"),                          # trailing bytes
    (_set(GOOD, "<4s", 0, b"XXXX"), "magic"),
    (_set(GOOD, "<B", 4, 2), "unsupported format version 2"),
    (_set(GOOD, "<B", 5, 7), "unknown dtype code 7"),
    (_set(GOOD, "<H", 6, 64), "header length"),
    (_set(GOOD, "<q", 16, -5), "t0"),
    (_set(GOOD, "<d", 24, float("nan")), "sample rate"),
    (_set(GOOD, "<d", 24, 0.0), "sample rate"),
    (_set(GOOD, "<d", 24, 1e12), "sample rate"),
    (_set(GOOD, "<I", 32, 0), "sample count"),
    (_set(GOOD, "<I", 32, 2**31), "sample count"),
    (_set(GOOD, "<I", 32, 101), "truncated frame"),               # count disagrees with length
    (_set(GOOD, "<B", 36, 9), "units code"),
    (_set(GOOD, "<B", 37, 1), "reserved"),
    (_set(GOOD, "<d", 40, float("nan")), "scale"),
    (_set(GOOD, "<d", 40, float("inf")), "scale"),
    (_set(GOOD, "<d", 40, -1.0), "scale"),
])
def test_decoder_rejects_malformed_frames(bad, message):
    with pytest.raises(WireError, match=message):
        wire.decode(bad)


def test_decoder_rejects_nonfinite_float32_samples():
    p = bytearray(wire.encode(_block(n=10), dtype="float32"))
    struct.pack_into("<f", p, 48 + 4 * 3, float("nan"))
    with pytest.raises(WireError, match="NaN"):
        wire.decode(bytes(p))


def test_encoder_rejects_bad_input():
    with pytest.raises(WireError, match="NaN"):
        wire.encode_array(np.array([1.0, np.nan]), FS, 0, 0)
    with pytest.raises(WireError, match="dtype"):
        wire.encode_array(np.ones(4), FS, 0, 0, dtype="int8")
    with pytest.raises(WireError, match="sample rate"):
        wire.encode_array(np.ones(4), -1.0, 0, 0)
    with pytest.raises(WireError, match="sequence"):
        wire.encode_array(np.ones(4), FS, 0, -1)


def test_encode_raw_keeps_int16_and_float32_counts_as_they_are():
    # Counts already quantised (CAN) or rebuilt from a recording's waveform: the bytes after the header are
    # the counts' own, the dtype code follows the array, and every header field is checked.
    for counts in (np.array([-32768, -1, 0, 1, 32767], dtype=np.int16),
                   np.array([np.float32(1) / 3, -7.5e-30, 3.4e38], dtype=">f4")):
        p = wire.encode_raw(counts, 1000.0, 10**18, 2**64 - 1, 0.25, units="g")
        h = wire.decode_header(p)
        assert (h.n, h.seq, h.scale, h.units) == (counts.size, 2**64 - 1, 0.25, "g")
        assert p[wire.HEADER_SIZE:] == counts.astype(counts.dtype.newbyteorder("<")).tobytes()
        assert h.dtype_code == (wire.DTYPE_INT16 if counts.dtype.kind == "i" else wire.DTYPE_FLOAT32)
    for bad in (dict(raw=np.zeros(3)), dict(raw=np.zeros((2, 2), dtype=np.int16)), dict(units="psi"),
                dict(scale=0.0), dict(seq=2**64), dict(fs=-1.0)):
        args = {**dict(raw=np.zeros(3, dtype=np.int16), fs=1000.0, t0_ns=0, seq=0, scale=1.0, units="m/s^2"), **bad}
        with pytest.raises(WireError):
            wire.encode_raw(**args)


def test_wire_error_is_an_input_error():
    from simulator.errors import InputError

    assert issubclass(WireError, InputError)  # the CLI prints one line, the daemon counts and drops


# ------------------------------------------------------------------------------------------- CAN-FD

def test_can_frames_are_64_bytes_with_30_samples_and_reassemble_exactly():
    p = wire.encode(_block(n=1000))
    frames = wire.block_to_can(p, 0x100, first_frame_seq=5)
    assert len(frames) == 1 + 34  # ceil(1000/30) data frames after one info frame
    assert all(len(f.data) == 64 for f in frames)
    assert frames[0].arbitration_id == 0x500 and {f.arbitration_id for f in frames[1:]} == {0x100}
    assert [struct.unpack_from("<I", f.data)[0] for f in frames[1:]] == list(range(5, 5 + 34))
    r = wire.CanReassembler([0x100])
    results = [r.feed(f.arbitration_id, f.data) for f in frames]
    assert results[:-1] == [None] * 34
    assert results[-1] == (0x100, p)
    assert r.stats.blocks == 1 and r.stats.frame_gaps == 0


def test_can_reassembler_drops_a_block_with_a_lost_frame_and_resumes():
    r = wire.CanReassembler([0x100, 0x101])
    blocks = [wire.encode(_block(n=90, seq=s, seed=s)) for s in range(3)]
    seq = 0
    out = []
    for i, p in enumerate(blocks):
        frames = wire.block_to_can(p, 0x100, seq)
        seq += len(frames) - 1
        if i == 1:
            del frames[2]  # lose one data frame of block 1
        out += [x for f in frames if (x := r.feed(f.arbitration_id, f.data)) is not None]
    assert out == [(0x100, blocks[0]), (0x100, blocks[2])]
    assert r.stats.frame_gaps == 1 and r.stats.blocks_dropped == 1


def test_can_reassembler_counts_malformed_frames():
    r = wire.CanReassembler([0x100])
    assert r.feed(0x100, b"\0" * 8) is None          # classic-CAN length
    assert r.feed(0x200, b"\0" * 64) is None         # unknown id
    assert r.feed(0x500, b"\0" * 64) is None         # info frame with version 0, fs 0
    assert r.stats.malformed == 3
    assert r.feed(0x100, b"\0" * 64) is None         # data without a block in progress
    assert r.stats.orphan_frames == 1


def test_can_rejects_float32_and_bad_ids():
    with pytest.raises(WireError, match="int16"):
        wire.block_to_can(wire.encode(_block(n=30), dtype="float32"), 0x100, 0)
    with pytest.raises(WireError, match="11-bit"):
        wire.block_to_can(wire.encode(_block(n=30)), 0x400, 0)  # data ids are the lower half


def test_dbc_describes_the_frames():
    """cantools decodes our frames with the shipped DBC to the same fields the reassembler uses."""
    cantools = pytest.importorskip("cantools")
    db = cantools.database.load_file(str(Path(wire.__file__).parent / "can" / "bearing_monitor.dbc"))
    b = _block(n=45, seq=9)
    p = wire.encode(b)
    h = wire.decode_header(p)
    frames = wire.block_to_can(p, 0x101, first_frame_seq=77)
    info_msg = db.get_message_by_frame_id(0x501)
    data_msg = db.get_message_by_frame_id(0x101)
    assert info_msg.is_fd and data_msg.is_fd and info_msg.length == data_msg.length == 64
    info = info_msg.decode(frames[0].data)
    assert (info["block_seq"], info["first_frame_seq"], info["t0_ns"], info["n_samples"]) == (9, 77, b.t0_ns, 45)
    assert info["fs"] == FS and info["scale"] == h.scale and info["version"] == 1
    counts = []
    for f in frames[1:]:
        d = data_msg.decode(f.data)
        counts += [d[f"s{k:02d}"] for k in range(30)]
    assert data_msg.decode(frames[2].data)["frame_seq"] == 78
    np.testing.assert_array_equal(np.array(counts[:45]), wire.raw_samples(p))
    assert data_msg.encode(data_msg.decode(frames[1].data)) == frames[1].data
