"""Designs of experiments: the paper's design, factorials, CCD, Box–Behnken, coding, alias structure.

Truths used: definitions of each design (run counts, levels), orthogonality of two-level factorial columns,
rotatability of the CCD at α = n_F^(1/4) (Box & Hunter 1957) and orthogonality of centred squares at the
orthogonal α (Myers & Montgomery 2002, §7.4), and defining relations worked out by hand.
"""
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from models.doe import (Factor, box_behnken, central_composite, fractional_factorial, full_factorial,
                        kankar2011_design, make_design)
from models.rsm import PACKAGED_TABLES, read_table
from models.terms import model_matrix, parse_terms
from simulator.errors import InputError


def factors(k, lo=-1.0, hi=1.0):
    return [Factor(n, lo, hi) for n in "ABCDEFG"[:k]]


def test_kankar_design_is_table4():
    d = kankar2011_design()
    t = read_table(PACKAGED_TABLES["table4"])
    assert np.array_equal(d.natural, np.column_stack([t[k] for k in "ABCD"]))
    assert set(np.unique(d.coded)) == {-1.0, 1.0}


def test_kankar_alias_structure_names_ab_ac_bc():
    al = kankar2011_design().alias_structure("2fi")
    assert al.not_estimable == ["A*B", "A*C", "B*C"]
    assert [t.name for t in al.estimable] == ["Intercept", "A", "B", "C", "D", "A*D", "B*D", "C*D"]
    # The stated confounding holds on the runs: A*B = −1 − A − B in coded units.
    c = kankar2011_design().coded_columns()
    assert al.aliases["A*B"] == pytest.approx({"Intercept": -1.0, "A": -1.0, "B": -1.0})
    assert np.allclose(c["A"] * c["B"], -1 - c["A"] - c["B"])
    # Squares of a two-level factor are the intercept.
    q = kankar2011_design().alias_structure("quadratic")
    assert q.aliases["D^2"] == pytest.approx({"Intercept": 1.0})


@pytest.mark.parametrize("k", [2, 3, 4])
def test_full_factorial_orthogonal(k):
    d = full_factorial(factors(k))
    assert d.n_runs == 2 ** k
    assert len({tuple(r) for r in d.coded}) == 2 ** k
    terms, _ = parse_terms("2fi", d.factor_names)
    X = model_matrix(terms, d.coded_columns())
    assert np.allclose(X.T @ X, 2 ** k * np.eye(X.shape[1]))  # every column orthogonal, norm² = n
    assert np.array_equal(d.coded[:4, 0], [-1, 1, -1, 1])       # standard order: first factor fastest


def test_three_level_full_factorial_estimates_quadratic():
    d = full_factorial(factors(2), levels=3, centre_points=2)
    assert d.n_runs == 11
    assert d.alias_structure("quadratic").full_rank


def test_half_fraction_resolution_iv():
    d = fractional_factorial(factors(4), ["D=ABC"])
    assert d.n_runs == 8
    assert d.info["resolution"] == 4
    assert d.info["defining_relation"] == ["I = A*B*C*D"]
    assert np.array_equal(d.coded[:, 3], np.prod(d.coded[:, :3], axis=1))
    al = d.alias_structure("2fi")
    # I = ABCD: two-factor interactions are aliased in pairs
    assert al.aliases == {"B*C": {"A*D": 1.0}, "B*D": {"A*C": 1.0}, "C*D": {"A*B": 1.0}}


def test_quarter_fraction_resolution_iii_defining_relation():
    d = fractional_factorial(factors(5), {"D": "AB", "E": "-AC"})
    assert d.n_runs == 8
    assert d.info["resolution"] == 3
    # I = ABD = −ACE = −BCDE (product of the two words, signs multiply)
    assert sorted(d.info["defining_relation"]) == sorted(["I = A*B*D", "I = -A*C*E", "I = -B*C*D*E"])
    assert np.array_equal(d.coded[:, 4], -d.coded[:, 0] * d.coded[:, 2])


@pytest.mark.parametrize("bad", [["D=AD"], ["D=A"], ["X=AB"], ["D=AB", "D=AC"], ["DAB"]])
def test_bad_generators_refused(bad):
    with pytest.raises(InputError):
        fractional_factorial(factors(4), bad)


def _pred_var(design, points):
    terms, _ = parse_terms("quadratic", design.factor_names)
    X = model_matrix(terms, design.coded_columns())
    inv = np.linalg.inv(X.T @ X)
    P = model_matrix(terms, {n: points[:, i] for i, n in enumerate(design.factor_names)})
    return np.einsum("ij,jk,ik->i", P, inv, P)


@pytest.mark.parametrize("k", [2, 3])
def test_ccd_rotatable(k):
    d = central_composite(factors(k), "rotatable", centre_points=3)
    assert d.n_runs == 2 ** k + 2 * k + 3
    assert d.info["alpha"] == pytest.approx(2 ** (k / 4))
    assert d.alias_structure("quadratic").full_rank
    rng = np.random.default_rng(0)
    u = rng.normal(size=(20, k))
    pts = 1.3 * u / np.linalg.norm(u, axis=1, keepdims=True)  # 20 directions at radius 1.3
    v = _pred_var(d, pts)
    assert np.ptp(v) < 1e-9 * v.mean()  # rotatable: variance depends on the radius only
    # A face-centred CCD is not rotatable: the same check must fail (the test can tell them apart).
    f = central_composite(factors(k), "face", centre_points=3)
    assert np.ptp(_pred_var(f, pts)) > 1e-3 * _pred_var(f, pts).mean()


def test_ccd_orthogonal_alpha_makes_centred_squares_orthogonal():
    d = central_composite(factors(3), "orthogonal", centre_points=4)
    sq = d.coded ** 2
    sq -= sq.mean(axis=0)
    G = sq.T @ sq
    assert np.allclose(G - np.diag(np.diag(G)), 0, atol=1e-9)
    # ... and main effects are orthogonal to every other column of the quadratic model
    terms, _ = parse_terms("quadratic", d.factor_names)
    X = model_matrix(terms, d.coded_columns())
    XtX = X.T @ X
    for j in (1, 2, 3):
        assert np.allclose(np.delete(XtX[j], j), 0, atol=1e-9)


def test_ccd_face_and_fractional_cube():
    d = central_composite(factors(3), "face", centre_points=2)
    assert set(np.unique(d.coded)) == {-1.0, 0.0, 1.0}
    f = central_composite(factors(5), 2.0, centre_points=1, generators=["E=ABCD"])
    assert f.n_runs == 16 + 10 + 1
    assert f.alias_structure("quadratic").full_rank  # resolution V cube: the full quadratic is estimable


@pytest.mark.parametrize("k,n_edge", [(3, 12), (4, 24), (5, 40)])
def test_box_behnken(k, n_edge):
    d = box_behnken(factors(k), centre_points=3)
    assert d.n_runs == n_edge + 3
    edge = d.coded[:n_edge]
    assert np.all(np.sum(edge == 0, axis=1) == k - 2)        # each run varies exactly two factors
    assert not np.any(np.all(np.abs(d.coded) == 1, axis=1))  # no cube corner
    assert set(np.unique(d.coded)) == {-1.0, 0.0, 1.0}
    assert d.alias_structure("quadratic").full_rank
    terms, _ = parse_terms("quadratic", d.factor_names)
    XtX = model_matrix(terms, d.coded_columns()).T @ model_matrix(terms, d.coded_columns())
    for j in range(1, k + 1):  # main effects orthogonal to everything else
        assert np.allclose(np.delete(XtX[j], j), 0)


@settings(max_examples=60, deadline=None)
@given(lo=st.floats(-1e6, 1e6), width=st.floats(1e-3, 1e6), x=st.floats(-1e7, 1e7))
def test_coded_natural_round_trip(lo, width, x):
    f = Factor("D", lo, lo + width)
    assert f.to_coded(f.low) == pytest.approx(-1) and f.to_coded(f.high) == pytest.approx(1)
    # round-off of two affine maps: relative to the larger of |x| and the factor's magnitude
    scale = max(abs(x), abs(lo), abs(lo + width))
    assert abs(float(f.to_natural(f.to_coded(x))) - x) <= 1e-12 * scale + 1e-15


def test_design_natural_and_csv(tmp_path):
    fs = [Factor("size_mm", 0.5, 2.0, "mm"), Factor("speed", 1000, 5000, "rpm"), Factor("A", 0, 1)]
    d = box_behnken(fs, centre_points=1)
    assert np.allclose(d.natural[-1], [1.25, 3000, 0.5])
    d.to_csv(tmp_path / "runs.csv")
    t = read_table(tmp_path / "runs.csv")
    assert np.allclose(np.column_stack([t[f.name] for f in fs]), d.natural)
    assert np.allclose(d.from_natural("x", fs, d.natural).coded, d.coded)


@pytest.mark.parametrize("spec,ok", [("D=1000:5000:rpm:rotor speed", True), ("D=1:1", False), ("D=a:b", False),
                                     ("1D=0:1", False), ("Intercept=0:1", False), ("D", False)])
def test_factor_parse(spec, ok):
    if ok:
        f = Factor.parse(spec)
        assert (f.name, f.low, f.high, f.units, f.label) == ("D", 1000, 5000, "rpm", "rotor speed")
    else:
        with pytest.raises(InputError):
            Factor.parse(spec)


def test_make_design_names():
    for name in ("full", "fractional", "ccd", "bbd"):
        with pytest.raises(InputError):
            make_design(name)  # no factors
    assert make_design("kankar2011").n_runs == 8
    assert make_design("bbd", factors(3), centre_points=1).n_runs == 13
    with pytest.raises(InputError):
        make_design("taguchi", factors(3))


def test_term_parsing():
    terms, order = parse_terms("D*A, B , A^2, A*A*B")
    # without a factor list, factors are ordered by first appearance; products and powers combine
    assert order == ["D", "A", "B"]
    assert [t.name for t in terms] == ["B", "D*A", "A^2", "A^2*B"]
    t2, _ = parse_terms("B*D,A,D*A,B", ["A", "B", "D"])
    assert [t.name for t in t2] == ["A", "B", "A*D", "B*D"]  # canonical spelling, statistics-package order
    for bad in ["", "A,A", "A,A^1", "A^0", "A^x", "A+B", "A*", "2fi"]:
        with pytest.raises(InputError):
            parse_terms(bad)
    with pytest.raises(InputError):
        parse_terms("A,Z", ["A", "B"])
    assert len(parse_terms("quadratic", list("ABC"))[0]) == 9


def test_alias_matrix_of_a_resolution_iii_fraction():
    # I = ABD = ACE = BCDE: each main effect is biased by the interactions its words pair it with
    d = fractional_factorial(factors(5), ["D=AB", "E=AC"])
    m = d.alias_matrix("linear", "2fi")
    assert m["A"] == {"B*D": 1.0, "C*E": 1.0}
    assert m["B"] == {"A*D": 1.0} and m["C"] == {"A*E": 1.0} and m["D"] == {"A*B": 1.0} and m["E"] == {"A*C": 1.0}
    assert m["Intercept"] == {}
    # a full factorial has none: every column is orthogonal
    assert all(not v for v in full_factorial(factors(3)).alias_matrix("linear", "2fi").values())
    with pytest.raises(InputError):
        kankar2011_design().alias_matrix("2fi", "quadratic")  # the model itself is not estimable
