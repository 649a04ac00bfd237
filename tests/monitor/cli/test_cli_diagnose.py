"""`bearing-monitor diagnose` / `validate` / `demo`: output contracts and bad input (exit 2, one line)."""
import csv
import json
import shutil

import numpy as np
import pytest
from scipy import io as sio
from scipy.io import wavfile

from monitor.cli import main
from monitor.cli.demo import sample_paths

FS = 12000


def run(capsys, *argv):
    rc = main(list(argv))
    out, err = capsys.readouterr()
    return rc, out, err


def sample(name):
    return {p.name: p for p in sample_paths()}[name]


def test_diagnose_json_on_a_bundled_sample(capsys):
    rc, out, err = run(capsys, "diagnose", str(sample("cwru_ir007_1hp.npz")), "--bearing", "SKF 6205-2RS JEM", "--json")
    assert rc == 0
    d = json.loads(out)
    assert d["fault"] == "inner_race" and 0 <= d["confidence"] <= 1
    assert {"ftf", "bpfo", "bpfi", "bsf"} <= set(d["frequencies"]) and d["evidence"]
    assert out.count("\n") == 1  # one JSON object on one line


def test_diagnose_text_with_geometry_and_rpm(capsys, tmp_path):
    # A CWRU-style .mat made here: the DE channel and RPM are found without flags; fs must be given.
    x = np.load(sample("cwru_or007at6_1hp.npz"))["X131_DE_time"].astype(float)
    p = tmp_path / "131.mat"
    sio.savemat(p, {"X131_DE_time": x[:, None], "X131_FE_time": x[:, None] * 0.1, "X131RPM": np.array([[1773]])})
    rc, out, err = run(capsys, "diagnose", str(p), "--fs", "12000", "--geometry",
                       "balls=9,ball_mm=7.94,pitch_mm=39.04,angle_deg=0")
    assert rc == 0, err
    assert "verdict: outer_race" in out and "bpfo*1" in out


def one_line_error(rc, out, err):
    assert rc == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err and "error:" in lines[0]
    return lines[0]


@pytest.fixture
def wav(tmp_path):
    rng = np.random.default_rng(0)

    def make(x, name="x.wav", rate=FS):
        p = tmp_path / name
        wavfile.write(p, rate, np.asarray(x, dtype=np.float32))
        return str(p)

    make.rng = rng
    return make


def test_bad_inputs_give_one_line_and_exit_2(capsys, tmp_path, wav):
    noise = wav.rng.standard_normal(FS * 2)
    cases = {
        "unknown format": (str(tmp_path / "a.xyz"), ["--bearing", "6205", "--rpm", "1797"]),
        "--fs": (str(tmp_path / "a.npy"), ["--bearing", "6205", "--rpm", "1797"]),
        "NaN": (wav(np.r_[noise[:100], np.nan, noise[101:]], "nan.wav"), ["--bearing", "6205", "--rpm", "1797"]),
        "too short": (wav(noise[:1000], "short.wav"), ["--bearing", "6205", "--rpm", "1797"]),
        "positive": (wav(noise, "ok.wav"), ["--bearing", "6205", "--rpm", "0"]),
        "bearing": (wav(noise, "ok2.wav"), ["--bearing", "XQ-99999", "--rpm", "1797"]),
        "shaft speed": (wav(noise, "ok3.wav"), ["--bearing", "6205"]),
        "give the bearing": (wav(noise, "ok4.wav"), ["--rpm", "1797"]),
    }
    (tmp_path / "a.xyz").write_text("1\n2\n")
    np.save(tmp_path / "a.npy", noise)
    for needle, (path, extra) in cases.items():
        line = one_line_error(*run(capsys, "diagnose", path, *extra))
        assert needle.lower() in line.lower(), (needle, line)


def test_a_flat_or_clipped_sensor_is_a_verdict_unknown_with_its_reason(capsys, wav):
    # The file was read: `diagnose --json` prints one object whatever the verdict, and exits 0; the
    # reason names the sensor problem (a flat or clipped sensor is not a bearing verdict).
    noise = wav.rng.standard_normal(FS * 2)
    for name, x, needle in (("flat.wav", np.zeros(FS * 2), "flat"), ("clip.wav", np.clip(noise, -1.2, 1.2), "clipped")):
        rc, out, err = run(capsys, "diagnose", wav(x, name), "--bearing", "6205", "--rpm", "1797", "--json")
        assert rc == 0 and err == ""
        d = json.loads(out)
        assert out.count("\n") == 1
        assert d["fault"] == "unknown" and needle in d["reason"] and d["evidence"] == []
        rc, out, err = run(capsys, "diagnose", wav(x, name), "--bearing", "6205", "--rpm", "1797")
        assert rc == 0 and "verdict: unknown" in out and needle in out


def make_manifest(tmp_path, rows):
    with (tmp_path / "manifest.csv").open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["file", "channel_var", "fs_hz", "rpm", "label", "fault_size_in"])
        w.writerows(rows)


def test_validate_scores_and_sets_the_exit_status(capsys, tmp_path):
    for name in ("cwru_ir007_1hp.npz", "cwru_normal_0hp.npz", "cwru_b021_1hp.npz"):
        shutil.copy(sample(name), tmp_path / name)
    make_manifest(tmp_path, [
        ["cwru_ir007_1hp.npz", "X106_DE_time", 12000, 1772, "inner", "0.007"],
        ["cwru_normal_0hp.npz", "X097_DE_time", 48000, 1796, "normal", ""],
        ["cwru_b021_1hp.npz", "X223_DE_time", 12000, 1774, "ball", "0.021"],
    ])
    rc, out, err = run(capsys, "validate", str(tmp_path), "--json")
    res = json.loads(out)
    assert rc == 0 and res["bar_passed"] and res["required"] == 2 and res["required_correct"] == 2
    assert [r["verdict"] for r in res["results"]][:2] == ["inner_race", "healthy"]
    # Mislabel a required file: the bar fails and the exit status says so.
    make_manifest(tmp_path, [["cwru_ir007_1hp.npz", "X106_DE_time", 12000, 1772, "outer", "0.007"]])
    rc, out, err = run(capsys, "validate", str(tmp_path))
    assert rc == 1 and "BAR FAILED" in out
    one_line_error(*run(capsys, "validate", str(tmp_path / "nowhere")))


def test_validate_by_window_counts_false_alarms_on_healthy_windows(capsys, tmp_path):
    # The bundled normal (48 kHz) and inner-race (12 kHz) samples cut into 1 s windows, as the daemon
    # analyses a stream: every window is scored, the healthy ones first.
    for name in ("cwru_ir007_1hp.npz", "cwru_normal_0hp.npz"):
        shutil.copy(sample(name), tmp_path / name)
    make_manifest(tmp_path, [
        ["cwru_ir007_1hp.npz", "X106_DE_time", 12000, 1772, "inner", "0.007"],
        ["cwru_normal_0hp.npz", "X097_DE_time", 48000, 1796, "normal", ""],
    ])
    rc, out, err = run(capsys, "validate", str(tmp_path), "--window", "1", "--json")
    res = json.loads(out)
    n_fault = np.load(sample("cwru_ir007_1hp.npz"))["X106_DE_time"].size // 12000
    n_healthy = np.load(sample("cwru_normal_0hp.npz"))["X097_DE_time"].size // 48000
    assert rc == 0 and res["window_s"] == 1.0
    assert [f["windows"] for f in res["files"]] == [n_fault, n_healthy]
    assert res["healthy_windows"] == n_healthy and res["false_alarms"] == 0 and res["false_alarm_windows"] == []
    assert res["fault_windows_right"] == n_fault and res["fault_windows_wrong_fault"] == 0
    # Mislabel the normal file as a fault: its windows are faults missed, not false alarms.
    make_manifest(tmp_path, [["cwru_normal_0hp.npz", "X097_DE_time", 48000, 1796, "outer", ""]])
    rc, out, err = run(capsys, "validate", str(tmp_path), "--window", "1")
    assert rc == 0 and f"false alarms 0/0 healthy windows; faults right 0/{n_healthy}" in out
    one_line_error(*run(capsys, "validate", str(tmp_path), "--window", "0"))
    one_line_error(*run(capsys, "validate", str(tmp_path), "--window", "1000"))


def test_demo_prints_verdicts(capsys):
    rc, out, err = run(capsys, "demo")
    assert rc == 0
    assert "Case Western Reserve University Bearing Data Center" in out
    assert "inner_race" in out and "outer_race" in out and "healthy" in out
