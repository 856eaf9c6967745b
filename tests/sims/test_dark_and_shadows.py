"""Blank (dark) image faults, shadow localizers on identical inputs, and the fusion weighing an
unsure VO down when RGB goes dark."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from fusion import se2  # noqa: E402
from sims.config import SimConfig  # noqa: E402
from sims.env import PointNavEnv  # noqa: E402
from sims.episodes import episode_list  # noqa: E402
from sims.localization import LocalizationMode  # noqa: E402
from sims.runner import Modality, darken_inputs, drop_inputs, parse_drop, run_episode  # noqa: E402
from sims.types import Action, Split  # noqa: E402


@pytest.fixture(scope="module")
def env():
    with PointNavEnv(SimConfig()) as e:
        yield e


def test_darken_keeps_shapes_and_blanks_only_the_named_modalities(env):
    ep = episode_list(Split.VAL, 1, seed=3)[0]
    env.reset(ep)
    step = env.step(Action.FORWARD)
    dark = darken_inputs(step, frozenset({Modality.RGB}))
    assert dark.obs.rgb.shape == step.obs.rgb.shape and not dark.obs.rgb.any()
    assert dark.obs.depth is step.obs.depth
    assert step.obs.rgb.any()  # the original is untouched
    both = darken_inputs(step, frozenset({Modality.RGB, Modality.DEPTH}))
    assert both.obs.depth.shape == step.obs.depth.shape and not both.obs.depth.any()
    assert darken_inputs(step, frozenset()) is step
    gone = drop_inputs(step, frozenset({Modality.RGB}))
    assert gone.obs.rgb.size == 0  # a drop removes the frame, darkening delivers a blank one


def test_a_shadow_of_the_same_mode_reproduces_the_estimate(env):
    ep = episode_list(Split.VAL, 1, seed=3)[0]
    r = run_episode(env, ep, LocalizationMode.WHEEL_IMU, max_steps=15,
                    shadows=(LocalizationMode.WHEEL_IMU, LocalizationMode.BLIND))
    np.testing.assert_array_equal(r.shadow_paths["wheel_imu"], r.est_path)
    np.testing.assert_array_equal(r.shadow_covs["wheel_imu"], r.est_cov)
    assert r.shadow_covs["blind"] is None
    assert r.shadow_paths["blind"].shape == r.est_path.shape
    assert r.est_cov.shape == (len(r.est_path), 3, 3)
    assert np.all(np.linalg.eigvalsh(r.est_cov[1:]) > 0.0)


def test_fusion_weighs_an_unsure_vo_down_when_rgb_goes_dark(env):
    """Depth is gone for the whole episode and RGB goes black from step 10: the shipped VOT's yaw
    standard deviation rises, raw VO drifts in heading (about 33 deg by step 60), and the fused
    heading (gyro + wheels + the down-weighted VO) stays near what gyro and wheels alone give
    (about 6 deg: the gyro bias is the slow part)."""
    ep = episode_list(Split.VAL, 1, seed=0)[0]
    k = 10
    r = run_episode(env, ep, LocalizationMode.FUSED, parse_drop("depth"), max_steps=60,
                    dark=frozenset({Modality.RGB}), dark_at=k, shadows=(LocalizationMode.VO,))
    n = len(r.vo_cov)
    assert n > k + 20
    yaw_sd = np.sqrt(r.vo_cov[:, 2, 2])
    before, after = np.median(yaw_sd[:k]), np.median(yaw_sd[k:])
    assert after > 1.5 * before, (before, after)

    def final_yaw_error(path):
        return abs(se2.wrap_angle(path[n, 2] - r.true_path[n, 2]))

    fused, raw = final_yaw_error(r.est_path), final_yaw_error(r.shadow_paths["vo"])
    assert fused < np.radians(10.0), np.degrees(fused)
    assert raw > 3.0 * fused, (np.degrees(raw), np.degrees(fused))
