"""`bearing-monitor simulate` as a user runs it: files written, readable, metadata, errors."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.io import wavfile

EXE = Path(sys.executable).with_name("bearing-monitor")


def run(*args):
    return subprocess.run([str(EXE), "simulate", *args], capture_output=True, text=True, timeout=120)


def test_trial_to_wav_and_plots(tmp_path):
    out = run("--trial", "6", "--duration", "0.5", "--fs", "25600", "--sensor", "-o", str(tmp_path / "t6.wav"),
              "--plot", str(tmp_path / "plots"), "--json")
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    rate, data = wavfile.read(tmp_path / "t6.wav")
    assert rate == 25600 and data.shape == (12800, 2) and data.dtype == np.float32
    assert summary["rpm"] == 5000 and summary["sensor"] is True
    for p in summary["plots"]:
        assert Path(p).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert len(summary["plots"]) == 3


def test_defects_to_npz_with_metadata(tmp_path):
    out = run("--defect", "inner,ball", "--rpm", "3000", "--duration", "0.2", "--fs", "20000",
              "-o", str(tmp_path / "r.npz"))
    assert out.returncode == 0, out.stderr
    with np.load(tmp_path / "r.npz") as z:
        assert list(z.files)[:2] == ["accel_x", "accel_y"]
        assert z["accel_x"].shape == (4000,)
        assert float(z["fs"]) == 20000 and float(z["rpm"]) == 3000 and str(z["bearing"]) == "kankar2011"
        params = json.loads(str(z["parameters"]))
        assert params["mass_kg"] == 0.3 and params["contact_stiffness_n_per_m1_5"] > 7e9
        assert [d["kind"] for d in json.loads(str(z["defects"]))] == ["inner", "ball"]


@pytest.mark.parametrize("args", [
    ["--trial", "9", "-o", "x.wav"],
    ["--defect", "outer", "-o", "x.wav"],  # no --rpm
    ["--defect", "cage", "--rpm", "1000", "-o", "x.wav"],
    ["--defect", "outer", "--rpm", "-3", "-o", "x.wav"],
    ["--trial", "1", "-o", "x.xyz"],
    ["--trial", "1", "--duration", "0", "-o", "x.wav"],
    ["--trial", "1", "--fs", "44100.5", "--duration", "0.01", "-o", "x.wav"],
])
def test_bad_input_is_one_line_exit_2(args, tmp_path):
    args = [str(tmp_path / a) if a.startswith("x.") else a for a in args]
    out = run(*args)
    assert out.returncode == 2, out.stderr
    assert "Traceback" not in out.stderr and len(out.stderr.strip().splitlines()) == 1
