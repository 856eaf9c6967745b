import csv
import json

import numpy as np

from vo_model import VODataset, imu_features, load_checkpoint, write_synthetic_collection
from vo_model.evaluate import main as eval_main
from vo_model.train import main as train_main

SET = ["--set", "frame_width=32", "frame_height=16", "dim=32", "depth=1", "heads=2",
       "stem_layers=2"]


def _rows(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_reader_resizes_and_features(tmp_path):
    write_synthetic_collection(tmp_path / "d", 10, width=64, height=32, shards=2)
    ds = VODataset.load(tmp_path / "d", 32, 16)
    assert len(ds) == 10 and ds.frame_size == (32, 16)
    b = ds.batch([0, 1])
    assert b["rgb_t"].shape == (2, 16, 32, 3) and b["depth_t"].dtype.is_floating_point
    f = imu_features(np.ones((1, 10)), np.zeros((1, 10, 2)), 0.1)
    assert np.allclose(f, [[1.0, 0, 0, 0, 0]])


def test_train_cli_runs_stops_and_resumes(tmp_path):
    data = write_synthetic_collection(tmp_path / "d", 48, width=32, height=16, scenes=4)
    out = tmp_path / "run"
    args = ["--data", str(data), "--out", str(out), "--batch-size", "8", "--quiet", *SET]
    assert train_main(args + ["--epochs", "1"]) == 0
    assert len(_rows(out / "log.csv")) == 1
    assert (out / "best.safetensors").is_file() and (out / "last.json").is_file()
    # resume into a second epoch, stopped by a tiny time budget after its first step
    assert train_main(args + ["--epochs", "2", "--resume", "--time-budget", "0.00001"]) == 0
    rows = _rows(out / "log.csv")
    assert rows[-1]["stopped"] == "1"
    state = json.loads((out / "last.json").read_text())["train_state"]
    assert state["epoch"] == 1 and state["step_in_epoch"] == 1
    assert train_main(args + ["--epochs", "2", "--resume"]) == 0
    state = json.loads((out / "last.json").read_text())["train_state"]
    assert state["epoch"] == 2 and state["step_in_epoch"] == 0
    model, _ = load_checkpoint(out / "best")
    assert model.config.dim == 32


def test_resume_is_exact(tmp_path):
    data = write_synthetic_collection(tmp_path / "d", 32, width=32, height=16, scenes=4)
    base = ["--data", str(data), "--batch-size", "8", "--quiet", "--epochs", "2", *SET]
    train_main(base + ["--out", str(tmp_path / "a")])
    train_main(base + ["--out", str(tmp_path / "b"), "--time-budget", "0.00001"])
    train_main(base + ["--out", str(tmp_path / "b"), "--resume"])
    ma, _ = load_checkpoint(tmp_path / "a" / "last")
    mb, _ = load_checkpoint(tmp_path / "b" / "last")
    sa, sb = ma.state_dict(), mb.state_dict()
    assert all(np.allclose(sa[k].numpy(), sb[k].numpy(), atol=1e-6) for k in sa)


def test_evaluate_cli(tmp_path, capsys):
    data = write_synthetic_collection(tmp_path / "d", 40, width=32, height=16, scenes=4)
    out = tmp_path / "run"
    train_main(["--data", str(data), "--out", str(out), "--batch-size", "8", "--quiet",
                "--epochs", "1", *SET])
    capsys.readouterr()
    js = tmp_path / "m.json"
    assert eval_main(["--checkpoint", str(out / "best"), "--data", str(data), "--json", str(js)]) == 0
    table = capsys.readouterr().out
    assert "| rgb+depth | FORWARD |" in table and "| depth | LEFT |" in table
    res = json.loads(js.read_text())
    fw = res["subsets"]["rgb"]["per_action"]["FORWARD"]
    assert len(fw["mae"]) == 3 and len(fw["prior_mae"]) == 3 and 0 <= fw["ell2"] <= 1
    assert eval_main(["--checkpoint", str(out / "best"), "--data", str(data),
                      "--modalities", "depth"]) == 0
    assert "| depth |" in capsys.readouterr().out


def test_init_starts_from_a_checkpoint_with_its_statistics(tmp_path):
    data = write_synthetic_collection(tmp_path / "d", 32, width=32, height=16, scenes=4)
    base = ["--data", str(data), "--batch-size", "8", "--quiet", "--epochs", "1"]
    assert train_main(base + ["--out", str(tmp_path / "a"), *SET]) == 0
    start, _ = load_checkpoint(tmp_path / "a" / "best")
    # A second collection with other labels: a new run would take its statistics from it.
    other = write_synthetic_collection(tmp_path / "e", 32, width=32, height=16, scenes=4, seed=5)
    args = ["--data", str(other), "--batch-size", "8", "--quiet", "--epochs", "1", "--threads", "1",
            "--out", str(tmp_path / "b"), "--init", str(tmp_path / "a" / "best"),
            "--set", "prealign_depth=true"]
    assert train_main(args) == 0
    model, side = load_checkpoint(tmp_path / "b" / "last")
    assert model.config.prealign_depth and model.config.dim == 32
    assert np.array_equal(model.target_mean.numpy(), start.target_mean.numpy())
    assert np.array_equal(model.norms["rgb"].mean.numpy(), start.norms["rgb"].mean.numpy())
    assert side["metadata"]["init"] == "best"
    # A second sitting (--resume, without --init) keeps the provenance of the first.
    assert train_main([*base, "--data", str(other), "--threads", "1", "--out", str(tmp_path / "b"),
                       "--epochs", "2", "--resume"]) == 0
    _, side = load_checkpoint(tmp_path / "b" / "last")
    assert side["metadata"]["train_state"]["epoch"] == 2
    assert side["metadata"]["init"] == "best"


def test_a_model_without_the_action_trains_on_pooled_statistics(tmp_path, capsys):
    data = write_synthetic_collection(tmp_path / "d", 32, width=32, height=16, scenes=4)
    out = tmp_path / "run"
    assert train_main(["--data", str(data), "--val-data", str(data), "--out", str(out),
                       "--batch-size", "8", "--quiet", "--epochs", "1", *SET, "action_input=false",
                       "prealign=false"]) == 0
    model, _ = load_checkpoint(out / "best")
    assert not model.config.action_input
    delta = VODataset.load(data, 32, 16).arrays["delta"].astype(np.float64)
    mean, std = model.target_mean.double().numpy(), model.target_std.double().numpy()
    for a in range(4):  # the same statistics for every action: those of all increments
        assert np.allclose(mean[a], delta.mean(0), atol=1e-6)
        assert np.allclose(std[a], np.maximum(delta.std(0), 1e-3), atol=1e-6)
    capsys.readouterr()
    js = tmp_path / "none.json"
    assert eval_main(["--checkpoint", str(out / "best"), "--data", str(data), "--modalities", "none",
                      "--json", str(js)]) == 0
    assert "| none | FORWARD |" in capsys.readouterr().out
    assert list(json.loads(js.read_text())["subsets"]) == ["none"]
