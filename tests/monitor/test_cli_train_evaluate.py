"""`bearing-monitor train` and `evaluate` end to end on a tiny design and a tiny manifest of rig records."""
from __future__ import annotations

import csv
import json

import numpy as np

from models.artifacts import load_classifier
from models.training import rig_design
from monitor.cli import main


def _manifest(tmp_path):
    """Four rig recordings (one per label) as .npy files with a CWRU-style manifest."""
    cases = rig_design(4, seed=5, bearings=("6205",), duration_s=2.0, rpm_range=(1700.0, 1800.0),
                       fault_to_background_db=(10.0, 20.0))
    label_word = {"healthy": "normal", "outer_race": "outer", "inner_race": "inner", "ball": "ball"}
    rows = []
    for c in cases:
        rec = c.simulate()
        np.save(tmp_path / f"{c.name}.npy", rec.x)
        rows.append({"file": f"{c.name}.npy", "channel_var": "", "fs_hz": rec.fs, "rpm": c.rpm,
                     "label": label_word[c.label]})
    with open(tmp_path / "manifest.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    return tmp_path


def test_train_writes_a_loadable_artifact(tmp_path, capsys):
    data = _manifest(tmp_path)
    rc = main(["train", "--rig", "16", "--data", str(data), "--kinds", "svm", "-o", str(tmp_path / "m"), "--json"])
    out = capsys.readouterr()
    assert rc == 0
    summary = json.loads(out.out)
    assert summary["kinds"] == ["svm"] and summary["features"] == "envelope"
    assert "[train]" in out.err  # progress on stderr
    model, card = load_classifier(tmp_path / "m")
    assert card["data"]["rig"]["cases"] == 16
    assert card["data"]["recordings"][0]["recordings"] == 4
    assert sorted(model.classes_) == ["ball", "healthy", "inner_race", "outer_race"]


def test_evaluate_prints_tables(tmp_path, capsys):
    data = _manifest(tmp_path)
    rc = main(["evaluate", str(data), "--rig", "16", "--kinds", "svm", "--no-trials", "--json"])
    out = capsys.readouterr()
    assert rc == 0
    res = json.loads(out.out)
    for key in ("sim_to_real", "leave_one_file_out"):
        rec = res[key]["recordings"]
        assert rec["n"] == 4 and np.array(rec["confusion"]).sum() == 4
        assert 0.0 <= rec["macro_f1"] <= 1.0
    assert set(res["fusion_cwru"]) == {"envelope", "+rsm", "+classifier", "all"}
    assert all(v["n"] == 4 for v in res["fusion_cwru"].values())
    # Calibration: 20 held-out rig recordings (another design seed) and the 4 files, per set of parts.
    cal = res["calibration"]
    assert cal["rig_held_out"]["cases"] == 20 and cal["rig_held_out"]["all"]["n"] == 20
    assert all(0.0 <= cal["cwru"][k]["ece"] <= 1.0 and cal["cwru"][k]["n"] == 4 for k in res["fusion_cwru"])
    from monitor.cli.evaluate import _print_text

    _print_text(res, ["healthy", "outer_race", "inner_race", "ball"])
    assert "5. calibration of the fused confidence" in capsys.readouterr().out
    # Text mode: the confusion tables are printed for people.
    main(["evaluate", str(data), "--rig", "16", "--kinds", "svm", "--no-trials", "--no-fusion"])
    text = capsys.readouterr().out
    assert "sim-to-real" in text and "leave-one-file-out" in text and "true healthy" in text
    assert "calibration" not in text  # needs the fusion


def test_bad_arguments_exit_2(tmp_path, capsys):
    assert main(["train", "--rig", "0"]) == 2
    assert "no training data" in capsys.readouterr().err
    assert main(["train", "--rig", "8", "--kinds", "boosting"]) == 2
    assert main(["evaluate", str(tmp_path)]) == 2
    assert "manifest.csv" in capsys.readouterr().err
