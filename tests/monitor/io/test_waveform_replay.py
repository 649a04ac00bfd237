"""The waveform as the recording's only copy of a block (issue 18, docs/streaming.md "One copy"): the wire
payload that went in comes back byte for byte from the recording (`RecordingReader`, the MCAP replay, the
salvage of a killed recorder's ``.part``), for int16 and float32 blocks at several scales and units; the
int16 counts are exact from float32 samples (every int16 value, awkward scales); recordings of the older
layout (raw channel + waveform) and of the raw-only one (``waveforms=False``) read as before."""
from __future__ import annotations

import numpy as np
import pytest

from monitor import keys, wire
from monitor.io import foxglove as fx
from monitor.io.recording import KIND_PROTOBUF, KIND_RAW, Recorder, RecordingError, RecordingReader, salvage_directory

KEY = keys.raw_key("s", "m", "b", "x")
WAVE = keys.waveform_key(KEY)
#: awkward int16 scales: tiny, a decimal, a repeating binary fraction, a sensor's full scale; 1; the range's ends
SCALES = [1e-7, 3.3e-3, 1 / 3, 9.81 / 32768, 1.0, 1000.0 / 32767, *fx.INT16_EXACT_SCALES]
ALL_INT16 = np.arange(-32768, 32768).astype(np.int16)


@pytest.mark.parametrize("scale", SCALES)
def test_every_int16_count_comes_back_exactly_from_its_float32_sample(scale):
    samples = (ALL_INT16 * scale).astype(np.float32)  # what the waveform holds: float32(raw * scale)
    np.testing.assert_array_equal(np.rint(samples.astype(np.float64) / scale).astype(np.int16), ALL_INT16)
    p = wire.encode_raw(ALL_INT16, 51_200.0, 1_700_000_000_123_456_789, 2**64 - 1, scale, units="g")
    msg = fx.waveform_message(p)
    assert fx.wire_payload(msg) == p
    assert len(msg) < 2 * len(p)  # the samples only: no wire bytes beside them


def payloads(dtype: str, scale: float | None, units: str, count: int = 6, seq0: int = 0) -> list[bytes]:
    rng = np.random.default_rng(len(dtype) + count)
    fs = 25_600.0 if units == "g" else 51_200.0 / 3  # an fs that is not a round number either
    return [wire.encode_array(rng.normal(scale=3.0, size=1000 + s), fs, 10**18 + s * 10**8 + 7, seq0 + s,
                              dtype=dtype, scale=scale, units=units) for s in range(count)]


CASES = [("int16", None, "m/s^2"), ("int16", 3.3e-3, "g"), ("int16", 1 / 3, "m/s^2"),
         ("float32", None, "g"), ("float32", 9.81, "m/s^2"), ("float32", 1 / 3, "g")]


@pytest.mark.parametrize("dtype, scale, units", CASES)
def test_recorded_blocks_replay_bit_identical(tmp_path, dtype, scale, units):
    from mcap.reader import make_reader

    from monitor.transports import make_transport

    sent = payloads(dtype, scale, units)
    with Recorder(tmp_path) as rec:
        for p in sent:
            rec.write_raw(KEY, p)
    (path,) = tmp_path.glob("*.mcap")
    with open(path, "rb") as f:  # one copy: the waveform channel, no raw channel in the file
        summary = make_reader(f).get_summary()
    assert [c.topic for c in summary.channels.values()] == [WAVE]
    assert [m.data for m in RecordingReader(path).iter_messages(kinds=[KIND_RAW])] == sent
    assert [m.topic for m in RecordingReader(path).iter_messages(KEY, kinds=[KIND_RAW])] == [KEY] * len(sent)
    both = [(m.kind, m.rebuilt) for m in RecordingReader(path).iter_messages()]  # each waveform as block and as itself
    assert both == [(KIND_RAW, True), (KIND_PROTOBUF, False)] * len(sent)
    with make_transport("mcap", path=str(path)) as tx:  # the replay transport: the very payloads
        tx.subscribe(keys.ALL_RAW)
        assert [(m.key, m.payload) for m in tx] == [(KEY, p) for p in sent]
    # only a float32 block with a scale other than 1 carries the wire's samples beside its own
    m = fx.message_class(fx.WAVEFORM_NAME).FromString(next(RecordingReader(path).iter_messages(WAVE)).data)
    assert len(m.wire_samples) == (4 * m.n if dtype == "float32" and scale not in (None, 1.0) else 0)


def test_an_int16_scale_outside_the_exact_range_carries_the_wire_samples():
    x = np.array([1, -1, 32767, -32768, 0], dtype=np.int16)
    for scale in (1e-300, 2.0**-130):  # counts times scale below float32's normal range
        p = wire.encode_raw(x, 1000.0, 10**18, 3, scale)
        m = fx.message_class(fx.WAVEFORM_NAME).FromString(fx.waveform_message(p))
        assert m.wire_samples == p[wire.HEADER_SIZE:] and fx.wire_payload(fx.waveform_message(p)) == p


def test_a_waveform_that_makes_no_valid_payload_is_refused(tmp_path):
    p = payloads("int16", None, "m/s^2", 1)[0]
    msg = fx.waveform_message(p)
    with pytest.raises(wire.WireError):
        fx.wire_payload(msg[:-3])  # the samples cut short
    with pytest.raises(wire.WireError):
        fx.wire_payload(msg + fx._uint(9, 5))  # a count that is not the samples'
    with Recorder(tmp_path) as rec:
        rec.write_protobuf(WAVE, fx.waveform_schema(), msg + fx._uint(9, 5), 10**18)
    with pytest.raises(RecordingError, match="waveform"):
        list(RecordingReader(tmp_path).iter_messages(kinds=[KIND_RAW]))


def old_waveform(payload: bytes) -> bytes:
    """The waveform message as written before the single copy: fields 1-6, scale 0 for float32 blocks."""
    m = fx.message_class(fx.WAVEFORM_NAME).FromString(fx.waveform_message(payload))
    for name in ("wire_version", "dtype", "n", "wire_samples"):
        m.ClearField(name)
    if wire.decode_header(payload).dtype_code == wire.DTYPE_FLOAT32:
        m.scale = 0.0
    return m.SerializeToString()


def test_a_recording_of_the_older_layout_reads_its_raw_channel(tmp_path):
    sent = payloads("int16", None, "m/s^2") + payloads("float32", 1 / 3, "m/s^2", 2, seq0=6)
    with Recorder(tmp_path, waveforms=False) as rec:  # what write_raw wrote before: raw, then its waveform
        for p in sent:
            rec.write_raw(KEY, p)
            rec.write_protobuf(WAVE, fx.waveform_schema(), old_waveform(p), wire.decode_header(p).t0_ns)
    reader = RecordingReader(tmp_path)
    assert reader.topics() == {KEY: KIND_RAW, WAVE: KIND_PROTOBUF}
    assert [m.data for m in reader.iter_messages(kinds=[KIND_RAW])] == sent  # each block once
    assert len(list(reader.iter_messages(WAVE, kinds=[KIND_PROTOBUF]))) == len(sent)
    with pytest.raises(fx.NotAWirePayload):
        fx.wire_payload(old_waveform(sent[0]))


def test_a_recording_with_both_copies_prefers_the_raw_channel(tmp_path):
    raw, waves = payloads("int16", 1e-3, "g"), payloads("int16", 2e-3, "g", seq0=100)
    with Recorder(tmp_path, waveforms=False) as rec:
        for p, w in zip(raw, waves):
            rec.write_raw(KEY, p)
            rec.write_protobuf(WAVE, fx.waveform_schema(), fx.waveform_message(w), wire.decode_header(w).t0_ns)
    assert [m.data for m in RecordingReader(tmp_path).iter_messages(kinds=[KIND_RAW])] == raw


def test_the_raw_only_layout_and_other_key_schemes_keep_the_raw_channel(tmp_path):
    sent = payloads("float32", 1 / 3, "g")
    with Recorder(tmp_path / "off", waveforms=False) as rec:
        for p in sent:
            rec.write_raw(KEY, p)
    assert RecordingReader(tmp_path / "off").topics() == {KEY: KIND_RAW}
    assert [m.data for m in RecordingReader(tmp_path / "off").iter_messages()] == sent
    # a key outside the plant/.../accel/<axis> scheme has no waveform key: its blocks stay on their channel
    foreign = "lab/rig7/ch0"
    with Recorder(tmp_path / "foreign") as rec:
        for p in sent:
            rec.write_raw(foreign, p)
    assert RecordingReader(tmp_path / "foreign").topics() == {foreign: KIND_RAW}
    assert [m.data for m in RecordingReader(tmp_path / "foreign").iter_messages()] == sent


def test_a_killed_recorders_part_is_salvaged_and_replays_bit_identical(tmp_path):
    sent = payloads("int16", None, "m/s^2", 40) + payloads("float32", 9.81, "g", 10, seq0=40)
    rec = Recorder(tmp_path, chunk_size=16 << 10)  # several chunks, the last one unfinished
    for p in sent:
        rec.write_raw(KEY, p)
    rec.flush()
    rec.write_raw(KEY, payloads("int16", None, "m/s^2", 1, seq0=99)[0])  # in memory only: lost
    part = rec.current_path
    rec._segment.file.flush()
    data = part.read_bytes()
    rec._segment.file.close()  # killed: never finished
    rec._closed = True
    rec._stop.set()
    part.write_bytes(data[: len(data) - 7])  # and cut inside its last record
    (res,) = salvage_directory(tmp_path)
    got = [m.data for m in RecordingReader(res.output).iter_messages(kinds=[KIND_RAW])]
    assert 0 < len(got) <= len(sent) and got == sent[: len(got)]
    assert len(got) >= 40  # whole chunks before the cut are kept
