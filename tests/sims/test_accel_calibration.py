"""python -m sims.experiments.accel_calibration and the calibrated accelerometer prior the
simulator's estimators start from."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

from sims.experiments.accel_calibration import SIGMA_FLOOR, fit_scale, main
from sims.localization import (ACCEL_CALIBRATION, AccelCalibration, LocalizationMode, LocalizerSpec,
                               estimator_config_for)
from sims.world.config import SimConfig


def test_fit_scale_closed_form():
    """Learned 0.04 and 0.06 with variance 1e-4 each: mean 0.05; their sample variance 2e-4 minus
    the learning noise 1e-4 leaves a unit spread of 1 %; se^2 = 1e-4 / 2 + 1e-4 / 2."""
    f = fit_scale(np.array([0.04, 0.06]), np.array([1e-4, 1e-4]))
    assert f["mean"] == pytest.approx(0.05)
    assert f["sigma_unit"] == pytest.approx(0.01)
    assert f["se"] == pytest.approx(math.sqrt(1e-4))
    assert f["sigma"] == pytest.approx(math.sqrt(2e-4))
    # weights: the better-known episode counts more; no spread beyond the noise: the floor
    g = fit_scale(np.array([0.05, 0.05, 0.08]), np.array([1e-6, 1e-6, 1e-2]))
    assert 0.05 < g["mean"] < 0.0501 and g["sigma_unit"] == 0.0 and g["sigma"] == SIGMA_FLOOR
    for scales, variances in (([0.05], [1e-4]), ([0.05, np.nan], [1e-4, 1e-4]), ([0.05, 0.06], [1e-4, 0.0])):
        with pytest.raises(ValueError):
            fit_scale(np.array(scales), np.array(variances))


def test_estimators_start_from_the_calibration():
    cfg = estimator_config_for()
    assert cfg.accel_scale_prior == ACCEL_CALIBRATION.scale and cfg.accel_scale_sigma == ACCEL_CALIBRATION.sigma
    # the fitted forward scale is the base's pitch under acceleration (gravity * 0.005 rad per m/s^2)
    imu = SimConfig().imu
    assert ACCEL_CALIBRATION.scale[0] == pytest.approx(imu.gravity * imu.pitch_per_accel, abs=0.005)
    plain = estimator_config_for(accel_calibration=None)
    assert plain.accel_scale_prior == (0.0, 0.0) and plain.accel_scale_sigma == 0.05
    exact = estimator_config_for(replace(SimConfig.noise_free(), render=False))
    assert exact.accel_scale_prior == (0.0, 0.0)
    other = estimator_config_for(accel_calibration=AccelCalibration((0.01, -0.02), 0.02))
    assert other.accel_scale_prior == (0.01, -0.02) and other.accel_scale_sigma == 0.02
    assert LocalizerSpec(LocalizationMode.FUSED, accel=True).accel_calibrated is True
    with pytest.raises(TypeError, match="accel_calibrated"):
        LocalizerSpec(LocalizationMode.FUSED, accel=True, accel_calibrated="no")


def test_cli_learns_a_scale_on_a_short_episode_and_refuses_bad_arguments(tmp_path, capsys):
    pytest.importorskip("cv2")
    out = tmp_path / "calibration.json"
    assert main(["--episodes", "2", "--max-steps", "12", "--out", str(out)]) == 0
    rep = json.loads(out.read_text())
    assert rep["split"] == "train" and rep["episodes"] == 2
    x = rep["axes"]["x"]
    # 12 steps from the uncalibrated 0 +- 5 %: moved off the prior's mean, still uncertain
    assert x["mean"] != 0.0 and x["sigma"] >= SIGMA_FLOOR
    sd = np.sqrt(np.array(rep["per_episode"]["variance"])[:, 0])
    assert np.all((sd > 0.001) & (sd < 0.05))
    assert "ACCEL_CALIBRATION = AccelCalibration(" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exc:
        main(["--episodes", "0"])
    assert exc.value.code == 2
