"""Hertz contact stiffness (Harris) and the defect geometry."""
from __future__ import annotations

import math

import numpy as np
import pytest

from simulator import InputError, lookup_bearing
from simulator import newmark as nm
from simulator.contact import KANKAR2011_STIFFNESS, bearing_stiffness, point_contact
from simulator.defects import Defect, pack_defects, parse_defects, profile
from simulator.params import RigParameters, step_for

G = lookup_bearing("kankar2011")


def test_circular_contact_reduces_to_classical_hertz():
    # Ball on a (nearly) flat plate: Q = 4/3·E*·sqrt(R)·δ^1.5 with 1/E* = 2(1−ν²)/E, R the ball radius
    # (Johnson, Contact Mechanics, Eq. 4.23). 1e3 m race radii leave curvature terms of ~1e-6.
    d, e, nu = 10e-3, 208e9, 0.3
    c = point_contact(d, 2e3, 1e3, concave_race=False, youngs_modulus=e, poisson_ratio=nu)
    e_star = e / (2 * (1 - nu ** 2))
    assert c.kappa == pytest.approx(1.0, abs=1e-3)
    assert c.stiffness == pytest.approx(4 / 3 * e_star * math.sqrt(d / 2), rel=1e-4)


def test_kankar_bearing_stiffness_and_the_papers_value():
    k = bearing_stiffness(G)
    # PAPER.md §3: 7.17e9 N/m^1.5 from Hertz with conformity 0.52 (independent prototype); 1 % margin
    # for the elliptic-integral approximation it may have used.
    assert k == pytest.approx(7.17e9, rel=0.01)
    assert KANKAR2011_STIFFNESS == pytest.approx(2.366e10, rel=1e-3)
    assert KANKAR2011_STIFFNESS / k == pytest.approx(3.3, abs=0.05)
    assert RigParameters(stiffness="kankar2011").contact_stiffness == KANKAR2011_STIFFNESS
    # Tighter conformity (0.51) makes a longer, stiffer contact ellipse.
    assert bearing_stiffness(G, inner_conformity=0.51, outer_conformity=0.51) > k


def test_angular_widths_follow_the_geometry():
    # PAPER.md §3: 2 mm on the outer race is 2/(Do/2) = 0.1415 rad; 1 mm on the inner race 0.1067 rad.
    assert 2 * Defect(kind="outer").angular_half_width(G) == pytest.approx(0.1415, abs=5e-5)
    assert 2 * Defect(kind="inner").angular_half_width(G) == pytest.approx(0.1067, abs=5e-5)
    assert 2 * Defect(kind="ball").angular_half_width(G) == pytest.approx(2e-3 / (G.ball_diameter / 2))


def test_bump_profile_flat_top_and_smooth_edges():
    row = pack_defects([Defect(kind="outer", depth_m=1e-6)], G)[0]
    hw = row[2]
    u = np.linspace(-1.2, 1.2, 2401) * hw
    s = profile(u, row)
    assert s.max() == pytest.approx(1e-6) and s.min() == 0.0
    assert (s[np.abs(u) <= 0.79 * hw] == 1e-6).all() and (s[np.abs(u) >= hw] == 0).all()
    # Smooth edges: the numerical second derivative is bounded by the quintic's, depth·(10/√3)/ramp²
    # (ramp = 0.2 half widths); a step or a kink would make it grow without bound as the grid refines.
    d2 = np.abs(np.diff(s, 2)).max() / (u[1] - u[0]) ** 2
    assert d2 <= 1e-6 * (10 / math.sqrt(3)) / (0.2 * hw) ** 2 * 1.02
    # Periodic in the angle.
    assert profile(u + 2 * np.pi, row) == pytest.approx(s)


def test_pit_is_bridged_by_the_ball_when_narrow():
    deep = pack_defects([Defect(kind="outer", shape="pit", depth_m=1e-3)], G)[0]
    shallow = pack_defects([Defect(kind="outer", shape="pit", depth_m=10e-6)], G)[0]
    r = Defect(kind="outer").contact_radius(G)
    # A ball cannot reach the bottom of a 1 mm deep, 2 mm wide pit: it drops at most (w/2)²/(2R).
    assert profile(np.array([0.0]), deep)[0] == pytest.approx(-(1e-3) ** 2 / (2 * r))
    assert profile(np.array([0.0]), shallow)[0] == pytest.approx(-10e-6)
    assert 1 / r == pytest.approx(2 / G.ball_diameter - 2 / G.outer_race_diameter)


def test_numba_profile_equals_the_numpy_profile():
    for d in (Defect(kind="inner", depth_m=3e-6, edge_fraction=0.3), Defect(kind="ball", shape="pit")):
        row = pack_defects([d], G)[0]
        for off in np.linspace(-7, 7, 301):
            a = nm._profile(off, row[2], row[3], row[4], row[5], row[7], row[8])
            assert a == pytest.approx(profile(np.array([off]), row)[0], rel=1e-12, abs=1e-20)


def test_parse_defects_and_errors():
    assert parse_defects("none") == ()
    assert [d.kind for d in parse_defects("outer, Ball")] == ["outer", "ball"]
    for bad in ("", "cage", "outer,outer", "none,outer"):
        with pytest.raises(InputError):
            parse_defects(bad)
    with pytest.raises(InputError):
        pack_defects([Defect(kind="ball", ball_index=8)], G)
    with pytest.raises(InputError):
        Defect(kind="ball", width_m=0.01).angular_half_width(G)


def test_step_divides_the_output_interval():
    assert step_for(25600, 1e-5) == (pytest.approx(1 / 102400), 4)
    assert step_for(100000, 1e-5) == (pytest.approx(1e-5), 1)
    dt, k = step_for(44100, 1e-5)
    assert dt <= 1e-5 and k * dt == pytest.approx(1 / 44100)
