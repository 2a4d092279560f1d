"""Shadow-casting light sources found in an equirect radiance map (upper hemisphere, z > 0).

Two finders:

- ``seed``: the original system's brightest-region finder: threshold the upper hemisphere's
  luminance at a fraction of its maximum and take the brightest connected region as one light.
- ``median_cut`` (Debevec 2005, "A Median Cut Algorithm for Light Probe Sampling"): split the
  map's luminance x solid angle recursively into 2^k boxes of equal energy (summed-area table),
  then merge neighbouring boxes into a few main lights (greedy clusters by angular distance,
  seeded at the densest box) and keep the strongest that stand out from the sky.

Every Light carries direction (unit, M), color = radiance integrated over its region (the
irradiance it gives a surface facing it, RGB), solid_angle (sr) and extent_rad (angular radius),
strongest first. Statistics are accumulated from the full-resolution map, so directions are
finer than the coarse grid the cuts are made on; a light's angular radius is that of its
half-maximum core. Boxes do not wrap in azimuth, but a lamp on the seam is one light again
after merging by angle.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

import cv2

from probelit.core.color import LUMA_709 as _LUM, luminance
from probelit.core.envmap import equirect_directions, equirect_solid_angles, resize_equirect
from probelit.lighting.types import Light

__all__ = [
    "MedianCutRegions",
    "median_cut",
    "median_cut_lights",
    "seed_brightest_light",
    "find_lights",
    "upper_hemisphere_energy",
]


@lru_cache(maxsize=8)
def _pixel_geometry(width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """Directions (H/2, W, 3) and solid angles (H/2, W) of the upper-hemisphere rows."""
    d = np.ascontiguousarray(equirect_directions(width, height)[: height // 2])
    w = np.ascontiguousarray(equirect_solid_angles(width, height)[: height // 2])
    d.setflags(write=False)
    w.setflags(write=False)
    return d, w


@lru_cache(maxsize=8)
def _moment_planes(width: int, height: int) -> tuple[np.ndarray, ...]:
    """Contiguous (H/2, W, 3) solid angles and (H/2, W) x, y, z planes (contiguous is faster)."""
    d, w = _pixel_geometry(width, height)
    w3 = np.ascontiguousarray(np.repeat(w[..., None], 3, axis=2))
    return (w3, *(np.ascontiguousarray(d[..., i]) for i in range(3)))


def _upper_moments(env: np.ndarray, block: int, compiled: bool = True) -> np.ndarray:
    """(h, w, 7) float32 per coarse cell means over the upper-hemisphere pixels it covers
    (times block^2 for the sums).

    Channels: RGB radiance x dω (3), luminance x dω x direction (3), luminance x dω (1).
    ``block`` full-resolution pixels per coarse cell along each axis. The direction moment is
    built per full-resolution pixel, so centroids are finer than the coarse cells.
    ``compiled``: one pass of :func:`probelit.lighting.kernels.upper_moments`.
    """
    H, W = env.shape[:2]
    if compiled and env.dtype == np.float32 and (H // 2) % block == 0 and W % block == 0:
        from probelit.lighting.kernels import upper_moments

        _, sa = _pixel_geometry(W, H)
        _, dx, dy, dz = _moment_planes(W, H)
        return upper_moments(np.ascontiguousarray(env), sa, dx, dy, dz, block)
    w3, dx, dy, dz = _moment_planes(W, H)
    Ldw = np.ascontiguousarray(env[: H // 2], np.float32) * w3  # (H/2, W, 3)
    lumw = Ldw @ _LUM  # (H/2, W)
    mom = cv2.merge([lumw * dx, lumw * dy, lumw * dz, lumw])
    if block > 1:
        # Area resize of a block-divisible image is the block mean; times block^2 gives sums.
        size = (W // block, (H // 2) // block)
        Ldw = cv2.resize(Ldw, size, interpolation=cv2.INTER_AREA)
        mom = cv2.resize(mom, size, interpolation=cv2.INTER_AREA)
    return np.concatenate([Ldw, mom], axis=2)


@lru_cache(maxsize=8)
def _cell_rows_solid_angle(width: int, height: int, block: int) -> np.ndarray:
    """(h+1,) cumulative solid angle of one coarse cell column over the cell rows (0 first)."""
    _, sa = _pixel_geometry(width, height)
    rows = sa[:, 0].reshape(-1, block).sum(1) * block
    return np.concatenate([[0.0], np.cumsum(rows, dtype=np.float64)])


def _cut_tables(e_sat: np.ndarray) -> np.ndarray:
    """(2, L, L) float64, L = max(h, w) + 1, from an energy summed-area table (h+1, w+1):
    [0] the table itself (rows: band bounds, columns: cut positions) and [1] its transpose,
    each padded (by repeating its last column; unused rows by zeros) so that one gather
    serves boxes cut either way. The padding never counts as below a box's half energy."""
    h1, w1 = e_sat.shape
    L = max(h1, w1)
    out = np.zeros((2, L, L))
    out[0, :h1, :w1] = e_sat
    out[0, :h1, w1:] = e_sat[:, -1:]
    out[1, :w1, :h1] = e_sat.T
    out[1, :w1, h1:] = e_sat.T[:, -1:]
    return out


@lru_cache(maxsize=8)
def _cell_row_sines(h: int) -> np.ndarray:
    """(h+1,) sin(polar angle) at the coarse cell rows of the upper hemisphere."""
    return np.sin(np.pi / 2 * (np.arange(h + 1) + 0.5) / h)


def _box_sums(sat: np.ndarray, r0, r1, c0, c1) -> np.ndarray:
    """Sums (K, C) over half-open boxes [r0, r1) x [c0, c1) from a summed-area table (h+1, w+1, C)."""
    return sat[r1, c1] - sat[r0, c1] - sat[r1, c0] + sat[r0, c0]


@dataclass
class MedianCutRegions:
    """The boxes of a median cut of the upper hemisphere and what each one holds.

    Boxes are half-open [r0, r1) x [c0, c1) in cells of the coarse grid (``block`` full pixels).
    """

    boxes: np.ndarray  # (K, 4) int: r0, r1, c0, c1
    energy_rgb: np.ndarray  # (K, 3) radiance x solid angle summed over the box
    energy: np.ndarray  # (K,) luminance x solid angle
    moment: np.ndarray  # (K, 3) luminance x solid angle x direction
    solid_angle: np.ndarray  # (K,) steradians
    block: int  # full-resolution pixels per coarse cell

    @property
    def centroids(self) -> np.ndarray:
        """(K, 3) unit energy centroids."""
        n = np.linalg.norm(self.moment, axis=1, keepdims=True)
        return self.moment / np.maximum(n, 1e-30)


def _working_map(env: np.ndarray, coarse_width: int) -> np.ndarray:
    """The map at a size the coarse grid divides: unchanged when W is a multiple of
    ``coarse_width`` (up to 16 x) and H = W / 2; else area-resized to 4 x ``coarse_width``."""
    env = np.asarray(env, np.float32)
    H, W = env.shape[:2]
    if W % coarse_width == 0 and W // coarse_width <= 16 and 2 * H == W and (H // 2) % (W // coarse_width) == 0:
        return env
    return resize_equirect(env, 4 * coarse_width, 2 * coarse_width)


def _median_cut_boxes_reference(cums: np.ndarray, sin_c: np.ndarray, dth: float, dph: float, h: int, w: int,
                                levels: int) -> np.ndarray:
    """(4, K) boxes r0, r1, c0, c1 of the median cut, vectorised per level (the NumPy reference of
    :func:`probelit.lighting.kernels.median_cut_boxes`, which documents the arguments)."""
    # Boxes as rows r0, r1, c0, c1 of one (4, K) array: a level is a few calls on it.
    B = np.array([[0], [h], [0], [w]])
    for _ in range(levels):
        r0, r1, c0, c1 = B
        ang_w = (c1 - c0) * dph * sin_c[(r0 + r1) // 2]  # azimuthal side, as an angle
        can_c, can_r = (c1 - c0) >= 2, (r1 - r0) >= 2
        split_c = can_c & ((ang_w >= (r1 - r0) * dth) | ~can_r)
        s = split_c | can_r
        if not s.any():
            break
        # Across the columns: the cumulative energy over the box's columns within its rows;
        # across the rows: over its rows within its columns (the transposed table, cums[1]).
        # Both are non-decreasing, so "first index reaching half" is a count of smaller entries.
        axis = (~split_c).view(np.int8).astype(np.intp)
        b0, b1 = np.where(split_c, r0, c0), np.where(split_c, r1, c1)  # the band summed over
        s0, s1 = np.where(split_c, c0, r0), np.where(split_c, c1, r1)  # the side that is cut
        cum = cums[axis, b1] - cums[axis, b0]  # (K, L)
        k = np.arange(len(s0))
        lo, hi = cum[k, s0], cum[k, s1]
        cut = np.minimum(np.maximum((cum < (0.5 * (lo + hi))[:, None]).sum(1), s0 + 1), s1 - 1)
        # Children: first halves in place (their upper bound cut), second halves appended
        # (their lower bound cut); unsplittable boxes stay.
        upper = np.where(split_c, 3, 1)
        first = B.copy()
        first[upper[s], k[s]] = cut[s]
        second = B[:, s]
        second[upper[s] - 1, np.arange(len(second[0]))] = cut[s]
        B = np.concatenate([first, second], axis=1)
    return B


def median_cut(env_equirect: np.ndarray, levels: int = 6, *, coarse_width: int = 64,
               compiled: bool = True) -> MedianCutRegions:
    """Median cut of the upper hemisphere of ``env_equirect`` (H, W, 3) into up to 2^levels boxes.

    The cuts are made on a ``coarse_width`` x ``coarse_width/4`` grid (area sums of the full map);
    each box is split across its longer side, measured as an angle (the azimuthal side shrinks
    with sin(theta)), at the position that halves its energy. ``compiled``: the summed-area
    table, cuts and box sums by the kernel :func:`probelit.lighting.kernels.median_cut_regions`
    (the same boxes); False: the NumPy reference, vectorised per level.
    """
    env = _working_map(env_equirect, coarse_width)
    H, W = env.shape[:2]
    block = W // coarse_width
    cells = _upper_moments(env, block, compiled)
    h, w = cells.shape[:2]
    if compiled:
        from probelit.lighting.kernels import median_cut_regions

        B, sums, solid = median_cut_regions(cells, block, levels, _cell_row_sines(h), (np.pi / 2) / h,
                                            2 * np.pi / w, _cell_rows_solid_angle(W, H, block))
        return MedianCutRegions(np.ascontiguousarray(B.T), sums[:, :3], sums[:, 6], sums[:, 3:6], solid, block)
    # Summed-area table of the cell sums (cv2.integral: ten times numpy's two cumsums here).
    sat = cv2.integral(cells, sdepth=cv2.CV_64F).reshape(h + 1, w + 1, 7) * float(block * block)
    cums = _cut_tables(np.ascontiguousarray(sat[..., 6]))
    sin_c = _cell_row_sines(h)
    dth, dph = (np.pi / 2) / h, 2 * np.pi / w

    r0, r1, c0, c1 = _median_cut_boxes_reference(cums, sin_c, dth, dph, h, w, levels)
    sums = _box_sums(sat, r0, r1, c0, c1)
    rows_sa = _cell_rows_solid_angle(W, H, block)
    solid = (rows_sa[r1] - rows_sa[r0]) * (c1 - c0)
    return MedianCutRegions(np.stack([r0, r1, c0, c1], 1), sums[:, :3], sums[:, 6], sums[:, 3:6],
                            solid, block)


@lru_cache(maxsize=8)
def _upper_rows(width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """(3, H/2 * W) float32 directions (rows x, y, z) and (H/2 * W,) float32 solid angles of the
    upper-hemisphere pixels, flat (read-only)."""
    d, w = _pixel_geometry(width, height)
    rows = np.ascontiguousarray(d.reshape(-1, 3).T)
    flat_w = np.ascontiguousarray(w.reshape(-1), np.float32)
    rows.setflags(write=False)
    flat_w.setflags(write=False)
    return rows, flat_w


def _core_extents(env: np.ndarray, directions: np.ndarray, window_rad: float, compiled: bool = True) -> np.ndarray:
    """(K,) angular radii (rad) of the lamps at unit ``directions`` (K, 3): per lamp, the disc
    of equal solid angle to the upper-hemisphere pixels above half its peak luminance within
    ``window_rad`` of it (full-resolution map ``env`` (H, W, 3)).

    Half-maximum area is robust to the dim sky that a merged region also holds, and gives the
    true size of a disc blurred by the probe's optics. All lamps in one pass over the
    hemisphere, as (K, N) rows (reductions along contiguous rows are the fast ones);
    ``compiled``: :func:`probelit.lighting.kernels.core_solid_angles` instead.
    """
    H, W = env.shape[:2]
    d_rows, w = _upper_rows(W, H)
    if compiled:
        from probelit.lighting.kernels import core_solid_angles

        omega = core_solid_angles(np.ascontiguousarray(env[: H // 2], np.float32), d_rows, w,
                                  np.ascontiguousarray(directions, np.float64), np.float32(np.cos(window_rad)))
        return np.arccos((1.0 - omega / (2 * np.pi)).clip(-1.0, 1.0))  # (the method: np.clip's wrappers cost more)
    lum = np.ascontiguousarray(env[: H // 2]).reshape(-1, 3) @ _LUM  # (N,)
    near = np.asarray(directions, np.float32) @ d_rows >= np.cos(window_rad)  # (K, N)
    win = np.where(near, lum, np.float32(0.0))
    peak = win.max(axis=1)  # (K,)
    # (K,) solid angle above half the peak (float32 operands: a BLAS product; a bool one is not)
    above = (win >= 0.5 * peak[:, None]).view(np.uint8).astype(np.float32)
    omega = np.where(peak > 0, (above @ w).astype(np.float64), 0.0)
    return np.arccos((1.0 - omega / (2 * np.pi)).clip(-1.0, 1.0))  # (the method: np.clip's wrappers cost more)


def _lights_from_sums(env: np.ndarray, sums: np.ndarray, window_rad: float, min_extent_rad: float,
                      compiled: bool = True) -> list[Light]:
    """Lights from per-light sums (K, 6): radiance x dω (3) and the luminance-weighted
    direction moment (3)."""
    if len(sums) == 0:
        return []
    mom = sums[:, 3:]
    directions = mom / np.maximum(np.linalg.norm(mom, axis=1, keepdims=True), 1e-30)
    extents = np.maximum(_core_extents(env, directions, window_rad, compiled), min_extent_rad)
    return _lights_at(directions, sums[:, :3], extents)


def _lights_at(directions: np.ndarray, energy_rgb: np.ndarray, extents: np.ndarray) -> list[Light]:
    """Lights at unit ``directions`` (K, 3) of summed radiance x dω ``energy_rgb`` (K, 3)
    (negatives to 0) and angular radii ``extents`` (K,) rad, with their discs' solid angles."""
    solid = (2 * np.pi * (1 - np.cos(extents))).tolist()
    colors = np.maximum(energy_rgb, 0.0)
    ext = extents.tolist()
    return [Light(directions[i], colors[i], solid[i], ext[i]) for i in range(len(ext))]


def _light_from_sums(env: np.ndarray, energy_rgb: np.ndarray, moment: np.ndarray,
                     window_rad: float, min_extent_rad: float) -> Light:
    """A Light from summed radiance x dω (3,) and luminance-weighted direction moment (3,)."""
    sums = np.concatenate([np.asarray(energy_rgb, np.float64), np.asarray(moment, np.float64)])[None]
    return _lights_from_sums(env, sums, window_rad, min_extent_rad)[0]


def median_cut_lights(env_equirect: np.ndarray, *, levels: int = 6, coarse_width: int = 64,
                      max_lights: int = 4, merge_deg: float = 12.0, min_share: float = 0.04,
                      min_contrast: float = 4.0,
                      regions: MedianCutRegions | None = None, compiled: bool = True) -> list[Light]:
    """Main lights of the upper hemisphere by median cut and merging (strongest first).

    Boxes are merged greedily: the densest unassigned box (energy / solid angle) seeds a light
    and takes every unassigned box whose centroid is within ``merge_deg`` of it. A merged light
    is kept when it carries at least ``min_share`` of the upper hemisphere's energy and its core
    (the seed box) has a mean radiance at least ``min_contrast`` times the hemisphere's mean (a
    lamp, not sky); the strongest light is kept in any case so that there is always a shadow,
    soft if it is wide. ``compiled``: the seeding, joining and keeping by the kernel
    :func:`probelit.lighting.kernels.kept_light_sums` (the same lights); False: Python loops.
    """
    env = _working_map(env_equirect, coarse_width)
    H, W = env.shape[:2]
    block = W // coarse_width
    if compiled and regions is None and (H // 2) % block == 0 and W % block == 0:
        return _median_cut_lights_fused(np.ascontiguousarray(env), block, levels, merge_deg, min_share, max_lights,
                                        min_contrast)
    reg = regions if regions is not None else median_cut(env, levels, coarse_width=coarse_width, compiled=compiled)
    total = float(reg.energy.sum())
    if total <= 0:
        return []
    cos_merge = np.cos(np.radians(merge_deg))
    min_extent = 0.5 * np.pi / H  # half a pixel of the map
    window = np.radians(min(2 * merge_deg, 30.0))  # an area light may be wider than the merge
    if compiled:
        from probelit.lighting.kernels import kept_light_sums

        kept_sums, only_sky = kept_light_sums(reg.energy, reg.solid_angle, np.ascontiguousarray(reg.moment),
                                              np.ascontiguousarray(reg.energy_rgb), cos_merge, min_share,
                                              max_lights, min_contrast)
        lights = _lights_from_sums(env, kept_sums, window, min_extent, compiled)
        if len(lights) > 1 and only_sky:
            lights = lights[1:]  # the strongest is only sky; lamps were found besides it
        return _sorted(lights)
    density = reg.energy / np.maximum(reg.solid_angle, 1e-12)
    mean_radiance = total / (2 * np.pi)
    cen = reg.centroids
    close = cen @ cen.T >= cos_merge  # (K, K) boxes within merge_deg
    sums = np.concatenate([reg.energy_rgb, reg.moment], axis=1)  # (K, 6) to sum per light
    assigned = reg.energy <= 0
    free_energy = total
    clusters = []
    # Seeds in order of density; stop once what is left could not make a light.
    for seed in np.argsort(-density, kind="stable").tolist():
        if free_energy < min_share * total or len(clusters) >= 3 * max_lights:
            break
        if assigned[seed]:
            continue
        members = close[seed] & ~assigned
        members[seed] = True
        assigned |= members
        e = float(reg.energy @ members)
        free_energy -= e
        # Contrast is judged on the seed (the light's core): merged neighbours dilute it.
        clusters.append((e, float(density[seed]), members))
    clusters = _merge_close_clusters(clusters, sums, cos_merge)
    clusters.sort(key=lambda c: -c[0])
    kept = []
    for e, dens, members in clusters:
        if kept and (e < min_share * total or dens < min_contrast * mean_radiance):
            continue
        kept.append(members)
        if len(kept) >= max_lights:
            break
    lights = _lights_from_sums(env, np.array(kept, np.float64) @ sums, window, min_extent, compiled) if kept else []
    if len(lights) > 1 and (clusters[0][1] < min_contrast * mean_radiance):
        # The strongest is only sky; when lamps were found besides it, drop it.
        lights = lights[1:]
    return _sorted(lights)


@lru_cache(maxsize=8)
def _merge_cosines(merge_deg: float) -> tuple:
    """cos(merge_deg) and, float32, the cosine of median_cut_lights' core window (twice the merge
    angle, at most 30 degrees), as it computes them."""
    window = np.radians(min(2 * merge_deg, 30.0))  # an area light may be wider than the merge
    return np.cos(np.radians(merge_deg)), np.float32(np.cos(window))


def _median_cut_lights_fused(env: np.ndarray, block: int, levels: int, merge_deg: float, min_share: float,
                             max_lights: int, min_contrast: float) -> list[Light]:
    """The compiled :func:`median_cut_lights` of a map its coarse grid divides (``env`` (H, W, 3)
    float32, C-contiguous; ``block`` pixels per cell), without given regions: the cell moments,
    median cut, merging, directions and core solid angles by one kernel,
    :func:`probelit.lighting.kernels.median_cut_light_sums` (the same lights as the kernels one
    by one: the glue between them cost more than their arithmetic)."""
    from probelit.lighting.kernels import median_cut_light_sums

    H, W = env.shape[:2]
    h, w = (H // 2) // block, W // block
    _, sa = _pixel_geometry(W, H)
    _, dx, dy, dz = _moment_planes(W, H)
    d_rows, w_flat = _upper_rows(W, H)
    cos_merge, cos_window = _merge_cosines(float(merge_deg))
    kept_sums, only_sky, directions, cos_core = median_cut_light_sums(
        env, sa, dx, dy, dz, block, levels, _cell_row_sines(h), (np.pi / 2) / h, 2 * np.pi / w,
        _cell_rows_solid_angle(W, H, block), cos_merge, min_share, max_lights, min_contrast,
        d_rows, w_flat, cos_window)
    if len(kept_sums) == 0:
        return []
    # as _lights_from_sums and _core_extents (the kernel gives clip(1 - omega / 2 pi, -1, 1))
    lights = _lights_at(directions, kept_sums[:, :3], np.maximum(np.arccos(cos_core), 0.5 * np.pi / H))
    if len(lights) > 1 and only_sky:
        lights = lights[1:]  # the strongest is only sky; lamps were found besides it
    return _sorted(lights)


def _merge_close_clusters(clusters: list, sums: np.ndarray, cos_merge: float) -> list:
    """Join clusters whose centres ended up within the merge angle of each other.

    Seeds take the boxes near them, not near the centre they grow to, so two seeds a little
    over the merge angle apart can yield lights a few degrees apart: one lamp split in two,
    whose split wanders from frame to frame. ``clusters``: (energy, seed density, members);
    ``sums`` (K, 6) per box: RGB energy, then the energy-weighted direction moment.
    """
    clusters = list(clusters)
    while len(clusters) > 1:
        mom = np.array([m.astype(np.float64) @ sums[:, 3:] for _, _, m in clusters])
        d = mom / np.maximum(np.linalg.norm(mom, axis=1, keepdims=True), 1e-12)
        c = d @ d.T
        np.fill_diagonal(c, -1.0)
        i, j = np.unravel_index(np.argmax(c), c.shape)
        if c[i, j] < cos_merge:
            break
        (ei, di, mi), (ej, dj, mj) = clusters[i], clusters[j]
        clusters[min(i, j)] = (ei + ej, max(di, dj), mi | mj)
        del clusters[max(i, j)]
    return clusters


def _sorted(lights: list[Light]) -> list[Light]:
    return sorted(lights, key=lambda L: -float(luminance(L.color.astype(np.float32))))


def seed_brightest_light(env_equirect: np.ndarray, *, threshold: float = 0.9) -> list[Light]:
    """The seed's light: the brightest connected region of the upper hemisphere, as one light.

    Pixels above ``threshold`` x the hemisphere's maximum luminance form regions
    (8-connected); the region with the most luminance x solid angle gives the light, at its
    energy centroid, with its integrated radiance as colour.
    """
    env = np.asarray(env_equirect, np.float32)
    H, W = env.shape[:2]
    d, w = _pixel_geometry(W, H)
    up = env[: H // 2]
    lum = up @ _LUM
    peak = float(lum.max())
    if peak <= 0:
        return []
    mask = (lum >= threshold * peak).astype(np.uint8)
    n, labels = cv2.connectedComponents(mask, connectivity=8)
    e = lum * w
    energy = np.bincount(labels.ravel(), weights=e.ravel(), minlength=n)
    energy[0] = 0
    best = labels == int(np.argmax(energy))
    Ldw = up[best] * w[best][:, None]
    moment = (e[best][:, None] * d[best]).sum(0)
    return [_light_from_sums(env, Ldw.sum(0), moment, np.radians(20.0), 0.5 * np.pi / H)]


def find_lights(env_equirect: np.ndarray, method: str = "median_cut", **kw) -> list[Light]:
    """Shadow-casting lights of a map by ``method`` 'median_cut' (default) or 'seed'."""
    if method == "median_cut":
        return median_cut_lights(env_equirect, **kw)
    if method == "seed":
        return seed_brightest_light(env_equirect, **kw)
    raise ValueError(f"unknown light method {method!r} (median_cut or seed)")


def upper_hemisphere_energy(env_equirect: np.ndarray) -> np.ndarray:
    """(3,) radiance x solid angle summed over the upper hemisphere (z > 0), RGB."""
    env = np.asarray(env_equirect, np.float32)
    H, W = env.shape[:2]
    _, w = _pixel_geometry(W, H)
    return (w.reshape(1, -1) @ np.ascontiguousarray(env[: H // 2]).reshape(-1, 3))[0].astype(np.float64)
