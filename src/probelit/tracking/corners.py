"""Sub-pixel corners of dark squares (markers' black borders) from edge fits."""

from __future__ import annotations

import cv2
import numpy as np

from probelit.core.color import srgb_to_linear

# 8-bit sRGB code -> linear, on the 0..255 scale so that contrast thresholds read the same.
_LINEAR_LUT = (srgb_to_linear(np.arange(256, dtype=np.float32) / 255.0) * 255.0).astype(np.float32)


def refine_quad_corners(gray: np.ndarray, quad_px: np.ndarray, samples_per_side: int = 24,
                        linear: bool = True) -> np.ndarray:
    """Sub-pixel corners (4, 2) of a dark square on a bright surround.

    ``gray`` (H, W) uint8 frame, ``quad_px`` (4, 2) rough corners, clockwise on screen. Each
    side's edge is located along its normal where the brightness crosses halfway between the
    dark inside and the bright outside, a robust line is fitted through those points and
    neighbouring lines are intersected. With ``linear`` the grey levels are first decoded from
    sRGB: a blurred edge crosses its half level at the true edge only in linear light (in sRGB
    codes it crosses inside, shrinking the square by a few tenths of a pixel). Returns the input
    when an edge is too weak or the fit runs off.
    """
    q = np.asarray(quad_px, np.float64)
    side = float(np.min(np.linalg.norm(q - np.roll(q, -1, axis=0), axis=1)))
    half = max(2.0, min(6.0, side * 0.08))  # search half-width along the normal, pixels
    img = _LINEAR_LUT[gray] if linear else gray.astype(np.float32)
    lines = []
    for i in range(4):
        a, b = q[i], q[(i + 1) % 4]
        d = (b - a) / np.linalg.norm(b - a)
        nrm = np.array([d[1], -d[0]])  # clockwise quad: this normal points outwards
        s = np.linspace(0.15, 0.85, samples_per_side)[:, None]
        pts = a + s * (b - a)  # (S, 2) along the side, away from the corners
        offs = np.linspace(-half, half, int(4 * half) + 1)  # along the normal, ~0.25 px steps
        grid = pts[:, None, :] + offs[None, :, None] * nrm  # (S, O, 2)
        prof = cv2.remap(img, grid[..., 0].astype(np.float32), grid[..., 1].astype(np.float32),
                         cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)  # (S, O)
        lo, hi = prof[:, :3].mean(axis=1), prof[:, -3:].mean(axis=1)  # inside dark, outside bright
        good = hi - lo > 5.0  # grey levels (0..255 scale)
        mid = (lo + hi)[:, None] / 2
        above = prof >= mid
        # First crossing from dark to bright, linearly interpolated.
        k = np.argmax(above, axis=1)
        ok = good & (k > 0)
        k = np.clip(k, 1, len(offs) - 1)
        p0, p1 = prof[np.arange(len(k)), k - 1], prof[np.arange(len(k)), k]
        frac = np.where(np.abs(p1 - p0) > 1e-6, (mid[:, 0] - p0) / (p1 - p0 + 1e-12), 0.5)
        off = offs[k - 1] + np.clip(frac, 0, 1) * (offs[1] - offs[0])
        edge = pts + off[:, None] * nrm
        if ok.sum() < 4:
            return q
        vx, vy, x0, y0 = cv2.fitLine(edge[ok].astype(np.float32), cv2.DIST_HUBER, 0, 0.01, 0.01).ravel()
        lines.append((np.array([x0, y0], np.float64), np.array([vx, vy], np.float64)))
    out = np.empty((4, 2))
    for i in range(4):
        (p, u), (r, v) = lines[(i - 1) % 4], lines[i]  # corner i joins side i-1 and side i
        A = np.array([u, -v]).T
        if abs(np.linalg.det(A)) < 1e-6:
            return q
        lam = np.linalg.solve(A, r - p)
        out[i] = p + lam[0] * u
    if np.max(np.linalg.norm(out - q, axis=1)) > max(3.0, 0.1 * side):
        return q  # refinement ran off: keep the coarse corners
    return out
