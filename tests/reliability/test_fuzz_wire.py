"""Fuzzing (hypothesis) of the wire decoder and the CAN-FD reassembler: no input crashes or hangs them;
bad input is rejected with `WireError` (decoder) or counted and dropped (reassembler)."""
import struct

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from monitor.dsp.block import Block
from monitor.wire import (CAN_FRAME_BYTES, HEADER_SIZE, CanReassembler, WireError, block_to_can, decode, encode,
                          info_id)

FUZZ = settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def valid_payload(n=64, dtype="int16"):
    x = np.sin(np.arange(n) * 0.3)
    return encode(Block(x, 25_600.0, 1_765_000_000_000_000_000, "a.b", "m/s^2", 7), dtype=dtype)


@FUZZ
@given(st.binary(max_size=4 * HEADER_SIZE))
def test_decoder_on_arbitrary_bytes(data):
    try:
        decode(data)
    except WireError:
        pass


@FUZZ
@given(st.data())
def test_decoder_on_mutated_valid_frames(data):
    payload = bytearray(valid_payload(dtype=data.draw(st.sampled_from(["int16", "float32"]))))
    for _ in range(data.draw(st.integers(1, 8))):
        i = data.draw(st.integers(0, len(payload) - 1))
        payload[i] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(0, len(payload) + 8))
    payload = payload[:cut] + bytes(max(0, cut - len(payload)))
    try:
        block = decode(bytes(payload))
    except WireError:
        return
    # Whatever decodes is a valid block: finite samples, positive fs, the announced length.
    assert np.all(np.isfinite(block.samples)) and block.fs > 0 and block.n > 0


@FUZZ
@given(st.lists(st.tuples(st.integers(0, 0x7FF), st.binary(min_size=0, max_size=CAN_FRAME_BYTES + 4)), max_size=60))
def test_reassembler_never_raises_on_garbage(frames):
    r = CanReassembler([0x100, 0x101])
    for arb_id, data in frames:
        r.feed(arb_id, data)
    s = r.stats
    assert s.frames == len(frames)
    assert s.blocks + s.malformed + s.orphan_frames <= s.frames + s.blocks


@FUZZ
@given(st.data())
def test_reassembler_with_loss_duplication_and_reordering(data):
    """Real frames of three blocks, then frames dropped, duplicated or swapped: every block that comes out
    is bit-identical to one that went in, and nothing raises."""
    payloads = [valid_payload(n=90)]
    payloads += [encode(Block(np.cos(np.arange(90) * 0.1 * (k + 2)), 25_600.0, 1_765_000_000_000_000_000 + k, "a", "m/s^2", k + 8))
                 for k in range(2)]
    frames, seq = [], 0
    for p in payloads:
        fr = block_to_can(p, 0x100, seq)
        seq += sum(1 for f in fr if f.arbitration_id == 0x100)
        frames += fr
    ops = data.draw(st.lists(st.tuples(st.sampled_from(["drop", "dup", "swap"]), st.integers(0, len(frames) - 1)), max_size=6))
    for op, i in ops:
        if i >= len(frames):
            continue
        if op == "drop":
            frames.pop(i)
        elif op == "dup":
            frames.insert(i, frames[i])
        elif i + 1 < len(frames):
            frames[i], frames[i + 1] = frames[i + 1], frames[i]
    r = CanReassembler([0x100])
    out = [res for f in frames if (res := r.feed(f.arbitration_id, f.data)) is not None]
    for data_id, payload in out:
        assert data_id == 0x100 and payload in payloads
    if not ops:
        assert [p for _, p in out] == payloads


def test_info_frame_for_an_absurd_block_is_counted_not_allocated():
    r = CanReassembler([0x100])
    bad = struct.pack("<IIqddIBB", 0, 0, 0, 25_600.0, 1e-3, 1 << 30, 1, 0).ljust(CAN_FRAME_BYTES, b"\0")
    assert r.feed(info_id(0x100), bad) is None
    assert r.stats.malformed == 1
