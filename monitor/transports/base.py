"""The transport interface, modelled on python-can's ``BusABC`` (CONVENTIONS.md).

One base class does the shared work: options validated once at start-up (a pydantic model per backend,
``extra="forbid"``), key checks, timeouts and deadlines, iteration, the context manager, counters, and an
idempotent `Transport.shutdown`. A backend overrides a few private hooks: ``_open``, ``_subscribe``,
``_send``, ``_recv`` and ``_close``.

A transport moves `Message` s: a concrete key (DESIGN.md keys, `monitor.keys`) and opaque payload bytes
(raw blocks in the `monitor.wire` format, or JSON). Everything above the transport (daemon, recorder, rig)
is the same whatever the backend.

Exceptions: `TransportError` → `TransportInitError` (bad options, cannot open), `TransportOperationError`
(a send/receive that failed), `TransportTimeoutError` (a send that could not complete in time). They derive
from `BearingMonitorError`, so the CLI prints one line for them.
"""
from __future__ import annotations

import math
import threading
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, ClassVar, Iterator, Mapping

from pydantic import BaseModel, ConfigDict, ValidationError

from monitor.keys import validate_key_expr
from simulator.errors import BearingMonitorError

# recv(timeout=None) waits forever, in slices this long so that shutdown() from another thread ends it.
_WAIT_SLICE_S = 0.1


class TransportError(BearingMonitorError):
    """Base of every transport error."""


class TransportInitError(TransportError):
    """Options that do not validate, or a transport that cannot be opened."""


class TransportOperationError(TransportError):
    """A send or receive that failed (closed transport, unsupported operation, backend failure)."""


class TransportTimeoutError(TransportError):
    """A send that could not complete within its timeout."""


class TransportOptions(BaseModel):
    """Base of the backends' option models: unknown options are an error, not ignored."""

    model_config = ConfigDict(extra="forbid", frozen=True)


@dataclass(frozen=True)
class Message:
    """One received message: the concrete key, the payload bytes, and the local receive time (ns, epoch)."""

    key: str
    payload: bytes
    recv_ns: int = 0


@dataclass
class TransportStats:
    """Monotonic counters of a transport; `dropped` counts what a full inbox refused (never silent)."""

    sent: int = 0
    received: int = 0
    dropped: int = 0
    malformed: int = 0
    extra: dict[str, int] = field(default_factory=dict)

    def as_dict(self) -> dict[str, int]:
        return {"sent": self.sent, "received": self.received, "dropped": self.dropped,
                "malformed": self.malformed, **self.extra}


def format_validation_error(kind: str, exc: ValidationError) -> str:
    """One line naming every offending option: ``zenoh transport: option 'mode': Input should be ...``."""
    parts = []
    for err in exc.errors():
        loc = ".".join(str(p) for p in err["loc"]) or "(options)"
        parts.append(f"option {loc!r}: {err['msg']}")
    return f"{kind} transport: " + "; ".join(parts)


class Transport(ABC):
    """A message transport: `send` / `recv` keyed payloads, `subscribe` to key expressions.

    Parameters
    ----------
    options : mapping or the backend's `Options` model, optional
    **kwargs
        Options as keywords (merged over ``options``).

    Use as a context manager (``with make_transport("zenoh", ...) as t:``) or call `shutdown` yourself;
    shutting down twice is harmless. Iterating yields messages until the transport is shut down.
    """

    kind: ClassVar[str] = "abstract"
    Options: ClassVar[type[TransportOptions]] = TransportOptions
    #: True once a finite source (an MCAP replay) has delivered its last message: `recv` then returns None
    #: at once instead of waiting out its timeout. Live transports never finish.
    finished: bool = False

    def __init__(self, options: Mapping[str, Any] | TransportOptions | None = None, **kwargs: Any) -> None:
        self._closed = True  # until _open succeeds, so shutdown() of a half-built transport is a no-op
        self._lock = threading.Lock()
        self.stats = TransportStats()
        self.subscriptions: list[str] = []
        if isinstance(options, TransportOptions):
            options = options.model_dump()
        merged = {**(options or {}), **kwargs}
        try:
            self.options = self.Options.model_validate(merged)
        except ValidationError as exc:
            raise TransportInitError(format_validation_error(self.kind, exc)) from None
        try:
            self._open()
        except TransportError:
            raise
        except Exception as exc:  # a backend's own exception at open becomes ours, with the cause kept
            raise TransportInitError(f"{self.kind} transport: cannot open: {exc}") from exc
        self._closed = False

    # -- hooks for backends
    @abstractmethod
    def _open(self) -> None: ...

    @abstractmethod
    def _subscribe(self, key_expr: str) -> None: ...

    @abstractmethod
    def _send(self, key: str, payload: bytes, timeout: float | None) -> None: ...

    @abstractmethod
    def _recv(self, timeout: float) -> Message | None:
        """Wait at most ``timeout`` s (0 = poll) for one message; None if none arrived in time."""

    @abstractmethod
    def _close(self) -> None: ...

    # -- public API
    @property
    def closed(self) -> bool:
        return self._closed

    def _check_open(self) -> None:
        if self._closed:
            raise TransportOperationError(f"{self.kind} transport is shut down")

    def subscribe(self, key_expr: str) -> None:
        """Receive messages whose key matches ``key_expr`` (``*`` one chunk, ``**`` any chunks)."""
        self._check_open()
        validate_key_expr(key_expr)
        self._subscribe(key_expr)
        self.subscriptions.append(key_expr)

    def send(self, key: str, payload: bytes | bytearray | memoryview, timeout: float | None = None) -> None:
        """Send ``payload`` under the concrete ``key``; raise `TransportTimeoutError` if it cannot go in time."""
        self._check_open()
        if "*" in key:
            raise TransportOperationError(f"cannot send on a wildcard key {key!r}")
        validate_key_expr(key)
        if timeout is not None and not (math.isfinite(timeout) and timeout >= 0):
            raise TransportOperationError(f"timeout must be >= 0 s or None, got {timeout!r}")
        self._send(key, bytes(payload), timeout)
        self.stats.sent += 1

    def recv(self, timeout: float | None = None) -> Message | None:
        """The next message, waiting at most ``timeout`` s (None: until one arrives or shutdown; 0: poll)."""
        self._check_open()
        if timeout is not None and not (math.isfinite(timeout) and timeout >= 0):
            raise TransportOperationError(f"timeout must be >= 0 s or None, got {timeout!r}")
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self._closed:
            remaining = _WAIT_SLICE_S if deadline is None else max(0.0, deadline - time.monotonic())
            msg = self._recv(min(remaining, _WAIT_SLICE_S) if deadline is None else remaining)
            if msg is not None:
                self.stats.received += 1
                return msg
            # An ended source has nothing to wait for (replay: spinning on it until the timeout cost up to
            # 0.1 s of CPU at the end of every recording).
            if self.finished or (deadline is not None and time.monotonic() >= deadline):
                return None
        return None

    def wait_ready(self, key: str, timeout: float = 5.0) -> bool:
        """Wait until someone can receive on ``key`` (zenoh: a matching subscriber); True if so.

        Backends without such a notion return True at once.
        """
        return True

    def __iter__(self) -> Iterator[Message]:
        while not self._closed:
            msg = self.recv(timeout=_WAIT_SLICE_S)
            if msg is not None:
                yield msg

    def shutdown(self) -> None:
        """Release the backend; idempotent and safe from any thread."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._close()

    def __enter__(self) -> "Transport":
        return self

    def __exit__(self, *exc: object) -> None:
        self.shutdown()

    def __repr__(self) -> str:
        state = "closed" if self._closed else "open"
        return f"<{type(self).__name__} {self.kind} {state}>"


class SequenceChecker:
    """Per-key sequence bookkeeping: gaps (lost blocks), repeats and reordering.

    `check(key, seq)` returns the number of blocks missing before ``seq`` (0 when in order). A ``seq`` at or
    below the last one counts as ``out_of_order`` and returns 0 (it is a duplicate or a restarted sender).
    """

    def __init__(self) -> None:
        self.last: dict[str, int] = {}
        self.gaps: dict[str, int] = {}
        self.out_of_order: dict[str, int] = {}

    def check(self, key: str, seq: int) -> int:
        last = self.last.get(key)
        self.last[key] = seq
        if last is None:
            return 0
        if seq <= last:
            self.out_of_order[key] = self.out_of_order.get(key, 0) + 1
            return 0
        missing = seq - last - 1
        if missing:
            self.gaps[key] = self.gaps.get(key, 0) + missing
        return missing

    @property
    def total_gaps(self) -> int:
        return sum(self.gaps.values())


class Inbox:
    """A bounded FIFO between a network thread and the consumer: `offer` never blocks, it drops and counts.

    FIELD_NOTES: a subscriber that blocks the network thread stalls a BLOCK publisher in another process and
    the link is closed after 5 s; so the callback side only ever enqueues, and what does not fit is counted.
    """

    def __init__(self, maxsize: int, stats: TransportStats) -> None:
        import queue

        self._queue: "queue.Queue[Message]" = queue.Queue(maxsize)
        self._empty = queue.Empty
        self._full = queue.Full
        self._stats = stats

    def offer(self, msg: Message) -> bool:
        try:
            self._queue.put_nowait(msg)
            return True
        except self._full:
            self._stats.dropped += 1
            return False

    def get(self, timeout: float) -> Message | None:
        try:
            if timeout <= 0:
                return self._queue.get_nowait()
            return self._queue.get(timeout=timeout)
        except self._empty:
            return None

    def qsize(self) -> int:
        return self._queue.qsize()
