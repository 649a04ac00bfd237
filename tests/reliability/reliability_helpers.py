"""Shared pieces of the daemon fault tests: a config on the virtual transport, blocks, waiting."""
from __future__ import annotations

import json

import numpy as np

from monitor import wire
from monitor.gateway.config import load_config
from testkit import wait_for  # noqa: F401  (re-exported: the reliability tests import it from here)

FS = 10_000.0
BLOCK = 500  # 50 ms blocks
T0 = 1_765_000_000_000_000_000
KEY = "plant/site1/pump3/de/accel/x"


def gateway(tmp_path, channel: str, *, fs_hz=FS, recording=False, **extra):
    data = {
        "gateway": {"site": "site1", "id": "gw1"},
        "transport": {"kind": "virtual", "virtual": {"channel": channel}},
        "bearings": [{"id": "de", "machine": "pump3", "geometry": "6205", "fs_hz": fs_hz,
                      "speed": {"source": "fixed", "rpm": 1800}}],
        # 0.5 s windows every 0.25 s: the diagnosis needs 0.34 s for 3 Hz resolution at 1800 rpm.
        "windows": {"length_s": 0.5, "overlap": 0.5},
        "recording": {"enabled": recording, "directory": str(tmp_path / "rec"), "flush_interval_s": 0.2},
        "alerting": {"raise_windows": 3, "clear_windows": 3},
        **extra,
    }
    return load_config(data=data, environ={})


def noise_block(seq: int, *, fs: float = FS, n: int = BLOCK, scale: float = 0.2, t0_ns: int | None = None,
                dtype: str = "int16") -> bytes:
    """Gaussian noise (a healthy-looking accelerometer), contiguous in time by ``seq``; peaks ~0.8, below
    the +-1 rails of the clipping tests."""
    x = np.random.default_rng(seq).normal(size=n) * scale
    t0 = T0 + round(seq * n * 1e9 / fs) if t0_ns is None else t0_ns
    return wire.encode_array(x, fs, t0, seq, dtype=dtype)




class Events:
    """Collects the daemon's on_event callbacks (diagnoses and alerts)."""

    def __init__(self):
        self.items: list[tuple[str, dict]] = []

    def __call__(self, kind, msg):
        self.items.append((kind, json.loads(json.dumps(msg))))

    def alerts(self):
        return [m for k, m in self.items if k == "alert"]

    def diagnoses(self):
        return [m for k, m in self.items if k == "diagnosis"]
