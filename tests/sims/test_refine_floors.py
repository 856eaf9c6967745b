"""python -m sims.experiments.refine_floors: the loop's floors on the refinement's covariance."""

from __future__ import annotations

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from sims.experiments.refine_floors import fit_floors, main, refined_errors, step_figures
from sims.localization.refined import LOOP_COV_FLOORS, loop_params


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

    params = loop_params(floors=True)
    assert params.size == (170, 96)
    for mode, (scale, floor) in DEFAULT_COV_CALIBRATION.items():
        got_scale, got_floor = params.cov_calibration[mode]
        assert got_scale == scale
        np.testing.assert_allclose(got_floor, np.hypot(floor, LOOP_COV_FLOORS[mode]))
    # Off by default: the pair-level calibration as it is.
    assert loop_params().cov_calibration == dict(DEFAULT_COV_CALIBRATION)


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
