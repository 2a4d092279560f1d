"""Compiled (numba) kernels of the lighting stage.

The NumPy implementation in :mod:`probelit.lighting.lights` is vectorised per level of the
median cut: a dozen array calls per level on arrays of at most 64 boxes, where the per-call
overhead is the cost. The kernel below runs the same cuts box by box; it reproduces the
reference's boxes exactly (same float64 sums and comparisons) and the tests compare the two.
Compiled on first use and cached on disk (``cache=True``).
"""

from __future__ import annotations

import numpy as np
from numba import njit

_JIT = dict(cache=True, fastmath=False, nogil=True)


@njit(**_JIT)
def median_cut_boxes(cums, sin_c, dth, dph, h, w, levels):
    """(4, K) int64 boxes (rows r0, r1, c0, c1; half-open, coarse cells) of a median cut of an
    h x w cell grid into up to 2^levels boxes, in the order the reference builds them (first
    halves in place, second halves appended per level).

    ``cums`` (2, L, L) float64 energy cut tables (lights._cut_tables: [0] the summed-area
    table, [1] its transpose, padded); ``sin_c`` (h + 1,) sin(polar angle) at the cell rows;
    ``dth``, ``dph`` the cell's polar and azimuthal extent (radians). A box is split across
    its longer side as an angle (the azimuthal side times sin theta at its middle row), at the
    first position whose cumulative energy reaches half of the box's.
    """
    n_max = 1 << levels
    B = np.zeros((4, n_max), np.int64)
    B[1, 0], B[3, 0] = h, w
    n = 1
    L = cums.shape[2]
    for _ in range(levels):
        n_new = n
        for k in range(n):
            r0, r1, c0, c1 = B[0, k], B[1, k], B[2, k], B[3, k]
            ang_w = (c1 - c0) * dph * sin_c[(r0 + r1) // 2]
            can_c, can_r = (c1 - c0) >= 2, (r1 - r0) >= 2
            split_c = can_c and ((ang_w >= (r1 - r0) * dth) or not can_r)
            if not (split_c or can_r):
                continue
            axis = 0 if split_c else 1
            b0, b1 = (r0, r1) if split_c else (c0, c1)  # the band summed over
            s0, s1 = (c0, c1) if split_c else (r0, r1)  # the side that is cut
            lo = cums[axis, b1, s0] - cums[axis, b0, s0]
            hi = cums[axis, b1, s1] - cums[axis, b0, s1]
            half = 0.5 * (lo + hi)
            below = 0  # entries under half: the cumulative sum is non-decreasing
            for i in range(L):
                if cums[axis, b1, i] - cums[axis, b0, i] < half:
                    below += 1
            cut = min(max(below, s0 + 1), s1 - 1)
            upper = 3 if split_c else 1
            for j in range(4):
                B[j, n_new] = B[j, k]
            B[upper, k] = cut
            B[upper - 1, n_new] = cut
            n_new += 1
        if n_new == n:
            break
        n = n_new
    return B[:, :n].copy()


@njit(**_JIT)
def merge_boxes(energy, density, moment, close, min_energy, max_clusters, cos_merge):
    """Greedy clusters of median-cut boxes, as :func:`probelit.lighting.lights.median_cut_lights`
    builds them: seeds in order of ``density`` (K,) (stable), each taking the unassigned boxes
    ``close`` (K, K) bool to it, until what is left of ``energy`` (K,) falls under
    ``min_energy`` or ``max_clusters`` are made; then clusters whose energy-weighted mean
    directions (from ``moment`` (K, 3)) are within ``cos_merge`` are joined, the closest pair
    first (as ``_merge_close_clusters``).

    Returns per box its cluster (K,) int64 (-1: none) and per cluster (n,) its energy and its
    seed density (the densest of a joined pair), clusters in order of creation."""
    K = energy.shape[0]
    label = np.full(K, -1, np.int64)
    assigned = energy <= 0
    e_c = np.zeros(K)
    d_c = np.zeros(K)
    free = 0.0
    for i in range(K):
        free += energy[i]
    n = 0
    for seed in np.argsort(-density, kind="mergesort"):
        if free < min_energy or n >= max_clusters:
            break
        if assigned[seed]:
            continue
        e = 0.0
        for j in range(K):
            if (close[seed, j] and not assigned[j]) or j == seed:
                assigned[j] = True
                label[j] = n
                e += energy[j]
        free -= e
        e_c[n], d_c[n] = e, density[seed]
        n += 1
    while n > 1:
        mom = np.zeros((n, 3))
        for j in range(K):
            if label[j] >= 0:
                for a in range(3):
                    mom[label[j], a] += moment[j, a]
        for c in range(n):
            norm = max(np.sqrt(mom[c, 0] ** 2 + mom[c, 1] ** 2 + mom[c, 2] ** 2), 1e-12)
            for a in range(3):
                mom[c, a] /= norm
        best, bi, bj = -2.0, 0, 0
        for i in range(n):
            for j in range(n):
                if i != j:
                    cij = mom[i, 0] * mom[j, 0] + mom[i, 1] * mom[j, 1] + mom[i, 2] * mom[j, 2]
                    if cij > best:
                        best, bi, bj = cij, i, j
        if best < cos_merge:
            break
        lo, hi = min(bi, bj), max(bi, bj)
        e_c[lo] += e_c[hi]
        d_c[lo] = max(d_c[lo], d_c[hi])
        for c in range(hi, n - 1):
            e_c[c], d_c[c] = e_c[c + 1], d_c[c + 1]
        for j in range(K):
            if label[j] == hi:
                label[j] = lo
            elif label[j] > hi:
                label[j] -= 1
        n -= 1
    return label, e_c[:n].copy(), d_c[:n].copy()


@njit(**_JIT)
def upper_moments(env, sa, dx, dy, dz, block):
    """(h, w, 7) float32 per coarse cell means (block x block pixels) of the upper-hemisphere
    rows of ``env`` (H, W, 3) float32, as :func:`probelit.lighting.lights._upper_moments`:
    RGB radiance x dω (3), luminance x dω x direction (3), luminance x dω (1); ``sa`` (H/2, W)
    pixel solid angles and ``dx``, ``dy``, ``dz`` (H/2, W) pixel directions."""
    H2, W = sa.shape
    h, w = H2 // block, W // block
    out = np.zeros((h, w, 7), np.float32)
    inv = np.float32(1.0 / (block * block))
    # (flat, C-contiguous arrays and unsigned indices: numba checks a signed index for
    # wrapping on every access; 18 -> 11 us on a 128 x 64 map)
    ef, saf, dxf, dyf, dzf, of = env.reshape(-1), sa.reshape(-1), dx.reshape(-1), dy.reshape(-1), dz.reshape(-1), \
        out.reshape(-1)
    one, ub, uW, uw = np.uint64(1), np.uint64(block), np.uint64(W), np.uint64(w)
    if block == 2:
        # (a probe map at work_width 128: 2 x 2 cells, the loops' trip counts known to the
        # compiler and unrolled; the same sums in the same order, 11 -> 4.4 us)
        for i in range(np.uint64(h)):
            for j in range(uw):
                a0 = a1 = a2 = a3 = a4 = a5 = a6 = np.float32(0.0)
                for yy in range(2):
                    y = np.uint64(2) * i + np.uint64(yy)
                    for xx in range(2):
                        p = y * uW + np.uint64(2) * j + np.uint64(xx)
                        a0, a1, a2, a3, a4, a5, a6 = _add_moments(ef, saf, dxf, dyf, dzf, p, a0, a1, a2, a3, a4,
                                                                  a5, a6)
                _store_moments(of, (i * uw + j) * np.uint64(7), inv, a0, a1, a2, a3, a4, a5, a6)
        return out
    for i in range(np.uint64(h)):
        for j in range(uw):
            # (seven scalar sums: a small array per cell is a heap allocation in numba)
            a0 = a1 = a2 = a3 = a4 = a5 = a6 = np.float32(0.0)
            for y in range(i * ub, (i + one) * ub):
                for x in range(j * ub, (j + one) * ub):
                    a0, a1, a2, a3, a4, a5, a6 = _add_moments(ef, saf, dxf, dyf, dzf, y * uW + x, a0, a1, a2, a3,
                                                              a4, a5, a6)
            _store_moments(of, (i * uw + j) * np.uint64(7), inv, a0, a1, a2, a3, a4, a5, a6)
    return out


@njit(inline="always")
def _add_moments(ef, saf, dxf, dyf, dzf, p, a0, a1, a2, a3, a4, a5, a6):
    """:func:`upper_moments`' seven sums with pixel ``p`` (flat, unsigned) added, each rounded to
    float32 at every step, as the float32 array was."""
    one = np.uint64(1)
    wt = saf[p]
    q = np.uint64(3) * p
    r, g, b = ef[q] * wt, ef[q + one] * wt, ef[q + np.uint64(2)] * wt
    lum = np.float32(0.2126) * r + np.float32(0.7152) * g + np.float32(0.0722) * b
    return (np.float32(a0 + r), np.float32(a1 + g), np.float32(a2 + b), np.float32(a3 + lum * dxf[p]),
            np.float32(a4 + lum * dyf[p]), np.float32(a5 + lum * dzf[p]), np.float32(a6 + lum))


@njit(inline="always")
def _store_moments(of, o, inv, a0, a1, a2, a3, a4, a5, a6):
    """A cell's seven means into the flat output ``of`` from offset ``o``."""
    one = np.uint64(1)
    of[o], of[o + one], of[o + np.uint64(2)] = a0 * inv, a1 * inv, a2 * inv
    of[o + np.uint64(3)], of[o + np.uint64(4)] = a3 * inv, a4 * inv
    of[o + np.uint64(5)], of[o + np.uint64(6)] = a5 * inv, a6 * inv


@njit(**_JIT)
def core_solid_angles(env, d_rows, sa, directions, cos_window):
    """(K,) solid angle (sr) of the upper-hemisphere pixels above half the peak luminance
    within the cone ``cos_window`` of each unit direction (K, 3), as
    :func:`probelit.lighting.lights._core_extents` (0 where the cone holds no light).
    ``env`` (H, W, 3) float32; ``d_rows`` (3, N) float32 and ``sa`` (N,) float32 the N = H/2 W
    upper pixels' directions and solid angles."""
    K = directions.shape[0]
    N = sa.shape[0]
    flat = env.reshape(-1)  # (C-contiguous; unsigned indices below: see upper_moments)
    dx, dy, dz = d_rows[0], d_rows[1], d_rows[2]
    one, uN = np.uint64(1), np.uint64(N)
    lum = np.empty(N, np.float32)
    for t in range(uN):
        u = np.uint64(3) * t
        lum[t] = np.float32(0.2126) * flat[u] + np.float32(0.7152) * flat[u + one] + np.float32(0.0722) * flat[
            u + np.uint64(2)]
    out = np.zeros(K)
    inside = np.empty(N, np.uint64)  # the pixels in the cone, ascending (the second pass reads them only)
    for k in range(K):
        ax, ay, az = np.float32(directions[k, 0]), np.float32(directions[k, 1]), np.float32(directions[k, 2])
        peak = np.float32(0.0)
        m = np.uint64(0)
        for t in range(uN):
            if ax * dx[t] + ay * dy[t] + az * dz[t] >= cos_window:
                peak = max(peak, lum[t])
                inside[m] = t
                m += one
        if peak <= 0:
            continue
        half = np.float32(0.5) * peak
        acc = 0.0
        for q in range(m):
            t = inside[q]
            if lum[t] >= half:
                acc += sa[t]
        out[k] = acc
    return out


@njit(**_JIT)
def median_cut_regions(cells, block, levels, sin_c, dth, dph, rows_sa):
    """:func:`probelit.lighting.lights.median_cut` after the cell moments, in one call: the
    summed-area table of ``cells`` (h, w, 7) float32 (C-contiguous, as both paths of
    ``lights._upper_moments`` give them) in float64 (as cv2.integral: row sums
    added to the row above) times block^2, the energy cut tables (``lights._cut_tables``), the
    boxes (:func:`median_cut_boxes`), their sums and solid angles (``rows_sa`` (h + 1,)
    cumulative solid angle of a cell column over the rows). Returns boxes (4, K) int64, sums
    (K, 7) float64 and solid angles (K,)."""
    h, w, nc = cells.shape
    if nc != 7 or not cells.flags.c_contiguous:
        raise ValueError("median_cut_regions: cells must be C-contiguous (h, w, 7) cell moments")
    sat = np.zeros((h + 1, w + 1, nc))
    # the seven channels' row sums in scalars, flat and unsigned (the
    # same sums in the same order; 9 -> 6 us for 64 x 16 cells)
    cf, sf = cells.reshape(-1), sat.reshape(-1)
    one, unc, row_s = np.uint64(1), np.uint64(7), np.uint64((w + 1) * 7)
    for y in range(np.uint64(h)):
        src = y * np.uint64(w) * unc
        prev = y * row_s + unc  # sat[y, 1, 0]
        dst = prev + row_s  # sat[y + 1, 1, 0]
        a0 = a1 = a2 = a3 = a4 = a5 = a6 = 0.0
        for _ in range(w):
            a0 += cf[src]
            a1 += cf[src + one]
            a2 += cf[src + np.uint64(2)]
            a3 += cf[src + np.uint64(3)]
            a4 += cf[src + np.uint64(4)]
            a5 += cf[src + np.uint64(5)]
            a6 += cf[src + np.uint64(6)]
            sf[dst] = sf[prev] + a0
            sf[dst + one] = sf[prev + one] + a1
            sf[dst + np.uint64(2)] = sf[prev + np.uint64(2)] + a2
            sf[dst + np.uint64(3)] = sf[prev + np.uint64(3)] + a3
            sf[dst + np.uint64(4)] = sf[prev + np.uint64(4)] + a4
            sf[dst + np.uint64(5)] = sf[prev + np.uint64(5)] + a5
            sf[dst + np.uint64(6)] = sf[prev + np.uint64(6)] + a6
            src += unc
            prev += unc
            dst += unc
    bb = float(block * block)
    for i in range(np.uint64(sf.shape[0])):
        sf[i] *= bb
    h1, w1 = h + 1, w + 1
    L = max(h1, w1)
    cums = np.zeros((2, L, L))
    cut0, cut1 = cums[0], cums[1]
    for y in range(h1):
        row = cut0[y]
        for x in range(w1):
            row[x] = sat[y, x, 6]
        for x in range(w1, L):  # (padded with the last column)
            row[x] = sat[y, w1 - 1, 6]
    for x in range(w1):
        row = cut1[x]
        for y in range(h1):
            row[y] = sat[y, x, 6]
        for y in range(h1, L):
            row[y] = sat[h1 - 1, x, 6]
    B = median_cut_boxes(cums, sin_c, dth, dph, h, w, levels)
    K = B.shape[1]
    sums = np.empty((K, nc))
    solid = np.empty(K)
    for k in range(K):
        r0, r1, c0, c1 = B[0, k], B[1, k], B[2, k], B[3, k]
        for c in range(nc):
            sums[k, c] = sat[r1, c1, c] - sat[r0, c1, c] - sat[r1, c0, c] + sat[r0, c0, c]
        solid[k] = (rows_sa[r1] - rows_sa[r0]) * (c1 - c0)
    return B, sums, solid


@njit(**_JIT)
def kept_light_sums(energy, solid, moment, energy_rgb, cos_merge, min_share, max_lights, min_contrast):
    """The merging and selection of :func:`probelit.lighting.lights.median_cut_lights` on the
    median-cut boxes (``energy`` (K,), ``solid`` (K,), ``moment`` (K, 3), ``energy_rgb``
    (K, 3)): clusters by :func:`merge_boxes` of the boxes whose centroids are within
    ``cos_merge``, strongest first (stable), kept as the reference keeps them. Returns the
    kept lights' sums (n, 6) (RGB energy, then the direction moment) and whether the strongest
    cluster is only sky (its seed's density under ``min_contrast`` x the mean radiance)."""
    K = energy.shape[0]
    total = 0.0
    for k in range(K):
        total += energy[k]
    out = np.zeros((0, 6))
    if total <= 0:
        return out, False
    density = np.empty(K)
    cen = np.empty((K, 3))
    for k in range(K):
        density[k] = energy[k] / max(solid[k], 1e-12)
        nrm = max(np.sqrt(moment[k, 0] ** 2 + moment[k, 1] ** 2 + moment[k, 2] ** 2), 1e-30)
        for a in range(3):
            cen[k, a] = moment[k, a] / nrm
    close = np.empty((K, K), np.bool_)
    for i in range(K):
        for j in range(K):
            close[i, j] = cen[i, 0] * cen[j, 0] + cen[i, 1] * cen[j, 1] + cen[i, 2] * cen[j, 2] >= cos_merge
    label, e_c, d_c = merge_boxes(energy, density, moment, close, min_share * total, 3 * max_lights, cos_merge)
    n = e_c.shape[0]
    if n == 0:
        return out, False
    order = np.argsort(-e_c, kind="mergesort")
    mean_radiance = total / (2 * np.pi)
    kept = np.empty(n, np.int64)
    n_kept = 0
    for q in range(n):
        c = order[q]
        if n_kept > 0 and (e_c[c] < min_share * total or d_c[c] < min_contrast * mean_radiance):
            continue
        kept[n_kept] = c
        n_kept += 1
        if n_kept >= max_lights:
            break
    slot = np.full(n, -1, np.int64)
    for q in range(n_kept):
        slot[kept[q]] = q
    out = np.zeros((n_kept, 6))
    for k in range(K):
        if label[k] >= 0 and slot[label[k]] >= 0:
            q = slot[label[k]]
            for a in range(3):
                out[q, a] += energy_rgb[k, a]
                out[q, 3 + a] += moment[k, a]
    return out, d_c[order[0]] < min_contrast * mean_radiance


@njit(**_JIT)
def median_cut_light_sums(env, sa, dx, dy, dz, block, levels, sin_c, dth, dph, rows_sa, cos_merge, min_share,
                          max_lights, min_contrast, d_rows, w_flat, cos_window):
    """:func:`probelit.lighting.lights.median_cut_lights` up to its Light objects, in one call
    (each step a call of its own cost more in NumPy glue than in arithmetic): the cell moments
    (:func:`upper_moments`), the median cut (:func:`median_cut_regions`), the kept lights
    (:func:`kept_light_sums`), their unit directions (the moment over its norm, as
    ``lights._lights_from_sums``) and their core solid angles (:func:`core_solid_angles`, the
    upper ``sa.shape[0]`` rows of ``env`` (H, W, 3) float32). Returns the kept sums (n, 6),
    whether the strongest is only sky, the directions (n, 3) and, of the solid angles omega (n,),
    clip(1 - omega / (2 pi), -1, 1) (as ``lights._core_extents`` computes it: NaN and -0.0
    stay), whose arccos is the core's angular radius."""
    cells = upper_moments(env, sa, dx, dy, dz, block)
    B, sums, solid = median_cut_regions(cells, block, levels, sin_c, dth, dph, rows_sa)
    K = sums.shape[0]
    energy = np.empty(K)
    moment = np.empty((K, 3))
    energy_rgb = np.empty((K, 3))
    for k in range(K):
        energy[k] = sums[k, 6]
        for a in range(3):
            energy_rgb[k, a] = sums[k, a]
            moment[k, a] = sums[k, 3 + a]
    kept, only_sky = kept_light_sums(energy, solid, moment, energy_rgb, cos_merge, min_share, max_lights,
                                     min_contrast)
    n = kept.shape[0]
    dirs = np.empty((n, 3))
    for k in range(n):
        m0, m1, m2 = kept[k, 3], kept[k, 4], kept[k, 5]
        nrm = max(np.sqrt(m0 * m0 + m1 * m1 + m2 * m2), 1e-30)  # (((m0^2 + m1^2) + m2^2): np.linalg.norm's order)
        dirs[k, 0], dirs[k, 1], dirs[k, 2] = m0 / nrm, m1 / nrm, m2 / nrm
    if n == 0:
        return kept, only_sky, dirs, np.zeros(0)
    omega = core_solid_angles(env, d_rows, w_flat, dirs, cos_window)
    c = np.empty(n)
    for k in range(n):
        v = 1.0 - omega[k] / (2 * np.pi)
        if v < -1.0:
            v = -1.0
        elif v > 1.0:
            v = 1.0
        c[k] = v
    return kept, only_sky, dirs, c


@njit(**_JIT)
def finite_nonnegative(a):
    """Whether every value of ``a`` (any shape, C-contiguous float) is finite and >= 0, in one
    pass (branch-free: the whole array is read)."""
    f = a.reshape(-1)
    ok = True
    for i in range(f.shape[0]):
        v = f[i]
        ok &= (v >= 0) & (v < np.inf)
    return ok


@njit(**_JIT)
def half_area_checked(a):
    """``a`` (H, W, 3) float32, C-contiguous, H and W even, area-resized to (H/2, W/2, 3): the
    2 x 2 means as cv2.resize(.., INTER_AREA) gives them at half size, to the bit (((top-left +
    top-right) + bottom-left) + bottom-right) x 0.25), and :func:`finite_nonnegative` of ``a``,
    in one pass (the map's check and resize read it once, not twice)."""
    h, w = a.shape[0] // 2, a.shape[1] // 2
    out = np.empty((h, w, 3), np.float32)
    q = np.float32(0.25)
    ok = True
    # (flat arrays, unsigned indices: no wrap check per access; 22-38 -> 16 us on a 256 x 128 map)
    af, of = a.reshape(-1), out.reshape(-1)
    row, uw3, three = np.uint64(a.shape[1] * 3), np.uint64(w * 3), np.uint64(3)
    for y in range(np.uint64(h)):
        b0 = np.uint64(2) * y * row  # rows 2y and 2y + 1
        b1 = b0 + row
        o = y * uw3
        for x in range(np.uint64(w)):
            s = np.uint64(6) * x
            for ch in range(three):
                p00, p01 = af[b0 + s + ch], af[b0 + s + three + ch]
                p10, p11 = af[b1 + s + ch], af[b1 + s + three + ch]
                of[o + three * x + ch] = (((p00 + p01) + p10) + p11) * q
                ok &= ((p00 >= 0) & (p00 < np.inf) & (p01 >= 0) & (p01 < np.inf)
                       & (p10 >= 0) & (p10 < np.inf) & (p11 >= 0) & (p11 < np.inf))
    return out, ok


def warm_up() -> None:
    """Compile (or load from the cache) the kernels through the code that calls them, on a
    small map (the argument types of real calls)."""
    from probelit.lighting.lights import median_cut

    from probelit.lighting.lights import median_cut_lights

    env = np.ones((32, 64, 3), np.float32)
    env[4:6, 10:12] = 100.0
    median_cut(env, 2)
    median_cut_lights(env)  # (the fused kernel, median_cut_light_sums)
    median_cut_lights(env, regions=median_cut(env))  # (given regions: kept_light_sums and core_solid_angles)
    finite_nonnegative(env)
    from probelit.lighting.estimate import lighting_from_env

    lighting_from_env(np.ones((64, 128, 3), np.float32), work_width=64)  # (half_area_checked)
