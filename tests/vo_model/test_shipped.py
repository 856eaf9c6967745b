"""The checkpoint shipped in vo_model/weights loads and predicts in physical units."""

from __future__ import annotations

import numpy as np

from vo_model import load_checkpoint, shipped_checkpoint


def test_shipped_checkpoint_loads_and_predicts():
    model, sidecar = load_checkpoint(shipped_checkpoint())
    assert sidecar["config"]["name"] == "tiny"
    assert set(model.config.modalities) == {"rgb", "depth"}
    mean, cov = model.predict(1)  # FORWARD from the action token alone
    assert 0.2 < mean[0] < 0.3 and abs(mean[2]) < 0.1
    assert np.all(np.linalg.eigvalsh(cov) > 0)
    mean_left, _ = model.predict(2)
    assert 0.4 < mean_left[2] < 0.65  # about +30 degrees
    h, w = model.config.frame_height, model.config.frame_width
    rng = np.random.default_rng(0)
    depth = rng.uniform(1.0, 4.0, (h, w)).astype(np.float32)
    m, c = model.predict(1, depth_t=depth, depth_t1=depth)
    assert np.all(np.isfinite(m)) and np.all(np.isfinite(c))
