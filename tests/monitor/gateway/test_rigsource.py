"""The virtual rig on the wire: configuration checks and contiguous, decodable blocks per axis."""
from __future__ import annotations

import pytest

from monitor import wire
from monitor.gateway.rigsource import load_rig_config, publish_rig
from monitor.transports import SequenceChecker, make_transport
from simulator.errors import InputError


def test_rig_config_is_validated():
    with pytest.raises(InputError, match="give trial = N, or defects and rpm"):
        load_rig_config(data={"bearings": [{"id": "a", "defects": "outer"}]})
    with pytest.raises(InputError, match="bearings.0.axes"):
        load_rig_config(data={"bearings": [{"id": "a", "trial": 6, "axes": ["z"]}]})
    with pytest.raises(InputError, match="bearings.0.id"):
        load_rig_config(data={"bearings": [{"id": "A B", "trial": 6}]})
    with pytest.raises(InputError, match="bearings.0.defects: unknown defect"):
        load_rig_config(data={"bearings": [{"id": "a", "defects": "outre", "rpm": 100}]})
    with pytest.raises(InputError, match="colour"):
        load_rig_config(data={"bearings": [{"id": "a", "trial": 6, "colour": "red"}]})


def test_published_blocks_are_contiguous_per_axis():
    cfg = load_rig_config(data={"site": "s1", "block_s": 0.05, "bearings": [
        {"id": "spalled", "machine": "rig", "defects": "outer", "rpm": 3000},
        {"id": "healthy", "machine": "rig", "trial": 1, "axes": ["x"]}]})
    with make_transport("virtual", channel="rigsource") as tx, make_transport("virtual", channel="rigsource") as rx:
        rx.subscribe("plant/s1/rig/**")
        n = publish_rig(cfg, tx, duration_s=0.5, realtime=False)
        msgs = [rx.recv(1.0) for _ in range(n)]
    assert n == 10 * 3  # 0.5 s in 0.05 s blocks, three axes
    checker = SequenceChecker()
    ends: dict[str, int] = {}
    for m in msgs:
        b = wire.decode(m.payload)
        assert b.n == 1280 and b.fs == 25_600.0
        assert checker.check(m.key, b.seq) == 0
        if m.key in ends:
            assert b.t0_ns == ends[m.key]  # exactly contiguous in time
        ends[m.key] = b.t_end_ns
    assert sorted(ends) == ["plant/s1/rig/healthy/accel/x", "plant/s1/rig/spalled/accel/x", "plant/s1/rig/spalled/accel/y"]


def test_a_stream_s_noise_seed():
    """``seed`` seeds the accelerometer noise: absent, the rig parameters' own (0); given, the rig that
    `simulator.rig.Rig` builds with that seed, and another noise (the only difference: the rig is otherwise
    deterministic)."""
    import numpy as np

    from simulator.params import RigParameters
    from simulator.rig import Rig

    def first_block(**extra):
        cfg = load_rig_config(data={"bearings": [{"id": "h", "defects": "none", "rpm": 3000, **extra}]})
        return cfg.bearings[0].build().read(2560).accel_ms2

    p = RigParameters()
    seven = Rig(p.model_copy(update={"sensor": p.sensor.model_copy(update={"seed": 7})}), rpm=3000, sensor=True)
    assert np.array_equal(first_block(), first_block(seed=0))
    assert np.array_equal(first_block(seed=7), seven.read(2560).accel_ms2)
    assert not np.array_equal(first_block(seed=7), first_block())
