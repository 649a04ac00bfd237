"""Storage faults: the disk fills up while recording (injected ENOSPC, and a real 2 MB tmpfs where this
process may mount one), and truncated or corrupted MCAP files. The daemon keeps analysing and alerting,
reports the recording degraded, and resumes when space returns; a damaged file is salvaged or refused with
a one-line message, never a traceback or a hang."""
from __future__ import annotations

import errno
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from monitor import keys, wire
from monitor.gateway.daemon import Daemon
import monitor.io.recording as recording
from monitor.io.recording import RecordingReader
from monitor.transports import make_transport

from reliability_helpers import KEY, Events, gateway, noise_block, wait_for
from worker_analyses import rms_analyse  # RMS above 2 votes outer race: the loud blocks here are 5, the quiet 0.2

REPO = Path(__file__).resolve().parents[2]
BIN = [sys.executable, "-c", "import sys; from monitor.cli import main; sys.exit(main(sys.argv[1:]))"]


class Disk:
    """Wraps the recorder's segment files: writes fail with ENOSPC while ``full`` is set."""

    full = False
    refused = 0

    @classmethod
    def opener(cls, path, mode="r", *args, **kwargs):
        f = open(path, mode, *args, **kwargs)
        return _Flaky(f) if "w" in mode else f


class _Flaky:
    def __init__(self, f):
        self._f = f

    def write(self, data):
        if Disk.full:
            Disk.refused += 1
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return self._f.write(data)

    def flush(self):
        if Disk.full:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return self._f.flush()

    def __getattr__(self, name):
        return getattr(self._f, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._f.close()


def feed(tx, seqs, amplitude=0.2):
    for s in seqs:
        tx.send(KEY, noise_block(s, scale=amplitude))


def test_disk_full_while_recording_degrades_keeps_alerting_and_resumes(tmp_path, monkeypatch):
    monkeypatch.setattr(recording, "open", Disk.opener, raising=False)
    monkeypatch.setattr(Disk, "full", False)
    ev = Events()
    d = Daemon(gateway(tmp_path, "disk-full", recording=True), analyse=rms_analyse, on_event=ev).start()
    try:
        assert d.wait_ready()
        with make_transport("virtual", channel="disk-full") as tx:
            feed(tx, range(20))  # 1 s recorded normally
            assert wait_for(lambda: d.recorder.stats.raw_blocks == 20)
            flushed = d.recorder.stats.flushes
            assert wait_for(lambda: d.recorder.stats.flushes > flushed)  # all 20 on disk (0.2 s flushes)
            Disk.full = True
            feed(tx, range(20, 80), amplitude=5.0)  # 3 s of a loud (faulty) bearing while the disk is full
            assert wait_for(lambda: d.status()["recording"]["state"] == "degraded", 5)
            assert wait_for(lambda: d.status()["blocks_in"] == 80)
            d.drain(10)
            during = d.status()
            Disk.full = False  # space is back: the recorder retries every second by itself
            assert wait_for(lambda: d.status()["recording"]["state"] == "recording", 5)
            feed(tx, range(80, 120))  # 2 s more
            assert wait_for(lambda: d.status()["blocks_in"] == 120, 5)  # each one handed to the recorder
            d.drain(10)
            assert wait_for(lambda: d.status()["recording"]["salvaged"], 5)  # on the flusher, after resuming
            after = d.status()
    finally:
        d.stop()
    rec = during["recording"]
    assert during["state"] == "degraded" and rec["write_errors"] >= 1 and rec["dropped_messages"] > 0
    assert "ENOSPC" in rec["last_error"]
    # Analysis and alerting went on while nothing could be written.
    assert [(a["state"], a["fault"]) for a in ev.alerts()][:1] == [("alarm", "outer_race")]
    assert during["counters"]["windows_analysed"] >= 10 and during["counters"]["ingest_errors"] == 0
    assert after["state"] == "running" and after["recording"]["state"] == "recording"
    # What reached the disk before the failure was salvaged on resume, and recording went on after it.
    assert after["recording"]["salvaged"]
    files = sorted((tmp_path / "rec").glob("*.mcap"))
    assert len(files) >= 2 and not list((tmp_path / "rec").glob("*.part"))
    seqs = [wire.decode_header(m.data).seq for m in RecordingReader(tmp_path / "rec").iter_messages(KEY)]
    assert set(range(0, 20)) <= set(seqs)  # everything written before the disk filled (flushed) survived
    assert set(range(80, 120)) <= set(seqs)  # everything after the resume
    assert not set(range(20, 80)) & set(seqs)  # nothing while full: those were counted as dropped
    assert rec["dropped_messages"] >= 60


@pytest.fixture
def small_disk(tmp_path):
    """A real 2 MB tmpfs (needs root / CAP_SYS_ADMIN); skipped where it cannot be mounted."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    if shutil.which("mount") is None or os.geteuid() != 0:
        pytest.skip("mounting a tmpfs needs root")
    out = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mnt)], capture_output=True, text=True)
    if out.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {out.stderr.strip()}")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


def test_a_real_full_filesystem(small_disk, tmp_path):
    cfg = gateway(tmp_path, "tmpfs", recording=True)
    cfg = cfg.model_copy(update={"recording": cfg.recording.model_copy(update={"directory": str(small_disk / "rec")})})
    ev = Events()
    d = Daemon(cfg, analyse=rms_analyse, on_event=ev).start()
    filler = small_disk / "filler"
    try:
        assert d.wait_ready()
        with make_transport("virtual", channel="tmpfs") as tx:
            feed(tx, range(10))
            assert wait_for(lambda: d.recorder.stats.flushes >= 1)
            with open(filler, "wb") as f:  # take the rest of the 2 MB
                try:
                    while True:
                        f.write(b"\0" * 65536)
                        f.flush()
                except OSError as exc:
                    assert exc.errno == errno.ENOSPC
            # Noise does not compress: ~1 kB per 50 ms block reaches the disk at every 0.2 s flush.
            feed(tx, range(10, 70), amplitude=5.0)
            assert wait_for(lambda: d.status()["recording"]["state"] == "degraded", 5)
            d.drain(10)
            assert any(a["state"] == "alarm" for a in ev.alerts())  # alerts went on
            filler.unlink()
            assert wait_for(lambda: d.status()["recording"]["state"] == "recording", 5)
            feed(tx, range(70, 110))
            assert wait_for(lambda: d.status()["blocks_in"] == 110)
    finally:
        d.stop()
    assert d.recorder.stats.write_errors >= 1
    assert not list((small_disk / "rec").glob("*.part"))
    seqs = {wire.decode_header(m.data).seq for m in RecordingReader(small_disk / "rec").iter_messages(KEY)}
    assert set(range(10)) <= seqs and 109 in seqs


# ------------------------------------------------------------------ damaged files

@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A finished recording made by the daemon (with metadata, so replay needs no flags)."""
    tmp = tmp_path_factory.mktemp("damaged")
    d = Daemon(gateway(tmp, "damaged-src", recording=True), analyse=rms_analyse).start()
    assert d.wait_ready()
    with make_transport("virtual", channel="damaged-src") as tx:
        for k in range(4):  # four bursts, each flushed: several chunks, so damage in one leaves others
            flushes = d.recorder.stats.flushes
            feed(tx, range(15 * k, 15 * k + 15))
            assert wait_for(lambda: d.status()["blocks_in"] == 15 * k + 15 and d.recorder.stats.flushes > flushes)
    d.stop()
    (path,) = (tmp / "rec").glob("*.mcap")
    return path.read_bytes()


def replay(path: Path):
    # --workers 0: the analysis in the replay's thread (worker processes are tested in test_daemon.py); each
    # process would load the models again, ~5 s of the ~10 s a replay took here.
    return subprocess.run(BIN + ["replay", str(path), "--json", "--workers", "0"], capture_output=True, text=True,
                          cwd=REPO, timeout=60)


def _raw_blocks_in_chunks_ending_by(data: bytes, offset: int) -> int:
    """Raw blocks of ``KEY`` in the chunks of the finished recording ``data`` that end at or before
    ``offset``: what a file cut there still holds whole. Read with the mcap library's own readers (its
    chunk index, then each chunk's records), not with ours."""
    import io

    from mcap.exceptions import EndOfFile
    from mcap.reader import make_reader
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    summary = make_reader(io.BytesIO(data)).get_summary()
    # the block's one copy: its waveform (the default layout), or its raw channel (recording.foxglove = false)
    (raw_id,) = [c.id for c in summary.channels.values() if c.topic in (KEY, keys.waveform_key(KEY))]
    n = 0
    for chunk in summary.chunk_indexes:
        if chunk.chunk_start_offset + chunk.chunk_length <= offset:
            records = StreamReader(io.BytesIO(data[chunk.chunk_start_offset:][:chunk.chunk_length]), skip_magic=True)
            try:
                for r in records.records:
                    n += isinstance(r, Message) and r.channel_id == raw_id
            except EndOfFile:  # the chunk's records read, and no footer after them
                pass
    return n


@pytest.mark.parametrize("cut", [0.2, 0.5, 0.9, 0.999])
def test_truncated_recording_replays_what_is_left_or_is_refused_in_one_line(recorded, tmp_path, cut):
    """A file cut anywhere replays every block of the chunks written whole before the cut (and the windows
    they make), or that and one error line; never a traceback."""
    from reliability_helpers import BLOCK, FS, T0

    p = tmp_path / "cut.mcap"
    end = int(len(recorded) * cut)
    p.write_bytes(recorded[:end])
    out = replay(p)
    assert "Traceback" not in out.stderr
    assert out.returncode in (0, 2), out.stderr
    if out.returncode == 2:  # what came before the cut was replayed; one error line says where it stopped
        assert out.stderr.strip().splitlines()[-1].startswith("bearing-monitor replay: error: ")
    blocks = _raw_blocks_in_chunks_ending_by(recorded, end)
    assert f"replayed {blocks} blocks," in out.stderr
    # the recording's 0.5 s windows every 0.25 s (reliability_helpers.gateway) over those contiguous blocks
    length, hop = round(0.5 * FS), round(0.25 * FS)
    n_windows = (blocks * BLOCK - length) // hop + 1 if blocks * BLOCK >= length else 0
    starts = [json.loads(x)["window_start_ns"] for x in out.stdout.splitlines()]
    assert starts == [T0 + round(i * hop * 1e9 / FS) for i in range(n_windows)]
    if cut in (0.5, 0.9):  # cuts after some whole chunks and before others: a reader that drops all fails
        assert 0 < blocks < 60


def test_corrupted_recording_is_refused_in_one_line_or_salvaged(recorded, tmp_path):
    data = bytearray(recorded)
    mid = len(data) // 2
    data[mid: mid + 64] = bytes(64)  # a hole in the middle of a compressed chunk
    p = tmp_path / "corrupt.mcap"
    p.write_bytes(bytes(data))
    out = replay(p)
    assert "Traceback" not in out.stderr and out.returncode in (0, 2), out.stderr
    assert out.returncode == 2  # the chunk's CRC does not match: refused, not replayed as if intact
    last = out.stderr.strip().splitlines()[-1]
    assert last.startswith("bearing-monitor replay: error: ") and "corrupt.mcap" in last
    # Salvage copies every record up to the damage into a finished file that reads cleanly.
    res = recording.salvage(p, tmp_path / "saved.mcap")
    assert res.error and 0 < res.messages
    assert sum(not m.rebuilt for m in RecordingReader(res.output).iter_messages()) == res.messages
