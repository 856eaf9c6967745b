"""Compiled inner loops of the planar alignment in `vo_model.refine`.

A pyramid level holds a few thousand points, so the same arithmetic written as numpy array
expressions spends most of its time creating temporaries and dispatching small calls; one pass
per point, compiled by numba, does the Gauss-Newton terms of a level in a few tens of
microseconds. The functions take plain arrays (images float32, points float64) so that numba
compiles each once, and they are cached on disk next to this file.

Conventions (as in `vo_model.refine`): camera x right, y down, z forward; the body frame at t
is REP-103 (x forward, y left, z up) with the camera at the body origin raised by the mount
height; `inc` = (dx m, dy m, dyaw rad), body t+1 in body t. A point of camera t moves into
camera t+1 as B1 = Rz(dyaw)^T (B0 - (dx, dy, 0)) with B = (z, -x, -y + h), so the height does
not enter the planar motion. Image samples follow ``cv2.remap``'s conventions with a constant
0 border: bilinear between the four pixel centres around (u, v), nearest = the pixel at
round(u, v).
"""
from __future__ import annotations

import math

import numpy as np

try:
    from numba import njit
except ImportError:  # pragma: no cover - exercised only on installs without the extra
    njit = None

__all__ = ["available", "require_numba", "planar_terms", "planar_cost", "in_view"]

HUBER_K = 1.345


def available() -> bool:
    """Whether numba is installed (the refinement needs it; it comes with the `refine` extra)."""
    return njit is not None


def require_numba() -> None:
    if njit is None:
        raise ImportError("the geometric refinement needs numba: pip install 'modality-invariant-vo[refine]' "
                          "(or pip install numba)")


def _jit(fn):
    return njit(cache=True, nogil=True)(fn) if njit is not None else fn


@_jit
def _bilinear(img, u, v):
    h, w = img.shape
    u0 = math.floor(u)
    v0 = math.floor(v)
    fu = u - u0
    fv = v - v0
    iu = int(u0)
    iv = int(v0)
    out = 0.0
    for dv in range(2):
        yy = iv + dv
        if yy < 0 or yy >= h:
            continue
        wv = fv if dv == 1 else 1.0 - fv
        for du in range(2):
            xx = iu + du
            if xx < 0 or xx >= w:
                continue
            wu = fu if du == 1 else 1.0 - fu
            out += wu * wv * img[yy, xx]
    return out


@_jit
def _corner(u, v, w, h):
    """The bilinear quad of (u, v): (column, row, fractional u, fractional v, whether all four
    taps lie inside a w x h image)."""
    u0 = math.floor(u)
    v0 = math.floor(v)
    iu = int(u0)
    iv = int(v0)
    return iu, iv, u - u0, v - v0, iu >= 0 and iv >= 0 and iu + 1 < w and iv + 1 < h


@_jit
def _tap(img, iu, iv, fu, fv, inside, u, v):
    """Bilinear read at a quad from `_corner` (the general `_bilinear` on the border)."""
    if not inside:
        return _bilinear(img, u, v)
    a = img[iv, iu] + fu * (img[iv, iu + 1] - img[iv, iu])
    b = img[iv + 1, iu] + fu * (img[iv + 1, iu + 1] - img[iv + 1, iu])
    return a + fv * (b - a)


@_jit
def _nearest(img, u, v):
    h, w = img.shape
    iu = int(math.floor(u + 0.5))
    iv = int(math.floor(v + 0.5))
    if iu < 0 or iv < 0 or iu >= w or iv >= h:
        return 0.0
    return float(img[iv, iu])


@_jit
def _depth_at(depth, qmin, qmax, rel_edge, u, v):
    """Depth at (u, v): bilinear where the four neighbours are valid and on one surface (spread
    within rel_edge of the smallest), else the nearest pixel's; 0 outside the image."""
    h, w = depth.shape
    if not (u >= 0.0 and v >= 0.0 and u <= w - 1 and v <= h - 1):
        return 0.0
    iu = int(math.floor(u))
    iv = int(math.floor(v))
    lo = qmin[iv, iu]
    hi = qmax[iv, iu]
    if lo > 0 and hi - lo <= rel_edge * lo:
        return _bilinear(depth, u, v)
    return _nearest(depth, u, v)


@_jit
def _move(x, y, z, inc, c, s):
    """Camera-t point -> camera-(t+1) point (X, Y, Z); in the body frame at t+1 it is
    (B1x, B1y) = (Z, -X)."""
    qx = z - inc[0]
    qy = -x - inc[1]
    return s * qx - c * qy, y, c * qx + s * qy


@_jit
def _robust(res, jac, n, floor, hess, grad):
    """Adds the Huber-weighted (k = 1.345 sigma) J^T W J / sigma^2 and J^T W r / sigma^2 of the
    first n rows to hess, grad; sigma is the residuals' 1.4826 MAD, floored. Returns sigma."""
    r = res[:n]
    med = np.median(r)
    sig = max(1.4826 * np.median(np.abs(r - med)), floor)
    inv2 = 1.0 / (sig * sig)
    for i in range(n):
        a = abs(r[i])
        wgt = min(1.0, HUBER_K * sig / max(a, 1e-12)) * inv2
        for p in range(3):
            grad[p] += wgt * jac[i, p] * r[i]
            for q in range(3):
                hess[p, q] += wgt * jac[i, p] * jac[i, q]
    return sig


@_jit
def planar_terms(x0, inc, fx, fy, cx, cy, width, height,
                 has_depth, depth1, qmin, qmax, rel_edge, smooth, gxd, gyd, max_depth_diff, depth_floor,
                 has_gray, gray1, gx1, gy1, i0, tex, gray_floor):
    """Gauss-Newton terms of one level at `inc`.

    Depth residual (has_depth): D1(pi(X1)) - Z1 for the points landing inside frame t+1 whose
    depth there agrees within max_depth_diff and whose landing pixel is on a smooth surface.
    Photometric residual (has_gray): I1(pi(X1)) - I0 for the textured points (tex), restricted to
    the depth-agreeing ones when frame t+1 has depth.

    Returns (hessian (3, 3), gradient (3,), points inside, inlier fraction, sigma_i, sigma_d,
    sel_d (N,) bool, sel_i (N,) bool); with fewer than 10 points inside, zeros."""
    n = x0.shape[0]
    hess = np.zeros((3, 3))
    grad = np.zeros(3)
    sel_d = np.zeros(n, np.bool_)
    sel_i = np.zeros(n, np.bool_)
    rd = np.empty(n)
    jd = np.empty((n, 3))
    ri = np.empty(n)
    ji = np.empty((n, 3))
    c = math.cos(inc[2])
    s = math.sin(inc[2])
    w1 = width - 1.0
    h1 = height - 1.0
    inside = 0
    n_has = 0
    n_agree = 0
    nd = 0
    ni = 0
    for i in range(n):
        X, Y, Z = _move(x0[i, 0], x0[i, 1], x0[i, 2], inc, c, s)
        if Z <= 1e-3:
            continue
        u = fx * X / Z + cx
        v = fy * Y / Z + cy
        if not (u >= 0.0 and v >= 0.0 and u <= w1 and v <= h1):
            continue
        inside += 1
        # d(B1x, B1y)/d(dx, dy, dyaw) = [[-c, -s, B1y], [s, -c, -B1x]]; camera x = -B1y, z = B1x.
        dxc0, dxc1, dxc2 = -s, c, Z
        dzc0, dzc1, dzc2 = -c, -s, -X
        xz = X / Z
        ju0 = fx * (dxc0 - xz * dzc0) / Z
        ju1 = fx * (dxc1 - xz * dzc1) / Z
        ju2 = fx * (dxc2 - xz * dzc2) / Z
        yz2 = -fy * Y / (Z * Z)
        jv0 = yz2 * dzc0
        jv1 = yz2 * dzc1
        jv2 = yz2 * dzc2
        use = True
        if has_depth:
            iu, iv, fu, fv, quad = _corner(u, v, depth1.shape[1], depth1.shape[0])
            dd = _depth_at(depth1, qmin, qmax, rel_edge, u, v)
            r = dd - Z
            agree = False
            if dd > 0:
                n_has += 1
                if abs(r) <= max_depth_diff:
                    agree = True
                    n_agree += 1
            use = agree
            if agree and _nearest(smooth, u, v) > 0:
                gu = _tap(gxd, iu, iv, fu, fv, quad, u, v)
                gv = _tap(gyd, iu, iv, fu, fv, quad, u, v)
                # minus d(Z1): Z1 = B1x moves by (-c, -s, B1y) = (dzc0, dzc1, dzc2)
                jd[nd, 0] = gu * ju0 + gv * jv0 - dzc0
                jd[nd, 1] = gu * ju1 + gv * jv1 - dzc1
                jd[nd, 2] = gu * ju2 + gv * jv2 - dzc2
                rd[nd] = r
                sel_d[i] = True
                nd += 1
        if has_gray and use and tex[i]:
            iu, iv, fu, fv, quad = _corner(u, v, gray1.shape[1], gray1.shape[0])
            gu = _tap(gx1, iu, iv, fu, fv, quad, u, v)
            gv = _tap(gy1, iu, iv, fu, fv, quad, u, v)
            ji[ni, 0] = gu * ju0 + gv * jv0
            ji[ni, 1] = gu * ju1 + gv * jv1
            ji[ni, 2] = gu * ju2 + gv * jv2
            ri[ni] = _tap(gray1, iu, iv, fu, fv, quad, u, v) - i0[i]
            sel_i[i] = True
            ni += 1
    sigma_d = 0.0
    sigma_i = 0.0
    if inside < 10:
        sel_d[:] = False
        sel_i[:] = False
        return hess, grad, inside, 0.0, 0.0, 0.0, sel_d, sel_i
    if nd >= 10:
        sigma_d = _robust(rd, jd, nd, depth_floor, hess, grad)
    else:
        sel_d[:] = False
    if ni >= 10:
        sigma_i = _robust(ri, ji, ni, gray_floor, hess, grad)
    else:
        sel_i[:] = False
    inlier = n_agree / max(1, n_has)
    return hess, grad, inside, inlier, sigma_i, sigma_d, sel_d, sel_i


@_jit
def _huber(r):
    a = abs(r)
    if a <= HUBER_K:
        return 0.5 * a * a
    return HUBER_K * a - 0.5 * HUBER_K * HUBER_K


@_jit
def planar_cost(x0, inc, fx, fy, cx, cy, width, height,
                depth1, qmin, qmax, rel_edge, sel_d, sigma_d,
                gray1, i0, sel_i, sigma_i, cap):
    """Huber cost at `inc` of the points and sigmas that `planar_terms` chose (sel_d / sel_i; an
    empty selection adds nothing); a point leaving frame t+1 or its depth image costs what a
    3-sigma residual costs, and no residual costs more than one of `cap` sigmas (math.inf: no
    cap; a finite cap makes the cost count the points that disagree rather than how far off
    they are)."""
    n = x0.shape[0]
    c = math.cos(inc[2])
    s = math.sin(inc[2])
    w1 = width - 1.0
    h1 = height - 1.0
    total = 0.0
    top = _huber(cap)  # inf for an infinite cap
    for i in range(n):
        if not (sel_d[i] or sel_i[i]):
            continue
        X, Y, Z = _move(x0[i, 0], x0[i, 1], x0[i, 2], inc, c, s)
        ok = Z > 1e-3
        u = 0.0
        v = 0.0
        if ok:
            u = fx * X / Z + cx
            v = fy * Y / Z + cy
            ok = u >= 0.0 and v >= 0.0 and u <= w1 and v <= h1
        if sel_d[i]:
            r = 3.0
            if ok:
                dd = _depth_at(depth1, qmin, qmax, rel_edge, u, v)
                if dd > 0:
                    r = (dd - Z) / sigma_d
            total += min(_huber(r), top)
        if sel_i[i]:
            r = 3.0
            if ok:
                r = (_bilinear(gray1, u, v) - i0[i]) / sigma_i
            total += min(_huber(r), top)
    return total


@_jit
def in_view(x0, inc, fx, fy, cx, cy, width, height):
    """(N,) bool: frame t's points that land inside frame t+1, in front of the camera, if the
    increment is `inc` (the projection and bounds of `planar_cost`)."""
    n = x0.shape[0]
    c = math.cos(inc[2])
    s = math.sin(inc[2])
    out = np.zeros(n, np.bool_)
    for i in range(n):
        X, Y, Z = _move(x0[i, 0], x0[i, 1], x0[i, 2], inc, c, s)
        if Z > 1e-3:
            u = fx * X / Z + cx
            v = fy * Y / Z + cy
            out[i] = u >= 0.0 and v >= 0.0 and u <= width - 1.0 and v <= height - 1.0
    return out


@_jit
def reproject_maps(depth, qmin, qmax, rel_edge, r, t, fx, fy, cx, cy, iterations, max_depth):
    """Where a virtual camera V sees frame t+1's surface: (map_u (H, W), map_v (H, W), depth_v
    (H, W) float32 metres, 0 = nothing seen), `r`, `t` mapping camera-(t+1) coordinates to V's.

    1. z-buffer splat of t+1's points into V at rounded pixels; 2. for each covered pixel,
    `iterations` fixed-point steps (back-project it at its depth, map it into t+1, re-read t+1's
    depth there); a pixel whose depth left its splat's surface (an occlusion edge) or exceeds
    max_depth is not seen. The maps give the sub-pixel position in t+1 to sample for each pixel
    of V: the surface point's where seen, the rotation-only homography elsewhere."""
    h, w = depth.shape
    zbuf = np.full((h, w), np.inf)
    for v in range(h):
        for u in range(w):
            d = depth[v, u]
            if d <= 0:
                continue
            x = (u - cx) / fx * d
            y = (v - cy) / fy * d
            xv = r[0, 0] * x + r[0, 1] * y + r[0, 2] * d + t[0]
            yv = r[1, 0] * x + r[1, 1] * y + r[1, 2] * d + t[1]
            zv = r[2, 0] * x + r[2, 1] * y + r[2, 2] * d + t[2]
            if zv <= 1e-3:
                continue
            ui = int(np.rint(fx * xv / zv + cx))
            vi = int(np.rint(fy * yv / zv + cy))
            if 0 <= ui < w and 0 <= vi < h and zv < zbuf[vi, ui]:
                zbuf[vi, ui] = zv
    map_u = np.empty((h, w), np.float32)
    map_v = np.empty((h, w), np.float32)
    depth_v = np.zeros((h, w), np.float32)
    for v in range(h):
        for u in range(w):
            ru = (u - cx) / fx
            rv = (v - cy) / fy
            # the rotation-only homography: K R^T K^-1 (u, v, 1)
            hx = r[0, 0] * ru + r[1, 0] * rv + r[2, 0]
            hy = r[0, 1] * ru + r[1, 1] * rv + r[2, 1]
            hz = r[0, 2] * ru + r[1, 2] * rv + r[2, 2]
            if abs(hz) <= 1e-9:
                hz = 1e-9
            map_u[v, u] = fx * hx / hz + cx
            map_v[v, u] = fy * hy / hz + cy
            z_splat = zbuf[v, u]
            if not np.isfinite(z_splat):
                continue
            z = z_splat
            p1u = -10.0
            p1v = -10.0
            for _ in range(max(1, iterations)):
                # R^T (X_v - t): the point in camera t+1
                ax = ru * z - t[0]
                ay = rv * z - t[1]
                az = z - t[2]
                x1 = r[0, 0] * ax + r[1, 0] * ay + r[2, 0] * az
                y1 = r[0, 1] * ax + r[1, 1] * ay + r[2, 1] * az
                z1 = r[0, 2] * ax + r[1, 2] * ay + r[2, 2] * az
                if z1 > 1e-3:
                    p1u = fx * x1 / z1 + cx
                    p1v = fy * y1 / z1 + cy
                else:
                    p1u = -10.0
                    p1v = -10.0
                d1 = _depth_at(depth, qmin, qmax, rel_edge, p1u, p1v)
                if d1 > 0:
                    z = d1 * ((p1u - cx) / fx * r[2, 0] + (p1v - cy) / fy * r[2, 1] + r[2, 2]) + t[2]
                else:
                    z = 0.0
            if z > 1e-3 and abs(z - z_splat) <= 0.02 + 0.02 * z_splat and z <= max_depth:
                depth_v[v, u] = z
                map_u[v, u] = p1u
                map_v[v, u] = p1v
    return map_u, map_v, depth_v
