"""monitor.io.foxglove: the hand-encoded protobuf messages decode with the protobuf library to what went in,
the recorder writes each raw block as its waveform (and on the raw channel only without waveforms or under
another key scheme), the spectrum keeps its lines when decimated. (The bit-identical round trip of the
payload: test_waveform_replay.py.) (@mcap/core and protobufjs decode the same messages in tests/monitor/gateway/test_foxglove.py.)"""
from __future__ import annotations

import numpy as np
import pytest

from monitor import keys, wire
from monitor.io import foxglove as fx
from monitor.io.recording import KIND_PROTOBUF, KIND_RAW, Recorder, RecordingReader

KEY = keys.raw_key("s", "m", "b", "x")


@pytest.mark.parametrize("dtype", ["int16", "float32"])
def test_waveform_decodes_to_the_blocks_samples_and_header(dtype):
    x = np.random.default_rng(1).normal(scale=2.0, size=5120)
    p = wire.encode_array(x, 51_200.0, 1_700_000_000_123_456_789, 41, dtype=dtype, units="g")
    m = fx.message_class(fx.WAVEFORM_NAME).FromString(fx.waveform_message(p))
    b = wire.decode(p)
    assert m.timestamp.ToNanoseconds() == b.t0_ns and (m.fs_hz, m.seq, m.units) == (51_200.0, 41, "g")
    np.testing.assert_array_equal(np.float32(m.samples), b.samples.astype(np.float32))
    if dtype == "int16":  # the int16 counts come back exactly from the float32 samples and the scale
        counts = np.frombuffer(p, dtype="<i2", offset=wire.HEADER_SIZE)
        np.testing.assert_array_equal(np.round(np.float64(m.samples) / m.scale).astype(np.int16), counts)
    assert (m.scale, m.wire_version, m.n) == (wire.decode_header(p).scale, 1, 5120)
    assert m.dtype == wire.DTYPE_CODES[dtype] and m.wire_samples == b""  # the samples give the wire's back


def test_recorder_writes_each_raw_block_once_as_its_waveform_at_its_time(tmp_path):
    from mcap.reader import make_reader

    x = np.random.default_rng(2).normal(size=256)
    with Recorder(tmp_path / "on") as rec:
        for s in range(3):
            rec.write_raw(KEY, wire.encode_array(x, 1000.0, 10**18 + s * 256 * 10**6, s))
        rec.write_raw("not/a/raw/key", wire.encode_array(x, 1000.0, 10**18, 0))  # recorded, not converted
    (path,) = (tmp_path / "on").glob("*.mcap")
    with open(path, "rb") as f:  # in the file: the waveform channel, and the raw channel of the other key only
        in_file = {c.topic for c in make_reader(f).get_summary().channels.values()}
    assert in_file == {keys.waveform_key(KEY), "not/a/raw/key"}
    reader = RecordingReader(tmp_path / "on")  # the reader shows the raw key, its blocks rebuilt
    assert reader.topics() == {KEY: KIND_RAW, keys.waveform_key(KEY): KIND_PROTOBUF, "not/a/raw/key": KIND_RAW}
    raw = [m.log_time_ns for m in reader.iter_messages(KEY, kinds=[KIND_RAW])]
    assert [m.log_time_ns for m in reader.iter_messages(keys.waveform_key(KEY))] == raw and len(raw) == 3
    assert (rec.stats.waveforms, rec.stats.raw_blocks) == (3, 4)
    with Recorder(tmp_path / "off", waveforms=False) as rec:
        rec.write_raw(KEY, wire.encode_array(x, 1000.0, 10**18, 0))
    assert set(RecordingReader(tmp_path / "off").topics()) == {KEY}


def test_spectrum_decimation_keeps_a_one_bin_line_and_marks_the_families():
    f = np.arange(0, 3000.0, 0.25)  # 12000 bins: decimated by 6 to 2000 points
    a = np.full(f.size, 1e-3)
    line = int(np.searchsorted(f, 250.25))  # BPFO: one bin, not on the decimated grid
    a[line] = 1.0
    data = fx.spectrum_message(f, a, window_start_ns=10**18, window_end_ns=10**18 + 10**9, units="m/s^2",
                               band_hz=(1000.0, 6000.0), resolution_hz=0.5, fault="outer_race", confidence=0.97,
                               frequencies={"shaft_hz": 25.0, "ftf": 10.0, "bpfo": 250.25, "bpfi": 400.0,
                                            "bsf": 120.0, "two_bsf": 240.0})
    m = fx.message_class(fx.SPECTRUM_NAME).FromString(data)
    assert len(m.frequency_hz) == 2000 <= fx.MAX_SPECTRUM_POINTS and m.bin_hz == 1.5
    assert max(m.amplitude) == 1.0  # the peak survives the decimation
    assert list(m.bpfo_lines_hz) == pytest.approx([250.25, 500.5, 750.75]) and m.bpfo_lines_amplitude[0] == 1.0
    assert m.timestamp.ToNanoseconds() == 10**18 + 10**9 and m.window_start.ToNanoseconds() == 10**18
    assert (m.fault, m.units, m.band_low_hz) == ("outer_race", "(m/s^2)^2", 1000.0)
