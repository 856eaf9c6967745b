"""VO-driven localization in the loop: every mode and drop pattern runs without raising."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from sims.world.config import SimConfig  # noqa: E402
from sims.world.env import PointNavEnv  # noqa: E402
from sims.nav.episodes import episode_list  # noqa: E402
from sims.localization import LocalizationMode  # noqa: E402
from sims.experiments import Faults, Modality, parse_drop, run_episode  # noqa: E402
from sims.localization import LocalizerSpec  # noqa: E402
from sims.world.types import Split  # noqa: E402


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    """A small untrained VOT (the shipped one may not exist yet); behaviour, not accuracy."""
    from vo_model import VOT, named_config, save_checkpoint

    torch.manual_seed(0)
    model = VOT(named_config("tiny", dim=32, depth=1, heads=2))
    path = tmp_path_factory.mktemp("vot") / "tiny_untrained"
    save_checkpoint(path, model)
    return path


@pytest.fixture(scope="module")
def env():
    with PointNavEnv(SimConfig()) as e:
        yield e


@pytest.mark.parametrize("mode", [LocalizationMode.VO, LocalizationMode.FUSED])
@pytest.mark.parametrize("drop,drop_at", [("", 0), ("rgb", 0), ("depth", 4), ("rgb,depth", 0),
                                          ("rgb,depth,imu,wheel", 3)])
def test_vo_modes_degrade_under_any_drop(env, checkpoint, mode, drop, drop_at):
    """Every drop runs to the end, and the estimate uses exactly what is left: VO while an image
    pair remains (raw VO falls back to the action token), the wheels and the gyro until dropped."""
    ep = episode_list(Split.VAL, 1, seed=3)[0]
    dropped = parse_drop(drop)
    r = run_episode(env, ep, LocalizerSpec(mode, checkpoint=str(checkpoint)),
                    Faults(drop=dropped, drop_at=drop_at), max_steps=12)
    n = len(r.vo_cov)  # steps that moved (STOP excluded)
    assert 1 <= r.metrics.num_steps <= 12 and n >= 1
    assert np.all(np.isfinite(r.est_path)) and math.isfinite(r.goal_error)
    images_left = bool({Modality.RGB, Modality.DEPTH} - dropped)
    vo_steps = n if images_left or not dropped else min(drop_at, n)
    if mode is LocalizationMode.VO:
        # raw VO always has an increment: from the images, or from the action token alone
        assert np.all(np.isfinite(r.vo_cov)) and r.health is None
        return
    vo_seen = np.isfinite(r.vo_cov[:, 0, 0])
    assert int(vo_seen.sum()) == vo_steps
    vo = r.health.get("vo")
    assert (0 if vo is None else vo["accepted"] + vo["rejected"]) == vo_steps
    wheel_steps = min(drop_at, n) if Modality.WHEEL in dropped else n
    assert r.health["wheel"]["accepted"] + r.health["wheel"]["rejected"] == wheel_steps


def test_fused_uses_the_vo_increments(env, checkpoint):
    """With VO present the fused estimate differs from wheel + IMU alone; with vision dropped for
    the whole episode it is exactly wheel + IMU."""
    ep = episode_list(Split.VAL, 1, seed=3)[0]
    fused = LocalizerSpec(LocalizationMode.FUSED, checkpoint=str(checkpoint))
    wheel_imu = run_episode(env, ep, LocalizationMode.WHEEL_IMU, max_steps=10)
    blind_vo = run_episode(env, ep, fused, Faults(drop=parse_drop("rgb,depth")), max_steps=10)
    with_vo = run_episode(env, ep, fused, max_steps=10)
    np.testing.assert_allclose(blind_vo.est_path, wheel_imu.est_path, atol=1e-12)
    assert np.abs(with_vo.est_path - wheel_imu.est_path).max() > 1e-6


def test_front_end_converts_each_frame_once_and_predicts_what_the_model_does(env, checkpoint):
    """The front end resizes each frame once (frame t+1 of a step is frame t of the next); its
    increments are exactly `VOT.predict` on the raw frames."""
    from sims.localization.vo import VoFrontEnd
    from sims.world.types import Action
    from vo_model.imageops import crop_to_aspect

    fe = VoFrontEnd(checkpoint)
    prev = env.reset(episode_list(Split.VAL, 1, seed=3)[0])
    for action in (Action.FORWARD, Action.LEFT, Action.FORWARD):
        step = env.step(action)
        mean, cov = fe.predict(step, prev, action_only=False)
        w, h = fe.model.config.frame_width, fe.model.config.frame_height
        want, want_cov = fe.model.predict(
            int(action), rgb_t=crop_to_aspect(prev.rgb, w, h), rgb_t1=crop_to_aspect(step.obs.rgb, w, h),
            depth_t=crop_to_aspect(prev.depth, w, h), depth_t1=crop_to_aspect(step.obs.depth, w, h))
        np.testing.assert_array_equal(mean, want)
        np.testing.assert_array_equal(cov, 0.5 * (want_cov + want_cov.T))
        prev = step.obs
    assert (fe._frames.hits, fe._frames.misses) == (4, 8)


def test_run_cli_with_vo_modes_and_a_mid_episode_drop(checkpoint, tmp_path):
    import json
    from sims.experiments import run as run_cli

    argv = ["--episodes", "1", "--max-steps", "8", "--localization", "vo", "fused", "--drop", "rgb",
            "--drop-at", "4", "--backend", "fixed_lag", "--checkpoint", str(checkpoint), "--out", str(tmp_path),
            "--no-plots"]
    assert run_cli.main(argv) == 0
    report = json.loads((tmp_path / "results.json").read_text())
    assert set(report["summary"]) == {"vo", "fused"}
    assert report["drop"] == ["rgb"] and report["drop_at"] == 4 and report["backend"] == "fixed_lag"


def test_run_cli_with_rgb_going_dark_and_the_default_modes(checkpoint, tmp_path):
    import json
    from sims.experiments import run as run_cli

    assert run_cli.parse_args([]).localization == ["oracle", "blind", "vo", "fused"]
    argv = ["--episodes", "1", "--max-steps", "8", "--localization", "vo", "fused", "--drop", "depth",
            "--dark", "rgb", "--dark-at", "3", "--checkpoint", str(checkpoint), "--out", str(tmp_path), "--no-plots"]
    assert run_cli.main(argv) == 0
    report = json.loads((tmp_path / "results.json").read_text())
    assert report["dark"] == ["rgb"] and report["dark_at"] == 3 and report["drop"] == ["depth"]
    assert all(row["dark"] == ["rgb"] for row in report["episodes_detail"])
    for bad in (["--dark", "imu"], ["--dark", "sonar"], ["--dark-at", "-1"]):
        with pytest.raises(SystemExit) as exc:
            run_cli.parse_args(bad)
        assert exc.value.code == 2


@pytest.mark.parametrize("inflation", [(1.0, 1.0), (1.0, 0.0, 1.0), (1.0, -2.0, 1.0), (1.0, float("nan"), 1.0)])
def test_fused_refuses_a_bad_vo_inflation_before_loading_the_model(inflation):
    from sims.localization.vo import FusedLocalizer

    # a checkpoint path that does not exist: the check must come first, with its own message
    with pytest.raises(ValueError, match="vo_inflation must be three positive variance factors"):
        FusedLocalizer(checkpoint="no/such/checkpoint", vo_inflation=inflation)



@pytest.mark.parametrize("drop,rgb_only,aligned", [("", False, True), ("rgb", False, True), ("depth", False, False),
                                                   ("depth", True, True), ("rgb,depth", True, False)])
def test_fused_refines_each_vo_step_it_can(env, checkpoint, drop, rgb_only, aligned):
    """By default fused aligns every frame pair with depth the VOT saw (RGB-only pairs only with
    `refine_rgb_only`); each alignment is counted as accepted or rejected by its own check, and
    a rejected one falls back to the VOT's increment, so VO is fused on every step that has an
    image pair. Without any image there is nothing to align; with refine=False the refinement
    never runs."""
    pytest.importorskip("cv2")
    ep = episode_list(Split.VAL, 1, seed=3)[0]
    r = run_episode(env, ep, LocalizerSpec(LocalizationMode.FUSED, checkpoint=str(checkpoint),
                                           refine_rgb_only=rgb_only),
                    Faults(drop=parse_drop(drop)), max_steps=8)
    n = len(r.vo_cov)
    refine = r.health["refine"]
    assert refine["accepted"] + refine["rejected"] == (n if aligned else 0)
    vo = r.health.get("vo", {"accepted": 0, "rejected": 0})
    assert vo["accepted"] + vo["rejected"] == (0 if drop == "rgb,depth" else n)
    plain = run_episode(env, ep, LocalizerSpec(LocalizationMode.FUSED, checkpoint=str(checkpoint), refine=False),
                        Faults(drop=parse_drop(drop)), max_steps=8)
    assert "refine" not in plain.health


def test_step_refiner_aligns_rgb_only_pairs_only_when_asked(env):
    """`applies`: pairs with depth always, RGB-only pairs with rgb_only; the option changes
    nothing for a pair with depth (same increment and covariance)."""
    pytest.importorskip("cv2")
    from sims.localization.refined import StepRefiner, integrated_gyro_yaw
    from sims.world.types import Action

    default, rgb_only = StepRefiner(env.camera), StepRefiner(env.camera, rgb_only=True)
    assert not default.applies(("rgb",)) and rgb_only.applies(("rgb",))
    assert all(s.applies(m) for s in (default, rgb_only) for m in (("depth",), ("rgb", "depth")))
    assert not any(s.applies(()) for s in (default, rgb_only))
    with pytest.raises(TypeError, match="rgb_only must be a bool"):
        StepRefiner(env.camera, rgb_only="yes")
    obs = env.reset(episode_list(Split.VAL, 1, seed=3)[0])
    step = env.step(Action.FORWARD)
    vo_mean = np.asarray(step.true_delta, float) + (0.02, -0.02, 0.01)
    vo_cov = np.diag([0.03 ** 2, 0.04 ** 2, 0.02 ** 2])
    a, b = (s.refine(step, obs, ("rgb", "depth"), vo_mean, vo_cov, integrated_gyro_yaw(step))
            for s in (default, rgb_only))
    assert a.mode == "rgbd"
    np.testing.assert_array_equal(a.increment, b.increment)
    np.testing.assert_array_equal(a.cov, b.cov)


def test_integrated_gyro_yaw_is_the_trapezoid_minus_the_bias():
    from sims.localization.refined import integrated_gyro_yaw
    from sims.world.types import ImuSamples, Observation, StepResult, WheelReading, Action

    t = np.linspace(0.0, 1.0, 11)
    gz = 0.5 + 0.2 * t  # rad/s: integral over [0, 1] is 0.6 rad, exact for the trapezoid rule
    obs = Observation(t=1.0, rgb=np.zeros((2, 2, 3), np.uint8), depth=np.zeros((2, 2), np.float32))
    step = StepResult(obs=obs, t0=0.0, t1=1.0, action=Action.LEFT, collided=False, true_delta=np.zeros(3),
                      imu=ImuSamples(t=t, gyro_z=gz, accel_xy=np.zeros((11, 2))),
                      wheel=WheelReading(0.0, 1.0, 0.0, 0.0))
    assert integrated_gyro_yaw(step) == pytest.approx(0.6, abs=1e-12)
    assert integrated_gyro_yaw(step, bias=0.1) == pytest.approx(0.5, abs=1e-12)
    empty = ImuSamples(t=t[:0], gyro_z=gz[:0], accel_xy=np.zeros((0, 2)))
    assert integrated_gyro_yaw(StepResult(**{**step.__dict__, "imu": empty})) is None


def test_depth_fit_floors_widen_each_refined_step_by_its_own_floors(env, checkpoint):
    """The first refined step is the same frame pair with and without the floors; with
    RefineFloors.DEPTH_FIT its covariance gains exactly the floors that its own depth flag picks."""
    pytest.importorskip("cv2")
    from sims.localization.refined import RefineFloors, step_floors

    ep = episode_list(Split.VAL, 1, seed=3)[0]
    runs = [run_episode(env, ep, LocalizerSpec(LocalizationMode.FUSED, checkpoint=str(checkpoint), refine_floors=f),
                        max_steps=3) for f in (RefineFloors.NONE, RefineFloors.DEPTH_FIT)]
    (a0, m0, inc0, cov0, truth0, flag0), (a1, m1, inc1, cov1, truth1, flag1) = runs[0].refined[0], runs[1].refined[0]
    assert (a0, m0, flag0) == (a1, m1, flag1) and m0 == "rgbd"
    np.testing.assert_array_equal(inc0, inc1)
    floors = step_floors(m0, {"sigma_depth": 1e-3 if flag0 else 1.0})
    np.testing.assert_allclose(cov1 - cov0, np.diag(np.square(floors)), rtol=1e-9, atol=1e-15)
    assert min(floors[:2]) > 0.0


class _Recorder:
    """The real VOT, with the image modalities of each call recorded."""

    def __init__(self, model):
        self.model, self.calls = model, []

    @property
    def config(self):
        return self.model.config

    def predict(self, action, **frames):
        self.calls.append(tuple(m for m in ("rgb", "depth") if f"{m}_t" in frames))
        return self.model.predict(action, **frames)


def _drive(env, localizer, steps):
    """Reset `localizer` to a val episode and update it over `steps` forward steps."""
    from sims.world.types import Action

    ep = episode_list(Split.VAL, 1, seed=3)[0]
    obs = env.reset(ep)
    localizer.reset(ep.goal)
    for _ in range(steps):
        step = env.step(Action.FORWARD)
        localizer.update(step, obs)
        obs = step.obs


@pytest.mark.parametrize("depth_start,passes", [(True, True), (True, False), (False, True)])
def test_fused_starts_rgbd_alignments_from_the_depth_only_vot(env, checkpoint, depth_start, passes):
    """With `depth_start` (opt-in) the VOT that starts an RGB-D alignment sees depth alone;
    where the alignment fails its check the VOT runs again on both modalities, and that is what
    is fused (the step's VO prediction). Without it the VOT always sees both."""
    pytest.importorskip("cv2")
    from sims.localization.refined import StepRefiner, loop_params
    from sims.localization.vo import FusedLocalizer, VoFrontEnd
    from vo_model import load_checkpoint

    model, _ = load_checkpoint(checkpoint)
    rec = _Recorder(model)
    params = loop_params()
    if not passes:  # no pair has this many points: every alignment fails its check
        import dataclasses

        params = dataclasses.replace(params, min_points=10**7)
    refiner = StepRefiner(env.camera, params=params)
    loc = FusedLocalizer(front_end=VoFrontEnd(model=rec), refiner=refiner, depth_start=depth_start)
    _drive(env, loc, 4)
    assert refiner.attempts == 4 and refiner.accepted == (4 if passes else 0)
    if not depth_start:
        assert rec.calls == [("rgb", "depth")] * 4
    elif passes:
        assert rec.calls == [("depth",)] * 4
    else:
        assert rec.calls == [("depth",), ("rgb", "depth")] * 4
    # the prediction kept for the step is the last the VOT made
    mean, _ = loc.vo_prediction()
    assert np.all(np.isfinite(mean))


def test_fused_depth_start_must_be_a_bool():
    from sims.localization.vo import FusedLocalizer

    with pytest.raises(TypeError, match="depth_start must be a bool"):
        FusedLocalizer(checkpoint="no/such/checkpoint", depth_start="yes")
