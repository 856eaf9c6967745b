import json

import pytest
import torch

from tests.vo_model.helpers import fake_batch, micro_config
from vo_model import VOT, RunningNorm, load_checkpoint, load_training_state, save_checkpoint


def _model():
    torch.manual_seed(3)
    m = VOT(micro_config())
    m.update_normalization(fake_batch(8))
    m.set_target_stats(torch.rand(4, 3), torch.rand(4, 3) + 0.01)
    torch.nn.init.normal_(m.head[-1].weight, std=0.3)
    return m.eval()


def test_round_trip_is_bit_exact(tmp_path):
    m = _model()
    save_checkpoint(tmp_path / "ck", m, metadata={"note": "x"})
    m2, side = load_checkpoint(tmp_path / "ck.safetensors")
    s1, s2 = m.state_dict(), m2.state_dict()
    assert s1.keys() == s2.keys() and all(torch.equal(s1[k], s2[k]) for k in s1)
    b = fake_batch()
    assert torch.equal(m(b).mean, m2(b).mean) and torch.equal(m(b).cov, m2(b).cov)
    assert side["metadata"]["note"] == "x"
    assert side["config"] == m.config.to_dict()
    assert side["normalization"]["rgb"]["count"] == float(m.norms["rgb"].count)
    assert len(side["target_stats"]["std"]) == 4


def test_mismatched_or_foreign_files_fail_clearly(tmp_path):
    m = _model()
    save_checkpoint(tmp_path / "a", m)
    save_checkpoint(tmp_path / "b", VOT(micro_config(dim=64)))
    # sidecar of a with tensors of b
    (tmp_path / "a.safetensors").write_bytes((tmp_path / "b.safetensors").read_bytes())
    with pytest.raises(ValueError, match="does not match its sidecar"):
        load_checkpoint(tmp_path / "a")
    # a config that does not fit the tensors (hash made consistent)
    side = json.loads((tmp_path / "b.json").read_text())
    side["config"]["dim"] = 32
    (tmp_path / "c.json").write_text(json.dumps(side))
    (tmp_path / "c.safetensors").write_bytes((tmp_path / "b.safetensors").read_bytes())
    with pytest.raises(ValueError, match="c.safetensors.*does not fit its config"):
        load_checkpoint(tmp_path / "c")
    (tmp_path / "d.json").write_text(json.dumps({"format": "something-else"}))
    (tmp_path / "d.safetensors").write_bytes(b"not tensors")
    with pytest.raises(ValueError, match="not a vo_model.vot checkpoint"):
        load_checkpoint(tmp_path / "d")
    with pytest.raises(ValueError, match="missing file"):
        load_checkpoint(tmp_path / "nothing")


def test_training_state_round_trip(tmp_path):
    m = _model().train()
    opt = torch.optim.AdamW(m.parameters(), lr=1e-3)
    m(fake_batch()).mean.sum().backward()
    opt.step()
    save_checkpoint(tmp_path / "t", m, optimizer=opt, train_state={"epoch": 2, "step": 5})
    m2 = VOT(micro_config())
    opt2 = torch.optim.AdamW(m2.parameters(), lr=1e-3)
    st = load_training_state(tmp_path / "t", m2, opt2)
    assert st == {"epoch": 2, "step": 5}
    a, b = opt.state_dict(), opt2.state_dict()
    assert all(torch.equal(a["state"][i]["exp_avg"], b["state"][i]["exp_avg"]) for i in a["state"])
    with pytest.raises(ValueError, match="differs"):
        load_training_state(tmp_path / "t", VOT(micro_config(dim=64)))


def test_running_norm_is_exact_over_batches():
    x = torch.randn(100, 3, 4, 5) * 3 + 1
    n1, n2 = RunningNorm(3, dim=-3), RunningNorm(3, dim=-3)
    n1.update(x)
    for chunk in x.split(7):
        n2.update(chunk)
    assert torch.allclose(n1.mean, n2.mean) and torch.allclose(n1.var, n2.var)
    ref = x.transpose(0, 1).reshape(3, -1)
    assert torch.allclose(n1.var.float(), ref.var(1), rtol=1e-4)
    y = n1(x)
    assert torch.allclose(y.mean((0, 2, 3)), torch.zeros(3), atol=1e-4)
