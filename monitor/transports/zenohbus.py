"""Zenoh transport (eclipse-zenoh 1.x): peer, client, or router, endpoints from config, no multicast scouting.

FIELD_NOTES, all of which bit on this machine and shape this file:

* received samples and queries only get copied into a bounded `Inbox` (or answered from memory) and
  what does not fit is counted; analysing on the receiving side stalls BLOCK publishers and gets the
  link closed;
* no Python callback is handed to zenoh (issue 16). zenoh-python runs each one on a ``threading.Thread``
  it starts itself and never joins, a daemon thread whenever the declaring thread is one (the daemon
  declares from its ingest thread). After ``session.close()`` that thread still has to wake up in native
  code and return; when the interpreter is finalising by then, CPython ends it with ``pthread_exit``, the
  forced unwind meets pyo3's ``catch_unwind`` and glibc aborts the process: "FATAL: exception not
  rethrown", exit -6 (1 to 2 in 20 ``replay --publish`` exits under load; a core dump shows the
  status queryable's thread in ``python_callback<Query>`` while the main thread is in ``Py_FinalizeEx``). Instead every subscriber and queryable gets a zenoh
  FIFO channel and a receiving thread of ours, and `shutdown` closes in order: publishers, subscribers,
  queryables, liveliness tokens, the session, then joins the receiving threads, which end when their
  channels close. An ``atexit`` hook does the same for a transport left open; it runs before the
  interpreter finalises, so no thread of ours is ever inside zenoh then;
* a peer with nothing to listen on or connect to opens anyway and silently drops every put: refused here
  at start-up, like a client without ``connect``;
* payloads are bytes; timestamps travel in the wire header (``z_serialize(int)`` is 32-bit).

Besides the `Transport` API, zenoh offers what the daemon needs for late joiners and liveness:
`declare_queryable`, `query`, `declare_token`, and `alive`.
"""
from __future__ import annotations

import atexit
import json
import re
import threading
import time
from typing import Callable, Literal

from pydantic import Field, field_validator, model_validator

from monitor.transports.base import Inbox, Message, Transport, TransportOperationError, TransportOptions

_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream)/\S+$")
_log_initialised = False
#: Capacity of the zenoh channel between the network thread and a receiving thread: that of zenoh's own
#: ``DefaultHandler``, which its Python callbacks use too. The receiving thread only moves items on (into
#: the `Inbox`, which counts what it drops), so the channel stays near empty.
_HANDOFF_ITEMS = 256
#: How long `shutdown` waits for each receiving thread once its channel is closed (they end in well under
#: a millisecond; the bound only keeps a wedged zenoh from hanging the exit).
_RECEIVER_JOIN_S = 5.0


class ZenohTls(TransportOptions):
    """TLS of a zenoh session (`monitor.transports.zenoh_security.tls_link_config`): PEM files, checked at
    start-up."""

    ca: str = Field(..., min_length=1, description="CA certificate both ends trust (PEM)")
    cert: str | None = Field(None, description="this end's certificate (PEM); needed with mutual TLS or to listen")
    key: str | None = Field(None, description="this end's private key (PEM)")
    mutual: bool = Field(True, description="both ends present certificates (mTLS: gateways are identified by CN)")
    verify_name: bool = Field(True, description="check the server certificate's name against the endpoint host")

    def link_config(self, *, listen: bool, connect: bool) -> dict:
        """The ``transport/link/tls`` object; certificates for the listening and/or the connecting side."""
        from monitor.transports.zenoh_security import tls_link_config

        out: dict = {}
        for side, wanted in (("listen", listen), ("connect", connect or not listen)):
            if wanted:
                out.update(tls_link_config(ca=self.ca, cert=self.cert, key=self.key, listen=side == "listen",
                                           mutual=self.mutual, verify_name=self.verify_name))
        return out


class ZenohOptions(TransportOptions):
    mode: Literal["peer", "client", "router"] = "peer"
    listen: list[str] = Field(default_factory=list, description="endpoints to listen on, e.g. tcp/127.0.0.1:7447")
    connect: list[str] = Field(default_factory=list, description="endpoints to connect to")
    multicast_scouting: bool = Field(False, description="UDP multicast discovery; off: endpoints are explicit")
    queue_size: int = Field(4096, ge=1, le=1_000_000, description="subscriber inbox capacity in messages")
    congestion: Literal["block", "drop"] = Field(
        "block", description="publisher congestion control: block keeps every block when the link is slow")
    express: bool = Field(False, description="send at once instead of batching (lower latency, more packets)")
    tls: ZenohTls | None = Field(None, description="TLS for tls/ endpoints (mutual by default)")
    shared_memory: bool = Field(
        False, description="zenoh shared-memory transport between processes of one host. Off: with it on "
                           "(zenoh 1.10's default) every new connection from a restarted publisher process "
                           "maps ~19 MB that is never released (measured: RSS +19 MB per reconnect, flat "
                           "with it off); TCP on loopback carries ~50k blocks/s, far above a gateway's load")

    @field_validator("listen", "connect")
    @classmethod
    def _endpoints(cls, value: list[str]) -> list[str]:
        for ep in value:
            if not _ENDPOINT.match(ep):
                raise ValueError(f"endpoint {ep!r} is not of the form tcp/HOST:PORT (or udp/, tls/, quic/, ws/)")
        return value

    @model_validator(mode="after")
    def _reachable(self) -> "ZenohOptions":
        if self.mode == "client" and not self.connect:
            raise ValueError("a client needs at least one 'connect' endpoint (a router or peer)")
        if self.mode in ("peer", "router") and not (self.listen or self.connect or self.multicast_scouting):
            raise ValueError(f"a {self.mode} with no 'listen' or 'connect' endpoint and no multicast scouting "
                             "reaches nobody (zenoh would open and silently drop every put)")
        uses_tls = any(ep.startswith("tls/") for ep in self.listen + self.connect)
        if uses_tls and self.tls is None:
            raise ValueError("tls/ endpoints need a 'tls' table (ca, cert, key)")
        if self.tls is not None:
            try:  # fail fast at start-up: missing PEM files, a listener without its certificate
                self.tls.link_config(listen=bool(self.listen), connect=bool(self.connect))
            except Exception as exc:
                raise ValueError(f"tls: {exc}") from None
        return self


def zenoh_config(options: ZenohOptions):
    """The `zenoh.Config` for ``options`` (values go in as JSON5, FIELD_NOTES: ``json.dumps``)."""
    import zenoh

    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(options.mode))
    cfg.insert_json5("scouting/multicast/enabled", json.dumps(options.multicast_scouting))
    cfg.insert_json5("listen/endpoints", json.dumps(options.listen))
    cfg.insert_json5("connect/endpoints", json.dumps(options.connect))
    cfg.insert_json5("transport/shared_memory/enabled", json.dumps(options.shared_memory))
    if options.tls is not None:
        tls = options.tls.link_config(listen=bool(options.listen), connect=bool(options.connect))
        cfg.insert_json5("transport/link/tls", json.dumps(tls))
    return cfg


class ZenohTransport(Transport):
    kind = "zenoh"
    Options = ZenohOptions
    options: ZenohOptions

    def _open(self) -> None:
        import zenoh

        global _log_initialised
        if not _log_initialised:
            zenoh.init_log_from_env_or("error")
            _log_initialised = True
        self._zenoh = zenoh
        self._inbox = Inbox(self.options.queue_size, self.stats)
        self._publishers: dict[str, object] = {}
        self._publishers_lock = threading.Lock()
        # Declared entities by kind, undeclared in this order by `_close`, and the receiving threads.
        self._subscribers: list[object] = []
        self._queryables: list[object] = []
        self._tokens: list[object] = []
        self._receivers: list[threading.Thread] = []
        self._congestion = (zenoh.CongestionControl.BLOCK if self.options.congestion == "block"
                            else zenoh.CongestionControl.DROP)
        self.session = zenoh.open(zenoh_config(self.options))
        atexit.register(self.shutdown)

    def _receive(self, name: str, handler, handle: Callable) -> None:
        """Start the thread that takes items off ``handler`` (a zenoh channel) and gives each to ``handle``.

        Daemon, so a transport nobody shut down cannot hang the exit; `_close` (or the ``atexit`` hook,
        which runs before the interpreter finalises) joins it. ``recv`` is called on the channel's
        handler, not on the subscriber or queryable: pyo3 keeps the object borrowed while ``recv`` blocks,
        and ``undeclare`` on a borrowed object fails ("Already borrowed").
        """
        def loop() -> None:
            while True:
                try:
                    item = handler.recv()
                except Exception:  # "channel is empty and closed": undeclared, or the session closed
                    return
                try:
                    handle(item)
                except Exception:  # one bad item never ends the thread (handle reports its own errors)
                    pass
                del item  # a Query sends its final reply when released: now, not at the next one

        t = threading.Thread(target=loop, name=f"zenoh-rx {name}", daemon=True)
        t.start()
        self._receivers.append(t)

    def _on_sample(self, sample) -> None:
        # Copy and enqueue only, never block (see module docstring).
        self._inbox.offer(Message(str(sample.key_expr), sample.payload.to_bytes(), time.time_ns()))

    def _subscribe(self, key_expr: str) -> None:
        sub = self.session.declare_subscriber(key_expr, self._zenoh.handlers.FifoChannel(_HANDOFF_ITEMS))
        self._subscribers.append(sub)
        self._receive(key_expr, sub.handler, self._on_sample)

    def _publisher(self, key: str):
        pub = self._publishers.get(key)
        if pub is None:
            with self._publishers_lock:  # the daemon sends from several threads: one publisher per key
                pub = self._publishers.get(key)
                if pub is None:
                    pub = self.session.declare_publisher(key, congestion_control=self._congestion,
                                                         express=self.options.express)
                    self._publishers[key] = pub
        return pub

    def _send(self, key: str, payload: bytes, timeout: float | None) -> None:
        # zenoh's put has no timeout: with congestion "block" it waits for the link; "drop" never waits.
        try:
            self._publisher(key).put(payload)
        except self._zenoh.ZError as exc:
            raise TransportOperationError(f"zenoh put on {key}: {exc}") from exc

    def _recv(self, timeout: float) -> Message | None:
        return self._inbox.get(timeout)

    def wait_ready(self, key: str, timeout: float = 5.0) -> bool:
        """Wait until a subscriber matches ``key`` (``matching_status`` is always truthy: use ``.matching``)."""
        self._check_open()
        pub = self._publisher(key)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if pub.matching_status.matching:
                return True
            time.sleep(0.01)
        return bool(pub.matching_status.matching)

    # -- zenoh-only services used by the daemon and the CLI
    def declare_queryable(self, key: str, answer: Callable[[], bytes]) -> None:
        """Answer queries on ``key`` with ``answer()`` (called on a receiving thread: keep it cheap)."""
        self._check_open()

        def on_query(query) -> None:
            try:
                query.reply(key, answer())
            except Exception as exc:  # a failing answer must not end the receiving thread
                try:
                    query.reply_err(f"{type(exc).__name__}: {exc}")
                except Exception:  # the session is closing: nobody to tell
                    pass

        q = self.session.declare_queryable(key, self._zenoh.handlers.FifoChannel(_HANDOFF_ITEMS))
        self._queryables.append(q)
        self._receive(key, q.handler, on_query)

    def query(self, selector: str, timeout: float = 2.0) -> list[tuple[str, bytes]]:
        """Ask every queryable matching ``selector``; (key, payload) of each successful reply."""
        self._check_open()
        out = []
        for reply in self.session.get(selector, timeout=timeout):
            if reply.ok is not None:
                out.append((str(reply.ok.key_expr), reply.ok.payload.to_bytes()))
        return out

    def declare_token(self, key: str) -> None:
        """A liveliness token on ``key``: subscribers see it vanish within ms when this process dies."""
        self._check_open()
        self._tokens.append(self.session.liveliness().declare_token(key))

    def alive(self, key_expr: str, timeout: float = 2.0) -> list[str]:
        """Keys of the liveliness tokens currently matching ``key_expr``."""
        self._check_open()
        return [str(r.ok.key_expr) for r in self.session.liveliness().get(key_expr, timeout=timeout)
                if r.ok is not None]

    def links(self) -> int:
        """Routers and peers this session is connected to now (zenoh reconnects by itself after a loss)."""
        self._check_open()
        info = self.session.info
        return len(list(info.routers_zid())) + len(list(info.peers_zid()))

    def _close(self) -> None:
        """Undeclare publishers, subscribers, queryables and liveliness tokens, close the session, and
        join the receiving threads (their channels are closed by then), in that order: when this returns,
        no thread of ours is inside zenoh's native code (module docstring)."""
        atexit.unregister(self.shutdown)
        with self._publishers_lock:
            publishers = list(self._publishers.values())
            self._publishers.clear()
        for entity in (*publishers, *self._subscribers, *self._queryables, *self._tokens):
            try:
                entity.undeclare()
            except Exception:  # in use by a put at this moment, or closed already: the session close below
                pass           # undeclares it
        try:
            self.session.close()
        except Exception:  # closed already
            pass
        me = threading.current_thread()
        for t in self._receivers:
            if t is not me:
                t.join(_RECEIVER_JOIN_S)
        self._subscribers.clear()
        self._queryables.clear()
        self._tokens.clear()
        self._receivers.clear()
