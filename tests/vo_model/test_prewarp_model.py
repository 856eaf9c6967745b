"""The VOT with the depth-based pre-warp (config prealign_depth)."""

import torch

from tests.vo_model.helpers import fake_batch, micro_config
from vo_model import VOT, named_config


def _pair_of_models() -> tuple[VOT, VOT]:
    torch.manual_seed(0)
    plain = VOT(micro_config(modalities=("rgb", "depth")))
    torch.nn.init.normal_(plain.head[-1].weight, std=0.5)
    warp = VOT(micro_config(modalities=("rgb", "depth"), prealign_depth=True))
    warp.load_state_dict(plain.state_dict())
    return plain.eval(), warp.eval()


def test_the_warp_uses_depth_only_when_depth_is_an_input():
    plain, warp = _pair_of_models()
    b = fake_batch()
    before = {k: v.clone() for k, v in b.items()}
    # RGB alone: no depth to warp with, so both fall back to the pure-yaw pre-alignment.
    assert torch.equal(plain(b, ("rgb",)).mean, warp(b, ("rgb",)).mean)
    # With depth, FORWARD is warped by its nominal 0.25 m too; a nominal turn has no translation,
    # so its depth-based warp is the pure-yaw one (up to float rounding).
    forward = b["action"] == 1
    assert forward.any() and not forward.all()
    for mods in (("depth",), ("rgb", "depth")):
        diff = (plain(b, mods).mean - warp(b, mods).mean).abs().sum(1)
        assert torch.all(diff[forward] > 1e-3) and torch.all(diff[~forward] < 2e-5), (mods, diff)
    # Depth of a modality left out does not leak into the result.
    q = dict(b, depth_t=b["depth_t"] * 3)
    assert torch.equal(warp(q, ("rgb",)).mean, warp(b, ("rgb",)).mean)
    assert all(torch.equal(b[k], before[k]) for k in b)


def test_preset_tiny_warp160():
    c = named_config("tiny_warp160")
    assert (c.frame_width, c.frame_height, c.stem_layers, c.token_grid) == (160, 80, 4, (5, 10))
    assert c.prealign and c.prealign_depth
    assert 0.9e6 < VOT(c).num_parameters() < 1.1e6
    t = named_config("tiny")
    assert not t.prealign_depth and abs(VOT(t).num_parameters() / 1e6 - 0.99) < 0.01


def test_iterate_composes_the_read_residual_with_the_estimate():
    from vo_model import se2_torch
    from vo_model.config import NOMINAL_MOTION
    from vo_model.iterative import iterate

    _, warp = _pair_of_models()
    torch.nn.init.zeros_(warp.head[-1].weight)  # every pass outputs the per-action prior mean
    mean = torch.tensor([[0, 0, 0], [0.26, 0.02, 0.015], [0.001, 0.003, 0.54], [0.001, -0.003, -0.54]])
    warp.set_target_stats(mean, torch.full((4, 3), 0.02))
    b = fake_batch()
    one, _ = iterate(warp, b, ("rgb", "depth"), 1)
    assert torch.allclose(one, warp(b).mean)
    two, cov = iterate(warp, b, ("rgb", "depth"), 2)
    mu = mean[b["action"]]
    nominal = torch.tensor(NOMINAL_MOTION)[b["action"]]
    # The second pass reads the prior's offset from the nominal motion again and adds it.
    assert torch.allclose(two, se2_torch.compose(mu, se2_torch.between(nominal, mu)), atol=1e-6)
    assert torch.allclose(two[b["action"] == 1, 0], torch.tensor(0.27), atol=1e-3)
    assert cov.shape == (6, 3, 3)
