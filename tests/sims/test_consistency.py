"""python -m sims.experiments.consistency: NEES against its band and 2-sigma coverage in the loop."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats

from sims.experiments.consistency import consistency, main, start_frame_errors


def _runs(scale: float, n: int = 40, steps: int = 30, seed: int = 0):
    rng = np.random.default_rng(seed)
    cov = np.diag([0.04, 0.01, 0.0025])
    chol = np.linalg.cholesky(cov)
    out = []
    for _ in range(n):
        err = scale * rng.standard_normal((steps + 1, 3)) @ chol.T
        err[0] = 0.0
        out.append((err, np.repeat(cov[None], steps + 1, axis=0)))
    return out


def test_errors_drawn_from_the_covariance_are_consistent():
    r = consistency(_runs(1.0))
    assert r["episodes"] == 40 and r["steps"] == 40 * 30
    assert r["nees_mean"] == pytest.approx(3.0, abs=0.15)
    assert r["band_inside"] >= 0.85 and r["band_above"] <= 0.1
    assert all(abs(c - 0.954) < 0.02 for c in r["two_sigma"])
    # Twice the error: NEES four times larger, the averaged NEES above its band everywhere.
    r2 = consistency(_runs(2.0))
    assert r2["nees_mean"] == pytest.approx(4 * r["nees_mean"], rel=1e-9)
    assert r2["band_above"] == 1.0 and r2["band_inside"] == 0.0
    assert all(c < 0.75 for c in r2["two_sigma"])


def test_hand_computed_two_episodes_of_different_length():
    cov = np.eye(3)
    a = (np.array([[0, 0, 0], [1.0, 0, 0], [0, 4.0, 0]]), np.repeat(cov[None], 3, axis=0))
    b = (np.array([[0, 0, 0], [0, 0, 1.0]]), np.repeat(cov[None], 2, axis=0))
    r = consistency([a, b])
    assert r["per_step"]["step"] == [1, 2] and r["per_step"]["episodes"] == [2, 1]
    assert r["per_step"]["nees_mean"] == [1.0, 16.0]  # (1 + 1) / 2, then 16 alone
    lo, hi = stats.chi2.ppf([0.025, 0.975], 6) / 2
    assert r["per_step"]["band"][0] == pytest.approx([lo, hi])
    # 1.0 inside (0.62, 7.22); 16 above chi2.ppf(0.975, 3) = 9.35
    assert r["band_inside"] == 0.5 and r["band_above"] == 0.5 and r["band_below"] == 0.0
    assert r["nees_mean"] == pytest.approx(18.0 / 3)
    assert r["two_sigma"] == [1.0, 2 / 3, 1.0]  # the 4-sigma y error is the one outside
    pa, pb = r["per_episode"]
    assert (pa["run"], pa["steps"], pa["nees_mean"], pa["nees_max"]) == (0, 2, 8.5, 16.0)
    assert pa["nees_share"] == pytest.approx(17 / 18) and pb["nees_share"] == pytest.approx(1 / 18)
    assert pa["two_sigma"] == [1.0, 0.5, 1.0] and pa["final_error"] == [0.0, 4.0, 0.0]
    assert (pb["run"], pb["steps"], pb["nees_mean"], pb["final_error"]) == (1, 1, 1.0, [0.0, 0.0, 1.0])


def test_start_frame_errors_rotate_into_the_start_frame():
    start = (1.0, 2.0, np.pi / 2)
    true = np.array([[1.0, 2.0, np.pi / 2], [1.0, 3.0, np.pi / 2]])  # one metre forward
    est = np.array([[1.0, 2.0, np.pi / 2], [0.9, 3.0, np.pi / 2 + 0.1]])  # 0.1 m to its left
    e = start_frame_errors(start, true, est)
    assert np.allclose(e, [[0, 0, 0], [0.0, 0.1, 0.1]])


def test_cli_writes_report_and_refuses_bad_arguments(tmp_path, capsys):
    out = tmp_path / "c"
    assert main(["--mode", "wheel_imu", "--episodes", "1", "--max-steps", "8", "--out", str(out)]) == 0
    rep = json.loads((out / "consistency.json").read_text())
    assert rep["localization"] == "wheel_imu" and rep["episodes"] == 1
    assert 1 <= rep["steps"] <= 8 and len(rep["two_sigma"]) == 3
    (ep,) = rep["per_episode"]
    assert ep["steps"] == rep["steps"] and ep["nees_share"] == pytest.approx(1.0)
    assert isinstance(ep["episode_id"], int) and isinstance(ep["success"], bool)
    assert (out / "nees.png").stat().st_size > 5_000
    printed = capsys.readouterr().out
    assert "NEES mean" in printed and f"episode {ep['episode_id']}: 100 % of the summed NEES" in printed
    for argv in (["--episodes", "0"], ["--mode", "oracle"]):
        with pytest.raises(SystemExit) as exc:
            main(argv + ["--out", str(out)])
        assert exc.value.code == 2
    for argv in (["--mode", "wheel_imu", "--refine-travel"], ["--no-refine", "--refine-travel"]):
        with pytest.raises(SystemExit) as exc:
            main(argv + ["--out", str(out)])
        assert exc.value.code == 2
        assert "--refine-travel needs --mode fused with the refinement" in capsys.readouterr().err


def test_tabulate_writes_the_readme_table(tmp_path, capsys):
    rep = {"localization": "fused+refine", "backend": "ekf", "episodes": 30, "steps": 2809,
           "success": 0.9, "nees_mean": 14.73, "nees_median": 6.12, "band_inside": 0.0,
           "band_above": 1.0, "band_below": 0.0, "two_sigma": [0.66, 0.69, 0.93]}
    (tmp_path / "c.json").write_text(json.dumps(rep))
    readme = tmp_path / "README.md"
    readme.write_text("x\n<!-- consistency:begin -->\nold\n<!-- consistency:end -->\ny\n")
    assert main(["--tabulate", str(tmp_path / "c.json"), "--readme", str(readme)]) == 0
    row = "| fused+refine | ekf | 30 | 2809 | 0.90 | 14.73 | 6.12 | 0 / 100 / 0 % | 0.66 / 0.69 / 0.93 |"
    assert row in readme.read_text() and "old" not in readme.read_text()
    assert row in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["--tabulate", str(tmp_path / "none.json")])


def test_drop_runs_the_localizer_without_that_modality(tmp_path, capsys):
    base = ["--mode", "fused", "--no-refine", "--episodes", "1", "--max-steps", "8", "--workers", "1"]
    assert main(base + ["--out", str(tmp_path / "all")]) == 0
    assert main(base + ["--drop", "depth", "--out", str(tmp_path / "rgb")]) == 0
    full = json.loads((tmp_path / "all" / "consistency.json").read_text())
    rgb = json.loads((tmp_path / "rgb" / "consistency.json").read_text())
    assert (full["localization"], full["drop"]) == ("fused", [])
    assert (rgb["localization"], rgb["drop"]) == ("fused - depth", ["depth"])
    # The same episode and noise, but the VOT sees RGB alone: the estimate, hence its error, moves.
    assert rgb["per_episode"][0]["final_error"] != full["per_episode"][0]["final_error"]
    capsys.readouterr()
    for argv, message in ((["--mode", "wheel_imu", "--drop", "rgb"], "--drop needs --mode fused"),
                          (["--drop", "rgb", "depth"], "fused is wheel_imu"),
                          (["--drop", "imu"], "invalid choice")):
        with pytest.raises(SystemExit) as exc:
            main(argv + ["--out", str(tmp_path / "x")])
        assert exc.value.code == 2
        assert message in capsys.readouterr().err
