"""MCAP replay as a transport: a recording's messages come out of `recv` as they went in, in file order.

``speed="max"`` replays as fast as the consumer reads; a number paces messages by their ``log_time``
(1.0 = real time). Raw blocks are the recorded wire bytes, so the analysis downstream runs the same code
path as live. Replay is receive-only: `send` raises `TransportOperationError`. When the recording ends,
`recv` returns None, `finished` becomes True and iteration stops; a recording damaged midway ends the
replay there too, with the reason in `error`.
"""
from __future__ import annotations

import time
from typing import Iterator, Literal

from pydantic import Field, field_validator

from monitor.transports.base import Message, Transport, TransportOperationError, TransportOptions
from simulator.errors import InputError


class McapReplayOptions(TransportOptions):
    path: str = Field(..., min_length=1, description="a .mcap file or a directory of segments")
    speed: Literal["max"] | float = Field("max", description="'max' or a real-time factor > 0")
    kinds: list[Literal["raw", "json"]] = Field(default_factory=lambda: ["raw"],
                                                description="which recorded channels to replay")

    @field_validator("speed")
    @classmethod
    def _speed(cls, value):
        if value != "max" and not (isinstance(value, (int, float)) and 0 < value < 1e9):
            raise ValueError("speed must be 'max' or a number > 0")
        return value


class McapReplayTransport(Transport):
    kind = "mcap"
    Options = McapReplayOptions
    options: McapReplayOptions

    def _open(self) -> None:
        from monitor.io.recording import RecordingReader

        self.reader = RecordingReader(self.options.path)
        self._exprs: list[str] = []
        self._iter: Iterator | None = None
        self._pending = None
        self._t_first: int | None = None
        self._wall0 = 0.0
        self.finished = False
        self.error = ""  # why the replay ended early (a damaged recording), "" if it reached the end

    def _subscribe(self, key_expr: str) -> None:
        if self._iter is not None:
            raise TransportOperationError("subscribe before the replay starts")
        self._exprs.append(key_expr)

    def _messages(self):
        from monitor.keys import key_matches

        for m in self.reader.iter_messages(kinds=self.options.kinds):
            if any(key_matches(e, m.topic) for e in self._exprs):
                yield m

    def _send(self, key: str, payload: bytes, timeout: float | None) -> None:
        raise TransportOperationError("an MCAP replay is receive-only")

    def _recv(self, timeout: float) -> Message | None:
        if self.finished:
            return None
        if self._iter is None:
            self._iter = self._messages()
        if self._pending is None:
            try:
                self._pending = next(self._iter, None)
            except InputError as exc:  # damaged past this point: what came before was replayed
                self.error = str(exc)
                self._pending = None
            if self._pending is None:
                self.finished = True
                return None
        m = self._pending
        if self.options.speed != "max":
            if self._t_first is None:
                self._t_first, self._wall0 = m.log_time_ns, time.monotonic()
            due = self._wall0 + (m.log_time_ns - self._t_first) / 1e9 / float(self.options.speed)
            wait = due - time.monotonic()
            if wait > timeout:
                time.sleep(max(0.0, timeout))
                return None
            if wait > 0:
                time.sleep(wait)
        self._pending = None
        return Message(m.topic, m.data, time.time_ns())

    def __iter__(self):
        while not self.closed and not self.finished:
            msg = self.recv(timeout=0.1)
            if msg is not None:
                yield msg

    def _close(self) -> None:
        if self._iter is not None:
            self._iter.close()
