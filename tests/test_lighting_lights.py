"""Median-cut light finder internals: the batched lamp extents and the box partition."""

from __future__ import annotations

import numpy as np

from probelit.core.envmap import equirect_directions, equirect_solid_angles
from probelit.lighting.lights import _core_extents, median_cut


def _lamp_map(w=128, h=64, lamps=(([0.3, 0.2, 0.93], 0.06, 50.0), ([-0.6, 0.5, 0.6], 0.1, 20.0))):
    d = equirect_directions(w, h)
    env = np.full((h, w, 3), 0.2, np.float32)
    for direction, radius, L in lamps:
        u = np.asarray(direction, np.float32) / np.linalg.norm(direction)
        env[d @ u >= np.cos(radius)] = L
    return env, d


def test_core_extents_match_a_per_lamp_reference():
    env, d = _lamp_map()
    sa = equirect_solid_angles(128, 64)
    dirs = np.array([[0.3, 0.2, 0.93], [-0.6, 0.5, 0.6], [0.0, -0.7, 0.7]])
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    window = np.radians(24.0)
    got = _core_extents(env, dirs, window)
    lum = env @ np.array([0.2126, 0.7152, 0.0722], np.float32)
    up = d[..., 2] > 0
    for k, u in enumerate(dirs):
        near = up & (d @ u.astype(np.float32) >= np.cos(window))
        win = np.where(near, lum, 0.0)
        omega = sa[win >= 0.5 * win.max()].sum()
        ref = np.arccos(1.0 - omega / (2 * np.pi))
        assert abs(got[k] - ref) < 1e-4
    # The lamps' half-maximum discs: about their true angular radii.
    assert abs(got[0] - 0.06) < 0.03 and abs(got[1] - 0.1) < 0.03


def test_median_cut_boxes_partition_the_upper_hemisphere():
    env, _ = _lamp_map()
    reg = median_cut(env, 6, coarse_width=64)
    h, w = 16, 64  # the coarse grid of the upper hemisphere of a 128 x 64 map
    cover = np.zeros((h, w), int)
    for r0, r1, c0, c1 in reg.boxes:
        assert 0 <= r0 < r1 <= h and 0 <= c0 < c1 <= w
        cover[r0:r1, c0:c1] += 1
    assert np.all(cover == 1)
    assert 32 < len(reg.boxes) <= 64  # 2^6 cuts, less the boxes too small to split
    assert np.isclose(reg.solid_angle.sum(), 2 * np.pi, rtol=1e-5)
    # Equal-energy cuts: no box holds more than a few times the mean energy share.
    assert reg.energy.max() < 8 * reg.energy.mean()
