"""The column the training's mirror reflects about: pybullet's TinyRenderer puts the optical axis at
column W/2, so a mirrored pair must be the array flipped about that column, not about (W - 1)/2,
to equal what the mirrored world renders."""

import numpy as np
import pytest
import torch

from sims.world.config import CameraConfig
from sims.world.sensors import RgbdCamera
from vo_model.augment import MirrorAxis, mirror
from vo_model.train import TrainConfig
from vo_model.train import main as train_main


@pytest.fixture()
def client():
    import pybullet as p
    from pybullet_utils import bullet_client

    c = bullet_client.BulletClient(connection_mode=p.DIRECT)
    yield c
    c.disconnect()


def _box_view(client, camera: RgbdCamera, y: float, half_width: float = 0.15) -> np.ndarray:
    """Depth (H, W) of a box `2 half_width` m wide and 1 m tall whose front face is 2.45 m ahead,
    its centre `y` m to the left of the optical axis, seen from the origin at heading 0."""
    import pybullet as p

    shape = client.createCollisionShape(p.GEOM_BOX, halfExtents=[0.05, half_width, 0.5])
    vis = client.createVisualShape(p.GEOM_BOX, halfExtents=[0.05, half_width, 0.5], rgbaColor=[0.8, 0.2, 0.2, 1])
    body = client.createMultiBody(0, shape, vis, basePosition=[2.5, y, 0.88])
    try:
        return camera.render(np.zeros(3))[1]
    finally:
        client.removeBody(body)


@pytest.mark.parametrize("size", [(80, 40), (160, 80)])
@pytest.mark.parametrize("y", [0.37, 0.61, 1.03])
def test_mirror_about_the_principal_point_is_the_mirrored_world(client, size, y):
    """The box at +y mirrored equals the box rendered at -y, column for column, about the
    principal point; the plain flip is a whole column off."""
    width, height = size
    camera = RgbdCamera(client, CameraConfig(width=width, height=height))
    left, right = _box_view(client, camera, y), _box_view(client, camera, -y)
    batch = {"depth_t": torch.from_numpy(left)[None], "action": torch.tensor([2])}
    exact = mirror(batch, torch.tensor([True]), MirrorAxis.PRINCIPAL_POINT)["depth_t"][0].numpy()
    flip = mirror(batch, torch.tensor([True]), MirrorAxis.IMAGE_CENTRE)["depth_t"][0].numpy()
    covered = (right > 0).any(0)
    assert covered.sum() >= 4 and not covered[0]  # the box is inside the image, away from column 0
    np.testing.assert_array_equal(exact > 0, right > 0)
    np.testing.assert_allclose(exact[right > 0], right[right > 0], rtol=1e-4)
    # the plain flip covers the box's columns moved one column to the left
    np.testing.assert_array_equal((flip > 0).any(0)[:-1], covered[1:])


def test_mirror_about_the_principal_point_undoes_itself_but_for_column_zero():
    torch.manual_seed(0)
    rgb = torch.randint(0, 256, (2, 4, 10, 3), dtype=torch.uint8)
    depth = torch.rand(2, 4, 10)
    batch = {"rgb_t": rgb, "depth_t1": depth, "action": torch.tensor([2, 3]),
             "delta": torch.tensor([[0.01, 0.02, 0.5], [0.0, -0.01, -0.5]])}
    once = mirror(batch, torch.tensor([True, False]))
    # column j reads column W - j; column 0 repeats column 1's reading (column W is outside)
    assert torch.equal(once["rgb_t"][0, :, 1:], rgb[0, :, 1:].flip(1))
    assert torch.equal(once["rgb_t"][0, :, 0], once["rgb_t"][0, :, 1])
    assert torch.equal(once["rgb_t"][1], rgb[1]) and torch.equal(once["depth_t1"][1], depth[1])
    twice = mirror(once, torch.tensor([True, False]))
    assert torch.equal(twice["depth_t1"][:, :, 1:], depth[:, :, 1:])
    assert torch.equal(twice["delta"], batch["delta"]) and torch.equal(twice["action"], batch["action"])
    assert torch.equal(batch["rgb_t"], rgb)  # input untouched
    with pytest.raises(ValueError):
        mirror(batch, torch.tensor([True, False]), "middle")


def test_train_config_mirror_axis(tmp_path):
    assert TrainConfig().mirror_axis is MirrorAxis.PRINCIPAL_POINT
    assert TrainConfig(mirror_axis="image_centre").mirror_axis is MirrorAxis.IMAGE_CENTRE
    with pytest.raises(ValueError, match="mirror_axis"):
        TrainConfig(mirror_axis="middle")
    with pytest.raises(SystemExit) as err:
        train_main(["--data", str(tmp_path), "--out", str(tmp_path / "o"), "--mirror-axis", "middle"])
    assert err.value.code == 2


def test_principal_point_of_the_renderer(client):
    """Where TinyRenderer's optical axis lies: a thin box on the axis is centred on column W/2
    (between columns W/2 - 1 and W/2 it would be at (W - 1)/2)."""
    width, height = 80, 40
    camera = RgbdCamera(client, CameraConfig(width=width, height=height))
    # 2.9 columns wide at its front face: columns W/2 - 1, W/2, W/2 + 1 are covered if the axis is at W/2
    depth = _box_view(client, camera, 0.0, half_width=1.45 * 2.45 / camera.config.focal)
    cols = np.nonzero((depth > 0).any(0))[0]
    assert cols.tolist() == [width // 2 - 1, width // 2, width // 2 + 1]


def test_shift_columns_moves_the_content_left():
    from vo_model.evaluate import shift_columns

    ramp = np.tile(np.arange(8, dtype=np.float32) * 10, (2, 3, 1))  # (N, H, W): column j holds 10 j
    half = shift_columns(ramp, 0.5)
    np.testing.assert_allclose(half[0, 0, :7], np.arange(7) * 10 + 5)  # column j reads j + 0.5
    assert half[0, 0, 7] == 70 and half.dtype == np.float32  # beyond the edge: the edge
    rgb = np.repeat(ramp[..., None], 3, -1).astype(np.uint8)
    one = shift_columns(rgb, -1.0)
    assert one.dtype == np.uint8 and one[0, 0, :, 0].tolist() == [0, 0, 10, 20, 30, 40, 50, 60]
    np.testing.assert_array_equal(shift_columns(rgb, 0.0), rgb)


@pytest.mark.parametrize("value", ["5", "nan"])
def test_evaluate_refuses_a_shift_beyond_four_columns(value, capsys):
    from vo_model.evaluate import main as evaluate_main

    with pytest.raises(SystemExit) as err:
        evaluate_main(["--checkpoint", "x", "--data", "y", "--shift-columns", value])
    assert err.value.code == 2 and "--shift-columns" in capsys.readouterr().err
