"""Frame conversion and cropping into the model's input units (vo_model.imageops)."""

import numpy as np
import pytest
import torch

from vo_model.imageops import crop_to_aspect, model_input


def test_crop_to_aspect_keeps_the_centre_rows_of_the_loop_camera():
    # 341 x 192 at the model's 80 x 40: 341 * 40 / 80 = 170.5 rows, rounded half to even -> 170,
    # and the 22 surplus rows split 11 above, 11 below.
    frame = np.arange(192)[:, None].repeat(341, axis=1)
    out = crop_to_aspect(frame, 80, 40)
    assert out.shape == (170, 341)
    assert out[0, 0] == 11 and out[-1, 0] == 180


def test_crop_to_aspect_cuts_the_odd_row_from_the_bottom():
    frame = np.arange(7)[:, None].repeat(8, axis=1)  # 8 wide at 2:1 wants 4 rows of 7
    out = crop_to_aspect(frame, 2, 1)
    np.testing.assert_array_equal(out[:, 0], [1, 2, 3, 4])


def test_crop_to_aspect_batches_along_axis_one_and_takes_tensors():
    frames = torch.arange(3 * 10 * 8).reshape(3, 10, 8, 1)
    out = crop_to_aspect(frames, 2, 1, axis=1)
    assert tuple(out.shape) == (3, 4, 8, 1)
    assert torch.equal(out, frames[:, 3:7])


def test_crop_to_aspect_leaves_a_wide_frame_alone():
    frame = np.zeros((40, 80, 3), np.uint8)
    assert crop_to_aspect(frame, 80, 40) is frame
    wider = np.zeros((30, 80), np.float32)
    assert crop_to_aspect(wider, 80, 40) is wider


def test_crop_to_aspect_names_a_bad_size():
    with pytest.raises(ValueError, match="width, height"):
        crop_to_aspect(np.zeros((4, 4)), 0, 2)


def test_model_input_area_averages_rgb_and_nearest_samples_depth():
    rgb = np.zeros((2, 4, 3), np.uint8)
    rgb[:, :2] = 255
    out = model_input("rgb", rgb, (1, 2))
    np.testing.assert_allclose(out.numpy()[0, :, 0], [1.0, 0.0])
    depth = np.array([[1000, 0, 3000, 3000], [1000, 0, 3000, 3000]], np.uint16)  # millimetres
    d = model_input("depth", depth, (1, 2)).numpy()
    assert d.shape == (1, 2)
    assert set(np.round(d.ravel(), 3)) <= {0.0, 1.0, 3.0}  # never a blend of 1 m and invalid 0


def test_model_input_names_a_bad_modality():
    with pytest.raises(ValueError, match="modality"):
        model_input("thermal", np.zeros((2, 2)), None)
