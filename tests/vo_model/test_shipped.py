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


def test_every_shipped_checkpoint_is_small_and_has_what_its_name_says():
    from vo_model.checkpoint import SHIPPED, checkpoint_paths

    modalities = {"vot_tiny_depth": ("depth",), "vot_tiny_rgb": ("rgb",)}
    for name in SHIPPED:
        tensors, sidecar = checkpoint_paths(shipped_checkpoint(name))
        assert tensors.stat().st_size < 20e6 and sidecar.is_file()
        model, meta = load_checkpoint(shipped_checkpoint(name))
        assert model.config.modalities == modalities.get(name, ("rgb", "depth"))
        assert model.config.action_input == (name != "vot_tiny_noact")
        # Every checkpoint has its first release, a 2-epoch fine-tune on 60 000 pairs and 5 epochs
        # of batch 64 over the same 150 000 pairs (vo_train_s3), each started from the previous
        # release of the same name with only the turns mirrored. The pair of the modality-drop
        # experiment had two more sittings, the last recorded here: 2 epochs over 200 000 new pairs
        # (vo_train_s5, after the same over vo_train_s4), the turns mirrored about the renderer's
        # principal point.
        train = meta["metadata"]["train_config"]
        assert meta["metadata"]["init"] == name
        assert train["mirror"] == "turns"
        if name in ("vot_tiny", "vot_tiny_noinv"):
            assert meta["metadata"]["train_state"]["global_step"] == 6250
            assert meta["metadata"]["data"] == ["vo_train_s5"]
            assert train["mirror_axis"] == "principal_point"
            both_always = train["modality_probs"] == {"rgb+depth": 1.0}
            assert both_always == (name == "vot_tiny_noinv")
        else:
            assert meta["metadata"]["train_state"]["global_step"] == 11715
            assert meta["metadata"]["data"] == ["vo_train_s3"]
    # The model without the action gives one answer whatever the action.
    model, _ = load_checkpoint(shipped_checkpoint("vot_tiny_noact"))
    h, w = model.config.frame_height, model.config.frame_width
    depth = np.random.default_rng(0).uniform(1.0, 4.0, (h, w)).astype(np.float32)
    out = [model.predict(a, depth_t=depth, depth_t1=depth)[0] for a in (1, 2, 3)]
    assert np.array_equal(out[0], out[1]) and np.array_equal(out[0], out[2])
