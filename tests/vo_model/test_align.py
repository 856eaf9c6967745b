import math

import torch

from vo_model import yaw_align
from vo_model.align import focal_from_hfov, yaw_align_grid

W, H = 96, 48


def cylinder_view(yaw: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Image (1, 1, H, W) and z-depth of a textured vertical cylinder of radius 3 m around a
    pinhole camera with heading `yaw` (CCW): the texture is a smooth function of the world
    azimuth and the height, so a pure yaw is a known warp."""
    f = focal_from_hfov(W, 70.0)
    cu, cv = (W - 1) / 2, (H - 1) / 2
    u = torch.arange(W, dtype=torch.float64)
    v = torch.arange(H, dtype=torch.float64)
    b = torch.atan((cu - u) / f)  # bearing in the camera, left positive
    r = 3.0
    z = -(v[:, None] - cv) * r * torch.cos(b)[None] / f  # height of the point seen at (u, v)
    alpha = b[None] + yaw  # world azimuth
    img = torch.sin(6 * alpha) * torch.cos(2.5 * z) + 0.3 * torch.cos(3 * alpha + z)
    depth = (r * torch.cos(b))[None].expand(H, W)
    return img[None, None].float(), depth[None, None].float()


def test_prealign_undoes_a_known_yaw_and_the_sign_matters():
    f = focal_from_hfov(W, 70.0)
    theta = math.radians(30.0)  # LEFT: frame t+1 is turned +30 deg (CCW)
    img0, dep0 = cylinder_view(0.0)
    img1, dep1 = cylinder_view(theta)
    al = yaw_align(img1, torch.tensor([theta]), f)
    # Pixels whose sample lies well inside frame t+1 (the left part of frame t after a left turn).
    grid, _ = yaw_align_grid(torch.tensor([theta]), H, W, f)
    valid = (grid.abs() < 1 - 2.0 / W).all(-1)[0]
    assert valid.sum() > H * W // 4
    err = (al - img0)[0, 0][valid].abs().mean()
    assert err < 0.02, err
    assert (img1 - img0)[0, 0][valid].abs().mean() > 10 * err
    wrong = yaw_align(img1, torch.tensor([-theta]), f)
    assert (wrong - img0)[0, 0][valid].abs().mean() > 10 * err
    # Depth: the aligned z-depth is the z-depth of frame t.
    dal = yaw_align(dep1, torch.tensor([theta]), f, rescale_depth=True)
    assert (dal - dep0)[0, 0][valid].abs().max() < 0.02


def test_zero_yaw_is_identity_and_inputs_untouched():
    img, _ = cylinder_view(0.2)
    copy = img.clone()
    out = yaw_align(img, torch.zeros(1), focal_from_hfov(W, 70.0))
    assert torch.allclose(out, img, atol=1e-5)
    assert torch.equal(img, copy)
