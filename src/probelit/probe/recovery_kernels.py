"""Compiled (numba) kernels of the clipped-energy recovery (:mod:`probelit.probe.paper`) and
the ball-shadow fit, one per step of the per-frame recovery: the clipped regions (flood fill,
chamfer depth, core test), the clipped blobs' directions, the paper and shadow samples, the
sky the ball hides, the shadow design matrix and its three-channel NNLS, the per-texel sums
and gains.

As :mod:`probelit.probe.kernels`: each fuses what NumPy did in many small calls, the NumPy
and OpenCV versions stay behind ``compiled=False`` as the reference the tests compare with,
and they are compiled on first use and cached on disk (``probelit.probe.kernels.warm_up``
compiles these too).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_JIT = dict(cache=True, fastmath=False, nogil=True)


# --- clipped-energy recovery: per-texel sums and gains ---------------------------------------


@njit(**_JIT)
def clipped_texel_stats(env, clipped_rgb, idx, lab, n, wts, sa_grid, dirs_grid):
    """Per clipped texel and per region sums of :func:`probelit.probe.paper.recover_clipped_energy`.

    ``env`` (H*W, 3) float32, ``clipped_rgb`` (H*W, 3) bool, ``idx`` (N,) the clipped texels'
    flat indices, ``lab`` (N,) their regions 0..n-1, ``wts`` (H*W,) float32 max(d.z, 0) dω,
    ``sa_grid`` (H*W,) float64 solid angles, ``dirs_grid`` (H*W, 3) float32 directions.
    Returns ``part`` (N, 3) float64 (the clipped channels' radiance, 0 in the others),
    ``wflat`` (N,) float64 weights, ``sa`` (N,), ``full`` (N,) bool (clipped in all three),
    ``tex_dirs`` (N, 3) float32, and per region ``part_irr3`` (n, 3) (+Z irradiance of the
    clipped channels), ``obs_irr3`` (n, 3) (+Z irradiance of all channels as observed),
    ``omega`` (n,) solid angle, ``cos_sum`` (n,) summed weights and ``dir_sums`` (n, 3)
    solid-angle-weighted direction sums."""
    N = idx.shape[0]
    part = np.zeros((N, 3))
    wflat = np.empty(N)
    sa = np.empty(N)
    full = np.empty(N, np.bool_)
    tex_dirs = np.empty((N, 3), np.float32)
    part_irr3 = np.zeros((n, 3))
    obs_irr3 = np.zeros((n, 3))
    omega = np.zeros(n)
    cos_sum = np.zeros(n)
    dir_sums = np.zeros((n, 3))
    for t in range(N):
        i, c = idx[t], lab[t]
        wt = float(wts[i])
        s_a = sa_grid[i]
        wflat[t], sa[t] = wt, s_a
        f = True
        for ch in range(3):
            v = float(env[i, ch])
            obs_irr3[c, ch] += wt * v
            if clipped_rgb[i, ch]:
                part[t, ch] = v
                part_irr3[c, ch] += wt * v
            else:
                f = False
            tex_dirs[t, ch] = dirs_grid[i, ch]
            dir_sums[c, ch] += dirs_grid[i, ch] * s_a
        full[t] = f
        omega[c] += s_a
        cos_sum[c] += wt
    return part, wflat, sa, full, tex_dirs, part_irr3, obs_irr3, omega, cos_sum, dir_sums


@njit(**_JIT)
def apply_clipped_gains(out, idx, lab, part, wflat, full, g, missing, max_scale, partial_max_gain):
    """The last step of :func:`probelit.probe.paper.recover_clipped_energy`, in place on
    ``out`` (H*W, 3) float32: per texel the gain g[lab] (``g`` (n, 3) per-region factors) times
    one factor per channel that makes the added +Z irradiance equal ``missing`` (3,); gains
    capped at ``max_scale`` - 1; texels clipped in one or two channels only (``full`` False)
    capped at ``partial_max_gain``, what that takes off each region going, per channel, to the
    region's texels clipped in all three (by a common factor; evenly where their gains are 0),
    or to every fully clipped texel where a region has none. Returns the mean factor on the
    clipped texels per channel (3,)."""
    N = idx.shape[0]
    n = g.shape[0]
    top = max_scale - 1.0
    # (the sums in scalars, not in arrays: a chain of adds through memory is twice as slow)
    c0 = c1 = c2 = p0 = p1 = p2 = 0.0
    for t in range(N):
        w_, gt = wflat[t], g[lab[t]]
        wp0, wp1, wp2 = w_ * part[t, 0], w_ * part[t, 1], w_ * part[t, 2]
        c0 += wp0 * gt[0]
        c1 += wp1 * gt[1]
        c2 += wp2 * gt[2]
        p0 += wp0
        p1 += wp1
        p2 += wp2
    C = np.array([c0, c1, c2])
    C_plain = np.array([p0, p1, p2])
    k = np.zeros(3)
    for ch in range(3):
        if C[ch] > 1e-12 and missing[ch] > 0:
            k[ch] = missing[ch] / C[ch]
    gain = np.empty((N, 3))
    for t in range(N):
        for ch in range(3):
            gain[t, ch] = min(g[lab[t], ch] * k[ch], top)
    n_full = 0
    for t in range(N):
        n_full += full[t]
    if n_full > 0 and n_full < N:
        short = np.zeros((n, 3))
        cap_full = np.zeros((n, 3))
        plain_full = np.zeros((n, 3))
        for t in range(N):
            c = lab[t]
            for ch in range(3):
                wt = wflat[t] * part[t, ch]
                if full[t]:
                    cap_full[c, ch] += wt * gain[t, ch]
                    plain_full[c, ch] += wt
                else:
                    capped = min(gain[t, ch], partial_max_gain)
                    short[c, ch] += wt * (gain[t, ch] - capped)
                    gain[t, ch] = capped
        more = np.zeros((n, 3))
        flat = np.zeros((n, 3))
        orphan = np.zeros(3)
        for c in range(n):
            for ch in range(3):
                sh = max(short[c, ch], 0.0)
                if cap_full[c, ch] > 1e-12:
                    more[c, ch] = sh / cap_full[c, ch]
                elif plain_full[c, ch] > 1e-12:
                    flat[c, ch] = sh / plain_full[c, ch]
                if not plain_full[c, ch] > 1e-12:
                    orphan[ch] += sh
        ca0 = ca1 = ca2 = pa0 = pa1 = pa2 = 0.0  # (the sums in scalars: see above)
        for t in range(N):
            if full[t]:
                c = lab[t]
                w_ = wflat[t]
                g0 = gain[t, 0] * (1.0 + more[c, 0]) + flat[c, 0]
                g1 = gain[t, 1] * (1.0 + more[c, 1]) + flat[c, 1]
                g2 = gain[t, 2] * (1.0 + more[c, 2]) + flat[c, 2]
                gain[t, 0], gain[t, 1], gain[t, 2] = g0, g1, g2
                wt0, wt1, wt2 = w_ * part[t, 0], w_ * part[t, 1], w_ * part[t, 2]
                ca0 += wt0 * g0
                ca1 += wt1 * g1
                ca2 += wt2 * g2
                pa0 += wt0
                pa1 += wt1
                pa2 += wt2
        cap_all = np.array([ca0, ca1, ca2])
        plain_all = np.array([pa0, pa1, pa2])
        o_more = np.zeros(3)
        o_flat = np.zeros(3)
        for ch in range(3):
            if orphan[ch] > 0:
                if cap_all[ch] > 1e-12:
                    o_more[ch] = orphan[ch] / cap_all[ch]
                elif plain_all[ch] > 1e-12:
                    o_flat[ch] = orphan[ch] / plain_all[ch]
        c0 = c1 = c2 = 0.0
        for t in range(N):
            if full[t]:
                for ch in range(3):
                    gain[t, ch] = min(gain[t, ch] * (1.0 + o_more[ch]) + o_flat[ch], top)
            w_ = wflat[t]
            c0 += w_ * part[t, 0] * gain[t, 0]
            c1 += w_ * part[t, 1] * gain[t, 1]
            c2 += w_ * part[t, 2] * gain[t, 2]
        C[0], C[1], C[2] = c0, c1, c2
        k[:] = 1.0  # C now holds what the gains add
    for t in range(N):
        i = idx[t]
        for ch in range(3):
            out[i, ch] += np.float32(part[t, ch] * gain[t, ch])
    scale = np.ones(3)
    for ch in range(3):
        if C_plain[ch] > 1e-12:
            scale[ch] = 1.0 + k[ch] * C[ch] / C_plain[ch]
    return scale


@njit(**_JIT)
def _region_white_counts(lab, full, n):
    """(n,) texels and (n,) texels clipped in all three channels (``full`` (N,) bool) of each
    of the n regions ``lab`` (N,) 0..n-1, as floats (``paper._region_white_counts``)."""
    size = np.zeros(n)
    white = np.zeros(n)
    for t in range(lab.shape[0]):
        size[lab[t]] += 1.0
        if full[t]:
            white[lab[t]] += 1.0
    return size, white


@njit(**_JIT)
def glow_factors(idx, lab, depth, upper, env_upper, part, full, n, power, white_from, white_to):
    """:func:`probelit.probe.paper._glow_factors` (the same factors to rounding): ``idx`` (N,)
    the clipped texels' flat indices into ``upper`` (h, W) bool (the clipped mask of the upper
    rows), ``lab`` (N,) their regions 0..n-1, ``depth`` (N,) their distances to the unclipped
    (:func:`clipped_regions`: only those under 1.5 texels can have an unclipped neighbour),
    ``env_upper`` (h, W, 3) float32, ``part`` (N, 3) and ``full`` (N,) as
    :func:`clipped_texel_stats` gives them. A region's rim: the unclipped 8-neighbours (not
    across the map's edges) of its texels, each counted for the largest region label next to
    it."""
    h, W = upper.shape
    N = idx.shape[0]
    clip = 0.0
    for t in range(N):
        for ch in range(3):
            clip = max(clip, part[t, ch])
    if N == 0:
        return np.ones(n)
    r0 = max(idx[0] // W - 1, 0)  # the band of rows the regions and their rims lie in (idx ascending)
    r1 = min(idx[N - 1] // W + 2, h)
    near = np.zeros((r1 - r0) * W, np.int32)  # per unclipped texel, the largest region label (1..n) next to it
    rim = np.empty(min(9 * N, (r1 - r0) * W), np.int32)  # the rim texels (in the band), in the order first met
    m = 0
    for t in range(N):
        if depth[t] > 1.5:  # inside its region
            continue
        i = idx[t]
        r = i // W
        c = i - r * W
        label = lab[t] + 1
        for rr in range(max(r - 1, 0), min(r + 2, h)):
            for cc in range(max(c - 1, 0), min(c + 2, W)):
                if not upper[rr, cc]:
                    q = (rr - r0) * W + cc
                    if near[q] == 0:
                        rim[m] = q
                        m += 1
                        near[q] = label
                    elif label > near[q]:
                        near[q] = label
    level = np.zeros(n)
    count = np.zeros(n)
    flat = env_upper.reshape(h * W, 3)[r0 * W:]
    for j in range(m):
        q = rim[j]
        k = near[q] - 1
        level[k] += max(float(flat[q, 0]), float(flat[q, 1]), float(flat[q, 2]))
        count[k] += 1.0
    size, white = _region_white_counts(lab, full, n)
    out = np.empty(n)
    for k in range(n):
        lv = min(max(level[k] / max(count[k], 1.0) / max(clip, 1e-12), 0.0), 0.95)
        wt = min(max((white[k] / max(size[k], 1.0) - white_from) / (white_to - white_from), 0.0), 1.0)
        out[k] = (1.0 - lv) ** (power * wt)
    return out


@njit(**_JIT)
def thin_factors(depth, lab, pixel_texels, full, n, power, min_px):
    """:func:`probelit.probe.paper._thin_factors` (the same factors): ``depth`` (N,) each
    clipped texel's distance (texels) to the unclipped, ``lab`` (N,) its region 0..n-1,
    ``pixel_texels`` (N,) a frame pixel's width there in texels, ``full`` (N,) clipped in all
    three channels."""
    deepest = np.zeros(n)
    for t in range(depth.shape[0]):
        k = lab[t]
        deepest[k] = max(deepest[k], (float(depth[t]) - 0.5) / pixel_texels[t])
    white = _region_white_counts(lab, full, n)[1]
    out = np.ones(n)
    for k in range(n):
        if white[k] > 0.0:
            out[k] = min(max(deepest[k] / min_px, 0.05), 1.0) ** power
    return out


@njit(**_JIT)
def core_weighted_part(part, wflat, full, depth, lab, unmeasured, white_below, power):
    """:func:`probelit.probe.paper._core_weighted_part` (the same weights to rounding): ``part``
    (N, 3) the clipped channels' radiance, ``wflat`` (N,) weights, ``full`` (N,) clipped in all
    three, ``depth`` (N,) texels to the unclipped, ``lab`` (N,) regions 0..m-1,
    ``unmeasured`` (m,) bool. Returns ``part`` itself where no region is weighted."""
    N, m = lab.shape[0], unmeasured.shape[0]
    size, white = _region_white_counts(lab, full, m)
    sel = np.zeros(m, np.bool_)
    any_sel = False
    for k in range(m):
        if unmeasured[k] and white[k] > 0.0 and white[k] < white_below * size[k]:
            sel[k] = True
            any_sel = True
    if not any_sel:
        return part
    num = np.zeros(m)
    den = np.zeros(m)
    q = np.ones(N)
    for t in range(N):
        k = lab[t]
        if sel[k] and full[t]:
            q[t] = max(float(depth[t]), 1e-3) ** power
            pl = wflat[t] * (part[t, 0] + part[t, 1] + part[t, 2]) / 3.0
            num[k] += pl
            den[k] += pl * q[t]
    out = part.copy()
    for t in range(N):
        k = lab[t]
        if sel[k] and full[t]:
            f = q[t] * num[k] / max(den[k], 1e-30)
            for ch in range(3):
                out[t, ch] = part[t, ch] * f
    return out


@njit(**_JIT)
def blob_centre_weighted_part(part, wflat, full, depth_px, lab, mean_dz, white_from, cap, min_dz):
    """:func:`probelit.probe.paper._blob_centre_weighted_part` (the same weights to rounding):
    ``part`` (N, 3), ``wflat`` (N,), ``full`` (N,) bool, ``depth_px`` (N,) float32 frame pixels,
    ``lab`` (N,) regions 0..m-1, ``mean_dz`` (m,). Returns ``part`` itself where no region is
    weighted."""
    N, m = lab.shape[0], mean_dz.shape[0]
    size, white = _region_white_counts(lab, full, m)
    sel = np.zeros(m, np.bool_)
    any_sel = False
    for k in range(m):
        if white[k] >= white_from * size[k] and white[k] > 0.0 and mean_dz[k] >= min_dz:
            sel[k] = True
            any_sel = True
    if not any_sel:
        return part
    num = np.zeros((m, 3))
    den = np.zeros((m, 3))
    q = np.ones(N)
    for t in range(N):
        k = lab[t]
        if sel[k] and full[t]:
            q[t] = min(max(float(depth_px[t]), 1e-3), cap) ** 2
            for ch in range(3):
                pl = wflat[t] * part[t, ch]
                num[k, ch] += pl
                den[k, ch] += pl * q[t]
    out = part.copy()
    for t in range(N):
        k = lab[t]
        if sel[k] and full[t]:
            for ch in range(3):
                out[t, ch] = part[t, ch] * (q[t] * (num[k, ch] / max(den[k, ch], 1e-30)))
    return out


@njit(**_JIT)
def clipped_depth_px(frame, x0, y0, x1, y1, clip, map1, map2, idx, out):
    """:func:`probelit.probe.capture.clipped_depth_px` into ``out`` (flat, zeros) at the
    texels ``idx``: the frame's box [x0, x1) x [y0, y1) read for pixels with a channel at
    ``clip`` or over, a zero border round it, the 3 x 3 chamfer distance to the nearest
    unclipped pixel (as cv2.distanceTransform(.., DIST_L2, 3)), and at each texel's frame
    position (``map1`` (T, 2) int16, ``map2`` (T,) uint16 fixed point, flat) bilinear, 0 off
    the box."""
    hb, wb = y1 - y0 + 2, x1 - x0 + 2
    mask = np.zeros((hb, wb), np.bool_)
    c = np.float32(clip)
    for y in range(y0, y1):
        for x in range(x0, x1):
            if frame[y, x, 0] >= c or frame[y, x, 1] >= c or frame[y, x, 2] >= c:
                mask[y - y0 + 1, x - x0 + 1] = True
    d = _chamfer_distance(mask, 0, hb)
    for j in range(idx.shape[0]):
        t = idx[j]
        f = int(map2[t])
        ix = int(map1[t, 0]) - x0 + 1
        iy = int(map1[t, 1]) - y0 + 1
        fx = np.float32(f & 31) / np.float32(32.0)
        fy = np.float32(f >> 5) / np.float32(32.0)
        v = np.float32(0.0)
        for dy in range(2):
            yy = iy + dy
            if yy < 0 or yy >= hb:
                continue
            wy = fy if dy else np.float32(1.0) - fy
            for dx in range(2):
                xx = ix + dx
                if xx < 0 or xx >= wb:
                    continue
                wx = fx if dx else np.float32(1.0) - fx
                v += wy * wx * d[yy, xx]
        out[t] = v


@njit(**_JIT)
def _ball_hides(rx, ry, rz, dx, dy, dz, r2):
    """Whether a ball whose centre is at (rx, ry, rz) from a point, radius sqrt(``r2``), hides
    the unit direction (dx, dy, dz) from it (as ``paper._hidden_by_ball``)."""
    t = rx * dx + ry * dy + rz * dz
    return t > 0 and rx * rx + ry * ry + rz * rz - t * t < r2


@njit(**_JIT)
def _floor_point_pixel(x, y, z, R, t, K, width, height, ball_cx, ball_cy, ball_min_px):
    """(ok, ix, iy): the nearest frame pixel of the point (x, y, z) in M through the pose
    ``R``, ``t`` and the undistorted camera ``K``, ok when the point is in front of the camera,
    inside the ``width`` x ``height`` frame and more than ``ball_min_px`` from the ball's
    image centre (``ball_cx``, ``ball_cy``; ``ball_min_px`` < 0: no such test)."""
    X = R[0, 0] * x + R[0, 1] * y + R[0, 2] * z + t[0]
    Y = R[1, 0] * x + R[1, 1] * y + R[1, 2] * z + t[1]
    Z = R[2, 0] * x + R[2, 1] * y + R[2, 2] * z + t[2]
    if Z <= 1e-6:
        return False, 0, 0
    px = (K[0, 0] * X + K[0, 1] * Y) / Z + K[0, 2]
    py = K[1, 1] * Y / Z + K[1, 2]
    if not (px >= 0 and px <= width - 1 and py >= 0 and py <= height - 1):
        return False, 0, 0
    if ball_min_px >= 0 and math.sqrt((px - ball_cx) ** 2 + (py - ball_cy) ** 2) <= ball_min_px:
        return False, 0, 0
    return True, int(np.rint(px)), int(np.rint(py))


@njit(**_JIT)
def shadow_disc_samples(d, c, r, uv, half, reach_m, R, t, K, width, height, ball_cx, ball_cy, ball_min_px, frame):
    """The paper samples inside the ball's shadow ellipse of each unit light direction ``d``
    (J, 3) in M, as :func:`probelit.probe.paper.ball_shadow_shares` takes them (undistorted
    camera): offsets ``uv`` (S, 2) in ball radii (stretched by 1 / d.z along the shadow's
    length) round each shadow's centre on z = 0, kept when off the marker's black square
    (|x|, |y| < ``half``), within ``reach_m`` of the ball's foot, in front of the camera, in the
    frame and more than ``ball_min_px`` from the ball's image centre (``ball_cx``, ``ball_cy``;
    ``ball_min_px`` < 0: no such test). ``c`` (3,) ball centre in M, ``r`` radius (m); pose
    ``R`` (3, 3), ``t`` (3,); ``K`` (3, 3); ``frame`` (H, W, 3) float32.

    Returns the kept samples direction by direction: points (N, 3) in M, the frame's RGB at
    their nearest pixel (N, 3) float64, and the count per direction (J,)."""
    J, S = d.shape[0], uv.shape[0]
    pts = np.empty((J * S, 3))
    rgb = np.empty((J * S, 3))
    counts = np.zeros(J, np.int64)
    n = 0
    for j in range(J):
        dz = d[j, 2]
        reach = c[2] / dz
        cx, cy = c[0] - d[j, 0] * reach, c[1] - d[j, 1] * reach
        hn = max(math.sqrt(d[j, 0] ** 2 + d[j, 1] ** 2), 1e-9)
        ax, ay = d[j, 0] / hn, d[j, 1] / hn  # along the shadow (b = (-ay, ax) across it)
        for s_ in range(S):
            u, v = uv[s_, 0] / dz, uv[s_, 1]
            x = cx + r * (u * ax - v * ay)
            y = cy + r * (u * ay + v * ax)
            if abs(x) < half and abs(y) < half:
                continue  # on the black square
            if math.sqrt((x - c[0]) ** 2 + (y - c[1]) ** 2) >= reach_m:
                continue
            ok, ix, iy = _floor_point_pixel(x, y, 0.0, R, t, K, width, height, ball_cx, ball_cy, ball_min_px)
            if not ok:
                continue
            pts[n, 0], pts[n, 1], pts[n, 2] = x, y, 0.0
            for ch in range(3):
                rgb[n, ch] = frame[iy, ix, ch]
            counts[j] += 1
            n += 1
    return pts[:n].copy(), rgb[:n].copy(), counts


@njit(**_JIT)
def region_cell_parts(idx, width, dirs, weight, lab, slot, n_looks, cell):
    """:func:`probelit.probe.paper._region_parts`: the texels (flat indices ``idx`` (N,) of a map
    ``width`` wide, directions ``dirs`` (N, 3), weights (N,), regions ``lab`` (N,)) of the
    looked-up regions (``slot`` (n,) int: each region's look, -1 for none; ``n_looks`` looks)
    gathered per ``cell`` x ``cell`` texel cell and look. Returns (P, 3) unit weighted-mean
    directions, (P,) summed weights and (P,) looks, in order of cell, then look."""
    N = idx.shape[0]
    cw = width // cell
    bins = 0
    # each texel's key once (-1: not looked up), by unsigned divisions (the indices are
    # non-negative: the same quotients, without floor division's fix-ups)
    keys = np.empty(N, np.int64)
    uw, uc, ucw, ul = np.uint64(width), np.uint64(cell), np.uint64(cw), np.uint64(n_looks)
    for t in range(N):
        j = slot[lab[t]]
        if j >= 0:
            i = np.uint64(idx[t])
            y = i // uw
            key = np.int64(((y // uc) * ucw + (i - y * uw) // uc) * ul + np.uint64(j))
            keys[t] = key
            bins = max(bins, key + 1)
        else:
            keys[t] = -1
    wsum = np.zeros(bins)
    dsum = np.zeros((bins, 3))
    for t in range(N):
        key = keys[t]
        if key < 0:
            continue
        wt = max(float(weight[t]), 1e-12)
        wsum[key] += wt
        for a in range(3):
            dsum[key, a] += wt * dirs[t, a]
    P = 0
    for k in range(bins):
        P += wsum[k] > 0
    out_d = np.empty((P, 3))
    out_w = np.empty(P)
    out_j = np.empty(P, np.int64)
    p = 0
    for k in range(bins):
        if wsum[k] > 0:
            norm = max(math.sqrt(dsum[k, 0] ** 2 + dsum[k, 1] ** 2 + dsum[k, 2] ** 2), 1e-12)
            for a in range(3):
                out_d[p, a] = dsum[k, a] / norm
            out_w[p] = wsum[k]
            out_j[p] = k % n_looks
            p += 1
    return out_d, out_w, out_j


@njit(**_JIT)
def looked_up_parts(idx, width, dirs, weight, lab, looks, cell):
    """:func:`region_cell_parts` of the regions ``looks`` (n_looks,) (the k-th look: region
    looks[k]), the slot of each region built here (as :func:`probelit.probe.paper._region_parts`)."""
    top = 0
    for t in range(lab.shape[0]):
        top = max(top, lab[t])
    slot = np.full(top + 1, -1, np.int64)
    for k in range(looks.shape[0]):
        slot[looks[k]] = k
    return region_cell_parts(idx, width, dirs, weight, lab, slot, looks.shape[0], cell)


@njit(**_JIT)
def clipped_profile(pixel_density, idx, depth, wflat, h):
    """:func:`probelit.probe.paper.recover_clipped_energy`'s light profile of the clipped texels
    ``idx`` (N,) (flat, of a map ``h`` rows high): one frame pixel's width in texels (N,) from
    ``pixel_density`` (H*W,) frame pixels per steradian (at least 1e-3), the profile
    clip((``depth`` - 0.5) / it, 1e-3, 1) (N,) (``depth`` (N,) float32, the subtraction in
    float32 as NumPy does it) and the weights ``wflat`` (N,) times the profile."""
    N = idx.shape[0]
    texel = math.pi / h
    pixel_texels = np.empty(N)
    profile = np.empty(N)
    weight = np.empty(N)
    for t in range(N):
        v = np.float64(pixel_density[idx[t]])
        if v < 1e-3:  # (np.maximum: NaN stays)
            v = 1e-3
        pt = 1.0 / math.sqrt(v) / texel
        q = np.float64(np.float32(depth[t]) - np.float32(0.5)) / pt
        if q < 1e-3:  # (np.clip: NaN stays)
            q = 1e-3
        elif q > 1.0:
            q = 1.0
        pixel_texels[t] = pt
        profile[t] = q
        weight[t] = wflat[t] * q
    return pixel_texels, profile, weight


@njit(**_JIT)
def unit_rows(v, rows):
    """(len(rows), 3) rows ``rows`` of ``v`` (n, 3) over their norms (at least 1e-12; the norm
    summed in np.linalg.norm's order)."""
    out = np.empty((rows.shape[0], 3))
    for k in range(rows.shape[0]):
        i = rows[k]
        nrm = math.sqrt(v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + v[i, 2] * v[i, 2])
        if nrm < 1e-12:
            nrm = 1e-12
        for a in range(3):
            out[k, a] = v[i, a] / nrm
    return out


@njit(**_JIT)
def clipped_blob_directions(clipped, k, dirs_low, max_lights):
    """:func:`probelit.probe.capture.light_directions`: (<= max_lights, 3) unit mean directions
    of the largest 8-connected clipped regions above the horizon of ``clipped`` (H, W) bool, on
    the grid ``k`` times coarser whose cell counts as clipped when more than half its texels are
    (what cv2's area resize of the 0/1 mask rounds to 1); ``dirs_low`` (H/k, W/k, 3) the cells'
    directions. Regions are numbered in raster order (as cv2.connectedComponents) and ranked
    by cell count, ties in that order."""
    H, W = clipped.shape
    h, w = H // k, W // k
    low = np.zeros((h, w), np.bool_)
    half = (k * k) // 2
    cf = np.ascontiguousarray(clipped).reshape(-1)  # (flat, unsigned indices: no wrap checks)
    uW = np.uint64(W)
    for i in range(h):
        up = False
        for j in range(w):
            up |= dirs_low[i, j, 2] > 0
        if not up:
            continue
        hits = 0  # (a row of cells with nothing clipped, most of them, in one vectorised count)
        for p in range(np.uint64(i * k * W), np.uint64((i * k + k) * W)):
            hits += cf[p]
        if hits == 0:
            continue
        for j in range(w):
            if dirs_low[i, j, 2] <= 0:
                continue
            cnt = 0
            if k == 4:  # (the default grid: loops of known trip counts, unrolled; 12-19 -> 8-11 us)
                for yy in range(4):
                    row = np.uint64(4 * i + yy) * uW + np.uint64(4 * j)
                    for xx in range(4):
                        cnt += cf[row + np.uint64(xx)]
            else:
                for y in range(np.uint64(i * k), np.uint64(i * k + k)):
                    row = y * uW
                    for x in range(np.uint64(j * k), np.uint64(j * k + k)):
                        cnt += cf[row + x]
            low[i, j] = cnt > half
    n, label = _flood_regions(low, False)  # (no seam join: as cv2.connectedComponents)
    area = np.zeros(n, np.int64)
    sums = np.zeros((n, 3))
    for i in range(h):
        for j in range(w):
            q = label[i, j] - 1
            if q >= 0:
                area[q] += 1
                for a in range(3):
                    sums[q, a] += dirs_low[i, j, a]
    order = np.argsort(-area, kind="mergesort")[:max_lights]
    out = np.empty((order.shape[0], 3))
    for r in range(order.shape[0]):
        q = order[r]
        norm = max(math.sqrt(sums[q, 0] ** 2 + sums[q, 1] ** 2 + sums[q, 2] ** 2), 1e-12)
        for a in range(3):
            out[r, a] = sums[q, a] / norm
    return out


@njit(**_JIT)
def paper_samples(pts, ball_c, ball_r, margin, light_dirs, R, t, K, width, height, ball_cx, ball_cy, ball_min_px,
                  frame, clip_level):
    """:func:`probelit.probe.paper.paper_irradiance`'s samples (undistorted camera): the frame's
    RGB (M, 3) float64 at the nearest pixel of each paper point ``pts`` (N, 3) in M that is in
    front of the camera, in the frame, more than ``ball_min_px`` from the ball's image centre
    (< 0: no such test), not in the ball's shadow (the ball, ``ball_c`` (3,), radius ``ball_r``
    grown by ``margin``, off every ray along ``light_dirs`` (L, 3)) and not clipped in any
    channel (all below ``clip_level``). Also the count before the clip test."""
    N, L = pts.shape[0], light_dirs.shape[0]
    vals = np.empty((N, 3))
    rr = (margin * ball_r) ** 2
    # The frame's pixels are far apart and seldom in cache: the pixels are found first and read
    # in a loop of independent loads after (the misses overlap; within the tests' loop they
    # waited on each other)
    pix_y, pix_x = np.empty(N, np.uint64), np.empty(N, np.uint64)  # (in the frame: unsigned, see _U)
    n_in = 0
    for i in range(N):
        x, y, z = pts[i, 0], pts[i, 1], pts[i, 2]
        rx, ry, rz = ball_c[0] - x, ball_c[1] - y, ball_c[2] - z
        shadowed = False
        for k in range(L):
            if _ball_hides(rx, ry, rz, light_dirs[k, 0], light_dirs[k, 1], light_dirs[k, 2], rr):
                shadowed = True
                break
        if shadowed:
            continue
        ok, ix, iy = _floor_point_pixel(x, y, z, R, t, K, width, height, ball_cx, ball_cy, ball_min_px)
        if not ok:
            continue
        pix_y[n_in], pix_x[n_in] = iy, ix
        n_in += 1
    m = 0
    for a in range(n_in):
        iy, ix = pix_y[a], pix_x[a]
        r, g, b = frame[iy, ix, 0], frame[iy, ix, 1], frame[iy, ix, 2]
        if r < clip_level and g < clip_level and b < clip_level:
            vals[m, 0], vals[m, 1], vals[m, 2] = r, g, b
            m += 1
    return vals[:m].copy(), n_in


@njit(**_JIT)
def unclipped_block_means(env, clipped, rows, k):
    """(rows / k, W / k, 3) float32 means over k x k texel blocks of the first ``rows`` rows of
    ``env`` (H, W, 3) float32 with the ``clipped`` (H, W) texels counted as 0 (what an area
    resize of the masked map gives)."""
    W = env.shape[1]
    h, w = rows // k, W // k
    out = np.zeros((h, w, 3), np.float32)
    inv = np.float32(1.0 / (k * k))
    if k == 4:
        # (the 64 x 16 coarse map of a 256-wide probe map: each block by loops of known trip
        # counts over flat unsigned indices, the sums in the same order; 13 -> 11 us)
        ef, cf, of = np.ascontiguousarray(env).reshape(-1), np.ascontiguousarray(clipped).reshape(-1), out.reshape(-1)
        uW, uw, one, two = np.uint64(W), np.uint64(w), np.uint64(1), np.uint64(2)
        for i in range(np.uint64(h)):
            for j in range(uw):
                r = g = b = np.float32(0.0)
                for yy in range(4):
                    row = (np.uint64(4) * i + np.uint64(yy)) * uW + np.uint64(4) * j
                    for xx in range(4):
                        p = row + np.uint64(xx)
                        if not cf[p]:
                            q = np.uint64(3) * p
                            r += ef[q]
                            g += ef[q + one]
                            b += ef[q + two]
                o = (i * uw + j) * np.uint64(3)
                of[o], of[o + one], of[o + two] = r * inv, g * inv, b * inv
        return out
    for i in range(h):  # (other grids: the plain loop, the same sums in the same order)
        for j in range(w):
            r = g = b = np.float32(0.0)
            for y in range(i * k, i * k + k):
                uy = np.uint64(y)  # (unsigned: see kernels._U)
                for x in range(j * k, j * k + k):
                    ux = np.uint64(x)
                    if not clipped[uy, ux]:
                        r += env[uy, ux, 0]
                        g += env[uy, ux, 1]
                        b += env[uy, ux, 2]
            out[i, j, 0], out[i, j, 1], out[i, j, 2] = r * inv, g * inv, b * inv
    return out


_FLT_MAX = np.float32(3.4028235e38)


@njit(**_JIT)
def _flood_regions(mask, wrap):
    """8-connected regions of ``mask`` (H, W) bool, numbered 1.. in raster order of their first
    texel; with ``wrap`` the first and last columns are neighbours within a row (an equirect's
    seam, as :func:`probelit.probe.paper.clipped_components` joins them). Returns (count,
    labels (H, W) int32)."""
    H, W = mask.shape
    labels = np.zeros((H, W), np.int32)
    stack = np.empty((H * W, 2), np.int64)
    n = 0
    for i in range(H):
        for j in range(W):
            if not mask[i, j] or labels[i, j]:
                continue
            n += 1
            labels[i, j] = n
            stack[0, 0], stack[0, 1] = i, j
            top = 1
            while top > 0:
                top -= 1
                y, x = stack[top, 0], stack[top, 1]
                for yy in range(max(y - 1, 0), min(y + 2, H)):
                    for xx in range(max(x - 1, 0), min(x + 2, W)):
                        if mask[yy, xx] and not labels[yy, xx]:
                            labels[yy, xx] = n
                            stack[top, 0], stack[top, 1] = yy, xx
                            top += 1
                if wrap and (x == 0 or x == W - 1):
                    xx = W - 1 if x == 0 else 0
                    if mask[y, xx] and not labels[y, xx]:
                        labels[y, xx] = n
                        stack[top, 0], stack[top, 1] = y, xx
                        top += 1
    return n, labels


@njit(**_JIT)
def _chamfer_distance(mask, r0, r1):
    """(r1 - r0, W) float32 distance of each texel of rows r0..r1 of ``mask`` (H, W) bool to the
    nearest False texel of those rows: the two-pass 3 x 3 chamfer with OpenCV's DIST_L2 weights
    (0.955, 1.3693), as cv2.distanceTransform(.., DIST_L2, 3) (FLT_MAX where none is reachable)."""
    W = mask.shape[1]
    H = r1 - r0
    a, b = np.float32(0.955), np.float32(1.3693)
    d = np.empty((H, W), np.float32)
    for y in range(H):
        for x in range(W):
            if not mask[r0 + y, x]:
                d[y, x] = 0.0
                continue
            v = _FLT_MAX
            if y > 0:
                v = min(v, d[y - 1, x] + a)
                if x > 0:
                    v = min(v, d[y - 1, x - 1] + b)
                if x < W - 1:
                    v = min(v, d[y - 1, x + 1] + b)
            if x > 0:
                v = min(v, d[y, x - 1] + a)
            d[y, x] = v
    for y in range(H - 1, -1, -1):
        for x in range(W - 1, -1, -1):
            v = d[y, x]
            if v == 0:
                continue
            if y < H - 1:
                v = min(v, d[y + 1, x] + a)
                if x > 0:
                    v = min(v, d[y + 1, x - 1] + b)
                if x < W - 1:
                    v = min(v, d[y + 1, x + 1] + b)
            if x < W - 1:
                v = min(v, d[y, x + 1] + a)
            d[y, x] = v
    return d


@njit(**_JIT)
def _band_regions(m, W, idx, base, lab):
    """:func:`_flood_regions` (with the seam) of a band of rows: ``m`` (Hb*W,) the flat mask,
    W wide, ``idx`` - ``base`` (N,) its True texels in raster order (each region is seeded at
    its first, so numbered as there), ``lab`` (Hb*W,) int32 zeros, set to the labels. Returns
    the count. (Unsigned flat indices: see _U in probelit.probe.kernels.)"""
    N = idx.shape[0]
    L = m.shape[0]
    # (the stack holds each texel's row and column as well: no division per texel popped)
    stack_y = np.empty(N, np.uint64)
    stack_x = np.empty(N, np.uint64)
    uW = np.uint64(W)
    one = np.uint64(1)
    y_last = np.uint64(L) // uW - one
    n = 0
    for t in range(N):
        p0 = np.uint64(idx[t] - base)
        if lab[p0]:
            continue
        n += 1
        lab[p0] = n
        stack_y[0] = p0 // uW
        stack_x[0] = p0 - stack_y[0] * uW
        top = 1
        while top > 0:
            top -= 1
            y = stack_y[top]
            x = stack_x[top]
            xl = x - one if x > 0 else x
            xr = x + one if x + one < uW else x
            ylo = y - one if y > 0 else y
            yhi = y + one if y < y_last else y
            yy = ylo
            while yy <= yhi:
                row = yy * uW
                xx = xl
                while xx <= xr:
                    q = row + xx
                    if m[q] and not lab[q]:
                        lab[q] = n
                        stack_y[top] = yy
                        stack_x[top] = xx
                        top += 1
                    xx += one
                yy += one
            if x == 0 or x == uW - one:
                xx = uW - one if x == 0 else np.uint64(0)
                q = y * uW + xx
                if m[q] and not lab[q]:
                    lab[q] = n
                    stack_y[top] = y
                    stack_x[top] = xx
                    top += 1
    return n


@njit(**_JIT)
def _texel_chamfer(m, Hb, W, idx, base):
    """:func:`_chamfer_distance` (Hb*W,) float32 of a band of rows (``m`` (Hb*W,) the flat mask,
    W wide), visiting its True texels ``idx`` - ``base`` (N,, ascending) only: the others are 0,
    and each pass reads only texels before (forward) or after (backward) the one it sets in
    raster order, so going down the list and back up is the two full passes (a tenth of the
    texels of a typical band)."""
    a, b = np.float32(0.955), np.float32(1.3693)
    d = np.zeros(Hb * W, np.float32)
    uW = np.uint64(W)
    one = np.uint64(1)
    last = np.uint64((Hb - 1) * W)
    N = idx.shape[0]
    for t in range(N):
        i = np.uint64(idx[t] - base)
        y = i // uW
        x = i - y * uW
        v = _FLT_MAX
        if y > 0:
            up = i - uW
            v = min(v, d[up] + a)
            if x > 0:
                v = min(v, d[up - one] + b)
            if x + one < uW:
                v = min(v, d[up + one] + b)
        if x > 0:
            v = min(v, d[i - one] + a)
        d[i] = v
    for t in range(N - 1, -1, -1):
        i = np.uint64(idx[t] - base)
        y = i // uW
        x = i - y * uW
        v = d[i]
        if i < last:
            dn = i + uW
            v = min(v, d[dn] + a)
            if x > 0:
                v = min(v, d[dn - one] + b)
            if x + one < uW:
                v = min(v, d[dn + one] + b)
        if x + one < uW:
            v = min(v, d[i + one] + a)
        d[i] = v
    return d


@njit(**_JIT)
def clipped_regions(upper, core_fraction, min_core, dynamic, neck):
    """The clipped regions of :func:`probelit.probe.paper.recover_clipped_energy` in one pass:
    regions of ``upper`` (h, W) bool (8-connected, joined across the seam), the clipped texels'
    flat indices (N,) ascending, their distance (N,) float32 to the nearest unclipped texel
    (:func:`_chamfer_distance` on the rows that hold them, a row either side, as
    ``paper._depth``), and whether a region has two or more cores (its texels at least
    ``core_fraction`` of its largest distance and ``min_core`` from the unclipped, in
    separate connected parts, or a blob of :func:`blob_cores` with ``dynamic`` and ``neck``:
    :func:`probelit.probe.paper.split_at_cores` then splits it).
    Works on the band of rows that holds the clipped texels only.
    Returns (count, labels (h, W) int32, idx, depth, has_split, cores): ``cores`` (h, W) int32
    the cores numbered as :func:`region_cores` numbers them where has_split (for
    :func:`cores_in_regions`: they need not be found again), else an empty (0, W) array."""
    h, W = upper.shape
    labels = np.zeros((h, W), np.int32)
    N = 0
    first_row, last_row = h, -1
    for y in range(h):
        c = 0
        for x in range(W):
            c += upper[y, x]  # (branch-free: vectorised)
        if c > 0:
            N += c
            first_row = min(first_row, y)
            last_row = y
    idx = np.empty(N, np.int64)
    depth = np.empty(N, np.float32)
    if N == 0:
        return 0, labels, idx, depth, False, np.zeros((0, W), np.int32)
    r0, r1 = max(first_row - 1, 0), min(last_row + 2, h)
    Hb = r1 - r0
    base = r0 * W
    m = upper.reshape(-1)[base: base + Hb * W]  # (the band: a view, read only)
    t = 0
    for i in range(Hb * W):
        if m[np.uint64(i)]:
            idx[t] = base + i
            t += 1
    lab = labels.reshape(-1)[base: base + Hb * W]
    n = _band_regions(m, W, idx, base, lab)
    dist = _texel_chamfer(m, Hb, W, idx, base)
    reach = np.zeros(n + 1, np.float32)
    for t in range(N):
        p = np.uint64(idx[t] - base)
        v = dist[p]
        depth[t] = v
        r = np.uint64(lab[p])
        reach[r] = max(reach[r], v)
    core = np.zeros(Hb * W, np.bool_)
    n_core = 0
    cf, mc = np.float32(core_fraction), np.float32(min_core)
    for t in range(N):
        p = np.uint64(idx[t] - base)
        if dist[p] >= max(cf * reach[np.uint64(lab[p])], mc):
            core[p] = True
            n_core += 1
    core2 = core.reshape(Hb, W)
    band_labels = lab.reshape(Hb, W)
    n_core += _blob_cores_at(dist.reshape(Hb, W), band_labels, reach, core_fraction, min_core, dynamic, neck, core2,
                             idx, base)
    none = np.zeros((0, W), np.int32)
    if n_core < 2:
        return n, labels, idx, depth, False, none
    # the cores' own regions (as _flood_regions(core2, True) numbers them: seeded in raster
    # order), from the list of the core texels (all clipped, so among idx) in raster order
    core_at = np.empty(N, np.int64)
    q = 0
    for t in range(N):
        if core[np.uint64(idx[t] - base)]:
            core_at[q] = idx[t] - base
            q += 1
    core_lab = np.zeros(Hb * W, np.int32)
    _band_regions(core, W, core_at[:q], 0, core_lab)
    first_core = np.zeros(n + 1, np.int64)  # per region: the label of its first core
    for a in range(q):
        p = np.uint64(core_at[a])
        reg, cl = lab[p], core_lab[p]
        if first_core[reg] == 0:
            first_core[reg] = cl
        elif first_core[reg] != cl:
            cores = np.zeros((h, W), np.int32)  # (the cores in raster order, as region_cores numbers them)
            cores[r0:r1] = core_lab.reshape(Hb, W)
            return n, labels, idx, depth, True, cores
    return n, labels, idx, depth, False, none


@njit(**_JIT)
def _deeper(dist, y, x, yy, xx, W):
    """Texel (yy, xx) of ``dist`` is deeper than (y, x), ties going to the first in raster order."""
    a, b = dist[yy, xx], dist[y, x]
    return a > b or (a == b and yy * W + xx < y * W + x)


@njit(**_JIT)
def blob_cores(dist, labels, reach, core_fraction, min_core, dynamic, neck, core):
    """Marks in ``core`` (Hb, W) bool the cores of the small blobs of
    :func:`probelit.probe.paper.split_at_cores`, on a band of rows of the map: ``dist`` (Hb, W)
    float32 each clipped texel's distance to the unclipped (0 elsewhere), ``labels`` (Hb, W) its
    region, ``reach`` (n + 1,) each region's largest distance. A lamp joined by a neck to a
    region far deeper than itself (a broad bright sky) is not deep enough for the region's own
    cores (``core_fraction`` of its depth and ``min_core``), but it is a peak of its own: a peak
    texel p under the region's core level and at least ``min_core`` deep, whose part above the
    level L = min(``neck`` x its depth, its depth - ``dynamic``) (8-connected, and across the
    seam within a row) holds nothing deeper (ties: the first in raster order), is a blob; that
    part is its core. Blobs are taken deepest first, leaving out one whose part holds a blob's
    core already taken. Returns the number of blob cores marked."""
    Hb, W = dist.shape
    texels = np.arange(Hb * W)  # (every texel: the unclipped ones are skipped)
    return _blob_cores_at(dist, labels, reach, core_fraction, min_core, dynamic, neck, core, texels, 0)


@njit(**_JIT)
def _blob_cores_at(dist, labels, reach, core_fraction, min_core, dynamic, neck, core, texels, base):
    """:func:`blob_cores` with its peaks looked for among ``texels`` - ``base`` (N,) only, flat
    indices into the band in ascending order (the clipped texels: the others are skipped)."""
    Hb, W = dist.shape
    low = max(min_core, dynamic + 0.955)  # (0.955: the shallowest neck, one chamfer step)
    deep = False  # a region whose core level leaves room for a blob under it (most frames: none)
    for reg in range(1, reach.shape[0]):
        deep |= max(np.float32(core_fraction) * reach[reg], np.float32(min_core)) > low
    if not deep:
        return 0
    n_cand = 0
    cand = np.empty(texels.shape[0], np.int64)
    uW = np.uint64(W)
    for t in range(texels.shape[0]):
        up = np.uint64(texels[t] - base)  # (unsigned: no floor-division fix-ups)
        uy = up // uW
        y, x = np.int64(uy), np.int64(up - uy * uW)
        reg = labels[y, x]
        if reg == 0:
            continue
        d = dist[y, x]
        if d < low or d >= max(np.float32(core_fraction) * reach[reg], np.float32(min_core)):
            continue
        peak = True  # a local peak: no neighbour deeper (the rest cannot pass the test below)
        for yy in range(max(y - 1, 0), min(y + 2, Hb)):
            for xx in range(max(x - 1, 0), min(x + 2, W)):
                if (yy != y or xx != x) and _deeper(dist, y, x, yy, xx, W):
                    peak = False
        if W > 1 and x == 0 and _deeper(dist, y, x, y, W - 1, W):
            peak = False
        if W > 1 and x == W - 1 and _deeper(dist, y, x, y, 0, W):
            peak = False
        if peak:
            cand[n_cand] = y * W + x
            n_cand += 1
    if n_cand == 0:
        return 0
    key = np.empty(n_cand)
    for a in range(n_cand):
        key[a] = -dist[cand[a] // W, cand[a] % W]
    order = np.argsort(key, kind="mergesort")  # deepest first, ties in raster order
    stamp = np.zeros((Hb, W), np.int32)
    stack = np.empty((Hb * W, 2), np.int64)
    part = np.empty((Hb * W, 2), np.int64)
    marked = 0
    for a in range(n_cand):
        p = cand[order[a]]
        py, px = p // W, p % W
        level = min(np.float32(neck) * dist[py, px], dist[py, px] - np.float32(dynamic))
        stamp[py, px] = a + 1
        stack[0, 0], stack[0, 1] = py, px
        top, n_part, ok = 1, 0, True
        while top > 0 and ok:
            top -= 1
            y, x = stack[top, 0], stack[top, 1]
            part[n_part, 0], part[n_part, 1] = y, x
            n_part += 1
            if core[y, x] or _deeper(dist, py, px, y, x, W):
                ok = False  # a blob's core already, or deeper ground: not a blob
                break
            for yy in range(max(y - 1, 0), min(y + 2, Hb)):
                for xx in range(max(x - 1, 0), min(x + 2, W)):
                    if stamp[yy, xx] != a + 1 and dist[yy, xx] > level:
                        stamp[yy, xx] = a + 1
                        stack[top, 0], stack[top, 1] = yy, xx
                        top += 1
            if W > 1 and (x == 0 or x == W - 1):
                xx = W - 1 if x == 0 else 0
                if stamp[y, xx] != a + 1 and dist[y, xx] > level:
                    stamp[y, xx] = a + 1
                    stack[top, 0], stack[top, 1] = y, xx
                    top += 1
        if ok:
            for f in range(n_part):
                core[part[f, 0], part[f, 1]] = True
            marked += 1
    return marked


@njit(**_JIT)
def _texel_regions(labels, idx):
    """(N,) int64 the region of each clipped texel (flat indices ``idx`` into ``labels``)."""
    labels_flat = labels.reshape(-1)
    lab = np.empty(idx.shape[0], np.int64)
    for t in range(idx.shape[0]):
        lab[t] = labels_flat[idx[t]]
    return lab


@njit(**_JIT)
def region_cores(labels, n, idx, depth, core_fraction, min_core, dynamic, neck):
    """The cores of :func:`probelit.probe.paper.split_at_cores`: ``labels`` (h, W) int32 the n
    regions, ``idx`` (N,) the clipped texels' flat indices (ascending), ``depth`` (N,) their
    distances to the unclipped. A region's cores are its connected parts (8-connected, joined
    across the seam) at least ``core_fraction`` of its largest depth and ``min_core`` deep, and
    its blobs' cores (:func:`blob_cores`, with ``dynamic`` and ``neck``), numbered 1..nc in
    raster order of their first texel. Returns (nc, core (h, W) bool,
    core_labels (h, W) int32, region_of_core (nc + 1,) int64, split (n + 1,) bool: regions
    with two or more cores, and the box r0, r1, c0, c1 of the split regions' texels with a
    texel either side, clamped to the map); nc is 0 when fewer than two texels are cores."""
    h, W = labels.shape
    N = idx.shape[0]
    lab = _texel_regions(labels, idx)
    reach = np.zeros(n + 1, np.float32)
    for t in range(N):
        reach[lab[t]] = max(reach[lab[t]], depth[t])
    core = np.zeros((h, W), np.bool_)
    core_flat = core.reshape(-1)
    n_core = 0
    for t in range(N):
        if depth[t] >= max(np.float32(core_fraction) * reach[lab[t]], np.float32(min_core)):
            core_flat[idx[t]] = True
            n_core += 1
    if N:
        b0, b1 = idx[0] // W, idx[N - 1] // W + 1
        dist = np.zeros((b1 - b0, W), np.float32)
        dist_flat = dist.reshape(-1)
        for t in range(N):
            dist_flat[idx[t] - b0 * W] = depth[t]
        n_core += blob_cores(dist, labels[b0:b1], reach, core_fraction, min_core, dynamic, neck, core[b0:b1])
    core_labels = np.zeros((h, W), np.int32)
    if n_core < 2:
        return 0, core, core_labels, np.zeros(1, np.int64), np.zeros(n + 1, np.bool_), 0, 0, 0, 0
    r0, r1 = idx[0] // W, idx[N - 1] // W + 1
    nc, band = _flood_regions(core[r0:r1], True)
    core_labels[r0:r1] = band
    return _cores_split(n, idx, lab, nc, core, core_labels)


@njit(**_JIT)
def cores_in_regions(labels, n, idx, cores):
    """:func:`region_cores` from cores already found and numbered (``cores`` (h, W) int32, 0
    = none: :func:`clipped_regions` returns them): the same returns."""
    h, W = labels.shape
    lab = _texel_regions(labels, idx)
    nc = 0
    core = np.zeros((h, W), np.bool_)
    core_flat, cores_flat = core.reshape(-1), cores.reshape(-1)
    for t in range(idx.shape[0]):  # (cores are clipped texels: the others need no look)
        i = np.uint64(idx[t])
        c = cores_flat[i]
        if c > 0:
            core_flat[i] = True
            nc = max(nc, c)
    return _cores_split(n, idx, lab, nc, core, cores)


@njit(**_JIT)
def _cores_split(n, idx, lab, nc, core, core_labels):
    """The rest of :func:`region_cores` once its cores are labelled: each core's region, the
    regions with two or more, and their box (the same returns)."""
    h, W = core.shape
    N = idx.shape[0]
    split = np.zeros(n + 1, np.bool_)
    region_of_core = np.zeros(nc + 1, np.int64)
    count = np.zeros(n + 1, np.int64)
    core_labels_flat = core_labels.reshape(-1)
    for t in range(N):
        c = core_labels_flat[idx[t]]
        if c > 0 and region_of_core[c] == 0:
            region_of_core[c] = lab[t]
            count[lab[t]] += 1
    for reg in range(1, n + 1):
        split[reg] = count[reg] >= 2
    y0, y1, x0, x1 = h, -1, W, -1
    uW = np.uint64(W)
    for t in range(N):
        if split[lab[t]]:
            i = np.uint64(idx[t])  # (unsigned: no floor-division fix-ups)
            uy = i // uW
            y, x = np.int64(uy), np.int64(i - uy * uW)
            y0, y1, x0, x1 = min(y0, y), max(y1, y), min(x0, x), max(x1, x)
    if y1 < 0:
        return nc, core, core_labels, region_of_core, split, 0, 0, 0, 0
    return (nc, core, core_labels, region_of_core, split, max(y0 - 1, 0), min(y1 + 2, h), max(x0 - 1, 0),
            min(x1 + 2, W))


@njit(**_JIT)
def assign_to_cores(labels, n, idx, core_labels, nc, region_of_core, split, near, r0, c0):
    """The split labels of :func:`probelit.probe.paper.split_at_cores`: each texel of a split
    region goes to its nearest core, ``near`` (r1 - r0, c1 - c0) int32 the nearest core texel's
    label of each texel of the box from ``r0``, ``c0`` (cv2.distanceTransformWithLabels,
    DIST_LABEL_PIXEL), where that core is one of its own region's; the regions are then
    numbered 1..count, the unsplit ones first in their order, then the split parts in their
    cores' order. Returns (count, labels (h, W) int32)."""
    h, W = labels.shape
    N = idx.shape[0]
    bh, bw = near.shape
    # (flat, unsigned indices: no wrap check per access, no floor-division fix-ups)
    near_flat = np.ascontiguousarray(near).reshape(-1)
    ubw, uW = np.uint64(bw), np.uint64(W)
    n_near = 0
    for p in range(np.uint64(bh * bw)):
        n_near = max(n_near, near_flat[p])
    ours = np.zeros(n_near + 1, np.int64)  # a core texel's label -> its core
    for y in range(bh):
        row = core_labels[r0 + y]
        base = np.uint64(y) * ubw
        for x in range(np.uint64(bw)):
            c = row[np.uint64(c0) + x]
            if c > 0:
                ours[near_flat[base + x]] = c
    new = np.empty(N, np.int64)
    labels_flat = labels.reshape(-1)
    ur0, uc0 = np.uint64(r0), np.uint64(c0)
    for t in range(N):
        i = np.uint64(idx[t])
        reg = labels_flat[i]
        new[t] = reg
        if split[reg]:  # (its texels lie in the box: the unsigned offsets below are in range)
            y = i // uW
            c = ours[near_flat[(y - ur0) * ubw + (i - y * uW - uc0)]]
            if region_of_core[c] == reg:
                new[t] = n + c
    lut = np.zeros(n + nc + 1, np.int32)
    for t in range(N):
        lut[new[t]] = 1
    count = 0
    for v in range(1, n + nc + 1):
        if lut[v]:
            count += 1
            lut[v] = count
    out = np.zeros((h, W), np.int32)
    out_flat = out.reshape(-1)
    for t in range(N):
        out_flat[idx[t]] = lut[new[t]]
    return count, out


@njit(**_JIT)
def hidden_known_irradiance(known, dirs, wts, d, dist, radius):
    """:func:`probelit.probe.paper.hidden_irradiance`: (J, 3) +Z irradiance of the coarse map
    ``known`` (N, 3) float32 (texel directions ``dirs`` (N, 3), weights ``wts`` (N,)
    max(d.z, 0) dω) inside the cone of half-angle asin(radius / dist[j]) round each ``d``
    (J, 3), the part of the sky the ball hides from a floor point that far along d."""
    J, N = d.shape[0], dirs.shape[0]
    out = np.zeros((J, 3))
    for j in range(J):
        q = radius / max(dist[j], radius)
        cos_half = math.sqrt(min(max(1.0 - q * q, 0.0), 1.0))
        for i in range(N):
            if d[j, 0] * dirs[i, 0] + d[j, 1] * dirs[i, 1] + d[j, 2] * dirs[i, 2] > cos_half:
                for ch in range(3):
                    out[j, ch] += float(known[i, ch]) * wts[i]
    return out


@njit(**_JIT)
def shadow_sample_darkness(d, c, r, uv, half, reach_m, R, t, K, width, height, ball_cx, ball_cy, ball_min_px, frame,
                           L_open, known, known_dirs, known_wts, albedo_over_pi):
    """:func:`probelit.probe.paper._shadow_samples` (undistorted camera) in one call: the samples
    of :func:`shadow_disc_samples` (same arguments) turned into (N, 3) from each sample to the
    ball's centre ``c``, (N, 3) darkness 1 - RGB / ``L_open`` (3,) less, where ``known`` (M, 3)
    float32 has texels (M > 0; directions ``known_dirs`` (M, 3), weights ``known_wts`` (M,)),
    the irradiance it puts into the sample's shadow disc (:func:`hidden_known_irradiance`) times
    ``albedo_over_pi`` / ``L_open``, clipped to [0, 1]; and the count per direction (J,)."""
    kept, rgb, counts = shadow_disc_samples(d, c, r, uv, half, reach_m, R, t, K, width, height, ball_cx, ball_cy,
                                            ball_min_px, frame)
    N, J = kept.shape[0], d.shape[0]
    dark = np.empty((N, 3))
    for s_ in range(N):
        for ch in range(3):
            dark[s_, ch] = 1.0 - rgb[s_, ch] / L_open[ch]
    if known.shape[0] > 0 and N > 0:
        reach = np.empty(J)
        for j in range(J):
            reach[j] = c[2] / d[j, 2]
        hidden = hidden_known_irradiance(known, known_dirs, known_wts, d, reach, r)
        s_ = 0
        for j in range(J):
            for _ in range(counts[j]):
                for ch in range(3):
                    dark[s_, ch] -= hidden[j, ch] * albedo_over_pi / L_open[ch]
                s_ += 1
    rel = np.empty((N, 3))
    for s_ in range(N):
        for ch in range(3):
            rel[s_, ch] = c[ch] - kept[s_, ch]
            v = dark[s_, ch]  # (as np.clip: NaN and -0.0 stay)
            if v < 0.0:
                dark[s_, ch] = 0.0
            elif v > 1.0:
                dark[s_, ch] = 1.0
    return rel, dark, counts


@njit(**_JIT)
def shadow_design(rel, d, radius, src_d, src_w, src_j):
    """(N, J) fraction of each looked-up light the ball hides from each paper sample (``rel``
    (N, 3) from the sample to the ball's centre, ``radius`` m): a light j is the parts p with
    ``src_j[p]`` == j (directions ``src_d`` (P, 3), weights ``src_w`` (P,); -1: none), or, where
    no part is given (P = 0), the single direction d[j] (``d`` (J, 3))."""
    N, J, P = rel.shape[0], d.shape[0], src_d.shape[0]
    A = np.zeros((N, J))
    r2 = radius * radius
    if P == 0:
        for s_ in range(N):
            for j in range(J):
                if _ball_hides(rel[s_, 0], rel[s_, 1], rel[s_, 2], d[j, 0], d[j, 1], d[j, 2], r2):
                    A[s_, j] = 1.0
        return A
    wsum = np.zeros(J)
    for p in range(P):
        if src_j[p] >= 0:
            wsum[src_j[p]] += src_w[p]
    for s_ in range(N):
        for p in range(P):
            j = src_j[p]
            if j >= 0 and _ball_hides(rel[s_, 0], rel[s_, 1], rel[s_, 2], src_d[p, 0], src_d[p, 1], src_d[p, 2], r2):
                A[s_, j] += src_w[p] / max(wsum[j], 1e-30)
    return A


@njit(**_JIT)
def _point_residuals(At, rel, r2, cand, Ginv, r0, R0, which, res):
    """Residual of the fit with each candidate ``which`` (a point light along cand[q]) added as a
    column, written to res[q] (inf where the column adds nothing or darkens negatively);
    ``At`` (J, N) the design's transpose. (Branch-free inner loops: the samples' hidden or not
    is data, which a branch would mispredict.)"""
    J, N = At.shape
    rx, ry, rz = rel[:, 0].copy(), rel[:, 1].copy(), rel[:, 2].copy()
    rr = rx * rx + ry * ry + rz * rz
    ins = np.empty(N, np.bool_)  # the samples the candidate's shadow covers
    hit = np.empty(N, np.uint64)  # ... listed, ascending
    t = np.empty(J)
    for q in which:
        dx, dy, dz = cand[q, 0], cand[q, 1], cand[q, 2]
        for s_ in range(N):  # (no dependence between samples: vectorised)
            along = rx[s_] * dx + ry[s_] * dy + rz[s_] * dz
            ins[s_] = (along > 0) & (rr[s_] - along * along < r2)
        m = 0
        for s_ in range(N):
            hit[m] = s_  # (written always, kept where inside: no branch)
            m += ins[s_]
        # h^T h, h^T r0 and A^T h summed over the covered samples only, in the same order: the
        # others add zeros (exactly: the design's entries are finite and non-negative; h^T r0
        # can differ in the sign of a zero, which the tests below do not see), and these
        # sums, chains of dependent adds, took most of the time over all samples
        hh = float(m)
        hr = 0.0
        for k in range(m):
            hr += r0[hit[k]]
        for a in range(J):
            acc = 0.0
            for k in range(m):
                acc += At[a, hit[k]]
            t[a] = acc
        for a in range(J):
            z = 0.0
            for c in range(J):
                z += Ginv[a, c] * t[c]
            hh -= t[a] * z
        if hh > 1e-9 * N and hr > 0:
            res[q] = R0 - hr * hr / hh
        else:
            res[q] = np.inf


@njit(**_JIT)
def _set_within(res, cand, tolerance, max_residual, R0, cos_spread):
    """(best, S, mean direction (3,), ok) of :func:`locate_point`'s test on the residuals so far."""
    Q = res.shape[0]
    best = 0
    for q in range(1, Q):
        if res[q] < res[best]:
            best = q
    m = np.zeros(3)
    if not res[best] <= max_residual * R0:
        return best, np.zeros(0, np.int64), m, False
    lim = res[best] + tolerance * res[best]
    n = 0
    for q in range(Q):
        if res[q] <= lim:
            n += 1
    S = np.empty(n, np.int64)
    n = 0
    for q in range(Q):
        if res[q] <= lim:
            S[n] = q
            n += 1
            for c in range(3):
                m[c] += cand[q, c]
    norm = max(math.sqrt(m[0] * m[0] + m[1] * m[1] + m[2] * m[2]), 1e-12)
    for c in range(3):
        m[c] /= norm
    for q in S:
        if cand[q, 0] * m[0] + cand[q, 1] * m[1] + cand[q, 2] * m[2] < cos_spread:
            return best, S, m, False
    return best, S, m, True


@njit(**_JIT)
def locate_point(A, b, rel, radius, dirs, tex_idx, tex_region, region, width, stride, max_residual, tolerance,
                 max_spread_deg):
    """As :func:`probelit.probe.paper._locate_point`: (best texel, set S (M,) int64, both
    indices into the texels ``dirs`` (T, 3), ``tex_idx`` (T,) of a map ``width`` wide) where the
    ball's shadow locates a point light among the texels whose ``tex_region`` is ``region``;
    best = -1 where it does not."""
    mine = np.flatnonzero(tex_region == region)
    cand = dirs[mine]
    cand_idx = tex_idx[mine]
    best, S = _locate_in(A, b, rel, radius, cand, cand_idx, width, stride, max_residual, tolerance, max_spread_deg)
    if best < 0:
        return -1, S
    return mine[best], mine[S]


@njit(**_JIT)
def _locate_in(A, b, rel, radius, cand, cand_idx, width, stride, max_residual, tolerance, max_spread_deg):
    """:func:`locate_point` on the region's texels (indices into ``cand`` (Q, 3))."""
    N, J = A.shape
    Q = cand.shape[0]
    none = np.zeros(0, np.int64)
    if N <= J + 1 or Q == 0:
        return -1, none
    G = A.T @ A
    tr = 0.0
    for a in range(J):
        tr += G[a, a]
    ridge = 1e-9 * max(tr / J, 1e-12)
    for a in range(J):
        G[a, a] += ridge
    Ginv = _solve_small(G, np.eye(J))
    Atb = A.T @ b
    x = np.zeros(J)  # the regions' fit (once, not per sample: the same sums)
    for a in range(J):
        x_a = 0.0
        for c in range(J):
            x_a += Ginv[a, c] * Atb[c]
        x[a] = x_a
    r0 = b.copy()
    R0 = 0.0
    for s_ in range(N):
        for a in range(J):
            r0[s_] -= A[s_, a] * x[a]
        R0 += r0[s_] * r0[s_]
    if R0 <= 1e-12:
        return -1, none
    r2 = radius * radius
    res = np.full(Q, np.inf)
    tried = np.zeros(Q, np.bool_)
    n_tried = 0
    # (one integer division per candidate, and a mask for a power-of-two stride: 64-bit
    # divisions cost tens of cycles each)
    pow2 = stride > 0 and (stride & (stride - 1)) == 0
    for q in range(Q):
        i = cand_idx[q]
        y = i // width
        x = i - y * width
        if pow2 and i >= 0:
            on = (y & (stride - 1)) == 0 and (x & (stride - 1)) == 0
        else:
            on = y % stride == 0 and x % stride == 0
        if on:
            tried[q] = True
            n_tried += 1
    if n_tried == 0:
        tried[:] = True
    At = np.ascontiguousarray(A.T)
    _point_residuals(At, rel, r2, cand, Ginv, r0, R0, np.flatnonzero(tried), res)
    step = stride * 2 * math.pi / width
    best, S, _, ok = _set_within(res, cand, tolerance, np.inf, R0, math.cos(math.radians(max_spread_deg) + 0.5 * step))
    if not ok:
        return -1, none
    reach = math.cos(1.5 * step)  # the other candidates round the best
    bx, by, bz = cand[best, 0], cand[best, 1], cand[best, 2]
    n_near = 0
    for q in range(Q):
        if not tried[q] and cand[q, 0] * bx + cand[q, 1] * by + cand[q, 2] * bz >= reach:
            n_near += 1
    near = np.empty(n_near, np.int64)
    n_near = 0
    for q in range(Q):
        if not tried[q] and cand[q, 0] * bx + cand[q, 1] * by + cand[q, 2] * bz >= reach:
            near[n_near] = q
            n_near += 1
    _point_residuals(At, rel, r2, cand, Ginv, r0, R0, near, res)
    best, S, _, ok = _set_within(res, cand, tolerance, max_residual, R0, math.cos(math.radians(max_spread_deg)))
    if not ok:
        return -1, none
    return best, S


@njit(**_JIT)
def _solve_small(G, R):
    """Solution X (J, C) of G X = R for a small square G (J, J) (Gaussian elimination with
    partial pivoting, on copies)."""
    J, C = R.shape
    M = G.copy()
    X = R.copy()
    for k in range(J):
        p = k
        for i in range(k + 1, J):
            if abs(M[i, k]) > abs(M[p, k]):
                p = i
        if p != k:
            for j in range(J):
                M[k, j], M[p, j] = M[p, j], M[k, j]
            for c in range(C):
                X[k, c], X[p, c] = X[p, c], X[k, c]
        piv = M[k, k]
        if piv == 0.0:
            continue
        for i in range(k + 1, J):
            f = M[i, k] / piv
            if f != 0.0:
                for j in range(k, J):
                    M[i, j] -= f * M[k, j]
                for c in range(C):
                    X[i, c] -= f * X[k, c]
    for k in range(J - 1, -1, -1):
        for c in range(C):
            acc = X[k, c]
            for j in range(k + 1, J):
                acc -= M[k, j] * X[j, c]
            X[k, c] = acc / M[k, k] if M[k, k] != 0.0 else 0.0
    return X


@njit(**_JIT)
def _nnls_one(A, G, b, Atb):
    """Non-negative least squares min ||A x - b||, x >= 0 (Lawson and Hanson's active set,
    as scipy.optimize.nnls), for a few columns: ``G`` = A^T A and ``Atb`` = A^T b given."""
    N, J = A.shape
    x = np.zeros(J)
    passive = np.zeros(J, np.bool_)
    anorm = 0.0
    for j in range(J):
        col = 0.0
        for i in range(N):
            col += abs(A[i, j])
        anorm = max(anorm, col)
    tol = 10.0 * 2.220446049250313e-16 * anorm * max(N, J)
    for _ in range(3 * J + 3):
        # gradient w = A^T (b - A x) = Atb - G x
        best, t = tol, -1
        for j in range(J):
            if not passive[j]:
                w = Atb[j]
                for k in range(J):
                    w -= G[j, k] * x[k]
                if w > best:
                    best, t = w, j
        if t < 0:
            break
        passive[t] = True
        for _inner in range(3 * J + 3):
            idx = np.flatnonzero(passive)
            m = idx.shape[0]
            Gp = np.empty((m, m))
            rp = np.empty((m, 1))
            for a in range(m):
                rp[a, 0] = Atb[idx[a]]
                for c in range(m):
                    Gp[a, c] = G[idx[a], idx[c]]
            zp = _solve_small(Gp, rp)
            if np.all(zp[:, 0] > 0):
                x[:] = 0.0
                for a in range(m):
                    x[idx[a]] = zp[a, 0]
                break
            alpha = 1.0
            for a in range(m):
                if zp[a, 0] <= 0:
                    j = idx[a]
                    alpha = min(alpha, x[j] / (x[j] - zp[a, 0]))
            for a in range(m):
                j = idx[a]
                x[j] += alpha * (zp[a, 0] - x[j])
                if x[j] <= tol:
                    x[j] = 0.0
                    passive[j] = False
    return x


@njit(**_JIT)
def nonneg_least_squares3(A, B):
    """(J, 3) non-negative least-squares solutions of A x = B[:, c] (A (N, J), B (N, 3)), as
    :func:`probelit.probe.paper._nnls3`: one ridge-stabilised normal-equation solve for the
    three channels; a channel with a negative entry is solved again by :func:`_nnls_one`."""
    N, J = A.shape
    G = A.T @ A
    AtB = A.T @ B
    tr = 0.0
    for j in range(J):
        tr += G[j, j]
    ridge = 1e-9 * max(tr / J, 1e-12)
    Gr = G.copy()
    for j in range(J):
        Gr[j, j] += ridge
    X = _solve_small(Gr, AtB)
    for c in range(3):
        neg = False
        for j in range(J):
            if X[j, c] < 0:
                neg = True
        if neg:
            X[:, c] = _nnls_one(A, G, np.ascontiguousarray(B[:, c]), np.ascontiguousarray(AtB[:, c]))
    return X
