"""The loop's variance factor on the refinement's covariance (`LOOP_COV_SCALE`) and its fit."""

import math

import numpy as np
import pytest

from sims.experiments.refine_cov_scale import best_scale, build_parser, main
from sims.localization import LocalizationMode, LocalizerSpec
from sims.localization.refined import LOOP_COV_SCALE, check_cov_scale, loop_params


def test_loop_params_multiply_the_pair_level_factors_and_keep_the_floors():
    from vo_model.refine import DEFAULT_COV_CALIBRATION

    for factor in (None, 0.25, 1.0, 2):
        cal = loop_params(cov_scale=factor).cov_calibration
        for mode, (scale, floor) in DEFAULT_COV_CALIBRATION.items():
            expect = LOOP_COV_SCALE[mode] if factor is None else float(factor)
            np.testing.assert_allclose(cal[mode][0], np.asarray(scale) * expect, rtol=1e-12)
            assert cal[mode][1] == tuple(floor)
    # rgbd's x factor, by hand: 20.1 on collected pairs, 20.1 * 0.25 in a loop run at 0.25
    assert loop_params(cov_scale=0.25).cov_calibration["rgbd"][0][0] == pytest.approx(
        0.25 * DEFAULT_COV_CALIBRATION["rgbd"][0][0])
    assert set(LOOP_COV_SCALE) == set(DEFAULT_COV_CALIBRATION)  # a factor for every alignment mode
    # the loop's covariance is never wider than the pair-level one
    assert all(0.0 < c <= 1.0 for c in LOOP_COV_SCALE.values())


def test_a_refiner_gets_the_variance_factor_its_spec_names():
    pytest.importorskip("cv2")
    from sims.localization.background import cached_background_refiner
    from sims.localization.factory import _refiner
    from sims.world.types import CameraIntrinsics

    cam = CameraIntrinsics(width=341, height=192, fx=200.0, fy=200.0, cx=170.5, cy=96.0, mount_height=0.88,
                           near=0.1, far=10.0)
    base = loop_params(cov_scale=1.0).cov_calibration["rgbd"][0]
    step = _refiner(LocalizerSpec(LocalizationMode.FUSED, refine_cov_scale=0.4), cam)
    np.testing.assert_allclose(step._refiner.params.cov_calibration["rgbd"][0], 0.4 * np.asarray(base))
    default = _refiner(LocalizerSpec(LocalizationMode.FUSED), cam)
    for mode in ("rgbd", "depth"):
        np.testing.assert_allclose(default._refiner.params.cov_calibration[mode][0],
                                   LOOP_COV_SCALE[mode] * np.asarray(loop_params(cov_scale=1.0).cov_calibration[mode][0]))
    bg = cached_background_refiner(cam, cov_scale=0.4)
    np.testing.assert_allclose(bg._init[1].cov_calibration["rgbd"][0], 0.4 * np.asarray(base))
    assert cached_background_refiner(cam)._init[1] is None  # the child builds loop_params() itself
    assert cached_background_refiner(cam, cov_scale=0.4) is bg  # one child per setting


@pytest.mark.parametrize("bad", [0, -0.5, math.nan, math.inf, True, "0.5"])
def test_bad_factors_are_refused_by_name(bad):
    with pytest.raises(ValueError, match="refine_cov_scale must be a finite number > 0"):
        LocalizerSpec(LocalizationMode.FUSED, refine_cov_scale=bad)
    with pytest.raises(ValueError, match="cov_scale must be"):
        loop_params(cov_scale=bad)
    assert check_cov_scale(None) is None and check_cov_scale(1) == 1.0


def test_best_scale_takes_the_most_steps_in_band_then_the_nees_closest_to_three():
    rows = [{"scale": 1.0, "band_inside": 0.35, "nees_mean": 1.5},
            {"scale": 0.5, "band_inside": 0.81, "nees_mean": 2.24},
            {"scale": 0.3, "band_inside": 0.76, "nees_mean": 2.37}]
    assert best_scale(rows) == 0.5
    rows.append({"scale": 0.4, "band_inside": 0.81, "nees_mean": 2.9})  # same share, NEES nearer 3
    assert best_scale(rows) == 0.4
    rows.append({"scale": 0.2, "band_inside": 0.81, "nees_mean": 3.2})
    assert best_scale(rows) == 0.4  # |2.9 - 3| < |3.2 - 3|
    with pytest.raises(ValueError, match="rows"):
        best_scale([])


def test_cli_refuses_bad_factors(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--episodes", "1", "--scales", "0.5", "0"])
    assert e.value.code == 2
    assert "--scales: each factor must be a finite number > 0, got 0.0" in capsys.readouterr().err
    assert build_parser().parse_args([]).scales == [0.15, 0.2, 0.25, 0.3, 0.4, 0.5, 0.6, 0.7, 1.0]


def test_cli_scores_each_factor_on_a_short_episode(tmp_path, capsys):
    pytest.importorskip("cv2")
    import json

    out = tmp_path / "scale.json"
    assert main(["--episodes", "1", "--max-steps", "6", "--scales", "0.5", "1.0", "--out", str(out)]) == 0
    rep = json.loads(out.read_text())
    assert rep["split"] == "train" and rep["episodes"] == 1
    assert [r["scale"] for r in rep["rows"]] == [0.5, 1.0]
    for r in rep["rows"]:
        assert r["episodes"] == 1 and 1 <= r["steps"] <= 6 and r["nees_mean"] > 0.0
        assert r["band_inside"] + r["band_above"] + r["band_below"] == pytest.approx(1.0)
    assert rep["chosen"] == best_scale(rep["rows"])
    text = capsys.readouterr().out
    assert "factor 0.5:" in text and "chosen factor:" in text


def test_cli_drop_rgb_scores_the_depth_only_alignments(tmp_path, capsys):
    pytest.importorskip("cv2")
    import json

    out = tmp_path / "scale.json"
    argv = ["--episodes", "1", "--max-steps", "6", "--scales", "0.5"]
    assert main(argv + ["--out", str(tmp_path / "all.json")]) == 0
    assert main(argv + ["--drop", "rgb", "--out", str(out)]) == 0
    full, rep = (json.loads(p.read_text()) for p in (tmp_path / "all.json", out))
    assert (full["localization"], full["drop"]) == ("fused+refine+accel+bg+travel", [])
    assert (rep["localization"], rep["drop"]) == ("fused+refine+accel+bg+travel - rgb", ["rgb"])
    # Same episode, depth-only alignments: the errors, hence the NEES, differ.
    assert rep["rows"][0]["nees_mean"] != full["rows"][0]["nees_mean"]
    assert "of fused+refine+accel+bg+travel - rgb per factor" in capsys.readouterr().out
    with pytest.raises(SystemExit) as e:
        main(["--drop", "depth"])
    assert e.value.code == 2 and "invalid choice" in capsys.readouterr().err


def test_a_refiner_takes_params_or_a_factor_not_both():
    pytest.importorskip("cv2")
    from sims.localization.background import BackgroundRefiner
    from sims.localization.refined import StepRefiner, refiner_params
    from sims.world.types import CameraIntrinsics

    cam = CameraIntrinsics(width=341, height=192, fx=200.0, fy=200.0, cx=170.5, cy=96.0, mount_height=0.88,
                           near=0.1, far=10.0)
    params = loop_params(cov_scale=0.5)
    assert refiner_params(params, False, None) is params
    with pytest.raises(ValueError, match="params and cov_scale"):
        StepRefiner(cam, params, cov_scale=0.5)
    with pytest.raises(ValueError, match="params and cov_scale"):
        BackgroundRefiner(cam, params, cov_scale=0.5)
    with pytest.raises(ValueError, match="cov_scale must be"):
        StepRefiner(cam, cov_scale=-1.0)
    # depth's x factor at 0.5: half the pair-level one
    got = StepRefiner(cam, cov_scale=0.5)._refiner.params.cov_calibration["depth"][0][0]
    assert got == pytest.approx(0.5 * loop_params(cov_scale=1.0).cov_calibration["depth"][0][0])
