"""Transports behind one interface (`base.Transport`): virtual, zenoh, CAN (python-can), MCAP replay.

Backends are imported lazily from `BACKENDS` (as python-can does), so using the virtual transport never
imports zenoh or python-can. ``make_transport("zenoh", mode="peer", listen=[...])`` validates the options
and opens the backend, or raises `TransportInitError` naming the option at fault. `zenoh_security` builds
zenoh's TLS, mutual-TLS and access-control configuration (for the zenoh backend and `bearing-monitor router`).

A new transport is one module here and one line in `BACKENDS`. May import: `simulator`, the shared
vocabulary at the top of `monitor` (`keys`, `wire`) and `monitor.io` (the MCAP replay reads recordings).
Never the gateway, the analysis, condition, report or cli: a transport moves bytes and knows nothing of what
is done with them. Checked by tests/test_architecture.py.
"""
from __future__ import annotations

import importlib
from typing import Any

from monitor.transports.base import (
    Inbox,
    Message,
    SequenceChecker,
    Transport,
    TransportError,
    TransportInitError,
    TransportOperationError,
    TransportTimeoutError,
)

# kind -> (module, class); imported on first use.
BACKENDS = {
    "virtual": ("monitor.transports.virtual", "VirtualTransport"),
    "zenoh": ("monitor.transports.zenohbus", "ZenohTransport"),
    "can": ("monitor.transports.canbus", "CanTransport"),
    "mcap": ("monitor.transports.mcapreplay", "McapReplayTransport"),
}


def transport_class(kind: str) -> type[Transport]:
    """The backend class registered under ``kind``."""
    if kind not in BACKENDS:
        raise TransportInitError(f"unknown transport {kind!r}: choose one of {', '.join(BACKENDS)}")
    module, name = BACKENDS[kind]
    return getattr(importlib.import_module(module), name)


def make_transport(kind: str, options: dict[str, Any] | None = None, **kwargs: Any) -> Transport:
    """Open the transport ``kind`` with validated options."""
    return transport_class(kind)(options, **kwargs)


__all__ = [
    "BACKENDS", "Inbox", "Message", "SequenceChecker", "Transport", "TransportError", "TransportInitError",
    "TransportOperationError", "TransportTimeoutError", "make_transport", "transport_class",
]
