"""vo_model.planar_kernels: the compiled residuals of the planar alignment against closed forms,
OpenCV's sampling and finite differences of their own cost."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("cv2")
pytest.importorskip("numba")

from tests.vo_model.test_refine import pair  # noqa: E402
from vo_model import planar_kernels as pk  # noqa: E402
from vo_model.refine import (  # noqa: E402
    DEPTH_SIGMA_FLOOR,
    PinholeIntrinsics,
    _Level,
    _quad_extrema,
    reproject_frame,
)


@pytest.fixture(scope="module")
def k() -> PinholeIntrinsics:
    return PinholeIntrinsics.from_hfov(120, 68, 70.0)


def test_bilinear_and_nearest_match_cv2_remap():
    import cv2

    rng = np.random.default_rng(0)
    img = rng.uniform(0, 255, (20, 30)).astype(np.float32)
    u = rng.uniform(-0.5, 29.5, 400)
    v = rng.uniform(-0.5, 19.5, 400)
    lin = cv2.remap(img, u.astype(np.float32)[None], v.astype(np.float32)[None], cv2.INTER_LINEAR,
                    borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)[0]
    ours = np.array([pk._bilinear(img, a, b) for a, b in zip(u, v)])
    # remap quantises sub-pixel positions to 1/32 pixel; neighbouring values differ by <= 255
    assert np.max(np.abs(ours - lin)) <= 255 / 32 + 1e-3
    assert np.median(np.abs(ours - lin)) < 2.0
    near = cv2.remap(img, u.astype(np.float32)[None], v.astype(np.float32)[None], cv2.INTER_NEAREST,
                     borderMode=cv2.BORDER_CONSTANT, borderValue=0.0)[0]
    ours_near = np.array([pk._nearest(img, a, b) for a, b in zip(u, v)])
    assert np.mean(ours_near == near) > 0.99  # only exact .5 ties may round differently


def test_depth_at_reads_bilinear_on_a_surface_and_nearest_across_an_edge():
    d = np.full((4, 4), 2.0, np.float32)
    d[:, 2:] = 3.0  # a step between columns 1 and 2
    qmin, qmax = _quad_extrema(d)
    assert pk._depth_at(d, qmin, qmax, 0.03, 0.5, 1.5) == pytest.approx(2.0)
    # across the step: the nearest pixel, never the blend 2.5 that exists nowhere
    assert pk._depth_at(d, qmin, qmax, 0.03, 1.4, 1.0) == pytest.approx(2.0)
    assert pk._depth_at(d, qmin, qmax, 0.03, 1.6, 1.0) == pytest.approx(3.0)
    assert pk._depth_at(d, qmin, qmax, 0.03, -0.1, 1.0) == 0.0
    assert pk._depth_at(d, qmin, qmax, 0.03, 3.0, 3.0) == pytest.approx(3.0)


def test_reproject_with_the_identity_is_the_frame_itself(k):
    (_, f1) = pair((0.0, 0.0, 0.2), (0.0, 0.0, 0.0), k)
    gray = f1.rgb[..., 0].astype(np.float32)
    out, dv = reproject_frame(gray, f1.depth, np.eye(4), k, iterations=2)
    seen = dv > 0
    # pixels on the room's corner edges are occlusion edges for the fixed point and stay unseen
    assert seen.mean() > 0.95
    np.testing.assert_allclose(dv[seen], f1.depth[seen], rtol=1e-5)
    np.testing.assert_allclose(out, gray, atol=1e-3)


def _level(k, inc_true, start=(0.3, 0.2, 0.4)):
    import cv2

    f0, f1 = pair(start, inc_true, k)
    g0 = cv2.cvtColor(f0.rgb, cv2.COLOR_RGB2GRAY)
    g1 = cv2.cvtColor(f1.rgb, cv2.COLOR_RGB2GRAY)
    return _Level(k, f0.depth, g0, g1, f1.depth, 1, 3.0, 0.1, 10.0)


def _smooth_level(k):
    """A level whose images have exact derivatives: a wall 2 m ahead (depth gradient 0) and a
    smooth grey pattern, the same function in both frames (so Sobel / 8 is its derivative to
    0.5 %)."""
    v, u = np.mgrid[0:k.height, 0:k.width].astype(np.float64)
    grey = (110 + 50 * np.sin(u / 6.0) + 40 * np.cos(v / 5.0 + 0.3 * np.sin(u / 9.0))).astype(np.float32)
    wall = np.full((k.height, k.width), 2.0, np.float32)
    return _Level(k, wall, grey, grey, wall, 1, 1.0, 0.1, 10.0)


@pytest.mark.parametrize("inc", [(0.05, 0.02, 0.03), (-0.03, 0.04, -0.02)])
def test_gradient_is_the_derivative_of_the_robust_cost(k, inc):
    """J^T W r / sigma^2 from planar_terms equals the finite-difference derivative of the Huber
    cost of the same points and sigmas."""
    level = _smooth_level(k)
    at = np.asarray(inc, dtype=float)
    terms = level.normal_equations(at, 0.15)
    assert terms["sel_d"].sum() > 3000 and terms["sel_i"].sum() > 3000
    fd = np.zeros(3)
    for j in range(3):
        e = np.zeros(3)
        e[j] = 1e-5
        fd[j] = (level.robust_cost(at + e, terms) - level.robust_cost(at - e, terms)) / 2e-5
    np.testing.assert_allclose(terms["gradient"], fd, rtol=0.03)


def test_gauss_newton_step_recovers_a_small_offset(k):
    """One Newton step from 1 cm / 0.3 deg off lands within 2 mm / 0.05 deg of the truth."""
    truth = np.array([0.25, 0.03, 0.05])
    level = _level(k, tuple(truth))
    at = truth + np.array([0.01, -0.01, math.radians(0.3)])
    for _ in range(3):
        t = level.normal_equations(at, 0.15)
        at = at - np.linalg.solve(t["hessian"], t["gradient"])
    assert np.hypot(*(at[:2] - truth[:2])) < 2e-3
    assert abs(math.degrees(at[2] - truth[2])) < 0.05
    assert t["sigma_d"] >= DEPTH_SIGMA_FLOOR


def test_terms_without_depth_or_grey(k):
    import cv2

    f0, f1 = pair((0.3, 0.2, 0.4), (0.25, 0.0, 0.0), k)
    g0 = cv2.cvtColor(f0.rgb, cv2.COLOR_RGB2GRAY)
    g1 = cv2.cvtColor(f1.rgb, cv2.COLOR_RGB2GRAY)
    only_depth = _Level(k, f0.depth, None, None, f1.depth, 1, 3.0, 0.1, 10.0)
    t = only_depth.normal_equations(np.array([0.25, 0.0, 0.0]), 0.15)
    assert t["sel_i"].sum() == 0 and t["sigma_i"] == 0.0 and t["sel_d"].sum() > 1000
    only_grey = _Level(k, f0.depth, g0, g1, None, 1, 3.0, 0.1, 10.0)
    t = only_grey.normal_equations(np.array([0.25, 0.0, 0.0]), 0.15)
    assert t["sel_d"].sum() == 0 and t["inlier_fraction"] == 0.0 and t["sel_i"].sum() > 1000
    # a motion that takes every point out of view: no terms at all
    t = only_grey.normal_equations(np.array([0.0, 0.0, math.pi]), 0.15)
    assert t["points"] < 10 and not t["hessian"].any()


def test_missing_numba_names_the_extra(monkeypatch, k):
    from vo_model.refine import RGBDRefiner

    monkeypatch.setattr(pk, "njit", None)
    assert not pk.available()
    with pytest.raises(ImportError, match=r"numba.*\[refine\]|\[refine\].*numba"):
        RGBDRefiner(k)
