"""sims/run.py end to end, and the runner's pieces."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sims.experiments.runner import Modality, drop_inputs, parse_drop
from sims.nav.geodesic import GeodesicField
from sims.world.types import ImuSamples, Observation, OccupancyGrid, StepResult, WheelReading, Action

from sims.experiments import run as run_cli

ROOT = Path(__file__).resolve().parents[2]


def test_two_short_episodes_end_to_end_and_workers_agree(tmp_path):
    common = ["--episodes", "2", "--max-steps", "25", "--localization", "oracle", "wheel_imu"]
    assert run_cli.main(common + ["--out", str(tmp_path / "w1")]) == 0
    assert run_cli.main(common + ["--workers", "2", "--out", str(tmp_path / "w2"), "--no-plots"]) == 0
    r1 = json.loads((tmp_path / "w1" / "results.json").read_text())
    r2 = json.loads((tmp_path / "w2" / "results.json").read_text())
    assert r1["episodes_detail"] == r2["episodes_detail"]
    assert set(r1["summary"]) == {"oracle", "wheel_imu"}
    for row in r1["episodes_detail"]:
        assert 1 <= row["num_steps"] <= 25
        # Habitat's definitions, from the logged path length p and geodesic l:
        # SPL = S * l / max(p, l); SoftSPL = max(0, 1 - d_T / d_0) * l / max(p, l)
        ratio = row["shortest_path_length"] / max(row["path_length"], row["shortest_path_length"])
        assert row["spl"] == pytest.approx(row["success"] * ratio, abs=1e-12)
        progress = max(0.0, 1.0 - row["distance_to_goal"] / row["shortest_path_length"])
        assert row["soft_spl"] == pytest.approx(progress * ratio, abs=0.02)  # d_0 on the grid vs l
        assert row["success"] in (0.0, 1.0)
        if row["distance_to_goal"] >= 0.36:
            assert row["success"] == 0.0
        assert math.isfinite(row["distance_to_goal"])
    oracle = [r for r in r1["episodes_detail"] if r["mode"] == "oracle"]
    assert all(r["ate"] < 1e-9 and r["goal_error"] < 1e-9 for r in oracle)
    pngs = sorted((tmp_path / "w1").glob("*/episode_*.png"))
    assert len(pngs) == 4 and all(p.stat().st_size > 10_000 for p in pngs)


def test_accel_fuses_the_accelerometer_in_wheel_imu_only(tmp_path):
    common = ["--episodes", "1", "--max-steps", "10", "--localization", "oracle", "wheel_imu",
              "--no-plots"]
    assert run_cli.main(common + ["--no-accel", "--out", str(tmp_path / "plain")]) == 0
    assert run_cli.main(common + ["--accel", "--out", str(tmp_path / "accel")]) == 0
    assert run_cli.main(common + ["--out", str(tmp_path / "default")]) == 0
    plain = {r["mode"]: r for r in json.loads((tmp_path / "plain" / "results.json").read_text())["episodes_detail"]}
    accel = {r["mode"]: r for r in json.loads((tmp_path / "accel" / "results.json").read_text())["episodes_detail"]}
    default = {r["mode"]: r for r in json.loads((tmp_path / "default" / "results.json").read_text())["episodes_detail"]}
    assert default["wheel_imu"]["ate"] == accel["wheel_imu"]["ate"]  # on by default for wheel_imu
    assert accel["oracle"] == plain["oracle"]  # the oracle has no estimator to feed
    assert "accel" not in plain["wheel_imu"]["health"]
    steps = accel["wheel_imu"]["num_steps"]
    assert accel["wheel_imu"]["health"]["accel"]["accepted"] >= steps - 1
    assert accel["wheel_imu"]["ate"] != plain["wheel_imu"]["ate"]


def test_refine_floors_reach_the_fused_localizer(tmp_path):
    """--refine-floors depth_fit widens the refined steps' covariance, so the fused estimate (and
    its error) changes; the oracle, with no estimator, is untouched. Without the accelerometer the
    default is none (the run without the flag)."""
    pytest.importorskip("cv2")
    common = ["--episodes", "1", "--max-steps", "6", "--localization", "oracle", "fused", "--no-plots", "--no-accel"]
    assert run_cli.main(common + ["--out", str(tmp_path / "none")]) == 0
    assert run_cli.main(common + ["--refine-floors", "depth_fit", "--out", str(tmp_path / "fit")]) == 0
    none, fit = ({r["mode"]: r for r in json.loads((tmp_path / d / "results.json").read_text())["episodes_detail"]}
                 for d in ("none", "fit"))
    assert none["oracle"] == fit["oracle"]
    assert fit["fused"]["health"]["refine"]["accepted"] >= 1
    assert fit["fused"]["ate"] != none["fused"]["ate"]
    # The default (auto) is none, with the accelerometer too (its scale-factor state keeps the
    # refined steps' own covariance honest in the loop).
    accel = ["--episodes", "1", "--max-steps", "6", "--localization", "fused", "--no-plots", "--accel"]
    for name, extra in (("auto", []), ("explicit", ["--refine-floors", "depth_fit"]), ("off", ["--refine-floors", "none"])):
        assert run_cli.main(accel + extra + ["--out", str(tmp_path / name)]) == 0
    ate = {d: json.loads((tmp_path / d / "results.json").read_text())["episodes_detail"][0]["ate"]
           for d in ("auto", "explicit", "off")}
    assert ate["auto"] == ate["off"] != ate["explicit"]


def test_refine_rgb_only_aligns_when_depth_is_dropped(tmp_path):
    """Depth dropped, fused aligns nothing by default (the RGB-only VOT is fused as it is) and
    every RGB-only pair with --refine-rgb-only."""
    pytest.importorskip("cv2")
    common = ["--episodes", "1", "--max-steps", "6", "--localization", "fused", "--no-plots", "--drop", "depth"]
    assert run_cli.main(common + ["--out", str(tmp_path / "default")]) == 0
    assert run_cli.main(common + ["--refine-rgb-only", "--out", str(tmp_path / "rgb")]) == 0
    default, rgb = (json.loads((tmp_path / d / "results.json").read_text())["episodes_detail"][0]
                    for d in ("default", "rgb"))
    # the wheels' travel is on by default, and with nothing aligned no alignment got one
    assert default["health"]["refine"] == {"accepted": 0, "rejected": 0, "late": 0,
                                           "travel": {"given": 0, "overruled": 0, "switched": 0, "refused": 0}}
    counts = rgb["health"]["refine"]
    assert 5 <= counts["accepted"] + counts["rejected"] <= rgb["num_steps"]


def test_refine_depth_start_starts_the_alignment_elsewhere(tmp_path):
    """--refine-depth-start: every RGB-D pair is still aligned, from another start (the VOT on
    depth alone), so the estimate moves."""
    pytest.importorskip("cv2")
    common = ["--episodes", "1", "--max-steps", "6", "--localization", "fused", "--no-plots"]
    assert run_cli.main(common + ["--out", str(tmp_path / "default")]) == 0
    assert run_cli.main(common + ["--refine-depth-start", "--out", str(tmp_path / "dstart")]) == 0
    default, dstart = (json.loads((tmp_path / d / "results.json").read_text())["episodes_detail"][0]
                       for d in ("default", "dstart"))
    for ep in (default, dstart):
        counts = ep["health"]["refine"]
        assert counts["accepted"] + counts["rejected"] == ep["num_steps"]
    assert default["ate"] != dstart["ate"]


def test_the_refinement_runs_in_the_background_unless_inline(tmp_path):
    """By default each step's alignment is fused one step late, so the estimate the policy acts on
    (the trajectory ATE is taken over) differs from --refine-inline's; every step is aligned
    either way, and the last one is flushed into the final goal estimate."""
    pytest.importorskip("cv2")
    common = ["--episodes", "1", "--max-steps", "8", "--localization", "fused", "--no-plots"]
    assert run_cli.main(common + ["--out", str(tmp_path / "default")]) == 0
    assert run_cli.main(common + ["--refine-inline", "--out", str(tmp_path / "inline")]) == 0
    default, inline = (json.loads((tmp_path / d / "results.json").read_text())["episodes_detail"][0]
                       for d in ("default", "inline"))
    for ep in (default, inline):
        counts = ep["health"]["refine"]
        assert counts["accepted"] + counts["rejected"] == ep["num_steps"] == 8
        assert ep["health"]["vo"]["accepted"] + ep["health"]["vo"]["rejected"] == 8
    assert default["ate"] != inline["ate"]
    assert default["goal_error"] < 0.1 and inline["goal_error"] < 0.1


def test_compass_fuses_headings_without_depth_by_default(tmp_path):
    """Depth dropped, the compass's headings reach the estimator (its health counts them) unless
    --compass off; with depth there, only --compass always reads it."""
    pytest.importorskip("cv2")
    common = ["--episodes", "1", "--max-steps", "8", "--localization", "fused", "--no-plots"]
    counts = {}
    for name, extra in [("default", ["--drop", "depth"]), ("off", ["--drop", "depth", "--compass", "off"]),
                        ("rgbd", []), ("always", ["--compass", "always"])]:
        assert run_cli.main(common + extra + ["--out", str(tmp_path / name)]) == 0
        ep = json.loads((tmp_path / name / "results.json").read_text())["episodes_detail"][0]
        counts[name] = ep["health"].get("compass", {"accepted": 0})["accepted"]
    assert counts["default"] >= 1 and counts["always"] >= 1
    assert counts["off"] == 0 and counts["rgbd"] == 0


@pytest.mark.parametrize("args", [["--episodes", "0"], ["--localization", "gps"], ["--drop", "lidar"],
                                  ["--workers", "0"], ["--split", "dev"], ["--max-steps", "900"],
                                  ["--refine-floors", "depth_fit", "--localization", "oracle"],
                                  ["--refine-floors", "depth_fit", "--no-refine"], ["--refine-floors", "some"],
                                  ["--refine-rgb-only", "--no-refine"], ["--refine-rgb-only", "--localization", "vo"],
                                  ["--refine-depth-start", "--no-refine"], ["--compass", "always", "--localization", "vo"],
                                  ["--refine-inline", "--no-refine"], ["--refine-inline", "--localization", "vo"],
                                  ["--refine-travel", "--no-refine"], ["--refine-travel", "--localization", "vo"],
                                  ["--refine-travel", "--no-refine-travel"],
                                  ["--compass", "sometimes"]])
def test_bad_arguments_exit_2(args, tmp_path, capsys, monkeypatch):
    """In this process (the script's entry point is run once below): each argument set is an
    argparse error, exit status 2, before any episode runs."""
    def accepted(*a, **k):
        raise AssertionError(f"{args} were accepted: episodes started")

    monkeypatch.setattr(run_cli, "run_tasks", accepted)
    with pytest.raises(SystemExit) as err:
        run_cli.main([*args, "--out", str(tmp_path)])
    assert err.value.code == 2
    assert "error" in capsys.readouterr().err


def test_refine_travel_reaches_the_fused_episodes_only(tmp_path, monkeypatch):
    """The wheels' travel is on by default for the fused episodes that refine (not for the others);
    --refine-travel says so explicitly, --no-refine-travel and --no-refine turn it off."""
    seen = {}

    def capture(tasks, *a, **k):
        seen[len(seen)] = [(t.localizer.mode.value, t.localizer.refine_travel) for t in tasks]
        raise SystemExit(0)

    monkeypatch.setattr(run_cli, "run_tasks", capture)
    for extra in ([], ["--refine-travel"], ["--no-refine-travel"], ["--no-refine"]):
        with pytest.raises(SystemExit):
            run_cli.main(["--episodes", "1", "--localization", "oracle", "fused", *extra, "--out", str(tmp_path)])
    assert seen[0] == [("oracle", False), ("fused", True)]
    assert seen[1] == [("oracle", False), ("fused", True)]
    assert seen[2] == [("oracle", False), ("fused", False)]
    assert seen[3] == [("oracle", False), ("fused", False)]


def test_bad_arguments_exit_2_from_the_script(tmp_path):
    """`python sims/run.py` itself turns an argument error into exit status 2 and a message."""
    proc = subprocess.run([sys.executable, str(ROOT / "sims" / "run.py"), "--episodes", "0", "--out", str(tmp_path)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    assert "error" in proc.stderr and "--episodes must be >= 1" in proc.stderr


def test_help_explains_the_options():
    proc = subprocess.run([sys.executable, str(ROOT / "sims" / "run.py"), "--help"], capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0
    for flag in ["--episodes", "--split", "--seed", "--localization", "--drop", "--workers", "--out"]:
        assert flag in proc.stdout


def test_parse_drop():
    assert parse_drop("rgb,depth") == {Modality.RGB, Modality.DEPTH}
    assert parse_drop("") == frozenset()
    with pytest.raises(ValueError, match="lidar"):
        parse_drop("rgb,lidar")


def test_drop_inputs_removes_only_what_is_dropped():
    obs = Observation(t=1.0, rgb=np.zeros((4, 6, 3), np.uint8), depth=np.ones((4, 6), np.float32))
    step = StepResult(obs=obs, t0=0.0, t1=1.0, action=Action.FORWARD, collided=False, true_delta=np.zeros(3),
                      imu=ImuSamples(t=np.arange(3.0), gyro_z=np.zeros(3), accel_xy=np.zeros((3, 2))),
                      wheel=WheelReading(0.0, 1.0, 0.25, 0.0))
    d = drop_inputs(step, parse_drop("rgb,wheel"))
    assert d.obs.rgb.size == 0 and d.obs.depth.shape == (4, 6)
    assert math.isnan(d.wheel.distance) and len(d.imu.t) == 3
    assert step.obs.rgb.shape == (4, 6, 3)  # the original is untouched


def test_geodesic_field_is_finite_inside_obstacles():
    occ = np.zeros((40, 40), bool)
    occ[:, 20] = True
    occ[35:, 20] = False  # a gap at the top
    grid = OccupancyGrid(occ, 0.1, (0.0, 0.0))
    f = GeodesicField(grid, (3.5, 1.0))
    inside = f((2.05, 1.0))  # in the wall
    assert math.isfinite(inside)
    assert f((1.0, 1.0)) > 2.5  # must go around through the gap at y >= 3.5
    path = f.shortest_path((1.0, 1.0))
    assert np.hypot(*(path[-1] - np.array([3.5, 1.0]))) < 0.15


def test_oracle_reaches_the_goal_in_real_scenes():
    """The map-and-plan policy with the true pose succeeds on three seeded val episodes."""
    from sims.world.config import SimConfig
    from sims.world.env import PointNavEnv
    from sims.nav.episodes import episode_list
    from sims.localization import LocalizationMode
    from sims.experiments.runner import run_episode
    from sims.world.types import Split

    with PointNavEnv(SimConfig()) as env:
        for ep in episode_list(Split.VAL, 3, seed=1):
            r = run_episode(env, ep, LocalizationMode.ORACLE)
            assert r.metrics.success == 1.0, f"episode {ep.episode_id} in scene {ep.scene_seed}"
            assert r.metrics.distance_to_goal < 0.36
            assert 0.3 < r.metrics.spl <= 1.0


def test_accel_is_on_by_default_for_fused(tmp_path):
    """fused fuses the accelerometer by default, with and without the refinement (its scale-factor
    state keeps the pitch leak out: plain fused 0.66 -> 0.78 on the val episodes); --no-accel
    leaves gyro and wheels only."""
    common = ["--episodes", "1", "--max-steps", "5", "--localization", "fused", "--no-plots"]
    for extra, expected in [(["--no-refine"], True), (["--no-refine", "--no-accel"], False), ([], True)]:
        out = tmp_path / ("run" + "".join(extra))
        assert run_cli.main(common + extra + ["--out", str(out)]) == 0
        [row] = json.loads((out / "results.json").read_text())["episodes_detail"]
        assert ("accel" in row["health"]) is expected, extra
