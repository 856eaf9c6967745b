"""The shipped checkpoints give the outputs they gave when they were trained: new config fields
and code paths (the depth-based pre-warp) must leave the old presets unchanged."""

from __future__ import annotations

import numpy as np
import pytest

from vo_model import load_checkpoint, shipped_checkpoint

# (mean dx m, dy m, dyaw rad), (std dx, dy, dyaw) of vot_tiny on the synthetic pair below, from the
# code of its release (the sitting of results/sitting_s5).
REFERENCE = {
    (1, "rgb+depth"): ((0.0435688, 0.0493895, 0.0140011),
              (0.0126165, 0.0201696, 0.0056690)),
    (2, "rgb+depth"): ((-0.0160160, -0.0000694, 0.5823812),
              (0.0186536, 0.0301864, 0.0745843)),
    (3, "depth"): ((0.0057920, 0.0087367, -0.4186559),
              (0.0190237, 0.0287684, 0.0415460)),
    (2, "rgb"): ((-0.0039046, 0.0030057, 0.5702224),
              (0.0191090, 0.0268454, 0.0139368)),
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
