"""Order-domain diagnosis on rig run-ups with analytic truth (the speed profile the rig was driven with).

Run-up: the paper's bearing (kankar2011) on the virtual rig with its sensor path, 1000 → 5000 rpm in 2 s
at 25.6 kHz (a 5:1 speed range, 100 revolutions), one defect at a time. Each run costs ~0.2 s of rig time.
"""
from __future__ import annotations

import numpy as np
import pytest

from monitor.analysis.diagnosis import diagnose_signal
from monitor.dsp.speed import SpeedProfile
from monitor.analysis.order_diagnosis import (
    diagnose_auto, diagnose_orders, shaft_speed, speed_variation, speed_varies, tacholess_speed,
)
from simulator.defects import Defect
from simulator.errors import InputError
from simulator.geometry import lookup_bearing
from simulator.kinematics import defect_frequencies
from simulator.rig import simulate
from simulator.speed_profiles import ramp, run_profile, tacho_signal

GEOMETRY = lookup_bearing("kankar2011")
FAULT = {"outer": "outer_race", "inner": "inner_race", "ball": "ball"}


@pytest.fixture(scope="module")
def runups():
    """kind -> (vibration x, fs, tacho, truth speed at each sample); kept in memory for this module only."""
    out = {}
    for kind in ("outer", "inner", "ball"):
        run = run_profile(ramp(1000.0, 5000.0, 2.0), 2.0, defects=[Defect(kind=kind)], sensor=True)
        out[kind] = (run.accel_ms2[:, 0], run.fs, tacho_signal(run.shaft_angle_rad), run)
    return out


def _truth_hz(run, t_s):
    # The rig reports sample k at the end of its interval, (k + 1)/fs (simulator.speed_profiles).
    return run.profile.shaft_hz(np.asarray(t_s) + 1.0 / run.fs)


def test_tacho_speed_and_angle_on_a_rig_runup(runups):
    x, fs, tacho, run = runups["outer"]
    speed = shaft_speed(x, fs, GEOMETRY, tacho=tacho)
    rel = speed.profile.shaft_hz / _truth_hz(run, speed.profile.t_s) - 1.0
    # The pulse edge rises linearly in angle over 2.5 samples at the top speed, so linear interpolation of
    # the mid-level crossing is exact up to the speed change within one sample (< 1e-4 of the speed);
    # 0.1 % is the tolerance stated in docs/variable_speed.md.
    assert np.max(np.abs(rel)) < 1e-3
    assert speed.profile.shaft_hz.size == 99  # 100 pulses over 100 revolutions
    # Angle: PCHIP through the pulses vs the rig's own angle, up to the constant offset of the mark.
    err = speed.angle_rad - run.shaft_angle_rad
    err -= np.median(err)
    # A 5:1 ramp in 100 revolutions: between pulses the speed changes by < 1.7 %, and a monotone cubic
    # through the pulse angles follows it to a few hundredths of a radian (0.5 % of a revolution).
    assert np.max(np.abs(err)) < 0.05
    assert speed_varies(speed.profile, 0.02)


def test_tacholess_speed_on_a_rig_runup(runups):
    x, fs, _, run = runups["outer"]
    # The rig's strongest low-frequency line is VC = Nb·FTF (its shaft harmonics are weak): the VC ridge,
    # searched ±70 % around the 3000 rpm mean so the whole 1000–5000 rpm range is reachable.
    prof, ref = tacholess_speed(x, fs, GEOMETRY, 50.0, tolerance=0.7, reference="vc")
    assert ref == "vc"
    rel = prof.shaft_hz / _truth_hz(run, prof.t_s) - 1.0
    # Frames of 0.25 s average a speed that changes by ±8 % within them at the low end; the ridge centre
    # stays within 1.6 % (measured); 3 % is the stated tolerance, rms 1 %.
    assert np.max(np.abs(rel)) < 0.03
    assert np.sqrt(np.mean(rel**2)) < 0.01
    assert np.mean(prof.confidence) > 0.7
    assert speed_variation(prof) > 0.9  # a 5:1 run-up keeps most of its range through the percentiles


@pytest.mark.parametrize("kind", ["outer", "inner", "ball"])
def test_runup_is_diagnosed_right_in_orders_and_wrong_at_constant_speed(runups, kind):
    x, fs, tacho, run = runups[kind]
    speed = shaft_speed(x, fs, GEOMETRY, tacho=tacho)
    mean_hz = speed.mean_hz
    assert mean_hz == pytest.approx(50.0, rel=2e-3)  # (1000 + 5000)/2 rpm, a linear ramp
    const = diagnose_signal(x, fs, GEOMETRY, mean_hz)
    assert const.fault != FAULT[kind]  # smeared over 17–83 Hz × the defect order: blind at any one speed
    d = diagnose_orders(x, fs, GEOMETRY, speed)
    assert d.fault == FAULT[kind]
    assert d.confidence > 0.9
    # Everything reported in Hz at the mean speed: the defect frequencies are their orders × the mean.
    f = defect_frequencies(GEOMETRY, mean_hz)
    assert d.frequencies.bpfo == pytest.approx(f.bpfo, rel=1e-9)
    assert d.frequencies.bpfi == pytest.approx(f.bpfi, rel=1e-9)
    assert d.shaft_hz == pytest.approx(mean_hz, rel=1e-9)  # no refinement in the envelope path
    for e in d.evidence:
        assert e.expected_hz > 10.0 and abs(e.found_hz / e.expected_hz - 1.0) <= 0.035  # slip tolerance 3 %
    od = d.provenance["order_domain"]
    assert od["method"] == "envelope" and od["speed"]["source"] == "tacho"
    assert od["speed"]["min_hz"] < 20.0 and od["speed"]["max_hz"] > 80.0
    assert "order domain" in d.reason
    # The time-domain band lies above the lines at the top speed and below Nyquist.
    assert 4 * f.bpfi < d.band_hz[0] < d.band_hz[1] <= fs / 2


def test_angle_method_runs_and_says_so(runups):
    x, fs, tacho, _ = runups["outer"]
    d = diagnose_orders(x, fs, GEOMETRY, shaft_speed(x, fs, GEOMETRY, tacho=tacho), method="angle")
    assert d.provenance["order_domain"]["method"] == "angle"
    assert d.fault == "outer_race"  # the outer race survives the raw-angle path too (docs: inner does not)
    with pytest.raises(InputError):
        diagnose_orders(x, fs, GEOMETRY, shaft_speed(x, fs, GEOMETRY, tacho=tacho), method="bogus")


def test_auto_switches_on_tacho_and_on_a_confident_tacholess_ridge(runups):
    x, fs, tacho, _ = runups["inner"]
    d = diagnose_auto(x, fs, GEOMETRY, None, tacho=tacho)
    assert d.provenance["speed_check"]["path"] == "order"
    assert d.fault == "inner_race"
    x, fs, _, _ = runups["outer"]
    d = diagnose_auto(x, fs, GEOMETRY, 50.0, search=0.7, reference="vc")
    assert d.provenance["speed_check"]["path"] == "order"
    assert d.provenance["speed_check"]["source"] == "tacholess"
    assert d.fault == "outer_race"


def test_auto_keeps_the_constant_path_at_constant_speed():
    # Trial 7 of the DOE (inner race at 5000 rpm), 1 s, with a tacho: no variation, the constant path, and
    # exactly what diagnose_signal says at the same speed.
    sim = simulate(defects=[Defect(kind="inner")], rpm=5000.0, duration_s=1.0, fs=25600.0, sensor=True)
    x = sim.accel_ms2[:, 0]
    tacho = tacho_signal(np.unwrap(sim.shaft_angle))
    d = diagnose_auto(x, sim.fs, GEOMETRY, 5000 / 60.0, tacho=tacho)
    ref = diagnose_signal(x, sim.fs, GEOMETRY, 5000 / 60.0)
    assert d.provenance["speed_check"]["path"] == "constant"
    assert d.provenance["speed_check"]["variation"] < 1e-3
    assert (d.fault, d.confidence, d.evidence, d.band_hz) == (ref.fault, ref.confidence, ref.evidence, ref.band_hz)


def test_auto_leaves_a_cwru_record_unchanged():
    # A bundled CWRU excerpt (Case Western Reserve University Bearing Data Center), constant speed, no tacho:
    # the tacholess check must not move it off the validated constant-speed path.
    from monitor.cli.demo import sample_paths
    from monitor.io.readers import read_recording

    s = read_recording({p.name: p for p in sample_paths()}["cwru_ir007_1hp.npz"])
    g = lookup_bearing("6205")
    d = diagnose_auto(s.samples, s.fs, g, s.rpm / 60.0)
    ref = diagnose_signal(s.samples, s.fs, g, s.rpm / 60.0)
    assert d.provenance["speed_check"]["path"] == "constant"
    assert (d.fault, d.confidence, d.evidence) == (ref.fault, ref.confidence, ref.evidence)


def test_untrusted_tacholess_ridge_keeps_the_constant_path():
    # White noise has no ridge: whatever path the tracker wanders along has a low confidence, so even an
    # apparent variation does not switch to the order domain.
    rng = np.random.default_rng(1)
    fs = 12000.0
    x = rng.standard_normal(int(4 * fs))
    d = diagnose_auto(x, fs, lookup_bearing("6205"), 30.0)
    check = d.provenance["speed_check"]
    assert check["path"] == "constant"
    assert check["confidence"] < 0.7


def test_speed_varies_and_its_inputs():
    t = np.linspace(0, 2, 41)
    flat = SpeedProfile(t, np.full(t.size, 30.0), np.ones(t.size), "tacho")
    ramp_p = SpeedProfile(t, np.linspace(30.0, 31.0, t.size), np.ones(t.size), "tacho")
    assert not speed_varies(flat)
    # 30 → 31 Hz is 3.3 % end to end; the 5–95 % percentiles keep 90 % of it: 3.0 % > 2 %.
    assert speed_varies(ramp_p, 0.02) and not speed_varies(ramp_p, 0.04)
    # A glitch (confidence 0) does not count.
    glitch = SpeedProfile(t, np.where(np.arange(t.size) == 20, 60.0, 30.0), (np.arange(t.size) != 20).astype(float), "tacho")
    assert not speed_varies(glitch)
    with pytest.raises(InputError):
        speed_varies(flat, 0.0)
    with pytest.raises(InputError):
        diagnose_auto(np.zeros(100), 1000.0, GEOMETRY)  # no speed source at all


def test_cli_diagnose_uses_the_tacho_channel(runups, tmp_path, capsys):
    import json

    from monitor.cli import main

    x, fs, tacho, _ = runups["inner"]
    path = tmp_path / "runup.npz"
    np.savez(path, accel=x, tacho=tacho, fs=np.float64(fs))  # no rpm in the file: the tacho gives it
    assert main(["diagnose", str(path), "--bearing", "kankar2011", "--channel", "accel", "--tacho", "tacho",
                 "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["fault"] == "inner_race"
    assert d["provenance"]["speed_check"]["path"] == "order"
    assert d["provenance"]["order_domain"]["speed"]["source"] == "tacho"
    assert d["shaft_hz"] == pytest.approx(50.0, rel=2e-3)
    # Text output says which path was used.
    assert main(["diagnose", str(path), "--bearing", "kankar2011", "--channel", "accel", "--tacho", "tacho"]) == 0
    assert "order domain (envelope)" in capsys.readouterr().out
    # Bad input is one line and exit 2.
    assert main(["diagnose", str(path), "--bearing", "kankar2011", "--channel", "accel", "--tacho", "tacho",
                 "--ppr", "0"]) == 2
    assert "pulses per revolution" in capsys.readouterr().err
    assert main(["diagnose", str(path), "--bearing", "kankar2011", "--channel", "accel"]) == 2
    assert "shaft speed" in capsys.readouterr().err


@pytest.mark.parametrize("fault", ["outer_race", "inner_race", "ball"])
def test_physical_impulse_train_on_a_6205_runup(fault):
    # Independent of the rig: a CWRU-like 6205 at 12 kHz running up 20 → 35 Hz in 4 s; impacts at shaft
    # angles k/order revolutions (1 % random slip of the spacing) ring a 3.5 kHz mode, the inner race's
    # amplitude modulated at the shaft rate and the ball's at FTF (load-zone passage, Randall & Antoni
    # 2011 §2.2), in white noise of half the ring's amplitude.
    g = lookup_bearing("6205")
    f1 = defect_frequencies(g, 1.0)
    order = {"outer_race": f1.bpfo, "inner_race": f1.bpfi, "ball": f1.two_bsf}[fault]
    fs, dur = 12000.0, 4.0
    t = np.arange(int(fs * dur)) / fs
    prof = ramp(1200.0, 2100.0, dur)
    theta = prof.angle(t)
    rev = theta / (2 * np.pi)
    rng = np.random.default_rng(3)
    x = 0.5 * rng.standard_normal(t.size)
    k = np.arange(int(rev[-1] * order))
    imp_rev = (k + 0.01 * rng.standard_normal(k.size)) / order
    ring_t = np.arange(150) / fs
    ring = np.exp(-600.0 * ring_t) * np.sin(2 * np.pi * 3500.0 * ring_t)
    for r_k, i in zip(imp_rev, (np.interp(imp_rev, rev, t) * fs).astype(int)):
        amp = {"outer_race": 1.0, "inner_race": 1 + 0.8 * np.cos(2 * np.pi * r_k),
               "ball": 1 + 0.8 * np.cos(2 * np.pi * r_k * f1.ftf)}[fault]
        if i + ring.size < t.size:
            x[i:i + ring.size] += amp * ring
    speed = shaft_speed(x, fs, g, tacho=tacho_signal(theta))
    assert diagnose_signal(x, fs, g, speed.mean_hz).fault == "healthy"  # lines smeared over ±27 %
    d = diagnose_orders(x, fs, g, speed)
    assert d.fault == fault and d.confidence > 0.9
    assert diagnose_orders(x, fs, g, speed, method="angle").fault == fault  # a 1.75:1 run-up: both paths work
