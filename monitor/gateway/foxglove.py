"""The live view (issue 18): the recording's Foxglove channels served over the Foxglove WebSocket protocol
(foxglove-sdk), so that an engineer connects Foxglove to the gateway (``ws://HOST:PORT``) and watches the
waveforms, the envelope spectra, the diagnoses and the alerts as they happen.

* Read-only: the server advertises no capability (no client publishing, services or parameters).
* Never in the way of ingest or analysis: the daemon's threads only check whether a viewer subscribed to
  the channel (a native call) and hand the message to a bounded queue (``foxglove.queue_messages``;
  full → dropped and counted); one thread of ours (``foxglove-live``) encodes the waveforms
  (`monitor.io.foxglove`) and logs them to the SDK, whose per-viewer queue
  (``foxglove.client_queue_messages``, the SDK's ``message_backlog_size``) drops a slow viewer's oldest
  messages rather than wait for it.
* Thinned: of each channel's blocks, at most ``foxglove.waveform_max_hz`` a second of block time go to the
  viewers (1 by default: the latest 0.1 s block, refreshed every second; the recording keeps every block).
  Measured (docs/streaming.md, "Foxglove"): each waveform sent took ~0.16 ms from the unpaced ingest
  (~0.09 ms of the daemon process's CPU: encoding, the SDK's framing and sending; the rest GIL hand-offs
  between our sender thread and the ingest thread), so a viewer of all 64 channels at the full 10
  blocks/s cost ~54 % of the unpaced ingest, at 1 a second ~6 %. Thinned in the ingest thread, before
  the hand-off: a thinned block costs a dict lookup and a comparison.
* Counted in ``status`` (`FoxgloveLive.stats`): viewers, subscriptions, messages sent, dropped (queue full)
  and thinned.
* Stopped by `monitor.gateway.daemon.Daemon.stop`: our thread is joined, then the server stops (issue 16: no
  thread of ours outlives the daemon). The SDK's own runtime threads call Python only for the
  subscription callbacks, which do nothing but count under a lock, and foxglove-sdk shuts its runtime
  down at interpreter exit itself (an ``atexit`` hook of the package).
"""
from __future__ import annotations

import json
import logging
import queue
import threading
from typing import Any

from monitor import keys
from monitor.io import foxglove as messages

log = logging.getLogger("bearing_monitor.foxglove")
_STOP = object()


class _Subscriptions:
    """The SDK's `ServerListener`: which viewer subscribed to which channel (called from the SDK's threads:
    it only counts, under a lock, and never raises)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._by_client: dict[int, set[int]] = {}

    def on_subscribe(self, client, channel) -> None:
        with self._lock:
            self._by_client.setdefault(client.id, set()).add(channel.id)

    def on_unsubscribe(self, client, channel) -> None:
        with self._lock:
            subs = self._by_client.get(client.id)
            if subs is not None:
                subs.discard(channel.id)
                if not subs:
                    del self._by_client[client.id]

    def counts(self) -> tuple[int, int]:
        with self._lock:
            return len(self._by_client), sum(len(s) for s in self._by_client.values())


class FoxgloveLive:
    """The Foxglove WebSocket server of one daemon.

    Parameters
    ----------
    host, port : where to listen (port 0: any free port; `port` tells which after `start`).
    raw_keys : the raw-block keys whose waveform and envelope-spectrum channels are advertised.
    json_channels : topic -> (schema name, JSON schema) of the JSON channels to advertise from the start
        (each bearing's diagnosis and alert); others appear with their first message.
    name : the server name a viewer shows.
    queue_messages, client_queue_messages : the bounds above (config ``[foxglove]``).
    waveform_max_hz : waveforms a second per channel, in block time (``t0``), at most; the others are
        thinned (counted).
    """

    def __init__(self, host: str, port: int, raw_keys, *, json_channels: dict | None = None,
                 name: str = "bearing-monitor", queue_messages: int = 1024, client_queue_messages: int = 256,
                 waveform_max_hz: float = 1.0) -> None:
        if not waveform_max_hz > 0:
            raise ValueError(f"waveform_max_hz must be > 0, got {waveform_max_hz!r}")
        self.host, self.requested_port, self.name = host, port, name
        self.raw_keys = list(raw_keys)
        self.json_channels = dict(json_channels or {})
        # parsed once: the ingest looks its waveform channel up per block
        self._waveform_topic = {k: keys.waveform_key(k) for k in self.raw_keys}
        self.client_queue_messages = client_queue_messages
        self.waveform_max_hz = waveform_max_hz
        # a block starting less than this after the last one sent is thinned (1 ms slack: t0 rounding)
        self._waveform_period_ns = round(1e9 / waveform_max_hz) - 1_000_000
        self._last_sent_t0: dict[str, int] = {}  # raw key -> t0 of its last block handed to the sender
        self._queue: queue.Queue = queue.Queue(queue_messages)
        self._channels: dict[str, Any] = {}
        self._lock = threading.Lock()  # channel creation from the analysis threads
        self._subs = _Subscriptions()
        self._server = None
        self._context = None
        self._thread: threading.Thread | None = None
        self.sent = self.dropped = self.errors = self.thinned = 0
        self.port: int | None = None
        self._stopped = False  # a window still in an analysis thread at stop is not offered any more

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> "FoxgloveLive":
        """Listen (an `OSError` if the address cannot be bound) and advertise the waveform and spectrum
        channels of every raw key and the JSON channels given. All at once, before any viewer connects: a
        viewer that subscribed at once to a channel advertised while it was connected was refused by the
        SDK now and then ("unknown channel")."""
        import foxglove

        self._context = foxglove.Context()  # this daemon's channels only (not the SDK's global context)
        try:
            self._server = foxglove.start_server(
                name=self.name, host=self.host, port=self.requested_port, capabilities=[],
                server_listener=self._subs, context=self._context,
                message_backlog_size=self.client_queue_messages)
        except RuntimeError as exc:  # the SDK reports a bind failure as a RuntimeError
            raise OSError(str(exc)) from None
        self.port = self._server.port
        wave, spec = messages.waveform_schema(), messages.spectrum_schema()
        for key in self.raw_keys:
            self._channel(self._waveform_topic[key], wave)
            self._channel(keys.spectrum_key(key), spec)
        for topic, schema in self.json_channels.items():
            self._channel(topic, schema)
        self._thread = threading.Thread(target=self._loop, name="foxglove-live", daemon=True)
        self._thread.start()
        return self

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def stop(self) -> None:
        """Join our sender thread, then stop the server (idempotent)."""
        self._stopped = True
        if self._thread is not None:
            while True:  # make room for the sentinel: what is still queued is not sent anyway
                try:
                    self._queue.put_nowait(_STOP)
                    break
                except queue.Full:
                    try:
                        self._queue.get_nowait()
                    except queue.Empty:
                        pass
            self._thread.join()
            self._thread = None
        if self._server is not None:
            self._server.stop()
            self._server = None
        for ch in self._channels.values():
            ch.close()
        self._channels.clear()

    # ------------------------------------------------------------------ channels
    def _channel(self, topic: str, schema: Any):
        """The channel of ``topic``, created on first use: protobuf with a `monitor.io.foxglove.Schema`, or
        JSON with a JSON schema (a dict)."""
        ch = self._channels.get(topic)
        if ch is not None:
            return ch
        import foxglove

        with self._lock:
            ch = self._channels.get(topic)
            if ch is None:
                if isinstance(schema, messages.Schema):
                    ch = foxglove.Channel(topic, message_encoding=schema.encoding, context=self._context,
                                          schema=foxglove.Schema(name=schema.name, encoding=schema.encoding,
                                                                 data=schema.data))
                else:
                    name, body = schema
                    ch = foxglove.Channel(topic, message_encoding="json", context=self._context,
                                          schema=foxglove.Schema(name=name, encoding="jsonschema",
                                                                 data=json.dumps(body).encode()))
                self._channels[topic] = ch
        return ch

    def _offer(self, item: tuple) -> None:
        if self._stopped:
            return
        try:
            self._queue.put_nowait(item)
        except queue.Full:
            self.dropped += 1

    def offer_raw(self, key: str, payload: bytes, header) -> None:
        """A raw block (from the ingest thread): queued for its waveform channel if a viewer subscribed and
        the channel's last block sent started at least 1 / ``waveform_max_hz`` before it (else thinned)."""
        ch = self._channels.get(self._waveform_topic.get(key, ""))
        if ch is None or not ch.has_sinks():
            return
        last = self._last_sent_t0.get(key)
        # a t0 before the last one sent (a restarted publisher, a replay from the start) starts afresh
        if last is not None and 0 <= header.t0_ns - last < self._waveform_period_ns:
            self.thinned += 1
            return
        self._last_sent_t0[key] = header.t0_ns
        self._offer((ch, None, payload, header))

    def offer_spectrum(self, key: str, data: bytes, log_time_ns: int) -> None:
        """A window's encoded envelope spectrum (from an analysis thread)."""
        ch = self._channels.get(keys.spectrum_key(key))
        if ch is not None and ch.has_sinks():
            self._offer((ch, data, None, log_time_ns))

    def offer_json(self, topic: str, data: bytes, log_time_ns: int, schema_name: str, schema: dict) -> None:
        """A diagnosis, alert... as the recorder writes it: JSON with its JSON schema."""
        if self._stopped:
            return
        ch = self._channel(topic, (schema_name, schema))
        if ch.has_sinks():
            self._offer((ch, data, None, log_time_ns))

    def _loop(self) -> None:
        while True:
            item = self._queue.get()
            if item is _STOP:
                return
            ch, data, payload, t = item
            try:
                if data is None:  # a raw block: encoded here, off the ingest thread
                    data, t = messages.waveform_message(payload, t), t.t0_ns
                ch.log(data, log_time=t)
                self.sent += 1
            except Exception as exc:  # a closed channel at shutdown, a viewer gone: never kills the view
                self.errors += 1
                if self.errors == 1:
                    log.warning("foxglove live view: %s: %s (counted; not logged again)", type(exc).__name__, exc)

    # ------------------------------------------------------------------ status
    def stats(self) -> dict[str, Any]:
        clients, subscriptions = self._subs.counts()
        return {"enabled": True, "url": self.url, "clients": clients, "subscriptions": subscriptions,
                "messages_sent": self.sent, "messages_dropped": self.dropped, "errors": self.errors,
                "waveforms_thinned": self.thinned, "waveform_max_hz": self.waveform_max_hz,
                "queue": self._queue.qsize(), "queue_max": self._queue.maxsize,
                "client_queue_messages": self.client_queue_messages}


def parse_address(text: str, default_host: str = "127.0.0.1") -> tuple[str, int]:
    """``[HOST:]PORT`` → (host, port); an `InputError` naming the problem otherwise (the CLI: one line, exit 2).
    IPv6 hosts in brackets: ``[::1]:8765``."""
    import ipaddress

    from simulator.errors import InputError

    s = str(text).strip()
    host, sep, port_text = s.rpartition(":")
    if not sep:
        host, port_text = default_host, s
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    if not host:
        raise InputError(f"--foxglove {text!r}: no host before ':' (give PORT or HOST:PORT)")
    try:
        port = int(port_text)
    except ValueError:
        raise InputError(f"--foxglove {text!r}: port {port_text!r} is not a number (give PORT or HOST:PORT)") from None
    if not 0 <= port <= 65535:
        raise InputError(f"--foxglove {text!r}: port {port} is not in 0-65535")
    if host != "localhost":
        try:
            ipaddress.ip_address(host)
        except ValueError:
            raise InputError(f"--foxglove {text!r}: host {host!r} is not an IP address or localhost") from None
    return host, port
