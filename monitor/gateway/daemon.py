"""The gateway daemon: ingest → record → window → analyse → alert → publish (DESIGN.md "Data flow").

Threads and queues (issue 6: ingest never waits for analysis):

* **ingest** (one thread): `Transport.recv` → validate the wire header (a malformed frame is counted and
  dropped) → sequence/fs checks → `Recorder.write_raw` (the very bytes received, or their waveform, from which readers rebuild them) → per-key window buffer.
  A full window goes into a bounded analysis queue with ``put_nowait``; when the queue is full the window
  is dropped and counted (``windows_dropped``), never waited for.
* **analysis** (``limits.analysis_workers`` threads): the injected ``analyse(samples, fs, geometry,
  shaft_hz, provenance=...)`` (default `monitor.analysis.diagnosis.diagnose_signal`) → diagnosis JSON published on
  ``.../diagnosis`` and recorded → the bearing's alert state machine → `Alert` published on ``.../alert``.
* zenoh services on the publishing session: ``.../status`` and ``.../alerts`` queryables, ``.../alive``
  liveliness token.
* **state-saver** (one thread, with a state file): writes the learned limits, alert states and trends
  (`monitor.gateway.statefile`) within 0.25 s of an alert or a learned limit, every ``state.save_interval_s``
  otherwise, and `stop` writes the last one; start-up resumes what still fits the configuration.

Failures: start-up validates everything (config, recorder directory) and fails fast; at run time a
transport that fails to open or dies is retried with exponential back-off (0.5 s → 30 s), the daemon
reports itself ``degraded`` and logs only on transitions (first failure, recovery), as Home Assistant's
update coordinator does. SIGTERM/SIGINT: stop within a second, finish the MCAP segment, close sessions.

Each raw key is one channel; the alert state machine of a bearing is driven by its first axis (other axes
are diagnosed, published and recorded too).
"""
from __future__ import annotations

import collections
import importlib
import json
import logging
import os
import queue
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from monitor import keys, wire
from monitor.condition.alerts import Alert, AlertEngine, iso_time, verdict_from_diagnosis
from monitor.condition.condition import ConditionMonitor, diagnosis_values, measure
from monitor.condition.sensorhealth import SensorHealth
from monitor.gateway.config import BearingSection, GatewayConfig
from monitor.transports import Transport, TransportError, make_transport
from simulator.errors import BearingMonitorError, InputError

log = logging.getLogger("bearing_monitor.daemon")

Analyse = Callable[..., Any]
_STOP = object()
#: Relative search of the true shaft speed around the one the speed source gives (DiagnosisConfig).
SPEED_SEARCH = {"fixed": 0.02, "tacho": 0.02, "estimated": 0.08}
#: How long `Daemon.stop` waits for each thread once nothing can block it any more (sessions closed,
#: analysis processes ended): what is left of the window or message it holds.
_JOIN_AFTER_CLOSE_S = 10.0
#: How soon an alert or a newly learned limit reaches the state file (monitor.gateway.statefile).
_STATE_POLL_S = 0.25


def default_analyse(samples, fs, geometry, shaft_hz, *, provenance=None):
    """The analysis of DESIGN.md: the fused diagnosis of `monitor.analysis.pipeline` (envelope + RSM + classifiers);
    the channel's units travel in ``provenance["units"]``."""
    from monitor.analysis.pipeline import analyse_window

    units = (provenance or {}).get("units", "m/s^2")
    return analyse_window(samples, fs, geometry, shaft_hz, units=units, provenance=provenance,
                          speed_search=(provenance or {}).get("speed_search"))


def _analyse_and_measure(analyse: Analyse, samples, fs, geometry, shaft_hz, provenance, units, iso,
                         spectrum: bool = False):
    """One window's diagnosis, its sample-based condition values (`monitor.condition.condition.measure`) and,
    with ``spectrum``, its Foxglove envelope-spectrum message (`monitor.io.foxglove`; None where the analysis
    has none), in whichever process runs the analysis: the velocity spectrum and the message's encoding
    then cost the daemon's own process (ingest, recording, publishing share its GIL) nothing either. The
    default analysis shares the window's FFT with the measurement
    (`monitor.analysis.pipeline.analyse_and_measure`)."""
    if analyse is default_analyse:
        from monitor.analysis.pipeline import analyse_and_measure

        seen: list = []
        d, m = analyse_and_measure(samples, fs, geometry, shaft_hz, units=units, iso=iso, provenance=provenance,
                                   speed_search=(provenance or {}).get("speed_search"),
                                   on_context=seen.append if spectrum else None)
        return d, m, _spectrum_message(seen[0], d, provenance, units) if seen else None
    d = analyse(samples, fs, geometry, shaft_hz, provenance=provenance)
    return d, measure(samples, fs, units, shaft_hz, iso), None


def _spectrum_message(ctx, d, provenance: dict, units: str) -> bytes | None:
    """The envelope spectrum the verdict was read from (the candidate band of ``d.band_hz``, else the
    context's verdict band) with the defect frequencies at the shaft speed ``d`` used."""
    from monitor.io.foxglove import spectrum_message

    if d.frequencies is None or d.shaft_hz is None:
        return None
    ses = ctx.spectrum_of(d.band_hz)
    return spectrum_message(ses.freqs_hz, ses.amplitude, window_start_ns=provenance["window_start_ns"],
                            window_end_ns=provenance["window_end_ns"], units=units, band_hz=ses.band_hz,
                            resolution_hz=ses.resolution_hz, fault=str(d.fault), confidence=float(d.confidence),
                            frequencies={**d.frequencies.model_dump(), "shaft_hz": d.shaft_hz})


def _warm_worker(specs: tuple = ()) -> int:
    """Run in each analysis process at start-up: load the analysis and its models, then analyse one
    synthetic window of each kind of channel (``specs``: fs, window samples, geometry, shaft Hz, units), so
    that FFT plans, lazy imports and caches exist before the first real window (the first window of a
    fresh process took ~25 ms instead of ~7 at 51.2 kHz: the first second's alerts were the late ones)."""
    from monitor.analysis.pipeline import warm_up

    warm_up()
    rng = np.random.default_rng(0)
    for fs, n, geometry, shaft_hz, units in specs:
        try:
            _analyse_and_measure(default_analyse, rng.normal(size=n), fs, geometry, shaft_hz,
                                 {"units": units, "window_start_ns": 0, "window_end_ns": 0}, units, None, True)
        except Exception:  # a window the analysis refuses is refused again, and reported, when it is real
            pass
    return os.getpid()


def _encode(obj: Any) -> bytes:
    """A published message's payload: JSON of a pydantic model or of a plain dict."""
    return obj.model_dump_json().encode() if hasattr(obj, "model_dump_json") else json.dumps(obj).encode()


class WindowBuffer:
    """Consecutive samples of one channel cut into windows of ``length`` samples every ``hop`` samples.

    Preallocated: a block is copied in once, and the kept overlap is moved once per window (not per block),
    so the cost per sample is O(1) whatever the window length. A time discontinuity (a lost block, a
    restarted sensor) restarts the buffer: windows never straddle a gap.
    """

    def __init__(self, length: int, hop: int) -> None:
        if not 0 < hop <= length:
            raise ValueError(f"need 0 < hop <= length, got hop={hop} length={length}")
        self.length, self.hop = length, hop
        self.buf = np.empty(2 * length)
        self.fill = 0
        self.t0_ns: int | None = None
        self.next_t_ns: int | None = None
        self.fs: float | None = None

    def reset(self) -> None:
        self.fill = 0
        self.t0_ns = self.next_t_ns = None

    def push(self, x: np.ndarray, t0_ns: int, fs: float) -> list[tuple[np.ndarray, int]]:
        """Append a block; return the completed windows as (samples copy, t0_ns of the window)."""
        # A jump of more than half a sample from where the previous block ended is a discontinuity.
        if self.fs != fs or (self.next_t_ns is not None and abs(t0_ns - self.next_t_ns) > 0.5e9 / fs):
            self.reset()
            self.fs = fs
        if self.t0_ns is None:
            self.t0_ns = t0_ns
        n = x.shape[0]
        if self.fill + n > self.buf.shape[0]:
            grown = np.empty(self.fill + n + self.length)
            grown[: self.fill] = self.buf[: self.fill]
            self.buf = grown
        self.buf[self.fill: self.fill + n] = x
        self.fill += n
        self.next_t_ns = t0_ns + round(n * 1e9 / fs)
        out = []
        while self.fill >= self.length:
            out.append((self.buf[: self.length].copy(), self.t0_ns))
            keep = self.fill - self.hop
            self.buf[:keep] = self.buf[self.hop: self.fill]
            self.fill = keep
            self.t0_ns += round(self.hop * 1e9 / fs)
        return out


@dataclass
class ChannelStats:
    bearing: str
    blocks: int = 0
    gaps: int = 0
    out_of_order: int = 0   # late or repeated blocks (time going backwards): counted and not windowed
    restarts: int = 0       # the sequence went back while time went forward: the publisher restarted
    rejected: int = 0
    last_t0_ns: int | None = None
    last_seq: int | None = None
    fs: float | None = None
    windows: int = 0
    last_rx: float | None = None   # monotonic time of the last block
    silent: bool = False


@dataclass
class Window:
    key: str
    bearing: BearingSection
    axis: str
    samples: np.ndarray
    fs: float
    t0_ns: int
    index: int = 0  # position in its release order (``order_key``): results are released in this order
    order_key: str = ""  # the channel's key (live), or one key for all windows (replay: the in-thread order)
    enqueued: float = field(default_factory=time.monotonic)
    speed: dict | None = None     # the speed source's reading for this window (published with the diagnosis)
    measures: dict | None = None  # monitor.condition.condition.measure: overall RMS, ISO velocity and zone
    spectrum: bytes | None = None  # its Foxglove envelope-spectrum message (monitor.io.foxglove)

    @property
    def t_end_ns(self) -> int:
        return self.t0_ns + round(self.samples.shape[0] * 1e9 / self.fs)


class Daemon:
    """One gateway's monitoring service.

    Parameters
    ----------
    config : GatewayConfig
    analyse : callable, optional
        ``analyse(samples, fs, geometry, shaft_hz, provenance=dict) -> Diagnosis`` (any object with
        ``fault``, ``confidence``, ``severity``, ``evidence`` and ``model_dump(mode="json")``).
    on_event : callable, optional
        ``on_event(kind, message_dict)`` for every diagnosis (``"diagnosis"``) and alert (``"alert"``),
        called from an analysis thread; the CLI prints them.
    on_raw : callable, optional
        ``on_raw(key, payload)`` for every accepted raw block (``replay --publish`` republishes them).
    backpressure : bool
        Wait for room in the analysis queue instead of dropping windows (replay only: live ingest never
        waits).
    """

    def __init__(self, config: GatewayConfig, *, analyse: Analyse | None = None,
                 on_event: Callable[[str, dict], None] | None = None,
                 on_raw: Callable[[str, bytes], None] | None = None, backpressure: bool = False) -> None:
        self.config = config
        self.on_raw = on_raw
        # Replay has no network thread to protect: it may wait for analysis instead of dropping windows.
        self.backpressure = backpressure
        # Replay releases results in the order the windows were cut, across channels, as one analysis
        # thread would (whatever the number of processes); live only keeps each channel in order, so that
        # one slow channel does not hold back the others' alerts.
        self._order_globally = backpressure
        self._windows_cut = 0
        self.finished = threading.Event()
        self.analyse = analyse or default_analyse
        self.on_event = on_event
        self.site = config.gateway.site
        self.started = time.monotonic()
        self.state = "starting"
        self._stop = threading.Event()
        self._queue: queue.Queue = queue.Queue(config.limits.analysis_queue_windows)
        self._threads: list[threading.Thread] = []
        self._pub_lock = threading.Lock()
        self.engine = AlertEngine(config.alerting)
        self.by_key = config.raw_keys()
        self._axes = {k: keys.parse_raw_key(k).axis for k in self.by_key}  # parsed once, not per block
        self.channels = {k: ChannelStats(b.id) for k, b in self.by_key.items()}
        self.primary = {b.raw_keys(self.site)[0] for b in config.bearings}
        w = config.windows
        self._buffers: dict[str, WindowBuffer] = {}
        self._window_spec = (w.length_s, w.hop_s)
        self._tacho: dict[str, tuple[np.ndarray, float]] = {}
        self._tacho_keys = {b.speed.tacho_key: b for b in config.bearings if b.speed.source == "tacho"}
        self.counters = {"messages": 0, "malformed": 0, "unknown_keys": 0, "windows_analysed": 0,
                         "windows_dropped": 0, "analysis_errors": 0, "publish_errors": 0, "alerts": 0,
                         "transport_failures": 0, "transport_disconnects": 0, "ingest_errors": 0,
                         "recording_errors": 0, "sensor_faults": 0, "speed_fallbacks": 0, "limit_alerts": 0,
                         "worker_restarts": 0}
        # Operating states, limits, ISO zone and trends of each bearing (monitor.condition.condition).
        self.conditions = ConditionMonitor(self.site, config.bearings, config.alerting)
        self._speed_warned: set[str] = set()
        self.sensors = SensorHealth(self.site, {k: (b.machine, b.id) for k, b in self.by_key.items()}, config.alerting)
        self._links_lost = False
        self.last_diagnosis: dict[str, dict] = {}
        # For the live page: the last analysed window of each bearing's primary axis, and recent alerts.
        self.last_windows: dict[str, tuple[Window, float]] = {}
        self.recent_alerts: collections.deque[dict] = collections.deque(maxlen=50)
        self.live_page = None
        self.foxglove_live = None  # monitor.gateway.foxglove.FoxgloveLive when [foxglove] is enabled
        # The spectrum message is built (in the analysis) only for someone who takes it.
        self._want_spectrum = (config.recording.enabled and config.recording.foxglove) or config.foxglove.enabled
        self.last_error: str = ""
        self.transport: Transport | None = None
        self.publisher: Transport | None = None
        self._own_publisher = False
        self.recorder = None
        self._pool = None  # monitor.gateway.workers.WorkerPool when limits.analysis_processes > 0
        self._order_lock = threading.RLock()
        self._next_index: dict[str, int] = {}
        self._done: dict[str, dict[int, tuple]] = {}
        for b in config.bearings:
            self.engine.machine(keys.bearing_prefix(self.site, b.machine, b.id), bearing=b.id, machine=b.machine,
                                site=self.site)
        # Kept across restarts (monitor.gateway.statefile): the file, and what is owed to it. "urgent": an alert or a
        # learned limit not yet written (written within _STATE_POLL_S); "dirty": trends only (written every
        # state.save_interval_s).
        self.state_file = None
        self._state = {"path": None, "resumed_from": None, "resumed": [], "saves": 0, "last_saved": None,
                       "bytes": 0, "write_errors": 0, "last_error": ""}
        self._state_dirty = self._state_urgent = self._state_failing = False
        self._state_lock = threading.Lock()

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> "Daemon":
        """Open the recorder (fail fast), start the threads; the transport opens (and re-opens) in ingest."""
        cfg = self.config
        if cfg.recording.enabled:
            from monitor.io.recording import Recorder

            r = cfg.recording
            try:
                self.recorder = Recorder(
                    r.directory, metadata=cfg.recording_metadata(), prefix=r.prefix,
                    segment_max_bytes=int(r.segment_max_mb * 1e6), segment_max_age_s=r.segment_max_age_s,
                    retention_max_bytes=int(r.retention_max_mb * 1e6) if r.retention_max_mb else None,
                    flush_interval_s=r.flush_interval_s, compression=r.compression, waveforms=r.foxglove)
            except OSError as exc:  # fail fast at start-up, in one line: the operator must fix the path
                raise InputError(f"recording.directory {r.directory!r}: {exc.strerror or exc}") from None
            for path in self.recorder.stats.salvaged:
                log.warning("salvaged an interrupted recording: %s", path)
        try:
            self._open_state()  # fail fast too: a state file another daemon uses
        except BaseException:
            if self.recorder is not None:
                self.recorder.close()
            raise
        # Two threads per analysis process: while one publishes a result, the process already works on the
        # window the other thread handed it (one thread per process left it idle for every emit).
        workers = max(cfg.limits.analysis_workers, 2 * cfg.limits.analysis_processes)
        self._workers = workers
        if cfg.limits.analysis_processes:
            from monitor.gateway.workers import WorkerPool

            # Each process warms up before it takes a window (models, kernels, one window of each kind).
            self._pool = WorkerPool(cfg.limits.analysis_processes, workers, initializer=_warm_worker,
                                    initargs=(self._warm_specs(),), on_restart=self._worker_restarted,
                                    call_timeout_s=cfg.limits.analysis_timeout_s)
            if self.analyse is default_analyse:
                # Results come back as monitor.analysis.diagnosis.Diagnosis: unpickling the first one imported that
                # module (and built its pydantic models) here, ~40 ms in the middle of the first windows.
                importlib.import_module("monitor.analysis.diagnosis")
        elif self.analyse is default_analyse:
            _warm_worker(self._warm_specs())  # the models load now, not on the first window
        if self.state_file is not None:
            self._threads.append(threading.Thread(target=self._state_loop, name="state-saver", daemon=True))
        self._threads.append(threading.Thread(target=self._ingest_loop, name="ingest", daemon=True))
        for i in range(workers):  # thread i calls the analysis processes through slot i of the pool
            self._threads.append(threading.Thread(target=self._analysis_loop, args=(i,), name=f"analysis-{i}",
                                                  daemon=True))
        for t in self._threads:
            t.start()
        if cfg.live.enabled:
            from monitor.gateway.livepage import LivePage
            from monitor.gateway.livestate import LiveState

            try:
                self.live_page = LivePage(LiveState(self).snapshot, cfg.live.host, cfg.live.port, cfg.live.refresh_s).start()
            except OSError as exc:  # fail fast: a port in use is a configuration error
                self.stop()
                raise InputError(f"live.port {cfg.live.port}: {exc.strerror or exc}") from None
            log.info("live page on %s", self.live_page.url)
        if cfg.foxglove.enabled:
            from monitor.gateway.foxglove import FoxgloveLive

            f = cfg.foxglove
            try:
                # the diagnosis (a dict: as the recorder, an object schema) and alert channels of every bearing
                json_channels = {}
                for b in cfg.bearings:
                    json_channels[keys.diagnosis_key(self.site, b.machine, b.id)] = ("bearing_monitor.Diagnosis",
                                                                                     {"type": "object"})
                    json_channels[keys.alert_key(self.site, b.machine, b.id)] = ("Alert", Alert.model_json_schema())
                self.foxglove_live = FoxgloveLive(f.host, f.port, self.by_key, json_channels=json_channels,
                                                  name=f"bearing-monitor {cfg.gateway.id}",
                                                  queue_messages=f.queue_messages,
                                                  client_queue_messages=f.client_queue_messages,
                                                  waveform_max_hz=f.waveform_max_hz).start()
            except OSError as exc:  # fail fast: a port in use is a configuration error
                self.stop()
                raise InputError(f"foxglove {f.host}:{f.port}: {exc}") from None
            log.info("Foxglove live view on %s", self.foxglove_live.url)
        return self

    def _worker_restarted(self, exitcode) -> None:
        """`monitor.gateway.workers.WorkerPool` replaced an analysis process that died or hung past
        ``limits.analysis_timeout_s`` (its windows in flight are lost: raised, so counted in
        ``analysis_errors`` and released as failed)."""
        self.counters["worker_restarts"] += 1
        log.error("an analysis process died or hung (exit code %s): started a new one", exitcode)

    def _warm_specs(self) -> tuple:
        """One (fs, window samples, geometry, shaft Hz, units) per kind of channel with a known sample rate
        and speed, for `_warm_worker` (at most 8: start-up stays well under a second)."""
        specs: dict[tuple, tuple] = {}
        for b in self.config.bearings:
            if b.fs_hz and b.speed.rpm and len(specs) < 8:
                n = max(1, round(self._window_spec[0] * b.fs_hz))
                key = (float(b.fs_hz), n, b.geometry, float(b.speed.rpm), b.units)
                specs.setdefault(key, (float(b.fs_hz), n, b.bearing_geometry, b.speed.rpm / 60.0, b.units))
        return tuple(specs.values())

    def wait_ready(self, timeout: float = 10.0) -> bool:
        """Wait until the ingest transport is open (True) or ``timeout`` passes."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and not self._stop.is_set():
            if self.state == "running":
                return True
            time.sleep(0.01)
        return self.state == "running"

    def drain(self, timeout: float = 60.0) -> bool:
        """Wait until every queued window has been analysed (replay); True if it emptied in time."""
        deadline = time.monotonic() + timeout
        while self._queue.unfinished_tasks and time.monotonic() < deadline:
            time.sleep(0.01)
        return not self._queue.unfinished_tasks

    def stop(self, timeout: float = 1.0) -> None:
        """Stop ingest and analysis, close the sessions, end the analysis processes, finish the recording
        (idempotent).

        In this order (issue 16): the threads get ``timeout`` s to finish what they hold; then the zenoh
        sessions close (a thread still in a congested put is released) and the analysis processes end (a
        thread still waiting for one gets EOF); then every thread of ours is joined before the recording
        is finished and this returns. A thread left inside zenoh's native code when the interpreter
        finalises aborts the process ("FATAL: exception not rethrown"), so none may outlive `stop`.
        """
        if self._stop.is_set():
            return
        self._stop.set()
        for _ in range(getattr(self, "_workers", 0)):
            try:
                self._queue.put_nowait(_STOP)
            except queue.Full:
                pass
        deadline = time.monotonic() + timeout
        for t in self._threads:
            t.join(max(0.0, deadline - time.monotonic()))
        self.state = "stopped"
        if self.live_page is not None:
            self.live_page.stop()
        if self.foxglove_live is not None:
            self.foxglove_live.stop()
        self._close_transports()
        if self._pool is not None:
            self._pool.close()
        for t in self._threads:
            t.join(_JOIN_AFTER_CLOSE_S)
            if t.is_alive():
                log.error("thread %s did not stop %.0f s after its transports and analysis processes "
                          "closed", t.name, _JOIN_AFTER_CLOSE_S)
        self._close_transports()  # one the ingest thread opened while stopping
        if self.state_file is not None:
            self._save_state()  # every window's result is in by now
            self.state_file.release()
        if self.recorder is not None:
            self.recorder.close()

    def _close_transports(self) -> None:
        with self._pub_lock:
            if self._own_publisher and self.publisher is not None:
                self.publisher.shutdown()
            self.publisher = None
            self._own_publisher = False
        if self.transport is not None:
            self.transport.shutdown()
            self.transport = None

    # ------------------------------------------------------------------ state kept across restarts
    def _open_state(self) -> None:
        """Lock the state file and resume what still fits the configuration (fail fast if it is in use)."""
        from monitor.gateway import statefile

        path = statefile.state_path(self.config)
        if path is None:
            return
        sf = statefile.StateFile(path)
        sf.acquire()
        try:
            doc = sf.read(self.site, self.config.gateway.id)
            if doc is not None:
                r = statefile.restore(self.config, self.engine, self.conditions, self.recent_alerts, doc, path)
                self._state.update(resumed_from=r["written"], resumed=r["resumed"])
        except BaseException:
            sf.release()
            raise
        self.state_file = sf
        self._state["path"] = str(path)

    def _state_changed(self, urgent: bool) -> None:
        self._state_dirty = True
        if urgent:
            self._state_urgent = True

    def _state_loop(self) -> None:
        interval = self.config.state.save_interval_s
        last = time.monotonic()
        while not self._stop.wait(_STATE_POLL_S):
            if self._state_urgent or (self._state_dirty and time.monotonic() - last >= interval):
                self._save_state()
                last = time.monotonic()

    def _save_state(self) -> None:
        """Write the state file now; a failure (full disk) is counted, logged on transitions and retried
        after ``state.save_interval_s`` (or at stop): the daemon goes on."""
        from monitor.gateway import statefile

        with self._state_lock:  # the saver thread and stop() never write at once
            with self._order_lock:  # no window result half-applied: alert state and limits agree
                self._state_dirty = self._state_urgent = False
                doc = statefile.capture(self.config, self.engine, self.conditions, self.recent_alerts,
                                        now_ns=time.time_ns())
            try:
                n = self.state_file.write(doc)
            except (OSError, ValueError, TypeError) as exc:
                self._state_dirty = True  # tried again at the next interval (or change)
                self._state["write_errors"] += 1
                self._state["last_error"] = f"{type(exc).__name__}: {exc}"
                if not self._state_failing:  # logged on the transition, not on every attempt
                    log.error("cannot write the state file %s: %s (retrying)", self.state_file.path, exc)
                self._state_failing = True
                return
            if self._state_failing:
                log.warning("state file %s written again", self.state_file.path)
            self._state_failing = False
            self._state.update(saves=self._state["saves"] + 1, last_saved=doc["written"], bytes=n)

    # ------------------------------------------------------------------ transports
    def _open_transports(self) -> None:
        cfg = self.config
        t = make_transport(cfg.transport.kind, cfg.transport_options())
        try:
            for key in self.by_key:
                t.subscribe(key)
            for key in self._tacho_keys:
                t.subscribe(key)
            pub, own = t, False
            if cfg.transport.kind not in ("zenoh", "virtual"):
                pub, own = (make_transport("zenoh", cfg.transport.publish), True) if cfg.transport.publish else (None, False)
            elif cfg.transport.publish:
                pub, own = make_transport("zenoh", cfg.transport.publish), True
        except BaseException:
            t.shutdown()
            raise
        self.transport = t
        with self._pub_lock:
            self.publisher, self._own_publisher = pub, own
        if pub is not None and hasattr(pub, "declare_queryable"):
            pub.declare_queryable(keys.status_key(self.site, cfg.gateway.id), lambda: json.dumps(self.status()).encode())
            pub.declare_queryable(keys.alerts_state_key(self.site, cfg.gateway.id), self._alerts_state)
            for b in cfg.bearings:
                path = keys.bearing_prefix(self.site, b.machine, b.id)
                pub.declare_queryable(keys.trend_key(self.site, b.machine, b.id),
                                      lambda path=path: json.dumps(self.conditions.trend(path)).encode())
            pub.declare_token(keys.alive_key(self.site, cfg.gateway.id))
        if pub is not None and own and cfg.transport.kind == "mcap" and self.by_key:
            # Replay republishing: give subscribers a moment to match, or the first blocks go nowhere.
            pub.wait_ready(next(iter(self.by_key)), timeout=2.0)

    def _alerts_state(self) -> bytes:
        return json.dumps([s.model_dump(mode="json") for s in self.engine.snapshot()]).encode()

    def _ingest_loop(self) -> None:
        backoff = 0.5
        while not self._stop.is_set():
            try:
                self._open_transports()
            except (TransportError, BearingMonitorError, OSError) as exc:
                self.counters["transport_failures"] += 1
                if self.state != "degraded":
                    log.error("transport %s unavailable: %s (retrying with back-off)", self.config.transport.kind, exc)
                self.state, self.last_error = "degraded", str(exc)
                self._stop.wait(backoff)
                backoff = min(backoff * 2, 30.0)
                continue
            if self.state == "degraded":
                log.warning("transport %s recovered", self.config.transport.kind)
            else:
                log.info("ingesting %d channels over %s", len(self.by_key), self.config.transport.kind)
            self.state, backoff = "running", 0.5
            try:
                self._pump()
                return
            except Exception as exc:  # TransportError, or anything a backend lets through: never kills ingest
                if self._stop.is_set():
                    return
                self.counters["transport_failures"] += 1
                log.error("transport %s failed: %s (reconnecting)", self.config.transport.kind, exc,
                          exc_info=not isinstance(exc, BearingMonitorError))
                self.state, self.last_error = "degraded", str(exc)
                self._close_transports()
                for b in self._buffers.values():
                    b.reset()

    def _check_silence(self) -> None:
        """Log once when a channel that was streaming goes quiet (a sensor or link gone), not every time."""
        now = time.monotonic()
        limit = self.config.limits.silent_after_s
        for key, ch in self.channels.items():
            if ch.last_rx is not None and not ch.silent and now - ch.last_rx > limit and not self._links_lost:
                ch.silent = True
                log.warning("%s: no blocks for %.0f s", key, now - ch.last_rx)
                self._sensor_alert(self.sensors.silent(key, now - ch.last_rx))

    def _check_links(self) -> None:
        """A zenoh session that connects somewhere and has lost every router/peer is degraded (zenoh
        reconnects by itself; this only reports it, on transitions), so silent channels are not blamed on
        their sensors while the network is down."""
        t = self.transport
        if t is None or not hasattr(t, "links") or not getattr(t.options, "connect", None):
            return
        try:
            lost = t.links() == 0
        except Exception:  # a closing session: the ingest loop deals with it
            return
        if lost and not self._links_lost:
            self.counters["transport_disconnects"] += 1
            self.state, self.last_error = "degraded", "zenoh: connected to no router or peer (reconnecting)"
            log.error("transport zenoh lost every router/peer: %s", self.config.transport.zenoh.get("connect"))
        elif not lost and self._links_lost:
            self.state = "running"
            for ch in self.channels.values():  # the outage is not the sensors' silence
                ch.last_rx = time.monotonic() if ch.last_rx is not None else None
            log.warning("transport zenoh reconnected")
        self._links_lost = lost

    def _sensor_alert(self, alert) -> None:
        if alert is not None:
            if alert.state != "ok":
                self.counters["sensor_faults"] += 1
            self.counters["alerts"] += 1
            self._publish_alert(alert)

    def _pump(self) -> None:
        t = self.transport
        last_check = time.monotonic()
        while not self._stop.is_set():
            if time.monotonic() - last_check >= 1.0:
                self._check_links()
                self._check_silence()
                last_check = time.monotonic()
            msg = t.recv(timeout=0.1)
            if msg is None:
                if t.finished:  # an MCAP replay that ran out
                    log.info("replay finished")
                    self.finished.set()
                    self._stop.wait()
                    return
                continue
            try:
                self.handle(msg.key, msg.payload)
            except Exception as exc:  # one message never kills ingest: counted, logged once
                self.counters["ingest_errors"] += 1
                self.last_error = f"ingest {msg.key}: {type(exc).__name__}: {exc}"
                if self.counters["ingest_errors"] == 1:
                    log.exception("ingest of %s failed (counted; further failures not logged)", msg.key)

    # ------------------------------------------------------------------ ingest
    def handle(self, key: str, payload: bytes) -> None:
        """Ingest one raw-block message (public so tests and replay can feed the daemon directly)."""
        self.counters["messages"] += 1
        try:
            header = wire.decode_header(payload)
        except wire.WireError as exc:
            self.counters["malformed"] += 1
            if self.counters["malformed"] == 1:
                log.warning("dropping malformed frame on %s: %s", key, exc)
            return
        if key in self._tacho_keys:
            self._push_tacho(key, payload, header)
            return
        bearing = self.by_key.get(key)
        if bearing is None:
            self.counters["unknown_keys"] += 1
            return
        ch = self.channels[key]
        problem = None
        if bearing.fs_hz is not None and header.fs != bearing.fs_hz:
            problem = f"block at {header.fs:g} Hz, configured {bearing.fs_hz:g} Hz (sample rate changed)"
        elif header.n > self.config.limits.max_block_samples:
            problem = f"block of {header.n} samples, limit {self.config.limits.max_block_samples}"
        else:
            try:
                samples = wire.decode_samples(payload, header)
            except wire.WireError as exc:  # float32 NaN/inf: the sensor chain's fault, not the link's
                problem = str(exc)
        if problem is not None:
            ch.rejected += 1
            if ch.rejected == 1:
                log.warning("%s: %s: rejected", key, problem)
            self._sensor_alert(self.sensors.bad_block(key, problem, header.t0_ns))
            return
        if ch.last_seq is not None:
            if header.seq > ch.last_seq + 1:
                ch.gaps += header.seq - ch.last_seq - 1
            elif header.seq <= ch.last_seq:
                if ch.last_t0_ns is not None and header.t0_ns <= ch.last_t0_ns:
                    # A repeated or late block: its time has passed (the window buffer moved on). Counted,
                    # recorded as received, not windowed; the sequence keeps its highest value.
                    ch.out_of_order += 1
                    self._record_raw(key, payload)
                    return
                ch.restarts += 1  # sequence back to the start, time forward: a restarted publisher
        ch.last_seq, ch.fs, ch.last_t0_ns = header.seq, header.fs, header.t0_ns
        ch.blocks += 1
        ch.last_rx = time.monotonic()
        if ch.silent:
            ch.silent = False
            log.info("%s: blocks again", key)
            self._sensor_alert(self.sensors.block(key, header.t0_ns))
        self._record_raw(key, payload)
        if self.foxglove_live is not None:
            self.foxglove_live.offer_raw(key, payload, header)
        if self.on_raw is not None:
            self.on_raw(key, payload)
        buf = self._buffers.get(key)
        if buf is None or buf.fs != header.fs:  # window length and hop are in samples: rebuilt at a new rate
            length = max(1, round(self._window_spec[0] * header.fs))
            hop = max(1, min(length, round(self._window_spec[1] * header.fs)))
            buf = self._buffers[key] = WindowBuffer(length, hop)
        axis = self._axes[key]
        for x, t0 in buf.push(samples, header.t0_ns, header.fs):
            order_key, index = key, ch.windows
            if self._order_globally:
                order_key, index = "", self._windows_cut
                self._windows_cut += 1
            ch.windows += 1
            try:
                item = Window(key, bearing, axis, x, header.fs, t0, index, order_key=order_key)
                if self.backpressure:
                    while not self._stop.is_set():
                        try:
                            self._queue.put(item, timeout=0.1)
                            break
                        except queue.Full:
                            continue
                else:
                    self._queue.put_nowait(item)
            except queue.Full:
                self.counters["windows_dropped"] += 1
                self._release(order_key, index, None, None)  # the hole must not hold back later windows
                if self.counters["windows_dropped"] == 1:
                    log.warning("analysis cannot keep up: dropping windows (counted in status)")

    def _record_raw(self, key: str, payload: bytes) -> None:
        if self.recorder is not None and self.config.recording.record_raw:
            try:
                self.recorder.write_raw(key, payload)
            except Exception as exc:  # the recorder degrades by itself on a full disk; anything else: counted
                self.counters["recording_errors"] += 1
                self.last_error = f"recording: {exc}"

    def _push_tacho(self, key: str, payload: bytes, header: wire.Header) -> None:
        """Keep the last window length of the tacho channel (low rate: a plain concatenate is fine)."""
        n = max(1, round(self._window_spec[0] * header.fs))
        prev = self._tacho.get(key)
        x = wire.decode(payload).samples
        if prev is not None and prev[1] == header.fs:
            x = np.concatenate([prev[0], x])[-n:]
        self._tacho[key] = (x, header.fs)
        if self.recorder is not None and self.config.recording.record_raw:
            self.recorder.write_raw(key, payload)

    # ------------------------------------------------------------------ analysis
    def shaft_hz(self, w: Window) -> float | None:
        """The shaft speed for a window from the bearing's speed source (None if not known yet).

        A tacho or tacholess estimate that fails falls back to the configured ``rpm``; the fallback is
        counted (``speed_fallbacks``) and logged once per channel, never silent.
        """
        s = w.bearing.speed
        # What the window's speed came from, published and recorded with its diagnosis ("speed").
        w.speed = {"source": s.source, "shaft_hz": s.rpm / 60.0 if s.rpm else None, "confidence": 1.0,
                   "fallback": False}
        if s.source == "fixed":
            return s.rpm / 60.0
        if s.source == "tacho":
            latest = self._tacho.get(s.tacho_key)
            if latest is not None:
                from monitor.dsp.speed import speed_from_tacho

                try:
                    prof = speed_from_tacho(latest[0], latest[1], pulses_per_rev=s.pulses_per_rev)
                    w.speed.update(shaft_hz=prof.mean_hz, confidence=float(np.mean(prof.confidence)))
                    return prof.mean_hz
                except BearingMonitorError as exc:
                    self._speed_fallback(w.key, f"tacho {s.tacho_key}: {exc}")
            else:
                self._speed_fallback(w.key, f"no tacho blocks on {s.tacho_key} yet")
            w.speed.update(confidence=None, fallback=True)
            return s.rpm / 60.0 if s.rpm else None
        from monitor.dsp.speed import estimate_speed

        nominal = s.rpm / 60.0
        lo = (s.rpm_min or s.rpm * 0.8) / 60.0
        hi = (s.rpm_max or s.rpm * 1.2) / 60.0
        tol = min(0.9, max(nominal - lo, hi - nominal) / nominal)
        # 0.25 s frames (4 Hz before interpolation), shorter for short windows: the tracker needs 2 frames
        frame_s = min(0.25, w.samples.shape[0] / w.fs / 2.0)
        try:
            prof = estimate_speed(w.samples, w.fs, nominal_hz=nominal, tolerance=tol, frame_s=frame_s)
            w.speed.update(shaft_hz=prof.mean_hz, confidence=float(np.mean(prof.confidence)))
            return prof.mean_hz
        except BearingMonitorError as exc:
            self._speed_fallback(w.key, f"tacholess estimate: {exc}")
            w.speed.update(confidence=None, fallback=True)
            return nominal

    def _speed_fallback(self, key: str, why: str) -> None:
        self.counters["speed_fallbacks"] += 1
        if key not in self._speed_warned:
            self._speed_warned.add(key)
            log.warning("%s: using the configured speed: %s", key, why)

    def _analysis_loop(self, slot: int) -> None:
        while True:
            item = self._queue.get()
            try:
                if item is _STOP or self._stop.is_set():
                    return
                self._analyse_window(item, slot)
            except Exception as exc:  # one bad window never kills the worker
                self._release(item.order_key, item.index, None, None)
                self.counters["analysis_errors"] += 1
                self.last_error = f"{type(exc).__name__}: {exc}"
                if self.counters["analysis_errors"] == 1 or not isinstance(exc, BearingMonitorError):
                    log.warning("analysis of %s failed: %s", item.key, self.last_error)
            finally:
                self._queue.task_done()

    def _analyse_window(self, w: Window, slot: int = 0) -> None:
        b = w.bearing
        shaft_hz = self.shaft_hz(w)
        if shaft_hz is None:
            raise BearingMonitorError(f"{w.key}: no shaft speed yet")
        # A speed given exactly (a fixed set point the machine holds, a tacho) is refined within ±2 %; an
        # estimated one is a nominal the true speed may lie ±8 % from (monitor.analysis.diagnosis, speed search).
        prov = {"key": w.key, "window_start_ns": w.t0_ns, "window_end_ns": w.t_end_ns, "units": b.units,
                "speed_search": SPEED_SEARCH[b.speed.source]}
        args = (self.analyse, w.samples, w.fs, b.bearing_geometry, shaft_hz, prov, b.units, b.iso20816,
                self._want_spectrum)
        if self._pool is not None:
            d, w.measures, w.spectrum = self._pool.run(slot, _analyse_and_measure, *args)
        else:
            d, w.measures, w.spectrum = _analyse_and_measure(*args)
        if w.speed is not None:
            w.speed["shaft_hz"] = shaft_hz
        self.counters["windows_analysed"] += 1
        self._release(w.order_key, w.index, w, d)

    def _release(self, key: str, index: int, w: Window | None, d: Any) -> None:
        """Hand results on in window order per ``key`` (a channel, or all windows of a replay), whichever
        worker finished first.

        With several analysis threads or processes, window k+1 may finish before window k; the alert state
        machine needs them in order (persistence counts consecutive windows). A dropped or failed window
        (``w is None``) fills its slot so that the windows after it are not held back.
        """
        with self._order_lock:
            if index < self._next_index.get(key, 0):  # already released (a failure while emitting it)
                return
            done = self._done.setdefault(key, {})
            done[index] = (w, d)
            nxt = self._next_index.get(key, 0)
            while nxt in done:
                ww, dd = done.pop(nxt)
                nxt += 1
                self._next_index[key] = nxt
                if ww is not None:
                    self._emit(ww, dd)

    def _emit(self, w: Window, d: Any) -> None:
        """Publish, record and print one window's diagnosis and feed the alert state machine."""
        b = w.bearing
        body = d.model_dump(mode="json") if hasattr(d, "model_dump") else dict(d)
        bearing_path = keys.bearing_prefix(self.site, b.machine, b.id)
        cond, limit_alerts, learned = self._condition(w, d, body, bearing_path)
        msg = {"bearing": b.id, "machine": b.machine, "site": self.site, "axis": w.axis, "key": w.key,
               "time": iso_time(w.t_end_ns), "window_start_ns": w.t0_ns, "window_end_ns": w.t_end_ns, **body,
               **cond}
        self.last_diagnosis[f"{bearing_path}/{w.axis}"] = {
            k: msg.get(k) for k in ("bearing", "axis", "time", "fault", "confidence", "severity", "shaft_hz")}
        self._publish(keys.diagnosis_key(self.site, b.machine, b.id), msg, w.t_end_ns, "bearing_monitor.Diagnosis")
        self._record_features(bearing_path, w, body)
        self._emit_spectrum(w)
        if self.on_event is not None:
            self.on_event("diagnosis", msg)
        self._sensor_alert(self.sensors.window(w.key, str(d.fault), str(getattr(d, "reason", "") or ""), w.t_end_ns))
        if w.key not in self.primary:
            return
        self.last_windows[bearing_path] = (w, body.get("shaft_hz_given") or body.get("shaft_hz"))
        alert = self.engine.update(bearing_path, verdict_from_diagnosis(d, w.t_end_ns))
        if alert is not None:
            self.counters["alerts"] += 1
            self._publish_alert(alert)
        for m in learned:
            self._publish(keys.limits_key(self.site, b.machine, b.id), m, w.t_end_ns, "bearing_monitor.Limit")
        for a in limit_alerts:
            self.counters["alerts"] += 1
            self.counters["limit_alerts"] += 1
            self._publish_alert(a)
        # A change of alert state or a new limit is written at once: a crash must not lose it (a restart
        # would raise the alarm again, or learn the baseline again from a bearing already degrading).
        self._state_changed(urgent=alert is not None or bool(learned) or bool(limit_alerts))

    def _condition(self, w: Window, d: Any, body: dict, bearing_path: str) -> tuple[dict, list[Alert], list[dict]]:
        """New keys of the diagnosis message (speed, overall/velocity RMS, ISO zone, fault probability, SNRs,
        operating state, limit levels) and, on the bearing's first axis, its limit alerts and learned limits."""
        m = w.measures or {}
        values = {"overall_rms": m.get("overall_rms"), "velocity_rms_mm_s": m.get("velocity_rms_mm_s"),
                  "fault_probability": None, **diagnosis_values(body)}
        # NaN (a velocity band above Nyquist, ...) is published as null: the messages stay strict JSON.
        fields: dict[str, Any] = {k: v if isinstance(v, (int, float)) and np.isfinite(v) else None
                                  for k, v in values.items() if k != "severity_index"}
        fields["velocity_band_hz"] = m.get("velocity_band_hz")
        iso = m.get("iso20816")
        fields["iso20816"] = iso
        fields["speed"] = w.speed
        if w.key not in self.primary or w.speed is None or not w.speed.get("shaft_hz"):
            return fields, [], []
        extra = {k: float(body[k]) for k in ("confidence", "shaft_hz") if isinstance(body.get(k), (int, float))}
        state, alerts, learned = self.conditions.window(
            bearing_path, values, w.speed["shaft_hz"] * 60.0, w.t_end_ns, judge=str(d.fault) != "unknown",
            zone=iso["zone"] if iso else None, trend_extra=extra)
        return {**fields, **state}, alerts, learned

    def _publish_alert(self, alert: Alert) -> None:
        key = keys.alert_key(self.site, alert.machine, alert.bearing)
        log.log(logging.WARNING if alert.state != "ok" else logging.INFO,
                "%s %s -> %s: %s (confidence %.2f)", key, alert.previous_state, alert.state, alert.fault,
                alert.confidence)
        self._publish(key, alert, alert.time_ns)
        self.recent_alerts.append({k: getattr(alert, k) for k in ("time_ns", "bearing", "fault", "state", "severity", "confidence")})
        if self.on_event is not None:
            self.on_event("alert", alert.model_dump(mode="json"))

    def _emit_spectrum(self, w: Window) -> None:
        """Record and serve the window's envelope spectrum (Foxglove's Plot panel draws it)."""
        if w.spectrum is None:
            return
        topic = keys.spectrum_key(w.key)
        if self.recorder is not None and self.config.recording.foxglove:
            from monitor.io.foxglove import spectrum_schema

            try:
                self.recorder.write_protobuf(topic, spectrum_schema(), w.spectrum, w.t_end_ns)
            except BearingMonitorError as exc:
                self.last_error = str(exc)
        if self.foxglove_live is not None:
            self.foxglove_live.offer_spectrum(w.key, w.spectrum, w.t_end_ns)

    def _publish(self, key: str, obj: Any, log_time_ns: int, schema: str | None = None) -> None:
        # Encoded only for a publisher (a replay without --publish has none; the recorder encodes its own).
        data = None
        if self.publisher is not None:
            data = _encode(obj)
        if self.foxglove_live is not None:
            data = data or _encode(obj)
            body = type(obj).model_json_schema() if hasattr(obj, "model_json_schema") else {"type": "object"}
            self.foxglove_live.offer_json(key, data, log_time_ns, schema or type(obj).__name__, body)
        if self.recorder is not None:
            try:
                self.recorder.write_json(key, obj, log_time_ns=log_time_ns, schema_name=schema)
            except BearingMonitorError as exc:
                self.last_error = str(exc)
        with self._pub_lock:
            pub = self.publisher
            if pub is None:
                return
            if data is None:  # a publisher (re)opened since the check above
                data = _encode(obj)
            try:
                pub.send(key, data)
            except TransportError as exc:
                self.counters["publish_errors"] += 1
                self.last_error = str(exc)

    def _record_features(self, bearing_path: str, w: Window, body: dict) -> None:
        """Scalars a viewer can plot over time (Foxglove/Lichtblick decode JSON with a JSON schema)."""
        if self.recorder is None:
            return
        probs = body.get("probabilities") or {}
        feats = {"axis": w.axis, "confidence": body.get("confidence"), "severity_index": body.get("severity_index"),
                 "shaft_hz": body.get("shaft_hz"), **{f"p_{k}": v for k, v in probs.items()}}
        try:
            self.recorder.write_json(f"{bearing_path}/features/{w.axis}", feats, log_time_ns=w.t_end_ns,
                                     schema_name="bearing_monitor.Features")
        except (BearingMonitorError, ValueError):
            pass

    # ------------------------------------------------------------------ status
    def status(self) -> dict[str, Any]:
        """What ``.../status`` answers and ``bearing-monitor status`` prints."""
        tstats = self.transport.stats.as_dict() if self.transport is not None else {}
        rec = None
        if self.recorder is not None:
            rec = {"enabled": True, "path": str(self.recorder.current_path) if self.recorder.current_path else None,
                   **{k: v for k, v in self.recorder.stats.as_dict().items()}}
        silent = sorted(k for k, c in self.channels.items() if c.silent)
        sensor_faults = self.sensors.snapshot()
        rec_degraded = rec is not None and rec.get("state") == "degraded"
        state = "degraded" if self.state == "running" and (silent or sensor_faults or rec_degraded) else self.state
        return {
            "gateway": self.config.gateway.id, "site": self.site, "state": state, "silent_channels": silent,
            "sensor_faults": sensor_faults,
            "uptime_s": round(time.monotonic() - self.started, 3), "transport": self.config.transport.kind,
            "blocks_in": sum(c.blocks for c in self.channels.values()),
            "blocks_dropped": tstats.get("dropped", 0) + sum(c.rejected for c in self.channels.values()),
            "sequence_gaps": sum(c.gaps for c in self.channels.values()),
            "channels": {k: {"bearing": c.bearing, "blocks": c.blocks, "gaps": c.gaps, "rejected": c.rejected,
                             "out_of_order": c.out_of_order, "restarts": c.restarts, "last_seq": c.last_seq, "fs": c.fs, "windows": c.windows}
                         for k, c in self.channels.items()},
            "counters": dict(self.counters), "analysis_queue": self._queue.qsize(), "transport_stats": tstats,
            "last_diagnosis": dict(self.last_diagnosis),
            "alerts": [s.model_dump(mode="json", exclude={"last_alert"}) for s in self.engine.snapshot()],
            "operating_limits": self.conditions.snapshot(),
            "recording": rec or {"enabled": False}, "last_error": self.last_error,
            "state_file": dict(self._state) if self.state_file is not None else {"enabled": False},
            "foxglove": self.foxglove_live.stats() if self.foxglove_live is not None else {"enabled": False},
        }

    def snapshot(self) -> dict[str, Any]:
        return self.status()


def run_until_signal(daemon: Daemon, duration_s: float | None = None) -> int:
    """Run a started daemon until SIGTERM/SIGINT (or ``duration_s``); systemd notify + watchdog if set up."""
    from monitor.gateway.service import StopSignal, SystemdNotifier

    stop = StopSignal().install()  # not a threading.Event: see StopSignal
    notifier = SystemdNotifier()
    try:
        daemon.wait_ready(timeout=5.0)
        notifier.ready(f"{daemon.state}: {len(daemon.by_key)} channels")
        notifier.start_watchdog(healthy=lambda: all(t.is_alive() for t in daemon._threads))
        deadline = None if duration_s is None else time.monotonic() + duration_s
        last_status = 0.0
        while not stop.is_set():
            remaining = None if deadline is None else deadline - time.monotonic()
            if remaining is not None and remaining <= 0:
                break
            stop.wait(0.5 if remaining is None else min(0.5, remaining))
            if time.monotonic() - last_status >= 5.0:  # `systemctl status` line; no need to flood systemd
                last_status = time.monotonic()
                notifier.status(f"{daemon.state}: {daemon.counters['windows_analysed']} windows, "
                                f"{daemon.counters['alerts']} alerts")
    finally:
        notifier.stopping()
        daemon.stop()
        notifier.close()
        stop.restore()
    return 0
