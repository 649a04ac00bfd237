"""`bearing-monitor train` and `evaluate` end to end on a tiny design and a tiny manifest of rig records."""
from __future__ import annotations

import csv
import json

import numpy as np

from models.artifacts import load_classifier
from models.training import rig_design
from monitor.cli import main


def _manifest(tmp_path, bearing="6205", seed=5):
    """Four rig recordings (one per label) as .npy files with a CWRU-style manifest."""
    tmp_path.mkdir(parents=True, exist_ok=True)
    cases = rig_design(4, seed=seed, bearings=(bearing,), duration_s=2.0, rpm_range=(1700.0, 1800.0),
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


def test_evaluate_judges_by_machine(tmp_path, capsys):
    # Two "machines" (two manifests of rig records of two bearings): each is tested by a model trained on
    # the rig and the other one; the false alarms on healthy recordings are counted first.
    one = _manifest(tmp_path / "one")
    two = _manifest(tmp_path / "two", bearing="6203", seed=6)
    rc = main(["evaluate", str(one), f"{two}:6203", "--rig", "16", "--kinds", "svm", "--no-trials", "--json"])
    out = capsys.readouterr()
    assert rc == 0
    res = json.loads(out.out)
    assert set(res["machines"]) == {"one", "two"} and res["machines"]["two"]["bearing"] == "6203"
    for held, other in (("one", "two"), ("two", "one")):
        lomo = res["leave_one_machine_out"][held]
        assert lomo["trained_on"] == ["rig", other]
        for v in [lomo["classifier"], *lomo["fused"].values()]:
            assert v["n"] == 4 and v["healthy_n"] == 1 and 0 <= v["false_alarms"] <= 1
            assert np.array(v["confusion"]).sum() == 4 and 0.0 <= v["macro_f1"] <= 1.0
            assert v["false_alarms"] == sum(r["true"] == "healthy" and r["fault"] != "healthy"
                                            for r in v["per_recording"].values())
        assert set(lomo["fused"]) == {"envelope", "+classifier", "all"}
        assert res["sim_to_real"][held]["n"] == 4
    # Text mode: the tables are printed for people.
    main(["evaluate", str(one), f"{two}:6203", "--rig", "16", "--kinds", "svm", "--no-trials"])
    text = capsys.readouterr().out
    assert "leave one machine out" in text and "false alarms" in text and "trained on rig + two" in text


def test_bad_arguments_exit_2(tmp_path, capsys):
    assert main(["train", "--rig", "0"]) == 2
    assert "no training data" in capsys.readouterr().err
    assert main(["train", "--rig", "8", "--kinds", "boosting"]) == 2
    assert main(["evaluate", str(tmp_path)]) == 2
    assert "manifest.csv" in capsys.readouterr().err
