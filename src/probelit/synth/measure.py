"""Measuring a synthetic frame against its truth (for tests and benchmarks of the capture).

Kept apart from the tracker's own corner refinement on purpose: this is the yardstick that
checks the capture, so it must not share code with what the capture is used to check.
"""

from __future__ import annotations

import cv2
import numpy as np


def edge_refined_corners(linear_gray, corners, ink, paper, half_px=3.0):
    """Corners (4, 2) as intersections of lines fitted to the marker's four outer edges.

    Edge points are the 50 % crossings between ink and paper level of linear-intensity profiles
    across each edge (unbiased for an anti-aliased straight edge, unlike corner detectors on
    sRGB frames, which the gamma pulls towards the dark side).
    """
    level = 0.5 * (ink + paper)
    s = np.linspace(-half_px, half_px, 61)
    lines = []
    for k in range(4):
        a, b = corners[k], corners[(k + 1) % 4]
        e = (b - a) / np.linalg.norm(b - a)
        n = np.array([-e[1], e[0]])
        base = a + np.linspace(0.2, 0.8, 40)[:, None] * (b - a)
        P = base[:, None, :] + s[None, :, None] * n
        prof = cv2.remap(linear_gray, P[..., 0].astype(np.float32), P[..., 1].astype(np.float32), cv2.INTER_LINEAR)
        pts = []
        for i, p in enumerate(prof):
            idx = np.flatnonzero(np.diff(np.sign(p - level)) != 0)
            j = idx[np.argmin(np.abs(idx - 30))]
            frac = (level - p[j]) / (p[j + 1] - p[j])
            pts.append(base[i] + (s[j] + frac * (s[1] - s[0])) * n)
        vx, vy, x0, y0 = cv2.fitLine(np.array(pts, np.float32), cv2.DIST_L2, 0, 0.01, 0.01).ravel()
        lines.append(np.cross([x0, y0, 1.0], [x0 + vx, y0 + vy, 1.0]))
    out = [np.cross(lines[(k - 1) % 4], lines[k]) for k in range(4)]
    return np.array([p[:2] / p[2] for p in out])
