"""The Gymnasium environment: the checker's API contract, spaces, determinism and the reward."""

from __future__ import annotations

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from sims.gym_env import ENV_ID, SLACK_REWARD, PointNavGymEnv  # noqa: E402
from sims.nav.episodes import episode_list  # noqa: E402
from sims.world.config import SimConfig  # noqa: E402
from sims.world.types import Split  # noqa: E402

SMALL = SimConfig().with_camera_size(80, 45)


@pytest.fixture(scope="module")
def env():
    e = PointNavGymEnv(split="val", sim_config=SMALL, max_steps=20)
    yield e
    e.close()


def test_passes_the_gymnasium_checker(env):
    check_env(env, skip_render_check=True)


def test_spaces_and_observation(env):
    assert env.action_space.n == 4
    obs, info = env.reset(seed=3)
    assert env.observation_space.contains(obs)
    assert obs["rgb"].shape == (45, 80, 3) and obs["depth"].shape == (45, 80, 1)
    # oracle: the point-goal is the true goal in the body frame, its norm the euclidean distance
    ep = env.unwrapped._episode
    start = np.asarray(ep.start)
    assert np.linalg.norm(obs["pointgoal"]) == pytest.approx(np.hypot(*(np.asarray(ep.goal) - start[:2])), abs=1e-5)
    assert info["distance_to_goal"] >= np.linalg.norm(obs["pointgoal"]) - 0.1  # geodesic >= euclidean


def test_same_seed_same_episode_and_reward_is_progress_minus_slack(env):
    a, _ = env.reset(seed=7)
    b, info = env.reset(seed=7)
    np.testing.assert_array_equal(a["rgb"], b["rgb"])
    d0 = info["distance_to_goal"]
    _, reward, terminated, truncated, step_info = env.step(1)  # FORWARD
    assert not terminated and not truncated
    assert reward == pytest.approx(d0 - step_info["distance_to_goal"] + SLACK_REWARD, abs=1e-9)
    _, reward, terminated, _, end = env.step(0)  # STOP far from the goal: no success bonus
    assert terminated and end["success"] == 0.0 and end["spl"] == 0.0
    assert reward == pytest.approx(SLACK_REWARD, abs=1e-9)  # STOP does not move the robot


def test_replays_a_given_episode_and_truncates_at_max_steps(env):
    ep = episode_list(Split.VAL, 1, seed=0)[0]
    obs, info = env.reset(seed=0, options={"episode": ep})
    assert info["episode_id"] == ep.episode_id
    truncated = False
    for k in range(20):
        _, _, terminated, truncated, info = env.step(2)  # keep turning: never ends by itself
        assert not terminated
    assert truncated and "soft_spl" in info


def test_estimated_goal_drifts_from_the_true_one_without_oracle():
    est = PointNavGymEnv(split="val", localization="blind", sim_config=SMALL, max_steps=10)
    true = PointNavGymEnv(split="val", localization="oracle", sim_config=SMALL, max_steps=10)
    try:
        ob, _ = est.reset(seed=1)
        ot, _ = true.reset(seed=1)
        np.testing.assert_allclose(ob["pointgoal"], ot["pointgoal"], atol=1e-5)  # same start
        for _ in range(6):
            ob, *_ = est.step(1)
            ot, *_ = true.step(1)
        assert np.abs(ob["pointgoal"] - ot["pointgoal"]).max() > 1e-3  # actuation noise, blind dead reckoning
    finally:
        est.close()
        true.close()


def test_registered_and_clear_errors():
    made = gymnasium.make(ENV_ID, split="val", sim_config=SMALL, max_steps=5)
    assert isinstance(made.unwrapped, PointNavGymEnv)
    made.close()
    with pytest.raises(ValueError, match="split"):
        PointNavGymEnv(split="holdout")
    with pytest.raises(ValueError, match="localization"):
        PointNavGymEnv(localization="gps")
    with pytest.raises(ValueError, match="max_steps"):
        PointNavGymEnv(max_steps=0)
