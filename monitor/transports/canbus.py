"""CAN-FD transport through python-can: ``virtual`` (in-process), ``udp_multicast`` (across processes), ``socketcan``.

Raw blocks travel as the CAN-FD frames of `monitor.wire` (one info frame + ceil(n/30) data frames of 30
int16 samples per block, one arbitration id per axis, described by ``monitor/can/bearing_monitor.dbc``) and
are reassembled with frame-sequence checks, so a receiver gets back exactly the int16 payload that was sent.
A float32 payload is quantised to int16 (peak at full scale) before it goes on the bus.

FIELD_NOTES: SocketCAN is impossible on these machines (no vcan); ``virtual`` does not check frame sizes, so
every message is built with ``check=True``; ``udp_multicast`` loses 5-20 % unpaced, so it is paced here
(``pace_frames_per_s``, default 10 000 frames/s there, about 11 axes at 25.6 kHz) and its socket gets a
large receive buffer. ``multicast_interface``
pins the group to one interface (``127.0.0.1`` keeps tests on loopback).
"""
from __future__ import annotations

import socket
import struct
import time
from typing import Literal

from pydantic import Field, field_validator, model_validator

from monitor import wire
from monitor.keys import key_matches, parse_raw_key
from monitor.transports.base import (
    Message,
    Transport,
    TransportOperationError,
    TransportOptions,
    TransportTimeoutError,
)

DEFAULT_CHANNEL = {"virtual": "bearing-monitor", "udp_multicast": "239.74.163.2", "socketcan": "can0"}
DEFAULT_PACE = {"udp_multicast": 10_000.0}
# udp_multicast receive buffer: a receiver busy for 0.1 s at 10k frames/s needs ~1000 datagrams of room,
# far more than Linux's default 208 KiB holds (each datagram costs ~1 KiB of buffer accounting).
UDP_RCVBUF_BYTES = 8 << 20


class CanOptions(TransportOptions):
    interface: Literal["virtual", "udp_multicast", "socketcan"] = "virtual"
    channel: str | None = Field(None, description="bus name / multicast group / can device (default per interface)")
    port: int = Field(43113, ge=1, le=65535, description="udp_multicast UDP port")
    multicast_interface: str | None = Field(None, description="udp_multicast: IPv4 address of the interface to use")
    ids: dict[str, int] = Field(..., min_length=1, description="raw-block key -> CAN data arbitration id")
    pace_frames_per_s: float | None = Field(None, ge=0, description="0 = unpaced; None = per-interface default")
    receive_own: bool = False

    @field_validator("ids")
    @classmethod
    def _ids(cls, ids: dict[str, int]) -> dict[str, int]:
        for key, data_id in ids.items():
            parse_raw_key(key)
            wire.check_can_id(data_id)
        if len(set(ids.values())) != len(ids):
            raise ValueError("two keys share one CAN id")
        return ids

    @field_validator("multicast_interface")
    @classmethod
    def _iface(cls, value: str | None) -> str | None:
        if value is not None:
            try:
                socket.inet_aton(value)
            except OSError:
                raise ValueError(f"{value!r} is not an IPv4 address") from None
        return value

    @model_validator(mode="after")
    def _interface_options(self) -> "CanOptions":
        if self.multicast_interface is not None and self.interface != "udp_multicast":
            raise ValueError("multicast_interface applies to interface 'udp_multicast' only")
        return self


class CanTransport(Transport):
    kind = "can"
    Options = CanOptions
    options: CanOptions

    def _open(self) -> None:
        import can

        self._can = can
        o = self.options
        channel = o.channel or DEFAULT_CHANNEL[o.interface]
        kwargs = {"interface": o.interface, "channel": channel, "fd": True,
                  "receive_own_messages": o.receive_own}
        if o.interface == "udp_multicast":
            kwargs["port"] = o.port
        self.bus = can.Bus(**kwargs)
        if o.interface == "udp_multicast":
            self._grow_rcvbuf()
        if o.multicast_interface:
            self._pin_multicast(channel, o.multicast_interface)
        self._key_by_id = {i: k for k, i in o.ids.items()}
        self._frame_seq = {k: 0 for k in o.ids}
        self._reassembler = wire.CanReassembler(o.ids.values())
        self._exprs: list[str] = []
        self._pace = DEFAULT_PACE.get(o.interface, 0.0) if o.pace_frames_per_s is None else o.pace_frames_per_s
        self._pace_t0 = time.monotonic()
        self._pace_frames = 0

    def _grow_rcvbuf(self) -> None:
        sock = getattr(getattr(self.bus, "_multicast", None), "_socket", None)
        if sock is None:
            return
        for opt in (getattr(socket, "SO_RCVBUFFORCE", None), socket.SO_RCVBUF):  # FORCE needs CAP_NET_ADMIN
            if opt is None:
                continue
            try:
                sock.setsockopt(socket.SOL_SOCKET, opt, UDP_RCVBUF_BYTES)
                return
            except OSError:
                continue

    def _pin_multicast(self, group: str, iface: str) -> None:
        """Send and receive the group on one interface only (python-can joins it on the default route)."""
        try:
            sock = self.bus._multicast._socket  # python-can 4.x keeps the socket here
        except AttributeError as exc:
            raise TransportOperationError("this python-can version cannot pin the multicast interface") from exc
        g, i = socket.inet_aton(group), socket.inet_aton(iface)
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, i)
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, g + i)
        sock.setsockopt(socket.IPPROTO_IP, socket.IP_DROP_MEMBERSHIP, g + struct.pack("@I", socket.INADDR_ANY))

    def _subscribe(self, key_expr: str) -> None:
        self._exprs.append(key_expr)

    def _paced(self) -> None:
        if not self._pace:
            return
        self._pace_frames += 1
        now = time.monotonic()
        ahead = self._pace_frames / self._pace - (now - self._pace_t0)
        if ahead < -0.05:  # idle for a while: restart the budget rather than bursting to catch up
            self._pace_t0, self._pace_frames = now, 0
        elif ahead > 0.002:  # sleep in >= 2 ms steps: time.sleep cannot do 50 us reliably
            time.sleep(ahead)

    def _send(self, key: str, payload: bytes, timeout: float | None) -> None:
        can = self._can
        if key not in self.options.ids:
            raise TransportOperationError(f"no CAN id configured for {key!r} (CAN carries raw blocks of 'ids' only)")
        header = wire.decode_header(payload)
        if header.dtype_code != wire.DTYPE_INT16:
            payload = wire.encode(wire.decode(payload), dtype="int16")
        first = self._frame_seq[key]
        frames = wire.block_to_can(payload, self.options.ids[key], first)
        self._frame_seq[key] = (first + len(frames) - 1) & 0xFFFFFFFF
        for f in frames:
            msg = can.Message(arbitration_id=f.arbitration_id, data=f.data, is_fd=True, is_extended_id=False,
                              bitrate_switch=True, check=True)
            try:
                self.bus.send(msg, timeout=timeout)
            except can.CanTimeoutError as exc:
                raise TransportTimeoutError(f"CAN send on {key}: {exc}") from exc
            except can.CanError as exc:
                raise TransportOperationError(f"CAN send on {key}: {exc}") from exc
            self._paced()

    def _recv(self, timeout: float) -> Message | None:
        can = self._can
        deadline = time.monotonic() + timeout
        while True:
            try:
                msg = self.bus.recv(timeout=max(0.0, deadline - time.monotonic()))
            except can.CanError as exc:
                raise TransportOperationError(f"CAN receive: {exc}") from exc
            if msg is None:
                return None
            if msg.is_error_frame or not msg.is_fd or msg.is_extended_id:
                self.stats.malformed += 1
            else:
                done = self._reassembler.feed(msg.arbitration_id, bytes(msg.data))
                if done is not None:
                    key = self._key_by_id[done[0]]
                    if any(key_matches(e, key) for e in self._exprs):
                        return Message(key, done[1], time.time_ns())
            if time.monotonic() >= deadline:
                return None

    @property
    def can_stats(self) -> wire.CanStats:
        """Frame-level counters (frame gaps, dropped blocks, malformed frames) of the reassembler."""
        return self._reassembler.stats

    def _close(self) -> None:
        self.bus.shutdown()
