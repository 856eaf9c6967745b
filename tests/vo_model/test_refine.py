"""vo_model.refine: frame conversions, the pre-warp, and the alignment on ray-cast RGB-D views of a
textured box room with known motion."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest

pytest.importorskip("cv2")

from vo_model.refine import (  # noqa: E402
    PrincipalPoint,
    BODY_FROM_CAMERA,
    RGBDFrame,
    PinholeIntrinsics,
    RefineParams,
    RGBDRefiner,
    camera_to_se2,
    floor_depth_prior,
    reproject_frame,
    se2_to_camera,
)

W, H = 160, 90
MOUNT = 0.88
ROOM = (-2.0, 3.0, -1.6, 1.9, 2.5)  # x0, x1, y0, y1 (m), ceiling height (m)


def _texture(a: np.ndarray, b: np.ndarray, seed: int) -> np.ndarray:
    """A smooth random pattern in [0, 1] on a plane with coordinates (a, b) metres."""
    rng = np.random.default_rng(seed)
    out = np.zeros_like(a)
    for _ in range(8):
        fa, fb = rng.uniform(-14, 14, 2)
        out += np.sin(fa * a + fb * b + rng.uniform(0, 2 * np.pi))
    return 0.5 + 0.5 * np.tanh(out / 2.0)


def render(pose: tuple[float, float, float], k: PinholeIntrinsics, blank_walls: bool = False,
           room: tuple[float, ...] = ROOM, stripes: tuple[float, float] | None = None
           ) -> tuple[np.ndarray, np.ndarray]:
    """(rgb uint8 (H, W, 3), z-depth float32 metres) seen from body `pose` (x, y, yaw) in the
    box `room` (x0, x1, y0, y1, ceiling): six planes, each with its own texture, ray-cast exactly.
    `stripes` (period m, share of the texture): the wall at x1 carries vertical sine stripes with
    that much of its own texture over them."""
    x, y, yaw = pose
    v, u = np.mgrid[0:k.height, 0:k.width].astype(np.float64)
    dc = np.stack([(u - k.cx) / k.fx, (v - k.cy) / k.fy, np.ones_like(u)], -1)  # camera rays, z = 1
    rb = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
    dw = dc @ (rb @ BODY_FROM_CAMERA).T  # world directions (z-depth 1 along the optical axis)
    origin = np.array([x, y, MOUNT])
    x0, x1, y0, y1, zc = room
    best = np.full(u.shape, np.inf)
    color = np.zeros(u.shape)
    planes = [(0, x0, 1), (0, x1, 2), (1, y0, 3), (1, y1, 4), (2, 0.0, 5), (2, zc, 6)]
    for axis, value, seed in planes:
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (value - origin[axis]) / dw[..., axis]
        hit = origin + s[..., None] * dw
        inside = (s > 1e-6) & (s < best)
        others = [i for i in range(3) if i != axis]
        a, b = hit[..., others[0]], hit[..., others[1]]
        tex = _texture(a, b, seed)
        if blank_walls and axis != 2:
            tex = np.full_like(tex, 0.5)
        if stripes is not None and seed == 2:
            period, share = stripes
            tex = (1.0 - share) * (0.5 + 0.5 * np.sin(2 * np.pi * a / period)) + share * tex
        best = np.where(inside, s, best)
        color = np.where(inside, tex, color)
    depth = best.astype(np.float32)  # the ray has z = 1 in the camera, so s is the z-depth
    g = (40 + 180 * color).astype(np.uint8)
    rgb = np.stack([g, (0.8 * g + 20).astype(np.uint8), (0.6 * g + 40).astype(np.uint8)], -1)
    return rgb, depth


def pair(start: tuple[float, float, float], inc: tuple[float, float, float], k: PinholeIntrinsics,
         **kw) -> tuple[RGBDFrame, RGBDFrame]:
    c, s = math.cos(start[2]), math.sin(start[2])
    end = (start[0] + c * inc[0] - s * inc[1], start[1] + s * inc[0] + c * inc[1], start[2] + inc[2])
    return RGBDFrame(*render(start, k, **kw)), RGBDFrame(*render(end, k, **kw))


@pytest.fixture(scope="module")
def k() -> PinholeIntrinsics:
    return PinholeIntrinsics.from_hfov(W, H, 70.0)


@pytest.fixture(scope="module")
def refiner(k) -> RGBDRefiner:
    import cv2

    cv2.setNumThreads(1)
    return RGBDRefiner(k)


def _err(a, b) -> tuple[float, float]:
    d = np.asarray(a, float) - np.asarray(b, float)
    return float(np.hypot(d[0], d[1])), abs(math.degrees(math.remainder(d[2], 2 * math.pi)))


# ------------------------------------------------------------------ conversions


def test_se2_to_camera_closed_form_and_round_trip():
    dx, dy, th = 0.23, -0.07, math.radians(-12.0)
    t = se2_to_camera((dx, dy, th))
    c, s = math.cos(th), math.sin(th)
    # A yaw about body z (= camera -y) and the translation in camera axes (x right = -body y,
    # z forward = body x); the mount height drops out for planar motion.
    expected = np.array([[c, 0, -s, -dy], [0, 1, 0, 0], [s, 0, c, dx], [0, 0, 0, 1]])
    np.testing.assert_allclose(t, expected, atol=1e-12)
    inc, planar = camera_to_se2(t)
    np.testing.assert_allclose(inc, (dx, dy, th), atol=1e-12)
    assert abs(planar["dz"]) < 1e-12 and planar["tilt"] < 1e-7


def test_camera_transform_maps_points_seen_from_t1_into_t():
    # A world point seen from two body poses: camera-t coordinates = T (camera-(t+1) coordinates).
    p0, inc = np.array([0.4, -0.3, 0.7]), np.array([0.25, 0.05, math.radians(20)])
    c, s = math.cos(p0[2]), math.sin(p0[2])
    p1 = np.array([p0[0] + c * inc[0] - s * inc[1], p0[1] + s * inc[0] + c * inc[1], p0[2] + inc[2]])
    point = np.array([2.0, 0.5, 1.3])

    def in_camera(pose):
        rb = np.array([[math.cos(pose[2]), -math.sin(pose[2]), 0], [math.sin(pose[2]), math.cos(pose[2]), 0], [0, 0, 1]])
        r = rb @ BODY_FROM_CAMERA
        return r.T @ (point - np.array([pose[0], pose[1], MOUNT]))

    x0, x1 = in_camera(p0), in_camera(p1)
    t = se2_to_camera(inc, MOUNT)
    np.testing.assert_allclose(t[:3, :3] @ x1 + t[:3, 3], x0, atol=1e-12)


def test_camera_to_se2_reports_departure_from_the_plane():
    t = se2_to_camera((0.2, 0.0, 0.1))
    pitch = np.eye(4)
    a = math.radians(3.0)
    pitch[:3, :3] = [[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]]  # about camera x
    lift = np.eye(4)
    lift[1, 3] = -0.05  # camera y is down: 5 cm up
    inc, planar = camera_to_se2(t @ lift @ pitch)
    assert math.degrees(planar["tilt"]) == pytest.approx(3.0, abs=1e-6)
    assert planar["dz"] == pytest.approx(0.05, abs=0.01)
    with pytest.raises(ValueError, match="transform"):
        camera_to_se2(np.eye(3))


def test_intrinsics_from_hfov_and_resize(k):
    full = PinholeIntrinsics.from_hfov(341, 192, 70.0)
    assert full.fx == pytest.approx(170.5 / math.tan(math.radians(35.0)))
    assert (full.cx, full.cy) == (170.0, 95.5)
    half = full.resized(170, 96)
    # The resized camera sees the same ray through the same physical image point.
    u, v = 300.0, 20.0
    u2, v2 = (u + 0.5) * 170 / 341 - 0.5, (v + 0.5) * 96 / 192 - 0.5
    assert (u - full.cx) / full.fx == pytest.approx((u2 - half.cx) / half.fx)
    assert (v - full.cy) / full.fy == pytest.approx((v2 - half.cy) / half.fy)
    with pytest.raises(ValueError, match="fx"):
        PinholeIntrinsics(64, 48, -1.0, 1.0, 0.0, 0.0)
    with pytest.raises(TypeError, match="intrinsics"):
        PinholeIntrinsics.of(object())


def test_intrinsics_principal_point_choices():
    renderer = PinholeIntrinsics.from_hfov(341, 192, 70.0, PrincipalPoint.TINY_RENDERER)
    assert (renderer.cx, renderer.cy) == (170.5, 95.0)
    assert PinholeIntrinsics.from_hfov(80, 40, 70.0, "array_centre").cx == 39.5
    assert PrincipalPoint("tiny_renderer").of(80, 40) == (40.0, 19.0)
    with pytest.raises(ValueError, match="principal_point"):
        PinholeIntrinsics.from_hfov(80, 40, 70.0, "centre")


def test_floor_prior_is_the_floor_depth(k):
    rgb, depth = render((0.0, 0.0, 0.0), k, room=(-30.0, 30.0, -30.0, 30.0, 2.5))
    prior = floor_depth_prior(k, MOUNT)
    floor = prior > 0
    assert floor[-1].all() and not floor[: int(k.cy)].any()
    # Near the bottom the camera sees the floor, and the prior is its depth.
    rows = slice(k.height - 20, k.height)
    np.testing.assert_allclose(prior[rows], depth[rows], rtol=1e-4)


def test_reproject_renders_the_view_of_frame_t(k):
    inc = (0.25, 0.03, math.radians(8.0))
    f0, f1 = pair((0.0, 0.0, 0.2), inc, k)
    g0 = f0.rgb[..., 0].astype(np.float32)
    warped, dv = reproject_frame(f1.rgb[..., 0], f1.depth, se2_to_camera(inc, MOUNT), k)
    seen = dv > 0
    assert seen.mean() > 0.7
    # Exact up to interpolation: on the planes; within a few per cent at the creases between them.
    rel = np.abs(dv[seen] - f0.depth[seen]) / f0.depth[seen]
    assert np.quantile(rel, 0.99) < 2e-3 and rel.max() < 0.03
    err = np.abs(warped - g0)[seen]
    assert np.median(err) < 1.0, np.median(err)
    raw = np.abs(f1.rgb[..., 0].astype(np.float32) - g0)[seen]
    assert np.median(raw) > 10 * np.median(err)


# ------------------------------------------------------------------ the alignment


@pytest.mark.parametrize("inc", [(0.25, 0.02, math.radians(2.0)), (0.01, 0.0, math.radians(30.0)),
                                 (0.0, -0.01, math.radians(-30.0))])
def test_rgbd_recovers_known_motion_from_an_offset_start(refiner, k, inc):
    f0, f1 = pair((0.3, -0.2, 0.4), inc, k)
    guess = np.asarray(inc) + (0.03, -0.025, math.radians(1.0))
    r = refiner.refine(f0, f1, guess)
    assert r.mode == "rgbd" and r.ok, r.reason
    dt, dyaw = _err(r.increment, inc)
    assert dt < 0.003 and dyaw < 0.05, (dt, dyaw)
    assert _err(guess, inc)[0] > 10 * dt
    cov = r.cov
    assert cov.shape == (3, 3) and np.all(np.isfinite(cov))
    np.testing.assert_allclose(cov, cov.T)
    assert np.linalg.eigvalsh(cov).min() > 0


def test_rgb_only_uses_the_floor(refiner, k):
    # Without depth the points of frame t sit on the floor plane: right where the floor is seen,
    # which in a room 6 m deep is most of the image below the horizon.
    inc = (0.25, 0.02, math.radians(3.0))
    f0, f1 = pair((0.0, 0.0, 0.0), inc, k, room=(-3.0, 6.0, -3.0, 3.0, 2.5))
    guess = np.asarray(inc) + (0.03, -0.03, math.radians(1.0))
    r = refiner.refine(RGBDFrame(rgb=f0.rgb), RGBDFrame(rgb=f1.rgb), guess)
    assert r.mode == "rgb" and r.ok, r.reason
    dt, dyaw = _err(r.increment, inc)
    assert dt < 0.02 and dyaw < 0.3, (dt, dyaw)
    assert dt < 0.5 * _err(guess, inc)[0]


def test_depth_only_aligns_a_room(refiner, k):
    inc = (0.22, -0.03, math.radians(-4.0))
    f0, f1 = pair((0.0, 0.2, 0.6), inc, k)
    guess = np.asarray(inc) + (0.02, 0.02, math.radians(1.0))
    r = refiner.refine(RGBDFrame(depth=f0.depth), RGBDFrame(depth=f1.depth), guess)
    assert r.mode == "depth" and r.ok, r.reason
    dt, dyaw = _err(r.increment, inc)
    assert dt < 0.01 and dyaw < 0.2, (dt, dyaw)


def test_reduced_size_matches(k):
    inc = (0.25, 0.0, math.radians(-1.0))
    f0, f1 = pair((0.0, 0.0, -0.3), inc, k)
    small = RGBDRefiner(k, RefineParams(size=(80, 45)))
    r = small.refine(f0, f1, np.asarray(inc) + (0.02, 0.02, 0.01))
    assert r.ok, r.reason
    dt, dyaw = _err(r.increment, inc)
    assert dt < 0.006 and dyaw < 0.1, (dt, dyaw)


def test_opencv_at_half_size_leaves_the_working_size_to_the_polish(k):
    inc = (0.25, 0.02, math.radians(2.0))
    f0, f1 = pair((0.3, -0.2, 0.4), inc, k)
    half = RGBDRefiner(k, RefineParams(opencv_level=1))
    assert half._opencv_k.width == (W + 1) // 2 and half._opencv_k.fx == pytest.approx(k.fx / 2)
    r = half.refine(f0, f1, np.asarray(inc) + (0.03, -0.025, math.radians(1.0)))
    assert r.ok, r.reason
    dt, dyaw = _err(r.increment, inc)
    assert dt < 0.004 and dyaw < 0.05, (dt, dyaw)
    with pytest.raises(ValueError, match="params.opencv_level"):
        RefineParams(opencv_level=2)  # the polish has two levels
    with pytest.raises(ValueError, match="params.opencv_level"):
        RefineParams(opencv_level=-1)


def test_planar_fallback_is_the_second_opinion_where_opencv_fails_the_check(k):
    # A planarity limit no 6-DoF result meets makes every OpenCV alignment fail its check: the
    # planar Gauss-Newton from the same start must then give the result, and say so.
    inc = (0.25, -0.02, math.radians(-3.0))
    f0, f1 = pair((0.0, 0.3, -0.5), inc, k)
    guess = np.asarray(inc) + (0.03, 0.02, math.radians(1.0))
    strict = dict(max_dz=1e-9, max_tilt_deg=1e-9)
    r = RGBDRefiner(k, RefineParams(planar_fallback=False, **strict)).refine(f0, f1, guess)
    assert not r.ok and r.reason == "not planar" and r.diagnostics["planar_fallback"] == 0.0
    r = RGBDRefiner(k, RefineParams(**strict)).refine(f0, f1, guess)
    assert r.ok and r.reason == "" and r.diagnostics["planar_fallback"] == 1.0
    dt, dyaw = _err(r.increment, inc)
    assert dt < 0.004 and dyaw < 0.05, (dt, dyaw)
    assert r.diagnostics["dz"] == 0.0 and r.diagnostics["seconds"] > 0
    # Its covariance carries the floor: at least (0.5 cm)^2 on x and y, (0.1 deg)^2 on yaw.
    floor = np.square(RefineParams().fallback_floor)
    assert np.all(np.diag(r.cov) >= floor) and np.linalg.eigvalsh(r.cov).min() > 0
    bare = RGBDRefiner(k, RefineParams(fallback_floor=(0.0, 0.0, 0.0), **strict)).refine(f0, f1, guess)
    np.testing.assert_allclose(r.cov - bare.cov, np.diag(floor), atol=1e-15)
    # Only the reasons it is asked for.
    r = RGBDRefiner(k, RefineParams(fallback_reasons=("alignment failed",), **strict)).refine(f0, f1, guess)
    assert not r.ok and r.reason == "not planar"
    with pytest.raises(ValueError, match="params.fallback_reasons"):
        RefineParams(fallback_reasons=("too far",))
    with pytest.raises(ValueError, match="params.fallback_floor"):
        RefineParams(fallback_floor=(0.01, -0.01, 0.0))
    # A pair OpenCV aligns within the limits never reaches the fallback.
    r = RGBDRefiner(k).refine(f0, f1, guess)
    assert r.ok and r.diagnostics["planar_fallback"] == 0.0 and r.diagnostics["dz"] != 0.0


def test_a_stream_of_pairs_gives_what_single_pairs_give(k):
    # The refiner keeps the working images of the last frames (frame t+1 of a pair is frame t of
    # the next); a stream must give exactly what fresh refiners give pair by pair.
    poses = [(0.0, 0.0, 0.0), (0.25, 0.01, 0.02), (0.27, 0.0, 0.55), (0.5, 0.1, 0.56)]
    frames = [RGBDFrame(*render(p, k)) for p in poses]
    stream = RGBDRefiner(k, RefineParams(size=(80, 45)))
    for f0, f1 in zip(frames, frames[1:]):
        a = stream.refine(f0, f1, (0.2, 0.0, 0.0))
        b = RGBDRefiner(k, RefineParams(size=(80, 45))).refine(f0, f1, (0.2, 0.0, 0.0))
        np.testing.assert_array_equal(a.increment, b.increment)
        np.testing.assert_array_equal(a.cov, b.cov)
    assert stream._frames.hits == 4  # frames 1 and 2, as RGB and as depth


def test_check_fires_on_a_bad_start_and_blank_frames(refiner, k):
    inc = (0.25, 0.0, 0.0)
    f0, f1 = pair((0.0, 0.0, 0.0), inc, k)
    # A start 25 cm and 25 deg off, with a covariance that claims it is good to 1 cm / 1 deg:
    # either the alignment diverges or the correction it makes is implausible.
    bad = np.array([0.0, 0.25, math.radians(25.0)])
    tight = np.diag([0.01 ** 2, 0.01 ** 2, math.radians(1.0) ** 2])
    r = refiner.refine(f0, f1, bad, tight)
    assert not r.ok and r.reason
    # Blank (uniform, no depth) frames: nothing to align.
    blank = RGBDFrame(rgb=np.full((H, W, 3), 90, np.uint8), depth=np.zeros((H, W), np.float32))
    r = refiner.refine(blank, blank, (0.25, 0.0, 0.0))
    assert not r.ok and r.mode == "rgb" and r.reason
    np.testing.assert_allclose(r.increment, (0.25, 0.0, 0.0))
    assert np.linalg.eigvalsh(r.cov).min() > 0
    r = refiner.refine(RGBDFrame(), RGBDFrame(rgb=f1.rgb), (0.25, 0.0, 0.0))
    assert not r.ok and r.reason == "no image pair" and r.mode == ""


def test_blank_walls_leave_sideways_motion_to_the_covariance(refiner, k):
    # Depth alone in front of a blank wall: the sideways direction is unobserved by ICP, and the
    # covariance must say so.
    inc = (0.0, 0.0, 0.0)
    f0, f1 = pair((1.5, 0.0, 0.0), inc, k)
    wall = RGBDFrame(depth=np.where(f0.depth > 0, 1.0, 0.0).astype(np.float32) * 1.5)
    r = refiner.refine(wall, wall, (0.0, 0.0, 0.0))
    std = np.sqrt(np.diag(r.cov))
    assert std[1] > 10 * std[0]


def test_restarts_find_the_stripe_the_robot_really_moved_by(k):
    # A wall of vertical stripes (8 cm period, a faint texture over them) fills the view, 1 m
    # ahead: from a start 6-8 cm off sideways the alignment settles a stripe off, sure of it to
    # millimetres. The restarts find the true stripe, which explains the faint texture better,
    # and switch to it.
    inc = (0.25, 0.0, 0.0)
    f0, f1 = pair((0.0, 0.0, 0.0), inc, k, room=(-2.0, 1.0, -1.6, 1.9, 2.5), stripes=(0.08, 0.3))
    cov = np.diag([0.02 ** 2, 0.05 ** 2, 0.005 ** 2])
    for offset in (0.06, -0.08):
        guess = np.array([0.25, offset, 0.0])
        r = RGBDRefiner(k, RefineParams(restarts=())).refine(f0, f1, guess, cov)
        assert r.ok and abs(abs(r.increment[1]) - 0.08) < 0.005, r.increment
        assert abs(r.increment[1]) > 5 * math.sqrt(r.cov[1, 1])
        assert "restart_rivals" not in r.diagnostics
        r = RGBDRefiner(k).refine(f0, f1, guess, cov)
        assert r.ok and r.diagnostics["restart_switched"] == 1.0 and r.diagnostics["restart_gain"] < -0.1
        dt, dyaw = _err(r.increment, inc)
        assert dt < 0.003 and dyaw < 0.05, (dt, dyaw)
        # Every rival a tie: the result is their mixture, its covariance spanning them.
        r = RGBDRefiner(k, RefineParams(restart_tie=math.inf)).refine(f0, f1, guess, cov)
        assert r.ok and r.diagnostics["restart_ties"] == r.diagnostics["restart_rivals"] >= 1
        assert math.sqrt(r.cov[1, 1]) > 0.02


def test_the_wheels_travel_picks_the_stripe_the_robot_really_moved_by(k):
    # The striped wall of the test above, with the images' own switch turned off: the result
    # stays a stripe (8 cm) off, where the translation is 26.2 cm long against the true 25. A
    # travel of 25 +- 0.3 cm picks the true stripe among the restarts' minima; a travel that
    # agrees with the result leaves it alone.
    inc = (0.25, 0.0, 0.0)
    f0, f1 = pair((0.0, 0.0, 0.0), inc, k, room=(-2.0, 1.0, -1.6, 1.9, 2.5), stripes=(0.08, 0.3))
    cov = np.diag([0.02 ** 2, 0.05 ** 2, 0.005 ** 2])
    guess = np.array([0.25, 0.06, 0.0])
    refiner = RGBDRefiner(k, RefineParams(restart_switch=math.inf))
    alias = refiner.refine(f0, f1, guess, cov)
    assert alias.ok and abs(alias.increment[1] - 0.08) < 0.005 and alias.diagnostics["restart_rivals"] >= 1
    r = refiner.refine(f0, f1, guess, cov, travel=(0.25, 0.003))
    assert r.ok and r.diagnostics["travel_switched"] == 1.0, r.diagnostics
    dt, dyaw = _err(r.increment, inc)
    assert dt < 0.003 and dyaw < 0.05, (dt, dyaw)
    assert r.diagnostics["travel_chi2"] < 1.0
    length = math.hypot(*alias.increment[:2])
    kept = refiner.refine(f0, f1, guess, cov, travel=(length, 0.003))
    assert kept.ok and "travel_switched" not in kept.diagnostics
    np.testing.assert_array_equal(kept.increment, alias.increment)
    # Without restarts there is no rival to take: a result 4 stds off the travel is refused.
    alone = RGBDRefiner(k, RefineParams(restarts=())).refine(f0, f1, guess, cov, travel=(0.25, 0.003))
    assert not alone.ok and alone.reason == "travel disagrees" and alone.diagnostics["travel_chi2"] > 16.0


def test_the_wheels_travel_overrules_the_correction_check_where_it_agrees(k):
    # A side slip of 15 cm that the start (sure of itself to 2 cm) does not know: the alignment
    # finds it, and the check refuses a correction that large. The wheels' travel of the true
    # length lets it pass; a travel of the start's length does not.
    inc = (0.25, -0.15, math.radians(-2.0))
    f0, f1 = pair((0.0, 0.3, -0.5), inc, k)
    guess = np.array([0.25, 0.0, inc[2]])
    cov = np.diag([0.02 ** 2, 0.02 ** 2, 0.005 ** 2])
    refiner = RGBDRefiner(k)
    r = refiner.refine(f0, f1, guess, cov)
    assert not r.ok and r.reason == "correction too large"
    dt, _ = _err(r.increment, inc)
    assert dt < 0.005, r.increment
    ok = refiner.refine(f0, f1, guess, cov, travel=(math.hypot(*inc[:2]), 0.008))
    assert ok.ok and ok.diagnostics["travel_overruled"] == 1.0
    np.testing.assert_array_equal(ok.increment, r.increment)
    no = refiner.refine(f0, f1, guess, cov, travel=(0.25, 0.008))
    assert not no.ok and no.reason == "correction too large" and no.diagnostics["travel_chi2"] > 9.0


def test_travel_from_wheels_removes_the_mean_over_report():
    from vo_model.refine import WHEEL_TRAVEL_REL_STD, travel_from_wheels

    d, s = travel_from_wheels(0.2525)
    assert d == pytest.approx(0.25) and s == pytest.approx(0.25 * math.hypot(0.02, 0.02) + 0.001)
    assert WHEEL_TRAVEL_REL_STD == pytest.approx(0.028284, abs=1e-6)
    assert travel_from_wheels(0.3, bias=0.0, rel_std=0.0, floor=0.002) == (0.3, 0.002)
    for bad in (-0.1, math.nan):
        with pytest.raises(ValueError, match="distance"):
            travel_from_wheels(bad)
    with pytest.raises(ValueError, match="floor"):
        travel_from_wheels(0.25, floor=0.0)


def test_restarts_leave_a_textured_room_alone(k):
    # Nothing along the sideways axis competes with the true motion in a textured room: the
    # restarts end at it or at costlier places, and the result is the one without them.
    inc = (0.25, -0.02, math.radians(-3.0))
    f0, f1 = pair((0.0, 0.3, -0.5), inc, k)
    guess = np.asarray(inc) + (0.03, 0.02, math.radians(1.0))
    cov = np.diag([0.02 ** 2, 0.05 ** 2, 0.005 ** 2])
    a = RGBDRefiner(k, RefineParams(restarts=())).refine(f0, f1, guess, cov)
    b = RGBDRefiner(k).refine(f0, f1, guess, cov)
    assert b.ok and b.diagnostics["restart_switched"] == 0.0 and b.diagnostics["restart_ties"] == 0.0
    np.testing.assert_array_equal(a.increment, b.increment)
    np.testing.assert_array_equal(a.cov, b.cov)
    for bad in (dict(restarts=(1.5, math.nan)), dict(restart_iterations=(5,)),
                dict(restart_iterations=(2, 2, 2, 5)), dict(restart_cap=0.0), dict(restart_tie=-0.1),
                dict(restart_switch=math.nan)):
        with pytest.raises(ValueError, match="params.restart"):
            RefineParams(**bad)


def test_bad_inputs_name_the_argument(refiner, k):
    f0, f1 = pair((0.0, 0.0, 0.0), (0.25, 0.0, 0.0), k)
    with pytest.raises(ValueError, match="frame_t.rgb"):
        refiner.refine(RGBDFrame(rgb=f0.rgb[:, :-1], depth=f0.depth), f1, (0, 0, 0))
    with pytest.raises(TypeError, match="frame_t1.rgb"):
        refiner.refine(f0, RGBDFrame(rgb=f1.rgb.astype(np.float32), depth=f1.depth), (0, 0, 0))
    with pytest.raises(ValueError, match="frame_t1.depth"):
        refiner.refine(f0, RGBDFrame(rgb=f1.rgb, depth=np.full((H, W), np.nan, np.float32)), (0, 0, 0))
    with pytest.raises(TypeError, match="frame_t"):
        refiner.refine("frame", f1, (0, 0, 0))
    with pytest.raises(ValueError, match="guess"):
        refiner.refine(f0, f1, (0.25, 0.0))
    with pytest.raises(ValueError, match="guess_cov"):
        refiner.refine(f0, f1, (0.25, 0.0, 0.0), -np.eye(3))
    for travel in ((0.25,), (0.25, 0.0), (-0.1, 0.01), (math.inf, 0.01)):
        with pytest.raises(ValueError, match="travel"):
            refiner.refine(f0, f1, (0.25, 0.0, 0.0), travel=travel)
    with pytest.raises(ValueError, match="params.restart_reasons"):
        RefineParams(restart_reasons=("too dark",))
    with pytest.raises(ValueError, match="params.travel_window"):
        RefineParams(travel_window=-1.0)
    with pytest.raises(ValueError, match="params.max_depth"):
        RefineParams(max_depth=12.0)
    with pytest.raises(ValueError, match="params.min_gradient"):
        RefineParams(iterations=(10, 5), min_gradient=(10.0,))
    with pytest.raises(TypeError, match="params"):
        RGBDRefiner(k, params={"size": None})


def test_missing_opencv_names_the_extra(monkeypatch, k):
    monkeypatch.setitem(sys.modules, "cv2", None)
    with pytest.raises(ImportError, match=r"\[refine\]"):
        RGBDRefiner(k)


# ------------------------------------------------------------------ the evaluation command


def test_evaluate_refine_runs_on_a_small_collection(tmp_path, capsys):
    import json

    from vo_model import evaluate_refine, write_synthetic_collection

    root = write_synthetic_collection(tmp_path / "c", samples=6, width=64, height=36, seed=3)
    out = tmp_path / "m.json"
    rc = evaluate_refine.main(["--data", str(root), "--modes", "rgbd,depth", "--quiet",
                               "--json", str(out), "--set", "polish_iterations=2"])
    assert rc == 0
    text = capsys.readouterr().out
    assert "| RGB+D |" in text and "| depth only |" in text
    m = json.loads(out.read_text())
    assert set(m) == {"rgbd", "depth"}
    # Random frames have no consistent motion in them: the check must not pass them all.
    rates = [a["flag_rate"] for r in m.values() for a in r["per_action"].values()]
    assert max(rates) > 0


def test_evaluate_refine_arguments():
    from vo_model.evaluate_refine import main, parse_overrides

    with pytest.raises(SystemExit) as e:
        main(["--help"])
    assert e.value.code == 0
    assert parse_overrides(["polish_iterations=", "max_dz=0.05", "iterations=10,5"]) == {
        "polish_iterations": (), "max_dz": 0.05, "iterations": (10, 5)}
    with pytest.raises(ValueError, match="nonsense"):
        parse_overrides(["nonsense=1"])
    with pytest.raises(ValueError, match="max_dz"):
        parse_overrides(["max_dz=abc"])
    with pytest.raises(SystemExit):
        main(["--data", "x", "--modes", "sonar"])


def test_evaluate_refine_depth_only_start_falls_back_to_both_modalities(tmp_path):
    """--start-depth-only: an RGB-D pair's start is the depth-only VOT (+ gyro yaw), its fallback
    the VOT on both; a depth-only pair's start is its fallback; "used" takes the fallback where
    the check fails."""
    from vo_model import evaluate_refine, load_checkpoint, shipped_checkpoint, write_synthetic_collection
    from vo_model.data import VODataset
    from vo_model.refine import start_guess

    root = write_synthetic_collection(tmp_path / "c", samples=6, width=64, height=36, seed=3)
    model, _ = load_checkpoint(shipped_checkpoint())
    data = VODataset.load([str(root)], 64, 36, progress=False)
    res = evaluate_refine.run(data, model, ["rgbd", "depth"], progress=False, start_depth_only=True)
    gyro = data.arrays["imu"][:, 0].astype(np.float64)
    both, _, _ = evaluate_refine.vot_predictions(model, data, ("rgb", "depth"))
    depth, _, _ = evaluate_refine.vot_predictions(model, data, ("depth",))
    np.testing.assert_allclose(res["rgbd"]["start"], start_guess(depth, np.eye(3)[None].repeat(6, 0), gyro)[0])
    np.testing.assert_allclose(res["rgbd"]["fallback"], start_guess(both, np.eye(3)[None].repeat(6, 0), gyro)[0])
    assert np.abs(res["rgbd"]["start"] - res["rgbd"]["fallback"]).max() > 1e-6
    np.testing.assert_array_equal(res["depth"]["start"], res["depth"]["fallback"])
    truth = data.arrays["delta"].astype(np.float64)
    m = evaluate_refine.metrics(res, truth, data.arrays["action"])
    r = res["rgbd"]
    used = np.where(r["ok"][:, None], r["refined"], r["fallback"])
    err = np.abs(used - truth)
    for act, row in m["rgbd"]["per_action"].items():
        sel = data.arrays["action"] == {"FORWARD": 1, "LEFT": 2, "RIGHT": 3}[act]
        assert row["used"]["mae"][0] == pytest.approx(100 * err[sel, 0].mean())
