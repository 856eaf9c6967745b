"""python -m sims.experiments.refine_floors: the loop's floors on the refinement's covariance."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from sims.experiments.refine_floors import depth_fit, fit_floors, main, refined_at_floor, refined_errors, step_figures
from sims.localization.refined import (DEPTH_FIT_FLOORS, LOOP_COV_FLOORS, RefineFloors, depth_at_floor, loop_params,
                                       step_floors)


def test_floors_make_the_mean_squared_normalised_error_one():
    """x: every error 2 cm under a 1 cm sigma: f^2 = 4e-4 - 1e-4. y: errors well inside their
    sigma need no floor. yaw: errors of +-0.03 rad under a zero variance: f = 0.03."""
    n = 10
    err = np.zeros((n, 3))
    err[:, 0] = 0.02
    err[:, 1] = 0.001
    err[:, 2] = 0.03 * (-1.0) ** np.arange(n)
    var = np.zeros((n, 3))
    var[:, 0] = var[:, 1] = 1e-4
    floors = fit_floors(err, var)
    np.testing.assert_allclose(floors, [math.sqrt(3e-4), 0.0, 0.03], rtol=1e-6, atol=1e-9)
    after = step_figures(err, np.array([np.diag(v) for v in var]), floors)
    # NEES: x contributes 1, y 1e-6 / 1e-4, yaw 1.
    assert after["nees_mean"] == pytest.approx(2.01, rel=1e-6)
    assert after["two_sigma"] == [1.0, 1.0, 1.0]


def test_refined_errors_group_by_mode_and_wrap_yaw():
    cov = np.diag([1e-4, 2e-4, 3e-6])
    steps = [(1, "rgbd", np.array([0.26, 0.01, 3.1]), cov, np.array([0.25, 0.0, -3.1])),
             (2, "depth", np.array([0.0, 0.0, 0.5]), 2 * cov, np.array([0.01, 0.0, 0.52]))]
    out = refined_errors([SimpleNamespace(refined=steps[:1]), SimpleNamespace(refined=steps[1:])])
    assert sorted(out) == ["depth", "rgbd"]
    err, var, covs = out["rgbd"]
    np.testing.assert_allclose(err, [[0.01, 0.01, 6.2 - 2 * math.pi]], atol=1e-12)
    np.testing.assert_allclose(var, [[1e-4, 2e-4, 3e-6]])
    np.testing.assert_allclose(out["depth"][0], [[-0.01, 0.0, -0.02]], atol=1e-12)
    assert covs.shape == (1, 3, 3)


def test_loop_params_add_the_floors_in_quadrature():
    from vo_model.refine import DEFAULT_COV_CALIBRATION

    params = loop_params(floors=True, cov_scale=1.0)
    assert params.size == (170, 96)
    for mode, (scale, floor) in DEFAULT_COV_CALIBRATION.items():
        got_scale, got_floor = params.cov_calibration[mode]
        assert got_scale == scale
        np.testing.assert_allclose(got_floor, np.hypot(floor, LOOP_COV_FLOORS[mode]))
    # Off by default: the pair-level calibration as it is, with the loop's variance factor.
    assert loop_params(cov_scale=1.0).cov_calibration == dict(DEFAULT_COV_CALIBRATION)


def test_cli_fits_floors_on_a_short_episode_and_refuses_bad_arguments(tmp_path, capsys):
    pytest.importorskip("cv2")
    out = tmp_path / "floors.json"
    assert main(["--episodes", "1", "--max-steps", "6", "--out", str(out)]) == 0
    rep = json.loads(out.read_text())
    assert rep["split"] == "train" and rep["episodes"] == 1
    assert "rgbd" in rep["modes"]
    m = rep["modes"]["rgbd"]
    assert 1 <= m["steps"] <= 6 and len(m["floors"]) == 3 and min(m["floors"]) >= 0.0
    assert "floors" in capsys.readouterr().out
    for argv in (["--episodes", "0"], ["--drop", "imu"]):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2


def test_depth_fit_floors_are_fitted_per_side_of_the_depth_flag():
    """Steps at the depth floor: errors of 2 cm under a 1 cm sigma in x (floor sqrt(3e-4));
    the others: errors inside their sigma (no floor). All steps end at NEES 1 in x."""
    n = 8
    at_floor = np.arange(n) < 3
    err = np.zeros((n, 3))
    err[at_floor, 0] = 0.02
    err[~at_floor, 0] = 0.005
    var = np.tile([1e-4, 1e-4, 1e-6], (n, 1))
    covs = np.array([np.diag(v) for v in var])
    split = depth_fit(err, var, covs, at_floor)
    np.testing.assert_allclose(split["floors_at_floor"], [math.sqrt(3e-4), 0.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(split["floors_other"], [0.0, 0.0, 0.0], atol=1e-9)
    assert split["steps_at_floor"] == 3
    # x: 3 steps at 4e-4 / 4e-4 = 1 and 5 at 0.25; y and yaw: 0.
    assert split["with"]["nees_mean"] == pytest.approx((3 * 1.0 + 5 * 0.25) / 8, rel=1e-6)
    assert depth_fit(err, var, covs, np.ones(n, bool)) is None
    assert depth_fit(err, var, covs, np.zeros(n, bool)) is None


def test_refined_at_floor_reads_the_flag_and_takes_old_records_as_off():
    cov = np.eye(3) * 1e-4
    z = np.zeros(3)
    results = [SimpleNamespace(refined=[(1, "rgbd", z, cov, z, True), (2, "rgbd", z, cov, z, False)]),
               SimpleNamespace(refined=[(3, "rgbd", z, cov, z), (1, "depth", z, cov, z, True)])]
    flags = refined_at_floor(results)
    assert flags["rgbd"].tolist() == [True, False, False] and flags["depth"].tolist() == [True]
    assert refined_errors(results)["rgbd"][0].shape == (3, 3)


def test_depth_at_floor_and_the_per_step_floors():
    from vo_model.refine import DEPTH_SIGMA_FLOOR

    assert depth_at_floor("rgbd", {"sigma_depth": DEPTH_SIGMA_FLOOR})
    assert depth_at_floor("depth", {"sigma_depth": DEPTH_SIGMA_FLOOR})
    assert not depth_at_floor("rgbd", {"sigma_depth": 1.5 * DEPTH_SIGMA_FLOOR})
    assert not depth_at_floor("rgbd", {"sigma_depth": 0.0})  # no depth term was formed
    assert not depth_at_floor("rgbd", {})
    assert not depth_at_floor("rgb", {"sigma_depth": DEPTH_SIGMA_FLOOR})
    at, other = DEPTH_FIT_FLOORS["rgbd"]
    assert step_floors("rgbd", {"sigma_depth": DEPTH_SIGMA_FLOOR}) == at
    assert step_floors("rgbd", {"sigma_depth": 0.01}) == other
    assert step_floors("rgb", {}) == LOOP_COV_FLOORS["rgb"]  # no split fitted: the global floors
    # The results at the floor are the ones that are often far off: they get the larger floors.
    assert at[1] > other[1] > 0.0


def test_refine_floors_in_the_spec():
    from sims.localization import LocalizationMode, LocalizerSpec

    spec = LocalizerSpec(LocalizationMode.FUSED)
    assert spec.refine_floors is RefineFloors.NONE
    assert LocalizerSpec(LocalizationMode.FUSED, refine_floors=True).refine_floors is RefineFloors.GLOBAL
    assert LocalizerSpec(LocalizationMode.FUSED, refine_floors=False).refine_floors is RefineFloors.NONE
    assert LocalizerSpec(LocalizationMode.FUSED, refine_floors="depth_fit").refine_floors is RefineFloors.DEPTH_FIT
    with pytest.raises(ValueError, match="refine_floors must be one of none, global, depth_fit"):
        LocalizerSpec(LocalizationMode.FUSED, refine_floors="some")
    with pytest.raises(TypeError, match="refine_floors"):
        LocalizerSpec(LocalizationMode.FUSED, refine_floors=1)
    # DEPTH_FIT adds its floors per step, not in the calibration.
    assert loop_params(floors=RefineFloors.DEPTH_FIT).cov_calibration == loop_params().cov_calibration
