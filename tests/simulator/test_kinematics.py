"""Kinematics against published numbers: PAPER.md Table 3 and CWRU's defect-frequency multipliers."""
import math

import pytest

from simulator import BearingGeometry, InputError, UnknownBearingError, defect_frequencies, lookup_bearing, parse_geometry


def test_paper_table3_standard_bsf():
    g = lookup_bearing("kankar2011")
    for rpm, expect in [
        (1000, dict(ftf=6.65, vc=53.16, bpfi=80.18, bpfo=53.16, bsf=39.44)),
        (5000, dict(ftf=33.22, vc=265.79, bpfi=400.88, bpfo=265.79, bsf=197.18)),
    ]:
        f = defect_frequencies(g, rpm / 60)
        for key, value in expect.items():
            # Table 3 prints two decimals: the formula must agree to the printed rounding.
            assert getattr(f, key) == pytest.approx(value, abs=0.006), (rpm, key)


def test_paper_bsf_convention_is_a_named_option():
    g = lookup_bearing("kankar2011")
    paper = defect_frequencies(g, 1000 / 60, bsf_convention="kankar2011")
    std = defect_frequencies(g, 1000 / 60)
    # The printed 41.14 Hz is D/(2d)·fr = 41.12 Hz; the 0.02 Hz gap is the paper's own rounding of D.
    assert paper.bsf == pytest.approx(41.14, abs=0.03)
    assert paper.bsf / std.bsf == pytest.approx(1 / (1 - g.diameter_ratio**2))


def test_cwru_multipliers():
    f = defect_frequencies(lookup_bearing("6205"), 1.0)
    # CWRU publishes five significant figures; its FTF (0.39828) is itself 3e-5 below the formula with
    # its own dimensions (0.39831), so 5e-5 is the tightest tolerance the published table supports.
    assert f.bpfi == pytest.approx(5.4152, abs=5e-5)
    assert f.bpfo == pytest.approx(3.5848, abs=5e-5)
    assert f.ftf == pytest.approx(0.39828, abs=5e-5)
    assert f.two_bsf == pytest.approx(4.7135, abs=5e-5)
    assert f.vc == f.bpfo


@pytest.mark.parametrize("spelling", ["6205", "SKF 6205-2RS JEM", "6205-2RS", "skf_6205_2rs1/c3", "6205ZZ", "cwru-de"])
def test_lookup_tolerates_spellings(spelling):
    assert lookup_bearing(spelling).name == "6205"


def test_unknown_bearing_lists_close_matches():
    with pytest.raises(UnknownBearingError, match="close matches: .*6205"):
        lookup_bearing("6z05")


def test_catalogue_entries_cite_sources():
    from simulator import catalogue

    for name, g in catalogue().items():
        assert g.source, name
        assert g.balls * g.ball_diameter < math.pi * g.pitch_diameter


def test_geometry_validation():
    with pytest.raises(ValueError):
        BearingGeometry(balls=30, ball_diameter=0.01, pitch_diameter=0.04)
    with pytest.raises(InputError):
        parse_geometry("balls=9,ball_mm=7.94")
    g = parse_geometry("balls=9,ball_mm=7.94,pitch_mm=39.04,angle_deg=0")
    assert defect_frequencies(g, 1.0).bpfi == pytest.approx(5.4152, abs=5e-5)


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_bad_speed(bad):
    with pytest.raises(InputError):
        defect_frequencies(lookup_bearing("6205"), bad)
