"""The model card is rendered from a checkpoint and an evaluation file, with pass/fail targets."""

from __future__ import annotations

import json

from vo_model import VOT, named_config, save_checkpoint
from vo_model.card import main, target_rows


def _per_action(mae, prior, frac2):
    return {"n": 10, "mae": mae, "prior_mae": prior, "nll": -5.0, "prior_nll": -4.0,
            "frac1": [0.7, 0.7, 0.7], "frac2": frac2, "ell1": 0.4, "ell2": 0.86, "nees": 3.0}


def _eval(forward_mae):
    acts = {a: _per_action(forward_mae, [3.0, 6.0, 3.0], [0.95, 0.90, 0.99]) for a in ("FORWARD", "LEFT", "RIGHT")}
    return {"samples": 30, "ideal": {"frac1": 0.68, "frac2": 0.95, "ell1": 0.39, "ell2": 0.86, "nees": 3.0},
            "subsets": {s: {"per_action": acts} for s in ("rgb", "depth", "rgb+depth")}}


def test_targets_are_judged_from_the_numbers():
    rows = {t: ok for t, _, ok in target_rows(_eval([1.0, 1.9, 0.9]))}
    assert rows["FORWARD translation <= 1/3 prior (rgb+depth)"]  # 1.45 <= 4.5 / 3
    assert rows["FORWARD dyaw <= 1/3 prior (rgb+depth)"]  # 0.9 <= 1.0
    assert not rows["FORWARD 2-sigma coverage in 0.80-0.98 (rgb+depth)"]  # yaw 0.99
    rows = {t: ok for t, _, ok in target_rows(_eval([2.0, 2.0, 1.2]))}
    assert not rows["LEFT translation <= 1/3 prior (rgb+depth)"]
    assert not rows["LEFT dyaw <= 1/3 prior (rgb+depth)"]
    assert rows["RIGHT depth only better than prior (sum of MAEs)"]


def test_card_cli_writes_markdown(tmp_path):
    save_checkpoint(tmp_path / "m", VOT(named_config("tiny", dim=32, depth=1, heads=2)))
    (tmp_path / "e.json").write_text(json.dumps(_eval([2.0, 3.0, 1.0])))
    assert main(["--checkpoint", str(tmp_path / "m"), "--eval", str(tmp_path / "e.json"),
                 "--compare", f"other={tmp_path / 'e.json'}", "--note", "trained here", "--out",
                 str(tmp_path / "card.md")]) == 0
    text = (tmp_path / "card.md").read_text()
    assert "## Release targets" in text and "## For comparison: other" in text and "trained here" in text
    assert text.count("| FORWARD |") == 6  # three subsets, twice
    assert "initialised from" not in text


def test_card_names_the_checkpoint_a_fine_tune_started_from(tmp_path):
    save_checkpoint(tmp_path / "m", VOT(named_config("tiny", dim=32, depth=1, heads=2)),
                    metadata={"init": "vot_tiny", "train_state": {"epoch": 2, "global_step": 10}})
    (tmp_path / "e.json").write_text(json.dumps(_eval([2.0, 3.0, 1.0])))
    assert main(["--checkpoint", str(tmp_path / "m"), "--eval", str(tmp_path / "e.json"),
                 "--out", str(tmp_path / "card.md")]) == 0
    text = (tmp_path / "card.md").read_text()
    assert "- initialised from: vot_tiny (fine-tuned" in text
    assert "- epochs completed: 2 of ?, 10 steps" in text


def test_accuracy_targets_are_judged_from_the_numbers():
    from vo_model.card import accuracy_rows

    res = _eval([0.8, 1.1, 0.3])
    # The subsets of _eval share one dict: give depth only its own, with a worse LEFT.
    depth_left = _per_action([1.2, 1.3, 0.3], [3.0, 6.0, 3.0], [0.95, 0.90, 0.99])
    res["subsets"]["depth"] = {"per_action": dict(res["subsets"]["depth"]["per_action"], LEFT=depth_left)}
    rows = {t: (m, ok) for t, m, ok in accuracy_rows(res)}
    assert rows["FORWARD mean dx, dy MAE <= 1.0 cm (rgb+depth)"] == ("0.95 cm", True)
    assert rows["FORWARD dyaw MAE <= 0.4 deg (rgb+depth)"][1]
    assert rows["FORWARD 2-sigma coverage in 0.85-0.99 (rgb+depth)"][1]  # 0.99 is inside
    assert rows["RIGHT NEES in 2.5-3.5 (rgb+depth)"][1]
    assert rows["FORWARD depth only within 1.15x of rgb+depth (translation, dyaw)"][1]
    # LEFT depth only: 1.25 / 0.95 = 1.32x the translation error of both modalities.
    assert rows["LEFT depth only within 1.15x of rgb+depth (translation, dyaw)"] == ("1.32x, 1.00x", False)
    # RGB only FORWARD: 0.95 cm against a 4.5 cm prior.
    assert rows["FORWARD rgb only translation <= 0.6x prior"] == ("0.95 vs 4.50 cm (0.21x)", True)
    worse = _eval([2.0, 2.0, 0.5])
    rows = {t: ok for t, _, ok in accuracy_rows(worse)}
    assert not rows["LEFT mean dx, dy MAE <= 1.0 cm (rgb+depth)"] and not rows["LEFT dyaw MAE <= 0.4 deg (rgb+depth)"]


def test_card_renders_the_refinement_and_judges_its_targets(tmp_path):
    from pathlib import Path

    from vo_model.card import refinement_rows

    # A real evaluate_refine result (shipped VOT + gyro start, 600 val pairs at 341x192).
    path = Path(__file__).resolve().parents[2] / "results" / "refine" / "val_341x192.json"
    m = json.loads(path.read_text())
    rows = {t: (v, ok) for t, v, ok in refinement_rows(m)}
    fw = m["rgbd"]["per_action"]["FORWARD"]["used"]
    t = 0.5 * (fw["mae"][0] + fw["mae"][1])
    assert rows["FORWARD refined mean dx, dy MAE <= 0.30 cm (RGB+D)"] == (f"{t:.2f} cm", t <= 0.30)
    assert rows["LEFT refined fails <= 0.5 % (RGB+D)"][1] == (
        m["rgbd"]["per_action"]["LEFT"]["used"]["fail"] <= 0.005)
    m["rgbd"]["per_action"]["RIGHT"]["used"]["mae"] = [0.5, 0.9, 0.2]  # 0.7 cm, 0.2 deg: both miss
    rows = {t: ok for t, _, ok in refinement_rows(m)}
    assert not rows["RIGHT refined mean dx, dy MAE <= 0.60 cm (RGB+D)"]
    assert not rows["RIGHT refined dyaw MAE <= 0.1 deg (RGB+D)"]

    save_checkpoint(tmp_path / "m", VOT(named_config("tiny", dim=32, depth=1, heads=2)))
    (tmp_path / "e.json").write_text(json.dumps(_eval([2.0, 3.0, 1.0])))
    assert main(["--checkpoint", str(tmp_path / "m"), "--eval", str(tmp_path / "e.json"),
                 "--refine", f"val, 341x192={path}", "--out", str(tmp_path / "card.md")]) == 0
    text = (tmp_path / "card.md").read_text()
    assert "## Geometric refinement started from this VOT: val, 341x192" in text
    assert "| RGB+D | FORWARD | 411 |" in text and "| FORWARD refined fails <= 0.5 % (RGB+D) |" in text
