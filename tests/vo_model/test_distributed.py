"""DistributedDataParallel training: a 2-process gloo run started by torchrun takes the same steps
as one process (same losses, same weights up to float reduction order), its checkpoint loads, and
a run stopped by the time budget resumes on both ranks to the same weights."""

from __future__ import annotations

import csv
import json
import os
import socket
import subprocess
import sys

import numpy as np
import pytest

from vo_model import load_checkpoint, write_synthetic_collection
from vo_model.distributed import DistContext, context_from_env, decision_of_rank0, mean_over_ranks, rank_part
from vo_model.train import main as train_main

TIMEOUT = 300
SET = ["--set", "frame_width=32", "frame_height=16", "dim=32", "depth=1", "heads=2", "stem_layers=2"]


def _log(path) -> list[dict]:
    with open(path) as f:
        return list(csv.DictReader(f))


# Two runs one after the other in the same torchrun job, each a fresh `vo_model.train` main that
# joins the process group and leaves it: this saves starting the launcher and importing torch once
# more. The second run meets at a store of its own (rank 0 serves it on a port the test picked),
# since the launcher's still holds the first run's rendezvous.
SEQUENCE = """import json, os, sys
from vo_model.train import main
first, then, port = json.loads(sys.argv[1])
if main(first) != 0:
    sys.exit(1)
os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), TORCHELASTIC_USE_AGENT_STORE="False")
sys.exit(main(then))
"""


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _torchrun(nproc: int, args: list[str], then: list[str] | None = None, workdir=None) -> subprocess.CompletedProcess:
    """`python -m vo_model.train ARGS` in `nproc` processes started by torchrun; with `then`, the
    same processes run `vo_model.train THEN` after it (a second run of the same job; its script is
    written to `workdir`)."""
    env = {k: v for k, v in os.environ.items() if k not in ("RANK", "WORLD_SIZE", "LOCAL_RANK")}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", f"--nproc-per-node={nproc}"]
    if then is None:
        cmd += ["-m", "vo_model.train", *args]
    else:
        script = workdir / "train_twice.py"
        script.write_text(SEQUENCE)
        cmd += [str(script), json.dumps([args, then, _free_port()])]
    return subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=TIMEOUT)


def test_rank_part_splits_a_global_batch_into_contiguous_equal_parts():
    batch = np.arange(12)
    parts = [rank_part(batch, DistContext(rank=r, world_size=3)) for r in range(3)]
    assert [p.tolist() for p in parts] == [[0, 1, 2, 3], [4, 5, 6, 7], [8, 9, 10, 11]]
    assert np.array_equal(rank_part(batch, DistContext()), batch)
    with pytest.raises(ValueError, match="does not split evenly over 5"):
        rank_part(batch, DistContext(rank=0, world_size=5))


def test_context_from_env(monkeypatch):
    for name in ("RANK", "WORLD_SIZE", "LOCAL_RANK"):
        monkeypatch.delenv(name, raising=False)
    assert context_from_env() == DistContext()
    monkeypatch.setenv("WORLD_SIZE", "4")
    monkeypatch.setenv("RANK", "3")
    monkeypatch.setenv("LOCAL_RANK", "1")
    ctx = context_from_env()
    assert (ctx.rank, ctx.world_size, ctx.local_rank, ctx.is_main, ctx.enabled) == (3, 4, 1, False, True)
    monkeypatch.setenv("RANK", "4")
    with pytest.raises(ValueError, match="RANK=4 and WORLD_SIZE=4"):
        context_from_env()


def test_single_process_collectives_are_identities():
    ctx = DistContext()
    assert mean_over_ranks({"loss": 2.5, "l2": 1.0}, ctx, "cpu") == {"loss": 2.5, "l2": 1.0}
    assert decision_of_rank0(True, ctx, "cpu") is True


def test_batch_size_must_split_over_the_processes(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("RANK", "0")
    with pytest.raises(SystemExit) as err:
        train_main(["--data", str(tmp_path), "--out", str(tmp_path / "o"), "--batch-size", "15"])
    assert err.value.code == 2 and "--batch-size 15 must be a multiple of the 2" in capsys.readouterr().err


def test_two_gloo_processes_train_like_one_and_save_a_loadable_checkpoint(tmp_path):
    data = write_synthetic_collection(tmp_path / "d", 96, width=32, height=16, scenes=4)
    # No inverse-consistency term: it is averaged over each rank's turn pairs, so only with it off
    # is the 2-process loss exactly the 1-process one (up to float reduction order).
    args = ["--data", str(data), "--batch-size", "16", "--epochs", "2", "--no-invariance", "--quiet", *SET]
    cut = [*args, "--out", str(tmp_path / "cut")]
    # The uninterrupted run, then (in the same two processes) one stopped by the time budget after
    # one step: rank 0's clock decides for both ranks.
    done = _torchrun(2, [*args, "--out", str(tmp_path / "ddp")], then=[*cut, "--time-budget", "0.00001"],
                    workdir=tmp_path)
    assert done.returncode == 0, done.stderr[-3000:]
    assert train_main([*args, "--out", str(tmp_path / "one")]) == 0

    ddp, one = _log(tmp_path / "ddp" / "log.csv"), _log(tmp_path / "one" / "log.csv")
    assert [r["step"] for r in ddp] == [r["step"] for r in one] == ["4", "8"]  # 80 train samples / 16
    for key in ("train_loss", "train_l2", "train_nll", "val_loss"):
        assert np.allclose([float(r[key]) for r in ddp], [float(r[key]) for r in one], rtol=1e-4), key
    assert float(ddp[1]["train_loss"]) != float(ddp[0]["train_loss"])  # it trained

    model, sidecar = load_checkpoint(tmp_path / "ddp" / "best")
    assert model.config.dim == 32 and model.config.frame_width == 32
    assert sidecar["metadata"]["distributed"] == {"world_size": 2, "backend": "gloo"}
    last = json.loads((tmp_path / "ddp" / "last.json").read_text())
    assert last["train_state"]["epoch"] == 2 and last["train_state"]["global_step"] == 8
    reference, _ = load_checkpoint(tmp_path / "one" / "last")
    trained, _ = load_checkpoint(tmp_path / "ddp" / "last")
    a, b = reference.state_dict(), trained.state_dict()
    assert max(float((a[k] - b[k]).abs().max()) for k in a) < 1e-4

    # The run stopped by the time budget, then resumed by two fresh processes from rank 0's
    # checkpoint: the same weights as the uninterrupted run.
    state = json.loads((tmp_path / "cut" / "last.json").read_text())["train_state"]
    assert (state["epoch"], state["step_in_epoch"]) == (0, 1)
    done = _torchrun(2, [*cut, "--resume"])
    assert done.returncode == 0, done.stderr[-3000:]
    resumed, _ = load_checkpoint(tmp_path / "cut" / "last")
    c = resumed.state_dict()
    assert max(float((b[k] - c[k]).abs().max()) for k in b) < 1e-6
