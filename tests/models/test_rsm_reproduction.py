"""The paper's response surfaces from its own Table 4 (PAPER.md §5): Eqs. 22–23 and the F- and p-values of
Tables 6–7, through the library and through `bearing-monitor rsm fit --json` as a user runs it.

The reference values are the paper's printed numbers. The ANOVA convention (type III partial SS in coded
units) is checked independently here by explicit reduced-model refits built with plain numpy, and the two
other common conventions (type III in natural units, sequential type I in coded units) are shown NOT to give
the printed F-values, so the test pins the convention, not just our implementation.
"""
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from models.rsm import PACKAGED_TABLES, fit_table, read_table

EXE = Path(sys.executable).with_name("bearing-monitor")

R1_TERMS = "A,B,D,A*D,B*D"
R2_TERMS = "A,B,C,D,B*D,C*D"
# Eq. 22 and Eq. 23, natural units (A, B, C ∈ {0, 1}, D in rpm), signs restored as in PAPER.md §5.
EQ22 = {"Intercept": -7.85712e-3, "A": -5.03125e-4, "B": 0.022920, "D": 2.20681e-5, "A*D": 1.10591e-5,
        "B*D": -2.15991e-5}
EQ23 = {"Intercept": -0.03082, "A": 4.671e-3, "B": 0.040808, "C": 0.016945, "D": 3.81665e-5,
        "B*D": -3.78425e-5, "C*D": -1.24213e-5}
TABLE6_F = {"Model": 4713.87, "A": 1513.09, "B": 2485.48, "D": 4799.08, "A*D": 693.36, "B*D": 2644.76}
TABLE7_F = {"A": 1540.73, "B": 3.73e5, "C": 29154.85, "D": 1.92e5, "B*D": 5.39e5, "C*D": 58107.93}
# p-values as printed (4 decimals) in Tables 6 and 7 (seed text of the paper).
TABLE6_P = {"Model": 0.0002, "A": 0.0007, "B": 0.0004, "D": 0.0002, "A*D": 0.0014, "B*D": 0.0004}
TABLE7_P = {"Model": 0.0012, "A": 0.0162, "B": 0.0010, "C": 0.0037, "D": 0.0015, "B*D": 0.0009, "C*D": 0.0026}


def agrees_to(value: float, printed: float, sig: int) -> bool:
    """|value − printed| ≤ half a unit in the sig-th significant digit of the printed number."""
    unit = 10.0 ** (math.floor(math.log10(abs(printed))) - sig + 1)
    return abs(value - printed) <= 0.5 * unit


@pytest.mark.parametrize("response,terms,eq", [("horizontal", R1_TERMS, EQ22), ("vertical", R2_TERMS, EQ23)])
def test_equations_22_23_to_4_significant_figures(response, terms, eq):
    s = fit_table("table4", response, terms)
    assert set(s.coef_natural) == set(eq)
    for name, printed in eq.items():
        assert agrees_to(s.coef_natural[name], printed, 4), (name, s.coef_natural[name], printed)


@pytest.mark.parametrize("response,terms,F,P", [("horizontal", R1_TERMS, TABLE6_F, TABLE6_P),
                                                ("vertical", R2_TERMS, TABLE7_F, TABLE7_P)])
def test_tables_6_7_f_to_3_significant_figures_and_p_as_printed(response, terms, F, P):
    s = fit_table("table4", response, terms)
    for name, printed in F.items():
        assert agrees_to(s.anova[name]["F"], printed, 3), (name, s.anova[name]["F"], printed)
    for name, printed in P.items():
        # printed to 4 decimals: half a unit of the last printed digit
        assert abs(s.anova[name]["p"] - printed) <= 0.5e-4, (name, s.anova[name]["p"], printed)
    assert s.anova["Residual"]["df"] == (2 if response == "horizontal" else 1)


def test_table7_model_f_as_printed():
    # Table 7 prints the model F as "4.2 × 10^5" (two digits, truncated: ours is 4.2548e5, which would round
    # to 4.3e5). Its printed p = 0.0012 matches ours (0.00117) and would not fit F = 4.2e5 exactly any
    # better, so we check the two printed digits by truncation.
    s = fit_table("table4", "vertical", R2_TERMS)
    assert math.floor(s.anova["Model"]["F"] / 1e4) == 42


def _table4_columns(coded: bool):
    t = read_table(PACKAGED_TABLES["table4"])
    cols = {k: np.asarray(t[k], float) for k in "ABCD"}
    if coded:  # A, B, C: 0 → −1, 1 → +1; D: 1000 → −1, 5000 → +1
        cols = {k: (2 * v - 1 if k != "D" else (v - 3000.0) / 2000.0) for k, v in cols.items()}
    return cols, t


def _term_col(cols, name):
    return np.prod([cols[f] for f in name.split("*")], axis=0)


def _sse(columns, y):
    X = np.column_stack([np.ones(len(y))] + columns)
    b, *_ = np.linalg.lstsq(X, y, rcond=None)
    r = y - X @ b
    return float(r @ r)


def _f_values(response, terms, coded, kind):
    cols, t = _table4_columns(coded)
    y = np.asarray(t[response], float)
    names = terms.split(",")
    full = [_term_col(cols, n) for n in names]
    sse = _sse(full, y)
    mse = sse / (len(y) - 1 - len(names))
    out = {}
    for i, n in enumerate(names):
        if kind == "III":   # drop only this term
            reduced = [c for j, c in enumerate(full) if j != i]
            out[n] = (_sse(reduced, y) - sse) / mse
        else:               # type I: the term added after the ones listed before it
            out[n] = (_sse(full[:i], y) - _sse(full[: i + 1], y)) / mse
    return out


@pytest.mark.parametrize("response,terms,F", [("horizontal", R1_TERMS, TABLE6_F), ("vertical", R2_TERMS, TABLE7_F)])
def test_only_coded_type_iii_reproduces_the_printed_f_values(response, terms, F):
    coded3 = _f_values(response, terms, True, "III")
    natural3 = _f_values(response, terms, False, "III")
    coded1 = _f_values(response, terms, True, "I")
    s = fit_table("table4", response, terms)
    for n in terms.split(","):
        # our ANOVA equals the explicit refits (1e-9: round-off of two independent least-squares paths)
        assert s.anova[n]["F"] == pytest.approx(coded3[n], rel=1e-9)
        assert agrees_to(coded3[n], F[n], 3)
    # The main effects inside an interaction change with the convention; each other convention misses
    # at least one printed F by more than 10 %.
    for other in (natural3, coded1):
        assert any(abs(other[n] / F[n] - 1) > 0.1 for n in terms.split(","))


def test_natural_anova_option_is_the_natural_convention():
    s = fit_table("table4", "horizontal", R1_TERMS, anova_units="natural")
    nat = _f_values("horizontal", R1_TERMS, False, "III")
    for n in R1_TERMS.split(","):
        assert s.anova[n]["F"] == pytest.approx(nat[n], rel=1e-7)  # natural columns: D up to 5000², looser
    assert s.anova["A"]["F"] < 1  # A at D = 0 rpm is nothing: why the paper's coded convention matters


@pytest.mark.parametrize("response,terms,eq,F", [("horizontal", R1_TERMS, EQ22, TABLE6_F),
                                                 ("vertical", R2_TERMS, EQ23, TABLE7_F)])
def test_cli_fit_json_reproduces_the_paper(response, terms, eq, F):
    out = subprocess.run([str(EXE), "rsm", "fit", "table4", "--response", response, "--terms", terms, "--json"],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout)
    assert {"coefficients", "coefficients_coded", "anova", "r2", "adj_r2", "pred_r2", "warnings"} <= set(d)
    for name, printed in eq.items():
        assert agrees_to(d["coefficients"][name], printed, 4)
    for name, printed in F.items():
        assert agrees_to(d["anova"][name]["F"], printed, 3)
    for row in list(d["anova"].values()):
        assert {"SS", "df", "MS", "F", "p"} <= set(row)
    assert {"Model", "Residual"} <= set(d["anova"])
    # The paper's caveats reach the user: aliasing always, the single residual df for R2.
    text = " ".join(d["warnings"])
    assert "A*B" in text and "A*C" in text and "B*C" in text
    assert ("1 residual degree of freedom" in text) == (response == "vertical")
