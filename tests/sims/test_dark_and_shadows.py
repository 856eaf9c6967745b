"""Blank (dark) image faults, shadow localizers on identical inputs, and the fusion weighing an
unsure VO down when RGB goes dark."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from fusion import se2  # noqa: E402
from sims.world.config import SimConfig  # noqa: E402
from sims.world.env import PointNavEnv  # noqa: E402
from sims.nav.episodes import episode_list  # noqa: E402
from sims.localization import LocalizationMode  # noqa: E402
from sims.experiments.runner import Faults, Modality, darken_inputs, drop_inputs, parse_drop, run_episode  # noqa: E402
from sims.world.types import Action, Split  # noqa: E402


@pytest.fixture(scope="module")
def env():
    with PointNavEnv(SimConfig()) as e:
        yield e


def test_darken_keeps_shapes_and_blanks_only_the_named_modalities(env):
    ep = episode_list(Split.VAL, 1, seed=3)[0]
    env.reset(ep)
    step = env.step(Action.FORWARD)
    dark = darken_inputs(step, frozenset({Modality.RGB}))
    assert dark.obs.rgb.shape == step.obs.rgb.shape and dark.obs.rgb.dtype == np.uint8
    assert 1.0 < dark.obs.rgb.mean() < 5.0 and np.mean(dark.obs.rgb == 0) > 0.4  # black + read noise
    np.testing.assert_array_equal(darken_inputs(step, frozenset({Modality.RGB})).obs.rgb, dark.obs.rgb)
    later = env.step(Action.LEFT)
    assert not np.array_equal(darken_inputs(later, frozenset({Modality.RGB})).obs.rgb, dark.obs.rgb)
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
    r = run_episode(env, ep, LocalizationMode.FUSED,
                    Faults(drop=parse_drop("depth"), dark=frozenset({Modality.RGB}), dark_at=k),
                    max_steps=60, shadows=(LocalizationMode.VO,))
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


def test_freeze_repeats_the_last_frame_and_the_stuck_camera_is_set_aside(env):
    """RGB and depth stick at step 5. Fed two identical frames, the VOT would fall back to its
    action prior with a confident covariance; the front end sees the exact repeat (a live sensor's
    noise never repeats) and treats the modality as absent, so the fusion carries on with gyro +
    wheels: after 35 frozen steps its error is at most 1.1x that of the gyro + wheels alone."""
    from sims.experiments.faults import freeze_inputs
    from sims.localization.vo import VoFrontEnd

    ep = episode_list(Split.VAL, 1, seed=3)[0]
    env.reset(ep)
    a, b = env.step(Action.FORWARD), env.step(Action.LEFT)
    stuck = freeze_inputs(b, a.obs, frozenset({Modality.RGB}))
    assert stuck.obs.rgb is a.obs.rgb and stuck.obs.depth is b.obs.depth and stuck.t1 == b.t1

    k = 5
    r = run_episode(env, ep, LocalizationMode.FUSED,
                    Faults(freeze=frozenset({Modality.RGB, Modality.DEPTH}), freeze_at=k),
                    max_steps=40, shadows=(LocalizationMode.VO, LocalizationMode.WHEEL_IMU))
    assert r.frozen == ["depth", "rgb"] and r.summary()["frozen"] == ["depth", "rgb"]
    assert r.health["vo"]["accepted"] + r.health["vo"]["rejected"] == k
    assert np.all(np.isfinite(r.vo_cov[:k])) and np.all(np.isnan(r.vo_cov[k:]))
    n = len(r.vo_cov)
    fused_err = np.hypot(*(r.est_path[n, :2] - r.true_path[n, :2]))
    wheel_err = np.hypot(*(r.shadow_paths["wheel_imu"][n, :2] - r.true_path[n, :2]))
    # With the cameras set aside, the gyro and the wheels are what is left: the fused end point is
    # about theirs alone (0.56 m off against 0.64 m here). The action prior that raw VO
    # composes is no test of the freeze: on this episode it ends 0.81 m off, nearly as good.
    assert fused_err < 1.1 * wheel_err, (fused_err, wheel_err)

    front = VoFrontEnd(model=_shipped_model())
    step = env.step(Action.FORWARD)
    same = freeze_inputs(step, step.obs, frozenset({Modality.RGB, Modality.DEPTH}))
    assert front.predict(same, step.obs, action_only=False) is None and front.stale_steps == 2
    trusting = VoFrontEnd(model=front.model, reject_stale=False)
    assert trusting.predict(same, step.obs, action_only=False) is not None


def _shipped_model():
    from vo_model import load_checkpoint, shipped_checkpoint

    return load_checkpoint(shipped_checkpoint())[0]


def test_faults_validate_their_arguments():
    from sims.experiments.faults import Faults

    with pytest.raises(ValueError, match="dark_at"):
        Faults(dark=frozenset({Modality.RGB}), dark_at=-1)
    with pytest.raises(ValueError, match="freeze"):
        Faults(freeze=frozenset({Modality.IMU}))
