import math

import numpy as np
import torch

from fusion import se2
from tests.vo_model.helpers import fake_batch, micro_config
from vo_model import (VOT, LossWeights, gaussian_nll, invariance_loss, mirror, se2_torch,
                      swap_pairs)
from vo_model.train import compute_loss


def test_se2_torch_matches_fusion():
    rng = np.random.default_rng(1)
    for _ in range(20):
        a = rng.normal(size=3) * [1, 1, 2]
        b = rng.normal(size=3) * [1, 1, 2]
        ta, tb = torch.tensor(a), torch.tensor(b)
        assert np.allclose(se2_torch.compose(ta, tb).numpy(), se2.compose(a, b))
        assert np.allclose(se2_torch.inverse(ta).numpy(), se2.inverse(a))
        assert np.allclose(se2_torch.between(ta, tb).numpy(), se2.between(a, b))


def test_invariance_loss_zero_for_consistent_prediction():
    p1 = torch.tensor([[0.01, -0.02, 0.52], [0.003, 0.01, -0.49], [0.2, 0.1, 3.1]])
    p2 = se2_torch.inverse(p1)
    l_rot, l_pos = invariance_loss(p1, p2)
    assert float(l_rot) < 1e-12 and float(l_pos) < 1e-12
    l_rot, l_pos = invariance_loss(p1, p2 + torch.tensor([0.01, 0.0, 0.02]))
    assert float(l_rot) > 1e-5 and float(l_pos) > 1e-5


def test_swapped_pair_labels_are_the_inverse():
    b = fake_batch(6)
    b["delta"] = torch.tensor([[0.25, 0.01, 0.02], [0.01, -0.02, 0.51], [0.0, 0.01, -0.55]] * 2)
    idx = torch.tensor([1, 2, 4, 5])
    s = swap_pairs(b, idx)
    for j, i in enumerate(idx.tolist()):
        assert np.allclose(s["delta"][j].numpy(), se2.inverse(b["delta"][i].numpy()), atol=1e-6)
    assert torch.equal(s["rgb_t"], b["rgb_t1"][idx]) and torch.equal(s["depth_t1"], b["depth_t"][idx])
    assert s["action"].tolist() == [{2: 3, 3: 2}[int(a)] for a in b["action"][idx]]
    assert torch.equal(s["wheel"], -b["wheel"][idx])
    assert torch.equal(b["action"], fake_batch(6)["action"])  # input untouched


def test_mirror_labels_and_images():
    b = fake_batch(4)
    mask = torch.tensor([True, False, True, False])
    m = mirror(b, mask, "image_centre")  # the plain array flip (the principal point's: test_mirror_axis)
    assert torch.equal(m["rgb_t"][0], b["rgb_t"][0].flip(1))
    assert torch.equal(m["rgb_t"][1], b["rgb_t"][1])
    assert torch.allclose(m["delta"][0], b["delta"][0] * torch.tensor([1.0, -1.0, -1.0]))
    assert m["action"].tolist() == [1, 2, 2, 1]  # FORWARD stays, RIGHT (3) at index 2 -> LEFT
    assert torch.equal(mirror(m, mask, "image_centre")["depth_t1"], b["depth_t1"])


def test_gaussian_nll_matches_torch_distribution():
    torch.manual_seed(0)
    a = torch.randn(5, 3, 3)
    cov = a @ a.transpose(1, 2) + 0.1 * torch.eye(3)
    chol = torch.linalg.cholesky(cov)
    mu, x = torch.randn(5, 3), torch.randn(5, 3)
    ref = -torch.distributions.MultivariateNormal(mu, scale_tril=chol).log_prob(x).mean()
    assert torch.allclose(gaussian_nll(mu, chol, x), ref, atol=1e-5)
    # beta-NLL reweights by det(cov)^(beta/3) without changing the sign
    assert float(gaussian_nll(mu, chol, x, beta=0.5)) != float(ref)


def test_a_few_steps_reduce_the_loss():
    torch.manual_seed(0)
    m = VOT(micro_config())
    m.set_target_stats(torch.tensor([[0, 0, 0], [0.25, 0, 0], [0, 0, 0.52], [0, 0, -0.52]]),
                       torch.full((4, 3), 0.03))
    b = fake_batch(8)
    b["delta"] = m.target_mean[b["action"]] + torch.randn(8, 3) * 0.03
    opt = torch.optim.AdamW(m.parameters(), lr=3e-3)
    w = LossWeights()
    losses = []
    for _ in range(15):
        t = compute_loss(m, b, ("rgb", "depth"), w)
        opt.zero_grad()
        t["loss"].backward()
        opt.step()
        losses.append(float(t["loss"].detach()))
    assert losses[-1] < losses[0] - 0.5
    assert math.isfinite(losses[-1])
