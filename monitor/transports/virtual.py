"""In-process transport: real code that every test runs on (python-can's ``virtual`` interface is the model).

Transports opened on the same ``channel`` name in one process see each other's messages: `send` offers a
message to every other member whose subscriptions match the key (to itself too with ``receive_own``).
A full inbox drops and counts (`TransportStats.dropped`), exactly like the network backends.
"""
from __future__ import annotations

import threading
import time

from pydantic import Field

from monitor.keys import key_matches
from monitor.transports.base import Inbox, Message, Transport, TransportOptions

_channels: dict[str, list["VirtualTransport"]] = {}
_channels_lock = threading.Lock()


class VirtualOptions(TransportOptions):
    channel: str = Field("default", min_length=1, description="transports on the same name are connected")
    queue_size: int = Field(4096, ge=1, le=1_000_000, description="inbox capacity in messages")
    receive_own: bool = False


class VirtualTransport(Transport):
    kind = "virtual"
    Options = VirtualOptions
    options: VirtualOptions

    def _open(self) -> None:
        self._inbox = Inbox(self.options.queue_size, self.stats)
        self._exprs: list[str] = []
        with _channels_lock:
            _channels.setdefault(self.options.channel, []).append(self)

    def _subscribe(self, key_expr: str) -> None:
        self._exprs.append(key_expr)

    def _wants(self, key: str) -> bool:
        return any(key_matches(e, key) for e in self._exprs)

    def _send(self, key: str, payload: bytes, timeout: float | None) -> None:
        with _channels_lock:
            members = list(_channels.get(self.options.channel, ()))
        now = time.time_ns()
        for m in members:
            if (m is not self or self.options.receive_own) and not m.closed and m._wants(key):
                m._inbox.offer(Message(key, payload, now))

    def _recv(self, timeout: float) -> Message | None:
        return self._inbox.get(timeout)

    def wait_ready(self, key: str, timeout: float = 5.0) -> bool:
        with _channels_lock:
            members = list(_channels.get(self.options.channel, ()))
        return any(m is not self and m._wants(key) for m in members)

    def _close(self) -> None:
        with _channels_lock:
            members = _channels.get(self.options.channel, [])
            if self in members:
                members.remove(self)
            if not members:
                _channels.pop(self.options.channel, None)
