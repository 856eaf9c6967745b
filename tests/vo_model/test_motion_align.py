"""The depth-based pre-warp of frame t+1 by a planar motion, on a ray-cast box room."""

import math

import torch

from vo_model.align import focal_from_hfov, motion_align, motion_align_grid, yaw_align_grid

W, H = 96, 48
CAM_Z = 0.88  # camera height, m
ROOM = (-2.0, 4.0, -2.5, 3.0)  # x_min, x_max, y_min, y_max of the walls, m


def texture(x: torch.Tensor, y: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
    """A smooth world-fixed pattern, so a view is a function of the camera pose only."""
    return torch.sin(3.1 * x + 0.7 * z) * torch.cos(2.3 * y - 1.3 * z) + 0.3 * torch.sin(5 * z + x)


def room_view(x0: float, y0: float, yaw: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Image (1, 1, H, W) and z-depth (1, 1, H, W) of the inside of a box room (four walls and a
    floor) seen by a pinhole camera at (x0, y0, CAM_Z) with heading `yaw`."""
    f = focal_from_hfov(W, 70.0)
    cu, cv = (W - 1) / 2, (H - 1) / 2
    u = torch.arange(W, dtype=torch.float64)[None, :]
    v = torch.arange(H, dtype=torch.float64)[:, None]
    # Ray per unit of z-depth in the body frame: forward 1, left -(u - cu) / f, up -(v - cv) / f.
    fwd, left, up = torch.ones(H, W, dtype=torch.float64), (cu - u) / f + 0 * v, (cv - v) / f + 0 * u
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy, dz = c * fwd - s * left, s * fwd + c * left, up
    big = torch.full_like(dx, 1e9)
    cands = []
    for wall, d, o in ((ROOM[0], dx, x0), (ROOM[1], dx, x0), (ROOM[2], dy, y0), (ROOM[3], dy, y0)):
        t = (wall - o) / d
        cands.append(torch.where(t > 0, t, big))
    t_floor = (0.0 - CAM_Z) / dz
    cands.append(torch.where(t_floor > 0, t_floor, big))
    t = torch.stack(cands).min(0).values  # z-depth: the ray's parameter per unit forward
    img = texture(x0 + t * dx, y0 + t * dy, CAM_Z + t * dz)
    return img[None, None].float(), t[None, None].float()


def test_zero_translation_is_the_pure_yaw_warp():
    f = focal_from_hfov(W, 70.0)
    _, depth = room_view(0.0, 0.0, 0.0)
    for theta in (0.5, -0.3):
        g = motion_align_grid(torch.tensor([[0.0, 0.0, theta]]), depth[:, 0], f)
        g_yaw, _ = yaw_align_grid(torch.tensor([theta]), H, W, f)
        assert torch.allclose(g, g_yaw, atol=1e-4)


def test_true_motion_aligns_frame_t1_and_its_depth_with_frame_t():
    f = focal_from_hfov(W, 70.0)
    img0, dep0 = room_view(0.1, -0.2, 0.3)
    for motion in ((0.25, 0.03, 0.05), (0.02, -0.03, math.radians(30)), (0.01, 0.02, -math.radians(30))):
        dxb, dyb, dth = motion
        c, s = math.cos(0.3), math.sin(0.3)
        img1, dep1 = room_view(0.1 + c * dxb - s * dyb, -0.2 + s * dxb + c * dyb, 0.3 + dth)
        m = torch.tensor([motion])
        grid = motion_align_grid(m, dep0[:, 0], f)
        inside = (grid.abs() < 1 - 2.0 / W).all(-1)[0]
        assert inside.sum() > H * W // 3
        al = motion_align(img1, m, dep0[:, 0], f)
        err = (al - img0)[0, 0][inside].abs().mean()
        raw = (img1 - img0)[0, 0][inside].abs().mean()
        assert err < 0.03 and raw > 10 * err, (motion, err, raw)
        # The warp by the nominal motion alone leaves a clearly larger misfit than the true one.
        nominal = torch.tensor([[0.25 if abs(dth) < 0.1 else 0.0, 0.0, round(dth / 0.5236) * 0.5236]])
        off = (motion_align(img1, nominal, dep0[:, 0], f) - img0)[0, 0][inside].abs().mean()
        assert off > 3 * err
        dal = motion_align(dep1, m, dep0[:, 0], f, is_depth=True)
        # Bilinear sampling blends depth across the wall-floor edges; compare on smooth pixels.
        rel = ((dal - dep0) / dep0)[0, 0][inside].abs()
        assert rel.median() < 2e-3 and (rel < 0.02).float().mean() > 0.9


def test_missing_depth_falls_back_to_the_yaw_warp_and_inputs_are_untouched():
    f = focal_from_hfov(W, 70.0)
    img1, _ = room_view(0.0, 0.0, 0.5)
    depth = torch.zeros(1, H, W)
    m = torch.tensor([[0.25, 0.1, 0.5]])
    before = (img1.clone(), depth.clone(), m.clone())
    out = motion_align(img1, m, depth, f)
    g_yaw, _ = yaw_align_grid(torch.tensor([0.5]), H, W, f)
    ref = torch.nn.functional.grid_sample(img1, g_yaw, align_corners=True)
    assert torch.allclose(out, ref, atol=1e-5)
    assert all(torch.equal(a, b) for a, b in zip((img1, depth, m), before))
