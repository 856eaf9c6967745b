"""The training's mirror modes: which samples a mirror may flip, and what mirroring FORWARD steps
does to a model when the robot's forward drift is asymmetric."""

import h5py
import numpy as np
import pytest
import torch

from vo_model import MirrorMode, VODataset, load_checkpoint, write_synthetic_collection
from vo_model.augment import mirror_mask, turn_mask
from vo_model.train import TrainConfig
from vo_model.train import main as train_main

SET = ["--set", "frame_width=32", "frame_height=16", "dim=32", "depth=1", "heads=2",
       "stem_layers=2"]


def test_mirror_mask_per_mode():
    draw = torch.tensor([True, True, True, False, True])
    action = torch.tensor([1, 2, 3, 2, 1])
    assert mirror_mask(draw, action, MirrorMode.ALL).tolist() == draw.tolist()
    assert mirror_mask(draw, action, MirrorMode.TURNS).tolist() == [False, True, True, False, False]
    assert mirror_mask(draw, action, "none").tolist() == [False] * 5


def test_turn_mask_picks_left_and_right_only():
    # STOP=0, FORWARD=1, LEFT=2, RIGHT=3: what compute_loss time-swaps and --mirror turns mirrors.
    assert turn_mask(torch.tensor([0, 1, 2, 3, 3, 1])).tolist() == [False, False, True, True, True, False]


def test_train_config_reads_the_old_bool_and_names_a_bad_mode():
    assert TrainConfig().mirror is MirrorMode.TURNS
    assert TrainConfig(mirror=True).mirror is MirrorMode.ALL
    assert TrainConfig(mirror=False).mirror is MirrorMode.NONE
    assert TrainConfig(mirror="turns").mirror is MirrorMode.TURNS
    with pytest.raises(ValueError, match="mirror"):
        TrainConfig(mirror="sideways")


def test_mirroring_forward_steps_averages_an_asymmetric_drift_away(tmp_path):
    # Frames of random noise: nothing to learn but the action's prior. FORWARD steps drift 4 cm to
    # the left on average; a mirror turns that into 4 cm to the right on the flipped half.
    data = write_synthetic_collection(tmp_path / "d", 128, width=32, height=16, scenes=4, seed=3)
    with h5py.File(data / "train-00000.h5", "r+") as f:
        inc, action = f["increment"][...], f["action"][...]
        inc[action == 1, 1] += 0.04
        f["increment"][...] = inc
    ds = VODataset.load(data, 32, 16)
    forward = ds.arrays["action"] == 1
    drift = float(ds.arrays["delta"][forward, 1].mean())
    mean_dy = {}
    for mode in ("all", "turns"):
        train_main(["--data", str(data), "--val-data", str(data), "--out", str(tmp_path / mode),
                    "--batch-size", "16", "--epochs", "6", "--lr", "3e-3", "--mirror", mode,
                    "--quiet", *SET])
        model, sidecar = load_checkpoint(tmp_path / mode / "last")
        assert sidecar["metadata"]["train_config"]["mirror"] == mode
        with torch.no_grad():
            out = model(ds.batch(np.arange(len(ds))), ("rgb", "depth"))
        mean_dy[mode] = float(out.mean[torch.from_numpy(forward), 1].mean())
    assert drift == pytest.approx(0.04, abs=0.01)
    assert mean_dy["turns"] == pytest.approx(drift, abs=0.005)
    assert mean_dy["all"] < drift - 0.01  # pulled towards the mirrored world's -drift


def _model_predicting_a_shifted_prior(tmp_path):
    """A fresh model (its head outputs zero, so its mean is the per-action target mean it was
    given) whose target means are the data's plus `shift`; returns (model, dataset, means, shift)."""
    from vo_model import VOT, named_config

    data = write_synthetic_collection(tmp_path / "d", 60, width=32, height=16, seed=1)
    ds = VODataset.load(data, 32, 16)
    model = VOT(named_config("tiny", frame_width=32, frame_height=16, dim=32, depth=1, heads=2,
                             stem_layers=2))
    mean, std = ds.target_stats()
    shift = np.array([0.01, -0.02, np.radians(0.5)])
    model.set_target_stats(torch.from_numpy(mean + shift).float(), torch.from_numpy(std).float())
    return model, ds, mean, shift


def test_evaluate_reports_the_bias_of_a_model_that_predicts_a_shifted_prior(tmp_path):
    from vo_model.evaluate import evaluate, markdown_table

    model, ds, _, _ = _model_predicting_a_shifted_prior(tmp_path)
    res = evaluate(model, ds, [("rgb", "depth")])
    for m in res["subsets"]["rgb+depth"]["per_action"].values():
        assert m["bias"] == pytest.approx([1.0, -2.0, 0.5], abs=1e-4)
    assert "+1.00 / -2.00 / +0.50" in markdown_table(res)


@pytest.mark.parametrize("tta", ["mirror_turns", "mirror"])
def test_mirror_tta_averages_a_prediction_with_its_mirrored_twin(tmp_path, tta):
    from vo_model.evaluate import evaluate

    model, ds, mean, shift = _model_predicting_a_shifted_prior(tmp_path)
    # The fresh model predicts its shifted prior: a LEFT pair mirrored is a RIGHT pair, whose
    # prediction mirrored back is M (mean_RIGHT + shift), M = diag(1, -1, -1); the average of the
    # two keeps the shift's dx and cancels its dy and dyaw.
    res = evaluate(model, ds, [("rgb", "depth")], tta=tta)
    assert res["tta"] == tta
    per = res["subsets"]["rgb+depth"]["per_action"]
    m = np.array([1.0, -1.0, -1.0])
    delta, action = ds.arrays["delta"], ds.arrays["action"]
    for name, a, b in (("LEFT", 2, 3), ("RIGHT", 3, 2), ("FORWARD", 1, 1)):
        truth = delta[action == a].mean(0)
        if name == "FORWARD" and tta == "mirror_turns":
            expected = mean[a] + shift - truth
        else:
            expected = 0.5 * (mean[a] + shift + m * (mean[b] + shift)) - truth
        want = [100 * expected[0], 100 * expected[1], np.degrees(expected[2])]
        assert per[name]["bias"] == pytest.approx(want, abs=2e-3)
