"""VO-driven localization in the loop: every mode and drop pattern runs without raising."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from sims.config import SimConfig  # noqa: E402
from sims.env import PointNavEnv  # noqa: E402
from sims.episodes import episode_list  # noqa: E402
from sims.localization import LocalizationMode  # noqa: E402
from sims.runner import parse_drop, run_episode  # noqa: E402
from sims.types import Split  # noqa: E402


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
def test_vo_modes_never_raise_under_any_drop(env, checkpoint, mode, drop, drop_at):
    ep = episode_list(Split.VAL, 1, seed=3)[0]
    r = run_episode(env, ep, mode, parse_drop(drop), max_steps=12, drop_at=drop_at, checkpoint=checkpoint)
    assert 1 <= r.metrics.num_steps <= 12
    assert np.all(np.isfinite(r.est_path))
    assert math.isfinite(r.goal_error)


def test_fused_uses_the_vo_increments(env, checkpoint):
    """With VO present the fused estimate differs from wheel + IMU alone; with vision dropped for
    the whole episode it is exactly wheel + IMU."""
    ep = episode_list(Split.VAL, 1, seed=3)[0]
    wheel_imu = run_episode(env, ep, LocalizationMode.WHEEL_IMU, max_steps=10)
    blind_vo = run_episode(env, ep, LocalizationMode.FUSED, parse_drop("rgb,depth"), max_steps=10,
                           checkpoint=checkpoint)
    with_vo = run_episode(env, ep, LocalizationMode.FUSED, max_steps=10, checkpoint=checkpoint)
    np.testing.assert_allclose(blind_vo.est_path, wheel_imu.est_path, atol=1e-12)
    assert np.abs(with_vo.est_path - wheel_imu.est_path).max() > 1e-6


def test_run_cli_with_vo_modes_and_a_mid_episode_drop(checkpoint, tmp_path):
    import json
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "sims"))
    import run as run_cli

    sys.path.pop(0)
    argv = ["--episodes", "1", "--max-steps", "8", "--localization", "vo", "fused", "--drop", "rgb",
            "--drop-at", "4", "--backend", "fixed_lag", "--checkpoint", str(checkpoint), "--out", str(tmp_path),
            "--no-plots"]
    assert run_cli.main(argv) == 0
    report = json.loads((tmp_path / "results.json").read_text())
    assert set(report["summary"]) == {"vo", "fused"}
    assert report["drop"] == ["rgb"] and report["drop_at"] == 4 and report["backend"] == "fixed_lag"


def test_run_cli_with_rgb_going_dark_and_the_default_modes(checkpoint, tmp_path):
    import json
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "sims"))
    import run as run_cli

    sys.path.pop(0)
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
    from sims.vo_localizer import FusedLocalizer

    # a checkpoint path that does not exist: the check must come first, with its own message
    with pytest.raises(ValueError, match="vo_inflation must be three positive variance factors"):
        FusedLocalizer(checkpoint="no/such/checkpoint", vo_inflation=inflation)

