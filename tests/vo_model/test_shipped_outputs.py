"""The shipped checkpoints give the outputs they gave when they were trained: new config fields
and code paths (the depth-based pre-warp) must leave the old presets unchanged."""

from __future__ import annotations

import numpy as np
import pytest

from vo_model import load_checkpoint, shipped_checkpoint

# (mean dx m, dy m, dyaw rad), (std dx, dy, dyaw) of vot_tiny on the synthetic pair below, from the
# code of its release (the sitting of results/sitting_s4pp).
REFERENCE = {
    (1, "rgb+depth"): ((0.0392286, 0.0433388, 0.0149526),
              (0.0131251, 0.0218600, 0.0066629)),
    (2, "rgb+depth"): ((-0.0153599, 0.0003778, 0.6028789),
              (0.0189535, 0.0307830, 0.0796633)),
    (3, "depth"): ((0.0057416, 0.0125961, -0.4063671),
              (0.0178966, 0.0272818, 0.0406365)),
    (2, "rgb"): ((-0.0031077, 0.0044938, 0.5682845),
              (0.0180466, 0.0269436, 0.0149031)),
}


def _pair(h: int, w: int) -> dict[str, np.ndarray]:
    u = np.arange(w)[None, :]
    v = np.arange(h)[:, None]
    rgb0 = (127 + 100 * np.sin(u / 5.0 + v / 7.0))[..., None] * np.array([1.0, 0.8, 0.6])
    dep0 = (2.0 + 0.02 * u + 0.0 * v).astype(np.float32)
    return {"rgb_t": rgb0.astype(np.uint8), "rgb_t1": np.roll(rgb0, 3, axis=1).astype(np.uint8),
            "depth_t": dep0, "depth_t1": np.roll(dep0, 3, axis=1)}


@pytest.mark.parametrize("key", sorted(REFERENCE))
def test_shipped_outputs_are_unchanged(key):
    model, _ = load_checkpoint(shipped_checkpoint())
    assert not model.config.prealign_depth
    action, mods = key
    pair = _pair(model.config.frame_height, model.config.frame_width)
    kw = {k: v for k, v in pair.items() if k.split("_")[0] in mods.split("+")}
    mean, cov = model.predict(action, **kw)
    ref_mean, ref_std = REFERENCE[key]
    assert np.allclose(mean, ref_mean, atol=2e-6)
    assert np.allclose(np.sqrt(np.diag(cov)), ref_std, atol=2e-6)
