"""Compiled (numba) kernels of the per-frame probe update and the offline unwrap.

Each kernel fuses what the NumPy reference does in a dozen or more array calls of 10-50 us
each into one loop over the texels: at 256 x 128 texels the per-call overhead, not the
arithmetic, was the cost. The NumPy implementations stay the reference (``unwrap``,
``capture``, ``formats``) and the tests compare the two on real data.

Kernels are compiled on first use and cached on disk (``cache=True``: ``__pycache__`` beside
this file, or numba's user-wide cache where that is not writable); :func:`warm_up` compiles
them all ahead of a timed loop.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

_JIT = dict(cache=True, fastmath=False, nogil=True)


@njit(**_JIT)
def _floor_int(v):
    """floor(v) as an int (math.floor goes through a libm call: slower per texel)."""
    i = int(v)
    return i - 1 if v < i else i


@njit(**_JIT)
def _upsample_taps(n, k):
    """(n,) int left source taps and (n,) float32 fractions of an integer-factor ``k``
    INTER_LINEAR upsampling, output texel x at source coordinate (x + k + 0.5) / k - 0.5."""
    x0 = np.empty(n, np.int64)
    f = np.empty(n, np.float32)
    for x in range(n):
        sx = (x + k + 0.5) / k - 0.5
        x0[x] = _floor_int(sx)
        f[x] = sx - x0[x]
    return x0, f


@njit(**_JIT)
def _lerp2(a, y0, x0, fx, fy):
    """Bilinear value of the plane ``a`` between rows y0, y0 + 1 and columns x0, x0 + 1
    (NaN taps give NaN: invalid texels stay invalid)."""
    top = a[y0, x0] + fx * (a[y0, x0 + 1] - a[y0, x0])
    bot = a[y0 + 1, x0] + fx * (a[y0 + 1, x0 + 1] - a[y0 + 1, x0])
    return top + fy * (bot - top)


# --- inverse unwrap through the reflection table (undistorted camera) -----------------------


@njit(**_JIT)
def _solve_one(dx, dy, dz, xg, R, c, r, v0, ab, K):
    """Frame pixel (u, v) and ok of one direction (dx, dy, dz) in M: the table solve of
    :func:`probelit.probe.unwrap.direction_to_pixel_rows` for one direction, in float64.
    ``xg``: the continuous table index of gamma, acos(v0 . d) (N - 1) / pi (computed outside:
    NumPy's vectorised arccos costs a tenth of a scalar acos per texel). ``R`` (3, 3) M -> C, ``c`` (3,) ball centre in C (m), ``r`` radius (m), ``v0`` (3,) unit
    centre -> camera in C, ``ab`` (2, N) table rows a, b over gamma in [0, pi], ``K`` (3, 3)."""
    Dx = R[0, 0] * dx + R[0, 1] * dy + R[0, 2] * dz
    Dy = R[1, 0] * dx + R[1, 1] * dy + R[1, 2] * dz
    Dz = R[2, 0] * dx + R[2, 1] * dy + R[2, 2] * dz
    n = ab.shape[1]
    i0 = min(int(xg), n - 2)
    f = xg - i0
    a = ab[0, i0] + f * (ab[0, i0 + 1] - ab[0, i0])
    b = ab[1, i0] + f * (ab[1, i0 + 1] - ab[1, i0])
    if not math.isfinite(a):
        return math.nan, math.nan, False
    ra, rb = r * a, r * b
    px = c[0] + ra * Dx + rb * v0[0]
    py = c[1] + ra * Dy + rb * v0[1]
    pz = c[2] + ra * Dz + rb * v0[2]
    iz = 1.0 / pz
    u = (K[0, 0] * px + K[0, 1] * py) * iz + K[0, 2]
    v = K[1, 1] * py * iz + K[1, 2]
    return u, v, True


@njit(**_JIT)
def _fixed_point(mx, my, m1, m2, taps, y, x):
    """Write texel (y, x) of map (mx, my) in cv2's CV_16SC2 form: integer pixel and 1/32-pixel
    fraction index, coordinates rounded to the nearest 1/32 (half to even, as cv2's cvRound);
    and its taps bits 1, 2, 4, 8 (top-left, top-right, bottom-left, bottom-right with non-zero
    bilinear weight)."""
    ix = int(np.rint(mx * np.float32(32.0)))
    iy = int(np.rint(my * np.float32(32.0)))
    m1[y, x, 0] = ix >> 5
    m1[y, x, 1] = iy >> 5
    m2[y, x] = ((iy & 31) << 5) | (ix & 31)
    fx, fy = (ix & 31) > 0, (iy & 31) > 0
    b = 1 + 2 * fx + 4 * fy + 8 * (fx and fy)
    taps[y, x, 0] = b
    taps[y, x, 1] = b
    taps[y, x, 2] = b


@njit(**_JIT)
def reference_density(v0_m, eps, R, c, r, v0_c, ab, K):
    """Frame pixels per steradian at the ball's camera-facing point ``v0_m`` (3,) (unit, M): the
    Jacobian determinant of the table solve by central differences of step ``eps`` (radians)
    along two unit vectors perpendicular to it (as unwrap.perpendicular_basis)."""
    x, y, z = v0_m[0], v0_m[1], v0_m[2]
    if abs(x) < 0.9:
        e1 = np.array([0.0, z, -y])
    else:
        e1 = np.array([-z, 0.0, x])
    e1 /= math.sqrt(e1[0] ** 2 + e1[1] ** 2 + e1[2] ** 2)
    e2 = np.array([y * e1[2] - z * e1[1], z * e1[0] - x * e1[2], x * e1[1] - y * e1[0]])
    u = np.empty(4)
    v = np.empty(4)
    n = ab.shape[1]
    for i in range(4):
        e = e1 if i < 2 else e2
        sgn = 1.0 if i % 2 == 0 else -1.0
        d = v0_m + sgn * eps * e
        xg = math.acos(min(max(d[0] * x + d[1] * y + d[2] * z, -1.0), 1.0)) * ((n - 1) / math.pi)
        u[i], v[i], _ = _solve_one(d[0], d[1], d[2], xg, R, c, r, v0_c, ab, K)
    return abs((u[0] - u[1]) * (v[2] - v[3]) - (v[0] - v[1]) * (u[2] - u[3])) / (4 * eps * eps)


@njit(**_JIT)
def equirect_maps_kernel(low_rows, xg_low, hp, wp, full_rows, xg_full, cos_gamma, H, W, k, omega_low, R, c, r, v0_c, ab, K,
                         cam_w, cam_h, density_ref, c_max, c_min, c_rim, refine_band, use_max, use_min):
    """Fused :func:`probelit.probe.unwrap.equirect_maps` (undistorted camera, ``lowres`` k > 1).

    ``low_rows`` (3, hp * wp) float32 directions of the low-res grid padded by 2 texels;
    ``full_rows`` (3, H * W) float32 full-res directions; ``xg_low`` (hp * wp,) and ``xg_full``
    (H * W,) their gamma table indices (:func:`_solve_one`); ``cos_gamma`` (H, W) float32
    cosine of gamma of the full-res texels; ``omega_low`` (hp - 2, wp - 2) texel
    solid angles; ``density_ref`` frame pixels per steradian; cosine limits ``c_max``/``c_min``
    (applied where ``use_max``/``use_min``) and ``c_rim`` (full-res solve between c_max and
    c_rim where ``refine_band``). Returns map_xy (H, W, 2) float32 (-1 where invalid), valid
    (H, W) bool, confidence (H, W) float32 (0 where invalid), and
    the box (4,) float64: min x, min y, max x, max y of the valid texels' pixels (NaN if none),
    and cv2's fixed-point form of the map (what cv2.convertMaps(map_xy, None, CV_16SC2) gives):
    map1 (H, W, 2) int16, map2 (H, W) uint16, with the sampler's taps (H, W, 3) uint8
    (:class:`probelit.probe.capture.BallSampler`).
    """
    n_low = hp * wp
    u = np.empty(n_low)
    v = np.empty(n_low)
    ok = np.empty(n_low, np.bool_)
    for i in range(n_low):
        uu, vv, o = _solve_one(float(low_rows[0, i]), float(low_rows[1, i]), float(low_rows[2, i]),
                               float(xg_low[i]), R, c, r, v0_c, ab, K)
        u[i], v[i] = uu, vv
        ok[i] = o and uu >= 0.0 and uu <= cam_w - 1 and vv >= 0.0 and vv <= cam_h - 1
    # Low-res map and confidence of the 1-padded grid (hp - 2, wp - 2): NaN where the texel or a
    # neighbour of its central-difference stencil is not valid (as _low_res_maps).
    hq, wq = hp - 2, wp - 2
    xl = np.empty((hq, wq), np.float32)
    yl = np.empty((hq, wq), np.float32)
    cl = np.empty((hq, wq), np.float32)
    lo_x = lo_y = math.inf
    hi_x = hi_y = -math.inf
    s = 0.25 / max(density_ref, 1e-12)
    for i in range(hq):
        for j in range(wq):
            q = (i + 1) * wp + (j + 1)
            if ok[q] and ok[q + 1] and ok[q - 1] and ok[q + wp] and ok[q - wp]:
                dux, dvx = u[q + 1] - u[q - 1], v[q + 1] - v[q - 1]
                duy, dvy = u[q + wp] - u[q - wp], v[q + wp] - v[q - wp]
                det = abs(dux * dvy - dvx * duy) * s
                xl[i, j], yl[i, j] = u[q], v[q]
                cl[i, j] = min(det / omega_low[i, j], 1.0)
                lo_x, lo_y = min(lo_x, u[q]), min(lo_y, v[q])
                hi_x, hi_y = max(hi_x, u[q]), max(hi_y, v[q])
            else:
                xl[i, j] = yl[i, j] = cl[i, j] = np.float32(np.nan)
    xy = np.full((H, W, 2), np.float32(-1.0))
    cf = np.zeros((H, W), np.float32)
    valid = np.zeros((H, W), np.bool_)
    m1 = np.full((H, W, 2), np.int16(-1))  # cv2's fixed-point form of xy, as cv2.convertMaps
    m2 = np.zeros((H, W), np.uint16)
    taps = np.ones((H, W, 3), np.uint8)  # bit 1 as cv2.convertMaps gives invalid texels (fraction 0)
    # Bilinear upsampling as cv2.resize INTER_LINEAR: full-res texel x sits at x + k of the
    # upsampled padded grid, source coordinate (x + k + 0.5) / k - 0.5 (never at an edge).
    # Separable: per-column taps once (a floor per texel costs more than the lerps).
    x0s, fxs = _upsample_taps(W, k)
    y0s, fys = _upsample_taps(H, k)
    for y in range(H):
        y0, fy = y0s[y], fys[y]
        for x in range(W):
            cos_g = cos_gamma[y, x]
            if (use_max and not cos_g > c_max) or (use_min and not cos_g < c_min):
                continue  # the caller's cones: invalid whatever the ball shows
            x0, fx = x0s[x], fxs[x]
            mx = _lerp2(xl, y0, x0, fx, fy)
            if not math.isfinite(mx):
                continue  # interpolates an invalid low-res texel
            if refine_band and cos_g < c_rim and cos_g > c_max:
                # Near the rim the map bends too fast to interpolate: solve this texel itself.
                t = y * W + x
                bu, bv, o = _solve_one(float(full_rows[0, t]), float(full_rows[1, t]), float(full_rows[2, t]),
                                       float(xg_full[t]), R, c, r, v0_c, ab, K)
                if not o:
                    continue
                mx, my = np.float32(bu), np.float32(bv)
                lo_x, lo_y = min(lo_x, bu), min(lo_y, bv)
                hi_x, hi_y = max(hi_x, bu), max(hi_y, bv)
            else:
                my = _lerp2(yl, y0, x0, fx, fy)
            valid[y, x] = True
            xy[y, x, 0], xy[y, x, 1] = mx, my
            cf[y, x] = _lerp2(cl, y0, x0, fx, fy)
            _fixed_point(mx, my, m1, m2, taps, y, x)
    box = np.array([lo_x, lo_y, hi_x, hi_y])
    if not lo_x <= hi_x:
        box[:] = np.nan
    return xy, valid, cf, box, m1, m2, taps


# --- offline unwrap: one remap with the blind spot zeroed ---------------------------------


@njit(**_JIT)
def remap_rgb_kernel(src, idx, fx, fy, out):
    """Bilinear remap of ``src`` (Hs, Ws, 3) float32 into ``out`` (h, w, 3) float32: texel t
    reads the 2 x 2 block whose top-left pixel has flat index ``idx[t]`` (h * w,) int32 (-1: the
    texel is 0) with fractions ``fx``, ``fy`` (h * w,) float32. The blocks lie inside ``src``."""
    ws = src.shape[1]
    s = src.reshape(-1, 3)
    o = out.reshape(-1, 3)
    for t in range(idx.shape[0]):
        _remap_texel(s, ws, idx, fx, fy, o, t)
    return out


@njit(inline="always")
def _remap_texel(s, ws, idx, fx, fy, o, t):
    i = idx[t]
    if i < 0:
        o[t, 0] = 0.0
        o[t, 1] = 0.0
        o[t, 2] = 0.0
        return
    ax, ay = fx[t], fy[t]
    for ch in range(3):
        top = s[i, ch] + ax * (s[i + 1, ch] - s[i, ch])
        bot = s[i + ws, ch] + ax * (s[i + ws + 1, ch] - s[i + ws, ch])
        o[t, ch] = top + ay * (bot - top)


@njit(parallel=True, **_JIT)
def remap_rgb_kernel_threads(src, idx, fx, fy, out):
    """:func:`remap_rgb_kernel` over numba's threads (all CPUs): the offline unwrap of one
    large photo, where the wall time is what a user waits for. Same result, to the bit."""
    ws = src.shape[1]
    s = src.reshape(-1, 3)
    o = out.reshape(-1, 3)
    n = idx.shape[0]
    chunk = 4096
    for c in prange((n + chunk - 1) // chunk):
        for t in range(c * chunk, min(n, (c + 1) * chunk)):
            _remap_texel(s, ws, idx, fx, fy, o, t)
    return out


def warm_up() -> None:
    """Compile (or load from the cache) every kernel of this module through the code that calls
    it, on small inputs (so with the very argument types of real calls: read-only cached grids
    included), so that the first real call does not pay for it."""
    from probelit.core.types import Camera, Pose
    from probelit.probe.formats import convert
    from probelit.probe.unwrap import BallView, equirect_maps

    cam = Camera.from_fov(64, 48, 60)
    pose = Pose.look_at((0.3, -0.35, 0.35), (0.0, 0.05, 0.03))
    view = BallView(cam, pose.R, pose.to_camera([0.0, 0.11, 0.035]), 0.025, np.ones(3))
    equirect_maps(view, 32, 16, 4, max_gamma_deg=170.0, min_gamma_deg=8.0)
    equirect_maps(view, 32, 16, 4)
    convert(np.ones((16, 16, 3), np.float32), "ball", "equirect", 32)
