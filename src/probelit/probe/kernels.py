"""Compiled (numba) kernels of the per-frame probe update and the offline unwrap.

Each kernel fuses what the NumPy reference does in a dozen or more array calls of 10-50 us
each into one loop over the texels: at 256 x 128 texels the per-call overhead, not the
arithmetic, was the cost. The NumPy implementations stay the reference (``unwrap``,
``capture``, ``formats``) and the tests compare the two on real data.

Kernels are compiled on first use and cached on disk (``cache=True``: ``__pycache__`` beside
this file, or numba's user-wide cache where that is not writable); :func:`warm_up` compiles
them all ahead of a timed loop, those of :mod:`probelit.probe.recovery_kernels` (the
clipped-energy recovery) included.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from numba import njit, prange

_JIT = dict(cache=True, fastmath=False, nogil=True)

# _U: where a kernel indexes with a value it loaded or computed (a table's tap, a texel's
# pixel), the index is made unsigned once it is known to be in range: numba wraps a negative
# signed index on every access it cannot prove non-negative, which in the inner loops cost as
# much as the arithmetic.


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


# --- inverse unwrap through the reflection table (undistorted camera) -----------------------


@njit(**_JIT)
def _solve_one(dx, dy, dz, xg, R, c, r, v0, ab, K):
    """Frame pixel (u, v) and ok of one direction (dx, dy, dz) in M: the table solve of
    :func:`probelit.probe.unwrap.direction_to_pixel_rows` for one direction, in float64.
    ``xg``: the continuous table index of gamma, acos(v0 . d) (N - 1) / pi (computed outside:
    NumPy's vectorised arccos costs a tenth of a scalar acos per texel). ``R`` (3, 3) M -> C, ``c`` (3,) ball centre in C (m), ``r`` radius (m), ``v0`` (3,) unit
    centre -> camera in C, ``ab`` (2, N) table rows a, b over gamma in [0, pi], ``K`` (3, 3)."""
    return _solve_view(dx, dy, dz, xg, R[0, 0], R[0, 1], R[0, 2], R[1, 0], R[1, 1], R[1, 2], R[2, 0], R[2, 1],
                       R[2, 2], c[0], c[1], c[2], r, v0[0], v0[1], v0[2], ab, K[0, 0], K[0, 1], K[0, 2], K[1, 1],
                       K[1, 2])


@njit(**_JIT)
def _view_scalars(R, c, v0, K):
    """The view's numbers :func:`_solve_view` takes, as scalars: R row by row, c, v0 and
    K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2] (20 floats)."""
    return (R[0, 0], R[0, 1], R[0, 2], R[1, 0], R[1, 1], R[1, 2], R[2, 0], R[2, 1], R[2, 2], c[0], c[1], c[2],
            v0[0], v0[1], v0[2], K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2])


@njit(**_JIT)
def _solve_view(dx, dy, dz, xg, R00, R01, R02, R10, R11, R12, R20, R21, R22, c0, c1, c2, r, v00, v01, v02, ab,
                K00, K01, K02, K11, K12):
    """:func:`_solve_one` with the view's arrays as scalars (the same arithmetic): a loop that
    solves many texels keeps them in registers (the stores into its output arrays would
    otherwise make the compiler load them again for every texel)."""
    Dx = R00 * dx + R01 * dy + R02 * dz
    Dy = R10 * dx + R11 * dy + R12 * dz
    Dz = R20 * dx + R21 * dy + R22 * dz
    n = ab.shape[1]
    i0 = min(int(xg), n - 2)
    f = xg - i0
    u0, u1, r0, r1 = np.uint64(i0), np.uint64(i0 + 1), np.uint64(0), np.uint64(1)  # (unsigned: see _U)
    a = ab[r0, u0] + f * (ab[r0, u1] - ab[r0, u0])
    b = ab[r1, u0] + f * (ab[r1, u1] - ab[r1, u0])
    if not math.isfinite(a):
        return math.nan, math.nan, False
    ra, rb = r * a, r * b
    px = c0 + ra * Dx + rb * v00
    py = c1 + ra * Dy + rb * v01
    pz = c2 + ra * Dz + rb * v02
    iz = 1.0 / pz
    u = (K00 * px + K01 * py) * iz + K02
    v = K11 * py * iz + K12
    return u, v, True


@njit(**_JIT)
def _fixed_point(mx, my, m1, m2, y, x):
    """Write texel (y, x) of map (mx, my) in cv2's CV_16SC2 form: integer pixel and 1/32-pixel
    fraction index, coordinates rounded to the nearest 1/32 (half to even, as cv2's cvRound)."""
    ix = int(np.rint(mx * np.float32(32.0)))
    iy = int(np.rint(my * np.float32(32.0)))
    m1[y, x, 0] = ix >> 5
    m1[y, x, 1] = iy >> 5
    m2[y, x] = ((iy & 31) << 5) | (ix & 31)


@njit(**_JIT)
def blend_table_rows(planes, j, w):
    """(P, N) float64 ``(1 - w) planes[:, j] + w planes[:, j + 1]`` of ``planes`` (P, M, N)
    float64, j < M - 1: :func:`probelit.probe.unwrap._table_row_planes`' blend of two reflection table
    rows, as NumPy evaluates it (the same two products and sum per element), in one call."""
    n_p, n = planes.shape[0], planes.shape[2]
    out = np.empty((n_p, n))
    a = 1.0 - w
    for k in range(n_p):
        for i in range(n):
            out[k, i] = a * planes[k, j, i] + w * planes[k, j + 1, i]
    return out


@njit(**_JIT)
def last_index_at_least(q, scale, level):
    """The last index i of ``q`` (N,) float64 with q[i] * scale >= level (NaN: no), -1 if none."""
    for i in range(q.shape[0] - 1, -1, -1):
        if q[i] * scale >= level:
            return i
    return -1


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
                         cam_w, cam_h, view_dir_m, eps, c_max, c_min, c_rim, refine_band, use_max, use_min, write_xy):
    """Fused :func:`probelit.probe.unwrap.equirect_maps` (undistorted camera, ``lowres`` k > 1).

    ``low_rows`` (3, hp * wp) float32 directions of the low-res grid padded by 2 texels;
    ``full_rows`` (3, H * W) float32 full-res directions; ``xg_low`` (hp * wp,) and ``xg_full``
    (H * W,) their gamma table indices (:func:`_solve_one`; NumPy's vectorised arccos costs a
    tenth of a scalar acos per texel); ``cos_gamma`` (H, W) float32 cosine of gamma of the
    full-res texels; ``omega_low`` (hp - 2, wp - 2) texel
    solid angles; ``view_dir_m`` (3,) float64 and ``eps``: :func:`reference_density`'s (the
    density the confidence is relative to, frame pixels per steradian); cosine limits ``c_max``/``c_min``
    (applied where ``use_max``/``use_min``) and ``c_rim`` (full-res solve between c_max and
    c_rim where ``refine_band``). Returns map_xy (H, W, 2) float32 (-1 where invalid; a
    (1, 1, 2) placeholder unless ``write_xy``: the fixed-point form below serves remap), valid
    (H, W) bool, confidence (H, W) float32 (0 where invalid), and
    the box (4,) float64: min x, min y, max x, max y of the valid texels' pixels (NaN if none),
    and cv2's fixed-point form of the map (what cv2.convertMaps(map_xy, None, CV_16SC2) gives):
    map1 (H, W, 2) int16, map2 (H, W) uint16 (:class:`probelit.probe.capture.BallSampler`).
    """
    density_ref = reference_density(view_dir_m, eps, R, c, r, v0_c, ab, K)  # (here: one call less)
    n_low = hp * wp
    # (the view's numbers as scalars, once: see _solve_view; 4 % faster)
    R00, R01, R02, R10, R11, R12, R20, R21, R22, c0, c1, c2, v00, v01, v02, K00, K01, K02, K11, K12 = \
        _view_scalars(R, c, v0_c, K)
    u = np.empty(n_low)
    v = np.empty(n_low)
    ok = np.empty(n_low, np.bool_)
    for i in range(n_low):
        uu, vv, o = _solve_view(float(low_rows[0, i]), float(low_rows[1, i]), float(low_rows[2, i]), float(xg_low[i]),
                                R00, R01, R02, R10, R11, R12, R20, R21, R22, c0, c1, c2, r, v00, v01, v02, ab,
                                K00, K01, K02, K11, K12)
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
    # Every texel is written below, valid or not (no separate initialising passes).
    xy = np.empty((H, W, 2) if write_xy else (1, 1, 2), np.float32)  # (not written unless asked)
    cf = np.empty((H, W), np.float32)
    valid = np.empty((H, W), np.bool_)
    m1 = np.empty((H, W, 2), np.int16)  # cv2's fixed-point form of xy, as cv2.convertMaps
    m2 = np.empty((H, W), np.uint16)
    # Bilinear upsampling as cv2.resize INTER_LINEAR: full-res texel x sits at x + k of the
    # upsampled padded grid, source coordinate (x + k + 0.5) / k - 0.5 (never at an edge).
    # Separable: per-column taps once (a floor per texel costs more than the lerps).
    x0s, fxs = _upsample_taps(W, k)
    y0s, fys = _upsample_taps(H, k)
    # Each output row interpolates the same two low-res rows: blend them once per row (then a
    # texel is one lerp per plane instead of three).
    rx = np.empty(wq, np.float32)
    ry = np.empty(wq, np.float32)
    rc = np.empty(wq, np.float32)
    for y in range(H):
        y0, fy = y0s[y], fys[y]
        ya, yb = np.uint64(y0), np.uint64(y0 + 1)  # (unsigned: see _U)
        for j in range(wq):
            rx[j] = xl[ya, j] + fy * (xl[yb, j] - xl[ya, j])
            ry[j] = yl[ya, j] + fy * (yl[yb, j] - yl[ya, j])
            rc[j] = cl[ya, j] + fy * (cl[yb, j] - cl[ya, j])
        for x in range(W):
            ok = False
            cos_g = cos_gamma[y, x]
            x0, fx = np.uint64(x0s[x]), fxs[x]
            x1 = x0 + np.uint64(1)
            mx = my = np.float32(0.0)
            # the caller's cones first: invalid whatever the ball shows
            if not ((use_max and not cos_g > c_max) or (use_min and not cos_g < c_min)):
                mx = rx[x0] + fx * (rx[x1] - rx[x0])
                ok = math.isfinite(mx)  # NaN: interpolates an invalid low-res texel
                if ok and refine_band and cos_g < c_rim and cos_g > c_max:
                    # Near the rim the map bends too fast to interpolate: solve this texel itself.
                    t = np.uint64(y * W + x)
                    bu, bv, ok = _solve_view(float(full_rows[0, t]), float(full_rows[1, t]), float(full_rows[2, t]),
                                             float(xg_full[t]), R00, R01, R02, R10, R11, R12, R20, R21, R22, c0,
                                             c1, c2, r, v00, v01, v02, ab, K00, K01, K02, K11, K12)
                    if ok:
                        mx, my = np.float32(bu), np.float32(bv)
                        lo_x, lo_y = min(lo_x, bu), min(lo_y, bv)
                        hi_x, hi_y = max(hi_x, bu), max(hi_y, bv)
                elif ok:
                    my = ry[x0] + fx * (ry[x1] - ry[x0])
            valid[y, x] = ok
            if ok:
                if write_xy:
                    xy[y, x, 0], xy[y, x, 1] = mx, my
                cf[y, x] = rc[x0] + fx * (rc[x1] - rc[x0])
                _fixed_point(mx, my, m1, m2, y, x)
            else:  # as cv2.convertMaps gives (-1, -1): fraction 0
                if write_xy:
                    xy[y, x, 0] = xy[y, x, 1] = np.float32(-1.0)
                cf[y, x] = np.float32(0.0)
                m1[y, x, 0] = m1[y, x, 1] = np.int16(-1)
                m2[y, x] = np.uint16(0)
    box = np.array([lo_x, lo_y, hi_x, hi_y])
    if not lo_x <= hi_x:
        box[:] = np.nan
    return xy, valid, cf, box, m1, m2, density_ref


# --- offline unwrap: one remap with the blind spot zeroed ---------------------------------


@njit(**_JIT)
def remap_rgb_kernel(src, idx, fx, fy, out):
    """Bilinear remap of ``src`` (Hs, Ws, 3) float32 into ``out`` (h, w, 3) float32: texel t
    reads the 2 x 2 block whose top-left pixel has flat index ``idx[t]`` (h * w,) int32 (-1: the
    texel is 0) with fractions ``fx``, ``fy`` (h * w,) float32. The blocks lie inside ``src``."""
    _remap_range(src.reshape(-1), src.shape[1], idx, fx, fy, out.reshape(-1), 0, idx.shape[0])
    return out


@njit(cache=True, nogil=True, fastmath={"contract"})
def _remap_range(s, ws, idx, fx, fy, o, t0, t1):
    """Texels t0..t1-1 of :func:`remap_rgb_kernel` (flat ``s``, ``o``). Fused multiply-adds
    (``contract``): 1.86 -> 1.52 ms for a 1024 x 512 map on one core. The offline remap has no
    bit-exact reference to keep (cv2's weights are 1/32 steps), and both kernels share this
    body, so the threaded one still equals the serial one to the bit."""
    for t in range(t0, t1):
        _remap_texel(s, ws, idx, fx, fy, o, t)


@njit(inline="always")
def _remap_texel(s, ws, idx, fx, fy, o, t):
    # s, o flat (n * 3,); the block's taps unsigned once idx[t] >= 0 is known (see _U):
    # 2.2 -> 1.7 ms for a 1024 x 512 map on one core, the same result to the bit.
    i = idx[t]
    ot = np.uint64(t) * np.uint64(3)
    if i < 0:
        o[ot] = 0.0
        o[ot + np.uint64(1)] = 0.0
        o[ot + np.uint64(2)] = 0.0
        return
    a = np.uint64(i) * np.uint64(3)
    b = a + np.uint64(3) * np.uint64(ws)
    ax, ay = fx[t], fy[t]
    for ch in range(3):
        c = np.uint64(ch)
        top = s[a + c] + ax * (s[a + np.uint64(3) + c] - s[a + c])
        bot = s[b + c] + ax * (s[b + np.uint64(3) + c] - s[b + c])
        o[ot + c] = top + ay * (bot - top)


@njit(parallel=True, **_JIT)
def remap_rgb_kernel_threads(src, idx, fx, fy, out):
    """:func:`remap_rgb_kernel` over numba's threads (all CPUs): the offline unwrap of one
    large photo, where the wall time is what a user waits for. Same result, to the bit. (On one
    thread the parallel launch costs about 0.3 ms: use :func:`remap_rgb_kernel` there.)"""
    ws = src.shape[1]
    s = src.reshape(-1)
    o = out.reshape(-1)
    n = idx.shape[0]
    chunk = 4096
    for c in prange((n + chunk - 1) // chunk):
        _remap_range(s, ws, idx, fx, fy, o, c * chunk, min(n, (c + 1) * chunk))
    return out


# --- ball outline: edge search and sharpness ------------------------------------------------


@njit(**_JIT)
def outline_normals(outline):
    """(n, 2) unit outward normals of a closed polygon (n, 2): the perpendicular of the central
    difference at each vertex, turned away from the vertices' mean (as
    :func:`probelit.probe.extract._outline_normals`)."""
    n = outline.shape[0]
    mx = my = 0.0
    for i in range(n):
        mx += outline[i, 0]
        my += outline[i, 1]
    mx /= n
    my /= n
    out = np.empty((n, 2))
    for i in range(n):
        nx_, pv = (i + 1) % n, (i - 1) % n
        tx, ty = outline[nx_, 0] - outline[pv, 0], outline[nx_, 1] - outline[pv, 1]
        ax, ay = ty, -tx
        norm = math.sqrt(ax * ax + ay * ay) + 1e-12
        ax, ay = ax / norm, ay / norm
        if ax * (outline[i, 0] - mx) + ay * (outline[i, 1] - my) < 0:
            ax, ay = -ax, -ay
        out[i, 0], out[i, 1] = ax, ay
    return out


@njit(**_JIT)
def outline_in_frame(ct, rt, e1, e2, cos_t, sin_t, K, width, height):
    """The ball's outline as :func:`probelit.probe.extract.sphere_outline_px` gives it for an
    undistorted camera ``K`` (3, 3) (the same arithmetic: points ct + (rt cos t) e1 +
    (rt sin t) e2 in C of the tangent circle, ``cos_t``, ``sin_t`` (n, 1), projected), with
    the points inside the ``width`` x ``height`` frame and the smallest and largest (x, y)
    (NaN where a coordinate is NaN, as NumPy's min and max). Returns outline (n, 2), inside
    (n,) bool, lo (2,), hi (2,)."""
    n = cos_t.shape[0]
    out = np.empty((n, 2))
    inside = np.empty(n, np.bool_)
    lo = np.empty(2)
    hi = np.empty(2)
    k00, k01, k02, k11, k12 = K[0, 0], K[0, 1], K[0, 2], K[1, 1], K[1, 2]
    for i in range(n):
        a, b = rt * cos_t[i, 0], rt * sin_t[i, 0]
        px = ct[0] + a * e1[0] + b * e2[0]
        py = ct[1] + a * e1[1] + b * e2[1]
        pz = ct[2] + a * e1[2] + b * e2[2]
        x = k00 * px / pz + k01 * py / pz + k02
        y = k11 * py / pz + k12
        out[i, 0], out[i, 1] = x, y
        inside[i] = x >= 0 and x <= width - 1 and y >= 0 and y <= height - 1
        for j in range(2):
            v = out[i, j]
            if i == 0 or math.isnan(v):
                lo[j] = hi[j] = v
            elif not math.isnan(lo[j]):
                lo[j] = min(lo[j], v)
                hi[j] = max(hi[j], v)
    return out, inside, lo, hi


@njit(**_JIT)
def _reflect101(i, n):
    """Index ``i`` folded into 0..n-1 as OpenCV's BORDER_REFLECT_101 (no edge repeat)."""
    if n == 1:
        return 0
    while i < 0 or i >= n:
        i = -i if i < 0 else 2 * n - 2 - i
    return i


@njit(**_JIT)
def roi_gray_gradients(frame, x0, y0, x1, y1, gauss, white):
    """The smoothed luminance of the frame region [y0, y1) x [x0, x1) of ``frame`` (H, W, 3)
    float32 and its gradients, as locate_probe builds them with OpenCV: Rec. 709 luminance
    clipped at ``white``, a separable Gaussian of taps ``gauss`` (k,) (cv2.getGaussianKernel), then 3 x 3 Sobel
    derivatives scaled by 1/8, all with BORDER_REFLECT_101 (through padded copies, so that the
    loops have no border tests). ``frame`` C-contiguous. Returns gray, gx, gy (h, w) float32."""
    h, w = y1 - y0, x1 - x0
    k = gauss.shape[0]
    r = k // 2
    # luminance, padded by r columns (reflected) for the horizontal pass
    lum = np.empty((h, w + 2 * r), np.float32)
    W = frame.shape[1]
    ff = frame.reshape(-1)  # (flat, unsigned: see _U; the border columns copied after each row)
    cr, cg, cb, wh = np.float32(0.2126), np.float32(0.7152), np.float32(0.0722), np.float32(white)
    for y in range(h):
        rowbase = np.uint64(((y0 + y) * W + x0) * 3)
        for x in range(w):
            o = rowbase + np.uint64(3 * x)
            lum[y, np.uint64(x + r)] = min(cr * ff[o] + cg * ff[o + np.uint64(1)] + cb * ff[o + np.uint64(2)], wh)
        for x in range(-r, 0):
            lum[y, x + r] = lum[y, r + _reflect101(x, w)]
        for x in range(w, w + r):
            lum[y, x + r] = lum[y, r + _reflect101(x, w)]
    tmp = np.zeros((h + 2 * r, w), np.float32)  # padded by r rows for the vertical pass
    for y in range(h):
        row = tmp[y + r]
        for i in range(k):  # taps outermost: the inner loop runs along the row (vectorised)
            gi = gauss[i]
            src = lum[y, i:i + w]
            for x in range(w):
                row[x] += gi * src[x]
    for y in range(r):
        tmp[r - 1 - y] = tmp[r + _reflect101(-1 - y, h)]
        tmp[h + r + y] = tmp[r + _reflect101(h + y, h)]
    gp = np.zeros((h + 2, w + 2), np.float32)  # gray, padded by one for the Sobel pass
    for y in range(h):
        row = gp[y + 1, 1:w + 1]
        for i in range(k):
            gi = gauss[i]
            src = tmp[y + i]
            for x in range(w):
                row[x] += gi * src[x]
    for y in range(1, h + 1):
        gp[y, 0] = gp[y, 1 + _reflect101(-1, w)]
        gp[y, w + 1] = gp[y, 1 + _reflect101(w, w)]
    gp[0] = gp[1 + _reflect101(-1, h)]
    gp[h + 1] = gp[1 + _reflect101(h, h)]
    gray = np.ascontiguousarray(gp[1:h + 1, 1:w + 1])
    gx = np.empty((h, w), np.float32)
    gy = np.empty((h, w), np.float32)
    e = np.float32(0.125)
    for y in range(h):
        a, b, c = gp[y], gp[y + 1], gp[y + 2]  # (row views: no 2-d index arithmetic per tap)
        ox, oy = gx[y], gy[y]
        for x in range(w):
            ox[x] = e * ((a[x + 2] - a[x]) + 2 * (b[x + 2] - b[x]) + (c[x + 2] - c[x]))
            oy[x] = e * ((c[x] - a[x]) + 2 * (c[x + 1] - a[x + 1]) + (c[x + 2] - a[x + 2]))
    return gray, gx, gy


@njit(**_JIT)
def _sample_clamped(a, x, y):
    """Bilinear value of the plane ``a`` (H, W) at pixel (x, y), coordinates clamped to the
    image (cv2's BORDER_REPLICATE)."""
    H, W = a.shape
    x = min(max(x, 0.0), W - 1.0)
    y = min(max(y, 0.0), H - 1.0)
    x0, y0 = int(x), int(y)
    x1, y1 = min(x0 + 1, W - 1), min(y0 + 1, H - 1)
    fx, fy = x - x0, y - y0
    ux0, uy0, ux1, uy1 = np.uint64(x0), np.uint64(y0), np.uint64(x1), np.uint64(y1)  # (in range; unsigned: see _U)
    top = a[uy0, ux0] + fx * (a[uy0, ux1] - a[uy0, ux0])
    bot = a[uy1, ux0] + fx * (a[uy1, ux1] - a[uy1, ux0])
    return top + fy * (bot - top)


@njit(**_JIT)
def _clamped_axis(v, n):
    """A coordinate's bilinear taps along an axis of ``n`` pixels, clamped to it as in
    :func:`_sample_clamped`: (lower, upper, fraction)."""
    v = min(max(v, 0.0), n - 1.0)
    i0 = int(v)
    return i0, min(i0 + 1, n - 1), v - i0


@njit(**_JIT)
def edge_score_grid(gx, gy, outline, normals, offs_x, offs_y, floor_frac):
    """(mx, my) scores of the outline points (n, 2) px shifted by (offs_x[ix], offs_y[iy])
    (px), index [ix, iy]: each point's |gradient . normal| (``gx``, ``gy`` (H, W) the image
    gradients, ``normals`` (n, 2) unit) over its own largest on the grid plus ``floor_frac``
    times the median of those largest, averaged over the points (each point votes alike, so
    that a few strong edges near the outline, a lamp's reflection at the rim, do not outvote
    the rest). (The samples of :func:`_sample_clamped`, with each shifted point's taps along x
    and along y worked out once, not once per grid cell.)"""
    mx, my, n = offs_x.shape[0], offs_y.shape[0], outline.shape[0]
    H, W = gx.shape
    xa = np.empty((mx, n), np.int64)
    xb = np.empty((mx, n), np.int64)
    xf = np.empty((mx, n))
    ya = np.empty((my, n), np.int64)
    yb = np.empty((my, n), np.int64)
    yf = np.empty((my, n))
    for j in range(mx):
        for i in range(n):
            xa[j, i], xb[j, i], xf[j, i] = _clamped_axis(outline[i, 0] + offs_x[j], W)
    for j in range(my):
        for i in range(n):
            ya[j, i], yb[j, i], yf[j, i] = _clamped_axis(outline[i, 1] + offs_y[j], H)
    s = np.empty((mx, my, n))
    peak = np.zeros(n)
    # Per shifted column of taps, each frame row's x-interpolated gradients once (the shifts
    # along y reuse them: a row is the top of one y shift and the bottom of the next).
    tx = np.empty(H)
    ty = np.empty(H)
    rlo = np.empty(n, np.int64)  # each point's rows that its y shifts read (the same for every x shift)
    rhi = np.empty(n, np.int64)
    for i in range(n):
        lo, hi = H, -1
        for iy in range(my):
            lo, hi = min(lo, ya[iy, i]), max(hi, yb[iy, i])
        rlo[i], rhi[i] = lo, hi
    for ix in range(mx):
        for i in range(n):
            x0, x1, fx = np.uint64(xa[ix, i]), np.uint64(xb[ix, i]), xf[ix, i]  # (unsigned: see _U)
            lo, hi = rlo[i], rhi[i]
            for yr in range(lo, hi + 1):
                ur = np.uint64(yr)
                tx[ur] = gx[ur, x0] + fx * (gx[ur, x1] - gx[ur, x0])
                ty[ur] = gy[ur, x0] + fx * (gy[ur, x1] - gy[ur, x0])
            for iy in range(my):
                y0, y1, fy = np.uint64(ya[iy, i]), np.uint64(yb[iy, i]), yf[iy, i]
                sx = tx[y0] + fy * (tx[y1] - tx[y0])
                sy = ty[y0] + fy * (ty[y1] - ty[y0])
                v = abs(sx * normals[i, 0] + sy * normals[i, 1])
                s[ix, iy, i] = v
                peak[i] = max(peak[i], v)
    floor = floor_frac * np.median(peak) if n > 0 else 0.0
    for i in range(n):
        peak[i] = 1.0 / (peak[i] + floor + 1e-12)
    score = np.zeros((mx, my))
    for ix in range(mx):
        for iy in range(my):
            acc = 0.0
            for i in range(n):
                acc += s[ix, iy, i] * peak[i]
            score[ix, iy] = acc / max(n, 1)
    return score


@njit(**_JIT)
def edge_profiles(gray, outline, normals, t, band):
    """Intensity profiles of ``gray`` (H, W) across the outline (n, 2) px along its unit
    ``normals`` (n, 2), at offsets ``t`` (m,) px (0.5 px apart): per point its contrast (n,)
    (|mean of the last ``band`` samples - mean of the first ``band``|) and steepest slope
    (n,) per px, and the largest |sample| of all."""
    n, m = outline.shape[0], t.shape[0]
    contrast = np.empty(n)
    slope = np.empty(n)
    peak = 0.0
    for i in range(n):
        lo = hi = 0.0
        prev = 0.0
        steep = 0.0
        for j in range(m):
            v = _sample_clamped(gray, outline[i, 0] + t[j] * normals[i, 0], outline[i, 1] + t[j] * normals[i, 1])
            peak = max(peak, abs(v))
            if j < band:
                lo += v
            if j >= m - band:
                hi += v
            if j > 0:
                steep = max(steep, abs(v - prev))
            prev = v
        contrast[i] = abs(hi - lo) / band
        slope[i] = steep / 0.5
    return contrast, slope, peak


@njit(**_JIT)
def _argmax_first(a):
    """np.argmax of ``a`` (any shape, C-contiguous), flat: the first largest (the first NaN
    where there is one)."""
    f = a.reshape(-1)
    best, bv = 0, f[0]
    if math.isnan(bv):
        return 0
    for i in range(1, f.shape[0]):
        v = f[i]
        if math.isnan(v):
            return i
        if v > bv:
            best, bv = i, v
    return best


@njit(**_JIT)
def _py_clip(v, lo, hi):
    """Python's min(max(v, lo), hi) on floats (NaN passes through, as there)."""
    v = lo if lo > v else v
    return hi if hi < v else v


@njit(**_JIT)
def _parabola(sm, s0, sp):
    """:func:`probelit.probe.extract.refine_offset`'s sub-step vertex of three scores."""
    den = sm - 2 * s0 + sp
    return 0.0 if den >= 0 else _py_clip(0.5 * (sm - sp) / den, -0.5, 0.5)


@njit(**_JIT)
def refine_offset_grid(gx, gy, outline, normals, k, coarse, step_px, every, floor_frac):
    """:func:`probelit.probe.extract.refine_offset` after the gradients, in one call (its
    scores by :func:`edge_score_grid`, the same steps in the same arithmetic): shifts
    (-k..k) ``coarse`` apart with every ``every``-th point of ``outline`` (n, 2) and
    ``normals`` (n, 2), then, where ``coarse`` != ``step_px``, 5 x 5 shifts ``step_px`` apart
    round the best, and a parabola per axis. Returns the (2,) shift ((0, 0) for a best shift
    on the search border)."""
    offs = np.arange(-k, k + 1) * coarse
    score = edge_score_grid(gx, gy, np.ascontiguousarray(outline[::every]), np.ascontiguousarray(normals[::every]),
                            offs, offs, floor_frac)
    ix, iy = divmod(_argmax_first(score), score.shape[1])
    out = np.zeros(2)
    if ix == 0 or ix == 2 * k or iy == 0 or iy == 2 * k:
        return out
    bx, by = offs[ix], offs[iy]
    if coarse != step_px:
        f = np.arange(-2, 3) * step_px
        score = edge_score_grid(gx, gy, outline, normals, bx + f, by + f, floor_frac)
        ix, iy = divmod(_argmax_first(score), score.shape[1])
        ix, iy = min(max(ix, 1), 3), min(max(iy, 1), 3)
        bx, by = bx + f[ix], by + f[iy]
    dx = _parabola(score[ix - 1, iy], score[ix, iy], score[ix + 1, iy])
    dy = _parabola(score[ix, iy - 1], score[ix, iy], score[ix, iy + 1])
    out[0], out[1] = bx + dx * step_px, by + dy * step_px
    return out


@njit(**_JIT)
def _median0(a):
    """:func:`probelit.probe.robust.median0` of a non-empty (n,) float64 array."""
    srt = np.sort(a)
    m = srt.shape[0] // 2
    return srt[m] if srt.shape[0] % 2 else (srt[m - 1] + srt[m]) * 0.5


@njit(**_JIT)
def edge_sharpness_kernel(gray, outline, normals, t, band):
    """:func:`probelit.probe.extract.edge_sharpness` from the profiles on (its compiled path
    in one call, the same arithmetic): :func:`edge_profiles`, then the median slope over
    contrast of the points with the most contrast, in [0, 1] (1.0 where fewer than 4)."""
    if outline.shape[0] == 0:
        raise IndexError("no outline points")  # (as the NumPy steps' median of nothing)
    contrast, slope, peak = edge_profiles(gray, outline, normals, t, band)
    scale = peak + 1e-12
    a, b = 0.05 * scale, _median0(contrast)
    level = b if b > a else a  # (Python's max(a, b))
    n = 0
    for i in range(contrast.shape[0]):
        if contrast[i] > level:
            n += 1
    if n < 4:
        return 1.0
    ratio = np.empty(n)
    j = 0
    for i in range(contrast.shape[0]):
        if contrast[i] > level:
            ratio[j] = slope[i] / contrast[i]
            j += 1
    return _py_clip(_median0(ratio), 0.0, 1.0)


# --- ball sampling: clipped flags of each texel's footprint -----------------------------------


@njit(**_JIT)
def _remap_tap(frame, y, x, ch):
    """frame[y, x, ch], 0 outside the frame (cv2.remap's BORDER_CONSTANT tap)."""
    if x < 0 or y < 0 or x >= frame.shape[1] or y >= frame.shape[0]:
        return np.float32(0.0)
    return frame[y, x, ch]


@lru_cache(maxsize=1)
def remap_weights() -> np.ndarray:
    """(1024, 4) float32, read-only: cv2.remap's INTER_LINEAR weights per fraction index (y
    fraction * 32 + x fraction, in 1/32 pixel) for the top-left, top-right, bottom-left and
    bottom-right pixel, as cv2 builds them in float (1 - f, f per axis, their products: exact)."""
    t = np.arange(32, dtype=np.float32) * np.float32(1.0 / 32)
    tab = np.stack([np.float32(1.0) - t, t], 1)  # (32, 2) per axis
    w = (tab[:, None, :, None] * tab[None, :, None, :]).reshape(1024, 4)  # [fy, fx, ky, kx]
    w = np.ascontiguousarray(w, np.float32)
    w.setflags(write=False)
    return w


@njit(**_JIT)
def saturation_counts(frame, box, clip_level, near_level):
    """Over the frame (H, W, 3) float32 region ``box`` (x0, y0, x1, y1), end exclusive: the
    pixels with a channel at or above ``clip_level`` (saturated), how many of those have another
    channel in [``near_level``, ``clip_level``), and the largest value (above 1: not an 8-bit
    frame). The NumPy twin is :func:`probelit.probe.capture.saturation_counts`."""
    H, W = frame.shape[0], frame.shape[1]
    clip, near = np.float32(clip_level), np.float32(near_level)
    n_sat = 0
    n_near = 0
    top = np.float32(-np.inf)
    for y in range(max(box[1], 0), min(box[3], H)):
        for x in range(max(box[0], 0), min(box[2], W)):
            r, g, b = frame[y, x, 0], frame[y, x, 1], frame[y, x, 2]
            mx = max(r, max(g, b))
            top = max(top, mx)
            if mx >= clip:
                n_sat += 1
                if (near <= r < clip) or (near <= g < clip) or (near <= b < clip):
                    n_near += 1
    return n_sat, n_near, top


# near_level for a frame that is not compressed: over any clip level, so that no channel is
# read as near-clipped (numba takes a float here, not None)
NO_NEAR_LEVEL = 2.0


@njit(**_JIT)
def sample_and_clip_flags(frame, box, m1, m2, wtab, clip_level, scale, near_level=NO_NEAR_LEVEL):
    """The ball's samples and clipped flags in one pass over the texels of the fixed-point map
    ``m1`` (h, w, 2) int16 (footprint top-left pixel x, y; -1 where invalid), ``m2`` (h, w)
    uint16 (fraction index: y fraction * 32 + x fraction, in 1/32 pixel).

    Samples: what cv2.remap(frame, m1, m2, INTER_LINEAR, BORDER_CONSTANT) gives, to the bit
    (its 1/32-pixel weights ``wtab`` (1024, 4) float32 for the top-left, top-right, bottom-left
    and bottom-right pixel, summed in that order; taps outside the frame read 0), times
    ``scale`` (3,) where the footprint lies in the frame region ``box`` (x0, y0, x1, y1), end
    exclusive, that holds every valid footprint. Flags: per channel, whether a footprint pixel
    with non-zero weight is at or above ``clip_level``. ``frame`` (H, W, 3) float32. Returns
    radiance (h, w, 3) float32, clipped_rgb (h, w, 3) bool and clipped (h, w) bool (any
    channel). ``m1``, ``m2`` C-contiguous. ``near_level`` (under ``clip_level``: a compressed
    frame, see :func:`probelit.probe.capture.sample_ball`): in a box pixel with a channel at or
    above the clip level, the channels at or above ``near_level`` are clipped too and read as
    its largest channel.

    The box and one more row and column are copied first into a small zero-padded array (0
    beyond the frame's edge, as cv2's border taps), with the pixels' clipped bits beside it: the
    texel loop then reads compact memory with no frame-edge tests, through flat unsigned indices
    (see _U). Footprints outside it (none but the invalid texels' (-1, -1), in maps that come
    with their box) read the frame itself.
    """
    h, w = m1.shape[:2]
    H, W = frame.shape[0], frame.shape[1]
    x0, y0, x1, y1 = box[0], box[1], box[2], box[3]
    bw, bh = x1 - x0, y1 - y0
    clip = np.float32(clip_level)
    near = np.float32(near_level)
    repair = near < clip
    sub = np.zeros((bh + 1, bw + 1, 4), np.float32)  # (4 floats a pixel: a tap's offset is a shift)
    code = np.zeros((bh + 2, bw + 2), np.uint8)  # clipped bits 1, 2, 4 (R, G, B) of the box's pixels
    for y in range(y0, min(y1 + 1, H)):
        for x in range(x0, min(x1 + 1, W)):
            r, g, b = frame[y, x, 0], frame[y, x, 1], frame[y, x, 2]
            if repair:
                mx = max(r, max(g, b))
                if mx >= clip:
                    r = mx if r >= near else r
                    g = mx if g >= near else g
                    b = mx if b >= near else b
            sub[y - y0, x - x0, 0] = r
            sub[y - y0, x - x0, 1] = g
            sub[y - y0, x - x0, 2] = b
            if y < y1 and x < x1:
                code[y - y0, x - x0] = (r >= clip) | ((g >= clip) << 1) | ((b >= clip) << 2)
    # Per box pixel, the clipped bits of its 2 x 2 block to the lower right, 3 bits each (itself
    # at bits 0-2, right 3-5, below 6-8, below right 9-11): a texel reads one word and masks the
    # taps its fraction gives no weight.
    c12 = np.zeros((bh + 1) * (bw + 1), np.uint16)
    for y in range(bh + 1):
        for x in range(bw + 1):
            c12[y * (bw + 1) + x] = (np.uint16(code[y, x]) | (np.uint16(code[y, x + 1]) << 3)
                                     | (np.uint16(code[y + 1, x]) << 6) | (np.uint16(code[y + 1, x + 1]) << 9))
    s0, s1, s2 = np.float32(scale[0]), np.float32(scale[1]), np.float32(scale[2])
    wflat = wtab.reshape(-1)
    # An invalid texel's footprint (-1, -1), fraction 0: weight 1 on an off-frame 0 and 0 on
    # frame[0, 0] (so 0, or NaN where that pixel is not finite, as cv2 gives)
    inv = np.empty(3, np.float32)
    for ch in range(3):
        inv[ch] = (np.float32(0.0) * wtab[0, 0] + np.float32(0.0) * wtab[0, 1] + np.float32(0.0) * wtab[0, 2]
                   + frame[0, 0, ch] * wtab[0, 3])
    radiance = np.empty((h, w, 3), np.float32)
    crgb = np.zeros((h, w, 3), np.bool_)
    cany = np.zeros((h, w), np.bool_)
    rf = radiance.reshape(-1)
    m1f = m1.reshape(-1)
    m2f = m2.reshape(-1)
    subf = sub.reshape(-1)
    crgbf = crgb.reshape(-1)
    canyf = cany.reshape(-1)
    sw = np.uint64(bw + 1)
    one, three, four = np.uint64(1), np.uint64(3), np.uint64(4)
    # Texels whose footprint lies outside the box (none but the invalid texels' (-1, -1) in maps
    # that come with their box) are listed and sampled after the loop: kept out of it, their
    # code leaves the hot loop's variables in registers (15 % faster).
    rest = np.empty(h * w, np.int64)
    n_rest = 0
    # per fraction index, the bits of the taps with weight (a look-up: no branches per texel)
    tapmask = np.empty(1024, np.uint16)
    for f in range(1024):
        mask = np.uint16(7)
        if f & 31:
            mask |= np.uint16(7 << 3)
        if f >> 5:
            mask |= np.uint16(7 << 6)
            if f & 31:
                mask |= np.uint16(7 << 9)
        tapmask[f] = mask
    ubw, ubh = np.uint64(bw), np.uint64(bh)
    for y in range(h):
        for x in range(w):
            t = np.uint64(y * w + x)  # (unsigned: see _U)
            sx, sy = np.int64(m1f[np.uint64(2) * t]), np.int64(m1f[np.uint64(2) * t + one])
            fi = np.int64(m2f[t])
            px, py = sx - x0, sy - y0
            if np.uint64(px) < ubw and np.uint64(py) < ubh:  # (0 <= px < bw, 0 <= py < bh: negatives wrap)
                uf = four * np.uint64(fi)
                w0, w1, w2, w3 = wflat[uf], wflat[uf + one], wflat[uf + np.uint64(2)], wflat[uf + three]
                p = np.uint64(py) * sw + np.uint64(px)  # the footprint's top-left in the box copy
                a = four * p
                b = a + four
                c = four * (p + sw)
                d = c + four
                # (interpolated, then scaled: the rounding of remap followed by a multiply)
                r0 = (subf[a] * w0 + subf[b] * w1 + subf[c] * w2 + subf[d] * w3) * s0
                r1 = (subf[a + one] * w0 + subf[b + one] * w1 + subf[c + one] * w2 + subf[d + one] * w3) * s1
                two = np.uint64(2)
                r2 = (subf[a + two] * w0 + subf[b + two] * w1 + subf[c + two] * w2 + subf[d + two] * w3) * s2
                o = three * t
                rf[o] = r0
                rf[o + one] = r1
                rf[o + np.uint64(2)] = r2
                v = c12[p] & tapmask[np.uint64(fi)]
                if v:
                    cc = (v | (v >> 3) | (v >> 6) | (v >> 9)) & 7
                    canyf[t] = True
                    crgbf[o] = (cc & 1) != 0
                    crgbf[o + one] = (cc & 2) != 0
                    crgbf[o + np.uint64(2)] = (cc & 4) != 0
            elif sx == -1 and sy == -1 and fi == 0:
                radiance[y, x, 0], radiance[y, x, 1], radiance[y, x, 2] = inv[0], inv[1], inv[2]
            else:
                rest[n_rest] = t
                n_rest += 1
    for k in range(n_rest):
        t = rest[k]
        y, x = t // w, t % w
        sx, sy = np.int64(m1[y, x, 0]), np.int64(m1[y, x, 1])
        fi = np.int64(m2[y, x])
        px, py = sx - x0, sy - y0
        w0, w1, w2, w3 = wtab[fi, 0], wtab[fi, 1], wtab[fi, 2], wtab[fi, 3]
        for ch in range(3):
            radiance[y, x, ch] = (_remap_tap(frame, sy, sx, ch) * w0 + _remap_tap(frame, sy, sx + 1, ch) * w1
                                  + _remap_tap(frame, sy + 1, sx, ch) * w2
                                  + _remap_tap(frame, sy + 1, sx + 1, ch) * w3)
        if px < 0 or py < 0:
            continue  # outside the box: no scale, no flags
        radiance[y, x, 0] *= s0
        radiance[y, x, 1] *= s1
        radiance[y, x, 2] *= s2
        fx, fy = (fi & 31) != 0, (fi >> 5) != 0
        cc = np.uint8(0)
        for yy in range(py, min(py + 1 + fy, bh + 1)):
            for xx in range(px, min(px + 1 + fx, bw + 1)):
                cc |= code[yy, xx]
        if cc:
            cany[y, x] = True
            crgb[y, x, 0] = (cc & 1) != 0
            crgb[y, x, 1] = (cc & 2) != 0
            crgb[y, x, 2] = (cc & 4) != 0
    return radiance, crgb, cany


@njit(**_JIT)
def mask_camera(cone, clipped, seen, radiance, confidence):
    """The camera's reflection masked (capture_environment's compiled path, in one call): of
    the texels ``cone`` (K,) int64 (flat indices), those not ``clipped`` (h, w) bool. Returns
    them (K',) int64 in the cone's order, copies of ``seen`` (h, w) bool and ``confidence``
    (h, w) float32 with them False and 0, and zeroes them in ``radiance`` (h, w, 3) float32 in
    place."""
    cf = clipped.reshape(-1)
    hides = np.empty(cone.shape[0], np.int64)
    n = 0
    for i in range(cone.shape[0]):
        t = cone[i]
        if not cf[t]:
            hides[n] = t
            n += 1
    seen2 = seen.copy()
    conf2 = confidence.copy()
    sf, kf, rf = seen2.reshape(-1), conf2.reshape(-1), radiance.reshape(-1)
    for i in range(n):
        t = hides[i]
        sf[t] = False
        kf[t] = np.float32(0.0)
        rf[3 * t] = rf[3 * t + 1] = rf[3 * t + 2] = np.float32(0.0)
    return hides[:n].copy(), seen2, conf2


# --- cube faces: cv2.remap with BORDER_WRAP, to the bit --------------------------------------


@njit(**_JIT)
def remap_wrap_rgb(src, m1, m2, wtab):
    """What cv2.remap(src, m1, m2, INTER_LINEAR, borderMode=BORDER_WRAP) gives, to the bit, for
    ``src`` (H, W, 3) float32 and cv2's fixed-point map of n texels: ``m1`` (n, 2) int16
    (footprint top-left pixel x, y), ``m2`` (n,) uint16 (fraction index, y fraction * 32 + x
    fraction in 1/32 pixel); ``wtab`` (1024, 4) float32 cv2's weights of the top-left,
    top-right, bottom-left and bottom-right pixel, summed in that order. Taps beyond an edge
    wrap round to the other side. Returns (n, 3) float32.

    (Indices are unsigned once in range: numba wraps a signed index that it cannot prove
    non-negative on every access, which cost more than the arithmetic here.)"""
    H, W = src.shape[0], src.shape[1]
    n = m2.shape[0]
    s = src.reshape(-1)
    out = np.empty((n, 3), np.float32)
    o = out.reshape(-1)
    row = np.uint64(3 * W)
    rest = np.empty(n, np.int64)  # the footprints over an edge, sampled after the loop (6 % faster)
    n_rest = 0
    for t in range(n):
        sx, sy = np.int64(m1[t, 0]), np.int64(m1[t, 1])
        if sx >= 0 and sy >= 0 and sx < W - 1 and sy < H - 1:
            fi = np.uint64(m2[t])
            w0, w1 = wtab[fi, np.uint64(0)], wtab[fi, np.uint64(1)]
            w2, w3 = wtab[fi, np.uint64(2)], wtab[fi, np.uint64(3)]
            a = np.uint64((sy * W + sx) * 3)
            b, c, d = a + np.uint64(3), a + row, a + row + np.uint64(3)
            u = np.uint64(3 * t)
            for ch in range(3):
                k = np.uint64(ch)
                o[u + k] = s[a + k] * w0 + s[b + k] * w1 + s[c + k] * w2 + s[d + k] * w3
        else:  # a footprint over an edge: _wrapped_texels, below
            rest[n_rest] = t
            n_rest += 1
    _wrapped_texels(s, H, W, m1, m2, wtab, rest, n_rest, o)
    return out


@njit(**_JIT)
def remap_wrap_rgb_taps(src, offs, m1, m2, edges, wtab):
    """:func:`remap_wrap_rgb` (the same result, to the bit) with the map's footprints given as
    flat offsets: ``offs`` (n,) uint32, 3 (y W + x) of each footprint's top-left pixel (x, y)
    in ``src`` (H, W, 3) (any value for the footprints over an edge); ``edges`` (E,) int64 the
    texels whose footprint is over an edge, sampled as there from ``m1`` (n, 2) int16; ``m2``
    (n,) uint16 the fraction indices. For a fixed map, worked out once
    (:func:`probelit.probe.cube._cube_taps`): 20 % faster than :func:`remap_wrap_rgb`."""
    H, W = src.shape[0], src.shape[1]
    n = m2.shape[0]
    s = src.reshape(-1)
    out = np.empty((n, 3), np.float32)
    o = out.reshape(-1)
    wf = wtab.reshape(-1)
    row = np.uint64(3 * W)
    one, two, three, four = np.uint64(1), np.uint64(2), np.uint64(3), np.uint64(4)
    for t in range(n):
        a = np.uint64(offs[t])
        fi = four * np.uint64(m2[t])
        w0, w1, w2, w3 = wf[fi], wf[fi + one], wf[fi + two], wf[fi + three]
        b, c, d = a + three, a + row, a + row + three
        u = np.uint64(3 * t)
        for ch in range(3):
            k = np.uint64(ch)
            o[u + k] = s[a + k] * w0 + s[b + k] * w1 + s[c + k] * w2 + s[d + k] * w3
    _wrapped_texels(s, H, W, m1, m2, wtab, edges, edges.shape[0], o)
    return out


@njit(**_JIT)
def _wrapped_texels(s, H, W, m1, m2, wtab, texels, n, o):
    """The first ``n`` of ``texels`` (int64), whose footprints are over an edge of the flat
    (H * W * 3,) ``s``, sampled into the flat ``o`` as cv2 does (borderInterpolate,
    BORDER_WRAP), for :func:`remap_wrap_rgb` and :func:`remap_wrap_rgb_taps`."""
    for i in range(n):
        t = texels[i]
        sx, sy = np.int64(m1[t, 0]), np.int64(m1[t, 1])
        fi = np.uint64(m2[t])
        w0, w1 = wtab[fi, np.uint64(0)], wtab[fi, np.uint64(1)]
        w2, w3 = wtab[fi, np.uint64(2)], wtab[fi, np.uint64(3)]
        xa, xb, ya, yb = sx % W, (sx + 1) % W, sy % H, (sy + 1) % H
        a, b = np.uint64((ya * W + xa) * 3), np.uint64((ya * W + xb) * 3)
        c, d = np.uint64((yb * W + xa) * 3), np.uint64((yb * W + xb) * 3)
        u = np.uint64(3 * t)
        for ch in range(3):
            k = np.uint64(ch)
            o[u + k] = s[a + k] * w0 + s[b + k] * w1 + s[c + k] * w2 + s[d + k] * w3


# --- hole fill: push-pull on a coarse grid -------------------------------------------------


@njit(**_JIT)
def _axis_taps(n_fine, n_coarse, wrap):
    """Bilinear taps of a resampling from ``n_coarse`` to ``n_fine`` texels along one axis
    (texel centres aligned: fine texel i at coarse coordinate (i + 0.5) n_coarse / n_fine - 0.5):
    (n_fine,) int lower and upper taps and (n_fine,) float32 fractions; the taps wrap when
    ``wrap`` (equirect columns), else clamp at the edges."""
    i0 = np.empty(n_fine, np.int64)
    i1 = np.empty(n_fine, np.int64)
    f = np.empty(n_fine, np.float32)
    for i in range(n_fine):
        sc = (i + 0.5) * n_coarse / n_fine - 0.5
        lo = _floor_int(sc)
        f[i] = sc - lo
        hi = lo + 1
        if wrap:
            lo, hi = lo % n_coarse, hi % n_coarse
        else:
            lo, hi = min(max(lo, 0), n_coarse - 1), min(max(hi, 0), n_coarse - 1)
        i0[i], i1[i] = lo, hi
    return i0, i1, f


@njit(**_JIT)
def _bilinear3(a, ya, yb, fy, xa, xb, fx, dst, y, x):
    """dst[y, x, :3] = bilinear value of ``a`` (h, w, 3) between rows ya, yb and columns xa, xb."""
    ya, yb, xa, xb = np.uint64(ya), np.uint64(yb), np.uint64(xa), np.uint64(xb)  # (taps in range; unsigned: see _U)
    for ch in range(3):
        top = a[ya, xa, ch] + fx * (a[ya, xb, ch] - a[ya, xa, ch])
        bot = a[yb, xa, ch] + fx * (a[yb, xb, ch] - a[yb, xa, ch])
        dst[y, x, ch] = top + fy * (bot - top)


@njit(**_JIT)
def _push_pull3(own, m, wrap, max_levels):
    """Push-pull (Gortler et al. 1996) of ``own`` (h, w, 3) with weights ``m`` (h, w) in
    [0, 1]: a pyramid of 2 x 2 means (weights and premultiplied values) down to a level two
    texels high or wide (or ``max_levels`` levels), then back up, each level keeping its own
    value where its weight is a quarter of full or more and blending in the bilinear coarser
    fill below that. Columns wrap when ``wrap``."""
    h0, w0 = m.shape
    c_first = np.empty((h0, w0, 3), np.float32)  # own * m (a loop: numba's broadcast costs more)
    for y in range(h0):
        for x in range(w0):
            wt = m[y, x]
            c_first[y, x, 0] = own[y, x, 0] * wt
            c_first[y, x, 1] = own[y, x, 1] * wt
            c_first[y, x, 2] = own[y, x, 2] * wt
    cols = [c_first]
    ms = [m.copy()]
    quarter = np.float32(1.0 / 4)
    while min(ms[-1].shape[0], ms[-1].shape[1]) > 2 and len(ms) < max_levels:
        c0, m0 = cols[-1], ms[-1]
        h, w = m0.shape
        hn, wn = (h + 1) // 2, (w + 1) // 2
        c1 = np.empty((hn, wn, 3), np.float32)
        m1 = np.empty((hn, wn), np.float32)
        for y in range(hn):
            for x in range(wn):
                # Blocks of four (all but an odd last row or column): unrolled, summed in the
                # order of the general loop below (from 0, row by row)
                if 2 * y + 1 < h and 2 * x + 1 < w:
                    ya, yb, xa, xb = np.uint64(2 * y), np.uint64(2 * y + 1), np.uint64(2 * x), np.uint64(2 * x + 1)
                    s = np.float32(0.0)
                    s += m0[ya, xa]
                    s += m0[ya, xb]
                    s += m0[yb, xa]
                    s += m0[yb, xb]
                    m1[y, x] = s * quarter
                    for ch in range(3):
                        s = np.float32(0.0)
                        s += c0[ya, xa, ch]
                        s += c0[ya, xb, ch]
                        s += c0[yb, xa, ch]
                        s += c0[yb, xb, ch]
                        c1[y, x, ch] = s * quarter
                else:
                    n = 0
                    sm = s0 = s1 = s2 = np.float32(0.0)
                    for yy in range(2 * y, min(2 * y + 2, h)):
                        for xx in range(2 * x, min(2 * x + 2, w)):
                            n += 1
                            sm += m0[yy, xx]
                            s0 += c0[yy, xx, 0]
                            s1 += c0[yy, xx, 1]
                            s2 += c0[yy, xx, 2]
                    inv = np.float32(1.0 / n)
                    m1[y, x] = sm * inv
                    c1[y, x, 0] = s0 * inv
                    c1[y, x, 1] = s1 * inv
                    c1[y, x, 2] = s2 * inv
        cols.append(c1)
        ms.append(m1)
    top = len(ms) - 1
    c, mm = cols[top], ms[top]
    filled = np.zeros_like(c)
    for y in range(mm.shape[0]):
        for x in range(mm.shape[1]):
            if mm[y, x] > 0:
                for ch in range(3):
                    filled[y, x, ch] = c[y, x, ch] / mm[y, x]
    for lev in range(top - 1, -1, -1):
        c, mm = cols[lev], ms[lev]
        h, w = mm.shape
        y0s, y1s, fys = _axis_taps(h, filled.shape[0], False)
        x0s, x1s, fxs = _axis_taps(w, filled.shape[1], wrap)
        finer = np.empty((h, w, 3), np.float32)
        for y in range(h):
            for x in range(w):
                _bilinear3(filled, y0s[y], y1s[y], fys[y], x0s[x], x1s[x], fxs[x], finer, y, x)
                wt = mm[y, x]
                if wt > 0:
                    a = min(wt * np.float32(4.0), np.float32(1.0))
                    iw = np.float32(1.0) / wt
                    for ch in range(3):
                        up = finer[y, x, ch]
                        finer[y, x, ch] = up + a * (c[y, x, ch] * iw - up)
        filled = finer
    return filled


@njit(**_JIT)
def fill_holes_kernel(img, valid, k, wrap, cap_quantile, max_levels, in_place):
    """Fused :func:`probelit.probe.fill.fill_holes`: ``img`` (H, W, 3) float32, ``valid``
    (H, W) bool, both C-contiguous, H and W multiples of ``k``. Means of the valid texels of each k x k block (a
    block counts as seen when half its texels are valid), push-pull on that grid
    (:func:`_push_pull3`), capped per channel at the ``cap_quantile`` of the seen cells that
    border a hole, then bilinear back up into the hole texels only; valid texels are copied
    (``in_place``: written into ``img`` itself)."""
    H, W = valid.shape
    h, w = H // k, W // k
    own = np.zeros((h, w, 3), np.float32)
    seen = np.zeros((h, w), np.float32)
    half = 0.5 * k * k
    fl = img.reshape(-1)  # (flat indexing: the block sums' loads without 3-d index arithmetic)
    vf = valid.reshape(-1)
    # 4 x 4 blocks all valid (most): four 4-texel words tell, and the sums need no tests (the
    # same adds in the same order)
    words = k == 4 and W % 4 == 0
    v32 = vf.view(np.uint32) if words else np.zeros(1, np.uint32)
    full = np.uint32(0x01010101)
    wq = W // 4
    for yy in range(h):
        for xx in range(w):
            n = 0
            r = g = b = np.float32(0.0)
            if words:
                q = np.uint64(4 * yy * wq + xx)
                uw = np.uint64(wq)
                if v32[q] == full and v32[q + uw] == full and v32[q + 2 * uw] == full and v32[q + 3 * uw] == full:
                    for y in range(yy * 4, yy * 4 + 4):
                        o = np.uint64(3) * np.uint64(y * W + xx * 4)
                        for x in range(4):
                            r += fl[o]
                            g += fl[o + np.uint64(1)]
                            b += fl[o + np.uint64(2)]
                            o += np.uint64(3)
                    inv = np.float32(1.0 / 16)
                    own[yy, xx, 0], own[yy, xx, 1], own[yy, xx, 2] = r * inv, g * inv, b * inv
                    seen[yy, xx] = 1.0
                    continue
            for y in range(yy * k, yy * k + k):
                t = np.uint64(y * W + xx * k)  # (unsigned: see _U)
                for x in range(k):
                    tx = t + np.uint64(x)
                    if vf[tx]:
                        n += 1
                        o = np.uint64(3) * tx
                        r += fl[o]
                        g += fl[o + np.uint64(1)]
                        b += fl[o + np.uint64(2)]
            if n > 0:
                inv = np.float32(1.0 / n)
                own[yy, xx, 0], own[yy, xx, 1], own[yy, xx, 2] = r * inv, g * inv, b * inv
                if n > half:
                    seen[yy, xx] = 1.0
    low = _push_pull3(own, seen, wrap, max_levels)
    # Cap at the seen cells bordering the holes: a lamp beside a hole is not smeared into it.
    ring = np.empty((3, h * w), np.float32)
    n_ring = 0
    near = np.zeros((h, w), np.bool_)  # seen cells with a hole among their 8 neighbours: marked from the holes
    for y in range(h):
        for x in range(w):
            if seen[y, x] != 0:
                continue
            for yy in range(max(y - 1, 0), min(y + 2, h)):
                for dx in range(-1, 2):
                    xx = x + dx
                    if xx < 0 or xx >= w:
                        if not wrap:
                            continue
                        xx %= w
                    if seen[yy, xx] != 0:
                        near[yy, xx] = True
    for y in range(h):
        for x in range(w):
            if near[y, x]:
                for ch in range(3):
                    ring[ch, n_ring] = own[y, x, ch]
                n_ring += 1
    if n_ring == 0:  # no hole on the coarse grid: cap at the seen cells
        for y in range(h):
            for x in range(w):
                if seen[y, x] > 0:
                    for ch in range(3):
                        ring[ch, n_ring] = own[y, x, ch]
                    n_ring += 1
    if n_ring > 0:
        q = int(round(cap_quantile * (n_ring - 1)))
        for ch in range(3):
            cap = np.sort(ring[ch, :n_ring])[q]
            for y in range(h):
                for x in range(w):
                    low[y, x, ch] = min(low[y, x, ch], cap)
    out = img if in_place else img.copy()
    y0s, y1s, fys = _axis_taps(H, h, False)
    x0s, x1s, fxs = _axis_taps(W, w, wrap)
    if W % 8 == 0:  # (8 texels a word: the rows' runs of valid texels skipped 8 at a time)
        v64 = vf.view(np.uint64)
        all8 = np.uint64(0x0101010101010101)
        for y in range(H):
            for q in range(W // 8):
                if v64[np.uint64(y * (W // 8) + q)] == all8:
                    continue
                for x in range(8 * q, 8 * q + 8):
                    if not valid[y, x]:
                        _bilinear3(low, y0s[y], y1s[y], fys[y], x0s[x], x1s[x], fxs[x], out, y, x)
    else:
        for y in range(H):
            for x in range(W):
                if not valid[y, x]:
                    _bilinear3(low, y0s[y], y1s[y], fys[y], x0s[x], x1s[x], fxs[x], out, y, x)
    return out


def warm_up() -> None:
    """Compile (or load from the cache) every kernel of this module through the code that calls
    it, on small inputs (so with the very argument types of real calls: read-only cached grids
    included), so that the first real call does not pay for it."""
    from probelit.core.types import Camera, Pose
    from probelit.probe.formats import convert
    from probelit.probe.unwrap import BallView, equirect_maps, rim_gamma

    cam = Camera.from_fov(64, 48, 60)
    pose = Pose.look_at((0.3, -0.35, 0.35), (0.0, 0.05, 0.03))
    view = BallView(cam, pose.R, pose.to_camera([0.0, 0.11, 0.035]), 0.025, np.ones(3))
    equirect_maps(view, 32, 16, 4, max_gamma_deg=170.0, min_gamma_deg=8.0)
    maps = equirect_maps(view, 32, 16, 4)
    rim_gamma(view, 8.0, 1.5)
    from probelit.probe.unwrap import _kernel_view

    reference_density(np.ascontiguousarray(view.view_dir_m, np.float64), 1e-2, *_kernel_view(view))  # (also on its own)
    convert(np.ones((16, 16, 3), np.float32), "ball", "equirect", 32)
    from probelit.probe.capture import BallSampler, sample_ball
    from probelit.probe.extract import edge_sharpness, refine_offset
    from probelit.probe.fill import fill_holes

    frame = np.full((48, 64, 3), 0.5, np.float32)
    radiance, _, clipped = sample_ball(frame, BallSampler.from_maps(maps), np.ones(3), 0.999)
    mask_camera(np.arange(2, dtype=np.int64), clipped, maps.valid, radiance.copy(), maps.confidence)
    valid = np.ones((16, 32), bool)
    valid[:4] = False
    fill_holes(radiance, valid)
    from probelit.probe.cube import equirect_to_cube

    equirect_to_cube(radiance, 8)
    from probelit.probe.cube import _equirect_to_cube_maps

    cm1, cm2 = _equirect_to_cube_maps(8, 32, 16)  # (its fallback, for offsets past 32 bits)
    remap_wrap_rgb(radiance, cm1.reshape(-1, 2), cm2.reshape(-1), remap_weights())
    outline = np.stack([32 + 8 * np.cos(np.arange(16) / 2.5), 24 + 8 * np.sin(np.arange(16) / 2.5)], 1)
    normals = (outline - (32, 24)) / 8.0
    outline_normals(outline)
    from probelit.probe.extract import _gauss_taps

    roi_gray_gradients(frame, 8, 8, 40, 40, _gauss_taps(0.7), 1.0)
    refine_offset(frame[..., 0].copy(), outline, normals)
    edge_sharpness(frame[..., 0].copy(), outline, normals, 8.0)
    # the clipped-energy recovery's kernels, with the argument types capture_environment gives
    from probelit.probe import recovery_kernels
    from probelit.probe.capture import light_directions
    from probelit.probe.paper import ball_shadow_shares, hidden_irradiance, paper_irradiance, recover_clipped_energy
    from probelit.synth import default_rig

    env = np.full((16, 32, 3), 0.5, np.float32)
    env[2:4, 5:9] = 1.0
    env[3:5, 20:23] = 1.0  # a second region: the prior's rim factors (recovery_kernels.glow_factors)
    clipped_rgb = np.zeros(env.shape, bool)
    clipped_rgb[2:4, 5:9] = True
    clipped_rgb[3:5, 20:23] = True
    clipped_rgb[2, 5, 2] = False
    clipped = clipped_rgb.any(-1)
    light_directions(clipped)
    recovery_kernels.unclipped_block_means(env, clipped, 8, 2)
    recovery_kernels.clipped_regions(np.ascontiguousarray(clipped[:8]), 0.5, 1.5, 1.5, 0.5)
    neck = np.zeros((8, 32), bool)  # two blobs joined by a neck: split_at_cores' kernels
    neck[1:6, 2:7] = neck[1:6, 10:15] = True
    neck[3, 7:10] = True
    from probelit.probe.paper import split_at_cores

    n, lab, idx, depth, _, cores = recovery_kernels.clipped_regions(neck, 0.5, 1.5, 1.5, 0.5)
    split_at_cores(n, lab, depth, idx)  # (region_cores: the cores found again)
    split_at_cores(n, lab, depth, idx, cores=cores)  # (cores_in_regions: as recover_clipped_energy calls it)
    dirs = np.array([[0.3, 0.2, 0.93], [0.0, 0.6, 0.8]])
    parts = (dirs, np.ones(2), np.array([0, 1]))
    ball_shadow_shares(frame, cam, default_rig(), pose, dirs, np.ones(3))
    paper_irradiance(frame, cam, default_rig(), pose, ball_center_px=np.array([32.0, 24.0]), ball_radius_px=4.0,
                     light_dirs_m=dirs)
    hidden_irradiance(np.ones((8, 32, 3), np.float32), dirs, np.array([0.1, 0.2]), 0.02)
    recovery_kernels.nonneg_least_squares3(np.eye(3)[:, :2].copy(), -np.ones((3, 3)))
    recovery_kernels.locate_point(np.eye(4)[:, :2].copy(), np.ones(4), np.ones((4, 3)), 0.02,
                                  np.full((2, 3), 0.577, np.float32), np.arange(2), np.zeros(2, np.int32), 0, 32, 2,
                                  0.5, 0.25, 4.0)
    ball_shadow_shares(frame, cam, default_rig(), pose, dirs, np.ones(3), ball_center_px=np.array([32.0, 24.0]),
                       ball_radius_px=4.0, known_upper=np.ones((8, 32, 3), np.float32), sources=parts)
    recover_clipped_energy(env, clipped_rgb, np.full(3, 10.0), clipped_any=clipped,
                           shadow_shares=lambda d, parts=None: [None] * len(d),
                           pixel_density=np.ones((16, 32), np.float32), clip_depth_px=np.ones((8, 32), np.float32))
    from probelit.probe.capture import clipped_depth_px

    clipped_depth_px(frame, BallSampler.from_maps(maps), np.ones((16, 32), bool), 0.999, 8)
