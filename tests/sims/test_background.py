"""The refinement in the background: one step late, the same alignments, the same end estimate."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("cv2")

from sims.experiments import run_episode  # noqa: E402
from sims.localization import LocalizationMode, LocalizerSpec  # noqa: E402
from sims.nav.episodes import episode_list  # noqa: E402
from sims.world.types import Action, Split  # noqa: E402
from tests.sims.test_vo_modes import checkpoint, env  # noqa: E402,F401  (the untrained VOT, the world)


@pytest.fixture(scope="module")
def steps(env):
    """A fixed sequence of 10 steps (forward and turns) of a val episode, with the frame before
    each; the robot drives freely on 6 of its 7 forward steps (one is blocked)."""
    ep = episode_list(Split.VAL, 1, seed=5)[0]
    obs = env.reset(ep)
    out = []
    for a in [Action.FORWARD, Action.FORWARD, Action.LEFT, Action.FORWARD, Action.RIGHT,
              Action.FORWARD, Action.FORWARD, Action.RIGHT, Action.FORWARD, Action.LEFT]:
        step = env.step(a)
        out.append((step, obs))
        obs = step.obs
    return ep, out


def _localizer(env, checkpoint, refiner):
    from sims.localization.vo import FusedLocalizer, VoFrontEnd
    from sims.localization.wheel_imu import estimator_config_for

    return FusedLocalizer(estimator_config=estimator_config_for(env.config, "ekf"),
                          front_end=VoFrontEnd(checkpoint), refiner=refiner, accel=True)


def test_background_alignments_arrive_one_update_late_and_end_where_inline_ones_do(env, checkpoint, steps):
    """Each update fuses the alignment of the step before (the very result the inline refiner
    gives for that pair, bit for bit), so in between the newest step rests on wheels and IMU;
    after `flush` the EKF's estimate is the inline one exactly (late measurements replay)."""
    from sims.localization.background import BackgroundRefiner
    from sims.localization.refined import StepRefiner

    ep, seq = steps
    inline = _localizer(env, checkpoint, StepRefiner(env.camera))
    bg_refiner = BackgroundRefiner(env.camera)
    bg = _localizer(env, checkpoint, bg_refiner)
    try:
        for loc in (inline, bg):
            loc.reset(ep.goal)
        inline_results, interim_gap = [], []
        for k, (step, prev) in enumerate(seq):
            inline.update(step, prev)
            bg.update(step, prev)
            assert inline.last_refined is not None and inline.last_refined_lag == 0
            inline_results.append(inline.last_refined)
            # the background VO of this step is not fused yet: one VO reading fewer
            vo = bg.health().get("vo", {"accepted": 0, "rejected": 0})
            assert vo["accepted"] + vo["rejected"] == k
            assert bg_refiner.in_flight
            if k == 0:
                assert bg.last_refined is None
            else:
                assert bg.last_refined_lag == 1
                np.testing.assert_array_equal(bg.last_refined.increment, inline_results[k - 1].increment)
                np.testing.assert_array_equal(bg.last_refined.cov, inline_results[k - 1].cov)
            interim_gap.append(float(np.hypot(*(bg.pose()[:2] - inline.pose()[:2]))))
        # the estimate acted on lacks the newest step's VO: it differs, by centimetres at most
        assert max(interim_gap) > 1e-4 and max(interim_gap) < 0.1
        bg.flush()
        assert not bg_refiner.in_flight and bg.last_refined_lag == 1
        np.testing.assert_array_equal(bg.last_refined.increment, inline_results[-1].increment)
        np.testing.assert_array_equal(bg.pose(), inline.pose())
        np.testing.assert_array_equal(bg.covariance(), inline.covariance())
        np.testing.assert_array_equal(bg.goal(), inline.goal())
        assert bg.health() == inline.health()
        assert bg_refiner.attempts == len(seq)
    finally:
        bg_refiner.close()


def test_a_background_episode_records_each_alignment_with_its_own_steps_truth(env, checkpoint):
    """run_episode pairs a late alignment with the step it belongs to (a turn with a turn), and
    the last step's alignment is flushed into the final goal estimate."""
    ep = episode_list(Split.VAL, 1, seed=3)[0]
    r = run_episode(env, ep, LocalizerSpec(LocalizationMode.FUSED, checkpoint=str(checkpoint), accel=True,
                                           refine_background=True), max_steps=14)
    n = len(r.vo_cov)
    assert r.health["refine"]["accepted"] + r.health["refine"]["rejected"] == n
    assert len(r.refined) == r.health["refine"]["accepted"] >= n - 2
    turns = 0
    for action, _, inc, _, truth, _ in r.refined:
        # a record paired with the wrong step would put a 30-degree turn against a forward step
        assert abs(inc[2] - truth[2]) < np.radians(3.0)
        assert np.hypot(*(inc[:2] - truth[:2])) < 0.05
        turns += action != int(Action.FORWARD)
    assert 0 < turns < len(r.refined)


def test_background_refiner_reports_its_childs_errors_and_misuse(env, steps):
    from sims.localization.background import BackgroundRefiner

    _, seq = steps
    step, prev = seq[0]
    ref = BackgroundRefiner(env.camera)
    try:
        with pytest.raises(RuntimeError, match="no alignment in flight"):
            ref.result()
        ref.submit(step, prev, ("rgb", "depth"), np.array([0.25, 0.0, 0.0]), np.eye(2), 0.0)  # 2x2: bad
        with pytest.raises(RuntimeError, match="submit: the previous alignment"):
            ref.submit(step, prev, ("rgb", "depth"), np.array([0.25, 0.0, 0.0]), np.eye(3) * 1e-4, 0.0)
        with pytest.raises(RuntimeError, match="background refinement failed:(.|\n)*Error"):
            ref.result()
        # the child lives on, and frame t is sent again after an error
        start = np.asarray(step.true_delta, float) + [0.02, -0.01, 0.0]
        ref.submit(step, prev, ("rgb", "depth"), start, np.diag([0.03, 0.03, 0.01]) ** 2, float(step.true_delta[2]))
        r = ref.result()
        assert r.ok and np.hypot(*(r.increment[:2] - step.true_delta[:2])) < 0.01
    finally:
        ref.close()
    with pytest.raises(TypeError, match="rgb_only must be a bool"):
        BackgroundRefiner(env.camera, rgb_only="no")


def test_refine_background_needs_the_refinement():
    with pytest.raises(ValueError, match="refine_background needs the refinement"):
        LocalizerSpec(LocalizationMode.FUSED, refine=False, refine_background=True)
    with pytest.raises(ValueError, match="refine_background needs the refinement"):
        LocalizerSpec(LocalizationMode.VO, refine_background=True)
    with pytest.raises(TypeError, match="refine_background must be a bool"):
        LocalizerSpec(LocalizationMode.FUSED, refine_background="yes")


class _Spy:
    """A refiner that records the travel each alignment was given and returns the inline one's."""

    background = False

    def __init__(self, inner):
        self.inner, self.travels = inner, []

    def applies(self, modalities):
        return self.inner.applies(modalities)

    def refine(self, step, prev_obs, modalities, vo_mean, vo_cov, gyro_yaw, travel=None):
        self.travels.append((step.action, travel))
        return self.inner.refine(step, prev_obs, modalities, vo_mean, vo_cov, gyro_yaw, travel)


def test_the_wheels_travel_reaches_each_forward_alignment_inline_and_in_the_background(env, checkpoint, steps):
    """With refine_travel, each FORWARD step's alignment without a collision gets `wheel_travel`
    of its wheel reading (turns and blocked steps get none); the background alignments are the
    inline ones bit for bit."""
    from sims.localization.background import BackgroundRefiner
    from sims.localization.refined import StepRefiner, wheel_travel
    from sims.localization.vo import FusedLocalizer, VoFrontEnd
    from sims.localization.wheel_imu import estimator_config_for

    ep, seq = steps

    def make(refiner):
        return FusedLocalizer(estimator_config=estimator_config_for(env.config, "ekf"), front_end=VoFrontEnd(checkpoint),
                              refiner=refiner, accel=True, refine_travel=True)

    spy = _Spy(StepRefiner(env.camera))
    inline = make(spy)
    bg_refiner = BackgroundRefiner(env.camera)
    bg = make(bg_refiner)
    try:
        inline.reset(ep.goal)
        bg.reset(ep.goal)
        aligned = []
        for step, prev in seq:
            inline.update(step, prev)
            aligned.append(inline.last_refined)
            bg.update(step, prev)
            if bg.last_refined is not None:
                np.testing.assert_array_equal(bg.last_refined.increment, aligned[-2].increment)
        bg.flush()
        np.testing.assert_array_equal(bg.pose(), inline.pose())
        travel_counts = inline.health()["refine"]["travel"]
        assert bg.health()["refine"]["travel"] == travel_counts
    finally:
        bg_refiner.close()
    assert travel_counts["given"] == 6
    assert travel_counts["overruled"] == sum(r.diagnostics.get("travel_overruled", 0.0) > 0 for r in aligned)
    assert travel_counts["switched"] == sum(r.diagnostics.get("travel_switched", 0.0) > 0 for r in aligned)
    assert travel_counts["refused"] == sum(r.reason == "travel disagrees" for r in aligned)
    assert [a for a, _ in spy.travels] == [s.action for s, _ in seq]
    for (action, travel), (step, _) in zip(spy.travels, seq):
        if action is Action.FORWARD and not step.collided:
            length, std = travel
            assert travel == wheel_travel(step)
            assert length == pytest.approx(step.wheel.distance / 1.01) and 0.005 < std < 0.012
            assert abs(length - np.hypot(*step.true_delta[:2])) < 4 * std
        else:
            assert travel is None
    assert sum(t is not None for _, t in spy.travels) == 6
    with pytest.raises(TypeError, match="refine_travel must be a bool"):
        FusedLocalizer(front_end=VoFrontEnd(checkpoint), refine_travel="yes")
    with pytest.raises(ValueError, match="refine_travel needs the refinement"):
        LocalizerSpec(LocalizationMode.FUSED, refine=False, refine_travel=True)
    with pytest.raises(TypeError, match="wheel_config must be a WheelConfig"):
        FusedLocalizer(front_end=VoFrontEnd(checkpoint), refine_travel=True, wheel_config={"slip_std": 0.0})


def test_the_travel_comes_from_the_episodes_wheel_model(checkpoint):
    """build_localizer hands the environment's own WheelConfig to the fused localizer, so a
    world with noise-free wheels gives travels of the 1 mm floor's std; without the travel the
    health report has no travel counts."""
    from dataclasses import replace

    from sims.localization.factory import build_localizer
    from sims.world.env import PointNavEnv
    from sims.world.config import SimConfig

    base = SimConfig()
    cfg = replace(base, wheel=replace(base.wheel, noise_enabled=False))
    with PointNavEnv(cfg) as env2:
        ep = episode_list(Split.VAL, 1, seed=5)[0]
        env2.reset(ep)
        spec = LocalizerSpec(LocalizationMode.FUSED, checkpoint=checkpoint, refine_travel=True)
        loc = build_localizer(spec, env2)
        assert loc.wheel_config == cfg.wheel
        step = env2.step(Action.FORWARD)
        assert not step.collided
        assert loc.alignment_travel(step) == pytest.approx((step.wheel.distance, 0.001))
        loc.reset(ep.goal)
        assert loc.health()["refine"]["travel"] == {"given": 0, "overruled": 0, "switched": 0, "refused": 0}
        plain = build_localizer(LocalizerSpec(LocalizationMode.FUSED, checkpoint=checkpoint), env2)
        plain.reset(ep.goal)
        assert "travel" not in plain.health()["refine"]


def test_wheel_travel_is_the_worlds_wheel_model():
    from dataclasses import replace

    from sims.localization.refined import wheel_travel
    from sims.world.config import WheelConfig
    from sims.world.types import WheelReading
    from vo_model.refine import WHEEL_TRAVEL_BIAS, WHEEL_TRAVEL_REL_STD

    w = WheelConfig()
    assert WHEEL_TRAVEL_BIAS == w.slip_bias
    assert WHEEL_TRAVEL_REL_STD == pytest.approx(np.hypot(w.slip_std, w.calibration_std))

    class Step:
        action, collided, wheel = Action.FORWARD, False, WheelReading(0.0, 1.0, 0.303, 0.01)

    length, std = wheel_travel(Step)
    assert length == pytest.approx(0.3) and std == pytest.approx(0.3 * np.hypot(0.02, 0.02) + 0.001)
    exact = wheel_travel(Step, replace(w, noise_enabled=False))
    assert exact == pytest.approx((0.303, 0.001))
    Step.collided = True
    assert wheel_travel(Step) is None
    Step.collided, Step.action = False, Action.LEFT
    assert wheel_travel(Step) is None
