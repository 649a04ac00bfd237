"""The streaming block source: continuity across blocks, speed changes, pacing, units, bad input."""
from __future__ import annotations

import math
import time

import numpy as np
import pytest

from simulator import InputError
from simulator.defects import Defect
from simulator.params import G, RigParameters
from simulator.rig import Rig, simulate
from simulator.trials import TRIALS, run_trials, trial

ALL = (Defect(kind="outer"), Defect(kind="inner"), Defect(kind="ball", shape="pit"))


@pytest.mark.parametrize("sensor", [False, True])
def test_one_long_run_equals_the_same_run_in_pieces(sensor):
    long = Rig(None, ALL, rpm=4000, fs=25600, sensor=sensor, settle_s=0.01).read(3000)
    rig = Rig(None, ALL, rpm=4000, fs=25600, sensor=sensor, settle_s=0.01)
    pieces = [rig.read(n) for n in (1000, 777, 1, 1222)]
    for name in ("accel_ms2", "rotor_accel_ms2", "displacement_m", "velocity_ms", "shaft_angle", "cage_angle"):
        joined = np.concatenate([getattr(b, name) for b in pieces])
        # Bit for bit: the state, the angles and the noise generator are carried, nothing is recomputed.
        assert np.array_equal(joined, getattr(long, name)), name
    assert [b.seq for b in pieces] == [0, 1, 2, 3]
    assert pieces[2].t0_s == pytest.approx(1777 / 25600, abs=1e-15)


def shaft_speed_rpm(block) -> np.ndarray:
    dphi = np.diff(np.unwrap(block.shaft_angle))
    return dphi * block.fs * 60 / (2 * np.pi)


def test_speed_changes_between_blocks_and_ramps_within_one():
    rig = Rig(None, (Defect(kind="outer"),), rpm=1000, fs=10000, settle_s=0.0)
    a = rig.read(500)
    b = rig.read(500, rpm=3000)
    c = rig.read(1000, rpm_end=1500)
    d = rig.read(200)
    assert np.allclose(shaft_speed_rpm(a), 1000, rtol=1e-9)
    assert np.allclose(shaft_speed_rpm(b), 3000, rtol=1e-9)
    speeds = shaft_speed_rpm(c)
    # A linear ramp 3000 → 1500 rpm over the block: mid-interval speeds on a straight line.
    t_mid = (np.arange(len(speeds)) + 1.5) / c.fs
    assert np.allclose(speeds, 3000 - 1500 * t_mid / 0.1, rtol=1e-6)
    assert np.allclose(shaft_speed_rpm(d), 1500, rtol=1e-9)
    assert (c.rpm, c.rpm_end, rig.rpm) == (3000, 1500, 1500)
    # The motion stays bounded and finite through the speed changes.
    assert np.isfinite(d.accel_ms2).all() and np.abs(d.displacement_m).max() < 1e-4


def test_simulate_ramp_matches_the_rig_read_in_chunks():
    sim = simulate(None, (), rpm=1000, rpm_end=2000, duration_s=0.3, fs=5000, settle_s=0.0)
    assert sim.accel_ms2.shape == (1500, 2)
    speeds = np.diff(np.unwrap(sim.shaft_angle)) * sim.fs * 60 / (2 * np.pi)
    assert speeds[0] == pytest.approx(1000, rel=2e-3) and speeds[-1] == pytest.approx(2000, rel=2e-3)


def test_paced_blocks_are_not_delivered_before_their_time():
    rig = Rig(None, (), rpm=3000, fs=10000, settle_s=0.0)
    t0 = time.monotonic()
    blocks = list(rig.blocks(200, n_blocks=3, realtime=True))
    # Pacing is a correctness property (a real sensor cannot deliver the future), not a speed figure:
    # 3 blocks of 20 ms cannot all be out before 60 ms.
    assert time.monotonic() - t0 >= 0.06 - 1e-3
    assert [b.seq for b in blocks] == [0, 1, 2]
    fast = list(Rig(None, (), rpm=3000, fs=10000, settle_s=0.0).blocks(200, n_blocks=3,
                                                                    speed=lambda t: 3000 + 1e4 * t))
    assert [b.rpm for b in fast] == pytest.approx([3000, 3200, 3400])


def test_units_and_sensor_path():
    rig = Rig(None, (Defect(kind="outer"),), rpm=5000, fs=25600, sensor=True, settle_s=0.05)
    b = rig.read(2560)
    assert b.accel_g == pytest.approx(b.accel_ms2 / G)
    assert G == 9.80665
    # The sensor output is gain·(rotor + housing mode) + noise; noise alone is the difference to the
    # same run without noise (same seed, same dynamics), white with the configured RMS.
    quiet = RigParameters(sensor={"noise_ms2_rms": 0.0})
    q = Rig(quiet, (Defect(kind="outer"),), rpm=5000, fs=25600, sensor=True, settle_s=0.05).read(2560)
    noise = b.accel_ms2 - q.accel_ms2
    # 5120 Gaussian samples: the RMS estimate is within ~1 % (1/sqrt(2n)); 5 % leaves margin.
    assert noise.std() == pytest.approx(RigParameters().sensor.noise_ms2_rms, rel=0.05)
    assert abs(np.corrcoef(noise[:-1, 0], noise[1:, 0])[0, 1]) < 0.1  # white
    # The housing mode rings at its natural frequency: the modal part peaks within 5 % of it.
    modal = q.accel_ms2 - q.rotor_accel_ms2
    spec = np.abs(np.fft.rfft(modal[:, 0] * np.hanning(len(modal))))
    f = np.fft.rfftfreq(len(modal), 1 / q.fs)
    assert f[np.argmax(spec)] == pytest.approx(quiet.sensor.resonance_hz, rel=0.05)


@pytest.mark.parametrize("kwargs", [dict(rpm=0), dict(rpm=-5), dict(rpm=math.nan), dict(rpm=1e6),
                                    dict(rpm=1000, fs=10), dict(rpm=1000, settle_s=-1)])
def test_bad_input_is_an_input_error(kwargs):
    with pytest.raises(InputError):
        Rig(None, (), **kwargs)


def test_trial_presets_follow_table_4():
    assert [(t.outer, t.inner, t.ball, t.rpm) for t in TRIALS.values()] == [
        (False, False, False, 1000), (True, False, False, 1000), (False, True, False, 1000),
        (False, False, True, 1000), (False, False, False, 5000), (True, False, False, 5000),
        (False, True, False, 5000), (False, False, True, 5000)]
    assert [t.expected_fault for t in TRIALS.values()][4:] == ["healthy", "outer_race", "inner_race", "ball"]
    with pytest.raises(InputError):
        trial(9)


def test_trials_on_a_pool_equal_serial_runs():
    pooled = run_trials([2, 7], duration_s=0.05, fs=5000, workers=2)
    serial = run_trials([2, 7], duration_s=0.05, fs=5000, workers=1)
    for a, b in zip(pooled, serial):
        assert np.array_equal(a.accel_ms2, b.accel_ms2) and a.label == b.label
