"""MCAP recording, reading and salvage (DESIGN.md: one channel per key, ``log_time`` = block t0 in ns).

`Recorder` writes raw blocks as their Foxglove waveform in protobuf (`monitor.io.foxglove`: what
Foxglove's Plot panel draws, and the only copy of the block: `RecordingReader` rebuilds the very wire
bytes from it), or without ``waveforms`` on the raw channel (the wire bytes, with a registered schema
describing the format); diagnoses, alerts and features as JSON channels (``jsonschema`` schemas from the
pydantic models, which Foxglove/Lichtblick can decode and plot), each window's envelope spectrum in
protobuf, and a metadata record ``bearing-monitor`` with the bearing and
sensor configuration at the start of every segment, so each segment is self-describing. Chunks are lz4
(or zstd) compressed and flushed at least every ``flush_interval_s`` (1 s), by the writing thread or by a small
background flusher when writes pause; segments rotate by size and age; the oldest finished segments are
deleted to keep the total under ``retention_max_bytes``.

A segment being written is named ``*.mcap.part``; `Recorder.close` finishes it (summary, footer) and renames
it to ``*.mcap``. A ``.part`` left by a SIGKILL is salvaged by `salvage` (the recorder runs it on start):
FIELD_NOTES -- the default reader raises on a cut file, and a non-seeking reader in log-time order returns
nothing; a plain record stream yields everything up to the unfinished chunk, which is copied into a new,
properly finished file. At most the last flush interval is lost.

`RecordingReader` reads a finished, cut, or salvaged file (or a directory of segments) for replay and for
`load_signal` (the ``.mcap`` reader of ``bearing-monitor diagnose``); its raw blocks are the wire payloads
whichever way they were recorded (docs/streaming.md, "One copy").
"""
from __future__ import annotations

import errno
import json
import logging
import os
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator

import numpy as np

from monitor import wire
from monitor.dsp.block import Block
from monitor.keys import key_matches, raw_key_of_waveform
from simulator.errors import InputError

RAW_SCHEMA_NAME = "bearing_monitor.RawBlock"
RAW_SCHEMA_ENCODING = "bearing-monitor/wire-spec"  # the schema data is the format's text description
RAW_MESSAGE_ENCODING = "bearing-monitor/raw-block"
JSON_ENCODING = "json"
METADATA_NAME = "bearing-monitor"
PROFILE = "bearing-monitor"
PART_SUFFIX = ".part"

KIND_RAW, KIND_JSON, KIND_PROTOBUF = "raw", "json", "protobuf"
_ENCODING_OF_KIND = {KIND_RAW: RAW_MESSAGE_ENCODING, KIND_JSON: JSON_ENCODING, KIND_PROTOBUF: "protobuf"}
_KIND_OF_ENCODING = {enc: kind for kind, enc in _ENCODING_OF_KIND.items()}
log = logging.getLogger("bearing_monitor.recording")


class RecordingError(InputError):
    """A recording that cannot be read or written as asked."""


def _raw_schema_text() -> bytes:
    return (f"bearing-monitor raw block, wire format version {wire.FORMAT_VERSION} "
            f"(monitor/wire.py):\n{wire.__doc__.split('CAN-FD framing')[0].strip()}\n").encode()


@dataclass
class RecorderStats:
    messages: int = 0
    raw_blocks: int = 0           # blocks recorded, on their raw channel or as their waveform
    waveforms: int = 0            # of them as a Foxglove waveform (monitor.io.foxglove), the only copy
    bytes_in: int = 0
    flushes: int = 0
    segments: int = 0
    deleted_segments: int = 0
    salvaged: list[str] = field(default_factory=list)
    state: str = "recording"      # "degraded" while writes fail (disk full, I/O error): messages are dropped
    write_errors: int = 0
    dropped_messages: int = 0     # messages lost to write failures (unflushed when it failed, or refused after)
    last_error: str = ""

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


class _Segment:
    """One open MCAP file: writer, its schema/channel ids, open time."""

    def __init__(self, path: Path, chunk_size: int, compression: str) -> None:
        from mcap.writer import CompressionType, Writer

        self.path = path
        self.file = open(path, "wb")
        comp = {"zstd": CompressionType.ZSTD, "none": CompressionType.NONE, "lz4": CompressionType.LZ4}[compression]
        self.writer = Writer(self.file, chunk_size=chunk_size, compression=comp)
        self.writer.start(profile=PROFILE, library="bearing-monitor")
        self.schemas: dict[str, int] = {}
        self.channels: dict[str, int] = {}
        self.opened = time.monotonic()
        self.messages = 0

    def size(self) -> int:
        return self.file.tell()


class Recorder:
    """Record keyed payloads into rotating, crash-safe MCAP segments.

    Parameters
    ----------
    directory : path
        Where segments go (created if missing).
    metadata : dict, optional
        The bearing/sensor configuration; written as the ``bearing-monitor`` metadata record of every
        segment (values that are not strings are stored as JSON).
    prefix : str
        Segment file names are ``<prefix>-<UTC time>-<index>.mcap``.
    segment_max_bytes, segment_max_age_s : int, float
        Rotate to a new segment when the current one reaches either.
    retention_max_bytes : int or None
        Delete the oldest finished segments (with this prefix) while the directory's total exceeds it.
    flush_interval_s : float
        Longest time a written message may sit in memory; bounds what a SIGKILL loses.
    compression : {"lz4", "zstd", "none"}
        Of the chunks. lz4 by default: sensor samples are mostly noise to a compressor, and zstd (the mcap
        writer's level 3) spent ~380 µs on a 51.2 kHz block's float32 waveform, in the ingest thread, to save
        24 % of it on white noise and ~7 % on the rig's signal; lz4 takes ~30 µs and stores such data as it
        is (a recording ~8 % larger on the rig's data, ~26 % on the benchmark's white noise; compression
        CPU 0.8 s instead of 5.6 s a channel-hour at 25.6 kHz; docs/streaming.md, "Foxglove").
    chunk_size : int
        Bytes of messages a chunk holds before it is compressed and written. 256 KiB: with 1 MiB chunks the
        writer's buffers (its BytesIO, the copy it takes, the compressed copy) came from fresh pages every
        chunk, ~21 page faults a 51.2 kHz block with the waveform copy (7 without), none at 384 KiB or less;
        the recorder alone wrote ~1.6x the blocks per second at 256 KiB, for 0.3 % more bytes with lz4.
    retry_s : float
        While degraded (a write failed: disk full, I/O error), try to open a new segment this often.
    salvage_on_start : bool
        Salvage the ``.part`` segments a killed recorder left in ``directory`` before starting.
    waveforms : bool
        Write every raw block as its `monitor.io.foxglove` waveform (topic `monitor.keys.waveform_key`)
        instead of on its raw channel: what Foxglove plots, and the only copy of the block (readers rebuild
        the wire bytes from it); 4 bytes a sample instead of 2 for int16 (docs/streaming.md, "One copy").
        False: the raw channel only, the wire bytes as received.
    """

    def __init__(self, directory: str | os.PathLike, *, metadata: dict[str, Any] | None = None,
                 prefix: str = "bearing-monitor", segment_max_bytes: int = 256 << 20,
                 segment_max_age_s: float = 3600.0, retention_max_bytes: int | None = None,
                 flush_interval_s: float = 1.0, compression: str = "lz4", chunk_size: int = 256 << 10,
                 salvage_on_start: bool = True, retry_s: float = 1.0, waveforms: bool = True) -> None:
        if flush_interval_s <= 0 or segment_max_bytes <= 0 or segment_max_age_s <= 0:
            raise RecordingError("flush_interval_s, segment_max_bytes and segment_max_age_s must be > 0")
        if compression not in ("zstd", "none", "lz4"):
            raise RecordingError(f"compression must be zstd, lz4 or none, got {compression!r}")
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.metadata = {k: v if isinstance(v, str) else json.dumps(v, separators=(",", ":"))
                         for k, v in (metadata or {}).items()}
        self.prefix = prefix
        self.segment_max_bytes = segment_max_bytes
        self.segment_max_age_s = segment_max_age_s
        self.retention_max_bytes = retention_max_bytes
        self.flush_interval_s = flush_interval_s
        self.compression = compression
        self.chunk_size = chunk_size
        self.retry_s = retry_s
        self.waveforms = waveforms
        self._waveform_topics: dict[str, str | None] = {}
        self._retry_at = 0.0
        self._broken: list[Path] = []
        self._unflushed = 0  # messages of the segment not yet flushed to the file: lost if a write fails
        self.stats = RecorderStats()
        self._lock = threading.RLock()
        self._index = 0
        self._segment: _Segment | None = None
        self._dirty = False
        self._last_flush = time.monotonic()
        self._closed = False
        if salvage_on_start:
            for res in salvage_directory(self.directory, self.prefix):
                self.stats.salvaged.append(str(res.output))
        self._open_segment()
        self._stop = threading.Event()
        self._flusher = threading.Thread(target=self._flush_loop, name="mcap-flusher", daemon=True)
        self._flusher.start()

    # -- segments
    def _open_segment(self) -> None:
        stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime()) + f"{time.time() % 1:.6f}"[1:]
        path = self.directory / f"{self.prefix}-{stamp}Z-{self._index:04d}.mcap{PART_SUFFIX}"
        self._index += 1
        seg = _Segment(path, self.chunk_size, self.compression)
        try:
            seg.writer.add_metadata(METADATA_NAME, {"format_version": str(wire.FORMAT_VERSION), **self.metadata})
            seg.writer.flush()
        except OSError:  # e.g. the disk is still full: nothing worth keeping in this file yet
            try:
                seg.file.close()
            except OSError:
                pass
            path.unlink(missing_ok=True)
            raise
        self._segment = seg
        self._unflushed = 0
        self.stats.segments += 1

    def _finish_segment(self) -> Path | None:
        seg = self._segment
        if seg is None:
            return None
        self._segment = None
        seg.writer.finish()
        seg.file.flush()
        os.fsync(seg.file.fileno())
        seg.file.close()
        final = seg.path.with_name(seg.path.name[: -len(PART_SUFFIX)])
        os.replace(seg.path, final)
        return final

    def _rotate_if_due(self) -> None:
        seg = self._segment
        if seg.messages and (seg.size() >= self.segment_max_bytes
                             or time.monotonic() - seg.opened >= self.segment_max_age_s):
            self._finish_segment()
            self._enforce_retention()
            self._open_segment()

    def _enforce_retention(self) -> None:
        if self.retention_max_bytes is None:
            return
        done = sorted(self.directory.glob(f"{self.prefix}-*.mcap"))
        current = self._segment.size() if self._segment else 0
        total = current + sum(p.stat().st_size for p in done)
        for p in done:
            if total <= self.retention_max_bytes:
                break
            total -= p.stat().st_size
            p.unlink()
            self.stats.deleted_segments += 1

    def _channel(self, topic: str, kind: str, schema_name: str, schema: Any) -> int:
        """The channel id of ``topic`` in the open segment, registering it (and its schema) on first use;
        ``schema``: a JSON schema (dict or None) for JSON, a `monitor.io.foxglove.Schema` for protobuf."""
        seg = self._segment
        cid = seg.channels.get(topic)
        if cid is not None:
            return cid
        sid = seg.schemas.get(schema_name)
        if sid is None:
            if kind == KIND_RAW:
                sid = seg.writer.register_schema(RAW_SCHEMA_NAME, RAW_SCHEMA_ENCODING, _raw_schema_text())
            elif kind == KIND_PROTOBUF:
                sid = seg.writer.register_schema(schema.name, schema.encoding, schema.data)
            else:
                data = json.dumps(schema or {"type": "object"}).encode()
                sid = seg.writer.register_schema(schema_name, "jsonschema", data)
            seg.schemas[schema_name] = sid
        encoding = _ENCODING_OF_KIND[kind]
        cid = seg.writer.register_channel(topic, encoding, sid, {"kind": kind})
        seg.channels[topic] = cid
        return cid

    # -- writing
    def _write(self, topic: str, kind: str, schema_name: str, schema: Any, data: bytes,
               log_time_ns: int) -> bool:
        """Add one message; False if it was dropped (recording degraded)."""
        now = time.time_ns()
        with self._lock:
            if self._closed:
                raise RecordingError("recorder is closed")
            if self._segment is None and not self._try_resume():
                self.stats.dropped_messages += 1
                return False
            try:
                cid = self._channel(topic, kind, schema_name, schema)
                self._segment.writer.add_message(cid, log_time=int(log_time_ns), data=data, publish_time=now)
                self._segment.messages += 1
                self._unflushed += 1
                self.stats.messages += 1
                self.stats.bytes_in += len(data)
                self._dirty = True
                if time.monotonic() - self._last_flush >= self.flush_interval_s:
                    self._flush_locked()
                self._rotate_if_due()
            except OSError as exc:
                self._degrade(exc)
                return False
            return True

    # -- write failures: degrade, keep the caller running, resume when the disk takes writes again
    def _degrade(self, exc: OSError) -> None:
        """A write failed (ENOSPC, EIO...): abandon the segment (a ``.part``, salvaged on resume), drop and
        count messages until a new segment can be opened. Logged on the transition only."""
        self.stats.write_errors += 1
        self.stats.dropped_messages += self._unflushed
        self._unflushed = 0
        self.stats.last_error = f"{errno.errorcode.get(exc.errno, 'OSError')}: {exc.strerror or exc}"
        seg, self._segment = self._segment, None
        if seg is not None:
            try:
                seg.file.close()
            except OSError:
                pass  # the buffered tail cannot be written either: the salvage keeps what reached the disk
            if seg.path.exists():
                self._broken.append(seg.path)
        if self.stats.state != "degraded":
            log.error("recording degraded: %s (analysis and alerts go on; retrying every %g s)",
                      self.stats.last_error, self.retry_s)
        self.stats.state = "degraded"
        self._dirty = False
        self._retry_at = time.monotonic() + self.retry_s

    def _try_resume(self) -> bool:
        """Open a new segment if the retry time has come; True if recording again (the abandoned segment
        is salvaged afterwards by the flusher)."""
        if time.monotonic() < self._retry_at:
            return False
        try:
            self._enforce_retention()
            self._open_segment()
        except OSError as exc:
            self._degrade(exc)
            return False
        log.warning("recording resumed: %s", self._segment.path)
        self.stats.state = "recording"
        self._last_flush = time.monotonic()
        return True

    def write_raw(self, key: str, payload: bytes, log_time_ns: int | None = None) -> None:
        """Record a raw-block payload as received (validated; ``log_time`` = its t0 unless given).

        With ``waveforms`` (and a key of `monitor.keys.raw_key`'s scheme) the block is written once, as its
        Foxglove waveform on `monitor.keys.waveform_key`: the message carries what `RecordingReader` needs
        to give the very payload back (`monitor.io.foxglove.wire_payload`). Otherwise on the raw channel
        ``key`` itself, the wire bytes as they are (schema ``bearing_monitor.RawBlock``)."""
        header = wire.decode_header(payload)
        t_ns = header.t0_ns if log_time_ns is None else log_time_ns
        topic = self._waveform_topic(key)
        if topic is None:
            if self._write(key, KIND_RAW, RAW_SCHEMA_NAME, None, bytes(payload), t_ns):
                self.stats.raw_blocks += 1
            return
        from monitor.io import foxglove

        if self.write_protobuf(topic, foxglove.waveform_schema(), foxglove.waveform_message(payload, header), t_ns):
            self.stats.raw_blocks += 1
            self.stats.waveforms += 1

    def _waveform_topic(self, key: str) -> str | None:
        """Where the waveform of raw key ``key`` goes (None: no waveforms, or not a raw-block key)."""
        if not self.waveforms:
            return None
        topic = self._waveform_topics.get(key, "")
        if topic == "":
            from monitor.keys import KeyExprError, waveform_key

            try:
                topic = waveform_key(key)
            except KeyExprError:  # a raw block under a key of another scheme: recorded, not converted
                topic = None
            self._waveform_topics[key] = topic
        return topic

    def write_protobuf(self, topic: str, schema, data: bytes, log_time_ns: int) -> bool:
        """Record one protobuf message (``schema``: a `monitor.io.foxglove.Schema`); False if dropped."""
        return self._write(topic, KIND_PROTOBUF, schema.name, schema, data, log_time_ns)

    def write_json(self, key: str, obj: Any, log_time_ns: int | None = None, schema_name: str | None = None) -> None:
        """Record a pydantic model (its JSON schema registered) or a JSON-able dict on channel ``key``."""
        if hasattr(obj, "model_dump_json"):
            data = obj.model_dump_json().encode()
            schema_name = schema_name or type(obj).__name__
            schema_json = type(obj).model_json_schema()
        else:
            data = json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()
            schema_name = schema_name or "bearing_monitor.Json"
            schema_json = None
        self._write(key, KIND_JSON, schema_name, schema_json, data,
                    time.time_ns() if log_time_ns is None else log_time_ns)

    # -- flushing and closing
    def _flush_locked(self) -> None:
        if self._segment is not None and self._dirty:
            self._segment.writer.flush()
            self.stats.flushes += 1
        self._unflushed = 0
        self._dirty = False
        self._last_flush = time.monotonic()

    def flush(self) -> None:
        with self._lock:
            if not self._closed:
                try:
                    self._flush_locked()
                except OSError as exc:
                    self._degrade(exc)

    def _flush_loop(self) -> None:
        period = self.flush_interval_s / 4  # so a pause in writes still leaves data <= interval in memory
        while not self._stop.wait(period):
            with self._lock:
                if self._closed:
                    return
                if self._segment is None:  # degraded: retry on time, not only when a message comes
                    self._try_resume()
                    continue
                try:
                    if self._dirty and time.monotonic() - self._last_flush >= self.flush_interval_s * 0.75:
                        self._flush_locked()
                    if self._segment is not None:
                        self._rotate_if_due()
                except OSError as exc:
                    self._degrade(exc)
                part = self._broken.pop(0) if self._broken and self._segment is not None else None
            if part is not None:
                self._salvage_broken(part)

    def _salvage_broken(self, part: Path) -> None:
        """Finish a segment abandoned by a write failure, on the flusher thread and outside the lock (a big
        segment takes a while: writes must not wait for it)."""
        try:
            res = salvage(part) if part.exists() else None
        except OSError:
            with self._lock:
                self._broken.append(part)  # still no room for the copy: later
            return
        if res is not None:
            with self._lock:
                self.stats.salvaged.append(str(res.output))

    @property
    def current_path(self) -> Path | None:
        return self._segment.path if self._segment else None

    def close(self) -> Path | None:
        """Finish the current segment (summary + footer, renamed to ``.mcap``) and the segments a write
        failure abandoned that the flusher has not salvaged yet; idempotent."""
        with self._lock:
            if self._closed:
                return None
            self._closed = True
            try:
                path = self._finish_segment()
            except OSError as exc:  # no room for the summary: the .part stays, salvaged on the next start
                self._degrade(exc)
                path = None
        self._stop.set()
        self._flusher.join(timeout=60.0)  # a salvage it is in the middle of finishes first
        # A stop soon after the disk took writes again found the abandoned segment still a .part (the flusher
        # salvages one per period): salvaged here, so a clean stop leaves finished files only. One that
        # still has no room (or a flusher still busy after the wait) stays a .part, for the next start.
        if not self._flusher.is_alive():
            pending, self._broken = self._broken, []
            for part in pending:
                self._salvage_broken(part)
        try:
            self._enforce_retention()
        except OSError:
            pass
        return path

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# -------------------------------------------------------------------------------------------- salvage

@dataclass
class SalvageResult:
    source: Path
    output: Path
    messages: int
    error: str  # why reading stopped ("" if the file ended cleanly)


def salvage(path: str | os.PathLike, output: str | os.PathLike | None = None) -> SalvageResult:
    """Copy every complete record of a cut MCAP file into a new, finished file.

    Reads with mcap's `StreamReader` (a plain record stream; no summary, no time ordering) until the file
    ends or a record is cut, re-registering schemas and channels in a fresh `Writer`. The source is removed
    once the copy is finished. Returns what was copied and why reading stopped. An `OSError` writing
    the copy (a full disk) leaves the source in place and propagates.
    """
    src = Path(path)
    if output is None:
        name = src.name[: -len(PART_SUFFIX)] if src.name.endswith(PART_SUFFIX) else src.stem + "-salvaged.mcap"
        output = src.with_name(name)
    out = Path(output)
    tmp = out.with_name(out.name + ".salvage")
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    try:
        count, error = _salvage_copy(src, tmp, schema_ids, channel_ids)
    except OSError:
        tmp.unlink(missing_ok=True)  # no room for the copy: the source stays, to be salvaged later
        raise
    os.replace(tmp, out)
    if src != out:
        src.unlink()
    return SalvageResult(src, out, count, error)


def _salvage_copy(src: Path, tmp: Path, schema_ids: dict[int, int], channel_ids: dict[int, int]) -> tuple[int, str]:
    from mcap.records import Channel, Message as McapMessage, Metadata, Schema
    from mcap.stream_reader import StreamReader
    from mcap.writer import Writer

    count, error = 0, ""
    with open(src, "rb") as f, open(tmp, "wb") as g:
        writer = Writer(g)
        writer.start(profile=PROFILE, library="bearing-monitor salvage")
        # 1 GiB: larger than any chunk we write (256 KiB) or metadata, so only a corrupt length hits it.
        # CRCs checked: zstd stores incompressible (noisy) data raw, so a damaged chunk may still decompress.
        reader = StreamReader(f, record_size_limit=1 << 30, validate_crcs=True)
        try:
            for rec in reader.records:
                if isinstance(rec, Schema):
                    schema_ids[rec.id] = writer.register_schema(rec.name, rec.encoding, rec.data)
                elif isinstance(rec, Channel):
                    channel_ids[rec.id] = writer.register_channel(rec.topic, rec.message_encoding,
                                                                  schema_ids.get(rec.schema_id, 0), rec.metadata)
                elif isinstance(rec, McapMessage):
                    if rec.channel_id in channel_ids:
                        writer.add_message(channel_ids[rec.channel_id], rec.log_time, rec.data,
                                           rec.publish_time, rec.sequence)
                        count += 1
                elif isinstance(rec, Metadata):
                    writer.add_metadata(rec.name, rec.metadata)
        except OSError:  # writing the copy failed (disk full): not a cut in the source
            raise
        except Exception as exc:  # the cut: EndOfFile, a short chunk, a zstd frame without its end...
            error = f"{type(exc).__name__}: {exc}"[:200]
        writer.finish()
        g.flush()
        os.fsync(g.fileno())
    return count, error


def salvage_directory(directory: str | os.PathLike, prefix: str = "") -> list[SalvageResult]:
    """Salvage every ``<prefix>*.mcap.part`` in ``directory`` (what a killed recorder left)."""
    return [salvage(p) for p in sorted(Path(directory).glob(f"{prefix}*.mcap{PART_SUFFIX}"))]


# -------------------------------------------------------------------------------------------- reading

@dataclass(frozen=True)
class RecordedMessage:
    topic: str
    kind: str           # "raw", "json" or "protobuf"
    log_time_ns: int
    publish_time_ns: int
    data: bytes
    rebuilt: bool = False  # a raw block rebuilt from its waveform (the file's message is the waveform)


def _segments(path: Path) -> list[Path]:
    if path.is_dir():
        files = sorted(list(path.glob("*.mcap")) + list(path.glob(f"*.mcap{PART_SUFFIX}")))
        if not files:
            raise RecordingError(f"no .mcap segments in {path}")
        return files
    if not path.exists():
        raise RecordingError(f"no such recording: {path}")
    return [path]


def _channel_kind(channel, schemas: dict[int, str]) -> tuple[str, str | None]:
    """(kind, raw key) of an MCAP channel record: the raw key is the one whose blocks a waveform channel
    carries (`monitor.io.foxglove` schema on a `monitor.keys.waveform_key` topic), else None. ``schemas``:
    schema id -> name of the file's schema records so far (each is written before its channels)."""
    from monitor.io import foxglove

    kind = _KIND_OF_ENCODING.get(channel.message_encoding, KIND_JSON)
    if kind == KIND_PROTOBUF and schemas.get(channel.schema_id) == foxglove.WAVEFORM_NAME:
        return kind, raw_key_of_waveform(channel.topic)
    return kind, None


class RecordingReader:
    """Messages and metadata of a recording: one file (finished, cut or salvaged) or a directory of segments."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self.files = _segments(self.path)

    def metadata(self) -> dict[str, Any]:
        """The ``bearing-monitor`` metadata record of the first segment, JSON values decoded."""
        from mcap.records import Metadata

        for rec in self._records(self.files[0]):
            if isinstance(rec, Metadata) and rec.name == METADATA_NAME:
                out: dict[str, Any] = {}
                for k, v in rec.metadata.items():
                    try:
                        out[k] = json.loads(v)
                    except ValueError:
                        out[k] = v
                return out
        return {}

    @staticmethod
    def _records(file: Path) -> Iterator[Any]:
        from mcap.stream_reader import StreamReader

        with open(file, "rb") as f:
            reader = StreamReader(f, record_size_limit=1 << 30, validate_crcs=True)
            try:
                yield from reader.records
            except Exception as exc:  # a cut file: everything up to the cut has been yielded
                if not file.name.endswith(PART_SUFFIX) and not _is_cut(exc):
                    raise RecordingError(f"{file}: {exc}") from exc

    def iter_messages(self, key_expr: str | None = None, kinds: Iterable[str] | None = None) -> Iterator[RecordedMessage]:
        """Messages in file order (the recorder writes in arrival order), filtered by key expression/kind.

        Raw blocks come out as the raw channel's messages (``kind`` "raw", ``topic`` the raw key, ``data``
        the wire payload) whichever way they were recorded: on the raw channel, or as the only copy in their
        waveform (`Recorder` with ``waveforms``), whose payload `monitor.io.foxglove.wire_payload` rebuilds
        byte for byte; such a message has ``rebuilt`` set, and its waveform still comes out as the protobuf
        message it is where that is asked for too (without ``kinds``: both; the file's own messages are the
        ones with ``rebuilt`` false). A file that has the raw channel of a key (the layout before the single
        copy: both) gives that channel's messages, and its waveforms only as protobuf.
        Raises `RecordingError` for a waveform that does not rebuild into a valid payload."""
        from mcap.records import Channel, Message as McapMessage, Schema

        from monitor.io import foxglove

        wanted = set(kinds) if kinds is not None else None
        want_raw = wanted is None or KIND_RAW in wanted
        for file in self.files:
            schemas: dict[int, str] = {}
            channels: dict[int, tuple[str, str]] = {}
            raw_topics: set[str] = set()
            rebuilt: dict[int, str] = {}  # waveform channel id -> the raw key its messages are the copy of
            for rec in self._records(file):
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec.name
                elif isinstance(rec, Channel):
                    kind, raw = _channel_kind(rec, schemas)
                    channels[rec.id] = (rec.topic, kind)
                    if kind == KIND_RAW:
                        raw_topics.add(rec.topic)
                    elif raw is not None:
                        rebuilt[rec.id] = raw
                elif isinstance(rec, McapMessage):
                    topic, kind = channels.get(rec.channel_id, ("", ""))
                    if not topic:
                        continue
                    raw = rebuilt.get(rec.channel_id) if want_raw else None
                    if raw is not None and raw not in raw_topics and (key_expr is None or key_matches(key_expr, raw)):
                        try:
                            payload = foxglove.wire_payload(rec.data)
                        except foxglove.NotAWirePayload:
                            payload = None  # an older waveform, whose raw channel is in another file
                        except wire.WireError as exc:
                            raise RecordingError(f"{file}: {topic} at log time {rec.log_time}: {exc}") from exc
                        if payload is not None:
                            yield RecordedMessage(raw, KIND_RAW, rec.log_time, rec.publish_time, payload, True)
                    if wanted is not None and kind not in wanted:
                        continue
                    if key_expr is not None and not key_matches(key_expr, topic):
                        continue
                    yield RecordedMessage(topic, kind, rec.log_time, rec.publish_time, rec.data)

    def topics(self) -> dict[str, str]:
        """topic -> kind of every channel in the recording, and the raw key of every waveform channel as
        "raw" (its messages are the raw blocks: `iter_messages`)."""
        from mcap.records import Channel, Schema

        out: dict[str, str] = {}
        for file in self.files:
            schemas: dict[int, str] = {}
            for rec in self._records(file):
                if isinstance(rec, Schema):
                    schemas[rec.id] = rec.name
                elif isinstance(rec, Channel):
                    kind, raw = _channel_kind(rec, schemas)
                    out[rec.topic] = kind
                    if raw is not None:
                        out[raw] = KIND_RAW
        return out


def _is_cut(exc: Exception) -> bool:
    from mcap.exceptions import EndOfFile

    return isinstance(exc, EndOfFile)


def load_signal(path: str | os.PathLike, channel: str | None = None) -> tuple[Block, dict[str, Any]]:
    """One channel of a recording as a single `Block`, plus the recording's metadata (for ``diagnose``).

    Parameters
    ----------
    path : path to a ``.mcap`` file or a directory of segments
    channel : str, optional
        A raw topic (``plant/s/m/b/accel/x``) or its dotted channel id (``m.b.accel_x``); default: the first
        raw topic in sorted order.

    Returns
    -------
    block : Block
        Consecutive blocks of that topic concatenated (t0 and fs of the first; ``seq`` of the first).
    info : dict
        ``metadata`` (the config record), ``topic``, ``blocks``, ``sequence_gaps``.

    Raises `RecordingError` if there is no raw channel, the channel is unknown, or fs changes mid-recording.
    """
    from monitor.keys import parse_raw_key

    reader = RecordingReader(path)
    raw_topics = sorted(t for t, k in reader.topics().items() if k == KIND_RAW)
    if not raw_topics:
        raise RecordingError(f"{path}: no raw-block channels")
    if channel is None:
        topic = raw_topics[0]
    else:
        by_channel = {parse_raw_key(t).channel: t for t in raw_topics}
        topic = channel if channel in raw_topics else by_channel.get(channel)
        if topic is None:
            raise RecordingError(f"{path}: no channel {channel!r}; raw channels: {', '.join(raw_topics)}")
    parts, fs, first, last_seq, gaps, units = [], None, None, None, 0, "m/s^2"
    for msg in reader.iter_messages(topic, kinds=[KIND_RAW]):
        b = wire.decode(msg.data)
        if fs is None:
            fs, first, units = b.fs, b, b.units
        elif b.fs != fs:
            raise RecordingError(f"{topic}: sample rate changes from {fs} to {b.fs} Hz at block {b.seq}")
        if last_seq is not None and b.seq > last_seq + 1:
            gaps += b.seq - last_seq - 1
        last_seq = b.seq
        parts.append(b.samples)
    samples = np.concatenate(parts)
    block = Block(samples, fs, first.t0_ns, parse_raw_key(topic).channel, units, first.seq, ("mcap.load_signal",))
    return block, {"metadata": reader.metadata(), "topic": topic, "blocks": len(parts), "sequence_gaps": gaps}
