"""Fuzzing (hypothesis) of every file reader: `monitor.io.readers.read_recording` for .wav .csv .npy .npz .mat
.mcap, and the MCAP `RecordingReader` and `salvage`. Inputs are arbitrary bytes and valid files with bytes
flipped, inserted or cut. Each input either reads into a valid recording or is refused with an
`InputError` (one line, what the CLI prints); no other exception, no hang."""
from __future__ import annotations

import io

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from monitor import wire
from monitor.io.readers import read_recording
from monitor.io.recording import Recorder, RecordingReader, salvage
from simulator.errors import InputError

# A damaged WAV whose data ends early is read up to its end, with scipy's warning: fine for these tests.
pytestmark = pytest.mark.filterwarnings("ignore::scipy.io.wavfile.WavFileWarning")
FUZZ = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
FS = 1000.0
X = np.sin(2 * np.pi * 37 * np.arange(400) / FS)


def valid_wav() -> bytes:
    from scipy.io import wavfile

    buf = io.BytesIO()
    wavfile.write(buf, int(FS), (X * 20000).astype(np.int16))
    return buf.getvalue()


def valid_csv() -> bytes:
    return ("time,ch0,ch1\n" + "".join(f"{i / FS:.4f},{v:.5f},{-v:.5f}\n" for i, v in enumerate(X[:120]))).encode()


def valid_npy() -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.stack([X, -X], axis=1))
    return buf.getvalue()


def valid_npz() -> bytes:
    buf = io.BytesIO()
    np.savez(buf, de=X, fe=-X, fs=np.array(FS), rpm=np.array(1797.0))
    return buf.getvalue()


def valid_mat() -> bytes:
    from scipy.io import savemat

    buf = io.BytesIO()
    savemat(buf, {"X097_DE_time": X[:, None], "X097_FE_time": -X[:, None], "X097RPM": np.array([[1797.0]]), "fs": np.array([[FS]])})
    return buf.getvalue()


@pytest.fixture(scope="module")
def valid_mcap(tmp_path_factory) -> bytes:
    d = tmp_path_factory.mktemp("mcap-src")
    meta = {"bearings": [{"id": "de", "machine": "m", "site": "s", "geometry": "6205", "axes": ["x"],
                          "keys": ["plant/s/m/de/accel/x"], "fs_hz": FS, "speed": {"source": "fixed", "rpm": 1797}}]}
    with Recorder(d, metadata=meta, chunk_size=2048) as rec:  # small chunks: several per file
        for k in range(8):
            rec.write_raw("plant/s/m/de/accel/x", wire.encode_array(X[k * 50:(k + 1) * 50], FS, 10**18 + k * 50_000_000, k))
            rec.write_json("plant/s/m/de/diagnosis", {"fault": "healthy", "k": k}, log_time_ns=10**18 + k)
    (p,) = d.glob("*.mcap")
    return p.read_bytes()


VALID = {".wav": valid_wav, ".csv": valid_csv, ".npy": valid_npy, ".npz": valid_npz, ".mat": valid_mat}


def read_checked(path, **kw):
    try:
        r = read_recording(path, **kw)
    except InputError as exc:
        assert str(exc) and "\n" not in str(exc).strip()
        return None
    assert r.samples.ndim == 1 and r.samples.size > 0 and np.all(np.isfinite(r.samples)) and r.fs > 0
    return r


def mutate(data: bytes, draw) -> bytes:
    b = bytearray(data)
    for _ in range(draw(st.integers(1, 6))):
        op = draw(st.sampled_from(["flip", "insert", "delete", "cut"]))
        if not b:
            break
        i = draw(st.integers(0, len(b) - 1))
        if op == "flip":
            b[i] = draw(st.integers(0, 255))
        elif op == "insert":
            b[i:i] = draw(st.binary(min_size=1, max_size=8))
        elif op == "delete":
            del b[i: i + draw(st.integers(1, 16))]
        else:
            del b[i:]
    return bytes(b)


def test_the_valid_files_read(tmp_path, valid_mcap):
    for ext, make in VALID.items():
        p = tmp_path / f"f{ext}"
        p.write_bytes(make())
        r = read_checked(p, fs=None if ext in (".wav", ".csv", ".npz", ".mat") else FS)
        assert r is not None and r.samples.size >= 120, ext
    p = tmp_path / "f.mcap"
    p.write_bytes(valid_mcap)
    assert read_checked(p).samples.size == 400


@FUZZ
@given(ext=st.sampled_from([".wav", ".csv", ".npy", ".npz", ".mat", ".mcap"]), data=st.binary(max_size=600))
def test_arbitrary_bytes(tmp_path_factory, ext, data):
    p = tmp_path_factory.mktemp("fz") / f"x{ext}"
    p.write_bytes(data)
    read_checked(p, fs=FS)


@FUZZ
@given(ext=st.sampled_from(sorted(VALID)), data=st.data())
def test_mutated_valid_files(tmp_path_factory, ext, data):
    p = tmp_path_factory.mktemp("fz") / f"x{ext}"
    p.write_bytes(mutate(VALID[ext](), data.draw))
    read_checked(p, fs=data.draw(st.sampled_from([None, FS])))


@FUZZ
@given(data=st.data())
def test_mutated_mcap_reader_and_salvage(tmp_path_factory, valid_mcap, data):
    d = tmp_path_factory.mktemp("fz")
    p = d / "x.mcap"
    p.write_bytes(mutate(valid_mcap, data.draw))
    read_checked(p)
    try:
        n = sum(not m.rebuilt for m in RecordingReader(p).iter_messages())  # the file's own
    except InputError:
        n = None
    res = salvage(p, d / "saved.mcap")
    # Whatever salvage keeps is a finished file that reads cleanly, message for message.
    assert sum(not m.rebuilt for m in RecordingReader(res.output).iter_messages()) == res.messages
    if n is not None and not res.error:
        assert res.messages == n
