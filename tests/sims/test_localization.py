"""Localizers on hand-built StepResults (fake images, exact numbers)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fusion.se2 import between, compose
from sims.localization import (NOMINAL_MOTION, BlindLocalizer, LocalizationMode, OracleLocalizer,
                               WheelImuLocalizer, make_localizer)
from sims.world.types import Action, ImuSamples, Observation, StepResult, WheelReading

DT = 0.5  # seconds per action


def fake_obs(t: float) -> Observation:
    return Observation(t=t, rgb=np.zeros((4, 6, 3), np.uint8), depth=np.zeros((4, 6), np.float32))


def fake_step(k: int, action: Action, true_delta, collided: bool = False, gyro_bias: float = 0.0,
              wheel: tuple[float, float] | None = None, imu_rate_hz: float = 100.0) -> StepResult:
    """Step k (t0 = k * DT): IMU samples of a constant yaw rate and wheel readings matching
    `true_delta` unless `wheel` = (distance, dyaw) is given."""
    t0, t1 = k * DT, (k + 1) * DT
    delta = np.asarray(true_delta, dtype=float)
    n = int(round(DT * imu_rate_hz))
    ts = t0 + (np.arange(n) + 1) * (DT / n)
    imu = ImuSamples(t=ts, gyro_z=np.full(n, delta[2] / DT + gyro_bias), accel_xy=np.zeros((n, 2)))
    dist, dyaw = (float(np.hypot(delta[0], delta[1])), float(delta[2])) if wheel is None else wheel
    return StepResult(obs=fake_obs(t1), t0=t0, t1=t1, action=action, collided=collided, true_delta=delta,
                      imu=imu, wheel=WheelReading(t0=t0, t1=t1, distance=dist, dyaw=dyaw))


SEQUENCE = [Action.FORWARD, Action.FORWARD, Action.LEFT, Action.FORWARD, Action.RIGHT, Action.RIGHT,
            Action.FORWARD]


def test_blind_integrates_nominal_motion_exactly() -> None:
    loc = BlindLocalizer()
    loc.reset(goal_xy=(3.0, 1.0))
    # The true motion differs from the nominal one: blind must ignore it.
    for k, a in enumerate(SEQUENCE):
        loc.update(fake_step(k, a, (0.2, 0.05, 0.1)), fake_obs(k * DT))
    # By hand: (0.5, 0, 0) -> LEFT -> +0.25 along 30 deg -> RIGHT, RIGHT -> +0.25 along -30 deg.
    c30 = math.cos(math.radians(30))
    expected = np.array([0.5 + 0.25 * c30 + 0.25 * c30, 0.125 - 0.125, -math.radians(30)])
    np.testing.assert_allclose(loc.pose(), expected, atol=1e-12)
    # Goal in the body frame: R(-yaw) (g - p).
    dx, dy = 3.0 - expected[0], 1.0 - expected[1]
    c, s = math.cos(expected[2]), math.sin(expected[2])
    np.testing.assert_allclose(loc.goal(), [c * dx + s * dy, -s * dx + c * dy], atol=1e-12)


def test_goal_after_quarter_turn_left() -> None:
    loc = BlindLocalizer()
    loc.reset(goal_xy=(2.0, 0.0))
    for k in range(3):
        loc.update(fake_step(k, Action.LEFT, NOMINAL_MOTION[Action.LEFT]), fake_obs(k * DT))
    np.testing.assert_allclose(loc.pose(), [0.0, 0.0, math.pi / 2], atol=1e-12)
    np.testing.assert_allclose(loc.goal(), [0.0, -2.0], atol=1e-12)


def test_goal_updates_with_inverse_increment() -> None:
    loc = BlindLocalizer()
    loc.reset(goal_xy=(2.0, 0.5))
    g0 = loc.goal()
    loc.update(fake_step(0, Action.FORWARD, (0.0, 0.0, 0.0)), fake_obs(0.0))
    # g_t1 = inverse(0.25, 0, 0) * g_t0
    np.testing.assert_allclose(loc.goal(), g0 - [0.25, 0.0], atol=1e-12)


def test_blind_motion_prior_and_collision_option() -> None:
    prior = {a: np.asarray(NOMINAL_MOTION[a]) for a in Action}
    prior[Action.FORWARD] = np.array([0.26, 0.01, 0.02])
    loc = BlindLocalizer(prior, no_motion_on_collision=True)
    loc.reset(goal_xy=(1.0, 0.0))
    loc.update(fake_step(0, Action.FORWARD, (0.0, 0.0, 0.0)), fake_obs(0.0))
    loc.update(fake_step(1, Action.FORWARD, (0.0, 0.0, 0.0), collided=True), fake_obs(DT))
    np.testing.assert_allclose(loc.pose(), [0.26, 0.01, 0.02], atol=1e-12)
    with pytest.raises(ValueError, match="motion_prior"):
        BlindLocalizer({Action.FORWARD: (0.25, 0.0, 0.0)})


def test_oracle_returns_truth_relative_to_start() -> None:
    rng = np.random.default_rng(3)
    world_start = np.array([4.0, -2.0, 2.5])
    truth = {"pose": world_start.copy()}
    loc = OracleLocalizer(lambda: truth["pose"])
    goal_world = np.array([1.0, 3.0])
    goal_start = between(world_start, np.r_[goal_world, 0.0])[:2]
    loc.reset(goal_xy=goal_start)
    np.testing.assert_allclose(loc.pose(), 0.0, atol=1e-12)
    integrating = OracleLocalizer()
    integrating.reset(goal_xy=goal_start)
    for k in range(20):
        delta = np.array([rng.uniform(0, 0.3), rng.normal(0, 0.03), rng.normal(0, 0.4)])
        truth["pose"] = compose(truth["pose"], delta)
        step = fake_step(k, Action.FORWARD, delta)
        loc.update(step, fake_obs(k * DT))
        integrating.update(step, fake_obs(k * DT))
    rel = between(world_start, truth["pose"])
    np.testing.assert_allclose(loc.pose(), rel, atol=1e-12)
    np.testing.assert_allclose(integrating.pose(), rel, atol=1e-9)
    # The goal in the body frame is the true one.
    np.testing.assert_allclose(loc.goal(), between(truth["pose"], np.r_[goal_world, 0.0])[:2], atol=1e-9)


def test_factory_and_bad_input() -> None:
    assert isinstance(make_localizer(LocalizationMode.BLIND), BlindLocalizer)
    assert make_localizer(LocalizationMode.ORACLE).name == "oracle"
    with pytest.raises(ValueError, match="mode"):
        make_localizer("blind")  # type: ignore[arg-type]
    front_end = object()  # a VoFrontEnd stand-in: building the localizer must not load a model
    assert make_localizer(LocalizationMode.VO, front_end=front_end).front_end is front_end
    assert make_localizer(LocalizationMode.FUSED, front_end=front_end).name == "fused"
    with pytest.raises(ValueError, match="goal_xy"):
        BlindLocalizer().reset(goal_xy=(1.0, float("nan")))
    with pytest.raises(ValueError, match="start_pose"):
        BlindLocalizer().reset(goal_xy=(1.0, 0.0), start_pose=(0.0, 0.0))


def _estimator_available() -> None:
    fusion = pytest.importorskip("fusion")
    if not hasattr(fusion, "Estimator"):
        pytest.skip("fusion.Estimator is not there yet")


def test_wheel_imu_follows_clean_wheels_and_gyro() -> None:
    _estimator_available()
    loc = make_localizer(LocalizationMode.WHEEL_IMU)
    assert isinstance(loc, WheelImuLocalizer)
    loc.reset(goal_xy=(2.0, 0.0))
    truth = np.zeros(3)
    for k, a in enumerate(SEQUENCE):
        delta = np.asarray(NOMINAL_MOTION[a], dtype=float)
        truth = compose(truth, delta)
        loc.update(fake_step(k, a, delta), fake_obs(k * DT))
    # Noise-free wheels and gyro: the estimate is the truth, up to the EKF's linearisation over
    # the turns (about 1 mm with the wide lateral uncertainty of a wheel increment).
    np.testing.assert_allclose(loc.pose(), truth, atol=2e-3)
    np.testing.assert_allclose(loc.goal(), between(truth, np.array([2.0, 0.0, 0.0]))[:2], atol=2e-3)


def test_wheel_imu_skips_bad_readings() -> None:
    _estimator_available()
    loc = WheelImuLocalizer()
    loc.reset(goal_xy=(2.0, 0.0))
    step = fake_step(0, Action.FORWARD, (0.25, 0.0, 0.0), wheel=(float("nan"), 0.0))
    step.imu.gyro_z[3] = float("inf")
    loc.update(step, fake_obs(0.0))
    assert loc.skipped == 2
    assert np.all(np.isfinite(loc.pose())) and np.all(np.isfinite(loc.goal()))
