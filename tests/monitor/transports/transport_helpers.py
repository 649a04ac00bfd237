"""Shared helpers of the transport tests (also run as a subprocess: ``python transport_helpers.py send KIND OPTIONS N``)."""
from __future__ import annotations

import json
import socket
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))  # the repo, when run as a script

from monitor import wire  # noqa: E402

KEY_X = "plant/site1/pump3/de/accel/x"
KEY_Y = "plant/site1/pump3/de/accel/y"
FS = 25_600.0
N_SAMPLES = 1024  # 40 ms at 25.6 kHz: a realistic block, 35 CAN-FD frames
T0_NS = 1_700_000_000_000_000_000


def free_port() -> int:
    """A TCP port free right now on loopback (zenoh cannot report the port it picked for :0)."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def payload(seq: int, axis: int = 0) -> bytes:
    """A deterministic int16 raw block: different for every (seq, axis), so mix-ups are visible."""
    rng = np.random.default_rng(1000 * axis + seq)
    x = rng.normal(scale=3.0, size=N_SAMPLES)
    return wire.encode_array(x, FS, T0_NS + round(seq * N_SAMPLES * 1e9 / FS), seq, dtype="int16", scale=1e-3)


def send_blocks(kind: str, options: dict, n: int, skip: int | None = None) -> None:
    from monitor.transports import make_transport

    with make_transport(kind, options) as t:
        if not t.wait_ready(KEY_X, timeout=10.0):
            raise SystemExit("no subscriber matched")
        for seq in range(n):
            if seq == skip:
                continue
            t.send(KEY_X, payload(seq, 0))
            t.send(KEY_Y, payload(seq, 1))
        # The session stays open until the receiving test closes our stdin (it has everything, or gave
        # up): closing at once could drop the last batch still queued in the session.
        sys.stdin.read()


if __name__ == "__main__":
    _, cmd, kind, options, n = sys.argv[:5]
    skip = int(sys.argv[5]) if len(sys.argv) > 5 else None
    send_blocks(kind, json.loads(options), int(n), skip)
