"""`bearing-monitor rsm ...` in process (fast) through monitor.cli.main, and the PNG plots."""
import json

import pytest

from monitor.cli import main


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_fit_text_is_an_anova_table(capsys):
    code, out, _ = run(capsys, "rsm", "fit", "table4", "--response", "horizontal", "--terms", "A,B,D,A*D,B*D")
    assert code == 0
    assert "partial (type III) sums of squares, coded units" in out
    anova = out.split("ANOVA, partial")[1].split("\n\n")[0]  # the table, up to the first blank line
    lines = {ln.split()[0]: ln for ln in anova.splitlines()[1:] if ln.strip()}
    assert "4713.87" in lines["Model"] and "1513.09" in lines["A"] and "2644.76" in lines["B*D"]
    assert "Residual" in lines and "Warnings:" in out and "A*B" in out
    assert "horizontal = -0.00785713" in out  # Eq. 22 intercept, 6 significant figures


def test_fit_refusal_is_one_line_exit_2(capsys):
    code, out, err = run(capsys, "rsm", "fit", "table4", "--response", "vertical", "--terms", "2fi")
    assert code == 2 and out == ""
    assert len(err.strip().splitlines()) == 1 and "A*B = -1·Intercept - 1·A - 1·B" in err


@pytest.mark.parametrize("argv", [
    ["rsm", "fit", "nope.csv", "--response", "y", "--terms", "A"],
    ["rsm", "fit", "table4", "--response", "nope", "--terms", "A"],
    ["rsm", "fit", "table4", "--response", "vertical", "--terms", "A,Q"],
    ["rsm", "fit", "table4", "--response", "vertical", "--terms", "A", "--backward", "2"],
    ["rsm", "predict", "missing.json", "A=1"],
    ["rsm", "design", "--design", "ccd"],
    ["rsm", "design", "--design", "fractional", "--factor", "A=0:1", "--factor", "B=0:1", "--factor", "C=0:1",
     "--generators", "C=AX"],
])
def test_bad_input_exit_2(capsys, argv):
    code, _, err = run(capsys, *argv)
    assert code == 2
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_fit_save_predict_plot(capsys, tmp_path):
    model = tmp_path / "r1.json"
    code, out, _ = run(capsys, "rsm", "fit", "table4", "--response", "horizontal", "--terms", "A,B,D,A*D,B*D",
                       "-o", str(model), "--json")
    assert code == 0 and json.loads(out)["schema"] == "bearing-monitor.rsm/1"
    code, out, _ = run(capsys, "rsm", "predict", str(model), "A=1", "B=0", "D=5000", "--json")
    d = json.loads(out)
    # Eq. 22 at A = 1, D = 5000: −7.85712e−3 − 5.03125e−4 + (2.20681e−5 + 1.10591e−5)·5000
    assert d["prediction"] == pytest.approx(-7.85712e-3 - 5.03125e-4 + (2.20681e-5 + 1.10591e-5) * 5000, rel=1e-5)
    assert d["predictions"][0]["pi_low"] < d["prediction"] < d["predictions"][0]["pi_high"]
    code, out, err = run(capsys, "rsm", "predict", str(model), "A=1", "B=0", "D=7000")
    assert code == 0 and "outside the fitted range" in err
    code, out, _ = run(capsys, "rsm", "plot", str(model), "--out", str(tmp_path / "png"), "--hold", "C=0", "--json")
    plots = json.loads(out)["plots"]
    # predicted vs actual + every pair of the 4 design factors (C flat: not in R1, as the paper's Fig. 16b/c)
    assert len(plots) == 1 + 6
    for p in plots:
        with open(p, "rb") as fh:
            assert fh.read(8) == b"\x89PNG\r\n\x1a\n"


def test_alias_and_design_commands(capsys, tmp_path):
    code, out, _ = run(capsys, "rsm", "alias", "--design", "kankar2011", "--json")
    d = json.loads(out)
    assert set(d["not_estimable"]) == {"A*B", "A*C", "B*C"}
    code, out, _ = run(capsys, "rsm", "alias", "--table", "table4", "--terms", "2fi")
    assert "A*B = -1·Intercept - 1·A - 1·B" in out
    code, out, _ = run(capsys, "rsm", "alias", "--design", "fractional", "--factor", "A=-1:1", "--factor", "B=-1:1",
                       "--factor", "C=-1:1", "--factor", "D=-1:1", "--generators", "D=ABC")
    assert "I = A*B*C*D" in out and "B*C = 1·A*D" in out
    csv = tmp_path / "runs.csv"
    code, out, _ = run(capsys, "rsm", "design", "--design", "ccd", "--factor", "size=0.5:2:mm",
                       "--factor", "speed=1000:5000:rpm", "--alpha", "face", "--centre", "2", "-o", str(csv), "--json")
    d = json.loads(out)
    assert len(d["runs"]) == 4 + 4 + 2
    assert csv.read_text().splitlines()[0] == "run,size,speed"


def test_backward_option(capsys):
    # On Table 4 the saturated vertical model has no residual df: elimination is impossible and says so.
    code, out, _ = run(capsys, "rsm", "fit", "table4", "--response", "vertical", "--terms",
                       "A,B,C,D,A*D,B*D,C*D", "--backward", "0.05", "--json")
    d = json.loads(out)
    assert code == 0 and any("backward elimination not possible" in w for w in d["warnings"])


def test_run_doe_on_the_rig(capsys, tmp_path):
    table = tmp_path / "rig.csv"
    code, out, err = run(capsys, "rsm", "run-doe", "--design", "kankar2011", "--terms", "A,B,C,D,B*D,C*D",
                         "--responses", "horizontal,vertical", "--duration", "0.2", "--workers", "1",
                         "--cache", str(tmp_path / "cache"), "-o", str(table), "--json")
    assert code == 0, err
    d = json.loads(out)
    assert set(d["fits"]) == {"horizontal", "vertical"}
    assert d["fits"]["vertical"]["anova"]["Residual"]["df"] == 1 and "[8/8]" in err  # progress on stderr
    assert table.read_text().splitlines()[0].startswith("run,A,B,C,D,horizontal")
    code, _, err = run(capsys, "rsm", "run-doe", "--design", "kankar2011", "--duration", "0.2")
    assert code == 2 and "--terms" in err
