"""The shipped checkpoints give the outputs they gave when they were trained: new config fields
and code paths (the depth-based pre-warp) must leave the old presets unchanged."""

from __future__ import annotations

import numpy as np
import pytest

from vo_model import load_checkpoint, shipped_checkpoint

# (mean dx m, dy m, dyaw rad), (std dx, dy, dyaw) of vot_tiny on the synthetic pair below, from the
# code that trained it.
REFERENCE = {
    (1, "rgb+depth"): ((0.0329993, 0.0260606, 0.0203472),
              (0.0163535, 0.0247150, 0.0073160)),
    (2, "rgb+depth"): ((-0.0152581, 0.0042448, 0.6111006),
              (0.0179775, 0.0300582, 0.0778541)),
    (3, "depth"): ((0.0050496, 0.0126903, -0.4006183),
              (0.0178526, 0.0274820, 0.0375399)),
    (2, "rgb"): ((-0.0030714, 0.0058717, 0.5665737),
              (0.0183885, 0.0269788, 0.0170090)),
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
