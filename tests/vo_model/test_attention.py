"""The action token's attention maps: shapes, normalisation, and agreement with the encoder."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from vo_model import VODataset, load_checkpoint, shipped_checkpoint, write_synthetic_collection
from vo_model.attention import action_attention


@pytest.fixture(scope="module")
def model_and_batch(tmp_path_factory):
    model, _ = load_checkpoint(shipped_checkpoint())
    cfg = model.config
    root = write_synthetic_collection(tmp_path_factory.mktemp("d"), 6, width=cfg.frame_width,
                                      height=cfg.frame_height)
    data = VODataset.load(root, cfg.frame_width, cfg.frame_height)
    return model, data.batch(np.arange(len(data)))


@pytest.mark.parametrize("mods", [("rgb", "depth"), ("depth",), ("rgb",)])
def test_attention_rows_sum_to_one_over_every_token(model_and_batch, mods):
    model, batch = model_and_batch
    att = action_attention(model, batch, mods)
    rows, cols = model.config.token_grid
    layers = model.config.depth
    assert set(att) == {"action", *mods}
    total = att["action"].copy()
    for m in mods:
        assert att[m].shape == (layers, 6, rows, cols)
        assert np.all(att[m] >= 0.0)
        total += att[m].sum(axis=(2, 3))
    np.testing.assert_allclose(total, 1.0, atol=1e-5)


def test_recomputed_layers_give_the_models_own_prediction(model_and_batch):
    """The maps come from the same layer path as forward(): running the blocks one by one, as
    action_attention does, reproduces the model's output."""
    model, batch = model_and_batch
    mods = ("rgb", "depth")
    with torch.no_grad():
        x = model.tokens(batch, mods)
        for layer in model.encoder.layers:
            x = layer(x)
        out = model.decode(model.head(model.encoder.norm(x)[:, 0]).float(), model._action(batch))
        ref = model(batch, mods)
    torch.testing.assert_close(out.mean, ref.mean, atol=1e-5, rtol=1e-5)
    att = action_attention(model, batch, mods)
    assert not np.allclose(att["rgb"][-1, 0], att["rgb"][-1, 1])  # different images, different maps
