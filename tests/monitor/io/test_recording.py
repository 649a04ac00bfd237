"""MCAP recording: self-describing segments, rotation, retention, salvage after SIGKILL, the readers."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pydantic import BaseModel

from monitor import wire
from monitor.io.recording import (
    KIND_RAW,
    RAW_MESSAGE_ENCODING,
    Recorder,
    RecordingReader,
    load_signal,
    salvage_directory,
)
from testkit import wait_for

KEY = "plant/site1/pump3/de/accel/x"
FS = 25_600.0
N = 1024
T0 = 1_700_000_000_000_000_000
META = {"bearings": [{"id": "de", "machine": "pump3", "geometry": "6205", "axes": ["x"]}]}


def block(seq: int) -> bytes:
    x = np.random.default_rng(seq).normal(size=N)
    return wire.encode_array(x, FS, T0 + round(seq * N * 1e9 / FS), seq)


class Alert(BaseModel):
    bearing: str
    state: str


def test_recording_is_standard_mcap_with_schemas_metadata_and_the_wire_bytes(tmp_path):
    """Without the Foxglove waveforms (``recording.foxglove = false``) the blocks are on their raw channel,
    the wire bytes as they are (the default layout, the waveform as the only copy: test_waveform_replay.py)."""
    from mcap.reader import make_reader

    with Recorder(tmp_path, metadata=META, waveforms=False) as rec:
        for s in range(5):
            rec.write_raw(KEY, block(s))
        rec.write_json("plant/site1/pump3/de/alert", Alert(bearing="de", state="alarm"), log_time_ns=T0)
    (path,) = tmp_path.glob("*.mcap")
    with open(path, "rb") as f:  # the stock seeking reader: the file is finished (summary + footer)
        reader = make_reader(f)
        summary = reader.get_summary()
        topics = {c.topic: c for c in summary.channels.values()}
        assert topics[KEY].message_encoding == RAW_MESSAGE_ENCODING
        assert summary.schemas[topics[KEY].schema_id].name == "bearing_monitor.RawBlock" and len(topics) == 2
        alert_schema = summary.schemas[topics["plant/site1/pump3/de/alert"].schema_id]
        assert alert_schema.encoding == "jsonschema" and b'"state"' in alert_schema.data
        msgs = list(reader.iter_messages(topics=[KEY]))
        assert [m.data for _, _, m in msgs] == [block(s) for s in range(5)]
        assert [m.log_time for _, _, m in msgs] == [wire.decode_header(block(s)).t0_ns for s in range(5)]
    r = RecordingReader(path)
    assert r.metadata()["bearings"] == META["bearings"]
    got = list(r.iter_messages(kinds=["json"]))
    assert json.loads(got[0].data) == {"bearing": "de", "state": "alarm"}


def test_rejects_a_malformed_block(tmp_path):
    with Recorder(tmp_path) as rec:
        with pytest.raises(wire.WireError):
            rec.write_raw(KEY, block(0)[:-1])


def test_segments_rotate_by_size_and_retention_keeps_the_total_bounded(tmp_path):
    # 2 KiB blocks, zstd on gaussian int16 ~1.4x: a 20 KiB segment holds ~a dozen; flush every write so the
    # file size (what rotation checks) tracks what was written.
    with Recorder(tmp_path, segment_max_bytes=20_000, retention_max_bytes=60_000, chunk_size=4096) as rec:
        for s in range(120):
            rec.write_raw(KEY, block(s))
            rec.flush()
    files = sorted(tmp_path.glob("*.mcap"))
    assert rec.stats.segments >= 8 and rec.stats.deleted_segments >= 1
    assert sum(p.stat().st_size for p in files) <= 60_000
    seqs = [wire.decode_header(m.data).seq for m in RecordingReader(tmp_path).iter_messages(kinds=[KIND_RAW])]
    assert seqs == list(range(seqs[0], 120))  # the newest blocks survive, contiguous, in order
    for p in files:  # every segment is self-describing
        assert RecordingReader(p).metadata()["format_version"] == 1


def test_segments_rotate_by_age(tmp_path):
    with Recorder(tmp_path, segment_max_age_s=0.2) as rec:
        rec.write_raw(KEY, block(0))
        # the flusher thread (every 0.25 s) rotates the segment once it is 0.2 s old: the second one opens
        assert wait_for(lambda: rec.stats.segments == 2, 30)
        rec.write_raw(KEY, block(1))
    files = sorted(tmp_path.glob("*.mcap"))
    per_file = [[wire.decode_header(m.data).seq for m in RecordingReader(p).iter_messages(kinds=[KIND_RAW])] for p in files]
    assert [s for f in per_file for s in f] == [0, 1] and [0] in per_file and [1] in per_file


RECORDER_SCRIPT = r"""
import sys, time, numpy as np
sys.path.insert(0, sys.argv[2])
from monitor import wire
from monitor.io.recording import Recorder
rec = Recorder(sys.argv[1], metadata={"who": "killed"}, flush_interval_s=1.0)
fs, n, t0 = 25600.0, 1024, 1_700_000_000_000_000_000
seq = 0
while True:
    x = np.random.default_rng(seq).normal(size=n)
    rec.write_raw("plant/site1/pump3/de/accel/x", wire.encode_array(x, fs, t0 + round(seq * n * 1e9 / fs), seq))
    print(seq, flush=True)
    seq += 1
    time.sleep(n / fs)  # a block's time between writes: never faster than real time, even after a stall
"""


def test_sigkill_mid_recording_is_salvaged_losing_at_most_one_flush_interval(tmp_path):
    repo = str(Path(__file__).resolve().parents[3])
    proc = subprocess.Popen([sys.executable, "-c", RECORDER_SCRIPT, str(tmp_path), repo],
                            stdout=subprocess.PIPE, text=True)
    said = -1
    while said < 65:  # 2.6 s of signal written (1024 samples at 25.6 kHz a block): between flushes
        said = int(proc.stdout.readline())
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    rest = proc.stdout.read().split()  # lines it printed that were still in the pipe
    written = int(rest[-1]) if rest else said  # the last block it said it wrote
    parts = list(tmp_path.glob("*.mcap.part"))
    assert len(parts) == 1
    results = salvage_directory(tmp_path)
    assert not list(tmp_path.glob("*.part"))
    seqs = [wire.decode_header(m.data).seq for m in RecordingReader(results[0].output).iter_messages(kinds=[KIND_RAW])]
    assert seqs == list(range(len(seqs)))  # nothing before the cut is lost or reordered
    lost_s = (written + 1 - len(seqs)) * 1024 / 25600  # in signal time: blocks said written, not recorded
    # The recorder flushes at the first write at least 1 s after its last flush: unflushed are the blocks
    # written less than 1 s after it, at most 1 s / 40 ms of them at the pace above, plus one for rounding;
    # and one block may be written (and flushed) but killed before its line is printed.
    print(f"lost {lost_s:.3f} s of {(written + 1) * 1024 / 25600:.2f} s, salvage stopped at: {results[0].error}")
    assert -1024 / 25600 <= lost_s <= 1.0 + 1024 / 25600
    assert RecordingReader(results[0].output).metadata()["who"] == "killed"


def test_recorder_salvages_on_start(tmp_path):
    rec = Recorder(tmp_path)
    for s in range(3):
        rec.write_raw(KEY, block(s))
    rec.flush()
    rec._segment.file.close()  # simulate a crash: never finished, .part left behind
    rec._closed = True
    rec2 = Recorder(tmp_path)
    rec2.close()
    assert len(rec2.stats.salvaged) == 1
    salvaged = Path(rec2.stats.salvaged[0])
    assert [m.data for m in RecordingReader(salvaged).iter_messages(kinds=[KIND_RAW])] == [block(s) for s in range(3)]


def test_reader_reads_an_unfinished_file(tmp_path):
    rec = Recorder(tmp_path)
    for s in range(4):
        rec.write_raw(KEY, block(s))
    rec.flush()
    got = [m.data for m in RecordingReader(rec.current_path).iter_messages(kinds=[KIND_RAW])]
    rec.close()
    assert got == [block(s) for s in range(4)]


def test_load_signal_concatenates_a_channel(tmp_path):
    with Recorder(tmp_path, metadata=META) as rec:
        for s in range(4):
            rec.write_raw(KEY, block(s))
    b, info = load_signal(tmp_path, channel="pump3.de.accel_x")
    expect = np.concatenate([wire.decode(block(s)).samples for s in range(4)])
    np.testing.assert_array_equal(b.samples, expect)
    assert (b.fs, b.t0_ns, b.channel) == (FS, T0, "pump3.de.accel_x")
    assert info["metadata"]["bearings"][0]["geometry"] == "6205" and info["blocks"] == 4
    with pytest.raises(Exception, match="no channel"):
        load_signal(tmp_path, channel="nope")


def test_mcap_file_reader_for_diagnose(tmp_path):
    """`read_recording` (the `diagnose` readers) reads our recordings: channel by dotted id or index,
    fs from the blocks, bearing and fixed speed from the metadata record."""
    from monitor.gateway.config import load_config
    from monitor.io.readers import read_recording

    cfg = load_config(data={"gateway": {"site": "site1"}, "transport": {"kind": "virtual"},
                            "bearings": [{"id": "de", "machine": "pump3", "geometry": "6205", "axes": ["x", "y"],
                                          "speed": {"source": "fixed", "rpm": 1797}}]}, environ={})
    with Recorder(tmp_path, metadata=cfg.recording_metadata()) as rec:
        for s in range(3):
            rec.write_raw(KEY, block(s))
            rec.write_raw("plant/site1/pump3/de/accel/y", block(100 + s))
    (path,) = tmp_path.glob("*.mcap")
    r = read_recording(path)
    assert r.channels == ("pump3.de.accel_x", "pump3.de.accel_y") and r.channel == "pump3.de.accel_x"
    assert (r.fs, r.rpm, r.metadata["bearing"], r.samples.size) == (FS, 1797.0, "6205", 3 * N)
    y = read_recording(path, channel="1")
    np.testing.assert_array_equal(y.samples, np.concatenate([wire.decode(block(100 + s)).samples for s in range(3)]))
    with pytest.raises(Exception, match="no channel 'pump3.de.accel_z'"):
        read_recording(path, channel="pump3.de.accel_z")
