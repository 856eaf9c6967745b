"""python -m sims.experiments: a valid table on 2 episodes, resume, refusal of mixed settings."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("torch")

from sims import experiments  # noqa: E402
from sims.experiments.provenance import code_fingerprint  # noqa: E402
from sims.experiments.table import README_BEGIN, README_END, RunOrder, default_rows, run_order  # noqa: E402

ROWS = ["oracle", "fused (inv) - depth", "vo (noinv) - rgb"]


def test_default_rows_cover_the_table():
    names = [r.name for r in default_rows()]
    assert names[:3] == ["oracle", "blind", "wheel_imu"]
    assert len(names) == 42 and len(set(names)) == 42
    assert "vo (noinv) - depth" in names and "fused (inv)" in names and "fused+refine (noinv) - rgb" in names
    # The paper's claims: the action token alone, then vo and fused per ablation model.
    assert names[21:28] == ["vo (inv) - depth+rgb", "vo (noact)", "fused (noact)", "vo (depth)",
                            "fused (depth)", "vo (rgb)", "fused (rgb)"]
    # Depth dropped, the refinement rows without the accelerometer align the RGB-only pairs.
    assert "fused+refine+rgbalign (inv) - depth" in names and "fused+refine (inv) - depth" not in names
    # The accelerometer: wheel_imu (= fused with all vision gone), fused and fused+refine, the
    # latter with RGB or depth dropped too, and with depth dropped aligning RGB alone.
    assert names[28:34] == ["wheel_imu+accel", "fused+accel (inv)", "fused+refine+accel (inv)",
                            "fused+refine+accel (inv) - rgb", "fused+refine+accel (inv) - depth",
                            "fused+refine+rgbalign+accel (inv) - depth"]
    # The refinement with the depth-fit floors (RefineFloors.DEPTH_FIT), without and with the accelerometer.
    assert names[34:36] == ["fused+refine+depthfit (inv)", "fused+refine+accel+depthfit (inv)"]
    # The default system with the Manhattan-world compass, with nothing or depth dropped.
    assert names[36:38] == ["fused+refine+accel+compass (inv)", "fused+refine+accel+compass (inv) - depth"]
    # The refinement in the background, with nothing or RGB dropped (depth dropped it aligns nothing).
    assert names[38:40] == ["fused+refine+accel+bg (inv)", "fused+refine+accel+bg (inv) - rgb"]
    # The same with the wheels' travel for the alignment of each FORWARD step.
    assert names[40:] == ["fused+refine+accel+bg+travel (inv)", "fused+refine+accel+bg+travel (inv) - rgb"]
    assert [r.background for r in default_rows()].count(True) == 4
    assert [r.travel for r in default_rows()].count(True) == 2
    assert [r.floors.value for r in default_rows()].count("depth_fit") == 2
    assert [r.accel for r in default_rows()].count(True) == 13
    assert [r.compass for r in default_rows()].count(True) == 2
    assert [r.rgb_only for r in default_rows()].count(True) == 3
    assert [r.name for r in default_rows(("inv",))][-15] == "vo (inv) - depth+rgb"
    assert [r.name for r in default_rows(("noinv", "rgb"))][-3:] == ["vo (rgb)", "fused (rgb)",
                                                                     "wheel_imu+accel"]
    assert [r.refine for r in default_rows(("inv",)) if r.name.startswith("fused") and not r.accel] == [False] * 3 + [True] * 4


def test_experiment_writes_table_resumes_and_refuses_mixed_settings(tmp_path, capsys):
    readme = tmp_path / "README.md"
    readme.write_text(f"# title\n\nbefore\n{README_BEGIN}\nold table\n{README_END}\nafter\n")
    out = tmp_path / "exp"
    argv = ["--episodes", "2", "--max-steps", "12", "--rows", *ROWS, "--out", str(out), "--readme", str(readme)]
    assert experiments.main(argv) == 0
    report = json.loads((out / "table.json").read_text())
    assert [r["row"] for r in report["rows"]] == ROWS
    assert report["episodes_run_this_run"] == 2 * len(ROWS)
    for row in report["rows"]:
        assert row["episodes"] == 2 and row["complete"]
        assert 0.0 <= row["success"] <= 1.0 and 0.0 <= row["spl"] <= row["success"] + 1e-12
        assert 0.0 <= row["soft_spl"] <= 1.0 and row["distance_to_goal"] >= 0.0
    oracle = report["rows"][0]
    assert oracle["ate"] < 1e-9 and oracle["goal_error"] < 1e-9  # the oracle knows its pose
    table = (out / "table.md").read_text()
    for name in ROWS:
        assert f"| {name} | 2 |" in table
    text = readme.read_text()
    assert "old table" not in text and table in text
    assert text.startswith("# title\n\nbefore\n") and text.endswith(f"{README_END}\nafter\n")

    # Started again with the same settings: nothing runs again, same table.
    lines = (out / "episodes.jsonl").read_text().splitlines()
    assert len(lines) == 1 + 2 * len(ROWS)
    assert experiments.main(argv) == 0
    assert (out / "episodes.jsonl").read_text().splitlines() == lines
    assert (out / "table.md").read_text() == table
    assert json.loads((out / "table.json").read_text())["episodes_run_this_run"] == 0

    # An interruption mid-line loses only that line: the episode runs again, the table is the same.
    (out / "episodes.jsonl").write_text("\n".join(lines[:-1]) + "\n" + lines[-1][:20])
    assert experiments.main(argv) == 0
    assert (out / "table.md").read_text() == table
    assert json.loads((out / "table.json").read_text())["episodes_run_this_run"] == 1

    # --no-run writes the table from what is there: a row without episodes is marked incomplete.
    assert experiments.main(argv[:-4] + ["vo (inv)", "--out", str(out), "--no-run"]) == 0
    assert (out / "episodes.jsonl").read_text().splitlines() == lines
    assert "| vo (inv) (incomplete) | 0 |" in (out / "table.md").read_text()

    # Other settings in the same folder are refused, not mixed in.
    with pytest.raises(SystemExit) as exc:
        experiments.main(["--episodes", "2", "--max-steps", "30", "--rows", "oracle", "--out", str(out)])
    assert exc.value.code == 2
    assert "other settings" in capsys.readouterr().err


def test_run_order_is_episode_major_or_row_major():
    pairs = [("b", 0), ("b", 1), ("a", 0), ("a", 1), ("b", 2)]
    assert run_order(pairs, RunOrder.EPISODES) == [("b", 0), ("a", 0), ("b", 1), ("a", 1), ("b", 2)]
    assert run_order(pairs, RunOrder.ROWS) == [("b", 0), ("b", 1), ("b", 2), ("a", 0), ("a", 1)]
    assert run_order([], RunOrder.ROWS) == []


def test_a_row_major_run_logs_each_row_before_the_next_and_gives_the_same_table(tmp_path):
    rows = ["oracle", "blind"]
    common = ["--episodes", "2", "--max-steps", "5", "--rows", *rows]
    assert experiments.main(common + ["--out", str(tmp_path / "ep")]) == 0
    assert experiments.main(common + ["--order", "rows", "--out", str(tmp_path / "rw")]) == 0
    logged = [json.loads(x)["row"] for x in (tmp_path / "rw" / "episodes.jsonl").read_text().splitlines()[1:]]
    assert logged == ["oracle", "oracle", "blind", "blind"]
    episode_major = [json.loads(x)["row"] for x in (tmp_path / "ep" / "episodes.jsonl").read_text().splitlines()[1:]]
    assert episode_major == ["oracle", "blind", "oracle", "blind"]
    assert (tmp_path / "rw" / "table.md").read_text() == (tmp_path / "ep" / "table.md").read_text()


def test_a_resumed_run_says_when_other_code_produced_its_episodes(tmp_path, capsys):
    out = tmp_path / "exp"
    argv = ["--episodes", "1", "--max-steps", "5", "--rows", "oracle", "--out", str(out)]
    assert experiments.main(argv) == 0
    lines = (out / "episodes.jsonl").read_text().splitlines()
    rec = json.loads(lines[1])
    assert rec["provenance"] == {"code": code_fingerprint(), "checkpoint": ""}
    rec["provenance"]["code"] = "0" * 16  # as if an earlier version of the code had run it
    (out / "episodes.jsonl").write_text(lines[0] + "\n" + json.dumps(rec) + "\n")
    with pytest.raises(SystemExit) as exc:
        experiments.main(argv)
    assert exc.value.code == 2 and "--rerun-stale" in capsys.readouterr().err
    assert experiments.main(argv + ["--keep-stale"]) == 0  # kept, and the table says so
    assert json.loads((out / "table.json").read_text())["stale"] == {"oracle": 1}
    assert experiments.main(argv + ["--rerun-stale"]) == 0
    assert json.loads((out / "table.json").read_text())["stale"] == {}  # run again, so current
    rerun = [json.loads(x) for x in (out / "episodes.jsonl").read_text().splitlines()[1:]]
    assert rerun[-1]["provenance"]["code"] == code_fingerprint()
    assert experiments.main(argv) == 0  # the log's last word per episode is current now
    assert json.loads((out / "table.json").read_text())["stale"] == {}


def test_experiment_rejects_bad_arguments(tmp_path, capsys):
    for argv, message in ((["--rows", "nonsense"], "--rows"), (["--episodes", "0"], "--episodes"),
                          (["--noinv-checkpoint", str(tmp_path / "nothing")], "--noinv-checkpoint"),
                          (["--model", "depth=" + str(tmp_path / "nothing")], "--model depth"),
                          (["--model", "bogus=x"], "--model"), (["--model", "inv=none"], "--checkpoint"),
                          (["--readme", str(tmp_path / "missing.md")], "--readme")):
        with pytest.raises(SystemExit) as exc:
            experiments.main(argv + ["--out", str(tmp_path / "o")])
        assert exc.value.code == 2
        assert message in capsys.readouterr().err
