"""The compiled `match_family` gives the per-line implementation's result bit for bit.

The reference is `monitor.dsp.peaks._match_family_numpy`, the line-by-line form (`peak_near`, `local_floor`,
`_median`) that was the whole implementation before the kernel and is its fallback; every Line field is
compared bit for bit.
"""
import math
import struct

import numpy as np
import pytest

from monitor.dsp import peaks
from monitor.dsp.peaks import FamilyMatch, Line, floor_curve, match_family


# The reference: the line-by-line form kept in `monitor.dsp.peaks` (the kernel's fallback), taken before any
# test patches the module. It was the whole implementation before the kernel (compared with a verbatim copy
# of it when the kernel came in, commit c75b26e).
_ref_match_family = peaks._match_family_numpy


def _bits(v):
    return struct.pack("<d", v)


def _same(a: FamilyMatch, b: FamilyMatch):
    assert type(a) is type(b) is FamilyMatch
    assert (a.name, a.expected_hz) == (b.name, b.expected_hz)
    assert len(a.harmonics) == len(b.harmonics) and len(a.sidebands) == len(b.sidebands)
    for x, y in zip(a.lines, b.lines):
        assert type(x) is type(y) is Line
        assert x.name == y.name
        for f in ("expected_hz", "found_hz", "amplitude", "floor", "snr"):
            u, v = getattr(x, f), getattr(y, f)
            assert type(u) is type(v) is float, (f, type(u), type(v))
            # bit for bit (NaN == NaN here; signed zeros distinguished)
            assert _bits(u) == _bits(v), (x.name, f, u, v)
        assert x == y or any(math.isnan(getattr(x, f)) for f in ("floor", "snr"))


def _case(rng):
    step = float(rng.choice([0.05, 0.1, 0.25, 0.5, 1.0, 0.3125]))
    k = int(rng.integers(200, 4000))
    f = np.arange(k) * step
    a = rng.rayleigh(float(rng.uniform(0.1, 3.0)), k)
    kind = rng.integers(0, 10)
    if kind == 0:
        a = rng.integers(0, 4, k).astype(float)            # ties
    elif kind == 1:
        a[rng.integers(0, k, k // 3)] = 0.0                # many zeros (zero floors)
    elif kind == 2:
        a[:] = 0.0
        a[rng.integers(0, k, 5)] = 1.0                      # noise-free synthetic: zero floor, capped SNR
    elif kind == 3:
        a[:] = 0.0                                          # all zero: snr 0
    f_top = f[-1]
    # Fundamentals anywhere, including next to both ends of the spectrum.
    where = rng.integers(0, 4)
    if where == 0:
        f0 = float(rng.uniform(step, 0.05 * f_top))
    elif where == 1:
        f0 = float(rng.uniform(0.6, 1.0) * f_top)
    else:
        f0 = float(rng.uniform(0.01, 0.5) * f_top)
    nh = int(rng.integers(0, 8))
    for h in range(1, nh + 1):
        i = int(round(h * f0 * (1 + rng.uniform(-0.02, 0.02)) / step))
        if 0 <= i < k:
            a[i] += float(rng.uniform(0, 30))
    kw = dict(harmonics=int(rng.integers(1, 9)), tolerance=float(rng.choice([0.0, 0.01, 0.03, 0.1, 0.3])))
    if rng.random() < 0.7:
        kw["sideband_hz"] = float(rng.choice([rng.uniform(0.1, 0.3) * f0, rng.uniform(0, 3) * step, 0.0, -1.0]))
        kw["sideband_name"] = str(rng.choice(["fr", "ftf"]))
    if rng.random() < 0.7:
        kw["resolution_hz"] = float(step * rng.choice([1.0, 2.0, 0.5, 3.7]))
    if rng.random() < 0.5:
        fl = floor_curve(a, int(rng.integers(4, 64)))
        if rng.random() < 0.2:
            fl = fl[: int(rng.integers(1, fl.size + 1))]    # shorter floor: clamped index
        if rng.random() < 0.2:
            fl = np.where(rng.random(fl.size) < 0.3, 0.0, fl)
        kw["floor"] = fl
    return f, a, f0, kw


def _compare(f, a, name, f0, **kw):
    try:
        want = _ref_match_family(f, a.copy(), name, f0, **kw)
    except Exception as e:  # InputError, or e.g. the ValueError of a NaN tolerance: the same one
        with pytest.raises(type(e)) as got:
            match_family(f, a, name, f0, **kw)
        assert type(got.value) is type(e) and str(got.value) == str(e)
        return 0
    a0 = a.copy()
    got = match_family(f, a, name, f0, **kw)
    assert np.array_equal(a, a0, equal_nan=True)  # the spectrum is not modified
    _same(got, want)
    return len(want.lines)


@pytest.mark.parametrize("compiled", [True, False])
def test_match_family_bit_identical_on_random_spectra(compiled, monkeypatch):
    """compiled: the kernel against the numpy form, bit for bit, with no case falling back. Not compiled
    (numba unavailable): the comparison is then of the numpy form with itself; what that case checks is
    that every call takes the fallback and none fails."""
    if compiled:
        assert peaks._FAMILY_KERNEL.get() is not False
    else:
        monkeypatch.setattr(peaks._FAMILY_KERNEL, "value", False)
    slow = []
    numpy_form = peaks._match_family_numpy
    monkeypatch.setattr(peaks, "_match_family_numpy", lambda *a, **k: slow.append(1) or numpy_form(*a, **k))
    rng = np.random.default_rng(12345)
    lines = 0
    for _ in range(600):
        f, a, f0, kw = _case(rng)
        lines += _compare(f, a, "bpfi", f0, **kw)
    assert lines > 2500
    assert len(slow) == (0 if compiled else 600)  # every case through the kernel, or none


def test_match_family_bit_identical_with_nans_and_odd_inputs():
    rng = np.random.default_rng(7)
    f = np.arange(2000) * 0.5
    a = rng.rayleigh(1.0, f.size)
    a[[100, 400, 401, 1500]] = np.nan
    a[[700, 900]] = np.inf
    for f0 in (50.0, 100.3, 200.1, 350.0, 449.7, 950.0, 999.0, 2000.0):
        for fl in (None, floor_curve(a, 32)):
            for tol in (0.03, 0.5, float("nan")):
                _compare(f, a, "bsf", f0, harmonics=5, tolerance=tol, sideband_hz=12.5, resolution_hz=1.0,
                         floor=fl)
    # float32 spectra, a non-contiguous view, a list floor: the numpy path, the same as before.
    _compare(f, a.astype(np.float32), "x", 100.0, sideband_hz=7.0)
    _compare(f, np.repeat(a, 2)[::2], "x", 100.0, sideband_hz=7.0)
    for bad in (0.0, -3.0, float("nan"), float("inf")):
        _compare(f, a, "x", bad)


def test_real_envelope_spectrum_calls_bit_identical():
    from monitor.analysis import diagnosis as D
    from monitor.dsp import features as F
    from simulator import lookup_bearing
    from simulator.defects import Defect
    from simulator.rig import Rig

    rig = Rig(defects=[Defect(kind="inner")], rpm=3000, fs=25600.0, sensor=True)
    rig.read(25600)
    x = rig.read(25600).accel_ms2[:, 0]
    calls = []

    def rec(*args, **kw):
        calls.append((args, kw))
        return match_family(*args, **kw)

    mp = pytest.MonkeyPatch()
    try:
        mp.setattr(F, "match_family", rec)
        mp.setattr(D, "match_family", rec)
        F.extract_features(x, 25600.0, lookup_bearing("kankar2011"), 50.0)
        D.diagnose_signal(x, 25600.0, lookup_bearing("kankar2011"), 50.0)
    finally:
        mp.undo()
    assert len(calls) >= 8
    for args, kw in calls:
        _same(match_family(*args, **kw), _ref_match_family(*args, **kw))


def test_warm_up_loads_the_kernel():
    peaks.warm_up()
    assert peaks._FAMILY_KERNEL.get() is not False
