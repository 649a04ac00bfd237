"""`diagnose` on a recording needs no flags: bearing and speed come from the recording's metadata."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from monitor import keys, wire
from monitor.dsp.block import Block
from monitor.io.recording import Recorder

EXE = Path(sys.executable).with_name("bearing-monitor")
SAMPLE = Path(__file__).resolve().parents[3] / "monitor" / "samples" / "cwru_ir007_1hp.npz"


def test_diagnose_recording_without_flags(tmp_path):
    with np.load(SAMPLE) as z:
        x = np.asarray(z["X106_DE_time"], dtype=float)
        fs, rpm = float(z["fs"]), float(z["rpm"])
    key = keys.raw_key("lab", "pump", "de", "x")
    meta = {"bearings": [{"id": "de", "machine": "pump", "site": "lab", "geometry": "SKF 6205-2RS JEM", "axes": ["x"],
                          "keys": [key], "fs_hz": fs, "units": "g", "speed": {"source": "fixed", "rpm": rpm}}]}
    t0 = 1_765_000_000_000_000_000
    block_n = 1200
    with Recorder(tmp_path, metadata=meta) as rec:
        for i in range(x.size // block_n):
            b = Block(x[i * block_n:(i + 1) * block_n], fs, t0 + round(i * block_n / fs * 1e9), "pump.de.accel_x", "g", i)
            rec.write_raw(key, wire.encode(b, dtype="float32"))
    (path,) = tmp_path.glob("*.mcap")
    out = subprocess.run([str(EXE), "diagnose", str(path), "--json"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    assert d["fault"] == "inner_race"
    assert abs(d["shaft_hz"] - rpm / 60) < 0.02 * rpm / 60
